//! What each effect costs per frame of `programs/caustics.pipe` (docs/effects.md):
//! no effects, each effect alone, all of them, dispersion; a calm against a stormy surface; the
//! first frame of an animation (Stage 0 built) against later ones (Stage 0 reused).
//!
//!     cargo bench --no-default-features --bench effects                     # CPU time
//!     FIXEDPIPE_BENCH_CLOCK=wall cargo bench --no-default-features --bench effects   # wall time
//!
//! The default clock is the process's CPU time (all threads, `CLOCK_PROCESS_CPUTIME_ID`): on a
//! machine shared with other jobs it counts the work a frame does rather than the time it waited
//! for a core. Group names carry the clock (`cpu/…`, `wall/…`).
//!
//! 64² cells, gl8, the built-in pool unless named. "Later frame" benchmarks run the program on a
//! machine that has already run it once, as every frame after the first of an animation does;
//! the time is `Machine::run` only (compiling the program for a frame is not included).

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkGroup, Criterion, Throughput};
use fixedpipe::lang::compile_for_scene;
use fixedpipe::precision::Profile;
use fixedpipe::scene::Scene;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::AnyMachine;
use std::path::{Path, PathBuf};
use std::time::Duration;

const SIZE: usize = 64;
const PROFILE: &str = "gl8";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn program(s: &Scene) -> Program {
    let p = Profile::parse(PROFILE).unwrap();
    compile_for_scene(&root().join("programs/caustics.pipe"), s, p.limits, &[])
        .unwrap_or_else(|d| panic!("{d}"))
}

fn machine() -> AnyMachine {
    let mut m = AnyMachine::new(&Profile::parse(PROFILE).unwrap());
    m.set_write_files(false);
    m
}

/// The built-in pool at SIZE² with every effect off, then `f` applied.
fn pool(f: impl FnOnce(&mut Scene)) -> Scene {
    let mut s = Scene::default_pool();
    s.grid.size = SIZE;
    s.effects.fresnel = false;
    s.effects.extinction = 0.0;
    s.effects.diffusion = 0.0;
    s.effects.dispersion = false;
    f(&mut s);
    s
}

fn scene_file(name: &str, f: impl FnOnce(&mut Scene)) -> Scene {
    let mut s = Scene::load(Path::new(&root()).join("programs/scenes").join(name)).unwrap();
    s.grid.size = SIZE;
    f(&mut s);
    s
}

/// Process CPU time in nanoseconds, all threads together.
#[cfg(unix)]
fn cpu_ns() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_PROCESS_CPUTIME_ID) failed");
    ts.tv_sec as f64 * 1e9 + ts.tv_nsec as f64
}

/// Criterion measurement: process CPU time.
#[cfg(unix)]
struct CpuTime;

/// Formats nanoseconds as ns, µs, ms or s.
struct Nanos;

impl ValueFormatter for Nanos {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (d, unit) = match typical {
            t if t < 1e3 => (1.0, "ns"),
            t if t < 1e6 => (1e3, "µs"),
            t if t < 1e9 => (1e6, "ms"),
            _ => (1e9, "s"),
        };
        values.iter_mut().for_each(|v| *v /= d);
        unit
    }
    fn scale_throughputs(&self, typical: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        self.scale_values(typical, values)
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

#[cfg(unix)]
impl Measurement for CpuTime {
    type Intermediate = f64;
    type Value = f64;
    fn start(&self) -> f64 {
        cpu_ns()
    }
    fn end(&self, start: f64) -> f64 {
        cpu_ns() - start
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &Nanos
    }
}

/// Later frames: the machine has run the program once (Stage 0 is cached).
fn later<M: Measurement>(c: &mut BenchmarkGroup<'_, M>, name: &str, s: &Scene) {
    let prog = program(s);
    let mut m = machine();
    m.run(&prog).unwrap();
    c.bench_function(name, |b| {
        b.iter(|| {
            m.begin_frame();
            m.run(&prog).unwrap();
        })
    });
}

fn effects<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("{clock}/effects_frame"));
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1));
    // κ = 1.5 and β = 0.01 are murky.toml's values; the indices are dispersion.toml's.
    let disperse = |s: &mut Scene| {
        s.effects.dispersion = true;
        (s.water.ior_r, s.water.ior_g, s.water.ior_b) = (1.331, 1.336, 1.343);
    };
    let all = |s: &mut Scene| {
        s.effects.fresnel = true;
        s.effects.extinction = 1.5;
        s.effects.diffusion = 0.01;
    };
    later(&mut g, "none", &pool(|_| {}));
    later(&mut g, "fresnel", &pool(|s| s.effects.fresnel = true));
    later(&mut g, "extinction", &pool(|s| s.effects.extinction = 1.5));
    later(&mut g, "diffusion", &pool(|s| s.effects.diffusion = 0.01));
    later(&mut g, "dispersion", &pool(disperse));
    later(&mut g, "all_grey", &pool(all));
    later(
        &mut g,
        "all_dispersion",
        &pool(|s| {
            all(s);
            disperse(s);
        }),
    );
    g.finish();

    // Calm and stormy surfaces over the same 0.05-deep pool (storm.toml's own depth puts its
    // window past the instruction limit at this grid), Fresnel on as in the scene files.
    let mut g = c.benchmark_group(format!("{clock}/surface_frame"));
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1));
    later(
        &mut g,
        "calm",
        &scene_file("calm.toml", |s| s.water.depth = 0.05),
    );
    later(
        &mut g,
        "storm",
        &scene_file("storm.toml", |s| s.water.depth = 0.05),
    );
    g.finish();

    // First frame (a fresh machine builds every Stage 0 table, kernel and texture) against a
    // later one (all reused), on the default pool with Fresnel, and with dispersion.
    let mut g = c.benchmark_group(format!("{clock}/animation_frame"));
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1));
    for (name, s) in [
        ("pool", pool(|s| s.effects.fresnel = true)),
        (
            "dispersion",
            pool(|s| {
                s.effects.fresnel = true;
                disperse(s);
            }),
        ),
    ] {
        let prog = program(&s);
        g.bench_function(format!("{name}/first"), |b| {
            b.iter(|| {
                let mut m = machine();
                m.run(&prog).unwrap();
                m
            })
        });
        later(&mut g, &format!("{name}/later"), &s);
    }
    g.finish();
}

fn main() {
    fixedpipe::keep_freed_memory();
    let wall = std::env::var("FIXEDPIPE_BENCH_CLOCK").is_ok_and(|v| v == "wall");
    #[cfg(unix)]
    if !wall {
        let mut c = Criterion::default()
            .with_measurement(CpuTime)
            .configure_from_args();
        effects(&mut c, "cpu");
        c.final_summary();
        return;
    }
    let _ = wall;
    let mut c = Criterion::default()
        .with_measurement(WallTime)
        .configure_from_args();
    effects(&mut c, "wall");
    c.final_summary();
}
