//! The pixel-transfer pipeline: the one place that fixes the order of the imaging stages
//! (GL 1.2.1 §3.6.5, figure 3.7 with the imaging subset):
//!
//! 1. scale and bias → pixel maps (MAP_COLOR, §3.6.5 "RGBA to RGBA Lookup") → 2. colour table → 3. convolution → post-convolution scale and bias →
//! 4. post-convolution colour table → 5. colour matrix → post-colour-matrix scale and bias →
//! 6. post-colour-matrix colour table → 7. histogram, minmax → 8. final clamp to [0,1].
//!
//! [`Transfer::compile`] turns the current GL state into the list of stages that actually run:
//! disabled stages and identities (scale 1 bias 0, the identity matrix, a clamp the transfer
//! format already applies) are not in the list.

pub mod draw;

use crate::arith::{Arith, Slot};
use crate::ops::color_matrix::{ColorMatrix, IDENTITY};
use crate::ops::color_table::ColorTable;
use crate::ops::convolution::Filter;
use crate::ops::gl::{BorderMode, PixelMapTarget};
use crate::ops::scale_bias::{ScaleBias, ScaleBiasState};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Why pixels pass through the transfer pipeline; it decides which convolution applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    /// glDrawPixels.
    Draw,
    /// glCopyPixels.
    Copy,
    /// glReadPixels.
    Read,
    /// glTexImage1D: only CONVOLUTION_1D applies.
    Texture1D,
    /// glTexImage2D: 2D and separable filters apply.
    Texture2D,
}

/// The pixel-transfer part of the GL state.
#[derive(Clone, Debug)]
pub struct TransferState<Ar: Arith> {
    pub scale_bias: ScaleBiasState,
    pub post_convolution: ScaleBiasState,
    pub post_color_matrix: ScaleBiasState,
    /// MAP_COLOR: the pixel maps run after the first scale and bias.
    pub map_color: bool,
    /// PIXEL_MAP_R_TO_R … A_TO_A ([`crate::ops::pixel_map`]); `None` is the initial map (size 1,
    /// entry 0).
    pub pixel_maps: [Option<Arc<ColorTable<Ar>>>; 4],
    /// COLOR_TABLE, POST_CONVOLUTION_COLOR_TABLE, POST_COLOR_MATRIX_COLOR_TABLE.
    pub tables: [Option<Arc<ColorTable<Ar>>>; 3],
    pub table_enabled: [bool; 3],
    /// CONVOLUTION_1D, CONVOLUTION_2D, SEPARABLE_2D.
    pub filters: [Option<Arc<Filter<Ar>>>; 3],
    pub filter_enabled: [bool; 3],
    /// CONVOLUTION_BORDER_MODE and CONVOLUTION_BORDER_COLOR of each convolution target (1D, 2D,
    /// separable), as GL keeps them; the colour is not clamped (GL 1.2.1 §3.6.3).
    pub border_mode: [BorderMode; 3],
    pub border_color: [[f64; 4]; 3],
    pub color_matrix: [[f64; 4]; 4],
    pub histogram: bool,
    pub histogram_width: usize,
    pub histogram_sink: bool,
    pub minmax: bool,
    pub minmax_sink: bool,
}

impl<Ar: Arith> Default for TransferState<Ar> {
    fn default() -> Self {
        TransferState {
            scale_bias: ScaleBiasState::default(),
            post_convolution: ScaleBiasState::default(),
            post_color_matrix: ScaleBiasState::default(),
            map_color: false,
            pixel_maps: [None, None, None, None],
            tables: [None, None, None],
            table_enabled: [false; 3],
            filters: [None, None, None],
            filter_enabled: [false; 3],
            border_mode: [BorderMode::Reduce; 3],
            border_color: [[0.0; 4]; 3],
            color_matrix: IDENTITY,
            histogram: false,
            histogram_width: 256,
            histogram_sink: false,
            minmax: false,
            minmax_sink: false,
        }
    }
}

/// A transfer stage that did not run, and why ([`Transfer::dropped`]).
pub type Dropped = (&'static str, &'static str);

/// `a, b (disabled); c (identity)`: dropped stages grouped by reason, in pipeline order.
pub fn describe_dropped(d: &[Dropped]) -> String {
    let mut reasons: Vec<&str> = Vec::new();
    for (_, r) in d {
        if !reasons.contains(r) {
            reasons.push(r);
        }
    }
    reasons
        .iter()
        .map(|r| {
            let names: Vec<&str> = d.iter().filter(|x| x.1 == *r).map(|x| x.0).collect();
            format!("{} ({r})", names.join(", "))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// A per-pixel stage.
#[derive(Clone, Debug)]
pub enum PointStage<Ar: Arith> {
    ScaleBias(ScaleBias<Ar>, &'static str),
    ColorTable(Arc<ColorTable<Ar>>, &'static str),
    ColorMatrix(ColorMatrix<Ar>),
}

impl<Ar: Arith> PointStage<Ar> {
    #[inline]
    pub fn apply(&self, ar: &Ar, px: &mut [Ar::S; 4]) {
        match self {
            PointStage::ScaleBias(sb, _) => sb.apply(ar, px),
            PointStage::ColorTable(t, _) => t.apply(ar, px),
            PointStage::ColorMatrix(m) => m.apply(ar, px),
        }
    }
    /// [`PointStage::apply`] over a span of pixels, choosing the stage's formula once.
    #[inline]
    pub fn apply_span(&self, ar: &Ar, span: &mut [[Ar::S; 4]]) {
        match self {
            PointStage::ScaleBias(sb, _) => span.iter_mut().for_each(|px| sb.apply(ar, px)),
            PointStage::ColorTable(t, _) => span.iter_mut().for_each(|px| t.apply(ar, px)),
            PointStage::ColorMatrix(m) => m.apply_span(ar, span),
        }
    }
    /// Component `c` of [`PointStage::apply`] on its own: a scale/bias or colour table acts
    /// on each component alone (a colour matrix mixes them and has no such form).
    #[inline]
    fn apply_component(&self, ar: &Ar, c: usize, v: Ar::S) -> Ar::S {
        match self {
            PointStage::ScaleBias(sb, _) => sb.apply_component(ar, c, v),
            PointStage::ColorTable(t, _) => t.apply_component(ar, c, v),
            PointStage::ColorMatrix(_) => unreachable!("a colour matrix mixes components"),
        }
    }

    /// What the stage does to component `c`, as a [`PlaneKey`]'s part.
    fn key(&self, c: usize) -> StageKey {
        match self {
            PointStage::ScaleBias(sb, _) => {
                let (s, b) = sb.state_of(c);
                StageKey::ScaleBias(s.to_bits(), b.to_bits())
            }
            PointStage::ColorTable(t, _) => StageKey::ColorTable(Arc::as_ptr(t) as usize),
            PointStage::ColorMatrix(_) => unreachable!("a colour matrix mixes components"),
        }
    }
    pub fn name(&self) -> String {
        match self {
            PointStage::ScaleBias(_, n) => n.to_string(),
            PointStage::ColorTable(t, n) if t.map_of.is_some() => format!("{n} ({})", t.width),
            PointStage::ColorTable(t, n) => format!("{n} ({} × {})", t.width, t.format.name()),
            PointStage::ColorMatrix(_) => "color_matrix".into(),
        }
    }
}

/// The per-pixel stages of a point draw tabulated per component over the sample codes of an
/// integer profile (tiny-skia's lowp idea, made exact by construction): scale/bias and colour
/// tables act on each component alone, so the run of them before the colour matrix, with the
/// conversion from the source's slot, is a function of one code per component and becomes one
/// load; likewise the run after the matrix (with the final clamp). The matrix, which mixes
/// components, stays a stage. Each table holds the stages' own results, so a lookup equals the
/// stage list exactly.
#[derive(Debug)]
pub struct PointLut<'t, Ar: Arith> {
    /// Indexed by the source sample's code: convert to the transfer slot, then the stages
    /// before the matrix (all of them when there is none).
    pre: CodeMap<Ar>,
    /// The colour matrix and the table of what follows it, indexed by transfer code.
    matrix: Option<(&'t ColorMatrix<Ar>, CodeMap<Ar>)>,
}

/// One component's transfer in a [`PointLut`] ([`PointLut::component_map`]).
#[derive(Clone, Copy, Debug)]
pub enum ComponentMap<'a, S> {
    /// `plane[code of the source sample]` is the transfer sample.
    Table(&'a [S]),
    /// The source sample is the transfer sample.
    Unchanged,
}

/// A per-component table of the components it changes (identity and unneeded components are
/// left out of the loop), one plane per component.
#[derive(Debug)]
struct CodeMap<Ar: Arith> {
    planes: Vec<(usize, Arc<[Ar::S]>)>,
    /// When three or four components have planes: a plane for every component, the other's
    /// the identity (`from_code(k)` at code `k`, what a copy stores), so that a pixel's four
    /// lookups are one pass of independent loads instead of a copy and a pass per plane
    /// (gl8 scale/bias at 512², three planes: 327 → 302 µs). With one or two planes the copy
    /// and passes load less (a gather pass of `caustics.pipe` has two: giving it four made
    /// 512² frames 3 % slower).
    every: Option<[Arc<[Ar::S]>; 4]>,
}

/// What one component's run of per-component stages does, as a key: equal keys make equal
/// planes. A scale/bias is its GL state's two values for the component (bit for bit), a colour
/// table its identity (the same `Arc`: keys are only compared while the tables live).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct PlaneKey {
    from: Slot,
    codes: usize,
    component: usize,
    clamp: bool,
    stages: Vec<StageKey>,
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum StageKey {
    ScaleBias(u64, u64),
    ColorTable(usize),
}

/// The planes of the [`PointLut`]s of one batch of draws, shared by their keys: a gather pass
/// of `caustics.pipe` has its own scale and bias, but its red plane is its column's and its
/// green plane its row's: a 512² frame's 1,400 passes make 76 planes, not 2,800. `None`
/// is a component whose transfer is the identity. Only for the lifetime of the batch's
/// transfers (a [`StageKey::ColorTable`] is a pointer).
#[derive(Debug)]
pub struct PlaneCache<Ar: Arith>(Mutex<Planes<Ar::S>>);

type Planes<S> = HashMap<PlaneKey, Option<Arc<[S]>>>;

impl<Ar: Arith> Default for PlaneCache<Ar> {
    fn default() -> Self {
        PlaneCache(Mutex::new(HashMap::new()))
    }
}

impl<Ar: Arith> CodeMap<Ar> {
    /// The planes of the `needed` components for `codes` codes of slot `from` through
    /// `stages` (none of them a colour matrix) and, with `clamp`, the final clamp; with a
    /// `cache`, planes made before under the same key are shared.
    fn build(
        ar: &Ar,
        codes: usize,
        from: Slot,
        stages: &[&PointStage<Ar>],
        clamp: bool,
        needed: [bool; 4],
        cache: Option<&PlaneCache<Ar>>,
    ) -> Self {
        let plane = |c: usize| {
            let table: Vec<Ar::S> = (0..codes)
                .map(|k| {
                    let mut v = ar.convert(ar.from_code(k), from, Slot::Transfer);
                    for s in stages {
                        v = s.apply_component(ar, c, v);
                    }
                    if clamp { ar.clamp_unit(v) } else { v }
                })
                .collect();
            // A component whose every entry is its own code needs no lookup (source and
            // transfer samples of equal codes are equal values only when the conversion is
            // the identity).
            let identity = ar.convert_is_identity(from, Slot::Transfer)
                && table.iter().enumerate().all(|(k, &e)| e == ar.from_code(k));
            (!identity).then(|| Arc::from(table))
        };
        let planes = (0..4)
            .filter(|&c| needed[c])
            .filter_map(|c| {
                let made = match cache {
                    None => plane(c),
                    Some(PlaneCache(map)) => {
                        let key = PlaneKey {
                            from,
                            codes,
                            component: c,
                            clamp,
                            stages: stages.iter().map(|s| s.key(c)).collect(),
                        };
                        let known = map.lock().expect("plane cache").get(&key).cloned();
                        match known {
                            Some(p) => p,
                            None => {
                                let p = plane(c);
                                map.lock().expect("plane cache").insert(key, p.clone());
                                p
                            }
                        }
                    }
                };
                Some((c, made?))
            })
            .collect::<Vec<_>>();
        let every = (planes.len() >= 3).then(|| {
            let identity = Self::identity(ar, codes, cache);
            std::array::from_fn(|c| {
                planes
                    .iter()
                    .find(|(pc, _)| *pc == c)
                    .map_or_else(|| identity.clone(), |(_, p)| p.clone())
            })
        });
        CodeMap { planes, every }
    }

    /// The plane of `codes` entries that maps each code to its own sample, shared through
    /// `cache` under the key of no stage and component 4 (no real component's).
    fn identity(ar: &Ar, codes: usize, cache: Option<&PlaneCache<Ar>>) -> Arc<[Ar::S]> {
        let make = || Arc::from((0..codes).map(|k| ar.from_code(k)).collect::<Vec<_>>());
        let Some(PlaneCache(map)) = cache else {
            return make();
        };
        let key = PlaneKey {
            from: Slot::Transfer,
            codes,
            component: 4,
            clamp: false,
            stages: Vec::new(),
        };
        map.lock()
            .expect("plane cache")
            .entry(key)
            .or_insert_with(|| Some(make()))
            .clone()
            .expect("the identity plane is stored as Some")
    }

    #[inline]
    fn apply_span(&self, ar: &Ar, span: &mut [[Ar::S; 4]]) {
        for (c, plane) in &self.planes {
            let c = *c;
            for px in span.iter_mut() {
                px[c] = plane[ar.code(px[c])];
            }
        }
    }

    /// `out[i][c] = table(src[i][c])` for the components in the table; `out` already holds
    /// `src`'s values for the rest. Reading the codes from `src` rather than from `out` keeps
    /// each lookup from waiting on the copy just stored there.
    #[inline]
    fn apply_from(&self, ar: &Ar, src: &[[Ar::S; 4]], out: &mut [[Ar::S; 4]]) {
        // Every component: one pass, a pixel's four loads independent of one another.
        if let Some([r, g, b, a]) = &self.every {
            let (r, g, b, a) = (&r[..], &g[..], &b[..], &a[..]);
            for (o, s) in out.iter_mut().zip(src) {
                *o = [
                    r[ar.code(s[0])],
                    g[ar.code(s[1])],
                    b[ar.code(s[2])],
                    a[ar.code(s[3])],
                ];
            }
            return;
        }
        for (c, plane) in &self.planes {
            let c = *c;
            for (o, s) in out.iter_mut().zip(src) {
                o[c] = plane[ar.code(s[c])];
            }
        }
    }
}

impl<'t, Ar: Arith> PointLut<'t, Ar> {
    /// The tables for a point-only transfer `t` reading samples of slot `from`, computing the
    /// components in `needed` (the others are left as read and must not be used; a colour
    /// matrix reads every component, so before one all are computed). `None` in float
    /// profiles.
    pub fn build(ar: &Ar, t: &'t Transfer<Ar>, from: Slot, needed: [bool; 4]) -> Option<Self> {
        Self::build_with(ar, t, from, needed, None)
    }

    /// [`PointLut::build`], sharing the planes of a batch's tables through `cache`.
    pub fn build_with(
        ar: &Ar,
        t: &'t Transfer<Ar>,
        from: Slot,
        needed: [bool; 4],
        cache: Option<&PlaneCache<Ar>>,
    ) -> Option<Self> {
        debug_assert!(t.is_point_only());
        let source_codes = ar.slot_codes(from)?;
        let codes = ar.transfer_codes()?;
        let stages: Vec<&'t PointStage<Ar>> = t.before_conv.iter().chain(&t.after_conv).collect();
        let m = stages
            .iter()
            .position(|s| matches!(s, PointStage::ColorMatrix(_)));
        Some(match m {
            None => PointLut {
                pre: CodeMap::build(
                    ar,
                    source_codes,
                    from,
                    &stages,
                    t.final_clamp,
                    needed,
                    cache,
                ),
                matrix: None,
            },
            Some(i) => {
                let PointStage::ColorMatrix(cm) = stages[i] else {
                    unreachable!()
                };
                PointLut {
                    pre: CodeMap::build(
                        ar,
                        source_codes,
                        from,
                        &stages[..i],
                        false,
                        [true; 4],
                        cache,
                    ),
                    matrix: Some((
                        cm,
                        CodeMap::build(
                            ar,
                            codes,
                            Slot::Transfer,
                            &stages[i + 1..],
                            t.final_clamp,
                            needed,
                            cache,
                        ),
                    )),
                }
            }
        })
    }

    /// How component `c` of a source sample becomes a transfer sample when it depends on that
    /// component alone: through a table indexed by the source code, or unchanged. `None` when
    /// a colour matrix mixes the components. Only meaningful for the components in the
    /// `needed` the table was built for.
    pub fn component_map(&self, c: usize) -> Option<ComponentMap<'_, Ar::S>> {
        if self.matrix.is_some() {
            return None;
        }
        Some(match self.pre.planes.iter().find(|(k, _)| *k == c) {
            Some((_, plane)) => ComponentMap::Table(plane),
            None => ComponentMap::Unchanged,
        })
    }

    /// The number of table entries [`PointLut::build`] evaluates for `t` from slot `from`.
    pub fn cost(ar: &Ar, t: &Transfer<Ar>, from: Slot) -> Option<usize> {
        let mut n = ar.slot_codes(from)?;
        if t.after_conv
            .iter()
            .any(|s| matches!(s, PointStage::ColorMatrix(_)))
        {
            n += ar.transfer_codes()?;
        }
        Some(n)
    }

    /// The transfer of a span of source samples `src` (slot `from`) to transfer samples in
    /// `out`, which holds a copy of `src`.
    #[inline]
    pub fn apply_from(&self, ar: &Ar, src: &[[Ar::S; 4]], out: &mut [[Ar::S; 4]]) {
        self.pre.apply_from(ar, src, out);
        self.finish_span(ar, out);
    }

    /// The transfer of source samples `src` into `out` (whatever `out` held): a copy of `src`
    /// first only when the tables leave some component as read.
    #[inline]
    pub fn transfer(&self, ar: &Ar, src: &[[Ar::S; 4]], out: &mut [[Ar::S; 4]]) {
        if self.pre.every.is_none() {
            out.copy_from_slice(src);
        }
        self.apply_from(ar, src, out);
    }

    #[inline]
    fn finish_span(&self, ar: &Ar, span: &mut [[Ar::S; 4]]) {
        if let Some((m, post)) = &self.matrix {
            m.apply_span(ar, span);
            post.apply_span(ar, span);
        }
    }
}

/// The convolution stage of a compiled pipeline.
#[derive(Clone, Debug)]
pub struct ConvStage<Ar: Arith> {
    pub filter: Arc<Filter<Ar>>,
    pub mode: BorderMode,
    pub border: [Ar::S; 4],
    pub name: &'static str,
}

/// A CONVOLUTION_BORDER_COLOR component as a transfer sample. GL does not clamp it: where the
/// transfer format clamps (unorm) it is stored like any pixel, clamped and rounded; where it
/// does not (f32, f64) it keeps its value, as float pixel data does ([`Arith::store_float`]).
pub fn border_sample<Ar: Arith>(ar: &Ar, v: f64) -> Ar::S {
    ar.store_float(v, Slot::Transfer)
}

/// The stages that run for one draw, copy, read or texture definition, in GL order.
#[derive(Clone, Debug)]
pub struct Transfer<Ar: Arith> {
    pub before_conv: Vec<PointStage<Ar>>,
    pub conv: Option<ConvStage<Ar>>,
    pub after_conv: Vec<PointStage<Ar>>,
    pub histogram: Option<usize>,
    pub minmax: bool,
    /// Histogram or minmax sink: no pixels leave the pipeline.
    pub sink: bool,
    /// Final conversion: clamp to [0,1], after histogram and minmax.
    pub final_clamp: bool,
}

impl<Ar: Arith> Transfer<Ar> {
    pub fn compile(ar: &Ar, st: &TransferState<Ar>, purpose: Purpose) -> Result<Self, String> {
        let scale_bias = |s: &ScaleBiasState, name| -> Result<Option<PointStage<Ar>>, String> {
            Ok(if s.is_identity() {
                None
            } else {
                Some(PointStage::ScaleBias(ScaleBias::prepare(ar, s)?, name))
            })
        };
        let table = |k: usize, name| -> Option<PointStage<Ar>> {
            match (&st.tables[k], st.table_enabled[k]) {
                (Some(t), true) => Some(PointStage::ColorTable(t.clone(), name)),
                _ => None,
            }
        };
        let mut before = Vec::new();
        before.extend(scale_bias(&st.scale_bias, "scale_bias")?);
        if st.map_color {
            for (c, m) in st.pixel_maps.iter().enumerate() {
                let target = PixelMapTarget::of(c);
                let map = match m {
                    Some(m) => m.clone(),
                    None => Arc::new(crate::ops::pixel_map::initial(ar, target)),
                };
                before.push(PointStage::ColorTable(map, target.name()));
            }
        }
        before.extend(table(0, "color_table"));

        // Which filter applies: CONVOLUTION_1D only to 1D textures; for the rest 2D takes
        // precedence over SEPARABLE_2D when both are enabled (docs/pipeline.md).
        let pick = |k: usize| st.filters[k].as_ref().filter(|_| st.filter_enabled[k]);
        let chosen = match purpose {
            Purpose::Texture1D => pick(0).map(|f| (f, 0, "convolution_1d")),
            _ => pick(1)
                .map(|f| (f, 1, "convolution_2d"))
                .or_else(|| pick(2).map(|f| (f, 2, "separable_2d"))),
        };
        // The border state is the chosen target's own. The colour is stored in the transfer
        // format like a pixel (a unorm format clamps it there; a float one keeps it as set).
        let conv = chosen.map(|(filter, k, name)| ConvStage {
            filter: filter.clone(),
            mode: st.border_mode[k],
            border: [0, 1, 2, 3].map(|c| border_sample(ar, st.border_color[k][c])),
            name,
        });

        let mut after = Vec::new();
        // POST_CONVOLUTION scale/bias has no enable of its own: it applies whenever it is not an
        // identity, whether or not a filter ran (as in Mesa; docs/pipeline.md).
        after.extend(scale_bias(
            &st.post_convolution,
            "post_convolution_scale_bias",
        )?);
        after.extend(table(1, "post_convolution_color_table"));
        if st.color_matrix != IDENTITY {
            after.push(PointStage::ColorMatrix(ColorMatrix::prepare(
                ar,
                &st.color_matrix,
            )?));
        }
        after.extend(scale_bias(
            &st.post_color_matrix,
            "post_color_matrix_scale_bias",
        )?);
        after.extend(table(2, "post_color_matrix_color_table"));
        Ok(Transfer {
            // A unorm transfer format has clamped after every stage already.
            final_clamp: !ar.transfer_clamps(),
            before_conv: before,
            conv,
            after_conv: after,
            histogram: st.histogram.then_some(st.histogram_width),
            // A histogram that sinks its pixels ends pixel transfer (GL 1.2.1 §3.6.5): they
            // never reach minmax, which comes after it.
            minmax: st.minmax && !(st.histogram && st.histogram_sink),
            sink: (st.histogram && st.histogram_sink) || (st.minmax && st.minmax_sink),
        })
    }

    /// The GL transfer stages that the program configured but that do not run for this state
    /// and purpose, each with the reason (`--explain`): an identity (scale/bias, colour matrix),
    /// a bound table or filter that is disabled, enabled with nothing bound, shadowed by another
    /// filter, or a final clamp the transfer format already applies. Stages that are simply off
    /// (disabled with nothing bound, histogram and minmax disabled) are left out. Every stage
    /// listed here is one [`Transfer::compile`] leaves out.
    pub fn dropped(ar: &Ar, st: &TransferState<Ar>, purpose: Purpose) -> Vec<Dropped> {
        let mut v = Vec::new();
        let sb = |v: &mut Vec<Dropped>, s: &ScaleBiasState, name| {
            if s.is_identity() {
                v.push((name, "identity"));
            }
        };
        let table =
            |v: &mut Vec<Dropped>, k: usize, name| match (&st.tables[k], st.table_enabled[k]) {
                (Some(_), true) => {}
                (None, true) => v.push((name, "enabled but no table bound")),
                (Some(_), false) => v.push((name, "bound but disabled")),
                (None, false) => {}
            };
        sb(&mut v, &st.scale_bias, "scale_bias");
        if !st.map_color && st.pixel_maps.iter().any(Option::is_some) {
            v.push(("pixel_map", "defined but map_color is off"));
        }
        table(&mut v, 0, "color_table");
        let on = |k: usize| st.filters[k].is_some() && st.filter_enabled[k];
        let names = ["convolution_1d", "convolution_2d", "separable_2d"];
        for (k, name) in names.into_iter().enumerate() {
            let applies = match purpose {
                Purpose::Texture1D => k == 0,
                _ => k != 0,
            };
            let reason = if !st.filter_enabled[k] {
                if st.filters[k].is_none() {
                    continue;
                }
                "bound but disabled"
            } else if st.filters[k].is_none() {
                "enabled but no filter bound"
            } else if !applies {
                if k == 0 {
                    "applies to 1D textures only"
                } else {
                    "does not apply to 1D textures"
                }
            } else if k == 2 && on(1) {
                "convolution_2d takes precedence"
            } else {
                continue;
            };
            v.push((name, reason));
        }
        sb(&mut v, &st.post_convolution, "post_convolution_scale_bias");
        table(&mut v, 1, "post_convolution_color_table");
        if st.color_matrix == IDENTITY {
            v.push(("color_matrix", "identity"));
        }
        sb(
            &mut v,
            &st.post_color_matrix,
            "post_color_matrix_scale_bias",
        );
        table(&mut v, 2, "post_color_matrix_color_table");
        if ar.transfer_clamps() {
            v.push(("final_clamp", "unorm format clamps already"));
        }
        v
    }

    /// Stage names in execution order, for `--explain` and timings.
    pub fn stage_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.before_conv.iter().map(PointStage::name).collect();
        if let Some(c) = &self.conv {
            v.push(format!(
                "{} ({}×{} {}, {:?})",
                c.name,
                c.filter.width,
                c.filter.height,
                c.filter.format.name(),
                c.mode
            ));
        }
        v.extend(self.after_conv.iter().map(PointStage::name));
        if let Some(w) = self.histogram {
            v.push(format!("histogram ({w})"));
        }
        if self.minmax {
            v.push("minmax".into());
        }
        if self.final_clamp {
            v.push("final_clamp".into());
        }
        v
    }

    /// No transfer stages at all (what fragments of an already transferred image pass through).
    pub fn none() -> Self {
        Transfer {
            before_conv: Vec::new(),
            conv: None,
            after_conv: Vec::new(),
            histogram: None,
            minmax: false,
            sink: false,
            final_clamp: false,
        }
    }

    /// Only per-pixel stages: no convolution (neighbours) and no histogram or minmax (which see
    /// every pixel, clipped or not), so the transfer can be fused with the fragment operations.
    pub fn is_point_only(&self) -> bool {
        self.conv.is_none() && self.histogram.is_none() && !self.minmax && !self.sink
    }

    /// True when nothing in the list changes a pixel.
    pub fn is_empty(&self) -> bool {
        self.before_conv.is_empty()
            && self.conv.is_none()
            && self.after_conv.is_empty()
            && !self.final_clamp
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    fn names<Ar: Arith>(
        ar: &Ar,
        st: &TransferState<Ar>,
        purpose: Purpose,
    ) -> (Vec<String>, Vec<Dropped>) {
        let t = Transfer::compile(ar, st, purpose).unwrap();
        (t.stage_names(), Transfer::dropped(ar, st, purpose))
    }

    /// No stage is both run and reported dropped, and what the state configured is accounted for.
    #[test]
    fn dropped_stages_are_exactly_those_configured_but_not_run() {
        let ar = Fixed::new(&Profile::preset("gl8").unwrap());
        let table = Arc::new(
            ColorTable::define(
                &ar,
                crate::ops::gl::Format::Luminance,
                &[vec![0.0], vec![1.0]],
                [1.0; 4],
                [0.0; 4],
            )
            .unwrap(),
        );
        let mut st = TransferState::<Fixed>::default();
        st.tables[0] = Some(table.clone());
        st.table_enabled[2] = true; // enabled, nothing bound
        st.scale_bias.scale = [2.0, 1.0, 1.0, 1.0];
        let (ran, dropped) = names(&ar, &st, Purpose::Draw);
        let dropped_names: Vec<&str> = dropped.iter().map(|d| d.0).collect();
        for d in &dropped_names {
            assert!(
                !ran.iter().any(|r| r.starts_with(d)),
                "{d} ran and was dropped: {ran:?}"
            );
        }
        assert!(ran.iter().any(|r| r == "scale_bias"));
        assert!(dropped.contains(&("color_table", "bound but disabled")));
        assert!(dropped.contains(&(
            "post_color_matrix_color_table",
            "enabled but no table bound"
        )));
        assert!(dropped.contains(&("color_matrix", "identity")));
        assert!(dropped.contains(&("final_clamp", "unorm format clamps already")));
        // Enabling the bound table moves it from dropped to ran.
        st.table_enabled[0] = true;
        let (ran, dropped) = names(&ar, &st, Purpose::Draw);
        assert!(ran.iter().any(|r| r.starts_with("color_table")));
        assert!(!dropped.iter().any(|d| d.0 == "color_table"));
        // A float transfer format runs the final clamp.
        let f = Float::<f32>::new(&Profile::preset("f32").unwrap());
        let st = TransferState::<Float<f32>>::default();
        let (ran, dropped) = names(&f, &st, Purpose::Draw);
        assert!(ran.iter().any(|r| r == "final_clamp"));
        assert!(!dropped.iter().any(|d| d.0 == "final_clamp"));
    }

    /// A batch's shared planes are the planes it would make alone: transfers that differ in
    /// one component's scale, bias or table (the same entries in another table count as
    /// another), or in the source format, get their own plane for it and share the others.
    /// (The clamp in the key cannot be told apart here: no integer profile has a final
    /// clamp, its unorm transfer format clamps.)
    #[test]
    fn shared_planes_equal_fresh_ones() {
        use crate::ops::BaseFormat;
        for name in [
            "gl8",
            "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
        ] {
            let ar = Fixed::new(&Profile::parse(name).unwrap());
            let entries: Vec<Vec<f64>> = (0..37)
                .map(|k| vec![(k as f64 * 0.37) % 1.0, (k as f64 * 0.11) % 1.0, 0.5])
                .collect();
            let table = |e: &[Vec<f64>]| {
                Arc::new(ColorTable::define(&ar, BaseFormat::Rgb, e, [1.0; 4], [0.0; 4]).unwrap())
            };
            let (t1, t2) = (table(&entries), table(&entries));
            let state = |r: (f64, f64), g: (f64, f64), tab: Option<&Arc<ColorTable<Fixed>>>| {
                let mut st = TransferState::<Fixed>::default();
                st.scale_bias = ScaleBiasState {
                    scale: [r.0, g.0, 1.0, 1.0],
                    bias: [r.1, g.1, 0.0, 0.0],
                };
                st.tables[0] = tab.cloned();
                st.table_enabled[0] = tab.is_some();
                st
            };
            let mut states = vec![
                state((1.3, -0.1), (0.7, 0.2), Some(&t1)),
                state((1.3, -0.1), (0.6, 0.2), Some(&t1)), // R as the first: shared
                state((1.3, -0.2), (0.7, 0.2), Some(&t1)), // R's bias differs
                state((1.2, -0.1), (0.7, 0.2), Some(&t1)), // R's scale differs
                state((1.3, -0.1), (0.7, 0.2), Some(&t2)), // an equal table, not the same
                state((1.3, -0.1), (0.7, 0.2), None),
            ];
            // With a matrix: the post-matrix planes are of transfer codes, and clamped.
            let mut m = state((1.3, -0.1), (0.7, 0.2), Some(&t1));
            m.color_matrix[0] = [0.5, 0.25, 0.0, 0.1];
            m.tables[2] = Some(t1.clone());
            m.table_enabled[2] = true;
            states.push(m);
            let transfers: Vec<Transfer<Fixed>> = states
                .iter()
                .map(|st| Transfer::compile(&ar, st, Purpose::Draw).unwrap())
                .collect();
            let cache = PlaneCache::default();
            let mut red: Vec<*const u16> = Vec::new();
            for from in [Slot::Fb, Slot::Transfer] {
                for (i, t) in transfers.iter().enumerate() {
                    let shared = PointLut::build_with(&ar, t, from, [true; 4], Some(&cache));
                    let (shared, fresh) = (
                        shared.unwrap(),
                        PointLut::build(&ar, t, from, [true; 4]).unwrap(),
                    );
                    let codes = ar.slot_codes(from).unwrap();
                    for k in 0..codes {
                        let px: [u16; 4] = [0, 1, 2, 3].map(|j| ((k + 37 * j) % codes) as u16);
                        let (mut a, mut b) = ([px], [px]);
                        shared.apply_from(&ar, &[px], &mut a);
                        fresh.apply_from(&ar, &[px], &mut b);
                        assert_eq!(a, b, "{name} {from:?} transfer {i} code {k}");
                    }
                    if let Some(ComponentMap::Table(p)) = shared.component_map(0) {
                        red.push(p.as_ptr());
                    }
                }
                // Red: the first two transfers share a plane, every other has its own.
                let n = red.len();
                assert_eq!(n % 6, 0, "six transfers without a matrix");
                let r = &red[n - 6..];
                assert_eq!(r[0], r[1], "{name} {from:?}");
                for j in 2..6 {
                    assert!(
                        r[..j].iter().all(|&p| p != r[j]),
                        "{name} {from:?} transfer {j}"
                    );
                }
            }
            // Each source format has its planes.
            assert!(red[..6].iter().all(|p| !red[6..].contains(p)), "{name}");
        }
    }
}
