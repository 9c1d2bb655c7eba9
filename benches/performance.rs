//! The measurements of docs/performance.md:
//!
//! * `ops/<profile>/<op>` — every op at 512² RGBA through the VM (one `draw`, `copy` or `accum`
//!   instruction of a compiled program; the setup runs once, unmeasured), in `gl8` and `f32`;
//! * `memcpy/…` — a plain memory copy of the same pixels, the roofline of a point op: the
//!   RGBA8 bytes (what the image is at 8 bits) and the VM's in-memory representation;
//! * `caustics/<profile>/<size>` — whole frames of `programs/caustics.pipe` (`gl8_two_samples`,
//!   `gl8_one_sample`, `gl8_no_split`, `gl8_no_flush`, `gl8_thesis`: gl8 with fewer surface
//!   samples, the 8-bit heights alone, the framebuffer gather, or all of these; Stage 0 built in
//!   an unmeasured first frame, as in an animation), and
//!   `caustics/handwritten_{gather,scatter}/<size>`,
//!   the same model written by hand without the VM (`fixedpipe::handwritten`).
//!
//!     cargo bench --bench performance                 # everything (long: 512² frames)
//!     cargo bench --bench performance -- ops/gl8      # a subset
//!     python3 benches/peers.py                        # OpenCV and Pillow on the same images

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use fixedpipe::handwritten::Baseline;
use fixedpipe::lang::{CompileOptions, ParamValue, compile, compile_file};
use fixedpipe::precision::Profile;
use fixedpipe::scene::Scene;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::AnyMachine;
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

/// Side of the op images.
const SIDE: u32 = 512;

/// Each op: its setup (after the images `src`, `fb` and `target fb` exist) and the measured
/// instruction. Kernels are box filters (the same kernels peers.py gives OpenCV and Pillow).
fn op_programs() -> Vec<(&'static str, String, &'static str)> {
    let box_kernel = |n: u32| {
        format!(
            "kernel k = kernel {n} {n} rgba {{ {} }}\nconvolution_filter convolution_2d k\n\
             convolution_border replicate_border\nenable convolution_2d",
            1.0 / (n * n) as f64
        )
    };
    vec![
        ("draw", String::new(), "draw src"),
        ("copy", String::new(), "copy 0 0 512 512"),
        (
            "scale_bias",
            "pixel_transfer scale 0.9 1.1 0.8 1 bias 0.05 -0.05 0.1 0".into(),
            "draw src",
        ),
        (
            "color_table",
            "table t = table 256 rgba { x * x, sqrt(x), 1 - x, x }\ncolor_table color_table t\n\
             enable color_table"
                .into(),
            "draw src",
        ),
        (
            "color_matrix",
            "color_matrix [0.299 0.587 0.114 0  0.5 -0.4 -0.1 0.5  -0.2 -0.3 0.5 0.5  0 0 0 1]"
                .into(),
            "draw src",
        ),
        ("conv3x3", box_kernel(3), "draw src"),
        ("conv7x7", box_kernel(7), "draw src"),
        ("conv15x15", box_kernel(15), "draw src"),
        (
            "separable15x15",
            format!(
                "separable s = separable 15 15 rgba row {{ {0} }} column {{ {0} }}\n\
                 convolution_filter separable_2d s\nconvolution_border replicate_border\n\
                 enable separable_2d",
                1.0 / 15.0
            ),
            "draw src",
        ),
        (
            "pixel_texture_2d",
            "texture tx = texture 2d 64 64 rgba { u, v, u * v, 1 }\n\
             pixel_texture tx replace linear clamp_to_edge\nenable pixel_texture"
                .into(),
            "draw src",
        ),
        (
            "blend",
            "blend_func src_alpha one_minus_src_alpha\nenable blend".into(),
            "draw src",
        ),
        // LOAD first so that every iteration accumulates onto the same buffer (ACCUM alone would
        // drift towards the clamp, and its time with it): the figure is LOAD + ACCUM.
        (
            "accum",
            "clear_accum 0 0 0 0".into(),
            "accum load 0.5\naccum accum 0.5",
        ),
    ]
}

/// Compiles an op program and splits it into setup and the measured instruction(s).
fn op_program(setup: &str, op: &str, limits: fixedpipe::precision::Limits) -> (Program, Program) {
    let text = format!(
        "image src = noise {SIDE} {SIDE} seed 1\nimage fb = noise {SIDE} {SIDE} seed 2\n\
         target fb\nraster_pos 0 0\n{setup}\nstage \"op\" {{\n{op}\n}}\n"
    );
    let opts = CompileOptions {
        limits,
        ..Default::default()
    };
    let p = compile(&text, Path::new("op.pipe"), &opts).expect("op program compiles");
    let (measured, setup): (Vec<_>, Vec<_>) = p
        .instrs
        .into_iter()
        .partition(|li| li.stage.as_deref() == Some("op"));
    (
        Program {
            instrs: setup,
            inputs: Vec::new(),
        },
        Program {
            instrs: measured,
            inputs: Vec::new(),
        },
    )
}

fn ops(c: &mut Criterion) {
    fixedpipe::keep_freed_memory();
    let mut group = c.benchmark_group("ops");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500));
    for profile in ["gl8", "f32"] {
        let p = Profile::parse(profile).unwrap();
        for (name, setup, op) in op_programs() {
            let (setup, measured) = op_program(&setup, op, p.limits);
            let mut m = AnyMachine::new(&p);
            m.set_write_files(false);
            m.run(&setup).unwrap();
            group.bench_function(BenchmarkId::new(profile, name), |b| {
                b.iter(|| m.run(&measured).unwrap())
            });
        }
    }
    group.finish();

    let mut group = c.benchmark_group("memcpy");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300));
    let px = (SIDE * SIDE) as usize;
    let src8 = vec![7u8; px * 4];
    let mut dst8 = vec![0u8; px * 4];
    group.bench_function("rgba8_512", |b| {
        b.iter(|| dst8.copy_from_slice(black_box(&src8)))
    });
    // The VM's pixels: 4 × u16 in the fixed-point profiles, 4 × f32 in f32.
    let src16 = vec![[7u16; 4]; px];
    let mut dst16 = vec![[0u16; 4]; px];
    group.bench_function("vm_lanes_512", |b| {
        b.iter(|| dst16.copy_from_slice(black_box(&src16)))
    });
    let src32 = vec![[7f32; 4]; px];
    let mut dst32 = vec![[0f32; 4]; px];
    group.bench_function("vm_lanes_f32_512", |b| {
        b.iter(|| dst32.copy_from_slice(black_box(&src32)))
    });
    group.finish();
}

fn caustics(c: &mut Criterion) {
    fixedpipe::keep_freed_memory();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let mut group = c.benchmark_group("caustics");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_millis(500));
    for size in [256u32, 512] {
        let mut scene = Scene::default_pool();
        scene.grid.size = size as usize;
        let mut base = Baseline::new(&scene);
        // The hand-written baselines animate too: each frame at the next `t`.
        group.bench_function(BenchmarkId::new("handwritten_gather", size), |b| {
            let mut t = 0.0;
            b.iter(|| {
                t += 1.0 / 24.0;
                let r = base.prepare(t);
                black_box(base.gather(r))
            })
        });
        group.bench_function(BenchmarkId::new("handwritten_scatter", size), |b| {
            let mut t = 0.0;
            b.iter(|| {
                t += 1.0 / 24.0;
                base.prepare(t);
                black_box(base.scatter())
            })
        });
        // The expansion of the program: once per animation (`t` is an input), but once per
        // frame for a program whose time is a param (params are compile-time values).
        group.bench_function(BenchmarkId::new("compile", size), |b| {
            let opts = CompileOptions {
                overrides: vec![
                    ("size".into(), ParamValue::Num(size as f64)),
                    ("t".into(), ParamValue::Num(0.25)),
                ],
                ..Default::default()
            };
            b.iter(|| black_box(compile_file(&path, &opts).unwrap()))
        });
        // The program as shipped (four surface samples a cell, the height split in two, the
        // gather summed in the accumulation buffer in groups of 8 offsets) in three profiles,
        // and in gl8 with each choice undone: `gl8_two_samples` and `gl8_one_sample` sample
        // each cell twice or once, `gl8_no_split` differences the 8-bit heights alone
        // (height_split = 0), `gl8_no_flush` sums the gather in the framebuffer
        // (flush_rows = 0), and `gl8_thesis` does all of these (the thesis's formulation, at the
        // measured ranges and the per-axis encodings). Their ratios are what each choice costs.
        let num = ParamValue::Num;
        let pair = |x: f64, y: f64| ParamValue::List(vec![num(x), num(y)]);
        let one = ParamValue::List(vec![pair(0.0, 0.0)]);
        let two = ParamValue::List(vec![pair(-0.25, -0.25), pair(0.25, 0.25)]);
        let two_samples = [("samples", two)];
        let one_sample = [("samples", one.clone())];
        let no_split = [("height_split", num(0.0))];
        let no_flush = [("flush_rows", num(0.0))];
        let thesis = [
            ("flush_rows", num(0.0)),
            ("samples", one),
            ("height_split", num(0.0)),
        ];
        let shipped: [(&str, ParamValue); 0] = [];
        let variants: [(&str, &str, &[(&str, ParamValue)]); 8] = [
            ("gl8", "gl8", &shipped),
            ("gl8_two_samples", "gl8", &two_samples),
            ("gl8_one_sample", "gl8", &one_sample),
            ("gl8_no_split", "gl8", &no_split),
            ("gl8_no_flush", "gl8", &no_flush),
            ("gl8_thesis", "gl8", &thesis),
            ("gl12", "gl12", &shipped),
            ("f32", "f32", &shipped),
        ];
        for (name, profile, extra) in variants {
            // Set up on first use, so that a filter that skips this bench skips its first
            // frame too (criterion calls the closure only for selected benches).
            let mut ready: Option<(Program, AnyMachine)> = None;
            group.bench_function(BenchmarkId::new(name, size), |b| {
                let (prog, m) = ready.get_or_insert_with(|| {
                    let p = Profile::parse(profile).unwrap();
                    let mut overrides = vec![("size".into(), ParamValue::Num(size as f64))];
                    overrides.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
                    let opts = CompileOptions {
                        overrides,
                        limits: p.limits,
                        ..Default::default()
                    };
                    let prog = compile_file(&path, &opts).unwrap();
                    let mut m = AnyMachine::new(&p);
                    m.set_write_files(false);
                    m.run(&prog).unwrap(); // frame 1: builds Stage 0
                    (prog, m)
                });
                // Animation frames: `t` is the program's input, advanced 1/24 s a frame, so
                // each frame makes new waves (and Stage 0's resources are reused, as in `run
                // --frames`).
                let mut t = 0.0;
                b.iter(|| {
                    t += 1.0 / 24.0;
                    m.begin_frame();
                    m.set_input("t", t);
                    m.run(prog).unwrap();
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, ops, caustics);
criterion_main!(benches);
