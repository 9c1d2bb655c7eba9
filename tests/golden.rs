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
use std::path::{Path, PathBuf};

const PROFILES: [(&str, u16); 3] = [("gl8", 0), ("gl12", 0), ("f32", 1)];

/// Decoded samples of a PNG at its own bit depth (as u16), with its size.
fn samples(path: &Path) -> (u32, u32, Vec<u16>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h) = (img.width(), img.height());
    let data = match img {
        image::DynamicImage::ImageRgba16(_) | image::DynamicImage::ImageRgb16(_) => {
            img.to_rgba16().into_raw()
        }
        _ => img
            .to_rgba8()
            .into_raw()
            .into_iter()
            .map(u16::from)
            .collect(),
    };
    (w, h, data)
}

/// The largest per-sample difference and how many samples differ, or why they cannot be compared.
fn difference(a: &(u32, u32, Vec<u16>), b: &(u32, u32, Vec<u16>)) -> Result<(u16, usize), String> {
    if (a.0, a.1) != (b.0, b.1) || a.2.len() != b.2.len() {
        return Err(format!("{}×{} against {}×{}", a.0, a.1, b.0, b.1));
    }
    let mut worst = 0;
    let mut count = 0;
    for (x, y) in a.2.iter().zip(&b.2) {
        let d = x.abs_diff(*y);
        if d > 0 {
            count += 1;
            worst = worst.max(d);
        }
    }
    Ok((worst, count))
}

/// The shipped programs and the params a golden run gives them.
fn programs() -> Vec<(String, Vec<String>)> {
    let mut out: Vec<(String, Vec<String>)> = std::fs::read_dir(root().join("programs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "pipe"))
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
        .collect();
    out.sort();
    out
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
            let mut made: Vec<PathBuf> = std::fs::read_dir(&out)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|x| x == "png"))
                .collect();
            made.sort();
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
                match difference(&samples(m), &samples(g)) {
                    Ok((worst, count)) => {
                        println!(
                            "{name} {profile} {}: {count} samples differ, at most {worst}",
                            m.file_name().unwrap().to_string_lossy()
                        );
                        if worst > tolerance {
                            failures.push(format!(
                                "{name} {profile} {}: {count} samples differ, by up to {worst} \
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

/// The comparator itself: a one-LSB change in any channel of any pixel is seen, at 8 and at 16
/// bits, and a size change is an error rather than a pass.
#[test]
fn the_golden_comparator_sees_one_lsb() {
    let base = (3, 2, (0..24).map(|i| (i * 10) as u16).collect::<Vec<_>>());
    assert_eq!(difference(&base, &base), Ok((0, 0)));
    for k in 0..base.2.len() {
        for delta in [1i32, -1] {
            let mut other = base.clone();
            other.2[k] = (other.2[k] as i32 + delta).clamp(0, 65535) as u16;
            if other.2[k] == base.2[k] {
                continue;
            }
            assert_eq!(difference(&base, &other), Ok((1, 1)), "sample {k}");
        }
    }
    let smaller = (2, 2, base.2[..16].to_vec());
    assert!(difference(&base, &smaller).is_err());
    // Through real files: an 8-bit PNG with one channel of one pixel moved by 1.
    let d = common::scratch("golden-comparator");
    let mut img = image::RgbaImage::from_pixel(4, 4, image::Rgba([10, 200, 30, 255]));
    img.save(d.join("a.png")).unwrap();
    img.get_pixel_mut(2, 3).0[2] = 31;
    img.save(d.join("b.png")).unwrap();
    assert_eq!(
        difference(&samples(&d.join("a.png")), &samples(&d.join("b.png"))),
        Ok((1, 1))
    );
}
