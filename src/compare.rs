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
    /// The channels compared (a subset of `rgba`, in that order).
    pub channels: String,
    /// Largest |a − b| in 8-bit LSBs over every pixel and compared channel.
    pub max_lsb: f64,
    /// Root mean square of |a − b| in 8-bit LSBs over every pixel and compared channel.
    pub rms_lsb: f64,
    /// 10·log10(1 / MSE) with values in [0,1]; infinite when the images are equal.
    pub psnr_db: f64,
    /// −log₂(RMS error in units of the full range): how many bits agree.
    pub effective_bits: f64,
    /// Pixels where any compared channel differs by more than `tolerance`.
    pub differing_pixels: u64,
    /// The first differing pixel (row-major), with both values.
    pub first_difference: Option<FirstDifference>,
    /// Max and RMS of each of the four channels (alpha too, whether compared or not).
    pub per_channel: [ChannelStats; 4],
}

/// The error of one channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ChannelStats {
    pub max_lsb: f64,
    pub rms_lsb: f64,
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

/// The four channels.
pub const RGBA: [bool; 4] = [true; 4];

/// A channel set from its letters (`rgba`, `rgb`, `a`, …), or why not.
pub fn parse_channels(text: &str) -> Result<[bool; 4], String> {
    let mut mask = [false; 4];
    for ch in text.chars() {
        let k = "rgba"
            .find(ch.to_ascii_lowercase())
            .ok_or_else(|| format!("`{text}`: channels are letters of rgba, e.g. rgb"))?;
        if mask[k] {
            return Err(format!("`{text}`: `{ch}` is given twice"));
        }
        mask[k] = true;
    }
    if !mask.contains(&true) {
        return Err("no channel to compare; give some of rgba".into());
    }
    Ok(mask)
}

/// Re-expresses the colour channels of an image stored at `value = scale·stored + bias` in units
/// of `unit` (R, G, B become value/unit); alpha is kept as stored, since an encoding describes
/// the colour channels (as `run` reports it for a `save`).
pub fn decode_rgb(img: &mut HostImage, scale: f64, bias: f64, unit: f64) {
    if (scale, bias, unit) == (1.0, 0.0, 1.0) {
        return;
    }
    for p in img.data.iter_mut() {
        for v in p.iter_mut().take(3) {
            *v = (scale * *v + bias) / unit;
        }
    }
}

/// Compares `a` with `b` (the reference), channel by channel.
/// `tolerance` (in value units) decides what counts as a differing pixel; 0 means any difference.
pub fn compare(a: &HostImage, b: &HostImage, tolerance: f64) -> Result<Comparison, SizeMismatch> {
    compare_mask(a, b, tolerance, RGBA)
}

/// Like [`compare`], over the first `channels` channels only (e.g. 3 for RGB data).
pub fn compare_channels(
    a: &HostImage,
    b: &HostImage,
    tolerance: f64,
    channels: usize,
) -> Result<Comparison, SizeMismatch> {
    compare_mask(a, b, tolerance, std::array::from_fn(|c| c < channels))
}

/// Like [`compare`], over the channels set in `mask` (R, G, B, A). The totals (max, RMS,
/// PSNR, differing pixels) cover the masked channels; `per_channel` has all four.
pub fn compare_mask(
    a: &HostImage,
    b: &HostImage,
    tolerance: f64,
    mask: [bool; 4],
) -> Result<Comparison, SizeMismatch> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SizeMismatch(a.width, a.height, b.width, b.height));
    }
    let mut max = [0.0f64; 4];
    let mut sum_sq = [0.0f64; 4];
    let mut differing = 0;
    let mut first = None;
    for (k, (pa, pb)) in a.data.iter().zip(&b.data).enumerate() {
        let mut differs = false;
        for c in 0..4 {
            let d = (pa[c] - pb[c]).abs();
            // NaN counts as the largest possible difference, never as agreement.
            let d = if d.is_nan() { f64::INFINITY } else { d };
            max[c] = max[c].max(d);
            sum_sq[c] += d * d;
            differs |= mask[c] && d > tolerance;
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
    let px = a.data.len().max(1) as f64;
    let used = mask.iter().filter(|&&m| m).count().max(1) as f64;
    let mse = (0..4).filter(|&c| mask[c]).map(|c| sum_sq[c]).sum::<f64>() / (px * used);
    let total_max = (0..4)
        .filter(|&c| mask[c])
        .map(|c| max[c])
        .fold(0.0, f64::max);
    Ok(Comparison {
        width: a.width,
        height: a.height,
        channels: (0..4)
            .filter(|&c| mask[c])
            .map(|c| ['r', 'g', 'b', 'a'][c])
            .collect(),
        max_lsb: total_max * 255.0,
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
        per_channel: std::array::from_fn(|c| ChannelStats {
            max_lsb: max[c] * 255.0,
            rms_lsb: (sum_sq[c] / px).sqrt() * 255.0,
        }),
    })
}

/// The structural similarity (SSIM, Wang et al. 2004, as the `image-compare` crate computes
/// it on 8-bit RGB) of two images, their values clamped to [0, 1] and rounded to 8 bits: 1 for
/// identical images. A perceptual figure beside the LSB ones; it does not see alpha.
pub fn ssim(a: &HostImage, b: &HostImage) -> Result<f64, String> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SizeMismatch(a.width, a.height, b.width, b.height).to_string());
    }
    let rgb = |i: &HostImage| {
        image::RgbImage::from_fn(i.width, i.height, |x, y| {
            let p = i.at(x, y);
            image::Rgb([0, 1, 2].map(|c| (p[c].clamp(0.0, 1.0) * 255.0).round() as u8))
        })
    };
    image_compare::rgb_similarity_structure(
        &image_compare::Algorithm::MSSIMSimple,
        &rgb(a),
        &rgb(b),
    )
    .map(|s| s.score)
    .map_err(|e| e.to_string())
}

/// The heat map's colour for a difference `t` of its full scale (clamped to [0,1]): black at 0,
/// through red at ½ to yellow at 1 and beyond.
pub fn heat(t: f64) -> [f64; 4] {
    let t = t.clamp(0.0, 1.0);
    [(2.0 * t).min(1.0), (2.0 * t - 1.0).max(0.0), 0.0, 1.0]
}

/// Rows of the colour bar under the panels of [`picture`].
fn bar_rows(h: u32) -> u32 {
    (h / 16).max(4)
}

/// A side-by-side picture: A | B | error heat map, the heat map black where the images are
/// equal, through red to yellow at `full_scale_lsb` (8-bit LSBs, the largest difference over
/// the four channels) or more. The image panels show `gain`·value, clamped to [0,1] (a display
/// gain for dark images; the heat map always measures the values themselves). Under the heat
/// map is its colour bar: 0 at the left to `full_scale_lsb` at the right, with a white tick at
/// every quarter of the scale.
pub fn picture(
    a: &HostImage,
    b: &HostImage,
    full_scale_lsb: f64,
    gain: f64,
) -> Result<HostImage, SizeMismatch> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SizeMismatch(a.width, a.height, b.width, b.height));
    }
    let (w, h) = (a.width, a.height);
    let bar = bar_rows(h);
    let mut out = HostImage::new(3 * w, h + bar);
    let shown = |p: [f64; 4]| [0, 1, 2].map(|c| (p[c] * gain).clamp(0.0, 1.0));
    for y in 0..h {
        for x in 0..w {
            let (pa, pb) = (a.at(x, y), b.at(x, y));
            let d = (0..4)
                .map(|c| (pa[c] - pb[c]).abs() * 255.0)
                .fold(0.0, f64::max);
            let row = (y * 3 * w) as usize;
            let [r, g, bl] = shown(pa);
            out.data[row + x as usize] = [r, g, bl, 1.0];
            let [r, g, bl] = shown(pb);
            out.data[row + (w + x) as usize] = [r, g, bl, 1.0];
            out.data[row + (2 * w + x) as usize] = heat(d / full_scale_lsb.max(1e-12));
        }
    }
    for y in h..h + bar {
        for x in 0..w {
            let t = if w > 1 {
                x as f64 / (w - 1) as f64
            } else {
                1.0
            };
            let tick = (0..=4).any(|k| x == (k * (w - 1)) / 4) && y < h + bar / 2;
            let row = (y * 3 * w) as usize;
            out.data[row + (2 * w + x) as usize] = if tick { [1.0; 4] } else { heat(t) };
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
    fn channel_masks_exclude_what_they_leave_out_and_per_channel_figures_see_all() {
        let mut b = img();
        b.data[4][3] -= 10.0 / 255.0; // alpha only
        let all = compare(&img(), &b, 0.0).unwrap();
        assert!((all.max_lsb - 10.0).abs() < 1e-9);
        let rgb = compare_mask(&img(), &b, 0.0, parse_channels("rgb").unwrap()).unwrap();
        assert_eq!((rgb.max_lsb, rgb.differing_pixels), (0.0, 0));
        assert_eq!(rgb.channels, "rgb");
        assert!((rgb.per_channel[3].max_lsb - 10.0).abs() < 1e-9);
        // RMS over the compared channels: one channel of 15 pixels, 10 LSB in one.
        let a_only = compare_mask(&img(), &b, 0.0, parse_channels("a").unwrap()).unwrap();
        assert!((a_only.rms_lsb - (100.0f64 / 15.0).sqrt()).abs() < 1e-9);
        assert!((all.rms_lsb - (100.0f64 / 60.0).sqrt()).abs() < 1e-9);
        for bad in ["", "rx", "rr"] {
            assert!(parse_channels(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn ssim_is_one_for_equal_images_and_falls_with_noise() {
        let mut a = HostImage::new(32, 32);
        for (k, p) in a.data.iter_mut().enumerate() {
            let v = ((k * 37) % 101) as f64 / 100.0;
            *p = [v, 1.0 - v, 0.5, 1.0];
        }
        assert!((ssim(&a, &a).unwrap() - 1.0).abs() < 1e-9);
        let mut b = a.clone();
        for (k, p) in b.data.iter_mut().enumerate() {
            p[0] = (p[0] + if k % 2 == 0 { 0.2 } else { -0.2 }).clamp(0.0, 1.0);
        }
        let s = ssim(&a, &b).unwrap();
        assert!(s < 0.99 && s > -1.0, "{s}");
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
    fn picture_is_three_panels_and_a_colour_bar() {
        let mut b = img();
        b.data[0][0] = 1.0;
        let p = picture(&img(), &b, 4.0, 1.0).unwrap();
        assert_eq!((p.width, p.height), (15, 3 + 4));
        assert_eq!(p.at(10, 0)[0], 1.0); // hot where they differ
        assert_eq!(p.at(11, 0)[0], 0.0); // black where equal
        // The bar: white ticks at 0, ¼, ½, ¾ and 1 of the scale in its upper half (here, 5
        // columns wide, every column), the heat colour of its position in the lower half.
        assert_eq!(p.at(10, 3), [1.0; 4]);
        assert_eq!(p.at(14, 4), [1.0; 4]);
        assert_eq!(p.at(11, 6), heat(0.25));
        assert_eq!(p.at(14, 6), heat(1.0));
        // Wider, ticks fall on quarters only.
        let wide = HostImage::new(9, 16);
        let q = picture(&wide, &wide, 8.0, 1.0).unwrap();
        assert_eq!(q.height, 16 + 4);
        assert_eq!(q.at(18 + 2, 16), [1.0; 4]);
        assert_eq!(q.at(18 + 1, 16), heat(1.0 / 8.0));
    }

    #[test]
    fn the_heat_scale_is_fixed_and_one_lsb_shows() {
        // One LSB on a 16-LSB scale is 1/16 of the way to yellow, whatever else differs.
        let mut b = img();
        b.data[2][1] += 1.0 / 255.0;
        let p = picture(&img(), &b, 16.0, 1.0).unwrap();
        let at = p.at(10 + 2, 0);
        assert!((at[0] - 2.0 / 16.0).abs() < 1e-9, "{at:?}");
        assert_eq!(p.at(10 + 3, 0), heat(0.0));
        // The display gain changes the image panels only.
        let g = picture(&img(), &b, 16.0, 4.0).unwrap();
        assert_eq!(g.at(12, 0), at);
        assert!((g.at(1, 0)[0] - (4.0 * img().data[1][0]).min(1.0)).abs() < 1e-12);
    }
}
