//! Statements that bind values: `param` and `input` (with the command line's `--set`
//! overrides of them, and the errors for overrides that name nothing), `let`, `set` (a run-time
//! register) and `report`; and the conversions between compile-time values and the
//! [`ParamValue`]s the host passes in and gets back.

use super::Expander;
use super::scope::{COORD_HOMES, Ctx};
use crate::lang::ParamValue;
use crate::lang::ast::{self, Name};
use crate::lang::diag::{Error, Pos, Res, WithHelp, quote};
use crate::lang::names::{self, list_words};
use crate::lang::value::{BindKind, Binding, Item, MAX_LIST_DEPTH, Val};
use crate::vm::instr::*;

impl<'r> Expander<'r> {
    pub(super) fn param(&mut self, name: &Name, value: &ast::Expr) -> Res<()> {
        let default = self.eval(value, Ctx::default())?;
        let pv = to_param_value(&default, value.pos)?;
        let mut val = default;
        let mut mismatch = None;
        if let Some(ov) = self.overrides.iter_mut().find(|o| o.0 == name.text) {
            ov.2 = true;
            let kind = |p: &ParamValue| {
                if matches!(p, ParamValue::Num(_)) {
                    "a number"
                } else {
                    "a list"
                }
            };
            if kind(&pv) == kind(&ov.1) {
                val = from_param_value(&ov.1, name.pos, 0).map_err(|mut e| {
                    e.pos.file = crate::lang::diag::COMMAND_LINE;
                    e.command_line = Some(name.text.clone());
                    e
                })?;
            } else {
                mismatch = Some(
                    Error::in_override(
                        &name.text,
                        format!(
                            "it gives {}, but the param is {} (default `{}`, line {})",
                            kind(&ov.1),
                            kind(&pv),
                            quote(&pv.to_string()),
                            name.pos.line
                        ),
                    )
                    .with_help(format!("pass {} like the default", kind(&pv))),
                );
            }
        }
        self.bind(name, val, BindKind::Param)?;
        self.params.push((name.text.clone(), pv));
        mismatch.map_or(Ok(()), Err)
    }

    /// `input name = default`: a register the host sets before each run (`run --frames` sets
    /// `t`), so that one compiled program serves every frame of an animation. The default
    /// is a compile-time number; `--set name=…` overrides it like a param's.
    pub(super) fn input(&mut self, name: &Name, value: &ast::Expr) -> Res<()> {
        self.check_new_name(name, "an input")?;
        let taken = self
            .lookup(&name.text)
            .map(|b| (b.kind.noun().to_string(), b.pos))
            .or_else(|| {
                self.registers
                    .get(&name.text)
                    .map(|p| ("a run-time register".to_string(), *p))
            })
            .or_else(|| {
                self.resources
                    .get(&name.text)
                    .map(|r| (r.kind.noun().to_string(), r.pos))
            });
        if let Some((noun, at)) = taken {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{}` is already {noun} (defined at {})",
                    name.text,
                    self.place(at)
                ),
            )
            .with_help("choose another name for the input"));
        }
        let v = self.eval(value, Ctx::default())?;
        let Val::Num(default) = v else {
            return Err(Error::new(
                value.pos,
                format!(
                    "an input is one number known at compile time; this is {}",
                    v.describe()
                ),
            )
            .with_help(format!("write `input {} = 0` (a number)", name.text)));
        };
        let mut start = default;
        let mut mismatch = None;
        if let Some(ov) = self.overrides.iter_mut().find(|o| o.0 == name.text) {
            ov.2 = true;
            match ov.1 {
                ParamValue::Num(x) => start = x,
                _ => {
                    // The input is still declared (at its default), so its uses add no errors.
                    mismatch = Some(
                        Error::in_override(
                            &name.text,
                            "it gives a list, but the input is a number",
                        )
                        .with_help(format!(
                            "`input {}` is declared at line {}",
                            name.text, name.pos.line
                        )),
                    );
                }
            }
        }
        self.registers.insert(name.text.clone(), name.pos);
        self.params
            .push((name.text.clone(), ParamValue::Num(default)));
        self.inputs.push((
            Input {
                name: name.text.clone(),
                default: start,
            },
            name.pos,
        ));
        mismatch.map_or(Ok(()), Err)
    }

    pub(super) fn check_overrides(&mut self) {
        let declared: Vec<&str> = self.params.iter().map(|p| p.0.as_str()).collect();
        let mut errs = Vec::new();
        for (name, _, used) in &self.overrides {
            if *used {
                continue;
            }
            let help = if declared.is_empty() {
                "the program declares no params".to_string()
            } else {
                let mut h = format!(
                    "the declared params are {}",
                    list_words(declared.iter().copied())
                );
                if let Some(s) = names::suggest(name, declared.iter().copied()) {
                    h = format!("did you mean `{s}`? {h}");
                }
                h
            };
            errs.push(
                Error::in_override(name, format!("the program has no param or input `{name}`"))
                    .with_help(help),
            );
        }
        // Command-line mistakes come first: they are the likeliest cause of anything else.
        for (k, e) in errs.into_iter().enumerate() {
            self.errors.insert(k, *e);
        }
    }

    /// `let name = value`: a compile-time constant in the current scope.
    pub(super) fn let_value(&mut self, name: &Name, value: &ast::Expr) -> Res<()> {
        let v = self.eval(value, Ctx::default())?;
        if let Val::Dyn(_) = v {
            return Err(Error::new(value.pos, format!("`let {}` needs a value known at compile time, but this is only known when the program runs", name.text))
                .with_help(format!("use `set {} = …` to keep a run-time value in a register", name.text)));
        }
        self.bind(name, v, BindKind::Let)
    }

    /// `set name = value`: a run-time register (`Instr::Let`).
    pub(super) fn set_register(&mut self, name: &Name, value: &ast::Expr, at: Pos) -> Res<()> {
        let v = self
            .eval(value, Ctx::default())
            .and_then(|v| self.numeric(&v, value.pos, "a register"));
        let value = match v {
            Ok(v) => v,
            Err(e) => {
                // The register is declared all the same, so that its value's error is
                // reported once, not again as an unknown name at every later use.
                if let Ok(reg) = self.target_name(name, "a register")
                    && !self.resources.contains_key(&reg)
                {
                    self.registers.entry(reg).or_insert(name.pos);
                }
                return Err(e);
            }
        };
        let reg = self.target_name(name, "a register")?;
        if let Some((_, at)) = self.inputs.iter().find(|(i, _)| i.name == reg) {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{reg}` is a run-time input (declared at {}); the host sets it, a program cannot",
                    self.place(*at)
                ),
            )
            .with_help("keep a derived value in a register of its own: `set other = …`"));
        }
        if COORD_HOMES.iter().any(|(c, _)| *c == reg) {
            return Err(Error::new(
                name.pos,
                format!("a register cannot be called `{reg}`: that is a body coordinate"),
            )
            .with_help("choose another name"));
        }
        if let Some(r) = self.resources.get(&reg) {
            return Err(Error::new(
                name.pos,
                format!(
                    "`{reg}` is already {} (defined at {})",
                    r.kind.noun(),
                    self.place(r.pos)
                ),
            )
            .with_help("registers and resources share one namespace; choose another name"));
        }
        self.registers.entry(reg.clone()).or_insert(name.pos);
        self.emit(Instr::Let { name: reg, value }, at)
    }

    /// `report name = value` (`Instr::Report`): a block parameter bound to a name reports under
    /// that name.
    pub(super) fn report_value(&mut self, name: &Name, value: &ast::Expr, at: Pos) -> Res<()> {
        let v = self.eval(value, Ctx::default())?;
        let value = self.numeric(&v, value.pos, "a report")?;
        let label = match self.lookup(&name.text) {
            Some(Binding {
                val: Val::Name(n), ..
            }) => n.to_string(),
            _ => name.text.clone(),
        };
        self.emit(Instr::Report { name: label, value }, at)
    }
}

pub(crate) fn to_param_value(v: &Val, pos: Pos) -> Res<ParamValue> {
    match v {
        Val::Num(x) => Ok(ParamValue::Num(*x)),
        Val::List(l) => l
            .items
            .iter()
            .map(|it| to_param_value(&it.val, it.pos))
            .collect::<Res<Vec<_>>>()
            .map(ParamValue::List),
        Val::Name(n) => Err(Error::new(
            pos,
            format!("a param is a number or a list of numbers; `{n}` is not a number"),
        )
        .with_help("params hold numbers; images and tables are defined with their own statements")),
        Val::Dyn(_) => Err(Error::new(pos, "a param must be known at compile time")
            .with_help("params cannot read run-time values such as registers or queries")),
        Val::Def(_) => Err(
            Error::new(pos, "a param is a number or a list of numbers, not a def")
                .with_help("call the def to get its value"),
        ),
    }
}

fn from_param_value(p: &ParamValue, pos: Pos, depth: u32) -> Res<Val> {
    match p {
        ParamValue::Num(x) if x.is_finite() => Ok(Val::Num(*x)),
        ParamValue::Num(x) => Err(
            Error::new(pos, format!("the value {x} is not a finite number"))
                .with_help("pass a finite number"),
        ),
        ParamValue::List(items) => {
            if depth >= MAX_LIST_DEPTH {
                return Err(Error::new(
                    pos,
                    format!("the list is nested more than {MAX_LIST_DEPTH} deep"),
                )
                .with_help("flatten the list"));
            }
            let items = items
                .iter()
                .map(|q| {
                    Ok(Item {
                        val: from_param_value(q, pos, depth + 1)?,
                        pos,
                    })
                })
                .collect::<Res<Vec<_>>>()?;
            Val::list(items, pos)
        }
    }
}
