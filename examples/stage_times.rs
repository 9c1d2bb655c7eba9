//! Where an animation frame of `programs/caustics.pipe` goes, stage by stage, as the
//! `caustics/<profile>/<size>` bench runs it (the program compiled once, frame 1 unmeasured,
//! `t` advanced 1/24 s a frame, no file written): the medians over the frames of the
//! machine's per-instruction timings summed per stage, and of the whole frame's wall time.
//! An ad-hoc breakdown for docs/performance.md, not a criterion figure.
//!
//!     cargo run --release --example stage_times -- 256 gl8 40

use fixedpipe::lang::{CompileOptions, ParamValue, compile_file};
use fixedpipe::precision::Profile;
use fixedpipe::vm::run::AnyMachine;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    fixedpipe::keep_freed_memory();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: usize, default: &str| args.get(k).cloned().unwrap_or(default.into());
    let size: f64 = arg(0, "256").parse()?;
    let profile = Profile::parse(&arg(1, "gl8"))?;
    let frames: usize = arg(2, "30").parse()?;
    if frames == 0 {
        return Err("at least one frame".into());
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let opts = CompileOptions {
        overrides: vec![("size".into(), ParamValue::Num(size))],
        limits: profile.limits,
        ..Default::default()
    };
    let program = compile_file(&path, &opts).map_err(|e| format!("{e:?}"))?;
    let mut m = AnyMachine::new(&profile);
    m.set_write_files(false);
    m.run(&program)?; // frame 1: Stage 0's tables and textures
    let (mut wall, mut stages) = (Vec::new(), BTreeMap::<String, Vec<f64>>::new());
    for k in 1..=frames {
        m.begin_frame();
        m.set_input("t", k as f64 / 24.0);
        let start = Instant::now();
        m.run(&program)?;
        wall.push(start.elapsed().as_secs_f64() * 1e3);
        let mut frame = BTreeMap::<String, f64>::new();
        for t in m.timings() {
            let stage = t.stage.clone().unwrap_or_else(|| "(no stage)".into());
            *frame.entry(stage).or_default() += t.seconds * 1e3;
        }
        for (stage, ms) in frame {
            stages.entry(stage).or_default().push(ms);
        }
    }
    let mut rows: Vec<(f64, String)> = stages.into_iter().map(|(s, v)| (median(v), s)).collect();
    rows.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("{:8.2} ms  frame (wall)", median(wall));
    for (ms, stage) in rows {
        println!("{ms:8.2} ms  {stage}");
    }
    Ok(())
}
