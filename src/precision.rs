//! Precision profiles: a number format for every place the pipeline stores or rounds a value.
//!
//! See `docs/precision.md`. A profile is chosen per run; the op list is the same for all of them.
//! When every format in a profile is fixed point (`unormN`, `sI.F`, `sN`), the VM runs its
//! integer path ([`crate::arith::Fixed`]) and every operation is one documented integer formula —
//! the GPU backend reproduces those bit for bit. Otherwise it runs the float path
//! ([`crate::arith::Float`]) in f32 or f64, emulating any unorm stores by rounding.

use serde::Serialize;
use std::fmt;

/// A format for colour values (transfer intermediates, table entries, texels, texture
/// coordinates, the framebuffer).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Format {
    /// Unsigned normalised N-bit: clamp to [0,1], store round(x·(2ᴺ−1)). 1 ≤ N ≤ 16.
    Unorm(u32),
    /// IEEE single; clamped only where GL clamps.
    F32,
    /// IEEE double; clamped only where GL clamps.
    F64,
}

/// A format for coefficients: scale, bias, kernel taps, colour-matrix entries, accum values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum CoefFormat {
    /// Signed two's-complement fixed point `sI.F`: value = k / 2^F, range [−2^I, 2^I − 2^−F].
    Fixed {
        int_bits: u32,
        frac_bits: u32,
    },
    F32,
    F64,
}

/// A format for the accumulation buffer, whose values lie in [−1, 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum AccumFormat {
    /// Signed normalised N-bit: value = k / (2^(N−1) − 1), k in [−(2^(N−1)−1), 2^(N−1)−1].
    Snorm(u32),
    F32,
    F64,
}

/// How a fixed-point result is brought back to its format when it falls between two codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Rounding {
    /// Round to nearest, ties toward +∞: ⌊x + ½⌋. (Exact halves are rare at these precisions
    /// and the rule is cheap in integers: add half, shift.)
    Nearest,
    /// Truncate toward −∞: ⌊x⌋, as much hardware did.
    Truncate,
}

/// Resource limits, enforced before anything is allocated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Limits {
    /// Largest image width or height.
    pub max_side: u32,
    /// Largest image pixel count (width × height).
    pub max_pixels: u64,
    /// Largest convolution filter width or height (GL MAX_CONVOLUTION_WIDTH/HEIGHT).
    pub max_kernel: u32,
    /// Widest colour table and histogram (GL MAX_COLOR_TABLE_WIDTH / histogram width).
    pub max_table: u32,
    /// Largest 1D/2D texture side.
    pub max_texture: u32,
    /// Largest 3D texture side (GL MAX_3D_TEXTURE_SIZE).
    pub max_3d: u32,
    /// Bytes one run may hold in images, textures and accumulation buffers together (and a
    /// `compare` in its two images and picture); 0 means [`default_memory_budget`]. Checked
    /// before each allocation: [`Limits::memory_budget`].
    pub max_bytes: u64,
}

impl Limits {
    pub const DEFAULT: Limits = Limits {
        max_side: 8192,
        max_pixels: 1 << 24,
        max_kernel: 31,
        max_table: 4096,
        max_texture: 4096,
        max_3d: 256,
        max_bytes: 0,
    };

    /// The memory budget in bytes: `max_bytes`, or the machine's default when it is 0.
    pub fn memory_budget(&self) -> u64 {
        if self.max_bytes == 0 {
            default_memory_budget()
        } else {
            self.max_bytes
        }
    }

    /// Refuses `bytes` more on top of `held` when that passes the budget. `what` names the
    /// thing being made, for the message.
    pub fn reserve(&self, what: &str, held: u64, bytes: u64) -> Result<(), String> {
        let budget = self.memory_budget();
        let after = held.saturating_add(bytes);
        if after > budget {
            return Err(format!(
                "{what} needs {} more, {} in all, over the memory budget of {} (raise it with the profile key maxmem, e.g. --precision gl8,maxmem=8G)",
                human_bytes(bytes),
                human_bytes(after),
                human_bytes(budget)
            ));
        }
        Ok(())
    }
}

/// Half the memory this process may use: the smaller of the machine's physical memory and the
/// cgroup's limit (a container), halved; 4 GiB where neither can be read. Half, so that the
/// working copies an operation makes (at most two images of the largest size) and the rest of
/// the system still fit.
pub fn default_memory_budget() -> u64 {
    static BUDGET: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *BUDGET.get_or_init(|| {
        let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
            let line = t.lines().find(|l| l.starts_with("MemTotal:"))?;
            let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kb * 1024)
        });
        let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
            .ok()
            .and_then(|t| t.trim().parse::<u64>().ok());
        match (meminfo, cgroup) {
            (Some(m), Some(c)) => m.min(c) / 2,
            (Some(m), None) => m / 2,
            (None, Some(c)) => c / 2,
            (None, None) => 4 << 30,
        }
    })
}

/// Bytes as a person reads them: `512 B`, `3.0 MiB`, `12.0 GiB`.
pub fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// A byte count with an optional binary suffix: `65536`, `512K`, `64M`, `8G`, `1T` (also
/// `KiB`, `MB`, …: every suffix is binary).
pub fn parse_bytes(v: &str) -> Result<u64, String> {
    let t = v.trim();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let n: u64 = num
        .parse()
        .map_err(|_| format!("`{v}` is not a byte count (e.g. 512M, 8G)"))?;
    let shift = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        "T" | "TB" | "TIB" => 40,
        _ => return Err(format!("`{v}`: unknown unit `{unit}`; use K, M, G or T")),
    };
    let bytes = n
        .checked_mul(1u64 << shift)
        .filter(|&b| b <= 1 << 50)
        .ok_or_else(|| format!("`{v}` is over 1 PiB"))?;
    if bytes == 0 {
        return Err("the memory budget must be at least 1 byte".into());
    }
    Ok(bytes)
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Profile {
    pub name: String,
    /// After each pixel-transfer stage.
    pub transfer: Format,
    /// Colour-table entries.
    pub table: Format,
    /// Convolution filter taps.
    pub kernel: CoefFormat,
    /// Colour-matrix entries, scale/bias values and accum operands.
    pub matrix: CoefFormat,
    /// Texture coordinates taken from colour components (SGIX pixel texture).
    pub texcoord: Format,
    /// Stored texels.
    pub texel: Format,
    /// LINEAR filter weight bits (None: exact weights).
    pub weight_bits: Option<u32>,
    /// Framebuffer (blending happens here).
    pub fb: Format,
    pub accum: AccumFormat,
    pub rounding: Rounding,
    pub limits: Limits,
}

/// The arithmetic a profile runs in: integer formulas when every format is fixed point (bit-exact
/// with the GPU backend), else floats, in f64 when any format is f64.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arithmetic {
    Integer,
    F32,
    F64,
}

impl Arithmetic {
    /// "integer", "f32" or "f64", as `run --json` and the study report it.
    pub fn name(self) -> &'static str {
        match self {
            Arithmetic::Integer => "integer",
            Arithmetic::F32 => "f32",
            Arithmetic::F64 => "f64",
        }
    }
}

/// The names of the presets, in the order `fixedpipe precisions` lists them.
pub const PRESETS: &[&str] = &["gl8", "gl10", "gl12", "gl16", "spec", "f32", "ideal"];

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("precision profile `{text}`: {why}")]
pub struct ProfileError {
    pub text: String,
    pub why: String,
}

impl Profile {
    /// The `glN` presets: everything N-bit clamped, as on the thesis's hardware (N = 8) and the
    /// high-end machines of 2000 (N = 12). Coefficients get N + 4 fraction bits and 8 integer
    /// bits (range ±256: a derivative kernel scaled by 1/Δ needs tens).
    fn gl(n: u32) -> Profile {
        Profile {
            name: format!("gl{n}"),
            transfer: Format::Unorm(n),
            table: Format::Unorm(n),
            kernel: CoefFormat::Fixed {
                int_bits: 8,
                frac_bits: n + 4,
            },
            matrix: CoefFormat::Fixed {
                int_bits: 8,
                frac_bits: n + 4,
            },
            texcoord: Format::Unorm(n),
            texel: Format::Unorm(n),
            weight_bits: Some(n),
            fb: Format::Unorm(n),
            accum: AccumFormat::Snorm(2 * n),
            rounding: Rounding::Nearest,
            limits: Limits::DEFAULT,
        }
    }

    /// Looks up a preset by name.
    pub fn preset(name: &str) -> Option<Profile> {
        Some(match name {
            "gl8" => Profile::gl(8),
            "gl10" => Profile::gl(10),
            "gl12" => Profile::gl(12),
            "gl16" => Profile::gl(16),
            // A conformant float software GL: float intermediates, clamped only where the spec
            // clamps; 8-bit framebuffer and texels, 16-bit accumulation buffer.
            "spec" => Profile {
                name: "spec".into(),
                transfer: Format::F32,
                table: Format::F32,
                kernel: CoefFormat::F32,
                matrix: CoefFormat::F32,
                texcoord: Format::F32,
                texel: Format::Unorm(8),
                weight_bits: None,
                fb: Format::Unorm(8),
                accum: AccumFormat::Snorm(16),
                rounding: Rounding::Nearest,
                limits: Limits::DEFAULT,
            },
            "f32" => Profile::float("f32", Format::F32, CoefFormat::F32, AccumFormat::F32),
            "ideal" => Profile::float("ideal", Format::F64, CoefFormat::F64, AccumFormat::F64),
            _ => return None,
        })
    }

    fn float(name: &str, f: Format, c: CoefFormat, a: AccumFormat) -> Profile {
        Profile {
            name: name.into(),
            transfer: f,
            table: f,
            kernel: c,
            matrix: c,
            texcoord: f,
            texel: f,
            weight_bits: None,
            fb: f,
            accum: a,
            rounding: Rounding::Nearest,
            limits: Limits::DEFAULT,
        }
    }

    pub fn ideal() -> Profile {
        Profile::preset("ideal").unwrap()
    }
    pub fn gl8() -> Profile {
        Profile::preset("gl8").unwrap()
    }

    /// Parses a preset name or a custom profile: `[PRESET,]key=value[,key=value]…`.
    /// Without a leading preset, keys override `gl8`. Keys: transfer, table, texcoord, texel, fb
    /// (`unormN` | `f32` | `f64`); kernel, matrix (`sI.F` | `f32` | `f64`); accum (`sN` | `f32` |
    /// `f64`); weight (bits, or `exact`); round (`nearest` | `truncate`); maxside, maxpixels,
    /// maxkernel, maxtable, maxtexture, max3d (integers); maxmem (bytes: `512M`, `8G`).
    pub fn parse(text: &str) -> Result<Profile, ProfileError> {
        let err = |why: String| ProfileError {
            text: text.to_string(),
            why,
        };
        let text_t = text.trim();
        if text_t.is_empty() {
            return Err(err(
                "empty profile; try one of gl8, gl10, gl12, gl16, spec, f32, ideal".into(),
            ));
        }
        let mut parts = text_t.split(',').map(str::trim).peekable();
        let first = *parts.peek().unwrap();
        let mut p = if !first.contains('=') {
            parts.next();
            Profile::preset(first).ok_or_else(|| {
                err(format!(
                    "unknown preset `{first}`; the presets are {}",
                    PRESETS.join(", ")
                ))
            })?
        } else {
            Profile::gl8()
        };
        let mut custom = false;
        for part in parts {
            let Some((key, value)) = part.split_once('=') else {
                return Err(err(format!(
                    "`{part}` is not key=value (a preset may only come first)"
                )));
            };
            let (key, value) = (key.trim(), value.trim());
            let e = |why: String| err(format!("{key}={value}: {why}"));
            custom = true;
            match key {
                "transfer" => p.transfer = parse_format(value).map_err(e)?,
                "table" => p.table = parse_format(value).map_err(e)?,
                "texcoord" => p.texcoord = parse_format(value).map_err(e)?,
                "texel" => p.texel = parse_format(value).map_err(e)?,
                "fb" | "framebuffer" => p.fb = parse_format(value).map_err(e)?,
                "kernel" => p.kernel = parse_coef(value).map_err(e)?,
                "matrix" => p.matrix = parse_coef(value).map_err(e)?,
                "accum" => p.accum = parse_accum(value).map_err(e)?,
                "weight" => {
                    p.weight_bits = if value == "exact" {
                        None
                    } else {
                        Some(parse_int(value, 1, 16).map_err(e)?)
                    }
                }
                "round" => {
                    p.rounding = match value {
                        "nearest" => Rounding::Nearest,
                        "truncate" | "trunc" => Rounding::Truncate,
                        _ => return Err(e("expected `nearest` or `truncate`".into())),
                    }
                }
                "maxside" => p.limits.max_side = parse_int(value, 1, 1 << 16).map_err(e)?,
                "maxpixels" => {
                    p.limits.max_pixels = parse_int(value, 1, 1 << 28).map_err(e)? as u64
                }
                "maxkernel" => p.limits.max_kernel = parse_int(value, 1, 255).map_err(e)?,
                "maxtable" => p.limits.max_table = parse_int(value, 1, 1 << 16).map_err(e)?,
                "maxtexture" => p.limits.max_texture = parse_int(value, 1, 1 << 14).map_err(e)?,
                "max3d" => p.limits.max_3d = parse_int(value, 1, 1024).map_err(e)?,
                "maxmem" => p.limits.max_bytes = parse_bytes(value).map_err(e)?,
                _ => {
                    return Err(err(format!(
                        "unknown key `{key}`; keys are transfer, table, kernel, matrix, texcoord, texel, \
                         weight, fb, accum, round, maxside, maxpixels, maxkernel, maxtable, maxtexture, max3d, maxmem"
                    )));
                }
            }
        }
        if custom {
            p.name = text_t.to_string();
        }
        p.validate().map_err(err)?;
        Ok(p)
    }

    /// Cross-field rules: integer arithmetic must fit in 64 bits (and in the GPU's emulated
    /// 64-bit integers).
    fn validate(&self) -> Result<(), String> {
        if let CoefFormat::Fixed {
            int_bits,
            frac_bits,
        } = self.kernel.max_fixed(self.matrix)
        {
            if int_bits + frac_bits > 30 {
                return Err(format!(
                    "coefficients s{int_bits}.{frac_bits} exceed 31 bits with sign"
                ));
            }
        }
        Ok(())
    }

    /// The number system a run of this profile computes in — the one place the choice is made
    /// (`vm::run::AnyMachine`, the GPU machine, crosscheck and the tests follow it).
    pub fn arithmetic(&self) -> Arithmetic {
        if self.is_fixed() {
            Arithmetic::Integer
        } else if self.wants_f64() {
            Arithmetic::F64
        } else {
            Arithmetic::F32
        }
    }

    /// True when every format is fixed point, so the integer path runs (bit-exact on GPU).
    pub fn is_fixed(&self) -> bool {
        let u = |f: Format| matches!(f, Format::Unorm(_));
        u(self.transfer)
            && u(self.table)
            && u(self.texcoord)
            && u(self.texel)
            && u(self.fb)
            && matches!(self.kernel, CoefFormat::Fixed { .. })
            && matches!(self.matrix, CoefFormat::Fixed { .. })
            && matches!(self.accum, AccumFormat::Snorm(_))
            && self.weight_bits.is_some()
    }

    /// True when the float path should compute in f64 (any f64 format).
    pub fn wants_f64(&self) -> bool {
        [
            self.transfer,
            self.table,
            self.texcoord,
            self.texel,
            self.fb,
        ]
        .contains(&Format::F64)
            || self.kernel == CoefFormat::F64
            || self.matrix == CoefFormat::F64
            || self.accum == AccumFormat::F64
    }

    /// One line per format, for `fixedpipe precisions`.
    pub fn describe(&self) -> Vec<(&'static str, String)> {
        vec![
            ("transfer", self.transfer.to_string()),
            ("table", self.table.to_string()),
            ("kernel", self.kernel.to_string()),
            ("matrix", self.matrix.to_string()),
            ("texcoord", self.texcoord.to_string()),
            ("texel", self.texel.to_string()),
            (
                "weight",
                self.weight_bits
                    .map_or("exact".into(), |b| format!("{b} bits")),
            ),
            ("fb", self.fb.to_string()),
            ("accum", self.accum.to_string()),
            ("round", format!("{:?}", self.rounding).to_lowercase()),
            ("path", self.arithmetic().name().into()),
        ]
    }
}

impl CoefFormat {
    fn max_fixed(self, other: CoefFormat) -> CoefFormat {
        match (self, other) {
            (
                CoefFormat::Fixed {
                    int_bits: a,
                    frac_bits: b,
                },
                CoefFormat::Fixed {
                    int_bits: c,
                    frac_bits: d,
                },
            ) => {
                if a + b >= c + d {
                    self
                } else {
                    other
                }
            }
            (CoefFormat::Fixed { .. }, _) => self,
            _ => other,
        }
    }
}

fn parse_int(v: &str, lo: u32, hi: u32) -> Result<u32, String> {
    let n: u32 = v
        .parse()
        .map_err(|_| format!("`{v}` is not a whole number"))?;
    if n < lo || n > hi {
        return Err(format!("{n} is outside {lo}..={hi}"));
    }
    Ok(n)
}

fn parse_format(v: &str) -> Result<Format, String> {
    match v {
        "f32" => Ok(Format::F32),
        "f64" => Ok(Format::F64),
        _ => match v.strip_prefix("unorm") {
            Some(bits) => Ok(Format::Unorm(parse_int(bits, 1, 16)?)),
            None => Err("expected unormN (N = 1..16), f32 or f64".into()),
        },
    }
}

fn parse_coef(v: &str) -> Result<CoefFormat, String> {
    match v {
        "f32" => Ok(CoefFormat::F32),
        "f64" => Ok(CoefFormat::F64),
        _ => {
            let bad = || {
                "expected sI.F (e.g. s4.12: sign, 4 integer bits, 12 fraction bits), f32 or f64"
                    .to_string()
            };
            let rest = v.strip_prefix('s').ok_or_else(bad)?;
            let (i, f) = rest.split_once('.').ok_or_else(bad)?;
            let int_bits = parse_int(i, 0, 16)?;
            let frac_bits = parse_int(f, 1, 28)?;
            Ok(CoefFormat::Fixed {
                int_bits,
                frac_bits,
            })
        }
    }
}

fn parse_accum(v: &str) -> Result<AccumFormat, String> {
    match v {
        "f32" => Ok(AccumFormat::F32),
        "f64" => Ok(AccumFormat::F64),
        _ => match v.strip_prefix('s') {
            Some(bits) => Ok(AccumFormat::Snorm(parse_int(bits, 2, 32)?)),
            None => Err("expected sN (N = 2..32), f32 or f64".into()),
        },
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Format::Unorm(n) => write!(f, "unorm{n}"),
            Format::F32 => f.write_str("f32"),
            Format::F64 => f.write_str("f64"),
        }
    }
}
impl fmt::Display for CoefFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CoefFormat::Fixed {
                int_bits,
                frac_bits,
            } => write!(f, "s{int_bits}.{frac_bits}"),
            CoefFormat::F32 => f.write_str("f32"),
            CoefFormat::F64 => f.write_str("f64"),
        }
    }
}
impl fmt::Display for AccumFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AccumFormat::Snorm(n) => write!(f, "s{n}"),
            AccumFormat::F32 => f.write_str("f32"),
            AccumFormat::F64 => f.write_str("f64"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_gl_presets_are_fixed() {
        for name in PRESETS {
            let p = Profile::parse(name).unwrap();
            assert_eq!(&p.name, name);
            assert_eq!(p.is_fixed(), name.starts_with("gl"), "{name}");
        }
        assert!(Profile::ideal().wants_f64());
        assert!(!Profile::preset("f32").unwrap().wants_f64());
    }

    #[test]
    fn custom_profile_overrides_keys() {
        let p = Profile::parse("transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12")
            .unwrap();
        assert_eq!(p.transfer, Format::Unorm(10));
        assert_eq!(p.table, Format::Unorm(12));
        assert_eq!(
            p.kernel,
            CoefFormat::Fixed {
                int_bits: 4,
                frac_bits: 12
            }
        );
        assert!(p.is_fixed());
        let p = Profile::parse("gl12, maxtable=256, round=truncate").unwrap();
        assert_eq!(p.limits.max_table, 256);
        assert_eq!(p.rounding, Rounding::Truncate);
        assert_eq!(p.transfer, Format::Unorm(12));
    }

    #[test]
    fn bad_profiles_name_the_offending_part() {
        for (text, needle) in [
            ("gl9", "unknown preset `gl9`"),
            ("transfer=unorm17", "transfer=unorm17"),
            ("kernel=s4", "kernel=s4"),
            ("colour=unorm8", "unknown key `colour`"),
            ("gl8,gl12", "not key=value"),
            ("kernel=s16.20", "exceed 31 bits"),
            ("", "empty"),
        ] {
            let e = Profile::parse(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }
}

#[cfg(test)]
mod budget_tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_binary_suffixes_and_refuse_the_rest() {
        assert_eq!(parse_bytes("65536"), Ok(65536));
        assert_eq!(parse_bytes("512K"), Ok(512 << 10));
        assert_eq!(parse_bytes("64M"), Ok(64 << 20));
        assert_eq!(parse_bytes("8GiB"), Ok(8 << 30));
        assert_eq!(parse_bytes("1t"), Ok(1 << 40));
        for bad in ["", "G", "1.5G", "-1", "8Q", "0", "99999999T"] {
            assert!(parse_bytes(bad).is_err(), "{bad}");
        }
        let p = Profile::parse("ideal,maxmem=100M").unwrap();
        assert_eq!(p.limits.memory_budget(), 100 << 20);
        assert!(Profile::parse("gl8,maxmem=lots").is_err());
    }

    #[test]
    fn the_budget_refuses_what_passes_it_and_no_less() {
        let l = Limits {
            max_bytes: 1000,
            ..Limits::DEFAULT
        };
        assert!(l.reserve("x", 400, 600).is_ok());
        let e = l.reserve("image a", 400, 601).unwrap_err();
        assert!(
            e.starts_with(
                "image a needs 601 B more, 1001 B in all, over the memory budget of 1000 B"
            ),
            "{e}"
        );
        assert!(l.reserve("x", u64::MAX, 1).is_err());
        assert!(Limits::DEFAULT.memory_budget() >= 1 << 20);
        assert_eq!(human_bytes(3 << 20), "3.0 MiB");
    }
}
