//! Backends that execute compiled pipelines: the CPU reference and (feature `gpu`) wgpu.
pub mod cpu;
