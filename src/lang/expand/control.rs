//! Statements that hold other statements, all expanded away at compile time except `when`:
//! `for` loops (and the iteration they share with reductions), `if`, `when`, `stage`, blocks
//! (`block` and `call`) and `use`d files; and `assert`, which shares `if`'s compile-time
//! condition. The bodies of `for`, `if`, `when` and `stage` run in scopes of their own, a called
//! block in a fresh stack of scopes, a `use`d file in the scope of its `use`; all of them count
//! against the nesting limit.

use super::Expander;
use super::scope::Ctx;
use crate::lang::ast::{self, Iter, Name, Stmt};
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::names::did_you_mean;
use crate::lang::value::{BindKind, Binding, Val};
use crate::lang::{MAX_CALL_DEPTH, MAX_INCLUDE_DEPTH, MAX_LOOP_ITERATIONS};
use crate::vm::instr::*;
use rustc_hash::FxHashMap;
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

pub(super) struct BlockDef {
    params: Vec<Name>,
    body: ast::Block,
    pos: Pos,
}

impl<'r> Expander<'r> {
    /// Runs a nested block in its own scope, guarding the nesting depth.
    pub(super) fn nested(&mut self, body: &[Stmt], at: Pos) -> Res<()> {
        self.enter(at)?;
        self.exec_block(body, true);
        self.nesting -= 1;
        Ok(())
    }

    pub(super) fn for_loop(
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
    pub(super) fn iter_values(
        &mut self,
        iter: &Iter,
        iter_pos: Pos,
        cx: Ctx,
        is_loop: bool,
    ) -> Res<Vec<Val>> {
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

    /// `if COND { … } else if COND { … } … else { … }`: expands the first arm whose condition,
    /// known at compile time, holds.
    pub(super) fn if_chain(
        &mut self,
        arms: &[(ast::Expr, ast::Block)],
        otherwise: &Option<ast::Block>,
        at: Pos,
    ) -> Res<()> {
        for (cond, body) in arms {
            if self.condition(cond, "if")? {
                return self.nested(body, at);
            }
        }
        match otherwise {
            Some(body) => self.nested(body, at),
            None => Ok(()),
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

    /// `when COND { … }`: a run-time condition becomes `SkipUnless` over the instructions the
    /// block expands to; a compile-time one chooses like `if`.
    pub(super) fn when(&mut self, cond: &ast::Expr, body: &ast::Block, at: Pos) -> Res<()> {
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

    /// `stage "LABEL" { … }`: the instructions inside carry the label (`Located.stage`).
    pub(super) fn stage_block(&mut self, label: &str, body: &ast::Block, at: Pos) -> Res<()> {
        let saved = self.stage.replace(Arc::from(label));
        let r = self.nested(body, at);
        self.stage = saved;
        r
    }

    /// `block NAME(P1, P2, …) { … }`: records the block for later `call`s.
    pub(super) fn block_def(&mut self, name: &Name, params: &[Name], body: &ast::Block) -> Res<()> {
        if let Some(old) = self.blocks.get(&name.text) {
            return Err(Error::new(
                name.pos,
                format!(
                    "block `{}` is already defined (at {})",
                    name.text,
                    self.place(old.pos)
                ),
            )
            .with_help("rename one of them (a file `use`d twice defines its blocks twice)"));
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
                params: params.to_vec(),
                body: body.clone(),
                pos: name.pos,
            }),
        );
        Ok(())
    }

    pub(super) fn call(&mut self, name: &Name, args: &[ast::Expr], at: Pos) -> Res<()> {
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

    pub(super) fn include(&mut self, path: &str, at: Pos) -> Res<()> {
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

    /// `assert CONDITION ["message"]`: an error where the condition, known at compile time, is
    /// false.
    pub(super) fn assertion(&mut self, cond: &ast::Expr, message: &Option<String>) -> Res<()> {
        if self.condition(cond, "assert")? {
            return Ok(());
        }
        let msg = message.clone().unwrap_or_else(|| "assertion failed".into());
        Err(Error::new(cond.pos, msg).with_help("this `assert` is false for the current params"))
    }
}

/// Removes `.` and `a/..` from a path without touching the file system (files may be virtual).
pub(super) fn normalize(p: &Path) -> PathBuf {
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
