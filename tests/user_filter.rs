//! The docs/testing.md example for image programs, run in CI: a user's own filter (a 3×3 box
//! blur) checked over random images from `fixedpipe::testing::host_image`, handed to the
//! program in memory with `provide_image`.
//!
//! Laws: in `ideal` every output value lies between the smallest and the largest value of its
//! 3×3 neighbourhood (a blur with non-negative weights summing to 1 cannot leave that range),
//! and the 8-bit machine stays within 1 LSB of `ideal` (nine taps of 1/9 in s8.12, one rounding
//! of the result).

use fixedpipe::compare::compare_mask;
use fixedpipe::image::HostImage;
use fixedpipe::lang::{CompileOptions, compile};
use fixedpipe::precision::Profile;
use fixedpipe::testing::host_image;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::AnyMachine;
use proptest::prelude::*;
use std::path::Path;

/// The user's program, for an image of `w`×`h` (the size is a param, as a real program would
/// declare it; `--input src=photo.png` runs it on a file).
fn blur(w: u32, h: u32) -> Program {
    let src = format!(
        "param w = {w}\nparam h = {h}\nimage src = load \"in.png\"\nimage out = new w h\n\
         target out\nkernel box = kernel 3 3 rgba {{ 1 / 9 }}\nconvolution_filter convolution_2d box\n\
         convolution_border replicate_border\nenable convolution_2d\ndraw src\nsave out \"out.png\"\n"
    );
    compile(&src, Path::new("blur.pipe"), &CompileOptions::default()).unwrap()
}

fn run(profile: &str, img: &HostImage) -> HostImage {
    let mut m = AnyMachine::new(&Profile::parse(profile).unwrap());
    m.set_write_files(false);
    m.provide_image("src", img.clone());
    m.run(&blur(img.width, img.height)).unwrap();
    m.host_image("out").unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn the_blur_stays_inside_its_neighbourhood(img in host_image(12)) {
        let out = run("ideal", &img);
        let (w, h) = (img.width as i64, img.height as i64);
        for y in 0..h {
            for x in 0..w {
                for c in 0..4 {
                    // replicate_border: the neighbourhood is clamped to the image.
                    let around = (-1..=1).flat_map(|j| (-1..=1).map(move |i| (i, j))).map(|(i, j)| {
                        img.at((x + i).clamp(0, w - 1) as u32, (y + j).clamp(0, h - 1) as u32)[c]
                    });
                    let (lo, hi) = around.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
                    let v = out.at(x as u32, y as u32)[c];
                    prop_assert!(v >= lo - 1e-12 && v <= hi + 1e-12, "({x}, {y}) channel {c}: {v} outside [{lo}, {hi}]");
                }
            }
        }
    }

    #[test]
    fn the_8_bit_machine_is_within_one_lsb(img in host_image(12)) {
        let c = compare_mask(&run("gl8", &img), &run("ideal", &img), 0.0, [true; 4]).unwrap();
        prop_assert!(c.max_lsb <= 1.0 + 1e-9, "{} LSB", c.max_lsb);
    }
}

/// The law is not vacuous: a filter whose weights sum past 1 breaks it.
#[test]
fn the_neighbourhood_law_catches_a_gain() {
    let mut img = HostImage::new(3, 3);
    img.data.iter_mut().for_each(|p| *p = [0.3, 0.3, 0.3, 1.0]);
    let src = "image src = load \"in.png\"\nimage out = new 3 3\ntarget out\n\
        kernel k = kernel 3 3 rgba { 2 / 9 }\nconvolution_filter convolution_2d k\n\
        convolution_border replicate_border\nenable convolution_2d\ndraw src\n";
    let prog = compile(src, Path::new("gain.pipe"), &CompileOptions::default()).unwrap();
    let mut m = AnyMachine::new(&Profile::ideal());
    m.provide_image("src", img.clone());
    m.run(&prog).unwrap();
    let v = m.host_image("out").unwrap().at(1, 1)[0];
    assert!(
        (v - 0.6).abs() < 1e-12,
        "{v}: above the neighbourhood's 0.3, so the law fails"
    );
}
