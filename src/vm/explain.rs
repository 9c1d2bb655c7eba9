//! `fixedpipe run --explain`: what ran, what was skipped or reused, and why, per program stage
//! and per pass, aggregated from the interpreter's [`Explain`] records.
//!
//! The records say what each executed instruction did (a resource built or reused, the transfer
//! stages that ran and those dropped, the fragment operations, a `when` condition and its value);
//! the [`Program`] says which instructions a false `when` skipped and which stage label each
//! instruction carries. A *pass* is one `draw`, `copy` or `read` of pixels; a `when` block (in
//! `caustics.pipe`, one gather offset) is listed with the passes it ran or skipped.

use super::instr::{Instr, Program};
use super::machine::{ClampRecord, Explain, ExplainKind};
use crate::arith::ClampCounts;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// What one program stage (`stage "…"` label) did in one run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageSummary {
    /// The stage label; instructions outside any stage are under `(no stage)`.
    pub stage: String,
    /// Instructions executed (a `when` header counts, the instructions it skipped do not).
    pub instructions_run: u64,
    /// Instructions inside `when` blocks whose condition was false.
    pub instructions_skipped: u64,
    /// Pixel passes (draw, copy, read) that went through the pipeline.
    pub passes_run: u64,
    /// Passes that executed but sent no pixel through: entirely outside the framebuffer.
    pub passes_culled: u64,
    /// Passes inside `when` blocks whose condition was false.
    pub passes_skipped: u64,
    /// `when` blocks whose condition was true / false.
    pub when_true: u64,
    pub when_false: u64,
    /// Tables, kernels and textures built, with what was built (`table transmit: built (4096 × luminance)`).
    pub built: Vec<String>,
    /// Tables, kernels and textures not rebuilt, and why.
    pub reused: Vec<String>,
    /// Distinct transfer chains (the stages that ran) and how many passes used each.
    pub transfers: Vec<(String, u64)>,
    /// Distinct sets of dropped transfer stages (disabled or identity) and how many passes.
    pub dropped: Vec<(String, u64)>,
    /// Distinct fragment-operation chains and how many passes used each.
    pub fragments: Vec<(String, u64)>,
    /// The values the stage's instructions clamped, by site ([`add_clamps`]; zero when not
    /// counted).
    pub clamped: ClampCounts,
}

/// The values one source line clamped (every run of it: a loop's iterations together).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClampLine {
    pub stage: String,
    pub line: u32,
    pub what: &'static str,
    pub counts: ClampCounts,
}

/// One `when` block: its condition, its value and the passes inside it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WhenPass {
    pub stage: String,
    pub index: usize,
    pub line: u32,
    pub condition: String,
    /// The registers the condition read, with their values (`rx0 = -0.6123, …`).
    pub values: String,
    pub ran: bool,
    /// Instructions and pixel passes the block holds (run or skipped with it).
    pub instructions: usize,
    pub passes: usize,
}

/// The whole run, by stage (in order of first appearance) and by `when` block.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    pub stages: Vec<StageSummary>,
    pub whens: Vec<WhenPass>,
    /// How the clamps were counted (`None`: they were not).
    pub clamps_counted: Option<String>,
    /// The lines that clamped values, in program order.
    pub clamped_lines: Vec<ClampLine>,
    /// Why the clamps were not counted, when they were not.
    pub clamps_not_counted: Option<String>,
}

/// The clamp records of a run summed per stage label (`(no stage)` for none), in order of first
/// appearance.
pub fn clamps_by_stage(records: &[ClampRecord]) -> Vec<(String, ClampCounts)> {
    let mut out: Vec<(String, ClampCounts)> = Vec::new();
    for r in records {
        let stage = r.stage.as_deref().unwrap_or("(no stage)");
        match out.iter_mut().find(|(s, _)| s == stage) {
            Some((_, c)) => c.add(&r.counts),
            None => out.push((stage.to_string(), r.counts)),
        }
    }
    out
}

/// Adds the clamp records of a run of the same program ([`crate::vm::run::AnyMachine::
/// counting_clamps`]) to the summary: per stage, and per source line. `how` says how they were
/// counted ("in an f64 emulation of gl8").
pub fn add_clamps(summary: &mut Summary, records: &[ClampRecord], how: &str) {
    summary.clamps_counted = Some(how.to_string());
    for (stage, counts) in clamps_by_stage(records) {
        match summary.stages.iter_mut().find(|s| s.stage == stage) {
            Some(st) => st.clamped.add(&counts),
            // A stage the counting run reached and the summarised one did not (its `when`
            // conditions may differ): listed on its own.
            None => summary.stages.push(StageSummary {
                stage,
                clamped: counts,
                ..Default::default()
            }),
        }
    }
    for r in records {
        let stage = r.stage.as_deref().unwrap_or("(no stage)");
        match summary
            .clamped_lines
            .iter_mut()
            .find(|l| l.stage == stage && l.line == r.line && l.what == r.what)
        {
            Some(l) => l.counts.add(&r.counts),
            None => summary.clamped_lines.push(ClampLine {
                stage: stage.to_string(),
                line: r.line,
                what: r.what,
                counts: r.counts,
            }),
        }
    }
    summary.clamped_lines.sort_by_key(|l| l.line);
}

fn is_pass(i: &Instr) -> bool {
    matches!(
        i,
        Instr::Draw { .. } | Instr::Copy { .. } | Instr::Read { .. }
    )
}

/// The part of a record's text after its `name: ` or `transfer: ` prefix.
fn body<'a>(text: &'a str, prefix: &str) -> &'a str {
    text.strip_prefix(prefix).unwrap_or(text)
}

fn bump(v: &mut Vec<(String, u64)>, key: &str) {
    match v.iter_mut().find(|(k, _)| k == key) {
        Some((_, n)) => *n += 1,
        None => v.push((key.to_string(), 1)),
    }
}

/// Aggregates the records of one complete run of `program` (as `Machine::run` left them).
pub fn summarize(program: &Program, records: &[Explain]) -> Summary {
    let mut by_index: BTreeMap<usize, Vec<&Explain>> = BTreeMap::new();
    for r in records {
        by_index.entry(r.index).or_default().push(r);
    }
    let mut order: Vec<String> = Vec::new();
    let mut stages: BTreeMap<String, StageSummary> = BTreeMap::new();
    let mut whens = Vec::new();
    let label = |i: usize| -> String {
        program.instrs[i]
            .stage
            .as_deref()
            .unwrap_or("(no stage)")
            .to_string()
    };
    let mut skip_until = 0usize;
    for (index, li) in program.instrs.iter().enumerate() {
        let name = label(index);
        if !stages.contains_key(&name) {
            order.push(name.clone());
        }
        let st = stages.entry(name.clone()).or_insert_with(|| StageSummary {
            stage: name.clone(),
            ..Default::default()
        });
        if index < skip_until {
            st.instructions_skipped += 1;
            if is_pass(&li.instr) {
                st.passes_skipped += 1;
            }
            continue;
        }
        st.instructions_run += 1;
        let recs = by_index.get(&index).map(Vec::as_slice).unwrap_or(&[]);
        match &li.instr {
            Instr::SkipUnless { count, .. } => {
                let rec = recs
                    .iter()
                    .find(|r| matches!(r.kind, ExplainKind::WhenTrue | ExplainKind::WhenFalse));
                let ran = !rec.is_some_and(|r| r.kind == ExplainKind::WhenFalse);
                if ran {
                    st.when_true += 1;
                } else {
                    st.when_false += 1;
                    skip_until = index + 1 + count;
                }
                let end = (index + 1 + count).min(program.instrs.len());
                let condition = match &li.instr {
                    Instr::SkipUnless { cond, .. } => super::print::print_expr(cond),
                    _ => unreachable!(),
                };
                let values = rec
                    .and_then(|r| r.text.split_once(" at "))
                    .map(|(_, v)| v.rsplit_once(", ").map_or(v, |x| x.0).to_string())
                    .unwrap_or_default();
                whens.push(WhenPass {
                    stage: name,
                    index,
                    line: li.span.line,
                    condition,
                    values,
                    ran,
                    instructions: *count,
                    passes: program.instrs[index + 1..end]
                        .iter()
                        .filter(|l| is_pass(&l.instr))
                        .count(),
                });
            }
            i if is_pass(i) => {
                if recs.iter().any(|r| r.kind == ExplainKind::Transfer) {
                    st.passes_run += 1;
                } else {
                    st.passes_culled += 1;
                }
            }
            _ => {}
        }
        for r in recs {
            match r.kind {
                ExplainKind::Built => st.built.push(r.text.clone()),
                ExplainKind::Reused => st.reused.push(r.text.clone()),
                ExplainKind::Transfer => {
                    let t = body(&r.text, "transfer: ");
                    let (ran, dropped) = match t.split_once("; dropped: ") {
                        Some((a, b)) => (a, Some(b)),
                        None => (t, None),
                    };
                    bump(&mut st.transfers, ran);
                    if let Some(d) = dropped {
                        bump(&mut st.dropped, d);
                    }
                }
                ExplainKind::Fragments => {
                    // "fragments at (x, y): chain" — the position differs per pass; the chain
                    // is what is worth grouping.
                    let chain = r.text.split_once("): ").map_or(r.text.as_str(), |x| x.1);
                    bump(&mut st.fragments, chain);
                }
                _ => {}
            }
        }
    }
    Summary {
        stages: order
            .into_iter()
            .map(|n| stages.remove(&n).unwrap())
            .collect(),
        whens,
        clamps_counted: None,
        clamped_lines: Vec::new(),
        clamps_not_counted: None,
    }
}

impl Summary {
    /// The summary as text: one block per stage, then one line per `when` block.
    pub fn render(&self) -> String {
        let mut s = String::new();
        for st in &self.stages {
            let _ = writeln!(
                s,
                "{}: {} instructions run, {} skipped",
                st.stage, st.instructions_run, st.instructions_skipped
            );
            let passes = st.passes_run + st.passes_culled + st.passes_skipped;
            if passes > 0 {
                let _ = writeln!(
                    s,
                    "  passes: {} run, {} culled (outside the framebuffer), {} skipped by `when`",
                    st.passes_run, st.passes_culled, st.passes_skipped
                );
            }
            if st.when_true + st.when_false > 0 {
                let _ = writeln!(
                    s,
                    "  when blocks: {} true (ran), {} false (skipped)",
                    st.when_true, st.when_false
                );
            }
            for b in &st.built {
                let _ = writeln!(s, "  built: {b}");
            }
            for b in &st.reused {
                let _ = writeln!(s, "  not rebuilt: {b}");
            }
            for (t, n) in &st.transfers {
                let _ = writeln!(s, "  transfer ×{n}: {t}");
            }
            for (t, n) in &st.dropped {
                let _ = writeln!(s, "  dropped ×{n}: {t}");
            }
            for (t, n) in &st.fragments {
                let _ = writeln!(s, "  fragments ×{n}: {t}");
            }
            if self.clamps_counted.is_some() {
                let _ = writeln!(s, "  clamped values: {}", st.clamped.describe());
            }
        }
        if let Some(why) = &self.clamps_not_counted {
            let _ = writeln!(s, "clamped values not counted: {why}");
        }
        if let Some(how) = &self.clamps_counted {
            let _ = writeln!(
                s,
                "clamped values by line (a value whose exact result left its store's range; counted {how}):"
            );
            if self.clamped_lines.is_empty() {
                let _ = writeln!(s, "  none");
            }
            for l in &self.clamped_lines {
                let _ = writeln!(
                    s,
                    "  line {} {} ({}): {}",
                    l.line,
                    l.what,
                    l.stage,
                    l.counts.describe()
                );
            }
        }
        if !self.whens.is_empty() {
            let _ = writeln!(s, "when blocks (passes):");
            for w in &self.whens {
                let _ = writeln!(
                    s,
                    "  [{}] line {} {}: {}{} — {} pass{} {}",
                    w.index,
                    w.line,
                    w.stage,
                    w.condition,
                    if w.values.is_empty() {
                        String::new()
                    } else {
                        format!(" (at {})", w.values)
                    },
                    w.passes,
                    if w.passes == 1 { "" } else { "es" },
                    if w.ran {
                        "ran (condition true)"
                    } else {
                        "skipped (condition false)"
                    }
                );
            }
        }
        s
    }

    /// The summary of one stage, by label.
    pub fn stage(&self, name: &str) -> Option<&StageSummary> {
        self.stages.iter().find(|s| s.stage == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lang::{CompileOptions, compile};
    use crate::precision::Profile;
    use crate::vm::run::AnyMachine;
    use std::path::Path;

    fn run(src: &str) -> (Program, AnyMachine) {
        let p = Profile::parse("gl8").unwrap();
        let opts = CompileOptions {
            limits: p.limits,
            ..Default::default()
        };
        let prog = compile(src, Path::new("t.pipe"), &opts).unwrap_or_else(|d| panic!("{d}"));
        let mut m = AnyMachine::new(&p);
        m.set_write_files(false);
        m.set_explain(true);
        m.run(&prog).unwrap();
        (prog, m)
    }

    const SRC: &str = r#"
image src = new 4 4 color 0.5 0.5 0.5 1
image fb = new 4 4
stage "defs" {
  table t = table 16 luminance { x }
}
stage "passes" {
  target fb
  minmax
  enable minmax
  draw src
  disable minmax
  set hi = minmax_max(r)
  raster_pos 10 10
  draw src
  raster_pos 0 0
  color_table color_table t
  for k in 0..3 {
    when hi > k * 0.4 {
      enable color_table
      draw src
    }
  }
}
"#;

    #[test]
    fn counts_passes_whens_and_resources_per_stage() {
        let (prog, m) = run(SRC);
        let s = summarize(&prog, m.explain());
        let defs = s.stage("defs").unwrap();
        assert_eq!(defs.built.len(), 1, "{defs:?}");
        assert!(defs.reused.is_empty());
        let p = s.stage("passes").unwrap();
        // hi = 0.5 (stored gl8 value 128/255 ≈ 0.502): k = 0, 1 pass (0 < 0.502, 0.4 < 0.502),
        // k = 2 fails (0.8).
        assert_eq!((p.when_true, p.when_false), (2, 1));
        // Draws: the minmax draw, the culled one at (10, 10), two from `when`s; one skipped.
        assert_eq!((p.passes_run, p.passes_culled, p.passes_skipped), (3, 1, 1));
        assert_eq!(
            p.passes_run + p.passes_culled,
            m.stats().draws,
            "every executed draw is run or culled"
        );
        assert_eq!(p.instructions_skipped, m.stats().skipped_instructions);
        assert_eq!(s.whens.len(), 3);
        assert!(
            s.whens[2].condition.contains("hi > 0.8"),
            "{:?}",
            s.whens[2]
        );
        assert!(!s.whens[2].ran && s.whens[0].ran);
        let text = s.render();
        assert!(text.contains("skipped (condition false)"), "{text}");
        // The culled draw and the minmax draw report their dropped stages with a reason.
        assert!(
            p.dropped
                .iter()
                .any(|(d, _)| d.contains("color_matrix") && d.contains("(identity)")),
            "{p:?}"
        );
    }

    #[test]
    fn a_second_frame_reports_resources_as_not_rebuilt() {
        let p = Profile::parse("gl8").unwrap();
        let opts = CompileOptions {
            limits: p.limits,
            ..Default::default()
        };
        let prog = compile(SRC, Path::new("t.pipe"), &opts).unwrap();
        let mut m = AnyMachine::new(&p);
        m.set_write_files(false);
        m.set_explain(true);
        m.run(&prog).unwrap();
        m.begin_frame();
        m.run(&prog).unwrap();
        let s = summarize(&prog, m.explain());
        let defs = s.stage("defs").unwrap();
        assert!(defs.built.is_empty(), "{defs:?}");
        assert_eq!(defs.reused.len(), 1);
        assert!(defs.reused[0].contains("definition unchanged"));
    }
}
