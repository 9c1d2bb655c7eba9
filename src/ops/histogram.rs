//! Histogram and minmax (GL 1.2.1 §3.6.5, imaging subset): the last stages of pixel transfer.
//!
//! Histogram indices are computed like colour-table indices (clamp, ×(width−1), round). Minmax
//! records the extremes of each component as they leave the post-colour-matrix table, before
//! the final clamp (in unorm transfer formats they are already in [0,1]). With `sink`, pixels
//! stop here: nothing is rasterised.

use crate::arith::{Arith, Slot};

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Histogram {
    pub width: usize,
    /// counts[bin][component].
    pub counts: Vec<[u64; 4]>,
}

impl Histogram {
    pub fn new(width: usize) -> Self {
        Histogram {
            width,
            counts: vec![[0; 4]; width],
        }
    }
    #[inline]
    pub fn add<Ar: Arith>(&mut self, ar: &Ar, px: &[Ar::S; 4]) {
        for c in 0..4 {
            self.counts[ar.index(px[c], self.width)][c] += 1;
        }
    }
    /// Integer sums: the merge order cannot change the result.
    pub fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            for c in 0..4 {
                a[c] += b[c];
            }
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Minmax {
    pub min: [f64; 4],
    pub max: [f64; 4],
    /// Pixels seen since the last reset.
    pub count: u64,
}

impl Default for Minmax {
    fn default() -> Self {
        Minmax {
            min: [f64::INFINITY; 4],
            max: [f64::NEG_INFINITY; 4],
            count: 0,
        }
    }
}

impl Minmax {
    #[inline]
    pub fn add<Ar: Arith>(&mut self, ar: &Ar, px: &[Ar::S; 4]) {
        for c in 0..4 {
            let v = ar.value(px[c], Slot::Transfer);
            self.min[c] = self.min[c].min(v);
            self.max[c] = self.max[c].max(v);
        }
        self.count += 1;
    }
    /// min/max are exact and commutative: the merge order cannot change the result.
    pub fn merge(&mut self, o: &Minmax) {
        for c in 0..4 {
            self.min[c] = self.min[c].min(o.min[c]);
            self.max[c] = self.max[c].max(o.max[c]);
        }
        self.count += o.count;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::Fixed;
    use crate::precision::Profile;

    #[test]
    fn histogram_bins_by_rounded_index() {
        let f = Fixed::new(&Profile::gl8());
        let mut h = Histogram::new(4);
        // Bins of width 4: index = round(q·3/255): 42 → 0 (0.494), 43 → 1, 255 → 3.
        for q in [0, 42, 43, 255] {
            h.add(&f, &[q, 0, 0, 255]);
        }
        assert_eq!(
            h.counts.iter().map(|c| c[0]).collect::<Vec<_>>(),
            vec![2, 1, 0, 1]
        );
        assert_eq!(h.counts[0][1], 4);
        assert_eq!(h.counts[3][3], 4);
        let mut m = Minmax::default();
        m.add(&f, &[10, 0, 0, 255]);
        m.add(&f, &[255, 51, 0, 0]);
        assert_eq!(m.min, [10.0 / 255.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.max, [1.0, 0.2, 0.0, 1.0]);
    }
}
