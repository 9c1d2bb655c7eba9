//! Function calls in expressions: the math builtins, the special functions that read the
//! pipeline when the program runs (`histogram`, `minmax_min`, `width`, `pixel`…) or choose while
//! it is expanded (`len`, `select`), and the hand-over to an inlined def. Apart from
//! [`super::eval`] because every builtin checks its own arity and arguments.

use super::Expander;
use super::defs::is_builtin;
use super::eval::is_whole;
use super::resources::ResKind;
use super::scope::{Ctx, Resolved};
use crate::lang::ast::{self, ExprKind};
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::names::{self, did_you_mean, lookup};
use crate::lang::value::{Binding, Val};
use crate::vm::expr::{Expr, Func, Query};

impl<'r> Expander<'r> {
    pub(super) fn call_fn(
        &mut self,
        name: &str,
        args: &[ast::Expr],
        pos: Pos,
        cx: Ctx,
    ) -> Res<Val> {
        if !is_builtin(name)
            && let Resolved::Bound(Binding {
                val: Val::Def(def), ..
            }) = self.resolve(name, cx)
        {
            return self.call_def(&def, args, pos, cx);
        }
        let arity = |n: usize| -> Res<()> {
            if args.len() == n {
                return Ok(());
            }
            Err(Error::new(
                pos,
                format!(
                    "`{name}` takes {n} argument{}, got {}",
                    if n == 1 { "" } else { "s" },
                    args.len()
                ),
            )
            .with_help(format!("write {}", signature(name))))
        };
        let cx = cx.strict();
        match name {
            "len" => {
                arity(1)?;
                match self.eval(&args[0], cx.names())? {
                    Val::List(l) => Ok(Val::Num(l.items.len() as f64)),
                    other => Err(Error::new(
                        args[0].pos,
                        format!("len() needs a list, found {}", other.describe()),
                    )
                    .with_help("write `len(list)`")),
                }
            }
            "select" => {
                arity(3)?;
                let c = self.eval(&args[0], cx)?;
                match c {
                    Val::Num(v) => self.eval(&args[if v != 0.0 { 1 } else { 2 }], cx),
                    Val::Dyn(ref d) => {
                        let a = self.eval(&args[1], cx)?;
                        let b = self.eval(&args[2], cx)?;
                        let node = Expr::Select(
                            Box::new(d.expr.clone()),
                            Box::new(self.numeric(&a, args[1].pos, "select")?),
                            Box::new(self.numeric(&b, args[2].pos, "select")?),
                        );
                        Val::dyn_expr(node, &[c.size(), a.size(), b.size()], pos)
                    }
                    other => Err(self.not_a_number(&other, args[0].pos, "the condition of select")),
                }
            }
            "minmax_min" | "minmax_max" => {
                arity(1)?;
                let c = self.component(&args[0], cx)?;
                let q = if name == "minmax_min" {
                    Query::MinmaxMin(c)
                } else {
                    Query::MinmaxMax(c)
                };
                Val::dyn_expr(Expr::Query(q), &[], pos)
            }
            "histogram" => {
                arity(2)?;
                let component = self.component(&args[0], cx)?;
                let bin = self.eval(&args[1], cx)?;
                let e = self.numeric(&bin, args[1].pos, "the histogram bin")?;
                Val::dyn_expr(
                    Expr::Query(Query::Histogram {
                        component,
                        bin: Box::new(e),
                    }),
                    &[bin.size()],
                    pos,
                )
            }
            "width" | "height" => {
                arity(1)?;
                let image = self.image_ref(&args[0], cx)?;
                let q = if name == "width" {
                    Query::ImageWidth(image)
                } else {
                    Query::ImageHeight(image)
                };
                Val::dyn_expr(Expr::Query(q), &[], pos)
            }
            "pixel" => {
                arity(4)?;
                let image = self.image_ref(&args[0], cx)?;
                let x = self.eval(&args[1], cx)?;
                let y = self.eval(&args[2], cx)?;
                let component = self.component(&args[3], cx)?;
                let q = Query::Pixel {
                    image,
                    x: Box::new(self.numeric(&x, args[1].pos, "the pixel's x")?),
                    y: Box::new(self.numeric(&y, args[2].pos, "the pixel's y")?),
                    component,
                };
                Val::dyn_expr(Expr::Query(q), &[x.size(), y.size()], pos)
            }
            _ => {
                let Some(f) = Func::from_name(name) else {
                    if let Resolved::Bound(b) = self.resolve(name, cx) {
                        return Err(Error::new(
                            pos,
                            format!("`{name}` is {}, not a function", b.kind.noun()),
                        )
                        .with_help(format!("`{name}` is defined at {}", self.place(b.pos))));
                    }
                    let help = if self.blocks.contains_key(name) {
                        format!("`{name}` is a block; run it with `call {name}(…)`")
                    } else if name == "sum" {
                        "`sum` reduces over a list or range: `sum(k in 0..n: f(k))`".into()
                    } else {
                        did_you_mean(name, self.visible_functions()).unwrap_or_else(|| {
                            "see docs/language.md for the functions, or define one with `def`"
                                .into()
                        })
                    };
                    return Err(
                        Error::new(pos, format!("unknown function `{name}`")).with_help(help)
                    );
                };
                arity(f.arity())?;
                let mut vals = Vec::with_capacity(args.len());
                let mut exprs = Vec::with_capacity(args.len());
                for a in args {
                    let v = self.eval(a, cx)?;
                    exprs.push(self.numeric(&v, a.pos, &format!("an argument of {name}"))?);
                    vals.push(v);
                }
                let node = Expr::Call(f, exprs);
                if vals.iter().all(|v| matches!(v, Val::Num(_))) {
                    return self.fold(node, pos);
                }
                let sizes: Vec<(u32, u32)> = vals.iter().map(Val::size).collect();
                Val::dyn_expr(node, &sizes, pos)
            }
        }
    }

    /// A colour component in a query: `r`, `g`, `b`, `a` (or red…alpha, or 0–3).
    fn component(&mut self, e: &ast::Expr, cx: Ctx) -> Res<usize> {
        if let ExprKind::Ident(w) = &e.kind {
            // A def parameter stands for its argument, which may be a component word.
            if let Resolved::Arg(arg, caller) = self.resolve(w, cx) {
                return self.component(
                    arg,
                    Ctx {
                        inlined: true,
                        ..caller
                    },
                );
            }
            if let Some(c) = lookup(names::COMPONENTS, w) {
                return Ok(c);
            }
        }
        match self.eval(e, cx.strict()) {
            Ok(Val::Num(x)) if is_whole(x) && (0.0..=3.0).contains(&x) => Ok(x as usize),
            _ => Err(
                Error::new(e.pos, "expected a colour component: r, g, b or a")
                    .with_help("write e.g. `minmax_min(r)`"),
            ),
        }
    }

    fn image_ref(&mut self, e: &ast::Expr, cx: Ctx) -> Res<String> {
        let name = self.name_expr(e, "an image", cx)?;
        self.expect_kind(&name, e.pos, ResKind::Image)?;
        Ok(name)
    }
}

/// How a function is called, for arity errors.
fn signature(name: &str) -> String {
    let params = match name {
        "len" => "list",
        "select" => "condition, if_true, if_false",
        "minmax_min" | "minmax_max" => "component",
        "histogram" => "component, bin",
        "width" | "height" => "image",
        "pixel" => "image, x, y, component",
        "atan2" => "y, x",
        "min" | "max" => "a, b",
        "clamp" => "x, lo, hi",
        _ => "x",
    };
    format!("`{name}({params})`")
}
