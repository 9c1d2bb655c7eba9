//! Scalar expressions that the VM evaluates on the host.
//!
//! The language front end folds everything it can at expansion time (params, loop variables,
//! arithmetic on constants). What is left are expressions that read *run-time results* — the
//! minmax or histogram of an earlier draw, the size of an image — or that depend on a table's or
//! kernel's normalised coordinate (`x`; `u`,`v`,`w`; `i`,`j`). Those are evaluated by the VM when
//! the instruction runs, exactly as a 2000-era host read back `glGetMinmax` and computed the next
//! `glPixelTransfer` arguments. No expression is ever evaluated per pixel of an image.

use std::fmt;

/// A scalar expression tree. Literals are f64.
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    Lit(f64),
    /// A coordinate variable of a table/kernel/texture body: `x`, `u`, `v`, `w`, `i`, `j`.
    Var(Coord),
    /// A value read back from the VM at run time.
    Query(Query),
    Neg(Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
    Call(Func, Vec<Expr>),
    /// `if c then a else b` — c is true when non-zero.
    Select(Box<Expr>, Box<Expr>, Box<Expr>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Coord {
    /// Table coordinate in [0,1]: entry k of a width-W table has x = k/(W−1) (x = 0 for W = 1).
    X,
    /// Texture coordinates in [0,1], texel centres: u = (k+0.5)/W.
    U,
    V,
    W,
    /// Kernel tap offsets from the filter centre (⌊W/2⌋, ⌊H/2⌋), integers.
    I,
    J,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    And,
    Or,
}

impl BinOp {
    /// The operator as the language writes it.
    pub fn text(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Pow => "^",
            BinOp::Lt => "<",
            BinOp::Le => "<=",
            BinOp::Gt => ">",
            BinOp::Ge => ">=",
            BinOp::Eq => "==",
            BinOp::Ne => "!=",
            BinOp::And => "and",
            BinOp::Or => "or",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Atan2,
    Exp,
    Log,
    Sqrt,
    Abs,
    Min,
    Max,
    Clamp,
    Floor,
    Ceil,
    Round,
    Sign,
}

impl Func {
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Asin => "asin",
            Func::Acos => "acos",
            Func::Atan => "atan",
            Func::Atan2 => "atan2",
            Func::Exp => "exp",
            Func::Log => "log",
            Func::Sqrt => "sqrt",
            Func::Abs => "abs",
            Func::Min => "min",
            Func::Max => "max",
            Func::Clamp => "clamp",
            Func::Floor => "floor",
            Func::Ceil => "ceil",
            Func::Round => "round",
            Func::Sign => "sign",
        }
    }
    /// Number of arguments the function takes.
    pub fn arity(self) -> usize {
        match self {
            Func::Atan2 | Func::Min | Func::Max => 2,
            Func::Clamp => 3,
            _ => 1,
        }
    }
    pub fn from_name(s: &str) -> Option<Func> {
        use Func::*;
        Some(match s {
            "sin" => Sin,
            "cos" => Cos,
            "tan" => Tan,
            "asin" => Asin,
            "acos" => Acos,
            "atan" => Atan,
            "atan2" => Atan2,
            "exp" => Exp,
            "log" => Log,
            "sqrt" => Sqrt,
            "abs" => Abs,
            "min" => Min,
            "max" => Max,
            "clamp" => Clamp,
            "floor" => Floor,
            "ceil" => Ceil,
            "round" => Round,
            "sign" => Sign,
            _ => return None,
        })
    }
}

/// Results of earlier instructions that an expression may read.
#[derive(Clone, Debug, PartialEq)]
pub enum Query {
    /// Minimum of component `c` (0..4 = R,G,B,A) seen by MINMAX since its last reset, as a value in [0,1]
    /// (or unclamped in float profiles). Before any minmax draw this is an error.
    MinmaxMin(usize),
    MinmaxMax(usize),
    /// Count in histogram bin `bin` of component `c`.
    Histogram {
        component: usize,
        bin: Box<Expr>,
    },
    /// A run-time register set by `Instr::Let`.
    Register(String),
    /// Width / height of a named image.
    ImageWidth(String),
    ImageHeight(String),
    /// The value, in [0,1] (float profiles: as stored), of pixel (x, y) component c of an image —
    /// the host's glReadPixels of one pixel.
    Pixel {
        image: String,
        x: Box<Expr>,
        y: Box<Expr>,
        component: usize,
    },
}

/// Run-time values an expression can see.
pub trait Env {
    fn coord(&self, c: Coord) -> Option<f64>;
    fn query(&self, q: &Query, eval: &dyn Fn(&Expr) -> Result<f64, String>) -> Result<f64, String>;
}

/// An environment with nothing in it: constants only.
pub struct NoEnv;
impl Env for NoEnv {
    fn coord(&self, _: Coord) -> Option<f64> {
        None
    }
    fn query(&self, q: &Query, _: &dyn Fn(&Expr) -> Result<f64, String>) -> Result<f64, String> {
        Err(format!("{q} is only known when the program runs"))
    }
}

/// Coordinates for table/kernel/texture bodies, over another environment for queries.
pub struct CoordEnv<'a> {
    pub base: &'a dyn Env,
    pub vals: [Option<f64>; 6],
}
impl Env for CoordEnv<'_> {
    fn coord(&self, c: Coord) -> Option<f64> {
        self.vals[c as usize]
    }
    fn query(&self, q: &Query, eval: &dyn Fn(&Expr) -> Result<f64, String>) -> Result<f64, String> {
        self.base.query(q, eval)
    }
}

impl Default for Expr {
    fn default() -> Self {
        Expr::Lit(0.0)
    }
}

impl Expr {
    pub fn lit(v: f64) -> Expr {
        Expr::Lit(v)
    }
    pub fn as_lit(&self) -> Option<f64> {
        match self {
            Expr::Lit(v) => Some(*v),
            _ => None,
        }
    }
    /// True if the expression contains no run-time query and no coordinate variable.
    pub fn is_const(&self) -> bool {
        match self {
            Expr::Lit(_) => true,
            Expr::Var(_) | Expr::Query(_) => false,
            Expr::Neg(a) => a.is_const(),
            Expr::Bin(_, a, b) => a.is_const() && b.is_const(),
            Expr::Call(_, args) => args.iter().all(Expr::is_const),
            Expr::Select(c, a, b) => c.is_const() && a.is_const() && b.is_const(),
        }
    }
    /// True if the expression reads any run-time query.
    pub fn has_query(&self) -> bool {
        match self {
            Expr::Lit(_) | Expr::Var(_) => false,
            Expr::Query(_) => true,
            Expr::Neg(a) => a.has_query(),
            Expr::Bin(_, a, b) => a.has_query() || b.has_query(),
            Expr::Call(_, args) => args.iter().any(Expr::has_query),
            Expr::Select(c, a, b) => c.has_query() || a.has_query() || b.has_query(),
        }
    }

    /// True if the expression reads a pixel of an image (`Query::Pixel`, glReadPixels).
    pub fn reads_pixels(&self) -> bool {
        match self {
            Expr::Lit(_) | Expr::Var(_) => false,
            Expr::Query(Query::Pixel { .. }) => true,
            Expr::Query(Query::Histogram { bin, .. }) => bin.reads_pixels(),
            Expr::Query(_) => false,
            Expr::Neg(a) => a.reads_pixels(),
            Expr::Bin(_, a, b) => a.reads_pixels() || b.reads_pixels(),
            Expr::Call(_, args) => args.iter().any(Expr::reads_pixels),
            Expr::Select(c, a, b) => c.reads_pixels() || a.reads_pixels() || b.reads_pixels(),
        }
    }

    /// The registers the expression reads, each once, in order of first use (`--explain` shows
    /// their values next to a `when` condition).
    pub fn registers(&self) -> Vec<&str> {
        fn walk<'a>(e: &'a Expr, out: &mut Vec<&'a str>) {
            match e {
                Expr::Lit(_) | Expr::Var(_) => {}
                Expr::Query(Query::Register(n)) => {
                    if !out.contains(&n.as_str()) {
                        out.push(n);
                    }
                }
                Expr::Query(_) => {}
                Expr::Neg(a) => walk(a, out),
                Expr::Bin(_, a, b) => {
                    walk(a, out);
                    walk(b, out);
                }
                Expr::Call(_, args) => args.iter().for_each(|a| walk(a, out)),
                Expr::Select(c, a, b) => {
                    walk(c, out);
                    walk(a, out);
                    walk(b, out);
                }
            }
        }
        let mut out = Vec::new();
        walk(self, &mut out);
        out
    }

    /// Evaluates the expression. A non-finite result (0/0, log of a negative, …) is an error
    /// that names the expression, never a NaN that flows into a table.
    pub fn eval(&self, env: &dyn Env) -> Result<f64, String> {
        let v = self.eval_raw(env)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("`{self}` evaluates to {v}"))
        }
    }

    fn eval_raw(&self, env: &dyn Env) -> Result<f64, String> {
        Ok(match self {
            Expr::Lit(v) => *v,
            Expr::Var(c) => env.coord(*c).ok_or_else(|| {
                format!("`{c}` is only defined inside a table, kernel or texture body")
            })?,
            Expr::Query(q) => env.query(q, &|e: &Expr| e.eval(env))?,
            Expr::Neg(a) => -a.eval_raw(env)?,
            Expr::Bin(op, a, b) => {
                let x = a.eval_raw(env)?;
                let y = b.eval_raw(env)?;
                let t = |c: bool| if c { 1.0 } else { 0.0 };
                match op {
                    BinOp::Add => x + y,
                    BinOp::Sub => x - y,
                    BinOp::Mul => x * y,
                    BinOp::Div => x / y,
                    BinOp::Pow => x.powf(y),
                    BinOp::Lt => t(x < y),
                    BinOp::Le => t(x <= y),
                    BinOp::Gt => t(x > y),
                    BinOp::Ge => t(x >= y),
                    BinOp::Eq => t(x == y),
                    BinOp::Ne => t(x != y),
                    BinOp::And => t(x != 0.0 && y != 0.0),
                    BinOp::Or => t(x != 0.0 || y != 0.0),
                }
            }
            Expr::Call(f, args) => {
                if args.len() != f.arity() {
                    return Err(format!(
                        "{} takes {} argument(s), got {}",
                        f.name(),
                        f.arity(),
                        args.len()
                    ));
                }
                let a = args[0].eval_raw(env)?;
                match f {
                    Func::Sin => a.sin(),
                    Func::Cos => a.cos(),
                    Func::Tan => a.tan(),
                    Func::Asin => a.asin(),
                    Func::Acos => a.acos(),
                    Func::Atan => a.atan(),
                    Func::Atan2 => a.atan2(args[1].eval_raw(env)?),
                    Func::Exp => a.exp(),
                    Func::Log => a.ln(),
                    Func::Sqrt => a.sqrt(),
                    Func::Abs => a.abs(),
                    Func::Min => a.min(args[1].eval_raw(env)?),
                    Func::Max => a.max(args[1].eval_raw(env)?),
                    Func::Clamp => {
                        let lo = args[1].eval_raw(env)?;
                        let hi = args[2].eval_raw(env)?;
                        a.max(lo).min(hi)
                    }
                    Func::Floor => a.floor(),
                    Func::Ceil => a.ceil(),
                    Func::Round => a.round(),
                    Func::Sign => {
                        if a > 0.0 {
                            1.0
                        } else if a < 0.0 {
                            -1.0
                        } else {
                            0.0
                        }
                    }
                }
            }
            Expr::Select(c, a, b) => {
                if c.eval_raw(env)? != 0.0 {
                    a.eval_raw(env)?
                } else {
                    b.eval_raw(env)?
                }
            }
        })
    }
}

impl fmt::Display for Coord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Coord::X => "x",
            Coord::U => "u",
            Coord::V => "v",
            Coord::W => "w",
            Coord::I => "i",
            Coord::J => "j",
        })
    }
}

const CH: [&str; 4] = ["r", "g", "b", "a"];

impl fmt::Display for Query {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Query::MinmaxMin(c) => write!(f, "minmax_min({})", CH[*c]),
            Query::MinmaxMax(c) => write!(f, "minmax_max({})", CH[*c]),
            Query::Histogram { component, bin } => {
                write!(f, "histogram({}, {bin})", CH[*component])
            }
            Query::Register(n) => write!(f, "{n}"),
            Query::ImageWidth(n) => write!(f, "width({n})"),
            Query::ImageHeight(n) => write!(f, "height({n})"),
            Query::Pixel {
                image,
                x,
                y,
                component,
            } => write!(f, "pixel({image}, {x}, {y}, {})", CH[*component]),
        }
    }
}

impl fmt::Display for Expr {
    /// Prints a fully parenthesised form that the language parser reads back to the same tree.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Expr::Lit(v) => {
                if *v < 0.0 {
                    write!(f, "({v:?})")
                } else {
                    write!(f, "{v:?}")
                }
            }
            Expr::Var(c) => write!(f, "{c}"),
            Expr::Query(q) => write!(f, "{q}"),
            Expr::Neg(a) => write!(f, "(-{a})"),
            Expr::Bin(op, a, b) => {
                let s = op.text();
                write!(f, "({a} {s} {b})")
            }
            Expr::Call(func, args) => {
                write!(f, "{}(", func.name())?;
                for (k, a) in args.iter().enumerate() {
                    if k > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{a}")?;
                }
                f.write_str(")")
            }
            Expr::Select(c, a, b) => write!(f, "select({c}, {a}, {b})"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_and_functions() {
        let e = Expr::Bin(
            BinOp::Add,
            Box::new(Expr::Lit(1.0)),
            Box::new(Expr::Call(Func::Sqrt, vec![Expr::Lit(16.0)])),
        );
        assert_eq!(e.eval(&NoEnv).unwrap(), 5.0);
    }

    #[test]
    fn non_finite_is_an_error() {
        let e = Expr::Bin(
            BinOp::Div,
            Box::new(Expr::Lit(1.0)),
            Box::new(Expr::Lit(0.0)),
        );
        assert!(e.eval(&NoEnv).is_err());
        let e = Expr::Call(Func::Log, vec![Expr::Lit(-1.0)]);
        assert!(e.eval(&NoEnv).is_err());
    }

    #[test]
    fn coordinates_need_a_body() {
        assert!(Expr::Var(Coord::X).eval(&NoEnv).is_err());
        let env = CoordEnv {
            base: &NoEnv,
            vals: [Some(0.25), None, None, None, None, None],
        };
        assert_eq!(Expr::Var(Coord::X).eval(&env).unwrap(), 0.25);
    }
}
