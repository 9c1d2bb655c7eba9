//! The CPU backend: runs a compiled [`Transfer`] and the fragment operations with rayon over
//! rows. Every row is computed independently and reductions (histogram, minmax) are exact and
//! commutative, so the output is bit-identical on any number of threads.

use crate::arith::{Arith, Slot};
use crate::image::Image;
use crate::ops::blend::{Blend, masked_store};
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::pixel_texture::{Texture, combine};
use crate::pipeline::Transfer;
use crate::vm::instr::{TexEnv, TexFilter, Wrap};
use rayon::prelude::*;
use std::sync::Arc;

/// The image leaving pixel transfer, and what histogram/minmax saw.
pub struct TransferResult<S> {
    pub image: Image<S>,
    pub histogram: Option<Histogram>,
    pub minmax: Option<Minmax>,
}

/// Runs the transfer stages on a source image in the transfer slot.
pub fn run_transfer<Ar: Arith>(
    ar: &Ar,
    t: &Transfer<Ar>,
    mut img: Image<Ar::S>,
) -> TransferResult<Ar::S> {
    debug_assert_eq!(img.slot, Slot::Transfer);
    let w = img.width.max(1) as usize;
    if !t.before_conv.is_empty() {
        img.data.par_chunks_mut(w).for_each(|row| {
            for px in row {
                for s in &t.before_conv {
                    s.apply(ar, px);
                }
            }
        });
    }
    if let Some(c) = &t.conv {
        img = c.filter.apply(ar, &img, c.mode, c.border);
    }
    let w = img.width.max(1) as usize;
    let tail = !t.after_conv.is_empty() || t.final_clamp;
    let (histogram, minmax) = if t.histogram.is_some() || t.minmax {
        let (h, m) = img
            .data
            .par_chunks_mut(w)
            .map(|row| {
                let mut h = t.histogram.map(Histogram::new);
                let mut m = Minmax::default();
                for px in row {
                    for s in &t.after_conv {
                        s.apply(ar, px);
                    }
                    if let Some(h) = &mut h {
                        h.add(ar, px);
                    }
                    if t.minmax {
                        m.add(ar, px);
                    }
                    if t.final_clamp {
                        px.iter_mut().for_each(|c| *c = ar.clamp_unit(*c));
                    }
                }
                (h, m)
            })
            .reduce(
                || (t.histogram.map(Histogram::new), Minmax::default()),
                |(mut ha, mut ma), (hb, mb)| {
                    if let (Some(a), Some(b)) = (&mut ha, &hb) {
                        a.merge(b);
                    }
                    ma.merge(&mb);
                    (ha, ma)
                },
            );
        (h, t.minmax.then_some(m))
    } else {
        if tail {
            img.data.par_chunks_mut(w).for_each(|row| {
                for px in row {
                    for s in &t.after_conv {
                        s.apply(ar, px);
                    }
                    if t.final_clamp {
                        px.iter_mut().for_each(|c| *c = ar.clamp_unit(*c));
                    }
                }
            });
        }
        (None, None)
    };
    TransferResult {
        image: img,
        histogram,
        minmax,
    }
}

/// The pixel-texture state of a draw.
#[derive(Debug)]
pub struct PixelTexture<Ar: Arith> {
    pub texture: Arc<Texture<Ar>>,
    pub env: TexEnv,
    pub filter: TexFilter,
    pub wrap: Wrap,
}

impl<Ar: Arith> Clone for PixelTexture<Ar> {
    fn clone(&self) -> Self {
        PixelTexture {
            texture: self.texture.clone(),
            env: self.env,
            filter: self.filter,
            wrap: self.wrap,
        }
    }
}

/// The per-fragment operations of a draw, in GL order.
#[derive(Debug)]
pub struct Fragment<Ar: Arith> {
    pub pixel_texture: Option<PixelTexture<Ar>>,
    pub blend: Option<Blend<Ar>>,
    pub mask: [bool; 4],
}

impl<Ar: Arith> Fragment<Ar> {
    pub fn stage_names(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(p) = &self.pixel_texture {
            v.push(format!(
                "pixel_texture ({}d {:?} {:?} {:?})",
                p.texture.dims, p.env, p.filter, p.wrap
            ));
        }
        if let Some(b) = &self.blend {
            v.push(format!(
                "blend ({:?} {:?} {:?})",
                b.state.equation, b.state.src, b.state.dst
            ));
        }
        if self.mask != [true; 4] {
            v.push(format!("color_mask {:?}", self.mask));
        }
        v
    }
}

/// Rasterises `src` (transfer slot) with its pixel (0,0) at `(x0, y0)` of the framebuffer,
/// clipping fragments that fall outside, through the fragment operations.
pub fn rasterize<Ar: Arith>(
    ar: &Ar,
    frag: &Fragment<Ar>,
    src: &Image<Ar::S>,
    x0: i64,
    y0: i64,
    fb: &mut Image<Ar::S>,
) {
    debug_assert_eq!(fb.slot, Slot::Fb);
    let (fw, fh) = (fb.width as i64, fb.height as i64);
    let (sw, sh) = (src.width as i64, src.height as i64);
    let (xa, xb) = (x0.max(0), (x0 + sw).min(fw));
    let (ya, yb) = (y0.max(0), (y0 + sh).min(fh));
    if xa >= xb || ya >= yb {
        return;
    }
    let fwu = fb.width as usize;
    let rows = &mut fb.data[ya as usize * fwu..yb as usize * fwu];
    rows.par_chunks_mut(fwu).enumerate().for_each(|(r, row)| {
        let sy = ya + r as i64 - y0;
        for x in xa..xb {
            let mut px = src.at((x - x0) as u32, sy as u32);
            if let Some(pt) = &frag.pixel_texture {
                let t = pt.texture.sample(ar, &px, pt.filter, pt.wrap);
                px = combine(ar, pt.env, pt.texture.format, px, t);
            }
            let s = px.map(|c| ar.convert(c, Slot::Transfer, Slot::Fb));
            let d = &mut row[x as usize];
            let out = match &frag.blend {
                Some(b) => b.apply(ar, &s, d),
                None => s,
            };
            masked_store(d, out, frag.mask);
        }
    });
}
