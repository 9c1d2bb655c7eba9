//! The study as text and files: the markdown tables, `--json`, and `--out`'s study.csv,
//! study.json and figures.

use super::*;

/// A [`Row`] as one CSV line: its scalars, and the clamped values in all (the per-stage and
/// per-site counts are in study.json).
#[derive(Serialize)]
struct CsvRow<'a> {
    variant: &'a str,
    width: u32,
    height: u32,
    profile: &'a str,
    arithmetic: &'a str,
    median_ms: f64,
    runs: usize,
    max_lsb: f64,
    rms_lsb: f64,
    psnr_db: f64,
    effective_bits: f64,
    own_max_lsb: f64,
    own_rms_lsb: f64,
    pareto: bool,
    clamped: u64,
}

impl<'a> CsvRow<'a> {
    fn of(r: &'a Row) -> Self {
        CsvRow {
            variant: &r.variant,
            width: r.width,
            height: r.height,
            profile: &r.profile,
            arithmetic: &r.arithmetic,
            median_ms: r.median_ms,
            runs: r.runs,
            max_lsb: r.max_lsb,
            rms_lsb: r.rms_lsb,
            psnr_db: r.psnr_db,
            effective_bits: r.effective_bits,
            own_max_lsb: r.own_max_lsb,
            own_rms_lsb: r.own_rms_lsb,
            pareto: r.pareto,
            clamped: r.clamped.total(),
        }
    }
}

fn f(v: f64, digits: usize) -> String {
    if v.is_infinite() {
        "∞".into()
    } else {
        format!("{v:.digits$}")
    }
}

impl Study {
    /// The tables as markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!("## Precision study of `{}`\n\n", self.program);
        s += "Error against `ideal` running the baseline at the same size (the saved images' physical values — scale · stored + bias on R, G, B, alpha as stored — in 8-bit LSBs of the ideal's encoding, all four channels); `own` against `ideal` running the same variant. Time: median of the timed frames after one untimed frame. `*`: on the error-vs-time Pareto front of its size (a row leaves it only when another is as accurate and over 5 % faster).\n\n";
        s += "| variant | size | profile | arithmetic | ms/frame | max LSB | RMS LSB | PSNR dB | eff. bits | own max | own RMS | clamped | front |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in &self.rows {
            s += &format!(
                "| {} | {}×{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                r.variant,
                r.width,
                r.height,
                r.profile,
                r.arithmetic,
                f(r.median_ms, if r.median_ms < 10.0 { 3 } else { 1 }),
                f(r.max_lsb, 3),
                f(r.rms_lsb, 4),
                f(r.psnr_db, 2),
                f(r.effective_bits, 2),
                f(r.own_max_lsb, 3),
                f(r.own_rms_lsb, 4),
                r.clamped.total(),
                if r.pareto { "*" } else { "" }
            );
        }
        if self.rows.iter().any(|r| r.clamped.total() > 0) {
            s += "\n### Clamped values\n\nValues whose exact result left the range its store keeps, in one frame, counted per program stage and where they were cut (an integer profile is counted in its f64 emulation). Clamping loses what more bits cannot bring back.\n\n";
            s += "| variant | size | profile | stage | clamped |\n|---|---|---|---|---|\n";
            for r in &self.rows {
                for st in &r.clamped_stages {
                    s += &format!(
                        "| {} | {}×{} | {} | {} | {} |\n",
                        r.variant,
                        r.width,
                        r.height,
                        r.profile,
                        st.stage,
                        st.counts.describe()
                    );
                }
            }
        }
        for a in &self.attributions {
            s += &format!(
                "\n### Attribution: {} ({}, {}×{}, by {})\n\n",
                a.profile,
                a.variant,
                a.width,
                a.height,
                a.grouping.describe()
            );
            s += "`alone`: only this unit at the profile's precision (emulated in f64), the rest exact; `alone share`: alone RMS² / Σ alone RMS². `cumulative`: the profile in every unit up to and including this one; `added`: the part of the mean-square error this unit adds to the units before it (sums to 100 %).\n\n";
            s += "| unit | instrs | alone RMS | alone max | alone share | cumulative RMS | cumulative max | added |\n";
            s += "|---|---|---|---|---|---|---|---|\n";
            for u in &a.units {
                s += &format!(
                    "| {} | {} | {} | {} | {:.1}% | {} | {} | {:.1}% |\n",
                    u.unit,
                    u.instructions,
                    f(u.alone_rms_lsb, 4),
                    f(u.alone_max_lsb, 3),
                    100.0 * u.alone_share,
                    f(u.cumulative_rms_lsb, 4),
                    f(u.cumulative_max_lsb, 3),
                    100.0 * u.incremental_share
                );
            }
            s += &format!(
                "\nAll units emulated: RMS {} LSB (max {}); the profile's own run: RMS {} LSB (max {}). √Σ alone² = {}, Σ alone = {}.\n",
                f(a.emulated_rms_lsb, 4),
                f(a.emulated_max_lsb, 3),
                f(a.actual_rms_lsb, 4),
                f(a.actual_max_lsb, 3),
                f(a.quadrature_sum_lsb, 4),
                f(a.linear_sum_lsb, 4)
            );
        }
        for k in &self.not_attributed {
            s += &format!("\n{} is not attributed: {}.\n", k.profile, k.why);
        }
        for w in &self.warnings {
            s += &format!("\n**Warning:** {w}.\n");
        }
        if !self.worst.is_empty() {
            s += &format!(
                "\nHeat maps (`--out`: `heat_….png`, output | its variant's ideal | error): black where equal, red to yellow at {} LSB and above, the colour bar under the map from 0 to that scale with a tick every quarter; one scale for every map of the study.\n",
                f(self.heat_scale_lsb, 3)
            );
        }
        s
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a study serialises")
    }

    /// Writes study.csv, study.json and the figures into `dir` as one set
    /// ([`crate::files::StagedSet`]: a failure leaves the previous study whole); returns the
    /// paths written.
    pub fn write(&self, out: &Path) -> Result<Vec<std::path::PathBuf>, String> {
        let set = crate::files::StagedSet::new(out)?;
        self.write_into(set.path())?;
        set.commit()
    }

    fn write_into(&self, dir: &Path) -> Result<(), String> {
        let csv_path = dir.join("study.csv");
        let mut w = csv::Writer::from_path(&csv_path)
            .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        for r in &self.rows {
            w.serialize(CsvRow::of(r))
                .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        }
        w.flush()
            .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        let json_path = dir.join("study.json");
        std::fs::write(
            &json_path,
            serde_json::to_string_pretty(&self.json()).unwrap(),
        )
        .map_err(|e| format!("{}: {e}", json_path.display()))?;
        crate::study::plot::error_vs_time(&self.rows, dir)?;
        for a in &self.attributions {
            plot::attribution(a, dir)?;
        }
        for (label, out, reference) in &self.worst {
            let pic = compare::picture(out, reference, self.heat_scale_lsb, 1.0)
                .map_err(|e| e.to_string())?;
            let pic = enlarged(&pic, HEAT_MIN_HEIGHT.div_ceil(pic.height.max(1)));
            let path = dir.join(format!("heat_{}.png", file_safe(label)));
            pic.save(&path, 8)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(())
    }
}
