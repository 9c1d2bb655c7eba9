//! SGIX_pixel_texture: a fragment's colour components become texture coordinates
//! (s, t, r ← R, G, B), then an ordinary 1D/2D/3D texture lookup (NEAREST or LINEAR, CLAMP_TO_EDGE
//! or REPEAT) and a texture environment (REPLACE, MODULATE, ADD; GL 1.2.1 table 3.22 and
//! EXT_texture_env_add). This is how the pipeline evaluates functions of two or three variables.

use super::{BaseFormat, expand};
use crate::arith::{Arith, Slot};
use crate::ops::gl::{TexEnv, TexFilter, Wrap};

#[derive(Clone, Debug, PartialEq)]
pub struct Texture<Ar: Arith> {
    pub dims: u8,
    /// Width, height, depth (1 for unused axes).
    pub size: [u32; 3],
    pub format: BaseFormat,
    /// Texels at texel precision, expanded to RGBA positions, s fastest.
    pub texels: Vec<[Ar::S; 4]>,
}

/// A texel as glGetTexImage returns it in RGBA (GL 1.2.1 §6.1.4, table 6.1): ALPHA (0, 0, 0, A);
/// LUMINANCE (L, 0, 0, 1); LUMINANCE_ALPHA (L, 0, 0, A); INTENSITY (I, 0, 0, 1); RGB (R, G, B, 1);
/// RGBA as stored. `t` is the texel at RGBA positions ([`super::expand`]'s layout).
pub fn returned<S: Copy>(format: BaseFormat, t: [S; 4], zero: S, one: S) -> [S; 4] {
    match format {
        BaseFormat::Rgba => t,
        BaseFormat::Rgb => [t[0], t[1], t[2], one],
        BaseFormat::Alpha => [zero, zero, zero, t[3]],
        BaseFormat::Luminance | BaseFormat::Intensity => [t[0], zero, zero, one],
        BaseFormat::LuminanceAlpha => [t[0], zero, zero, t[3]],
    }
}

impl<Ar: Arith> Texture<Ar> {
    /// Texels from host values (each with `format.components()` values), clamped to [0,1].
    pub fn define(
        ar: &Ar,
        dims: u8,
        size: [u32; 3],
        format: BaseFormat,
        entries: &[Vec<f64>],
    ) -> Result<Self, String> {
        let n = (size[0] * size[1] * size[2]) as usize;
        if entries.len() != n {
            return Err(format!(
                "a {}×{}×{} texture needs {n} texels, got {}",
                size[0],
                size[1],
                size[2],
                entries.len()
            ));
        }
        let k = format.components();
        let mut texels = Vec::new();
        texels
            .try_reserve_exact(n)
            .map_err(|_| format!("cannot allocate a texture of {n} texels"))?;
        for (t, e) in entries.iter().enumerate() {
            if e.len() != k {
                return Err(format!(
                    "texel {t} has {} components; a {} texture needs {k}",
                    e.len(),
                    format.name()
                ));
            }
            let v: Vec<Ar::S> = e.iter().map(|&x| ar.store(x, Slot::Texel)).collect();
            texels.push(expand(format, &v, ar.one(Slot::Texel)));
        }
        Ok(Texture {
            dims,
            size,
            format,
            texels,
        })
    }

    /// The filtered texel for a fragment colour, in the transfer slot.
    #[inline]
    pub fn sample(&self, ar: &Ar, px: &[Ar::S; 4], filter: TexFilter, wrap: Wrap) -> [Ar::S; 4] {
        let linear = filter == TexFilter::Linear;
        let axes = self.address(ar, px, linear, wrap == Wrap::Repeat);
        self.filter(ar, &axes, linear, [true; 4])
    }

    /// The per-axis addresses (lower texel, upper texel, weight of the upper one) of a fragment
    /// colour, from [`Arith::tex_axis`] on every axis the texture has.
    #[inline]
    pub fn address(
        &self,
        ar: &Ar,
        px: &[Ar::S; 4],
        linear: bool,
        repeat: bool,
    ) -> [(u32, u32, Ar::Wt); 3] {
        let mut axes = [(0, 0, ar.wide_weight_zero()); 3];
        for (a, axis) in axes.iter_mut().enumerate().take(self.dims as usize) {
            *axis = ar.tex_axis(px[a], self.size[a], linear, repeat);
        }
        axes
    }

    /// Filters the texels that the per-axis addresses (lower texel, upper texel, weight of the
    /// upper one; from [`Arith::tex_axis`]) select, for the components in `wanted` (the others
    /// are left 0: the caller does not use them).
    #[inline]
    pub fn filter(
        &self,
        ar: &Ar,
        axes: &[(u32, u32, Ar::Wt); 3],
        linear: bool,
        wanted: [bool; 4],
    ) -> [Ar::S; 4] {
        let d = self.dims as usize;
        let idx = |k: usize| -> usize {
            let c = |a: usize| {
                if k >> a & 1 == 1 {
                    axes[a].1
                } else {
                    axes[a].0
                }
            } as usize;
            let (x, y, z) = (
                c(0),
                if d > 1 { c(1) } else { 0 },
                if d > 2 { c(2) } else { 0 },
            );
            (z * self.size[1] as usize + y) * self.size[0] as usize + x
        };
        if linear {
            let n = 1usize << d;
            let mut corner = [0usize; 8];
            for (k, i) in corner.iter_mut().enumerate().take(n) {
                *i = idx(k);
            }
            let w = [axes[0].2, axes[1].2, axes[2].2];
            let mut t = [[Ar::S::default(); 4]; 8];
            for (tk, &i) in t.iter_mut().zip(&corner).take(n) {
                *tk = self.texels[i];
            }
            ar.tex_filter_corners(&t[..n], &w[..d], wanted)
        } else {
            let texel = self.texels[idx(0)];
            let mut out = [Ar::S::default(); 4];
            for c in 0..4 {
                if wanted[c] {
                    out[c] = ar.tex_filter(&[texel[c]], &[]);
                }
            }
            out
        }
    }
}

/// Texture addresses tabulated per transfer code, one table per axis: `axes[a][q]` is
/// `tex_axis(q, size[a], linear, repeat)`, so a lookup replaces two divisions per axis and
/// is exact by construction. Built only for integer profiles (see [`Arith::transfer_codes`]).
#[derive(Debug)]
pub struct AxisTables<Ar: Arith> {
    axes: Vec<Vec<(u32, u32, Ar::Wt)>>,
}

impl<Ar: Arith> AxisTables<Ar> {
    pub fn build(ar: &Ar, tex: &Texture<Ar>, filter: TexFilter, wrap: Wrap) -> Option<Self> {
        let n = ar.transfer_codes()?;
        let linear = filter == TexFilter::Linear;
        let repeat = wrap == Wrap::Repeat;
        Some(AxisTables {
            axes: (0..tex.dims as usize)
                .map(|a| {
                    (0..n)
                        .map(|k| ar.tex_axis(ar.from_code(k), tex.size[a], linear, repeat))
                        .collect()
                })
                .collect(),
        })
    }

    /// The addresses of a fragment colour on every axis the texture has.
    #[inline]
    pub fn address(&self, ar: &Ar, px: &[Ar::S; 4]) -> [(u32, u32, Ar::Wt); 3] {
        let mut out = [(0, 0, ar.wide_weight_zero()); 3];
        for (a, table) in self.axes.iter().enumerate() {
            out[a] = table[ar.code(px[a])];
        }
        out
    }
}

/// The most entries a [`CodeTable`] may have (1 MiB of `[i32; 4]`): a 2D texture in an 8-bit
/// transfer format, a 1D one up to 16 bits.
pub const CODE_TABLE_MAX: usize = 1 << 16;

/// The filtered texel of every combination of transfer codes on the axes of a 1D or 2D texture:
/// `texels[s + n·t]` is `filter(address(s, t))` with s, t the codes of R and G, all four
/// components. A lookup replaces addressing and the 2^dims-texel weighted sum by one load, and
/// is exact by construction: the table holds the filter's own results. Built for integer
/// profiles when nᵈⁱᵐˢ ≤ [`CODE_TABLE_MAX`] (see [`PixelTexture`](crate::pipeline::draw::PixelTexture)
/// for when it pays).
#[derive(Debug)]
pub struct CodeTable<Ar: Arith> {
    n: usize,
    two_d: bool,
    /// One plane per component (a draw reads only the components it wants, so only those
    /// planes take cache space).
    planes: [Vec<Ar::S>; 4],
}

impl<Ar: Arith> CodeTable<Ar> {
    /// The number of entries a table for `tex` would have, or `None` when there is none
    /// (float profile, 3D texture, or more than [`CODE_TABLE_MAX`] entries).
    pub fn entries(ar: &Ar, tex: &Texture<Ar>) -> Option<usize> {
        let n = ar.transfer_codes()?;
        match tex.dims {
            1 => Some(n),
            2 => n.checked_mul(n),
            _ => None,
        }
        .filter(|&e| e <= CODE_TABLE_MAX)
    }

    pub fn build(ar: &Ar, tex: &Texture<Ar>, axes: &AxisTables<Ar>, linear: bool) -> Option<Self> {
        use rayon::prelude::*;
        let entries = Self::entries(ar, tex)?;
        let n = ar.transfer_codes()?;
        let mut texels = vec![[Ar::S::default(); 4]; entries];
        texels.par_chunks_mut(n).enumerate().for_each(|(t, row)| {
            for (s, out) in row.iter_mut().enumerate() {
                let px = [
                    ar.from_code(s),
                    ar.from_code(t),
                    ar.from_code(0),
                    ar.from_code(0),
                ];
                *out = tex.filter(ar, &axes.address(ar, &px), linear, [true; 4]);
            }
        });
        let planes = [0, 1, 2, 3].map(|c| texels.iter().map(|t| t[c]).collect());
        Some(CodeTable {
            n,
            two_d: tex.dims == 2,
            planes,
        })
    }

    /// The table index of a fragment colour (R, and G for a 2D texture, as coordinates).
    #[inline]
    fn index(&self, ar: &Ar, px: &[Ar::S; 4]) -> usize {
        if self.two_d {
            ar.code(px[0]) + self.n * ar.code(px[1])
        } else {
            ar.code(px[0])
        }
    }

    /// The filtered texels of a span of fragment colours, for the components in `wanted`
    /// (the others are left as they are).
    #[inline]
    pub fn lookup_span(
        &self,
        ar: &Ar,
        px: &[[Ar::S; 4]],
        out: &mut [[Ar::S; 4]],
        wanted: [bool; 4],
    ) {
        let mut index = [0usize; 64];
        for chunk in 0..px.len().div_ceil(64) {
            let lo = chunk * 64;
            let hi = (lo + 64).min(px.len());
            let index = &mut index[..hi - lo];
            for (i, p) in index.iter_mut().zip(&px[lo..hi]) {
                *i = self.index(ar, p);
            }
            for (c, plane) in self.planes.iter().enumerate() {
                if wanted[c] {
                    for (o, &i) in out[lo..hi].iter_mut().zip(index.iter()) {
                        o[c] = plane[i];
                    }
                }
            }
        }
    }
}

/// Which parts of the fragment a texture of this base format provides: (colour, alpha).
fn provides(f: BaseFormat) -> (bool, bool) {
    match f {
        BaseFormat::Rgb | BaseFormat::Luminance => (true, false),
        BaseFormat::Alpha => (false, true),
        BaseFormat::Rgba | BaseFormat::LuminanceAlpha | BaseFormat::Intensity => (true, true),
    }
}

/// Which zeros the texture environment passes on to component `c` of its result: whether the
/// result is 0 whenever the fragment's component is 0 (`fragment`), and whenever the filtered
/// texel's component is 0 (`texel`). MODULATE multiplies (a product with a zero factor is 0
/// in every format and rounding), REPLACE takes the texel's, ADD of colours (and of
/// INTENSITY) sums two values, so one zero says nothing; a component the format does not
/// provide keeps the fragment's. The one place this rule is written: the CPU executor uses it
/// to skip fragments that cannot change the framebuffer (`backend::cull`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ZeroFrom {
    pub fragment: bool,
    pub texel: bool,
}

pub fn zero_from(env: TexEnv, format: BaseFormat, c: usize) -> ZeroFrom {
    let (color, alpha) = provides(format);
    let has = if c < 3 { color } else { alpha };
    let (fragment, texel) = match env {
        _ if !has => (true, false),
        TexEnv::Replace => (false, true),
        TexEnv::Modulate => (true, true),
        TexEnv::Add if c < 3 || format == BaseFormat::Intensity => (false, false),
        TexEnv::Add => (true, true),
    };
    ZeroFrom { fragment, texel }
}

/// For each axis and component, the coordinate codes at which the filtered texel's component
/// is 0 whatever the other coordinates are: both texels the address selects on that axis lie
/// in slabs (every texel with that index on the axis) whose component is 0 throughout, and a
/// weighted sum of zeros is 0 under either filter and rounding. Conservative: a coordinate
/// that puts zero weight on a non-zero slab counts as not zero. Built for integer profiles,
/// from the same [`AxisTables`] the lookups use.
#[derive(Debug)]
pub struct ZeroCoords {
    /// `zero[a][c][q]`: coordinate code q on axis a gives component c = 0.
    zero: Vec<[Vec<bool>; 4]>,
}

impl ZeroCoords {
    pub fn build<Ar: Arith>(ar: &Ar, tex: &Texture<Ar>, axes: &AxisTables<Ar>) -> Self {
        let zero_texel = ar.store(0.0, Slot::Texel);
        let [w, h, _] = tex.size.map(|s| s as usize);
        let zero = axes
            .axes
            .iter()
            .enumerate()
            .map(|(a, table)| {
                let len = tex.size[a] as usize;
                // slab_zero[c][i]: every texel with index i on axis a has component c = 0.
                let mut slab_zero = [0; 4].map(|_| vec![true; len]);
                for (k, t) in tex.texels.iter().enumerate() {
                    let i = [k % w, k / w % h, k / (w * h)][a];
                    for c in 0..4 {
                        slab_zero[c][i] &= t[c] == zero_texel;
                    }
                }
                [0, 1, 2, 3].map(|c| {
                    table
                        .iter()
                        .map(|&(i0, i1, _)| slab_zero[c][i0 as usize] && slab_zero[c][i1 as usize])
                        .collect()
                })
            })
            .collect();
        ZeroCoords { zero }
    }

    /// Per coordinate code `q` on axis `axis`: whether it gives component `c` = 0.
    #[inline]
    pub fn zero_codes(&self, axis: usize, c: usize) -> &[bool] {
        &self.zero[axis][c]
    }
}

/// The texture environment (all in the transfer slot).
#[inline]
pub fn combine<Ar: Arith>(
    ar: &Ar,
    env: TexEnv,
    format: BaseFormat,
    frag: [Ar::S; 4],
    tex: [Ar::S; 4],
) -> [Ar::S; 4] {
    combine_wanted(ar, env, format, frag, tex, [true; 4])
}

/// [`combine`] for the components in `wanted` only (the others keep the fragment's value).
#[inline]
pub fn combine_wanted<Ar: Arith>(
    ar: &Ar,
    env: TexEnv,
    format: BaseFormat,
    frag: [Ar::S; 4],
    tex: [Ar::S; 4],
    wanted: [bool; 4],
) -> [Ar::S; 4] {
    let mut out = [frag];
    combine_span(ar, env, format, &mut out, &[tex], wanted);
    out[0]
}

/// The texture environment over a span: `frag[i]` combined with `tex[i]` in place, for the
/// components in `wanted` (the one definition; the environment and format are matched once
/// per component and span).
#[inline]
pub fn combine_span<Ar: Arith>(
    ar: &Ar,
    env: TexEnv,
    format: BaseFormat,
    frag: &mut [[Ar::S; 4]],
    tex: &[[Ar::S; 4]],
    wanted: [bool; 4],
) {
    let (color, alpha) = provides(format);
    for c in 0..4 {
        let has = if c < 3 { color } else { alpha };
        if !has || !wanted[c] {
            continue;
        }
        let pairs = frag.iter_mut().zip(tex);
        match env {
            TexEnv::Replace => pairs.for_each(|(f, t)| f[c] = t[c]),
            TexEnv::Modulate => pairs.for_each(|(f, t)| f[c] = ar.mul(f[c], t[c])),
            // EXT_texture_env_add: colours add; alpha multiplies, except for INTENSITY, which adds.
            TexEnv::Add if c < 3 || format == BaseFormat::Intensity => {
                pairs.for_each(|(f, t)| f[c] = ar.add_sat(f[c], t[c]))
            }
            TexEnv::Add => pairs.for_each(|(f, t)| f[c] = ar.mul(f[c], t[c])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    #[test]
    fn nearest_2d_lookup_gl8() {
        let f = Fixed::new(&Profile::gl8());
        // 2×2 texture, texel (x,y) has R = (x + 2y)/3.
        let e: Vec<Vec<f64>> = (0..4)
            .map(|k| vec![k as f64 / 3.0, 0.0, 0.0, 1.0])
            .collect();
        let t = Texture::define(&f, 2, [2, 2, 1], BaseFormat::Rgba, &e).unwrap();
        // s = 0.75 (q=191), t = 0.75: texel (1,1) → R = 1.
        let out = t.sample(
            &f,
            &[191, 191, 0, 255],
            TexFilter::Nearest,
            Wrap::ClampToEdge,
        );
        assert_eq!(out, [255, 0, 0, 255]);
        let out = t.sample(&f, &[191, 0, 0, 255], TexFilter::Nearest, Wrap::ClampToEdge);
        assert_eq!(out[0], 85); // texel (1,0): 1/3 → 85
    }

    #[test]
    fn linear_1d_interpolates_ideal() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let t = Texture::define(
            &i,
            1,
            [2, 1, 1],
            BaseFormat::Luminance,
            &[vec![0.0], vec![1.0]],
        )
        .unwrap();
        // s = 0.5 is half way between the texel centres 0.25 and 0.75.
        let out = t.sample(
            &i,
            &[0.5, 0.0, 0.0, 0.3],
            TexFilter::Linear,
            Wrap::ClampToEdge,
        );
        assert!((out[0] - 0.5).abs() < 1e-12 && out[3] == 1.0);
        // Clamp to edge below the first centre; REPEAT wraps to the last texel.
        let c = t.sample(
            &i,
            &[0.1, 0.0, 0.0, 0.0],
            TexFilter::Linear,
            Wrap::ClampToEdge,
        );
        assert_eq!(c[0], 0.0);
        let r = t.sample(&i, &[0.0, 0.0, 0.0, 0.0], TexFilter::Linear, Wrap::Repeat);
        assert!((r[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn environments() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let frag = [0.5, 0.5, 0.5, 0.5];
        let tex = [0.4, 0.6, 0.8, 0.2];
        assert_eq!(
            combine(&i, TexEnv::Replace, BaseFormat::Rgb, frag, tex),
            [0.4, 0.6, 0.8, 0.5]
        );
        assert_eq!(
            combine(&i, TexEnv::Modulate, BaseFormat::Rgba, frag, tex),
            [0.2, 0.3, 0.4, 0.1]
        );
        assert_eq!(
            combine(&i, TexEnv::Add, BaseFormat::Rgba, frag, tex),
            [0.9, 1.0, 1.0, 0.1]
        );
        assert_eq!(
            combine(&i, TexEnv::Add, BaseFormat::Intensity, frag, [0.2; 4]),
            [0.7; 4]
        );
        assert_eq!(
            combine(&i, TexEnv::Replace, BaseFormat::Alpha, frag, tex),
            [0.5, 0.5, 0.5, 0.2]
        );
    }
}
