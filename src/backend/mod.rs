//! Backends that execute compiled pipelines: the CPU reference and (feature `gpu`) wgpu.
//!
//! The interpreter (`vm::machine::Machine`) owns the GL state and compiles it into a
//! [`Transfer`] and a [`Fragment`] per command; an [`Executor`] runs them on pixels. Those types
//! belong to [`crate::pipeline`] (the compiled draw is [`crate::pipeline::draw`]), not to any
//! backend. The CPU executor is the reference; the wgpu executor mirrors it shader by shader.

pub mod cpu;
pub mod cull;
#[cfg(feature = "gpu")]
pub mod wgpu;

use crate::arith::Arith;
use crate::image::Image;
use crate::ops::accum::AccumBuffer;
use crate::ops::gl::AccumOp;
use crate::pipeline::Transfer;
use crate::pipeline::draw::{BatchOp, BatchOpKind, Fragment, PointDraw, TransferResult};
use cpu::Shortcuts;

/// Runs compiled pipelines on pixels.
pub trait Executor<Ar: Arith>: Send {
    fn name(&self) -> &'static str;
    /// Pixel transfer of a source image (transfer slot).
    fn transfer(
        &mut self,
        ar: &Ar,
        t: &Transfer<Ar>,
        img: Image<Ar::S>,
    ) -> Result<TransferResult<Ar::S>, String>;
    /// Fragment operations of `src` placed at (x0, y0) into the framebuffer `fb`.
    fn rasterize(
        &mut self,
        ar: &Ar,
        f: &Fragment<Ar>,
        src: &Image<Ar::S>,
        x0: i64,
        y0: i64,
        fb: &mut Image<Ar::S>,
    ) -> Result<(), String>;
    /// True when the executor runs draws whose transfer has only per-pixel stages as one fused
    /// pass ([`Executor::draw_point`]) instead of [`Executor::transfer`] + [`Executor::rasterize`].
    fn fuses_point_draws(&self) -> bool {
        false
    }
    /// A draw of `src` at (x0, y0) into `fb` whose transfer `t` has no convolution, histogram
    /// or minmax: the same pixels as transfer + rasterize, in one pass. Returns the number of
    /// fragments skipped because they could not change the framebuffer.
    fn draw_point(
        &mut self,
        _ar: &Ar,
        _t: &Transfer<Ar>,
        _f: &Fragment<Ar>,
        _src: &Image<Ar::S>,
        _x0: i64,
        _y0: i64,
        _fb: &mut Image<Ar::S>,
    ) -> Result<usize, String> {
        Err(format!("the {} executor does not fuse draws", self.name()))
    }
    /// True when the interpreter may hold back consecutive point draws into one framebuffer
    /// and hand them over together ([`Executor::draw_points`]).
    fn batches_point_draws(&self) -> bool {
        false
    }
    /// Point draws into `fb`, none of which reads it, in order: the same pixels as one
    /// [`Executor::draw_point`] after another (what the default does). Returns the fragments
    /// skipped, as [`Executor::draw_point`].
    fn draw_points(
        &mut self,
        ar: &Ar,
        draws: &[PointDraw<Ar>],
        fb: &mut Image<Ar::S>,
    ) -> Result<usize, String> {
        let mut skipped = 0;
        for d in draws {
            skipped += self.draw_point(ar, d.t, d.frag, d.src, d.x0, d.y0, fb)?;
        }
        Ok(skipped)
    }
    /// [`Executor::draw_points`] with pixel-local operations (glAccum, glClear) among the
    /// draws, each after the draws before its place: what the default does, one after another.
    fn draw_points_and_ops(
        &mut self,
        ar: &Ar,
        draws: &[PointDraw<Ar>],
        ops: &[BatchOp<Ar::S>],
        fb: &mut Image<Ar::S>,
        mut acc: Option<&mut AccumBuffer<Ar::A>>,
    ) -> Result<usize, String> {
        let (mut skipped, mut done) = (0, 0);
        for o in ops {
            skipped += self.draw_points(ar, &draws[done..o.at], fb)?;
            done = o.at;
            match o.kind {
                BatchOpKind::Accum { op, value, mask } => {
                    let buf = acc
                        .as_deref_mut()
                        .ok_or("an accumulation operation in a batch needs its buffer")?;
                    self.accum(ar, op, value, buf, fb, mask)?;
                }
                BatchOpKind::Clear { color, mask } => {
                    for px in &mut fb.data {
                        crate::ops::blend::masked_store(px, color, mask);
                    }
                }
            }
        }
        Ok(skipped + self.draw_points(ar, &draws[done..], fb)?)
    }
    /// Whether the executor may skip fragments that cannot change the framebuffer (on by
    /// default where it can; the pixels are the same either way).
    fn set_skip_noops(&mut self, _on: bool) {}
    /// One glAccum operation.
    fn accum(
        &mut self,
        ar: &Ar,
        op: AccumOp,
        value: f64,
        acc: &mut AccumBuffer<Ar::A>,
        fb: &mut Image<Ar::S>,
        mask: [bool; 4],
    ) -> Result<(), String>;
}

/// The CPU reference executor (rayon over rows), with the shortcuts its point draws take.
#[derive(Clone, Debug, Default)]
pub struct Cpu {
    pub shortcuts: Shortcuts,
    /// The last code index of a batch's source, for the next batch of the same source.
    pub index_cache: cpu::IndexCache,
}

impl<Ar: Arith> Executor<Ar> for Cpu {
    fn name(&self) -> &'static str {
        "cpu"
    }
    fn transfer(
        &mut self,
        ar: &Ar,
        t: &Transfer<Ar>,
        img: Image<Ar::S>,
    ) -> Result<TransferResult<Ar::S>, String> {
        Ok(cpu::run_transfer(ar, t, img))
    }
    fn rasterize(
        &mut self,
        ar: &Ar,
        f: &Fragment<Ar>,
        src: &Image<Ar::S>,
        x0: i64,
        y0: i64,
        fb: &mut Image<Ar::S>,
    ) -> Result<(), String> {
        cpu::rasterize(ar, f, src, x0, y0, fb);
        Ok(())
    }
    fn fuses_point_draws(&self) -> bool {
        true
    }
    fn draw_point(
        &mut self,
        ar: &Ar,
        t: &Transfer<Ar>,
        f: &Fragment<Ar>,
        src: &Image<Ar::S>,
        x0: i64,
        y0: i64,
        fb: &mut Image<Ar::S>,
    ) -> Result<usize, String> {
        Ok(cpu::draw_point_with(
            ar,
            t,
            f,
            src,
            x0,
            y0,
            fb,
            self.shortcuts,
        ))
    }
    fn batches_point_draws(&self) -> bool {
        true
    }
    fn draw_points(
        &mut self,
        ar: &Ar,
        draws: &[PointDraw<Ar>],
        fb: &mut Image<Ar::S>,
    ) -> Result<usize, String> {
        cpu::draw_points_and_ops(ar, draws, &[], fb, None, self.shortcuts, &self.index_cache)
    }
    fn draw_points_and_ops(
        &mut self,
        ar: &Ar,
        draws: &[PointDraw<Ar>],
        ops: &[BatchOp<Ar::S>],
        fb: &mut Image<Ar::S>,
        acc: Option<&mut AccumBuffer<Ar::A>>,
    ) -> Result<usize, String> {
        cpu::draw_points_and_ops(ar, draws, ops, fb, acc, self.shortcuts, &self.index_cache)
    }
    fn set_skip_noops(&mut self, on: bool) {
        self.shortcuts.skip = if on {
            cpu::Skip::Indexed
        } else {
            cpu::Skip::Off
        };
    }
    fn accum(
        &mut self,
        ar: &Ar,
        op: AccumOp,
        value: f64,
        acc: &mut AccumBuffer<Ar::A>,
        fb: &mut Image<Ar::S>,
        mask: [bool; 4],
    ) -> Result<(), String> {
        crate::ops::accum::apply(ar, op, value, acc, fb, mask)
    }
}
