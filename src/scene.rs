//! Scene descriptions: the water surface, the pool, the sun and the effects to simulate.
//!
//! A scene is read from TOML (see `programs/scenes/*.toml` for examples). Every field has a
//! default, so a partial file works; unknown fields are errors, so a typo cannot silently fall back
//! to a default. The schema, with the defaults:
//!
//! ```toml
//! [grid]
//! size = 128          # N: the grid is N×N cells
//! extent = 1.0        # L: side of the (periodic) domain in world units; cell Δ = L/N
//!
//! [water]
//! depth = 0.25        # d: mean surface z = 0, flat bottom at z = −d
//! ior = 1.333         # index of refraction (used for all channels unless dispersion is on)
//! ior_r = 1.331       # per-channel indices, used only with effects.dispersion = true
//! ior_g = 1.336
//! ior_b = 1.343
//! [[water.waves]]     # none by default (flat water); each adds
//! amplitude = 0.004   #   h += A sin(2π(m x + n y)/L − ω t + phase),  ω = √(g |k|), g = 9.81
//! m = 1
//! n = 2
//! phase = 0.0
//!
//! [light]
//! elevation = 60.0    # degrees above the horizon, in (0, 90]
//! azimuth = 0.0       # degrees, counter-clockwise from +x
//! intensity = 1.0     # L0, irradiance of the sunlight on a plane normal to it
//!
//! [effects]
//! fresnel = true      # multiply by the Fresnel transmittance T(θi)
//! extinction = 0.0    # κ per world unit of underwater path (0 = off)
//! diffusion = 0.0     # β: landing spot spread as a Gaussian of σ = β·s (0 = off)
//! dispersion = false  # one ior per colour channel (water.ior_r/g/b)
//!
//! [time]
//! t = 0.0             # seconds
//! fps = 24.0          # frames per second of an animation
//! ```
//!
//! The physics these parameters feed is stated step by step in `crate::reference`; the analytic
//! helpers here ([`Scene::height`], [`Scene::gradient`], [`Scene::hessian`], [`Scene::light_dir`])
//! are what that physical reference traces with.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Gravitational acceleration (world units per second², world units taken as metres) in the
/// deep-water dispersion relation ω = √(g|k|).
pub const GRAVITY: f64 = 9.81;

/// Largest accepted grid size N.
pub const MAX_GRID: usize = 4096;

/// Why a scene could not be loaded or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("cannot read scene file {}: {source}", .path.display())]
    Io {
        /// The file that was being read.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML or does not match the schema (unknown field, wrong type …).
    /// `message` is toml's own message, which gives the line and column and names the field.
    #[error("{}{message}", origin(.path))]
    Parse {
        /// The file, when the scene came from a file.
        path: Option<PathBuf>,
        /// toml's error message (includes line, column and a snippet).
        message: String,
    },
    /// A value is out of range.
    #[error("{}invalid scene: {field} = {value}: {reason}", origin(.path))]
    Invalid {
        /// The file, when the scene came from a file.
        path: Option<PathBuf>,
        /// Dotted path of the offending field, e.g. `water.waves[2].amplitude`.
        field: String,
        /// The offending value, as written by `{:?}`.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
}

fn origin(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

impl SceneError {
    /// The dotted field name of an [`SceneError::Invalid`] error, if this is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            SceneError::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }

    fn with_path(self, p: &Path) -> Self {
        match self {
            SceneError::Parse { message, .. } => SceneError::Parse {
                path: Some(p.to_path_buf()),
                message,
            },
            SceneError::Invalid {
                field,
                value,
                reason,
                ..
            } => SceneError::Invalid {
                path: Some(p.to_path_buf()),
                field,
                value,
                reason,
            },
            e => e,
        }
    }
}

/// The simulation grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Grid {
    /// N: the grid has N×N cells (1 ≤ N ≤ 4096). Default 128.
    pub size: usize,
    /// L: side of the square periodic domain, world units (> 0). Default 1.0.
    pub extent: f64,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            size: 128,
            extent: 1.0,
        }
    }
}

/// One sinusoidal wave component,
/// h += A sin(2π(m x + n y)/L − ω t + phase) with ω = √(g|k|), |k| = 2π√(m² + n²)/L.
///
/// The integer wave numbers m, n make every wave periodic on the domain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Wave {
    /// A: amplitude in world units (finite; may be negative or 0). Default 0.004.
    pub amplitude: f64,
    /// m: number of periods across the domain along x; |m| < N/2 (below the grid's Nyquist
    /// limit), and m, n not both 0. Default 1.
    pub m: i32,
    /// n: number of periods across the domain along y; |n| < N/2. Default 2.
    pub n: i32,
    /// Phase offset in radians (finite). Default 0.
    pub phase: f64,
}

impl Default for Wave {
    fn default() -> Self {
        Wave {
            amplitude: 0.004,
            m: 1,
            n: 2,
            phase: 0.0,
        }
    }
}

impl Wave {
    /// Wave vector k = 2π(m, n)/L, radians per world unit.
    pub fn k(&self, extent: f64) -> [f64; 2] {
        [
            2.0 * PI * self.m as f64 / extent,
            2.0 * PI * self.n as f64 / extent,
        ]
    }

    /// |k|, radians per world unit.
    pub fn k_norm(&self, extent: f64) -> f64 {
        let [kx, ky] = self.k(extent);
        kx.hypot(ky)
    }

    /// Angular frequency ω = √(g|k|) (deep-water gravity waves), radians per second.
    pub fn omega(&self, extent: f64) -> f64 {
        (GRAVITY * self.k_norm(extent)).sqrt()
    }

    /// The wave's phase k·(x, y) − ω t + phase at a point and time.
    pub fn phase_at(&self, x: f64, y: f64, extent: f64, t: f64) -> f64 {
        self.term(extent, t).phase(x, y)
    }

    /// The wave with k and the time-dependent phase evaluated once, for fast repeated evaluation.
    pub fn term(&self, extent: f64, t: f64) -> WaveTerm {
        let [kx, ky] = self.k(extent);
        WaveTerm {
            amplitude: self.amplitude,
            kx,
            ky,
            phase0: self.phase - self.omega(extent) * t,
        }
    }
}

/// A wave at a fixed time: h += amplitude · sin(kx x + ky y + phase0).
/// Every height, slope and curvature in this crate's reference is evaluated through this type,
/// so all of them agree bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveTerm {
    /// A, world units.
    pub amplitude: f64,
    /// k_x = 2π m / L.
    pub kx: f64,
    /// k_y = 2π n / L.
    pub ky: f64,
    /// phase − ω t.
    pub phase0: f64,
}

impl WaveTerm {
    /// The phase kx x + ky y + phase0.
    pub fn phase(&self, x: f64, y: f64) -> f64 {
        self.kx * x + self.ky * y + self.phase0
    }
}

/// Height and gradient `(h, hx, hy)` of a sum of wave terms at (x, y).
pub fn surface_height_gradient(terms: &[WaveTerm], x: f64, y: f64) -> (f64, f64, f64) {
    let (mut h, mut hx, mut hy) = (0.0, 0.0, 0.0);
    for w in terms {
        let (s, c) = w.phase(x, y).sin_cos();
        h += w.amplitude * s;
        hx += w.amplitude * c * w.kx;
        hy += w.amplitude * c * w.ky;
    }
    (h, hx, hy)
}

/// The water body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Water {
    /// d: depth from the mean surface z = 0 to the flat bottom z = −d, world units (> 0 and
    /// greater than the sum of |amplitude|, so the surface never reaches the bottom). Default 0.25.
    pub depth: f64,
    /// Index of refraction of the water, in (1, 3]. Default 1.333.
    pub ior: f64,
    /// Index of refraction for the red channel when `effects.dispersion` is on. Default 1.331.
    pub ior_r: f64,
    /// Index of refraction for the green channel when `effects.dispersion` is on. Default 1.336.
    pub ior_g: f64,
    /// Index of refraction for the blue channel when `effects.dispersion` is on. Default 1.343.
    pub ior_b: f64,
    /// The wave components; empty (flat water) by default.
    pub waves: Vec<Wave>,
}

impl Default for Water {
    fn default() -> Self {
        Water {
            depth: 0.25,
            ior: 1.333,
            ior_r: 1.331,
            ior_g: 1.336,
            ior_b: 1.343,
            waves: Vec::new(),
        }
    }
}

/// The sun: a parallel beam.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Light {
    /// e: elevation above the horizon in degrees, in (0, 90] (90 = straight down). Default 60.
    pub elevation: f64,
    /// a: azimuth in degrees, counter-clockwise from +x, of the direction the light comes *from*
    /// (finite). Default 0.
    pub azimuth: f64,
    /// L0: irradiance on a plane normal to the beam (finite, > 0). Default 1.
    pub intensity: f64,
}

impl Default for Light {
    fn default() -> Self {
        Light {
            elevation: 60.0,
            azimuth: 0.0,
            intensity: 1.0,
        }
    }
}

/// Which effects to simulate (an effect that is off costs nothing: docs/effects.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Effects {
    /// Multiply the transmitted power by the unpolarised Fresnel transmittance. Default true.
    pub fresnel: bool,
    /// κ: extinction coefficient per world unit of underwater path, power × e^{−κ s}
    /// (finite, ≥ 0; 0 = off). Default 0.
    pub extinction: f64,
    /// β: forward-scattering spread, the landing spot becomes a Gaussian of standard deviation
    /// σ = β·s, s the underwater path length (finite, ≥ 0; 0 = off). Default 0.
    pub diffusion: f64,
    /// Chromatic dispersion: one ior per colour channel (`water.ior_r/g/b`). Default false.
    pub dispersion: bool,
}

impl Default for Effects {
    fn default() -> Self {
        Effects {
            fresnel: true,
            extinction: 0.0,
            diffusion: 0.0,
            dispersion: false,
        }
    }
}

/// Time of the frame and the animation rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Time {
    /// t: time of the (first) frame in seconds (finite). Default 0.
    pub t: f64,
    /// Frames per second of an animation (finite, > 0). Default 24.
    pub fps: f64,
}

impl Default for Time {
    fn default() -> Self {
        Time { t: 0.0, fps: 24.0 }
    }
}

/// A complete scene. `Scene::default()` is the schema's defaults (flat water on a 128² grid);
/// [`Scene::default_pool`] is the built-in lively pool.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scene {
    /// The simulation grid.
    pub grid: Grid,
    /// The water body and its waves.
    pub water: Water,
    /// The sun.
    pub light: Light,
    /// Which effects to simulate.
    pub effects: Effects,
    /// Frame time.
    pub time: Time,
}

fn invalid(field: impl Into<String>, value: impl std::fmt::Debug, reason: &str) -> SceneError {
    SceneError::Invalid {
        path: None,
        field: field.into(),
        value: format!("{value:?}"),
        reason: reason.to_string(),
    }
}

impl Scene {
    /// Parses a scene from TOML text and validates it ([`Scene::validate`]).
    /// Missing fields take their defaults; unknown fields are errors.
    pub fn from_toml_str(text: &str) -> Result<Scene, SceneError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SceneError::Parse {
            path: None,
            message: e.to_string(),
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// Reads, parses and validates a scene file. Errors name the file; parse errors give toml's
    /// line and column.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text =
            crate::files::read_text(path, crate::files::MAX_SCENE_BYTES).map_err(|source| {
                SceneError::Io {
                    path: path.to_path_buf(),
                    source,
                }
            })?;
        Scene::from_toml_str(&text).map_err(|e| e.with_path(path))
    }

    /// The scene as TOML text (round-trips through [`Scene::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a Scene always serialises to TOML")
    }

    /// Checks every value's range. The error names the first offending field (dotted path), its
    /// value and the rule it breaks.
    pub fn validate(&self) -> Result<(), SceneError> {
        let g = &self.grid;
        if g.size == 0 || g.size > MAX_GRID {
            return Err(invalid("grid.size", g.size, "must be in 1..=4096"));
        }
        if !(g.extent.is_finite() && g.extent > 0.0) {
            return Err(invalid("grid.extent", g.extent, "must be finite and > 0"));
        }
        let w = &self.water;
        if !(w.depth.is_finite() && w.depth > 0.0) {
            return Err(invalid("water.depth", w.depth, "must be finite and > 0"));
        }
        for (name, v) in [
            ("water.ior", w.ior),
            ("water.ior_r", w.ior_r),
            ("water.ior_g", w.ior_g),
            ("water.ior_b", w.ior_b),
        ] {
            if !(v > 1.0 && v <= 3.0) {
                return Err(invalid(name, v, "must be in (1, 3]"));
            }
        }
        let half = g.size as f64 / 2.0;
        for (i, wave) in w.waves.iter().enumerate() {
            let f = |s: &str| format!("water.waves[{i}].{s}");
            if !wave.amplitude.is_finite() {
                return Err(invalid(f("amplitude"), wave.amplitude, "must be finite"));
            }
            if !wave.phase.is_finite() {
                return Err(invalid(f("phase"), wave.phase, "must be finite"));
            }
            if wave.m == 0 && wave.n == 0 {
                return Err(invalid(
                    f("m"),
                    (wave.m, wave.n),
                    "m and n are both 0: that is a constant offset, not a wave",
                ));
            }
            // A wave at or above the Nyquist limit cannot be represented on the grid.
            if (wave.m as f64).abs() >= half {
                return Err(invalid(f("m"), wave.m, "|m| must be below grid.size / 2"));
            }
            if (wave.n as f64).abs() >= half {
                return Err(invalid(f("n"), wave.n, "|n| must be below grid.size / 2"));
            }
        }
        let amp_sum: f64 = w.waves.iter().map(|w| w.amplitude.abs()).sum();
        if amp_sum >= w.depth {
            return Err(invalid(
                "water.depth",
                w.depth,
                &format!(
                    "must exceed the sum of |amplitude| ({amp_sum}) so the surface stays above the bottom"
                ),
            ));
        }
        let l = &self.light;
        if !(l.elevation > 0.0 && l.elevation <= 90.0) {
            return Err(invalid(
                "light.elevation",
                l.elevation,
                "must be in (0, 90] degrees",
            ));
        }
        if !l.azimuth.is_finite() {
            return Err(invalid("light.azimuth", l.azimuth, "must be finite"));
        }
        if !(l.intensity.is_finite() && l.intensity > 0.0) {
            return Err(invalid(
                "light.intensity",
                l.intensity,
                "must be finite and > 0",
            ));
        }
        let e = &self.effects;
        if !(e.extinction.is_finite() && e.extinction >= 0.0) {
            return Err(invalid(
                "effects.extinction",
                e.extinction,
                "must be finite and >= 0",
            ));
        }
        if !(e.diffusion.is_finite() && e.diffusion >= 0.0) {
            return Err(invalid(
                "effects.diffusion",
                e.diffusion,
                "must be finite and >= 0",
            ));
        }
        let t = &self.time;
        if !t.t.is_finite() {
            return Err(invalid("time.t", t.t, "must be finite"));
        }
        if !(t.fps.is_finite() && t.fps > 0.0) {
            return Err(invalid("time.fps", t.fps, "must be finite and > 0"));
        }
        Ok(())
    }

    /// The built-in default scene (identical to `programs/scenes/default.toml`): a lively pool of
    /// six waves in different directions on a 256² grid, max slope Σ A|k| ≈ 0.27 (the actual
    /// maximum of |∇h| at t = 0 is ≈ 0.18), depth 0.65 — just past the first focus (the sharpest
    /// crests focus at ≈ 0.57–0.66 under vertical light), so caustics are sharp lines without
    /// being far past focus. Sun at 60° elevation, Fresnel on, no extinction or diffusion.
    pub fn default_pool() -> Scene {
        let wave = |amplitude, m, n, phase| Wave {
            amplitude,
            m,
            n,
            phase,
        };
        Scene {
            grid: Grid {
                size: 256,
                extent: 1.0,
            },
            water: Water {
                depth: 0.65,
                waves: vec![
                    wave(0.0022, 4, 1, 0.3),
                    wave(0.0016, -3, 5, 1.7),
                    wave(0.0010, 7, -4, 4.1),
                    wave(0.0007, 1, -10, 2.6),
                    wave(0.00045, -11, -4, 5.3),
                    wave(0.0003, 8, 12, 0.9),
                ],
                ..Water::default()
            },
            light: Light::default(),
            effects: Effects::default(),
            time: Time::default(),
        }
    }

    /// Cell side Δ = L/N.
    pub fn cell(&self) -> f64 {
        self.grid.extent / self.grid.size as f64
    }

    /// The waves at the scene's time `time.t`, ready for repeated evaluation.
    pub fn wave_terms(&self) -> Vec<WaveTerm> {
        let (l, t) = (self.grid.extent, self.time.t);
        self.water.waves.iter().map(|w| w.term(l, t)).collect()
    }

    /// Surface height h(x, y) at the scene's time `time.t`.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.height_gradient(x, y).0
    }

    /// Analytic gradient (∂h/∂x, ∂h/∂y) at the scene's time.
    pub fn gradient(&self, x: f64, y: f64) -> (f64, f64) {
        let (_, hx, hy) = self.height_gradient(x, y);
        (hx, hy)
    }

    /// Height and gradient together, `(h, hx, hy)` (one sin/cos per wave).
    pub fn height_gradient(&self, x: f64, y: f64) -> (f64, f64, f64) {
        surface_height_gradient(&self.wave_terms(), x, y)
    }

    /// Analytic Hessian (h_xx, h_xy, h_yy) at the scene's time.
    pub fn hessian(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (mut hxx, mut hxy, mut hyy) = (0.0, 0.0, 0.0);
        for w in self.wave_terms() {
            let s = -w.amplitude * w.phase(x, y).sin();
            hxx += s * w.kx * w.kx;
            hxy += s * w.kx * w.ky;
            hyy += s * w.ky * w.ky;
        }
        (hxx, hxy, hyy)
    }

    /// Unit photon direction ℓ = −(cos e cos a, cos e sin a, sin e) (pointing down, away from
    /// the sun).
    pub fn light_dir(&self) -> [f64; 3] {
        let e = self.light.elevation.to_radians();
        let a = self.light.azimuth.to_radians();
        // Exactly vertical at 90° (cos(π/2) in f64 is 6e-17, not 0).
        let ce = if self.light.elevation == 90.0 {
            0.0
        } else {
            e.cos()
        };
        [-(ce * a.cos()), -(ce * a.sin()), -e.sin()]
    }

    /// Upper bound on the surface slope, Σ |A|·|k| (reached only where all waves align).
    pub fn max_slope(&self) -> f64 {
        let l = self.grid.extent;
        self.water
            .waves
            .iter()
            .map(|w| w.amplitude.abs() * w.k_norm(l))
            .sum()
    }

    /// Upper bound on the surface curvature, Σ |A|·|k|²; 1/((1 − 1/ior)·max_curvature) is a
    /// lower bound on the depth of the first focus under vertical light.
    pub fn max_curvature(&self) -> f64 {
        let l = self.grid.extent;
        self.water
            .waves
            .iter()
            .map(|w| w.amplitude.abs() * w.k_norm(l).powi(2))
            .sum()
    }

    /// True when there are no waves or all amplitudes are exactly 0.
    pub fn is_flat(&self) -> bool {
        self.water.waves.iter().all(|w| w.amplitude == 0.0)
    }

    /// The index of refraction of each colour channel (R, G, B): `water.ior_r/g/b` with
    /// dispersion on, otherwise `water.ior` three times.
    pub fn channel_iors(&self) -> [f64; 3] {
        if self.effects.dispersion {
            [self.water.ior_r, self.water.ior_g, self.water.ior_b]
        } else {
            [self.water.ior; 3]
        }
    }

    /// Number of frames of an animation of `seconds` seconds at `time.fps`
    /// (at least 1).
    pub fn frame_count(&self, seconds: f64) -> usize {
        ((seconds * self.time.fps).round() as usize).max(1)
    }

    /// The time of frame `i` of an animation: `time.t + i / fps`.
    pub fn frame_time(&self, i: usize) -> f64 {
        self.time.t + i as f64 / self.time.fps
    }

    /// A copy of the scene at time `t`.
    pub fn at_time(&self, t: f64) -> Scene {
        let mut s = self.clone();
        s.time.t = t;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_partial_files_work() {
        Scene::default().validate().unwrap();
        Scene::default_pool().validate().unwrap();
        let s = Scene::from_toml_str("[light]\nelevation = 30.0\n").unwrap();
        assert_eq!(s.light.elevation, 30.0);
        assert_eq!(s.grid, Grid::default());
        assert!(s.is_flat());
        let s = Scene::from_toml_str("[[water.waves]]\nm = 3\n").unwrap();
        assert_eq!(s.water.waves[0].m, 3);
        assert_eq!(s.water.waves[0].n, 2);
        assert_eq!(s.water.waves[0].amplitude, 0.004);
    }

    #[test]
    fn toml_round_trip() {
        let s = Scene::default_pool();
        let text = s.to_toml_string();
        assert_eq!(Scene::from_toml_str(&text).unwrap(), s);
    }

    #[test]
    fn unknown_field_is_named() {
        let err = Scene::from_toml_str("[water]\ndepht = 1.0\n").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, SceneError::Parse { .. }), "{msg}");
        assert!(msg.contains("depht"), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn out_of_range_values_are_named() {
        let cases = [
            ("[grid]\nsize = 0", "grid.size"),
            ("[grid]\nsize = 5000", "grid.size"),
            ("[grid]\nextent = -1.0", "grid.extent"),
            ("[grid]\nextent = inf", "grid.extent"),
            ("[water]\ndepth = 0.0", "water.depth"),
            ("[water]\nior = 1.0", "water.ior"),
            ("[water]\nior = 3.5", "water.ior"),
            ("[water]\nior_b = 0.5", "water.ior_b"),
            ("[light]\nelevation = 0.0", "light.elevation"),
            ("[light]\nelevation = 91.0", "light.elevation"),
            ("[light]\nintensity = 0.0", "light.intensity"),
            (
                "[[water.waves]]\namplitude = nan",
                "water.waves[0].amplitude",
            ),
            (
                "[[water.waves]]\n[[water.waves]]\nm = 0\nn = 0",
                "water.waves[1].m",
            ),
            ("[[water.waves]]\nm = 64", "water.waves[0].m"),
            ("[[water.waves]]\namplitude = 0.3", "water.depth"),
            ("[effects]\nextinction = -1.0", "effects.extinction"),
            ("[effects]\ndiffusion = -0.1", "effects.diffusion"),
            ("[time]\nfps = 0.0", "time.fps"),
            ("[time]\nt = nan", "time.t"),
        ];
        for (text, field) in cases {
            let err = Scene::from_toml_str(text).unwrap_err();
            assert_eq!(err.field(), Some(field), "{text}: {err}");
            assert!(err.to_string().contains(field), "{err}");
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let s = Scene::default_pool().at_time(0.37);
        let e = 1e-6;
        for &(x, y) in &[(0.1, 0.2), (0.53, 0.91), (0.77, 0.05)] {
            let (hx, hy) = s.gradient(x, y);
            let fx = (s.height(x + e, y) - s.height(x - e, y)) / (2.0 * e);
            let fy = (s.height(x, y + e) - s.height(x, y - e)) / (2.0 * e);
            assert!((hx - fx).abs() < 1e-7 && (hy - fy).abs() < 1e-7);
            let (hxx, hxy, hyy) = s.hessian(x, y);
            let g = |x, y| s.gradient(x, y);
            let fxx = (g(x + e, y).0 - g(x - e, y).0) / (2.0 * e);
            let fxy = (g(x, y + e).0 - g(x, y - e).0) / (2.0 * e);
            let fyy = (g(x, y + e).1 - g(x, y - e).1) / (2.0 * e);
            assert!((hxx - fxx).abs() < 1e-5 && (hxy - fxy).abs() < 1e-5);
            assert!((hyy - fyy).abs() < 1e-5);
            let (h2, hx2, hy2) = s.height_gradient(x, y);
            assert!(h2 == s.height(x, y) && hx2 == hx && hy2 == hy);
        }
        // Periodic: h(x + L, y) = h(x, y).
        assert!((s.height(0.3, 0.4) - s.height(1.3, 0.4)).abs() < 1e-12);
    }

    #[test]
    fn light_direction() {
        let mut s = Scene::default();
        s.light.elevation = 90.0;
        assert_eq!(s.light_dir(), [-0.0, -0.0, -1.0]);
        s.light.elevation = 30.0;
        s.light.azimuth = 90.0;
        let l = s.light_dir();
        assert!((l[0]).abs() < 1e-15 && (l[1] + 0.75f64.sqrt()).abs() < 1e-15);
        assert!((l[2] + 0.5).abs() < 1e-15);
    }

    #[test]
    fn default_pool_slope_in_range() {
        let s = Scene::default_pool();
        let m = s.max_slope();
        assert!((0.15..=0.3).contains(&m), "max slope {m}");
        assert_eq!(s.cell(), 1.0 / 256.0);
        assert!(!s.is_flat());
    }
}
