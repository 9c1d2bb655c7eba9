//! `fixedpipe compare` as a checker: thresholds and exit codes, channel selection, encodings,
//! float images, and what it refuses. The comparator itself is tested in `src/compare.rs`
//! (a one-LSB change in any channel of any pixel is caught).

mod common;

use common::{fixedpipe, text};
use std::path::Path;

fn scratch(name: &str) -> std::path::PathBuf {
    common::scratch(&format!("cmp-{name}"))
}

/// Writes an 8-bit RGBA PNG whose pixel (x, y) is `f(x, y)`.
fn png(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 4]) {
    image::RgbaImage::from_fn(w, h, |x, y| image::Rgba(f(x, y)))
        .save(path)
        .unwrap();
}

fn base(x: u32, y: u32) -> [u8; 4] {
    [(x * 17) as u8, (y * 29) as u8, ((x + y) * 7) as u8, 255]
}

#[test]
fn thresholds_set_the_exit_code() {
    let d = scratch("thresholds");
    png(&d.join("a.png"), 8, 8, base);
    // One pixel 3 codes off in green.
    png(&d.join("b.png"), 8, 8, |x, y| {
        let mut p = base(x, y);
        if (x, y) == (5, 2) {
            p[1] += 3;
        }
        p
    });
    let same = fixedpipe(&["compare", "a.png", "a.png"], &d);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    // By default any difference fails, with exit 1 and the figures still printed.
    let o = fixedpipe(&["compare", "a.png", "b.png"], &d);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("max 3.000 LSB"), "{}", text(&o));
    assert!(text(&o).contains("G max 3.000"), "{}", text(&o));
    assert!(
        text(&o).contains("first difference at (5, 2)"),
        "{}",
        text(&o)
    );
    for (args, code) in [
        (vec!["--max-lsb", "3"], 0),
        (vec!["--max-lsb", "2.9"], 1),
        // RMS over 8·8·4 values with one of 3 LSB: √(9/256) = 0.1875.
        (vec!["--rms", "0.19"], 0),
        (vec!["--rms", "0.18"], 1),
        (vec!["--rms", "0.19", "--max-lsb", "1"], 1),
        (vec!["--channels", "rba"], 0),
        (vec!["--channels", "g", "--max-lsb", "2"], 1),
    ] {
        let mut full = vec!["compare", "a.png", "b.png"];
        full.extend(&args);
        let o = fixedpipe(&full, &d);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {}", text(&o));
    }
    let o = fixedpipe(
        &["compare", "a.png", "b.png", "--json", "--max-lsb", "5"],
        &d,
    );
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["pass"], true);
    assert_eq!(v["differing_pixels"], 1);
    assert!((v["per_channel"][1]["max_lsb"].as_f64().unwrap() - 3.0).abs() < 1e-9);
    assert_eq!(v["per_channel"][0]["max_lsb"], 0.0);
    assert!(v["ssim"].as_f64().unwrap() < 1.0);
    // Bad thresholds and channel lists are usage errors.
    for bad in [
        vec!["--max-lsb", "-1"],
        vec!["--rms", "nan"],
        vec!["--channels", "rgbx"],
        vec!["--encoding-a", "0"],
        vec!["--encoding-a", "2,x"],
    ] {
        let mut full = vec!["compare", "a.png", "b.png"];
        full.extend(&bad);
        assert_eq!(fixedpipe(&full, &d).status.code(), Some(2), "{bad:?}");
    }
}

#[test]
fn alpha_can_be_left_out() {
    let d = scratch("alpha");
    png(&d.join("a.png"), 4, 4, base);
    png(&d.join("b.png"), 4, 4, |x, y| {
        let mut p = base(x, y);
        p[3] = 0;
        p
    });
    assert_eq!(
        fixedpipe(&["compare", "a.png", "b.png"], &d).status.code(),
        Some(1)
    );
    let o = fixedpipe(&["compare", "a.png", "b.png", "--channels", "rgb"], &d);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("A max 255.000"), "{}", text(&o));
}

#[test]
fn a_run_s_png_and_exr_agree_through_its_encoding() {
    let d = scratch("encoding");
    let prog = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let prog = prog.to_str().unwrap();
    for out in ["c.png", "c.exr"] {
        let o = fixedpipe(&["run", prog, "--set", "size=32", "-o", out], &d);
        assert!(o.status.success(), "{}", text(&o));
    }
    let o = fixedpipe(
        &["run", prog, "--set", "size=32", "-o", "c.png", "--json"],
        &d,
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let scale = v["frames"][0]["saved"][0]["encoding"]["scale"]
        .as_f64()
        .unwrap();
    assert!(scale > 1.0, "the caustics output is encoded: {scale}");
    // Without the encoding they are far apart (the EXR holds E itself, unclamped)…
    let o = fixedpipe(&["compare", "c.png", "c.exr"], &d);
    assert_eq!(o.status.code(), Some(1));
    // …with it, the same values to f32 precision.
    let enc = format!("{scale}");
    let o = fixedpipe(
        &[
            "compare",
            "c.png",
            "c.exr",
            "--encoding-a",
            &enc,
            "--max-lsb",
            "0.001",
            "--json",
        ],
        &d,
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((v["lsb"].as_f64().unwrap() - scale / 255.0).abs() < 1e-12);
    // One code of the PNG is one LSB: shift the EXR's encoding by one code and it shows.
    let shifted = format!("{scale},{}", scale / 255.0);
    let o = fixedpipe(
        &[
            "compare",
            "c.exr",
            "c.png",
            "--encoding-b",
            &shifted,
            "--channels",
            "rgb",
            "--json",
        ],
        &d,
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((v["max_lsb"].as_f64().unwrap() - 1.0).abs() < 1e-3, "{v}");
    assert!((v["rms_lsb"].as_f64().unwrap() - 1.0).abs() < 1e-3, "{v}");
}

#[test]
fn animations_are_refused_not_cut_to_their_first_frame() {
    let d = scratch("gif");
    std::fs::write(
        d.join("a.pipe"),
        "input t = 0\nimage a = new 4 4 color t 0 0 1\nsave a \"a.png\"\n",
    )
    .unwrap();
    let o = fixedpipe(&["run", "a.pipe", "--frames", "3", "-o", "a.gif"], &d);
    assert!(o.status.success(), "{}", text(&o));
    let o = fixedpipe(&["compare", "a.gif", "a.gif"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("a.gif has 3 frames"), "{}", text(&o));
}

/// The heat map's scale is fixed (16 LSB unless `--heat-scale` says otherwise) and stated: a
/// 1-code difference is a sixteenth of the way to full red, not the full yellow it would be
/// if each picture were scaled to its own maximum; `--heat-scale 2` makes it half.
#[test]
fn the_picture_has_a_fixed_stated_heat_scale() {
    let d = scratch("heat");
    png(&d.join("a.png"), 8, 8, base);
    png(&d.join("b.png"), 8, 8, |x, y| {
        let mut p = base(x, y);
        if (x, y) == (3, 4) {
            p[0] += 1;
        }
        p
    });
    let heat_red = |pic: &Path| image::open(pic).unwrap().to_rgba8().get_pixel(16 + 3, 4).0[0];
    let o = fixedpipe(&["compare", "a.png", "b.png", "--picture", "p.png"], &d);
    assert!(
        text(&o).contains("black 0 to yellow at 16 LSB and above"),
        "{}",
        text(&o)
    );
    // heat(t) = (min(2t, 1), max(2t − 1, 0), 0): t = 1/16 → red 0.125 → code 32.
    assert_eq!(heat_red(&d.join("p.png")), 32);
    let o = fixedpipe(
        &[
            "compare",
            "a.png",
            "b.png",
            "--picture",
            "q.png",
            "--heat-scale",
            "2",
            "--json",
        ],
        &d,
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["heat_scale_lsb"], 2.0);
    assert_eq!(heat_red(&d.join("q.png")), 255);
}
