//! Printing the VM's expressions in the language's syntax, with as few parentheses as their
//! meaning allows: what run-time errors and `explain` show, and what the language's printer
//! writes into a program. Parsing the text gives the same tree.

use super::expr::{BinOp, Expr, Query};
use std::fmt::Write;

/// A number as the language writes it: whole numbers without a fraction, others in Rust's
/// shortest round-trip form (`0.1`, `1e-7`), so that reading it back gives the same f64.
pub fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    }
}

// Precedence levels, loosest first; an operand is parenthesised when it binds looser than its
// position requires.
const OR: u8 = 1;
const AND: u8 = 2;
const CMP: u8 = 4;
const ADD: u8 = 5;
const MUL: u8 = 6;
const UNARY: u8 = 7;
const ATOM: u8 = 9;

fn prec(e: &Expr) -> u8 {
    match e {
        Expr::Lit(v) if *v < 0.0 => UNARY,
        Expr::Lit(_) | Expr::Var(_) | Expr::Query(_) | Expr::Call(..) | Expr::Select(..) => ATOM,
        Expr::Neg(_) => UNARY,
        Expr::Bin(op, ..) => match op {
            BinOp::Or => OR,
            BinOp::And => AND,
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne => CMP,
            BinOp::Add | BinOp::Sub => ADD,
            BinOp::Mul | BinOp::Div => MUL,
            BinOp::Pow => 8,
        },
    }
}

/// An expression in the language's syntax with as few parentheses as its meaning allows.
pub fn print_expr(e: &Expr) -> String {
    let mut s = String::new();
    write_expr(&mut s, e, 0);
    s
}

fn write_expr(out: &mut String, e: &Expr, min: u8) {
    let p = prec(e);
    if p < min {
        out.push('(');
    }
    match e {
        Expr::Lit(v) => out.push_str(&fmt_num(*v)),
        Expr::Var(c) => {
            let _ = write!(out, "{c}");
        }
        Expr::Query(q) => write_query(out, q),
        Expr::Neg(a) => {
            out.push('-');
            write_expr(out, a, UNARY);
        }
        Expr::Bin(op, a, b) => {
            let (lmin, rmin) = match op {
                BinOp::Pow => (ATOM, UNARY), // right-associative; the exponent may be signed
                BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne => (ADD, ADD),
                _ => (p, p + 1),
            };
            write_expr(out, a, lmin);
            let _ = write!(out, " {} ", op.text());
            write_expr(out, b, rmin);
        }
        Expr::Call(f, args) => {
            out.push_str(f.name());
            write_args(out, args.iter());
        }
        Expr::Select(c, a, b) => {
            out.push_str("select");
            write_args(out, [&**c, &**a, &**b].into_iter());
        }
    }
    if p < min {
        out.push(')');
    }
}

fn write_args<'a>(out: &mut String, args: impl Iterator<Item = &'a Expr>) {
    out.push('(');
    for (k, a) in args.enumerate() {
        if k > 0 {
            out.push_str(", ");
        }
        write_expr(out, a, 0);
    }
    out.push(')');
}

fn component(c: usize) -> &'static str {
    ["r", "g", "b", "a"].get(c).copied().unwrap_or("?")
}

fn write_query(out: &mut String, q: &Query) {
    match q {
        Query::MinmaxMin(c) => {
            let _ = write!(out, "minmax_min({})", component(*c));
        }
        Query::MinmaxMax(c) => {
            let _ = write!(out, "minmax_max({})", component(*c));
        }
        Query::Histogram { component: c, bin } => {
            let _ = write!(out, "histogram({}, {})", component(*c), print_expr(bin));
        }
        Query::Register(n) => out.push_str(n),
        Query::ImageWidth(n) => {
            let _ = write!(out, "width({n})");
        }
        Query::ImageHeight(n) => {
            let _ = write!(out, "height({n})");
        }
        Query::Pixel {
            image,
            x,
            y,
            component: c,
        } => {
            let _ = write!(
                out,
                "pixel({image}, {}, {}, {})",
                print_expr(x),
                print_expr(y),
                component(*c)
            );
        }
    }
}
