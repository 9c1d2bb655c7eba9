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

/// A [`Row`] as one CSV line: its scalars, and the clamped values in all (the per-stage and
/// per-site counts are in study.json).
#[derive(Serialize)]
struct CsvRow<'a> {
    variant: &'a str,
    width: u32,
    height: u32,
    profile: &'a str,
    arithmetic: &'a str,
    median_ms: f64,
    runs: usize,
    max_lsb: f64,
    rms_lsb: f64,
    psnr_db: f64,
    effective_bits: f64,
    own_max_lsb: f64,
    own_rms_lsb: f64,
    pareto: bool,
    clamped: u64,
}

impl<'a> CsvRow<'a> {
    fn of(r: &'a Row) -> Self {
        CsvRow {
            variant: &r.variant,
            width: r.width,
            height: r.height,
            profile: &r.profile,
            arithmetic: &r.arithmetic,
            median_ms: r.median_ms,
            runs: r.runs,
            max_lsb: r.max_lsb,
            rms_lsb: r.rms_lsb,
            psnr_db: r.psnr_db,
            effective_bits: r.effective_bits,
            own_max_lsb: r.own_max_lsb,
            own_rms_lsb: r.own_rms_lsb,
            pareto: r.pareto,
            clamped: r.clamped.total(),
        }
    }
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
    let mut out: Vec<StageClamps> = Vec::new();
    for r in m.clamps() {
        let stage = r.stage.as_deref().unwrap_or("(no stage)");
        match out.iter_mut().find(|s| s.stage == stage) {
            Some(s) => s.counts.add(&r.counts),
            None => out.push(StageClamps {
                stage: stage.to_string(),
                counts: r.counts,
            }),
        }
    }
    Ok(out)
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
    let mut worst: Vec<(f64, String, HostImage, HostImage)> = Vec::new();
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
        heat_scale_lsb: worst
            .iter()
            .filter_map(|(_, _, a, b)| compare::compare(a, b, 0.0).ok())
            .map(|c| c.max_lsb)
            .fold(1.0, f64::max),
        worst: worst.into_iter().map(|(_, l, a, b)| (l, a, b)).collect(),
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

fn f(v: f64, digits: usize) -> String {
    if v.is_infinite() {
        "∞".into()
    } else {
        format!("{v:.digits$}")
    }
}

impl Study {
    /// The tables as markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!("## Precision study of `{}`\n\n", self.program);
        s += "Error against `ideal` running the baseline at the same size (the saved images' physical values — scale · stored + bias on R, G, B, alpha as stored — in 8-bit LSBs of the ideal's encoding, all four channels); `own` against `ideal` running the same variant. Time: median of the timed frames after one untimed frame. `*`: on the error-vs-time Pareto front of its size (a row leaves it only when another is as accurate and over 5 % faster).\n\n";
        s += "| variant | size | profile | arithmetic | ms/frame | max LSB | RMS LSB | PSNR dB | eff. bits | own max | own RMS | clamped | front |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in &self.rows {
            s += &format!(
                "| {} | {}×{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                r.variant,
                r.width,
                r.height,
                r.profile,
                r.arithmetic,
                f(r.median_ms, if r.median_ms < 10.0 { 3 } else { 1 }),
                f(r.max_lsb, 3),
                f(r.rms_lsb, 4),
                f(r.psnr_db, 2),
                f(r.effective_bits, 2),
                f(r.own_max_lsb, 3),
                f(r.own_rms_lsb, 4),
                r.clamped.total(),
                if r.pareto { "*" } else { "" }
            );
        }
        if self.rows.iter().any(|r| r.clamped.total() > 0) {
            s += "\n### Clamped values\n\nValues whose exact result left the range its store keeps, in one frame, counted per program stage and where they were cut (an integer profile is counted in its f64 emulation). Clamping loses what more bits cannot bring back.\n\n";
            s += "| variant | size | profile | stage | clamped |\n|---|---|---|---|---|\n";
            for r in &self.rows {
                for st in &r.clamped_stages {
                    s += &format!(
                        "| {} | {}×{} | {} | {} | {} |\n",
                        r.variant,
                        r.width,
                        r.height,
                        r.profile,
                        st.stage,
                        st.counts.describe()
                    );
                }
            }
        }
        for a in &self.attributions {
            s += &format!(
                "\n### Attribution: {} ({}, {}×{}, by {})\n\n",
                a.profile,
                a.variant,
                a.width,
                a.height,
                a.grouping.describe()
            );
            s += "`alone`: only this unit at the profile's precision (emulated in f64), the rest exact; `alone share`: alone RMS² / Σ alone RMS². `cumulative`: the profile in every unit up to and including this one; `added`: the part of the mean-square error this unit adds to the units before it (sums to 100 %).\n\n";
            s += "| unit | instrs | alone RMS | alone max | alone share | cumulative RMS | cumulative max | added |\n";
            s += "|---|---|---|---|---|---|---|---|\n";
            for u in &a.units {
                s += &format!(
                    "| {} | {} | {} | {} | {:.1}% | {} | {} | {:.1}% |\n",
                    u.unit,
                    u.instructions,
                    f(u.alone_rms_lsb, 4),
                    f(u.alone_max_lsb, 3),
                    100.0 * u.alone_share,
                    f(u.cumulative_rms_lsb, 4),
                    f(u.cumulative_max_lsb, 3),
                    100.0 * u.incremental_share
                );
            }
            s += &format!(
                "\nAll units emulated: RMS {} LSB (max {}); the profile's own run: RMS {} LSB (max {}). √Σ alone² = {}, Σ alone = {}.\n",
                f(a.emulated_rms_lsb, 4),
                f(a.emulated_max_lsb, 3),
                f(a.actual_rms_lsb, 4),
                f(a.actual_max_lsb, 3),
                f(a.quadrature_sum_lsb, 4),
                f(a.linear_sum_lsb, 4)
            );
        }
        for k in &self.not_attributed {
            s += &format!("\n{} is not attributed: {}.\n", k.profile, k.why);
        }
        for w in &self.warnings {
            s += &format!("\n**Warning:** {w}.\n");
        }
        if !self.worst.is_empty() {
            s += &format!(
                "\nHeat maps (`--out`: `heat_….png`, output | its variant's ideal | error): black where equal, red to yellow at {} LSB and above, the colour bar under the map from 0 to that scale with a tick every quarter; one scale for every map of the study.\n",
                f(self.heat_scale_lsb, 3)
            );
        }
        s
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a study serialises")
    }

    /// Writes study.csv, study.json and the figures into `dir` as one set
    /// ([`crate::files::StagedSet`]: a failure leaves the previous study whole); returns the
    /// paths written.
    pub fn write(&self, out: &Path) -> Result<Vec<std::path::PathBuf>, String> {
        let set = crate::files::StagedSet::new(out)?;
        self.write_into(set.path())?;
        set.commit()
    }

    fn write_into(&self, dir: &Path) -> Result<(), String> {
        let csv_path = dir.join("study.csv");
        let mut w = csv::Writer::from_path(&csv_path)
            .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        for r in &self.rows {
            w.serialize(CsvRow::of(r))
                .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        }
        w.flush()
            .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        let json_path = dir.join("study.json");
        std::fs::write(
            &json_path,
            serde_json::to_string_pretty(&self.json()).unwrap(),
        )
        .map_err(|e| format!("{}: {e}", json_path.display()))?;
        crate::study::plot::error_vs_time(&self.rows, dir)?;
        for a in &self.attributions {
            plot::attribution(a, dir)?;
        }
        for (label, out, reference) in &self.worst {
            let pic = compare::picture(out, reference, self.heat_scale_lsb, 1.0)
                .map_err(|e| e.to_string())?;
            let pic = enlarged(&pic, HEAT_MIN_HEIGHT.div_ceil(pic.height.max(1)));
            let path = dir.join(format!("heat_{}.png", file_safe(label)));
            pic.save(&path, 8)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(())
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

/// The figures, drawn with plotters into an RGB buffer and written by the `image` crate.
pub mod plot {
    use super::{Attribution, Row, file_safe};
    use plotters::prelude::*;
    use plotters::style::FontStyle;
    use std::path::{Path, PathBuf};
    use std::sync::Once;

    static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");
    const FAMILY: &str = "fixedpipe-sans";

    fn font() {
        static ONCE: Once = Once::new();
        ONCE.call_once(|| {
            let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
        });
    }

    fn save(buf: Vec<u8>, w: u32, h: u32, path: &Path) -> Result<PathBuf, String> {
        let img = image::RgbImage::from_raw(w, h, buf).ok_or("plot buffer size")?;
        img.save(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(path.to_path_buf())
    }

    fn err<E: std::fmt::Debug>(e: E) -> String {
        format!("plotting: {e:?}")
    }

    /// RMS errors below this (LSB) are f64 rounding, plotted as exact.
    const EXACT: f64 = 1e-6;

    fn tick(v: f64) -> String {
        if v >= 0.01 {
            let s = format!("{v:.3}");
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            format!("{v:.0e}")
        }
    }

    const PALETTE: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];

    /// RMS error (log) against time (linear), one figure per output size; the Pareto front joined in
    /// red. Rows with no error sit on the bottom edge, labelled "(exact)".
    pub fn error_vs_time(rows: &[Row], dir: &Path) -> Result<Vec<PathBuf>, String> {
        font();
        let mut sizes: Vec<(u32, u32)> = rows.iter().map(|r| (r.width, r.height)).collect();
        sizes.dedup();
        sizes.sort();
        sizes.dedup();
        let mut out = Vec::new();
        for (w, h) in sizes {
            let rs: Vec<&Row> = rows
                .iter()
                .filter(|r| (r.width, r.height) == (w, h) && r.median_ms.is_finite())
                .collect();
            if rs.is_empty() {
                continue;
            }
            // Below a millionth of an LSB a difference is f64 rounding: drawn as exact.
            let pos: Vec<f64> = rs
                .iter()
                .map(|r| r.rms_lsb)
                .filter(|&e| e > EXACT)
                .collect();
            let ylo = pos.iter().cloned().fold(f64::INFINITY, f64::min);
            let yhi = pos.iter().cloned().fold(0.0, f64::max);
            let (ylo, yhi) = if pos.is_empty() {
                (1e-3, 1.0)
            } else {
                (ylo / 4.0, yhi * 2.0)
            };
            // Headroom above the highest point for the legend (upper right): its lines (the
            // front and one per variant) take `need` pixels of the ~480-pixel plot, which on
            // the log axis is this many more decades above the data's — so no point or label
            // lies under it.
            let lines = 1 + {
                let mut v: Vec<&str> = rs.iter().map(|r| r.variant.as_str()).collect();
                v.sort();
                v.dedup();
                v.len()
            };
            let need = (22 * lines + 30) as f64 / 480.0;
            let yhi = yhi * (yhi / ylo).powf(need.min(0.8) / (1.0 - need.min(0.8)));
            let tlo = rs.iter().map(|r| r.median_ms).fold(f64::INFINITY, f64::min);
            let thi = rs.iter().map(|r| r.median_ms).fold(0.0, f64::max);
            let _ = tlo;
            let thi = thi * 1.2;
            let y_of = |e: f64| if e > EXACT { e } else { ylo };
            let (pw, ph) = (900u32, 600u32);
            let mut buf = vec![0u8; (pw * ph * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
                root.fill(&WHITE).map_err(err)?;
                let mut chart = ChartBuilder::on(&root)
                    .caption(
                        format!("RMS error vs time per frame ({w}x{h})"),
                        (FAMILY, 22),
                    )
                    .margin(15)
                    .x_label_area_size(45)
                    .y_label_area_size(70)
                    .build_cartesian_2d(0.0..thi, (ylo..yhi).log_scale())
                    .map_err(err)?;
                chart
                    .configure_mesh()
                    .x_desc("median time per frame (ms)")
                    .y_desc("RMS error vs ideal (8-bit LSB)")
                    .y_label_formatter(&|v| tick(*v))
                    .label_style((FAMILY, 14))
                    .axis_desc_style((FAMILY, 16))
                    .draw()
                    .map_err(err)?;
                let mut front: Vec<(f64, f64)> = rs
                    .iter()
                    .filter(|r| r.pareto)
                    .map(|r| (r.median_ms, y_of(r.rms_lsb)))
                    .collect();
                front.sort_by(|a, b| a.0.total_cmp(&b.0));
                chart
                    .draw_series(LineSeries::new(front.clone(), RED.stroke_width(2)))
                    .map_err(err)?
                    .label("Pareto front")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
                let mut variants: Vec<&str> = rs.iter().map(|r| r.variant.as_str()).collect();
                variants.dedup();
                let mut seen = Vec::new();
                for v in variants {
                    if !seen.contains(&v) {
                        seen.push(v);
                    }
                }
                for (vi, v) in seen.iter().enumerate() {
                    let c = PALETTE[vi % PALETTE.len()];
                    let pts: Vec<&&Row> = rs.iter().filter(|r| r.variant == *v).collect();
                    chart
                        .draw_series(
                            pts.iter().map(|r| {
                                Circle::new((r.median_ms, y_of(r.rms_lsb)), 5, c.filled())
                            }),
                        )
                        .map_err(err)?
                        .label(v.to_string())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
                    chart
                        .draw_series(pts.iter().map(|r| {
                            let name = if r.rms_lsb > EXACT {
                                r.profile.clone()
                            } else {
                                format!("{} (exact)", r.profile)
                            };
                            Text::new(
                                name,
                                (r.median_ms * 1.03, y_of(r.rms_lsb) * 1.08),
                                (FAMILY, 13).into_font().color(&BLACK),
                            )
                        }))
                        .map_err(err)?;
                }
                chart
                    .draw_series(
                        front
                            .iter()
                            .map(|&p| Circle::new(p, 8, RED.stroke_width(2))),
                    )
                    .map_err(err)?;
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font((FAMILY, 14))
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(err)?;
                root.present().map_err(err)?;
            }
            out.push(save(
                buf,
                pw,
                ph,
                &dir.join(format!("error_vs_time_{w}x{h}.png")),
            )?);
        }
        Ok(out)
    }

    /// Horizontal bars: each unit's error alone (filled) and the cumulative error up to it
    /// (outlined).
    pub fn attribution(a: &Attribution, dir: &Path) -> Result<PathBuf, String> {
        font();
        let n = a.units.len().max(1);
        let (pw, ph) = (900u32, (140 + 46 * n as u32).max(300));
        let xmax = a
            .units
            .iter()
            .map(|u| u.alone_rms_lsb.max(u.cumulative_rms_lsb))
            .fold(a.actual_rms_lsb, f64::max)
            .max(1e-9)
            * 2.0; // room on the right for the legend
        let mut buf = vec![0u8; (pw * ph * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
            root.fill(&WHITE).map_err(err)?;
            let names: Vec<String> = a.units.iter().map(|u| u.unit.clone()).collect();
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!(
                        "Where {} loses precision ({}x{}, by {})",
                        a.profile,
                        a.width,
                        a.height,
                        a.grouping.describe()
                    ),
                    (FAMILY, 20),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(230)
                .build_cartesian_2d(0.0..xmax, -0.5..(n as f64 - 0.5))
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_y_mesh()
                .y_labels(n)
                .y_label_formatter(&|y| {
                    let k = y.round();
                    if (y - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                        let s = &names[names.len() - 1 - k as usize];
                        if s.chars().count() > 30 {
                            format!("{}…", s.chars().take(29).collect::<String>())
                        } else {
                            s.clone()
                        }
                    } else {
                        String::new()
                    }
                })
                .x_desc("RMS error of the output vs ideal (8-bit LSB)")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .draw()
                .map_err(err)?;
            let row = |k: usize| (n - 1 - k) as f64;
            chart
                .draw_series(a.units.iter().enumerate().map(|(k, u)| {
                    Rectangle::new(
                        [(0.0, row(k) - 0.35), (u.alone_rms_lsb, row(k) + 0.05)],
                        PALETTE[0].filled(),
                    )
                }))
                .map_err(err)?
                .label("this unit alone at the profile's precision")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], PALETTE[0].filled())
                });
            chart
                .draw_series(a.units.iter().enumerate().map(|(k, u)| {
                    Rectangle::new(
                        [(0.0, row(k) + 0.08), (u.cumulative_rms_lsb, row(k) + 0.38)],
                        PALETTE[1].filled(),
                    )
                }))
                .map_err(err)?
                .label("cumulative: every unit up to this one")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], PALETTE[1].filled())
                });
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(a.actual_rms_lsb, -0.5), (a.actual_rms_lsb, n as f64 - 0.5)],
                    BLACK.stroke_width(2),
                )))
                .map_err(err)?
                .label(format!(
                    "the profile's own run: {:.3} LSB",
                    a.actual_rms_lsb
                ))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FAMILY, 13))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(err)?;
            root.present().map_err(err)?;
        }
        save(
            buf,
            pw,
            ph,
            &dir.join(format!("attribution_{}.png", file_safe(&a.profile))),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// E = 3 and E = 1 stored at range 4 (stored 0.75, 0.25) and at range 8 (0.375, 0.125).
    fn output(range: f64, e: [f64; 2]) -> Output {
        Output {
            image: HostImage {
                width: 2,
                height: 1,
                data: e
                    .iter()
                    .map(|&e| [e / range, e / range, e / range, 1.0])
                    .collect(),
            },
            scale: range,
            bias: 0.0,
        }
    }

    #[test]
    fn outputs_compare_as_physical_values_across_encodings() {
        // The same E at two ranges is no error; one LSB of the reference's encoding (range 4:
        // 4/255 in E) in one colour channel of the other is exactly one LSB; alpha is not
        // rescaled (it would read as 255 LSB at half the scale otherwise).
        let reference = output(4.0, [3.0, 1.0]);
        let same = output(8.0, [3.0, 1.0]);
        let c = cmp(&same, &reference).unwrap();
        assert!(c.max_lsb < 1e-9, "{c:?}");
        let mut off = same.clone();
        off.image.data[1][2] += 4.0 / 255.0 / 8.0;
        let c = cmp(&off, &reference).unwrap();
        assert!((c.max_lsb - 1.0).abs() < 1e-9, "{c:?}");
        let biased = Output {
            bias: 0.5,
            image: HostImage {
                data: output(8.0, [2.5, 0.5]).image.data,
                ..same.image.clone()
            },
            ..same
        };
        assert!(cmp(&biased, &reference).unwrap().max_lsb < 1e-9);
    }

    fn row(w: u32, ms: f64, rms: f64) -> Row {
        Row {
            variant: "v".into(),
            width: w,
            height: w,
            profile: "p".into(),
            arithmetic: "integer".into(),
            median_ms: ms,
            runs: 1,
            max_lsb: rms,
            rms_lsb: rms,
            psnr_db: 0.0,
            effective_bits: 0.0,
            own_max_lsb: rms,
            own_rms_lsb: rms,
            pareto: false,
            clamped: ClampCounts::default(),
            clamped_stages: Vec::new(),
        }
    }

    #[test]
    fn pareto_front_keeps_only_undominated_rows_per_size() {
        let mut rows = vec![
            row(8, 1.0, 4.0),  // fastest: on the front
            row(8, 2.0, 1.0),  // on the front
            row(8, 3.0, 2.0),  // dominated by (2, 1)
            row(8, 4.0, 0.0),  // most accurate: on the front
            row(16, 9.0, 9.0), // alone at its size: on the front
            row(8, 2.0, 1.0),  // a tie with row 1: neither dominates the other
            row(8, 1.03, 5.0), // slower than row 0 by 3 %, within the noise: stays
            row(8, 1.2, 4.5),  // 20 % slower than row 0 and less accurate: leaves
        ];
        mark_pareto(&mut rows);
        let front: Vec<bool> = rows.iter().map(|r| r.pareto).collect();
        assert_eq!(front, [true, true, false, true, true, true, true, false]);
        // The case that made the margin: gl10 measured 0.02 ms faster than gl8 and is more
        // accurate; gl8 (15.2 ms) must not leave the front for that.
        let mut rows = vec![row(128, 15.2, 1.37), row(128, 15.18, 0.374)];
        mark_pareto(&mut rows);
        assert!(rows[0].pareto && rows[1].pareto);
    }

    /// By-instruction units name each instruction by its index, line and statement: a
    /// `disable` is "disable", and the iterations of a loop on one line are separate units.
    #[test]
    fn instruction_units_name_what_they_are() {
        let src = "image a = new 2 2\ntarget a\nenable blend\nfor k in 0..2 { clear k 0 0 0 }\ndisable blend\n";
        let prog = crate::lang::compile(src, std::path::Path::new("u.pipe"), &Default::default())
            .unwrap_or_else(|d| panic!("{d}"));
        let (of, names) = units(&prog, &Grouping::Instruction);
        assert_eq!(of.len(), prog.instrs.len());
        assert!(
            names.iter().any(|n| n.ends_with("line 3: enable")),
            "{names:?}"
        );
        assert!(
            names.iter().any(|n| n.ends_with("line 5: disable")),
            "{names:?}"
        );
        let clears = names.iter().filter(|n| n.contains("line 4:")).count();
        assert_eq!(clears, 2, "{names:?}");
    }

    /// A loss that halves per bit is rounding (no warning); one that stays, or barely falls,
    /// across 8 bits is flagged; small losses and single profiles are not.
    #[test]
    fn error_that_does_not_fall_with_bits_is_flagged() {
        let with = |profile: &str, own: f64| {
            let mut r = row(8, 1.0, own);
            r.profile = profile.into();
            r.own_rms_lsb = own;
            r
        };
        let rounding = [with("gl8", 1.0), with("gl12", 0.06), with("gl16", 0.004)];
        assert!(bits_warnings(&rounding).is_empty());
        let clamped = [with("gl8", 73.0), with("gl12", 72.9), with("gl16", 72.9)];
        let w = bits_warnings(&clamped);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("gl8 73.000") && w[0].contains("gl16 72.900"),
            "{w:?}"
        );
        assert!(w[0].contains("clamps no value"), "{w:?}");
        // With counts, the warning names the stage that clamped most and where.
        let mut counted = clamped.clone();
        let mut edges = ClampCounts::default();
        edges.0[0] = 96;
        let mut other = ClampCounts::default();
        other.0[7] = 3;
        counted[0].clamped_stages = vec![
            StageClamps {
                stage: "fill".into(),
                counts: other,
            },
            StageClamps {
                stage: "edges".into(),
                counts: edges,
            },
        ];
        counted[0].clamped = ClampCounts([96, 0, 0, 0, 0, 0, 0, 3]);
        let w = bits_warnings(&counted);
        assert!(
            w[0].contains("gl8 clamps 99 values") && w[0].contains("`edges`: 96 (transfer 96)"),
            "{w:?}"
        );
        assert!(bits_warnings(&[with("gl8", 0.4), with("gl16", 0.39)]).is_empty());
        assert!(bits_warnings(&[with("gl8", 73.0)]).is_empty());
        assert!(bits_warnings(&[with("gl8", 73.0), with("f32", 73.0)]).is_empty());
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn variants_parse_and_bad_ones_say_why() {
        let v = Variant::parse("ctable=256+lut=129").unwrap();
        assert_eq!(v.overrides, ["ctable=256", "lut=129"]);
        for bad in ["", "ctable", "a=1+b"] {
            let e = Variant::parse(bad).unwrap_err();
            assert!(e.contains("NAME=VALUE"), "{bad}: {e}");
        }
    }

    #[test]
    fn float_profiles_have_no_grid_to_attribute() {
        assert!(!has_grid(&Profile::ideal()));
        assert!(!has_grid(&Profile::preset("f32").unwrap()));
        assert!(has_grid(&Profile::preset("spec").unwrap()));
        assert!(has_grid(&Profile::gl8()));
    }

    #[test]
    fn file_names_are_safe() {
        assert_eq!(file_safe("gl8 fused=1 64x64"), "gl8_fused_1_64x64");
        assert_eq!(file_safe("gl12,table=unorm8"), "gl12_table_unorm8");
    }
}
