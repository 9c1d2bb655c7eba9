//! The caustics model of `programs/caustics.pipe`, written by hand in plain Rust (f32, rayon),
//! with no VM: the "no interpreter" baseline that docs/performance.md measures the VM against.
//!
//! It computes what the program computes — heights sampled at cell centres, central-difference
//! slopes on the periodic grid, Snell refraction, Fresnel transmittance, extinction along the
//! path, the area factor √(1+|∇h|²), a whole-cell flat-water shift plus a residual displacement,
//! and a one-cell tent (bilinear) splat — in two ways:
//!
//! * [`Baseline::gather`] — the program's algorithm: for every offset r of the window whose
//!   tent weight is non-zero over the measured residual range, E(p) += P(q)·K(ρ(q) − r) with
//!   q = p − shift − r (periodic). Written as a human would: all offsets fused into one pass
//!   over the destination rows, in parallel.
//! * [`Baseline::scatter`] — the same sum computed forward: each cell deposits its power on
//!   the four cells around where it lands. This is what one writes without a GPU's constraints;
//!   it is O(N²) instead of O(N²·W²).
//!
//! Both return E normalised by the flat-water value (flat water gives 1), row-major, row = y.
//! They differ from each other only by float summation order (tested).

use crate::reference::physics;
use crate::scene::Scene;
use rayon::prelude::*;

/// Per-scene constants and per-frame buffers.
pub struct Baseline {
    n: usize,
    cell: f32,
    extent: f32,
    depth: f32,
    /// Wave terms (amplitude, kx, ky, ω, phase).
    waves: Vec<[f32; 5]>,
    l: [f32; 3],
    ior: f32,
    fresnel: bool,
    kappa: f32,
    shift: (i64, i64),
    /// Flat-water power c₀·T₀·e^{−κ s₀}: the normalisation.
    flat: f32,
    /// Residual displacement (cells) and power of each source cell, filled by [`Baseline::prepare`].
    rho: Vec<[f32; 2]>,
    power: Vec<f32>,
}

impl Baseline {
    pub fn new(scene: &Scene) -> Baseline {
        let n = scene.grid.size as usize;
        let extent = scene.grid.extent;
        let cell = extent / n as f64;
        let l = scene.light_dir();
        let ior = scene.water.ior;
        let tf = physics::flat_refracted(scene, ior);
        let s0 = scene.water.depth / -tf[2];
        let shift = (
            (s0 * tf[0] / cell).round() as i64,
            (s0 * tf[1] / cell).round() as i64,
        );
        let c0 = -l[2];
        let t0 = if scene.effects.fresnel {
            physics::fresnel_transmittance(c0, ior)
        } else {
            1.0
        };
        let flat = c0 * t0 * (-scene.effects.extinction * s0).exp();
        Baseline {
            n,
            cell: cell as f32,
            extent: extent as f32,
            depth: scene.water.depth as f32,
            waves: scene
                .water
                .waves
                .iter()
                .map(|w| {
                    let [kx, ky] = w.k(extent);
                    [
                        w.amplitude as f32,
                        kx as f32,
                        ky as f32,
                        w.omega(extent) as f32,
                        w.phase as f32,
                    ]
                })
                .collect(),
            l: l.map(|v| v as f32),
            ior: ior as f32,
            fresnel: scene.effects.fresnel,
            kappa: scene.effects.extinction as f32,
            shift,
            flat: flat as f32,
            rho: vec![[0.0; 2]; n * n],
            power: vec![0.0; n * n],
        }
    }

    /// Stages 1–5 for time `t`: heights, slopes, normals, refraction, power, residual
    /// displacement. Returns the measured residual range (x min, x max, y min, y max) in cells.
    pub fn prepare(&mut self, t: f32) -> [f32; 4] {
        let n = self.n;
        // A sin(α + β) = A (sin α cos β + cos α sin β): sines per column and per row, as the
        // VM's wave image does (n + n per wave instead of n²).
        let at = |i: usize| (i as f32 + 0.5) * self.cell;
        type SinCos = Vec<(f32, f32)>;
        let tables: Vec<(f32, SinCos, SinCos)> = self
            .waves
            .iter()
            .map(|&[a, kx, ky, w, p]| {
                let cols = (0..n).map(|ix| (kx * at(ix)).sin_cos()).collect();
                let rows = (0..n)
                    .map(|iy| (ky * at(iy) - w * t + p).sin_cos())
                    .collect();
                (a, cols, rows)
            })
            .collect();
        let mut h = vec![0f32; n * n];
        h.par_chunks_mut(n).enumerate().for_each(|(iy, row)| {
            for (ix, v) in row.iter_mut().enumerate() {
                *v = tables
                    .iter()
                    .map(|(a, cols, rows)| {
                        let ((sa, ca), (sb, cb)) = (cols[ix], rows[iy]);
                        a * (sa * cb + ca * sb)
                    })
                    .sum();
            }
        });
        let (l, eta, inv2d) = (self.l, 1.0 / self.ior, 0.5 / self.cell);
        let (sx, sy) = (self.shift.0 as f32, self.shift.1 as f32);
        let h = &h;
        self.rho
            .par_chunks_mut(n)
            .zip(self.power.par_chunks_mut(n))
            .enumerate()
            .for_each(|(iy, (rho, power))| {
                let (up, down) = ((iy + n - 1) % n, (iy + 1) % n);
                for ix in 0..n {
                    let (left, right) = ((ix + n - 1) % n, (ix + 1) % n);
                    let hx = (h[iy * n + right] - h[iy * n + left]) * inv2d;
                    let hy = (h[down * n + ix] - h[up * n + ix]) * inv2d;
                    let root = (1.0 + hx * hx + hy * hy).sqrt();
                    let nrm = [-hx / root, -hy / root, 1.0 / root];
                    let c = -(l[0] * nrm[0] + l[1] * nrm[1] + l[2] * nrm[2]);
                    let k = 1.0 - eta * eta * (1.0 - c * c);
                    if c <= 0.0 || k < 0.0 {
                        power[ix] = 0.0;
                        rho[ix] = [0.0; 2];
                        continue;
                    }
                    let b = eta * c - k.sqrt();
                    let td = [
                        eta * l[0] + b * nrm[0],
                        eta * l[1] + b * nrm[1],
                        eta * l[2] + b * nrm[2],
                    ];
                    let s = (self.depth + h[iy * n + ix]) / -td[2];
                    let tr = if self.fresnel {
                        physics::fresnel_transmittance(c as f64, self.ior as f64) as f32
                    } else {
                        1.0
                    };
                    power[ix] = c * tr * root * (-self.kappa * s).exp() / self.flat;
                    rho[ix] = [s * td[0] / self.cell - sx, s * td[1] / self.cell - sy];
                }
            });
        let mut range = [f32::MAX, f32::MIN, f32::MAX, f32::MIN];
        for r in &self.rho {
            range = [
                range[0].min(r[0]),
                range[1].max(r[0]),
                range[2].min(r[1]),
                range[3].max(r[1]),
            ];
        }
        range
    }

    /// The program's gather, fused: E(p) = Σ_r P(q)·tent(ρx(q) − a)·tent(ρy(q) − b), q = p − shift − r,
    /// over the offsets r = (a, b) whose weight can be non-zero within `range`.
    pub fn gather(&self, range: [f32; 4]) -> Vec<f32> {
        let n = self.n as i64;
        let offsets: Vec<(i64, i64)> = ((range[0] - 1.0).ceil() as i64
            ..=(range[1] + 1.0).floor() as i64)
            .flat_map(|a| {
                ((range[2] - 1.0).ceil() as i64..=(range[3] + 1.0).floor() as i64)
                    .map(move |b| (a, b))
            })
            .filter(|&(a, b)| {
                range[0] < a as f32 + 1.0
                    && range[1] > a as f32 - 1.0
                    && range[2] < b as f32 + 1.0
                    && range[3] > b as f32 - 1.0
            })
            .collect();
        let mut e = vec![0f32; (n * n) as usize];
        e.par_chunks_mut(n as usize)
            .enumerate()
            .for_each(|(py, row)| {
                for &(a, b) in &offsets {
                    let qy = (py as i64 - self.shift.1 - b).rem_euclid(n) as usize;
                    let src = &self.rho[qy * n as usize..(qy + 1) * n as usize];
                    let pow = &self.power[qy * n as usize..(qy + 1) * n as usize];
                    let qx0 = (-self.shift.0 - a).rem_euclid(n) as usize;
                    for (px, out) in row.iter_mut().enumerate() {
                        let qx = (px + qx0) % n as usize;
                        let [rx, ry] = src[qx];
                        let wx = 1.0 - (rx - a as f32).abs();
                        let wy = 1.0 - (ry - b as f32).abs();
                        if wx > 0.0 && wy > 0.0 {
                            *out += pow[qx] * wx * wy;
                        }
                    }
                }
            });
        e
    }

    /// The same sum, forward: each cell deposits on the four cells around where it lands.
    pub fn scatter(&self) -> Vec<f32> {
        let n = self.n as i64;
        let mut e = vec![0f32; (n * n) as usize];
        for qy in 0..n {
            for qx in 0..n {
                let i = (qy * n + qx) as usize;
                let [rx, ry] = self.rho[i];
                let (fx, fy) = (rx.floor(), ry.floor());
                let (ax, ay) = (rx - fx, ry - fy);
                let (x0, y0) = (qx + self.shift.0 + fx as i64, qy + self.shift.1 + fy as i64);
                let p = self.power[i];
                for (dy, wy) in [(0, 1.0 - ay), (1, ay)] {
                    for (dx, wx) in [(0, 1.0 - ax), (1, ax)] {
                        let (x, y) = ((x0 + dx).rem_euclid(n), (y0 + dy).rem_euclid(n));
                        e[(y * n + x) as usize] += p * wx * wy;
                    }
                }
            }
        }
        e
    }

    /// The side of the grid.
    pub fn size(&self) -> usize {
        self.n
    }

    /// The domain side, world units.
    pub fn extent(&self) -> f32 {
        self.extent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::{Field, reference};

    fn field(n: usize, v: &[f32]) -> Field {
        let mut f = Field::zeros(n);
        for (d, &s) in f.data.iter_mut().zip(v) {
            *d = s as f64;
        }
        f
    }

    #[test]
    fn flat_water_is_one_everywhere() {
        let mut s = Scene::default_pool();
        s.grid.size = 32;
        s.water.waves.clear();
        let mut b = Baseline::new(&s);
        let range = b.prepare(0.0);
        for e in b.gather(range).iter().chain(&b.scatter()) {
            assert!((e - 1.0).abs() < 1e-4, "{e}");
        }
    }

    /// Gather and scatter are the same sum; both match the f64 photon-tracing reference.
    #[test]
    fn gather_equals_scatter_and_follows_the_reference() {
        let mut s = Scene::default_pool();
        s.grid.size = 96;
        let mut b = Baseline::new(&s);
        let range = b.prepare(0.0);
        let (g, sc) = (b.gather(range), b.scatter());
        // f32 sums of ≤ 4 terms per offset, |E| ≤ ~20: a few ulps of 20.
        let worst = g
            .iter()
            .zip(&sc)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-4, "gather vs scatter differ by {worst}");
        let mean = g.iter().map(|&v| v as f64).sum::<f64>() / g.len() as f64;
        // Power is conserved up to the Fresnel variation over the facets (≈ 1%).
        assert!((mean - 1.0).abs() < 0.02, "mean E = {mean}");
        let r = reference(&s, 8).unwrap();
        let p = field(96, &g).pearson(&r);
        eprintln!("baseline 96²: max gather−scatter {worst:e}, mean E {mean:.4}, Pearson {p:.4}");
        assert!(p > 0.9, "Pearson(baseline, reference) = {p}");
    }
}
