//! The pipeline-program language front end: `programs/*.pipe` text → [`Program`].
//!
//! A program reads like a GL 1.2 imaging-subset command stream — `enable color_table`,
//! `pixel_transfer red_scale 2`, `draw h` — plus compile-time parameters, expression macros
//! (`def`), reductions (`sum`/`min`/`max` over lists and ranges), loops, `if`s, reusable blocks
//! and includes, all expanded away before anything runs, and `when` blocks, which skip their
//! instructions at run time. See `docs/language.md` for the reference.
//!
//! Stages: [`lexer`] (text → tokens), [`parser`] (tokens → syntax tree), [`expand`] (tree →
//! instructions, with every semantic check), [`print`] (instructions → the same language).

mod ast;
mod diag;
mod expand;
mod lexer;
mod names;
mod parser;
mod print;
mod scene;
mod value;

pub use crate::vm::print::print_expr;
pub use diag::{Diagnostic, Diagnostics, quote};
pub use print::print_program;
pub use scene::{compile_for_scene, scene_params};

use crate::precision::Limits;
use crate::vm::instr::Program;
use std::fmt;
use std::path::Path;

/// Most instructions one program may expand to (see also [`MAX_PROGRAM_BYTES`]).
pub const MAX_INSTRUCTIONS: usize = 1_000_000;
/// Most memory the expanded instruction list may take. An instruction (`Located`) is 144 bytes
/// on 64-bit targets (large operands are boxed), so [`MAX_INSTRUCTIONS`] is the limit in force;
/// this still bounds a runaway expansion's memory if instructions grow.
pub const MAX_PROGRAM_BYTES: usize = 256 << 20;

/// The instruction limit in force: [`MAX_INSTRUCTIONS`], or fewer if that many would not fit
/// in [`MAX_PROGRAM_BYTES`].
pub fn instruction_limit() -> usize {
    MAX_INSTRUCTIONS.min(MAX_PROGRAM_BYTES / std::mem::size_of::<crate::vm::instr::Located>())
}
/// Most iterations of any single `for` loop.
pub const MAX_LOOP_ITERATIONS: u64 = 100_000;
/// Deepest chain of `use` includes.
pub const MAX_INCLUDE_DEPTH: usize = 16;
/// Deepest chain of block calls.
pub const MAX_CALL_DEPTH: usize = 64;
/// Most statements (and loop iterations) expansion may execute, so that loops that emit
/// nothing and recursive blocks still end quickly.
pub const MAX_STEPS: u64 = 4_000_000;
/// Most table, kernel, texture and wave values a program may define in total.
pub const MAX_VALUES: u64 = 4_000_000;
/// Most nodes that inlining defs and unrolling reductions may add to one expression (every use
/// of a def parameter repeats its argument, so nested defs can grow exponentially).
pub const MAX_EXPANDED_NODES: u64 = 200_000;
/// Deepest chain of def calls being inlined inside one another.
pub const MAX_DEF_DEPTH: u32 = 64;

/// The value of a param: a number or a (nested) list of numbers.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    Num(f64),
    List(Vec<ParamValue>),
}

impl fmt::Display for ParamValue {
    /// In the language's syntax: `256`, `[0.5, 1, 2]`, `[[1, 2], [3, 4]]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Num(v) => f.write_str(&crate::vm::print::fmt_num(*v)),
            ParamValue::List(items) => {
                f.write_str("[")?;
                for (k, it) in items.iter().enumerate() {
                    if k > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{it}")?;
                }
                f.write_str("]")
            }
        }
    }
}

/// How to compile: param overrides (`--set`), resource limits, and how to read `use`d files.
pub struct CompileOptions<'a> {
    pub overrides: Vec<(String, ParamValue)>,
    pub limits: Limits,
    pub read_file: &'a dyn Fn(&Path) -> std::io::Result<String>,
}

fn read_from_disk(path: &Path) -> std::io::Result<String> {
    crate::files::read_text(path, crate::files::MAX_SOURCE_BYTES)
}

impl Default for CompileOptions<'_> {
    /// No overrides, the default limits, files read from disk.
    fn default() -> Self {
        CompileOptions {
            overrides: Vec::new(),
            limits: Limits::DEFAULT,
            read_file: &read_from_disk,
        }
    }
}

/// Compiles program text; `file` names it in diagnostics and spans and anchors `use` paths.
pub fn compile(source: &str, file: &Path, opts: &CompileOptions) -> Result<Program, Diagnostics> {
    let job = expand::Job {
        source,
        file,
        overrides: &opts.overrides,
        limits: opts.limits,
    };
    run_job(job, opts.read_file).map(|o| o.program)
}

/// Reads (with `opts.read_file`) and compiles a program file.
pub fn compile_file(path: &Path, opts: &CompileOptions) -> Result<Program, Diagnostics> {
    compile(&read_source(path, opts)?, path, opts)
}

/// A program's text through `opts.read_file`; a file that cannot be read is a diagnostic at 1:1.
pub fn read_source(path: &Path, opts: &CompileOptions) -> Result<String, Diagnostics> {
    (opts.read_file)(path).map_err(|e| {
        Diagnostics(vec![Diagnostic {
            file: path.to_path_buf(),
            line: 1,
            col: 1,
            message: format!("cannot read `{}`: {e}", path.display()),
            help: None,
            source_line: String::new(),
            command_line: None,
        }])
    })
}

/// The params a program declares (including those of `use`d files), with their defaults, in
/// declaration order — for `--set` validation and help. Overrides in `opts` are ignored.
pub fn params_of(
    source: &str,
    file: &Path,
    opts: &CompileOptions,
) -> Result<Vec<(String, ParamValue)>, Diagnostics> {
    let job = expand::Job {
        source,
        file,
        overrides: &[],
        limits: opts.limits,
    };
    run_job(job, opts.read_file).map(|o| o.params)
}

/// Parses a command-line override `name=value`, where value is a number or a list in the
/// language's syntax (`size=128`, `waves=[[0.004, 1, 2, 0]]`); constant expressions fold.
pub fn parse_override(text: &str) -> Result<(String, ParamValue), String> {
    let shown = diag::quote(text);
    let Some((name, value)) = text.split_once('=') else {
        return Err(format!("--set {shown}: not NAME=VALUE"));
    };
    let (name, value) = (name.trim(), value.trim());
    let source = format!("param {name} = {value}\n");
    let opts = CompileOptions {
        read_file: &|_| Err(std::io::Error::other("no files in an override")),
        ..Default::default()
    };
    match params_of(&source, Path::new("--set"), &opts) {
        Ok(mut params) if params.len() == 1 => Ok(params.remove(0)),
        Ok(_) => Err(format!("--set {shown}: not NAME=VALUE")),
        Err(d) => Err(format!(
            "--set {shown}: the value must be a number or a list of numbers such as [1, 2] ({})",
            d.0.first().map_or("invalid", |d| d.message.as_str())
        )),
    }
}

/// Stack for the expansion thread: nesting is bounded (brackets, blocks, calls, includes), but
/// the bounds multiply, and fuzzed input must never overflow the caller's (possibly small) stack.
const EXPAND_STACK: usize = 256 << 20;

/// Runs a compilation on a thread with a large stack. `use`d files are read on the calling
/// thread (the reader need not be `Send`), requested over a channel.
fn run_job(
    job: expand::Job,
    read_file: &dyn Fn(&Path) -> std::io::Result<String>,
) -> Result<expand::Outcome, Diagnostics> {
    use std::sync::mpsc;
    std::thread::scope(|scope| {
        let (req_tx, req_rx) = mpsc::channel::<std::path::PathBuf>();
        let (resp_tx, resp_rx) = mpsc::channel::<std::io::Result<String>>();
        let worker = std::thread::Builder::new()
            .name("fixedpipe-lang".into())
            .stack_size(EXPAND_STACK)
            .spawn_scoped(scope, move || {
                let mut read = |p: &Path| {
                    req_tx
                        .send(p.to_path_buf())
                        .map_err(|_| std::io::Error::other("file reader stopped"))?;
                    resp_rx
                        .recv()
                        .unwrap_or_else(|_| Err(std::io::Error::other("file reader stopped")))
                };
                expand::run(job, &mut read)
            });
        match worker {
            Ok(handle) => {
                // Serve reads until the worker finishes (it drops its sender).
                for path in req_rx {
                    if resp_tx.send(read_file(&path)).is_err() {
                        break;
                    }
                }
                handle
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            }
            // No thread to be had: expand here.
            Err(_) => expand::run(job, &mut |p: &Path| read_file(p)),
        }
    })
}

#[cfg(test)]
mod tests;
