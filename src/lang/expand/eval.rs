//! Evaluating expressions. What is known at compile time is folded, with the VM's own evaluator
//! so that folding means exactly what running would; the rest becomes a run-time tree. Here are
//! the walk over an expression (operators, indexing, lists), reductions (`sum`, `min`, `max` over
//! a range or list), and the checks that a value is a number, a whole number or known at
//! compile time. Calls are in [`super::functions`] and [`super::defs`].

use super::Expander;
use super::scope::{Ctx, Scope};
use crate::lang::MAX_EXPANDED_NODES;
use crate::lang::ast::{self, ExprKind, Iter, Reduction};
use crate::lang::diag::{Error, Pos, Res, WithHelp, num};
use crate::lang::value::{Item, Val};
use crate::vm::expr::{BinOp, Expr, Func, NoEnv};
use crate::vm::print::print_expr;
use std::rc::Rc;

impl<'r> Expander<'r> {
    /// Evaluates one expression: a number, list or name at compile time, or a run-time tree.
    /// Counts the nodes inlining makes, so that no expression expands without bound.
    pub(super) fn eval(&mut self, e: &ast::Expr, cx: Ctx) -> Res<Val> {
        if self.eval_depth == 0 {
            self.inlined = 0;
        }
        if cx.inlined {
            self.inlined += 1;
            if self.inlined > MAX_EXPANDED_NODES {
                return Err(Error::new(
                    self.inline_root,
                    format!("expression too large: its defs and reductions expand to more than {MAX_EXPANDED_NODES} nodes"),
                )
                .with_help("every use of a def parameter repeats its argument, so nested defs can double in size at each level; compute shared parts once with `let`, or reduce over fewer items"));
            }
        }
        self.eval_depth += 1;
        let r = self.eval_node(e, cx);
        self.eval_depth -= 1;
        r
    }

    fn eval_node(&mut self, e: &ast::Expr, cx: Ctx) -> Res<Val> {
        match &e.kind {
            ExprKind::Num(v) => Ok(Val::Num(*v)),
            ExprKind::Ident(name) => self.ident(name, e.pos, cx),
            ExprKind::Neg(x) => {
                let v = self.eval(x, cx.strict())?;
                match v {
                    Val::Num(n) => Ok(Val::Num(-n)),
                    Val::Dyn(ref d) => {
                        Val::dyn_expr(Expr::Neg(Box::new(d.expr.clone())), &[v.size()], e.pos)
                    }
                    other => Err(self.not_a_number(&other, x.pos, "`-`")),
                }
            }
            ExprKind::Not(x) => {
                let v = self.eval(x, cx.strict())?;
                match v {
                    Val::Num(n) => Ok(Val::Num(if n == 0.0 { 1.0 } else { 0.0 })),
                    Val::Dyn(ref d) => Val::dyn_expr(
                        Expr::Bin(
                            BinOp::Eq,
                            Box::new(d.expr.clone()),
                            Box::new(Expr::Lit(0.0)),
                        ),
                        &[v.size(), (1, 1)],
                        e.pos,
                    ),
                    other => Err(self.not_a_number(&other, x.pos, "`not`")),
                }
            }
            ExprKind::Bin(op, l, r) => {
                let lv = self.eval(l, cx.strict())?;
                // A compile-time left side decides `and`/`or` alone, so `len(w) > 0 and w[0] > 1`
                // is safe on an empty list.
                if let Val::Num(x) = lv {
                    match op {
                        BinOp::And if x == 0.0 => return Ok(Val::Num(0.0)),
                        BinOp::Or if x != 0.0 => return Ok(Val::Num(1.0)),
                        _ => {}
                    }
                }
                let rv = self.eval(r, cx.strict())?;
                let le = self.numeric(&lv, l.pos, "an operand")?;
                let re = self.numeric(&rv, r.pos, "an operand")?;
                let node = Expr::Bin(*op, Box::new(le), Box::new(re));
                if matches!((&lv, &rv), (Val::Num(_), Val::Num(_))) {
                    return self.fold(node, e.pos);
                }
                Val::dyn_expr(node, &[lv.size(), rv.size()], e.pos)
            }
            ExprKind::Call { name, args } => self.call_fn(name, args, e.pos, cx),
            ExprKind::Index(base, index) => {
                let b = self.eval(base, cx)?;
                let i = self.eval(index, cx.strict())?;
                let Val::List(l) = &b else {
                    return Err(Error::new(
                        base.pos,
                        format!("only lists can be indexed; this is {}", b.describe()),
                    )
                    .with_help("index a list param or `let`: `waves[0]`"));
                };
                let k = match i {
                    Val::Num(v) if is_whole(v) => v,
                    Val::Dyn(_) => {
                        return Err(Error::new(
                            index.pos,
                            "a list index must be known at compile time",
                        )
                        .with_help("lists exist only while the program is expanded"));
                    }
                    other => {
                        return Err(Error::new(
                            index.pos,
                            format!(
                                "a list index must be a whole number, found {}",
                                other.describe()
                            ),
                        )
                        .with_help("indices are 0, 1, 2, …"));
                    }
                };
                let len = l.items.len();
                if k < 0.0 || k >= len as f64 {
                    return Err(Error::new(
                        index.pos,
                        format!(
                            "index {k} is out of range: the list has {len} item{}",
                            if len == 1 { "" } else { "s" }
                        ),
                    )
                    .with_help(if len == 0 {
                        "the list is empty".to_string()
                    } else {
                        format!("indices go from 0 to {}", len - 1)
                    }));
                }
                Ok(l.items[k as usize].val.clone())
            }
            ExprKind::List { rows, commas } => {
                let item_cx = cx.names();
                let mut items = Vec::new();
                if !commas {
                    for x in rows.iter().flatten() {
                        items.push(Item {
                            val: self.eval(x, item_cx)?,
                            pos: x.pos,
                        });
                    }
                } else {
                    for row in rows {
                        let pos = row[0].pos;
                        if row.len() == 1 {
                            items.push(Item {
                                val: self.eval(&row[0], item_cx)?,
                                pos,
                            });
                        } else {
                            let mut sub = Vec::with_capacity(row.len());
                            for x in row {
                                sub.push(Item {
                                    val: self.eval(x, item_cx)?,
                                    pos: x.pos,
                                });
                            }
                            items.push(Item {
                                val: Val::list(sub, pos)?,
                                pos,
                            });
                        }
                    }
                }
                Val::list(items, e.pos)
            }
            ExprKind::Reduce(r) => self.reduce(r, e.pos, cx),
        }
    }

    /// `sum(var in iter: body)`, `min(…)`, `max(…)`: the body once per item, bound to `var`,
    /// combined left to right (`((t0 + t1) + t2) …`, `max(max(t0, t1), t2)` …) and folded
    /// where both sides are known.
    fn reduce(&mut self, r: &ast::Reduce, pos: Pos, cx: Ctx) -> Res<Val> {
        let ast::Reduce {
            op,
            var,
            iter,
            iter_pos,
            body,
        } = r;
        let (op, iter_pos) = (*op, *iter_pos);
        self.check_new_name(var, "a reduction variable")?;
        if let Some(at) = self.registers.get(&var.text) {
            return Err(Error::new(
                var.pos,
                format!(
                    "`{}` is already a run-time register (set at {})",
                    var.text,
                    self.place(*at)
                ),
            )
            .with_help("choose another name for the variable"));
        }
        let values = self.iter_values(iter, iter_pos, cx.strict(), false)?;
        if values.is_empty() {
            if op == Reduction::Sum {
                return Ok(Val::Num(0.0));
            }
            let what = if matches!(iter, Iter::Range { .. }) {
                "range"
            } else {
                "list"
            };
            return Err(Error::new(
                pos,
                format!("`{}` over nothing: the {what} is empty", op.name()),
            )
            .with_help(format!(
                "`{}` needs at least one item (a sum of nothing is 0, but a {} of nothing has no value); check the {what}, or guard it with `if`",
                op.name(),
                if op == Reduction::Min { "minimum" } else { "maximum" }
            )));
        }
        if !cx.inlined {
            self.inline_root = pos;
        }
        let what = format!("a term of `{}`", op.name());
        let mut acc: Option<Val> = None;
        for val in values {
            let scope = Scope::Var {
                name: &var.text,
                val,
                pos: var.pos,
                next: cx.scope,
            };
            let tcx = Ctx {
                scope: Some(&scope),
                inlined: true,
                names_ok: false,
                ..cx
            };
            let t = self.eval(body, tcx)?;
            if t.to_expr().is_none() {
                return Err(self.not_a_number(&t, body.pos, &what));
            }
            acc = Some(match acc {
                None => t,
                Some(a) => {
                    let sizes = [a.size(), t.size()];
                    let known = matches!((&a, &t), (Val::Num(_), Val::Num(_)));
                    let (a, t) = (take_expr(a), take_expr(t));
                    let node = match op {
                        Reduction::Sum => Expr::Bin(BinOp::Add, Box::new(a), Box::new(t)),
                        Reduction::Min => Expr::Call(Func::Min, vec![a, t]),
                        Reduction::Max => Expr::Call(Func::Max, vec![a, t]),
                    };
                    if known {
                        self.fold(node, pos)?
                    } else {
                        Val::dyn_expr(node, &sizes, pos)?
                    }
                }
            });
        }
        Ok(acc.expect("at least one term"))
    }

    /// Evaluates a constant node with the VM's own evaluator, so folding means exactly what
    /// running would.
    pub(super) fn fold(&self, node: Expr, pos: Pos) -> Res<Val> {
        node.eval(&NoEnv).map(Val::Num).map_err(|_| {
            Error::new(pos, format!("arithmetic error: `{}` has no finite value", print_expr(&node)))
                .with_help("compile-time arithmetic must give a finite number (no division by 0, log or sqrt of a negative)")
        })
    }

    pub(super) fn numeric(&self, v: &Val, pos: Pos, what: &str) -> Res<Expr> {
        v.to_expr().ok_or_else(|| self.not_a_number(v, pos, what))
    }

    pub(super) fn not_a_number(&self, v: &Val, pos: Pos, what: &str) -> Box<Error> {
        match v {
            Val::Name(n) => match self.resources.get(&**n) {
                Some(r) => Error::new(pos, format!("`{n}` is {}, not a number", r.kind.noun()))
                    .with_help(format!(
                        "use width({n}), height({n}) or pixel({n}, x, y, r) for its properties"
                    )),
                None => self.unknown_name(n, pos, Ctx::default()),
            },
            Val::List(_) => Error::new(
                pos,
                format!("expected a number for {what}, found {}", v.describe()),
            )
            .with_help("pick one item with `list[k]`"),
            _ => Error::new(
                pos,
                format!("expected a number for {what}, found {}", v.describe()),
            )
            .with_help("write a number or an expression"),
        }
    }

    pub(super) fn const_int(&mut self, e: &ast::Expr, what: &str, cx: Ctx) -> Res<i64> {
        match self.eval(e, cx.strict())? {
            Val::Num(v) if is_whole(v) => Ok(v as i64),
            Val::Num(v) => Err(Error::new(
                e.pos,
                format!("{what} must be a whole number, got {}", num(v)),
            )
            .with_help("use floor(…) or round(…)")),
            Val::Dyn(_) => Err(
                Error::new(e.pos, format!("{what} must be known at compile time")).with_help(
                    "loop bounds cannot depend on run-time values such as registers or queries",
                ),
            ),
            other => Err(Error::new(
                e.pos,
                format!("{what} must be a number, found {}", other.describe()),
            )
            .with_help("write a whole number or an expression")),
        }
    }
}

/// Takes the expression out of a numeric value (without copying it when it is not shared).
fn take_expr(v: Val) -> Expr {
    match v {
        Val::Num(x) => Expr::Lit(x),
        Val::Dyn(d) => Rc::try_unwrap(d).map_or_else(|d| d.expr.clone(), |d| d.expr),
        _ => unreachable!("a numeric value"),
    }
}

pub(super) fn is_whole(v: f64) -> bool {
    v.is_finite() && v.fract() == 0.0 && v.abs() <= 9.0e15
}
