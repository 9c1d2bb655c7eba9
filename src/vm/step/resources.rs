//! The instructions that define the cached resources — colour tables, convolution kernels
//! (full and separable) and textures — and the cache that keeps each while its definition and
//! contents are unchanged.

use crate::arith::{Arith, Slot};
use crate::ops::color_table::ColorTable;
use crate::ops::convolution::Filter;
use crate::ops::pixel_texture::Texture;
use crate::pipeline::Purpose;
use crate::precision::Limits;
use crate::vm::expr::Expr;
use crate::vm::instr::*;
use crate::vm::machine::{Cached, ExplainKind, Machine};
use std::collections::HashMap;
use std::sync::Arc;

impl<Ar: Arith> Machine<Ar> {
    /// An instruction that defines a table, kernel or texture.
    pub(super) fn step_resource(
        &mut self,
        index: usize,
        instr: &Instr,
        lim: Limits,
    ) -> Result<(), String> {
        match instr {
            Instr::Table {
                name,
                width,
                format,
                body,
                scale,
                bias,
            } => {
                let w = self.size(width, "table width", lim.max_table as u64)? as usize;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.tables, name, instr) {
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("table {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let x = |k: usize| -> [Option<f64>; 6] {
                    [
                        Some(if w == 1 {
                            0.0
                        } else {
                            k as f64 / (w - 1) as f64
                        }),
                        None,
                        None,
                        None,
                        None,
                        None,
                    ]
                };
                let entries = self.eval_body(body, w, format.components(), x)?;
                let values = flat(&entries, &scale, &bias);
                if let Some(c) = self.tables.get_mut(name).filter(|c| c.values == values) {
                    c.instr = instr.clone();
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("table {name}: reused (same entries)")
                    });
                    return Ok(());
                }
                let t = ColorTable::define(&self.ar, *format, &entries, scale, bias)?;
                self.stats.tables_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("table {name}: built ({w} × {})", format.name())
                });
                self.tables.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(t),
                    },
                );
            }
            Instr::Kernel {
                name,
                width,
                height,
                format,
                body,
                scale,
                bias,
            } => {
                let w = self.size(width, "kernel width", lim.max_kernel as u64)?;
                let h = self.size(height, "kernel height", lim.max_kernel as u64)?;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.kernels, name, instr) {
                    self.stats.kernels_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("kernel {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let (cx, cy) = ((w / 2) as f64, (h / 2) as f64);
                let ij = |k: usize| -> [Option<f64>; 6] {
                    let (i, j) = ((k % w as usize) as f64 - cx, (k / w as usize) as f64 - cy);
                    [None, None, None, None, Some(i), Some(j)]
                };
                let entries = self.eval_body(body, (w * h) as usize, format.components(), ij)?;
                let values = flat(&entries, &scale, &bias);
                let f = Filter::full(&self.ar, *format, w, h, &entries, scale, bias)?;
                self.stats.kernels_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("kernel {name}: built ({w}×{h})")
                });
                self.kernels.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(f),
                    },
                );
            }
            Instr::Separable {
                name,
                width,
                height,
                format,
                row,
                column,
                scale,
                bias,
            } => {
                let w = self.size(width, "kernel width", lim.max_kernel as u64)? as usize;
                let h = self.size(height, "kernel height", lim.max_kernel as u64)? as usize;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.kernels, name, instr) {
                    self.stats.kernels_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("separable {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let i_of = |c: usize| {
                    move |k: usize| -> [Option<f64>; 6] {
                        [
                            None,
                            None,
                            None,
                            None,
                            Some(k as f64 - (c / 2) as f64),
                            Some(0.0),
                        ]
                    }
                };
                let j_of = |c: usize| {
                    move |k: usize| -> [Option<f64>; 6] {
                        [
                            None,
                            None,
                            None,
                            None,
                            Some(0.0),
                            Some(k as f64 - (c / 2) as f64),
                        ]
                    }
                };
                let r = self.eval_body(row, w, format.components(), i_of(w))?;
                let c = self.eval_body(column, h, format.components(), j_of(h))?;
                let mut values = flat(&r, &scale, &bias);
                values.extend(flat(&c, &[0.0; 4], &[0.0; 4]));
                let f = Filter::separable(&self.ar, *format, &r, &c, scale, bias)?;
                self.stats.kernels_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("separable {name}: built ({w}×{h})")
                });
                self.kernels.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(f),
                    },
                );
            }
            Instr::Texture {
                name,
                size,
                dims,
                format,
                body,
            } => {
                if !(1..=3).contains(dims) {
                    return Err(format!("textures are 1D, 2D or 3D, not {dims}D"));
                }
                let max = if *dims == 3 {
                    lim.max_3d
                } else {
                    lim.max_texture
                } as u64;
                let mut sz = [1u32; 3];
                for a in 0..*dims as usize {
                    sz[a] = self.size(&size[a], "texture size", max)?;
                }
                let n = sz.iter().map(|&s| s as u64).product::<u64>();
                if n > lim.max_pixels {
                    return Err(format!(
                        "a texture of {n} texels is over the profile limit of {}",
                        lim.max_pixels
                    ));
                }
                // The texels, their host values while they are evaluated (one small vector
                // each) and the flat copy the cache compares.
                let comps = format.components() as u64;
                let per_texel = 4 * std::mem::size_of::<Ar::S>() as u64 + 24 + 8 * comps + 32;
                let held = self.held_bytes()
                    - self.textures.get(name).map_or(0, |c| self.texture_bytes(c));
                lim.reserve(&format!("texture {name}"), held, n * per_texel)?;
                if self.reuse(&self.textures, name, instr) {
                    self.stats.textures_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("texture {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let uvw = |k: usize| -> [Option<f64>; 6] {
                    let (x, y, z) = (
                        k % sz[0] as usize,
                        (k / sz[0] as usize) % sz[1] as usize,
                        k / (sz[0] * sz[1]) as usize,
                    );
                    let c = |i: usize, s: u32| Some((i as f64 + 0.5) / s as f64);
                    [None, c(x, sz[0]), c(y, sz[1]), c(z, sz[2]), None, None]
                };
                let entries = self.eval_body(body, n as usize, format.components(), uvw)?;
                let values = flat(&entries, &[1.0; 4], &[0.0; 4]);
                if let Some(c) = self.textures.get_mut(name).filter(|c| c.values == values) {
                    c.instr = instr.clone();
                    self.stats.textures_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("texture {name}: reused (same texels)")
                    });
                    return Ok(());
                }
                let t = Texture::define(&self.ar, *dims, sz, *format, &entries)?;
                self.stats.textures_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("texture {name}: built ({}×{}×{})", sz[0], sz[1], sz[2])
                });
                self.textures.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(t),
                    },
                );
            }
            Instr::TextureFromImage { name, image, dims } => {
                let src = self.image(image)?.to_slot(&self.ar, Slot::Transfer);
                let purpose = match dims {
                    1 => Purpose::Texture1D,
                    2 => Purpose::Texture2D,
                    _ => return Err("texture_from makes 1D or 2D textures".into()),
                };
                if *dims == 1 && src.height != 1 {
                    return Err(format!(
                        "a 1D texture needs an image of height 1; `{image}` is {} high",
                        src.height
                    ));
                }
                let out = self.transfer(index, src, purpose)?;
                let Some(img) = out else { return Ok(()) };
                let texels = img
                    .data
                    .iter()
                    .map(|p| p.map(|s| self.ar.convert(s, Slot::Transfer, Slot::Texel)))
                    .collect();
                let t = Texture {
                    dims: *dims,
                    size: [img.width, img.height, 1],
                    format: Format::Rgba,
                    texels,
                };
                self.stats.textures_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("texture {name}: built from image {image}")
                });
                self.textures.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values: vec![f64::NAN],
                        value: Arc::new(t),
                    },
                );
            }
            _ => unreachable!("not a resource instruction"),
        }
        Ok(())
    }

    /// True when `name` was built by an identical instruction whose value cannot have changed.
    fn reuse<T>(&self, cache: &HashMap<String, Cached<T>>, name: &str, instr: &Instr) -> bool {
        cache
            .get(name)
            .is_some_and(|c| &c.instr == instr && !instr_has_query(instr))
    }
}

fn flat(entries: &[Vec<f64>], scale: &[f64; 4], bias: &[f64; 4]) -> Vec<f64> {
    let mut v: Vec<f64> = entries.iter().flatten().copied().collect();
    v.extend_from_slice(scale);
    v.extend_from_slice(bias);
    v
}

/// True if a resource definition reads the machine (registers, minmax, …) anywhere, so that an
/// identical instruction may still define different contents. Only the cached resources
/// (tables, kernels, textures) are asked; anything else counts as reading the machine.
fn instr_has_query(i: &Instr) -> bool {
    let body = |b: &Body| match b {
        Body::List(entries) => entries.iter().flatten().any(Expr::has_query),
        Body::Expr(exprs) => exprs.iter().any(Expr::has_query),
    };
    let any = |es: &[&Expr]| es.iter().any(|e| e.has_query());
    match i {
        Instr::Table {
            width,
            body: b,
            scale,
            bias,
            ..
        } => any(&[width]) || body(b) || scale.iter().chain(bias.iter()).any(Expr::has_query),
        Instr::Kernel {
            width,
            height,
            body: b,
            scale,
            bias,
            ..
        } => {
            any(&[width, height]) || body(b) || scale.iter().chain(bias.iter()).any(Expr::has_query)
        }
        Instr::Separable {
            width,
            height,
            row,
            column,
            scale,
            bias,
            ..
        } => {
            any(&[width, height])
                || body(row)
                || body(column)
                || scale.iter().chain(bias.iter()).any(Expr::has_query)
        }
        Instr::Texture { size, body: b, .. } => size.iter().any(Expr::has_query) || body(b),
        _ => true,
    }
}
