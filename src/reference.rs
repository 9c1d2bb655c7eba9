//! The physical reference: bottom irradiance by forward photon tracing in f64.
//!
//! This module is written to be obviously right rather than fast. It shares nothing with the VM
//! pipeline; it evaluates the surface analytically (`Scene::height_gradient`) and follows the
//! geometric optics of the model (refraction at the surface, a straight path to the floor)
//! literally:
//!
//! 1. For every cell, `p × p` photons start on a regular sub-grid (stratified, deterministic) at
//!    surface points q = (x, y, h(x, y)); each stands for the horizontal area Δ²/p².
//! 2. Normal n̂ = (−hₓ, −h_y, 1)/√(1+|∇h|²); c = cos θᵢ = −ℓ·n̂; photons with c ≤ 0 (facet in its
//!    own shadow) are skipped.
//! 3. Refraction by vector Snell with η = 1/ior ([`physics::refract`]); path to the bottom
//!    s = (h + d)/(−t_z); landing point q_xy + s·(t_x, t_y).
//! 4. Power = L₀·c·T(c)·√(1+|∇h|²)·(Δ²/p²)·e^{−κs} (T = 1 with Fresnel off): power per unit
//!    horizontal area times the horizontal area the photon represents.
//! 5. Deposit with a one-cell bilinear (tent) kernel onto the 4 nearest cell centres, wrapping
//!    periodically; with diffusion β > 0 the photon is first spread by a normalised Gaussian of
//!    σ = β·s ([`splat_weights`]), so the deposited power is exactly the photon's power.
//! 6. Divide by the cell area and by E_flat ([`physics::flat_irradiance`]), so flat water gives 1.
//!
//! Why flat water gives exactly 1: the photons' landing points are the regular sub-grid shifted by
//! one constant displacement, and the tent kernel sampled on any shifted lattice of spacing Δ/p
//! sums to exactly p per axis (its Fourier transform sinc² vanishes at every non-zero integer
//! frequency). The same holds for each Gaussian offset, so diffusion keeps flat water at 1.
//!
//! Why the mean is 1 with Fresnel off and κ = 0: c·√(1+|∇h|²) = −ℓ·(−hₓ, −h_y, 1)
//! = sin e + ℓₓhₓ + ℓ_y h_y with ℓₓ, ℓ_y constants, and the regular photon lattice of M = N·p
//! points per axis averages cos(k·x + φ) to exactly 0 for any wave with (m, n) not a multiple of
//! M, so the total power is L₀ sin e L² = E_flat L² (up to rounding).
//!
//! Not modelled (here or in the program): one wave shadowing another, light reflected inside the
//! water or by the bottom, refraction on the way out. A photon whose facet faces away from the sun
//! (c ≤ 0) or whose refracted ray does not go down is dropped and counted in
//! [`TraceStats::skipped`]; none are for the shipped scenes.
//!
//! Determinism: photons are traced in parallel a batch of rows at a time, but every photon's
//! deposit is added to the field sequentially in row-major photon order, so the result is
//! bit-identical to a single-threaded trace on any number of threads.

use crate::scene::{Scene, SceneError, WaveTerm, surface_height_gradient};
use rayon::prelude::*;

/// Shared optics (vector Snell's law, Fresnel transmittance, the flat-water ray and irradiance),
/// unit-tested here and usable by other modules.
pub mod physics {
    use crate::scene::Scene;

    /// Vector Snell's law. `l`: unit incident direction; `n`: unit surface normal on the side the
    /// ray comes from (so c = −l·n ≥ 0); `eta` = n₁/n₂ (1/ior going from air into water).
    ///
    /// t̂ = η l + (η c − √(1 − η²(1 − c²))) n. Returns `None` for total internal reflection
    /// (impossible for η ≤ 1) or when the ray arrives from behind the surface (c < 0).
    pub fn refract(l: [f64; 3], n: [f64; 3], eta: f64) -> Option<[f64; 3]> {
        let c = -(l[0] * n[0] + l[1] * n[1] + l[2] * n[2]);
        if c < 0.0 {
            return None;
        }
        let k = 1.0 - eta * eta * (1.0 - c * c);
        if k < 0.0 {
            return None;
        }
        let b = eta * c - k.sqrt();
        Some([
            eta * l[0] + b * n[0],
            eta * l[1] + b * n[1],
            eta * l[2] + b * n[2],
        ])
    }

    /// Unpolarised Fresnel transmittance from air into a medium of index `ior` at
    /// cos θᵢ = `c`: T = 1 − (Rs + Rp)/2 with Rs = ((c − ior·cₜ)/(c + ior·cₜ))²,
    /// Rp = ((cₜ − ior·c)/(cₜ + ior·c))², cₜ = √(1 − (1 − c²)/ior²).
    ///
    /// `c` is clamped to [0, 1]; T(1) = 1 − ((ior − 1)/(ior + 1))², T(0) = 0.
    pub fn fresnel_transmittance(c: f64, ior: f64) -> f64 {
        let c = c.clamp(0.0, 1.0);
        let eta = 1.0 / ior;
        let ct = (1.0 - eta * eta * (1.0 - c * c)).max(0.0).sqrt();
        let rs = ((c - ior * ct) / (c + ior * ct)).powi(2);
        let rp = ((ct - ior * c) / (ct + ior * c)).powi(2);
        (1.0 - 0.5 * (rs + rp)).clamp(0.0, 1.0)
    }

    /// The refracted direction under flat water (normal (0, 0, 1)) for index `ior`.
    pub fn flat_refracted(scene: &Scene, ior: f64) -> [f64; 3] {
        refract(scene.light_dir(), [0.0, 0.0, 1.0], 1.0 / ior)
            .expect("refraction into a denser medium always exists")
    }

    /// E_flat = L₀ · sin e · T(θ₀) · e^{−κ d/|t_z0|}: the bottom irradiance under flat water
    /// (θ₀ the flat-water incidence, t_z0 the flat-water refracted z; T = 1 with Fresnel off,
    /// the exponential only with extinction on).
    pub fn flat_irradiance(scene: &Scene, ior: f64) -> f64 {
        let c0 = -scene.light_dir()[2];
        let t = if scene.effects.fresnel {
            fresnel_transmittance(c0, ior)
        } else {
            1.0
        };
        let k = scene.effects.extinction;
        let att = if k > 0.0 {
            let tz = flat_refracted(scene, ior)[2];
            (-k * scene.water.depth / tz.abs()).exp()
        } else {
            1.0
        };
        scene.light.intensity * c0 * t * att
    }
}

/// A bottom-irradiance field: `n × n` values, row-major, row index y, column index x; cell
/// (ix, iy) has centre ((ix + 0.5)Δ, (iy + 0.5)Δ). Values are normalised by E_flat.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// Side of the grid.
    pub n: usize,
    /// `n * n` values, `data[iy * n + ix]`.
    pub data: Vec<f64>,
}

impl Field {
    /// An all-zero field.
    pub fn zeros(n: usize) -> Field {
        Field {
            n,
            data: vec![0.0; n * n],
        }
    }

    /// The value of cell (ix, iy).
    pub fn get(&self, ix: usize, iy: usize) -> f64 {
        self.data[iy * self.n + ix]
    }

    /// Arithmetic mean of all cells.
    pub fn mean(&self) -> f64 {
        self.data.iter().sum::<f64>() / self.data.len() as f64
    }

    /// Largest cell value.
    pub fn max(&self) -> f64 {
        self.data.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Smallest cell value.
    pub fn min(&self) -> f64 {
        self.data.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// (ix, iy) of the largest value (the first one in row-major order).
    pub fn argmax(&self) -> (usize, usize) {
        let mut best = 0;
        for (i, &v) in self.data.iter().enumerate() {
            if v > self.data[best] {
                best = i;
            }
        }
        (best % self.n, best / self.n)
    }

    /// Pearson correlation coefficient with another field of the same size; NaN when either
    /// field is constant. Panics when the sizes differ.
    pub fn pearson(&self, other: &Field) -> f64 {
        assert_eq!(self.n, other.n, "pearson: fields of different sizes");
        let (ma, mb) = (self.mean(), other.mean());
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (&a, &b) in self.data.iter().zip(&other.data) {
            let (da, db) = (a - ma, b - mb);
            sab += da * db;
            saa += da * da;
            sbb += db * db;
        }
        sab / (saa * sbb).sqrt()
    }

    /// Largest absolute difference to another field of the same size.
    pub fn max_abs_diff(&self, other: &Field) -> f64 {
        assert_eq!(self.n, other.n, "max_abs_diff: fields of different sizes");
        self.data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    /// Root mean square difference to another field of the same size.
    pub fn rms_diff(&self, other: &Field) -> f64 {
        assert_eq!(self.n, other.n, "rms_diff: fields of different sizes");
        let sum: f64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| (a - b).powi(2))
            .sum();
        (sum / self.data.len() as f64).sqrt()
    }
}

/// Why the reference could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// The scene does not validate.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// `photons_per_axis` was 0.
    #[error("photons_per_axis must be at least 1")]
    NoPhotons,
    /// An index of refraction outside (1, 3].
    #[error("ior {0} must be in (1, 3]")]
    BadIor(f64),
}

/// One traced photon (see [`trace_photon`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Photon {
    /// Where it lands on the bottom, world units, not wrapped into the domain.
    pub landing: [f64; 2],
    /// Underwater path length s = (h + d)/(−t_z).
    pub path: f64,
    /// cos θᵢ = −ℓ·n̂.
    pub cos_incidence: f64,
    /// Fresnel transmittance (1 with Fresnel off).
    pub transmittance: f64,
    /// Refracted unit direction t̂.
    pub direction: [f64; 3],
    /// Transmitted power per unit *horizontal* surface area reaching the bottom,
    /// L₀·c·T·√(1+|∇h|²)·e^{−κs} (not normalised by E_flat).
    pub irradiance: f64,
}

/// The per-scene constants of the tracer.
struct Tracer {
    terms: Vec<WaveTerm>,
    l: [f64; 3],
    ior: f64,
    eta: f64,
    depth: f64,
    l0: f64,
    fresnel: bool,
    kappa: f64,
}

impl Tracer {
    fn new(scene: &Scene, ior: f64) -> Tracer {
        Tracer {
            terms: scene.wave_terms(),
            l: scene.light_dir(),
            ior,
            eta: 1.0 / ior,
            depth: scene.water.depth,
            l0: scene.light.intensity,
            fresnel: scene.effects.fresnel,
            kappa: scene.effects.extinction,
        }
    }

    fn trace(&self, x: f64, y: f64) -> Option<Photon> {
        let (h, hx, hy) = surface_height_gradient(&self.terms, x, y);
        let root = (1.0 + hx * hx + hy * hy).sqrt();
        let n = [-hx / root, -hy / root, 1.0 / root];
        let l = self.l;
        let c = -(l[0] * n[0] + l[1] * n[1] + l[2] * n[2]);
        if c <= 0.0 {
            return None;
        }
        let t = physics::refract(l, n, self.eta)?;
        if t[2] >= 0.0 {
            return None;
        }
        let s = (h + self.depth) / (-t[2]);
        let landing = [x + s * t[0], y + s * t[1]];
        if !(s.is_finite() && landing[0].is_finite() && landing[1].is_finite()) {
            return None;
        }
        let tr = if self.fresnel {
            physics::fresnel_transmittance(c, self.ior)
        } else {
            1.0
        };
        let att = if self.kappa > 0.0 {
            (-self.kappa * s).exp()
        } else {
            1.0
        };
        Some(Photon {
            landing,
            path: s,
            cos_incidence: c,
            transmittance: tr,
            direction: t,
            irradiance: self.l0 * c * tr * root * att,
        })
    }
}

/// Traces the photon that enters the surface above (x, y) for index `ior`, or `None` when it
/// does not reach the bottom (facet facing away from the light, c ≤ 0, or a refracted ray that
/// does not go down).
pub fn trace_photon(scene: &Scene, ior: f64, x: f64, y: f64) -> Option<Photon> {
    Tracer::new(scene, ior).trace(x, y)
}

/// 1D deposit weights of a photon at position `u` in cell units (cell centres at the integers),
/// spread by a Gaussian of standard deviation `sigma` cells (0 = sharp): returns the first cell
/// index (not wrapped) and the weights of consecutive cells, which sum to 1.
///
/// The kernel is a normalised discrete Gaussian of offsets r_i = i·h (|i| ≤ K, h = min(1, σ/2),
/// K = ⌈3σ/h⌉) each deposited with the one-cell tent kernel: weight(j) = Σᵢ gᵢ·tent(j − u − rᵢ).
/// So it covers cells within 3σ + 1, its mean is exactly `u` and its variance is σ² plus the
/// tent's sub-cell term (between 0 and ¼). With `sigma` = 0 it is the plain tent: weights
/// (1 − f, f) on cells ⌊u⌋, ⌊u⌋ + 1. Every offset moves the whole deposit rigidly, so a shifted
/// regular lattice of photons still deposits a uniform field.
pub fn splat_weights(u: f64, sigma: f64, out: &mut Vec<f64>) -> i64 {
    splat_weights_f64(u, sigma, out) as i64
}

/// [`splat_weights`] returning the first cell index as an integer-valued f64, so that wrapping
/// it (`rem_euclid`) stays exact for any finite landing point.
fn splat_weights_f64(u: f64, sigma: f64, out: &mut Vec<f64>) -> f64 {
    out.clear();
    if sigma <= 0.0 {
        let fl = u.floor();
        let f = u - fl;
        out.extend_from_slice(&[1.0 - f, f]);
        return fl;
    }
    let h = (0.5 * sigma).min(1.0);
    let k = (3.0 * sigma / h).ceil() as i64;
    let first = (u - k as f64 * h).floor();
    let last = (u + k as f64 * h).floor() + 1.0;
    out.resize((last - first) as usize + 1, 0.0);
    let norm: f64 = (-k..=k)
        .map(|i| (-0.5 * (i as f64 * h / sigma).powi(2)).exp())
        .sum();
    for i in -k..=k {
        let r = i as f64 * h;
        let g = (-0.5 * (r / sigma).powi(2)).exp() / norm;
        let v = u + r;
        let fl = v.floor();
        let f = v - fl;
        let j = (fl - first) as usize;
        out[j] += g * (1.0 - f);
        out[j + 1] += g * f;
    }
    first
}

/// Statistics of one reference trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceStats {
    /// Photons traced.
    pub photons: u64,
    /// Photons that did not reach the bottom (c ≤ 0 or an upward refracted ray); 0 for any
    /// scene whose slopes are below the light's grazing limit.
    pub skipped: u64,
    /// The flat-water displacement δ₀ = d·(t_x0, t_y0)/|t_z0|, world units.
    pub flat_shift: [f64; 2],
    /// Largest |δ − δ₀| over all photons, world units (the gather radius a backward
    /// method needs around the mean shift).
    pub max_residual_shift: f64,
    /// Shortest and longest underwater path.
    pub path_range: [f64; 2],
    /// Largest diffusion σ = β·s, world units (0 without diffusion).
    pub max_sigma: f64,
}

/// What one photon leaves in the field: `power × wx[a] × wy[b]` on cell (x0 + a, y0 + b) mod n.
struct Splat {
    x0: usize,
    y0: usize,
    nx: u32,
    ny: u32,
    power: f64,
}

/// The photons of one row of cells, in trace order.
struct RowSplats {
    splats: Vec<Splat>,
    weights: Vec<f64>,
    stats: TraceStats,
}

fn empty_stats() -> TraceStats {
    TraceStats {
        photons: 0,
        skipped: 0,
        flat_shift: [0.0; 2],
        max_residual_shift: 0.0,
        path_range: [f64::INFINITY, f64::NEG_INFINITY],
        max_sigma: 0.0,
    }
}

/// The reference bottom irradiance for `scene` with `water.ior` (dispersion is ignored; see
/// [`reference_rgb`]). `photons_per_axis` = p gives p² photons per cell.
///
/// Choosing p: the regular photon lattice aliases against the one-cell tent wherever the light is
/// stretched or compressed, an error that falls as 1/p². Measured against the exact
/// (tent-averaged) answer below focus: ≈ 3–4 % at p = 4, 0.8–1 % at p = 8, 0.2 % at p = 16. Use
/// p ≥ 8 when judging a model to 1 %, p = 16 for 0.2 %; p = 4 for pictures. Flat water, energy
/// conservation and determinism are exact at any p.
pub fn reference(scene: &Scene, photons_per_axis: usize) -> Result<Field, ReferenceError> {
    Ok(reference_for_ior(scene, photons_per_axis, scene.water.ior)?.0)
}

/// The reference for each colour channel (R, G, B), each with its own index of refraction
/// ([`Scene::channel_iors`]) and its own E_flat. Without dispersion the three are identical
/// (traced once).
pub fn reference_rgb(scene: &Scene, photons_per_axis: usize) -> Result<[Field; 3], ReferenceError> {
    let [r, g, b] = scene.channel_iors();
    let fr = reference_for_ior(scene, photons_per_axis, r)?.0;
    let fg = if g == r {
        fr.clone()
    } else {
        reference_for_ior(scene, photons_per_axis, g)?.0
    };
    let fb = if b == r {
        fr.clone()
    } else if b == g {
        fg.clone()
    } else {
        reference_for_ior(scene, photons_per_axis, b)?.0
    };
    Ok([fr, fg, fb])
}

/// The reference for an explicit index of refraction, with trace statistics.
pub fn reference_for_ior(
    scene: &Scene,
    photons_per_axis: usize,
    ior: f64,
) -> Result<(Field, TraceStats), ReferenceError> {
    scene.validate()?;
    if photons_per_axis == 0 {
        return Err(ReferenceError::NoPhotons);
    }
    if !(ior > 1.0 && ior <= 3.0) {
        return Err(ReferenceError::BadIor(ior));
    }
    let n = scene.grid.size;
    let p = photons_per_axis;
    let cell = scene.cell();
    let tracer = Tracer::new(scene, ior);
    let e_flat = physics::flat_irradiance(scene, ior);
    let photon_area = cell * cell / (p * p) as f64;
    let beta = scene.effects.diffusion;
    let t0 = physics::flat_refracted(scene, ior);
    let flat_shift = [
        scene.water.depth * t0[0] / -t0[2],
        scene.water.depth * t0[1] / -t0[2],
    ];

    let trace_row = |iy: usize| -> RowSplats {
        let mut out = RowSplats {
            splats: Vec::with_capacity(n * p * p),
            weights: Vec::with_capacity(n * p * p * 4),
            stats: empty_stats(),
        };
        let st = &mut out.stats;
        let mut wx = Vec::new();
        let mut wy = Vec::new();
        for jy in 0..p {
            let y = (iy as f64 + (jy as f64 + 0.5) / p as f64) * cell;
            for ix in 0..n {
                for jx in 0..p {
                    let x = (ix as f64 + (jx as f64 + 0.5) / p as f64) * cell;
                    st.photons += 1;
                    let Some(ph) = tracer.trace(x, y) else {
                        st.skipped += 1;
                        continue;
                    };
                    let dx = ph.landing[0] - x - flat_shift[0];
                    let dy = ph.landing[1] - y - flat_shift[1];
                    st.max_residual_shift = st.max_residual_shift.max(dx.hypot(dy));
                    st.path_range[0] = st.path_range[0].min(ph.path);
                    st.path_range[1] = st.path_range[1].max(ph.path);
                    let sigma = beta * ph.path;
                    st.max_sigma = st.max_sigma.max(sigma);
                    let x0 = splat_weights_f64(ph.landing[0] / cell - 0.5, sigma / cell, &mut wx);
                    let y0 = splat_weights_f64(ph.landing[1] / cell - 0.5, sigma / cell, &mut wy);
                    out.splats.push(Splat {
                        x0: x0.rem_euclid(n as f64) as usize,
                        y0: y0.rem_euclid(n as f64) as usize,
                        nx: wx.len() as u32,
                        ny: wy.len() as u32,
                        power: ph.irradiance * photon_area,
                    });
                    out.weights.extend_from_slice(&wx);
                    out.weights.extend_from_slice(&wy);
                }
            }
        }
        out
    };

    let mut acc = vec![0.0f64; n * n];
    let mut stats = empty_stats();
    stats.flat_shift = flat_shift;
    // Bound the memory held by deposit lists to about 2^18 photons per batch.
    let rows_per_batch = ((1usize << 18) / (n * p * p)).max(1);
    let mut start = 0;
    while start < n {
        let end = (start + rows_per_batch).min(n);
        let rows: Vec<RowSplats> = (start..end).into_par_iter().map(trace_row).collect();
        // Sequential, row-major deposit: the sum order never depends on the thread count.
        for row in &rows {
            let mut w = 0;
            for sp in &row.splats {
                let (nx, ny) = (sp.nx as usize, sp.ny as usize);
                let (wx, wy) = (&row.weights[w..w + nx], &row.weights[w + nx..w + nx + ny]);
                w += nx + ny;
                for (b, &wyb) in wy.iter().enumerate() {
                    let iy = (sp.y0 + b) % n;
                    let pw = sp.power * wyb;
                    let line = &mut acc[iy * n..(iy + 1) * n];
                    for (a, &wxa) in wx.iter().enumerate() {
                        line[(sp.x0 + a) % n] += pw * wxa;
                    }
                }
            }
            let s = &row.stats;
            stats.photons += s.photons;
            stats.skipped += s.skipped;
            stats.max_residual_shift = stats.max_residual_shift.max(s.max_residual_shift);
            stats.path_range[0] = stats.path_range[0].min(s.path_range[0]);
            stats.path_range[1] = stats.path_range[1].max(s.path_range[1]);
            stats.max_sigma = stats.max_sigma.max(s.max_sigma);
        }
        start = end;
    }
    let scale = 1.0 / (cell * cell * e_flat);
    for v in &mut acc {
        *v *= scale;
    }
    Ok((Field { n, data: acc }, stats))
}

/// The single sine wave of a paraxial test scene: (A, k, phase at the scene's time, f).
fn sine_wave(scene: &Scene) -> (f64, f64, f64, f64) {
    let waves = &scene.water.waves;
    assert!(
        waves.len() == 1 && waves[0].n == 0,
        "paraxial_sine needs exactly one wave with n = 0"
    );
    let w = scene.water.waves[0].term(scene.grid.extent, scene.time.t);
    let f = focal_depth(scene);
    (w.amplitude, w.kx, w.phase0, f)
}

/// Paraxial focal depth of the single wave h = A sin(kx + φ): f = 1/((1 − 1/ior)·A·k²)
/// (signed: negative for negative A). Panics unless the scene has exactly one wave with n = 0.
pub fn focal_depth(scene: &Scene) -> f64 {
    let waves = &scene.water.waves;
    assert!(
        waves.len() == 1 && waves[0].n == 0,
        "focal_depth needs exactly one wave with n = 0"
    );
    let w = &waves[0];
    let k = w.k_norm(scene.grid.extent);
    1.0 / ((1.0 - 1.0 / scene.water.ior) * w.amplitude * k * k)
}

/// The paraxial bottom irradiance for one wave h = A sin(kx + φ) under vertical light:
/// E = 1/(1 − (d/f)·sin(kx + φ)), f = [`focal_depth`], φ the wave's phase at `time.t`.
///
/// Sign convention (verified against [`reference`]): the peak, E = 1/(1 − d/f), lies under the
/// crest (sin = 1) — a crest is a converging lens — and the minimum under the trough. `x` is the
/// **surface** point the light enters at: its light lands at X = x + (d/f)·cos(kx + φ)/k (the
/// paraxial displacement d(1 − 1/ior)hₓ), which is half a radian of phase at d = f/2 whatever A
/// is. So this formula evaluated at a bottom cell's own x is *not* the bottom irradiance there
/// (up to ≈ 25 % off at d = f/2, except at the crest and trough, which do not move); compare a bottom
/// field with [`paraxial_sine_bottom`]. Panics unless the scene has exactly one wave with n = 0.
pub fn paraxial_sine(scene: &Scene, x: f64) -> f64 {
    let (_, k, phi, f) = sine_wave(scene);
    1.0 / (1.0 - scene.water.depth / f * (k * x + phi).sin())
}

/// The paraxial bottom irradiance *at bottom point* `x_bottom`: solves
/// x_bottom = x + (d/f)·cos(kx + φ)/k for the surface point x (by bisection; the map is monotone
/// for |d| < |f|) and returns [`paraxial_sine`] there. NaN when |d| ≥ |f| (past focus the map
/// folds and E is a sum over several surface points).
pub fn paraxial_sine_bottom(scene: &Scene, x_bottom: f64) -> f64 {
    let (_, k, phi, f) = sine_wave(scene);
    let r = scene.water.depth / f;
    if r.abs() >= 1.0 {
        return f64::NAN;
    }
    let map = |x: f64| x + r * (k * x + phi).cos() / k;
    let span = (r / k).abs();
    let (mut lo, mut hi) = (x_bottom - span, x_bottom + span);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if (map(mid) - x_bottom) * k.signum() < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    paraxial_sine(scene, 0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::physics::*;
    use super::*;

    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    fn cross_norm(a: [f64; 3], b: [f64; 3]) -> f64 {
        let c = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        dot(c, c).sqrt()
    }

    #[test]
    fn refract_obeys_snell_and_is_unit() {
        let ior = 1.333;
        let n = {
            let (hx, hy) = (0.3, -0.2);
            let r = (1.0f64 + hx * hx + hy * hy).sqrt();
            [-hx / r, -hy / r, 1.0 / r]
        };
        for deg in [0.0f64, 5.0, 20.0, 45.0, 70.0, 89.0] {
            // Incident direction at angle `deg` from −n, in some plane containing n.
            let th = deg.to_radians();
            let perp = {
                let p = [n[2], 0.0, -n[0]];
                let m = dot(p, p).sqrt();
                [p[0] / m, p[1] / m, p[2] / m]
            };
            let l = [
                -n[0] * th.cos() + perp[0] * th.sin(),
                -n[1] * th.cos() + perp[1] * th.sin(),
                -n[2] * th.cos() + perp[2] * th.sin(),
            ];
            let t = refract(l, n, 1.0 / ior).unwrap();
            assert!((dot(t, t) - 1.0).abs() < 1e-14, "unit");
            let sin_i = cross_norm(l, n);
            let sin_t = cross_norm(t, n);
            assert!((sin_t - sin_i / ior).abs() < 1e-14, "snell at {deg}");
            assert!(dot(t, n) < 0.0, "t goes into the water");
            // t, l and n are coplanar.
            let c = [
                l[1] * n[2] - l[2] * n[1],
                l[2] * n[0] - l[0] * n[2],
                l[0] * n[1] - l[1] * n[0],
            ];
            assert!(dot(c, t).abs() < 1e-14, "coplanar");
        }
        assert_eq!(
            refract([0.0, 0.0, -1.0], [0.0, 0.0, 1.0], 1.0 / ior),
            Some([0.0, 0.0, -1.0])
        );
    }

    #[test]
    fn no_total_internal_reflection_into_denser_medium() {
        for i in 0..=1000 {
            let th = (i as f64 / 1000.0) * std::f64::consts::FRAC_PI_2;
            let l = [th.sin(), 0.0, -th.cos()];
            assert!(refract(l, [0.0, 0.0, 1.0], 1.0 / 1.333).is_some());
            assert!(refract(l, [0.0, 0.0, 1.0], 1.0 / 3.0).is_some());
        }
        // Going out of water (η = ior) beyond the critical angle there is TIR.
        let th = 60f64.to_radians();
        assert!(refract([th.sin(), 0.0, -th.cos()], [0.0, 0.0, 1.0], 1.333).is_none());
    }

    #[test]
    fn fresnel_limits_and_monotone() {
        let ior = 1.333;
        let t1 = fresnel_transmittance(1.0, ior);
        assert!((t1 - (1.0 - ((ior - 1.0) / (ior + 1.0)).powi(2))).abs() < 1e-15);
        assert!((t1 - 0.97962).abs() < 1e-4);
        assert_eq!(fresnel_transmittance(0.0, ior), 0.0);
        assert!(fresnel_transmittance(1e-4, ior) < 1e-3);
        let mut prev = t1;
        for i in (0..1000).rev() {
            let t = fresnel_transmittance(i as f64 / 1000.0, ior);
            assert!((0.0..=1.0).contains(&t));
            assert!(t <= prev + 1e-15, "T must decrease with angle");
            prev = t;
        }
    }

    #[test]
    fn fresnel_matches_angle_form() {
        // Rs = sin²(θi − θt)/sin²(θi + θt), Rp = tan²(θi − θt)/tan²(θi + θt).
        let ior = 1.336;
        for deg in [10.0f64, 30.0, 50.0, 70.0, 85.0] {
            let ti = deg.to_radians();
            let tt = (ti.sin() / ior).asin();
            let rs = ((ti - tt).sin() / (ti + tt).sin()).powi(2);
            let rp = ((ti - tt).tan() / (ti + tt).tan()).powi(2);
            let t = 1.0 - 0.5 * (rs + rp);
            assert!(
                (fresnel_transmittance(ti.cos(), ior) - t).abs() < 1e-12,
                "{deg}"
            );
        }
    }

    #[test]
    fn splat_weights_conserve_and_centre() {
        let mut w = Vec::new();
        for &u in &[0.0, 0.25, 3.7, -2.3, 100.999] {
            for &sigma in &[0.0, 1e-9, 0.1, 0.4, 1.0, 2.5, 7.0] {
                let first = splat_weights(u, sigma, &mut w);
                let sum: f64 = w.iter().sum();
                assert!((sum - 1.0).abs() < 1e-13, "sum {sum}");
                assert!(w.iter().all(|&v| v >= 0.0));
                let mean: f64 = w
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| v * (first + j as i64) as f64)
                    .sum();
                assert!((mean - u).abs() < 1e-11, "mean {mean} vs {u}");
                let var: f64 = w
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| v * ((first + j as i64) as f64 - u).powi(2))
                    .sum();
                assert!(
                    var >= 0.97 * sigma * sigma - 1e-12 && var <= sigma * sigma + 0.25 + 1e-12,
                    "var {var} sigma {sigma}"
                );
                // Support within 3σ + 1 of u (plus the tent's reach).
                let reach = 3.0 * sigma + 2.0;
                assert!((first as f64) >= u - reach);
                assert!(((first + w.len() as i64 - 1) as f64) <= u + reach);
            }
        }
    }

    #[test]
    fn field_statistics() {
        let a = Field {
            n: 2,
            data: vec![1.0, 2.0, 3.0, 4.0],
        };
        let b = Field {
            n: 2,
            data: vec![2.0, 4.0, 6.0, 8.0],
        };
        let c = Field {
            n: 2,
            data: vec![4.0, 3.0, 2.0, 1.0],
        };
        assert_eq!(a.mean(), 2.5);
        assert_eq!(a.max(), 4.0);
        assert_eq!(a.min(), 1.0);
        assert_eq!(a.argmax(), (1, 1));
        assert_eq!(a.get(0, 1), 3.0);
        assert!((a.pearson(&b) - 1.0).abs() < 1e-15);
        assert!((a.pearson(&c) + 1.0).abs() < 1e-15);
        assert!(a.pearson(&Field::zeros(2)).is_nan());
        assert_eq!(a.max_abs_diff(&c), 3.0);
        // Differences 3, 1, 1, 3: √((9 + 1 + 1 + 9)/4) = √5.
        assert!((a.rms_diff(&c) - 5f64.sqrt()).abs() < 1e-15);
        assert_eq!(a.rms_diff(&a), 0.0);
    }

    #[test]
    fn flat_irradiance_values() {
        let mut s = Scene::default();
        s.light.elevation = 90.0;
        s.effects.fresnel = false;
        assert_eq!(flat_irradiance(&s, 1.333), 1.0);
        s.light.intensity = 2.0;
        s.light.elevation = 30.0;
        assert!((flat_irradiance(&s, 1.333) - 1.0).abs() < 1e-15);
        s.effects.fresnel = true;
        s.effects.extinction = 1.5;
        let c0 = 0.5f64;
        let ct = (1.0 - (1.0 - c0 * c0) / (1.333f64 * 1.333)).sqrt();
        let want = 2.0 * c0 * fresnel_transmittance(c0, 1.333) * (-1.5 * 0.25 / ct).exp();
        assert!((flat_irradiance(&s, 1.333) - want).abs() < 1e-15);
    }

    #[test]
    fn photon_power_under_vertical_light_is_l0() {
        // c·√(1+|∇h|²) = 1 exactly under vertical light; with Fresnel off and κ = 0 every
        // photon carries L0 per unit horizontal area.
        let mut s = Scene::default_pool();
        s.light.elevation = 90.0;
        s.light.intensity = 1.7;
        s.effects.fresnel = false;
        for &(x, y) in &[(0.1, 0.2), (0.5, 0.5), (0.93, 0.11)] {
            let ph = trace_photon(&s, 1.333, x, y).unwrap();
            assert!((ph.irradiance - 1.7).abs() < 1e-14);
            let (hx, hy) = s.gradient(x, y);
            // Light bends towards the slope direction (towards the trough side's normal).
            assert!(ph.direction[0] * hx > 0.0 && ph.direction[1] * hy > 0.0);
        }
    }

    #[test]
    fn paraxial_bottom_inverts_the_map() {
        let mut s = Scene::default();
        s.water.waves = vec![crate::scene::Wave {
            amplitude: 0.01,
            m: 2,
            n: 0,
            phase: 0.4,
        }];
        s.water.depth = 0.5 * focal_depth(&s);
        let k = s.water.waves[0].k_norm(1.0);
        for i in 0..50 {
            let x = i as f64 / 50.0;
            let xb = x + 0.5 * (k * x + 0.4).cos() / k;
            assert!((paraxial_sine_bottom(&s, xb) - paraxial_sine(&s, x)).abs() < 1e-12);
        }
        // Peak under the crest: k x + φ = π/2.
        let xc = (std::f64::consts::FRAC_PI_2 - 0.4) / k;
        assert!((paraxial_sine(&s, xc) - 2.0).abs() < 1e-12);
        assert!((paraxial_sine_bottom(&s, xc) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn errors() {
        let s = Scene::default();
        assert!(matches!(reference(&s, 0), Err(ReferenceError::NoPhotons)));
        let mut bad = s.clone();
        bad.water.depth = -1.0;
        assert!(matches!(reference(&bad, 1), Err(ReferenceError::Scene(_))));
        assert!(matches!(
            reference_for_ior(&s, 1, 0.9),
            Err(ReferenceError::BadIor(_))
        ));
    }
}
