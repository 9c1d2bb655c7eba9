//! Batching of point draws: consecutive point draws into one framebuffer are held back
//! ([`PendingDraws`]) and run together. The fused draw that holds them back, the rule of which
//! instructions may run while they are pending, and the flushes that run them stay together
//! here.

use super::expr::Expr;
use super::instr::*;
use super::machine::Machine;
use crate::arith::Arith;
use crate::pipeline::draw::{BatchOp, Fragment, PointDraw};
use crate::pipeline::{Purpose, Transfer};
use std::sync::Arc;
use std::time::Instant;

/// Consecutive point draws into one framebuffer that none of them reads, held back so that the
/// executor can run them together
/// ([`Executor::draw_points`](crate::backend::Executor::draw_points)). Only instructions that
/// neither read nor write image contents ([`leaves_images_alone`]) run while draws are pending;
/// any other instruction, and the end of a run, runs them first. Each draw carries the state it
/// was issued with, so holding it back changes no pixel.
pub(super) struct PendingDraws<Ar: Arith> {
    pub(super) target: String,
    pub(super) draws: Vec<PendingDraw<Ar>>,
    /// glAccum and glClear of the target issued among the draws, each after the draws before
    /// it ([`Machine::joins_pending`]): pixel-local, so the executor runs them band by band
    /// with the draws.
    pub(super) ops: Vec<BatchOp<Ar::S>>,
    /// The instruction index of the latest draw: when the batch runs between instructions,
    /// its timing is charged with the batch's time.
    last: usize,
}

pub(super) struct PendingDraw<Ar: Arith> {
    t: Arc<Transfer<Ar>>,
    frag: Arc<Fragment<Ar>>,
    src: String,
    x0: i64,
    y0: i64,
}

/// The most draws held back at once (draws of one state share it, so each costs little
/// more than its position; the CPU executor builds their tables together, and summarises each
/// source's tiles once per batch: Stage 6 of `caustics.pipe` at 512² is one batch of 5,505).
const MAX_PENDING: usize = 8192;

impl<Ar: Arith> Machine<Ar> {
    /// A draw whose transfer has only per-pixel stages, on an executor that fuses them: no
    /// copy of the source, one pass. Returns `false` (having done nothing) when the draw
    /// needs the general path.
    pub(super) fn draw_fused(
        &mut self,
        index: usize,
        image: &str,
        target: &str,
    ) -> Result<bool, String> {
        if image == target || !self.executor.fuses_point_draws() {
            return Ok(false);
        }
        // A study's hook may change the arithmetic before any instruction: then nothing
        // compiled under the old one is kept.
        if self.before_step.is_some() {
            self.draw_state = None;
        }
        let t = match &self.draw_state {
            Some((t, _)) => t.clone(),
            None => Arc::new(Transfer::compile(&self.ar, &self.transfer, Purpose::Draw)?),
        };
        if !t.is_point_only() {
            return Ok(false);
        }
        let (rx, ry) = self.raster;
        let (sw, sh) = {
            let src = self.image(image)?;
            (src.width as i64, src.height as i64)
        };
        let (fw, fh) = {
            let fb = self.image(target)?;
            (fb.width as i64, fb.height as i64)
        };
        let Some((xa, xb, ya, yb)) = crate::pipeline::draw::clip(rx, ry, sw, sh, fw, fh) else {
            // Nothing reaches the framebuffer and no stage counts pixels: nothing to run.
            self.note_culled(index, image);
            return Ok(true);
        };
        self.note_transfer(index, &t, Purpose::Draw);
        self.stats.pixels_transferred += ((xb - xa) * (yb - ya)) as u64;
        let frag = match &self.draw_state {
            Some((_, frag)) => {
                let frag = frag.clone();
                self.note_fragments(index, &frag);
                frag
            }
            None => Arc::new(self.fragment_state(index)?),
        };
        if self.before_step.is_none() {
            self.draw_state = Some((t.clone(), frag.clone()));
        }
        if self.holds_draws() {
            if self.pending.as_ref().is_some_and(|p| p.target != target) {
                self.flush_draws()?;
            }
            let p = self.pending.get_or_insert_with(|| PendingDraws {
                target: target.to_string(),
                draws: Vec::new(),
                ops: Vec::new(),
                last: index,
            });
            p.draws.push(PendingDraw {
                t,
                frag,
                src: image.to_string(),
                x0: rx,
                y0: ry,
            });
            p.last = index;
            if p.draws.len() >= MAX_PENDING {
                self.flush_draws()?;
            }
            return Ok(true);
        }
        let [Some(src), Some(fb)] = self.images.get_disjoint_mut([image, target]) else {
            return Err(format!("no image named `{image}` or `{target}`"));
        };
        let skipped = self
            .executor
            .draw_point(&self.ar, &t, &frag, src, rx, ry, fb)?;
        self.stats.skipped_fragments += skipped as u64;
        Ok(true)
    }

    /// The `--explain` note of a draw that clipping removes entirely.
    pub(super) fn note_culled(&mut self, index: usize, image: &str) {
        self.note(index, || {
            format!("draw {image}: entirely outside the framebuffer; culled")
        });
    }

    /// True when `instr` can join the pending draws instead of running them first: a glAccum
    /// or glClear of their framebuffer whose operands read no pixels (each is pixel-local, so
    /// it can run band by band in its place among the draws).
    pub(super) fn joins_pending(&self, instr: &Instr) -> bool {
        let Some(p) = &self.pending else {
            return false;
        };
        if self.target.as_deref() != Some(p.target.as_str()) || p.ops.len() >= MAX_PENDING {
            return false;
        }
        match instr {
            Instr::Accum { value, .. } => !value.reads_pixels(),
            Instr::Clear(c) => !c.iter().any(Expr::reads_pixels),
            _ => false,
        }
    }

    /// True when point draws may be held back: batching is on, the executor takes draws
    /// together, and no hook looks at the machine (or swaps its arithmetic) between
    /// instructions.
    fn holds_draws(&self) -> bool {
        self.batch_draws
            && self.executor.batches_point_draws()
            && self.on_step.is_none()
            && self.before_step.is_none()
            // Counted clamps are charged to the instruction that made them.
            && self.ar.clamp_counts().is_none()
    }

    /// Runs the draws held back, in order, between instructions: their time is charged to the
    /// latest draw's timing.
    pub(super) fn flush_draws_between(&mut self) -> Result<(), String> {
        let Some(last) = self.pending.as_ref().map(|p| p.last) else {
            return Ok(());
        };
        let start = Instant::now();
        let ran = self.flush_draws();
        let seconds = start.elapsed().as_secs_f64();
        if let Some(t) = self.timings.iter_mut().rev().find(|t| t.index == last) {
            t.seconds += seconds;
        }
        ran
    }

    /// Runs the draws held back, in order (inside an instruction, whose timing then includes
    /// them).
    pub(super) fn flush_draws(&mut self) -> Result<(), String> {
        let Some(batch) = self.pending.take() else {
            return Ok(());
        };
        if batch.draws.len() > 1 {
            self.stats.batched_draws += batch.draws.len() as u64;
            self.stats.batches += 1;
        }
        let mut fb = self
            .images
            .remove(&batch.target)
            .ok_or_else(|| format!("no image named `{}`", batch.target))?;
        let draws: Result<Vec<PointDraw<Ar>>, String> = batch
            .draws
            .iter()
            .map(|d| {
                Ok(PointDraw {
                    t: &d.t,
                    frag: &d.frag,
                    src: self
                        .images
                        .get(&d.src)
                        .ok_or_else(|| format!("no image named `{}`", d.src))?,
                    x0: d.x0,
                    y0: d.y0,
                })
            })
            .collect();
        let ran = if batch.ops.is_empty() {
            draws.and_then(|draws| self.executor.draw_points(&self.ar, &draws, &mut fb))
        } else {
            let mut acc = self.accum.remove(&batch.target);
            let ran = draws.and_then(|draws| {
                self.executor.draw_points_and_ops(
                    &self.ar,
                    &draws,
                    &batch.ops,
                    &mut fb,
                    acc.as_mut(),
                )
            });
            if let Some(acc) = acc {
                self.accum.insert(batch.target.clone(), acc);
            }
            ran
        };
        self.images.insert(batch.target, fb);
        self.stats.skipped_fragments += ran? as u64;
        Ok(())
    }
}

/// True if `i` neither reads nor writes image contents (it sets state, evaluates registers or
/// draws, which holds back or runs pending draws itself), so point draws held back before it
/// may still be pending while it runs. An expression reading a pixel counts as reading images.
pub(super) fn leaves_images_alone(i: &Instr) -> bool {
    fn pure<'a>(mut es: impl Iterator<Item = &'a Expr>) -> bool {
        !es.any(Expr::reads_pixels)
    }
    match i {
        Instr::Enable(..)
        | Instr::MapColor(_)
        | Instr::BindTable { .. }
        | Instr::BindKernel { .. }
        | Instr::PixelTexture { .. }
        | Instr::BlendFunc { .. }
        | Instr::BlendEquation(_)
        | Instr::ColorMask(_)
        | Instr::Draw { .. } => true,
        Instr::ScaleBias { scale, bias, .. } => pure(scale.iter().chain(bias.iter()).flatten()),
        Instr::ColorMatrix(m) => pure(m.iter().flatten()),
        Instr::ConvolutionBorder { color, .. } => pure(color.iter()),
        Instr::ConvolutionParameter { color, .. } => pure(color.iter().flat_map(|c| c.iter())),
        Instr::PixelMap { width, body, .. } => {
            pure(std::iter::once(&**width))
                && match body {
                    Body::List(entries) => pure(entries.iter().flatten()),
                    Body::Expr(exprs) => pure(exprs.iter()),
                }
        }
        Instr::BlendColor(c) => pure(c.iter()),
        Instr::RasterPos { x, y } => pure([x, y].into_iter()),
        Instr::Let { value, .. } | Instr::Report { value, .. } => pure(std::iter::once(value)),
        Instr::SkipUnless { cond, .. } => pure(std::iter::once(cond)),
        _ => false,
    }
}
