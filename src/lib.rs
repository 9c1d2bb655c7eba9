//! fixedpipe: a virtual machine for the OpenGL 1.2 imaging pipeline at any precision.
//!
//! Layout: [`precision`] (profiles) and [`arith`] (their arithmetic); one module per imaging
//! stage in [`ops`]; [`pipeline`] fixes their order; [`backend::cpu`] runs them; [`vm`] runs
//! programs that [`lang`] compiles.
pub mod arith;
pub mod backend;
pub mod cli;
pub mod compare;
#[cfg(feature = "gpu")]
pub mod crosscheck;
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
