//! `fixedpipe run` (and `crosscheck`): compiling per frame, redirecting saves, the machine
//! for the chosen backend, the frame loop with its `--json` stream, and the streamed GIF.

use super::*;

/// Every `save` of the program writes into `dir`, keeping its file name.
pub(super) fn save_into(prog: &mut Program, dir: &Path) {
    for li in prog.instrs.iter_mut() {
        if let Instr::Save { path, .. } = &mut li.instr {
            *path = dir.join(path.file_name().unwrap_or_default());
        }
    }
}

/// Redirects the program's last `save` to `out`.
pub(super) fn redirect_output(prog: &mut Program, out: &Path) -> Result<(), Failure> {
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

pub(super) fn numbered(path: &Path, frame: u32) -> PathBuf {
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
pub(super) fn use_gpu_backend(b: GpuBackendArg) -> Result<(), Failure> {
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
pub(super) fn use_gpu_backend(_: GpuBackendArg) -> Result<(), Failure> {
    Ok(())
}

/// The GPU adapter of a wgpu run, for `run --json`; null for the CPU backend.
pub(super) fn gpu_json(backend: Backend) -> serde_json::Value {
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
pub(super) fn new_machine(profile: &Profile, backend: Backend) -> Result<AnyMachine, Failure> {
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
pub(super) fn crosscheck_cmd(args: &ProgramArgs, json: bool) -> Result<(), Failure> {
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
pub(super) fn crosscheck_cmd(_: &ProgramArgs, _: bool) -> Result<(), Failure> {
    Err(Failure::usage(
        "error: this fixedpipe was built without the `gpu` feature; rebuild with default features",
    ))
}

/// What `run` was asked for, besides the program.
#[derive(Clone, Copy)]
pub(super) struct RunOptions<'a> {
    pub(super) out: Option<&'a Path>,
    pub(super) out_dir: Option<&'a Path>,
    pub(super) frames: u32,
    pub(super) fps: Option<f64>,
    pub(super) explain: Option<ExplainLevel>,
    pub(super) reports: bool,
    pub(super) json: bool,
    pub(super) backend: Backend,
}

pub(super) fn run_cmd(args: &ProgramArgs, opts: &RunOptions) -> Result<(), Failure> {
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
pub(super) fn run_frames(
    args: &ProgramArgs,
    opts: &RunOptions,
    json_frames: &mut u32,
) -> Result<(), Failure> {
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
            // It holds images of its own (an integer profile's in f64: four times the bytes),
            // so it runs within half the memory budget; a program it does not fit is explained
            // without the counts, and says so.
            let c = counter.get_or_insert_with(|| {
                let mut p = profile.clone();
                p.limits.max_bytes = (p.limits.memory_budget() / 2).max(1);
                let mut c = AnyMachine::counting_clamps(&p);
                c.set_write_files(false);
                c
            });
            let fits = if reuse { Ok(()) } else { c.preflight(prog) };
            match fits {
                Ok(()) => {
                    c.begin_frame();
                    if reuse {
                        c.set_input("t", t);
                    }
                    c.run(prog).map_err(|e| {
                        Failure::of_run(e, 1, " (in the run that counts clamped values)")
                    })?;
                    let how = match profile.arithmetic() {
                        crate::precision::Arithmetic::Integer => {
                            format!("in an f64 emulation of {}", profile.name)
                        }
                        _ => format!("in a second run of {}", profile.name),
                    };
                    crate::vm::explain::add_clamps(s, c.clamps(), &how);
                }
                Err(e) => {
                    s.clamps_not_counted = Some(format!(
                        "the run that counts them does not fit half the memory budget: {}",
                        e.message
                    ))
                }
            }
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

pub(super) fn frame_json(m: &AnyMachine, detail: bool) -> serde_json::Value {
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
pub(super) struct GifWriter {
    encoder: image::codecs::gif::GifEncoder<Tracked>,
    /// The temporary, for the final fsync (the encoder owns the writing handle).
    file: std::fs::File,
    error: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>,
    staged: Staged,
    delay: image::Delay,
}

/// A buffered file that keeps its first write error: the GIF encoder writes its trailer and
/// the buffer flushes on drop, where errors (a full disk) are otherwise lost.
pub(super) struct Tracked {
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
