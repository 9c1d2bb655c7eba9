//! `def name(params) = body`: checking a def where it is defined (its names, the functions its
//! body calls, recursion through other defs), capturing the bindings its body names, and
//! inlining it where it is called. A def is checked when defined so that each mistake is
//! reported once, not at every call.

use super::Expander;
use super::scope::{Ctx, Scope};
use crate::lang::MAX_DEF_DEPTH;
use crate::lang::ast::{self, ExprKind, Iter, Name};
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::names::{self, did_you_mean};
use crate::lang::value::{BindKind, Binding, Macro, Val};
use rustc_hash::FxHashMap;
use std::rc::Rc;

impl<'r> Expander<'r> {
    /// `def name(params) = body`: checks the names, captures what the body names, and binds
    /// the def in the current scope. A def whose body calls something that is not a function
    /// (or itself) is reported here and still bound, marked broken, so that its calls add no
    /// errors.
    pub(super) fn def(
        &mut self,
        name: &Name,
        params: &[Name],
        body: &Rc<ast::Expr>,
        end: Pos,
    ) -> Res<()> {
        self.check_new_name(name, "a def")?;
        if is_builtin(&name.text) {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is a builtin function; a def cannot redefine it",
                    name.text
                ),
            )
            .with_help("choose another name for the def"));
        }
        for (k, p) in params.iter().enumerate() {
            self.check_new_name(p, "a def parameter")?;
            if params[..k].iter().any(|q| q.text == p.text) {
                return Err(Error::new(
                    p.pos,
                    format!("def parameter `{}` is listed twice", p.text),
                )
                .with_help("give each parameter its own name"));
            }
        }
        let mut scan = DefScan {
            name,
            params,
            captured: FxHashMap::default(),
            calls: Vec::new(),
            problem: None,
        };
        self.scan_def(&mut scan, body);
        let DefScan {
            captured,
            calls,
            problem,
            ..
        } = scan;
        let m = Macro {
            name: name.text.clone(),
            params: params.to_vec(),
            body: body.clone(),
            pos: name.pos,
            end,
            captured,
            calls,
            broken: problem.is_some(),
        };
        self.bind(name, Val::Def(Rc::new(m)), BindKind::Def)?;
        problem.map_or(Ok(()), Err)
    }

    /// Walks a def's body: captures the bindings it names and checks the functions it calls.
    fn scan_def(&self, scan: &mut DefScan, e: &ast::Expr) {
        let is_param = |scan: &DefScan, n: &str| scan.params.iter().any(|p| p.text == n);
        match &e.kind {
            ExprKind::Num(_) => {}
            ExprKind::Ident(n) => {
                if !is_param(scan, n)
                    && !scan.captured.contains_key(n)
                    && let Some(b) = self.lookup(n)
                {
                    scan.captured.insert(n.clone(), b.clone());
                }
            }
            ExprKind::Neg(a) | ExprKind::Not(a) => self.scan_def(scan, a),
            ExprKind::Bin(_, a, b) | ExprKind::Index(a, b) => {
                self.scan_def(scan, a);
                self.scan_def(scan, b);
            }
            ExprKind::Call { name, args } => {
                if !is_builtin(name) {
                    let problem = self.check_def_call(scan, name, e.pos);
                    if scan.problem.is_none() {
                        scan.problem = problem;
                    }
                }
                for a in args {
                    self.scan_def(scan, a);
                }
            }
            ExprKind::List { rows, .. } => {
                for x in rows.iter().flatten() {
                    self.scan_def(scan, x);
                }
            }
            ExprKind::Reduce(r) => {
                match &r.iter {
                    Iter::Range { lo, hi, step, .. } => {
                        self.scan_def(scan, lo);
                        self.scan_def(scan, hi);
                        if let Some(s) = step {
                            self.scan_def(scan, s);
                        }
                    }
                    Iter::List(l) => self.scan_def(scan, l),
                }
                self.scan_def(scan, &r.body);
            }
        }
    }

    /// A call in a def's body of something that is not a builtin: it must be a def defined
    /// before this one that does not lead back to it.
    fn check_def_call(&self, scan: &mut DefScan, callee: &str, pos: Pos) -> Option<Box<Error>> {
        let me = scan.name.text.as_str();
        if !scan.calls.iter().any(|c| c == callee) {
            scan.calls.push(callee.to_string());
        }
        if callee == me {
            return Some(
                Error::new(pos, format!("def `{me}` calls itself: defs cannot be recursive"))
                    .with_help("a def is inlined where it is called, so recursion would never end; repeat with `sum`, `min` or `max` over a range, or use a recursive `block`"),
            );
        }
        if scan.params.iter().any(|p| p.text == callee) {
            return Some(
                Error::new(
                    pos,
                    format!("`{callee}` is a parameter of def `{me}`, not a function"),
                )
                .with_help("a parameter stands for a value; call a builtin function or a def"),
            );
        }
        match self.lookup(callee).cloned() {
            Some(b) if matches!(b.val, Val::Def(_)) => {
                let Val::Def(m) = &b.val else {
                    unreachable!("a def")
                };
                let m = m.clone();
                scan.captured.entry(callee.to_string()).or_insert(b);
                if let Some(chain) = self.def_cycle(&m, me) {
                    return Some(
                        Error::new(
                            pos,
                            format!(
                                "def `{me}` calls {}: defs cannot be recursive",
                                chain
                                    .iter()
                                    .map(|n| format!("`{n}`"))
                                    .collect::<Vec<_>>()
                                    .join(", which calls ")
                            ),
                        )
                        .with_help("defs are inlined, so a def cannot call itself through others; combine them into one, or repeat with `sum`, `min` or `max`"),
                    );
                }
                None
            }
            Some(b) => Some(
                Error::new(
                    pos,
                    format!("`{callee}` is {}, not a function", b.kind.noun()),
                )
                .with_help(format!("`{callee}` is defined at {}", self.place(b.pos))),
            ),
            None => {
                let help = did_you_mean(callee, self.visible_functions())
                    .unwrap_or_else(|| "a def may call builtin functions and the defs defined before it (so defs cannot call each other in a circle)".into());
                Some(
                    Error::new(
                        pos,
                        format!(
                            "def `{me}` calls `{callee}`, which is not a function defined before it"
                        ),
                    )
                    .with_help(help),
                )
            }
        }
    }

    /// The chain of defs from `from` that calls back to the def named `target`, if any:
    /// `[from, …, target]`. Names a def called before they were defined are looked up now.
    fn def_cycle(&self, from: &Rc<Macro>, target: &str) -> Option<Vec<String>> {
        let mut seen: Vec<*const Macro> = Vec::new();
        let mut stack: Vec<(Rc<Macro>, Vec<String>)> =
            vec![(from.clone(), vec![from.name.clone()])];
        while let Some((m, path)) = stack.pop() {
            if seen.contains(&Rc::as_ptr(&m)) || seen.len() > 10_000 {
                continue;
            }
            seen.push(Rc::as_ptr(&m));
            for c in &m.calls {
                let mut next = path.clone();
                next.push(c.clone());
                if c == target {
                    return Some(next);
                }
                let callee = match m.captured.get(c) {
                    Some(b) => Some(&b.val),
                    None => self.lookup(c).map(|b| &b.val),
                };
                if let Some(Val::Def(d)) = callee {
                    stack.push((d.clone(), next));
                }
            }
        }
        None
    }

    /// Builtin functions and the defs visible here, for suggestions.
    pub(super) fn visible_functions(&self) -> Vec<&str> {
        let mut out: Vec<&str> = names::MATH_FUNCTIONS
            .iter()
            .chain(names::SPECIAL_FUNCTIONS)
            .copied()
            .collect();
        out.extend(
            self.locals
                .iter()
                .flat_map(|s| s.iter())
                .chain(self.globals.iter())
                .filter(|(_, b)| matches!(b.val, Val::Def(_)))
                .map(|(n, _)| n.as_str()),
        );
        out
    }

    /// Inlines a def call: the body is evaluated with the parameters standing for the
    /// argument expressions, each evaluated where the body uses it, in the caller's context.
    pub(super) fn call_def(
        &mut self,
        def: &Rc<Macro>,
        args: &[ast::Expr],
        pos: Pos,
        cx: Ctx,
    ) -> Res<Val> {
        if def.broken {
            return Err(Error::silent(pos));
        }
        if args.len() != def.params.len() {
            let n = def.params.len();
            return Err(Error::new(
                pos,
                format!(
                    "def `{}` takes {n} argument{}, got {}",
                    def.name,
                    if n == 1 { "" } else { "s" },
                    args.len()
                ),
            )
            .with_help(format!(
                "write `{}` (defined at {})",
                def.signature(),
                self.place(def.pos)
            )));
        }
        if self.def_depth >= MAX_DEF_DEPTH {
            return Err(
                Error::new(pos, format!("defs inlined more than {MAX_DEF_DEPTH} deep"))
                    .with_help("simplify the chain of defs calling defs"),
            );
        }
        if !cx.inlined {
            self.inline_root = pos;
        }
        let def = def.clone();
        let frame = Scope::Def {
            def: &def,
            args,
            caller: cx,
        };
        let body_cx = Ctx {
            body: None,
            names_ok: cx.names_ok,
            scope: Some(&frame),
            inlined: true,
        };
        self.def_depth += 1;
        let r = self.eval(&def.body, body_cx);
        self.def_depth -= 1;
        r.map_err(|mut e| {
            let (at, from, to) = (e.pos, def.body.pos, def.end);
            let inside = !e.silent
                && at.file == from.file
                && (at.line, at.col) >= (from.line, from.col)
                && (at.line, at.col) <= (to.line, to.col);
            if inside {
                let note = format!("in def `{}` called at {}", def.name, self.place(pos));
                e.help = Some(match e.help.take() {
                    Some(h) => format!("{h} ({note})"),
                    None => note,
                });
            }
            e
        })
    }
}

/// What `Expander::scan_def` collects about a def's body.
struct DefScan<'n> {
    name: &'n Name,
    params: &'n [Name],
    captured: FxHashMap<String, Binding>,
    calls: Vec<String>,
    problem: Option<Box<Error>>,
}

/// A function the language defines (a def may not take its name).
pub(super) fn is_builtin(name: &str) -> bool {
    names::MATH_FUNCTIONS.contains(&name) || names::SPECIAL_FUNCTIONS.contains(&name)
}
