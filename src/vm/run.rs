//! Choosing the arithmetic for a profile at run time.

use super::instr::Program;
use super::machine::{Explain, Machine, RunError, Saved, Stats, Timing};
use crate::arith::{Fixed, Float};
#[cfg(feature = "gpu")]
use crate::backend::wgpu::{WgpuExecutor, arith::GpuArith, f64_unsupported};
use crate::image::HostImage;
use crate::ops::histogram::{Histogram, Minmax};
use crate::precision::{Arithmetic, Profile};
use std::path::PathBuf;

/// A machine running one of the three arithmetics a profile can need.
pub enum AnyMachine {
    /// Every format fixed point: integer formulas (bit-exact with the GPU backend).
    Fixed(Machine<Fixed>),
    F32(Machine<Float<f32>>),
    F64(Machine<Float<f64>>),
}

macro_rules! each {
    ($self:expr, $m:ident => $body:expr) => {
        match $self {
            AnyMachine::Fixed($m) => $body,
            AnyMachine::F32($m) => $body,
            AnyMachine::F64($m) => $body,
        }
    };
}

impl AnyMachine {
    pub fn new(profile: &Profile) -> Self {
        match profile.arithmetic() {
            Arithmetic::Integer => AnyMachine::Fixed(Machine::new(profile)),
            Arithmetic::F64 => AnyMachine::F64(Machine::new(profile)),
            Arithmetic::F32 => AnyMachine::F32(Machine::new(profile)),
        }
    }
    /// A machine that counts the values the profile clamps ([`crate::arith::ClampCounts`],
    /// [`AnyMachine::clamps`]). A float profile counts in its own arithmetic; an integer one in
    /// its f64 emulation (each unorm format clamped and rounded to its grid in f64, as a
    /// precision study's mixed runs compute), so the counts are of the profile's own clamps.
    /// Draws are not batched, so that each instruction is charged with its own clamps.
    pub fn counting_clamps(profile: &Profile) -> Self {
        match profile.arithmetic() {
            Arithmetic::F32 => {
                let mut m = Machine::<Float<f32>>::new(profile);
                m.ar.count_clamps();
                AnyMachine::F32(m)
            }
            Arithmetic::Integer | Arithmetic::F64 => {
                let mut m = Machine::<Float<f64>>::new(profile);
                m.ar.count_clamps();
                AnyMachine::F64(m)
            }
        }
    }
    /// What each instruction clamped this frame (empty unless the machine counts clamps).
    pub fn clamps(&self) -> &[crate::vm::machine::ClampRecord] {
        each!(self, m => &m.clamps)
    }
    pub fn profile(&self) -> &Profile {
        each!(self, m => &m.profile)
    }
    /// The arithmetic in words: "integer", "f32" or "f64".
    pub fn arithmetic(&self) -> &'static str {
        match self {
            AnyMachine::Fixed(_) => Arithmetic::Integer,
            AnyMachine::F32(_) => Arithmetic::F32,
            AnyMachine::F64(_) => Arithmetic::F64,
        }
        .name()
    }
    /// [`Machine::preflight`]: the program's images fit the memory budget.
    pub fn preflight(&self, p: &Program) -> Result<(), RunError> {
        each!(self, m => m.preflight(p))
    }
    pub fn run(&mut self, p: &Program) -> Result<(), RunError> {
        each!(self, m => m.run(p))
    }
    /// [`Machine::set_input`].
    pub fn set_input(&mut self, name: &str, value: f64) {
        each!(self, m => m.set_input(name, value))
    }
    pub fn begin_frame(&mut self) {
        each!(self, m => m.begin_frame())
    }
    pub fn set_write_files(&mut self, on: bool) {
        each!(self, m => m.write_files = on)
    }
    /// [`Machine::provide_image`]: `image NAME = load …` takes this image instead of a file.
    pub fn provide_image(&mut self, name: &str, image: HostImage) {
        each!(self, m => m.provide_image(name, image.clone()))
    }
    /// `save`s to `path` are kept in memory ([`AnyMachine::take_captured`]), not written.
    pub fn set_capture(&mut self, path: Option<PathBuf>) {
        each!(self, m => m.capture = path)
    }
    /// The image the last `save` to the capture path kept, if any since the last call.
    pub fn take_captured(&mut self) -> Option<HostImage> {
        each!(self, m => m.captured.take())
    }
    /// Consecutive point draws into one framebuffer run together (on by default).
    pub fn set_batch_draws(&mut self, on: bool) {
        each!(self, m => m.batch_draws = on)
    }
    /// The executor may skip fragments that cannot change the framebuffer (on by default).
    pub fn set_skip_noops(&mut self, on: bool) {
        each!(self, m => m.executor.set_skip_noops(on))
    }
    pub fn set_explain(&mut self, on: bool) {
        each!(self, m => m.explain = if on { Some(Vec::new()) } else { None })
    }
    pub fn host_image(&self, name: &str) -> Option<HostImage> {
        each!(self, m => m.host_image(name))
    }
    pub fn image_names(&self) -> Vec<String> {
        let mut v: Vec<String> = each!(self, m => m.images.keys().cloned().collect());
        v.sort();
        v
    }
    pub fn saved(&self) -> &[Saved] {
        each!(self, m => &m.saved)
    }
    pub fn reports(&self) -> &[(String, f64)] {
        each!(self, m => &m.reports)
    }
    /// The tables of `report_histogram` and `report_minmax`, in program order.
    pub fn tables(&self) -> &[crate::vm::machine::TableReport] {
        each!(self, m => &m.table_reports)
    }
    pub fn register(&self, name: &str) -> Option<f64> {
        each!(self, m => m.registers.get(name).copied())
    }
    pub fn stats(&self) -> &Stats {
        each!(self, m => &m.stats)
    }
    pub fn timings(&self) -> &[Timing] {
        each!(self, m => &m.timings)
    }
    pub fn explain(&self) -> &[Explain] {
        each!(self, m => m.explain.as_deref().unwrap_or(&[]))
    }
    pub fn histogram(&self) -> Option<&Histogram> {
        each!(self, m => m.histogram.as_ref())
    }
    pub fn minmax(&self) -> &Minmax {
        each!(self, m => &m.minmax)
    }
}

/// Runs a program once under a profile without writing files; returns the machine.
pub fn run_in_memory(profile: &Profile, program: &Program) -> Result<AnyMachine, RunError> {
    let mut m = AnyMachine::new(profile);
    m.set_write_files(false);
    m.run(program)?;
    Ok(m)
}

/// A machine for `profile` whose pixels run on the GPU: [`AnyMachine::Fixed`] for fixed-point
/// profiles, [`AnyMachine::F32`] for f32 ones; f64 profiles are an error.
#[cfg(feature = "gpu")]
pub fn gpu_machine(profile: &Profile) -> Result<AnyMachine, String> {
    if profile.arithmetic() == Arithmetic::F64 {
        return Err(f64_unsupported(profile));
    }
    gpu_machine_with(profile, WgpuExecutor::new().map_err(|e| e.to_string())?)
}

/// [`gpu_machine`] with a given executor (e.g. one with a [`Fault`](crate::backend::wgpu::Fault) set).
#[cfg(feature = "gpu")]
pub fn gpu_machine_with(profile: &Profile, executor: WgpuExecutor) -> Result<AnyMachine, String> {
    Ok(match profile.arithmetic() {
        Arithmetic::Integer => {
            let mut m = Machine::<Fixed>::new(profile);
            m.ar.params_words()?;
            m.executor = Box::new(executor);
            AnyMachine::Fixed(m)
        }
        Arithmetic::F64 => return Err(f64_unsupported(profile)),
        Arithmetic::F32 => {
            let mut m = Machine::<Float<f32>>::new(profile);
            m.executor = Box::new(executor);
            AnyMachine::F32(m)
        }
    })
}
