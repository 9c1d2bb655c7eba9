//! Convolution (GL 1.2.1 §3.6.5, imaging subset): 1D, 2D and separable 2D filters.
//!
//! Correlation form: C'[i,j] = Σₙ Σₘ F[n,m]·C[i+n−cₓ, j+m−c_y] with the filter centre
//! (cₓ, c_y) = (⌊W/2⌋, ⌊H/2⌋) for the border modes; REDUCE uses C[i+n, j+m] and the output
//! shrinks by (W−1)×(H−1). CONSTANT_BORDER reads the border colour outside the image,
//! REPLICATE_BORDER the nearest edge pixel. Filter entries get CONVOLUTION_FILTER_SCALE/BIAS at
//! definition, no clamp, and are stored at the profile's `kernel` precision. Components the
//! filter's format does not convolve are taken from the source pixel under the filter centre.
//!
//! Every output component is one exact wide sum, rounded once (`Arith::finish`). A separable
//! filter is computed in two passes whose intermediate row sums are *not* rounded, so it equals
//! the 2D filter whose taps are the exact products row[n]·column[m].

use super::{BaseFormat, expand, source_component, touched};
use crate::arith::{Arith, CoefKind};
use crate::image::Image;
use crate::ops::gl::BorderMode;
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq)]
pub enum Taps<K> {
    /// Row-major: taps[m·W + n] is F[n, m].
    Full(Vec<[K; 4]>),
    Separable {
        row: Vec<[K; 4]>,
        column: Vec<[K; 4]>,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Filter<Ar: Arith> {
    pub format: BaseFormat,
    pub width: u32,
    pub height: u32,
    pub taps: Taps<Ar::K>,
}

/// Applies filter scale/bias and converts to kernel coefficients.
fn coefficients<Ar: Arith>(
    ar: &Ar,
    format: BaseFormat,
    entries: &[Vec<f64>],
    scale: [f64; 4],
    bias: [f64; 4],
) -> Result<Vec<[Ar::K; 4]>, String> {
    let n = format.components();
    let zero = ar.coef(0.0, CoefKind::Kernel)?;
    entries
        .iter()
        .enumerate()
        .map(|(t, e)| {
            if e.len() != n {
                return Err(format!(
                    "tap {t} has {} components; a {} filter needs {n}",
                    e.len(),
                    format.name()
                ));
            }
            let mut k = Vec::with_capacity(n);
            for (i, &v) in e.iter().enumerate() {
                let c = source_component(format, i);
                k.push(
                    ar.coef(v * scale[c] + bias[c], CoefKind::Kernel)
                        .map_err(|m| format!("tap {t}: {m}"))?,
                );
            }
            Ok(expand(format, &k, zero))
        })
        .collect()
}

impl<Ar: Arith> Filter<Ar> {
    pub fn full(
        ar: &Ar,
        format: BaseFormat,
        width: u32,
        height: u32,
        entries: &[Vec<f64>],
        scale: [f64; 4],
        bias: [f64; 4],
    ) -> Result<Self, String> {
        if width == 0 || height == 0 || entries.len() != (width * height) as usize {
            return Err(format!(
                "a {width}×{height} filter needs {} taps, got {}",
                width * height,
                entries.len()
            ));
        }
        Ok(Filter {
            format,
            width,
            height,
            taps: Taps::Full(coefficients(ar, format, entries, scale, bias)?),
        })
    }

    pub fn separable(
        ar: &Ar,
        format: BaseFormat,
        row: &[Vec<f64>],
        column: &[Vec<f64>],
        scale: [f64; 4],
        bias: [f64; 4],
    ) -> Result<Self, String> {
        if row.is_empty() || column.is_empty() {
            return Err("a separable filter needs a row and a column filter".into());
        }
        Ok(Filter {
            format,
            width: row.len() as u32,
            height: column.len() as u32,
            taps: Taps::Separable {
                row: coefficients(ar, format, row, scale, bias)?,
                column: coefficients(ar, format, column, scale, bias)?,
            },
        })
    }

    /// Output size for a source of `w`×`h` (REDUCE shrinks; may be empty).
    pub fn output_size(&self, w: u32, h: u32, mode: BorderMode) -> (u32, u32) {
        match mode {
            BorderMode::Reduce => (
                (w + 1).saturating_sub(self.width),
                (h + 1).saturating_sub(self.height),
            ),
            _ => (w, h),
        }
    }

    pub fn apply(
        &self,
        ar: &Ar,
        src: &Image<Ar::S>,
        mode: BorderMode,
        border: [Ar::S; 4],
    ) -> Image<Ar::S> {
        let (ow, oh) = self.output_size(src.width, src.height, mode);
        let mut out = Image {
            width: ow,
            height: oh,
            slot: src.slot,
            data: vec![[Ar::S::default(); 4]; (ow * oh) as usize],
        };
        if ow == 0 || oh == 0 {
            return out;
        }
        let (cx, cy) = ((self.width / 2) as i64, (self.height / 2) as i64);
        // Source coordinate of tap (0,0) for output (0,0).
        let (ox, oy) = if mode == BorderMode::Reduce {
            (0, 0)
        } else {
            (-cx, -cy)
        };
        let sampler = Sampler { src, mode, border };
        let conv = touched(self.format);
        match &self.taps {
            Taps::Full(taps) => {
                let (fw, fh) = (self.width as i64, self.height as i64);
                let (sw, sh) = (src.width as i64, src.height as i64);
                // Outputs whose window lies inside the source need no border rule: they are
                // computed a tap at a time over contiguous row slices (the same products, summed
                // in the same tap order, as the per-pixel loop below).
                let (i_lo, i_hi) = ((-ox).max(0), (sw - fw + 1 - ox).min(ow as i64));
                out.data
                    .par_chunks_mut(ow as usize)
                    .enumerate()
                    .for_each(|(j, row)| {
                        let j = j as i64;
                        let per_pixel = |i: i64| -> [Ar::S; 4] {
                            let centre = sampler.at(i + ox + cx, j + oy + cy);
                            let mut acc = [ar.wide_zero(); 4];
                            for m in 0..fh {
                                for n in 0..fw {
                                    let s = sampler.at(i + ox + n, j + oy + m);
                                    let k = &taps[(m * fw + n) as usize];
                                    for c in 0..4 {
                                        acc[c] = ar.mac(acc[c], s[c], k[c]);
                                    }
                                }
                            }
                            let mut o = centre;
                            for c in 0..4 {
                                if conv[c] {
                                    o[c] = ar.finish(acc[c], CoefKind::Kernel);
                                }
                            }
                            o
                        };
                        // Outputs [i0, i1) whose windows cross the border: their source pixels
                        // read once each through the border rule into lines, then the
                        // arithmetic's span loop where it has one (the same products and
                        // order), else the per-pixel loop.
                        let sampled = |i0: i64, i1: i64, out: &mut [[Ar::S; 4]]| {
                            if i0 >= i1 {
                                return;
                            }
                            let lines: Vec<Vec<[Ar::S; 4]>> = (0..fh)
                                .map(|m| {
                                    (i0..i1 + fw - 1)
                                        .map(|x| sampler.at(x + ox, j + oy + m))
                                        .collect()
                                })
                                .collect();
                            let lines: Vec<&[[Ar::S; 4]]> = lines.iter().map(|l| &l[..]).collect();
                            let keep: Vec<[Ar::S; 4]> = (i0..i1)
                                .map(|i| sampler.at(i + ox + cx, j + oy + cy))
                                .collect();
                            if !ar.conv_span(&lines, taps, fw as usize, &keep, out, conv) {
                                for (i, o) in (i0..i1).zip(out) {
                                    *o = per_pixel(i);
                                }
                            }
                        };
                        let rows_inside = j + oy >= 0 && j + oy + fh <= sh;
                        if !rows_inside || i_lo >= i_hi {
                            sampled(0, ow as i64, row);
                            return;
                        }
                        sampled(0, i_lo, &mut row[..i_lo as usize]);
                        sampled(i_hi, ow as i64, &mut row[i_hi as usize..]);
                        let len = (i_hi - i_lo) as usize;
                        let centre = &src.row((j + oy + cy) as u32)
                            [(i_lo + ox + cx) as usize..(i_hi + ox + cx) as usize];
                        let base = (i_lo + ox) as usize;
                        let lines: Vec<&[[Ar::S; 4]]> = (0..fh)
                            .map(|m| {
                                &src.row((j + oy + m) as u32)[base..base + len + fw as usize - 1]
                            })
                            .collect();
                        let interior = &mut row[i_lo as usize..i_hi as usize];
                        if ar.conv_span(&lines, taps, fw as usize, centre, interior, conv) {
                            return;
                        }
                        let mut acc = vec![[ar.wide_zero(); 4]; len];
                        for m in 0..fh {
                            let line = src.row((j + oy + m) as u32);
                            for n in 0..fw {
                                let k = taps[(m * fw + n) as usize];
                                let base = (i_lo + ox + n) as usize;
                                ar.mac_span(&mut acc, &line[base..base + len], k);
                            }
                        }
                        ar.finish_span(&acc, centre, interior, conv, CoefKind::Kernel);
                    });
            }
            Taps::Separable { row, column } => {
                let (w, fh) = (ow as usize, self.height as usize);
                let (sw, sh, fw) = (src.width as i64, src.height as i64, row.len() as i64);
                // Pass 1 for one row: the unrounded row sums of sum row r (source row r + oy)
                // into `line`.
                let row_sums = |r: usize, line: &mut [[Ar::W; 4]]| {
                    line.fill([ar.wide_zero(); 4]);
                    let y = r as i64 + oy;
                    // Sums whose taps all lie inside the source row need no border rule:
                    // they are computed a tap at a time over the row slice (the same
                    // products, added in the same tap order).
                    let (i_lo, i_hi) = if (0..sh).contains(&y) {
                        ((-ox).max(0), (sw - fw + 1 - ox).min(ow as i64))
                    } else {
                        (0, 0)
                    };
                    if i_lo < i_hi {
                        let srow = src.row(y as u32);
                        let inside = &mut line[i_lo as usize..i_hi as usize];
                        let base = (i_lo + ox) as usize;
                        ar.row_sums(
                            &srow[base..base + inside.len() + row.len() - 1],
                            row,
                            inside,
                        );
                    }
                    for (i, o) in line.iter_mut().enumerate() {
                        let i = i as i64;
                        if i_lo <= i && i < i_hi {
                            continue;
                        }
                        let x0 = i + ox;
                        let mut acc = [ar.wide_zero(); 4];
                        for (n, k) in row.iter().enumerate() {
                            let s = sampler.at(x0 + n as i64, y);
                            for c in 0..4 {
                                acc[c] = ar.mac(acc[c], s[c], k[c]);
                            }
                        }
                        *o = acc;
                    }
                };
                // Pass 2, in bands of output rows: each band keeps the last `fh` row sums in
                // a ring, so the column pass reads them from cache (the whole image of wide
                // sums is 8.6 MB at 512² with 15 taps) at the cost of recomputing fh − 1 sum
                // rows per band. Every sum is the same whichever band computes it.
                let bound = ar.separable_sum_bound(row);
                let band = (oh as usize / (4 * rayon::current_num_threads()))
                    .max(2 * fh)
                    .max(1);
                out.data
                    .par_chunks_mut(w * band)
                    .enumerate()
                    .for_each(|(b, out_band)| {
                        let j0 = b * band;
                        let mut ring = vec![[ar.wide_zero(); 4]; fh * w];
                        for r in j0..j0 + fh - 1 {
                            row_sums(r, &mut ring[(r % fh) * w..][..w]);
                        }
                        for (jj, line) in out_band.chunks_mut(w).enumerate() {
                            let j = j0 + jj;
                            let r = j + fh - 1;
                            row_sums(r, &mut ring[(r % fh) * w..][..w]);
                            if conv != [true; 4] {
                                for (i, o) in line.iter_mut().enumerate() {
                                    let centre = sampler.at(i as i64 + ox + cx, j as i64 + oy + cy);
                                    for c in (0..4).filter(|&c| !conv[c]) {
                                        o[c] = centre[c];
                                    }
                                }
                            }
                            let rows: Vec<&[[Ar::W; 4]]> =
                                (0..fh).map(|m| &ring[((j + m) % fh) * w..][..w]).collect();
                            ar.finish_separable_row(&rows, column, line, conv, bound);
                        }
                    });
            }
        }
        out
    }
}

/// Reads source pixels with the border rule.
struct Sampler<'a, S> {
    src: &'a Image<S>,
    mode: BorderMode,
    border: [S; 4],
}

impl<S: Copy + Default> Sampler<'_, S> {
    #[inline]
    fn at(&self, x: i64, y: i64) -> [S; 4] {
        let (w, h) = (self.src.width as i64, self.src.height as i64);
        if (0..w).contains(&x) && (0..h).contains(&y) {
            return self.src.at(x as u32, y as u32);
        }
        match self.mode {
            BorderMode::Constant => self.border,
            BorderMode::Replicate | BorderMode::Reduce => self
                .src
                .at(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float, Slot};
    use crate::precision::Profile;

    /// The filter written per output pixel with the border rule on every tap — what
    /// [`Filter::apply`] computes with its interior fast paths.
    fn naive<Ar: Arith>(
        ar: &Ar,
        f: &Filter<Ar>,
        src: &Image<Ar::S>,
        mode: BorderMode,
        border: [Ar::S; 4],
    ) -> Image<Ar::S> {
        let (ow, oh) = f.output_size(src.width, src.height, mode);
        let (cx, cy) = ((f.width / 2) as i64, (f.height / 2) as i64);
        let (ox, oy) = if mode == BorderMode::Reduce {
            (0, 0)
        } else {
            (-cx, -cy)
        };
        let sampler = Sampler { src, mode, border };
        let conv = touched(f.format);
        let mut data = Vec::new();
        for j in 0..oh as i64 {
            for i in 0..ow as i64 {
                let mut o = sampler.at(i + ox + cx, j + oy + cy);
                for c in 0..4 {
                    if !conv[c] {
                        continue;
                    }
                    o[c] = match &f.taps {
                        Taps::Full(taps) => {
                            let mut acc = ar.wide_zero();
                            for m in 0..f.height as i64 {
                                for n in 0..f.width as i64 {
                                    let k = taps[(m * f.width as i64 + n) as usize][c];
                                    acc = ar.mac(acc, sampler.at(i + ox + n, j + oy + m)[c], k);
                                }
                            }
                            ar.finish(acc, CoefKind::Kernel)
                        }
                        Taps::Separable { row, column } => {
                            let sums: Vec<_> = (0..f.height as i64)
                                .map(|m| {
                                    let mut acc = ar.wide_zero();
                                    for (n, k) in row.iter().enumerate() {
                                        acc = ar.mac(
                                            acc,
                                            sampler.at(i + ox + n as i64, j + oy + m)[c],
                                            k[c],
                                        );
                                    }
                                    acc
                                })
                                .collect();
                            let ks: Vec<_> = column.iter().map(|k| k[c]).collect();
                            ar.finish_separable(&sums, &ks)
                        }
                    };
                }
                data.push(o);
            }
        }
        Image {
            width: ow,
            height: oh,
            slot: src.slot,
            data,
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// Bit-identical to the per-pixel formula in every border mode, for images smaller and
        /// larger than the kernel, in the integer path at 8 bits (32-bit sums) and 16 bits
        /// (wide sums) and the f64 path, with every component convolved, three, or alpha
        /// alone (the others kept from the source, whose alpha varies).
        #[test]
        fn interior_fast_path_equals_per_pixel_formula(
            (w, h) in (1u32..20, 1u32..14),
            (fw, fh) in (1u32..8, 1u32..8),
            mode in 0u8..3,
            format in 0usize..3,
            separable in proptest::bool::ANY,
            seed in proptest::collection::vec(-1.0f64..1.0, 16),
        ) {
            let mode = [BorderMode::Reduce, BorderMode::Constant, BorderMode::Replicate][mode as usize];
            let format = [BaseFormat::Rgba, BaseFormat::Rgb, BaseFormat::Alpha][format];
            let ideal: Float<f64> = Float::new(&Profile::ideal());
            #[allow(clippy::too_many_arguments)]
            fn run<Ar: Arith>(ar: &Ar, w: u32, h: u32, fw: u32, fh: u32, mode: BorderMode, format: BaseFormat, separable: bool, seed: &[f64]) {
                let mut src = img(ar, w, h, |x, y| (0.37 * x as f64 + 0.61 * y as f64).fract());
                for (k, p) in src.data.iter_mut().enumerate() {
                    p[3] = ar.store((k * 7 % 11) as f64 / 10.0, Slot::Transfer);
                }
                let n = [4, 3, 1][[BaseFormat::Rgba, BaseFormat::Rgb, BaseFormat::Alpha].iter().position(|&f| f == format).unwrap()];
                let tap = |k: usize| {
                    let mut t = vec![seed[k % seed.len()], seed[(k + 3) % seed.len()], 0.5, 0.25];
                    t.truncate(n);
                    t
                };
                let f = if separable {
                    let row: Vec<_> = (0..fw as usize).map(tap).collect();
                    let col: Vec<_> = (0..fh as usize).map(|k| tap(k + 5)).collect();
                    Filter::separable(ar, format, &row, &col, [1.0; 4], [0.0; 4]).unwrap()
                } else {
                    let taps: Vec<_> = (0..(fw * fh) as usize).map(tap).collect();
                    Filter::full(ar, format, fw, fh, &taps, [1.0; 4], [0.0; 4]).unwrap()
                };
                let border = [0.2, 0.4, 0.6, 0.8].map(|v| ar.store(v, Slot::Transfer));
                assert_eq!(f.apply(ar, &src, mode, border), naive(ar, &f, &src, mode, border));
            }
            for profile in [Profile::gl8(), Profile::parse("gl16").unwrap()] {
                run(&Fixed::new(&profile), w, h, fw, fh, mode, format, separable, &seed);
            }
            run(&ideal, w, h, fw, fh, mode, format, separable, &seed);
        }
    }

    /// The AVX2 kernels (where the CPU has them) and the scalar ones give the same bits: 2D and
    /// separable filters, small (32-bit sums) and wide (64-bit) taps, and the colour matrix's
    /// span, on images wide enough for whole vector spans plus tails, at 8, 12 and 16 bits.
    /// `FIXEDPIPE_SIMD=scalar` runs the whole suite on the scalar kernels (a CI leg).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn simd_and_scalar_kernels_agree() {
        use crate::ops::color_matrix::ColorMatrix;
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        for profile in ["gl8", "gl12", "gl16"] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let mut src = img(&ar, 67, 45, |_, _| 0.0);
            for p in src.data.iter_mut() {
                *p = [next(), next(), next(), next()].map(|v| ar.store(v, Slot::Transfer));
            }
            let taps = |n: usize, scale: f64, next: &mut dyn FnMut() -> f64| -> Vec<Vec<f64>> {
                (0..n)
                    .map(|_| (0..4).map(|_| (next() - 0.5) * scale).collect())
                    .collect()
            };
            let mut filters = Vec::new();
            for (fw, fh, scale) in [(3u32, 3u32, 0.5), (7, 5, 0.2), (5, 5, 40.0)] {
                let t = taps((fw * fh) as usize, scale, &mut next);
                filters.push(
                    Filter::full(&ar, BaseFormat::Rgba, fw, fh, &t, [1.0; 4], [0.0; 4]).unwrap(),
                );
            }
            for (n, scale) in [(15usize, 0.3), (9, 30.0)] {
                let (r, c) = (taps(n, scale, &mut next), taps(n, scale, &mut next));
                filters.push(
                    Filter::separable(&ar, BaseFormat::Rgba, &r, &c, [1.0; 4], [0.0; 4]).unwrap(),
                );
            }
            let m: [[f64; 4]; 4] =
                std::array::from_fn(|_| std::array::from_fn(|_| (next() - 0.5) * 3.0));
            let matrix = ColorMatrix::prepare(&ar, &m).unwrap();
            let run = || {
                let mut out = Vec::new();
                for f in &filters {
                    for mode in [
                        BorderMode::Reduce,
                        BorderMode::Constant,
                        BorderMode::Replicate,
                    ] {
                        out.push(
                            f.apply(&ar, &src, mode, [ar.store(0.3, Slot::Transfer); 4])
                                .data,
                        );
                    }
                }
                let mut span = src.data.clone();
                matrix.apply_span(&ar, &mut span);
                out.push(span);
                out
            };
            let vector = run();
            crate::arith::force_scalar(true);
            let scalar = run();
            crate::arith::force_scalar(false);
            assert!(
                vector == scalar,
                "{profile}: the AVX2 and scalar kernels differ"
            );
        }
    }

    fn img<Ar: Arith>(ar: &Ar, w: u32, h: u32, f: impl Fn(u32, u32) -> f64) -> Image<Ar::S> {
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let v = ar.store(f(x, y), Slot::Transfer);
                data.push([v, v, v, ar.store(1.0, Slot::Transfer)]);
            }
        }
        Image {
            width: w,
            height: h,
            slot: Slot::Transfer,
            data,
        }
    }

    #[test]
    fn border_modes_by_hand_ideal() {
        let ar: Float<f64> = Float::new(&Profile::ideal());
        // Row 0.1 0.2 0.3 0.4; filter [1, 2, 3] (correlation: out[i] = 1·C[i−1] + 2·C[i] + 3·C[i+1]).
        let src = img(&ar, 4, 1, |x, _| 0.1 * (x + 1) as f64);
        let f = Filter::full(
            &ar,
            BaseFormat::Luminance,
            3,
            1,
            &[vec![1.0], vec![2.0], vec![3.0]],
            [1.0; 4],
            [0.0; 4],
        )
        .unwrap();
        let r = |img: &Image<f64>| {
            img.data
                .iter()
                .map(|p| (p[0] * 1e9).round() / 1e9)
                .collect::<Vec<_>>()
        };
        let red = f.apply(&ar, &src, BorderMode::Reduce, [0.0; 4]);
        assert_eq!((red.width, red.height), (2, 1));
        let q = |v: Vec<f64>| {
            v.into_iter()
                .map(|x| (x * 1e9).round() / 1e9)
                .collect::<Vec<_>>()
        };
        assert_eq!(r(&red), q(vec![1.4, 2.0])); // 0.1+0.4+0.9, 0.2+0.6+1.2
        let con = f.apply(&ar, &src, BorderMode::Constant, [0.5; 4]);
        assert_eq!(r(&con), q(vec![0.5 + 0.2 + 0.6, 1.4, 2.0, 0.3 + 0.8 + 1.5]));
        let rep = f.apply(&ar, &src, BorderMode::Replicate, [0.0; 4]);
        assert_eq!(r(&rep), q(vec![0.1 + 0.2 + 0.6, 1.4, 2.0, 0.3 + 0.8 + 1.2]));
        // Alpha is not convolved by a luminance filter: it is the centre pixel's.
        assert!(con.data.iter().all(|p| p[3] == 1.0));
    }

    #[test]
    fn reduce_output_size() {
        let ar = Fixed::new(&Profile::gl8());
        let src = img(&ar, 7, 5, |_, _| 0.5);
        let f = Filter::full(
            &ar,
            BaseFormat::Rgba,
            3,
            5,
            &vec![vec![0.0; 4]; 15],
            [1.0; 4],
            [0.0; 4],
        )
        .unwrap();
        let out = f.apply(&ar, &src, BorderMode::Reduce, [0; 4]);
        assert_eq!((out.width, out.height), (5, 1));
        let g = Filter::full(
            &ar,
            BaseFormat::Rgba,
            9,
            1,
            &vec![vec![0.0; 4]; 9],
            [1.0; 4],
            [0.0; 4],
        )
        .unwrap();
        assert_eq!(g.apply(&ar, &src, BorderMode::Reduce, [0; 4]).width, 0);
    }

    #[test]
    fn derivative_clamps_negative_in_gl8_not_in_ideal() {
        // [−½, 0, ½] on a falling ramp: the slope is negative everywhere.
        let taps = [vec![-0.5], vec![0.0], vec![0.5]];
        let f8 = Fixed::new(&Profile::gl8());
        let src = img(&f8, 5, 1, |x, _| 1.0 - 0.2 * x as f64);
        let f = Filter::full(&f8, BaseFormat::Luminance, 3, 1, &taps, [1.0; 4], [0.0; 4]).unwrap();
        let out = f.apply(&f8, &src, BorderMode::Replicate, [0; 4]);
        assert!(
            out.data.iter().all(|p| p[0] == 0),
            "gl8 loses the negative slope"
        );
        let id: Float<f64> = Float::new(&Profile::ideal());
        let src = img(&id, 5, 1, |x, _| 1.0 - 0.2 * x as f64);
        let f = Filter::full(&id, BaseFormat::Luminance, 3, 1, &taps, [1.0; 4], [0.0; 4]).unwrap();
        let out = f.apply(&id, &src, BorderMode::Replicate, [0.0; 4]);
        assert!((out.data[2][0] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn gl8_rounds_once() {
        let ar = Fixed::new(&Profile::gl8());
        // Three taps of 1/3 on q = 1,1,2 → 4/3 = 1.33 → 1. Rounding each product first would give 0+0+1.
        let t = 1.0 / 3.0;
        let f = Filter::full(
            &ar,
            BaseFormat::Luminance,
            3,
            1,
            &[vec![t], vec![t], vec![t]],
            [1.0; 4],
            [0.0; 4],
        )
        .unwrap();
        let src = Image {
            width: 3,
            height: 1,
            slot: Slot::Transfer,
            data: vec![[1, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0]],
        };
        let out = f.apply(&ar, &src, BorderMode::Reduce, [0; 4]);
        // K = round(4096/3) = 1365; Σ = 4·1365 = 5460; (5460 + 2048) >> 12 = 1.
        assert_eq!(out.data[0][0], 1);
    }
}
