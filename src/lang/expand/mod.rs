//! Expansion: walks the syntax tree in program order, unrolling loops, resolving `if`s,
//! inlining blocks and splicing `use`d files, folding every compile-time value, checking
//! names, kinds, arities and sizes, and emitting the VM's instruction list.

mod args;
mod defs;
mod eval;
mod framebuffer;
mod functions;
mod images;
mod resources;
mod scope;
mod state;

use super::ast::{self, Arg, Iter, Name, Stmt, StmtKind};
use super::diag::{Diagnostic, Diagnostics, Error, Pos, Res, SourceFile, WithHelp, quote};
use super::names::{self, did_you_mean, list_words};
use super::value::{BindKind, Binding, Item, MAX_LIST_DEPTH, Val};
use super::{
    MAX_CALL_DEPTH, MAX_INCLUDE_DEPTH, MAX_LOOP_ITERATIONS, MAX_STEPS, MAX_VALUES, ParamValue,
    instruction_limit,
};
use super::{lexer, parser};
use crate::precision::Limits;
use crate::vm::instr::*;
use args::{Args, describe_arg, one4, zero4};
use eval::is_whole;
use resources::{ResKind, Resource};
use rustc_hash::FxHashMap;
use scope::{BodyKind, COORD_HOMES, Ctx, Resolved, Scope};
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

/// Expansion stops after this many errors.
const MAX_ERRORS: usize = 30;
/// Deepest nesting of blocks, loops, calls and includes together while expanding.
const MAX_DYNAMIC_NESTING: u32 = 1000;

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

// ---- bookkeeping types ----------------------------------------------------------------------

struct BlockDef {
    params: Vec<Name>,
    body: ast::Block,
    pos: Pos,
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

/// Removes `.` and `a/..` from a path without touching the file system (files may be virtual).
fn normalize(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir
                if matches!(out.components().next_back(), Some(Component::Normal(_))) =>
            {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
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

    fn record(&mut self, mut e: Error) {
        if e.silent
            || self
                .errors
                .iter()
                .any(|old| old.pos == e.pos && old.msg == e.msg)
        {
            return;
        }
        if let Some((name, at)) = self.calls.last() {
            let note = format!("in block `{name}` called at {}", self.place(*at));
            e.help = Some(match e.help.take() {
                Some(h) => format!("{h} ({note})"),
                None => note,
            });
        }
        self.errors.push(e);
        if self.errors.len() >= MAX_ERRORS {
            self.abort = true;
        }
    }

    /// `file:line:col` for messages.
    fn place(&self, p: Pos) -> String {
        let file = self.files.get(p.file as usize).map_or("?", |f| &*f.name);
        format!("{file}:{}:{}", p.line, p.col)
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

    fn check_overrides(&mut self) {
        let declared: Vec<&str> = self.params.iter().map(|p| p.0.as_str()).collect();
        let mut errs = Vec::new();
        for (name, _, used) in &self.overrides {
            if *used {
                continue;
            }
            let help = if declared.is_empty() {
                "the program declares no params".to_string()
            } else {
                let mut h = format!(
                    "the declared params are {}",
                    list_words(declared.iter().copied())
                );
                if let Some(s) = names::suggest(name, declared.iter().copied()) {
                    h = format!("did you mean `{s}`? {h}");
                }
                h
            };
            errs.push(
                Error::in_override(name, format!("the program has no param or input `{name}`"))
                    .with_help(help),
            );
        }
        // Command-line mistakes come first: they are the likeliest cause of anything else.
        for (k, e) in errs.into_iter().enumerate() {
            self.errors.insert(k, *e);
        }
    }

    fn runaway(&mut self, at: Pos, msg: String, help: &str) -> Box<Error> {
        self.abort = true;
        let at = self.frames.first().copied().unwrap_or(at);
        Error::new(at, format!("runaway loop: {msg}")).with_help(help.to_string())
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

    /// Accounts for `n` table/kernel/texture/wave values before they are built.
    fn spend(&mut self, n: u64, pos: Pos) -> Res<()> {
        self.values = self.values.saturating_add(n);
        if self.values > MAX_VALUES {
            return Err(self.runaway(
                pos,
                format!("the program's tables, kernels and textures hold more than {MAX_VALUES} values in total"),
                "define large resources once, outside loops",
            ));
        }
        Ok(())
    }

    // ---- scopes -------------------------------------------------------------------------------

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

    /// Runs a nested block in its own scope, guarding the nesting depth.
    fn nested(&mut self, body: &[Stmt], at: Pos) -> Res<()> {
        self.enter(at)?;
        self.exec_block(body, true);
        self.nesting -= 1;
        Ok(())
    }

    fn enter(&mut self, at: Pos) -> Res<()> {
        if self.nesting >= MAX_DYNAMIC_NESTING {
            self.abort = true;
            return Err(Error::new(
                at,
                format!(
                    "blocks, loops, calls and includes nested more than {MAX_DYNAMIC_NESTING} deep"
                ),
            )
            .with_help("flatten the program's structure"));
        }
        self.nesting += 1;
        Ok(())
    }

    fn step(&mut self, at: Pos) -> Res<()> {
        self.steps += 1;
        if self.steps > MAX_STEPS {
            return Err(self.runaway(
                at,
                format!("expansion takes more than {MAX_STEPS} steps"),
                "reduce the loop bounds or the depth of recursive block calls",
            ));
        }
        Ok(())
    }

    fn exec_stmt(&mut self, s: &Stmt) -> Res<()> {
        self.step(s.pos)?;
        match &s.kind {
            StmtKind::Param { name, value } => self.param(name, value),
            StmtKind::Input { name, value } => self.input(name, value),
            StmtKind::Let { name, value } => {
                let v = self.eval(value, Ctx::default())?;
                if let Val::Dyn(_) = v {
                    return Err(Error::new(value.pos, format!("`let {}` needs a value known at compile time, but this is only known when the program runs", name.text))
                        .with_help(format!("use `set {} = …` to keep a run-time value in a register", name.text)));
                }
                self.bind(name, v, BindKind::Let)
            }
            StmtKind::Set { name, value } => {
                let v = self
                    .eval(value, Ctx::default())
                    .and_then(|v| self.numeric(&v, value.pos, "a register"));
                let value = match v {
                    Ok(v) => v,
                    Err(e) => {
                        // The register is declared all the same, so that its value's error is
                        // reported once, not again as an unknown name at every later use.
                        if let Ok(reg) = self.target_name(name, "a register")
                            && !self.resources.contains_key(&reg)
                        {
                            self.registers.entry(reg).or_insert(name.pos);
                        }
                        return Err(e);
                    }
                };
                let reg = self.target_name(name, "a register")?;
                if let Some((_, at)) = self.inputs.iter().find(|(i, _)| i.name == reg) {
                    return Err(Error::new(
                        name.pos,
                        format!(
                            "`{reg}` is a run-time input (declared at {}); the host sets it, a program cannot",
                            self.place(*at)
                        ),
                    )
                    .with_help("keep a derived value in a register of its own: `set other = …`"));
                }
                if COORD_HOMES.iter().any(|(c, _)| *c == reg) {
                    return Err(Error::new(
                        name.pos,
                        format!("a register cannot be called `{reg}`: that is a body coordinate"),
                    )
                    .with_help("choose another name"));
                }
                if let Some(r) = self.resources.get(&reg) {
                    return Err(Error::new(
                        name.pos,
                        format!(
                            "`{reg}` is already {} (defined at {})",
                            r.kind.noun(),
                            self.place(r.pos)
                        ),
                    )
                    .with_help(
                        "registers and resources share one namespace; choose another name",
                    ));
                }
                self.registers.entry(reg.clone()).or_insert(name.pos);
                self.emit(Instr::Let { name: reg, value }, s.pos)
            }
            StmtKind::Report { name, value } => {
                let v = self.eval(value, Ctx::default())?;
                let value = self.numeric(&v, value.pos, "a report")?;
                let label = match self.lookup(&name.text) {
                    Some(Binding {
                        val: Val::Name(n), ..
                    }) => n.to_string(),
                    _ => name.text.clone(),
                };
                self.emit(Instr::Report { name: label, value }, s.pos)
            }
            StmtKind::Define { kind, name, args } => self.define(*kind, name, args, s.pos),
            StmtKind::Command { keyword, args } => self.command(keyword, args, s.pos),
            StmtKind::For {
                var,
                iter,
                iter_pos,
                body,
            } => self.for_loop(var, iter, *iter_pos, body, s.pos),
            StmtKind::If { arms, otherwise } => {
                for (cond, body) in arms {
                    if self.condition(cond, "if")? {
                        return self.nested(body, s.pos);
                    }
                }
                match otherwise {
                    Some(body) => self.nested(body, s.pos),
                    None => Ok(()),
                }
            }
            StmtKind::Stage { label, body } => {
                let saved = self.stage.replace(Arc::from(label.as_str()));
                let r = self.nested(body, s.pos);
                self.stage = saved;
                r
            }
            StmtKind::When { cond, body } => self.when(cond, body, s.pos),
            StmtKind::Def {
                name,
                params,
                body,
                end,
            } => self.def(name, params, body, *end),
            StmtKind::BlockDef { name, params, body } => {
                if let Some(old) = self.blocks.get(&name.text) {
                    return Err(Error::new(
                        name.pos,
                        format!(
                            "block `{}` is already defined (at {})",
                            name.text,
                            self.place(old.pos)
                        ),
                    )
                    .with_help(
                        "rename one of them (a file `use`d twice defines its blocks twice)",
                    ));
                }
                for (k, p) in params.iter().enumerate() {
                    self.check_new_name(p, "a block parameter")?;
                    if params[..k].iter().any(|q| q.text == p.text) {
                        return Err(Error::new(
                            p.pos,
                            format!("block parameter `{}` is listed twice", p.text),
                        )
                        .with_help("give each parameter its own name"));
                    }
                }
                self.blocks.insert(
                    name.text.clone(),
                    Rc::new(BlockDef {
                        params: params.clone(),
                        body: body.clone(),
                        pos: name.pos,
                    }),
                );
                Ok(())
            }
            StmtKind::Call { name, args } => self.call(name, args, s.pos),
            StmtKind::Use { path } => self.include(path, s.pos),
            StmtKind::Assert { cond, message } => {
                if self.condition(cond, "assert")? {
                    return Ok(());
                }
                let msg = message.clone().unwrap_or_else(|| "assertion failed".into());
                Err(Error::new(cond.pos, msg)
                    .with_help("this `assert` is false for the current params"))
            }
        }
    }

    fn param(&mut self, name: &Name, value: &ast::Expr) -> Res<()> {
        let default = self.eval(value, Ctx::default())?;
        let pv = to_param_value(&default, value.pos)?;
        let mut val = default;
        let mut mismatch = None;
        if let Some(ov) = self.overrides.iter_mut().find(|o| o.0 == name.text) {
            ov.2 = true;
            let kind = |p: &ParamValue| {
                if matches!(p, ParamValue::Num(_)) {
                    "a number"
                } else {
                    "a list"
                }
            };
            if kind(&pv) == kind(&ov.1) {
                val = from_param_value(&ov.1, name.pos, 0).map_err(|mut e| {
                    e.pos.file = super::diag::COMMAND_LINE;
                    e.command_line = Some(name.text.clone());
                    e
                })?;
            } else {
                mismatch = Some(
                    Error::in_override(
                        &name.text,
                        format!(
                            "it gives {}, but the param is {} (default `{}`, line {})",
                            kind(&ov.1),
                            kind(&pv),
                            quote(&pv.to_string()),
                            name.pos.line
                        ),
                    )
                    .with_help(format!("pass {} like the default", kind(&pv))),
                );
            }
        }
        self.bind(name, val, BindKind::Param)?;
        self.params.push((name.text.clone(), pv));
        mismatch.map_or(Ok(()), Err)
    }

    /// `input name = default`: a register the host sets before each run (`run --frames` sets
    /// `t`), so that one compiled program serves every frame of an animation. The default
    /// is a compile-time number; `--set name=…` overrides it like a param's.
    fn input(&mut self, name: &Name, value: &ast::Expr) -> Res<()> {
        self.check_new_name(name, "an input")?;
        let taken = self
            .lookup(&name.text)
            .map(|b| (b.kind.noun().to_string(), b.pos))
            .or_else(|| {
                self.registers
                    .get(&name.text)
                    .map(|p| ("a run-time register".to_string(), *p))
            })
            .or_else(|| {
                self.resources
                    .get(&name.text)
                    .map(|r| (r.kind.noun().to_string(), r.pos))
            });
        if let Some((noun, at)) = taken {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already {noun} (defined at {})",
                    name.text,
                    self.place(at)
                ),
            )
            .with_help("choose another name for the input"));
        }
        let v = self.eval(value, Ctx::default())?;
        let Val::Num(default) = v else {
            return Err(Error::new(
                value.pos,
                format!(
                    "an input is one number known at compile time; this is {}",
                    v.describe()
                ),
            )
            .with_help(format!("write `input {} = 0` (a number)", name.text)));
        };
        let mut start = default;
        let mut mismatch = None;
        if let Some(ov) = self.overrides.iter_mut().find(|o| o.0 == name.text) {
            ov.2 = true;
            match ov.1 {
                ParamValue::Num(x) => start = x,
                _ => {
                    // The input is still declared (at its default), so its uses add no errors.
                    mismatch = Some(
                        Error::in_override(
                            &name.text,
                            "it gives a list, but the input is a number",
                        )
                        .with_help(format!(
                            "`input {}` is declared at line {}",
                            name.text, name.pos.line
                        )),
                    );
                }
            }
        }
        self.registers.insert(name.text.clone(), name.pos);
        self.params
            .push((name.text.clone(), ParamValue::Num(default)));
        self.inputs.push((
            Input {
                name: name.text.clone(),
                default: start,
            },
            name.pos,
        ));
        mismatch.map_or(Ok(()), Err)
    }

    fn for_loop(
        &mut self,
        var: &Name,
        iter: &Iter,
        iter_pos: Pos,
        body: &ast::Block,
        at: Pos,
    ) -> Res<()> {
        let values = self.iter_values(iter, iter_pos, Ctx::default(), true)?;
        self.enter(at)?;
        self.frames.push(at);
        let mut result = Ok(());
        for v in values {
            if self.abort {
                break;
            }
            if let Err(e) = self.step(at) {
                result = Err(e);
                break;
            }
            self.locals.push(FxHashMap::default());
            match self.bind(var, v, BindKind::LoopVar) {
                Ok(()) => self.exec_block(body, false),
                Err(e) => {
                    result = Err(e);
                    self.locals.pop();
                    break;
                }
            }
            self.locals.pop();
        }
        self.frames.pop();
        self.nesting -= 1;
        result
    }

    /// The values a `for` loop (`is_loop`) or a reduction iterates over: a range's numbers or a
    /// list's items, at most `MAX_LOOP_ITERATIONS`.
    fn iter_values(&mut self, iter: &Iter, iter_pos: Pos, cx: Ctx, is_loop: bool) -> Res<Vec<Val>> {
        let (what, example) = if is_loop {
            (
                "`for`",
                "write `for k in 0..n { … }` or `for w in waves { … }`",
            )
        } else {
            (
                "a reduction",
                "write `sum(k in 0..n: …)` or `sum(w in waves: …)`",
            )
        };
        let too_many = |s: &mut Self, n: i128| {
            if is_loop {
                s.abort = true;
                Error::new(
                    iter_pos,
                    format!(
                        "runaway loop: {n} iterations, more than the limit of {MAX_LOOP_ITERATIONS}"
                    ),
                )
                .with_help("a loop may run at most 100000 times; reduce its bounds")
            } else {
                Error::new(
                    iter_pos,
                    format!(
                        "a reduction over {n} items, more than the limit of {MAX_LOOP_ITERATIONS}"
                    ),
                )
                .with_help("a reduction, like a loop, takes at most 100000 items; reduce the range")
            }
        };
        match iter {
            Iter::Range {
                lo,
                hi,
                inclusive,
                step,
            } => {
                let bound = if is_loop {
                    "a loop bound"
                } else {
                    "a range bound"
                };
                let a = i128::from(self.const_int(lo, bound, cx)?);
                let b = i128::from(self.const_int(hi, bound, cx)?);
                let s = match step {
                    Some(e) => {
                        let what = if is_loop {
                            "a loop step"
                        } else {
                            "a range step"
                        };
                        i128::from(self.const_int(e, what, cx)?)
                    }
                    None => 1,
                };
                if s == 0 {
                    let pos = step.as_ref().map_or(iter_pos, |e| e.pos);
                    let what = if is_loop {
                        "a loop step"
                    } else {
                        "a range step"
                    };
                    return Err(Error::new(pos, format!("{what} cannot be 0")).with_help(
                        "use a positive step to count up, a negative one to count down",
                    ));
                }
                // The last value the range may take, then how many steps reach it.
                let last = if *inclusive { b } else { b - s.signum() };
                let n = if (last - a) * s.signum() < 0 {
                    0
                } else {
                    (last - a) / s + 1
                };
                if n > i128::from(MAX_LOOP_ITERATIONS) {
                    return Err(too_many(self, n));
                }
                Ok((0..n).map(|k| Val::Num((a + k * s) as f64)).collect())
            }
            Iter::List(e) => match self.eval(e, cx.names())? {
                Val::List(l) => {
                    if l.items.len() as u64 > MAX_LOOP_ITERATIONS {
                        return Err(too_many(self, l.items.len() as i128));
                    }
                    Ok(l.items.iter().map(|it| it.val.clone()).collect())
                }
                other => Err(Error::new(
                    e.pos,
                    format!(
                        "{what} needs a range `a..b` or a list, found {}",
                        other.describe()
                    ),
                )
                .with_help(example)),
            },
        }
    }

    /// `when COND { … }`: a run-time condition becomes `SkipUnless` over the instructions the
    /// block expands to; a compile-time one chooses like `if`.
    fn when(&mut self, cond: &ast::Expr, body: &ast::Block, at: Pos) -> Res<()> {
        match self.eval(cond, Ctx::default())? {
            Val::Num(v) if v != 0.0 => self.nested(body, at),
            Val::Num(_) => Ok(()),
            Val::Dyn(d) => {
                let cond = d.expr.clone();
                self.emit(Instr::SkipUnless { cond, count: 0 }, at)?;
                let start = self.out.len();
                let r = self.nested(body, at);
                let count = self.out.len() - start;
                if let Some(Located {
                    instr: Instr::SkipUnless { count: c, .. },
                    ..
                }) = self.out.get_mut(start - 1)
                {
                    *c = count;
                }
                r
            }
            other => Err(Error::new(
                cond.pos,
                format!(
                    "the condition of `when` must be a number, found {}",
                    other.describe()
                ),
            )
            .with_help("a condition is a number (0 is false), e.g. `when lo < 0.5 { … }`")),
        }
    }

    fn condition(&mut self, cond: &ast::Expr, what: &str) -> Res<bool> {
        match self.eval(cond, Ctx::default())? {
            Val::Num(v) => Ok(v != 0.0),
            Val::Dyn(_) => Err(Error::new(cond.pos, format!("the condition of `{what}` must be known at compile time, but it depends on a run-time value"))
                .with_help(if what == "if" {
                    "an `if` chooses statements while the program is expanded; for a run-time choice write `when COND { … }` (statements) or select(cond, a, b) (a value)"
                } else {
                    "`assert` checks params and constants while the program is expanded; it cannot test run-time values"
                })),
            other => Err(Error::new(cond.pos, format!("the condition of `{what}` must be a number, found {}", other.describe()))
                .with_help("a condition is a number (0 is false) such as `n > 2 and fresnel`")),
        }
    }

    fn call(&mut self, name: &Name, args: &[ast::Expr], at: Pos) -> Res<()> {
        let Some(def) = self.blocks.get(&name.text).cloned() else {
            let help = did_you_mean(&name.text, self.blocks.keys().map(String::as_str))
                .unwrap_or_else(|| "define it with `block NAME(…) { … }` before calling it".into());
            return Err(
                Error::new(name.pos, format!("unknown block `{}`", name.text)).with_help(help),
            );
        };
        if args.len() != def.params.len() {
            let list: Vec<&str> = def.params.iter().map(|p| p.text.as_str()).collect();
            return Err(Error::new(
                name.pos,
                format!(
                    "block `{}` takes {} argument{} ({}), got {}",
                    name.text,
                    list.len(),
                    if list.len() == 1 { "" } else { "s" },
                    list.join(", "),
                    args.len()
                ),
            )
            .with_help(format!("defined at {}", self.place(def.pos))));
        }
        if self.calls.len() >= MAX_CALL_DEPTH {
            return Err(Error::new(
                at,
                format!("block calls nested more than {MAX_CALL_DEPTH} deep"),
            )
            .with_help("a block that calls itself needs an `if` that ends the recursion"));
        }
        let mut scope = FxHashMap::default();
        for (p, a) in def.params.iter().zip(args) {
            let val = self.eval(a, Ctx::default().names())?;
            scope.insert(
                p.text.clone(),
                Binding {
                    val,
                    pos: p.pos,
                    kind: BindKind::BlockParam,
                },
            );
        }
        self.enter(at)?;
        let saved = std::mem::replace(&mut self.locals, vec![scope]);
        self.calls.push((name.text.clone(), at));
        self.frames.push(at);
        self.exec_block(&def.body, false);
        self.frames.pop();
        self.calls.pop();
        self.locals = saved;
        self.nesting -= 1;
        Ok(())
    }

    fn include(&mut self, path: &str, at: Pos) -> Res<()> {
        if self.include_stack.len() > MAX_INCLUDE_DEPTH {
            return Err(Error::new(
                at,
                format!("`use` nested more than {MAX_INCLUDE_DEPTH} files deep"),
            )
            .with_help("flatten the chain of included files"));
        }
        let including = &self.files[at.file as usize];
        let written = Path::new(path);
        let resolved = normalize(
            &including
                .path
                .parent()
                .unwrap_or(Path::new(""))
                .join(written),
        );
        if let Some(k) = self.include_stack.iter().position(|p| *p == resolved) {
            let chain: Vec<String> = self.include_stack[k..]
                .iter()
                .chain([&resolved])
                .map(|p| p.display().to_string())
                .collect();
            return Err(
                Error::new(at, format!("include cycle: {}", chain.join(" → ")))
                    .with_help("a file cannot `use` itself, directly or through other files"),
            );
        }
        let stmts = match self.parsed.get(&resolved) {
            Some(stmts) => stmts.clone(),
            None => {
                let text = (self.read)(&resolved).map_err(|e| {
                    Error::new(at, format!("cannot read `{}`: {e}", resolved.display()))
                        .with_help("`use` paths are relative to the file that contains the `use`")
                })?;
                let file = self.add_file(&resolved, text);
                let Some(stmts) = self.parse_file(file) else {
                    return Ok(());
                };
                self.parsed.insert(resolved.clone(), stmts.clone());
                stmts
            }
        };
        self.enter(at)?;
        self.include_stack.push(resolved);
        self.exec_block(&stmts, false);
        self.include_stack.pop();
        self.nesting -= 1;
        Ok(())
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

fn article(noun: &str) -> String {
    if noun.starts_with(['a', 'e', 'i', 'o', 'u']) {
        format!("an {noun}")
    } else {
        format!("a {noun}")
    }
}

pub(crate) fn to_param_value(v: &Val, pos: Pos) -> Res<ParamValue> {
    match v {
        Val::Num(x) => Ok(ParamValue::Num(*x)),
        Val::List(l) => l
            .items
            .iter()
            .map(|it| to_param_value(&it.val, it.pos))
            .collect::<Res<Vec<_>>>()
            .map(ParamValue::List),
        Val::Name(n) => Err(Error::new(
            pos,
            format!("a param is a number or a list of numbers; `{n}` is not a number"),
        )
        .with_help("params hold numbers; images and tables are defined with their own statements")),
        Val::Dyn(_) => Err(Error::new(pos, "a param must be known at compile time")
            .with_help("params cannot read run-time values such as registers or queries")),
        Val::Def(_) => Err(
            Error::new(pos, "a param is a number or a list of numbers, not a def")
                .with_help("call the def to get its value"),
        ),
    }
}

fn from_param_value(p: &ParamValue, pos: Pos, depth: u32) -> Res<Val> {
    match p {
        ParamValue::Num(x) if x.is_finite() => Ok(Val::Num(*x)),
        ParamValue::Num(x) => Err(
            Error::new(pos, format!("the value {x} is not a finite number"))
                .with_help("pass a finite number"),
        ),
        ParamValue::List(items) => {
            if depth >= MAX_LIST_DEPTH {
                return Err(Error::new(
                    pos,
                    format!("the list is nested more than {MAX_LIST_DEPTH} deep"),
                )
                .with_help("flatten the list"));
            }
            let items = items
                .iter()
                .map(|q| {
                    Ok(Item {
                        val: from_param_value(q, pos, depth + 1)?,
                        pos,
                    })
                })
                .collect::<Res<Vec<_>>>()?;
            Val::list(items, pos)
        }
    }
}
