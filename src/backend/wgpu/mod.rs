//! The wgpu backend: re-executes the VM's compiled pipelines in WGSL compute shaders, to
//! cross-check the CPU reference — bit for bit in the fixed-point profiles, within a measured
//! tolerance in f32 (docs/gpu.md).
//!
//! File for file it mirrors the CPU:
//!
//! | CPU | GPU |
//! |---|---|
//! | `arith/` `Fixed` / `Float<f32>` | `fixed.wgsl` (+ `wide.wgsl`) / `float.wgsl`; host side [`arith`] |
//! | `ops/scale_bias.rs`, `color_table.rs`, `color_matrix.rs` | `scale_bias.wgsl`, `color_table.wgsl`, `color_matrix.wgsl` |
//! | `ops/convolution.rs` | `convolution.wgsl` |
//! | `ops/histogram.rs` + the final clamp | `histogram.wgsl` |
//! | `backend/cpu.rs` `run_transfer` | [`transfer`] |
//! | `ops/pixel_texture.rs`, `ops/blend.rs` | `pixel_texture.wgsl`, `blend.wgsl` |
//! | `backend/cpu.rs` `rasterize` | `rasterize.wgsl`, [`fragment`] |
//! | `ops/accum.rs` | `accum.wgsl`, [`accum`] |
//!
//! The interpreter, the GL state and every host-side definition (tables, kernels, textures,
//! coefficients) stay on the CPU, shared by both backends; what runs here is every operation on
//! pixels. `ideal` and other f64 profiles are CPU-only: WGSL has no f64.

pub mod accum;
pub mod arith;
pub mod device;
pub mod fragment;
pub mod selftest;
pub mod shaders;
pub mod transfer;

use crate::arith::Slot;
use crate::backend::Executor;
use crate::image::Image;
use crate::ops::accum::AccumBuffer;
use crate::ops::gl::AccumOp;
use crate::pipeline::Transfer;
use crate::pipeline::draw::{Fragment, TransferResult};
use crate::precision::Profile;
use arith::GpuArith;
pub use device::{AdapterReport, GpuBackend, GpuError, INSTALL_HINT, choose_backend};
use std::any::Any;
use std::collections::HashMap;
use std::sync::Arc;

/// A deliberately wrong output value, to prove that a cross-check notices one (the comparator's
/// own test). Executor calls are counted from 0 in the order the machine makes them (each
/// transfer, rasterize and accum is one call); after call number `call` computes its output,
/// component `channel` of pixel `pixel` (clamped to the output) is moved by one step of its
/// format — one code in fixed profiles, 1/255 in f32.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Fault {
    pub call: usize,
    pub pixel: usize,
    pub channel: usize,
}

/// GPU copies of host-defined resources (tables, kernels, textures), uploaded once per
/// definition. Keyed by the address of the `Arc` the machine shares; the entry keeps a clone,
/// so the address cannot be reused while cached, and is dropped once only the cache holds it.
#[derive(Default)]
pub struct Resources {
    entries: HashMap<usize, (Arc<dyn Any + Send + Sync>, wgpu::Buffer)>,
}

impl Resources {
    fn upload<T: Any + Send + Sync>(
        &mut self,
        job: &device::Job,
        value: &Arc<T>,
        bytes: impl FnOnce() -> Result<Vec<u8>, String>,
    ) -> Result<wgpu::Buffer, String> {
        let key = Arc::as_ptr(value) as *const () as usize;
        if let Some((_, buf)) = self.entries.get(&key) {
            return Ok(buf.clone());
        }
        let buf = job.storage(&bytes()?, std::any::type_name::<T>())?;
        self.entries.insert(
            key,
            (value.clone() as Arc<dyn Any + Send + Sync>, buf.clone()),
        );
        Ok(buf)
    }

    /// Forgets resources the machine no longer holds.
    fn evict_unused(&mut self) {
        self.entries
            .retain(|_, (keep, _)| Arc::strong_count(keep) > 1);
    }
}

/// Runs compiled pipelines in WGSL compute shaders; implements [`Executor`] for the integer
/// path ([`Fixed`](crate::arith::Fixed)) and the f32 path
/// ([`Float<f32>`](crate::arith::Float)).
pub struct WgpuExecutor {
    ctx: Arc<device::GpuContext>,
    resources: Resources,
    /// Test hook: one wrong output value (see [`Fault`]). `None` in normal use.
    pub fault: Option<Fault>,
    /// Executor calls made so far.
    calls: usize,
}

impl WgpuExecutor {
    /// An executor on the process's shared device: the adapter named by `WGPU_ADAPTER_NAME`
    /// (a substring, case-insensitive), else wgpu's preferred adapter, over the backend of
    /// [`choose_backend`], else those of `WGPU_BACKEND`, else all. No adapter is an error that
    /// says what to install.
    pub fn new() -> Result<Self, GpuError> {
        Ok(WgpuExecutor {
            ctx: device::shared()?,
            resources: Resources::default(),
            fault: None,
            calls: 0,
        })
    }

    /// The adapter, in words, for reports: "name (type, backend, driver)".
    pub fn adapter_info(&self) -> String {
        self.ctx.describe()
    }

    /// The adapter, backend and driver, for `--json` reports.
    pub fn adapter_report(&self) -> AdapterReport {
        self.ctx.report()
    }

    /// Checks the device's wide-integer arithmetic (wide.wgsl) against Rust's on `cases`
    /// random and adversarial inputs; the error names the first wrong operation.
    pub fn selftest(&self, cases: usize, seed: u64) -> Result<(), String> {
        selftest::wide_arithmetic(&self.ctx, cases, seed)
    }

    /// True when the adapter is a CPU (llvmpipe through Vulkan or GL, WARP, SwiftShader):
    /// timings are a CPU's.
    pub fn is_software(&self) -> bool {
        self.ctx.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Counts a call; returns where to put the fault if this is the faulty one.
    fn next_call(&mut self) -> Option<(usize, usize)> {
        let call = self.calls;
        self.calls += 1;
        self.resources.evict_unused();
        self.fault
            .filter(|f| f.call == call)
            .map(|f| (f.pixel, f.channel.min(3)))
    }
}

/// Moves one component of one pixel by a step (the fault hook).
fn nudge_pixel<S: Copy>(data: &mut [[S; 4]], at: (usize, usize), f: impl Fn(S) -> S) {
    if !data.is_empty() {
        let k = at.0.min(data.len() - 1);
        data[k][at.1] = f(data[k][at.1]);
    }
}

impl<Ar: GpuArith> Executor<Ar> for WgpuExecutor {
    fn name(&self) -> &'static str {
        "wgpu"
    }
    fn transfer(
        &mut self,
        ar: &Ar,
        t: &Transfer<Ar>,
        img: Image<Ar::S>,
    ) -> Result<TransferResult<Ar::S>, String> {
        let fault = self.next_call();
        let mut r = transfer::run(self, ar, t, img)?;
        if let Some(at) = fault {
            nudge_pixel(&mut r.image.data, at, |s| ar.nudge(s, Slot::Transfer));
        }
        Ok(r)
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
        let fault = self.next_call();
        fragment::run(self, ar, f, src, x0, y0, fb)?;
        if let Some(at) = fault {
            nudge_pixel(&mut fb.data, at, |s| ar.nudge(s, Slot::Fb));
        }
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
        let fault = self.next_call();
        accum::run(self, ar, op, value, acc, fb, mask)?;
        if let Some(at) = fault {
            if op == AccumOp::Return {
                nudge_pixel(&mut fb.data, at, |s| ar.nudge(s, Slot::Fb));
            } else {
                nudge_pixel(&mut acc.data, at, |a| ar.nudge_accum(a));
            }
        }
        Ok(())
    }
}

/// The error for a profile that needs f64.
pub fn f64_unsupported(profile: &Profile) -> String {
    format!(
        "profile `{}` computes in f64, which the wgpu backend cannot: WGSL has no f64, so `ideal` and other f64 \
         profiles run on the CPU only (use an f32 or fixed-point profile with --backend wgpu)",
        profile.name
    )
}

// The machine's executor must be `Send`.
const _: fn() = || {
    fn is_send<T: Send>() {}
    is_send::<WgpuExecutor>();
};
