//! The memory budget ([`Limits::memory_budget`](crate::precision::Limits::memory_budget)): what
//! the machine holds in images, textures and accumulation buffers, checked for a whole program
//! before it runs (`Machine::preflight`) and for each image, texture, read-back, accumulation
//! buffer and save as it is made.

use super::expr::Expr;
use super::instr::*;
use super::machine::{Cached, Machine, RunError};
use crate::arith::Arith;
use crate::image::{HostImage, Image};
use crate::ops::accum::AccumBuffer;
use crate::ops::pixel_texture::Texture;
use std::collections::HashMap;

/// What writing a file costs a pixel while it is written: the host copy (four f64) and the
/// encoder's buffer (at most four 16-bit samples).
pub(super) const SAVE_BYTES_PER_PIXEL: u64 = 32 + 8;

impl<Ar: Arith> Machine<Ar> {
    /// Checks, before anything runs, that every `save` has a directory to write into (when the
    /// machine writes files), and that the images and textures of constant size the
    /// program defines (and the files it loads, from their headers) fit the memory budget
    /// together, counting each name at its largest definition. The error names the definition
    /// at which the running total passes the budget. What only a run can size (an image whose
    /// size is a run-time value, working copies) is checked again as each is made.
    pub fn preflight(&self, program: &Program) -> Result<(), RunError> {
        let lim = self.limits();
        let px = self.pixel_bytes();
        let mut largest: HashMap<(&str, bool), u64> = HashMap::new();
        let mut total = 0u64;
        for li in &program.instrs {
            let (key, bytes) = match &li.instr {
                Instr::Image {
                    name,
                    width,
                    height,
                    source,
                } => {
                    let n = match (&**source, &**width, &**height) {
                        (ImageSource::Load(_), _, _) if self.provided.contains_key(name) => {
                            let i = &self.provided[name];
                            i.width as u64 * i.height as u64
                        }
                        (ImageSource::Load(path), _, _) => match HostImage::dimensions(path) {
                            Ok((w, h)) => w as u64 * h as u64,
                            Err(_) => continue, // reported when the load runs
                        },
                        (_, Expr::Lit(w), Expr::Lit(h)) if *w >= 1.0 && *h >= 1.0 => {
                            (*w as u64).saturating_mul(*h as u64)
                        }
                        _ => continue,
                    };
                    ((name.as_str(), false), n.saturating_mul(px))
                }
                Instr::Texture { name, size, .. } => {
                    let mut n = 1u64;
                    for e in size.iter() {
                        match e {
                            Expr::Lit(v) if *v >= 1.0 => n = n.saturating_mul(*v as u64),
                            _ => n = 0,
                        }
                    }
                    ((name.as_str(), true), n.saturating_mul(px + 8))
                }
                Instr::Save { image, path, .. } => {
                    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
                    if let Some(dir) = dir.filter(|d| self.write_files && !d.is_dir()) {
                        return Err(RunError {
                            span: li.span.clone(),
                            stage: li.stage.clone(),
                            message: format!(
                                "cannot save to {}: directory {} does not exist",
                                path.display(),
                                dir.display()
                            ),
                        });
                    }
                    // The host copy and the encoder's buffer, while the file is written.
                    let held = largest.get(&(image.as_str(), false)).copied().unwrap_or(0);
                    let transient = held / px * SAVE_BYTES_PER_PIXEL;
                    if let Err(message) = lim.reserve(&format!("save {image}"), total, transient) {
                        return Err(RunError {
                            span: li.span.clone(),
                            stage: li.stage.clone(),
                            message: format!(
                                "{message}; counted before running, with every image and texture of the program at its largest"
                            ),
                        });
                    }
                    continue;
                }
                _ => continue,
            };
            let slot = largest.entry(key).or_insert(0);
            if bytes > *slot {
                total += bytes - *slot;
                *slot = bytes;
                let kind = if key.1 { "texture" } else { "image" };
                if let Err(message) =
                    lim.reserve(&format!("{kind} {}", key.0), total - bytes, bytes)
                {
                    return Err(RunError {
                        span: li.span.clone(),
                        stage: li.stage.clone(),
                        message: format!(
                            "{message}; counted before running, with every image and texture of the program at its largest"
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Bytes of one stored pixel (four samples).
    pub(super) fn pixel_bytes(&self) -> u64 {
        4 * std::mem::size_of::<Ar::S>() as u64
    }
    pub(super) fn accum_pixel_bytes(&self) -> u64 {
        4 * std::mem::size_of::<Ar::A>() as u64
    }
    pub(super) fn image_bytes(&self, i: &Image<Ar::S>) -> u64 {
        i.data.len() as u64 * self.pixel_bytes()
    }
    pub(super) fn texture_bytes(&self, c: &Cached<Texture<Ar>>) -> u64 {
        c.value.texels.len() as u64 * self.pixel_bytes() + c.values.len() as u64 * 8
    }
    pub(super) fn accum_bytes(&self, a: &AccumBuffer<Ar::A>) -> u64 {
        a.data.len() as u64 * self.accum_pixel_bytes()
    }

    /// What the machine holds in images, textures and accumulation buffers: what the memory
    /// budget ([`Limits::memory_budget`](crate::precision::Limits::memory_budget)) counts.
    /// Tables, kernels and histograms are at most `max_table` or `max_kernel`² entries and are
    /// not counted.
    pub fn held_bytes(&self) -> u64 {
        let images: u64 = self.images.values().map(|i| self.image_bytes(i)).sum();
        let textures: u64 = self.textures.values().map(|c| self.texture_bytes(c)).sum();
        let accum: u64 = self.accum.values().map(|a| self.accum_bytes(a)).sum();
        images + textures + accum
    }

    /// Checks the memory budget for (re)defining image `name`, before anything is allocated or
    /// decoded: the new image (and, for a loaded file, the decoder's and the host copy's
    /// buffers), less the image it replaces.
    pub(super) fn reserve_image(
        &self,
        name: &str,
        width: &Expr,
        height: &Expr,
        source: &ImageSource,
    ) -> Result<(), String> {
        let lim = self.limits();
        let (w, h, extra) = match source {
            ImageSource::Load(_) if self.provided.contains_key(name) => {
                let i = &self.provided[name];
                (i.width as u64, i.height as u64, 0)
            }
            ImageSource::Load(path) => {
                let (w, h) = HostImage::dimensions(path).map_err(|e| e.to_string())?;
                // Decoded RGBA16 (8 B), its host copy (32 B), the decoder's own (≤ 16 B).
                (w as u64, h as u64, 56)
            }
            _ => {
                let w = self.size(width, "image width", lim.max_side as u64)?;
                let h = self.size(height, "image height", lim.max_side as u64)?;
                (w as u64, h as u64, 0)
            }
        };
        let old = self.images.get(name).map_or(0, |i| self.image_bytes(i));
        lim.reserve(
            &format!("image {name} ({w}×{h})"),
            self.held_bytes() - old,
            w.saturating_mul(h)
                .saturating_mul(self.pixel_bytes() + extra),
        )
    }

    pub(super) fn check_image_size(&self, w: u32, h: u32) -> Result<(), String> {
        let l = self.limits();
        if w as u64 * h as u64 > l.max_pixels {
            return Err(format!(
                "a {w}×{h} image has {} pixels, over the profile limit of {}",
                w as u64 * h as u64,
                l.max_pixels
            ));
        }
        Ok(())
    }
}
