//! Golden images: every shipped program (programs/*.pipe, caustics.pipe at 64²) in gl8, gl12 and
//! f32, run through the binary, against the PNGs under tests/golden/<program>/<profile>/.
//!
//! Every other check in the suite is relative (CPU against GPU, a profile against `ideal`, a
//! program against a formula), so a change to a formula that moves both sides alike passes
//! them all; these images pin the bytes themselves. The fixed-point profiles must match exactly;
//! f32 within 1 LSB (an 8-bit rounding of an f32 value may fall either way of a tie on another
//! compiler or CPU).
//!
//! A change that is meant to move the output regenerates them, explicitly:
//!
//!     FIXEDPIPE_BLESS=1 cargo test --release --test golden
//!
//! and the new PNGs are reviewed as a diff (`fixedpipe compare OLD NEW --picture d.png`) before
//! they are committed.

mod common;

use common::{fixedpipe, root, text};
use fixedpipe::compare;
use fixedpipe::image::HostImage;
use std::path::{Path, PathBuf};

/// Each profile and how many 8-bit LSBs its images may differ by.
const PROFILES: [(&str, f64); 3] = [("gl8", 0.0), ("gl12", 0.0), ("f32", 1.0)];

/// The largest difference between two PNGs in 8-bit LSBs (a 16-bit step is 1/257 of one) and
/// how many pixels differ, by the project's own comparator ([`compare::compare`]), or why they
/// cannot be compared.
fn difference(a: &Path, b: &Path) -> Result<(f64, u64), String> {
    let load = |p: &Path| HostImage::load(p).map_err(|e| format!("{}: {e}", p.display()));
    let c = compare::compare(&load(a)?, &load(b)?, 0.0)
        .map_err(|m| format!("{}×{} against {}×{}", m.0, m.1, m.2, m.3))?;
    Ok((c.max_lsb, c.differing_pixels))
}

/// The shipped programs and the params a golden run gives them.
fn programs() -> Vec<(String, Vec<String>)> {
    common::files_with_extension(&root().join("programs"), "pipe")
        .into_iter()
        .map(|p| {
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            // The main job at 64² (a 256² frame in f32 takes seconds).
            let extra = if name == "caustics" {
                vec!["--set".to_string(), "size=64".to_string()]
            } else {
                Vec::new()
            };
            (name, extra)
        })
        .collect()
}

#[test]
fn every_shipped_program_matches_its_golden_images() {
    let bless = std::env::var_os("FIXEDPIPE_BLESS").is_some_and(|v| v == "1");
    let work = common::scratch("golden");
    let mut failures = Vec::new();
    let mut compared = 0;
    for (name, extra) in programs() {
        for (profile, tolerance) in PROFILES {
            let out = work.join(&name).join(profile);
            std::fs::create_dir_all(&out).unwrap();
            let prog = root().join("programs").join(format!("{name}.pipe"));
            let mut args = vec![
                "run".to_string(),
                prog.to_string_lossy().into_owned(),
                "-p".into(),
                profile.into(),
                "--out-dir".into(),
                out.to_string_lossy().into_owned(),
            ];
            args.extend(extra.iter().cloned());
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let o = fixedpipe(&args, &work);
            assert!(o.status.success(), "{name} {profile}: {}", text(&o));
            let golden = root().join("tests/golden").join(&name).join(profile);
            let made = common::files_with_extension(&out, "png");
            assert!(!made.is_empty(), "{name} {profile} saved no PNG");
            if bless {
                let _ = std::fs::remove_dir_all(&golden);
                std::fs::create_dir_all(&golden).unwrap();
                for m in &made {
                    std::fs::copy(m, golden.join(m.file_name().unwrap())).unwrap();
                }
                println!("blessed {}", golden.display());
                continue;
            }
            let mut expected: Vec<PathBuf> = std::fs::read_dir(&golden)
                .map(|d| d.map(|e| e.unwrap().path()).collect())
                .unwrap_or_default();
            expected.sort();
            let names = |v: &[PathBuf]| -> Vec<String> {
                v.iter()
                    .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
                    .collect()
            };
            if names(&made) != names(&expected) {
                failures.push(format!(
                    "{name} {profile}: saved {:?}, golden {:?} (FIXEDPIPE_BLESS=1 regenerates)",
                    names(&made),
                    names(&expected)
                ));
                continue;
            }
            for (m, g) in made.iter().zip(&expected) {
                compared += 1;
                match difference(m, g) {
                    Ok((worst, count)) => {
                        println!(
                            "{name} {profile} {}: {count} pixels differ, by at most {worst} LSB",
                            m.file_name().unwrap().to_string_lossy()
                        );
                        if worst > tolerance {
                            failures.push(format!(
                                "{name} {profile} {}: {count} pixels differ, by up to {worst} LSB \
                                 (allowed {tolerance})",
                                m.file_name().unwrap().to_string_lossy()
                            ));
                        }
                    }
                    Err(why) => failures.push(format!("{name} {profile}: {why}")),
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "golden images:\n{}",
        failures.join("\n")
    );
    if !bless {
        assert!(
            compared >= 8 * PROFILES.len(),
            "only {compared} images compared"
        );
    }
}

/// The comparator as the golden test uses it, through real PNGs: a one-LSB change in one channel
/// of one pixel is seen at 8 bits and one step at 16 bits, equal files are equal, and a size
/// change is an error rather than a pass.
#[test]
fn the_golden_comparator_sees_one_lsb() {
    let d = common::scratch("golden-comparator");
    let img = image::RgbaImage::from_pixel(4, 4, image::Rgba([10, 200, 30, 255]));
    img.save(d.join("a.png")).unwrap();
    assert_eq!(difference(&d.join("a.png"), &d.join("a.png")), Ok((0.0, 0)));
    for c in 0..4 {
        let mut other = img.clone();
        let v = &mut other.get_pixel_mut(2, 3).0[c];
        *v = if *v == 255 { 254 } else { *v + 1 };
        other.save(d.join("b.png")).unwrap();
        let (worst, count) = difference(&d.join("a.png"), &d.join("b.png")).unwrap();
        assert_eq!(count, 1, "channel {c}");
        assert!((worst - 1.0).abs() < 1e-9, "channel {c}: {worst}");
    }
    let wide = image::ImageBuffer::<image::Rgba<u16>, _>::from_pixel(
        4,
        4,
        image::Rgba([1000u16, 2000, 3000, 65535]),
    );
    wide.save(d.join("w.png")).unwrap();
    let mut step = wide.clone();
    step.get_pixel_mut(0, 0).0[1] += 1;
    step.save(d.join("s.png")).unwrap();
    let (worst, count) = difference(&d.join("w.png"), &d.join("s.png")).unwrap();
    assert_eq!(count, 1);
    assert!(worst > 0.0 && worst < 0.01, "one 16-bit step: {worst} LSB");
    image::RgbaImage::from_pixel(3, 4, image::Rgba([10, 200, 30, 255]))
        .save(d.join("c.png"))
        .unwrap();
    assert!(difference(&d.join("a.png"), &d.join("c.png")).is_err());
}
