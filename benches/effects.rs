//! What each effect costs per frame of `programs/caustics.pipe` (issue 8; docs/effects.md):
//! no effects, each effect alone, all of them, dispersion; a calm against a stormy surface; the
//! first frame of an animation (Stage 0 built) against later ones (Stage 0 reused).
//!
//!     cargo bench --no-default-features --bench effects
//!
//! 64² cells, gl8, the built-in pool unless named. "Later frame" benchmarks run the program on a
//! machine that has already run it once, as every frame after the first of an animation does;
//! the time is `Machine::run` only (compiling the program for a frame is not included).

use criterion::{Criterion, criterion_group, criterion_main};
use fixedpipe::cli::scene_params;
use fixedpipe::lang::{CompileOptions, ParamValue, compile_file, params_of};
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
    let path = root().join("programs/caustics.pipe");
    let p = Profile::parse(PROFILE).unwrap();
    let source = std::fs::read_to_string(&path).unwrap();
    let base = CompileOptions {
        limits: p.limits,
        ..Default::default()
    };
    let declared: Vec<String> = params_of(&source, &path, &base)
        .unwrap()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    let overrides: Vec<(String, ParamValue)> = scene_params(s)
        .into_iter()
        .filter(|(n, _)| declared.contains(n))
        .collect();
    let opts = CompileOptions {
        overrides,
        limits: p.limits,
        ..Default::default()
    };
    compile_file(&path, &opts).unwrap_or_else(|d| panic!("{d}"))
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

/// Later frames: the machine has run the program once (Stage 0 is cached).
fn later(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    s: &Scene,
) {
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

fn effects(c: &mut Criterion) {
    let mut g = c.benchmark_group("effects_frame");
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
    let mut g = c.benchmark_group("surface_frame");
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
    let mut g = c.benchmark_group("animation_frame");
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

criterion_group!(benches, effects);
criterion_main!(benches);
