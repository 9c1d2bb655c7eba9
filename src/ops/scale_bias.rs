//! Scale and bias (GL 1.2.1 §3.6.5, "Arithmetic on components"): c' = c·SCALE + BIAS.
//!
//! Used three times in the pipeline: RED_SCALE… (first stage), POST_CONVOLUTION_* and
//! POST_COLOR_MATRIX_*. The spec does not clamp here; the profile's transfer format does
//! (unorm: clamp to [0,1] and round, once, in `Arith::finish`).

use crate::arith::{Arith, CoefKind};

/// The GL state of one scale/bias pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaleBiasState {
    pub scale: [f64; 4],
    pub bias: [f64; 4],
}

impl Default for ScaleBiasState {
    fn default() -> Self {
        ScaleBiasState {
            scale: [1.0; 4],
            bias: [0.0; 4],
        }
    }
}

impl ScaleBiasState {
    /// Scale 1 and bias 0 on every component: the stage is left out of the pipeline.
    pub fn is_identity(&self) -> bool {
        self.scale == [1.0; 4] && self.bias == [0.0; 4]
    }
}

/// A scale/bias stage with coefficients in the profile's matrix format.
#[derive(Clone, Debug)]
pub struct ScaleBias<Ar: Arith> {
    pub scale: [Ar::K; 4],
    pub bias: [Ar::K; 4],
    /// Components with scale 1 and bias 0 in an integer profile, where finish(q·2^F) = q
    /// exactly: they are skipped. (In float profiles the stage's rounding/clamp may matter.)
    skip: [bool; 4],
    /// The state it was prepared from (what a per-component table is keyed by).
    state: ScaleBiasState,
}

impl<Ar: Arith> ScaleBias<Ar> {
    pub fn prepare(ar: &Ar, st: &ScaleBiasState) -> Result<Self, String> {
        let mut scale = [ar.coef(1.0, CoefKind::Matrix)?; 4];
        let mut bias = [ar.coef(0.0, CoefKind::Matrix)?; 4];
        let mut skip = [false; 4];
        for c in 0..4 {
            scale[c] = ar.coef(st.scale[c], CoefKind::Matrix)?;
            bias[c] = ar.coef(st.bias[c], CoefKind::Matrix)?;
            skip[c] = ar.transfer_codes().is_some() && st.scale[c] == 1.0 && st.bias[c] == 0.0;
        }
        Ok(ScaleBias {
            scale,
            bias,
            skip,
            state: *st,
        })
    }

    /// Component `c` of [`ScaleBias::apply`] alone.
    #[inline]
    pub fn apply_component(&self, ar: &Ar, c: usize, v: Ar::S) -> Ar::S {
        if self.skip[c] {
            return v;
        }
        let w = ar.add_bias(ar.mac(ar.wide_zero(), v, self.scale[c]), self.bias[c]);
        ar.finish(w, CoefKind::Matrix)
    }

    /// Component `c`'s (scale, bias) as set in GL.
    pub fn state_of(&self, c: usize) -> (f64, f64) {
        (self.state.scale[c], self.state.bias[c])
    }

    /// c' = finish(c·s + b): one product, one rounding.
    #[inline]
    pub fn apply(&self, ar: &Ar, px: &mut [Ar::S; 4]) {
        for (c, v) in px.iter_mut().enumerate() {
            *v = self.apply_component(ar, c, *v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float, Slot};
    use crate::precision::Profile;

    #[test]
    fn gl8_and_ideal_by_hand() {
        let st = ScaleBiasState {
            scale: [0.5, 2.0, -1.0, 1.0],
            bias: [0.25, 0.0, 1.0, 0.0],
        };
        let f = Fixed::new(&Profile::gl8());
        let sb = ScaleBias::prepare(&f, &st).unwrap();
        let mut px = [100, 200, 30, 77];
        sb.apply(&f, &mut px);
        // R: 50 + 63.75 = 113.75 → 114; G: 400 → clamp 255; B: −30 + 255 = 225; A unchanged.
        assert_eq!(px, [114, 255, 225, 77]);

        let i: Float<f64> = Float::new(&Profile::ideal());
        let sb = ScaleBias::prepare(&i, &st).unwrap();
        let mut px = [0.4, 0.8, 0.1, 0.3].map(|v| i.store(v, Slot::Transfer));
        sb.apply(&i, &mut px);
        // ideal does not clamp between stages: G = 1.6 survives.
        assert_eq!(px, [0.45, 1.6, 0.9, 0.3]);
    }

    #[test]
    fn identity_detection() {
        assert!(ScaleBiasState::default().is_identity());
        let mut s = ScaleBiasState::default();
        s.bias[3] = 0.1;
        assert!(!s.is_identity());
    }
}
