//! Values during expansion, and the names bound to them. Everything known at compile time is a
//! number, a list or a name; anything that reads a run-time result or a body coordinate stays an
//! expression tree. A [`Binding`] is a value (or a `def`, a [`Macro`]) bound to a name.

use super::ast::{self, Name};
use super::diag::{Error, Pos, Res, WithHelp};
use crate::vm::expr::Expr;
use rustc_hash::FxHashMap;
use std::rc::Rc;

/// Largest run-time expression tree one value may grow to (block arguments substituted into
/// expressions could otherwise double in size with every recursive call).
pub const MAX_EXPR_NODES: u32 = 10_000;
/// Deepest run-time expression tree.
pub const MAX_EXPR_DEPTH: u32 = 200;
/// Deepest nesting of lists.
pub const MAX_LIST_DEPTH: u32 = 32;

#[derive(Clone, Debug)]
pub enum Val {
    Num(f64),
    List(Rc<List>),
    /// A name of an image, table, kernel or texture — or a name not defined yet, passed to a
    /// block that defines it.
    Name(Rc<str>),
    /// A run-time expression (it contains a query, a register or a body coordinate).
    Dyn(Rc<Dyn>),
    /// A `def` (only ever bound to its name; using it as a value is an error).
    Def(Rc<Macro>),
}

#[derive(Debug)]
pub struct List {
    pub items: Vec<Item>,
    /// Number of non-list values inside, at any depth (saturating): what flattening costs.
    pub leaves: u64,
    pub depth: u32,
}

#[derive(Clone, Debug)]
pub struct Item {
    pub val: Val,
    /// Where the item was written, for errors about one entry.
    pub pos: Pos,
}

#[derive(Debug)]
pub struct Dyn {
    pub expr: Expr,
    pub nodes: u32,
    pub depth: u32,
}

impl Val {
    pub fn list(items: Vec<Item>, pos: Pos) -> Res<Val> {
        let mut leaves = 0u64;
        let mut depth = 1u32;
        for it in &items {
            match &it.val {
                Val::List(l) => {
                    leaves = leaves.saturating_add(l.leaves);
                    depth = depth.max(l.depth + 1);
                }
                _ => leaves = leaves.saturating_add(1),
            }
        }
        if depth > MAX_LIST_DEPTH {
            return Err(
                Error::new(pos, format!("lists nested more than {MAX_LIST_DEPTH} deep"))
                    .with_help("flatten the list"),
            );
        }
        Ok(Val::List(Rc::new(List {
            items,
            leaves,
            depth,
        })))
    }

    /// Wraps a run-time expression whose direct children have the given sizes.
    pub fn dyn_expr(expr: Expr, children: &[(u32, u32)], pos: Pos) -> Res<Val> {
        let nodes = children.iter().map(|c| c.0).fold(1u32, u32::saturating_add);
        let depth = 1 + children.iter().map(|c| c.1).max().unwrap_or(0);
        if nodes > MAX_EXPR_NODES || depth > MAX_EXPR_DEPTH {
            return Err(Error::new(pos, "run-time expression too large")
                .with_help(format!("an expression may have at most {MAX_EXPR_NODES} terms and {MAX_EXPR_DEPTH} levels")));
        }
        Ok(Val::Dyn(Rc::new(Dyn { expr, nodes, depth })))
    }

    /// Size (nodes, depth) of a numeric value as an expression child.
    pub fn size(&self) -> (u32, u32) {
        match self {
            Val::Dyn(d) => (d.nodes, d.depth),
            _ => (1, 1),
        }
    }

    /// The value as a VM expression, if it is numeric.
    pub fn to_expr(&self) -> Option<Expr> {
        match self {
            Val::Num(v) => Some(Expr::Lit(*v)),
            Val::Dyn(d) => Some(d.expr.clone()),
            _ => None,
        }
    }

    /// How the value reads in an error message.
    pub fn describe(&self) -> String {
        match self {
            Val::Num(v) => format!("the number {v}"),
            Val::List(l) => format!(
                "a list of {} item{}",
                l.items.len(),
                if l.items.len() == 1 { "" } else { "s" }
            ),
            Val::Name(n) => format!("the name `{n}`"),
            Val::Dyn(d) => format!("the run-time value `{}`", d.expr),
            Val::Def(m) => format!("the def `{}`", m.signature()),
        }
    }
}

impl List {
    /// All non-list values, depth first.
    pub fn flatten(&self) -> Vec<&Item> {
        let mut out = Vec::with_capacity(self.leaves.min(1 << 20) as usize);
        fn walk<'a>(l: &'a List, out: &mut Vec<&'a Item>) {
            for it in &l.items {
                match &it.val {
                    Val::List(sub) => walk(sub, out),
                    _ => out.push(it),
                }
            }
        }
        walk(self, &mut out);
        out
    }
}

// ---- names bound during expansion ------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum BindKind {
    Param,
    Let,
    LoopVar,
    BlockParam,
    Def,
    ReduceVar,
}

impl BindKind {
    pub(super) fn noun(self) -> &'static str {
        match self {
            BindKind::Param => "a param",
            BindKind::Let => "a `let` constant",
            BindKind::LoopVar => "a loop variable",
            BindKind::BlockParam => "a block parameter",
            BindKind::Def => "a def",
            BindKind::ReduceVar => "a reduction variable",
        }
    }
}

#[derive(Clone, Debug)]
pub(super) struct Binding {
    pub(super) val: Val,
    pub(super) pos: Pos,
    pub(super) kind: BindKind,
}

/// A `def`: an expression macro. A call evaluates the body with the parameters standing for
/// the argument expressions (each evaluated where it is used, in the caller's context), so the
/// result is the tree that textual substitution would give, folded.
#[derive(Debug)]
pub(super) struct Macro {
    pub(super) name: String,
    pub(super) params: Vec<Name>,
    pub(super) body: Rc<ast::Expr>,
    /// The def's name in the source.
    pub(super) pos: Pos,
    /// The body's last token: errors between `body.pos` and here are inside the def.
    pub(super) end: Pos,
    /// The values and defs the body names, as they were where the def was written; the body
    /// sees nothing else but its parameters (and resources, which are global).
    pub(super) captured: FxHashMap<String, Binding>,
    /// The names of the functions the body calls that are not builtins (for recursion errors).
    pub(super) calls: Vec<String>,
    /// The definition has an error, already reported: a call stands in silently.
    pub(super) broken: bool,
}

impl Macro {
    /// `name(a, b)`, for messages.
    pub(super) fn signature(&self) -> String {
        let params: Vec<&str> = self.params.iter().map(|p| p.text.as_str()).collect();
        format!("{}({})", self.name, params.join(", "))
    }
}
