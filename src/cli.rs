//! The `fixedpipe` command line. Exit codes: 0 ok, 1 run-time error, 2 usage or program error.

use crate::compare;
use crate::image::HostImage;
use crate::lang::{self, CompileOptions, ParamValue};
// Compiling a program for a scene lives in `lang`; the names stay public here too.
pub use crate::lang::{compile_for_scene, scene_params};
use crate::precision::{PRESETS, Profile};
use crate::scene::Scene;
use crate::vm::instr::{Instr, Program};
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
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a program and write the images it saves.
    Run {
        #[command(flatten)]
        args: ProgramArgs,
        /// Where the program's last `save` writes (PNG; `.exr` for float data; `.gif` with --frames).
        #[arg(long, short = 'o')]
        out: Option<PathBuf>,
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
    /// Compare two images: max/RMS error in 8-bit LSBs, PSNR, differing pixels.
    Compare {
        a: PathBuf,
        b: PathBuf,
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
}

impl Failure {
    fn usage(m: impl Into<String>) -> Self {
        Failure {
            code: 2,
            message: m.into(),
        }
    }
    fn runtime(m: impl Into<String>) -> Self {
        Failure {
            code: 1,
            message: m.into(),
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
    match dispatch(cli.command) {
        Ok(()) => 0,
        Err(f) => {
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
                println!(
                    "{}",
                    json!({"ok": true, "program": args.program, "instructions": prog.instrs.len(), "precision": profile.name})
                );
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
            picture,
            heat_scale,
            gain,
            json,
        } => compare_cmd(&a, &b, picture.as_deref(), heat_scale, gain, json),
        Command::Run {
            args,
            out,
            backend,
            gpu_backend,
            frames,
            fps,
            explain,
            threads,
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
            run_cmd(&args, out.as_deref(), frames, fps, explain, json, backend)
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
    std::fs::read_to_string(p)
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
    let source = std::fs::read_to_string(&args.program).map_err(|e| {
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
    for s in &args.set {
        overrides.push(lang::parse_override(s).map_err(|e| Failure::usage(format!("error: {e}")))?);
    }
    overrides.extend(extra);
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
    let prog =
        lang::compile(&source, &args.program, &opts).map_err(|d| Failure::usage(d.to_string()))?;
    Ok((prog, profile))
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

fn run_cmd(
    args: &ProgramArgs,
    out: Option<&Path>,
    frames: u32,
    fps: Option<f64>,
    explain: Option<ExplainLevel>,
    json: bool,
    backend: Backend,
) -> Result<(), Failure> {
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
    let gif = out.is_some_and(|o| o.extension().is_some_and(|e| e.eq_ignore_ascii_case("gif")));
    if gif && frames < 2 {
        return Err(Failure::usage(
            "error: a .gif output needs --frames N with N ≥ 2",
        ));
    }
    let tmpdir =
        gif.then(|| std::env::temp_dir().join(format!("fixedpipe-gif-{}", std::process::id())));
    if let Some(d) = &tmpdir {
        std::fs::create_dir_all(d).map_err(|e| Failure::runtime(format!("error: {e}")))?;
    }
    let progress = (frames > 1 && std::io::stderr().is_terminal()).then(|| {
        let pb = indicatif::ProgressBar::new(frames as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {eta}").unwrap(),
        );
        pb
    });
    let mut machine: Option<AnyMachine> = None;
    let mut frame_reports = Vec::new();
    let mut gif_frames = Vec::new();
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
        if let Some(o) = out {
            let path = match (&tmpdir, frames > 1) {
                (Some(d), _) => d.join(format!("frame_{f:04}.png")),
                (None, true) => numbered(o, f),
                (None, false) => o.to_path_buf(),
            };
            redirect_output(prog, &path)?;
        } else if frames > 1 {
            for li in prog.instrs.iter_mut() {
                if let Instr::Save { path, .. } = &mut li.instr {
                    *path = numbered(path, f);
                }
            }
        }
        if machine.is_none() {
            let mut m = new_machine(profile, backend)?;
            m.set_explain(explain.is_some());
            machine = Some(m);
        }
        let m = machine.as_mut().unwrap();
        m.begin_frame();
        if reuse {
            m.set_input("t", t);
        }
        m.run(prog).map_err(|e| Failure::runtime(e.to_string()))?;
        if tmpdir.is_some() {
            if let Some(s) = m.saved().last() {
                gif_frames.push(s.path.clone());
            }
        }
        let summary = explain.map(|_| crate::vm::explain::summarize(prog, m.explain()));
        let mut report = frame_json(m);
        if let Some(s) = &summary {
            report["explain_summary"] = serde_json::to_value(s).unwrap();
        }
        frame_reports.push(report);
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
    if let (Some(dir), Some(o)) = (&tmpdir, out) {
        let r = write_gif(&gif_frames, o, fps);
        let _ = std::fs::remove_dir_all(dir);
        r?;
    }
    let m = machine.unwrap();
    if json {
        let v = json!({
            "program": args.program,
            "precision": m.profile().name,
            "arithmetic": m.arithmetic(),
            "backend": match backend { Backend::Cpu => "cpu", Backend::Wgpu => "wgpu" },
            "gpu": gpu_json(backend),
            "frames": frame_reports,
            "gif": if gif { json!(out) } else { json!(null) },
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap());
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
        for (k, v) in m.reports() {
            println!("{k} = {v}");
        }
        for t in m.tables() {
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

fn frame_json(m: &AnyMachine) -> serde_json::Value {
    json!({
        "saved": m.saved().iter().map(|s| json!({
            "image": s.image, "path": s.path, "width": s.width, "height": s.height, "bits": s.bits,
            "encoding": {"scale": s.scale, "bias": s.bias},
        })).collect::<Vec<_>>(),
        "reports": m.reports().iter().map(|(k, v)| json!({"name": k, "value": v})).collect::<Vec<_>>(),
        "tables": m.tables(),
        "stats": m.stats(),
        "timings": m.timings(),
        "explain": m.explain(),
    })
}

fn write_gif(frames: &[PathBuf], out: &Path, fps: f64) -> Result<(), Failure> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let err = |e: String| Failure::runtime(format!("error: writing {}: {e}", out.display()));
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        out.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> Result<(), String> {
        let file = std::fs::File::create(&tmp).map_err(|e| e.to_string())?;
        let mut enc = GifEncoder::new(file);
        enc.set_repeat(Repeat::Infinite)
            .map_err(|e| e.to_string())?;
        let delay = image::Delay::from_numer_denom_ms((1000.0 / fps).round() as u32, 1);
        for f in frames {
            let img = image::open(f).map_err(|e| e.to_string())?.to_rgba8();
            enc.encode_frame(image::Frame::from_parts(img, 0, 0, delay))
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, out).map_err(|e| err(e.to_string())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(err(e))
        }
    }
}

fn load_any(p: &Path) -> Result<HostImage, Failure> {
    HostImage::load(p).map_err(|e| Failure::usage(format!("error: {e}")))
}

fn compare_cmd(
    a: &Path,
    b: &Path,
    picture: Option<&Path>,
    heat_scale: Option<f64>,
    gain: f64,
    json: bool,
) -> Result<(), Failure> {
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
    let (ia, ib) = (load_any(a)?, load_any(b)?);
    let c = compare::compare(&ia, &ib, 0.0).map_err(|e| Failure::usage(format!("error: {e}")))?;
    let mut wrote = None;
    if let Some(p) = picture {
        let full = heat_scale.unwrap_or(c.max_lsb.max(1.0));
        let pic = compare::picture(&ia, &ib, full, gain).unwrap();
        pic.save(p, 8)
            .map_err(|e| Failure::runtime(format!("error: {e}")))?;
        wrote = Some((p, full));
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&c).unwrap());
    } else {
        println!(
            "{}×{}: max {:.3} LSB, RMS {:.4} LSB, PSNR {:.2} dB, {} differing pixels",
            c.width, c.height, c.max_lsb, c.rms_lsb, c.psnr_db, c.differing_pixels
        );
        if let Some(f) = &c.first_difference {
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
    Ok(())
}

fn reference_cmd(
    scene: Option<&Path>,
    out: &Path,
    photons: usize,
    range: f64,
    json: bool,
) -> Result<(), Failure> {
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
    let field = crate::reference::reference(&s, photons)
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let seconds = start.elapsed().as_secs_f64();
    let n = field.n as u32;
    let is_exr = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    let scale = if is_exr { 1.0 } else { range };
    let mut img = HostImage::new(n, n);
    for (p, &e) in img.data.iter_mut().zip(&field.data) {
        let v = e / scale;
        *p = [v, v, v, 1.0];
    }
    img.save(out, 16)
        .map_err(|e| Failure::runtime(format!("error: {e}")))?;
    if json {
        println!(
            "{}",
            json!({"path": out, "width": n, "height": n, "encoding": {"scale": scale, "bias": 0.0},
                   "mean": field.mean(), "max": field.max(), "seconds": seconds})
        );
    } else {
        println!(
            "wrote {} ({n}×{n}; E = {scale}·stored); mean E {:.6}, max E {:.4}, {seconds:.2} s",
            out.display(),
            field.mean(),
            field.max()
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
