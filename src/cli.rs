//! The `fixedpipe` command line. Exit codes: 0 ok, 1 run-time error, 2 usage or program error.

use crate::compare;
use crate::files::{ImageFormat, Staged};
use crate::image::HostImage;
use crate::lang::{self, CompileOptions, ParamValue};
// Compiling a program for a scene lives in `lang`; the names stay public here too.
pub use crate::lang::{compile_for_scene, scene_params};
use crate::precision::{PRESETS, Profile};
use crate::scene::Scene;
use crate::vm::instr::{Instr, Program};
use crate::vm::machine::RunError;
use crate::vm::run::AnyMachine;
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(
    name = "fixedpipe",
    version,
    about = "A virtual machine for the OpenGL 1.2 imaging pipeline, at any precision"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    Cpu,
    Wgpu,
}

/// The wgpu backend of `run --backend wgpu` and `crosscheck` (docs/gpu.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GpuBackendArg {
    /// `WGPU_BACKEND` if set (wgpu's comma list), else wgpu's preferred adapter on any backend.
    Auto,
    Vulkan,
    /// OpenGL (ES) — on Linux, Mesa through EGL.
    Gl,
    Metal,
    Dx12,
}

/// How much `run --explain` prints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ExplainLevel {
    /// Per stage and per pass (`when` block).
    Summary,
    /// The summary and one line per executed instruction.
    Full,
}

/// Attribution units of `fixedpipe study`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum By {
    Stage,
    Instruction,
}

#[derive(clap::Args, Debug, Clone)]
pub struct ProgramArgs {
    /// The pipeline program (.pipe).
    pub program: PathBuf,
    /// Precision profile: a preset (gl8, gl10, gl12, gl16, spec, f32, ideal) or
    /// `[preset,]key=value,...` (see `fixedpipe precisions`).
    #[arg(long, short = 'p', default_value = "gl8")]
    pub precision: String,
    /// Override a `param`: NAME=NUMBER or NAME=[list]. Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Bind a scene (TOML) to the program's params.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Read image NAME from FILE: replaces the file of the program's `image NAME = load "…"`
    /// (PNG, TIFF, JPEG, WebP, BMP, GIF, EXR). Repeatable.
    #[arg(long = "input", value_name = "NAME=FILE")]
    pub input: Vec<String>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a program and write the images it saves.
    Run {
        #[command(flatten)]
        args: ProgramArgs,
        /// Where the program's last `save` writes (`.png`, `.tif`; `.exr` for float data; `.gif`
        /// with --frames); its other saves go into the same directory.
        #[arg(long, short = 'o')]
        out: Option<PathBuf>,
        /// The directory every `save` of the program writes into (file names kept).
        #[arg(long, value_name = "DIR")]
        out_dir: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: Backend,
        /// The wgpu backend for `--backend wgpu` (overrides WGPU_BACKEND unless `auto`).
        #[arg(long, value_enum, default_value = "auto")]
        gpu_backend: GpuBackendArg,
        /// Run N frames of an animation (param `t` advances by 1/fps per frame).
        #[arg(long, default_value_t = 1)]
        frames: u32,
        /// Frames per second for --frames (default: the scene's `time.fps`, else 24).
        #[arg(long)]
        fps: Option<f64>,
        /// Print what ran, what was skipped or reused, and why: per stage and per pass
        /// (`summary`, the default), or that and one line per instruction (`full`).
        #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "summary", require_equals = true)]
        explain: Option<ExplainLevel>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the values the program reports (`report`, `report_histogram`,
        /// `report_minmax`); `--json` always has them.
        #[arg(long)]
        reports: bool,
        #[arg(long)]
        json: bool,
    },
    /// Parse and check a program without running it.
    Check {
        #[command(flatten)]
        args: ProgramArgs,
        #[arg(long)]
        json: bool,
    },
    /// Print the program expanded into VM instructions (loops unrolled, params substituted).
    Expand {
        #[command(flatten)]
        args: ProgramArgs,
    },
    /// Compare two images: max/RMS error in 8-bit LSBs (per channel too), PSNR, SSIM, differing
    /// pixels. Exits 1 when a threshold is passed (by default: when any compared value differs).
    Compare {
        a: PathBuf,
        b: PathBuf,
        /// Fail (exit 1) when the largest difference passes this many LSBs.
        #[arg(long, value_name = "LSB")]
        max_lsb: Option<f64>,
        /// Fail (exit 1) when the RMS difference passes this many LSBs.
        #[arg(long, value_name = "LSB")]
        rms: Option<f64>,
        /// The channels compared and counted, letters of rgba (e.g. `rgb` leaves alpha out).
        #[arg(long, default_value = "rgba")]
        channels: String,
        /// A's encoding: value = SCALE·stored + BIAS on R, G, B (what `run` reports for its saves;
        /// an EXR holds values already). One LSB is then one 8-bit code of the coarser encoding.
        #[arg(long, value_name = "SCALE[,BIAS]")]
        encoding_a: Option<String>,
        /// B's encoding, as --encoding-a.
        #[arg(long, value_name = "SCALE[,BIAS]")]
        encoding_b: Option<String>,
        /// Write A | B | error heat map side by side, with the heat map's colour bar under it.
        #[arg(long)]
        picture: Option<PathBuf>,
        /// The heat map's full scale in 8-bit LSBs (yellow at this difference or more; the colour
        /// bar's right end). Default: the largest difference found, at least 1.
        #[arg(long, value_name = "LSB")]
        heat_scale: Option<f64>,
        /// Display gain for the A and B panels of the picture (values shown as gain·value,
        /// clamped); the heat map measures the values themselves.
        #[arg(long, default_value_t = 1.0)]
        gain: f64,
        #[arg(long)]
        json: bool,
    },
    /// Run a program on the CPU and on the GPU (wgpu) and compare every image, bit for bit in
    /// fixed-point profiles; on a difference, name the first instruction after which they diverge.
    Crosscheck {
        #[command(flatten)]
        args: ProgramArgs,
        /// The wgpu backend (overrides WGPU_BACKEND unless `auto`).
        #[arg(long, value_enum, default_value = "auto")]
        gpu_backend: GpuBackendArg,
        #[arg(long)]
        json: bool,
    },
    /// Run a program under many profiles (and sizes, variants) against `ideal`: time per frame,
    /// error, the Pareto front, and per-stage attribution of the error (docs/precision.md).
    Study {
        /// The pipeline program (.pipe).
        program: PathBuf,
        /// Bind a scene (TOML) to the program's params.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Profiles, comma-separated; a custom profile's `key=value` parts join the preset before
        /// them (`gl8,gl12,table=unorm8,ideal` is three profiles). `;` separates profiles too.
        #[arg(long, default_value = "gl8,gl10,gl12,gl16,spec,f32,ideal")]
        profiles: String,
        /// Grid sizes, comma-separated, each bound as `--set size=N` (default: the program's).
        #[arg(long)]
        sizes: Option<String>,
        /// Override a `param` for every row: NAME=VALUE. Repeatable.
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// A variant row group: NAME=VALUE[+NAME=VALUE…] on top of the baseline (e.g. ctable=256,
        /// fused=1). Repeatable.
        #[arg(long = "variant", value_name = "NAME=VALUE[+…]")]
        variants: Vec<String>,
        /// Timed frames per row; the median is reported (one untimed frame runs first).
        #[arg(long, default_value_t = 3)]
        runs: usize,
        /// Profiles to attribute (comma-separated, as --profiles), or `none`. Default: every
        /// studied profile with a fixed-point or unorm format.
        #[arg(long)]
        attribute: Option<String>,
        /// Attribution units: each labelled stage, or each instruction.
        #[arg(long, value_enum, default_value = "stage")]
        by: By,
        /// With --by stage: attribute each instruction of this stage (the others by stage).
        /// Repeatable.
        #[arg(long, value_name = "STAGE")]
        within: Vec<String>,
        /// Write study.csv, study.json and the PNG figures here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long)]
        json: bool,
    },
    /// List the precision presets with their formats and limits.
    Precisions {
        #[arg(long)]
        json: bool,
    },
    /// The physical reference (f64 forward photon tracing, outside the VM) for a scene.
    Reference {
        #[arg(long)]
        scene: Option<PathBuf>,
        #[arg(long, short = 'o')]
        out: PathBuf,
        /// Photons per cell along each axis.
        #[arg(long, default_value_t = 4)]
        photons: usize,
        /// E is written as stored = E / range (PNG), so values up to `range` are kept.
        #[arg(long, default_value_t = 4.0)]
        range: f64,
        #[arg(long)]
        json: bool,
    },
}

/// A failure with its exit code.
pub struct Failure {
    pub code: i32,
    pub message: String,
    /// The compile errors behind it, when there are any (for `--json`).
    pub diagnostics: Vec<lang::Diagnostic>,
    /// Set when the failure's JSON is already on stdout (a streamed `run --json`).
    pub json_done: bool,
    /// The instruction a run-time error was raised at (for `--json`: its file, line, column and
    /// stage as fields, not only inside the message).
    pub at: Option<RunError>,
}

impl Failure {
    fn usage(m: impl Into<String>) -> Self {
        Failure {
            code: 2,
            message: m.into(),
            diagnostics: Vec::new(),
            json_done: false,
            at: None,
        }
    }
    fn runtime(m: impl Into<String>) -> Self {
        Failure {
            code: 1,
            ..Failure::usage(m)
        }
    }
    /// A run-time error of the program, with its location; `code` 1 (the run failed) or 2 (the
    /// program was refused before running, as the memory preflight does). `note` is added to
    /// the message.
    fn of_run(e: RunError, code: i32, note: &str) -> Self {
        Failure {
            code,
            message: format!("{e}{note}"),
            at: Some(RunError {
                message: format!("{}{note}", e.message),
                ..e
            }),
            ..Failure::usage("")
        }
    }

    /// The failure as `--json` reports it: `ok: false`, the exit code, and each error (with its
    /// location when it has one).
    fn json(&self) -> serde_json::Value {
        let errors: Vec<serde_json::Value> = if let Some(e) = &self.at {
            vec![json!({
                "message": e.message,
                "file": &*e.span.file,
                "line": e.span.line,
                "col": e.span.col,
                "stage": e.stage.as_deref(),
            })]
        } else if self.diagnostics.is_empty() {
            vec![json!({"message": self.message.trim_start_matches("error: ")})]
        } else {
            self.diagnostics
                .iter()
                .map(|d| {
                    json!({
                        "message": d.message, "help": d.help,
                        "file": (d.command_line.is_none()).then(|| d.file.display().to_string()),
                        "line": (d.command_line.is_none()).then_some(d.line),
                        "col": (d.command_line.is_none()).then_some(d.col),
                    })
                })
                .collect()
        };
        json!({"ok": false, "exit_code": self.code, "errors": errors})
    }
}

impl Command {
    /// True when the command was asked for `--json` output.
    fn wants_json(&self) -> bool {
        match self {
            Command::Run { json, .. }
            | Command::Check { json, .. }
            | Command::Compare { json, .. }
            | Command::Crosscheck { json, .. }
            | Command::Study { json, .. }
            | Command::Precisions { json }
            | Command::Reference { json, .. } => *json,
            Command::Expand { .. } => false,
        }
    }
}

pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    let json = cli.command.wants_json();
    match dispatch(cli.command) {
        Ok(()) => 0,
        Err(f) => {
            // With --json the error is JSON on stdout too; people still read stderr.
            if json && !f.json_done {
                println!("{}", serde_json::to_string_pretty(&f.json()).unwrap());
            }
            eprintln!("{}", f.message);
            f.code
        }
    }
}

fn dispatch(cmd: Command) -> Result<(), Failure> {
    match cmd {
        Command::Precisions { json } => precisions(json),
        Command::Check { args, json } => {
            let (prog, profile) = compile(&args, None, None)?;
            if json {
                let v = json!({"ok": true, "program": args.program, "instructions": prog.instrs.len(), "precision": profile.name});
                println!("{}", serde_json::to_string_pretty(&v).unwrap());
            } else {
                println!(
                    "{}: ok ({} instructions)",
                    args.program.display(),
                    prog.instrs.len()
                );
            }
            Ok(())
        }
        Command::Expand { args } => {
            let (prog, _) = compile(&args, None, None)?;
            print!("{}", lang::print_program(&prog));
            Ok(())
        }
        Command::Compare {
            a,
            b,
            max_lsb,
            rms,
            channels,
            encoding_a,
            encoding_b,
            picture,
            heat_scale,
            gain,
            json,
        } => compare_cmd(&CompareArgs {
            a: &a,
            b: &b,
            max_lsb,
            rms,
            channels: &channels,
            encoding_a: encoding_a.as_deref(),
            encoding_b: encoding_b.as_deref(),
            picture: picture.as_deref(),
            heat_scale,
            gain,
            json,
        }),
        Command::Run {
            args,
            out,
            out_dir,
            backend,
            gpu_backend,
            frames,
            fps,
            explain,
            threads,
            reports,
            json,
        } => {
            if backend == Backend::Wgpu {
                use_gpu_backend(gpu_backend)?;
            }
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()
                    .map_err(|e| Failure::usage(format!("--threads: {e}")))?;
            }
            if let Some(d) = &out_dir {
                std::fs::create_dir_all(d).map_err(|e| {
                    Failure::usage(format!("error: --out-dir {}: {e}", d.display()))
                })?;
            }
            run_cmd(
                &args,
                &RunOptions {
                    out: out.as_deref(),
                    out_dir: out_dir.as_deref(),
                    frames,
                    fps,
                    explain,
                    reports: json || reports,
                    json,
                    backend,
                },
            )
        }
        Command::Reference {
            scene,
            out,
            photons,
            range,
            json,
        } => reference_cmd(scene.as_deref(), &out, photons, range, json),
        Command::Crosscheck {
            args,
            gpu_backend,
            json,
        } => {
            use_gpu_backend(gpu_backend)?;
            crosscheck_cmd(&args, json)
        }
        Command::Study {
            program,
            scene,
            profiles,
            sizes,
            set,
            variants,
            runs,
            attribute,
            by,
            within,
            out,
            threads,
            json,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()
                    .map_err(|e| Failure::usage(format!("--threads: {e}")))?;
            }
            let args = ProgramArgs {
                program,
                precision: "ideal".into(),
                set,
                scene,
                input: Vec::new(),
            };
            study_cmd(
                &args,
                &profiles,
                sizes.as_deref(),
                &variants,
                runs,
                attribute.as_deref(),
                by,
                &within,
                out.as_deref(),
                json,
            )
        }
    }
}

fn precisions(json: bool) -> Result<(), Failure> {
    let profiles: Vec<Profile> = PRESETS
        .iter()
        .map(|n| Profile::preset(n).unwrap())
        .collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&profiles).unwrap());
        return Ok(());
    }
    for p in &profiles {
        println!("{}", p.name);
        for (k, v) in p.describe() {
            println!("  {k:<9} {v}");
        }
        let l = p.limits;
        println!(
            "  limits    side {} · pixels {} · kernel {} · table {} · texture {} · 3d {}",
            l.max_side, l.max_pixels, l.max_kernel, l.max_table, l.max_texture, l.max_3d
        );
    }
    println!(
        "\ncustom: [PRESET,]key=value,...  e.g. --precision transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12"
    );
    Ok(())
}

fn read_file(p: &Path) -> std::io::Result<String> {
    crate::files::read_text(p, crate::files::MAX_SOURCE_BYTES)
}

/// Compiles a program with its overrides: `--scene` first, then `--set`, then `extra`
/// (e.g. the frame time). Only params the program declares are bound from a scene.
pub fn compile(
    args: &ProgramArgs,
    extra: Option<(String, ParamValue)>,
    scene: Option<&Scene>,
) -> Result<(Program, Profile), Failure> {
    let profile =
        Profile::parse(&args.precision).map_err(|e| Failure::usage(format!("error: {e}")))?;
    let source = read_file(&args.program).map_err(|e| {
        Failure::usage(format!(
            "error: cannot read {}: {e}",
            args.program.display()
        ))
    })?;
    let mut overrides: Vec<(String, ParamValue)> = Vec::new();
    let loaded;
    let scene = match (scene, &args.scene) {
        (Some(s), _) => Some(s),
        (None, Some(path)) => {
            loaded = Scene::load(path).map_err(|e| Failure::usage(format!("error: {e}")))?;
            Some(&loaded)
        }
        (None, None) => None,
    };
    let base = CompileOptions {
        overrides: Vec::new(),
        limits: profile.limits,
        read_file: &read_file,
    };
    if let Some(s) = scene {
        let declared = lang::params_of(&source, &args.program, &base)
            .map_err(|d| Failure::usage(d.to_string()))?;
        let names: Vec<&str> = declared.iter().map(|(n, _)| n.as_str()).collect();
        let bound: Vec<_> = scene_params(s)
            .into_iter()
            .filter(|(n, _)| names.contains(&n.as_str()))
            .collect();
        if bound.is_empty() {
            return Err(Failure::usage(format!(
                "error: --scene: {} declares none of the scene's params (size, extent, depth, ior, waves, elevation, …)",
                args.program.display()
            )));
        }
        overrides.extend(bound);
    }
    // The flag that gave each override, for errors about it (they have no source location).
    let mut flags: Vec<(String, String)> = Vec::new();
    for s in &args.set {
        let (name, value) =
            lang::parse_override(s).map_err(|e| Failure::usage(format!("error: {e}")))?;
        flags.push((name.clone(), format!("--set {}", lang::quote(s))));
        overrides.push((name, value));
    }
    if let Some((name, value)) = extra {
        flags.push((
            name.clone(),
            format!("--frames (it sets `{name}` each frame)"),
        ));
        overrides.push((name, value));
    }
    // Later overrides win (--set over --scene, the frame time over both).
    let mut seen = std::collections::HashSet::new();
    let mut overrides: Vec<_> = overrides
        .into_iter()
        .rev()
        .filter(|(n, _)| seen.insert(n.clone()))
        .collect();
    overrides.reverse();
    let opts = CompileOptions {
        overrides,
        limits: profile.limits,
        read_file: &read_file,
    };
    let mut prog = lang::compile(&source, &args.program, &opts).map_err(|d| {
        let d = lang::Diagnostics(
            d.0.into_iter()
                .map(|x| match &x.command_line {
                    Some(p) => {
                        let flag = flags
                            .iter()
                            .rev()
                            .find(|(n, _)| n == p)
                            .map_or_else(|| format!("--set {p}"), |(_, f)| f.clone());
                        x.for_flag(&flag)
                    }
                    None => x,
                })
                .collect(),
        );
        let mut f = Failure::usage(d.to_string());
        f.diagnostics = d.0;
        f
    })?;
    for spec in &args.input {
        bind_input(&mut prog, spec)?;
    }
    Ok((prog, profile))
}

/// `--input NAME=FILE`: every `image NAME = load …` of the program reads FILE instead.
fn bind_input(prog: &mut Program, spec: &str) -> Result<(), Failure> {
    use crate::vm::instr::ImageSource;
    let shown = lang::quote(spec);
    let Some((name, file)) = spec.split_once('=') else {
        return Err(Failure::usage(format!(
            "error: --input {shown}: not NAME=FILE"
        )));
    };
    let (name, file) = (name.trim(), PathBuf::from(file.trim()));
    if !file.is_file() {
        return Err(Failure::usage(format!(
            "error: --input {shown}: {} is not a readable file",
            file.display()
        )));
    }
    let mut bound = 0;
    let mut loaded = Vec::new();
    for li in prog.instrs.iter_mut() {
        if let Instr::Image {
            name: n, source, ..
        } = &mut li.instr
            && let ImageSource::Load(path) = &mut **source
        {
            if n == name {
                *path = file.clone();
                bound += 1;
            } else if !loaded.contains(n) {
                loaded.push(n.clone());
            }
        }
    }
    if bound == 0 {
        return Err(Failure::usage(format!(
            "error: --input {shown}: the program loads no image `{name}` ({})",
            if loaded.is_empty() {
                "it has no `image NAME = load \"FILE\"`".to_string()
            } else {
                format!("it loads {}", loaded.join(", "))
            }
        )));
    }
    Ok(())
}

/// Every `save` of the program writes into `dir`, keeping its file name.
fn save_into(prog: &mut Program, dir: &Path) {
    for li in prog.instrs.iter_mut() {
        if let Instr::Save { path, .. } = &mut li.instr {
            *path = dir.join(path.file_name().unwrap_or_default());
        }
    }
}

/// Redirects the program's last `save` to `out`.
fn redirect_output(prog: &mut Program, out: &Path) -> Result<(), Failure> {
    let last = prog
        .instrs
        .iter_mut()
        .rev()
        .find(|li| matches!(li.instr, Instr::Save { .. }));
    match last {
        Some(li) => {
            if let Instr::Save { path, .. } = &mut li.instr {
                *path = out.to_path_buf();
            }
            Ok(())
        }
        None => Err(Failure::usage("error: --out: the program saves no image")),
    }
}

fn numbered(path: &Path, frame: u32) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "png".into());
    path.with_file_name(format!("{stem}_{frame:04}.{ext}"))
}

/// Opens the GPU device on `b` when it is first needed.
#[cfg(feature = "gpu")]
fn use_gpu_backend(b: GpuBackendArg) -> Result<(), Failure> {
    use crate::backend::wgpu::GpuBackend;
    crate::backend::wgpu::choose_backend(match b {
        GpuBackendArg::Auto => GpuBackend::Auto,
        GpuBackendArg::Vulkan => GpuBackend::Vulkan,
        GpuBackendArg::Gl => GpuBackend::Gl,
        GpuBackendArg::Metal => GpuBackend::Metal,
        GpuBackendArg::Dx12 => GpuBackend::Dx12,
    })
    .map_err(|e| Failure::usage(format!("error: {e}")))
}

/// Without the `gpu` feature the choice has nothing to choose (a wgpu run fails with its own
/// message).
#[cfg(not(feature = "gpu"))]
fn use_gpu_backend(_: GpuBackendArg) -> Result<(), Failure> {
    Ok(())
}

/// The GPU adapter of a wgpu run, for `run --json`; null for the CPU backend.
fn gpu_json(backend: Backend) -> serde_json::Value {
    #[cfg(feature = "gpu")]
    if backend == Backend::Wgpu
        && let Ok(ex) = crate::backend::wgpu::WgpuExecutor::new()
    {
        return serde_json::to_value(ex.adapter_report()).unwrap();
    }
    let _ = backend;
    serde_json::Value::Null
}

/// A machine for the chosen backend.
fn new_machine(profile: &Profile, backend: Backend) -> Result<AnyMachine, Failure> {
    match backend {
        Backend::Cpu => Ok(AnyMachine::new(profile)),
        #[cfg(feature = "gpu")]
        Backend::Wgpu => crate::vm::run::gpu_machine(profile)
            .map_err(|e| Failure::runtime(format!("error: {e}"))),
        #[cfg(not(feature = "gpu"))]
        Backend::Wgpu => Err(Failure::usage(
            "error: this fixedpipe was built without the `gpu` feature; rebuild with default features",
        )),
    }
}

#[cfg(feature = "gpu")]
fn crosscheck_cmd(args: &ProgramArgs, json: bool) -> Result<(), Failure> {
    let (prog, profile) = compile(args, None, None)?;
    let report = crate::crosscheck::crosscheck(&profile, &prog)
        .map_err(|e| Failure::runtime(format!("error: {e}")))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report).unwrap());
    } else {
        print!("{}", report.summary());
    }
    if report.agree {
        Ok(())
    } else {
        Err(Failure::runtime("crosscheck: the backends disagree"))
    }
}

#[cfg(not(feature = "gpu"))]
fn crosscheck_cmd(_: &ProgramArgs, _: bool) -> Result<(), Failure> {
    Err(Failure::usage(
        "error: this fixedpipe was built without the `gpu` feature; rebuild with default features",
    ))
}

/// What `run` was asked for, besides the program.
#[derive(Clone, Copy)]
struct RunOptions<'a> {
    out: Option<&'a Path>,
    out_dir: Option<&'a Path>,
    frames: u32,
    fps: Option<f64>,
    explain: Option<ExplainLevel>,
    reports: bool,
    json: bool,
    backend: Backend,
}

fn run_cmd(args: &ProgramArgs, opts: &RunOptions) -> Result<(), Failure> {
    let mut streamed = 0;
    match run_frames(args, opts, &mut streamed) {
        // A streamed `--json` that fails closes its document with the error.
        Err(mut f) if opts.json && streamed > 0 => {
            let v = f.json();
            println!(
                "\n  ],\n  \"ok\": false,\n  \"exit_code\": {},\n  \"errors\": {}\n}}",
                f.code,
                serde_json::to_string(&v["errors"]).unwrap()
            );
            f.json_done = true;
            Err(f)
        }
        r => r,
    }
}

/// Runs the frames, printing each frame's `--json` report as it finishes (`json_frames`
/// counts them).
fn run_frames(args: &ProgramArgs, opts: &RunOptions, json_frames: &mut u32) -> Result<(), Failure> {
    let RunOptions {
        out,
        out_dir,
        frames,
        fps,
        explain,
        reports,
        json,
        backend,
    } = *opts;
    if frames == 0 {
        return Err(Failure::usage("error: --frames must be at least 1"));
    }
    let scene = match &args.scene {
        Some(p) => Some(Scene::load(p).map_err(|e| Failure::usage(format!("error: {e}")))?),
        None => None,
    };
    let fps = fps.or(scene.as_ref().map(|s| s.time.fps)).unwrap_or(24.0);
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(Failure::usage(format!(
            "error: --fps must be positive, got {fps}"
        )));
    }
    let t0 = scene.as_ref().map_or(0.0, |s| s.time.t);
    if frames > MAX_FRAMES {
        return Err(Failure::usage(format!(
            "error: --frames {frames} is over the limit of {MAX_FRAMES} frames"
        )));
    }
    // The output's format is checked before anything runs, and the GIF is streamed: each frame
    // is encoded as it is computed, so memory does not grow with the frame count.
    let gif = match out.map(ImageFormat::of_output).transpose() {
        Ok(f) => f == Some(ImageFormat::Gif),
        Err(why) => return Err(Failure::usage(format!("error: --out: {why}"))),
    };
    if gif && frames < 2 {
        return Err(Failure::usage(
            "error: --out: a .gif output needs --frames N with N ≥ 2",
        ));
    }
    let mut gif_writer = match (gif, out) {
        (true, Some(o)) => Some(GifWriter::new(o, fps)?),
        _ => None,
    };
    let progress = (frames > 1 && std::io::stderr().is_terminal()).then(|| {
        let pb = indicatif::ProgressBar::new(frames as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {eta}").unwrap(),
        );
        pb
    });
    let mut machine: Option<AnyMachine> = None;
    // --explain: the machine that counts clamped values ([`AnyMachine::counting_clamps`]).
    let mut counter: Option<AnyMachine> = None;
    // `--json` streams: the header once the machine exists, then each frame as it finishes,
    // so the report's memory does not grow with the frame count either.
    // A program whose `t` is an `input` is compiled once and each frame sets `t` before it
    // runs; one whose `t` is a `param` is compiled again for every frame (params are
    // compile-time values).
    struct Compiled {
        prog: Program,
        profile: Profile,
        /// The program's own save paths (instruction index, path), renamed per frame.
        saves: Vec<(usize, PathBuf)>,
    }
    let mut compiled: Option<Compiled> = None;
    for f in 0..frames {
        let t = t0 + f as f64 / fps;
        let reuse = compiled
            .as_ref()
            .is_some_and(|c| c.prog.inputs.iter().any(|i| i.name == "t"));
        if !reuse {
            let extra = (frames > 1).then(|| ("t".to_string(), ParamValue::Num(t)));
            let (prog, profile) = compile(args, extra, scene.as_ref())?;
            let saves = prog
                .instrs
                .iter()
                .enumerate()
                .filter_map(|(k, li)| match &li.instr {
                    Instr::Save { path, .. } => Some((k, path.clone())),
                    _ => None,
                })
                .collect();
            compiled = Some(Compiled {
                prog,
                profile,
                saves,
            });
        }
        let Compiled {
            prog,
            profile,
            saves,
        } = compiled.as_mut().expect("compiled above");
        for (k, original) in saves.iter() {
            if let Instr::Save { path, .. } = &mut prog.instrs[*k].instr {
                path.clone_from(original);
            }
        }
        // --out-dir takes every save; -o takes the last and its directory the others.
        match (out_dir, out) {
            (Some(d), _) => save_into(prog, d),
            (None, Some(o)) => save_into(prog, o.parent().unwrap_or(Path::new(""))),
            (None, None) => {}
        }
        // Each frame of an animation saved as PNGs gets its own numbered files.
        if frames > 1 && !gif {
            for li in prog.instrs.iter_mut() {
                if let Instr::Save { path, .. } = &mut li.instr {
                    *path = numbered(path, f);
                }
            }
        }
        if let Some(o) = out {
            let path = match (gif, frames > 1) {
                (true, _) => o.to_path_buf(),
                (false, true) => numbered(o, f),
                (false, false) => o.to_path_buf(),
            };
            redirect_output(prog, &path)?;
        }
        if machine.is_none() {
            let mut m = new_machine(profile, backend)?;
            m.set_explain(explain.is_some());
            if gif {
                m.set_capture(out.map(Path::to_path_buf));
            }
            machine = Some(m);
        }
        let m = machine.as_mut().unwrap();
        if !reuse {
            m.preflight(prog).map_err(|e| Failure::of_run(e, 2, ""))?;
        }
        m.begin_frame();
        if reuse {
            m.set_input("t", t);
        }
        m.run(prog).map_err(|e| Failure::of_run(e, 1, ""))?;
        if let Some(w) = &mut gif_writer {
            let img = m
                .take_captured()
                .ok_or_else(|| Failure::runtime("error: --out: the frame saved no image"))?;
            w.push(&img)?;
        }
        let mut summary = explain.map(|_| crate::vm::explain::summarize(prog, m.explain()));
        if let Some(s) = &mut summary {
            // The clamps, from a second run of the frame in an arithmetic that counts them
            // (only under --explain: counting runs without batching, in float arithmetic).
            let c = counter.get_or_insert_with(|| {
                let mut c = AnyMachine::counting_clamps(profile);
                c.set_write_files(false);
                c
            });
            c.begin_frame();
            if reuse {
                c.set_input("t", t);
            }
            c.run(prog)
                .map_err(|e| Failure::of_run(e, 1, " (in the run that counts clamped values)"))?;
            let how = match profile.arithmetic() {
                crate::precision::Arithmetic::Integer => {
                    format!("in an f64 emulation of {}", profile.name)
                }
                _ => format!("in a second run of {}", profile.name),
            };
            crate::vm::explain::add_clamps(s, c.clamps(), &how);
        }
        if json {
            // Every frame's saves, reports and counters; the per-instruction timings and the
            // explanation of the last frame only (they are 100 KB a frame for caustics).
            let mut report = frame_json(m, f + 1 == frames);
            if let Some(s) = &summary {
                report["explain_summary"] = serde_json::to_value(s).unwrap();
            }
            if *json_frames == 0 {
                let head = json!({
                    "program": args.program,
                    "precision": m.profile().name,
                    "arithmetic": m.arithmetic(),
                    "backend": match backend { Backend::Cpu => "cpu", Backend::Wgpu => "wgpu" },
                    "gpu": gpu_json(backend),
                    "gif": if gif { json!(out) } else { json!(null) },
                });
                let head = serde_json::to_string_pretty(&head).unwrap();
                print!(
                    "{},\n  \"frames\": [\n",
                    head.trim_end().trim_end_matches('}').trim_end()
                );
            } else {
                println!(",");
            }
            let frame = serde_json::to_string_pretty(&report).unwrap();
            print!("    {}", frame.replace('\n', "\n    "));
            *json_frames += 1;
        }
        if let (Some(level), Some(s), false) = (explain, &summary, json) {
            println!("# frame {f}: by stage and pass");
            print!("{}", s.render());
            if level == ExplainLevel::Full {
                println!("# frame {f}: by instruction");
                for e in m.explain() {
                    println!("[{}] line {}: {}", e.index, e.line, e.text);
                }
            }
        }
        if let Some(pb) = &progress {
            pb.inc(1);
        }
    }
    if let Some(pb) = progress {
        pb.finish_and_clear();
    }
    if let Some(w) = gif_writer {
        w.finish()?;
    }
    let m = machine.unwrap();
    if json {
        println!("\n  ],\n  \"ok\": true\n}}");
    } else {
        for s in m.saved() {
            println!(
                "wrote {} ({}×{}, {}-bit; value = {}·stored + {})",
                s.path.display(),
                s.width,
                s.height,
                s.bits,
                s.scale,
                s.bias
            );
        }
        if gif {
            println!("wrote {} ({frames} frames)", out.unwrap().display());
        }
        let n = m.reports().len() + m.tables().len();
        if !reports && n > 0 {
            println!(
                "({n} value{} reported: --reports prints {}, --json has {})",
                if n == 1 { "" } else { "s" },
                if n == 1 { "it" } else { "them" },
                if n == 1 { "it" } else { "them" }
            );
        }
        for (k, v) in m.reports().iter().filter(|_| reports) {
            println!("{k} = {v}");
        }
        for t in m.tables().iter().filter(|_| reports) {
            println!("{} = {} ({} rows of r g b a)", t.name, t.kind, t.rows.len());
            for (k, r) in t.rows.iter().enumerate() {
                let label = match t.kind {
                    "minmax" => ["min", "max"][k.min(1)].to_string(),
                    _ => format!("bin {k}"),
                };
                println!("  {label}: {} {} {} {}", r[0], r[1], r[2], r[3]);
            }
        }
    }
    Ok(())
}

/// Splits a profile list: on `;` when there is one, else on `,` with `key=value` parts joining
/// the profile before them.
pub fn split_profiles(text: &str) -> Result<Vec<Profile>, Failure> {
    let mut names: Vec<String> = Vec::new();
    if text.contains(';') {
        names = text.split(';').map(|s| s.trim().to_string()).collect();
    } else {
        for part in text.split(',').map(str::trim) {
            match names.last_mut() {
                Some(last) if part.contains('=') => {
                    last.push(',');
                    last.push_str(part);
                }
                _ => names.push(part.to_string()),
            }
        }
    }
    names
        .iter()
        .filter(|n| !n.is_empty())
        .map(|n| Profile::parse(n).map_err(|e| Failure::usage(format!("error: {e}"))))
        .collect::<Result<Vec<_>, _>>()
        .and_then(|v| {
            if v.is_empty() {
                Err(Failure::usage(format!("error: no profiles in `{text}`")))
            } else {
                Ok(v)
            }
        })
}

#[allow(clippy::too_many_arguments)]
fn study_cmd(
    args: &ProgramArgs,
    profiles: &str,
    sizes: Option<&str>,
    variants: &[String],
    runs: usize,
    attribute: Option<&str>,
    by: By,
    within: &[String],
    out: Option<&Path>,
    json: bool,
) -> Result<(), Failure> {
    use crate::study;
    let profiles = split_profiles(profiles)?;
    let sizes: Vec<Option<u32>> = match sizes {
        None => vec![None],
        Some(text) => text
            .split(',')
            .map(|s| {
                let s = s.trim();
                match s.parse::<u32>() {
                    Ok(n) if n >= 1 => Ok(Some(n)),
                    _ => Err(Failure::usage(format!(
                        "error: --sizes: `{s}` is not a whole number ≥ 1"
                    ))),
                }
            })
            .collect::<Result<_, _>>()?,
    };
    if runs == 0 {
        return Err(Failure::usage("error: --runs must be at least 1"));
    }
    let mut vs = vec![study::Variant::baseline()];
    for v in variants {
        vs.push(study::Variant::parse(v).map_err(|e| Failure::usage(format!("error: {e}")))?);
    }
    let attribute = match attribute {
        Some("none") => Vec::new(),
        Some(text) => split_profiles(text)?,
        None => profiles
            .iter()
            .filter(|p| study::has_grid(p))
            .cloned()
            .collect(),
    };
    let grouping = match (by, within.is_empty()) {
        (By::Stage, true) => study::Grouping::Stage,
        (By::Stage, false) => study::Grouping::Within(within.to_vec()),
        (By::Instruction, true) => study::Grouping::Instruction,
        (By::Instruction, false) => {
            return Err(Failure::usage(
                "error: --within refines --by stage; --by instruction already splits every stage",
            ));
        }
    };
    // Every row compiles through the same path as `run`: --scene, then --set, then the row's
    // size and variant overrides (later ones win).
    let compiler = |p: &Profile, extra: &[String]| -> Result<Program, String> {
        let mut a = args.clone();
        a.precision = p.name.clone();
        a.set.extend(extra.iter().cloned());
        compile(&a, None, None)
            .map(|(prog, _)| prog)
            .map_err(|f| f.message)
    };
    // Fail on a bad program or override before anything runs.
    let first = compiler(
        &profiles[0],
        &sizes[0]
            .map(|n| vec![format!("size={n}")])
            .unwrap_or_default(),
    )
    .map_err(Failure::usage)?;
    for v in &vs[1..] {
        compiler(&profiles[0], &v.overrides).map_err(Failure::usage)?;
    }
    let cfg = study::Config {
        profiles,
        sizes,
        variants: vs,
        runs,
        attribute,
        grouping,
    };
    if let study::Grouping::Within(stages) = &cfg.grouping {
        for s in stages {
            if !first
                .instrs
                .iter()
                .any(|li| li.stage.as_deref() == Some(s.as_str()))
            {
                return Err(Failure::usage(format!(
                    "error: --within `{s}`: the program has no stage of that name"
                )));
            }
        }
    }
    let total = study::total_runs(&cfg, study::units(&first, &cfg.grouping).1.len());
    let progress = std::io::stderr().is_terminal().then(|| {
        let pb = indicatif::ProgressBar::new(total);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs {elapsed} {eta}")
                .unwrap(),
        );
        pb
    });
    let name = args.program.display().to_string();
    let result = study::run(&cfg, &name, &compiler, || {
        if let Some(pb) = &progress {
            pb.inc(1);
        }
    });
    if let Some(pb) = progress {
        pb.finish_and_clear();
    }
    let st = result.map_err(|e| Failure::runtime(format!("error: {e}")))?;
    let written = match out {
        Some(dir) => st
            .write(dir)
            .map_err(|e| Failure::runtime(format!("error: {e}")))?,
        None => Vec::new(),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&st.json()).unwrap());
    } else {
        print!("{}", st.markdown());
        for p in &written {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

fn frame_json(m: &AnyMachine, detail: bool) -> serde_json::Value {
    let mut v = json!({
        "saved": m.saved().iter().map(|s| json!({
            "image": s.image, "path": s.path, "width": s.width, "height": s.height, "bits": s.bits,
            "encoding": {"scale": s.scale, "bias": s.bias},
        })).collect::<Vec<_>>(),
        "reports": m.reports().iter().map(|(k, v)| json!({"name": k, "value": v})).collect::<Vec<_>>(),
        "tables": m.tables(),
        "stats": m.stats(),
    });
    if detail {
        v["timings"] = json!(m.timings());
        v["explain"] = json!(m.explain());
    }
    v
}

/// Most frames one `run --frames` computes.
pub const MAX_FRAMES: u32 = 100_000;

/// A GIF being written frame by frame into a [`Staged`] temporary (renamed onto the target
/// when the last frame is in; removed if the run fails or is interrupted).
struct GifWriter {
    encoder: image::codecs::gif::GifEncoder<Tracked>,
    /// The temporary, for the final fsync (the encoder owns the writing handle).
    file: std::fs::File,
    error: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>,
    staged: Staged,
    delay: image::Delay,
}

/// A buffered file that keeps its first write error: the GIF encoder writes its trailer and
/// the buffer flushes on drop, where errors (a full disk) are otherwise lost.
struct Tracked {
    out: std::io::BufWriter<std::fs::File>,
    error: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>,
}

impl Tracked {
    fn keep<T>(&self, r: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &r {
            let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
            slot.get_or_insert_with(|| std::io::Error::new(e.kind(), e.to_string()));
        }
        r
    }
}

impl std::io::Write for Tracked {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let r = self.out.write(buf);
        self.keep(r)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let r = self.out.flush();
        self.keep(r)
    }
}

impl Drop for Tracked {
    fn drop(&mut self) {
        let r = std::io::Write::flush(&mut self.out);
        let _ = self.keep(r);
    }
}

impl GifWriter {
    fn new(out: &Path, fps: f64) -> Result<GifWriter, Failure> {
        use image::codecs::gif::{GifEncoder, Repeat};
        let err = |e: String| Failure::runtime(format!("error: {e}"));
        let staged = Staged::new(out).map_err(err)?;
        let werr = |e: &dyn std::fmt::Display| err(format!("cannot write {}: {e}", out.display()));
        let file = std::fs::File::create(staged.path()).map_err(|e| werr(&e))?;
        let error = std::sync::Arc::new(std::sync::Mutex::new(None));
        let tracked = Tracked {
            out: std::io::BufWriter::new(file.try_clone().map_err(|e| werr(&e))?),
            error: error.clone(),
        };
        let mut encoder = GifEncoder::new(tracked);
        encoder.set_repeat(Repeat::Infinite).map_err(|e| werr(&e))?;
        Ok(GifWriter {
            encoder,
            file,
            error,
            staged,
            delay: image::Delay::from_numer_denom_ms((1000.0 / fps).round() as u32, 1),
        })
    }

    fn fail(&self, e: &dyn std::fmt::Display) -> Failure {
        Failure::runtime(format!(
            "error: cannot write {}: {e}",
            self.staged.target().display()
        ))
    }

    /// Appends a frame: the image's stored values in 8 bits, as a PNG `save` writes them.
    fn push(&mut self, img: &HostImage) -> Result<(), Failure> {
        let rgba = image::RgbaImage::from_fn(img.width, img.height, |x, y| {
            image::Rgba(
                img.at(x, y)
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8),
            )
        });
        self.encoder
            .encode_frame(image::Frame::from_parts(rgba, 0, 0, self.delay))
            .map_err(|e| self.fail(&e))
    }

    /// Writes the trailer, checks that every byte reached the file, and renames it into place.
    fn finish(self) -> Result<(), Failure> {
        let GifWriter {
            encoder,
            file,
            error,
            staged,
            ..
        } = self;
        drop(encoder); // writes the trailer and flushes, into `error` if it fails
        let target = staged.target().display().to_string();
        let fail = |e: &dyn std::fmt::Display| {
            Failure::runtime(format!("error: cannot write {target}: {e}"))
        };
        if let Some(e) = error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(fail(&e));
        }
        file.sync_all().map_err(|e| fail(&e))?;
        staged
            .commit()
            .map_err(|e| Failure::runtime(format!("error: {e}")))
    }
}

struct CompareArgs<'a> {
    a: &'a Path,
    b: &'a Path,
    max_lsb: Option<f64>,
    rms: Option<f64>,
    channels: &'a str,
    encoding_a: Option<&'a str>,
    encoding_b: Option<&'a str>,
    picture: Option<&'a Path>,
    heat_scale: Option<f64>,
    gain: f64,
    json: bool,
}

/// `SCALE[,BIAS]` of `--encoding-a/-b`.
fn parse_encoding(flag: &str, text: &str) -> Result<(f64, f64), Failure> {
    let bad = || {
        Failure::usage(format!(
            "error: {flag} {}: expected SCALE or SCALE,BIAS with SCALE > 0 (e.g. 63.75 or 2,-1)",
            lang::quote(text)
        ))
    };
    let mut parts = text.split(',').map(|p| p.trim().parse::<f64>());
    let scale = parts.next().and_then(Result::ok).ok_or_else(bad)?;
    let bias = match parts.next() {
        Some(b) => b.map_err(|_| bad())?,
        None => 0.0,
    };
    if parts.next().is_some() || !(scale.is_finite() && scale > 0.0) || !bias.is_finite() {
        return Err(bad());
    }
    Ok((scale, bias))
}

/// Loads an image for `compare`: its values (an EXR's unclamped), one still image only, within
/// the default size limits.
fn load_for_compare(p: &Path) -> Result<HostImage, Failure> {
    let e = |e: crate::image::ImageIoError| Failure::usage(format!("error: {e}"));
    let frames = HostImage::frame_count(p).map_err(e)?;
    if frames > 1 {
        return Err(Failure::usage(format!(
            "error: {} has {frames} frames; compare compares still images (`run --frames N -o x.png` writes one PNG a frame)",
            p.display()
        )));
    }
    let l = crate::precision::Limits::DEFAULT;
    HostImage::load_values_within(p, l.max_side, l.max_pixels).map_err(e)
}

fn compare_cmd(c: &CompareArgs) -> Result<(), Failure> {
    let (a, b, picture) = (c.a, c.b, c.picture);
    let (heat_scale, gain, json) = (c.heat_scale, c.gain, c.json);
    if let Some(s) = heat_scale
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Failure::usage(format!(
            "error: --heat-scale must be a positive number of LSBs, not {s}"
        )));
    }
    if !(gain.is_finite() && gain > 0.0) {
        return Err(Failure::usage(format!(
            "error: --gain must be a positive number, not {gain}"
        )));
    }
    for (flag, v) in [("--max-lsb", c.max_lsb), ("--rms", c.rms)] {
        if let Some(v) = v
            && !(v >= 0.0)
        {
            return Err(Failure::usage(format!(
                "error: {flag} must be a number of LSBs ≥ 0, not {v}"
            )));
        }
    }
    let mask = compare::parse_channels(c.channels)
        .map_err(|e| Failure::usage(format!("error: --channels {e}")))?;
    let enc_a = c
        .encoding_a
        .map(|t| parse_encoding("--encoding-a", t))
        .transpose()?;
    let enc_b = c
        .encoding_b
        .map(|t| parse_encoding("--encoding-b", t))
        .transpose()?;
    if let Some(p) = picture {
        ImageFormat::of_still(p)
            .map_err(|why| Failure::usage(format!("error: --picture: {why}")))?;
    }
    // Both images and the picture (three panels and the colour bar, f64 RGBA) within the
    // memory budget, from the headers, before anything is decoded.
    let pixels = |p: &Path| {
        HostImage::dimensions(p)
            .map(|(w, h)| w as u64 * h as u64)
            .map_err(|e| Failure::usage(format!("error: {e}")))
    };
    let (na, nb) = (pixels(a)?, pixels(b)?);
    let picture_pixels = if picture.is_some() { 4 * na.max(nb) } else { 0 };
    crate::precision::Limits::DEFAULT
        .reserve(
            "compare",
            0,
            (na + nb + picture_pixels).saturating_mul(32 + 8),
        )
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let (mut ia, mut ib) = (load_for_compare(a)?, load_for_compare(b)?);
    // Values in units of the coarser encoding: its 8-bit code is the LSB.
    let unit = enc_a.map_or(1.0, |e| e.0).max(enc_b.map_or(1.0, |e| e.0));
    for (img, enc) in [(&mut ia, enc_a), (&mut ib, enc_b)] {
        let (s, o) = enc.unwrap_or((1.0, 0.0));
        compare::decode_rgb(img, s, o, unit);
    }
    let cmp = compare::compare_mask(&ia, &ib, 0.0, mask)
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let ssim = compare::ssim(&ia, &ib).ok();
    let mut wrote = None;
    if let Some(p) = picture {
        let full = heat_scale.unwrap_or(cmp.max_lsb.max(1.0));
        let pic = compare::picture(&ia, &ib, full, gain).unwrap();
        pic.save(p, 8)
            .map_err(|e| Failure::runtime(format!("error: {e}")))?;
        wrote = Some((p, full));
    }
    // The thresholds: by default, any difference in the compared channels fails.
    let max_allowed = c
        .max_lsb
        .unwrap_or(if c.rms.is_some() { f64::INFINITY } else { 0.0 });
    // The LSB figures carry the f64 rounding of (a − b)·255 (3 codes read 3.0000000000000036).
    const SLACK: f64 = 1e-9;
    let mut failed = Vec::new();
    if !(cmp.max_lsb <= max_allowed + SLACK) {
        failed.push(format!("max {:.6} LSB > {max_allowed}", cmp.max_lsb));
    }
    if let Some(r) = c.rms
        && !(cmp.rms_lsb <= r + SLACK)
    {
        failed.push(format!("RMS {:.6} LSB > {r}", cmp.rms_lsb));
    }
    if json {
        let mut v = serde_json::to_value(&cmp).unwrap();
        v["ssim"] = json!(ssim);
        v["lsb"] = json!(unit / 255.0);
        v["pass"] = json!(failed.is_empty());
        v["picture"] = json!(wrote.map(|(p, _)| p));
        println!("{}", serde_json::to_string_pretty(&v).unwrap());
    } else {
        println!(
            "{}×{} ({}): max {:.3} LSB, RMS {:.4} LSB, PSNR {:.2} dB, SSIM {}, {} differing pixels",
            cmp.width,
            cmp.height,
            cmp.channels,
            cmp.max_lsb,
            cmp.rms_lsb,
            cmp.psnr_db,
            ssim.map_or("n/a".into(), |s| format!("{s:.5}")),
            cmp.differing_pixels
        );
        let names = ["R", "G", "B", "A"];
        let per: Vec<String> = (0..4)
            .map(|k| {
                format!(
                    "{} max {:.3} RMS {:.4}",
                    names[k], cmp.per_channel[k].max_lsb, cmp.per_channel[k].rms_lsb
                )
            })
            .collect();
        println!("per channel: {}", per.join(" · "));
        if unit != 1.0 {
            println!(
                "1 LSB = {} in value (one 8-bit code at scale {unit})",
                unit / 255.0
            );
        }
        if let Some(f) = &cmp.first_difference {
            println!(
                "first difference at ({}, {}): {:?} vs {:?}",
                f.x, f.y, f.a, f.b
            );
        }
        if let Some((p, full)) = wrote {
            println!(
                "wrote {} (A | B | heat map: black 0 to yellow at {full} LSB and above, colour bar below it)",
                p.display()
            );
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        let mut f = Failure::runtime(format!(
            "compare: {} and {} differ: {}",
            a.display(),
            b.display(),
            failed.join(", ")
        ));
        f.json_done = json; // the report above says `"pass": false`
        Err(f)
    }
}

fn reference_cmd(
    scene: Option<&Path>,
    out: &Path,
    photons: usize,
    range: f64,
    json: bool,
) -> Result<(), Failure> {
    ImageFormat::of_still(out).map_err(|why| Failure::usage(format!("error: --out: {why}")))?;
    let s = match scene {
        Some(p) => Scene::load(p).map_err(|e| Failure::usage(format!("error: {e}")))?,
        None => Scene::default_pool(),
    };
    if photons == 0 || photons > 64 {
        return Err(Failure::usage(format!(
            "error: --photons must be in 1..=64, got {photons}"
        )));
    }
    if !(range > 0.0 && range.is_finite()) {
        return Err(Failure::usage(format!(
            "error: --range must be positive, got {range}"
        )));
    }
    let start = std::time::Instant::now();
    // One field per colour channel, each traced with its own index of refraction (the three are
    // one field without dispersion, traced once).
    let fields = crate::reference::reference_rgb(&s, photons)
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let seconds = start.elapsed().as_secs_f64();
    let n = fields[0].n as u32;
    let is_exr = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    let scale = if is_exr { 1.0 } else { range };
    let mut img = HostImage::new(n, n);
    for (k, p) in img.data.iter_mut().enumerate() {
        let [r, g, b] = [0, 1, 2].map(|c| fields[c].data[k] / scale);
        *p = [r, g, b, 1.0];
    }
    img.save(out, 16)
        .map_err(|e| Failure::runtime(format!("error: {e}")))?;
    let means = fields.each_ref().map(|f| f.mean());
    let maxes = fields.each_ref().map(|f| f.max());
    let dispersed = s.effects.dispersion
        && (means[0] != means[2] || maxes[0] != maxes[2] || means[0] != means[1]);
    if json {
        let v = json!({"ok": true, "path": out, "width": n, "height": n, "encoding": {"scale": scale, "bias": 0.0},
                       "mean": means[1], "max": maxes.iter().cloned().fold(0.0, f64::max),
                       "channels": {"mean": means, "max": maxes}, "seconds": seconds});
        println!("{}", serde_json::to_string_pretty(&v).unwrap());
    } else if dispersed {
        println!(
            "wrote {} ({n}×{n}; E = {scale}·stored, one ior per channel); mean E R {:.6} G {:.6} B {:.6}, max E R {:.4} G {:.4} B {:.4}, {seconds:.2} s",
            out.display(),
            means[0],
            means[1],
            means[2],
            maxes[0],
            maxes[1],
            maxes[2]
        );
    } else {
        println!(
            "wrote {} ({n}×{n}; E = {scale}·stored); mean E {:.6}, max E {:.4}, {seconds:.2} s",
            out.display(),
            means[0],
            maxes[0]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_values_parse_through_the_language() {
        assert_eq!(
            lang::parse_override("size=128").unwrap(),
            ("size".into(), ParamValue::Num(128.0))
        );
        let (_, v) = lang::parse_override("waves=[[0.1, 1, 2, 0], [0.2, 3, 4, 5]]").unwrap();
        assert!(matches!(v, ParamValue::List(ref l) if l.len() == 2));
        for bad in ["size", "size=abc", "size=[1,2", "a-b=1"] {
            assert!(lang::parse_override(bad).is_err(), "{bad}");
        }
    }
}
