//! Time per frame of `programs/caustics.pipe` on the built-in pool (issue 4), per profile and
//! grid size. Stage 0 (tables, textures) is built in the first, unmeasured frame and reused by
//! every measured frame, as in an animation.
//!
//!     cargo bench --bench caustics

use criterion::{Criterion, criterion_group, criterion_main};
use fixedpipe::lang::{CompileOptions, ParamValue, compile_file};
use fixedpipe::precision::Profile;
use fixedpipe::vm::run::AnyMachine;
use std::path::Path;
use std::time::Duration;

fn frames(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let mut group = c.benchmark_group("caustics_frame");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .warm_up_time(Duration::from_secs(1));
    for size in [128u32, 256] {
        for profile in ["gl8", "ideal"] {
            let p = Profile::parse(profile).unwrap();
            let opts = CompileOptions {
                overrides: vec![("size".into(), ParamValue::Num(size as f64))],
                limits: p.limits,
                ..Default::default()
            };
            let prog = compile_file(&path, &opts).unwrap();
            let mut m = AnyMachine::new(&p);
            m.set_write_files(false);
            m.run(&prog).unwrap(); // frame 1: builds Stage 0
            group.bench_function(format!("{profile}/{size}"), |b| {
                b.iter(|| {
                    m.begin_frame();
                    m.run(&prog).unwrap();
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, frames);
criterion_main!(benches);
