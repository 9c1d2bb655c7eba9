//! The accumulation buffer and clears: `clear`, `clear_accum` and `accum`. A `clear` or `accum`
//! of a framebuffer with point draws pending joins them (`vm/batch.rs`).

use crate::arith::{Arith, Slot};
use crate::ops::accum::AccumBuffer;
use crate::pipeline::draw::{BatchOp, BatchOpKind};
use crate::precision::Limits;
use crate::vm::instr::*;
use crate::vm::machine::Machine;
use rayon::prelude::*;

impl<Ar: Arith> Machine<Ar> {
    /// A clear of the framebuffer or an operation of its accumulation buffer.
    pub(super) fn step_accum(&mut self, instr: &Instr, lim: Limits) -> Result<(), String> {
        match instr {
            Instr::Clear(c) => {
                let target = self.target_name()?;
                let c = self.eval4(c)?.map(|v| self.ar.store(v, Slot::Fb));
                let mask = self.mask;
                if let Some(p) = self.pending.as_mut().filter(|p| p.target == target) {
                    p.ops.push(BatchOp {
                        at: p.draws.len(),
                        kind: BatchOpKind::Clear { color: c, mask },
                    });
                    return Ok(());
                }
                let fb = self.images.get_mut(&target).unwrap();
                fb.data.par_chunks_mut(4096).for_each(|chunk| {
                    for px in chunk {
                        crate::ops::blend::masked_store(px, c, mask);
                    }
                });
            }
            Instr::ClearAccum(c) => {
                let target = self.target_name()?;
                let c = self.eval4(c)?;
                let (w, h) = {
                    let fb = self.image(&target)?;
                    (fb.width, fb.height)
                };
                let v = c.map(|x| self.ar.accum_const(x));
                let held =
                    self.held_bytes() - self.accum.get(&target).map_or(0, |a| self.accum_bytes(a));
                lim.reserve(
                    "the accumulation buffer",
                    held,
                    w as u64 * h as u64 * self.accum_pixel_bytes(),
                )?;
                let mut buf = AccumBuffer::try_new(w, h)?;
                buf.data.iter_mut().for_each(|p| *p = v);
                self.accum.insert(target, buf);
            }
            Instr::Accum { op, value } => {
                let target = self.target_name()?;
                let v = self.eval(value)?;
                if !self.accum.contains_key(&target) {
                    let fb = self.image(&target)?;
                    let n = fb.width as u64 * fb.height as u64;
                    lim.reserve(
                        "the accumulation buffer",
                        self.held_bytes(),
                        n * self.accum_pixel_bytes(),
                    )?;
                    let buf = AccumBuffer::try_new(fb.width, fb.height)?;
                    self.accum.insert(target.clone(), buf);
                }
                let (buf, fb) = (&self.accum[&target], &self.images[&target]);
                if (buf.width, buf.height) != (fb.width, fb.height) {
                    return Err(format!(
                        "the accumulation buffer is {}×{} but `{target}` is {}×{}; clear_accum first",
                        buf.width, buf.height, fb.width, fb.height
                    ));
                }
                if let Some(p) = self.pending.as_mut().filter(|p| p.target == target) {
                    p.ops.push(BatchOp {
                        at: p.draws.len(),
                        kind: BatchOpKind::Accum {
                            op: *op,
                            value: v,
                            mask: self.mask,
                        },
                    });
                    return Ok(());
                }
                let mut fb = self.images.remove(&target).unwrap();
                let buf = self.accum.get_mut(&target).expect("made above");
                let r = self
                    .executor
                    .accum(&self.ar, *op, v, buf, &mut fb, self.mask);
                self.images.insert(target, fb);
                r?;
            }
            _ => unreachable!("not a clear or accum instruction"),
        }
        Ok(())
    }
}
