//! Running a pipeline program on an image in memory, from Rust: a 3×3 box blur (a GL 1.2
//! convolution) applied to a generated test card, under the 8-bit profile and exactly, and the
//! two compared. No file is read or written.
//!
//!     cargo run --release --example filter_in_memory

use fixedpipe::compare::compare;
use fixedpipe::image::HostImage;
use fixedpipe::lang::{CompileOptions, compile};
use fixedpipe::precision::Profile;
use fixedpipe::vm::run::AnyMachine;
use std::path::Path;

/// The program names its input `src` and loads it from a file by default; the host replaces
/// the file with an image of its own (`provide_image`), so the program also runs as is with
/// `fixedpipe run blur.pipe --input src=photo.png`.
const BLUR: &str = r#"
image src = load "input.png"
image out = new 64 48 color 0 0 0 1
target out
kernel box = kernel 3 3 rgb { 1 / 9 }
convolution_filter convolution_2d box
convolution_border replicate_border
enable convolution_2d
draw src
save out "blurred.png"
"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A test card: a diagonal ramp with a bright square.
    let mut card = HostImage::new(64, 48);
    for y in 0..48 {
        for x in 0..64 {
            let v = if (20..30).contains(&x) && (15..25).contains(&y) {
                1.0
            } else {
                (x + y) as f64 / 110.0
            };
            card.data[(y * 64 + x) as usize] = [v, v * 0.5, 1.0 - v, 1.0];
        }
    }
    let program = compile(BLUR, Path::new("blur.pipe"), &CompileOptions::default())
        .map_err(|d| d.to_string())?;
    let mut results = Vec::new();
    for name in ["gl8", "ideal"] {
        let mut m = AnyMachine::new(&Profile::parse(name)?);
        m.set_write_files(false); // keep the result in memory
        m.provide_image("src", card.clone());
        m.run(&program).map_err(|e| e.to_string())?;
        results.push(m.host_image("out").expect("the program defines `out`"));
    }
    let c = compare(&results[0], &results[1], 0.0)?;
    println!(
        "gl8 against ideal: max {:.2} LSB, RMS {:.3} LSB, {} of {} pixels differ",
        c.max_lsb,
        c.rms_lsb,
        c.differing_pixels,
        64 * 48
    );
    // At the square's centre the blur leaves 1 (all nine taps are 1): exact in both.
    assert_eq!(results[0].at(25, 20)[0], 1.0);
    Ok(())
}
