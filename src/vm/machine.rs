//! The interpreter: runs a [`Program`] on a GL-like state machine with one profile's arithmetic.
//!
//! This file holds the machine's state, its run loop and the helpers every instruction uses
//! (`--explain` notes, evaluating expressions, the environment expressions read). What each
//! instruction does is in `vm/step/`, by family; the `image` instruction and its generators in
//! `vm/sources.rs`; the memory budget in `vm/budget.rs`; the batching of point draws in
//! `vm/batch.rs`.

use super::batch::{PendingDraws, leaves_images_alone};
use super::expr::{Coord, CoordEnv, Env, Expr, Query};
use super::instr::*;
use crate::arith::{Arith, ClampCounts};
use crate::backend::{Cpu, Executor};
use crate::image::{HostImage, Image};
use crate::ops::accum::AccumBuffer;
use crate::ops::blend::BlendState;
use crate::ops::color_table::ColorTable;
use crate::ops::convolution::Filter;
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::pixel_texture::Texture;
use crate::pipeline::draw::{Fragment, PixelTexture};
use crate::pipeline::{Transfer, TransferState};
use crate::precision::{Limits, Profile};
use rayon::prelude::*;
use std::collections::HashMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use super::sources::{WaveGrid, WaveTerms};

/// A run-time error, located at the instruction that raised it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct RunError {
    pub span: Span,
    pub stage: Option<Arc<str>>,
    pub message: String,
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: error: {}",
            self.span.file, self.span.line, self.span.col, self.message
        )
    }
}

/// An image the program saved, with the encoding of its stored values.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Saved {
    pub image: String,
    pub path: PathBuf,
    pub width: u32,
    pub height: u32,
    pub bits: u8,
    /// physical value = scale · stored + bias.
    pub scale: f64,
    pub bias: f64,
}

/// A table handed to the host by `report_histogram` or `report_minmax`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TableReport {
    pub name: String,
    /// `histogram` or `minmax`.
    pub kind: &'static str,
    /// Histogram: one row per bin, the counts of R, G, B, A. Minmax: the minimum, then the
    /// maximum, of R, G, B, A.
    pub rows: Vec<[f64; 4]>,
}

/// Counters for what ran, what was skipped and what was reused.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    pub instructions: u64,
    pub draws: u64,
    pub copies: u64,
    pub pixels_transferred: u64,
    pub tables_built: u64,
    pub tables_reused: u64,
    pub kernels_built: u64,
    pub kernels_reused: u64,
    pub textures_built: u64,
    pub textures_reused: u64,
    /// `pixel_texture` bindings made, and those that shared an earlier binding's tables.
    pub bindings_made: u64,
    pub bindings_reused: u64,
    /// `when` blocks whose condition was false, and the instructions they skipped.
    pub skipped_blocks: u64,
    pub skipped_instructions: u64,
    /// Point draws that ran together with at least one other ([`PendingDraws`]), and the
    /// batches they ran in.
    pub batched_draws: u64,
    pub batches: u64,
    /// Fragments of point draws that the executor did not compute because they could not
    /// change the framebuffer (`backend::cull`).
    pub skipped_fragments: u64,
}

/// Wall time of one instruction.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Timing {
    pub index: usize,
    pub line: u32,
    pub stage: Option<String>,
    pub what: &'static str,
    pub seconds: f64,
}

/// The values one instruction clamped, in a machine whose arithmetic counts clamps
/// ([`crate::arith::ClampCounts`]); instructions that clamped nothing have no record.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ClampRecord {
    pub index: usize,
    pub line: u32,
    pub stage: Option<String>,
    pub what: &'static str,
    pub counts: ClampCounts,
}

/// One line of `run --explain`: what an instruction did and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Explain {
    pub index: usize,
    /// The source line of the instruction (its span).
    pub line: u32,
    /// What kind of event this is, for the per-stage summary (`vm::explain`).
    pub kind: ExplainKind,
    pub text: String,
}

/// The kinds of `--explain` records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExplainKind {
    /// A table, kernel or texture was evaluated and built.
    Built,
    /// A table, kernel or texture was not rebuilt (definition or contents unchanged).
    Reused,
    /// A `when` condition was true: its block ran.
    WhenTrue,
    /// A `when` condition was false: its block was skipped.
    WhenFalse,
    /// Pixels went through pixel transfer (the stages that ran, and those dropped).
    Transfer,
    /// Pixels went through the fragment operations.
    Fragments,
    /// Anything else (image definitions, culled draws, …).
    Info,
}

/// A cached resource: the instruction and evaluated contents it was built from.
pub(super) struct Cached<T> {
    pub(super) instr: Instr,
    pub(super) values: Vec<f64>,
    pub(super) value: Arc<T>,
}

/// The VM for one arithmetic.
pub struct Machine<Ar: Arith> {
    pub ar: Ar,
    pub profile: Profile,
    pub images: HashMap<String, Image<Ar::S>>,
    pub(super) tables: HashMap<String, Cached<ColorTable<Ar>>>,
    pub(super) kernels: HashMap<String, Cached<Filter<Ar>>>,
    pub(super) textures: HashMap<String, Cached<Texture<Ar>>>,
    pub(super) transfer: TransferState<Ar>,
    /// The entries each pixel map was defined from (a redefinition with the same entries
    /// keeps the map).
    pub(super) pixel_map_values: [Vec<f64>; 4],
    pub(super) pixel_texture: Option<PixelTexture<Ar>>,
    pub(super) pixel_texture_enabled: bool,
    pub(super) blend: BlendState,
    pub(super) blend_enabled: bool,
    pub(super) mask: [bool; 4],
    pub(super) target: Option<String>,
    pub(super) raster: (i64, i64),
    pub(super) accum: HashMap<String, AccumBuffer<Ar::A>>,
    pub histogram: Option<Histogram>,
    pub minmax: Minmax,
    pub registers: HashMap<String, f64>,
    /// Values the host gave the program's inputs ([`Machine::set_input`]); kept across frames.
    inputs: HashMap<String, f64>,
    pub reports: Vec<(String, f64)>,
    /// `report_histogram` / `report_minmax` results, in program order.
    pub table_reports: Vec<TableReport>,
    pub saved: Vec<Saved>,
    pub stats: Stats,
    pub timings: Vec<Timing>,
    /// What each instruction clamped, when the arithmetic counts clamps (this frame).
    pub clamps: Vec<ClampRecord>,
    /// When `Some`, every instruction appends what it did.
    pub explain: Option<Vec<Explain>>,
    /// When false, `save` records the image but writes nothing (tests and studies).
    pub write_files: bool,
    /// A `save` to this path keeps the image in [`Machine::captured`] instead of writing it
    /// (the frames of a GIF, encoded by the caller as they come).
    pub capture: Option<PathBuf>,
    /// The image of the last `save` to [`Machine::capture`]: its stored values.
    pub captured: Option<HostImage>,
    /// Images the host hands the program ([`Machine::provide_image`]): an `image NAME = load …`
    /// of one of these names takes it instead of reading the file.
    pub(super) provided: HashMap<String, HostImage>,
    /// Called after each instruction, when set (for divergence searches).
    pub on_step: Option<Box<dyn FnMut(usize, &Machine<Ar>) + Send>>,
    /// Called before each instruction with its index, its stage label and the arithmetic, when
    /// set: a precision study (src/study.rs) swaps the arithmetic between instructions to run one
    /// stage at a profile's precision and the rest ideal. Never called inside an instruction.
    pub before_step: Option<Box<dyn FnMut(usize, Option<&str>, &mut Ar) + Send>>,
    /// What runs the pixels: the CPU reference unless a GPU executor is installed.
    pub executor: Box<dyn Executor<Ar>>,
    /// When true (the default), consecutive point draws into one framebuffer are handed to
    /// the executor together ([`PendingDraws`]); false runs each at its instruction. Either
    /// gives the same images (tests/draw_batching.rs).
    pub batch_draws: bool,
    /// Point draws recorded but not run yet ([`Machine::flush_draws`]).
    pub(super) pending: Option<PendingDraws<Ar>>,
    /// The pixel-texture bindings made so far, so that binding the same texture the same way
    /// again (the next frame of an animation) shares the tables the first binding built
    /// (its per-code texel table is 65,536 filtered texels in `gl8` for a 2D texture). Only
    /// bindings of textures still defined are kept.
    pub(super) bindings: Vec<PixelTexture<Ar>>,
    /// The compiled transfer and fragment state of the latest point draw, kept while only
    /// draws and raster positions follow (any other instruction may change the state), so
    /// that consecutive draws share them — and the executor the tables it builds from them
    /// (Stage 6 of `caustics.pipe` draws each pass four times with one state).
    pub(super) draw_state: Option<DrawState<Ar>>,
}

/// A draw's compiled transfer and fragment state, shared by the draws that have it.
type DrawState<Ar> = (Arc<Transfer<Ar>>, Arc<Fragment<Ar>>);

fn name_of(what: &str, name: &str) -> String {
    format!("{what} `{name}`")
}

impl<Ar: Arith> Machine<Ar> {
    pub fn new(profile: &Profile) -> Self {
        Machine {
            ar: Ar::new(profile),
            profile: profile.clone(),
            images: HashMap::new(),
            tables: HashMap::new(),
            kernels: HashMap::new(),
            textures: HashMap::new(),
            transfer: TransferState::default(),
            pixel_map_values: Default::default(),
            pixel_texture: None,
            pixel_texture_enabled: false,
            blend: BlendState::default(),
            blend_enabled: false,
            mask: [true; 4],
            target: None,
            raster: (0, 0),
            accum: HashMap::new(),
            histogram: None,
            minmax: Minmax::default(),
            registers: HashMap::new(),
            inputs: HashMap::new(),
            reports: Vec::new(),
            table_reports: Vec::new(),
            saved: Vec::new(),
            stats: Stats::default(),
            timings: Vec::new(),
            clamps: Vec::new(),
            explain: None,
            write_files: true,
            capture: None,
            captured: None,
            provided: HashMap::new(),
            on_step: None,
            before_step: None,
            executor: Box::new(Cpu::default()),
            batch_draws: true,
            pending: None,
            bindings: Vec::new(),
            draw_state: None,
        }
    }

    /// Clears per-frame results but keeps images, tables, kernels and textures (and their
    /// caches), so that the next frame of an animation rebuilds only what changed.
    pub fn begin_frame(&mut self) {
        self.draw_state = None;
        self.transfer = TransferState::default();
        self.pixel_texture = None;
        self.pixel_texture_enabled = false;
        self.blend = BlendState::default();
        self.blend_enabled = false;
        self.mask = [true; 4];
        self.target = None;
        self.raster = (0, 0);
        self.histogram = None;
        self.minmax = Minmax::default();
        self.registers.clear();
        self.reports.clear();
        self.table_reports.clear();
        self.saved.clear();
        self.stats = Stats::default();
        self.timings.clear();
        self.clamps.clear();
        if let Some(e) = &mut self.explain {
            e.clear();
        }
    }

    pub(super) fn limits(&self) -> Limits {
        self.profile.limits
    }

    /// Sets a run-time input (`input name = …`) for the runs that follow: the register holds
    /// `value` instead of the program's default from the start of each run (an animation sets
    /// `t` and reruns one compiled program). A name the program does not declare is an error
    /// when it runs.
    pub fn set_input(&mut self, name: &str, value: f64) {
        self.inputs.insert(name.to_string(), value);
    }

    /// Runs every instruction in order, with the program's inputs in their registers.
    /// Hands the program an image: every `image NAME = load "…"` takes `image` instead of
    /// reading its file, its values entering as float pixel data do (clamped and rounded in
    /// unorm profiles, kept in `spec`, `f32` and `ideal`). For running a program on an image in
    /// memory; it stays until [`Machine::clear_provided`].
    pub fn provide_image(&mut self, name: &str, image: HostImage) {
        self.provided.insert(name.to_string(), image);
    }

    /// Forgets every provided image.
    pub fn clear_provided(&mut self) {
        self.provided.clear();
    }

    pub fn run(&mut self, program: &Program) -> Result<(), RunError> {
        if let Some(name) = self
            .inputs
            .keys()
            .find(|n| !program.inputs.iter().any(|i| &i.name == *n))
        {
            let declared: Vec<&str> = program.inputs.iter().map(|i| i.name.as_str()).collect();
            return Err(RunError {
                span: Span {
                    file: "(host)".into(),
                    ..Default::default()
                },
                stage: None,
                message: format!(
                    "the host sets the input `{name}`, which the program does not declare ({})",
                    if declared.is_empty() {
                        "it has no inputs".to_string()
                    } else {
                        format!("its inputs: {}", declared.join(", "))
                    }
                ),
            });
        }
        for i in &program.inputs {
            let v = self.inputs.get(&i.name).copied().unwrap_or(i.default);
            self.registers.insert(i.name.clone(), v);
        }
        let ran = self.run_instrs(program);
        // Draws still held back run now, also after an error: the images then hold what every
        // instruction before the failing one did.
        let flushed = self.flush_draws_between();
        ran?;
        flushed.map_err(|message| {
            let li = program
                .instrs
                .last()
                .expect("a pending draw has an instruction");
            RunError {
                span: li.span.clone(),
                stage: li.stage.clone(),
                message,
            }
        })
    }

    fn run_instrs(&mut self, program: &Program) -> Result<(), RunError> {
        let mut skip_until = 0usize;
        for (index, li) in program.instrs.iter().enumerate() {
            if index < skip_until {
                continue;
            }
            if self.pending.is_some()
                && !leaves_images_alone(&li.instr)
                && !self.joins_pending(&li.instr)
            {
                self.flush_draws_between().map_err(|message| RunError {
                    span: li.span.clone(),
                    stage: li.stage.clone(),
                    message,
                })?;
            }
            if let Instr::SkipUnless { cond, count } = &li.instr {
                let v = self.eval(cond).map_err(|message| RunError {
                    span: li.span.clone(),
                    stage: li.stage.clone(),
                    message,
                })?;
                self.stats.instructions += 1;
                if v == 0.0 {
                    self.stats.skipped_blocks += 1;
                    self.stats.skipped_instructions += *count as u64;
                    skip_until = index + 1 + count;
                    let at = self.explain.is_some().then(|| self.register_values(cond));
                    self.note_kind(index, ExplainKind::WhenFalse, || {
                        format!(
                            "when `{}`: false{}, {count} instructions skipped",
                            super::print::print_expr(cond),
                            at.unwrap_or_default()
                        )
                    });
                } else {
                    let at = self.explain.is_some().then(|| self.register_values(cond));
                    self.note_kind(index, ExplainKind::WhenTrue, || {
                        format!(
                            "when `{}`: true{}, its {count} instructions run",
                            super::print::print_expr(cond),
                            at.unwrap_or_default()
                        )
                    });
                }
                self.set_explain_line(index, li.span.line);
                continue;
            }
            if let Some(f) = &mut self.before_step {
                f(index, li.stage.as_deref(), &mut self.ar);
            }
            let start = Instant::now();
            let clamped_before = self.ar.clamp_counts();
            self.step(index, &li.instr).map_err(|message| RunError {
                span: li.span.clone(),
                stage: li.stage.clone(),
                message,
            })?;
            if let (Some(before), Some(after)) = (clamped_before, self.ar.clamp_counts()) {
                let counts = after.since(&before);
                if counts.total() > 0 {
                    self.clamps.push(ClampRecord {
                        index,
                        line: li.span.line,
                        stage: li.stage.as_deref().map(str::to_string),
                        what: instr_name(&li.instr),
                        counts,
                    });
                }
            }
            self.stats.instructions += 1;
            self.set_explain_line(index, li.span.line);
            self.timings.push(Timing {
                index,
                line: li.span.line,
                stage: li.stage.as_deref().map(str::to_string),
                what: instr_name(&li.instr),
                seconds: Duration::as_secs_f64(&start.elapsed()),
            });
            if let Some(mut f) = self.on_step.take() {
                f(index, self);
                self.on_step = Some(f);
            }
        }
        Ok(())
    }

    pub(super) fn note(&mut self, index: usize, text: impl FnOnce() -> String) {
        self.note_kind(index, ExplainKind::Info, text)
    }

    pub(super) fn note_kind(
        &mut self,
        index: usize,
        kind: ExplainKind,
        text: impl FnOnce() -> String,
    ) {
        if let Some(e) = &mut self.explain {
            e.push(Explain {
                index,
                line: 0,
                kind,
                text: text(),
            });
        }
    }

    /// ` at rx0 = …, rxs = …`: the registers an expression reads, with their values.
    fn register_values(&self, e: &Expr) -> String {
        let regs = e.registers();
        if regs.is_empty() {
            return String::new();
        }
        let vals: Vec<String> = regs
            .iter()
            .map(|r| match self.registers.get(*r) {
                Some(v) => format!("{r} = {v:.4}"),
                None => format!("{r} unset"),
            })
            .collect();
        format!(" at {}", vals.join(", "))
    }

    /// Gives the records of instruction `index` its source line.
    fn set_explain_line(&mut self, index: usize, line: u32) {
        if let Some(e) = &mut self.explain {
            for r in e.iter_mut().rev().take_while(|r| r.index == index) {
                r.line = line;
            }
        }
    }

    pub(super) fn eval(&self, e: &Expr) -> Result<f64, String> {
        e.eval(&MachineEnv::of(self))
    }
    pub(super) fn eval4(&self, e: &[Expr; 4]) -> Result<[f64; 4], String> {
        Ok([
            self.eval(&e[0])?,
            self.eval(&e[1])?,
            self.eval(&e[2])?,
            self.eval(&e[3])?,
        ])
    }
    /// A convolution border colour: float pixel data, finite and within
    /// ±[`crate::arith::FLOAT_PIXEL_LIMIT`].
    pub(super) fn border_color(&self, e: &[Expr; 4]) -> Result<[f64; 4], String> {
        let c = self.eval4(e)?;
        for v in c {
            crate::arith::check_float_pixel(v).map_err(|e| format!("border colour: {e}"))?;
        }
        Ok(c)
    }
    /// Evaluates a size: a whole number in 1..=max.
    pub(super) fn size(&self, e: &Expr, what: &str, max: u64) -> Result<u32, String> {
        let v = self.eval(e)?;
        if v.fract() != 0.0 || v < 1.0 {
            return Err(format!(
                "{what} must be a whole number ≥ 1, got {}",
                super::print::fmt_num(v)
            ));
        }
        if v > max as f64 {
            return Err(format!("{what} {v} exceeds the profile limit {max}"));
        }
        Ok(v as u32)
    }
    pub(super) fn int(&self, e: &Expr, what: &str) -> Result<i64, String> {
        let v = self.eval(e)?;
        if v.fract() != 0.0 || v.abs() > 1e9 {
            return Err(format!(
                "{what} must be a whole number, got {}",
                super::print::fmt_num(v)
            ));
        }
        Ok(v as i64)
    }

    pub(super) fn image(&self, name: &str) -> Result<&Image<Ar::S>, String> {
        self.images
            .get(name)
            .ok_or_else(|| format!("no image named `{name}`"))
    }

    pub(super) fn target_name(&self) -> Result<String, String> {
        self.target
            .clone()
            .ok_or_else(|| "no framebuffer: select one with `target NAME` first".to_string())
    }

    /// The contents of a table/kernel/texture body as host values.
    pub(super) fn eval_body(
        &self,
        body: &Body,
        n: usize,
        comps: usize,
        coords: impl Fn(usize) -> [Option<f64>; 6] + Sync,
    ) -> Result<Vec<Vec<f64>>, String> {
        match body {
            Body::List(entries) => {
                if entries.len() != n {
                    return Err(format!(
                        "the list has {} entries; {n} are needed",
                        entries.len()
                    ));
                }
                entries
                    .iter()
                    .enumerate()
                    .map(|(k, e)| {
                        if e.len() != comps {
                            return Err(format!(
                                "entry {k} has {} components; {comps} are needed",
                                e.len()
                            ));
                        }
                        e.iter().map(|x| self.eval(x)).collect()
                    })
                    .collect()
            }
            Body::Expr(exprs) => {
                if exprs.len() != comps {
                    return Err(format!(
                        "the body has {} expressions; the format needs {comps}",
                        exprs.len()
                    ));
                }
                // Entries are independent: filled in parallel, collected in order; the error
                // reported is the first failing entry's, whatever the thread count.
                let base = MachineEnv::of(self);
                let entries: Vec<Result<Vec<f64>, String>> = (0..n)
                    .into_par_iter()
                    .with_min_len(256)
                    .map(|k| {
                        let env = CoordEnv {
                            base: &base,
                            vals: coords(k),
                        };
                        exprs.iter().map(|e| e.eval(&env)).collect()
                    })
                    .collect();
                entries.into_iter().collect()
            }
        }
    }

    /// A host copy of an image (values as stored).
    pub fn host_image(&self, name: &str) -> Option<HostImage> {
        self.images.get(name).map(|i| i.to_host(&self.ar))
    }
}

/// A short name of an instruction, for timings.
pub fn instr_name(i: &Instr) -> &'static str {
    match i {
        Instr::Image { .. } => "image",
        Instr::Table { .. } => "table",
        Instr::Kernel { .. } => "kernel",
        Instr::Separable { .. } => "separable",
        Instr::Texture { .. } => "texture",
        Instr::TextureFromImage { .. } => "texture_from",
        Instr::Enable(_, true) => "enable",
        Instr::Enable(_, false) => "disable",
        Instr::ScaleBias { .. } => "pixel_transfer",
        Instr::PixelMap { .. } => "pixel_map",
        Instr::MapColor(_) => "pixel_transfer",
        Instr::BindTable { .. } => "color_table",
        Instr::BindKernel { .. } => "convolution_filter",
        Instr::ConvolutionBorder { .. } => "convolution_border",
        Instr::ConvolutionParameter { .. } => "convolution_parameter",
        Instr::ColorMatrix(_) => "color_matrix",
        Instr::HistogramParams { .. } => "histogram",
        Instr::MinmaxParams { .. } => "minmax",
        Instr::ResetHistogram => "reset_histogram",
        Instr::ResetMinmax => "reset_minmax",
        Instr::PixelTexture { .. } => "pixel_texture",
        Instr::BlendFunc { .. } => "blend_func",
        Instr::BlendEquation(_) => "blend_equation",
        Instr::BlendColor(_) => "blend_color",
        Instr::ColorMask(_) => "color_mask",
        Instr::Target(_) => "target",
        Instr::RasterPos { .. } => "raster_pos",
        Instr::Draw { .. } => "draw",
        Instr::Copy { .. } => "copy",
        Instr::Read { .. } => "read",
        Instr::ReadTexture { .. } => "read_texture",
        Instr::Clear(_) => "clear",
        Instr::ClearAccum(_) => "clear_accum",
        Instr::Accum { .. } => "accum",
        Instr::Save { .. } => "save",
        Instr::Let { .. } => "set",
        Instr::Report { .. } => "report",
        Instr::ReportHistogram { .. } => "report_histogram",
        Instr::ReportMinmax { .. } => "report_minmax",
        Instr::SkipUnless { .. } => "when",
    }
}

/// What expressions can read from a running machine: the parts of its state queries see (all
/// shared references, so one environment can serve threads that fill a table in parallel).
struct MachineEnv<'a, Ar: Arith> {
    ar: &'a Ar,
    minmax: &'a Minmax,
    histogram: &'a Option<Histogram>,
    registers: &'a HashMap<String, f64>,
    images: &'a HashMap<String, Image<Ar::S>>,
}

impl<'a, Ar: Arith> MachineEnv<'a, Ar> {
    fn of(m: &'a Machine<Ar>) -> Self {
        MachineEnv {
            ar: &m.ar,
            minmax: &m.minmax,
            histogram: &m.histogram,
            registers: &m.registers,
            images: &m.images,
        }
    }
}

impl<Ar: Arith> Env for MachineEnv<'_, Ar> {
    fn coord(&self, _: Coord) -> Option<f64> {
        None
    }
    fn query(&self, q: &Query, eval: &dyn Fn(&Expr) -> Result<f64, String>) -> Result<f64, String> {
        let m = self;
        let comp = |c: usize| -> Result<usize, String> {
            if c < 4 {
                Ok(c)
            } else {
                Err(format!("component {c} is not r, g, b or a"))
            }
        };
        match q {
            Query::MinmaxMin(c) | Query::MinmaxMax(c) => {
                let c = comp(*c)?;
                if m.minmax.count == 0 {
                    return Err(format!(
                        "{q}: no pixels have passed minmax since it was last reset (enable minmax before the draw)"
                    ));
                }
                Ok(if matches!(q, Query::MinmaxMin(_)) {
                    m.minmax.min[c]
                } else {
                    m.minmax.max[c]
                })
            }
            Query::Histogram { component, bin } => {
                let c = comp(*component)?;
                let h = m
                    .histogram
                    .as_ref()
                    .ok_or_else(|| format!("{q}: no histogram has been collected"))?;
                let b = eval(bin)?;
                if b.fract() != 0.0 || b < 0.0 || b >= h.width as f64 {
                    return Err(format!("{q}: bin {b} is outside 0..{}", h.width));
                }
                Ok(h.counts[b as usize][c] as f64)
            }
            Query::Register(n) => m
                .registers
                .get(n)
                .copied()
                .ok_or_else(|| format!("register `{n}` has not been set")),
            Query::ImageWidth(n) => m
                .images
                .get(n)
                .map(|i| i.width as f64)
                .ok_or_else(|| name_of("no image", n)),
            Query::ImageHeight(n) => m
                .images
                .get(n)
                .map(|i| i.height as f64)
                .ok_or_else(|| name_of("no image", n)),
            Query::Pixel {
                image,
                x,
                y,
                component,
            } => {
                let img = m
                    .images
                    .get(image)
                    .ok_or_else(|| name_of("no image", image))?;
                let (x, y) = (eval(x)?, eval(y)?);
                if x.fract() != 0.0
                    || y.fract() != 0.0
                    || x < 0.0
                    || y < 0.0
                    || x >= img.width as f64
                    || y >= img.height as f64
                {
                    return Err(format!(
                        "{q}: ({x}, {y}) is outside the {}×{} image",
                        img.width, img.height
                    ));
                }
                Ok(m.ar.value(img.at(x as u32, y as u32)[comp(*component)?], img.slot))
            }
        }
    }
}
