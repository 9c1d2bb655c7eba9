//! Backends that execute compiled pipelines: the CPU reference and (feature `gpu`) wgpu.
//!
//! The interpreter ([`crate::vm::machine::Machine`]) owns the GL state and compiles it into a
//! [`Transfer`] and a [`Fragment`] per command; an [`Executor`] runs them on pixels. The CPU
//! executor is the reference; the wgpu executor mirrors it shader by shader.

pub mod cpu;
#[cfg(feature = "gpu")]
pub mod wgpu;

use crate::arith::Arith;
use crate::image::Image;
use crate::ops::accum::AccumBuffer;
use crate::pipeline::Transfer;
use crate::vm::instr::AccumOp;
use cpu::{Fragment, TransferResult};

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

/// The CPU reference executor (rayon over rows).
#[derive(Clone, Copy, Debug, Default)]
pub struct Cpu;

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
