//! Colour tables (GL 1.2.1 §3.6.3, "Color Table Lookup"; imaging subset).
//!
//! Definition: each entry gets COLOR_TABLE_SCALE/BIAS (of the RGBA component it came from), is
//! clamped to [0,1] and stored at the profile's `table` precision.
//! Lookup: each component the table's format replaces is clamped to [0,1], multiplied by
//! (width − 1) and rounded to nearest to give *its own* index — the spec's wording ("the
//! components being replaced are converted to indices"); Mesa instead indexes LUMINANCE and
//! INTENSITY tables by R alone (see docs/pipeline.md).

use super::{BaseFormat, expand, source_component, touched};
use crate::arith::{Arith, Slot};

#[derive(Clone, Debug, PartialEq)]
pub struct ColorTable<Ar: Arith> {
    pub format: BaseFormat,
    pub width: usize,
    /// Entries at table precision, expanded to RGBA positions.
    pub stored: Vec<[Ar::S; 4]>,
    /// The same entries converted once to the transfer format, for lookup.
    pub lookup: Vec<[Ar::S; 4]>,
    /// When transfer samples are integer codes: the lookup result of every code, so a lookup
    /// is one load instead of an index computation (`by_code[q] = lookup[index(q)]`, exact by
    /// construction). Empty for float profiles.
    by_code: Vec<[Ar::S; 4]>,
    replaced: [bool; 4],
    /// `Some(c)` for a pixel map (`ops::pixel_map`): a one-component table that reads and
    /// replaces component `c` alone.
    pub map_of: Option<usize>,
}

impl<Ar: Arith> ColorTable<Ar> {
    /// `entries[k]` has `format.components()` values.
    pub fn define(
        ar: &Ar,
        format: BaseFormat,
        entries: &[Vec<f64>],
        scale: [f64; 4],
        bias: [f64; 4],
    ) -> Result<Self, String> {
        if entries.is_empty() {
            return Err("a colour table needs at least one entry".into());
        }
        let n = format.components();
        let mut stored = Vec::with_capacity(entries.len());
        for (k, e) in entries.iter().enumerate() {
            if e.len() != n {
                return Err(format!(
                    "entry {k} has {} components; a {} table needs {n}",
                    e.len(),
                    format.name()
                ));
            }
            let vals: Vec<Ar::S> = e
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let c = source_component(format, i);
                    ar.store((v * scale[c] + bias[c]).clamp(0.0, 1.0), Slot::Table)
                })
                .collect();
            stored.push(expand(format, &vals, Ar::S::default()));
        }
        Ok(Self::from_stored(ar, format, stored, touched(format), None))
    }

    /// The table of entries `stored` (table slot, at RGBA positions) replacing the components
    /// in `replaced`.
    pub(crate) fn from_stored(
        ar: &Ar,
        format: BaseFormat,
        stored: Vec<[Ar::S; 4]>,
        replaced: [bool; 4],
        map_of: Option<usize>,
    ) -> Self {
        let lookup: Vec<[Ar::S; 4]> = stored
            .iter()
            .map(|e| e.map(|s| ar.convert(s, Slot::Table, Slot::Transfer)))
            .collect();
        let width = stored.len();
        let by_code = match ar.transfer_codes() {
            Some(n) => (0..n)
                .map(|k| {
                    let i = ar.index(ar.from_code(k), width);
                    lookup[i]
                })
                .collect(),
            None => Vec::new(),
        };
        ColorTable {
            format,
            width,
            stored,
            lookup,
            by_code,
            replaced,
            map_of,
        }
    }

    /// The components a lookup replaces.
    pub fn replaced(&self) -> [bool; 4] {
        self.replaced
    }

    /// Component `c` of [`ColorTable::apply`] alone.
    #[inline]
    pub fn apply_component(&self, ar: &Ar, c: usize, v: Ar::S) -> Ar::S {
        match (self.replaced[c], self.by_code.is_empty()) {
            (false, _) => v,
            (true, true) => self.lookup[ar.index(v, self.width)][c],
            (true, false) => self.by_code[ar.code(v)][c],
        }
    }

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
    use crate::arith::{Fixed, Float};
    use crate::precision::Profile;

    fn ramp(w: usize) -> Vec<Vec<f64>> {
        (0..w)
            .map(|k| {
                vec![if w == 1 {
                    0.0
                } else {
                    k as f64 / (w - 1) as f64
                }]
            })
            .collect()
    }

    #[test]
    fn index_rounding_widths_1_2_16_256_gl8() {
        let f = Fixed::new(&Profile::gl8());
        // A table that returns its own index scaled: entry k = k/(W−1).
        for w in [1usize, 2, 16, 256] {
            let t = ColorTable::define(&f, BaseFormat::Luminance, &ramp(w), [1.0; 4], [0.0; 4])
                .unwrap();
            for q in 0..=255u16 {
                let mut px = [q, q, q, 7];
                t.apply(&f, &mut px);
                // Hand rule: i = round(q/255·(W−1)); value i/(W−1) stored at 8 bits.
                let i = if w == 1 {
                    0.0
                } else {
                    (q as f64 / 255.0 * (w - 1) as f64 + 0.5).floor()
                };
                let expect = if w == 1 {
                    0
                } else {
                    (i / (w - 1) as f64 * 255.0 + 0.5).floor() as u16
                };
                assert_eq!(px, [expect, expect, expect, 7], "w={w} q={q}");
            }
        }
    }

    #[test]
    fn width_2_threshold_in_ideal() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let t = ColorTable::define(
            &i,
            BaseFormat::Intensity,
            &[vec![0.2], vec![0.9]],
            [1.0; 4],
            [0.0; 4],
        )
        .unwrap();
        let mut below = [0.4999, 0.0, 1.0, 0.5];
        t.apply(&i, &mut below);
        assert_eq!(below, [0.2, 0.2, 0.9, 0.9]); // 0.5 rounds up to index 1
        // Out-of-range components clamp before indexing.
        let mut out = [-3.0, 7.0, 0.5, 0.5];
        t.apply(&i, &mut out);
        assert_eq!(out, [0.2, 0.9, 0.9, 0.9]);
    }

    #[test]
    fn formats_replace_the_right_components() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let px0 = [0.0, 0.0, 0.0, 0.0];
        let cases: [(BaseFormat, Vec<Vec<f64>>, [f64; 4]); 6] = [
            (
                BaseFormat::Rgba,
                vec![vec![0.1, 0.2, 0.3, 0.4]],
                [0.1, 0.2, 0.3, 0.4],
            ),
            (
                BaseFormat::Rgb,
                vec![vec![0.1, 0.2, 0.3]],
                [0.1, 0.2, 0.3, 0.0],
            ),
            (BaseFormat::Alpha, vec![vec![0.4]], [0.0, 0.0, 0.0, 0.4]),
            (BaseFormat::Luminance, vec![vec![0.5]], [0.5, 0.5, 0.5, 0.0]),
            (
                BaseFormat::LuminanceAlpha,
                vec![vec![0.5, 0.6]],
                [0.5, 0.5, 0.5, 0.6],
            ),
            (BaseFormat::Intensity, vec![vec![0.7]], [0.7; 4]),
        ];
        for (fmt, e, want) in cases {
            let t = ColorTable::define(&i, fmt, &e, [1.0; 4], [0.0; 4]).unwrap();
            let mut px = px0;
            t.apply(&i, &mut px);
            assert_eq!(px, want, "{fmt:?}");
        }
    }

    #[test]
    fn table_scale_bias_then_clamp_at_definition() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let t = ColorTable::define(
            &i,
            BaseFormat::LuminanceAlpha,
            &[vec![0.5, 0.5]],
            [4.0, 1.0, 1.0, 0.5],
            [0.0, 0.0, 0.0, 0.1],
        )
        .unwrap();
        assert_eq!(t.stored[0], [1.0, 1.0, 1.0, 0.35]); // L = clamp(2.0) via R's scale; A = 0.25 + 0.1
        assert!(ColorTable::define(&i, BaseFormat::Rgb, &[vec![0.5]], [1.0; 4], [0.0; 4]).is_err());
        assert!(
            ColorTable::<Float<f64>>::define(&i, BaseFormat::Rgb, &[], [1.0; 4], [0.0; 4]).is_err()
        );
    }
}
