//! The data paths of GL 1.2's pixel path beyond the imaging stages' arithmetic: pixel maps
//! (glPixelMap with MAP_COLOR), run as programs in the language, against values derived by hand
//! from GL 1.2.1 §3.6.5 ("RGBA to RGBA Lookup": clamp, index round(c·(n − 1)), replace).

use fixedpipe::image::HostImage;
use fixedpipe::lang::{CompileOptions, compile, print_program};
use fixedpipe::precision::Profile;
use fixedpipe::vm::run::{AnyMachine, run_in_memory};
use proptest::prelude::*;
use std::path::Path;

fn run(profile: &str, src: &str) -> AnyMachine {
    let p = Profile::parse(profile).unwrap();
    let prog = compile(
        src,
        Path::new("test.pipe"),
        &CompileOptions {
            limits: p.limits,
            ..Default::default()
        },
    )
    .unwrap_or_else(|d| panic!("does not compile:\n{d}\n{src}"));
    run_in_memory(&p, &prog).unwrap_or_else(|e| panic!("{profile}: {e}\n{src}"))
}

fn run_err(profile: &str, src: &str) -> String {
    let p = Profile::parse(profile).unwrap();
    let prog = compile(src, Path::new("test.pipe"), &CompileOptions::default())
        .unwrap_or_else(|d| panic!("does not compile:\n{d}"));
    match run_in_memory(&p, &prog) {
        Ok(_) => panic!("expected a run error from\n{src}"),
        Err(e) => e.to_string(),
    }
}

fn image(m: &AnyMachine, name: &str) -> HostImage {
    m.host_image(name)
        .unwrap_or_else(|| panic!("no image {name}"))
}

/// 8-bit codes of an image's component.
fn codes(img: &HostImage, c: usize) -> Vec<u32> {
    img.data
        .iter()
        .map(|p| (p[c] * 255.0).round() as u32)
        .collect()
}

// ---- hand-derived values -----------------------------------------------------------------

/// Ties: a ramp of 5 values 0, ¼, ½, ¾, 1 through maps of 3 and 5 entries lands exactly on
/// k + ½ for every other value. GL's rule rounds to nearest; fixedpipe rounds ties up, so
/// ¼·2 = ½ picks entry 1 (ties-to-even and floor pick 0) and ¾·2 = 1.5 picks entry 2 (floor
/// picks 1). c·n would index 5·… out of the 3-entry map.
#[test]
fn index_ties_round_up_in_float_profiles() {
    let src = "image src = ramp_x 5 1\nimage fb = new 5 1\ntarget fb\n\
               pixel_map r_to_r 3 [0.1 0.5 0.9]\n\
               pixel_map g_to_g 5 [0.0 0.2 0.4 0.6 0.8]\n\
               pixel_map b_to_b 2 [0.3 0.7]\n\
               pixel_transfer map_color true\ndraw src";
    // Index per pixel: R: round(c·2) = 0 1 1 2 2; G: round(c·4) = 0 1 2 3 4;
    // B: round(c·1) = 0 0 1 1 1 (½ is the tie); A: the initial map, 0.
    let want_r = [0.1, 0.5, 0.5, 0.9, 0.9];
    let want_g = [0.0, 0.2, 0.4, 0.6, 0.8];
    let want_b = [0.3, 0.3, 0.7, 0.7, 0.7];
    for profile in ["ideal", "f32", "spec"] {
        let m = run(profile, src);
        let fb = image(&m, "fb");
        // spec stores the framebuffer at 8 bits.
        let q = |v: f64| {
            if profile == "spec" {
                (v * 255.0).round() / 255.0
            } else {
                v
            }
        };
        for x in 0..5 {
            let got = fb.data[x];
            let want = [q(want_r[x]), q(want_g[x]), q(want_b[x]), 0.0];
            for c in 0..4 {
                assert!(
                    (got[c] - want[c]).abs() < 1e-6,
                    "{profile} x={x} c={c}: {got:?} vs {want:?}"
                );
            }
        }
    }
}

/// gl8: codes q index round(q·(n − 1)/255). Around each threshold of a 4-entry map
/// (q·3/255 = k + ½ at q = 42.5, 127.5, 212.5) the codes on either side pick neighbouring
/// entries; q = 100 tells round(c·(n−1)) (index 1) from round(c·n) (2); q = 43 tells it from
/// floor (0). Scale and bias come first, with no clamp of their own in the spec (the gl8
/// transfer format clamps): R = 2q − 127.5, rounded half up.
#[test]
fn gl8_thresholds_and_scale_bias_before_the_map() {
    let src = "image src = ramp_x 256 1\nimage fb = new 256 1\ntarget fb\n\
               pixel_map r_to_r 4 [0 0.2 0.6 1]\n\
               pixel_map g_to_g 4 [0 0.2 0.6 1]\n\
               pixel_map b_to_b 256 { 1 - x }\n\
               pixel_map a_to_a 1 [0.6]\n\
               pixel_transfer red_scale 2 red_bias -0.5 map_color 1\ndraw src";
    let fb = image(&run("gl8", src), "fb");
    let entries = [0u32, 51, 153, 255];
    let index = |q: u32| ((2 * q * 3 + 255) / 510) as usize;
    assert_eq!(
        [42, 43, 100, 127, 128, 212, 213].map(index),
        [0, 1, 1, 1, 2, 2, 3]
    );
    let (r, g, b, a) = (codes(&fb, 0), codes(&fb, 1), codes(&fb, 2), codes(&fb, 3));
    for q in 0..256u32 {
        let sb = (2 * q).saturating_sub(127).min(255);
        assert_eq!(r[q as usize], entries[index(sb)], "R at q = {q}");
        assert_eq!(g[q as usize], entries[index(q)], "G at q = {q}");
        assert_eq!(b[q as usize], 255 - q, "B at q = {q}");
        assert_eq!(a[q as usize], 153, "A at q = {q}");
    }
    // The clamp before indexing: a scaled value over 1 (q ≥ 191) takes the last entry.
    assert_eq!(r[200], 255);
    assert_eq!(r[10], 0);
}

/// The maps run after scale/bias and before the colour table (GL 1.2.1 §3.6.5): a map that
/// inverts and a table that squares give 1 − … then squared, not 1 − squared.
#[test]
fn maps_run_before_the_colour_table_and_after_scale_bias() {
    let src = "image src = new 1 1 color 0.25 0.25 0.25 1\nimage fb = new 1 1\ntarget fb\n\
               pixel_map r_to_r 5 { 1 - x }\npixel_map g_to_g 2 [0 1]\n\
               pixel_map b_to_b 2 [0 1]\npixel_map a_to_a 2 [0 1]\n\
               table sq = table 5 luminance { x * x }\ncolor_table color_table sq\n\
               enable color_table\npixel_transfer map_color true red_scale 2\ndraw src";
    let fb = image(&run("ideal", src), "fb");
    // R: 0.25·2 = 0.5 → map index 2 → 0.5 → table index 2 → 0.25.
    // G: 0.25 → 2-entry map index round(0.25) = 0 → 0 → table 0.
    // A: 1 → 1 (the table is luminance; A is untouched by it).
    assert_eq!(fb.data[0], [0.25, 0.0, 0.0, 1.0]);
    let m = {
        let p = Profile::ideal();
        let prog = compile(src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
        let mut m = AnyMachine::new(&p);
        m.set_write_files(false);
        m.set_explain(true);
        m.run(&prog).unwrap();
        m
    };
    let transfer = m
        .explain()
        .iter()
        .filter(|e| e.kind == fixedpipe::vm::machine::ExplainKind::Transfer)
        .map(|e| e.text.clone())
        .find(|t| t.contains("pixel_map_r_to_r"))
        .expect("the transfer names the maps");
    let at = |s: &str| {
        transfer
            .find(s)
            .unwrap_or_else(|| panic!("{s} in {transfer}"))
    };
    assert!(at("scale_bias") < at("pixel_map_r_to_r (5)"));
    assert!(at("pixel_map_a_to_a (2)") < at("color_table (5 × luminance)"));
}

/// MAP_COLOR with no map defined uses GL's initial maps (one entry, 0); MAP_COLOR off leaves
/// the maps defined but unused.
#[test]
fn initial_maps_and_map_color_off() {
    let base =
        "image src = new 2 2 color 0.3 0.6 0.9 1\nimage fb = new 2 2 color 1 1 1 1\ntarget fb\n";
    let fb = image(
        &run(
            "gl8",
            &format!("{base}pixel_transfer map_color true\ndraw src"),
        ),
        "fb",
    );
    assert!(fb.data.iter().all(|p| *p == [0.0; 4]));
    let fb = image(
        &run(
            "gl8",
            &format!(
                "{base}pixel_map r_to_r 2 [1 1]\npixel_transfer map_color true\npixel_transfer map_color false\ndraw src"
            ),
        ),
        "fb",
    );
    assert_eq!(codes(&fb, 0), [77; 4]);
    assert_eq!(codes(&fb, 2), [230; 4]);
}

/// Sizes 1, 2, 256 and the profile maximum (max_table: 4096 by default, 16 in a custom profile)
/// run; one over the maximum given at run time is an error naming the limit.
#[test]
fn sizes_up_to_the_limit() {
    for (profile, max) in [("gl8", 4096), ("gl12", 4096), ("gl8,maxtable=16", 16)] {
        for n in [1, 2, 16, 256, max] {
            if n > max {
                continue;
            }
            let src = format!(
                "image src = ramp_x 64 1\nimage fb = new 64 1\ntarget fb\n\
                 pixel_map r_to_r {n} {{ x }}\npixel_map g_to_g {n} {{ 1 - x }}\n\
                 pixel_transfer map_color true\ndraw src"
            );
            let fb = image(&run(profile, &src), "fb");
            for (x, p) in fb.data.iter().enumerate() {
                let c = x as f64 / 63.0;
                // Entry round(c·(n−1)) of a ramp is that index over n − 1 (0 for n = 1);
                // the framebuffer is 8-bit.
                let level = |k: f64| if n == 1 { 0.0 } else { k / (n - 1) as f64 };
                let i = (c * (n - 1) as f64 + 0.5).floor();
                let i_g = i; // the same index; entry 1 − level
                let tol = 0.5 / 255.0 + 1e-9;
                assert!(
                    (p[0] - level(i)).abs() <= tol,
                    "{profile} n={n} x={x}: {p:?}"
                );
                let g_want = if n == 1 { 1.0 } else { 1.0 - level(i_g) };
                assert!((p[1] - g_want).abs() <= tol, "{profile} n={n} x={x}: {p:?}");
                assert_eq!(p[2], 0.0);
            }
        }
    }
    let e = run_err(
        "gl8,maxtable=16",
        "image src = new 17 1\npixel_map r_to_r width(src) { x }",
    );
    assert!(
        e.contains("pixel map size 17 exceeds the profile limit 16"),
        "{e}"
    );
    assert!(e.contains("test.pipe:2:1"), "{e}");
}

/// The printed program reads back to the same instructions.
#[test]
fn pixel_maps_print_and_read_back() {
    let src = "pixel_map pixel_map_r_to_r 3 [0 0.5 1]\npixel_map b_to_b 256 { x ^ 2 }\npixel_transfer map_color true";
    let p = compile(src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let text = print_program(&p);
    assert!(
        text.contains("pixel_map pixel_map_b_to_b 256 { x ^ 2 }"),
        "{text}"
    );
    assert!(text.contains("pixel_transfer map_color true"), "{text}");
    let again = compile(&text, Path::new("p.pipe"), &CompileOptions::default()).unwrap();
    let i = |p: &fixedpipe::vm::instr::Program| {
        p.instrs.iter().map(|l| l.instr.clone()).collect::<Vec<_>>()
    };
    assert_eq!(i(&p), i(&again));
}

// ---- laws ----------------------------------------------------------------------------------

fn list(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", s.join(" "))
}

fn entries_strategy() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-0.2f64..1.2, 1..40)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]

    /// In a glN profile the map of 2^N entries k/(2^N − 1) is the identity on every code, so
    /// MAP_COLOR with it changes no pixel, whatever the scale/bias before it.
    #[test]
    fn identity_map_is_the_identity(seed in 0u64..1000, scale in 0.2f64..2.0, bias in -0.5f64..0.5, pi in 0usize..3) {
        let (profile, n) = [("gl8", 256), ("gl10", 1024), ("gl12", 4096)][pi];
        let base = format!("image src = noise 9 7 seed {seed}\nimage fb = new 9 7\ntarget fb\n\
                            pixel_transfer red_scale {scale} green_bias {bias}\n");
        let plain = image(&run(profile, &format!("{base}draw src")), "fb");
        let maps: String = ["r", "g", "b", "a"].iter()
            .map(|c| format!("pixel_map {c}_to_{c} {n} {{ x }}\n")).collect();
        let mapped = image(&run(profile, &format!("{base}{maps}pixel_transfer map_color true\ndraw src")), "fb");
        prop_assert_eq!(plain.data, mapped.data);
    }

    /// Map after map (gl8, where tables, transfer and framebuffer are all 8-bit): drawing
    /// through map A, then drawing the result through map B, equals one draw through the map
    /// C of A's size with C[k] = B[round(A[k]·(n_B − 1))] (A[k] as stored).
    #[test]
    fn map_after_map_is_the_composed_map(seed in 0u64..1000, a in entries_strategy(), b in entries_strategy()) {
        let store = |v: f64| (v.clamp(0.0, 1.0) * 255.0 + 0.5).floor() / 255.0;
        let nb = b.len();
        let c: Vec<f64> = a.iter().map(|&v| {
            let q = (store(v) * 255.0).round() as u64;
            let i = ((2 * q * (nb as u64 - 1) + 255) / 510) as usize;
            b[i]
        }).collect();
        let src = format!("image src = noise 11 5 seed {seed}\nimage one = new 11 5\nimage two = new 11 5\nimage fused = new 11 5\n\
             target one\npixel_map r_to_r {} {}\npixel_map a_to_a {} {}\npixel_transfer map_color true\ndraw src\n\
             target two\npixel_map r_to_r {} {}\npixel_map a_to_a {} {}\ndraw one\n\
             target fused\npixel_map r_to_r {} {}\npixel_map a_to_a {} {}\ndraw src",
             a.len(), list(&a), a.len(), list(&a), nb, list(&b), nb, list(&b), c.len(), list(&c), c.len(), list(&c));
        let m = run("gl8", &src);
        let (two, fused) = (image(&m, "two"), image(&m, "fused"));
        prop_assert_eq!(codes(&two, 0), codes(&fused, 0));
        prop_assert_eq!(codes(&two, 3), codes(&fused, 3));
    }

    /// Four maps of one size n equal an RGBA colour table of n entries (R_k, G_k, B_k, A_k):
    /// the same index rule, the same entry storage (any profile).
    #[test]
    fn maps_equal_an_rgba_colour_table(seed in 0u64..1000, e in prop::collection::vec(prop::array::uniform4(-0.2f64..1.2), 1..30), pi in 0usize..4) {
        let profile = ["gl8", "gl12", "spec", "ideal"][pi];
        let n = e.len();
        let comp = |c: usize| e.iter().map(|x| x[c]).collect::<Vec<_>>();
        let maps: String = ["r", "g", "b", "a"].iter().enumerate()
            .map(|(c, w)| format!("pixel_map {w}_to_{w} {n} {}\n", list(&comp(c)))).collect();
        let rows: Vec<String> = e.iter().map(|x| format!("{} {} {} {}", x[0], x[1], x[2], x[3])).collect();
        let base = format!("image src = noise 8 8 seed {seed}\nimage fb = new 8 8\ntarget fb\npixel_transfer scale 1.5 1.2 0.8 1 bias -0.2 0 0.1 0\n");
        let mapped = image(&run(profile, &format!("{base}{maps}pixel_transfer map_color true\ndraw src")), "fb");
        let table = image(&run(profile, &format!("{base}table t = table {n} rgba [{}]\ncolor_table color_table t\nenable color_table\ndraw src", rows.join(", "))), "fb");
        prop_assert_eq!(mapped.data, table.data);
    }
}

// ---- per-target convolution border state ------------------------------------------------

/// GL keeps CONVOLUTION_BORDER_MODE and CONVOLUTION_BORDER_COLOR per target: each filter uses
/// its own target's, and the colour is not clamped (ideal keeps 2 and −1; the gl8 transfer
/// format clamps the border sample to [0,1] like any pixel). Filter [0.25 0 0] (correlation:
/// out[i] = 0.25·C[i−1]), so output pixel 0 reads the border; post-convolution bias 0.5.
#[test]
fn border_state_is_per_target_and_unclamped() {
    let src = |tail: &str| {
        format!(
            "image src = new 3 1 color 0.8 0.8 0.8 1\nimage fb = new 3 1\ntarget fb\n\
             kernel k = kernel 3 1 luminance [0.25 0 0]\nseparable s = separable 3 1 luminance row [0.25 0 0] column [1]\n\
             convolution_filter convolution_2d k\nconvolution_filter separable_2d s\nconvolution_filter convolution_1d k\n\
             convolution_border constant_border 0.1 0.1 0.1 1\n\
             convolution_parameter convolution_2d border_mode constant_border border_color 2 -1 0.4 1\n\
             convolution_parameter separable_2d border_mode replicate_border\n\
             convolution_parameter convolution_1d border_color 0.2 0.6 1 1\n\
             pixel_transfer post_convolution_bias 0.5 0.5 0.5 0\n{tail}"
        )
    };
    let px0 = |profile: &str, tail: &str, img: &str| image(&run(profile, &src(tail)), img).data[0];
    // 2D: border (2, −1, 0.4) → 0.25·(2, −1, 0.4) + 0.5 = (1.0, 0.25, 0.6).
    let p = px0("ideal", "enable convolution_2d\ndraw src", "fb");
    assert_eq!([p[0], p[1], p[2]], [1.0, 0.25, 0.6]);
    // gl8 clamps the border sample in its 8-bit transfer format: codes (255, 0, 102); the
    // convolution rounds 0.25·code (63.75 → 64, 0, 25.5 → 26), the bias adds 127.5 and
    // rounds again, ties up: (192, 128, 154).
    let p = px0("gl8", "enable convolution_2d\ndraw src", "fb");
    assert_eq!(codes_of(p), [192, 128, 154]);
    // Separable: replicate → 0.25·0.8 + 0.5 = 0.7, whatever the colours.
    let p = px0("ideal", "enable separable_2d\ndraw src", "fb");
    assert!(
        (p[0] - 0.7).abs() < 1e-12 && (p[1] - 0.7).abs() < 1e-12,
        "{p:?}"
    );
    // 1D (texture_from … 1d): mode constant from `convolution_border`, colour its own.
    let m = run(
        "ideal",
        &src("enable convolution_1d\ntexture t = texture_from src 1d\nread_texture t into back"),
    );
    let p = image(&m, "back").data[0];
    assert!(
        (p[0] - 0.55).abs() < 1e-12 && (p[1] - 0.65).abs() < 1e-12 && (p[2] - 0.75).abs() < 1e-12,
        "{p:?}"
    );
    // `convolution_border` sets every target: after it, 2D uses its colour.
    let p = px0(
        "ideal",
        "convolution_border constant_border 0 0 0 1\nenable convolution_2d\ndraw src",
        "fb",
    );
    assert_eq!([p[0], p[1], p[2]], [0.5, 0.5, 0.5]);
    // Setting the mode alone keeps the colour; the colour alone keeps the mode.
    let p = px0(
        "ideal",
        "convolution_parameter convolution_2d border_mode reduce\nconvolution_parameter convolution_2d border_mode constant_border\nenable convolution_2d\ndraw src",
        "fb",
    );
    assert_eq!([p[0], p[1], p[2]], [1.0, 0.25, 0.6]);
}

fn codes_of(p: [f64; 4]) -> [u32; 3] {
    [0, 1, 2].map(|c| (p[c] * 255.0).round() as u32)
}

#[test]
fn convolution_parameter_statements_print_and_read_back() {
    let src = "convolution_parameter convolution_2d border_mode constant_border border_color 2 -1 0.5 1\n\
               convolution_parameter separable_2d border_color [0 0 0 1]\n\
               convolution_parameter convolution_1d border_mode replicate_border";
    let p = compile(src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let text = print_program(&p);
    let again = compile(&text, Path::new("p.pipe"), &CompileOptions::default()).unwrap();
    let i = |p: &fixedpipe::vm::instr::Program| {
        p.instrs.iter().map(|l| l.instr.clone()).collect::<Vec<_>>()
    };
    assert_eq!(i(&p), i(&again), "{text}");
    for (bad, want, col) in [
        ("convolution_parameter convolution_2d", "border_mode", 23),
        (
            "convolution_parameter convolution_2d border_mod reduce",
            "did you mean `border_mode`",
            38,
        ),
        (
            "convolution_parameter convolution_3d border_mode reduce",
            "convolution target",
            23,
        ),
        (
            "convolution_parameter convolution_2d border_mode reduce border_mode reduce",
            "already set",
            57,
        ),
        (
            "convolution_parameter convolution_2d border_color 1 2",
            "border colour",
            53,
        ),
    ] {
        let d = compile(bad, Path::new("t.pipe"), &CompileOptions::default()).unwrap_err();
        let e = &d.0[0];
        let all = format!("{} {}", e.message, e.help.clone().unwrap_or_default());
        assert!(all.contains(want), "{bad}: {all}");
        assert_eq!(e.col, col, "{bad}: {all}");
    }
}

// ---- texture read-back ---------------------------------------------------------------------

/// `read_texture` returns the texels as `texture_from` stored them — after the transfer path
/// (scale/bias, pixel maps, colour table, convolution) — with no transfer on the way back,
/// even with transfer stages still enabled (GL 1.2.1 §6.1.4).
#[test]
fn texture_read_back_after_transfer() {
    let src = "image src = ramp_x 256 1\n\
               pixel_transfer red_scale 0.5 green_bias 0.25\n\
               table inv = table 256 alpha { 1 - x }\ncolor_table color_table inv\nenable color_table\n\
               texture t = texture_from src\nread_texture t into back\n";
    let back = image(&run("gl8", src), "back");
    assert_eq!((back.width, back.height), (256, 1));
    let (r, g, b, a) = (
        codes(&back, 0),
        codes(&back, 1),
        codes(&back, 2),
        codes(&back, 3),
    );
    for q in 0..256u32 {
        let k = q as usize;
        // gl8 scale/bias: round(q·0.5) ties up; q + 0.25·255 = q + 63.75 → q + 64, clamped.
        assert_eq!(r[k], q.div_ceil(2), "R q={q}");
        assert_eq!(g[k], (q + 64).min(255), "G q={q}");
        assert_eq!(b[k], q, "B q={q}");
        assert_eq!(a[k], 255 - q, "A q={q}");
    }
    // The texel format decides the precision of what comes back: a 12-bit transfer into 4-bit
    // texels returns 4-bit levels (0.3 → 4/15 … stored, not 0.3).
    let m = run(
        "transfer=unorm12,texel=unorm4",
        "image src = new 2 2 color 0.3 0.5 0.7 1\ntexture t = texture_from src\nread_texture t into back\nsave back \"unused.png\" bits 16",
    );
    let p = image(&m, "back").data[0];
    let want = [0.3f64, 0.5, 0.7, 1.0].map(|v| (v * 15.0 + 0.5).floor() / 15.0);
    for c in 0..4 {
        assert!((p[c] - want[c]).abs() < 1e-12, "{p:?} vs {want:?}");
    }
}

/// Formats come back as GL 1.2.1 table 6.1 says: ALPHA (0,0,0,A), LUMINANCE (L,0,0,1),
/// LUMINANCE_ALPHA (L,0,0,A), INTENSITY (I,0,0,1), RGB (R,G,B,1); 3D slices stack downwards.
#[test]
fn texture_read_back_formats_and_3d() {
    let src = "texture a = texture 1d 2 alpha [0.2 0.4]\ntexture l = texture 1d 2 luminance [0.2 0.4]\n\
               texture la = texture 1d 2 luminance_alpha [0.2 0.6, 0.4 0.8]\ntexture i = texture 1d 2 intensity [0.2 0.4]\n\
               texture c = texture 1d 2 rgb [0.2 0.4 0.6, 0.8 1 0]\n\
               texture v = texture 3d 2 1 3 luminance { w }\n\
               read_texture a into ra\nread_texture l into rl\nread_texture la into rla\nread_texture i into ri\n\
               read_texture c into rc\nread_texture v into rv";
    let m = run("ideal", src);
    let px = |n: &str, k: usize| image(&m, n).data[k];
    assert_eq!(px("ra", 1), [0.0, 0.0, 0.0, 0.4]);
    assert_eq!(px("rl", 1), [0.4, 0.0, 0.0, 1.0]);
    assert_eq!(px("rla", 1), [0.4, 0.0, 0.0, 0.8]);
    assert_eq!(px("ri", 0), [0.2, 0.0, 0.0, 1.0]);
    assert_eq!(px("rc", 0), [0.2, 0.4, 0.6, 1.0]);
    let v = image(&m, "rv");
    assert_eq!((v.width, v.height), (2, 3));
    // w at slice centres: 1/6, 1/2, 5/6, one slice per row.
    for (row, w) in [1.0 / 6.0, 0.5, 5.0 / 6.0].into_iter().enumerate() {
        assert!((v.data[row * 2][0] - w).abs() < 1e-12, "{:?}", v.data);
    }
}

/// A texture read back can be saved and loaded again bit for bit (16-bit PNG of 12-bit texels).
#[test]
fn texture_read_back_saves_and_loads() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-readtex-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("tex.png");
    let p = Profile::preset("gl12").unwrap();
    let src = format!(
        "image src = noise 7 5 seed 3\npixel_transfer scale 0.9 0.8 0.7 1 bias 0.05 0.1 0 0\n\
         texture t = texture_from src\nread_texture t into back\nsave back \"{}\" bits 16",
        file.display()
    );
    let prog = compile(&src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let mut m = AnyMachine::new(&p);
    m.run(&prog).unwrap();
    let back = m.host_image("back").unwrap();
    let again = format!(
        "image l = load \"{}\"\ntexture t = texture 2d 1 1 rgba [0 0 0 0]",
        file.display()
    );
    let prog = compile(&again, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let mut m2 = AnyMachine::new(&p);
    m2.run(&prog).unwrap();
    let loaded = m2.host_image("l").unwrap();
    assert_eq!(back.data, loaded.data);
    assert!(
        back.data.iter().any(|p| p[0] != p[1]),
        "the transfer changed the components"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn texture_read_back_errors() {
    let d = compile(
        "image src = new 2 2\nread_texture src into x",
        Path::new("t.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_err();
    assert!(
        d.0[0].message.contains("is an image, not a texture"),
        "{}",
        d.0[0].message
    );
    assert_eq!((d.0[0].line, d.0[0].col), (2, 14));
    let d = compile(
        "texture t = texture 1d 2 alpha [0 1]\nread_texture t to x",
        Path::new("t.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_err();
    assert!(
        d.0[0].message.contains("expected `into`"),
        "{}",
        d.0[0].message
    );
    // 3D slices stacked past max_side are refused when the program runs.
    let e = run_err(
        "gl8,maxside=64",
        "texture v = texture 3d 2 40 2 luminance { w }\nread_texture v into rv",
    );
    assert!(
        e.contains("2×80 image") && e.contains("test.pipe:2:1"),
        "{e}"
    );
}

// ---- bulk histogram / minmax read-back -----------------------------------------------------

fn table<'a>(m: &'a AnyMachine, name: &str) -> &'a fixedpipe::vm::machine::TableReport {
    m.tables()
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no table {name}"))
}

/// One statement returns every bin × component, exactly the counts the one-value queries see;
/// `reset` zeroes the counters after reading (GL's reset flag), without it they accumulate.
/// gl8 ramp of 256 codes into 16 bins: bin round(q·15/255) = round(q/17), so bin k holds
/// q = 17k − 8 … 17k + 8 (17 codes), except bins 0 and 15 (9 codes each).
#[test]
fn bulk_histogram_read_back() {
    let src = "image src = ramp_x 256 1\nimage fb = new 256 1\ntarget fb\nhistogram 16\nenable histogram\n\
               draw src\nreport_histogram first\nreport b0 = histogram(g, 0)\nreport b7 = histogram(a, 7)\n\
               draw src\nreport_histogram twice reset\ndraw src\nreport_histogram after_reset";
    let m = run("gl8", src);
    let want: Vec<f64> = (0..16)
        .map(|k| if k == 0 || k == 15 { 9.0 } else { 17.0 })
        .collect();
    let first = table(&m, "first");
    assert_eq!(first.kind, "histogram");
    assert_eq!(first.rows.len(), 16);
    for (k, row) in first.rows.iter().enumerate() {
        assert_eq!(*row, [want[k]; 4], "bin {k}");
    }
    let reports: std::collections::HashMap<_, _> = m.reports().iter().cloned().collect();
    assert_eq!(reports["b0"], first.rows[0][1]);
    assert_eq!(reports["b7"], first.rows[7][3]);
    let twice = table(&m, "twice");
    assert!(
        twice
            .rows
            .iter()
            .zip(&want)
            .all(|(r, w)| *r == [2.0 * w; 4])
    );
    assert_eq!(table(&m, "after_reset").rows, first.rows);
    let e = run_err("gl8", "image fb = new 2 2\ntarget fb\nreport_histogram h");
    assert!(
        e.contains("no histogram") && e.contains("test.pipe:3:1"),
        "{e}"
    );
}

/// Minmax rows are (min, max) as measured, before the final clamp and not clamped on the way
/// back: `ideal` sees R = 2x − 0.5 over x ∈ [0,1] as [−0.5, 1.5]; gl8's transfer format clamps
/// every stage, so it sees [0, 1]. `reset` starts minmax again; reading an empty minmax is an
/// error.
#[test]
fn bulk_minmax_read_back() {
    let src = "image src = ramp_x 11 1\nimage fb = new 11 1\ntarget fb\nminmax\nenable minmax\n\
               pixel_transfer red_scale 2 red_bias -0.5 alpha_scale 0.5\ndraw src\nreport_minmax mm reset\n\
               pixel_transfer red_scale 1 red_bias 0 alpha_scale 1\nimage small = ramp_x 3 1\ndraw small\nreport_minmax again";
    let m = run("ideal", src);
    let mm = table(&m, "mm");
    assert_eq!(mm.kind, "minmax");
    assert_eq!(mm.rows, vec![[-0.5, 0.0, 0.0, 0.0], [1.5, 1.0, 1.0, 0.5]]);
    assert_eq!(
        table(&m, "again").rows,
        vec![[0.0; 4], [1.0; 4]],
        "the reset forgot the first draw"
    );
    let m = run("gl8", src);
    assert_eq!(
        table(&m, "mm").rows,
        vec![[0.0; 4], [1.0, 1.0, 1.0, 128.0 / 255.0]]
    );
    let e = run_err(
        "gl8",
        "image src = new 2 2\nimage fb = new 2 2\ntarget fb\nminmax\nenable minmax\ndraw src\nreport_minmax a reset\nreport_minmax b",
    );
    assert!(
        e.contains("no pixels have passed minmax") && e.contains("test.pipe:8:1"),
        "{e}"
    );
}

/// `run --json` lists the tables under each frame's "tables"; the text output prints them.
#[test]
fn bulk_read_back_on_the_command_line() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-bulk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let prog = dir.join("p.pipe");
    std::fs::write(
        &prog,
        "image src = ramp_x 4 1\nimage fb = new 4 1\ntarget fb\nhistogram 2\nminmax\nenable histogram minmax\ndraw src\nreport_histogram h\nreport_minmax m\n",
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
        .args(["run", prog.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tables = &v["frames"][0]["tables"];
    assert_eq!(tables[0]["name"], "h");
    assert_eq!(tables[0]["kind"], "histogram");
    // Codes 0, 85, 170, 255 into 2 bins: round(q/255) → 0, 0, 1, 1.
    assert_eq!(
        tables[0]["rows"],
        serde_json::json!([[2.0, 2.0, 2.0, 2.0], [2.0, 2.0, 2.0, 2.0]])
    );
    assert_eq!(
        tables[1]["rows"],
        serde_json::json!([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    );
    let text = std::process::Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
        .args(["run", prog.to_str().unwrap(), "--reports"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("h = histogram (2 rows of r g b a)") && text.contains("  max: 1 1 1 1"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bulk_read_back_statements_print_and_read_back() {
    let src = "report_histogram h reset\nreport_minmax m";
    let p = compile(src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let text = print_program(&p);
    assert!(
        text.contains("report_histogram h reset") && text.contains("report_minmax m"),
        "{text}"
    );
    let again = compile(&text, Path::new("p.pipe"), &CompileOptions::default()).unwrap();
    assert_eq!(p.instrs.len(), again.instrs.len());
    assert!(
        p.instrs
            .iter()
            .zip(&again.instrs)
            .all(|(a, b)| a.instr == b.instr)
    );
    let d = compile(
        "report_minmax",
        Path::new("t.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_err();
    assert!(
        d.0[0].message.contains("report's name"),
        "{}",
        d.0[0].message
    );
    let d = compile(
        "report_minmax m later",
        Path::new("t.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_err();
    assert_eq!((d.0[0].line, d.0[0].col), (1, 17), "{}", d.0[0].message);
}

// ---- float pixel data ----------------------------------------------------------------------

fn write_exr(path: &Path, w: u32, h: u32, px: &[[f32; 4]]) {
    let buf = image::Rgba32FImage::from_fn(w, h, |x, y| image::Rgba(px[(y * w + x) as usize]));
    image::DynamicImage::ImageRgba32F(buf)
        .save_with_format(path, image::ImageFormat::OpenExr)
        .unwrap();
}

fn read_exr(path: &Path) -> Vec<[f32; 4]> {
    let img = image::open(path).unwrap().to_rgba32f();
    img.pixels().map(|p| p.0).collect()
}

/// Values a 16-bit detour would change (0.1, 1/3), and values outside [0,1] that GL does not
/// clamp on input (GL 1.2.1 §3.6.4).
const FLOATS: [[f32; 4]; 3] = [
    [0.1, 1.0 / 3.0, 0.7, 1.0],
    [1.75, -0.25, 3.0e-3, 0.5],
    [123.5, 0.0, 1.0e-7, 2.0],
];

/// EXR in, EXR out, bit for bit in `f32` and `ideal`: a float file loads as its f32 values
/// (no 16-bit samples on the way) and keeps values outside [0,1]; the pipeline sees them
/// unclamped (R·0.5 of 1.75 is 0.875 in minmax). A unorm profile clamps and rounds them.
#[test]
fn float_exr_round_trip() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-exr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("in.exr");
    write_exr(&input, 3, 1, &FLOATS);
    for profile in ["f32", "ideal"] {
        let out = dir.join(format!("out-{profile}.exr"));
        let src = format!(
            "image src = load \"{}\"\nsave src \"{}\"\nimage fb = new 3 1\ntarget fb\nminmax\nenable minmax\n\
             pixel_transfer red_scale 0.5\ndraw src\nreport_minmax mm",
            input.display(),
            out.display()
        );
        let p = Profile::parse(profile).unwrap();
        let prog = compile(&src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
        let mut m = AnyMachine::new(&p);
        m.run(&prog).unwrap_or_else(|e| panic!("{profile}: {e}"));
        let back = read_exr(&out);
        for (a, b) in back.iter().zip(&FLOATS) {
            assert_eq!(
                a.map(f32::to_bits),
                b.map(f32::to_bits),
                "{profile}: {a:?} vs {b:?}"
            );
        }
        let mm = &m.tables()[0].rows;
        assert_eq!(mm[1][0], 123.5 * 0.5, "{profile}");
        assert_eq!(mm[0][1], -0.25, "{profile}: G's minimum is kept below 0");
    }
    // gl16: clamped to [0,1] and rounded to 16 bits, as every unorm store.
    let m = run("gl16", &format!("image src = load \"{}\"", input.display()));
    let img = image(&m, "src");
    assert_eq!(img.data[1][0], 1.0);
    assert_eq!(img.data[1][1], 0.0);
    assert_eq!(img.data[0][0], (0.1f32 as f64 * 65535.0).round() / 65535.0);
    // A NaN in the file is refused, naming the pixel.
    let bad = dir.join("nan.exr");
    write_exr(&bad, 2, 1, &[[0.0; 4], [0.0, f32::NAN, 0.0, 1.0]]);
    let e = run_err("f32", &format!("image src = load \"{}\"", bad.display()));
    assert!(
        e.contains("pixel (1, 0) component 1") && e.contains("test.pipe:1:1"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Inline pixels: given as glDrawPixels takes GL_FLOAT data, expanded to RGBA by format
/// (§3.6.4), unclamped in float profiles, clamped and rounded in unorm ones.
#[test]
fn inline_float_pixels() {
    let src = "image p = pixels 2 1 [0.1 1.5 -0.5 1, 0.25 0.5 0.75 0]\n\
               image l = pixels 1 2 luminance [0.3, 2]\nimage la = pixels 1 1 luminance_alpha [0.3 0.6]\n\
               image a = pixels 1 1 alpha [0.4]\nimage c = pixels 1 1 rgb [0.1 0.2 0.3]";
    let m = run("ideal", src);
    assert_eq!(
        image(&m, "p").data,
        vec![[0.1, 1.5, -0.5, 1.0], [0.25, 0.5, 0.75, 0.0]]
    );
    assert_eq!(
        image(&m, "l").data,
        vec![[0.3, 0.3, 0.3, 1.0], [2.0, 2.0, 2.0, 1.0]]
    );
    assert_eq!(image(&m, "la").data[0], [0.3, 0.3, 0.3, 0.6]);
    assert_eq!(image(&m, "a").data[0], [0.0, 0.0, 0.0, 0.4]);
    assert_eq!(image(&m, "c").data[0], [0.1, 0.2, 0.3, 1.0]);
    let m = run("f32", src);
    assert_eq!(image(&m, "p").data[0][0], 0.1f32 as f64);
    let m = run("gl8", src);
    assert_eq!(codes(&image(&m, "p"), 1), [255, 128]);
    assert_eq!(codes(&image(&m, "p"), 2), [0, 191]);
    // Errors: counts, formats, sizes, values.
    for (bad, want) in [
        ("image p = pixels 2 1 [0 0 0 1]", "needs 8 values"),
        ("image p = pixels 1 1 intensity [0]", "no intensity format"),
        (
            "image p = pixels 1 1 rgba \"f.png\"",
            "expected a list of pixels",
        ),
        (
            "image q = new 2 2\nimage p = pixels width(q) 1 [0 0 0 1, 0 0 0 1]",
            "known at compile time",
        ),
    ] {
        let d = compile(bad, Path::new("t.pipe"), &CompileOptions::default()).unwrap_err();
        assert!(d.0[0].message.contains(want), "{bad}: {}", d.0[0].message);
    }
    let e = run_err("f32", "image p = pixels 1 1 [0 2e7 0 1]");
    assert!(
        e.contains("pixel 0") && e.contains("not a float pixel value"),
        "{e}"
    );
    // Printed and read back.
    let p = compile(src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
    let text = print_program(&p);
    let again = compile(&text, Path::new("p.pipe"), &CompileOptions::default()).unwrap();
    assert!(
        p.instrs
            .iter()
            .zip(&again.instrs)
            .all(|(a, b)| a.instr == b.instr),
        "{text}"
    );
}

/// A histogram that sinks its pixels ends pixel transfer: minmax, after it, sees nothing
/// (GL 1.2.1 §3.6.5); without the sink it sees them.
#[test]
fn a_histogram_sink_keeps_pixels_from_minmax() {
    let run = |sink: &str| {
        let src = format!(
            "image a = new 2 2 color 0.25 0.5 0.75 1\nimage fb = new 2 2\ntarget fb\n\
             histogram 16 {sink}\nminmax\nenable histogram minmax\ndraw a\n\
             report seen = minmax_max(r)\n"
        );
        let p = compile(&src, Path::new("t.pipe"), &CompileOptions::default()).unwrap();
        fixedpipe::vm::run::run_in_memory(&fixedpipe::precision::Profile::ideal(), &p)
            .map(|m| m.reports()[0].1)
            .map_err(|e| e.to_string())
    };
    assert_eq!(run("").unwrap(), 0.25);
    let e = run("sink").unwrap_err();
    assert!(e.contains("minmax"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// `waves … split hi` and `split lo` carry one height in two stores: in unormN (C = 2ᴺ − 1
    /// codes) hi is the code at or below the encoded value v, lo ∈ [0,1] the rest in codes, and
    /// hi + lo/C is v to within half a code of a code (1/(2C²)), against the whole value in f64
    /// (`ideal`, where hi is v itself and lo is 0).
    #[test]
    fn a_split_height_is_the_whole_height_to_a_code_of_a_code(
        offset in 0.05f64..0.95, amp in 0.0f64..0.04, m in -3i32..4, n in -3i32..4, phase in 0.0f64..6.3,
    ) {
        let src = format!(
            "image whole = waves 9 7 scale 1 offset {offset} {{ wave {amp} {m} {n} {phase} }}\n\
             image hi = waves 9 7 scale 1 offset {offset} split hi {{ wave {amp} {m} {n} {phase} }}\n\
             image lo = waves 9 7 scale 1 offset {offset} split lo {{ wave {amp} {m} {n} {phase} }}\n");
        let exact = image(&run("ideal", &src), "whole");
        let m_ideal = run("ideal", &src);
        for (k, p) in image(&m_ideal, "hi").data.iter().enumerate() {
            prop_assert_eq!(p[0], exact.data[k][0]);
            prop_assert_eq!(image(&m_ideal, "lo").data[k][0], 0.0);
        }
        // The integer presets, and a float profile whose transfer store is an emulated unorm8
        // grid (f32 samples: their own rounding, 6e-8, is the tolerance there).
        for (profile, bits, tol) in [("gl8", 8, 1e-12), ("gl10", 10, 1e-12), ("gl12", 12, 1e-12),
                                     ("gl16", 16, 1e-12), ("f32,transfer=unorm8", 8, 1e-6)] {
            let c = ((1u32 << bits) - 1) as f64;
            let mm = run(profile, &src);
            let (hi, lo) = (image(&mm, "hi"), image(&mm, "lo"));
            for k in 0..exact.data.len() {
                let v = exact.data[k][0];
                let (h, l) = (hi.data[k][0], lo.data[k][0]);
                prop_assert!((h * c - (h * c).round()).abs() < 1e3 * tol, "{profile}: hi {h} is not a code");
                prop_assert!(h <= v + tol && v - h < 1.0 / c + tol, "{profile}: hi {h} for v {v}");
                prop_assert!((0.0..=1.0).contains(&l));
                let err = (h + l / c - v).abs();
                prop_assert!(err <= 0.5 / (c * c) + tol, "{profile}: hi + lo/C off v {v} by {err:e}");
            }
        }
    }
}
