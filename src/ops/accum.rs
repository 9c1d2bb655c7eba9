//! The accumulation buffer (GL 1.2.1 §4.2.4): signed values in [−1, 1] at the profile's accum
//! precision. LOAD A = v·C; ACCUM A += v·C; ADD A += v; MULT A ·= v; RETURN C = clamp(v·A) through
//! the colour mask. Values are clamped to [−1, 1] after every operation (GL leaves overflow
//! undefined; docs/pipeline.md records this choice).

use crate::arith::{Arith, CoefKind, Slot};
use crate::image::Image;
use crate::ops::gl::AccumOp;
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq)]
pub struct AccumBuffer<A> {
    pub width: u32,
    pub height: u32,
    pub data: Vec<[A; 4]>,
}

impl<A: Copy + Default> AccumBuffer<A> {
    pub fn new(width: u32, height: u32) -> Self {
        AccumBuffer::try_new(width, height).unwrap_or_else(|e| panic!("{e}"))
    }
    /// [`AccumBuffer::new`] that reports a failed allocation instead of aborting.
    pub fn try_new(width: u32, height: u32) -> Result<Self, String> {
        Ok(AccumBuffer {
            width,
            height,
            data: crate::image::try_vec(width as usize * height as usize, [A::default(); 4])?,
        })
    }
}

/// One glAccum operation made ready for any run of pixels: its operand in the coefficient
/// format and, for LOAD and ACCUM in integer profiles, v·C per framebuffer code.
pub struct AccumStep<Ar: Arith> {
    op: AccumOp,
    value: f64,
    v: Ar::K,
    table: Option<Vec<Ar::A>>,
}

impl<Ar: Arith> AccumStep<Ar> {
    /// The operation `op` with operand `value`, for buffers of `samples` values (a per-code
    /// table of v·C is built when there are more samples than codes).
    pub fn new(ar: &Ar, op: AccumOp, value: f64, samples: usize) -> Result<Self, String> {
        let v = ar.coef(value, CoefKind::Matrix)?;
        // v·C has one value per framebuffer code: in integer profiles, when the buffer has
        // more samples than the framebuffer has codes, each is computed once (the formula's
        // division) and every sample reads its own.
        let table = matches!(op, AccumOp::Load | AccumOp::Accum)
            .then(|| ar.slot_codes(Slot::Fb))
            .flatten()
            .filter(|&codes| codes <= samples)
            .map(|codes| {
                (0..codes)
                    .map(|k| ar.accum_scaled(ar.from_code(k), v))
                    .collect()
            });
        Ok(AccumStep {
            op,
            value,
            v,
            table,
        })
    }

    /// The operation on a run of pixels: `acc[i]` and `fb[i]` are one pixel's buffer values
    /// and framebuffer samples.
    pub fn run(&self, ar: &Ar, acc: &mut [[Ar::A; 4]], fb: &mut [[Ar::S; 4]], mask: [bool; 4]) {
        let v = self.v;
        match self.op {
            AccumOp::Load | AccumOp::Accum => {
                let load = self.op == AccumOp::Load;
                let scaled = |c: Ar::S| match &self.table {
                    Some(t) => t[ar.code(c)],
                    None => ar.accum_scaled(c, v),
                };
                // In integer profiles ACCUM of a zero pixel adds v·0 = 0 to values already
                // inside [−1, 1]: it changes nothing, and a framebuffer between gather flushes
                // is mostly zeros. (Float profiles add it: −0 + 0 is +0.)
                let zero = [Ar::S::default(); 4];
                let skip_zero = !load && self.table.is_some();
                for (a, c) in acc.iter_mut().zip(fb.iter()) {
                    if skip_zero && *c == zero {
                        continue;
                    }
                    for k in 0..4 {
                        let x = scaled(c[k]);
                        a[k] = if load { x } else { ar.accum_add(a[k], x) };
                    }
                }
            }
            AccumOp::Add => {
                let x = ar.accum_const(self.value);
                for a in acc.iter_mut() {
                    for k in a.iter_mut() {
                        *k = ar.accum_add(*k, x);
                    }
                }
            }
            AccumOp::Mult => {
                for a in acc.iter_mut() {
                    for k in a.iter_mut() {
                        *k = ar.accum_mul(*k, v);
                    }
                }
            }
            AccumOp::Return => {
                for (c, a) in fb.iter_mut().zip(acc.iter()) {
                    for k in 0..4 {
                        if mask[k] {
                            c[k] = ar.accum_return(a[k], v);
                        }
                    }
                }
            }
        }
    }
}

/// Applies one glAccum operation between the framebuffer `fb` and the buffer `acc`, in
/// parallel runs of rows (each pixel depends only on itself).
pub fn apply<Ar: Arith>(
    ar: &Ar,
    op: AccumOp,
    value: f64,
    acc: &mut AccumBuffer<Ar::A>,
    fb: &mut Image<Ar::S>,
    mask: [bool; 4],
) -> Result<(), String> {
    let step = AccumStep::new(ar, op, value, fb.data.len() * 4)?;
    const RUN: usize = 4096;
    acc.data
        .par_chunks_mut(RUN)
        .zip(fb.data.par_chunks_mut(RUN))
        .for_each(|(a, c)| step.run(ar, a, c, mask));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float, Slot};
    use crate::precision::Profile;

    #[test]
    fn negative_accumulation_gl8() {
        let f = Fixed::new(&Profile::gl8());
        let mut fb = Image {
            width: 1,
            height: 1,
            slot: Slot::Fb,
            data: vec![[255, 128, 0, 255]],
        };
        let mut acc = AccumBuffer::new(1, 1);
        apply(&f, AccumOp::Load, 0.5, &mut acc, &mut fb, [true; 4]).unwrap();
        // rdiv(K·c·M_a, 2^F·M_f) with K = 2048: 0.5·32767 = 16383.5 → 16384 (ties up);
        // 0.5·128/255·32767 = 8223.87 → 8224.
        assert_eq!(acc.data[0], [16384, 8224, 0, 16384]);
        apply(&f, AccumOp::Accum, -1.0, &mut acc, &mut fb, [true; 4]).unwrap();
        // −1·32767 → 16384 − 32767 = −16383; −1·128/255·32767 = −16447.87 → −16448: 8224 − 16448 = −8224.
        assert_eq!(acc.data[0], [-16383, -8224, 0, -16383]);
        apply(&f, AccumOp::Add, 0.25, &mut acc, &mut fb, [true; 4]).unwrap();
        // 0.25·32767 = 8191.75 → 8192.
        assert_eq!(acc.data[0], [-8191, -32, 8192, -8191]);
        apply(&f, AccumOp::Mult, -2.0, &mut acc, &mut fb, [true; 4]).unwrap();
        assert_eq!(acc.data[0], [16382, 64, -16384, 16382]);
        // RETURN clamps negatives to 0; mask keeps alpha.
        apply(
            &f,
            AccumOp::Return,
            1.0,
            &mut acc,
            &mut fb,
            [true, true, true, false],
        )
        .unwrap();
        // 16382/32767·255 = 127.48 → 127; 64/32767·255 = 0.498 → 0.
        assert_eq!(fb.data[0], [127, 0, 0, 255]);
    }

    /// LOAD and ACCUM over a framebuffer holding every code (where the per-code table of v·C
    /// is built) are the formulas sample by sample, at 8, 10 and 12 bits, for values that
    /// round up, down and clamp.
    #[test]
    fn load_and_accum_of_every_code_are_the_formulas() {
        for name in ["gl8", "gl10", "gl12,round=truncate"] {
            let f = Fixed::new(&Profile::parse(name).unwrap());
            let codes = f.slot_codes(Slot::Fb).unwrap();
            let (w, h) = (64u32, (codes / 64) as u32);
            let data: Vec<[u16; 4]> = (0..codes)
                .map(|k| {
                    [k, codes - 1 - k, (k * 7) % codes, (k * 31 + 5) % codes].map(|c| c as u16)
                })
                .collect();
            let mut fb = Image {
                width: w,
                height: h,
                slot: Slot::Fb,
                data,
            };
            let mut acc = AccumBuffer::new(w, h);
            for (load, accum) in [(0.5, -1.0), (0.3, 0.77), (-0.9, 3.5)] {
                let (vl, va) = (
                    f.coef(load, CoefKind::Matrix).unwrap(),
                    f.coef(accum, CoefKind::Matrix).unwrap(),
                );
                apply(&f, AccumOp::Load, load, &mut acc, &mut fb, [true; 4]).unwrap();
                apply(&f, AccumOp::Accum, accum, &mut acc, &mut fb, [true; 4]).unwrap();
                for (a, c) in acc.data.iter().zip(&fb.data) {
                    let want = c.map(|c| f.accum_add(f.accum_scaled(c, vl), f.accum_scaled(c, va)));
                    assert_eq!(*a, want, "{name} load {load} accum {accum} of {c:?}");
                }
            }
        }
    }

    #[test]
    fn ideal_accum_clamps_to_unit_interval() {
        let i: Float<f64> = Float::new(&Profile::ideal());
        let mut fb = Image {
            width: 1,
            height: 1,
            slot: Slot::Fb,
            data: vec![[1.0, 0.5, 0.0, 1.0]],
        };
        let mut acc = AccumBuffer::new(1, 1);
        apply(&i, AccumOp::Load, 1.0, &mut acc, &mut fb, [true; 4]).unwrap();
        apply(&i, AccumOp::Accum, 1.0, &mut acc, &mut fb, [true; 4]).unwrap();
        assert_eq!(acc.data[0], [1.0, 1.0, 0.0, 1.0]);
        apply(&i, AccumOp::Add, -1.5, &mut acc, &mut fb, [true; 4]).unwrap();
        assert_eq!(acc.data[0], [0.0, 0.0, -1.0, 0.0]);
    }
}
