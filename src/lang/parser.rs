//! The parser: tokens to statements.
//!
//! A statement is a keyword and its arguments on one line. Arguments are separated by spaces,
//! so inside an argument list a `-` or `+` that has a space before it and none after starts a
//! new argument (`raster_pos 3 -2` is two arguments, `size - 2` and `size-2` are one), and a
//! call or index must touch its name (`sqrt(x)`, `w[0]`). Inside parentheses, call arguments,
//! `if` conditions and `let` values everything is one ordinary expression. Line ends are
//! ignored inside `( )`, `[ ]` and expression bodies `{ e1, e2 }`, so those may span lines.

use super::ast::*;
use super::diag::{Error, Pos, WithHelp};
use super::lexer::{Punct, Tok, Token};
use super::names;
use crate::vm::expr::BinOp;
use std::rc::Rc;

/// Deepest nesting of brackets, expressions and blocks in one file.
pub const MAX_NESTING: u32 = 100;
/// Most binary operators in one statement (outside its blocks).
pub const MAX_OPERATORS: u32 = 100_000;
/// The parser stops after this many errors in one file.
const MAX_ERRORS: usize = 50;

type PRes<T> = Result<T, Box<Error>>;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// An ordinary expression.
    Full,
    /// One argument of a space-separated argument list.
    Arg,
}

/// What `{` means in a statement's arguments.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Braces {
    None,
    /// `{ e1, e2 }`: expressions (tables, kernels, textures).
    Body,
    /// `{ statements }` (the wave list of a `waves` image).
    Block,
}

/// Parses a whole file. Statements with syntax errors are dropped; the errors are returned.
pub fn parse(toks: &[Token]) -> (Vec<Stmt>, Vec<Error>) {
    let mut p = Parser {
        toks,
        i: 0,
        skip_nl: Vec::new(),
        depth: 0,
        block_depth: 0,
        operators: 0,
        errors: Vec::new(),
    };
    let stmts = p.statements(false);
    (stmts, p.errors)
}

struct Parser<'t> {
    toks: &'t [Token],
    i: usize,
    /// One entry per open bracket: whether line ends are insignificant inside it, and the
    /// bracket that closes it.
    skip_nl: Vec<(bool, Punct)>,
    depth: u32,
    /// How many statement blocks `{ }` enclose the current statement.
    block_depth: u32,
    /// Binary operators in the current statement (not counting its blocks' statements), held
    /// to [`MAX_OPERATORS`]: a chain `1+1+…` is a tree as deep as it is long, and every pass
    /// over an expression recurses.
    operators: u32,
    errors: Vec<Error>,
}

impl<'t> Parser<'t> {
    // ---- token access ---------------------------------------------------------------------

    fn skipping(&self) -> bool {
        self.skip_nl.last().is_some_and(|o| o.0)
    }
    /// Index of the next significant token at or after `i`.
    fn at(&self, mut i: usize) -> usize {
        i = i.min(self.toks.len() - 1);
        if self.skipping() {
            while self.toks[i].tok == Tok::Newline {
                i += 1;
            }
        }
        i
    }
    fn peek(&self) -> &'t Token {
        &self.toks[self.at(self.i)]
    }
    fn peek2(&self) -> &'t Token {
        let a = self.at(self.i);
        &self.toks[self.at(a + 1)]
    }
    fn bump(&mut self) -> &'t Token {
        let a = self.at(self.i);
        if self.toks[a].tok != Tok::Eof {
            self.i = a + 1;
        }
        &self.toks[a]
    }
    fn is(&self, p: Punct) -> bool {
        self.peek().tok == Tok::Punct(p)
    }
    fn eat(&mut self, p: Punct) -> bool {
        let yes = self.is(p);
        if yes {
            self.bump();
        }
        yes
    }
    fn is_word(&self, w: &str) -> bool {
        matches!(&self.peek().tok, Tok::Ident(s) if s == w)
    }

    fn unexpected(&self, t: &Token, expected: &str) -> Box<Error> {
        if t.tok == Tok::Error {
            return Error::silent(t.pos);
        }
        let help = match t.tok {
            Tok::Newline => {
                "the line ends before the statement is complete (a statement may span lines only inside brackets)"
            }
            Tok::Eof => "the file ends before the statement is complete",
            _ => "see docs/language.md for the form of this statement",
        };
        Error::new(
            t.pos,
            format!("expected {expected}, found {}", t.tok.describe()),
        )
        .with_help(help)
    }

    /// Consumes the closing bracket `close` of a bracket opened at `open`.
    fn close(&mut self, close: Punct, open: Pos) -> PRes<()> {
        if self.eat(close) {
            return Ok(());
        }
        let t = self.peek();
        let opener = match close {
            Punct::RParen => "(",
            Punct::RBracket => "[",
            _ => "{",
        };
        // Inside brackets line ends are skipped, so a forgotten closer shows up at the next
        // statement; blame the bracket rather than the innocent line below it.
        let a = self.at(self.i);
        let starts_line = a > 0 && self.toks[a - 1].tok == Tok::Newline && t.pos.line > open.line;
        if t.tok == Tok::Eof || (starts_line && close != Punct::RBrace) {
            return Err(Error::new(open, format!("unclosed `{opener}`"))
                .with_help(format!("close it with `{}`", close.text())));
        }
        Err(self
            .unexpected(t, &format!("`{}`", close.text()))
            .with_help(format!(
                "the `{opener}` at {}:{} is still open",
                open.line, open.col
            )))
    }

    fn enter(&mut self, pos: Pos) -> PRes<()> {
        self.depth += 1;
        if self.depth > MAX_NESTING {
            return Err(Error::new(
                pos,
                format!("nested too deeply (more than {MAX_NESTING} levels)"),
            )
            .with_help("split the expression with `let`, or the statements into blocks"));
        }
        Ok(())
    }
    fn leave(&mut self) {
        self.depth -= 1;
    }

    /// Counts a binary operator of the current statement.
    fn operator(&mut self, pos: Pos) -> PRes<()> {
        self.operators += 1;
        if self.operators > MAX_OPERATORS {
            return Err(Error::new(
                pos,
                format!(
                    "expression too long (more than {MAX_OPERATORS} operators in one statement)"
                ),
            )
            .with_help("compute it in a loop, or split it over several `let`s"));
        }
        Ok(())
    }

    // ---- statements -------------------------------------------------------------------------

    fn statements(&mut self, in_block: bool) -> Vec<Stmt> {
        let mut out = Vec::new();
        loop {
            while matches!(self.peek().tok, Tok::Newline | Tok::Punct(Punct::Semi)) {
                self.bump();
            }
            let t = self.peek();
            match t.tok {
                Tok::Eof => break,
                Tok::Punct(Punct::RBrace) if in_block => break,
                Tok::Punct(Punct::RBrace) => {
                    self.errors.push(
                        *Error::new(t.pos, "unexpected `}`")
                            .with_help("there is no open `{` for it to close"),
                    );
                    self.bump();
                    continue;
                }
                _ => {}
            }
            let (base, depth, blocks) = (self.skip_nl.len(), self.depth, self.block_depth);
            self.operators = 0;
            match self.statement() {
                Ok(s) => out.push(s),
                Err(e) => {
                    if !e.silent {
                        self.errors.push(*e);
                    }
                    let open: Vec<Punct> = self
                        .skip_nl
                        .drain(base.min(self.skip_nl.len())..)
                        .map(|o| o.1)
                        .collect();
                    (self.depth, self.block_depth) = (depth, blocks);
                    self.recover(open);
                }
            }
            if self.errors.len() >= MAX_ERRORS {
                self.i = self.toks.len() - 1;
                break;
            }
        }
        out
    }

    /// Skips the rest of a broken statement: past the closers of the brackets it was inside
    /// (`open`, innermost last) to the end of its line, without consuming a `}` that closes the
    /// enclosing block.
    fn recover(&mut self, open: Vec<Punct>) {
        let mut stack = open;
        loop {
            let tok = &self.toks[self.i].tok;
            match tok {
                Tok::Eof => return,
                Tok::Newline | Tok::Punct(Punct::Semi) if stack.is_empty() => return,
                Tok::Punct(Punct::RBrace) if !stack.contains(&Punct::RBrace) => return,
                Tok::Punct(Punct::LParen) => stack.push(Punct::RParen),
                Tok::Punct(Punct::LBracket) => stack.push(Punct::RBracket),
                Tok::Punct(Punct::LBrace) => stack.push(Punct::RBrace),
                Tok::Punct(p @ (Punct::RParen | Punct::RBracket | Punct::RBrace)) => {
                    if let Some(k) = stack.iter().rposition(|c| c == p) {
                        stack.truncate(k);
                    }
                }
                _ => {}
            }
            self.i += 1;
        }
    }

    fn statement(&mut self) -> PRes<Stmt> {
        let t = self.peek();
        let Tok::Ident(word) = &t.tok else {
            return Err(self.unexpected(t, "a statement").with_help(
                "every line starts with a statement keyword such as `draw` or `image`",
            ));
        };
        let pos = t.pos;
        self.bump();
        let keyword = Name {
            text: word.clone(),
            pos,
        };
        let top_level_only = |s: &Self, what: &str| -> PRes<()> {
            if s.block_depth > 0 {
                return Err(Error::new(
                    pos,
                    format!("`{what}` is only allowed at the top level of a file"),
                )
                .with_help(format!("move the `{what}` out of the enclosing `{{ }}`")));
            }
            Ok(())
        };
        let kind = match word.as_str() {
            "param" | "input" | "let" | "set" | "report" => {
                if word == "param" || word == "input" {
                    top_level_only(self, word)?;
                }
                let name = self.name("a name")?;
                let value = if word == "report" && !self.is(Punct::Assign) {
                    // `report lo` reports the register `lo` under its own name.
                    Expr {
                        kind: ExprKind::Ident(name.text.clone()),
                        pos: name.pos,
                    }
                } else {
                    if !self.eat(Punct::Assign) {
                        return Err(self
                            .unexpected(self.peek(), "`=`")
                            .with_help(format!("write `{word} {} = value`", name.text)));
                    }
                    self.expr(Mode::Full)?
                };
                match word.as_str() {
                    "param" => StmtKind::Param { name, value },
                    "input" => StmtKind::Input { name, value },
                    "let" => StmtKind::Let { name, value },
                    "set" => StmtKind::Set { name, value },
                    _ => StmtKind::Report { name, value },
                }
            }
            "image" | "table" | "kernel" | "separable" | "texture" => {
                let kind = DefKind::from_keyword(word).expect("definition keyword");
                let name = self.name(&format!("a name for the {word}"))?;
                if !self.eat(Punct::Assign) {
                    return Err(self.unexpected(self.peek(), "`=`").with_help(format!(
                        "a definition reads `{word} {} = {}`",
                        name.text,
                        match kind {
                            DefKind::Image => "new 256 256",
                            DefKind::Table => "table 256 luminance { x }",
                            DefKind::Kernel => "kernel 3 1 luminance [-0.5 0 0.5]",
                            DefKind::Separable =>
                                "separable 3 3 luminance row [1 2 1] column [1 2 1]",
                            DefKind::Texture => "texture 2d 64 64 rgba { u, v, 0, 1 }",
                        }
                    )));
                }
                let braces = if kind == DefKind::Image {
                    Braces::Block
                } else {
                    Braces::Body
                };
                StmtKind::Define {
                    kind,
                    name,
                    args: self.args(braces)?,
                }
            }
            "for" => {
                let var = self.name("a loop variable")?;
                if !self.is_word("in") {
                    return Err(self
                        .unexpected(self.peek(), "`in`")
                        .with_help("write `for k in 0..8 { … }` or `for w in list { … }`"));
                }
                self.bump();
                let iter_pos = self.peek().pos;
                let iter = self.iter()?;
                StmtKind::For {
                    var,
                    iter,
                    iter_pos,
                    body: self.block()?,
                }
            }
            "if" => {
                let mut arms = vec![(self.expr(Mode::Full)?, self.block()?)];
                let mut otherwise = None;
                loop {
                    // `else` may follow the `}` on the same line or on the next.
                    let mut j = self.i;
                    while self.toks[j].tok == Tok::Newline {
                        j += 1;
                    }
                    if !matches!(&self.toks[j].tok, Tok::Ident(s) if s == "else") {
                        break;
                    }
                    self.i = j + 1;
                    if self.is_word("if") {
                        self.bump();
                        arms.push((self.expr(Mode::Full)?, self.block()?));
                    } else {
                        otherwise = Some(self.block()?);
                        break;
                    }
                }
                StmtKind::If { arms, otherwise }
            }
            "else" => {
                return Err(Error::new(pos, "`else` without an `if`")
                    .with_help("`else` must follow the `}` of an `if` block"));
            }
            "stage" => {
                let t = self.peek();
                let Tok::Str(label) = &t.tok else {
                    return Err(self
                        .unexpected(t, "a stage label in quotes")
                        .with_help("write `stage \"Stage 1: normals\" { … }`"));
                };
                self.bump();
                StmtKind::Stage {
                    label: label.clone(),
                    body: self.block()?,
                }
            }
            "when" => {
                let cond = self.expr(Mode::Full)?;
                let body = self.block()?;
                // `else` may follow on the same line or the next (as after `if`): say why not.
                let mut j = self.i;
                while self.toks[j].tok == Tok::Newline {
                    j += 1;
                }
                if matches!(&self.toks[j].tok, Tok::Ident(s) if s == "else") {
                    self.i = j; // recovery skips the `else` line, not just this one
                    return Err(Error::new(self.toks[j].pos, "`when` has no `else`").with_help(
                        "write a second block with the opposite condition: `when not (…) { … }`",
                    ));
                }
                StmtKind::When { cond, body }
            }
            "def" => {
                let name = self.name("a name for the def")?;
                if !self.is(Punct::LParen) {
                    return Err(self.unexpected(self.peek(), "`(`").with_help(format!(
                        "a def reads `def {}(a, b) = expression` (`def {}() = …` without parameters)",
                        name.text, name.text
                    )));
                }
                let open = self.bump().pos;
                self.skip_nl.push((true, Punct::RParen));
                let mut params = Vec::new();
                while !self.is(Punct::RParen) && self.peek().tok != Tok::Eof {
                    params.push(self.name("a parameter name")?);
                    if !self.eat(Punct::Comma) {
                        break;
                    }
                }
                self.close(Punct::RParen, open)?;
                self.skip_nl.pop();
                if !self.eat(Punct::Assign) {
                    let list: Vec<&str> = params.iter().map(|p| p.text.as_str()).collect();
                    return Err(self.unexpected(self.peek(), "`=`").with_help(format!(
                        "write `def {}({}) = expression`",
                        name.text,
                        list.join(", ")
                    )));
                }
                let body = self.expr(Mode::Full)?;
                let end = self.toks[self.i.saturating_sub(1)].pos;
                StmtKind::Def {
                    name,
                    params,
                    body: Rc::new(body),
                    end,
                }
            }
            "block" => {
                top_level_only(self, "block")?;
                let name = self.name("a block name")?;
                let mut params = Vec::new();
                if self.is(Punct::LParen) {
                    let open = self.bump().pos;
                    self.skip_nl.push((true, Punct::RParen));
                    while !self.is(Punct::RParen) && self.peek().tok != Tok::Eof {
                        params.push(self.name("a parameter name")?);
                        if !self.eat(Punct::Comma) {
                            break;
                        }
                    }
                    self.close(Punct::RParen, open)?;
                    self.skip_nl.pop();
                }
                StmtKind::BlockDef {
                    name,
                    params,
                    body: self.block()?,
                }
            }
            "call" => {
                let name = self.name("the name of a block")?;
                let args = if self.is(Punct::LParen) {
                    self.call_args()?
                } else {
                    Vec::new()
                };
                StmtKind::Call { name, args }
            }
            "use" => {
                let t = self.peek();
                let Tok::Str(path) = &t.tok else {
                    return Err(self
                        .unexpected(t, "a file name in quotes")
                        .with_help("write `use \"common.pipe\"`"));
                };
                self.bump();
                StmtKind::Use { path: path.clone() }
            }
            "assert" => {
                let cond = self.expr(Mode::Full)?;
                let message = match &self.peek().tok {
                    Tok::Str(s) => {
                        self.bump();
                        Some(s.clone())
                    }
                    _ => None,
                };
                StmtKind::Assert { cond, message }
            }
            // glPixelMap's values are a table body: `pixel_map r_to_r 256 { x * x }`.
            "pixel_map" => StmtKind::Command {
                keyword,
                args: self.args(Braces::Body)?,
            },
            w if names::STATEMENTS.contains(&w) => StmtKind::Command {
                keyword,
                args: self.args(Braces::None)?,
            },
            w => {
                let next = &self.peek().tok;
                let help = if *next == Tok::Punct(Punct::Assign) {
                    format!("to define a compile-time value write `let {w} = …`")
                } else if *next == Tok::Punct(Punct::LParen) {
                    format!("to run a block write `call {w}(…)`")
                } else {
                    names::did_you_mean(w, names::STATEMENTS.iter().copied())
                        .unwrap_or_else(|| "see docs/language.md for the statements".into())
                };
                return Err(Error::new(pos, format!("unknown statement `{w}`")).with_help(help));
            }
        };
        let t = self.peek();
        if !matches!(
            t.tok,
            Tok::Newline | Tok::Eof | Tok::Punct(Punct::Semi | Punct::RBrace)
        ) {
            return Err(self
                .unexpected(t, "the end of the statement")
                .with_help("one statement per line (or separate them with `;`)"));
        }
        Ok(Stmt { kind, pos })
    }

    fn name(&mut self, what: &str) -> PRes<Name> {
        let t = self.peek();
        match &t.tok {
            Tok::Ident(s) => {
                self.bump();
                Ok(Name {
                    text: s.clone(),
                    pos: t.pos,
                })
            }
            _ => Err(self.unexpected(t, what)),
        }
    }

    /// `{ statements }`.
    fn block(&mut self) -> PRes<Block> {
        let t = self.peek();
        if t.tok != Tok::Punct(Punct::LBrace) {
            return Err(self
                .unexpected(t, "`{`")
                .with_help("a block of statements goes in `{ … }`"));
        }
        let open = t.pos;
        self.enter(open)?;
        self.bump();
        self.skip_nl.push((false, Punct::RBrace));
        self.block_depth += 1;
        let body = self.statements(true);
        self.block_depth -= 1;
        self.close(Punct::RBrace, open)?;
        self.skip_nl.pop();
        self.leave();
        Ok(Rc::new(body))
    }

    /// The space-separated arguments of a command, up to the end of the statement.
    fn args(&mut self, braces: Braces) -> PRes<Vec<Arg>> {
        let mut out = Vec::new();
        loop {
            let t = self.peek();
            let pos = t.pos;
            match &t.tok {
                Tok::Newline | Tok::Eof | Tok::Punct(Punct::Semi | Punct::RBrace) => break,
                Tok::Punct(Punct::LBrace) => {
                    let kind = match braces {
                        Braces::Body => ArgKind::Body(self.body()?),
                        Braces::Block => ArgKind::Block(self.block()?),
                        Braces::None => {
                            return Err(Error::new(pos, "unexpected `{`").with_help(
                                "only definitions, loops, `if`, `stage` and `block` take `{ … }`",
                            ));
                        }
                    };
                    out.push(Arg { kind, pos });
                }
                Tok::Str(s) => {
                    self.bump();
                    out.push(Arg {
                        kind: ArgKind::Str(s.clone()),
                        pos,
                    });
                }
                _ if starts_value(&t.tok) => out.push(Arg {
                    kind: ArgKind::Expr(self.expr(Mode::Arg)?),
                    pos,
                }),
                _ => return Err(self.unexpected(t, "an argument")),
            }
        }
        Ok(out)
    }

    /// `{ e1, e2, … }`.
    fn body(&mut self) -> PRes<Vec<Expr>> {
        let open = self.peek().pos;
        self.enter(open)?;
        self.bump();
        self.skip_nl.push((true, Punct::RBrace));
        let mut exprs = Vec::new();
        while !self.is(Punct::RBrace) && self.peek().tok != Tok::Eof {
            exprs.push(self.expr(Mode::Full)?);
            if !self.eat(Punct::Comma) && !self.is(Punct::RBrace) {
                return Err(self
                    .unexpected(self.peek(), "`,` or `}`")
                    .with_help("a body lists one expression per component: `{ u, v, 0, 1 }`"));
            }
        }
        self.close(Punct::RBrace, open)?;
        self.skip_nl.pop();
        self.leave();
        Ok(exprs)
    }

    /// What a `for` or a reduction iterates over: `lo..hi [step s]`, `lo..=hi [step s]` or a
    /// list expression.
    fn iter(&mut self) -> PRes<Iter> {
        let first = self.expr(Mode::Full)?;
        if !(self.is(Punct::DotDot) || self.is(Punct::DotDotEq)) {
            return Ok(Iter::List(first));
        }
        let inclusive = self.bump().tok == Tok::Punct(Punct::DotDotEq);
        let hi = self.expr(Mode::Full)?;
        let step = if self.is_word("step") {
            self.bump();
            Some(self.expr(Mode::Full)?)
        } else {
            None
        };
        Ok(Iter::Range {
            lo: first,
            hi,
            inclusive,
            step,
        })
    }

    /// `name( … )` in an expression: a function call, or a reduction
    /// `sum(var in iter: body)` (likewise `min`, `max`), told apart by `var in`.
    fn call_expr(&mut self, name: &str, pos: Pos) -> PRes<Expr> {
        let open = self.bump().pos;
        self.skip_nl.push((true, Punct::RParen));
        let reduction = matches!(self.peek().tok, Tok::Ident(_))
            && matches!(&self.peek2().tok, Tok::Ident(w) if w == "in");
        if !reduction {
            let args = self.args_to_paren(open)?;
            return Ok(Expr {
                kind: ExprKind::Call {
                    name: name.to_string(),
                    args,
                },
                pos,
            });
        }
        let Some(op) = Reduction::from_name(name) else {
            return Err(Error::new(
                pos,
                format!("`{name}(… in …: …)` is not a reduction"),
            )
            .with_help(
                "only `sum`, `min` and `max` reduce over a list or range: `sum(k in 0..n: f(k))`",
            ));
        };
        let var = self.name("a variable")?;
        self.bump(); // `in`
        let iter_pos = self.peek().pos;
        let iter = self.iter()?;
        if !self.eat(Punct::Colon) {
            return Err(self.unexpected(self.peek(), "`:`").with_help(format!(
                "a reduction reads `{name}({v} in LIST: expression)` or `{name}({v} in A..B: expression)`",
                v = var.text
            )));
        }
        let body = self.expr(Mode::Full)?;
        self.close(Punct::RParen, open)?;
        self.skip_nl.pop();
        Ok(Expr {
            kind: ExprKind::Reduce(Box::new(Reduce {
                op,
                var,
                iter,
                iter_pos,
                body,
            })),
            pos,
        })
    }

    /// `( e1, e2, … )` after a block name.
    fn call_args(&mut self) -> PRes<Vec<Expr>> {
        let open = self.bump().pos;
        self.skip_nl.push((true, Punct::RParen));
        self.args_to_paren(open)
    }

    /// The arguments after an opening `(` (already consumed, `open`), through its `)`.
    fn args_to_paren(&mut self, open: Pos) -> PRes<Vec<Expr>> {
        let mut args = Vec::new();
        while !self.is(Punct::RParen) && self.peek().tok != Tok::Eof {
            args.push(self.expr(Mode::Full)?);
            if !self.eat(Punct::Comma) && !self.is(Punct::RParen) {
                return Err(self.unexpected(self.peek(), "`,` or `)`"));
            }
        }
        self.close(Punct::RParen, open)?;
        self.skip_nl.pop();
        Ok(args)
    }

    // ---- expressions: or < and < not < comparison < + - < * / < unary - < ^ < postfix ------

    fn expr(&mut self, m: Mode) -> PRes<Expr> {
        self.enter(self.peek().pos)?;
        let e = self.or(m);
        self.leave();
        e
    }

    fn or(&mut self, m: Mode) -> PRes<Expr> {
        let mut l = self.and(m)?;
        while self.is_word("or") {
            let pos = self.bump().pos;
            self.operator(pos)?;
            let r = self.and(m)?;
            l = bin(BinOp::Or, l, r);
        }
        Ok(l)
    }

    fn and(&mut self, m: Mode) -> PRes<Expr> {
        let mut l = self.not(m)?;
        while self.is_word("and") {
            let pos = self.bump().pos;
            self.operator(pos)?;
            let r = self.not(m)?;
            l = bin(BinOp::And, l, r);
        }
        Ok(l)
    }

    fn not(&mut self, m: Mode) -> PRes<Expr> {
        if self.is_word("not") && starts_value(&self.peek2().tok) {
            let pos = self.bump().pos;
            self.enter(pos)?;
            let e = self.not(m)?;
            self.leave();
            return Ok(Expr {
                kind: ExprKind::Not(Box::new(e)),
                pos,
            });
        }
        self.cmp(m)
    }

    fn cmp(&mut self, m: Mode) -> PRes<Expr> {
        let l = self.add(m)?;
        let Some(op) = cmp_op(&self.peek().tok) else {
            return Ok(l);
        };
        let pos = self.bump().pos;
        self.operator(pos)?;
        let r = self.add(m)?;
        if cmp_op(&self.peek().tok).is_some() {
            return Err(Error::new(self.peek().pos, "comparisons cannot be chained")
                .with_help("combine them with `and`: `a < b and b < c`"));
        }
        Ok(bin(op, l, r))
    }

    /// In an argument list, `a -b` is two arguments: a sign with a space before it and none
    /// after begins a new one.
    fn sign_is_binary(&self, m: Mode) -> bool {
        m == Mode::Full || !self.peek().space_before || self.peek2().space_before
    }

    fn add(&mut self, m: Mode) -> PRes<Expr> {
        let mut l = self.mul(m)?;
        loop {
            let op = match self.peek().tok {
                Tok::Punct(Punct::Plus) => BinOp::Add,
                Tok::Punct(Punct::Minus) => BinOp::Sub,
                _ => break,
            };
            if !self.sign_is_binary(m) {
                break;
            }
            let pos = self.bump().pos;
            self.operator(pos)?;
            let r = self.mul(m)?;
            l = bin(op, l, r);
        }
        Ok(l)
    }

    fn mul(&mut self, m: Mode) -> PRes<Expr> {
        let mut l = self.unary(m)?;
        loop {
            let op = match self.peek().tok {
                Tok::Punct(Punct::Star) => BinOp::Mul,
                Tok::Punct(Punct::Slash) => BinOp::Div,
                _ => break,
            };
            let pos = self.bump().pos;
            self.operator(pos)?;
            let r = self.unary(m)?;
            l = bin(op, l, r);
        }
        Ok(l)
    }

    /// `-x` binds looser than `^`: `-2^2` is −4.
    fn unary(&mut self, m: Mode) -> PRes<Expr> {
        let neg = match self.peek().tok {
            Tok::Punct(Punct::Minus) => true,
            Tok::Punct(Punct::Plus) => false,
            _ => return self.pow(m),
        };
        let pos = self.bump().pos;
        self.enter(pos)?;
        let e = self.unary(m)?;
        self.leave();
        Ok(if neg {
            Expr {
                kind: ExprKind::Neg(Box::new(e)),
                pos,
            }
        } else {
            e
        })
    }

    /// `^` is right-associative and its exponent may carry a sign: `2^-1`, `2^3^2` = 2^9.
    fn pow(&mut self, m: Mode) -> PRes<Expr> {
        let base = self.postfix(m)?;
        if !self.is(Punct::Caret) {
            return Ok(base);
        }
        let pos = self.bump().pos;
        self.operator(pos)?;
        self.enter(pos)?;
        let exp = self.unary(m)?;
        self.leave();
        Ok(bin(BinOp::Pow, base, exp))
    }

    fn postfix(&mut self, m: Mode) -> PRes<Expr> {
        let mut e = self.primary(m)?;
        loop {
            let t = self.peek();
            if t.tok != Tok::Punct(Punct::LBracket) || (m == Mode::Arg && t.space_before) {
                return Ok(e);
            }
            let open = self.bump().pos;
            self.skip_nl.push((true, Punct::RBracket));
            let index = self.expr(Mode::Full)?;
            self.close(Punct::RBracket, open)?;
            self.skip_nl.pop();
            let pos = e.pos;
            e = Expr {
                kind: ExprKind::Index(Box::new(e), Box::new(index)),
                pos,
            };
        }
    }

    fn primary(&mut self, m: Mode) -> PRes<Expr> {
        let t = self.peek();
        let pos = t.pos;
        match &t.tok {
            Tok::Num(v) => {
                self.bump();
                Ok(Expr {
                    kind: ExprKind::Num(*v),
                    pos,
                })
            }
            Tok::Ident(name) => {
                self.bump();
                let next = self.peek();
                if next.tok == Tok::Punct(Punct::LParen) && (m == Mode::Full || !next.space_before)
                {
                    return self.call_expr(name, pos);
                }
                Ok(Expr {
                    kind: ExprKind::Ident(name.clone()),
                    pos,
                })
            }
            Tok::Punct(Punct::LParen) => {
                self.bump();
                self.skip_nl.push((true, Punct::RParen));
                let e = self.expr(Mode::Full)?;
                self.close(Punct::RParen, pos)?;
                self.skip_nl.pop();
                Ok(e)
            }
            Tok::Punct(Punct::LBracket) => self.list(),
            Tok::Str(_) => Err(Error::new(pos, "a string is not a value here")
                .with_help("strings are only file names and labels")),
            _ => Err(self.unexpected(t, "a value")),
        }
    }

    /// `[ … ]`: values separated by spaces, rows by commas (see `ExprKind::List`).
    fn list(&mut self) -> PRes<Expr> {
        let open = self.bump().pos;
        self.skip_nl.push((true, Punct::RBracket));
        let mut rows: Vec<Vec<Expr>> = vec![Vec::new()];
        let mut commas = false;
        loop {
            let t = self.peek();
            match &t.tok {
                Tok::Punct(Punct::RBracket) => {
                    self.bump();
                    break;
                }
                Tok::Punct(Punct::Comma) => {
                    if rows.last().is_some_and(Vec::is_empty) {
                        return Err(Error::new(t.pos, "empty entry in a list")
                            .with_help("remove the extra `,`"));
                    }
                    self.bump();
                    commas = true;
                    rows.push(Vec::new());
                }
                Tok::Eof => {
                    return Err(
                        Error::new(open, "unclosed `[`").with_help("close the list with `]`")
                    );
                }
                tok if starts_value(tok) => {
                    let e = self.expr(Mode::Arg)?;
                    rows.last_mut().expect("a row").push(e);
                }
                _ => return Err(self.unexpected(t, "a value, `,` or `]`")),
            }
        }
        self.skip_nl.pop();
        if rows.len() > 1 && rows.last().is_some_and(Vec::is_empty) {
            rows.pop(); // a trailing comma
        }
        if rows.len() == 1 && rows[0].is_empty() {
            rows.clear();
        }
        Ok(Expr {
            kind: ExprKind::List { rows, commas },
            pos: open,
        })
    }
}

fn bin(op: BinOp, l: Expr, r: Expr) -> Expr {
    let pos = l.pos;
    Expr {
        kind: ExprKind::Bin(op, Box::new(l), Box::new(r)),
        pos,
    }
}

fn starts_value(t: &Tok) -> bool {
    matches!(
        t,
        Tok::Num(_)
            | Tok::Ident(_)
            | Tok::Punct(Punct::LParen | Punct::LBracket | Punct::Minus | Punct::Plus)
    )
}

fn cmp_op(t: &Tok) -> Option<BinOp> {
    Some(match t {
        Tok::Punct(Punct::Lt) => BinOp::Lt,
        Tok::Punct(Punct::Le) => BinOp::Le,
        Tok::Punct(Punct::Gt) => BinOp::Gt,
        Tok::Punct(Punct::Ge) => BinOp::Ge,
        Tok::Punct(Punct::EqEq) => BinOp::Eq,
        Tok::Punct(Punct::Ne) => BinOp::Ne,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lang::lexer::lex;

    fn parse_ok(src: &str) -> Vec<Stmt> {
        let (toks, errs) = lex(src, 0);
        assert!(errs.is_empty(), "{errs:?}");
        let (stmts, errs) = parse(&toks);
        assert!(errs.is_empty(), "{src}: {errs:?}");
        stmts
    }

    fn parse_err(src: &str) -> Error {
        let (toks, mut lex_errs) = lex(src, 0);
        let (_, errs) = parse(&toks);
        lex_errs.extend(errs);
        lex_errs
            .into_iter()
            .next()
            .unwrap_or_else(|| panic!("{src}: expected an error"))
    }

    /// The expression of `let x = …`, rendered with explicit parentheses.
    fn shape(src: &str) -> String {
        let stmts = parse_ok(&format!("let x = {src}"));
        let StmtKind::Let { value, .. } = &stmts[0].kind else {
            panic!()
        };
        render(value)
    }

    fn render(e: &Expr) -> String {
        match &e.kind {
            ExprKind::Num(v) => format!("{v}"),
            ExprKind::Ident(s) => s.clone(),
            ExprKind::Neg(a) => format!("(-{})", render(a)),
            ExprKind::Not(a) => format!("(not {})", render(a)),
            ExprKind::Bin(op, a, b) => format!("({} {op:?} {})", render(a), render(b)),
            ExprKind::Call { name, args } => {
                format!(
                    "{name}({})",
                    args.iter().map(render).collect::<Vec<_>>().join(", ")
                )
            }
            ExprKind::Index(a, i) => format!("{}[{}]", render(a), render(i)),
            ExprKind::List { rows, .. } => format!(
                "[{}]",
                rows.iter()
                    .map(|r| r.iter().map(render).collect::<Vec<_>>().join(" "))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            ExprKind::Reduce(r) => {
                let Reduce {
                    op,
                    var,
                    iter,
                    body,
                    ..
                } = &**r;
                let iter = match iter {
                    Iter::Range {
                        lo,
                        hi,
                        inclusive,
                        step,
                    } => format!(
                        "{}{}{}{}",
                        render(lo),
                        if *inclusive { "..=" } else { ".." },
                        render(hi),
                        step.as_ref()
                            .map(|s| format!(" step {}", render(s)))
                            .unwrap_or_default()
                    ),
                    Iter::List(l) => render(l),
                };
                format!("{}({} in {iter}: {})", op.name(), var.text, render(body))
            }
        }
    }

    /// The arguments of a one-line command, each rendered.
    fn args(src: &str) -> Vec<String> {
        let stmts = parse_ok(src);
        let StmtKind::Command { args, .. } = &stmts[0].kind else {
            panic!("{src}")
        };
        args.iter()
            .map(|a| match &a.kind {
                ArgKind::Expr(e) => render(e),
                ArgKind::Str(s) => format!("{s:?}"),
                ArgKind::Body(b) => format!("{{{}}}", b.len()),
                ArgKind::Block(b) => format!("{{{} stmts}}", b.len()),
            })
            .collect()
    }

    #[test]
    fn precedence_and_associativity() {
        assert_eq!(shape("1 + 2 * 3"), "(1 Add (2 Mul 3))");
        assert_eq!(shape("1 - 2 - 3"), "((1 Sub 2) Sub 3)");
        assert_eq!(shape("-2^2"), "(-(2 Pow 2))");
        assert_eq!(shape("2^3^2"), "(2 Pow (3 Pow 2))");
        assert_eq!(shape("2^-1"), "(2 Pow (-1))");
        assert_eq!(shape("-a * b"), "((-a) Mul b)");
        assert_eq!(
            shape("a < b + 1 and not c or d"),
            "(((a Lt (b Add 1)) And (not c)) Or d)"
        );
        assert_eq!(shape("w[0][1] + len(w)"), "(w[0][1] Add len(w))");
        assert_eq!(shape("(1 +\n 2)"), "(1 Add 2)");
        assert_eq!(shape("f (x)"), "f(x)");
    }

    #[test]
    fn spaces_separate_arguments() {
        assert_eq!(args("raster_pos 3 -2"), ["3", "(-2)"]);
        assert_eq!(
            args("raster_pos 3 - 2 size-1"),
            ["(3 Sub 2)", "(size Sub 1)"]
        );
        assert_eq!(
            args("copy 0 0 size / 2 (size -1)"),
            ["0", "0", "(size Div 2)", "(size Sub 1)"]
        );
        assert_eq!(args("draw f (x) w [0]"), ["f", "x", "w", "[0]"]);
        assert_eq!(args("draw sqrt(x) w[0]"), ["sqrt(x)", "w[0]"]);
        assert_eq!(
            args("save fb \"out.png\" bits 8"),
            ["fb", "\"out.png\"", "bits", "8"]
        );
    }

    #[test]
    fn lists_rows_and_line_breaks() {
        assert_eq!(shape("[1 -1]"), "[1 (-1)]");
        assert_eq!(shape("[1 - 1]"), "[(1 Sub 1)]");
        assert_eq!(shape("[0 0 0 1, 1 1 1 1,]"), "[0 0 0 1, 1 1 1 1]");
        assert_eq!(shape("[[0.5, 1], [2, 3]]"), "[[0.5, 1], [2, 3]]");
        assert_eq!(shape("[\n 1 2\n 3\n]"), "[1 2 3]");
        assert_eq!(shape("[]"), "[]");
    }

    #[test]
    fn statements_and_blocks() {
        let stmts = parse_ok(
            "param size = 256\nfor k in 0..=3 { draw h; copy 0 0 1 1 }\nif a { } else if b { }\nelse { draw x }\n\
             block blur(img, n) { call other }\ncall blur(h, 3)\nuse \"x.pipe\"\nstage \"s\" { }\n\
             table t = table 4 rgba { x, x,\n 0, 1 } scale 1 1 1 1\nimage h = waves 8 8 { wave 1 2 3 4 }\nassert size > 0 \"too small\"",
        );
        assert_eq!(stmts.len(), 10);
        let StmtKind::For {
            iter: Iter::Range {
                inclusive: true, ..
            },
            body,
            ..
        } = &stmts[1].kind
        else {
            panic!()
        };
        assert_eq!(body.len(), 2);
        let StmtKind::If { arms, otherwise } = &stmts[2].kind else {
            panic!()
        };
        assert_eq!(
            (arms.len(), otherwise.as_ref().map(|b| b.len())),
            (2, Some(1))
        );
        let StmtKind::Define { args, .. } = &stmts[7].kind else {
            panic!()
        };
        assert!(matches!(&args[3].kind, ArgKind::Body(b) if b.len() == 4));
        let StmtKind::Define { args, .. } = &stmts[8].kind else {
            panic!()
        };
        assert!(matches!(&args[3].kind, ArgKind::Block(b) if b.len() == 1));
        assert_eq!(
            stmts[3].pos,
            Pos {
                file: 0,
                line: 5,
                col: 1
            }
        );
    }

    #[test]
    fn reductions_are_told_from_calls_by_var_in() {
        assert_eq!(shape("max(a, b)"), "max(a, b)");
        assert_eq!(
            shape("sum(w in waves: abs(w[0]))"),
            "sum(w in waves: abs(w[0]))"
        );
        assert_eq!(
            shape("max(k in -r..=r step 2: k^2) + 1"),
            "(max(k in (-r)..=r step 2: (k Pow 2)) Add 1)"
        );
        assert_eq!(
            shape("min(\n k in [1 2]:\n k * 2\n)"),
            "min(k in [1 2]: (k Mul 2))"
        );
        // A reduction in an argument list touches its name like any call.
        assert_eq!(
            args("raster_pos sum(k in 0..3: k) 0"),
            ["sum(k in 0..3: k)", "0"]
        );
        let e = parse_err("let s = sum(k in 0..3 k)");
        assert_eq!((e.pos.col, e.msg.as_str()), (23, "expected `:`, found `k`"));
        let e = parse_err("let s = mean(k in 0..3: k)");
        assert_eq!(e.pos.col, 9);
        assert!(e.msg.contains("is not a reduction"), "{}", e.msg);
    }

    #[test]
    fn defs_and_whens_parse() {
        let stmts = parse_ok(
            "def sq(a) = a * a\ndef two() = 2\ndef f(a,\n b) = (sq(a) +\n b)\nwhen lo < 1 and hi > 2 { draw h\n when x { } }",
        );
        assert_eq!(stmts.len(), 4);
        let StmtKind::Def {
            name,
            params,
            body,
            end,
        } = &stmts[0].kind
        else {
            panic!()
        };
        assert_eq!((name.text.as_str(), params.len()), ("sq", 1));
        assert_eq!(render(body), "(a Mul a)");
        assert_eq!((end.line, end.col), (1, 17), "the body's last token");
        assert!(matches!(&stmts[1].kind, StmtKind::Def { params, .. } if params.is_empty()));
        let StmtKind::Def { body, end, .. } = &stmts[2].kind else {
            panic!()
        };
        assert_eq!(render(body), "(sq(a) Add b)");
        assert_eq!(
            (end.line, end.col),
            (5, 3),
            "a def may span lines inside brackets"
        );
        let StmtKind::When { cond, body } = &stmts[3].kind else {
            panic!()
        };
        assert_eq!(render(cond), "((lo Lt 1) And (hi Gt 2))");
        assert_eq!(body.len(), 2);
        let e = parse_err("when a { draw h } else { draw g }");
        assert_eq!((e.pos.col, e.msg.as_str()), (19, "`when` has no `else`"));
        let e = parse_err("when a { }\nelse { }");
        assert_eq!((e.pos.line, e.msg.as_str()), (2, "`when` has no `else`"));
        let (toks, _) = lex("when a { }\nelse { draw g }\ndraw h", 0);
        let (stmts, errs) = parse(&toks);
        assert_eq!(
            (stmts.len(), errs.len()),
            (1, 1),
            "the `else` line is skipped: {errs:?}"
        );
        let e = parse_err("def f = 1");
        assert_eq!((e.pos.col, e.msg.as_str()), (7, "expected `(`, found `=`"));
        let e = parse_err("def f(a) a");
        assert_eq!(e.msg, "expected `=`, found `a`");
        assert_eq!(e.help.as_deref(), Some("write `def f(a) = expression`"));
    }

    #[test]
    fn syntax_errors_are_located() {
        let e = parse_err("draw h\ncopy 0 0 )");
        assert_eq!((e.pos.line, e.pos.col), (2, 10));
        let e = parse_err("color_matrix [1 0 0\n0 1 0");
        assert_eq!(
            (e.pos.line, e.pos.col, e.msg.as_str()),
            (1, 14, "unclosed `[`")
        );
        let e = parse_err("for k in 0..4 {\n draw h\n");
        assert_eq!(
            (e.pos.line, e.pos.col, e.msg.as_str()),
            (1, 15, "unclosed `{`")
        );
        let e = parse_err("enabel blend");
        assert_eq!(e.msg, "unknown statement `enabel`");
        assert_eq!(e.help.as_deref(), Some("did you mean `enable`?"));
        let e = parse_err("let x = a < b < c");
        assert!(e.msg.contains("chained"));
        let e = parse_err("for k in 0..3 { param p = 1 }");
        assert!(e.msg.contains("top level"), "{}", e.msg);
        let e = parse_err(&format!("let x = {}1{}", "(".repeat(200), ")".repeat(200)));
        assert!(e.msg.contains("nested too deeply"));
    }

    #[test]
    fn several_errors_are_collected() {
        let (toks, _) = lex(
            "draw )\ncopy 0 0 1 1\nlet = 3\nfor k in 0..2 { copy ( }\ndraw h",
            0,
        );
        let (stmts, errs) = parse(&toks);
        assert_eq!(errs.len(), 3, "{errs:?}");
        assert_eq!(
            stmts.len(),
            3,
            "copy, the loop (without its broken body statement) and the final draw survive"
        );
    }
}
