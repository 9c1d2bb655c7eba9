//! fixedpipe: a virtual machine for the OpenGL 1.2 imaging pipeline at any precision.
//!
//! Layout: [`precision`] (profiles) and [`arith`] (their arithmetic); [`image`]; one module per
//! imaging stage in [`ops`], with the GL enums in [`ops::gl`]; [`pipeline`] fixes their order and
//! holds the compiled draw; [`backend`] runs it (CPU, wgpu); [`vm`] runs programs that [`lang`]
//! compiles. Each layer uses only the layers below it; `docs/architecture.md` draws the layers.
pub mod arith;
pub mod backend;
pub mod cli;
pub mod compare;
#[cfg(feature = "gpu")]
pub mod crosscheck;
pub mod files;
pub mod handwritten;
pub mod image;
pub mod lang;
pub mod ops;
pub mod pipeline;
pub mod precision;
pub mod reference;
pub mod scene;
pub mod study;
#[cfg(feature = "testing")]
pub mod testing;
pub mod vm;

/// Keeps freed image buffers in the process instead of handing them back to the kernel.
///
/// An instruction of the VM allocates and frees images of megabytes (a convolution's output,
/// a draw's converted source: 2 MiB each at 512² RGBA). glibc serves blocks above its mmap
/// threshold with fresh mappings and unmaps them on free, so every such image page-faults in
/// and is zeroed again: a 3×3 convolution draw at 512² took 1.72 M page faults over a
/// criterion run and 2.05 ms a draw, 4 k and 0.89 ms with this (docs/performance.md). Raises
/// the mmap threshold to glibc's maximum (32 MiB) and the trim threshold to 512 MiB, process
/// wide. Called by the `fixedpipe` binary, the benches and the examples before they start;
/// a library user may call it too. Does nothing outside glibc.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets two allocator parameters, under glibc's own lock.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}
