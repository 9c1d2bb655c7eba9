//! The colour matrix (GL 1.2.1 §3.6.5, imaging subset): (R,G,B,A)ᵀ ← M·(R,G,B,A)ᵀ, followed in
//! the pipeline by the post-colour-matrix scale and bias. Each output component is one sum of
//! four products in the wide accumulator, rounded once.

use crate::arith::{Arith, CoefKind};

pub const IDENTITY: [[f64; 4]; 4] = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

#[derive(Clone, Debug)]
pub struct ColorMatrix<Ar: Arith> {
    /// Row r produces output component r.
    pub m: [[Ar::K; 4]; 4],
}

impl<Ar: Arith> ColorMatrix<Ar> {
    pub fn prepare(ar: &Ar, m: &[[f64; 4]; 4]) -> Result<Self, String> {
        let z = ar.coef(0.0, CoefKind::Matrix)?;
        let mut k = [[z; 4]; 4];
        for r in 0..4 {
            for c in 0..4 {
                k[r][c] = ar.coef(m[r][c], CoefKind::Matrix)?;
            }
        }
        Ok(ColorMatrix { m: k })
    }

    /// The matrix on one pixel ([`Arith::matrix_span`] holds the formula).
    #[inline]
    pub fn apply(&self, ar: &Ar, px: &mut [Ar::S; 4]) {
        ar.matrix_span(&self.m, std::slice::from_mut(px));
    }

    /// The matrix on a span of pixels.
    #[inline]
    pub fn apply_span(&self, ar: &Ar, span: &mut [[Ar::S; 4]]) {
        ar.matrix_span(&self.m, span);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    #[test]
    fn dot_product_row_gl8_and_ideal() {
        // Row 0 = (0.5, 0.25, 0.25, 0): a weighted sum; row 1 = R − G (clamps in gl8).
        let m = [
            [0.5, 0.25, 0.25, 0.0],
            [1.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let f = Fixed::new(&Profile::gl8());
        let cm = ColorMatrix::prepare(&f, &m).unwrap();
        let mut px = [100, 200, 51, 255];
        cm.apply(&f, &mut px);
        // 50 + 50 + 12.75 = 112.75 → 113; 100 − 200 < 0 → 0.
        assert_eq!(px, [113, 0, 51, 255]);
        let i: Float<f64> = Float::new(&Profile::ideal());
        let cm = ColorMatrix::prepare(&i, &m).unwrap();
        let mut px = [0.4, 0.8, 0.2, 1.0];
        cm.apply(&i, &mut px);
        assert!((px[0] - 0.45).abs() < 1e-15);
        assert!(
            (px[1] + 0.4).abs() < 1e-15,
            "ideal keeps the negative: {}",
            px[1]
        );
    }
}
