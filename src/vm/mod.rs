//! The virtual machine: instructions, expressions and the interpreter that runs them.
mod batch;
mod budget;
pub mod explain;
pub mod expr;
pub mod instr;
pub mod machine;
pub mod print;
pub mod run;
mod sources;
mod step;
