//! Precision studies (`fixedpipe study`, docs/precision.md "Precision studies"): what accuracy
//! costs in time, and where a profile loses it.
//!
//! * **The sweep.** A program runs under every profile, size and variant asked for. Each row
//!   reports the median wall time of K frames (after one untimed frame that builds Stage 0, as in
//!   an animation; the timed frames of one size go round all its rows in turn, so every machine of
//!   a size is held in memory at once) and the error of its output (the image the program saves last) against
//!   `ideal` ([`crate::compare`]: max and RMS in 8-bit LSBs, PSNR, effective bits). The reference
//!   is `ideal` running the *baseline* program at the same size, so a variant's row shows what
//!   the variant changes; `own_*` columns compare it with its own `ideal` run instead (precision
//!   loss alone).
//! * **Attribution.** The program runs in f64 with the profile's storage formats emulated
//!   ([`Float<f64>`] built from the profile: unorm grids, `sI.F` coefficients, weight bits, `sN`
//!   accumulation) in one *unit* (a labelled stage, or one instruction) and exact f64 everywhere
//!   else; the output error of that run is the error the unit introduces alone. The cumulative
//!   run (the profile in every unit up to and including unit k, exact after) shows how the error
//!   builds up downstream. The arithmetic is switched between instructions by the VM's
//!   `before_step` hook; nothing inside an instruction changes. Because the integer path and
//!   its float emulation round a few operations differently (texture weights are floored rather
//!   than rounded, for one), the report also gives the error of the all-units emulated run next
//!   to the profile's real error.

use crate::arith::{Arith, ClampCounts, Float};
use crate::compare::{self, Comparison};
use crate::image::HostImage;
use crate::precision::{AccumFormat, CoefFormat, Format, Profile};
use crate::vm::instr::Program;
use crate::vm::machine::{Machine, instr_name};
use crate::vm::run::AnyMachine;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// A variant of the program: overrides (`NAME=VALUE`, as `--set` takes them) on top of the
/// baseline. The baseline is the variant with no overrides.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Variant {
    pub label: String,
    pub overrides: Vec<String>,
}

impl Grouping {
    /// In words, for captions.
    pub fn describe(&self) -> String {
        match self {
            Grouping::Stage => "stage".into(),
            Grouping::Instruction => "instruction".into(),
            Grouping::Within(s) => format!("instruction within {}", s.join(", ")),
        }
    }
}

impl Variant {
    pub fn baseline() -> Variant {
        Variant {
            label: "baseline".into(),
            overrides: Vec::new(),
        }
    }
    /// Parses `NAME=VALUE[+NAME=VALUE…]`; the label is the text itself.
    pub fn parse(text: &str) -> Result<Variant, String> {
        let overrides: Vec<String> = text
            .split('+')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect();
        if overrides.is_empty() || overrides.iter().any(|o| !o.contains('=')) {
            return Err(format!(
                "--variant `{text}`: expected NAME=VALUE[+NAME=VALUE…], e.g. ctable=256 or fused=1"
            ));
        }
        Ok(Variant {
            label: text.trim().to_string(),
            overrides,
        })
    }
}

/// What an attribution unit is.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Grouping {
    /// Each `stage "…"` label (instructions outside any stage form one more unit).
    Stage,
    /// Each instruction.
    Instruction,
    /// Each instruction of the named stages; the other instructions by stage.
    Within(Vec<String>),
}

/// What to study.
pub struct Config {
    pub profiles: Vec<Profile>,
    /// Grid sizes, each bound as `size=N`; `None` keeps the program's own.
    pub sizes: Vec<Option<u32>>,
    /// The baseline first, then the variants.
    pub variants: Vec<Variant>,
    /// Timed frames per row (the median is reported).
    pub runs: usize,
    /// Profiles to attribute (on the baseline at the first size).
    pub attribute: Vec<Profile>,
    pub grouping: Grouping,
}

/// Compiles the program for a profile with extra overrides (`NAME=VALUE`), which win over the
/// caller's own (scene, `--set`).
pub type Compiler<'a> = dyn Fn(&Profile, &[String]) -> Result<Program, String> + 'a;

/// One row of the sweep.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub variant: String,
    /// The output's width × height.
    pub width: u32,
    pub height: u32,
    pub profile: String,
    /// "integer", "f32" or "f64".
    pub arithmetic: String,
    /// Median wall time of one frame over `runs` frames, milliseconds.
    pub median_ms: f64,
    pub runs: usize,
    /// Against `ideal` running the baseline at this size.
    pub max_lsb: f64,
    pub rms_lsb: f64,
    pub psnr_db: f64,
    pub effective_bits: f64,
    /// Against `ideal` running this same variant (precision loss alone).
    pub own_max_lsb: f64,
    pub own_rms_lsb: f64,
    /// On the error-vs-time Pareto front of its size: no other row is both faster and more
    /// accurate (vs the reference).
    pub pareto: bool,
    /// The values the profile clamped in one frame, in all ([`count_clamps`]) and per program
    /// stage (the stages that clamped, in program order).
    pub clamped: ClampCounts,
    pub clamped_stages: Vec<StageClamps>,
}

/// The values one program stage clamped.
#[derive(Clone, Debug, Serialize)]
pub struct StageClamps {
    pub stage: String,
    pub counts: ClampCounts,
}

/// The values `profile` clamps in one frame of `prog`, per stage, counted by
/// [`AnyMachine::counting_clamps`] (an integer profile in its f64 emulation): a value counts
/// when the exact result of its operation leaves the range its store keeps.
pub fn count_clamps(profile: &Profile, prog: &Program) -> Result<Vec<StageClamps>, String> {
    let mut m = AnyMachine::counting_clamps(profile);
    m.set_write_files(false);
    m.run(prog)
        .map_err(|e| format!("{} (counting clamped values): {e}", profile.name))?;
    Ok(crate::vm::explain::clamps_by_stage(m.clamps())
        .into_iter()
        .map(|(stage, counts)| StageClamps { stage, counts })
        .collect())
}

/// The error one unit introduces.
#[derive(Clone, Debug, Serialize)]
pub struct UnitError {
    pub unit: String,
    pub instructions: usize,
    /// Output error with only this unit at the profile's precision.
    pub alone_rms_lsb: f64,
    pub alone_max_lsb: f64,
    /// alone_rms² / Σ alone_rms²: this unit's part of the mean-square error, were the units'
    /// errors uncorrelated.
    pub alone_share: f64,
    /// Output error with the profile in every unit up to and including this one.
    pub cumulative_rms_lsb: f64,
    pub cumulative_max_lsb: f64,
    /// (cumulative_rms² − the previous unit's cumulative_rms²) / the last cumulative_rms²: the
    /// mean-square error this unit adds to what the units before it already lost. These add up
    /// to 1 exactly; a unit that only moves exact data (a copy, a channel swap) adds nothing,
    /// whereas alone it rounds the exact values it is given.
    pub incremental_share: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Attribution {
    pub profile: String,
    pub variant: String,
    pub width: u32,
    pub height: u32,
    pub grouping: Grouping,
    pub units: Vec<UnitError>,
    /// Every unit at the profile's precision, emulated in f64.
    pub emulated_rms_lsb: f64,
    pub emulated_max_lsb: f64,
    /// The profile's own run (integer path for fixed-point profiles).
    pub actual_rms_lsb: f64,
    pub actual_max_lsb: f64,
    /// √Σ alone_rms² and Σ alone_rms: what uncorrelated and fully aligned errors would add to.
    pub quadrature_sum_lsb: f64,
    pub linear_sum_lsb: f64,
}

/// A profile that is not attributed, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Skipped {
    pub profile: String,
    pub why: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Study {
    pub program: String,
    pub rows: Vec<Row>,
    pub attributions: Vec<Attribution>,
    pub not_attributed: Vec<Skipped>,
    /// Variants whose precision loss does not fall with bits ([`bits_warnings`]).
    pub warnings: Vec<String>,
    /// The outputs with the largest precision loss (`own_rms_lsb`) at the first size, worst
    /// first, each with the `ideal` output of its variant: (label, output, ideal).
    #[serde(skip)]
    pub worst: Vec<(String, HostImage, HostImage)>,
    /// The full scale of every heat map `--out` writes (8-bit LSBs): the largest difference
    /// between a pictured output and its ideal, at least 1, so the maps compare at one scale.
    pub heat_scale_lsb: f64,
}

/// Each pixel of `img` as a k×k block (a heat map of a small output, made visible).
fn enlarged(img: &HostImage, k: u32) -> HostImage {
    let mut out = HostImage::new(img.width * k, img.height * k);
    for y in 0..out.height {
        for x in 0..out.width {
            out.data[(y * out.width + x) as usize] =
                img.data[((y / k) * img.width + x / k) as usize];
        }
    }
    out
}

/// Heat maps are drawn at least this many pixels tall.
const HEAT_MIN_HEIGHT: u32 = 256;

fn label_size(size: Option<u32>) -> Vec<String> {
    size.map(|n| vec![format!("size={n}")]).unwrap_or_default()
}

/// The image a program saves last and the encoding its `save` gives it (physical value =
/// scale · stored + bias). Profiles may store one image at different encodings (a program may
/// choose its output range from what the frame measures), so outputs are compared as physical
/// values, in the LSBs of the reference's encoding.
#[derive(Clone, Debug)]
pub struct Output {
    pub image: HostImage,
    pub scale: f64,
    pub bias: f64,
}

impl Output {
    /// The stored colour values re-expressed in `other`'s encoding: the same physical values,
    /// in units where one of `other`'s 8-bit LSBs is 1/255 (alpha as stored: an encoding
    /// describes R, G, B, as `compare --encoding-a` takes it).
    pub fn in_encoding_of(&self, other: &Output) -> HostImage {
        let mut img = self.image.clone();
        compare::decode_rgb(&mut img, self.scale, self.bias - other.bias, other.scale);
        img
    }
}

/// The image the program saves last, read from the machine at the end of the run.
fn output_of(m: &AnyMachine) -> Result<Output, String> {
    saved_output(m.saved(), |name| m.host_image(name))
}

fn saved_output(
    saved: &[crate::vm::machine::Saved],
    image: impl Fn(&str) -> Option<HostImage>,
) -> Result<Output, String> {
    let s = saved
        .last()
        .ok_or("the program saves no image; a study compares the image it saves last")?;
    let img =
        image(&s.image).ok_or_else(|| format!("the saved image `{}` no longer exists", s.image))?;
    if !(s.scale.is_finite() && s.scale != 0.0 && s.bias.is_finite()) {
        return Err(format!(
            "the saved image `{}` has the encoding scale {} bias {}, which cannot be compared",
            s.image, s.scale, s.bias
        ));
    }
    Ok(Output {
        image: img,
        scale: s.scale,
        bias: s.bias,
    })
}

/// Runs the program once under a profile; returns its output.
fn output_once(profile: &Profile, prog: &Program) -> Result<Output, String> {
    let mut m = AnyMachine::new(profile);
    m.set_write_files(false);
    m.run(prog).map_err(|e| e.to_string())?;
    output_of(&m)
}

/// The median of the values (NaN when there are none).
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Compares an output with a reference as physical values, in the reference's LSBs.
fn cmp(a: &Output, reference: &Output) -> Result<Comparison, String> {
    compare::compare(&a.in_encoding_of(reference), &reference.image, 0.0).map_err(|e| e.to_string())
}

/// True when the profile stores anything on a grid the f64 emulation models (unorm, sI.F, sN,
/// weight bits); a profile of plain floats has nothing to attribute in f64.
pub fn has_grid(p: &Profile) -> bool {
    let u = |f: Format| matches!(f, Format::Unorm(_));
    u(p.transfer)
        || u(p.table)
        || u(p.texcoord)
        || u(p.texel)
        || u(p.fb)
        || matches!(p.kernel, CoefFormat::Fixed { .. })
        || matches!(p.matrix, CoefFormat::Fixed { .. })
        || matches!(p.accum, AccumFormat::Snorm(_))
        || p.weight_bits.is_some()
}

/// The attribution units of a program: each instruction's unit index, and the units' names in
/// order of first appearance.
pub fn units(prog: &Program, grouping: &Grouping) -> (Vec<usize>, Vec<String>) {
    let mut names: Vec<String> = Vec::new();
    let mut of = Vec::with_capacity(prog.instrs.len());
    for (i, li) in prog.instrs.iter().enumerate() {
        let stage = li.stage.as_deref().unwrap_or("(outside any stage)");
        let own = match grouping {
            Grouping::Stage => false,
            Grouping::Instruction => true,
            Grouping::Within(stages) => stages.iter().any(|s| s == stage),
        };
        let name = if own {
            format!("#{i} line {}: {}", li.span.line, instr_name(&li.instr))
        } else {
            stage.to_string()
        };
        let u = names.iter().position(|n| *n == name).unwrap_or_else(|| {
            names.push(name);
            names.len() - 1
        });
        of.push(u);
    }
    (of, names)
}

/// Runs the program in f64 with `lossy` arithmetic in the instructions whose unit `pick`
/// selects and exact f64 elsewhere; returns the output image.
pub fn run_mixed(
    profile: &Profile,
    prog: &Program,
    unit_of: &[usize],
    pick: impl Fn(usize) -> bool + Send + 'static,
) -> Result<Output, String> {
    let mut ideal_p = Profile::ideal();
    ideal_p.limits = profile.limits;
    let ideal = Float::<f64>::new(&ideal_p);
    let lossy = Float::<f64>::new(profile);
    let lossy_on: Vec<bool> = unit_of.iter().map(|&u| pick(u)).collect();
    let mut m: Machine<Float<f64>> = Machine::new(&ideal_p);
    m.write_files = false;
    m.before_step = Some(Box::new(move |i, _stage, ar| {
        *ar = if lossy_on[i] {
            lossy.clone()
        } else {
            ideal.clone()
        };
    }));
    m.run(prog).map_err(|e| e.to_string())?;
    saved_output(&m.saved, |name| m.host_image(name))
}

/// Attributes a profile's error to the program's units; `reference` is the ideal output and
/// `actual` the profile's own output.
pub fn attribute(
    profile: &Profile,
    prog: &Program,
    grouping: Grouping,
    reference: &Output,
    actual: &Output,
    mut tick: impl FnMut(),
) -> Result<Attribution, String> {
    let (unit_of, names) = units(prog, &grouping);
    let mut units = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let alone = cmp(
            &run_mixed(profile, prog, &unit_of, move |u| u == k)?,
            reference,
        )?;
        tick();
        let cum = cmp(
            &run_mixed(profile, prog, &unit_of, move |u| u <= k)?,
            reference,
        )?;
        tick();
        units.push(UnitError {
            unit: name.clone(),
            instructions: unit_of.iter().filter(|&&u| u == k).count(),
            alone_rms_lsb: alone.rms_lsb,
            alone_max_lsb: alone.max_lsb,
            alone_share: 0.0,
            incremental_share: 0.0,
            cumulative_rms_lsb: cum.rms_lsb,
            cumulative_max_lsb: cum.max_lsb,
        });
    }
    let ms: f64 = units.iter().map(|u| u.alone_rms_lsb.powi(2)).sum();
    let total = units.last().map_or(0.0, |u| u.cumulative_rms_lsb.powi(2));
    let mut before = 0.0;
    for u in &mut units {
        u.alone_share = if ms > 0.0 {
            u.alone_rms_lsb.powi(2) / ms
        } else {
            0.0
        };
        let c = u.cumulative_rms_lsb.powi(2);
        u.incremental_share = if total > 0.0 {
            (c - before) / total
        } else {
            0.0
        };
        before = c;
    }
    let last = units.last();
    let act = cmp(actual, reference)?;
    Ok(Attribution {
        profile: profile.name.clone(),
        variant: String::new(),
        width: reference.image.width,
        height: reference.image.height,
        grouping,
        emulated_rms_lsb: last.map_or(0.0, |u| u.cumulative_rms_lsb),
        emulated_max_lsb: last.map_or(0.0, |u| u.cumulative_max_lsb),
        actual_rms_lsb: act.rms_lsb,
        actual_max_lsb: act.max_lsb,
        quadrature_sum_lsb: ms.sqrt(),
        linear_sum_lsb: units.iter().map(|u| u.alone_rms_lsb).sum(),
        units,
    })
}

/// Runs the whole study. `tick` is called after each run (for a progress bar); `total_runs`
/// says how many calls to expect.
pub fn run(
    cfg: &Config,
    program: &str,
    compile: &Compiler,
    mut tick: impl FnMut(),
) -> Result<Study, String> {
    if cfg.profiles.is_empty() {
        return Err("no profiles to study".into());
    }
    let ideal = Profile::ideal();
    let mut rows = Vec::new();
    // (own RMS, label, output, its ideal, own max: the heat maps' scale)
    let mut worst: Vec<(f64, String, HostImage, HostImage, f64)> = Vec::new();
    let mut attributions = Vec::new();
    for (si, &size) in cfg.sizes.iter().enumerate() {
        // One machine per (variant, profile) of this size, each past its first frame; then the
        // timed frames go round all of them in turn, so that load from outside the study falls
        // on every row of the size alike instead of on whichever row ran while it lasted.
        let mut group = Vec::new();
        let mut ideals = Vec::new();
        for (vi, variant) in cfg.variants.iter().enumerate() {
            let mut extra = label_size(size);
            extra.extend(variant.overrides.iter().cloned());
            let ctx = |e: String| format!("{} ({}): {e}", variant.label, extra.join(" "));
            let ideal_prog = compile(&ideal, &extra).map_err(ctx)?;
            ideals.push(output_once(&ideal, &ideal_prog).map_err(ctx)?);
            for p in &cfg.profiles {
                let prog = compile(p, &extra).map_err(ctx)?;
                let mut m = AnyMachine::new(p);
                m.set_write_files(false);
                m.run(&prog).map_err(|e| ctx(format!("{}: {e}", p.name)))?;
                let out = output_of(&m).map_err(ctx)?;
                group.push((vi, p, prog, m, out, Vec::with_capacity(cfg.runs)));
            }
        }
        for _ in 0..cfg.runs {
            for (vi, p, prog, m, _, times) in group.iter_mut() {
                m.begin_frame();
                let t = Instant::now();
                m.run(prog)
                    .map_err(|e| format!("{} {}: {e}", cfg.variants[*vi].label, p.name))?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let reference = ideals[0].clone();
        for (vi, p, prog, m, out, mut times) in group {
            let variant = &cfg.variants[vi];
            let own_ideal = &ideals[vi];
            let ctx = |e: String| format!("{}: {e}", variant.label);
            let (ms, arithmetic) = (median(&mut times), m.arithmetic().to_string());
            drop(m);
            tick();
            let clamped_stages = count_clamps(p, &prog).map_err(ctx)?;
            let mut clamped = ClampCounts::default();
            clamped_stages.iter().for_each(|s| clamped.add(&s.counts));
            tick();
            let c = cmp(&out, &reference).map_err(ctx)?;
            let own = cmp(&out, own_ideal).map_err(ctx)?;
            let label = format!(
                "{} {} {}x{}",
                p.name, variant.label, out.image.width, out.image.height
            );
            // (an exact profile decodes with f64 rounding: 1e-15 LSB is no loss to picture)
            if si == 0 && own.rms_lsb > 1e-9 {
                worst.push((
                    own.rms_lsb,
                    label,
                    out.in_encoding_of(own_ideal),
                    own_ideal.image.clone(),
                    own.max_lsb,
                ));
                worst.sort_by(|a, b| b.0.total_cmp(&a.0));
                worst.truncate(2);
            }
            rows.push(Row {
                variant: variant.label.clone(),
                width: out.image.width,
                height: out.image.height,
                profile: p.name.clone(),
                arithmetic,
                median_ms: ms,
                runs: cfg.runs,
                max_lsb: c.max_lsb,
                rms_lsb: c.rms_lsb,
                psnr_db: c.psnr_db,
                effective_bits: c.effective_bits,
                own_max_lsb: own.max_lsb,
                own_rms_lsb: own.rms_lsb,
                pareto: false,
                clamped,
                clamped_stages,
            });
            if si == 0 && variant.overrides.is_empty() {
                if let Some(ap) = cfg.attribute.iter().find(|a| a.name == p.name) {
                    if has_grid(ap) {
                        let mut a =
                            attribute(ap, &prog, cfg.grouping.clone(), &reference, &out, &mut tick)
                                .map_err(|e| ctx(format!("attributing {}: {e}", p.name)))?;
                        a.variant = variant.label.clone();
                        attributions.push(a);
                    }
                }
            }
        }
    }
    mark_pareto(&mut rows);
    let warnings = bits_warnings(&rows);
    let not_attributed = cfg
        .attribute
        .iter()
        .filter(|p| !has_grid(p))
        .map(|p| Skipped {
            profile: p.name.clone(),
            why: "no unorm, sI.F, sN or weight-bit format: its loss is float rounding, which the f64 emulation does not model".into(),
        })
        .collect();
    Ok(Study {
        program: program.to_string(),
        rows,
        attributions,
        not_attributed,
        warnings,
        heat_scale_lsb: worst.iter().map(|w| w.4).fold(1.0, f64::max),
        worst: worst.into_iter().map(|(_, l, a, b, _)| (l, a, b)).collect(),
    })
}

/// How many runs [`run`] makes for a config whose program has `units` attribution units.
pub fn total_runs(cfg: &Config, units: usize) -> u64 {
    let rows = cfg.sizes.len() * cfg.variants.len() * cfg.profiles.len();
    let attributed = cfg
        .profiles
        .iter()
        .filter(|p| {
            cfg.attribute
                .iter()
                .any(|a| a.name == p.name && has_grid(a))
        })
        .count();
    // Each row: its timed machine, then the run that counts its clamps.
    (2 * rows + attributed * 2 * units) as u64
}

/// The variants (at each size) whose precision loss does not fall with bits. Rounding error
/// halves with every bit, so across the glN presets studied (at least 4 bits apart) a loss of
/// over half an LSB that less than halves is not rounding: it is clamping (a negative clamped
/// before a bias re-centres it, a value above 1 clamped between stages) or a formula that
/// differs from `ideal`'s, and more bits will not remove it. Compared on `own_rms_lsb` (each
/// variant against its own ideal).
pub fn bits_warnings(rows: &[Row]) -> Vec<String> {
    let bits = |p: &str| p.strip_prefix("gl").and_then(|n| n.parse::<u32>().ok());
    // (variant, width, height, its glN rows with their bits)
    type Group<'a> = (String, u32, u32, Vec<(u32, &'a Row)>);
    let mut groups: Vec<Group> = Vec::new();
    for r in rows {
        let Some(n) = bits(&r.profile) else { continue };
        let key = (r.variant.clone(), r.width, r.height);
        match groups.iter_mut().find(|g| (g.0.clone(), g.1, g.2) == key) {
            Some(g) => g.3.push((n, r)),
            None => groups.push((key.0, key.1, key.2, vec![(n, r)])),
        }
    }
    let mut out = Vec::new();
    for (variant, w, h, mut v) in groups {
        v.sort_by_key(|&(n, _)| n);
        let (&(lo_bits, lo_row), &(hi_bits, hi_row)) = (v.first().unwrap(), v.last().unwrap());
        let (lo, hi) = (lo_row.own_rms_lsb, hi_row.own_rms_lsb);
        if hi_bits >= lo_bits + 4 && lo > 0.5 && hi > 0.5 * lo {
            // Where the clamps are, from the counts of the coarser profile's run.
            let why = match lo_row
                .clamped_stages
                .iter()
                .max_by_key(|s| s.counts.total())
            {
                Some(worst) => format!(
                    "gl{lo_bits} clamps {} values in a frame, most in stage `{}`: {}",
                    lo_row.clamped.total(),
                    worst.stage,
                    worst.counts.describe()
                ),
                None => format!("gl{lo_bits} clamps no value, so a formula differs from ideal's"),
            };
            out.push(format!(
                "{variant} at {w}×{h}: the error does not fall with bits (gl{lo_bits} {lo:.3} LSB, gl{hi_bits} {hi:.3} LSB): \
                 rounding would have fallen {}×; it is clamping or a formula that differs from ideal's ({why})",
                1u64 << (hi_bits - lo_bits).min(62)
            ));
        }
    }
    out
}

/// How much faster (relatively) a row must measure to count as faster: the medians of a few
/// frames on a shared machine differ by a few per cent between runs of the same code.
pub const TIME_NOISE: f64 = 0.05;

/// Marks, within each output size, the rows no other row beats: a row leaves the front only
/// when another is at least as accurate and faster by more than [`TIME_NOISE`] of its time.
/// (Two rows whose times are within the noise both stay: the measurement cannot order them.)
pub fn mark_pareto(rows: &mut [Row]) {
    let n = rows.len();
    for i in 0..n {
        let dominated = (0..n).any(|j| {
            let (a, b) = (&rows[j], &rows[i]);
            j != i
                && (a.width, a.height) == (b.width, b.height)
                && a.rms_lsb <= b.rms_lsb
                && a.median_ms < b.median_ms * (1.0 - TIME_NOISE)
        });
        rows[i].pareto = !dominated;
    }
}

/// A label as a file-name part: letters, digits, `-` and `_`.
pub fn file_safe(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() || c == '-' {
            out.push(c);
        } else if !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_matches('_').to_string()
}

pub mod plot;
mod report;

#[cfg(test)]
mod tests;
