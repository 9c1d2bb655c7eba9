//! The colour matrix (GL 1.2.1 §3.6.5, imaging subset): (R,G,B,A)ᵀ ← M·(R,G,B,A)ᵀ, followed in
//! the pipeline by the post-colour-matrix scale and bias. Each output component is one sum of
//! four products in the wide accumulator, rounded once.

use crate::arith::{Arith, CoefKind, Slot};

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
    /// In an integer profile, a matrix whose every row is zero or one coefficient 1 (the
    /// routings `caustics.pipe` uses to move a component: (R, G, 0, B), (A, A, A, A)): per
    /// output component, the input component it copies (4: the zero). There the formula's
    /// one rounding is exact — finish(q·2^F) = q and finish(0) = 0 — so the matrix is a
    /// shuffle.
    select: Option<[usize; 4]>,
    zero: Ar::S,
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
        let row = |r: &[f64; 4]| -> Option<Option<usize>> {
            match r.iter().filter(|&&v| v != 0.0).count() {
                0 => Some(None),
                1 => r.iter().position(|&v| v == 1.0).map(Some),
                _ => None,
            }
        };
        let select = ar.transfer_codes().and_then(|_| {
            let rows = [row(&m[0]), row(&m[1]), row(&m[2]), row(&m[3])];
            rows.iter()
                .all(Option::is_some)
                .then(|| rows.map(|r| r.flatten().unwrap_or(4)))
        });
        Ok(ColorMatrix {
            m: k,
            select,
            zero: ar.store(0.0, Slot::Transfer),
        })
    }

    /// The matrix on one pixel ([`Arith::matrix_span`] holds the formula).
    #[inline]
    pub fn apply(&self, ar: &Ar, px: &mut [Ar::S; 4]) {
        self.apply_span(ar, std::slice::from_mut(px));
    }

    /// The matrix on a span of pixels.
    #[inline]
    pub fn apply_span(&self, ar: &Ar, span: &mut [[Ar::S; 4]]) {
        match self.select {
            Some(from) => {
                // Eight slots, so that an index masked to 3 bits needs no bounds check.
                let z = self.zero;
                for px in span.iter_mut() {
                    let x = [px[0], px[1], px[2], px[3], z, z, z, z];
                    *px = from.map(|j| x[j & 7]);
                }
            }
            None => ar.matrix_span(&self.m, span),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    /// A routing matrix (rows zero or one coefficient 1) is the matrix formula exactly, in
    /// every integer profile, for every code in every component; a near-routing (a 1 beside
    /// another coefficient, or a coefficient near 1) keeps the formula.
    #[test]
    fn a_routing_matrix_is_the_formula() {
        let routings = [
            [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0; 4],
                [0.0, 0.0, 1.0, 0.0],
            ],
            [[0.0, 0.0, 0.0, 1.0]; 4],
            [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            [[0.0; 4]; 4],
        ];
        for name in ["gl8", "gl12", "gl16", "transfer=unorm10,matrix=s3.13"] {
            let f = Fixed::new(&Profile::parse(name).unwrap());
            let max = f.transfer_codes().unwrap();
            let pixels: Vec<[u16; 4]> = (0..max.min(4096))
                .map(|k| [0, 1, 2, 3].map(|j| ((k * 37 + j * 1013 + max - 1) % max) as u16))
                .collect();
            for m in routings {
                let cm = ColorMatrix::prepare(&f, &m).unwrap();
                assert!(cm.select.is_some(), "{name} {m:?} routes");
                let mut got = pixels.clone();
                cm.apply_span(&f, &mut got);
                let mut want = pixels.clone();
                f.matrix_span(&cm.m, &mut want);
                assert_eq!(got, want, "{name} {m:?}");
            }
            for m in [
                [
                    [1.0, 0.5, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0; 4],
                    [0.0; 4],
                ],
                [
                    [0.999, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0; 4],
                    [0.0; 4],
                ],
            ] {
                assert!(ColorMatrix::prepare(&f, &m).unwrap().select.is_none());
            }
        }
        // Float profiles keep the formula (its rounding to the format is not a copy there).
        let i: Float<f64> = Float::new(&Profile::ideal());
        assert!(
            ColorMatrix::prepare(&i, &routings_first())
                .unwrap()
                .select
                .is_none()
        );
    }

    fn routings_first() -> [[f64; 4]; 4] {
        [[0.0, 0.0, 0.0, 1.0]; 4]
    }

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
