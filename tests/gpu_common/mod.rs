//! The adapter probe of the GPU test files (tests/gpu_ops.rs, tests/gpu_programs.rs).
//!
//! Without a usable adapter a GPU test returns early — libtest then counts it as passed, since
//! a test cannot mark itself ignored at run time — after printing one line per test,
//! `SKIPPED <binary>::<test>: <reason>`, straight to stderr, past the harness's capture, so that
//! the skip shows in `cargo test` output. `FIXEDPIPE_REQUIRE_GPU=1` turns a missing adapter into
//! a failure instead (CI sets it).

use fixedpipe::backend::wgpu::WgpuExecutor;
use std::collections::HashSet;
use std::io::Write;
use std::sync::{Mutex, OnceLock};

/// True when a GPU adapter and device exist. Otherwise prints the skip line (once per test, also
/// when a property test's body calls this for every case) and returns false — or panics when
/// `FIXEDPIPE_REQUIRE_GPU=1`. `binary` names the test file.
pub fn have_gpu(binary: &str) -> bool {
    static PROBE: OnceLock<Result<String, String>> = OnceLock::new();
    let probe = PROBE.get_or_init(|| {
        WgpuExecutor::new()
            .map(|e| e.adapter_info())
            .map_err(|e| e.to_string())
    });
    let Err(e) = probe else {
        return true;
    };
    if std::env::var("FIXEDPIPE_REQUIRE_GPU").as_deref() == Ok("1") {
        panic!("FIXEDPIPE_REQUIRE_GPU=1 but no usable GPU adapter: {e}");
    }
    static SAID: Mutex<Option<HashSet<String>>> = Mutex::new(None);
    let test = std::thread::current()
        .name()
        .unwrap_or("a GPU test")
        .to_string();
    let mut said = SAID.lock().unwrap_or_else(|p| p.into_inner());
    let said = said.get_or_insert_with(HashSet::new);
    if said.is_empty() {
        let _ = writeln!(
            std::io::stderr(),
            "{binary}: no usable GPU adapter, the GPU tests are skipped (FIXEDPIPE_REQUIRE_GPU=1 makes them fail): {e}"
        );
    }
    if said.insert(test.clone()) {
        // The reason without the install hint, which the line above gave once.
        let reason = e.split("; install").next().unwrap_or(e);
        let _ = writeln!(std::io::stderr(), "SKIPPED {binary}::{test}: {reason}");
    }
    false
}
