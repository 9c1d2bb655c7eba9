//! Errors and limits: recording an error (once per place and message, with the block call it
//! came from, stopping after `MAX_ERRORS`), naming a place and choosing an article for messages,
//! and the guards that stop a runaway program with one error instead of exhausting time or
//! memory: nesting depth, expansion steps and the values resources hold (a runaway is reported
//! at its outermost loop or call).

use super::Expander;
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::{MAX_STEPS, MAX_VALUES};

/// Expansion stops after this many errors.
const MAX_ERRORS: usize = 30;

/// Deepest nesting of blocks, loops, calls and includes together while expanding.
const MAX_DYNAMIC_NESTING: u32 = 1000;

impl<'r> Expander<'r> {
    pub(super) fn record(&mut self, mut e: Error) {
        if e.silent
            || self
                .errors
                .iter()
                .any(|old| old.pos == e.pos && old.msg == e.msg)
        {
            return;
        }
        if let Some((name, at)) = self.calls.last() {
            let note = format!("in block `{name}` called at {}", self.place(*at));
            e.help = Some(match e.help.take() {
                Some(h) => format!("{h} ({note})"),
                None => note,
            });
        }
        self.errors.push(e);
        if self.errors.len() >= MAX_ERRORS {
            self.abort = true;
        }
    }

    /// `file:line:col` for messages.
    pub(super) fn place(&self, p: Pos) -> String {
        let file = self.files.get(p.file as usize).map_or("?", |f| &*f.name);
        format!("{file}:{}:{}", p.line, p.col)
    }

    pub(super) fn runaway(&mut self, at: Pos, msg: String, help: &str) -> Box<Error> {
        self.abort = true;
        let at = self.frames.first().copied().unwrap_or(at);
        Error::new(at, format!("runaway loop: {msg}")).with_help(help.to_string())
    }

    pub(super) fn enter(&mut self, at: Pos) -> Res<()> {
        if self.nesting >= MAX_DYNAMIC_NESTING {
            self.abort = true;
            return Err(Error::new(
                at,
                format!(
                    "blocks, loops, calls and includes nested more than {MAX_DYNAMIC_NESTING} deep"
                ),
            )
            .with_help("flatten the program's structure"));
        }
        self.nesting += 1;
        Ok(())
    }

    pub(super) fn step(&mut self, at: Pos) -> Res<()> {
        self.steps += 1;
        if self.steps > MAX_STEPS {
            return Err(self.runaway(
                at,
                format!("expansion takes more than {MAX_STEPS} steps"),
                "reduce the loop bounds or the depth of recursive block calls",
            ));
        }
        Ok(())
    }

    /// Accounts for `n` table/kernel/texture/wave values before they are built.
    pub(super) fn spend(&mut self, n: u64, pos: Pos) -> Res<()> {
        self.values = self.values.saturating_add(n);
        if self.values > MAX_VALUES {
            return Err(self.runaway(
                pos,
                format!("the program's tables, kernels and textures hold more than {MAX_VALUES} values in total"),
                "define large resources once, outside loops",
            ));
        }
        Ok(())
    }
}

pub(super) fn article(noun: &str) -> String {
    if noun.starts_with(['a', 'e', 'i', 'o', 'u']) {
        format!("an {noun}")
    } else {
        format!("a {noun}")
    }
}
