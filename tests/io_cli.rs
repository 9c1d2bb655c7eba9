//! Inputs and outputs through the binary: `--input NAME=FILE`, `load` paths relative to the
//! program, `-o` and `--out-dir` for every save, the image types read.

mod common;

use common::{fixedpipe, text};
use std::path::Path;

fn scratch(name: &str) -> std::path::PathBuf {
    common::scratch(&format!("io-{name}"))
}

/// Inverts R, G and B with a colour matrix: a filter of the user's own, on their own image.
const INVERT: &str = "image src = load \"in.png\"\nimage out = new 4 3\ntarget out\n\
    color_matrix [-1 0 0 1, 0 -1 0 1, 0 0 -1 1, 0 0 0 1]\ndraw src\nsave out \"inverted.png\"\n\
    save src \"copy.png\"\n";

fn pixel(path: &Path, x: u32, y: u32) -> [u8; 4] {
    image::open(path).unwrap().to_rgba8().get_pixel(x, y).0
}

#[test]
fn a_filter_runs_on_the_user_s_image_from_anywhere() {
    let d = scratch("input");
    let progs = d.join("progs");
    std::fs::create_dir_all(&progs).unwrap();
    std::fs::write(progs.join("invert.pipe"), INVERT).unwrap();
    // The program's own default input sits beside it: `load` is relative to the program.
    image::RgbaImage::from_pixel(4, 3, image::Rgba([10, 20, 30, 255]))
        .save(progs.join("in.png"))
        .unwrap();
    let o = fixedpipe(&["run", "progs/invert.pipe", "-o", "out/inv.png"], &d);
    assert_eq!(
        o.status.code(),
        Some(2),
        "no out/ yet: refused before running"
    );
    assert!(
        text(&o).contains("directory out does not exist"),
        "{}",
        text(&o)
    );
    std::fs::create_dir_all(d.join("out")).unwrap();
    let o = fixedpipe(&["run", "progs/invert.pipe", "-o", "out/inv.png"], &d);
    assert!(o.status.success(), "{}", text(&o));
    // -o names the last save; the other lands beside it, not in the working directory.
    assert_eq!(pixel(&d.join("out/inv.png"), 0, 0), [10, 20, 30, 255]);
    assert_eq!(
        pixel(&d.join("out/inverted.png"), 1, 1),
        [245, 235, 225, 255]
    );
    assert!(!d.join("inverted.png").exists());
    // --input replaces the file; any format the image crate reads.
    image::RgbImage::from_pixel(4, 3, image::Rgb([200, 100, 0]))
        .save(d.join("mine.bmp"))
        .unwrap();
    let o = fixedpipe(
        &[
            "run",
            "progs/invert.pipe",
            "--input",
            "src=mine.bmp",
            "--out-dir",
            "o2",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(pixel(&d.join("o2/inverted.png"), 3, 2), [55, 155, 255, 255]);
    assert_eq!(pixel(&d.join("o2/copy.png"), 3, 2), [200, 100, 0, 255]);
    for (spec, needle) in [
        (
            "dst=mine.bmp",
            "the program loads no image `dst` (it loads src)",
        ),
        ("src=nothing.png", "nothing.png is not a readable file"),
        ("src", "not NAME=FILE"),
    ] {
        let o = fixedpipe(&["run", "progs/invert.pipe", "--input", spec], &d);
        assert_eq!(o.status.code(), Some(2), "{spec}");
        assert!(text(&o).contains(needle), "{spec}: {}", text(&o));
    }
}

#[test]
fn jpeg_tiff_and_webp_inputs_load() {
    let d = scratch("formats");
    let img = image::RgbImage::from_fn(8, 8, |x, y| {
        image::Rgb([(x * 30) as u8, (y * 30) as u8, 90])
    });
    for ext in ["jpg", "tif", "webp"] {
        let file = format!("in.{ext}");
        image::DynamicImage::ImageRgb8(img.clone())
            .save(d.join(&file))
            .unwrap();
        std::fs::write(
            d.join("p.pipe"),
            format!("image a = load \"{file}\"\nsave a \"a.png\"\n"),
        )
        .unwrap();
        let o = fixedpipe(&["run", "p.pipe", "-o", &format!("{ext}.png")], &d);
        assert!(o.status.success(), "{ext}: {}", text(&o));
        let back = pixel(&d.join(format!("{ext}.png")), 7, 3);
        // Lossless TIFF and WebP give the codes back; JPEG within its quantisation.
        let tol = if ext == "jpg" { 12 } else { 0 };
        for (c, want) in [210u8, 90, 90].iter().enumerate() {
            assert!(back[c].abs_diff(*want) <= tol, "{ext}: {back:?}");
        }
    }
}

#[test]
fn json_output_stays_json_on_failure() {
    let d = scratch("json");
    std::fs::write(d.join("e.pipe"), "image a = new 2 2\nsave b \"x.png\"\n").unwrap();
    let o = fixedpipe(&["check", "e.pipe", "--json"], &d);
    assert_eq!(o.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["exit_code"], 2);
    assert_eq!(
        (
            v["errors"][0]["line"].as_u64(),
            v["errors"][0]["col"].as_u64()
        ),
        (Some(2), Some(6))
    );
    // A streamed animation that fails in its second frame closes its document with the error.
    std::fs::write(
        d.join("f.pipe"),
        "input t = 0\nimage a = new 2 2\nimage b = new (1 + (t > 0.05) * 100000) 1\nsave a \"x.png\"\n",
    )
    .unwrap();
    let o = fixedpipe(&["run", "f.pipe", "--frames", "3", "--json"], &d);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["ok"].as_bool(), v["frames"].as_array().map(Vec::len)),
        (Some(false), Some(2))
    );
    // A run-time error carries its place as fields, as a compile error does.
    let e = &v["errors"][0];
    assert!(
        e["file"].as_str().unwrap().ends_with("f.pipe")
            && (e["line"].as_u64(), e["col"].as_u64()) == (Some(3), Some(1))
            && e["message"].as_str().unwrap().contains("100001"),
        "{v}"
    );
    // … and its stage; a plain run says the same as `file:line:col: error: …`.
    std::fs::write(
        d.join("g.pipe"),
        "image a = new 4 4\nstage \"probe\" {\n  set q = pixel(a, 0, 0, r) + 9\n  set w1 = pixel(a, q, 0, r)\n}\n",
    )
    .unwrap();
    let o = fixedpipe(&["run", "g.pipe", "--json"], &d);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let e = &v["errors"][0];
    assert_eq!(
        (e["line"].as_u64(), e["col"].as_u64(), e["stage"].as_str()),
        (Some(4), Some(3), Some("probe")),
        "{v}"
    );
    assert!(
        e["message"]
            .as_str()
            .unwrap()
            .contains("outside the 4×4 image"),
        "{v}"
    );
    let o = fixedpipe(&["run", "g.pipe"], &d);
    assert!(
        text(&o).contains("g.pipe:4:3: error: pixel(a, q"),
        "{}",
        text(&o)
    );
    let o = fixedpipe(&["run", "f.pipe", "--json"], &d);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true);
}

/// The library path of `examples/filter_in_memory.rs`: a program run on an image the host
/// hands it, with the same result as the file the program would load.
#[test]
fn a_provided_image_replaces_the_file_and_gives_the_same_result() {
    use fixedpipe::image::HostImage;
    use fixedpipe::lang::{CompileOptions, compile};
    use fixedpipe::precision::Profile;
    use fixedpipe::vm::run::AnyMachine;
    let d = scratch("provide");
    let mut card = HostImage::new(5, 4);
    for (k, p) in card.data.iter_mut().enumerate() {
        let v = (k * 13 % 256) as f64 / 255.0;
        *p = [v, 1.0 - v, 0.25, 1.0];
    }
    card.save(&d.join("card.png"), 8).unwrap();
    let src = format!(
        "image src = load \"{}\"\nimage out = new 5 4\ntarget out\n\
         color_matrix [0 1 0 0, 1 0 0 0, 0 0 1 0, 0 0 0 1]\ndraw src\nsave out \"x.png\"\n",
        d.join("card.png").display()
    );
    let prog = compile(&src, Path::new("p.pipe"), &CompileOptions::default()).unwrap();
    let run = |provide: Option<&HostImage>| {
        let mut m = AnyMachine::new(&Profile::parse("gl8").unwrap());
        m.set_write_files(false);
        if let Some(i) = provide {
            m.provide_image("src", i.clone());
        }
        m.run(&prog).unwrap();
        m.host_image("out").unwrap()
    };
    let from_file = run(None);
    let from_memory = run(Some(&card));
    assert_eq!(from_file, from_memory);
    // Red and green swapped by the matrix.
    let g8 = (card.at(2, 1)[1] * 255.0).round() / 255.0; // gl8 stores 8-bit codes
    assert!((from_memory.at(2, 1)[0] - g8).abs() < 1e-12);
    // A provided image that breaks the profile's limits is refused, not cut.
    let mut m = AnyMachine::new(&Profile::parse("gl8,maxside=4").unwrap());
    m.provide_image("src", card.clone());
    let e = m.run(&prog).unwrap_err().to_string();
    assert!(e.contains("over the profile's image limits"), "{e}");
}

/// `fixedpipe reference` on a dispersed scene writes each channel traced with its own index of
/// refraction (the channels differ, and each is the library's field for that ior), and one grey
/// field without dispersion.
#[test]
fn the_reference_writes_one_field_per_channel_under_dispersion() {
    use fixedpipe::reference::reference_for_ior;
    use fixedpipe::scene::Scene;
    let d = scratch("reference-rgb");
    let scene_path = d.join("disp.toml");
    std::fs::write(
        &scene_path,
        "[grid]\nsize = 32\n[water]\ndepth = 0.6\nior_r = 1.30\nior_g = 1.336\nior_b = 1.40\n\
         [[water.waves]]\namplitude = 0.004\nm = 2\nn = 1\nphase = 0.3\n\
         [effects]\ndispersion = true\n",
    )
    .unwrap();
    let out = d.join("ref.exr");
    let o = fixedpipe(
        &[
            "reference",
            "--photons",
            "2",
            "--scene",
            "disp.toml",
            "--out",
            "ref.exr",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", text(&o));
    let img = fixedpipe::image::HostImage::load(&out).unwrap();
    let s = Scene::load(&scene_path).unwrap();
    for (c, ior) in s.channel_iors().into_iter().enumerate() {
        let f = reference_for_ior(&s, 2, ior).unwrap().0;
        let worst = img
            .data
            .iter()
            .zip(&f.data)
            .map(|(p, &e)| (p[c] - e).abs() / e.max(1.0))
            .fold(0.0, f64::max);
        // The EXR holds f32 samples (half-float would be 1e-3).
        assert!(worst < 1e-6, "channel {c}: relative difference {worst}");
    }
    let differ = img.data.iter().any(|p| (p[0] - p[2]).abs() > 1e-3);
    assert!(differ, "R and B must differ when their iors do");
}

/// `run --explain` says how many values each stage and line clamped, and where: the falling
/// derivative's negatives (every R, G, B of 64 × 4 pixels) are cut in gl8's transfer format
/// before the post-convolution bias re-centres them; ideal's float transfer keeps them, and the
/// rising derivative clamps nothing anywhere. The same counts are in `--json`.
#[test]
fn explain_counts_the_values_each_stage_clamps() {
    let d = scratch("clamps");
    let program = |taps: &str| {
        format!(
            "image src = ramp_x 64 4\nimage out = new 64 4 color 0 0 0 1\n\
             stage \"edges\" {{\n  kernel k = kernel 3 1 luminance [{taps}]\n  target out\n\
             convolution_filter convolution_2d k\n  convolution_border replicate_border\n\
             enable convolution_2d\n  pixel_transfer post_convolution_bias 0.5 0.5 0.5 0\n\
             draw src\n}}\nsave out \"o.png\"\n"
        )
    };
    std::fs::write(d.join("falling.pipe"), program("8 0 -8")).unwrap();
    std::fs::write(d.join("rising.pipe"), program("-8 0 8")).unwrap();
    let o = fixedpipe(&["run", "falling.pipe", "--explain"], &d);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("  clamped values: 768 (transfer 768)")
            && t.contains("line 10 draw (edges): 768 (transfer 768)")
            && t.contains("counted in an f64 emulation of gl8"),
        "{t}"
    );
    let o = fixedpipe(&["run", "falling.pipe", "--explain", "-p", "ideal"], &d);
    let t = text(&o);
    assert!(
        t.contains("  clamped values: 0") && !t.contains("clamped values: 768"),
        "{t}"
    );
    let o = fixedpipe(&["run", "rising.pipe", "--explain"], &d);
    let t = text(&o);
    assert!(
        t.contains("clamped values by line") && t.contains("  none"),
        "{t}"
    );
    let o = fixedpipe(&["run", "falling.pipe", "--explain", "--json"], &d);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &v["frames"][0]["explain_summary"];
    let edges = s["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|st| st["stage"] == "edges")
        .unwrap();
    assert_eq!(
        edges["clamped"],
        serde_json::json!({"total": 768, "transfer": 768})
    );
    assert_eq!(s["clamped_lines"][0]["line"], 10);
}

/// The run that counts clamps holds images of its own (gl8's in f64: four times the bytes)
/// within half the memory budget; a program that fits the budget but not that is explained
/// without the counts, and says why, instead of failing or passing the budget.
#[test]
fn explain_without_room_to_count_clamps_says_so() {
    let d = scratch("clamps-budget");
    // 1024² gl8: 8 MiB of samples; in f64 32 MiB, over half of a 40 MiB budget.
    std::fs::write(
        d.join("big.pipe"),
        "image a = new 1024 1024\ntarget a\nclear 0.5 0 0 1\n",
    )
    .unwrap();
    let o = fixedpipe(
        &["run", "big.pipe", "--explain", "-p", "gl8,maxmem=40M"],
        &d,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("clamped values not counted: the run that counts them does not fit half the memory budget"),
        "{}",
        text(&o)
    );
    let o = fixedpipe(
        &["run", "big.pipe", "--explain", "-p", "gl8,maxmem=100M"],
        &d,
    );
    assert!(
        text(&o).contains("clamped values by line") && !text(&o).contains("not counted"),
        "{}",
        text(&o)
    );
}
