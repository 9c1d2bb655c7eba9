//! The virtual machine: instructions, expressions and the interpreter that runs them.
pub mod explain;
pub mod expr;
pub mod instr;
pub mod machine;
pub mod print;
pub mod run;
