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

/// How [`draw_points_in_bands`] splits the framebuffer rows into bands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
enum Banding {
    /// Bands of at least [`MIN_TASK`] pixels, and few enough that visiting every draw once
    /// per band costs little next to the fragments computed ([`BAND_VISIT`]).
    Auto,
    /// Bands of this many pixels or more (tests split tiny images into many bands).
    AtLeast(usize),
}

/// About what a draw's visit of a band costs, in fragments computed: a batch gets at most
/// one band per this many of its fragments per draw (and at least one per thread).
const BAND_VISIT: usize = 256;

/// [`draw_points_with`] in bands chosen by `banding`, run in parallel.
#[allow(clippy::too_many_arguments)]
fn draw_points_in_bands<Ar: Arith>(
    ar: &Ar,
    draws: &[PointDraw<Ar>],
    ops: &[BatchOp<Ar::S>],
    fb: &mut Image<Ar::S>,
    acc: Option<&mut AccumBuffer<Ar::A>>,
    shortcuts: Shortcuts,
    banding: Banding,
    cache: Option<&IndexCache>,
) -> Result<usize, String> {
    debug_assert_eq!(fb.slot, Slot::Fb);
    let (fw, fh) = (fb.width as i64, fb.height as i64);
    // The operations between the draws, made ready once for every band.
    let steps: Vec<Option<AccumStep<Ar>>> = ops
        .iter()
        .map(|o| match o.kind {
            BatchOpKind::Accum { op, value, .. } => {
                AccumStep::new(ar, op, value, fb.data.len() * 4).map(Some)
            }
            BatchOpKind::Clear { .. } => Ok(None),
        })
        .collect::<Result<_, _>>()?;
    if steps.iter().any(Option::is_some)
        && acc
            .as_ref()
            .is_none_or(|a| (a.width, a.height) != (fb.width, fb.height))
    {
        return Err("an accumulation operation in a batch needs the framebuffer's buffer".into());
    }
    // Consecutive draws of one state and source format share their tables (a gather pass's
    // four draws; each pass has its own scale and bias): groups found in order, their tables
    // built in parallel.
    let same_state = |a: &PointDraw<Ar>, b: &PointDraw<Ar>| {
        std::ptr::eq(a.t, b.t) && std::ptr::eq(a.frag, b.frag) && a.src.slot == b.src.slot
    };
    let mut groups: Vec<(usize, usize)> = Vec::new(); // (first draw, pixels after clipping)
    let mut group_of = Vec::with_capacity(draws.len());
    for (i, d) in draws.iter().enumerate() {
        let pixels = clip(d.x0, d.y0, d.src.width as i64, d.src.height as i64, fw, fh)
            .map_or(0, |(xa, xb, ya, yb)| ((xb - xa) * (yb - ya)) as usize);
        match groups.last_mut() {
            Some((first, n)) if same_state(&draws[*first], d) => *n += pixels,
            _ => groups.push((i, pixels)),
        }
        group_of.push(groups.len() - 1);
    }
    let planes = PlaneCache::default();
    let setups: Vec<DrawSetup<Ar>> = groups
        .par_iter()
        .map(|&(first, pixels)| {
            let d = &draws[first];
            DrawSetup::new(ar, d.t, d.frag, d.src.slot, pixels, shortcuts, &planes)
        })
        .collect();
    // Each prepared draw with its place in the batch (draws clipped away have none).
    let (order, prepared): (Vec<usize>, Vec<PreparedDraw<Ar>>) = draws
        .iter()
        .zip(&group_of)
        .enumerate()
        .filter_map(|(i, (d, &g))| Some((i, PreparedDraw::new(d, fw, fh, g, &setups[g])?)))
        .unzip();
    // Operations cover the whole framebuffer; draws only their rows.
    let (ya, yb) = if !ops.is_empty() {
        (0, fh)
    } else {
        match (
            prepared.iter().map(|p| p.ya).min(),
            prepared.iter().map(|p| p.yb).max(),
        ) {
            (Some(ya), Some(yb)) => (ya, yb),
            _ => return Ok(0),
        }
    };
    // How the draws with a no-op test find their live fragments: per source, a code index for
    // the groups whose live codes are few and the tile ranges for the rest, made once for the
    // batch; the candidates of each indexed (group, source) once too.
    let mut sources: Vec<SourceCull<Ar>> = Vec::new();
    for p in prepared.iter().filter(|p| p.setup.noop.is_some()) {
        let k = match sources.iter().position(|s| std::ptr::eq(s.src, p.src)) {
            Some(k) => k,
            None => {
                sources.push(SourceCull::new(p.src));
                sources.len() - 1
            }
        };
        if !sources[k].groups.contains(&p.group) {
            sources[k].groups.push(p.group);
        }
    }
    sources
        .par_iter_mut()
        .for_each(|s| s.prepare(ar, &setups, shortcuts, cache));
    // The indexed (source, group) pairs, as (source, entry of its `indexed`).
    let pairs: Vec<(usize, usize)> = sources
        .iter()
        .enumerate()
        .flat_map(|(k, s)| (0..s.indexed.len()).map(move |j| (k, j)))
        .collect();
    let candidates: Vec<Candidates<Ar::S>> = pairs
        .par_iter()
        .map(|&(k, j)| sources[k].candidates(j))
        .collect();
    let pair_of: HashMap<(usize, usize), usize> = pairs
        .iter()
        .enumerate()
        .map(|(i, &(k, j))| ((k, sources[k].indexed[j].0), i))
        .collect();
    // Which tiles of each draw may change the framebuffer, decided once per draw, or its
    // live pixels.
    let live: Vec<DrawCull<Ar::S>> = prepared
        .par_iter()
        .map(|p| {
            let Some(test) = p.setup.noop.as_ref() else {
                return DrawCull::Every;
            };
            let Some(k) = sources.iter().position(|s| std::ptr::eq(s.src, p.src)) else {
                return DrawCull::Every;
            };
            if let Some(&i) = pair_of.get(&(k, p.group)) {
                return DrawCull::Pixels(&candidates[i]);
            }
            match &sources[k].tiles {
                Some(tiles) => DrawCull::Tiles(p.live_tiles(test, tiles)),
                None => DrawCull::Every,
            }
        })
        .collect();
    let fwu = fb.width as usize;
    let pixels: usize = prepared.iter().map(|p| p.pixels()).sum();
    let rows = &mut fb.data[ya as usize * fwu..yb as usize * fwu];
    // Bands of whole rows, at least `min_band` framebuffer pixels each: a parallel task, and a
    // stretch over which each draw's tables stay loaded. Bands are independent, so the split
    // changes no output.
    let min_band = match banding {
        Banding::Auto => MIN_TASK,
        Banding::AtLeast(n) => n,
    };
    let mut band = min_band.div_ceil(fwu.max(1)).max(1) * fwu;
    if banding == Banding::Auto {
        // Each band visits every draw: with many sparse draws (a gather's passes), few
        // bands, so that the visits cost little next to the fragments computed.
        let work: usize = prepared
            .iter()
            .zip(&live)
            .map(|(p, l)| match l {
                DrawCull::Pixels(c) => c.len() * p.pixels() / (p.src.data.len()).max(1),
                _ => p.pixels(),
            })
            .sum();
        let bands = (work / (BAND_VISIT * prepared.len().max(1))).max(rayon::current_num_threads());
        band = band.max((rows.len() / fwu).div_ceil(bands) * fwu);
    }
    // The operations placed before draw `at` (all of them, at the end, with `at` = the
    // number of draws) run on a band's rows.
    let run_ops =
        |from: &mut usize, at: usize, block: &mut [[Ar::S; 4]], acc_block: &mut [[Ar::A; 4]]| {
            while *from < ops.len() && ops[*from].at <= at {
                match (ops[*from].kind, &steps[*from]) {
                    (BatchOpKind::Accum { mask, .. }, Some(step)) => {
                        step.run(ar, acc_block, block, mask)
                    }
                    (BatchOpKind::Clear { color, mask }, _) => {
                        for px in block.iter_mut() {
                            crate::ops::blend::masked_store(px, color, mask);
                        }
                    }
                    (BatchOpKind::Accum { .. }, None) => unreachable!("accum steps are made above"),
                }
                *from += 1;
            }
        };
    let run_band = |k: usize, block: &mut [[Ar::S; 4]], acc_block: &mut [[Ar::A; 4]]| -> usize {
        let y_first = ya + (k * band / fwu) as i64;
        let mut scratch = Scratch::new();
        let mut skipped = 0;
        let mut next_op = 0;
        for ((p, live), &at) in prepared.iter().zip(&live).zip(&order) {
            run_ops(&mut next_op, at, block, acc_block);
            if let DrawCull::Pixels(candidates) = live {
                skipped += p.live_pixels(ar, y_first, block, fwu, candidates, &mut scratch);
                continue;
            }
            let tiles = match live {
                DrawCull::Tiles(t) => Some(t),
                _ => None,
            };
            for (j, row) in block.chunks_mut(fwu).enumerate() {
                skipped += p.row(ar, y_first + j as i64, row, tiles, &mut scratch);
            }
        }
        run_ops(&mut next_op, draws.len(), block, acc_block);
        skipped
    };
    let serial = (pixels <= min_band && ops.is_empty()) || rows.len() <= band;
    let acc_rows = acc.map(|a| &mut a.data[ya as usize * fwu..yb as usize * fwu]);
    Ok(match (acc_rows, serial) {
        (Some(acc_rows), true) => rows
            .chunks_mut(band)
            .zip(acc_rows.chunks_mut(band))
            .enumerate()
            .map(|(k, (b, a))| run_band(k, b, a))
            .sum(),
        (Some(acc_rows), false) => rows
            .par_chunks_mut(band)
            .zip(acc_rows.par_chunks_mut(band))
            .enumerate()
            .map(|(k, (b, a))| run_band(k, b, a))
            .sum(),
        (None, true) => rows
            .chunks_mut(band)
            .enumerate()
            .map(|(k, b)| run_band(k, b, &mut []))
            .sum(),
        (None, false) => rows
            .par_chunks_mut(band)
            .enumerate()
            .map(|(k, b)| run_band(k, b, &mut []))
            .sum(),
    })
}

/// The span buffers of a draw's rows, made once per task rather than once per row or span
/// (zeroing them was a measurable share of a small draw).
struct Scratch<S> {
    px: [[S; 4]; SPAN],
    texels: [[S; 4]; SPAN],
    /// The scattered fragments of [`PreparedDraw::live_pixels`], gathered into a span: their
    /// source pixels, framebuffer pixels and where those go back.
    gathered: Box<Gathered<S>>,
}

struct Gathered<S> {
    src: [[S; 4]; SPAN],
    dst: [[S; 4]; SPAN],
    at: [usize; SPAN],
}

impl<S: Copy + Default> Scratch<S> {
    fn new() -> Self {
        Scratch {
            px: [[S::default(); 4]; SPAN],
            texels: [[S::default(); 4]; SPAN],
            gathered: Box::new(Gathered {
                src: [[S::default(); 4]; SPAN],
                dst: [[S::default(); 4]; SPAN],
                at: [0; SPAN],
            }),
        }
    }
}

/// How a draw of a batch finds the fragments that may change the framebuffer.
enum DrawCull<'t, S> {
    /// Every fragment is computed (no no-op test).
    Every,
    /// The runs of live source tiles (and inside them, with [`Skip::tests_pixels`], the live
    /// pixels).
    Tiles(LiveTiles<'t>),
    /// The live pixels of the source: its code index's candidates that pass the draw's
    /// no-op test.
    Pixels(&'t Candidates<'t, S>),
}

/// A source of a batch's draws that have a no-op test, and how they cull: the groups (of
/// draws sharing one setup) that draw it, those of them indexed with their live bins, the
/// code index and the tile ranges (when some group uses them).
struct SourceCull<'a, Ar: Arith> {
    src: &'a Image<Ar::S>,
    groups: Vec<usize>,
    indexed: Vec<(usize, [Vec<bool>; 2])>,
    index: Option<Arc<CodeIndex<Ar::S>>>,
    tiles: Option<SourceTiles>,
}

impl<'a, Ar: Arith> SourceCull<'a, Ar> {
    fn new(src: &'a Image<Ar::S>) -> Self {
        SourceCull {
            src,
            groups: Vec::new(),
            indexed: Vec::new(),
            index: None,
            tiles: None,
        }
    }

    /// Chooses the index's two components — the pair whose live bins, summed over the
    /// groups, cover the fewest bin pairs — and the groups it serves (those at most
    /// [`INDEXED_SHARE`], or all with [`Tables::Always`]); builds the index and, for the other
    /// groups, the tile ranges.
    fn prepare(
        &mut self,
        ar: &Ar,
        setups: &[DrawSetup<Ar>],
        sc: Shortcuts,
        cache: Option<&IndexCache>,
    ) {
        let tests: Vec<(usize, &NoopTest)> = self
            .groups
            .iter()
            .filter_map(|&g| Some((g, setups[g].noop.as_ref()?)))
            .collect();
        let codes = ar.slot_codes(self.src.slot);
        if let (Skip::Indexed, Some(codes)) = (sc.skip, codes) {
            let shift = index_shift(codes);
            // Per group, each component's live bins and the share of bins they are.
            let bins: Vec<([Vec<bool>; 4], [f64; 4])> = tests
                .par_iter()
                .map(|(_, t)| {
                    let b: [Vec<bool>; 4] = std::array::from_fn(|c| t.live_bins(c, shift));
                    let part = b
                        .each_ref()
                        .map(|v| v.iter().filter(|&&l| l).count() as f64 / v.len() as f64);
                    (b, part)
                })
                .collect();
            let pairs = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];
            let share = |part: &[f64; 4], [c0, c1]: [usize; 2]| part[c0] * part[c1];
            let totals = pairs.map(|pair| bins.iter().map(|(_, p)| share(p, pair)).sum::<f64>());
            let best = pairs[(0..6)
                .min_by(|&a, &b| totals[a].total_cmp(&totals[b]))
                .expect("six pairs")];
            for ((g, _), (mut b, part)) in tests.iter().zip(bins) {
                if sc.tables == Tables::Always || share(&part, best) <= INDEXED_SHARE {
                    let [x, y] = best.map(|c| std::mem::take(&mut b[c]));
                    self.indexed.push((*g, [x, y]));
                }
            }
            if !self.indexed.is_empty() {
                self.index = match cache {
                    Some(c) => c.get_or_build(ar, self.src, best),
                    None => CodeIndex::build(ar, self.src, best).map(Arc::new),
                };
                if self.index.is_none() {
                    self.indexed.clear(); // too large an image: tiles
                }
            }
        }
        if self.indexed.len() < tests.len() {
            self.tiles = SourceTiles::build(ar, self.src, sc.skip.tests_pixels());
        }
    }

    /// The candidates of the `j`th indexed group.
    fn candidates(&self, j: usize) -> Candidates<'_, Ar::S> {
        let (_, [first, second]) = &self.indexed[j];
        let index = self.index.as_ref().expect("indexed groups have an index");
        index.candidates((first, second))
    }
}

/// The source tiles a draw covers that may change the framebuffer (the rest hold only no-op
/// fragments, [`NoopTest`]), as runs of tile columns per tile row, so that a row with few
/// live tiles costs few steps.
struct LiveTiles<'t> {
    first_row: usize,
    /// `runs[row_start[r]..row_start[r + 1]]`: the runs `[first, end)` of live tile columns
    /// in tile row `first_row + r`, left to right.
    row_start: Vec<usize>,
    runs: Vec<(usize, usize)>,
    /// The source's codes, for the per-pixel test inside live runs.
    codes: &'t PixelCodes,
}

/// What the consecutive draws of a batch that share one transfer, one fragment state and one
/// source format (the machine hands such draws the same `Transfer` and `Fragment`) have in
/// common — the stages that run and the tables — made once for all of them: whether a table
/// pays is judged on their pixels together.
struct DrawSetup<'a, Ar: Arith> {
    frag: &'a Fragment<Ar>,
    t: &'a Transfer<Ar>,
    from: Slot,
    wanted: [bool; 4],
    to_transfer: bool,
    to_fb: bool,
    stages: Vec<&'a PointStage<Ar>>,
    /// Nothing changes a sample on the way: the draws are copies of rows.
    copy: bool,
    lut: Option<PointLut<'a, Ar>>,
    /// The fragment stages store the transfer's result as it is: the tables write straight
    /// into the framebuffer.
    lut_stores: bool,
    tex_codes: Option<&'a CodeTable<Ar>>,
    /// Which source tiles and pixels cannot change the framebuffer, when that can be told.
    noop: Option<NoopTest>,
    /// Whether the pixels of live tiles are tested one by one too.
    test_pixels: bool,
}

impl<'a, Ar: Arith> DrawSetup<'a, Ar> {
    /// The setup for `pixels` fragments (after clipping; 0 builds no table) of draws of `t`
    /// and `frag` from a `from`-slot source; its tables share the batch's `planes`.
    fn new(
        ar: &Ar,
        t: &'a Transfer<Ar>,
        frag: &'a Fragment<Ar>,
        from: Slot,
        pixels: usize,
        sc: Shortcuts,
        planes: &PlaneCache<Ar>,
    ) -> Self {
        debug_assert!(t.is_point_only());
        let to_transfer = !ar.convert_is_identity(from, Slot::Transfer);
        let to_fb = !ar.convert_is_identity(Slot::Transfer, Slot::Fb);
        let stages: Vec<&PointStage<Ar>> = t.before_conv.iter().chain(&t.after_conv).collect();
        let copy =
            !to_transfer && !to_fb && stages.is_empty() && !t.final_clamp && frag.is_plain_store();
        let has_transfer = to_transfer || !stages.is_empty() || t.final_clamp;
        let lut = match sc.tables {
            _ if pixels == 0 => None,
            Tables::Never => None,
            _ if !has_transfer => None,
            Tables::Always => PointLut::build_with(ar, t, from, frag.needed(), Some(planes)),
            Tables::WhenTheyPay => PointLut::cost(ar, t, from)
                .filter(|&n| n <= pixels)
                .and_then(|_| PointLut::build_with(ar, t, from, frag.needed(), Some(planes))),
        };
        let tex_codes = match (sc.tables, &frag.pixel_texture) {
            _ if pixels == 0 => None,
            (Tables::Never, _) | (_, None) => None,
            (tables, Some(pt)) => pt.code_table(ar, pixels, tables == Tables::Always),
        };
        // The no-op test reads the transfer per component: from the tables, or from no
        // transfer at all.
        let noop = (pixels > 0 && sc.skip != Skip::Off && (lut.is_some() || !has_transfer))
            .then(|| {
                let budget = if sc.tables == Tables::Always {
                    usize::MAX
                } else {
                    pixels
                };
                NoopTest::new(ar, from, lut.as_ref(), frag, budget)
            })
            .flatten();
        DrawSetup {
            frag,
            t,
            from,
            wanted: frag.wanted(),
            to_transfer,
            to_fb,
            stages,
            copy,
            lut_stores: lut.is_some() && !to_fb && frag.is_plain_store(),
            lut,
            tex_codes,
            noop,
            test_pixels: sc.skip.tests_pixels(),
        }
    }
}

/// A point draw ready to run on framebuffer rows: clipped, with its state's setup.
struct PreparedDraw<'a, 'b, Ar: Arith> {
    src: &'a Image<Ar::S>,
    /// The group of consecutive draws sharing `setup`.
    group: usize,
    x0: i64,
    y0: i64,
    /// The framebuffer rectangle `[xa, xb) × [ya, yb)` the draw covers.
    xa: i64,
    xb: i64,
    ya: i64,
    yb: i64,
    setup: &'b DrawSetup<'a, Ar>,
}

impl<'a, 'b, Ar: Arith> PreparedDraw<'a, 'b, Ar> {
    fn new(
        d: &PointDraw<'a, Ar>,
        fw: i64,
        fh: i64,
        group: usize,
        setup: &'b DrawSetup<'a, Ar>,
    ) -> Option<Self> {
        let (xa, xb, ya, yb) = clip(d.x0, d.y0, d.src.width as i64, d.src.height as i64, fw, fh)?;
        Some(PreparedDraw {
            src: d.src,
            group,
            x0: d.x0,
            y0: d.y0,
            xa,
            xb,
            ya,
            yb,
            setup,
        })
    }

    fn pixels(&self) -> usize {
        ((self.xb - self.xa) * (self.yb - self.ya)) as usize
    }

    /// The source rectangle the draw reads: columns `[sx0, sx1)`, rows `[sy0, sy1)`.
    fn source_rect(&self) -> (usize, usize, usize, usize) {
        let (sx0, sy0) = ((self.xa - self.x0) as usize, (self.ya - self.y0) as usize);
        let (w, h) = ((self.xb - self.xa) as usize, (self.yb - self.ya) as usize);
        (sx0, sx0 + w, sy0, sy0 + h)
    }

    fn live_tiles<'t>(&self, test: &NoopTest, tiles: &'t SourceTiles) -> LiveTiles<'t> {
        let (sx0, sx1, sy0, sy1) = self.source_rect();
        let first_row = sy0 / TILE_H;
        let (mut row_start, mut runs) = (vec![0], Vec::new());
        // Whether each block of the current block row is all no-op (tested once per block
        // row; only the tiles of the other blocks are tested one by one).
        let mut block_noop: Vec<bool> = Vec::new();
        let mut any_live = false;
        let (tc0, tc1) = (sx0 / TILE_W, (sx1 - 1) / TILE_W);
        for tr in first_row..=(sy1 - 1) / TILE_H {
            if tr == first_row || tr % BLOCK == 0 {
                block_noop.clear();
                block_noop.extend(
                    (tc0 / BLOCK..=tc1 / BLOCK)
                        .map(|bc| test.is_noop(tiles.block_of(tr, bc * BLOCK))),
                );
                any_live = block_noop.contains(&false);
            }
            // A row of dead blocks has no runs; a dead block ends the run before it.
            if any_live {
                let mut run: Option<usize> = None;
                for (k, &dead) in block_noop.iter().enumerate() {
                    let bc = tc0 / BLOCK + k;
                    let (first_tc, last_tc) =
                        ((bc * BLOCK).max(tc0), (bc * BLOCK + BLOCK - 1).min(tc1));
                    if dead {
                        if let Some(first) = run.take() {
                            runs.push((first, first_tc));
                        }
                        continue;
                    }
                    for tc in first_tc..=last_tc {
                        match (run, test.is_noop(tiles.tile(tr, tc))) {
                            (None, false) => run = Some(tc),
                            (Some(first), true) => {
                                runs.push((first, tc));
                                run = None;
                            }
                            _ => {}
                        }
                    }
                }
                if let Some(first) = run {
                    runs.push((first, tc1 + 1));
                }
            }
            row_start.push(runs.len());
        }
        LiveTiles {
            first_row,
            row_start,
            runs,
            codes: &tiles.codes,
        }
    }

    /// The draw's fragments on the framebuffer rows of `block` (whole rows of `fwu` pixels,
    /// the first of them row `y_first`) whose source pixels are among `candidates` and pass
    /// its no-op test; returns the number of the draw's fragments on those rows that are
    /// skipped. The live pixels come in no order of columns and are gathered into spans: the
    /// draw's fragments are independent and each writes its own framebuffer pixel, so the
    /// order changes nothing.
    fn live_pixels(
        &self,
        ar: &Ar,
        y_first: i64,
        block: &mut [[Ar::S; 4]],
        fwu: usize,
        candidates: &Candidates<Ar::S>,
        scratch: &mut Scratch<Ar::S>,
    ) -> usize {
        let test = self
            .setup
            .noop
            .as_ref()
            .expect("an indexed draw has a no-op test");
        let y_end = y_first + (block.len() / fwu) as i64;
        // The framebuffer rows of the candidates' source rows, within the band and the draw.
        let (r0, r1) = candidates.rows();
        let (ya, yb) = (
            self.ya.max(y_first).max(r0 as i64 + self.y0),
            self.yb.min(y_end).min(r1 as i64 + self.y0),
        );
        let (sx0, sx1, _, _) = self.source_rect();
        let band_rows = (self.yb.min(y_end) - self.ya.max(y_first)).max(0) as usize;
        let band_fragments = band_rows * (self.xb - self.xa) as usize;
        if ya >= yb {
            // No candidate on these rows: every fragment of the draw on them is skipped.
            return band_fragments;
        }
        let Scratch {
            px,
            texels,
            gathered,
        } = scratch;
        let g = &mut **gathered;
        let mut flush = |g: &mut Gathered<Ar::S>, n: usize| {
            for (d, &k) in g.dst[..n].iter_mut().zip(&g.at[..n]) {
                *d = block[k];
            }
            self.segment_in(ar, &g.src[..n], &mut g.dst[..n], px, texels);
            for (d, &k) in g.dst[..n].iter().zip(&g.at[..n]) {
                block[k] = *d;
            }
        };
        let (mut n, mut drawn) = (0, 0);
        let source_rows = ((ya - self.y0) as usize, (yb - self.y0) as usize);
        // Where source pixel (x, y) lands in `block`: (y + y0 − y_first)·fwu + x + x0.
        let (dy, dx) = (self.y0 - y_first, self.x0);
        candidates.for_each_live(ar, test, source_rows, (sx0, sx1), |p| {
            let (sy, sx) = ((p.yx >> 16) as i64, (p.yx & 0xffff) as i64);
            g.src[n] = p.px;
            g.at[n] = ((sy + dy) as usize) * fwu + (sx + dx) as usize;
            n += 1;
            if n == SPAN {
                flush(g, n);
                drawn += n;
                n = 0;
            }
        });
        flush(g, n);
        drawn += n;
        // Skipped: the draw's fragments on the band's rows, less those drawn.
        band_fragments - drawn
    }

    /// The draw's fragments on framebuffer row `y` (the whole row, `row`); nothing when the
    /// draw does not cover that row. With the draw's `live` tiles, the runs of source tiles
    /// that may change the framebuffer are drawn and the rest skipped — inside the runs, with
    /// [`Skip::TilesAndPixels`], only the stretches of pixels that may; returns the number of
    /// fragments skipped.
    fn row(
        &self,
        ar: &Ar,
        y: i64,
        row: &mut [[Ar::S; 4]],
        live: Option<&LiveTiles>,
        scratch: &mut Scratch<Ar::S>,
    ) -> usize {
        if y < self.ya || y >= self.yb {
            return 0;
        }
        let sy = (y - self.y0) as usize;
        let sx0 = (self.xa - self.x0) as usize;
        let len = (self.xb - self.xa) as usize;
        let line = &self.src.row(sy as u32)[sx0..sx0 + len];
        let out = &mut row[self.xa as usize..self.xb as usize];
        let setup = self.setup;
        if setup.copy {
            out.copy_from_slice(line);
            return 0;
        }
        let Some(lt) = live else {
            self.segment(ar, line, out, scratch);
            return 0;
        };
        let r = sy / TILE_H - lt.first_row;
        let mut drawn = 0;
        for &(first, end) in &lt.runs[lt.row_start[r]..lt.row_start[r + 1]] {
            // The run's source columns, in `line` coordinates (clipped to the draw).
            let (a, b) = (
                (first * TILE_W).max(sx0) - sx0,
                (end * TILE_W).min(sx0 + len) - sx0,
            );
            let tested = setup
                .noop
                .as_ref()
                .filter(|_| setup.test_pixels)
                .is_some_and(|test| {
                    let width = self.src.width as usize;
                    test.live_stretches(lt.codes, width, sy, (sx0 + a, sx0 + b), |i, j| {
                        let (i, j) = (a + i, a + j);
                        self.segment(ar, &line[i..j], &mut out[i..j], scratch);
                        drawn += j - i;
                    })
                });
            if !tested {
                self.segment(ar, &line[a..b], &mut out[a..b], scratch);
                drawn += b - a;
            }
        }
        len - drawn
    }

    /// The fragments of source pixels `line` into framebuffer pixels `out`, span by span.
    fn segment(
        &self,
        ar: &Ar,
        line: &[[Ar::S; 4]],
        out: &mut [[Ar::S; 4]],
        scratch: &mut Scratch<Ar::S>,
    ) {
        let Scratch {
            px: buf, texels, ..
        } = scratch;
        self.segment_in(ar, line, out, buf, texels);
    }

    /// [`PreparedDraw::segment`] with the span buffers given.
    #[inline]
    fn segment_in(
        &self,
        ar: &Ar,
        line: &[[Ar::S; 4]],
        out: &mut [[Ar::S; 4]],
        buf: &mut [[Ar::S; 4]; SPAN],
        texels: &mut [[Ar::S; 4]; SPAN],
    ) {
        let setup = self.setup;
        if let Some(lut) = setup.lut.as_ref().filter(|_| setup.lut_stores) {
            lut.transfer(ar, line, out);
            return;
        }
        for (s, d) in line.chunks(SPAN).zip(out.chunks_mut(SPAN)) {
            let px = &mut buf[..s.len()];
            if let Some(lut) = &setup.lut {
                lut.transfer(ar, s, px);
            } else {
                if setup.to_transfer {
                    for (p, s) in px.iter_mut().zip(s) {
                        *p = s.map(|c| ar.convert(c, setup.from, Slot::Transfer));
                    }
                } else {
                    px.copy_from_slice(s);
                }
                for stage in &setup.stages {
                    stage.apply_span(ar, px);
                }
                if setup.t.final_clamp {
                    for p in px.iter_mut() {
                        *p = p.map(|c| ar.clamp_unit(c));
                    }
                }
            }
            let (wanted, codes, to_fb) = (setup.wanted, setup.tex_codes, setup.to_fb);
            setup
                .frag
                .shade_span(ar, px, texels, wanted, codes, to_fb, d);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    //! The fast paths of the CPU executor against the plain formulas they replace: the fused
    //! point draw against transfer + rasterize, the per-code tables against the arithmetic.
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::ops::BaseFormat;
    use crate::ops::blend::masked_store;
    use crate::ops::blend::{Blend, BlendState};
    use crate::ops::color_table::ColorTable;
    use crate::ops::gl::{BlendEq, BlendFactor, TexEnv, TexFilter, Wrap};
    use crate::ops::pixel_texture::{AxisTables, Texture};
    use crate::ops::scale_bias::ScaleBiasState;
    use crate::pipeline::draw::PixelTexture;
    use crate::pipeline::{Purpose, TransferState};
    use crate::precision::{Arithmetic, Profile};
    use proptest::prelude::*;
    use std::sync::Arc;

    /// Every slot width, both roundings, texel ≠ transfer ≠ framebuffer formats.
    const PROFILES: &[&str] = &[
        "gl8",
        "gl10",
        "gl12",
        "gl16",
        "gl12,round=truncate",
        "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
        "transfer=unorm12,table=unorm7,texcoord=unorm9,texel=unorm16,fb=unorm16,weight=6,kernel=s6.20,matrix=s3.13,accum=s32,round=truncate",
        "f32",
        "ideal",
    ];

    const FACTORS: [BlendFactor; 15] = BlendFactor::ALL;

    #[derive(Clone, Debug)]
    struct Case {
        seed: Vec<f64>,
        sb: ([f64; 4], [f64; 4]),
        matrix: Option<[[f64; 4]; 4]>,
        table: Option<(usize, u8)>,
        texture: Option<(u8, u8, bool, bool)>,
        blend: Option<(usize, usize, u8)>,
        mask: [bool; 4],
        pos: (i64, i64),
        src_in_fb: bool,
    }

    fn case() -> impl Strategy<Value = Case> {
        (
            prop::collection::vec(0.0f64..1.0, 64),
            (
                prop::array::uniform4(-2.0f64..2.0),
                prop::array::uniform4(-1.0f64..1.0),
            ),
            prop::option::of(prop::array::uniform4(prop::array::uniform4(-1.5f64..1.5))),
            prop::option::of((1usize..40, 0u8..3)),
            prop::option::of((1u8..4, 0u8..3, any::<bool>(), any::<bool>())),
            prop::option::of((0..FACTORS.len(), 0..FACTORS.len() - 1, 0u8..5)),
            prop::array::uniform4(any::<bool>()),
            (-9i64..9, -9i64..9),
            any::<bool>(),
        )
            .prop_map(
                |(seed, sb, matrix, table, texture, blend, mask, pos, src_in_fb)| Case {
                    seed,
                    sb,
                    matrix,
                    table,
                    texture,
                    blend,
                    mask,
                    pos,
                    src_in_fb,
                },
            )
    }

    fn value(c: &Case, k: usize) -> f64 {
        c.seed[k % c.seed.len()]
    }

    /// The framebuffer a case draws into (6×6, from the case's values).
    fn case_fb<Ar: Arith>(ar: &Ar, c: &Case) -> Image<Ar::S> {
        let mut fb = Image::filled(6, 6, Slot::Fb, [Ar::S::default(); 4]);
        for (i, px) in fb.data.iter_mut().enumerate() {
            *px = [0, 1, 2, 3].map(|k| ar.store(value(c, 7 * i + k + 3), Slot::Fb));
        }
        fb
    }

    /// Fused point draw == transfer of the clipped source + rasterize, bit for bit.
    fn check<Ar: Arith>(ar: &Ar, c: &Case) {
        let Some((src, t, frag)) = case_draw(ar, c) else {
            return; // a coefficient outside this profile's range: nothing to compare
        };
        let fb = case_fb(ar, c);
        let mut fused = fb.clone();
        draw_point(ar, &t, &frag, &src, c.pos.0, c.pos.1, &mut fused);
        let mut plain = fb.clone();
        let r = run_transfer(ar, &t, src.to_slot(ar, Slot::Transfer));
        rasterize(ar, &frag, &r.image, c.pos.0, c.pos.1, &mut plain);
        assert_eq!(fused, plain, "{c:?}");
        // The per-code tables (transfer and pixel texture), forced on and off.
        for tables in [Tables::Always, Tables::Never] {
            let mut out = fb.clone();
            let sc = Shortcuts {
                tables,
                skip: Skip::TilesAndPixels,
            };
            draw_point_with(ar, &t, &frag, &src, c.pos.0, c.pos.1, &mut out, sc);
            assert_eq!(out, plain, "{tables:?} {c:?}");
        }
        // And both against the fragment operations written without any shortcut: every
        // component sampled, combined and blended, then masked.
        let mut naive = fb.clone();
        for y in 0..r.image.height as i64 {
            for x in 0..r.image.width as i64 {
                let (fx, fy) = (x + c.pos.0, y + c.pos.1);
                if fx < 0 || fy < 0 || fx >= naive.width as i64 || fy >= naive.height as i64 {
                    continue;
                }
                let mut px = r.image.at(x as u32, y as u32);
                if let Some(pt) = &frag.pixel_texture {
                    let t = pt.texture.sample(ar, &px, pt.filter, pt.wrap);
                    px = crate::ops::pixel_texture::combine(ar, pt.env, pt.texture.format, px, t);
                }
                let s = px.map(|v| ar.convert(v, Slot::Transfer, Slot::Fb));
                let d = &mut naive.data[(fy * 6 + fx) as usize];
                let out = match &frag.blend {
                    Some(b) => b.apply(ar, &s, d),
                    None => s,
                };
                masked_store(d, out, frag.mask);
            }
        }
        assert_eq!(fused, naive, "{c:?}");
    }

    /// A batch of draws (each its own source, transfer, fragment state and position) into one
    /// framebuffer == the same draws one after another, bit for bit, with every table choice.
    fn check_batch<Ar: Arith>(ar: &Ar, cases: &[Case]) {
        // Each case with its draw (cases whose coefficients the profile cannot hold drop out).
        let draws: Vec<_> = cases
            .iter()
            .filter_map(|c| case_draw(ar, c).map(|d| (d, c)))
            .collect();
        let fb = case_fb(ar, &cases[0]);
        let mut one_by_one = fb.clone();
        for ((src, t, frag), c) in &draws {
            draw_point(ar, t, frag, src, c.pos.0, c.pos.1, &mut one_by_one);
        }
        let batch: Vec<PointDraw<Ar>> = draws
            .iter()
            .map(|((src, t, frag), c)| PointDraw {
                t,
                frag,
                src,
                x0: c.pos.0,
                y0: c.pos.1,
            })
            .collect();
        for tables in [Tables::WhenTheyPay, Tables::Always, Tables::Never] {
            for skip in [Skip::TilesAndPixels, Skip::Indexed] {
                let mut out = fb.clone();
                draw_points_with(ar, &batch, &mut out, Shortcuts { tables, skip });
                assert_eq!(out, one_by_one, "{tables:?} {skip:?} {cases:?}");
            }
        }
        // In bands of one and of two rows, run in parallel, with the index forced.
        for band in [6, 12] {
            let mut out = fb.clone();
            let sc = Shortcuts {
                tables: Tables::Always,
                skip: Skip::Indexed,
            };
            draw_points_in_bands(
                ar,
                &batch,
                &[],
                &mut out,
                None,
                sc,
                Banding::AtLeast(band),
                None,
            )
            .unwrap();
            assert_eq!(out, one_by_one, "bands of {band} pixels {cases:?}");
        }
        // Each draw three times in a row with one state, clipped differently (as a gather pass
        // draws), so that the first two share their tables — the third reads its source in
        // the other format, which needs tables of its own: the same as one draw after another.
        let other: Vec<Image<Ar::S>> = draws
            .iter()
            .map(|((src, _, _), _)| {
                let to = if src.slot == Slot::Fb {
                    Slot::Transfer
                } else {
                    Slot::Fb
                };
                src.to_slot(ar, to)
            })
            .collect();
        let mut one_by_one = fb.clone();
        let mut repeated = Vec::new();
        for (((src, t, frag), c), other) in draws.iter().zip(&other) {
            for (dx, dy, src) in [(0, 0, src), (3, -2, src), (-5, 4, other)] {
                let (x0, y0) = (c.pos.0 + dx, c.pos.1 + dy);
                draw_point(ar, t, frag, src, x0, y0, &mut one_by_one);
                repeated.push(PointDraw {
                    t,
                    frag,
                    src,
                    x0,
                    y0,
                });
            }
        }
        for tables in [Tables::WhenTheyPay, Tables::Always] {
            let mut out = fb.clone();
            let sc = Shortcuts {
                tables,
                skip: Skip::TilesAndPixels,
            };
            draw_points_with(ar, &repeated, &mut out, sc);
            assert_eq!(out, one_by_one, "repeated draws, {tables:?} {cases:?}");
        }
    }

    /// A case's draw: its source image, compiled transfer and fragment state (`None` when a
    /// coefficient is outside the profile's range).
    #[allow(clippy::type_complexity)]
    fn case_draw<Ar: Arith>(
        ar: &Ar,
        c: &Case,
    ) -> Option<(Image<Ar::S>, Transfer<Ar>, Fragment<Ar>)> {
        let (w, h) = (7u32, 5u32);
        let slot = if c.src_in_fb {
            Slot::Fb
        } else {
            Slot::Transfer
        };
        let mut src = Image::filled(w, h, slot, [Ar::S::default(); 4]);
        for (i, px) in src.data.iter_mut().enumerate() {
            *px = [0, 1, 2, 3].map(|k| ar.store(value(c, 4 * i + k), slot));
        }
        let mut st = TransferState::<Ar>::default();
        st.scale_bias = ScaleBiasState {
            scale: c.sb.0,
            bias: c.sb.1,
        };
        if let Some(m) = c.matrix {
            st.color_matrix = m;
        }
        if let Some((width, fmt)) = c.table {
            let format = [BaseFormat::Rgba, BaseFormat::Luminance, BaseFormat::Alpha][fmt as usize];
            let entries: Vec<Vec<f64>> = (0..width)
                .map(|k| {
                    (0..format.components())
                        .map(|j| value(c, 3 * k + j))
                        .collect()
                })
                .collect();
            let t = ColorTable::define(ar, format, &entries, [1.0; 4], [0.0; 4]).unwrap();
            st.tables[1] = Some(Arc::new(t));
            st.table_enabled[1] = true;
        }
        let t = Transfer::compile(ar, &st, Purpose::Draw).ok()?;
        let pixel_texture = c.texture.map(|(dims, env, linear, repeat)| {
            let size = [
                3u32,
                if dims > 1 { 4 } else { 1 },
                if dims > 2 { 2 } else { 1 },
            ];
            let n = (size[0] * size[1] * size[2]) as usize;
            let entries: Vec<Vec<f64>> = (0..n)
                .map(|k| (0..4).map(|j| value(c, 5 * k + j + 1)).collect())
                .collect();
            let tex = Texture::define(ar, dims, size, BaseFormat::Rgba, &entries).unwrap();
            binding(ar, tex, env as usize, linear, repeat)
        });
        let blend = c.blend.map(|(s, d, eq)| {
            Blend::prepare(
                ar,
                &BlendState {
                    src: FACTORS[s],
                    // SRC_ALPHA_SATURATE is a source factor only (the last entry).
                    dst: FACTORS[d],
                    equation: BlendEq::ALL[eq as usize],
                    color: [0.3, 0.6, 0.9, 0.45],
                },
            )
        });
        let frag = Fragment {
            pixel_texture,
            blend,
            mask: c.mask,
        };
        Some((src, t, frag))
    }

    /// A pixel-texture binding of a test case: environment REPLACE, MODULATE or ADD by index,
    /// LINEAR or NEAREST, REPEAT or CLAMP_TO_EDGE.
    pub(crate) fn binding<Ar: Arith>(
        ar: &Ar,
        tex: Texture<Ar>,
        env: usize,
        linear: bool,
        repeat: bool,
    ) -> PixelTexture<Ar> {
        PixelTexture::new(
            ar,
            Arc::new(tex),
            [TexEnv::Replace, TexEnv::Modulate, TexEnv::Add][env],
            if linear {
                TexFilter::Linear
            } else {
                TexFilter::Nearest
            },
            if repeat {
                Wrap::Repeat
            } else {
                Wrap::ClampToEdge
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn a_batch_of_draws_is_the_draws_in_turn(
            cases in prop::collection::vec(case(), 1..5),
            p in 0..PROFILES.len(),
        ) {
            let profile = Profile::parse(PROFILES[p]).unwrap();
            match profile.arithmetic() {
                Arithmetic::Integer => check_batch(&Fixed::new(&profile), &cases),
                Arithmetic::F64 => check_batch(&Float::<f64>::new(&profile), &cases),
                Arithmetic::F32 => check_batch(&Float::<f32>::new(&profile), &cases),
            }
        }

        #[test]
        fn fused_point_draw_is_transfer_then_rasterize(c in case(), p in 0..PROFILES.len()) {
            let profile = Profile::parse(PROFILES[p]).unwrap();
            match profile.arithmetic() {
                Arithmetic::Integer => check(&Fixed::new(&profile), &c),
                Arithmetic::F64 => check(&Float::<f64>::new(&profile), &c),
                Arithmetic::F32 => check(&Float::<f32>::new(&profile), &c),
            }
        }
    }

    /// A pixel texture's code table holds the filter's result for every code combination (2D
    /// at 8 bits, 1D at 12 and 16), and a transfer's [`PointLut`] the stage list's result for
    /// every source code, with and without a colour matrix between the runs of stages.
    #[test]
    fn code_tables_equal_the_per_pixel_path_for_every_code() {
        for (name, dims) in [
            ("gl8", 2u8),
            ("gl8", 1),
            ("gl12", 1),
            ("gl16", 1),
            ("gl10", 2),
        ] {
            // 2D at 10 bits would take 2^20 entries: above CODE_TABLE_MAX, so there is none.
            let too_big = name == "gl10";
            let ar = Fixed::new(&Profile::parse(name).unwrap());
            let size = [5u32, if dims > 1 { 3 } else { 1 }, 1];
            let n = (size[0] * size[1]) as usize;
            let texels: Vec<Vec<f64>> = (0..n)
                .map(|k| {
                    (0..4)
                        .map(|j| ((k * 7 + j * 3) as f64 * 0.13) % 1.0)
                        .collect()
                })
                .collect();
            let tex =
                Arc::new(Texture::define(&ar, dims, size, BaseFormat::Rgba, &texels).unwrap());
            for (filter, wrap) in [
                (TexFilter::Linear, Wrap::ClampToEdge),
                (TexFilter::Linear, Wrap::Repeat),
                (TexFilter::Nearest, Wrap::ClampToEdge),
            ] {
                let pt = PixelTexture::new(&ar, tex.clone(), TexEnv::Replace, filter, wrap);
                let Some(table) = pt.code_table(&ar, 0, true) else {
                    assert!(too_big, "{name} {dims}D has no code table");
                    continue;
                };
                assert!(!too_big);
                let codes = ar.transfer_codes().unwrap();
                let t_codes = if dims > 1 { codes } else { 1 };
                for t in 0..t_codes {
                    for s in 0..codes {
                        let px = [s as u16, t as u16, 0, 0];
                        let want = tex.sample(&ar, &px, filter, wrap);
                        let mut got = [[0; 4]];
                        table.lookup_span(&ar, &[px], &mut got, [true; 4]);
                        assert_eq!(got[0], want, "{name} {dims}D ({s}, {t})");
                    }
                }
            }
        }
        // The transfer tables: scale/bias and a table, then a matrix and a post-matrix table;
        // without the table, blue's scale/bias is the identity (no plane of its own: the
        // identity plane stands in for it).
        for name in [
            "gl8",
            "gl12",
            "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
        ] {
            let ar = Fixed::new(&Profile::parse(name).unwrap());
            let entries: Vec<Vec<f64>> = (0..37).map(|k| vec![(k as f64 * 0.37) % 1.0]).collect();
            let table = Arc::new(
                ColorTable::define(&ar, BaseFormat::Luminance, &entries, [1.0; 4], [0.0; 4])
                    .unwrap(),
            );
            for (with_matrix, with_table) in [(false, true), (true, true), (false, false)] {
                let mut st = TransferState::<Fixed>::default();
                st.scale_bias = ScaleBiasState {
                    scale: [1.3, 0.7, 1.0, 2.0],
                    bias: [-0.1, 0.2, 0.0, -0.5],
                };
                st.tables[0] = with_table.then(|| table.clone());
                st.table_enabled[0] = with_table;
                if with_matrix {
                    st.color_matrix = [
                        [0.5, 0.25, 0.0, 0.1],
                        [0.0, 1.0, 0.0, 0.0],
                        [0.3, 0.3, 0.3, 0.0],
                        [0.0, 0.0, -1.0, 1.0],
                    ];
                    st.tables[2] = Some(table.clone());
                    st.table_enabled[2] = true;
                }
                let t = Transfer::compile(&ar, &st, Purpose::Draw).unwrap();
                for from in [Slot::Fb, Slot::Transfer] {
                    let lut = PointLut::build(&ar, &t, from, [true; 4]).unwrap();
                    let codes = ar.slot_codes(from).unwrap();
                    for k in 0..codes {
                        // Every component a different code, so that mixing shows.
                        let px: [u16; 4] = [0, 1, 2, 3].map(|j| ((k + 37 * j) % codes) as u16);
                        let mut want = px.map(|c| ar.convert(c, from, Slot::Transfer));
                        for s in t.before_conv.iter().chain(&t.after_conv) {
                            s.apply(&ar, &mut want);
                        }
                        let mut got = [px];
                        lut.apply_from(&ar, &[px], &mut got);
                        assert_eq!(
                            got[0], want,
                            "{name} matrix={with_matrix} table={with_table} {from:?} code {k}"
                        );
                    }
                }
            }
        }
    }

    /// The per-code tables hold the arithmetic's own results for every code.
    #[test]
    fn code_tables_equal_the_formulas_for_every_code() {
        for name in &PROFILES[..7] {
            let ar = Fixed::new(&Profile::parse(name).unwrap());
            let n = ar.transfer_codes().unwrap();
            let entries: Vec<Vec<f64>> = (0..37).map(|k| vec![(k as f64 * 0.37) % 1.0]).collect();
            let table =
                ColorTable::define(&ar, BaseFormat::Intensity, &entries, [1.0; 4], [0.0; 4])
                    .unwrap();
            let size = [5u32, 3, 7];
            let texels: Vec<Vec<f64>> = (0..105).map(|k| vec![(k as f64 * 0.11) % 1.0]).collect();
            let tex =
                Arc::new(Texture::define(&ar, 3, size, BaseFormat::Luminance, &texels).unwrap());
            for (filter, wrap) in [
                (TexFilter::Linear, Wrap::ClampToEdge),
                (TexFilter::Linear, Wrap::Repeat),
                (TexFilter::Nearest, Wrap::Repeat),
            ] {
                let tables = AxisTables::build(&ar, &tex, filter, wrap).unwrap();
                let linear = filter == TexFilter::Linear;
                let repeat = wrap == Wrap::Repeat;
                for k in (0..n).step_by(1 + n / 5000) {
                    let q = ar.from_code(k);
                    let px = [q, ar.from_code(n - 1 - k), q, q];
                    let a = tables.address(&ar, &px);
                    for axis in 0..3 {
                        assert_eq!(a[axis], ar.tex_axis(px[axis], size[axis], linear, repeat));
                    }
                }
            }
            for k in (0..n).step_by(1 + n / 5000) {
                let q = ar.from_code(k);
                let mut px = [q; 4];
                table.apply(&ar, &mut px);
                assert_eq!(px[0], table.lookup[ar.index(q, 37)][0], "{name} code {k}");
            }
        }
    }
}
