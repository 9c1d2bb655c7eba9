//! The `fixedpipe` command line. Exit codes: 0 ok, 1 run-time error, 2 usage or program error.
//!
//! This file holds the arguments (clap), [`Failure`] and its `--json` shape, the dispatch, and
//! compiling a program with its overrides and inputs; each command with a body of its own is a
//! submodule: `run_cmd` (`run`, `crosscheck`: frames, saves, the `--json` stream, the GIF),
//! `study_cmd`, `compare_cmd`, `reference_cmd`.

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

mod compare_cmd;
mod reference_cmd;
mod run_cmd;
mod study_cmd;

use compare_cmd::*;
use reference_cmd::*;
use run_cmd::*;
pub use study_cmd::split_profiles;
use study_cmd::*;

#[cfg(test)]
mod tests;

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
        /// bar's right end). Default: 16, the same for every picture.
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
