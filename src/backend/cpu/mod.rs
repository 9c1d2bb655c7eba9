//! The CPU backend: runs a compiled [`Transfer`] and the fragment operations with rayon over
//! rows. Every row is computed independently and reductions (histogram, minmax) are exact and
//! commutative, so the output is bit-identical on any number of threads.

use crate::arith::{Arith, Slot};
use crate::backend::cull::{
    BLOCK, Candidates, CodeIndex, NoopTest, PixelCodes, SourceTiles, TILE_H, TILE_W, index_shift,
};
use crate::image::Image;
use crate::ops::accum::{AccumBuffer, AccumStep};
use crate::ops::blend::masked_store_span;
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::pixel_texture::{CodeTable, combine_span};
use crate::pipeline::draw::{BatchOp, BatchOpKind, Fragment, PointDraw, TransferResult, clip};
use crate::pipeline::{PlaneCache, PointLut, PointStage, Transfer};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

mod bands;
use bands::*;

#[cfg(test)]
pub(crate) mod tests;

/// The last [`CodeIndex`] a batch of point draws built, kept for the next batch that draws the
/// same source by the same components: a gather whose passes are flushed into the accumulation
/// buffer every few passes (Stage 6 of `caustics.pipe` in fixed point) draws one unchanged
/// source in hundreds of short batches, and sorting it once per batch would cost more than
/// its draws. A hit needs the source's samples to be equal to the cached copy's, so a changed
/// image is never served a stale index.
#[derive(Default)]
pub struct IndexCache(Mutex<Option<Box<dyn std::any::Any + Send>>>);

impl std::fmt::Debug for IndexCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("IndexCache")
    }
}

impl Clone for IndexCache {
    /// A clone starts empty (the cache is a speed-up, never state).
    fn clone(&self) -> Self {
        IndexCache::default()
    }
}

/// What [`IndexCache`] holds: the index and what it was built from.
struct CachedIndex<S> {
    key: (Slot, u32, u32, usize, [usize; 2]),
    data: Vec<[S; 4]>,
    index: Arc<CodeIndex<S>>,
}

impl IndexCache {
    /// The index of `src` by `comps`: the cached one when `src` holds the samples it was built
    /// from, else a new one (which replaces it).
    fn get_or_build<Ar: Arith>(
        &self,
        ar: &Ar,
        src: &Image<Ar::S>,
        comps: [usize; 2],
    ) -> Option<Arc<CodeIndex<Ar::S>>> {
        let codes = ar.slot_codes(src.slot)?;
        let key = (src.slot, src.width, src.height, codes, comps);
        let mut slot = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(c) = slot
            .as_ref()
            .and_then(|b| b.downcast_ref::<CachedIndex<Ar::S>>())
            && c.key == key
            && c.data == src.data
        {
            return Some(c.index.clone());
        }
        let index = Arc::new(CodeIndex::build(ar, src, comps)?);
        *slot = Some(Box::new(CachedIndex {
            key,
            data: src.data.clone(),
            index: index.clone(),
        }));
        Some(index)
    }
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
        // Stage by stage over a row: each pixel still meets the stages in order.
        img.data.par_chunks_mut(w).for_each(|row| {
            for s in &t.before_conv {
                s.apply_span(ar, row);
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
                for s in &t.after_conv {
                    s.apply_span(ar, row);
                }
                for px in row {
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
                for s in &t.after_conv {
                    s.apply_span(ar, row);
                }
                if t.final_clamp {
                    for px in row.iter_mut() {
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

/// The fragment stages over a span, as the CPU runs them.
impl<Ar: Arith> Fragment<Ar> {
    /// A span of fragments (transfer slot) through pixel texture (looked up in `tex_codes`
    /// when the binding has a code table), conversion to the framebuffer format (`to_fb`:
    /// false when that conversion is the identity), blending and the colour mask into the
    /// framebuffer span `d`. One stage at a time over the span, so each stage's choice of
    /// formula is made once per span, not once per pixel.
    /// `scratch` holds the texels (at least `px.len()` of them; its contents do not matter).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn shade_span(
        &self,
        ar: &Ar,
        px: &mut [[Ar::S; 4]],
        scratch: &mut [[Ar::S; 4]],
        wanted: [bool; 4],
        tex_codes: Option<&CodeTable<Ar>>,
        to_fb: bool,
        d: &mut [[Ar::S; 4]],
    ) {
        if let Some(pt) = &self.pixel_texture {
            let texels = &mut scratch[..px.len()];
            match tex_codes {
                Some(table) => table.lookup_span(ar, px, texels, wanted),
                None => {
                    for (t, p) in texels.iter_mut().zip(px.iter()) {
                        *t = pt.sample(ar, p, wanted);
                    }
                }
            }
            combine_span(ar, pt.env, pt.texture.format, px, texels, wanted);
        }
        if to_fb {
            for p in px.iter_mut() {
                *p = p.map(|c| ar.convert(c, Slot::Transfer, Slot::Fb));
            }
        }
        match &self.blend {
            Some(b) => b.apply_span(ar, px, d, self.mask),
            None => masked_store_span(d, px, self.mask),
        }
    }
}

/// The fewest pixels worth a parallel task: below this, handing rows to rayon's threads (and
/// waking them) costs more than the rows themselves.
const MIN_TASK: usize = 4096;

/// Pixels per span of the span-at-a-time loops: small enough to stay in L1 (64 × 16 bytes).
const SPAN: usize = 64;

/// Rasterises `src` (transfer slot) with its pixel (0,0) at `(x0, y0)` of the framebuffer,
/// clipping fragments that fall outside, through the fragment operations: a point draw with no
/// transfer stage.
pub fn rasterize<Ar: Arith>(
    ar: &Ar,
    frag: &Fragment<Ar>,
    src: &Image<Ar::S>,
    x0: i64,
    y0: i64,
    fb: &mut Image<Ar::S>,
) {
    debug_assert_eq!(src.slot, Slot::Transfer);
    draw_point(ar, &Transfer::none(), frag, src, x0, y0, fb);
}

/// A draw whose pixel transfer has only per-pixel stages (no convolution, histogram or
/// minmax): transfer and fragment operations fused into one pass over the pixels that survive
/// clipping, reading the source where it lies. Every pixel goes through exactly the stages, in
/// the order and with the roundings, of [`run_transfer`] followed by [`rasterize`] — pixels are
/// independent, so fusing changes no value — without copying the source or allocating.
/// Returns the number of fragments skipped because they could not change the framebuffer.
pub fn draw_point<Ar: Arith>(
    ar: &Ar,
    t: &Transfer<Ar>,
    frag: &Fragment<Ar>,
    src: &Image<Ar::S>,
    x0: i64,
    y0: i64,
    fb: &mut Image<Ar::S>,
) -> usize {
    draw_point_with(ar, t, frag, src, x0, y0, fb, Shortcuts::default())
}

/// When [`draw_point`] uses the per-code tables of integer profiles ([`PointLut`] for the
/// transfer, [`CodeTable`] for the pixel texture). Every choice gives the same output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tables {
    /// A transfer table when the draw has at least as many pixels as the table entries; the
    /// texture's once the binding has drawn as many pixels as its table has entries.
    WhenTheyPay,
    /// Whenever the profile has them, and the no-op test of [`Shortcuts::skip`] whatever it
    /// costs (tests).
    Always,
    /// Never: the stage formulas for every pixel (tests).
    Never,
}

/// The shortcuts a point draw may take. Every choice gives the same pixels (tested); they
/// differ only in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shortcuts {
    pub tables: Tables,
    /// Which fragments that cannot change the framebuffer are skipped
    /// ([`crate::backend::cull`]).
    pub skip: Skip,
}

impl Default for Shortcuts {
    fn default() -> Self {
        Shortcuts {
            tables: Tables::WhenTheyPay,
            skip: Skip::Indexed,
        }
    }
}

/// How far a point draw goes in skipping no-op fragments ([`crate::backend::cull`]). Every
/// level gives the same pixels; the levels exist so that tests can check each one alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Skip {
    /// Compute every fragment.
    Off,
    /// Skip the source tiles that hold only no-op fragments.
    Tiles,
    /// And, inside the tiles that are drawn, each no-op fragment: the test is one table load
    /// per source component a reason reads (four loads and no branch in `gl8`), against a
    /// fragment's transfer, texture filter and blend.
    TilesAndPixels,
    /// And a draw whose fragments can change the framebuffer only for few codes of its
    /// source's components ([`INDEXED_SHARE`]) tests only the pixels with those codes, found
    /// through a [`CodeIndex`] of the source, instead of its tiles.
    Indexed,
}

impl Skip {
    /// Whether the pixels of live tiles are tested one by one.
    fn tests_pixels(self) -> bool {
        matches!(self, Skip::TilesAndPixels | Skip::Indexed)
    }
}

/// A draw finds its live fragments through a [`CodeIndex`] when the live bins of the index's
/// two components cover at most this share of the bin pairs (were the source's codes spread
/// evenly, the share of its pixels tested). A gather pass of `caustics.pipe` at 256² tests
/// about 1.4 % of its source's pixels (0.31 M over 340 passes of 65,536).
const INDEXED_SHARE: f64 = 1.0 / 8.0;

/// [`draw_point`] with the shortcuts made explicit.
#[allow(clippy::too_many_arguments)]
pub fn draw_point_with<Ar: Arith>(
    ar: &Ar,
    t: &Transfer<Ar>,
    frag: &Fragment<Ar>,
    src: &Image<Ar::S>,
    x0: i64,
    y0: i64,
    fb: &mut Image<Ar::S>,
    shortcuts: Shortcuts,
) -> usize {
    draw_points_with(
        ar,
        &[PointDraw {
            t,
            frag,
            src,
            x0,
            y0,
        }],
        fb,
        shortcuts,
    )
}

/// A sequence of point draws into one framebuffer, none of which reads it: the same pixels as
/// [`draw_point`] for each draw in turn. Each framebuffer pixel is written by the draws in
/// their order (a draw's pixel depends only on its own source pixel and on the framebuffer
/// pixel it writes), so the draws may run band by band instead of one whole draw after
/// another: a band of framebuffer rows gets every draw while it is in cache, and one parallel
/// split serves the whole sequence instead of one per draw (the hand-written gather of
/// `crate::handwritten` has the same loop order). Returns the number of fragments skipped
/// because they could not change the framebuffer.
pub fn draw_points<Ar: Arith>(ar: &Ar, draws: &[PointDraw<Ar>], fb: &mut Image<Ar::S>) -> usize {
    draw_points_with(ar, draws, fb, Shortcuts::default())
}

/// [`draw_points`] with the shortcuts made explicit.
pub fn draw_points_with<Ar: Arith>(
    ar: &Ar,
    draws: &[PointDraw<Ar>],
    fb: &mut Image<Ar::S>,
    shortcuts: Shortcuts,
) -> usize {
    draw_points_in_bands(ar, draws, &[], fb, None, shortcuts, Banding::Auto, None)
        .expect("no accumulation operations")
}

/// [`draw_points_with`] with pixel-local operations (glAccum, glClear) among the draws, each
/// run on every band of rows in its place, and code indexes taken from `cache` where it can
/// (the same pixels; [`IndexCache`]). A gather flushed into the accumulation buffer every few
/// passes is then one batch, each band in cache through all of it, instead of hundreds of
/// short batches with a full-image ACCUM and CLEAR between them.
pub fn draw_points_and_ops<Ar: Arith>(
    ar: &Ar,
    draws: &[PointDraw<Ar>],
    ops: &[BatchOp<Ar::S>],
    fb: &mut Image<Ar::S>,
    acc: Option<&mut AccumBuffer<Ar::A>>,
    shortcuts: Shortcuts,
    cache: &IndexCache,
) -> Result<usize, String> {
    draw_points_in_bands(
        ar,
        draws,
        ops,
        fb,
        acc,
        shortcuts,
        Banding::Auto,
        Some(cache),
    )
}
