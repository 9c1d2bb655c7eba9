//! Pixel maps (GL 1.2.1 §3.6.3, glPixelMap; §3.6.5, "RGBA to RGBA Lookup").
//!
//! With MAP_COLOR on, right after the first scale and bias, each component c is clamped to
//! [0,1] and indexes its own map (PIXEL_MAP_R_TO_R for R, … A_TO_A for A) of size n at
//! `round(c·(n − 1))`; the entry replaces the component. A map is a one-component colour
//! table with that index rule, so it is built as a [`ColorTable`] that replaces its component
//! alone: the lookup, its per-code form, the stage tables of a point draw and the wgpu shader
//! are the colour table's.
//!
//! Definition: entries are clamped to [0,1] (the values are colour components) and stored at
//! the profile's `table` precision. GL requires a power-of-two size only for the colour-index
//! maps (I_TO_*, S_TO_S); an RGBA map may have any size from 1 to GL_MAX_PIXEL_MAP_TABLE,
//! which fixedpipe takes to be the profile's `max_table`. The initial map of every component
//! has size 1 and entry 0, so MAP_COLOR with no map defined sends every component to 0.

use super::BaseFormat;
use super::color_table::ColorTable;
use super::gl::PixelMapTarget;
use crate::arith::{Arith, Slot};

/// The map `target` with entries `values` (clamped to [0,1], stored in the `table` format).
pub fn define<Ar: Arith>(
    ar: &Ar,
    target: PixelMapTarget,
    values: &[f64],
) -> Result<ColorTable<Ar>, String> {
    if values.is_empty() {
        return Err(format!("{} needs at least one entry", target.name()));
    }
    let c = target.component();
    let stored = values
        .iter()
        .map(|&v| {
            let mut e = [Ar::S::default(); 4];
            e[c] = ar.store(v.clamp(0.0, 1.0), Slot::Table);
            e
        })
        .collect();
    let mut replaced = [false; 4];
    replaced[c] = true;
    let format = if c == 3 {
        BaseFormat::Alpha
    } else {
        BaseFormat::Luminance
    };
    Ok(ColorTable::from_stored(
        ar,
        format,
        stored,
        replaced,
        Some(c),
    ))
}

/// The initial map of `target`: one entry, 0.
pub fn initial<Ar: Arith>(ar: &Ar, target: PixelMapTarget) -> ColorTable<Ar> {
    define(ar, target, &[0.0]).expect("one entry")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    fn map<Ar: Arith>(ar: &Ar, c: usize, values: &[f64]) -> ColorTable<Ar> {
        define(ar, PixelMapTarget::of(c), values).unwrap()
    }

    /// Ties of the index: c·(n − 1) exactly k + ½ rounds up (to k + 1), which `floor`, `c·n`
    /// or ties-to-even would each get wrong for one of these.
    #[test]
    fn index_rounds_half_up_at_ties_in_ideal() {
        let ar: Float<f64> = Float::new(&Profile::ideal());
        // n = 2: c = 0.5 is the tie between entries 0 and 1.
        let m2 = map(&ar, 0, &[0.25, 0.75]);
        // n = 3: c = 0.25 → 0.5 → index 1; c = 0.75 → 1.5 → index 2 (even would give 2 and 2,
        // here: 0.25 gives 1, where ties-to-even gives 0).
        let m3 = map(&ar, 1, &[0.1, 0.2, 0.3]);
        // n = 5: c = 0.125 → 0.5 → 1; c = 0.375 → 1.5 → 2; c = 0.625 → 2.5 → 3.
        let m5 = map(&ar, 2, &[0.0, 0.1, 0.2, 0.3, 0.4]);
        let cases = [
            (&m2, 0, 0.5, 0.75),
            (&m2, 0, 0.4999, 0.25),
            (&m3, 1, 0.25, 0.2),
            (&m3, 1, 0.75, 0.3),
            (&m3, 1, 0.2499, 0.1),
            (&m5, 2, 0.125, 0.1),
            (&m5, 2, 0.375, 0.2),
            (&m5, 2, 0.625, 0.3),
            (&m5, 2, 0.875, 0.4),
            // Out of range: clamped before indexing.
            (&m5, 2, -3.0, 0.0),
            (&m5, 2, 7.0, 0.4),
        ];
        for (m, c, v, want) in cases {
            let mut px = [0.5; 4];
            px[c] = v;
            m.apply(&ar, &mut px);
            let mut expect = [0.5; 4];
            expect[c] = want;
            assert_eq!(px, expect, "component {c} value {v}");
        }
    }

    /// gl8: 8-bit codes q index round(q/255·(n − 1)); each map replaces its component alone.
    /// Hand values for n = 256 (index = q: `c·n` would give 201 at q = 200), n = 2 (threshold
    /// between q = 127 and 128) and n = 1.
    #[test]
    fn gl8_sizes_1_2_256_and_the_maximum() {
        let p = Profile::gl8();
        let ar = Fixed::new(&p);
        let inv: Vec<f64> = (0..256).map(|k| 1.0 - k as f64 / 255.0).collect();
        let m256 = map(&ar, 0, &inv);
        for q in 0..=255u16 {
            let mut px = [q, 7, 8, 9];
            m256.apply(&ar, &mut px);
            assert_eq!(px, [255 - q, 7, 8, 9], "q = {q}");
        }
        let m2 = map(&ar, 3, &[0.2, 0.9]);
        let (lo, hi) = (ar.store(0.2, Slot::Table), ar.store(0.9, Slot::Table));
        assert_eq!((lo, hi), (51, 230));
        for (q, want) in [(0, lo), (127, lo), (128, hi), (255, hi)] {
            let mut px = [1, 2, 3, q];
            m2.apply(&ar, &mut px);
            assert_eq!(px, [1, 2, 3, want], "q = {q}");
        }
        let m1 = map(&ar, 1, &[0.6]);
        for q in [0, 128, 255] {
            let mut px = [1, q, 3, 4];
            m1.apply(&ar, &mut px);
            assert_eq!(px, [1, 153, 3, 4]);
        }
        // The largest map the profile allows: entry k = k/(n−1), so a code maps to the
        // nearest of n levels, i.e. round(round(q/255·(n−1))/(n−1)·255) = q.
        let n = p.limits.max_table as usize;
        let ramp: Vec<f64> = (0..n).map(|k| k as f64 / (n - 1) as f64).collect();
        let big = map(&ar, 2, &ramp);
        assert_eq!(big.width, n);
        for q in 0..=255u16 {
            let i = ((q as f64 / 255.0) * (n - 1) as f64 + 0.5).floor();
            let want = (i / (n - 1) as f64 * 255.0 + 0.5).floor() as u16;
            let mut px = [0, 0, q, 0];
            big.apply(&ar, &mut px);
            assert_eq!(px, [0, 0, want, 0], "q = {q}");
        }
    }

    #[test]
    fn entries_are_clamped_and_stored_at_table_precision() {
        // table=unorm4: entries round to 16 levels, then convert to the 8-bit transfer.
        let ar = Fixed::new(&Profile::parse("transfer=unorm8,table=unorm4").unwrap());
        let m = map(&ar, 0, &[-1.0, 0.5, 2.0]);
        assert_eq!(
            m.stored.iter().map(|e| e[0]).collect::<Vec<_>>(),
            [0, 8, 15]
        );
        let look: Vec<u16> = m.lookup.iter().map(|e| e[0]).collect();
        assert_eq!(look, [0, 136, 255]); // 8/15 of 255 = 136
        assert!(define::<Fixed>(&ar, PixelMapTarget::RToR, &[]).is_err());
        let i = initial(&ar, PixelMapTarget::BToB);
        let mut px = [200, 200, 200, 200];
        i.apply(&ar, &mut px);
        assert_eq!(px, [200, 200, 0, 200]);
    }
}
