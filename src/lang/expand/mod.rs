//! Expansion: walks the syntax tree in program order, unrolling loops, resolving `if`s,
//! inlining blocks and splicing `use`d files, folding every compile-time value, checking
//! names, kinds, arities and sizes, and emitting the VM's instruction list.
//!
//! One [`Expander`] does all of it; its methods are spread over the submodules by the part of
//! the language they read. Here are the entry point ([`run`]), the Expander's state, the
//! instruction output, and the two dispatches: on the kind of statement (`exec_stmt`) and on a
//! command's keyword (`command`). Statements: [`params`] (`param`, `input`, `let`, `set`,
//! `report`), [`control`] (`for`, `if`, `when`, `stage`, blocks, `use`, `assert`),
//! [`resources`] and [`images`] (`NAME = …` definitions), [`state`] (pipeline state) and
//! [`framebuffer`] (drawing, reading, clearing, saving). Expressions: [`eval`], [`functions`],
//! [`defs`]. Shared: [`scope`] (what a name means), [`args`] (reading a statement's arguments),
//! [`diagnostics`] (recording errors, and the limits on a runaway expansion).

mod args;
mod control;
mod defs;
mod diagnostics;
mod eval;
mod framebuffer;
mod functions;
mod images;
mod params;
mod resources;
mod scope;
mod state;

use super::ast::{self, Arg, Name, Stmt, StmtKind};
use super::diag::{Diagnostic, Diagnostics, Error, Pos, Res, SourceFile, WithHelp};
use super::names;
use super::value::Binding;
use super::{ParamValue, instruction_limit};
use super::{lexer, parser};
use crate::precision::Limits;
use crate::vm::instr::*;
use args::Args;
use control::{BlockDef, normalize};
use resources::Resource;
use rustc_hash::FxHashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

/// What to compile.
#[derive(Clone, Copy)]
pub struct Job<'a> {
    pub source: &'a str,
    pub file: &'a Path,
    pub overrides: &'a [(String, ParamValue)],
    pub limits: Limits,
}

pub struct Outcome {
    pub program: Program,
    /// Declared params with their defaults, in declaration order.
    pub params: Vec<(String, ParamValue)>,
}

pub type Reader<'r> = &'r mut dyn FnMut(&Path) -> std::io::Result<String>;

/// Compiles one program. `read` reads `use`d files.
pub fn run(job: Job, read: Reader) -> Result<Outcome, Diagnostics> {
    let mut x = Expander::new(job, read);
    let main = x.add_file(job.file, job.source.to_string());
    x.include_stack.push(normalize(job.file));
    if let Some(stmts) = x.parse_file(main) {
        x.exec_block(&stmts, false);
    }
    if !x.abort {
        x.check_overrides();
    }
    x.finish()
}

// ---- the expander ---------------------------------------------------------------------------

struct Expander<'r> {
    files: Vec<SourceFile>,
    /// Parsed `use`d files by normalised path.
    parsed: FxHashMap<PathBuf, ast::Block>,
    read: Reader<'r>,
    limits: Limits,
    overrides: Vec<(String, ParamValue, bool)>,

    out: Vec<Located>,
    errors: Vec<Error>,
    abort: bool,

    globals: FxHashMap<String, Binding>,
    /// Scopes of the blocks being expanded, innermost last; a block call starts a fresh stack.
    locals: Vec<FxHashMap<String, Binding>>,
    params: Vec<(String, ParamValue)>,
    /// Declared inputs, with where each was declared (a `set` of one is an error).
    inputs: Vec<(Input, Pos)>,
    resources: FxHashMap<String, Resource>,
    registers: FxHashMap<String, Pos>,
    blocks: FxHashMap<String, Rc<BlockDef>>,

    stage: Option<Arc<str>>,
    include_stack: Vec<PathBuf>,
    /// Active block calls: name and call site (for "called from" notes).
    calls: Vec<(String, Pos)>,
    /// Active loops and calls, outermost first (a runaway is reported at the outermost).
    frames: Vec<Pos>,
    nesting: u32,
    steps: u64,
    values: u64,
    target_set: bool,
    /// Inside the `{ }` of a `waves` image: where `wave` statements go.
    waves: Option<Vec<Wave>>,
    /// How deep `eval` is: 0 between expressions.
    eval_depth: u32,
    /// Nodes that inlining (defs, reductions) has made in the current expression.
    inlined: u64,
    /// The outermost def call or reduction of the current expression, where a too large
    /// expansion is reported.
    inline_root: Pos,
    /// Def calls being inlined, one inside another.
    def_depth: u32,
}

impl<'r> Expander<'r> {
    fn new(job: Job, read: Reader<'r>) -> Expander<'r> {
        Expander {
            files: Vec::new(),
            parsed: FxHashMap::default(),
            read,
            limits: job.limits,
            overrides: job
                .overrides
                .iter()
                .map(|(n, v)| (n.clone(), v.clone(), false))
                .collect(),
            out: Vec::new(),
            errors: Vec::new(),
            abort: false,
            globals: FxHashMap::default(),
            locals: Vec::new(),
            params: Vec::new(),
            inputs: Vec::new(),
            resources: FxHashMap::default(),
            registers: FxHashMap::default(),
            blocks: FxHashMap::default(),
            stage: None,
            include_stack: Vec::new(),
            calls: Vec::new(),
            frames: Vec::new(),
            nesting: 0,
            steps: 0,
            values: 0,
            target_set: false,
            waves: None,
            eval_depth: 0,
            inlined: 0,
            inline_root: Pos::default(),
            def_depth: 0,
        }
    }

    fn add_file(&mut self, path: &Path, text: String) -> u32 {
        self.files.push(SourceFile::new(path, text));
        (self.files.len() - 1) as u32
    }

    /// Lexes and parses a file; on syntax errors records them, stops expansion and gives None.
    fn parse_file(&mut self, file: u32) -> Option<ast::Block> {
        let (toks, mut errs) = lexer::lex(&self.files[file as usize].text, file);
        let (stmts, parse_errs) = parser::parse(&toks);
        errs.extend(parse_errs.into_iter().filter(|e| !e.silent));
        if errs.is_empty() {
            return Some(Rc::new(stmts));
        }
        errs.sort_by_key(|e| e.pos);
        for e in errs {
            self.record(e);
        }
        self.abort = true;
        None
    }

    fn finish(self) -> Result<Outcome, Diagnostics> {
        if self.errors.is_empty() {
            return Ok(Outcome {
                program: Program {
                    instrs: self.out,
                    inputs: self.inputs.into_iter().map(|(i, _)| i).collect(),
                },
                params: self.params,
            });
        }
        Err(Diagnostics(
            self.errors
                .iter()
                .map(|e| Diagnostic::from_error(e, &self.files))
                .collect(),
        ))
    }

    fn emit(&mut self, instr: Instr, pos: Pos) -> Res<()> {
        if self.waves.is_some() {
            return Err(Error::new(pos, "only `wave` statements (and `for`, `if`, `let`, `call`) may appear in a waves body")
                .with_help("move this statement after the image definition"));
        }
        let limit = instruction_limit();
        if self.out.len() >= limit {
            return Err(self.runaway(
                pos,
                format!("the program expands to more than {limit} instructions"),
                "reduce the loop bounds (or the params they depend on)",
            ));
        }
        // Grow geometrically but never past the limit, so a runaway stops at the limit's memory.
        if self.out.len() == self.out.capacity() {
            let extra = self.out.capacity().max(256).min(limit - self.out.len());
            self.out.reserve_exact(extra);
        }
        let span = Span {
            file: self.files[pos.file as usize].name.clone(),
            line: pos.line,
            col: pos.col,
        };
        self.out.push(Located {
            instr,
            span,
            stage: self.stage.clone(),
        });
        Ok(())
    }

    // ---- statements -----------------------------------------------------------------------------

    fn exec_block(&mut self, stmts: &[Stmt], new_scope: bool) {
        if new_scope {
            self.locals.push(FxHashMap::default());
        }
        for s in stmts {
            if self.abort {
                break;
            }
            if let Err(e) = self.exec_stmt(s) {
                self.record(*e);
            }
        }
        if new_scope {
            self.locals.pop();
        }
    }

    fn exec_stmt(&mut self, s: &Stmt) -> Res<()> {
        self.step(s.pos)?;
        match &s.kind {
            StmtKind::Param { name, value } => self.param(name, value),
            StmtKind::Input { name, value } => self.input(name, value),
            StmtKind::Let { name, value } => self.let_value(name, value),
            StmtKind::Set { name, value } => self.set_register(name, value, s.pos),
            StmtKind::Report { name, value } => self.report_value(name, value, s.pos),
            StmtKind::Define { kind, name, args } => self.define(*kind, name, args, s.pos),
            StmtKind::Command { keyword, args } => self.command(keyword, args, s.pos),
            StmtKind::For {
                var,
                iter,
                iter_pos,
                body,
            } => self.for_loop(var, iter, *iter_pos, body, s.pos),
            StmtKind::If { arms, otherwise } => self.if_chain(arms, otherwise, s.pos),
            StmtKind::Stage { label, body } => self.stage_block(label, body, s.pos),
            StmtKind::When { cond, body } => self.when(cond, body, s.pos),
            StmtKind::Def {
                name,
                params,
                body,
                end,
            } => self.def(name, params, body, *end),
            StmtKind::BlockDef { name, params, body } => self.block_def(name, params, body),
            StmtKind::Call { name, args } => self.call(name, args, s.pos),
            StmtKind::Use { path } => self.include(path, s.pos),
            StmtKind::Assert { cond, message } => self.assertion(cond, message),
        }
    }

    // ---- commands ---------------------------------------------------------------------------

    /// A statement that is a keyword and its arguments: all of them are dispatched here, each to
    /// the reader of its family, in [`state`] (pipeline state), [`framebuffer`] (drawing,
    /// reading, clearing, saving) and [`images`] (`wave`).
    fn command(&mut self, keyword: &Name, args: &[Arg], at: Pos) -> Res<()> {
        let what: &'static str = names::STATEMENTS
            .iter()
            .find(|s| **s == keyword.text)
            .copied()
            .unwrap_or("command");
        let mut a = Args::new(args, at, what);
        let a = &mut a;
        match what {
            "enable" | "disable" => self.enable_caps(a, what, at),
            "color_table" => self.color_table(a, at),
            "convolution_filter" => self.convolution_filter(a, at),
            "pixel_transfer" => self.pixel_transfer(a, at),
            "pixel_map" => self.pixel_map(a, at),
            "convolution_parameter" => self.convolution_parameter(a, at),
            "convolution_border" => self.convolution_border(a, at),
            "color_matrix" => self.color_matrix(a, at),
            "histogram" => self.histogram_params(a, at),
            "minmax" => self.minmax_params(a, at),
            "reset_histogram" | "reset_minmax" => self.reset_sink(a, what, at),
            "pixel_texture" => self.pixel_texture(a, at),
            "blend_func" => self.blend_func(a, at),
            "blend_equation" => self.blend_equation(a, at),
            "blend_color" => self.blend_color(a, at),
            "color_mask" => self.color_mask(a, at),
            "target" => self.target(a, at),
            "raster_pos" => self.raster_pos(a, at),
            "draw" => self.draw_pixels(a, at),
            "copy" => self.copy_pixels(a, at),
            "read" => self.read_pixels(a, at),
            "report_histogram" | "report_minmax" => self.report_sink(a, what, at),
            "read_texture" => self.read_texture(a, at),
            "clear" | "clear_accum" => self.clear(a, what, at),
            "accum" => self.accum(a, at),
            "save" => self.save(a, at),
            "wave" => self.wave(a, at),
            _ => Err(Error::new(
                keyword.pos,
                format!("`{}` cannot be used here", keyword.text),
            )
            .with_help("see docs/language.md")),
        }
    }
}
