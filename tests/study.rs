//! Precision studies (docs/precision.md): attribution on programs whose loss is known, the error
//! of caustics.pipe against precision, and the `study` command's outputs.

use fixedpipe::lang::{self, CompileOptions, ParamValue};
use fixedpipe::precision::Profile;
use fixedpipe::study::{self, Attribution, Grouping};
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::run_in_memory;
use std::path::Path;
use std::process::Command;

fn compile_src(src: &str) -> Program {
    lang::compile(
        src,
        Path::new("study_test.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_or_else(|d| panic!("{d}"))
}

fn caustics(overrides: &[(&str, f64)]) -> Program {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe");
    let opts = CompileOptions {
        overrides: overrides
            .iter()
            .map(|(n, v)| (n.to_string(), ParamValue::Num(*v)))
            .collect(),
        ..Default::default()
    };
    lang::compile_file(&path, &opts).unwrap_or_else(|d| panic!("{d}"))
}

/// The image the program saves last, with its save's encoding.
fn output(profile: &Profile, prog: &Program) -> study::Output {
    let m = run_in_memory(profile, prog).unwrap();
    let s = m.saved().last().unwrap();
    study::Output {
        image: m.host_image(&s.image).unwrap(),
        scale: s.scale,
        bias: s.bias,
    }
}

fn attribute(profile: &str, prog: &Program, by: Grouping) -> Attribution {
    let p = Profile::parse(profile).unwrap();
    let reference = output(&Profile::ideal(), prog);
    let actual = output(&p, prog);
    study::attribute(&p, prog, by, &reference, &actual, || {}).unwrap()
}

fn unit<'a>(a: &'a Attribution, name: &str) -> &'a study::UnitError {
    a.units.iter().find(|u| u.unit == name).unwrap()
}

/// Three lossless stages around one lossy one. The input is a ramp x = i/15, exact on every
/// unorm grid used here (15 divides 2⁸−1, 2¹²−1 and 2¹⁶−1); "swap" and "swap back" permute channels with 0/1 matrices (exact in every
/// format); only "lossy" computes 0.7·x + 0.1, which rounds (its coefficients too, in s8.F).
const KNOWN_LOSSY: &str = r#"
stage "input" {
  image src = ramp_x 16 4
  image a = new 16 4 color 0 0 0 1
  image b = new 16 4 color 0 0 0 1
  image c = new 16 4 color 0 0 0 1
}
stage "swap" {
  target a
  color_matrix [0 1 0 0   1 0 0 0   0 0 1 0   0 0 0 1]
  draw src
  color_matrix identity
}
stage "lossy" {
  target b
  pixel_transfer scale 0.7 0.7 0.7 1 bias 0.1 0.1 0.1 0
  draw a
  pixel_transfer scale 1 1 1 1 bias 0 0 0 0
}
stage "swap back" {
  target c
  color_matrix [0 1 0 0   1 0 0 0   0 0 1 0   0 0 0 1]
  draw b
  color_matrix identity
  save c "c.png"
}
"#;

#[test]
fn the_only_lossy_stage_gets_at_least_90_percent_of_the_error() {
    let prog = compile_src(KNOWN_LOSSY);
    for profile in ["gl8", "gl12", "spec"] {
        let a = attribute(profile, &prog, Grouping::Stage);
        let names: Vec<&str> = a.units.iter().map(|u| u.unit.as_str()).collect();
        assert_eq!(names, ["input", "swap", "lossy", "swap back"], "{profile}");
        let l = unit(&a, "lossy");
        assert!(
            a.actual_rms_lsb > 0.0,
            "{profile}: the profile loses nothing?"
        );
        // Two readings of "90 % of the error": the mean-square error the stage adds to those
        // before it, and its error alone against the profile's own (integer-path) RMS.
        assert!(
            l.incremental_share >= 0.9,
            "{profile}: {}",
            l.incremental_share
        );
        assert!(
            l.alone_rms_lsb >= 0.9 * a.actual_rms_lsb,
            "{profile}: lossy alone {} vs actual {}",
            l.alone_rms_lsb,
            a.actual_rms_lsb
        );
        // The exact stages add nothing. (Alone, "swap back" is given lossy's exact, off-grid
        // output and rounds it as it stores — the same rounding lossy does, counted twice; which
        // is why the incremental share is the one that answers "where is it lost".)
        // (Up to f64 rounding: the emulated grid stores k·(1/M), the ramp i/15.)
        for u in ["input", "swap"] {
            assert!(unit(&a, u).alone_rms_lsb < 1e-9, "{profile}: {u}");
        }
        for u in ["input", "swap", "swap back"] {
            assert!(
                unit(&a, u).incremental_share.abs() < 1e-9,
                "{profile}: {u} {:?}",
                unit(&a, u)
            );
        }
    }
    // By instruction: the lossy stage's draw carries the error.
    let a = attribute("gl8", &prog, Grouping::Instruction);
    let top = a
        .units
        .iter()
        .max_by(|x, y| x.incremental_share.total_cmp(&y.incremental_share))
        .unwrap();
    assert!(
        top.unit.ends_with(": draw") && top.incremental_share >= 0.9,
        "{top:?}"
    );
    let lossy_draw = prog
        .instrs
        .iter()
        .position(|li| {
            li.stage.as_deref() == Some("lossy")
                && matches!(li.instr, fixedpipe::vm::instr::Instr::Draw { .. })
        })
        .unwrap();
    assert!(top.unit.starts_with(&format!("#{lossy_draw} ")), "{top:?}");
    // Within one stage: that stage's instructions are units, the others stay whole stages.
    let (of, names) = study::units(&prog, &Grouping::Within(vec!["lossy".into()]));
    assert_eq!(names.first().map(String::as_str), Some("input"));
    assert_eq!(names.last().map(String::as_str), Some("swap back"));
    let lossy_instrs = prog
        .instrs
        .iter()
        .filter(|li| li.stage.as_deref() == Some("lossy"))
        .count();
    assert_eq!(names.len(), 3 + lossy_instrs);
    assert_eq!(of.len(), prog.instrs.len());
    assert!(names[of[lossy_draw]].ends_with(": draw"));
}

/// A linear chain: noise input, then three scale/bias stages with coefficients exact in s8.12
/// (multiples of 2⁻¹²) and ranges that never clamp ([0,1] → [0.0625, 0.8125] → [0.039, 0.883]
/// → [0.081, 0.820]).
const CHAIN: &str = r#"
stage "input" {
  image src = noise 64 64 seed 11
  image a = new 64 64 color 0 0 0 1
  image b = new 64 64 color 0 0 0 1
  image c = new 64 64 color 0 0 0 1
}
stage "s1" {
  target a
  pixel_transfer scale 0.75 0.75 0.75 1 bias 0.0625 0.0625 0.0625 0
  draw src
}
stage "s2" {
  target b
  pixel_transfer scale 1.125 1.125 1.125 1 bias -0.03125 -0.03125 -0.03125 0
  draw a
}
stage "s3" {
  target c
  pixel_transfer scale 0.875 0.875 0.875 1 bias 0.046875 0.046875 0.046875 0
  draw b
  save c "c.png"
}
"#;

#[test]
fn a_linear_chains_stage_errors_add_up_to_its_end_to_end_error() {
    // Without clamping the chain is affine, so the output error is exactly ε = Σₖ Gₖ δₖ: δₖ is
    // stage k's rounding error and Gₖ the product of the scales after it. Run alone, stage k
    // gives Eₖ = |Gₖ|·rms(δ'ₖ), δ'ₖ its rounding of exact inputs. Two consequences:
    //  * Minkowski: E ≤ Σ |Gₖ| rms(δₖ). rms(δₖ) and rms(δ'ₖ) are both the RMS of a rounding to
    //    the same grid, h/√12 for spread-out inputs; grid-aligned inputs make δₖ take a few
    //    discrete values (here multiples of 1/16 LSB: the scales are k/8), whose RMS differs from
    //    h/√12 by under 3 %. So E ≤ 1.03·Σ Eₖ.
    //  * Quadrature: E² = Σ Eₖ² + cross terms 2Σ_{j<k} ⟨Gⱼδⱼ, Gₖδₖ⟩. For independent errors
    //    each cross term has mean μⱼμₖGⱼGₖ (μ the mean rounding error, |μ| ≤ 1/16 LSB for
    //    these discrete patterns, so ≤ 2·(1/16)² ≈ 0.008 LSB² a pair, 6 pairs ≤ 0.047 LSB²) and
    //    a sampling spread of about (h²/12)/√N (N = 64²·3, so 0.8 % of h²/12 ≈ 0.0007 LSB²).
    //    Σ Eₖ² ≈ 4·h²/12 ≈ 0.33 LSB², so |E² − Σ Eₖ²| ≤ 0.047 + 5·√6·0.0007 ≈ 0.056 LSB² — we
    //    allow 0.25·Σ Eₖ² (0.083 LSB²), which also covers the 3 % RMS difference above.
    let prog = compile_src(CHAIN);
    for profile in ["gl8", "gl10"] {
        let a = attribute(profile, &prog, Grouping::Stage);
        let e = a.actual_rms_lsb;
        let sq: f64 = a.units.iter().map(|u| u.alone_rms_lsb.powi(2)).sum();
        let lin: f64 = a.units.iter().map(|u| u.alone_rms_lsb).sum();
        assert!(a.units.iter().all(|u| u.alone_rms_lsb > 0.0), "{a:?}");
        assert!(e <= 1.03 * lin, "{profile}: E {e} > 1.03·Σ {lin}");
        assert!(
            (e * e - sq).abs() <= 0.25 * sq,
            "{profile}: E² {} vs Σ Eₖ² {sq}",
            e * e
        );
        // The f64 emulation of the profile matches its integer run here (no texture weights,
        // no division), to float rounding.
        assert!(
            (a.emulated_rms_lsb - e).abs() <= 1e-6,
            "{profile}: emulated {} vs actual {e}",
            a.emulated_rms_lsb
        );
        // Cumulative errors end at the emulated total.
        assert_eq!(
            a.units.last().unwrap().cumulative_rms_lsb,
            a.emulated_rms_lsb
        );
    }
}

#[test]
fn caustics_error_falls_from_gl8_to_gl16() {
    // Every lossy format of glN is a grid of step 2⁻ᴺ (coefficients 2⁻⁽ᴺ⁺⁴⁾), so the error
    // scales as 2⁻ᴺ: 4× less for 2 more bits, 16× for 4. We require half of that at each step
    // (2× for gl8→gl10→gl12, 4× for gl12→gl16), which leaves room for the gather's non-linear
    // response to displaced photons; the sampling noise of an RMS over 64²·4 samples is under
    // 1 %, far inside that margin.
    let prog = caustics(&[("size", 64.0)]);
    let reference = output(&Profile::ideal(), &prog);
    let rms: Vec<f64> = ["gl8", "gl10", "gl12", "gl16"]
        .iter()
        .map(|p| {
            let out = output(&Profile::parse(p).unwrap(), &prog);
            fixedpipe::compare::compare(&out.in_encoding_of(&reference), &reference.image, 0.0)
                .unwrap()
                .rms_lsb
        })
        .collect();
    assert!(rms[0] > 0.0);
    for (k, need) in [(0usize, 2.0), (1, 2.0), (2, 4.0)] {
        assert!(
            rms[k + 1] * need <= rms[k],
            "RMS {rms:?}: step {k} falls by less than {need}×"
        );
    }
}

#[test]
fn the_study_command_writes_its_tables_and_figures() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-study-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prog = dir.join("chain.pipe");
    std::fs::write(&prog, CHAIN).unwrap();
    let out = dir.join("out");
    let bin = env!("CARGO_BIN_EXE_fixedpipe");
    let r = Command::new(bin)
        .args(["study", prog.to_str().unwrap()])
        .args(["--profiles", "gl8,gl12,table=unorm8,ideal", "--runs", "1"])
        .args(["--out", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["profile"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["gl8", "gl12,table=unorm8", "ideal"]);
    assert_eq!(rows[2]["rms_lsb"], 0.0);
    assert_eq!(rows[2]["pareto"], true); // nothing beats exact on error
    assert!(rows[0]["rms_lsb"].as_f64().unwrap() > rows[1]["rms_lsb"].as_f64().unwrap());
    assert_eq!(v["attributions"].as_array().unwrap().len(), 2);
    for f in [
        "study.csv",
        "study.json",
        "error_vs_time_64x64.png",
        "attribution_gl8.png",
        "heat_gl8_baseline_64x64.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The heat map: three 64² panels and the colour bar, drawn 4× (at least 256 pixels tall),
    // at the study's one stated scale.
    let heat = image::open(out.join("heat_gl8_baseline_64x64.png")).unwrap();
    assert_eq!((heat.width(), heat.height()), (3 * 64 * 4, (64 + 4) * 4));
    let scale = v["heat_scale_lsb"].as_f64().unwrap();
    assert!(
        scale >= rows[0]["own_max_lsb"].as_f64().unwrap() - 1e-9 && scale >= 1.0,
        "{scale}"
    );
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}"); // header + 3 rows
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .starts_with("variant,width,height,profile")
            && csv.lines().next().unwrap().ends_with(",pareto,clamped")
    );
    // Bad input: a clear error naming the offending value, exit code 2.
    for (args, needle) in [
        (vec!["--profiles", "gl9"], "gl9"),
        (vec!["--sizes", "12x"], "12x"),
        (vec!["--variant", "fused"], "fused"),
        (vec!["--runs", "0"], "--runs"),
        (vec!["--within", "no such stage"], "no such stage"),
    ] {
        let r = Command::new(bin)
            .args(["study", prog.to_str().unwrap()])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A derivative whose negatives clamp before the post-convolution bias re-centres them (the
/// Sobel trap of glN: the convolution's output is stored in [0,1]) loses the same ~65 LSB at 8
/// and at 16 bits. The study says so — a warning in the markdown and in `--json` — while a
/// loss that is rounding (the same filter on a rising ramp, nothing negative) gets none.
#[test]
fn the_study_flags_error_that_does_not_fall_with_bits() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-study-bits-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_fixedpipe");
    let program = |taps: &str| {
        format!(
            "image src = ramp_x 64 4\nkernel d = kernel 3 1 luminance [{taps}]\n\
             image out = new 64 4 color 0 0 0 1\ntarget out\n\
             convolution_filter convolution_2d d\nconvolution_border replicate_border\nenable convolution_2d\n\
             pixel_transfer post_convolution_bias 0.5 0.5 0.5 0\ndraw src\nsave out \"o.png\"\n"
        )
    };
    let run = |name: &str, taps: &str| -> serde_json::Value {
        let prog = dir.join(name);
        std::fs::write(&prog, program(taps)).unwrap();
        let r = Command::new(bin)
            .args(["study", prog.to_str().unwrap()])
            .args([
                "--profiles",
                "gl8,gl12,gl16,ideal",
                "--runs",
                "1",
                "--attribute",
                "none",
                "--json",
            ])
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        serde_json::from_slice(&r.stdout).unwrap()
    };
    // [8, 0, −8] on a rising ramp: −16/63 per pixel, clamped to 0 before the +0.5.
    let clamped = run("falling.pipe", "8 0 -8");
    let w = clamped["warnings"].as_array().unwrap();
    assert_eq!(w.len(), 1, "{clamped}");
    // Every pixel's R, G and B (64 × 4 × 3) is negative after the convolution: gl8 clamps all
    // 768 in the transfer format, ideal (a float transfer) none; the warning says where.
    assert!(
        w[0].as_str().unwrap().contains("does not fall with bits")
            && w[0].as_str().unwrap().contains("768 (transfer 768)"),
        "{w:?}"
    );
    let clamped_in = |study: &serde_json::Value, profile: &str| -> serde_json::Value {
        study["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["profile"] == profile)
            .unwrap_or_else(|| panic!("no {profile} row in {study}"))["clamped"]
            .clone()
    };
    for p in ["gl8", "gl12", "gl16"] {
        let c = clamped_in(&clamped, p);
        assert_eq!(
            (c["total"].as_u64(), c["transfer"].as_u64()),
            (Some(768), Some(768)),
            "{p}: {c}"
        );
    }
    assert_eq!(clamped_in(&clamped, "ideal")["total"], 0);
    // [−8, 0, 8]: +0.25, nothing clamps; the loss is rounding and falls with bits.
    let rounding = run("rising.pipe", "-8 0 8");
    assert!(
        rounding["warnings"].as_array().unwrap().is_empty(),
        "{rounding}"
    );
    for p in ["gl8", "gl12", "gl16", "ideal"] {
        assert_eq!(clamped_in(&rounding, p)["total"], 0, "{p}: {rounding}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
