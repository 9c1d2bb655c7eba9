//! The interpreter: runs a [`Program`] on a GL-like state machine with one profile's arithmetic.

use super::expr::{Coord, CoordEnv, Env, Expr, Query};
use super::instr::*;
use crate::arith::{Arith, ClampCounts, Slot};
use crate::backend::{Cpu, Executor};
use crate::image::{HostImage, Image};
use crate::ops::accum::AccumBuffer;
use crate::ops::blend::{Blend, BlendState};
use crate::ops::color_table::ColorTable;
use crate::ops::convolution::Filter;
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::pixel_texture::Texture;
use crate::pipeline::draw::{BatchOp, BatchOpKind, Fragment, PixelTexture, PointDraw};
use crate::pipeline::{Purpose, Transfer, TransferState};
use crate::precision::{Limits, Profile};
use rayon::prelude::*;
use std::collections::HashMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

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
struct Cached<T> {
    instr: Instr,
    values: Vec<f64>,
    value: Arc<T>,
}

/// What writing a file costs a pixel while it is written: the host copy (four f64) and the
/// encoder's buffer (at most four 16-bit samples).
const SAVE_BYTES_PER_PIXEL: u64 = 32 + 8;

/// The VM for one arithmetic.
pub struct Machine<Ar: Arith> {
    pub ar: Ar,
    pub profile: Profile,
    pub images: HashMap<String, Image<Ar::S>>,
    tables: HashMap<String, Cached<ColorTable<Ar>>>,
    kernels: HashMap<String, Cached<Filter<Ar>>>,
    textures: HashMap<String, Cached<Texture<Ar>>>,
    transfer: TransferState<Ar>,
    /// The entries each pixel map was defined from (a redefinition with the same entries
    /// keeps the map).
    pixel_map_values: [Vec<f64>; 4],
    pixel_texture: Option<PixelTexture<Ar>>,
    pixel_texture_enabled: bool,
    blend: BlendState,
    blend_enabled: bool,
    mask: [bool; 4],
    target: Option<String>,
    raster: (i64, i64),
    accum: HashMap<String, AccumBuffer<Ar::A>>,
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
    provided: HashMap<String, HostImage>,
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
    pending: Option<PendingDraws<Ar>>,
    /// The pixel-texture bindings made so far, so that binding the same texture the same way
    /// again (the next frame of an animation) shares the tables the first binding built
    /// (its per-code texel table is 65,536 filtered texels in `gl8` for a 2D texture). Only
    /// bindings of textures still defined are kept.
    bindings: Vec<PixelTexture<Ar>>,
    /// The compiled transfer and fragment state of the latest point draw, kept while only
    /// draws and raster positions follow (any other instruction may change the state), so
    /// that consecutive draws share them — and the executor the tables it builds from them
    /// (Stage 6 of `caustics.pipe` draws each pass four times with one state).
    draw_state: Option<DrawState<Ar>>,
}

/// A draw's compiled transfer and fragment state, shared by the draws that have it.
type DrawState<Ar> = (Arc<Transfer<Ar>>, Arc<Fragment<Ar>>);

/// Consecutive point draws into one framebuffer that none of them reads, held back so that the
/// executor can run them together ([`Executor::draw_points`]). Only instructions that neither
/// read nor write image contents ([`leaves_images_alone`]) run while draws are pending; any
/// other instruction, and the end of a run, runs them first. Each draw carries the state it was
/// issued with, so holding it back changes no pixel.
struct PendingDraws<Ar: Arith> {
    target: String,
    draws: Vec<PendingDraw<Ar>>,
    /// glAccum and glClear of the target issued among the draws, each after the draws before
    /// it ([`Machine::joins_pending`]): pixel-local, so the executor runs them band by band
    /// with the draws.
    ops: Vec<BatchOp<Ar::S>>,
    /// The instruction index of the latest draw: when the batch runs between instructions,
    /// its timing is charged with the batch's time.
    last: usize,
}

struct PendingDraw<Ar: Arith> {
    t: Arc<Transfer<Ar>>,
    frag: Arc<Fragment<Ar>>,
    src: String,
    x0: i64,
    y0: i64,
}

/// The most draws held back at once (draws of one state share it, so each costs little
/// more than its position; the CPU executor builds their tables together, and summarises each
/// source's tiles once per batch: Stage 6 of `caustics.pipe` at 512² is one batch of 5,505).
const MAX_PENDING: usize = 8192;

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

    fn limits(&self) -> Limits {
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

    /// Checks, before anything runs, that every `save` has a directory to write into (when the
    /// machine writes files), and that the images and textures of constant size the
    /// program defines (and the files it loads, from their headers) fit the memory budget
    /// together, counting each name at its largest definition. The error names the definition
    /// at which the running total passes the budget. What only a run can size (an image whose
    /// size is a run-time value, working copies) is checked again as each is made.
    pub fn preflight(&self, program: &Program) -> Result<(), RunError> {
        let lim = self.limits();
        let px = self.pixel_bytes();
        let mut largest: HashMap<(&str, bool), u64> = HashMap::new();
        let mut total = 0u64;
        for li in &program.instrs {
            let (key, bytes) = match &li.instr {
                Instr::Image {
                    name,
                    width,
                    height,
                    source,
                } => {
                    let n = match (&**source, &**width, &**height) {
                        (ImageSource::Load(_), _, _) if self.provided.contains_key(name) => {
                            let i = &self.provided[name];
                            i.width as u64 * i.height as u64
                        }
                        (ImageSource::Load(path), _, _) => match HostImage::dimensions(path) {
                            Ok((w, h)) => w as u64 * h as u64,
                            Err(_) => continue, // reported when the load runs
                        },
                        (_, Expr::Lit(w), Expr::Lit(h)) if *w >= 1.0 && *h >= 1.0 => {
                            (*w as u64).saturating_mul(*h as u64)
                        }
                        _ => continue,
                    };
                    ((name.as_str(), false), n.saturating_mul(px))
                }
                Instr::Texture { name, size, .. } => {
                    let mut n = 1u64;
                    for e in size.iter() {
                        match e {
                            Expr::Lit(v) if *v >= 1.0 => n = n.saturating_mul(*v as u64),
                            _ => n = 0,
                        }
                    }
                    ((name.as_str(), true), n.saturating_mul(px + 8))
                }
                Instr::Save { image, path, .. } => {
                    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
                    if let Some(dir) = dir.filter(|d| self.write_files && !d.is_dir()) {
                        return Err(RunError {
                            span: li.span.clone(),
                            stage: li.stage.clone(),
                            message: format!(
                                "cannot save to {}: directory {} does not exist",
                                path.display(),
                                dir.display()
                            ),
                        });
                    }
                    // The host copy and the encoder's buffer, while the file is written.
                    let held = largest.get(&(image.as_str(), false)).copied().unwrap_or(0);
                    let transient = held / px * SAVE_BYTES_PER_PIXEL;
                    if let Err(message) = lim.reserve(&format!("save {image}"), total, transient) {
                        return Err(RunError {
                            span: li.span.clone(),
                            stage: li.stage.clone(),
                            message: format!(
                                "{message}; counted before running, with every image and texture of the program at its largest"
                            ),
                        });
                    }
                    continue;
                }
                _ => continue,
            };
            let slot = largest.entry(key).or_insert(0);
            if bytes > *slot {
                total += bytes - *slot;
                *slot = bytes;
                let kind = if key.1 { "texture" } else { "image" };
                if let Err(message) =
                    lim.reserve(&format!("{kind} {}", key.0), total - bytes, bytes)
                {
                    return Err(RunError {
                        span: li.span.clone(),
                        stage: li.stage.clone(),
                        message: format!(
                            "{message}; counted before running, with every image and texture of the program at its largest"
                        ),
                    });
                }
            }
        }
        Ok(())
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

    fn note(&mut self, index: usize, text: impl FnOnce() -> String) {
        self.note_kind(index, ExplainKind::Info, text)
    }

    fn note_kind(&mut self, index: usize, kind: ExplainKind, text: impl FnOnce() -> String) {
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

    fn eval(&self, e: &Expr) -> Result<f64, String> {
        e.eval(&MachineEnv::of(self))
    }
    fn eval4(&self, e: &[Expr; 4]) -> Result<[f64; 4], String> {
        Ok([
            self.eval(&e[0])?,
            self.eval(&e[1])?,
            self.eval(&e[2])?,
            self.eval(&e[3])?,
        ])
    }
    /// A convolution border colour: float pixel data, finite and within
    /// ±[`crate::arith::FLOAT_PIXEL_LIMIT`].
    fn border_color(&self, e: &[Expr; 4]) -> Result<[f64; 4], String> {
        let c = self.eval4(e)?;
        for v in c {
            crate::arith::check_float_pixel(v).map_err(|e| format!("border colour: {e}"))?;
        }
        Ok(c)
    }
    /// Evaluates a size: a whole number in 1..=max.
    fn size(&self, e: &Expr, what: &str, max: u64) -> Result<u32, String> {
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
    fn int(&self, e: &Expr, what: &str) -> Result<i64, String> {
        let v = self.eval(e)?;
        if v.fract() != 0.0 || v.abs() > 1e9 {
            return Err(format!(
                "{what} must be a whole number, got {}",
                super::print::fmt_num(v)
            ));
        }
        Ok(v as i64)
    }

    /// Bytes of one stored pixel (four samples).
    fn pixel_bytes(&self) -> u64 {
        4 * std::mem::size_of::<Ar::S>() as u64
    }
    fn accum_pixel_bytes(&self) -> u64 {
        4 * std::mem::size_of::<Ar::A>() as u64
    }
    fn image_bytes(&self, i: &Image<Ar::S>) -> u64 {
        i.data.len() as u64 * self.pixel_bytes()
    }
    fn texture_bytes(&self, c: &Cached<Texture<Ar>>) -> u64 {
        c.value.texels.len() as u64 * self.pixel_bytes() + c.values.len() as u64 * 8
    }
    fn accum_bytes(&self, a: &AccumBuffer<Ar::A>) -> u64 {
        a.data.len() as u64 * self.accum_pixel_bytes()
    }

    /// What the machine holds in images, textures and accumulation buffers: what the memory
    /// budget ([`Limits::memory_budget`]) counts. Tables, kernels and histograms are at most
    /// `max_table` or `max_kernel`² entries and are not counted.
    pub fn held_bytes(&self) -> u64 {
        let images: u64 = self.images.values().map(|i| self.image_bytes(i)).sum();
        let textures: u64 = self.textures.values().map(|c| self.texture_bytes(c)).sum();
        let accum: u64 = self.accum.values().map(|a| self.accum_bytes(a)).sum();
        images + textures + accum
    }

    /// Checks the memory budget for (re)defining image `name`, before anything is allocated or
    /// decoded: the new image (and, for a loaded file, the decoder's and the host copy's
    /// buffers), less the image it replaces.
    fn reserve_image(
        &self,
        name: &str,
        width: &Expr,
        height: &Expr,
        source: &ImageSource,
    ) -> Result<(), String> {
        let lim = self.limits();
        let (w, h, extra) = match source {
            ImageSource::Load(_) if self.provided.contains_key(name) => {
                let i = &self.provided[name];
                (i.width as u64, i.height as u64, 0)
            }
            ImageSource::Load(path) => {
                let (w, h) = HostImage::dimensions(path).map_err(|e| e.to_string())?;
                // Decoded RGBA16 (8 B), its host copy (32 B), the decoder's own (≤ 16 B).
                (w as u64, h as u64, 56)
            }
            _ => {
                let w = self.size(width, "image width", lim.max_side as u64)?;
                let h = self.size(height, "image height", lim.max_side as u64)?;
                (w as u64, h as u64, 0)
            }
        };
        let old = self.images.get(name).map_or(0, |i| self.image_bytes(i));
        lim.reserve(
            &format!("image {name} ({w}×{h})"),
            self.held_bytes() - old,
            w.saturating_mul(h)
                .saturating_mul(self.pixel_bytes() + extra),
        )
    }

    fn check_image_size(&self, w: u32, h: u32) -> Result<(), String> {
        let l = self.limits();
        if w as u64 * h as u64 > l.max_pixels {
            return Err(format!(
                "a {w}×{h} image has {} pixels, over the profile limit of {}",
                w as u64 * h as u64,
                l.max_pixels
            ));
        }
        Ok(())
    }

    fn image(&self, name: &str) -> Result<&Image<Ar::S>, String> {
        self.images
            .get(name)
            .ok_or_else(|| format!("no image named `{name}`"))
    }

    fn target_name(&self) -> Result<String, String> {
        self.target
            .clone()
            .ok_or_else(|| "no framebuffer: select one with `target NAME` first".to_string())
    }

    /// The contents of a table/kernel/texture body as host values.
    fn eval_body(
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

    fn step(&mut self, index: usize, instr: &Instr) -> Result<(), String> {
        let lim = self.limits();
        if !matches!(instr, Instr::Draw { .. } | Instr::RasterPos { .. }) {
            self.draw_state = None;
        }
        match instr {
            Instr::Image {
                name,
                width,
                height,
                source,
            } => {
                // The image it replaces lends its buffer when the size is the same (and is
                // kept if the new one cannot be made).
                self.reserve_image(name, width, height, source)?;
                let mut old = self.images.remove(name);
                let made = match (self.provided.get(name), &**source) {
                    (Some(host), ImageSource::Load(_)) => {
                        if host.width > lim.max_side
                            || host.height > lim.max_side
                            || host.width as u64 * host.height as u64 > lim.max_pixels
                        {
                            Err(format!(
                                "the {}×{} image provided as `{name}` is over the profile's image limits (side {}, {} pixels)",
                                host.width, host.height, lim.max_side, lim.max_pixels
                            ))
                        } else if let Some((k, c, m)) =
                            host.data.iter().enumerate().find_map(|(k, p)| {
                                p.iter().enumerate().find_map(|(c, &v)| {
                                    crate::arith::check_float_pixel(v).err().map(|m| (k, c, m))
                                })
                            })
                        {
                            let w = host.width as usize;
                            Err(format!(
                                "the image provided as `{name}`: pixel ({}, {}) component {c}: {m}",
                                k % w,
                                k / w
                            ))
                        } else {
                            Ok(host.to_vm_float(&self.ar, Slot::Transfer))
                        }
                    }
                    _ => self.make_image(width, height, source, &lim, &mut old),
                };
                if let (Err(_), Some(old)) = (&made, old) {
                    self.images.insert(name.clone(), old);
                }
                let img = made?;
                self.note(index, || {
                    format!("image {name}: {}×{}", img.width, img.height)
                });
                self.images.insert(name.clone(), img);
            }
            Instr::Table {
                name,
                width,
                format,
                body,
                scale,
                bias,
            } => {
                let w = self.size(width, "table width", lim.max_table as u64)? as usize;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.tables, name, instr) {
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("table {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let x = |k: usize| -> [Option<f64>; 6] {
                    [
                        Some(if w == 1 {
                            0.0
                        } else {
                            k as f64 / (w - 1) as f64
                        }),
                        None,
                        None,
                        None,
                        None,
                        None,
                    ]
                };
                let entries = self.eval_body(body, w, format.components(), x)?;
                let values = flat(&entries, &scale, &bias);
                if let Some(c) = self.tables.get_mut(name).filter(|c| c.values == values) {
                    c.instr = instr.clone();
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("table {name}: reused (same entries)")
                    });
                    return Ok(());
                }
                let t = ColorTable::define(&self.ar, *format, &entries, scale, bias)?;
                self.stats.tables_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("table {name}: built ({w} × {})", format.name())
                });
                self.tables.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(t),
                    },
                );
            }
            Instr::Kernel {
                name,
                width,
                height,
                format,
                body,
                scale,
                bias,
            } => {
                let w = self.size(width, "kernel width", lim.max_kernel as u64)?;
                let h = self.size(height, "kernel height", lim.max_kernel as u64)?;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.kernels, name, instr) {
                    self.stats.kernels_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("kernel {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let (cx, cy) = ((w / 2) as f64, (h / 2) as f64);
                let ij = |k: usize| -> [Option<f64>; 6] {
                    let (i, j) = ((k % w as usize) as f64 - cx, (k / w as usize) as f64 - cy);
                    [None, None, None, None, Some(i), Some(j)]
                };
                let entries = self.eval_body(body, (w * h) as usize, format.components(), ij)?;
                let values = flat(&entries, &scale, &bias);
                let f = Filter::full(&self.ar, *format, w, h, &entries, scale, bias)?;
                self.stats.kernels_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("kernel {name}: built ({w}×{h})")
                });
                self.kernels.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(f),
                    },
                );
            }
            Instr::Separable {
                name,
                width,
                height,
                format,
                row,
                column,
                scale,
                bias,
            } => {
                let w = self.size(width, "kernel width", lim.max_kernel as u64)? as usize;
                let h = self.size(height, "kernel height", lim.max_kernel as u64)? as usize;
                let (scale, bias) = (self.eval4(scale)?, self.eval4(bias)?);
                if self.reuse(&self.kernels, name, instr) {
                    self.stats.kernels_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("separable {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let i_of = |c: usize| {
                    move |k: usize| -> [Option<f64>; 6] {
                        [
                            None,
                            None,
                            None,
                            None,
                            Some(k as f64 - (c / 2) as f64),
                            Some(0.0),
                        ]
                    }
                };
                let j_of = |c: usize| {
                    move |k: usize| -> [Option<f64>; 6] {
                        [
                            None,
                            None,
                            None,
                            None,
                            Some(0.0),
                            Some(k as f64 - (c / 2) as f64),
                        ]
                    }
                };
                let r = self.eval_body(row, w, format.components(), i_of(w))?;
                let c = self.eval_body(column, h, format.components(), j_of(h))?;
                let mut values = flat(&r, &scale, &bias);
                values.extend(flat(&c, &[0.0; 4], &[0.0; 4]));
                let f = Filter::separable(&self.ar, *format, &r, &c, scale, bias)?;
                self.stats.kernels_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("separable {name}: built ({w}×{h})")
                });
                self.kernels.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(f),
                    },
                );
            }
            Instr::Texture {
                name,
                size,
                dims,
                format,
                body,
            } => {
                if !(1..=3).contains(dims) {
                    return Err(format!("textures are 1D, 2D or 3D, not {dims}D"));
                }
                let max = if *dims == 3 {
                    lim.max_3d
                } else {
                    lim.max_texture
                } as u64;
                let mut sz = [1u32; 3];
                for a in 0..*dims as usize {
                    sz[a] = self.size(&size[a], "texture size", max)?;
                }
                let n = sz.iter().map(|&s| s as u64).product::<u64>();
                if n > lim.max_pixels {
                    return Err(format!(
                        "a texture of {n} texels is over the profile limit of {}",
                        lim.max_pixels
                    ));
                }
                // The texels, their host values while they are evaluated (one small vector
                // each) and the flat copy the cache compares.
                let comps = format.components() as u64;
                let per_texel = 4 * std::mem::size_of::<Ar::S>() as u64 + 24 + 8 * comps + 32;
                let held = self.held_bytes()
                    - self.textures.get(name).map_or(0, |c| self.texture_bytes(c));
                lim.reserve(&format!("texture {name}"), held, n * per_texel)?;
                if self.reuse(&self.textures, name, instr) {
                    self.stats.textures_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("texture {name}: reused (definition unchanged)")
                    });
                    return Ok(());
                }
                let uvw = |k: usize| -> [Option<f64>; 6] {
                    let (x, y, z) = (
                        k % sz[0] as usize,
                        (k / sz[0] as usize) % sz[1] as usize,
                        k / (sz[0] * sz[1]) as usize,
                    );
                    let c = |i: usize, s: u32| Some((i as f64 + 0.5) / s as f64);
                    [None, c(x, sz[0]), c(y, sz[1]), c(z, sz[2]), None, None]
                };
                let entries = self.eval_body(body, n as usize, format.components(), uvw)?;
                let values = flat(&entries, &[1.0; 4], &[0.0; 4]);
                if let Some(c) = self.textures.get_mut(name).filter(|c| c.values == values) {
                    c.instr = instr.clone();
                    self.stats.textures_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("texture {name}: reused (same texels)")
                    });
                    return Ok(());
                }
                let t = Texture::define(&self.ar, *dims, sz, *format, &entries)?;
                self.stats.textures_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("texture {name}: built ({}×{}×{})", sz[0], sz[1], sz[2])
                });
                self.textures.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values,
                        value: Arc::new(t),
                    },
                );
            }
            Instr::TextureFromImage { name, image, dims } => {
                let src = self.image(image)?.to_slot(&self.ar, Slot::Transfer);
                let purpose = match dims {
                    1 => Purpose::Texture1D,
                    2 => Purpose::Texture2D,
                    _ => return Err("texture_from makes 1D or 2D textures".into()),
                };
                if *dims == 1 && src.height != 1 {
                    return Err(format!(
                        "a 1D texture needs an image of height 1; `{image}` is {} high",
                        src.height
                    ));
                }
                let out = self.transfer(index, src, purpose)?;
                let Some(img) = out else { return Ok(()) };
                let texels = img
                    .data
                    .iter()
                    .map(|p| p.map(|s| self.ar.convert(s, Slot::Transfer, Slot::Texel)))
                    .collect();
                let t = Texture {
                    dims: *dims,
                    size: [img.width, img.height, 1],
                    format: Format::Rgba,
                    texels,
                };
                self.stats.textures_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("texture {name}: built from image {image}")
                });
                self.textures.insert(
                    name.clone(),
                    Cached {
                        instr: instr.clone(),
                        values: vec![f64::NAN],
                        value: Arc::new(t),
                    },
                );
            }
            Instr::Enable(cap, on) => {
                let on = *on;
                let st = &mut self.transfer;
                match cap {
                    Cap::ColorTable => st.table_enabled[0] = on,
                    Cap::PostConvolutionColorTable => st.table_enabled[1] = on,
                    Cap::PostColorMatrixColorTable => st.table_enabled[2] = on,
                    Cap::Convolution1D => st.filter_enabled[0] = on,
                    Cap::Convolution2D => st.filter_enabled[1] = on,
                    Cap::Separable2D => st.filter_enabled[2] = on,
                    Cap::Histogram => st.histogram = on,
                    Cap::Minmax => st.minmax = on,
                    Cap::PixelTexture => self.pixel_texture_enabled = on,
                    Cap::Blend => self.blend_enabled = on,
                }
            }
            Instr::ScaleBias { stage, scale, bias } => {
                let mut new = *match stage {
                    ScaleBiasStage::Transfer => &self.transfer.scale_bias,
                    ScaleBiasStage::PostConvolution => &self.transfer.post_convolution,
                    ScaleBiasStage::PostColorMatrix => &self.transfer.post_color_matrix,
                };
                for c in 0..4 {
                    if let Some(e) = &scale[c] {
                        new.scale[c] = self.eval(e)?;
                    }
                    if let Some(e) = &bias[c] {
                        new.bias[c] = self.eval(e)?;
                    }
                }
                // Reject coefficients the profile cannot hold here, where the program set them.
                crate::ops::scale_bias::ScaleBias::prepare(&self.ar, &new)?;
                *match stage {
                    ScaleBiasStage::Transfer => &mut self.transfer.scale_bias,
                    ScaleBiasStage::PostConvolution => &mut self.transfer.post_convolution,
                    ScaleBiasStage::PostColorMatrix => &mut self.transfer.post_color_matrix,
                } = new;
            }
            Instr::PixelMap {
                target,
                width,
                body,
            } => {
                let w = self.size(width, "pixel map size", lim.max_table as u64)? as usize;
                let x = |k: usize| -> [Option<f64>; 6] {
                    let x = if w == 1 {
                        0.0
                    } else {
                        k as f64 / (w - 1) as f64
                    };
                    [Some(x), None, None, None, None, None]
                };
                let values: Vec<f64> = self.eval_body(body, w, 1, x)?.concat();
                let c = target.component();
                if self.transfer.pixel_maps[c].is_some() && self.pixel_map_values[c] == values {
                    self.stats.tables_reused += 1;
                    self.note_kind(index, ExplainKind::Reused, || {
                        format!("{}: reused (same entries)", target.name())
                    });
                    return Ok(());
                }
                let m = crate::ops::pixel_map::define(&self.ar, *target, &values)?;
                self.stats.tables_built += 1;
                self.note_kind(index, ExplainKind::Built, || {
                    format!("{}: built ({w} entries)", target.name())
                });
                self.transfer.pixel_maps[c] = Some(Arc::new(m));
                self.pixel_map_values[c] = values;
            }
            Instr::MapColor(on) => {
                self.transfer.map_color = *on;
                // The initial maps, made once (compiling a transfer would otherwise make them
                // for every command).
                for c in 0..4 {
                    if *on && self.transfer.pixel_maps[c].is_none() {
                        let t = crate::ops::gl::PixelMapTarget::of(c);
                        let m = crate::ops::pixel_map::initial(&self.ar, t);
                        self.transfer.pixel_maps[c] = Some(Arc::new(m));
                        self.pixel_map_values[c] = vec![0.0];
                    }
                }
            }
            Instr::BindTable { target, table } => {
                let t = self
                    .tables
                    .get(table)
                    .ok_or_else(|| format!("no table named `{table}`"))?
                    .value
                    .clone();
                let k = match target {
                    TableTarget::ColorTable => 0,
                    TableTarget::PostConvolution => 1,
                    TableTarget::PostColorMatrix => 2,
                };
                self.transfer.tables[k] = Some(t);
            }
            Instr::BindKernel { target, kernel } => {
                let f = self
                    .kernels
                    .get(kernel)
                    .ok_or_else(|| format!("no kernel named `{kernel}`"))?
                    .value
                    .clone();
                let k = conv_index(*target);
                let separable = matches!(f.taps, crate::ops::convolution::Taps::Separable { .. });
                if separable != (k == 2) {
                    return Err(format!(
                        "kernel `{kernel}` is {}; bind it to {}",
                        if separable {
                            "separable"
                        } else {
                            "not separable"
                        },
                        if separable {
                            "separable_2d"
                        } else {
                            "convolution_1d or convolution_2d"
                        }
                    ));
                }
                if k == 0 && f.height != 1 {
                    return Err(format!(
                        "convolution_1d needs a 1-row kernel; `{kernel}` has {} rows",
                        f.height
                    ));
                }
                self.transfer.filters[k] = Some(f);
            }
            Instr::ConvolutionBorder { mode, color } => {
                // Not clamped: GL keeps CONVOLUTION_BORDER_COLOR as given.
                let color = self.border_color(color)?;
                self.transfer.border_mode = [*mode; 3];
                self.transfer.border_color = [color; 3];
            }
            Instr::ConvolutionParameter {
                target,
                mode,
                color,
            } => {
                let k = conv_index(*target);
                if let Some(c) = color {
                    self.transfer.border_color[k] = self.border_color(c)?;
                }
                if let Some(m) = mode {
                    self.transfer.border_mode[k] = *m;
                }
            }
            Instr::ColorMatrix(m) => {
                let mut v = [[0.0; 4]; 4];
                for r in 0..4 {
                    v[r] = self.eval4(&m[r])?;
                }
                crate::ops::color_matrix::ColorMatrix::prepare(&self.ar, &v)?;
                self.transfer.color_matrix = v;
            }
            Instr::HistogramParams { width, sink } => {
                let w = self.size(width, "histogram width", lim.max_table as u64)? as usize;
                self.transfer.histogram_width = w;
                self.transfer.histogram_sink = *sink;
                self.histogram = Some(Histogram::new(w));
            }
            Instr::MinmaxParams { sink } => {
                self.transfer.minmax_sink = *sink;
                self.minmax = Minmax::default();
            }
            Instr::ResetHistogram => {
                self.histogram = Some(Histogram::new(self.transfer.histogram_width));
            }
            Instr::ResetMinmax => self.minmax = Minmax::default(),
            Instr::PixelTexture {
                texture,
                env,
                filter,
                wrap,
            } => {
                let t = self
                    .textures
                    .get(texture)
                    .ok_or_else(|| format!("no texture named `{texture}`"))?
                    .value
                    .clone();
                // A study's hook may change the arithmetic between instructions, and with it
                // the tables a binding builds: then every binding is made afresh.
                let cache = self.before_step.is_none();
                let same = |b: &&PixelTexture<Ar>| {
                    Arc::ptr_eq(&b.texture, &t)
                        && (b.env, b.filter, b.wrap) == (*env, *filter, *wrap)
                };
                let binding = match self.bindings.iter().find(same).filter(|_| cache) {
                    Some(b) => {
                        self.stats.bindings_reused += 1;
                        b.clone()
                    }
                    None => {
                        self.stats.bindings_made += 1;
                        let b = PixelTexture::new(&self.ar, t, *env, *filter, *wrap);
                        if cache {
                            // The cache's own reference is the last one of a redefined texture.
                            self.bindings.retain(|b| Arc::strong_count(&b.texture) > 1);
                            self.bindings.push(b.clone());
                        }
                        b
                    }
                };
                self.pixel_texture = Some(binding);
            }
            Instr::BlendFunc { src, dst } => {
                if *dst == BlendFactor::SrcAlphaSaturate {
                    return Err(
                        "src_alpha_saturate is a source factor only (GL 1.2.1 table 4.2)".into(),
                    );
                }
                self.blend.src = *src;
                self.blend.dst = *dst;
            }
            Instr::BlendEquation(eq) => self.blend.equation = *eq,
            Instr::BlendColor(c) => self.blend.color = self.eval4(c)?.map(|v| v.clamp(0.0, 1.0)),
            Instr::ColorMask(m) => self.mask = *m,
            Instr::Target(name) => {
                let img = self
                    .images
                    .get_mut(name)
                    .ok_or_else(|| format!("no image named `{name}`"))?;
                img.move_to_slot(&self.ar, Slot::Fb);
                self.target = Some(name.clone());
            }
            Instr::RasterPos { x, y } => {
                self.raster = (self.int(x, "raster x")?, self.int(y, "raster y")?)
            }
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
            Instr::Clear(c) => {
                let target = self.target_name()?;
                let c = self.eval4(c)?.map(|v| self.ar.store(v, Slot::Fb));
                let mask = self.mask;
                if let Some(p) = self.pending.as_mut().filter(|p| p.target == target) {
                    p.ops.push(BatchOp {
                        at: p.draws.len(),
                        kind: BatchOpKind::Clear { color: c, mask },
                    });
                    return Ok(());
                }
                let fb = self.images.get_mut(&target).unwrap();
                fb.data.par_chunks_mut(4096).for_each(|chunk| {
                    for px in chunk {
                        crate::ops::blend::masked_store(px, c, mask);
                    }
                });
            }
            Instr::ClearAccum(c) => {
                let target = self.target_name()?;
                let c = self.eval4(c)?;
                let (w, h) = {
                    let fb = self.image(&target)?;
                    (fb.width, fb.height)
                };
                let v = c.map(|x| self.ar.accum_const(x));
                let held =
                    self.held_bytes() - self.accum.get(&target).map_or(0, |a| self.accum_bytes(a));
                lim.reserve(
                    "the accumulation buffer",
                    held,
                    w as u64 * h as u64 * self.accum_pixel_bytes(),
                )?;
                let mut buf = AccumBuffer::try_new(w, h)?;
                buf.data.iter_mut().for_each(|p| *p = v);
                self.accum.insert(target, buf);
            }
            Instr::Accum { op, value } => {
                let target = self.target_name()?;
                let v = self.eval(value)?;
                if !self.accum.contains_key(&target) {
                    let fb = self.image(&target)?;
                    let n = fb.width as u64 * fb.height as u64;
                    lim.reserve(
                        "the accumulation buffer",
                        self.held_bytes(),
                        n * self.accum_pixel_bytes(),
                    )?;
                    let buf = AccumBuffer::try_new(fb.width, fb.height)?;
                    self.accum.insert(target.clone(), buf);
                }
                let (buf, fb) = (&self.accum[&target], &self.images[&target]);
                if (buf.width, buf.height) != (fb.width, fb.height) {
                    return Err(format!(
                        "the accumulation buffer is {}×{} but `{target}` is {}×{}; clear_accum first",
                        buf.width, buf.height, fb.width, fb.height
                    ));
                }
                if let Some(p) = self.pending.as_mut().filter(|p| p.target == target) {
                    p.ops.push(BatchOp {
                        at: p.draws.len(),
                        kind: BatchOpKind::Accum {
                            op: *op,
                            value: v,
                            mask: self.mask,
                        },
                    });
                    return Ok(());
                }
                let mut fb = self.images.remove(&target).unwrap();
                let buf = self.accum.get_mut(&target).expect("made above");
                let r = self
                    .executor
                    .accum(&self.ar, *op, v, buf, &mut fb, self.mask);
                self.images.insert(target, fb);
                r?;
            }
            Instr::Save {
                image,
                path,
                bits,
                scale,
                bias,
            } => {
                let img = self.image(image)?;
                let (scale, bias) = (self.eval(scale)?, self.eval(bias)?);
                if *bits != 8 && *bits != 16 {
                    return Err(format!("save bits must be 8 or 16, got {bits}"));
                }
                let (width, height) = (img.width, img.height);
                lim.reserve(
                    &format!("save {image}"),
                    self.held_bytes(),
                    width as u64 * height as u64 * SAVE_BYTES_PER_PIXEL,
                )?;
                let img = self.image(image)?;
                let is_exr = path
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
                // The host image feeds only the encoder: a run that writes no files (the
                // benches, callers that read the image from the machine) skips the conversion,
                // 3 ms of a 256² frame.
                if self.capture.as_ref() == Some(path) {
                    self.captured = Some(img.to_host(&self.ar));
                } else if self.write_files {
                    let host = img.to_host(&self.ar);
                    if is_exr {
                        // EXR holds floats: write physical values, so its encoding is the identity.
                        let mut phys = host.clone();
                        phys.data.iter_mut().for_each(|p| {
                            p.iter_mut().take(3).for_each(|v| *v = scale * *v + bias)
                        });
                        phys.save(path, 32).map_err(|e| e.to_string())?;
                    } else {
                        host.save(path, *bits).map_err(|e| e.to_string())?;
                    }
                }
                let (scale, bias) = if is_exr { (1.0, 0.0) } else { (scale, bias) };
                self.saved.push(Saved {
                    image: image.clone(),
                    path: path.clone(),
                    width,
                    height,
                    bits: if is_exr { 32 } else { *bits },
                    scale,
                    bias,
                });
            }
            Instr::Let { name, value } => {
                let v = self.eval(value)?;
                self.registers.insert(name.clone(), v);
            }
            Instr::Report { name, value } => {
                let v = self.eval(value)?;
                self.reports.push((name.clone(), v));
            }
            Instr::ReportHistogram { name, reset } => {
                let h = self.histogram.as_mut().ok_or_else(|| {
                    "report_histogram: no histogram has been collected (define one with `histogram W` and enable histogram)".to_string()
                })?;
                let rows = h.counts.iter().map(|c| c.map(|n| n as f64)).collect();
                if *reset {
                    *h = Histogram::new(h.width);
                }
                self.table_reports.push(TableReport {
                    name: name.clone(),
                    kind: "histogram",
                    rows,
                });
            }
            Instr::ReportMinmax { name, reset } => {
                if self.minmax.count == 0 {
                    return Err("report_minmax: no pixels have passed minmax since it was last reset (enable minmax before the draw)".into());
                }
                let rows = vec![self.minmax.min, self.minmax.max];
                if *reset {
                    self.minmax = Minmax::default();
                }
                self.table_reports.push(TableReport {
                    name: name.clone(),
                    kind: "minmax",
                    rows,
                });
            }
            Instr::SkipUnless { .. } => unreachable!("handled by Machine::run"),
        }
        Ok(())
    }

    /// True when `name` was built by an identical instruction whose value cannot have changed.
    fn reuse<T>(&self, cache: &HashMap<String, Cached<T>>, name: &str, instr: &Instr) -> bool {
        cache
            .get(name)
            .is_some_and(|c| &c.instr == instr && !instr_has_query(instr))
    }

    /// The image an `image` instruction defines; `old`, the image of that name it replaces,
    /// may give up its buffer to it ([`Image::refilled`]).
    fn make_image(
        &self,
        width: &Expr,
        height: &Expr,
        source: &ImageSource,
        lim: &Limits,
        old: &mut Option<Image<Ar::S>>,
    ) -> Result<Image<Ar::S>, String> {
        if let ImageSource::Load(path) = source {
            let (host, float) = HostImage::load_kind_within(path, lim.max_side, lim.max_pixels)
                .map_err(|e| e.to_string())?;
            // Float files (EXR) enter as float pixel data; integer files as [0,1] samples.
            return Ok(if float {
                host.to_vm_float(&self.ar, Slot::Transfer)
            } else {
                host.to_vm(&self.ar, Slot::Transfer)
            });
        }
        let w = self.size(width, "image width", lim.max_side as u64)?;
        let h = self.size(height, "image height", lim.max_side as u64)?;
        self.check_image_size(w, h)?;
        let ar = &self.ar;
        let st = |v: f64| ar.store(v, Slot::Transfer);
        Ok(match source {
            ImageSource::Constant(c) => {
                let c = self.eval4(c)?;
                Image::refilled(old.take(), w, h, Slot::Transfer, c.map(st))?
            }
            ImageSource::RampX | ImageSource::RampY => {
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let x_axis = matches!(source, ImageSource::RampX);
                let n = if x_axis { w } else { h };
                for (k, px) in img.data.iter_mut().enumerate() {
                    let i = if x_axis {
                        k % w as usize
                    } else {
                        k / w as usize
                    };
                    let v = if n == 1 {
                        0.0
                    } else {
                        i as f64 / (n - 1) as f64
                    };
                    *px = [st(v); 4];
                }
                img
            }
            ImageSource::Noise { seed } => {
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let mut s = *seed ^ 0x9E37_79B9_7F4A_7C15;
                for px in img.data.iter_mut() {
                    for c in px.iter_mut() {
                        // splitmix64: deterministic on every platform.
                        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                        let mut z = s;
                        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                        z ^= z >> 31;
                        *c = st((z >> 11) as f64 / (1u64 << 53) as f64);
                    }
                }
                img
            }
            ImageSource::Waves {
                extent,
                time,
                scale,
                offset,
                split,
                waves,
            } => {
                let (l, t, sc, off) = (
                    self.eval(extent)?,
                    self.eval(time)?,
                    self.eval(scale)?,
                    self.eval(offset)?,
                );
                if !(l > 0.0) {
                    return Err(format!("wave extent must be > 0, got {l}"));
                }
                let mut ws = Vec::with_capacity(waves.len());
                for wv in waves {
                    ws.push([
                        self.eval(&wv.amplitude)?,
                        self.eval(&wv.m)?,
                        self.eval(&wv.n)?,
                        self.eval(&wv.phase)?,
                    ]);
                }
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let grid = WaveTerms::new(&ws, l, t).grid(w as usize, h as usize, l);
                // Rows in parallel (a 512² image is 1.5 M products); each pixel's value depends
                // only on its own indices.
                let rows = img.data.par_chunks_mut(w as usize).with_min_len(16);
                let one = st(1.0);
                let (split, codes) = (*split, ar.slot_steps(Slot::Transfer));
                rows.enumerate()
                    .for_each_init(Vec::new, |heights, (iy, row)| {
                        grid.row(iy, heights);
                        for (px, h) in row.iter_mut().zip(heights.iter()) {
                            let v = off + sc * h;
                            let v = match split {
                                WaveSplit::Whole => v,
                                WaveSplit::Hi => WaveSplit::parts(v, codes).0,
                                WaveSplit::Lo => WaveSplit::parts(v, codes).1,
                            };
                            let v = st(v);
                            *px = [v, v, v, one];
                        }
                    });
                img
            }
            ImageSource::Load(_) => unreachable!(),
            ImageSource::Pixels { format, entries } => {
                if entries.len() as u64 != w as u64 * h as u64 {
                    return Err(format!(
                        "{} pixels are given for a {w}×{h} image",
                        entries.len()
                    ));
                }
                let mut data = Vec::with_capacity(entries.len());
                for (k, e) in entries.iter().enumerate() {
                    let mut v = Vec::with_capacity(e.len());
                    for x in e {
                        let x = self.eval(x)?;
                        crate::arith::check_float_pixel(x)
                            .map_err(|m| format!("pixel {k}: {m}"))?;
                        v.push(x);
                    }
                    data.push(unpack(*format, &v).map(|x| ar.store_float(x, Slot::Transfer)));
                }
                Image {
                    width: w,
                    height: h,
                    slot: Slot::Transfer,
                    data,
                }
            }
        })
    }

    /// The `--explain` record of a transfer: the stages that run and those dropped.
    fn note_transfer(&mut self, index: usize, t: &Transfer<Ar>, purpose: Purpose) {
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
    fn transfer(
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
    fn fragment_state(&mut self, index: usize) -> Result<Fragment<Ar>, String> {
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
    fn note_fragments(&mut self, index: usize, frag: &Fragment<Ar>) {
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

    fn fragments(&mut self, index: usize, target: &str, img: &Image<Ar::S>) -> Result<(), String> {
        let frag = self.fragment_state(index)?;
        let (x0, y0) = self.raster;
        let fb = self
            .images
            .get_mut(target)
            .ok_or_else(|| format!("no image named `{target}`"))?;
        self.executor.rasterize(&self.ar, &frag, img, x0, y0, fb)
    }

    /// A draw whose transfer has only per-pixel stages, on an executor that fuses them: no
    /// copy of the source, one pass. Returns `false` (having done nothing) when the draw
    /// needs the general path.
    fn draw_fused(&mut self, index: usize, image: &str, target: &str) -> Result<bool, String> {
        if image == target || !self.executor.fuses_point_draws() {
            return Ok(false);
        }
        // A study's hook may change the arithmetic before any instruction: then nothing
        // compiled under the old one is kept.
        if self.before_step.is_some() {
            self.draw_state = None;
        }
        let t = match &self.draw_state {
            Some((t, _)) => t.clone(),
            None => Arc::new(Transfer::compile(&self.ar, &self.transfer, Purpose::Draw)?),
        };
        if !t.is_point_only() {
            return Ok(false);
        }
        let (rx, ry) = self.raster;
        let (sw, sh) = {
            let src = self.image(image)?;
            (src.width as i64, src.height as i64)
        };
        let (fw, fh) = {
            let fb = self.image(target)?;
            (fb.width as i64, fb.height as i64)
        };
        let Some((xa, xb, ya, yb)) = crate::pipeline::draw::clip(rx, ry, sw, sh, fw, fh) else {
            // Nothing reaches the framebuffer and no stage counts pixels: nothing to run.
            self.note_culled(index, image);
            return Ok(true);
        };
        self.note_transfer(index, &t, Purpose::Draw);
        self.stats.pixels_transferred += ((xb - xa) * (yb - ya)) as u64;
        let frag = match &self.draw_state {
            Some((_, frag)) => {
                let frag = frag.clone();
                self.note_fragments(index, &frag);
                frag
            }
            None => Arc::new(self.fragment_state(index)?),
        };
        if self.before_step.is_none() {
            self.draw_state = Some((t.clone(), frag.clone()));
        }
        if self.holds_draws() {
            if self.pending.as_ref().is_some_and(|p| p.target != target) {
                self.flush_draws()?;
            }
            let p = self.pending.get_or_insert_with(|| PendingDraws {
                target: target.to_string(),
                draws: Vec::new(),
                ops: Vec::new(),
                last: index,
            });
            p.draws.push(PendingDraw {
                t,
                frag,
                src: image.to_string(),
                x0: rx,
                y0: ry,
            });
            p.last = index;
            if p.draws.len() >= MAX_PENDING {
                self.flush_draws()?;
            }
            return Ok(true);
        }
        let [Some(src), Some(fb)] = self.images.get_disjoint_mut([image, target]) else {
            return Err(format!("no image named `{image}` or `{target}`"));
        };
        let skipped = self
            .executor
            .draw_point(&self.ar, &t, &frag, src, rx, ry, fb)?;
        self.stats.skipped_fragments += skipped as u64;
        Ok(true)
    }

    /// The `--explain` note of a draw that clipping removes entirely.
    fn note_culled(&mut self, index: usize, image: &str) {
        self.note(index, || {
            format!("draw {image}: entirely outside the framebuffer; culled")
        });
    }

    /// True when `instr` can join the pending draws instead of running them first: a glAccum
    /// or glClear of their framebuffer whose operands read no pixels (each is pixel-local, so
    /// it can run band by band in its place among the draws).
    fn joins_pending(&self, instr: &Instr) -> bool {
        let Some(p) = &self.pending else {
            return false;
        };
        if self.target.as_deref() != Some(p.target.as_str()) || p.ops.len() >= MAX_PENDING {
            return false;
        }
        match instr {
            Instr::Accum { value, .. } => !value.reads_pixels(),
            Instr::Clear(c) => !c.iter().any(Expr::reads_pixels),
            _ => false,
        }
    }

    /// True when point draws may be held back: batching is on, the executor takes draws
    /// together, and no hook looks at the machine (or swaps its arithmetic) between
    /// instructions.
    fn holds_draws(&self) -> bool {
        self.batch_draws
            && self.executor.batches_point_draws()
            && self.on_step.is_none()
            && self.before_step.is_none()
            // Counted clamps are charged to the instruction that made them.
            && self.ar.clamp_counts().is_none()
    }

    /// Runs the draws held back, in order, between instructions: their time is charged to the
    /// latest draw's timing.
    fn flush_draws_between(&mut self) -> Result<(), String> {
        let Some(last) = self.pending.as_ref().map(|p| p.last) else {
            return Ok(());
        };
        let start = Instant::now();
        let ran = self.flush_draws();
        let seconds = start.elapsed().as_secs_f64();
        if let Some(t) = self.timings.iter_mut().rev().find(|t| t.index == last) {
            t.seconds += seconds;
        }
        ran
    }

    /// Runs the draws held back, in order (inside an instruction, whose timing then includes
    /// them).
    fn flush_draws(&mut self) -> Result<(), String> {
        let Some(batch) = self.pending.take() else {
            return Ok(());
        };
        if batch.draws.len() > 1 {
            self.stats.batched_draws += batch.draws.len() as u64;
            self.stats.batches += 1;
        }
        let mut fb = self
            .images
            .remove(&batch.target)
            .ok_or_else(|| format!("no image named `{}`", batch.target))?;
        let draws: Result<Vec<PointDraw<Ar>>, String> = batch
            .draws
            .iter()
            .map(|d| {
                Ok(PointDraw {
                    t: &d.t,
                    frag: &d.frag,
                    src: self
                        .images
                        .get(&d.src)
                        .ok_or_else(|| format!("no image named `{}`", d.src))?,
                    x0: d.x0,
                    y0: d.y0,
                })
            })
            .collect();
        let ran = if batch.ops.is_empty() {
            draws.and_then(|draws| self.executor.draw_points(&self.ar, &draws, &mut fb))
        } else {
            let mut acc = self.accum.remove(&batch.target);
            let ran = draws.and_then(|draws| {
                self.executor.draw_points_and_ops(
                    &self.ar,
                    &draws,
                    &batch.ops,
                    &mut fb,
                    acc.as_mut(),
                )
            });
            if let Some(acc) = acc {
                self.accum.insert(batch.target.clone(), acc);
            }
            ran
        };
        self.images.insert(batch.target, fb);
        self.stats.skipped_fragments += ran? as u64;
        Ok(())
    }

    /// A host copy of an image (values as stored).
    pub fn host_image(&self, name: &str) -> Option<HostImage> {
        self.images.get(name).map(|i| i.to_host(&self.ar))
    }
}

/// The wave height h(x,y,t) = Σ A sin(2π(m x + n y)/L − ω t + φ), ω = √(g|k|), with each
/// wave's constants at one time — A, k_x, k_y, ω·t, φ — computed once per image rather than once
/// per pixel.
pub struct WaveTerms(Vec<[f64; 5]>);

impl WaveTerms {
    pub fn new(waves: &[[f64; 4]], extent: f64, t: f64) -> Self {
        const G: f64 = 9.81;
        WaveTerms(
            waves
                .iter()
                .map(|&[a, m, n, phase]| {
                    let (kx, ky) = (
                        2.0 * std::f64::consts::PI * m / extent,
                        2.0 * std::f64::consts::PI * n / extent,
                    );
                    let omega = (G * (kx * kx + ky * ky).sqrt()).sqrt();
                    [a, kx, ky, omega * t, phase]
                })
                .collect(),
        )
    }

    /// The heights at the pixel centres of a `w × h` image of an `extent`-wide square domain,
    /// ready to read per pixel ([`WaveGrid::height`]).
    pub fn grid(&self, w: usize, h: usize, extent: f64) -> WaveGrid {
        let sin_cos = |n: usize, angle: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            (0..n).map(|i| angle(i as f64).sin_cos()).collect()
        };
        let waves = self
            .0
            .iter()
            .map(|&[a, kx, ky, wt, phase]| {
                let x = |ix: f64| kx * ((ix + 0.5) * extent / w as f64);
                let y = |iy: f64| ky * ((iy + 0.5) * extent / h as f64) - wt + phase;
                (a, sin_cos(w, &x), sin_cos(h, &y))
            })
            .collect();
        WaveGrid { waves, width: w }
    }
}

/// The wave height at each pixel centre by the angle-addition formula,
/// A sin(α + β) = A (sin α cos β + cos α sin β), with α = k_x x of the pixel's column and
/// β = k_y y − ω t + φ of its row: each wave's sines and cosines are evaluated once per column
/// and once per row (w + h of them) instead of once per pixel (w·h). It differs from a direct
/// sin(α + β) by rounding only — both round their angles to a few units in the last place, so
/// they agree to ~1e-15 of A at the default pool's angles — far below any fixed-point profile's
/// quantum (the caustics images are the same bytes either way in gl8, gl12 and f32; `ideal`
/// sees the difference in its last bits).
pub struct WaveGrid {
    waves: Vec<GridWave>,
    /// Pixels per row (with no waves, still the image's width).
    width: usize,
}

/// One wave of a [`WaveGrid`]: A, then (sin, cos) of α per column and of β per row.
type GridWave = (f64, Vec<(f64, f64)>, Vec<(f64, f64)>);

impl WaveGrid {
    #[inline]
    pub fn height(&self, ix: usize, iy: usize) -> f64 {
        self.waves
            .iter()
            .map(|(a, cols, rows)| wave_term(*a, cols[ix], rows[iy]))
            .sum()
    }

    /// [`WaveGrid::height`] of every pixel of row `iy`, into `out` (resized to the width): the
    /// same sums in the same order (wave by wave from −0, as `f64`'s `sum` adds), a wave at a
    /// time across the row so that the loop vectorises.
    pub fn row(&self, iy: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.width, -0.0);
        for (a, cols, rows) in &self.waves {
            let row = rows[iy];
            for (h, &col) in out.iter_mut().zip(cols) {
                *h += wave_term(*a, col, row);
            }
        }
    }
}

/// One wave's height at a pixel: A (sin α cos β + cos α sin β) from its column's (sin α, cos α)
/// and its row's (sin β, cos β).
#[inline(always)]
fn wave_term(a: f64, (sa, ca): (f64, f64), (sb, cb): (f64, f64)) -> f64 {
    a * (sa * cb + ca * sb)
}

/// One group of client pixel data of `format` as RGBA (GL 1.2.1 §3.6.4, "Conversion to RGB"
/// and "Final Expansion to RGBA"): LUMINANCE L → (L, L, L, 1), LUMINANCE_ALPHA → (L, L, L, A),
/// ALPHA → (0, 0, 0, A), RGB → (R, G, B, 1). `v` holds `format.components()` values.
fn unpack(format: Format, v: &[f64]) -> [f64; 4] {
    match format {
        Format::Rgba => [v[0], v[1], v[2], v[3]],
        Format::Rgb => [v[0], v[1], v[2], 1.0],
        Format::Alpha => [0.0, 0.0, 0.0, v[0]],
        Format::Luminance | Format::Intensity => [v[0], v[0], v[0], 1.0],
        Format::LuminanceAlpha => [v[0], v[0], v[0], v[1]],
    }
}

/// The index of a convolution target in [`TransferState`]'s per-target arrays.
fn conv_index(t: ConvTarget) -> usize {
    match t {
        ConvTarget::Convolution1D => 0,
        ConvTarget::Convolution2D => 1,
        ConvTarget::Separable2D => 2,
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

fn flat(entries: &[Vec<f64>], scale: &[f64; 4], bias: &[f64; 4]) -> Vec<f64> {
    let mut v: Vec<f64> = entries.iter().flatten().copied().collect();
    v.extend_from_slice(scale);
    v.extend_from_slice(bias);
    v
}

/// True if a resource definition reads the machine (registers, minmax, …) anywhere, so that an
/// identical instruction may still define different contents. Only the cached resources
/// (tables, kernels, textures) are asked; anything else counts as reading the machine.
fn instr_has_query(i: &Instr) -> bool {
    let body = |b: &Body| match b {
        Body::List(entries) => entries.iter().flatten().any(Expr::has_query),
        Body::Expr(exprs) => exprs.iter().any(Expr::has_query),
    };
    let any = |es: &[&Expr]| es.iter().any(|e| e.has_query());
    match i {
        Instr::Table {
            width,
            body: b,
            scale,
            bias,
            ..
        } => any(&[width]) || body(b) || scale.iter().chain(bias.iter()).any(Expr::has_query),
        Instr::Kernel {
            width,
            height,
            body: b,
            scale,
            bias,
            ..
        } => {
            any(&[width, height]) || body(b) || scale.iter().chain(bias.iter()).any(Expr::has_query)
        }
        Instr::Separable {
            width,
            height,
            row,
            column,
            scale,
            bias,
            ..
        } => {
            any(&[width, height])
                || body(row)
                || body(column)
                || scale.iter().chain(bias.iter()).any(Expr::has_query)
        }
        Instr::Texture { size, body: b, .. } => size.iter().any(Expr::has_query) || body(b),
        _ => true,
    }
}

/// True if `i` neither reads nor writes image contents (it sets state, evaluates registers or
/// draws, which holds back or runs pending draws itself), so point draws held back before it
/// may still be pending while it runs. An expression reading a pixel counts as reading images.
fn leaves_images_alone(i: &Instr) -> bool {
    fn pure<'a>(mut es: impl Iterator<Item = &'a Expr>) -> bool {
        !es.any(Expr::reads_pixels)
    }
    match i {
        Instr::Enable(..)
        | Instr::MapColor(_)
        | Instr::BindTable { .. }
        | Instr::BindKernel { .. }
        | Instr::PixelTexture { .. }
        | Instr::BlendFunc { .. }
        | Instr::BlendEquation(_)
        | Instr::ColorMask(_)
        | Instr::Draw { .. } => true,
        Instr::ScaleBias { scale, bias, .. } => pure(scale.iter().chain(bias.iter()).flatten()),
        Instr::ColorMatrix(m) => pure(m.iter().flatten()),
        Instr::ConvolutionBorder { color, .. } => pure(color.iter()),
        Instr::ConvolutionParameter { color, .. } => pure(color.iter().flat_map(|c| c.iter())),
        Instr::PixelMap { width, body, .. } => {
            pure(std::iter::once(&**width))
                && match body {
                    Body::List(entries) => pure(entries.iter().flatten()),
                    Body::Expr(exprs) => pure(exprs.iter()),
                }
        }
        Instr::BlendColor(c) => pure(c.iter()),
        Instr::RasterPos { x, y } => pure([x, y].into_iter()),
        Instr::Let { value, .. } | Instr::Report { value, .. } => pure(std::iter::once(value)),
        Instr::SkipUnless { cond, .. } => pure(std::iter::once(cond)),
        _ => false,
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The angle-addition grid against the direct sum of sines at every pixel centre: equal
        /// up to the rounding of the arguments (a sign or index slip would be off by the
        /// amplitude itself).
        #[test]
        fn wave_grid_is_the_direct_sum_of_sines(
            waves in prop::collection::vec(
                (-0.01f64..0.01, -12i32..13, -12i32..13, 0.0f64..6.3), 0..7),
            (w, h) in (1usize..40, 1usize..40),
            extent in 0.2f64..3.0,
            t in 0.0f64..100.0,
        ) {
            let ws: Vec<[f64; 4]> =
                waves.iter().map(|&(a, m, n, p)| [a, m as f64, n as f64, p]).collect();
            let terms = WaveTerms::new(&ws, extent, t);
            let grid = terms.grid(w, h, extent);
            // Both evaluations round their arguments (up to |k_x| L + |k_y| L + ω t + φ) to a
            // few units in the last place; that, times A, bounds their difference.
            let bound: f64 = terms.0.iter()
                .map(|&[a, kx, ky, wt, phase]| {
                    8.0 * f64::EPSILON * a.abs()
                        * (1.0 + (kx.abs() + ky.abs()) * extent + wt.abs() + phase.abs())
                })
                .sum();
            for iy in 0..h {
                for ix in 0..w {
                    let (x, y) = ((ix as f64 + 0.5) * extent / w as f64,
                        (iy as f64 + 0.5) * extent / h as f64);
                    let direct: f64 = terms.0.iter()
                        .map(|&[a, kx, ky, wt, phase]| a * (kx * x + ky * y - wt + phase).sin())
                        .sum();
                    let d = (grid.height(ix, iy) - direct).abs();
                    prop_assert!(d <= bound, "({ix}, {iy}): {d:e} > {bound:e}");
                }
                // A row at a time: the same sums, bit for bit (as the image is made).
                let mut row = vec![1.0; 3];
                grid.row(iy, &mut row);
                prop_assert_eq!(row.len(), w);
                for (ix, h) in row.iter().enumerate() {
                    prop_assert_eq!(h.to_bits(), grid.height(ix, iy).to_bits(), "({}, {})", ix, iy);
                }
            }
        }
    }
}
