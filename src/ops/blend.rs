//! Blending (GL 1.2.1 §4.1.6 with the imaging subset's BlendEquation and BlendColor) and the
//! colour mask (§4.2.2). Source and destination are framebuffer samples: the fragment colour is
//! converted to the framebuffer format before blending, as fixed-point hardware does.

use crate::arith::{Arith, Slot};
use crate::ops::gl::{BlendEq, BlendFactor};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlendState {
    pub src: BlendFactor,
    pub dst: BlendFactor,
    pub equation: BlendEq,
    /// BLEND_COLOR, clamped to [0,1] when set (GL 1.2).
    pub color: [f64; 4],
}

impl Default for BlendState {
    fn default() -> Self {
        BlendState {
            src: BlendFactor::One,
            dst: BlendFactor::Zero,
            equation: BlendEq::Add,
            color: [0.0; 4],
        }
    }
}

/// A blend stage with its constant colour in the framebuffer format.
#[derive(Clone, Debug)]
pub struct Blend<Ar: Arith> {
    pub state: BlendState,
    pub constant: [Ar::S; 4],
    /// 0 and 1 in the framebuffer slot (the ZERO and ONE factors), converted once.
    zero: Ar::S,
    one: Ar::S,
}

impl<Ar: Arith> Blend<Ar> {
    pub fn prepare(ar: &Ar, state: &BlendState) -> Self {
        Blend {
            state: *state,
            constant: state.color.map(|v| ar.store(v, Slot::Fb)),
            zero: ar.store(0.0, Slot::Fb),
            one: ar.one(Slot::Fb),
        }
    }

    /// Factor `f` of component `c` (GL 1.2.1 table 4.1) for each pixel of a span: `out[i][c]`
    /// for source `src[i]` and destination `dst[i]`, the formula chosen once.
    fn factor_span(
        &self,
        ar: &Ar,
        f: BlendFactor,
        c: usize,
        src: &[[Ar::S; 4]],
        dst: &[[Ar::S; 4]],
        out: &mut [[Ar::S; 4]],
    ) {
        let from = |px: &[[Ar::S; 4]], out: &mut [[Ar::S; 4]], k: usize, invert: bool| {
            for (o, p) in out.iter_mut().zip(px) {
                o[c] = if invert { ar.one_minus(p[k]) } else { p[k] };
            }
        };
        match f {
            BlendFactor::SrcColor => from(src, out, c, false),
            BlendFactor::OneMinusSrcColor => from(src, out, c, true),
            BlendFactor::DstColor => from(dst, out, c, false),
            BlendFactor::OneMinusDstColor => from(dst, out, c, true),
            BlendFactor::SrcAlpha => from(src, out, 3, false),
            BlendFactor::OneMinusSrcAlpha => from(src, out, 3, true),
            BlendFactor::DstAlpha => from(dst, out, 3, false),
            BlendFactor::OneMinusDstAlpha => from(dst, out, 3, true),
            // (f, f, f, 1) with f = min(As, 1 − Ad).
            BlendFactor::SrcAlphaSaturate if c < 3 => {
                for ((o, s), d) in out.iter_mut().zip(src).zip(dst) {
                    o[c] = ar.min(s[3], ar.one_minus(d[3]));
                }
            }
            _ => {
                let k = self
                    .constant_factor(ar, f, c)
                    .expect("every other factor is fixed for the draw");
                out.iter_mut().for_each(|o| o[c] = k);
            }
        }
    }

    /// The value of factor `f` for component `c` when it does not depend on the pixel (ZERO,
    /// ONE, the constant colour, alpha's SRC_ALPHA_SATURATE); `None` for the others.
    fn constant_factor(&self, ar: &Ar, f: BlendFactor, c: usize) -> Option<Ar::S> {
        let k = &self.constant;
        Some(match f {
            BlendFactor::Zero => self.zero,
            BlendFactor::One => self.one,
            BlendFactor::ConstantColor => k[c],
            BlendFactor::OneMinusConstantColor => ar.one_minus(k[c]),
            BlendFactor::ConstantAlpha => k[3],
            BlendFactor::OneMinusConstantAlpha => ar.one_minus(k[3]),
            BlendFactor::SrcAlphaSaturate if c == 3 => self.one,
            _ => return None,
        })
    }

    /// The blended colour; MIN and MAX ignore the factors (EXT_blend_minmax).
    #[inline]
    pub fn apply(&self, ar: &Ar, s: &[Ar::S; 4], d: &[Ar::S; 4]) -> [Ar::S; 4] {
        self.apply_masked(ar, s, d, [true; 4])
    }

    /// True when a source component of 0 leaves the destination component exactly as it was,
    /// whatever the destination and the other components: equation ADD (0·f + d·1) or
    /// REVERSE_SUBTRACT (d·1 − 0·f) with destination factor ONE. Every factor is in [0,1], so
    /// 0·f = 0, and d·1 rounded and clamped is d in every format (`Arith::blend_sum`).
    /// SUBTRACT clamps 0 − d to 0, and MIN/MAX compare, so they are not.
    pub fn keeps_destination_for_zero_source(&self) -> bool {
        matches!(self.state.equation, BlendEq::Add | BlendEq::ReverseSubtract)
            && self.state.dst == BlendFactor::One
    }

    /// The source components a blend reads besides each written component's own: source alpha
    /// for the SRC_ALPHA factors (and SRC_ALPHA_SATURATE). Used to skip work on components the
    /// colour mask discards.
    pub fn reads_src_alpha(&self) -> bool {
        let eq = self.state.equation;
        if matches!(eq, BlendEq::Min | BlendEq::Max) {
            return false;
        }
        [self.state.src, self.state.dst].iter().any(|f| {
            matches!(
                f,
                BlendFactor::SrcAlpha
                    | BlendFactor::OneMinusSrcAlpha
                    | BlendFactor::SrcAlphaSaturate
            )
        })
    }

    /// [`Blend::apply`] for the components in `mask` only (the others are returned as `d`): each
    /// component's result depends on its own source and destination values and on alpha, so
    /// the components that are computed are exactly those `apply` gives.
    #[inline]
    pub fn apply_masked(
        &self,
        ar: &Ar,
        s: &[Ar::S; 4],
        d: &[Ar::S; 4],
        mask: [bool; 4],
    ) -> [Ar::S; 4] {
        let mut out = [*d];
        self.apply_span(ar, std::slice::from_ref(s), &mut out, mask);
        out[0]
    }

    /// Blends a span of source samples into the destination span in place, writing only the
    /// components in `mask` (the blend and the colour mask together). The one definition of
    /// blending: the factors are written out per component for a chunk of pixels, each
    /// formula chosen once, then [`Arith::blend_sum_span`] sums the chunk's components as one
    /// flat run. Every factor reads the destination as it was before the chunk is blended,
    /// as GL blends each fragment against the old framebuffer pixel.
    #[inline]
    pub fn apply_span(&self, ar: &Ar, src: &[[Ar::S; 4]], dst: &mut [[Ar::S; 4]], mask: [bool; 4]) {
        let equation = self.state.equation;
        if matches!(equation, BlendEq::Min | BlendEq::Max) {
            let pick = |s, d| {
                if equation == BlendEq::Min {
                    ar.min(s, d)
                } else {
                    ar.max(s, d)
                }
            };
            for c in (0..4).filter(|&c| mask[c]) {
                for (s, d) in src.iter().zip(dst.iter_mut()) {
                    d[c] = pick(s[c], d[c]);
                }
            }
            return;
        }
        let (subtract, reverse) = (
            equation != BlendEq::Add,
            equation == BlendEq::ReverseSubtract,
        );
        // Both factors fixed for the draw (ONE, ZERO, the constant colour) in every component
        // written: the sum per component, without writing the factors out (the short spans of
        // an indexed draw make that setup cost more than it saves).
        let constant: [Option<(Ar::S, Ar::S)>; 4] = std::array::from_fn(|c| {
            let fs = self.constant_factor(ar, self.state.src, c)?;
            Some((fs, self.constant_factor(ar, self.state.dst, c)?))
        });
        if (0..4).filter(|&c| mask[c]).all(|c| constant[c].is_some()) {
            for c in (0..4).filter(|&c| mask[c]) {
                let (fs, fd) = constant[c].expect("checked just above");
                for (s, d) in src.iter().zip(dst.iter_mut()) {
                    d[c] = if reverse {
                        ar.blend_sum(d[c], fd, s[c], fs, true)
                    } else {
                        ar.blend_sum(s[c], fs, d[c], fd, subtract)
                    };
                }
            }
            return;
        }
        const CHUNK: usize = 64;
        let zero = [Ar::S::default(); 4];
        let (mut fs, mut fd, mut out) = ([zero; CHUNK], [zero; CHUNK], [zero; CHUNK]);
        for (s, d) in src.chunks(CHUNK).zip(dst.chunks_mut(CHUNK)) {
            let n = s.len();
            let (fs, fd, out) = (&mut fs[..n], &mut fd[..n], &mut out[..n]);
            for c in (0..4).filter(|&c| mask[c]) {
                self.factor_span(ar, self.state.src, c, s, d, fs);
                self.factor_span(ar, self.state.dst, c, s, d, fd);
            }
            let (sf, fsf, df, fdf) = (
                s.as_flattened(),
                fs.as_flattened(),
                d.as_flattened(),
                fd.as_flattened(),
            );
            let o = out.as_flattened_mut();
            if reverse {
                ar.blend_sum_span(df, fdf, sf, fsf, true, o)
            } else {
                ar.blend_sum_span(sf, fsf, df, fdf, subtract, o)
            }
            masked_store_span(d, out, mask);
        }
    }
}

/// [`masked_store`] of a span: `dst[i]` gets `new[i]` through the colour mask. The usual
/// masks (all components, or none) are one copy or nothing.
#[inline]
pub fn masked_store_span<S: Copy>(dst: &mut [[S; 4]], new: &[[S; 4]], mask: [bool; 4]) {
    match mask {
        [true, true, true, true] => dst.copy_from_slice(new),
        [false, false, false, false] => {}
        _ => {
            for c in (0..4).filter(|&c| mask[c]) {
                for (d, n) in dst.iter_mut().zip(new) {
                    d[c] = n[c];
                }
            }
        }
    }
}

/// Writes `new` into `dst` through the colour mask.
#[inline]
pub fn masked_store<S: Copy>(dst: &mut [S; 4], new: [S; 4], mask: [bool; 4]) {
    for c in 0..4 {
        if mask[c] {
            dst[c] = new[c];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    fn st(src: BlendFactor, dst: BlendFactor, equation: BlendEq) -> BlendState {
        BlendState {
            src,
            dst,
            equation,
            color: [0.2, 0.4, 0.6, 0.8],
        }
    }

    /// GL 1.2.1 table 4.1, one pixel at a time: factor `f` of component `c`.
    fn factor_by_hand(
        ar: &Fixed,
        b: &Blend<Fixed>,
        f: BlendFactor,
        c: usize,
        s: &[u16; 4],
        d: &[u16; 4],
    ) -> u16 {
        use BlendFactor::*;
        let (one, k) = (ar.one(Slot::Fb), b.constant);
        match f {
            Zero => 0,
            One => one,
            SrcColor => s[c],
            OneMinusSrcColor => one - s[c],
            DstColor => d[c],
            OneMinusDstColor => one - d[c],
            SrcAlpha => s[3],
            OneMinusSrcAlpha => one - s[3],
            DstAlpha => d[3],
            OneMinusDstAlpha => one - d[3],
            ConstantColor => k[c],
            OneMinusConstantColor => one - k[c],
            ConstantAlpha => k[3],
            OneMinusConstantAlpha => one - k[3],
            SrcAlphaSaturate if c < 3 => s[3].min(one - d[3]),
            SrcAlphaSaturate => one,
        }
    }

    /// The span form (factors written out per chunk, components summed as one flat run)
    /// against the per-pixel definition written out here: every factor pair and equation,
    /// every mask, alpha factors reading the old destination alpha; 8-bit and 16-bit
    /// framebuffers (the 32-bit sums and the 64-bit fallback), 70 pixels (a full chunk and
    /// a partial one).
    #[test]
    fn span_equals_the_per_pixel_definition() {
        for profile in ["gl8", "gl16"] {
            span_equals_the_per_pixel_definition_in(&Profile::parse(profile).unwrap());
        }
    }

    fn span_equals_the_per_pixel_definition_in(p: &Profile) {
        let ar = Fixed::new(p);
        let top = ar.one(Slot::Fb) as u64 + 1;
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) % top) as u16
        };
        let src: Vec<[u16; 4]> = (0..70).map(|_| [0; 4].map(|_| next())).collect();
        let dst: Vec<[u16; 4]> = (0..70).map(|_| [0; 4].map(|_| next())).collect();
        for &eq in &BlendEq::ALL {
            for &sf in &BlendFactor::ALL {
                for &df in &BlendFactor::ALL[..14] {
                    let b = Blend::prepare(&ar, &st(sf, df, eq));
                    for m in 0..16u8 {
                        let mask = [0, 1, 2, 3].map(|c| m >> c & 1 == 1);
                        let mut got = dst.clone();
                        b.apply_span(&ar, &src, &mut got, mask);
                        for ((s, d), g) in src.iter().zip(&dst).zip(&got) {
                            let mut want = *d;
                            for c in 0..4 {
                                if !mask[c] {
                                    continue;
                                }
                                let fs = factor_by_hand(&ar, &b, sf, c, s, d);
                                let fd = factor_by_hand(&ar, &b, df, c, s, d);
                                want[c] = match eq {
                                    BlendEq::Min => s[c].min(d[c]),
                                    BlendEq::Max => s[c].max(d[c]),
                                    BlendEq::Add => ar.blend_sum(s[c], fs, d[c], fd, false),
                                    BlendEq::Subtract => ar.blend_sum(s[c], fs, d[c], fd, true),
                                    BlendEq::ReverseSubtract => {
                                        ar.blend_sum(d[c], fd, s[c], fs, true)
                                    }
                                };
                            }
                            assert_eq!(*g, want, "{sf:?} {df:?} {eq:?} mask {mask:?}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn every_factor_ideal() {
        use BlendFactor::*;
        let i: Float<f64> = Float::new(&Profile::ideal());
        let s = [0.5, 0.25, 1.0, 0.75];
        let d = [0.25, 0.5, 0.0, 0.5];
        // With dst factor ZERO, the result is s·f_src: read off every source factor.
        let cases: [(BlendFactor, [f64; 4]); 15] = [
            (Zero, [0.0; 4]),
            (One, [1.0; 4]),
            (SrcColor, s),
            (OneMinusSrcColor, [0.5, 0.75, 0.0, 0.25]),
            (DstColor, d),
            (OneMinusDstColor, [0.75, 0.5, 1.0, 0.5]),
            (SrcAlpha, [0.75; 4]),
            (OneMinusSrcAlpha, [0.25; 4]),
            (DstAlpha, [0.5; 4]),
            (OneMinusDstAlpha, [0.5; 4]),
            (ConstantColor, [0.2, 0.4, 0.6, 0.8]),
            (OneMinusConstantColor, [0.8, 0.6, 0.4, 0.2]),
            (ConstantAlpha, [0.8; 4]),
            (OneMinusConstantAlpha, [0.2; 4]),
            // f = min(As = 0.75, 1 − Ad = 0.5) = 0.5 for RGB; 1 for A.
            (SrcAlphaSaturate, [0.5, 0.5, 0.5, 1.0]),
        ];
        for (f, fac) in cases {
            let b = Blend::prepare(&i, &st(f, Zero, BlendEq::Add));
            let out = b.apply(&i, &s, &d);
            for c in 0..4 {
                assert!(
                    (out[c] - s[c] * fac[c]).abs() < 1e-12,
                    "{f:?} c{c}: {out:?}"
                );
            }
        }
    }

    #[test]
    fn equations_gl8_by_hand() {
        use BlendFactor::*;
        let f = Fixed::new(&Profile::gl8());
        let s = [200, 100, 0, 255];
        let d = [100, 200, 255, 0];
        let add = Blend::prepare(&f, &st(One, One, BlendEq::Add)).apply(&f, &s, &d);
        assert_eq!(add, [255, 255, 255, 255]);
        let sub = Blend::prepare(&f, &st(One, One, BlendEq::Subtract)).apply(&f, &s, &d);
        assert_eq!(sub, [100, 0, 0, 255]);
        let rsub = Blend::prepare(&f, &st(One, One, BlendEq::ReverseSubtract)).apply(&f, &s, &d);
        assert_eq!(rsub, [0, 100, 255, 0]);
        let mn = Blend::prepare(&f, &st(Zero, Zero, BlendEq::Min)).apply(&f, &s, &d);
        assert_eq!(mn, [100, 100, 0, 0]);
        let mx = Blend::prepare(&f, &st(Zero, Zero, BlendEq::Max)).apply(&f, &s, &d);
        assert_eq!(mx, [200, 200, 255, 255]);
        // Alpha blending: 200·255/255 … with As = 255: s; with SRC_ALPHA_SATURATE and Ad = 0:
        // f = min(255, 255) = 255.
        let sat = Blend::prepare(&f, &st(SrcAlphaSaturate, Zero, BlendEq::Add)).apply(&f, &s, &d);
        assert_eq!(sat, [200, 100, 0, 255]);
        // 100·(1 − 200/255) + 200·… : DST_COLOR·src: 200·100/255 = 78.4 → 78.
        let m = Blend::prepare(&f, &st(DstColor, Zero, BlendEq::Add)).apply(&f, &s, &d);
        assert_eq!(m[0], 78);
    }

    #[test]
    fn mask_keeps_masked_components() {
        let mut d = [1, 2, 3, 4];
        masked_store(&mut d, [9, 9, 9, 9], [true, false, true, false]);
        assert_eq!(d, [9, 2, 9, 4]);
    }
}
