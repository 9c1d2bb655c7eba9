//! The syntax tree the parser builds and the expander walks. Every node keeps the position of
//! its first token, for diagnostics and instruction spans.

use super::diag::Pos;
use crate::vm::expr::BinOp;
use std::rc::Rc;

#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    pub kind: ExprKind,
    pub pos: Pos,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ExprKind {
    Num(f64),
    Ident(String),
    Neg(Box<Expr>),
    Not(Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// `name(args)`: a math function, `len`, `select` or a run-time query.
    Call {
        name: String,
        args: Vec<Expr>,
    },
    /// `list[index]`.
    Index(Box<Expr>, Box<Expr>),
    /// `[ … ]`: rows separated by commas, values in a row separated by spaces. Without commas
    /// the list is the values of its single row; with commas each row is one item (a row of
    /// several values is a sub-list). So `[0 0 0 1, 1 1 1 1]` is two four-value entries and
    /// `[1, 2, 3]` equals `[1 2 3]`.
    List {
        rows: Vec<Vec<Expr>>,
        commas: bool,
    },
    /// `sum(var in iter: body)`, `min(…)`, `max(…)` (boxed: rarer and larger than the rest).
    Reduce(Box<Reduce>),
}

/// A reduction: the body once per item of a list or range, combined left to right.
#[derive(Clone, Debug, PartialEq)]
pub struct Reduce {
    pub op: Reduction,
    pub var: Name,
    pub iter: Iter,
    /// Where the list or range starts, for errors about it.
    pub iter_pos: Pos,
    pub body: Expr,
}

/// What a reduction combines its terms with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reduction {
    Sum,
    Min,
    Max,
}

impl Reduction {
    pub fn from_name(name: &str) -> Option<Reduction> {
        Some(match name {
            "sum" => Reduction::Sum,
            "min" => Reduction::Min,
            "max" => Reduction::Max,
            _ => return None,
        })
    }
    pub fn name(self) -> &'static str {
        match self {
            Reduction::Sum => "sum",
            Reduction::Min => "min",
            Reduction::Max => "max",
        }
    }
}

/// A name written in the source (a definition, a loop variable, a block parameter).
#[derive(Clone, Debug, PartialEq)]
pub struct Name {
    pub text: String,
    pub pos: Pos,
}

/// One argument of a command or definition: arguments are separated by spaces.
#[derive(Clone, Debug, PartialEq)]
pub struct Arg {
    pub kind: ArgKind,
    pub pos: Pos,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ArgKind {
    Expr(Expr),
    Str(String),
    /// `{ e1, e2, … }`: one expression per component (table, kernel and texture bodies).
    Body(Vec<Expr>),
    /// `{ statements }` (the wave list of a `waves` image).
    Block(Block),
}

pub type Block = Rc<Vec<Stmt>>;

#[derive(Clone, Debug, PartialEq)]
pub struct Stmt {
    pub kind: StmtKind,
    pub pos: Pos,
}

/// What a `name = …` definition defines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DefKind {
    Image,
    Table,
    Kernel,
    Separable,
    Texture,
}

impl DefKind {
    pub fn from_keyword(word: &str) -> Option<DefKind> {
        Some(match word {
            "image" => DefKind::Image,
            "table" => DefKind::Table,
            "kernel" => DefKind::Kernel,
            "separable" => DefKind::Separable,
            "texture" => DefKind::Texture,
            _ => return None,
        })
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Iter {
    /// `lo..hi` (or `lo..=hi` when inclusive), optionally `step s`.
    Range {
        lo: Expr,
        hi: Expr,
        inclusive: bool,
        step: Option<Expr>,
    },
    List(Expr),
}

#[derive(Clone, Debug, PartialEq)]
pub enum StmtKind {
    /// `param name = value`: a compile-time number or list that `--set` may override.
    Param {
        name: Name,
        value: Expr,
    },
    /// `input name = value`: a run-time number the host sets before each run (its default
    /// `value`, overridable like a param); read as a register.
    Input {
        name: Name,
        value: Expr,
    },
    /// `let name = value`: a compile-time constant.
    Let {
        name: Name,
        value: Expr,
    },
    /// `set name = value`: a run-time register (`Instr::Let`).
    Set {
        name: Name,
        value: Expr,
    },
    /// `report name = value` (`Instr::Report`).
    Report {
        name: Name,
        value: Expr,
    },
    /// `image|table|kernel|separable|texture name = args…`.
    Define {
        kind: DefKind,
        name: Name,
        args: Vec<Arg>,
    },
    /// Any other GL-like statement: a keyword and its arguments.
    Command {
        keyword: Name,
        args: Vec<Arg>,
    },
    For {
        var: Name,
        iter: Iter,
        iter_pos: Pos,
        body: Block,
    },
    If {
        arms: Vec<(Expr, Block)>,
        otherwise: Option<Block>,
    },
    Stage {
        label: String,
        body: Block,
    },
    /// `when cond { … }`: a run-time condition (`Instr::SkipUnless`), or a compile-time one
    /// resolved like `if`.
    When {
        cond: Expr,
        body: Block,
    },
    /// `def name(p1, p2) = body`: an expression macro, inlined where it is called.
    Def {
        name: Name,
        params: Vec<Name>,
        body: Rc<Expr>,
        /// The first character of the body's last token: errors between `body.pos` and here
        /// are inside the def.
        end: Pos,
    },
    BlockDef {
        name: Name,
        params: Vec<Name>,
        body: Block,
    },
    Call {
        name: Name,
        args: Vec<Expr>,
    },
    Use {
        path: String,
    },
    Assert {
        cond: Expr,
        message: Option<String>,
    },
}
