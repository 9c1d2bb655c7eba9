//! Every shipped program cross-checks on the GPU with 0 LSB difference in gl8, and
//! `caustics.pipe` is timed per frame at 256² and 512² on both backends.
//!
//! Without a GPU adapter each test prints `SKIPPED gpu_programs::<test>: <reason>` and returns,
//! unless FIXEDPIPE_REQUIRE_GPU=1 (tests/gpu_common/mod.rs).

#![cfg(feature = "gpu")]

use fixedpipe::backend::wgpu::WgpuExecutor;
use fixedpipe::crosscheck::{CrossReport, crosscheck};
use fixedpipe::lang::{CompileOptions, compile_file, parse_override};
use fixedpipe::precision::Profile;
use std::io::Write;
use std::path::{Path, PathBuf};

mod gpu_common;

fn have_gpu() -> bool {
    gpu_common::have_gpu("gpu_programs")
}

fn programs() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pipe"))
        .collect();
    v.sort();
    v
}

fn cross(path: &Path, profile: &str, overrides: &[&str]) -> CrossReport {
    let opts = CompileOptions {
        overrides: overrides
            .iter()
            .map(|o| parse_override(o).unwrap())
            .collect(),
        ..CompileOptions::default()
    };
    let program = compile_file(path, &opts).unwrap_or_else(|d| panic!("{}: {d:?}", path.display()));
    let r = crosscheck(&Profile::parse(profile).unwrap(), &program).unwrap();
    assert!(
        r.cpu_error.is_none(),
        "{}: CPU error {:?}",
        path.display(),
        r.cpu_error
    );
    r
}

#[test]
fn every_shipped_program_cross_checks_with_0_lsb_in_gl8() {
    if !have_gpu() {
        return;
    }
    let all = programs();
    assert!(
        all.iter().any(|p| p.ends_with("caustics.pipe")),
        "programs/caustics.pipe is missing"
    );
    for path in all {
        let r = cross(&path, "gl8", &[]);
        assert!(r.agree, "{}:\n{}", path.display(), r.summary());
        assert!(
            r.images.iter().all(|c| c.max_lsb == 0.0),
            "{}:\n{}",
            path.display(),
            r.summary()
        );
        let _ = writeln!(
            std::io::stderr(),
            "gpu_programs: {} gl8: 0 LSB over {} images; cpu {:.0} ms, gpu {:.0} ms",
            path.file_name().unwrap().to_string_lossy(),
            r.images.len(),
            r.cpu_seconds * 1e3,
            r.gpu_seconds * 1e3
        );
    }
}

/// Time per frame of caustics.pipe at 256² and 512² on both backends (printed; the crosscheck
/// must also agree). Minutes on lavapipe, so not in the default run:
/// `cargo test --release --test gpu_programs -- --ignored --nocapture`. The "GPU" of lavapipe
/// is the CPU.
#[test]
#[ignore = "minutes on a software GPU; run with --ignored for the docs/gpu.md figures"]
fn caustics_frame_times_at_256_and_512() {
    if !have_gpu() {
        return;
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let adapter = WgpuExecutor::new().unwrap().adapter_info();
    for size in [256, 512] {
        let r = cross(&path, "gl8", &[&format!("size={size}")]);
        assert!(r.agree, "caustics {size}²:\n{}", r.summary());
        let _ = writeln!(
            std::io::stderr(),
            "gpu_programs: caustics.pipe {size}² gl8, one frame: CPU {:.2} s, GPU {:.2} s ({adapter})",
            r.cpu_seconds,
            r.gpu_seconds
        );
    }
}
