//! Skipping fragments that cannot change the framebuffer (the culling of skipped work),
//! decided for whole tiles of the source before any of their fragments is computed.
//!
//! A fragment leaves its framebuffer pixel exactly as it was when every component the colour
//! mask writes is 0 and the blend keeps the destination for a zero source
//! ([`Blend::keeps_destination_for_zero_source`]: ADD or REVERSE_SUBTRACT with destination
//! factor ONE). Skipping such a fragment changes no pixel — point draws have no histogram or
//! minmax, which would count it. Stage 6 of `caustics.pipe` is the case that matters: each of
//! its hundreds of passes adds a splat weight that is 0 for every source cell whose
//! displacement does not reach the pass's offset, about 99% of its fragments.
//!
//! Whether a written component is 0 is decided from the source codes alone, per component:
//! through the per-component transfer tables ([`PointLut::component_map`]) a source code gives
//! a transfer sample, and a written component is 0 when its own transfer sample is 0 and the
//! texture environment passes that zero on, or when a texture coordinate lands where the
//! texel's component is 0 ([`ZeroCoords`](crate::ops::pixel_texture::ZeroCoords)) and the environment passes that on
//! ([`zero_from`]). A tile of the source ([`SourceTiles`]: the range of codes of each
//! component over `TILE_W × TILE_H` pixels) is skipped when, for every written component, one
//! of these reasons holds for every code in its range — a prefix count of the codes that do
//! not qualify answers that in two loads ([`NoopTest::is_noop`]). The test is sufficient,
//! not necessary: a fragment it keeps may still be a no-op, and is then computed as usual.
//! Inside the tiles that are kept, the same reasons are tested per pixel
//! ([`NoopTest::live_stretches`]: one byte-table load per component, no branch, in `gl8`; over a
//! copy of the source's codes in 4 or 8 bytes a pixel), and only the stretches of pixels that
//! may change the framebuffer are computed: a tile at the edge of a pass's live region is
//! mostly no-ops (in `caustics.pipe` at 256², the tiles kept hold 3.0 M fragments of which
//! 0.25 M are computed).
//! A draw whose fragments can change the framebuffer only for few codes of two components
//! — Stage 6's passes, where R and G must land within a cell or two of the pass's offset —
//! skips the tiles altogether ([`CodeIndex`]): the source's pixels are sorted once per batch
//! by the (binned) codes of those two components, and each pass reads only the buckets of its
//! live codes, testing each of their pixels as above (at 256², 0.31 M pixels tested for the
//! 0.26 M computed, instead of 3.0 M tested in kept tiles).
//! Only integer profiles have codes; float profiles compute every fragment.

use crate::arith::{Arith, Slot};
use crate::image::Image;
use crate::ops::blend::Blend;
use crate::ops::pixel_texture::zero_from;
use crate::pipeline::draw::Fragment;
use crate::pipeline::{ComponentMap, PointLut};
use rayon::prelude::*;

/// Source tile width and height (pixels). Small tiles follow the edge of the live region of a
/// pass closely; runs of live tiles are drawn as one span, so small tiles cost little.
pub const TILE_W: usize = 8;
pub const TILE_H: usize = 8;

/// Tiles per side of a block: the coarse level of [`SourceTiles`], so that a draw whose live
/// region is small tests one block instead of its 16 tiles.
pub const BLOCK: usize = 4;

/// The range `(lo, hi)` of codes of each component over a set of pixels.
pub type CodeRanges = [(u32, u32); 4];

/// The smallest and largest code of each component over each `TILE_W × TILE_H` tile of an
/// image (the last row and column of tiles may be smaller), and over each block of
/// `BLOCK × BLOCK` tiles.
#[derive(Debug)]
pub struct SourceTiles {
    /// Tiles per row.
    cols: usize,
    /// `ranges[tile row · cols + tile column]`.
    ranges: Vec<CodeRanges>,
    /// Blocks per row, and `blocks[block row · block_cols + block column]`.
    block_cols: usize,
    blocks: Vec<CodeRanges>,
    /// The image's codes, 4 or 8 bytes a pixel instead of 16, for the per-pixel test
    /// ([`NoopTest::live_stretches`]): a pass reads a few scattered live tiles of a large
    /// source, and reading a quarter of the bytes is most of the test's cost.
    pub codes: PixelCodes,
}

/// An image's codes, each component in the narrowest integer that holds them.
#[derive(Debug)]
pub enum PixelCodes {
    U8(Vec<[u8; 4]>),
    U16(Vec<[u16; 4]>),
    /// Not made, or more codes than 16 bits: no per-pixel test.
    None,
}

impl SourceTiles {
    /// `None` when the image's samples have no codes (float profiles). The copy of the codes
    /// is made only `with_codes` (for the per-pixel test).
    pub fn build<Ar: Arith>(ar: &Ar, img: &Image<Ar::S>, with_codes: bool) -> Option<Self> {
        ar.slot_codes(img.slot)?;
        let (w, h) = (img.width as usize, img.height as usize);
        let cols = w.div_ceil(TILE_W);
        let mut ranges = vec![[(u32::MAX, 0u32); 4]; cols * h.div_ceil(TILE_H)];
        ranges
            .par_chunks_mut(cols.max(1))
            .enumerate()
            .for_each(|(tr, tiles)| {
                for y in tr * TILE_H..((tr + 1) * TILE_H).min(h) {
                    for (x, px) in img.row(y as u32).iter().enumerate() {
                        let r = &mut tiles[x / TILE_W];
                        for c in 0..4 {
                            let k = ar.code(px[c]) as u32;
                            r[c] = (r[c].0.min(k), r[c].1.max(k));
                        }
                    }
                }
            });
        let rows = h.div_ceil(TILE_H);
        let block_cols = cols.div_ceil(BLOCK);
        let mut blocks = vec![[(u32::MAX, 0u32); 4]; block_cols * rows.div_ceil(BLOCK)];
        for (k, r) in ranges.iter().enumerate() {
            let b = &mut blocks[k / cols / BLOCK * block_cols + k % cols / BLOCK];
            for c in 0..4 {
                b[c] = (b[c].0.min(r[c].0), b[c].1.max(r[c].1));
            }
        }
        let code = |px: &[Ar::S; 4]| px.map(|c| ar.code(c));
        let codes = match ar.slot_codes(img.slot)? {
            _ if !with_codes => PixelCodes::None,
            n if n <= 1 << 8 => {
                PixelCodes::U8(img.data.iter().map(|p| code(p).map(|k| k as u8)).collect())
            }
            n if n <= 1 << 16 => {
                PixelCodes::U16(img.data.iter().map(|p| code(p).map(|k| k as u16)).collect())
            }
            _ => PixelCodes::None,
        };
        Some(SourceTiles {
            cols,
            ranges,
            block_cols,
            blocks,
            codes,
        })
    }

    /// The code ranges of a tile.
    #[inline]
    pub fn tile(&self, tile_row: usize, tile_col: usize) -> &CodeRanges {
        &self.ranges[tile_row * self.cols + tile_col]
    }

    /// The code ranges of the block holding a tile.
    #[inline]
    pub fn block_of(&self, tile_row: usize, tile_col: usize) -> &CodeRanges {
        &self.blocks[tile_row / BLOCK * self.block_cols + tile_col / BLOCK]
    }
}

/// One reason a written component is 0: source component `component` has a code whose
/// transfer makes it so. `not_zero_before[k]` counts the codes below k that do not, so a range
/// of codes qualifies entirely when the count does not grow across it.
#[derive(Debug)]
struct Reason {
    component: usize,
    not_zero_before: Vec<u32>,
}

impl Reason {
    fn new(component: usize, codes: usize, zero: impl Fn(usize) -> bool) -> Self {
        // Filled in place, not pushed: a gather batch builds some 4,000 of these a frame.
        let mut not_zero_before = vec![0u32; codes + 1];
        let mut n = 0u32;
        for (k, count) in not_zero_before[1..].iter_mut().enumerate() {
            n += !zero(k) as u32;
            *count = n;
        }
        Reason {
            component,
            not_zero_before,
        }
    }

    #[inline]
    fn holds_over(&self, (lo, hi): (u32, u32)) -> bool {
        self.not_zero_before[hi as usize + 1] == self.not_zero_before[lo as usize]
    }

    #[inline]
    fn holds_at(&self, code: u32) -> bool {
        self.holds_over((code, code))
    }
}

/// For a point draw: which source tiles hold only fragments that cannot change the
/// framebuffer.
#[derive(Debug)]
pub struct NoopTest {
    /// Codes per source component.
    codes: usize,
    /// Per written component, its reasons to be 0 (any one suffices).
    written: Vec<Vec<Reason>>,
    /// The same reasons per pixel, without a branch per reason.
    pixel: PixelFlags,
    all_written: u8,
}

/// Per source component, per code: bit w is set when the code gives written component w a
/// reason to be 0. A pixel is a no-op when the OR over its components has every bit of
/// [`NoopTest`]'s `all_written`.
#[derive(Debug)]
enum PixelFlags {
    /// At most 256 codes: all four components (zeros for one no reason reads), so that a
    /// pixel's test is four loads and no branch.
    Bytes(Box<[[u8; 256]; 4]>),
    /// More codes: only the components a reason reads.
    Wide(Vec<(usize, Vec<u8>)>),
}

impl NoopTest {
    /// The test for a draw of a `from`-slot source through the transfer tables `lut` (`None`:
    /// the draw has no transfer at all, so source samples are transfer samples) and `frag`.
    /// `None` when no fragment of the draw can be shown to be a no-op this way — no blend that
    /// keeps the destination, a written component with no reason to be 0, a colour matrix,
    /// float samples — or when the test would cost more than `budget` table entries (the
    /// draw's pixels: it must not cost more than it can save).
    pub fn new<Ar: Arith>(
        ar: &Ar,
        from: Slot,
        lut: Option<&PointLut<Ar>>,
        frag: &Fragment<Ar>,
        budget: usize,
    ) -> Option<Self> {
        if !frag
            .blend
            .as_ref()
            .is_some_and(Blend::keeps_destination_for_zero_source)
        {
            return None;
        }
        let codes = ar.slot_codes(from)?;
        let zero_t = ar.store(0.0, Slot::Transfer);
        // The fragment reaches the blend in the framebuffer format: its zero must stay zero.
        if ar.convert(zero_t, Slot::Transfer, Slot::Fb) != ar.store(0.0, Slot::Fb) {
            return None;
        }
        let written: Vec<usize> = (0..4).filter(|&c| frag.mask[c]).collect();
        let reasons_each = 1 + frag
            .pixel_texture
            .as_ref()
            .map_or(0, |p| p.texture.dims as usize);
        if written.is_empty() || written.len() * reasons_each * codes > budget {
            return None;
        }
        // How source component c becomes a transfer sample, and its transfer sample for code k.
        let map = |c: usize| match lut {
            None => Some(ComponentMap::Unchanged),
            Some(l) => l.component_map(c),
        };
        let at = |m: ComponentMap<Ar::S>, k: usize| match m {
            ComponentMap::Table(plane) => plane[k],
            ComponentMap::Unchanged => ar.from_code(k),
        };
        let mut tests = Vec::new();
        for &c in &written {
            // The texture's zero coordinates, when the environment passes a texel zero on.
            let (own, texel) = match &frag.pixel_texture {
                None => (true, None),
                Some(pt) => {
                    let z = zero_from(pt.env, pt.texture.format, c);
                    let zeros = z.texel.then(|| pt.zero_coords(ar)).flatten();
                    (z.fragment, zeros.map(|zs| (pt.texture.dims as usize, zs)))
                }
            };
            let mut reasons = Vec::new();
            if own {
                let m = map(c)?;
                reasons.push(Reason::new(c, codes, |k| at(m, k) == zero_t));
            }
            if let Some((dims, zeros)) = texel {
                for axis in 0..dims {
                    let m = map(axis)?;
                    let zero = zeros.zero_codes(axis, c);
                    reasons.push(Reason::new(axis, codes, |k| zero[ar.code(at(m, k))]));
                }
            }
            if reasons.is_empty() {
                return None;
            }
            tests.push(reasons);
        }
        let mark = |w: usize, z: &Reason, flags: &mut [u8]| {
            for (code, bits) in flags.iter_mut().enumerate() {
                *bits |= (z.holds_at(code as u32) as u8) << w;
            }
        };
        let pixel = if codes <= 256 {
            let mut t = Box::new([[0u8; 256]; 4]);
            for (w, reasons) in tests.iter().enumerate() {
                for z in reasons {
                    mark(w, z, &mut t[z.component][..codes]);
                }
            }
            PixelFlags::Bytes(t)
        } else {
            let mut t: Vec<(usize, Vec<u8>)> = Vec::new();
            for (w, reasons) in tests.iter().enumerate() {
                for z in reasons {
                    let k = match t.iter().position(|(c, _)| *c == z.component) {
                        Some(k) => k,
                        None => {
                            t.push((z.component, vec![0; codes]));
                            t.len() - 1
                        }
                    };
                    mark(w, z, &mut t[k].1);
                }
            }
            PixelFlags::Wide(t)
        };
        Some(NoopTest {
            codes,
            all_written: ((1u32 << tests.len()) - 1) as u8,
            written: tests,
            pixel,
        })
    }

    /// True when every fragment whose source codes lie in the ranges `r` (a tile's or a
    /// block's) leaves the framebuffer unchanged.
    #[inline]
    pub fn is_noop(&self, r: &CodeRanges) -> bool {
        self.written
            .iter()
            .all(|reasons| reasons.iter().any(|z| z.holds_over(r[z.component])))
    }

    /// Calls `draw(a, b)` for each stretch `[a, b)` of pixels of `row` (the codes of source
    /// pixels `first..first + row.len()` of a row) that may change the framebuffer, left to
    /// right; `false` when the image has no codes to test (then nothing is called).
    pub fn live_stretches(
        &self,
        codes: &PixelCodes,
        width: usize,
        y: usize,
        (first, end): (usize, usize),
        draw: impl FnMut(usize, usize),
    ) -> bool {
        // The test's codes are the source's (one slot): one byte goes with the byte tables.
        let row = y * width + first..y * width + end;
        match (codes, &self.pixel) {
            (PixelCodes::U8(c), PixelFlags::Bytes(t)) => stretches(&c[row], draw, |px| {
                byte_flags(t, px.map(usize::from)) == self.all_written
            }),
            (PixelCodes::U16(c), PixelFlags::Wide(t)) => stretches(&c[row], draw, |px| {
                wide_flags(t, px.map(usize::from)) == self.all_written
            }),
            _ => return false,
        }
        true
    }
}

impl NoopTest {
    /// True when a fragment whose source codes are `codes` leaves the framebuffer unchanged
    /// (the per-pixel test of [`NoopTest::live_stretches`], for one pixel).
    #[inline]
    pub fn is_noop_at(&self, codes: [usize; 4]) -> bool {
        let flags = match &self.pixel {
            PixelFlags::Bytes(t) => byte_flags(t, codes),
            PixelFlags::Wide(t) => wide_flags(t, codes),
        };
        flags == self.all_written
    }

    /// Calls `f` for each of `pixels` in columns `[x0, x1)` that [`NoopTest::is_noop_at`]
    /// does not find to be a no-op (the choice of table made once for them all).
    #[inline]
    pub fn for_each_live<Ar: Arith>(
        &self,
        ar: &Ar,
        pixels: &[IndexedPixel<Ar::S>],
        (x0, x1): (usize, usize),
        mut f: impl FnMut(&IndexedPixel<Ar::S>),
    ) {
        let in_columns = |p: &&IndexedPixel<Ar::S>| (x0..x1).contains(&((p.yx & 0xffff) as usize));
        match &self.pixel {
            PixelFlags::Bytes(t) => {
                for p in pixels.iter().filter(in_columns) {
                    // At most 256 codes: a code is its low byte (no bounds check).
                    let codes = p.px.map(|s| ar.code(s) as u8 as usize);
                    if byte_flags(t, codes) != self.all_written {
                        f(p);
                    }
                }
            }
            PixelFlags::Wide(_) => {
                for p in pixels.iter().filter(in_columns) {
                    if !self.is_noop_at(p.px.map(|c| ar.code(c))) {
                        f(p);
                    }
                }
            }
        }
    }

    /// Which bins of component `c`'s codes (bin = code >> `shift`) hold a code that does not
    /// make the fragment a no-op on its own. A fragment may change the framebuffer only when
    /// every one of its components' codes lies in such a bin (a no-op by one component's code
    /// is a no-op whatever the others are).
    pub fn live_bins(&self, c: usize, shift: u32) -> Vec<bool> {
        let plane = match &self.pixel {
            PixelFlags::Bytes(t) => Some(&t[c][..self.codes]),
            PixelFlags::Wide(t) => t.iter().find(|(tc, _)| *tc == c).map(|(_, f)| &f[..]),
        };
        let bins = ((self.codes - 1) >> shift) + 1;
        match plane {
            // No reason reads this component: every code is live.
            None => vec![true; bins],
            Some(flags) => flags
                .chunks(1 << shift)
                .map(|bin| bin.iter().any(|&f| f != self.all_written))
                .collect(),
        }
    }
}

/// A pixel's reasons from per-component flag tables of 256 entries: the OR of each component's
/// flags at its code (four loads, no branch).
#[inline(always)]
fn byte_flags(t: &[[u8; 256]; 4], codes: [usize; 4]) -> u8 {
    t[0][codes[0]] | t[1][codes[1]] | t[2][codes[2]] | t[3][codes[3]]
}

/// [`byte_flags`] for the wider tables of the components a reason reads.
#[inline(always)]
fn wide_flags(t: &[(usize, Vec<u8>)], codes: [usize; 4]) -> u8 {
    t.iter().fold(0u8, |b, (c, flags)| b | flags[codes[*c]])
}

/// Bins of codes per component of a [`CodeIndex`] at most: 65,536 buckets for two components.
pub const INDEX_BINS: usize = 64;

/// The pixels of an image grouped by the codes of two of its components: bucket (b₀, b₁)
/// holds, in increasing order, the pixels whose component `comps[0]` has a code in bin b₀
/// (code >> [`index_shift`]) and `comps[1]` one in bin b₁, each with its samples. A draw whose
/// fragments can change the framebuffer only for a few codes of those components — a gather
/// pass of `caustics.pipe`, whose R and G must land within a cell or two of the pass's
/// offset — finds its candidates in the buckets of its live bins, each read in order, and
/// nothing else of the image ([`CodeIndex::candidates`]). Built once per source and batch (a
/// counting sort).
#[derive(Debug)]
pub struct CodeIndex<S> {
    bins: usize,
    /// The index of each band of rows, built in parallel.
    parts: Vec<IndexPart<S>>,
}

/// The [`CodeIndex`] of a band of rows.
#[derive(Debug)]
struct IndexPart<S> {
    /// `pixels[start[b₀ · bins + b₁]..start[b₀ · bins + b₁ + 1]]` is bucket (b₀, b₁).
    start: Vec<u32>,
    pixels: Vec<IndexedPixel<S>>,
}

/// A pixel of a [`CodeIndex`]: where it is and its samples.
#[derive(Clone, Copy, Debug)]
pub struct IndexedPixel<S> {
    /// y · 2¹⁶ + x.
    pub yx: u32,
    pub px: [S; 4],
}

/// The shift that maps `codes` codes onto at most [`INDEX_BINS`] bins.
pub fn index_shift(codes: usize) -> u32 {
    let mut shift = 0;
    while (codes - 1) >> shift >= INDEX_BINS {
        shift += 1;
    }
    shift
}

impl<S: Copy + Default + Send + Sync> CodeIndex<S> {
    /// The index of `img` by components `comps`; `None` for samples without codes or sides
    /// above 2¹⁶.
    pub fn build<Ar: Arith<S = S>>(ar: &Ar, img: &Image<S>, comps: [usize; 2]) -> Option<Self> {
        let codes = ar.slot_codes(img.slot)?;
        if img.width > 1 << 16 || img.height > 1 << 16 {
            return None;
        }
        let shift = index_shift(codes);
        let bins = ((codes - 1) >> shift) + 1;
        let bucket = |px: &[S; 4]| {
            (ar.code(px[comps[0]]) >> shift) * bins + (ar.code(px[comps[1]]) >> shift)
        };
        let (w, h) = (img.width as usize, img.height as usize);
        let rows = h.div_ceil(rayon::current_num_threads()).max(1);
        let parts = (0..h.div_ceil(rows))
            .into_par_iter()
            .map(|k| {
                let (y0, y1) = (k * rows, ((k + 1) * rows).min(h));
                let data = &img.data[y0 * w..y1 * w];
                let mut start = vec![0u32; bins * bins + 1];
                for px in data {
                    start[bucket(px) + 1] += 1;
                }
                for b in 1..start.len() {
                    start[b] += start[b - 1];
                }
                let mut next = start.clone();
                let empty = IndexedPixel {
                    yx: 0,
                    px: [S::default(); 4],
                };
                let mut pixels = vec![empty; data.len()];
                for (i, px) in data.iter().enumerate() {
                    let (y, x) = (y0 + i / w, i % w);
                    let b = &mut next[bucket(px)];
                    pixels[*b as usize] = IndexedPixel {
                        yx: (y << 16 | x) as u32,
                        px: *px,
                    };
                    *b += 1;
                }
                IndexPart { start, pixels }
            })
            .collect();
        Some(CodeIndex { bins, parts })
    }

    /// The candidates of a draw whose live bins of the index's components are `first` and
    /// `second` ([`NoopTest::live_bins`] with [`index_shift`]): the index's buckets of those
    /// bins in each part. Nothing is copied or tested here; the draw tests the candidates of
    /// the rows it visits ([`Candidates::for_each_live`]).
    pub fn candidates(&self, (first, second): (&[bool], &[bool])) -> Candidates<'_, S> {
        debug_assert_eq!((first.len(), second.len()), (self.bins, self.bins));
        let mut ranges: Vec<&[IndexedPixel<S>]> = Vec::new();
        for part in &self.parts {
            for b0 in (0..self.bins).filter(|&b0| first[b0]) {
                for b1 in (0..self.bins).filter(|&b1| second[b1]) {
                    let b = b0 * self.bins + b1;
                    let (i, j) = (part.start[b], part.start[b + 1]);
                    if i < j {
                        ranges.push(&part.pixels[i as usize..j as usize]);
                    }
                }
            }
        }
        let first_row = ranges.iter().map(|r| r[0].yx >> 16).min();
        let last_row = ranges.iter().map(|r| r[r.len() - 1].yx >> 16).max();
        Candidates {
            len: ranges.iter().map(|r| r.len()).sum(),
            rows: match (first_row, last_row) {
                (Some(f), Some(l)) => (f as usize, l as usize + 1),
                _ => (0, 0),
            },
            ranges,
        }
    }
}

/// The pixels of a [`CodeIndex`] with which a draw may change the framebuffer: buckets of the
/// index, each in the order of the image's rows (a bucket is filled by a stable counting sort
/// of its part's rows in order), so that a band of rows finds its candidates by at most two
/// binary searches per bucket, and no pixel is moved. (Consecutive buckets are not in row
/// order together, so each is its own range.)
#[derive(Debug)]
pub struct Candidates<'a, S> {
    ranges: Vec<&'a [IndexedPixel<S>]>,
    /// The rows `[first, end)` outside which no candidate lies.
    rows: (usize, usize),
    len: usize,
}

impl<S: Copy> Candidates<'_, S> {
    /// Rows `[first, end)`: every candidate is in one of them.
    #[inline]
    pub fn rows(&self) -> (usize, usize) {
        self.rows
    }

    /// How many candidates there are.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Calls `f` for each candidate in rows `[y0, y1)` and columns `[x0, x1)` that `test`
    /// does not find to be a no-op (the test of [`NoopTest::is_noop_at`]): range by range,
    /// in row order within a range.
    #[inline]
    pub fn for_each_live<Ar: Arith<S = S>>(
        &self,
        ar: &Ar,
        test: &NoopTest,
        (y0, y1): (usize, usize),
        columns: (usize, usize),
        mut f: impl FnMut(&IndexedPixel<S>),
    ) {
        let (lo, hi) = ((y0 as u32) << 16, (y1 as u32) << 16);
        for r in &self.ranges {
            let (head, tail) = (r[0].yx, r[r.len() - 1].yx);
            if tail < lo || head >= hi {
                continue;
            }
            // Most ranges lie wholly inside the rows asked for: no search for those.
            let a = if head >= lo {
                0
            } else {
                r.partition_point(|p| p.yx < lo)
            };
            let b = if tail < hi {
                r.len()
            } else {
                r.partition_point(|p| p.yx < hi)
            };
            test.for_each_live(ar, &r[a..b], columns, &mut f);
        }
    }
}

/// The stretches of `row` whose pixels are not `noop`, left to right. (The live pixels of a
/// gather pass come in stretches: its live region is a neighbourhood in displacement, which
/// varies smoothly.)
///
/// The test runs 64 pixels at a time into a bit mask, with no branch per pixel (the tests of a
/// chunk are independent loads), and the stretches are read off the mask a run at a time.
#[inline]
fn stretches<T>(
    row: &[[T; 4]],
    mut draw: impl FnMut(usize, usize),
    noop: impl Fn(&[T; 4]) -> bool,
) {
    // The start of the live stretch still open at the end of the previous chunk.
    let mut open: Option<usize> = None;
    for (k, chunk) in row.chunks(64).enumerate() {
        let base = k * 64;
        let mut live = 0u64;
        for (i, px) in chunk.iter().enumerate() {
            live |= (!noop(px) as u64) << i;
        }
        // Past the chunk's end (a short last chunk) counts as not live, closing a stretch there.
        let dead = !live;
        let mut i = 0;
        while i < chunk.len() {
            match open {
                Some(start) => match dead >> i {
                    0 => break, // live to the end of this chunk: the stretch goes on
                    d => {
                        let end = i + d.trailing_zeros() as usize;
                        draw(start, base + end);
                        open = None;
                        i = end;
                    }
                },
                None => match live >> i {
                    0 => break,
                    l => {
                        i += l.trailing_zeros() as usize;
                        open = Some(base + i);
                    }
                },
            }
        }
    }
    if let Some(start) = open {
        draw(start, row.len());
    }
}

#[cfg(test)]
mod tests {
    //! Skipping no-op fragments against drawing every fragment: the same framebuffer, bit for
    //! bit, over draws built to have many zeros (sources with zero tiles, transfers that clamp
    //! to zero, textures with zero slabs) and over the blends and environments that do and do
    //! not keep a zero.
    use super::*;
    use crate::arith::Fixed;
    use crate::backend::cpu::tests::binding;
    use crate::backend::cpu::{Shortcuts, Skip, Tables, draw_points_with};
    use crate::ops::BaseFormat;
    use crate::ops::blend::BlendState;
    use crate::ops::color_table::ColorTable;
    use crate::ops::gl::{BlendEq, BlendFactor, TexEnv, TexFilter, Wrap};
    use crate::ops::pixel_texture::Texture;
    use crate::ops::scale_bias::ScaleBiasState;
    use crate::pipeline::draw::{PixelTexture, PointDraw};
    use crate::pipeline::{Purpose, Transfer, TransferState};
    use crate::precision::Profile;
    use proptest::prelude::*;
    use std::sync::Arc;

    const FORMATS: [BaseFormat; 6] = [
        BaseFormat::Rgba,
        BaseFormat::Rgb,
        BaseFormat::Alpha,
        BaseFormat::Luminance,
        BaseFormat::LuminanceAlpha,
        BaseFormat::Intensity,
    ];

    #[derive(Clone, Debug)]
    struct Case {
        seed: Vec<f64>,
        /// Source size and placement (the framebuffer is 70×41: draws clip on every side;
        /// sources span up to 3×2 blocks of tiles).
        size: (u32, u32),
        pos: (i64, i64),
        /// Zero regions of the source: component c of pixel (x, y) is 0 when bit c of
        /// `zero_bits[(5 i + 3 j + i j) % len]` is set, with (i, j) = (x / zx, y / zy).
        zero_region: (usize, usize),
        zero_bits: Vec<u8>,
        scale_bias: Option<([f64; 4], [f64; 4])>,
        table: Option<usize>,
        matrix: bool,
        /// (dims, env, format, linear, repeat); texels of slabs 0 and 1 on axis 0 are 0.
        texture: Option<(u8, usize, usize, bool, bool)>,
        /// (src factor, dst factor, equation); dst factor index `None` = ONE.
        blend: Option<(usize, Option<usize>, usize)>,
        mask: [bool; 4],
        fb_slot_source: bool,
    }

    fn case() -> impl Strategy<Value = Case> {
        (
            prop::collection::vec(0.0f64..1.0, 97),
            ((1u32..72, 1u32..44), (-9i64..40, -9i64..30)),
            (
                (
                    prop::sample::select(vec![3usize, 8, 16, 32]),
                    prop::sample::select(vec![3usize, 8, 16, 32]),
                ),
                prop::collection::vec(prop::sample::select(vec![0u8, 15, 15, 15, 8, 9]), 1..5),
            ),
            prop::option::of((
                prop::array::uniform4(0.0f64..2.0),
                prop::array::uniform4(-0.6f64..0.1),
            )),
            (prop::option::of(2usize..20), prop::bool::weighted(0.1)),
            prop::option::of((
                1u8..3,
                0..3usize,
                0..FORMATS.len(),
                any::<bool>(),
                any::<bool>(),
            )),
            prop::option::weighted(
                0.9,
                (
                    0..BlendFactor::ALL.len(),
                    prop::option::weighted(0.1, 0..BlendFactor::ALL.len() - 1),
                    prop::sample::select(vec![0usize, 0, 0, 2, 1, 3, 4]),
                ),
            ),
            prop::array::uniform4(prop::bool::weighted(0.4)),
            any::<bool>(),
        )
            .prop_map(
                |(
                    seed,
                    (size, pos),
                    (zero_region, zero_bits),
                    sb,
                    (table, matrix),
                    tex,
                    blend,
                    mask,
                    fb,
                )| {
                    Case {
                        seed,
                        size,
                        pos,
                        zero_region,
                        zero_bits,
                        scale_bias: sb,
                        table,
                        matrix,
                        texture: tex,
                        blend,
                        mask,
                        fb_slot_source: fb,
                    }
                },
            )
    }

    fn value(c: &Case, k: usize) -> f64 {
        c.seed[k % c.seed.len()]
    }

    /// The case's source, transfer and fragment state; `None` when a coefficient does not fit.
    #[allow(clippy::type_complexity)]
    fn draw(ar: &Fixed, c: &Case) -> Option<(Image<u16>, Transfer<Fixed>, Fragment<Fixed>)> {
        let slot = if c.fb_slot_source {
            Slot::Fb
        } else {
            Slot::Transfer
        };
        let (w, h) = c.size;
        let mut src = Image::filled(w, h, slot, [0; 4]);
        for (i, px) in src.data.iter_mut().enumerate() {
            let (x, y) = (i % w as usize, i / w as usize);
            let (zx, zy) = c.zero_region;
            let (i, j) = (x / zx, y / zy);
            let bits = c.zero_bits[(5 * i + 3 * j + i * j) % c.zero_bits.len()];
            *px = [0, 1, 2, 3].map(|k| {
                let v = if bits >> k & 1 == 1 {
                    0.0
                } else {
                    value(c, 4 * i + k)
                };
                ar.store(v, slot)
            });
        }
        let mut st = TransferState::<Fixed>::default();
        if let Some((scale, bias)) = c.scale_bias {
            st.scale_bias = ScaleBiasState { scale, bias };
        }
        if c.matrix {
            st.color_matrix = [
                [0.5, 0.5, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ];
        }
        if let Some(width) = c.table {
            // Every third entry 0 (the first among them), so that codes map to zero through the
            // table too.
            let entries: Vec<Vec<f64>> = (0..width)
                .map(|k| {
                    (0..4)
                        .map(|j| if k % 3 == 0 { 0.0 } else { value(c, 3 * k + j) })
                        .collect()
                })
                .collect();
            let t = ColorTable::define(ar, BaseFormat::Rgba, &entries, [1.0; 4], [0.0; 4]).unwrap();
            st.tables[1] = Some(Arc::new(t));
            st.table_enabled[1] = true;
        }
        let t = Transfer::compile(ar, &st, Purpose::Draw).ok()?;
        let pixel_texture = c.texture.map(|(dims, env, format, linear, repeat)| {
            let format = FORMATS[format];
            let size = [4u32, if dims > 1 { 3 } else { 1 }, 1];
            let entries: Vec<Vec<f64>> = (0..(size[0] * size[1]) as usize)
                .map(|k| {
                    (0..format.components())
                        .map(|j| {
                            if k % 4 < 2 {
                                0.0
                            } else {
                                value(c, 5 * k + j + 1)
                            }
                        })
                        .collect()
                })
                .collect();
            let tex = Texture::define(ar, dims, size, format, &entries).unwrap();
            binding(ar, tex, env, linear, repeat)
        });
        let blend = c.blend.map(|(s, d, eq)| {
            Blend::prepare(
                ar,
                &BlendState {
                    src: BlendFactor::ALL[s],
                    dst: d.map_or(BlendFactor::One, |d| BlendFactor::ALL[d]),
                    equation: BlendEq::ALL[eq],
                    color: [0.3, 0.6, 0.9, 0.45],
                },
            )
        });
        Some((
            src,
            t,
            Fragment {
                pixel_texture,
                blend,
                mask: c.mask,
            },
        ))
    }

    /// Draws the cases in turn with and without skipping: equal framebuffers. Returns the
    /// fragments skipped.
    fn check(ar: &Fixed, cases: &[Case]) -> usize {
        let draws: Vec<_> = cases
            .iter()
            .filter_map(|c| draw(ar, c).map(|d| (d, c)))
            .collect();
        let mut fb = Image::filled(70, 41, Slot::Fb, [0; 4]);
        for (i, px) in fb.data.iter_mut().enumerate() {
            *px = [0, 1, 2, 3].map(|k| ar.store(value(&cases[0], 7 * i + k + 3), Slot::Fb));
        }
        let batch: Vec<PointDraw<Fixed>> = draws
            .iter()
            .map(|((src, t, frag), c)| PointDraw {
                t,
                frag,
                src,
                x0: c.pos.0,
                y0: c.pos.1,
            })
            .collect();
        let run = |tables, skip| {
            let mut out = fb.clone();
            let skipped = draw_points_with(ar, &batch, &mut out, Shortcuts { tables, skip });
            (out, skipped)
        };
        let (every, none) = run(Tables::Always, Skip::Off);
        assert_eq!(none, 0, "skipping off skips nothing");
        let (tiles, in_tiles) = run(Tables::Always, Skip::Tiles);
        assert!(
            tiles == every,
            "{in_tiles} fragments skipped in tiles changed the image: {cases:?}"
        );
        let (pixels, skipped) = run(Tables::Always, Skip::TilesAndPixels);
        assert!(
            pixels == every,
            "{skipped} fragments skipped in tiles and pixels changed the image: {cases:?}"
        );
        assert!(
            skipped >= in_tiles,
            "the pixel test adds to the tiles' skips"
        );
        // Through the code index (every draw with a test is indexed under `Tables::Always`):
        // the same pixels tested, so the same fragments skipped.
        let (indexed, by_index) = run(Tables::Always, Skip::Indexed);
        assert!(
            indexed == every,
            "{by_index} fragments skipped through the index changed the image: {cases:?}"
        );
        assert_eq!(
            by_index, skipped,
            "index and tiles skip the same fragments: {cases:?}"
        );
        let (chosen, _) = run(Tables::WhenTheyPay, Skip::Indexed);
        assert!(chosen == every, "{cases:?}");
        // With no tables there is no per-component transfer to test, except for draws without
        // any transfer.
        let (plain, _) = run(Tables::Never, Skip::TilesAndPixels);
        assert!(plain == every, "{cases:?}");
        skipped
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        #[test]
        fn skipping_noop_fragments_changes_no_pixel(
            cases in prop::collection::vec(case(), 1..4),
            p in 0..4usize,
        ) {
            let profile = ["gl8", "gl10", "gl8,round=truncate",
                "transfer=unorm10,table=unorm12,texel=unorm6,fb=unorm8,accum=s16"][p];
            check(&Fixed::new(&Profile::parse(profile).unwrap()), &cases);
        }

        /// The stretches read off 64-pixel masks are the maximal runs of live pixels, found
        /// one pixel at a time: over rows of any length (chunk ends, short last chunks) and
        /// runs of any length (inside a chunk, across one or several chunk ends, to the end).
        #[test]
        fn stretches_are_the_runs_of_live_pixels(
            runs in prop::collection::vec((any::<bool>(), 1..150usize), 0..12),
        ) {
            let live: Vec<bool> = runs.iter().flat_map(|&(l, n)| std::iter::repeat_n(l, n)).collect();
            let row: Vec<[u8; 4]> = live.iter().map(|&l| [l as u8, 0, 0, 0]).collect();
            let mut want = Vec::new();
            let mut x = 0;
            while x < live.len() {
                if live[x] {
                    let start = x;
                    while x < live.len() && live[x] {
                        x += 1;
                    }
                    want.push((start, x));
                } else {
                    x += 1;
                }
            }
            let mut got = Vec::new();
            stretches(&row, |a, b| got.push((a, b)), |px| px[0] == 0);
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn the_index_bins_codes_by_their_high_bits() {
        assert_eq!(INDEX_BINS, 64);
        for (codes, shift, bins) in [
            (2, 0, 2),
            (64, 0, 64),
            (65, 1, 33),
            (256, 2, 64),
            (4096, 6, 64),
            (65536, 10, 64),
        ] {
            assert_eq!(index_shift(codes), shift, "{codes} codes");
            assert_eq!(((codes - 1) >> shift) + 1, bins, "{codes} codes");
        }
    }

    /// A bin is live when any of its codes is, the first and the last included: R written
    /// alone, through a colour table that is zero except at a few entries.
    #[test]
    fn a_bin_is_live_when_any_of_its_codes_is() {
        let ar = Fixed::new(&Profile::gl8());
        let live_at = [128, 135, 200, 201, 202, 203, 255];
        let entries: Vec<Vec<f64>> = (0..256)
            .map(|k| vec![if live_at.contains(&k) { 0.5 } else { 0.0 }; 4])
            .collect();
        let mut st = TransferState::<Fixed>::default();
        let t = ColorTable::define(&ar, BaseFormat::Rgba, &entries, [1.0; 4], [0.0; 4]).unwrap();
        st.tables[0] = Some(Arc::new(t));
        st.table_enabled[0] = true;
        let t = Transfer::compile(&ar, &st, Purpose::Draw).unwrap();
        let lut = PointLut::build(&ar, &t, Slot::Transfer, [true; 4]).unwrap();
        let frag = Fragment {
            pixel_texture: None,
            blend: Some(add_one_one(&ar)),
            mask: [true, false, false, false],
        };
        let test = NoopTest::new(&ar, Slot::Transfer, Some(&lut), &frag, usize::MAX).unwrap();
        let live: Vec<bool> = (0..256).map(|k| !test.is_noop_at([k, 0, 0, 0])).collect();
        let want: Vec<usize> = (0..256).filter(|&k| live[k]).collect();
        assert_eq!(want, live_at, "the table's entries are its codes' transfer");
        for shift in [0, 1, 2, 3] {
            let bins = test.live_bins(0, shift);
            let expect: Vec<bool> = (0..256 >> shift)
                .map(|b| (b << shift..(b + 1) << shift).any(|k| live[k]))
                .collect();
            assert_eq!(bins, expect, "shift {shift}");
            // Components no reason reads: every bin live.
            assert!(test.live_bins(1, shift).iter().all(|&l| l));
        }
    }

    /// The live candidates of an index in any window of rows and columns are exactly the
    /// pixels there that the per-pixel test keeps, each once, whatever pair of components is
    /// indexed: here R selects a zero texel column, so the live pixels are those with R above
    /// one half and A ≠ 0.
    #[test]
    fn live_candidates_are_the_pixels_the_test_keeps() {
        let ar = Fixed::new(&Profile::gl8());
        let frag = gather_fragment(&ar, TexFilter::Nearest);
        let (w, h) = (23u32, 17u32);
        let mut src = Image::filled(w, h, Slot::Transfer, [0; 4]);
        for (i, px) in src.data.iter_mut().enumerate() {
            // R and A from different hashes of the position: live pixels scattered.
            // No live pixel in the first three rows and the last two (A = 0 there, and R in
            // bins of codes below 64, all of whose codes are no-ops).
            let y = i / w as usize;
            let edge = y < 3 || y + 2 >= h as usize;
            let r = ((i * 37 + 11) % if edge { 64 } else { 256 }) as u16;
            let a = if edge {
                0
            } else {
                ((i * 101 + 3) % 7) as u16 * 40
            };
            *px = [r, (i % 256) as u16, 0, a];
        }
        let test = NoopTest::new(&ar, Slot::Transfer, None, &frag, usize::MAX).unwrap();
        let want: Vec<Vec<u32>> = (0..h)
            .map(|y| {
                (0..w)
                    .filter(|&x| {
                        let px = src.at(x, y);
                        let live = !test.is_noop_at(px.map(|c| c as usize));
                        // Away from the column boundary the answer is plain.
                        if px[0] <= 100 || px[3] == 0 {
                            assert!(!live, "{px:?}");
                        } else if px[0] >= 160 {
                            assert!(live, "{px:?}");
                        }
                        live
                    })
                    .collect()
            })
            .collect();
        let n: usize = want.iter().map(Vec::len).sum();
        assert!(n > 50 && n < (w * h) as usize - 50, "{n} live pixels");
        for comps in [[0, 1], [0, 3], [3, 0], [1, 2]] {
            let index = CodeIndex::build(&ar, &src, comps).unwrap();
            let shift = index_shift(256);
            let bins = comps.map(|c| test.live_bins(c, shift));
            let cands = index.candidates((&bins[0], &bins[1]));
            // The row range holds every live pixel; indexed by R, it is tight (rows 0–2 and
            // the last two have no candidate).
            let (first, end) = cands.rows();
            let holding: Vec<usize> = (0..h as usize).filter(|&y| !want[y].is_empty()).collect();
            assert!(first <= holding[0] && end > holding[holding.len() - 1]);
            if comps.contains(&0) {
                assert_eq!((first, end), (3, h as usize - 2));
            }
            // Windows of rows and columns that cut buckets at their first, middle and last rows.
            let (wu, hu) = (w as usize, h as usize);
            for rows in [(0, hu), (4, 9), (3, 4), (hu - 3, hu), (8, 8)] {
                for cols in [(0, wu), (5, 17), (0, 1), (wu - 1, wu)] {
                    let mut got = Vec::new();
                    cands.for_each_live(&ar, &test, rows, cols, |p| {
                        let (x, y) = (p.yx & 0xffff, p.yx >> 16);
                        assert_eq!(p.px, src.at(x, y), "the samples travel with the pixel");
                        got.push((y, x));
                    });
                    got.sort_unstable();
                    let expect: Vec<(u32, u32)> = (rows.0..rows.1)
                        .flat_map(|y| want[y].iter().map(move |&x| (y as u32, x)))
                        .filter(|&(_, x)| (cols.0..cols.1).contains(&(x as usize)))
                        .collect();
                    assert_eq!(got, expect, "rows {rows:?}, columns {cols:?}, by {comps:?}");
                }
            }
        }
    }

    /// The generator above must give cases where skipping happens, or the property says
    /// nothing: over a fixed sample of its cases, a good share of draws skip fragments.
    #[test]
    fn the_property_exercises_skipping() {
        use proptest::strategy::ValueTree;
        use proptest::test_runner::TestRunner;
        let ar = Fixed::new(&Profile::gl8());
        let mut runner = TestRunner::deterministic();
        let strategy = case();
        let skipping = (0..200)
            .filter(|_| {
                let c = strategy.new_tree(&mut runner).unwrap().current();
                check(&ar, std::slice::from_ref(&c)) > 0
            })
            .count();
        assert!(
            skipping >= 30,
            "only {skipping} of 200 cases skipped anything"
        );
    }

    /// ONE/ONE additive blending: a zero source keeps the destination.
    fn add_one_one(ar: &Fixed) -> Blend<Fixed> {
        let state = BlendState {
            src: BlendFactor::One,
            dst: BlendFactor::One,
            equation: BlendEq::Add,
            color: [0.0; 4],
        };
        Blend::prepare(ar, &state)
    }

    /// A gather pass's fragment state in miniature: R selects one of two texel columns of an
    /// alpha texture (0 then 1), MODULATE into A, ONE/ONE blending through an alpha-only mask.
    fn gather_fragment(ar: &Fixed, filter: TexFilter) -> Fragment<Fixed> {
        let tex =
            Texture::define(ar, 1, [2, 1, 1], BaseFormat::Alpha, &[vec![0.0], vec![1.0]]).unwrap();
        Fragment {
            pixel_texture: Some(PixelTexture::new(
                ar,
                Arc::new(tex),
                TexEnv::Modulate,
                filter,
                Wrap::ClampToEdge,
            )),
            blend: Some(add_one_one(ar)),
            mask: [false, false, false, true],
        }
    }

    /// Stage 6's pass in miniature: the packed source's R selects a texel column, half the
    /// columns are 0, MODULATE into A, ONE/ONE blending through an alpha-only mask. The tiles
    /// whose R lands on a zero column are skipped by the tile test, and only those; the
    /// pixel test skips every zero pixel, in tiles that also hold live ones. The counts follow
    /// from the source's construction: checkerboards of tiles, of blocks, and of squares of 1
    /// and 3 pixels (which leave no tile all zero).
    #[test]
    fn a_gather_pass_skips_exactly_the_zero_tiles_and_pixels() {
        let ar = Fixed::new(&Profile::gl8());
        let frag = gather_fragment(&ar, TexFilter::Linear);
        let t = Transfer::none();
        let side = 2 * BLOCK * TILE_W; // 2×2 blocks
        for square in [TILE_W, BLOCK * TILE_W, 1, 3] {
            // R = 0.1 (texel column 0 of 2: zero) on the even squares of a checkerboard of
            // `square` pixels, else R = 0.9 (column 1: one); A = 0.5 everywhere.
            let even = |x: usize, y: usize| (x / square + y / square).is_multiple_of(2);
            let mut src = Image::filled(side as u32, side as u32, Slot::Transfer, [0; 4]);
            for (i, px) in src.data.iter_mut().enumerate() {
                let r = if even(i % side, i / side) { 0.1 } else { 0.9 };
                *px = [r, 0.5, 0.0, 0.5].map(|v| ar.store(v, Slot::Transfer));
            }
            let draw = PointDraw {
                t: &t,
                frag: &frag,
                src: &src,
                x0: 0,
                y0: 0,
            };
            let fb = Image::filled(side as u32, side as u32, Slot::Fb, [0, 0, 0, 7]);
            let run = |skip| {
                let mut out = fb.clone();
                let sc = Shortcuts {
                    tables: Tables::WhenTheyPay,
                    skip,
                };
                let n = draw_points_with(&ar, std::slice::from_ref(&draw), &mut out, sc);
                (out, n)
            };
            let (off, _) = run(Skip::Off);
            let zero_pixels = (0..side * side)
                .filter(|&i| even(i % side, i / side))
                .count();
            // Squares of whole tiles: the zero ones are whole tiles; smaller squares: none is.
            let zero_tiles = if square % TILE_W == 0 { zero_pixels } else { 0 };
            for (skip, want) in [
                (Skip::Tiles, zero_tiles),
                (Skip::TilesAndPixels, zero_pixels),
                (Skip::Indexed, zero_pixels),
            ] {
                let (on, skipped) = run(skip);
                assert!(on == off, "{skip:?}, squares of {square}");
                assert_eq!(skipped, want, "{skip:?}, squares of {square}");
                // The live half did change (A = 7 + 0.5·1 rounded), the rest did not.
                for (i, px) in on.data.iter().enumerate() {
                    let want = if even(i % side, i / side) { 7 } else { 7 + 128 };
                    assert_eq!(px[3], want, "pixel {i}, {skip:?}, squares of {square}");
                }
            }
        }
    }
}
