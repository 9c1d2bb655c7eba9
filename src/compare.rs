//! Comparing two images: the numbers every cross-check and precision study reports.
//!
//! Errors are in 8-bit LSBs (|a − b|·255) over all four channels, so a one-LSB change in any
//! channel of an 8-bit image is always seen (see the tests).

use crate::image::HostImage;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    pub width: u32,
    pub height: u32,
    /// Largest |a − b| in 8-bit LSBs over every pixel and channel.
    pub max_lsb: f64,
    /// Root mean square of |a − b| in 8-bit LSBs over every pixel and channel.
    pub rms_lsb: f64,
    /// 10·log10(1 / MSE) with values in [0,1]; infinite when the images are equal.
    pub psnr_db: f64,
    /// −log₂(RMS error in units of the full range): how many bits agree.
    pub effective_bits: f64,
    /// Pixels where any channel differs by more than `tolerance`.
    pub differing_pixels: u64,
    /// The first differing pixel (row-major), with both values.
    pub first_difference: Option<FirstDifference>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FirstDifference {
    pub x: u32,
    pub y: u32,
    pub a: [f64; 4],
    pub b: [f64; 4],
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot compare a {0}×{1} image with a {2}×{3} image")]
pub struct SizeMismatch(pub u32, pub u32, pub u32, pub u32);

/// Compares `a` with `b` (the reference), channel by channel.
/// `tolerance` (in value units) decides what counts as a differing pixel; 0 means any difference.
pub fn compare(a: &HostImage, b: &HostImage, tolerance: f64) -> Result<Comparison, SizeMismatch> {
    compare_channels(a, b, tolerance, 4)
}

/// Like [`compare`], over the first `channels` channels only (e.g. 3 for RGB data).
pub fn compare_channels(
    a: &HostImage,
    b: &HostImage,
    tolerance: f64,
    channels: usize,
) -> Result<Comparison, SizeMismatch> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SizeMismatch(a.width, a.height, b.width, b.height));
    }
    let mut max: f64 = 0.0;
    let mut sum_sq = 0.0;
    let mut differing = 0;
    let mut first = None;
    for (k, (pa, pb)) in a.data.iter().zip(&b.data).enumerate() {
        let mut differs = false;
        for c in 0..channels {
            let d = (pa[c] - pb[c]).abs();
            // NaN counts as the largest possible difference, never as agreement.
            let d = if d.is_nan() { f64::INFINITY } else { d };
            max = max.max(d);
            sum_sq += d * d;
            differs |= d > tolerance;
        }
        if differs {
            differing += 1;
            if first.is_none() {
                let w = a.width as usize;
                first = Some(FirstDifference {
                    x: (k % w) as u32,
                    y: (k / w) as u32,
                    a: *pa,
                    b: *pb,
                });
            }
        }
    }
    let n = (a.data.len() * channels).max(1) as f64;
    let mse = sum_sq / n;
    Ok(Comparison {
        width: a.width,
        height: a.height,
        max_lsb: max * 255.0,
        rms_lsb: mse.sqrt() * 255.0,
        psnr_db: if mse == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (1.0 / mse).log10()
        },
        effective_bits: if mse == 0.0 {
            f64::INFINITY
        } else {
            -mse.sqrt().log2()
        },
        differing_pixels: differing,
        first_difference: first,
    })
}

/// A side-by-side picture: A | B | error heat map (black = equal, through red to yellow at
/// `full_scale_lsb` or more).
pub fn picture(
    a: &HostImage,
    b: &HostImage,
    full_scale_lsb: f64,
) -> Result<HostImage, SizeMismatch> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SizeMismatch(a.width, a.height, b.width, b.height));
    }
    let (w, h) = (a.width, a.height);
    let mut out = HostImage::new(3 * w, h);
    for y in 0..h {
        for x in 0..w {
            let (pa, pb) = (a.at(x, y), b.at(x, y));
            let d = (0..4)
                .map(|c| (pa[c] - pb[c]).abs() * 255.0)
                .fold(0.0, f64::max);
            let t = (d / full_scale_lsb.max(1e-12)).clamp(0.0, 1.0);
            let heat = [(2.0 * t).min(1.0), (2.0 * t - 1.0).max(0.0), 0.0, 1.0];
            let row = (y * 3 * w) as usize;
            out.data[row + x as usize] = [pa[0], pa[1], pa[2], 1.0];
            out.data[row + (w + x) as usize] = [pb[0], pb[1], pb[2], 1.0];
            out.data[row + (2 * w + x) as usize] = heat;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img() -> HostImage {
        let mut i = HostImage::new(5, 3);
        for (k, p) in i.data.iter_mut().enumerate() {
            *p = [(k % 7) as f64 / 255.0, (k % 3) as f64 / 255.0, 0.5, 1.0];
        }
        i
    }

    #[test]
    fn identical_images_compare_equal() {
        let c = compare(&img(), &img(), 0.0).unwrap();
        assert_eq!(c.max_lsb, 0.0);
        assert_eq!(c.differing_pixels, 0);
        assert!(c.psnr_db.is_infinite());
    }

    #[test]
    fn one_lsb_in_any_channel_of_any_pixel_is_caught() {
        for k in [0usize, 7, 14] {
            for c in 0..4 {
                let mut b = img();
                b.data[k][c] += if b.data[k][c] >= 1.0 {
                    -1.0 / 255.0
                } else {
                    1.0 / 255.0
                };
                let r = compare(&img(), &b, 0.0).unwrap();
                assert_eq!(r.differing_pixels, 1, "pixel {k} channel {c}");
                assert!((r.max_lsb - 1.0).abs() < 1e-9);
                let f = r.first_difference.unwrap();
                assert_eq!((f.x as usize, f.y as usize), (k % 5, k / 5));
                assert!(r.rms_lsb > 0.0 && r.psnr_db.is_finite());
            }
        }
    }

    #[test]
    fn nan_is_a_difference_and_sizes_must_match() {
        let mut b = img();
        b.data[3][1] = f64::NAN;
        let r = compare(&img(), &b, 0.5).unwrap();
        assert_eq!(r.differing_pixels, 1);
        assert!(r.max_lsb.is_infinite());
        assert!(compare(&img(), &HostImage::new(5, 2), 0.0).is_err());
    }

    #[test]
    fn picture_is_three_panels() {
        let mut b = img();
        b.data[0][0] = 1.0;
        let p = picture(&img(), &b, 4.0).unwrap();
        assert_eq!((p.width, p.height), (15, 3));
        assert_eq!(p.at(10, 0)[0], 1.0); // hot where they differ
        assert_eq!(p.at(11, 0)[0], 0.0); // black where equal
    }
}
