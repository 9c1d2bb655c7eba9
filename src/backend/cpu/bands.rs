//! Point draws run in bands: each band of framebuffer rows gets every draw of a batch in
//! program order (with the batch's glAccum and glClear in their places) while it is in cache,
//! the bands in parallel; a draw's fragments that cannot change the framebuffer are culled
//! by source tile ([`crate::backend::cull`]) before any is computed.

use super::*;

/// How [`draw_points_in_bands`] splits the framebuffer rows into bands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
pub(super) enum Banding {
    /// Bands of at least [`MIN_TASK`] pixels, and few enough that visiting every draw once
    /// per band costs little next to the fragments computed ([`BAND_VISIT`]).
    Auto,
    /// Bands of this many pixels or more (tests split tiny images into many bands).
    AtLeast(usize),
}

/// About what a draw's visit of a band costs, in fragments computed: a batch gets at most
/// one band per this many of its fragments per draw (and at least one per thread).
pub(super) const BAND_VISIT: usize = 256;

/// [`draw_points_with`] in bands chosen by `banding`, run in parallel.
#[allow(clippy::too_many_arguments)]
pub(super) fn draw_points_in_bands<Ar: Arith>(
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
pub(super) struct Scratch<S> {
    px: [[S; 4]; SPAN],
    texels: [[S; 4]; SPAN],
    /// The scattered fragments of [`PreparedDraw::live_pixels`], gathered into a span: their
    /// source pixels, framebuffer pixels and where those go back.
    gathered: Box<Gathered<S>>,
}

pub(super) struct Gathered<S> {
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
pub(super) enum DrawCull<'t, S> {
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
pub(super) struct SourceCull<'a, Ar: Arith> {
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
pub(super) struct LiveTiles<'t> {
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
pub(super) struct DrawSetup<'a, Ar: Arith> {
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
pub(super) struct PreparedDraw<'a, 'b, Ar: Arith> {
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
