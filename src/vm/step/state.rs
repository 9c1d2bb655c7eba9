//! The instructions that set state: enables, the pixel-transfer parameters (scale and bias,
//! pixel maps, the colour matrix, convolution borders, histogram and minmax), the bindings of
//! tables, kernels and textures, the blend state and colour mask, the target and the raster
//! position.

use crate::arith::{Arith, Slot};
use crate::ops::histogram::{Histogram, Minmax};
use crate::pipeline::draw::PixelTexture;
use crate::precision::Limits;
use crate::vm::instr::*;
use crate::vm::machine::{ExplainKind, Machine};
use std::sync::Arc;

impl<Ar: Arith> Machine<Ar> {
    /// An instruction that sets state (`Machine::step` dispatches them here).
    pub(super) fn step_state(
        &mut self,
        index: usize,
        instr: &Instr,
        lim: Limits,
    ) -> Result<(), String> {
        match instr {
            Instr::Enable(cap, on) => {
                let on = *on;
                let st = &mut self.transfer;
                match cap {
                    Cap::ColorTable => st.table_enabled[0] = on,
                    Cap::PostConvolutionColorTable => st.table_enabled[1] = on,
                    Cap::PostColorMatrixColorTable => st.table_enabled[2] = on,
                    Cap::Convolution1D => st.filter_enabled[0] = on,
                    Cap::Convolution2D => st.filter_enabled[1] = on,
                    Cap::Separable2D => st.filter_enabled[2] = on,
                    Cap::Histogram => st.histogram = on,
                    Cap::Minmax => st.minmax = on,
                    Cap::PixelTexture => self.pixel_texture_enabled = on,
                    Cap::Blend => self.blend_enabled = on,
                }
            }
            Instr::ScaleBias { stage, scale, bias } => {
                let mut new = *match stage {
                    ScaleBiasStage::Transfer => &self.transfer.scale_bias,
                    ScaleBiasStage::PostConvolution => &self.transfer.post_convolution,
                    ScaleBiasStage::PostColorMatrix => &self.transfer.post_color_matrix,
                };
                for c in 0..4 {
                    if let Some(e) = &scale[c] {
                        new.scale[c] = self.eval(e)?;
                    }
                    if let Some(e) = &bias[c] {
                        new.bias[c] = self.eval(e)?;
                    }
                }
                // Reject coefficients the profile cannot hold here, where the program set them.
                crate::ops::scale_bias::ScaleBias::prepare(&self.ar, &new)?;
                *match stage {
                    ScaleBiasStage::Transfer => &mut self.transfer.scale_bias,
                    ScaleBiasStage::PostConvolution => &mut self.transfer.post_convolution,
                    ScaleBiasStage::PostColorMatrix => &mut self.transfer.post_color_matrix,
                } = new;
            }
            Instr::PixelMap {
                target,
                width,
                body,
            } => {
                let w = self.size(width, "pixel map size", lim.max_table as u64)? as usize;
                let x = |k: usize| -> [Option<f64>; 6] {
                    let x = if w == 1 {
                        0.0
                    } else {
                        k as f64 / (w - 1) as f64
                    };
                    [Some(x), None, None, None, None, None]
                };
                let values: Vec<f64> = self.eval_body(body, w, 1, x)?.concat();
                let c = target.component();
                if self.transfer.pixel_maps[c].is_some() && self.pixel_map_values[c] == values {
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("{}: reused (same entries)", target.name())
                    });
                    return Ok(());
                }
                let m = crate::ops::pixel_map::define(&self.ar, *target, &values)?;
                self.stats.tables_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("{}: built ({w} entries)", target.name())
                });
                self.transfer.pixel_maps[c] = Some(Arc::new(m));
                self.pixel_map_values[c] = values;
            }
            Instr::MapColor(on) => {
                self.transfer.map_color = *on;
                // The initial maps, made once (compiling a transfer would otherwise make them
                // for every command).
                for c in 0..4 {
                    if *on && self.transfer.pixel_maps[c].is_none() {
                        let t = crate::ops::gl::PixelMapTarget::of(c);
                        let m = crate::ops::pixel_map::initial(&self.ar, t);
                        self.transfer.pixel_maps[c] = Some(Arc::new(m));
                        self.pixel_map_values[c] = vec![0.0];
                    }
                }
            }
            Instr::BindTable { target, table } => {
                let t = self
                    .tables
                    .get(table)
                    .ok_or_else(|| format!("no table named `{table}`"))?
                    .value
                    .clone();
                let k = match target {
                    TableTarget::ColorTable => 0,
                    TableTarget::PostConvolution => 1,
                    TableTarget::PostColorMatrix => 2,
                };
                self.transfer.tables[k] = Some(t);
            }
            Instr::BindKernel { target, kernel } => {
                let f = self
                    .kernels
                    .get(kernel)
                    .ok_or_else(|| format!("no kernel named `{kernel}`"))?
                    .value
                    .clone();
                let k = conv_index(*target);
                let separable = matches!(f.taps, crate::ops::convolution::Taps::Separable { .. });
                if separable != (k == 2) {
                    return Err(format!(
                        "kernel `{kernel}` is {}; bind it to {}",
                        if separable {
                            "separable"
                        } else {
                            "not separable"
                        },
                        if separable {
                            "separable_2d"
                        } else {
                            "convolution_1d or convolution_2d"
                        }
                    ));
                }
                if k == 0 && f.height != 1 {
                    return Err(format!(
                        "convolution_1d needs a 1-row kernel; `{kernel}` has {} rows",
                        f.height
                    ));
                }
                self.transfer.filters[k] = Some(f);
            }
            Instr::ConvolutionBorder { mode, color } => {
                // Not clamped: GL keeps CONVOLUTION_BORDER_COLOR as given.
                let color = self.border_color(color)?;
                self.transfer.border_mode = [*mode; 3];
                self.transfer.border_color = [color; 3];
            }
            Instr::ConvolutionParameter {
                target,
                mode,
                color,
            } => {
                let k = conv_index(*target);
                if let Some(c) = color {
                    self.transfer.border_color[k] = self.border_color(c)?;
                }
                if let Some(m) = mode {
                    self.transfer.border_mode[k] = *m;
                }
            }
            Instr::ColorMatrix(m) => {
                let mut v = [[0.0; 4]; 4];
                for r in 0..4 {
                    v[r] = self.eval4(&m[r])?;
                }
                crate::ops::color_matrix::ColorMatrix::prepare(&self.ar, &v)?;
                self.transfer.color_matrix = v;
            }
            Instr::HistogramParams { width, sink } => {
                let w = self.size(width, "histogram width", lim.max_table as u64)? as usize;
                self.transfer.histogram_width = w;
                self.transfer.histogram_sink = *sink;
                self.histogram = Some(Histogram::new(w));
            }
            Instr::MinmaxParams { sink } => {
                self.transfer.minmax_sink = *sink;
                self.minmax = Minmax::default();
            }
            Instr::ResetHistogram => {
                self.histogram = Some(Histogram::new(self.transfer.histogram_width));
            }
            Instr::ResetMinmax => self.minmax = Minmax::default(),
            Instr::PixelTexture {
                texture,
                env,
                filter,
                wrap,
            } => {
                let t = self
                    .textures
                    .get(texture)
                    .ok_or_else(|| format!("no texture named `{texture}`"))?
                    .value
                    .clone();
                // A study's hook may change the arithmetic between instructions, and with it
                // the tables a binding builds: then every binding is made afresh.
                let cache = self.before_step.is_none();
                let same = |b: &&PixelTexture<Ar>| {
                    Arc::ptr_eq(&b.texture, &t)
                        && (b.env, b.filter, b.wrap) == (*env, *filter, *wrap)
                };
                let binding = match self.bindings.iter().find(same).filter(|_| cache) {
                    Some(b) => {
                        self.stats.bindings_reused += 1;
                        b.clone()
                    }
                    None => {
                        self.stats.bindings_made += 1;
                        let b = PixelTexture::new(&self.ar, t, *env, *filter, *wrap);
                        if cache {
                            // The cache's own reference is the last one of a redefined texture.
                            self.bindings.retain(|b| Arc::strong_count(&b.texture) > 1);
                            self.bindings.push(b.clone());
                        }
                        b
                    }
                };
                self.pixel_texture = Some(binding);
            }
            Instr::BlendFunc { src, dst } => {
                if *dst == BlendFactor::SrcAlphaSaturate {
                    return Err(
                        "src_alpha_saturate is a source factor only (GL 1.2.1 table 4.2)".into(),
                    );
                }
                self.blend.src = *src;
                self.blend.dst = *dst;
            }
            Instr::BlendEquation(eq) => self.blend.equation = *eq,
            Instr::BlendColor(c) => self.blend.color = self.eval4(c)?.map(|v| v.clamp(0.0, 1.0)),
            Instr::ColorMask(m) => self.mask = *m,
            Instr::Target(name) => {
                let img = self
                    .images
                    .get_mut(name)
                    .ok_or_else(|| format!("no image named `{name}`"))?;
                img.move_to_slot(&self.ar, Slot::Fb);
                self.target = Some(name.clone());
            }
            Instr::RasterPos { x, y } => {
                self.raster = (self.int(x, "raster x")?, self.int(y, "raster y")?)
            }
            _ => unreachable!("not a state instruction"),
        }
        Ok(())
    }
}

/// The index of a convolution target in [`TransferState`](crate::pipeline::TransferState)'s
/// per-target arrays.
fn conv_index(t: ConvTarget) -> usize {
    match t {
        ConvTarget::Convolution1D => 0,
        ConvTarget::Convolution2D => 1,
        ConvTarget::Separable2D => 2,
    }
}
