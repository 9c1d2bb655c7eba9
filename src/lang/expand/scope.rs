//! What a name means. Statements bind names in a stack of scopes (params, `let`s, defs, loop
//! variables, block parameters; globals at the top level), beside the resources, registers and
//! blocks the Expander records. An expression sees, in front of those scopes, the reduction
//! variables and inlined def parameters of its [`Ctx`], and inside a table, kernel or texture
//! body that body's coordinates. Here are those contexts, the lookups through them, and the
//! errors for a name that is taken, closed off by a def, or unknown.

use super::Expander;
use crate::lang::ast::{self, Name};
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::names::{self, did_you_mean};
use crate::lang::value::{BindKind, Binding, Macro, Val};
use crate::vm::expr::{Coord, Expr, Query};
use std::rc::Rc;

/// Which coordinate variables an expression body defines.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum BodyKind {
    Table,
    Kernel,
    /// The row filter of a separable filter (tap offset `i`).
    Row,
    /// The column filter (tap offset `j`).
    Column,
    Texture(u8),
}

impl BodyKind {
    fn coord(self, name: &str) -> Option<Coord> {
        match (self, name) {
            (BodyKind::Table, "x") => Some(Coord::X),
            (BodyKind::Kernel | BodyKind::Row, "i") => Some(Coord::I),
            (BodyKind::Kernel | BodyKind::Column, "j") => Some(Coord::J),
            (BodyKind::Texture(_), "u") => Some(Coord::U),
            (BodyKind::Texture(d), "v") if d >= 2 => Some(Coord::V),
            (BodyKind::Texture(3), "w") => Some(Coord::W),
            _ => None,
        }
    }
    fn describe(self) -> &'static str {
        match self {
            BodyKind::Table => "a table body has `x`",
            BodyKind::Kernel => "a kernel body has `i` and `j`",
            BodyKind::Row => "a row filter has `i`",
            BodyKind::Column => "a column filter has `j`",
            BodyKind::Texture(1) => "a 1d texture body has `u`",
            BodyKind::Texture(2) => "a 2d texture body has `u` and `v`",
            BodyKind::Texture(_) => "a 3d texture body has `u`, `v` and `w`",
        }
    }
}

/// The coordinate names and where each one is defined.
pub(super) const COORD_HOMES: &[(&str, &str)] = &[
    (
        "x",
        "the table coordinate, defined only inside a table body `{ … }`",
    ),
    (
        "i",
        "a kernel tap offset, defined only inside a kernel body `{ … }`",
    ),
    (
        "j",
        "a kernel tap offset, defined only inside a kernel body `{ … }`",
    ),
    (
        "u",
        "a texture coordinate, defined only inside a texture body `{ … }`",
    ),
    (
        "v",
        "a texture coordinate, defined only inside a 2d or 3d texture body",
    ),
    (
        "w",
        "a texture coordinate, defined only inside a 3d texture body",
    ),
];

/// How an expression is evaluated.
#[derive(Clone, Copy, Default)]
pub(super) struct Ctx<'a> {
    /// Inside a table/kernel/texture body: coordinates are variables.
    pub(super) body: Option<BodyKind>,
    /// An undefined bare name is a name value rather than an error (block arguments and list
    /// items may name images that a block defines or that are chosen in a loop).
    pub(super) names_ok: bool,
    /// Reduction variables and the def being inlined, innermost first, in front of the
    /// statement's scope (`Expander::lookup`).
    pub(super) scope: Option<&'a Scope<'a>>,
    /// The node was made by inlining (a def's body or argument, a reduction's term): it counts
    /// against `MAX_EXPANDED_NODES`.
    pub(super) inlined: bool,
}

impl<'a> Ctx<'a> {
    pub(super) fn names(self) -> Ctx<'a> {
        Ctx {
            names_ok: true,
            ..self
        }
    }
    pub(super) fn strict(self) -> Ctx<'a> {
        Ctx {
            names_ok: false,
            ..self
        }
    }
    pub(super) fn body(kind: BodyKind) -> Ctx<'a> {
        Ctx {
            body: Some(kind),
            ..Ctx::default()
        }
    }
}

/// Names an expression binds while it is evaluated.
pub(super) enum Scope<'a> {
    /// A reduction's variable: `k` in `sum(k in 0..n: …)`.
    Var {
        name: &'a str,
        val: Val,
        pos: Pos,
        next: Option<&'a Scope<'a>>,
    },
    /// The body of a def being inlined: its parameters stand for the argument expressions,
    /// evaluated in the caller's context `caller`; besides them the body sees only what the def
    /// captured. Scopes further out are not visible from the body.
    Def {
        def: &'a Macro,
        args: &'a [ast::Expr],
        caller: Ctx<'a>,
    },
}

/// What a name means in an expression's context.
pub(super) enum Resolved<'a> {
    Bound(Binding),
    /// A def parameter: its argument expression and the context to evaluate it in.
    Arg(&'a ast::Expr, Ctx<'a>),
    /// Inside a def's body, a name the def neither takes nor captured.
    Closed(&'a Macro),
    Unbound,
}

impl<'r> Expander<'r> {
    pub(super) fn lookup(&self, name: &str) -> Option<&Binding> {
        self.locals
            .iter()
            .rev()
            .find_map(|s| s.get(name))
            .or_else(|| self.globals.get(name))
    }

    pub(super) fn check_new_name(&self, name: &Name, what: &str) -> Res<()> {
        if names::RESERVED.contains(&name.text.as_str()) {
            return Err(Error::new(
                name.pos,
                format!("`{}` is a reserved word and cannot name {what}", name.text),
            )
            .with_help(format!(
                "the reserved words are {}; choose another name",
                names::RESERVED.join(", ")
            )));
        }
        Ok(())
    }

    /// Binds a compile-time name in the innermost scope (globals at the top level).
    pub(super) fn bind(&mut self, name: &Name, val: Val, kind: BindKind) -> Res<()> {
        self.check_new_name(name, "a value")?;
        if let Some(at) = self.registers.get(&name.text) {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already a run-time register (set at {})",
                    name.text,
                    self.place(*at)
                ),
            )
            .with_help("choose another name"));
        }
        if let Some(r) = self.resources.get(&name.text)
            && !matches!(kind, BindKind::LoopVar | BindKind::BlockParam)
        {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already {} (defined at {})",
                    name.text,
                    r.kind.noun(),
                    self.place(r.pos)
                ),
            )
            .with_help("choose another name"));
        }
        let to_globals = self.locals.is_empty() || kind == BindKind::Param;
        let scope = if to_globals {
            &mut self.globals
        } else {
            self.locals.last_mut().expect("a scope")
        };
        if let Some(old) = scope.get(&name.text) {
            let (kind_old, pos_old) = (old.kind, old.pos);
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already defined here as {} (at {})",
                    name.text,
                    kind_old.noun(),
                    self.place(pos_old)
                ),
            )
            .with_help("use another name; a value cannot be changed once defined"));
        }
        scope.insert(
            name.text.clone(),
            Binding {
                val,
                pos: name.pos,
                kind,
            },
        );
        Ok(())
    }

    /// The name a definition, `set` or `read … into` writes: a block parameter bound to a name
    /// stands for that name.
    pub(super) fn target_name(&self, name: &Name, what: &str) -> Res<String> {
        match self.lookup(&name.text) {
            Some(Binding {
                val: Val::Name(n), ..
            }) => Ok(n.to_string()),
            Some(b) => Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already {} ({}), so it cannot name {what}",
                    name.text,
                    b.kind.noun(),
                    b.val.describe()
                ),
            )
            .with_help(format!(
                "choose another name (defined at {})",
                self.place(b.pos)
            ))),
            None => {
                self.check_new_name(name, what)?;
                Ok(name.text.clone())
            }
        }
    }

    /// What a name means in context: a reduction variable or def parameter in `cx.scope`, then
    /// the statement's scope — unless a def's body closes it off.
    pub(super) fn resolve<'a>(&self, name: &str, cx: Ctx<'a>) -> Resolved<'a> {
        let mut scope = cx.scope;
        while let Some(s) = scope {
            match s {
                Scope::Var {
                    name: n,
                    val,
                    pos,
                    next,
                } => {
                    if *n == name {
                        return Resolved::Bound(Binding {
                            val: val.clone(),
                            pos: *pos,
                            kind: BindKind::ReduceVar,
                        });
                    }
                    scope = *next;
                }
                Scope::Def { def, args, caller } => {
                    if let Some(k) = def.params.iter().position(|p| p.text == name) {
                        return Resolved::Arg(&args[k], *caller);
                    }
                    return match def.captured.get(name) {
                        Some(b) => Resolved::Bound(b.clone()),
                        None => Resolved::Closed(def),
                    };
                }
            }
        }
        match self.lookup(name) {
            Some(b) => Resolved::Bound(b.clone()),
            None => Resolved::Unbound,
        }
    }

    pub(super) fn ident(&mut self, name: &str, pos: Pos, cx: Ctx) -> Res<Val> {
        if let Some(body) = cx.body
            && let Some(c) = body.coord(name)
        {
            if let Resolved::Bound(b) = self.resolve(name, cx) {
                return Err(Error::new(pos, format!("`{name}` is ambiguous: it is a coordinate of this body and also {} (defined at {})", b.kind.noun(), self.place(b.pos)))
                    .with_help(format!("rename the {}; inside a body `{name}` is the coordinate", b.kind.noun().trim_start_matches("a ").trim_start_matches("an "))));
            }
            return Val::dyn_expr(Expr::Var(c), &[], pos);
        }
        match name {
            "pi" => return Ok(Val::Num(std::f64::consts::PI)),
            "true" => return Ok(Val::Num(1.0)),
            "false" => return Ok(Val::Num(0.0)),
            _ => {}
        }
        match self.resolve(name, cx) {
            Resolved::Bound(b) => {
                if let Val::Def(m) = &b.val {
                    return Err(Error::new(pos, format!("`{name}` is a def, not a value"))
                        .with_help(format!("call it: `{}`", m.signature())));
                }
                Ok(b.val)
            }
            Resolved::Arg(arg, caller) => self.eval(
                arg,
                Ctx {
                    names_ok: cx.names_ok,
                    inlined: true,
                    ..caller
                },
            ),
            Resolved::Closed(def) => {
                if self.resources.contains_key(name)
                    || (cx.names_ok && !self.registers.contains_key(name))
                {
                    return Ok(Val::Name(Rc::from(name)));
                }
                Err(self.closed_name(name, pos, def))
            }
            Resolved::Unbound => {
                if self.registers.contains_key(name) {
                    return Val::dyn_expr(Expr::Query(Query::Register(name.to_string())), &[], pos);
                }
                if cx.names_ok || self.resources.contains_key(name) {
                    return Ok(Val::Name(Rc::from(name)));
                }
                Err(self.unknown_name(name, pos, cx))
            }
        }
    }

    /// A name a def's body uses but cannot see.
    fn closed_name(&self, name: &str, pos: Pos, def: &Macro) -> Box<Error> {
        let d = &def.name;
        if self.registers.contains_key(name) {
            return Error::new(
                pos,
                format!("the body of def `{d}` cannot read the run-time register `{name}`"),
            )
            .with_help(format!(
                "a def sees only its parameters and what was defined before it; pass the register in as an argument: `def {d}(…, {name}) = …`"
            ));
        }
        if let Some((_, home)) = COORD_HOMES.iter().find(|(c, _)| *c == name) {
            return Error::new(
                pos,
                format!("`{name}` is not defined in the body of def `{d}`"),
            )
            .with_help(format!(
                "`{name}` is {home}; pass it in as an argument: `def {d}(…, {name}) = …`"
            ));
        }
        let visible = def
            .params
            .iter()
            .map(|p| p.text.as_str())
            .chain(def.captured.keys().map(String::as_str))
            .chain(self.resources.keys().map(String::as_str));
        let help = did_you_mean(name, visible).unwrap_or_else(|| {
            format!("the body of `{d}` sees its parameters and the params, constants and defs defined before it")
        });
        Error::new(pos, format!("unknown name `{name}` in def `{d}`")).with_help(help)
    }

    pub(super) fn unknown_name(&self, name: &str, pos: Pos, cx: Ctx) -> Box<Error> {
        if let Some((_, home)) = COORD_HOMES.iter().find(|(c, _)| *c == name) {
            let help = match cx.body {
                Some(b) => format!("`{name}` is {home}; {}", b.describe()),
                None => format!("`{name}` is {home}"),
            };
            return Error::new(pos, format!("`{name}` is not defined here")).with_help(help);
        }
        if self.blocks.contains_key(name) {
            return Error::new(pos, format!("`{name}` is a block, not a value"))
                .with_help(format!("run it with `call {name}(…)`"));
        }
        let mut visible: Vec<&str> = self
            .locals
            .iter()
            .flat_map(|s| s.keys())
            .chain(self.globals.keys())
            .map(String::as_str)
            .collect();
        visible.extend(self.registers.keys().map(String::as_str));
        visible.extend(self.resources.keys().map(String::as_str));
        visible.push("pi");
        visible.sort_unstable();
        let help = did_you_mean(name, visible.iter().copied())
            .unwrap_or_else(|| "define it before this line with `let`, `param` or `set`".into());
        Error::new(pos, format!("unknown name `{name}`")).with_help(help)
    }
}
