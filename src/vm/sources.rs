//! Image sources: the `image` instruction and the generators it runs — a constant, the ramps,
//! noise, inline pixels and the wave height field ([`WaveTerms`], [`WaveGrid`]: the wave
//! physics) — besides the files it loads and the images the host provides.

use super::expr::Expr;
use super::instr::*;
use super::machine::Machine;
use crate::arith::{Arith, Slot};
use crate::image::{HostImage, Image};
use crate::precision::Limits;
use rayon::prelude::*;

impl<Ar: Arith> Machine<Ar> {
    /// An `image` instruction: defines (or redefines) the image from its source, or takes the
    /// image the host provided under its name.
    pub(super) fn define_image(
        &mut self,
        index: usize,
        instr: &Instr,
        lim: Limits,
    ) -> Result<(), String> {
        let Instr::Image {
            name,
            width,
            height,
            source,
        } = instr
        else {
            unreachable!("define_image runs `image` instructions")
        };
        // The image it replaces lends its buffer when the size is the same (and is
        // kept if the new one cannot be made).
        self.reserve_image(name, width, height, source)?;
        let mut old = self.images.remove(name);
        let made = match (self.provided.get(name), &**source) {
            (Some(host), ImageSource::Load(_)) => {
                if host.width > lim.max_side
                    || host.height > lim.max_side
                    || host.width as u64 * host.height as u64 > lim.max_pixels
                {
                    Err(format!(
                        "the {}×{} image provided as `{name}` is over the profile's image limits (side {}, {} pixels)",
                        host.width, host.height, lim.max_side, lim.max_pixels
                    ))
                } else if let Some((k, c, m)) = host.data.iter().enumerate().find_map(|(k, p)| {
                    p.iter().enumerate().find_map(|(c, &v)| {
                        crate::arith::check_float_pixel(v).err().map(|m| (k, c, m))
                    })
                }) {
                    let w = host.width as usize;
                    Err(format!(
                        "the image provided as `{name}`: pixel ({}, {}) component {c}: {m}",
                        k % w,
                        k / w
                    ))
                } else {
                    Ok(host.to_vm_float(&self.ar, Slot::Transfer))
                }
            }
            _ => self.make_image(width, height, source, &lim, &mut old),
        };
        if let (Err(_), Some(old)) = (&made, old) {
            self.images.insert(name.clone(), old);
        }
        let img = made?;
        self.note(index, || {
            format!("image {name}: {}×{}", img.width, img.height)
        });
        self.images.insert(name.clone(), img);
        Ok(())
    }

    /// The image an `image` instruction defines; `old`, the image of that name it replaces,
    /// may give up its buffer to it ([`Image::refilled`]).
    fn make_image(
        &self,
        width: &Expr,
        height: &Expr,
        source: &ImageSource,
        lim: &Limits,
        old: &mut Option<Image<Ar::S>>,
    ) -> Result<Image<Ar::S>, String> {
        if let ImageSource::Load(path) = source {
            let (host, float) = HostImage::load_kind_within(path, lim.max_side, lim.max_pixels)
                .map_err(|e| e.to_string())?;
            // Float files (EXR) enter as float pixel data; integer files as [0,1] samples.
            return Ok(if float {
                host.to_vm_float(&self.ar, Slot::Transfer)
            } else {
                host.to_vm(&self.ar, Slot::Transfer)
            });
        }
        let w = self.size(width, "image width", lim.max_side as u64)?;
        let h = self.size(height, "image height", lim.max_side as u64)?;
        self.check_image_size(w, h)?;
        let ar = &self.ar;
        let st = |v: f64| ar.store(v, Slot::Transfer);
        Ok(match source {
            ImageSource::Constant(c) => {
                let c = self.eval4(c)?;
                Image::refilled(old.take(), w, h, Slot::Transfer, c.map(st))?
            }
            ImageSource::RampX | ImageSource::RampY => {
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let x_axis = matches!(source, ImageSource::RampX);
                let n = if x_axis { w } else { h };
                for (k, px) in img.data.iter_mut().enumerate() {
                    let i = if x_axis {
                        k % w as usize
                    } else {
                        k / w as usize
                    };
                    let v = if n == 1 {
                        0.0
                    } else {
                        i as f64 / (n - 1) as f64
                    };
                    *px = [st(v); 4];
                }
                img
            }
            ImageSource::Noise { seed } => {
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let mut s = *seed ^ 0x9E37_79B9_7F4A_7C15;
                for px in img.data.iter_mut() {
                    for c in px.iter_mut() {
                        // splitmix64: deterministic on every platform.
                        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                        let mut z = s;
                        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                        z ^= z >> 31;
                        *c = st((z >> 11) as f64 / (1u64 << 53) as f64);
                    }
                }
                img
            }
            ImageSource::Waves {
                extent,
                time,
                scale,
                offset,
                split,
                waves,
            } => {
                let (l, t, sc, off) = (
                    self.eval(extent)?,
                    self.eval(time)?,
                    self.eval(scale)?,
                    self.eval(offset)?,
                );
                if !(l > 0.0) {
                    return Err(format!("wave extent must be > 0, got {l}"));
                }
                let mut ws = Vec::with_capacity(waves.len());
                for wv in waves {
                    ws.push([
                        self.eval(&wv.amplitude)?,
                        self.eval(&wv.m)?,
                        self.eval(&wv.n)?,
                        self.eval(&wv.phase)?,
                    ]);
                }
                let mut img = Image::refilled(old.take(), w, h, Slot::Transfer, [st(0.0); 4])?;
                let grid = WaveTerms::new(&ws, l, t).grid(w as usize, h as usize, l);
                // Rows in parallel (a 512² image is 1.5 M products); each pixel's value depends
                // only on its own indices.
                let rows = img.data.par_chunks_mut(w as usize).with_min_len(16);
                let one = st(1.0);
                let (split, codes) = (*split, ar.slot_steps(Slot::Transfer));
                rows.enumerate()
                    .for_each_init(Vec::new, |heights, (iy, row)| {
                        grid.row(iy, heights);
                        for (px, h) in row.iter_mut().zip(heights.iter()) {
                            let v = off + sc * h;
                            let v = match split {
                                WaveSplit::Whole => v,
                                WaveSplit::Hi => WaveSplit::parts(v, codes).0,
                                WaveSplit::Lo => WaveSplit::parts(v, codes).1,
                            };
                            let v = st(v);
                            *px = [v, v, v, one];
                        }
                    });
                img
            }
            ImageSource::Load(_) => unreachable!(),
            ImageSource::Pixels { format, entries } => {
                if entries.len() as u64 != w as u64 * h as u64 {
                    return Err(format!(
                        "{} pixels are given for a {w}×{h} image",
                        entries.len()
                    ));
                }
                let mut data = Vec::with_capacity(entries.len());
                for (k, e) in entries.iter().enumerate() {
                    let mut v = Vec::with_capacity(e.len());
                    for x in e {
                        let x = self.eval(x)?;
                        crate::arith::check_float_pixel(x)
                            .map_err(|m| format!("pixel {k}: {m}"))?;
                        v.push(x);
                    }
                    data.push(unpack(*format, &v).map(|x| ar.store_float(x, Slot::Transfer)));
                }
                Image {
                    width: w,
                    height: h,
                    slot: Slot::Transfer,
                    data,
                }
            }
        })
    }
}

/// The wave height h(x,y,t) = Σ A sin(2π(m x + n y)/L − ω t + φ), ω = √(g|k|), with each
/// wave's constants at one time — A, k_x, k_y, ω·t, φ — computed once per image rather than once
/// per pixel.
pub struct WaveTerms(Vec<[f64; 5]>);

impl WaveTerms {
    pub fn new(waves: &[[f64; 4]], extent: f64, t: f64) -> Self {
        const G: f64 = 9.81;
        WaveTerms(
            waves
                .iter()
                .map(|&[a, m, n, phase]| {
                    let (kx, ky) = (
                        2.0 * std::f64::consts::PI * m / extent,
                        2.0 * std::f64::consts::PI * n / extent,
                    );
                    let omega = (G * (kx * kx + ky * ky).sqrt()).sqrt();
                    [a, kx, ky, omega * t, phase]
                })
                .collect(),
        )
    }

    /// The heights at the pixel centres of a `w × h` image of an `extent`-wide square domain,
    /// ready to read per pixel ([`WaveGrid::height`]).
    pub fn grid(&self, w: usize, h: usize, extent: f64) -> WaveGrid {
        let sin_cos = |n: usize, angle: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            (0..n).map(|i| angle(i as f64).sin_cos()).collect()
        };
        let waves = self
            .0
            .iter()
            .map(|&[a, kx, ky, wt, phase]| {
                let x = |ix: f64| kx * ((ix + 0.5) * extent / w as f64);
                let y = |iy: f64| ky * ((iy + 0.5) * extent / h as f64) - wt + phase;
                (a, sin_cos(w, &x), sin_cos(h, &y))
            })
            .collect();
        WaveGrid { waves, width: w }
    }
}

/// The wave height at each pixel centre by the angle-addition formula,
/// A sin(α + β) = A (sin α cos β + cos α sin β), with α = k_x x of the pixel's column and
/// β = k_y y − ω t + φ of its row: each wave's sines and cosines are evaluated once per column
/// and once per row (w + h of them) instead of once per pixel (w·h). It differs from a direct
/// sin(α + β) by rounding only — both round their angles to a few units in the last place, so
/// they agree to ~1e-15 of A at the default pool's angles — far below any fixed-point profile's
/// quantum (the caustics images are the same bytes either way in gl8, gl12 and f32; `ideal`
/// sees the difference in its last bits).
pub struct WaveGrid {
    waves: Vec<GridWave>,
    /// Pixels per row (with no waves, still the image's width).
    width: usize,
}

/// One wave of a [`WaveGrid`]: A, then (sin, cos) of α per column and of β per row.
type GridWave = (f64, Vec<(f64, f64)>, Vec<(f64, f64)>);

impl WaveGrid {
    #[inline]
    pub fn height(&self, ix: usize, iy: usize) -> f64 {
        self.waves
            .iter()
            .map(|(a, cols, rows)| wave_term(*a, cols[ix], rows[iy]))
            .sum()
    }

    /// [`WaveGrid::height`] of every pixel of row `iy`, into `out` (resized to the width): the
    /// same sums in the same order (wave by wave from −0, as `f64`'s `sum` adds), a wave at a
    /// time across the row so that the loop vectorises.
    pub fn row(&self, iy: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.width, -0.0);
        for (a, cols, rows) in &self.waves {
            let row = rows[iy];
            for (h, &col) in out.iter_mut().zip(cols) {
                *h += wave_term(*a, col, row);
            }
        }
    }
}

/// One wave's height at a pixel: A (sin α cos β + cos α sin β) from its column's (sin α, cos α)
/// and its row's (sin β, cos β).
#[inline(always)]
fn wave_term(a: f64, (sa, ca): (f64, f64), (sb, cb): (f64, f64)) -> f64 {
    a * (sa * cb + ca * sb)
}

/// One group of client pixel data of `format` as RGBA (GL 1.2.1 §3.6.4, "Conversion to RGB"
/// and "Final Expansion to RGBA"): LUMINANCE L → (L, L, L, 1), LUMINANCE_ALPHA → (L, L, L, A),
/// ALPHA → (0, 0, 0, A), RGB → (R, G, B, 1). `v` holds `format.components()` values.
fn unpack(format: Format, v: &[f64]) -> [f64; 4] {
    match format {
        Format::Rgba => [v[0], v[1], v[2], v[3]],
        Format::Rgb => [v[0], v[1], v[2], 1.0],
        Format::Alpha => [0.0, 0.0, 0.0, v[0]],
        Format::Luminance | Format::Intensity => [v[0], v[0], v[0], 1.0],
        Format::LuminanceAlpha => [v[0], v[0], v[0], v[1]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The angle-addition grid against the direct sum of sines at every pixel centre: equal
        /// up to the rounding of the arguments (a sign or index slip would be off by the
        /// amplitude itself).
        #[test]
        fn wave_grid_is_the_direct_sum_of_sines(
            waves in prop::collection::vec(
                (-0.01f64..0.01, -12i32..13, -12i32..13, 0.0f64..6.3), 0..7),
            (w, h) in (1usize..40, 1usize..40),
            extent in 0.2f64..3.0,
            t in 0.0f64..100.0,
        ) {
            let ws: Vec<[f64; 4]> =
                waves.iter().map(|&(a, m, n, p)| [a, m as f64, n as f64, p]).collect();
            let terms = WaveTerms::new(&ws, extent, t);
            let grid = terms.grid(w, h, extent);
            // Both evaluations round their arguments (up to |k_x| L + |k_y| L + ω t + φ) to a
            // few units in the last place; that, times A, bounds their difference.
            let bound: f64 = terms.0.iter()
                .map(|&[a, kx, ky, wt, phase]| {
                    8.0 * f64::EPSILON * a.abs()
                        * (1.0 + (kx.abs() + ky.abs()) * extent + wt.abs() + phase.abs())
                })
                .sum();
            for iy in 0..h {
                for ix in 0..w {
                    let (x, y) = ((ix as f64 + 0.5) * extent / w as f64,
                        (iy as f64 + 0.5) * extent / h as f64);
                    let direct: f64 = terms.0.iter()
                        .map(|&[a, kx, ky, wt, phase]| a * (kx * x + ky * y - wt + phase).sin())
                        .sum();
                    let d = (grid.height(ix, iy) - direct).abs();
                    prop_assert!(d <= bound, "({ix}, {iy}): {d:e} > {bound:e}");
                }
                // A row at a time: the same sums, bit for bit (as the image is made).
                let mut row = vec![1.0; 3];
                grid.row(iy, &mut row);
                prop_assert_eq!(row.len(), w);
                for (ix, h) in row.iter().enumerate() {
                    prop_assert_eq!(h.to_bits(), grid.height(ix, iy).to_bits(), "({}, {})", ix, iy);
                }
            }
        }
    }
}
