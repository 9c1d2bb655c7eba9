//! Statement arguments: the [`Args`] cursor over a statement's words, values, strings and
//! bodies, and the readers that take one argument of a given shape (a number, a whole number of
//! pixels, a quoted file name, a word of a fixed vocabulary, a resource name, four colour values,
//! the colour matrix), and the all-0 and all-1 defaults of four-value options. Every statement
//! reads its arguments through these, so that "is missing …" and "expected …, found …" are
//! worded the same for all of them.

use super::Expander;
use super::diagnostics::article;
use super::eval::is_whole;
use super::resources::ResKind;
use super::scope::{Ctx, Resolved};
use crate::lang::ast::{self, Arg, ArgKind, ExprKind};
use crate::lang::diag::{Error, Pos, Res, WithHelp, num};
use crate::lang::names::{self, help_for, lookup};
use crate::lang::value::{Binding, Val};
use crate::vm::expr::Expr;

/// A cursor over a statement's arguments.
pub(super) struct Args<'a> {
    list: &'a [Arg],
    i: usize,
    /// The statement keyword, for "missing argument" errors.
    pub(super) at: Pos,
    what: &'static str,
}

impl<'a> Args<'a> {
    pub(super) fn new(list: &'a [Arg], at: Pos, what: &'static str) -> Args<'a> {
        Args {
            list,
            i: 0,
            at,
            what,
        }
    }
    pub(super) fn peek(&self) -> Option<&'a Arg> {
        self.list.get(self.i)
    }
    pub(super) fn next(&mut self) -> Option<&'a Arg> {
        let a = self.list.get(self.i);
        self.i += usize::from(a.is_some());
        a
    }
    pub(super) fn remaining(&self) -> usize {
        self.list.len() - self.i
    }
    /// The next argument if it is a bare word.
    pub(super) fn peek_word(&self) -> Option<(&'a str, Pos)> {
        match &self.peek()?.kind {
            ArgKind::Expr(ast::Expr {
                kind: ExprKind::Ident(w),
                pos,
            }) => Some((w.as_str(), *pos)),
            _ => None,
        }
    }
    pub(super) fn take_word(&mut self, word: &str) -> bool {
        let yes = self.peek_word().is_some_and(|(w, _)| w == word);
        self.i += usize::from(yes);
        yes
    }
    pub(super) fn missing(&self, what: &str) -> Box<Error> {
        let at = self
            .list
            .get(self.i.wrapping_sub(1))
            .map_or(self.at, |a| a.pos);
        Error::new(at, format!("`{}` is missing {what}", self.what)).with_help(format!(
            "see the `{}` statement in docs/language.md",
            self.what
        ))
    }
    pub(super) fn end(&self) -> Res<()> {
        match self.peek() {
            None => Ok(()),
            Some(a) => Err(Error::new(
                a.pos,
                format!(
                    "unexpected {} after the arguments of `{}`",
                    describe_arg(a),
                    self.what
                ),
            )
            .with_help("see docs/language.md for this statement's form")),
        }
    }
}

pub(super) fn describe_arg(a: &Arg) -> String {
    match &a.kind {
        ArgKind::Expr(ast::Expr {
            kind: ExprKind::Ident(w),
            ..
        }) => format!("`{w}`"),
        ArgKind::Expr(_) => "value".into(),
        ArgKind::Str(s) => format!("string \"{s}\""),
        ArgKind::Body(_) | ArgKind::Block(_) => "`{ … }`".into(),
    }
}

impl<'r> Expander<'r> {
    pub(super) fn expr_arg(&mut self, a: &mut Args, what: &str) -> Res<(Val, Pos)> {
        let Some(arg) = a.next() else {
            return Err(a.missing(what));
        };
        match &arg.kind {
            ArgKind::Expr(e) => Ok((self.eval(e, Ctx::default())?, arg.pos)),
            _ => Err(Error::new(
                arg.pos,
                format!("expected {what}, found {}", describe_arg(arg)),
            )
            .with_help("write a number or an expression")),
        }
    }

    pub(super) fn num_arg(&mut self, a: &mut Args, what: &str) -> Res<(Expr, Pos)> {
        let (v, pos) = self.expr_arg(a, what)?;
        Ok((self.numeric(&v, pos, what)?, pos))
    }

    pub(super) fn const_num(&mut self, a: &mut Args, what: &str) -> Res<(f64, Pos)> {
        let (v, pos) = self.expr_arg(a, what)?;
        match v {
            Val::Num(x) => Ok((x, pos)),
            Val::Dyn(_) => Err(
                Error::new(pos, format!("{what} must be known at compile time"))
                    .with_help("it cannot depend on run-time values such as registers or queries"),
            ),
            other => Err(self.not_a_number(&other, pos, what)),
        }
    }

    /// A whole number of pixels (checked when known at compile time).
    pub(super) fn int_arg(&mut self, a: &mut Args, what: &str) -> Res<Expr> {
        let (e, pos) = self.num_arg(a, what)?;
        if let Expr::Lit(v) = e
            && !is_whole(v)
        {
            return Err(Error::new(
                pos,
                format!("{what} must be a whole number of pixels, got {}", num(v)),
            )
            .with_help("use floor(…) or round(…)"));
        }
        Ok(e)
    }

    pub(super) fn string(&mut self, a: &mut Args, what: &str) -> Res<(String, Pos)> {
        match a.next() {
            Some(Arg {
                kind: ArgKind::Str(s),
                pos,
            }) => Ok((s.clone(), *pos)),
            Some(arg) => Err(Error::new(
                arg.pos,
                format!("expected {what}, found {}", describe_arg(arg)),
            )
            .with_help("file names are written in quotes")),
            None => Err(a.missing(what)),
        }
    }

    pub(super) fn word<'a>(&self, a: &mut Args<'a>, expected: &str) -> Res<(&'a str, Pos)> {
        match a.peek_word() {
            Some(w) => {
                a.next();
                Ok(w)
            }
            None => Err(match a.peek() {
                Some(arg) => Error::new(
                    arg.pos,
                    format!("expected {expected}, found {}", describe_arg(arg)),
                )
                .with_help("see docs/language.md for this statement"),
                None => a.missing(expected),
            }),
        }
    }

    pub(super) fn expect_word(&self, a: &mut Args, word: &str, what: &str) -> Res<()> {
        if a.take_word(word) {
            return Ok(());
        }
        Err(match a.peek() {
            Some(arg) => Error::new(
                arg.pos,
                format!("expected `{word}`, found {}", describe_arg(arg)),
            )
            .with_help(format!("write {what}")),
            None => a.missing(what),
        })
    }

    /// A word from one of the fixed vocabularies, with a suggestion when misspelt.
    pub(super) fn keyword<T: Copy>(
        &self,
        a: &mut Args,
        table: &[(&str, T)],
        noun: &str,
    ) -> Res<(T, Pos)> {
        let Some(arg) = a.next() else {
            return Err(a
                .missing(&article(noun))
                .with_help(format!("expected {}", names::one_of(table))));
        };
        let ArgKind::Expr(ast::Expr {
            kind: ExprKind::Ident(w),
            ..
        }) = &arg.kind
        else {
            return Err(Error::new(
                arg.pos,
                format!("expected {}, found {}", article(noun), describe_arg(arg)),
            )
            .with_help(format!("expected {}", names::one_of(table))));
        };
        lookup(table, w).map(|v| (v, arg.pos)).ok_or_else(|| {
            Error::new(arg.pos, format!("unknown {noun} `{w}`")).with_help(help_for(w, table))
        })
    }

    pub(super) fn resource(&mut self, a: &mut Args, kind: ResKind) -> Res<(String, Pos)> {
        let (name, pos) = self.name_arg(a, &kind.noun())?;
        self.expect_kind(&name, pos, kind)?;
        Ok((name, pos))
    }

    pub(super) fn name_arg(&mut self, a: &mut Args, what: &str) -> Res<(String, Pos)> {
        match a.next() {
            Some(Arg {
                kind: ArgKind::Expr(e),
                pos,
            }) => Ok((self.name_expr(e, what, Ctx::default())?, *pos)),
            Some(arg) => Err(Error::new(
                arg.pos,
                format!("expected {what}, found {}", describe_arg(arg)),
            )
            .with_help("names are written bare, without quotes")),
            None => Err(a.missing(what)),
        }
    }

    /// The resource name an expression stands for: a bare word (or a block parameter or loop
    /// variable holding a name), or an expression that evaluates to a name (`images[k]`).
    pub(super) fn name_expr(&mut self, e: &ast::Expr, what: &str, cx: Ctx) -> Res<String> {
        if let ExprKind::Ident(n) = &e.kind {
            return match self.resolve(n, cx) {
                Resolved::Bound(Binding {
                    val: Val::Name(x), ..
                }) => Ok(x.to_string()),
                Resolved::Bound(b) => Err(Error::new(
                    e.pos,
                    match &b.val {
                        Val::Def(_) => format!("expected {what}, but `{n}` is a def"),
                        v => format!(
                            "expected {what}, but `{n}` is {} holding {}",
                            b.kind.noun(),
                            v.describe()
                        ),
                    },
                )
                .with_help(format!("`{n}` is defined at {}", self.place(b.pos)))),
                Resolved::Arg(arg, caller) => self.name_expr(
                    arg,
                    what,
                    Ctx {
                        inlined: true,
                        ..caller
                    },
                ),
                Resolved::Closed(_) | Resolved::Unbound
                    if names::RESERVED.contains(&n.as_str()) =>
                {
                    Err(Error::new(
                        e.pos,
                        format!("expected {what}, found the reserved word `{n}`"),
                    )
                    .with_help("reserved words cannot name images, tables, kernels or textures"))
                }
                Resolved::Closed(_) | Resolved::Unbound => Ok(n.clone()),
            };
        }
        match self.eval(e, cx.names())? {
            Val::Name(x) => Ok(x.to_string()),
            other => Err(Error::new(
                e.pos,
                format!("expected {what}, found {}", other.describe()),
            )
            .with_help("write the name itself")),
        }
    }

    /// Four values: `r g b a`, or one list of four.
    pub(super) fn vec4(&mut self, a: &mut Args, what: &str) -> Res<[Expr; 4]> {
        self.values_n::<4>(a, what, "4 values (r g b a)")
    }

    /// The colour matrix: 16 values row by row, or one list of them (flat or 4 rows of 4).
    pub(super) fn matrix(&mut self, a: &mut Args) -> Res<[[Expr; 4]; 4]> {
        let v: [Expr; 16] = self.values_n::<16>(
            a,
            "the colour matrix",
            "16 numbers (4 rows of 4, row-major)",
        )?;
        let mut it = v.into_iter();
        Ok(std::array::from_fn(|_| {
            std::array::from_fn(|_| it.next().expect("16 values"))
        }))
    }

    fn values_n<const N: usize>(&mut self, a: &mut Args, what: &str, need: &str) -> Res<[Expr; N]> {
        let (first, pos) = self.expr_arg(a, what)?;
        let out: Vec<Expr> = if let Val::List(l) = &first {
            if l.leaves != N as u64 {
                return Err(Error::new(
                    pos,
                    format!("{what} needs {need}, the list has {}", l.leaves),
                )
                .with_help(format!("give exactly {N} values")));
            }
            l.flatten()
                .iter()
                .map(|it| self.numeric(&it.val, it.pos, what))
                .collect::<Res<_>>()?
        } else {
            let mut out = vec![self.numeric(&first, pos, what)?];
            let mut last = pos;
            while out.len() < N {
                // A word that names nothing is the next option, not a value: too few values.
                let next_is_option = a.peek_word().is_some_and(|(w, _)| {
                    self.lookup(w).is_none()
                        && !self.registers.contains_key(w)
                        && !matches!(w, "pi" | "true" | "false")
                });
                if a.peek().is_none()
                    || next_is_option
                    || !matches!(a.peek().map(|x| &x.kind), Some(ArgKind::Expr(_)))
                {
                    return Err(Error::new(
                        last,
                        format!("{what} needs {need}, got {}", out.len()),
                    )
                    .with_help(format!("give exactly {N} values, or one list of {N}")));
                }
                let (v, p) = self.expr_arg(a, what)?;
                out.push(self.numeric(&v, p, what)?);
                last = p;
            }
            out
        };
        Ok(out.try_into().unwrap_or_else(|_| unreachable!("N values")))
    }
}

pub(super) fn zero4() -> [Expr; 4] {
    std::array::from_fn(|_| Expr::Lit(0.0))
}

pub(super) fn one4() -> [Expr; 4] {
    std::array::from_fn(|_| Expr::Lit(1.0))
}
