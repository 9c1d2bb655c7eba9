//! Pixel passes: `draw`, `copy`, `read` and `read_texture`, and the pixel transfer and
//! fragment operations they send pixels through (with their `--explain` records). Point draws
//! that can be held back go through `vm/batch.rs`.

use crate::arith::{Arith, Slot};
use crate::image::Image;
use crate::ops::blend::Blend;
use crate::pipeline::draw::Fragment;
use crate::pipeline::{Purpose, Transfer};
use crate::precision::Limits;
use crate::vm::instr::*;
use crate::vm::machine::{ExplainKind, Machine};

impl<Ar: Arith> Machine<Ar> {
    /// A pixel pass: an instruction that draws, copies or reads pixels.
    pub(super) fn step_pass(
        &mut self,
        index: usize,
        instr: &Instr,
        lim: Limits,
    ) -> Result<(), String> {
        match instr {
            Instr::Draw { image } => {
                self.stats.draws += 1;
                let target = self.target_name()?;
                if self.draw_fused(index, image, &target)? {
                    return Ok(());
                }
                self.flush_draws()?;
                let src = self.image(image)?;
                let (fw, fh) = {
                    let fb = self.image(&target)?;
                    (fb.width as i64, fb.height as i64)
                };
                // Pixels that will be clipped need no transfer when nothing before the
                // rasteriser can see them: no convolution (neighbours), no histogram or minmax
                // (which count every pixel, clipped or not).
                let st = &self.transfer;
                let observed =
                    st.histogram || st.minmax || st.filter_enabled[1] || st.filter_enabled[2];
                let (rx, ry) = self.raster;
                let (xa, ya) = (rx.max(0), ry.max(0));
                let (xb, yb) = (
                    (rx + src.width as i64).min(fw),
                    (ry + src.height as i64).min(fh),
                );
                let src = if observed
                    || (xa == rx
                        && ya == ry
                        && xb - rx == src.width as i64
                        && yb - ry == src.height as i64)
                {
                    src.to_slot(&self.ar, Slot::Transfer)
                } else if xa >= xb || ya >= yb {
                    self.note_culled(index, image);
                    return Ok(());
                } else {
                    crop(
                        src,
                        (xa - rx) as u32,
                        (ya - ry) as u32,
                        (xb - xa) as u32,
                        (yb - ya) as u32,
                    )
                    .into_slot(&self.ar, Slot::Transfer)
                };
                let (ox, oy) = if observed {
                    (0, 0)
                } else {
                    (xa.max(rx) - rx, ya.max(ry) - ry)
                };
                if let Some(out) = self.transfer(index, src, Purpose::Draw)? {
                    let saved = self.raster;
                    self.raster = (rx + ox, ry + oy);
                    let r = self.fragments(index, &target, &out);
                    self.raster = saved;
                    r?;
                }
            }
            Instr::Copy {
                x,
                y,
                width,
                height,
            } => {
                let target = self.target_name()?;
                let (x, y) = (self.int(x, "copy x")?, self.int(y, "copy y")?);
                let (w, h) = (
                    self.int(width, "copy width")?,
                    self.int(height, "copy height")?,
                );
                if w < 0 || h < 0 {
                    return Err(format!("copy size {w}×{h} is negative"));
                }
                self.stats.copies += 1;
                let fb = self.image(&target)?;
                // The source region is clipped to the framebuffer; pixels that survive keep their
                // offset from the raster position (docs/pipeline.md).
                let (xa, ya) = (x.max(0), y.max(0));
                let (xb, yb) = ((x + w).min(fb.width as i64), (y + h).min(fb.height as i64));
                if xa >= xb || ya >= yb {
                    self.note(index, || {
                        "copy: source region is outside the framebuffer; nothing drawn".into()
                    });
                    return Ok(());
                }
                let region = crop(fb, xa as u32, ya as u32, (xb - xa) as u32, (yb - ya) as u32);
                let saved_raster = self.raster;
                let t = Transfer::compile(&self.ar, &self.transfer, Purpose::Copy)?;
                if self.executor.fuses_point_draws() && t.is_point_only() {
                    // Per-pixel stages only: the copied region (read before anything is
                    // written) goes through transfer and fragments in one fused pass.
                    self.note_transfer(index, &t, Purpose::Copy);
                    self.stats.pixels_transferred += region.len() as u64;
                    self.raster = (saved_raster.0 + (xa - x), saved_raster.1 + (ya - y));
                    let frag = self.fragment_state(index);
                    let (rx, ry) = self.raster;
                    self.raster = saved_raster;
                    let frag = frag?;
                    let fb = self
                        .images
                        .get_mut(&target)
                        .ok_or_else(|| format!("no image named `{target}`"))?;
                    let skipped = self
                        .executor
                        .draw_point(&self.ar, &t, &frag, &region, rx, ry, fb)?;
                    self.stats.skipped_fragments += skipped as u64;
                    return Ok(());
                }
                let region = region.into_slot(&self.ar, Slot::Transfer);
                if let Some(out) = self.transfer(index, region, Purpose::Copy)? {
                    self.raster = (saved_raster.0 + (xa - x), saved_raster.1 + (ya - y));
                    let r = self.fragments(index, &target, &out);
                    self.raster = saved_raster;
                    r?;
                }
            }
            Instr::Read {
                x,
                y,
                width,
                height,
                into,
            } => {
                let target = self.target_name()?;
                let (x, y) = (self.int(x, "read x")?, self.int(y, "read y")?);
                let w = self.size(width, "read width", lim.max_side as u64)?;
                let h = self.size(height, "read height", lim.max_side as u64)?;
                let held =
                    self.held_bytes() - self.images.get(into).map_or(0, |i| self.image_bytes(i));
                // The crop and its transferred copy.
                lim.reserve(
                    &format!("read into {into}"),
                    held,
                    2 * w as u64 * h as u64 * self.pixel_bytes(),
                )?;
                let fb = self.image(&target)?;
                if x < 0
                    || y < 0
                    || x + w as i64 > fb.width as i64
                    || y + h as i64 > fb.height as i64
                {
                    return Err(format!(
                        "read region {w}×{h} at ({x},{y}) is outside the {}×{} framebuffer `{target}`",
                        fb.width, fb.height
                    ));
                }
                let region = crop(fb, x as u32, y as u32, w, h).into_slot(&self.ar, Slot::Transfer);
                if let Some(img) = self.transfer(index, region, Purpose::Read)? {
                    self.images.insert(into.clone(), img);
                }
            }
            Instr::ReadTexture { texture, into } => {
                let t = self
                    .textures
                    .get(texture)
                    .ok_or_else(|| format!("no texture named `{texture}`"))?
                    .value
                    .clone();
                let (w, h) = (t.size[0], t.size[1] * t.size[2]);
                if w > lim.max_side || h > lim.max_side || w as u64 * h as u64 > lim.max_pixels {
                    return Err(format!(
                        "texture `{texture}` reads back as a {w}×{h} image, over the profile's image limits (side {}, {} pixels)",
                        lim.max_side, lim.max_pixels
                    ));
                }
                let (zero, one) = (self.ar.store(0.0, Slot::Texel), self.ar.one(Slot::Texel));
                let data = t
                    .texels
                    .iter()
                    .map(|&e| crate::ops::pixel_texture::returned(t.format, e, zero, one))
                    .collect();
                self.note(index, || {
                    format!("image {into}: {w}×{h}, the texels of texture {texture}")
                });
                self.images.insert(
                    into.clone(),
                    Image {
                        width: w,
                        height: h,
                        slot: Slot::Texel,
                        data,
                    },
                );
            }
            _ => unreachable!("not a pixel pass"),
        }
        Ok(())
    }

    /// The `--explain` record of a transfer: the stages that run and those dropped.
    pub(in crate::vm) fn note_transfer(
        &mut self,
        index: usize,
        t: &Transfer<Ar>,
        purpose: Purpose,
    ) {
        let dropped = self
            .explain
            .is_some()
            .then(|| Transfer::dropped(&self.ar, &self.transfer, purpose));
        self.note_kind(index, ExplainKind::Transfer, || {
            let names = t.stage_names();
            let ran = if names.is_empty() {
                "transfer: no stage enabled (pixels pass unchanged)".into()
            } else {
                format!("transfer: {}", names.join(" → "))
            };
            match dropped.filter(|d| !d.is_empty()) {
                Some(d) => format!("{ran}; dropped: {}", crate::pipeline::describe_dropped(&d)),
                None => ran,
            }
        });
    }

    /// Runs pixel transfer; records histogram/minmax; `None` when a sink swallowed the pixels.
    pub(super) fn transfer(
        &mut self,
        index: usize,
        src: Image<Ar::S>,
        purpose: Purpose,
    ) -> Result<Option<Image<Ar::S>>, String> {
        let t = Transfer::compile(&self.ar, &self.transfer, purpose)?;
        self.note_transfer(index, &t, purpose);
        self.stats.pixels_transferred += src.len() as u64;
        let r = self.executor.transfer(&self.ar, &t, src)?;
        if let Some(h) = r.histogram {
            match &mut self.histogram {
                Some(acc) if acc.width == h.width => acc.merge(&h),
                slot => *slot = Some(h),
            }
        }
        if let Some(m) = r.minmax {
            self.minmax.merge(&m);
        }
        Ok(if t.sink { None } else { Some(r.image) })
    }

    /// The fragment operations the current state enables, noted for `--explain`.
    pub(in crate::vm) fn fragment_state(&mut self, index: usize) -> Result<Fragment<Ar>, String> {
        let frag = Fragment {
            pixel_texture: if self.pixel_texture_enabled {
                Some(
                    self.pixel_texture
                        .clone()
                        .ok_or("pixel_texture is enabled but no texture is bound")?,
                )
            } else {
                None
            },
            blend: self
                .blend_enabled
                .then(|| Blend::prepare(&self.ar, &self.blend)),
            mask: self.mask,
        };
        self.note_fragments(index, &frag);
        Ok(frag)
    }

    /// The `--explain` record of a draw's fragment operations.
    pub(in crate::vm) fn note_fragments(&mut self, index: usize, frag: &Fragment<Ar>) {
        let (x0, y0) = self.raster;
        self.note_kind(index, ExplainKind::Fragments, || {
            let n = frag.stage_names();
            format!(
                "fragments at ({x0}, {y0}): {}",
                if n.is_empty() {
                    "store".into()
                } else {
                    n.join(" → ")
                }
            )
        });
    }

    pub(super) fn fragments(
        &mut self,
        index: usize,
        target: &str,
        img: &Image<Ar::S>,
    ) -> Result<(), String> {
        let frag = self.fragment_state(index)?;
        let (x0, y0) = self.raster;
        let fb = self
            .images
            .get_mut(target)
            .ok_or_else(|| format!("no image named `{target}`"))?;
        self.executor.rasterize(&self.ar, &frag, img, x0, y0, fb)
    }
}

fn crop<S: Copy + Default>(img: &Image<S>, x: u32, y: u32, w: u32, h: u32) -> Image<S> {
    let mut data = Vec::with_capacity((w * h) as usize);
    for r in y..y + h {
        data.extend_from_slice(&img.row(r)[x as usize..(x + w) as usize]);
    }
    Image {
        width: w,
        height: h,
        slot: img.slot,
        data,
    }
}
