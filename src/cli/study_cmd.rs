//! `fixedpipe study`: the profile list, the sweep's configuration and its output.

use super::*;

/// Splits a profile list: on `;` when there is one, else on `,` with `key=value` parts joining
/// the profile before them.
pub fn split_profiles(text: &str) -> Result<Vec<Profile>, Failure> {
    let mut names: Vec<String> = Vec::new();
    if text.contains(';') {
        names = text.split(';').map(|s| s.trim().to_string()).collect();
    } else {
        for part in text.split(',').map(str::trim) {
            match names.last_mut() {
                Some(last) if part.contains('=') => {
                    last.push(',');
                    last.push_str(part);
                }
                _ => names.push(part.to_string()),
            }
        }
    }
    names
        .iter()
        .filter(|n| !n.is_empty())
        .map(|n| Profile::parse(n).map_err(|e| Failure::usage(format!("error: {e}"))))
        .collect::<Result<Vec<_>, _>>()
        .and_then(|v| {
            if v.is_empty() {
                Err(Failure::usage(format!("error: no profiles in `{text}`")))
            } else {
                Ok(v)
            }
        })
}

#[allow(clippy::too_many_arguments)]
pub(super) fn study_cmd(
    args: &ProgramArgs,
    profiles: &str,
    sizes: Option<&str>,
    variants: &[String],
    runs: usize,
    attribute: Option<&str>,
    by: By,
    within: &[String],
    out: Option<&Path>,
    json: bool,
) -> Result<(), Failure> {
    use crate::study;
    let profiles = split_profiles(profiles)?;
    let sizes: Vec<Option<u32>> = match sizes {
        None => vec![None],
        Some(text) => text
            .split(',')
            .map(|s| {
                let s = s.trim();
                match s.parse::<u32>() {
                    Ok(n) if n >= 1 => Ok(Some(n)),
                    _ => Err(Failure::usage(format!(
                        "error: --sizes: `{s}` is not a whole number ≥ 1"
                    ))),
                }
            })
            .collect::<Result<_, _>>()?,
    };
    if runs == 0 {
        return Err(Failure::usage("error: --runs must be at least 1"));
    }
    let mut vs = vec![study::Variant::baseline()];
    for v in variants {
        vs.push(study::Variant::parse(v).map_err(|e| Failure::usage(format!("error: {e}")))?);
    }
    let attribute = match attribute {
        Some("none") => Vec::new(),
        Some(text) => split_profiles(text)?,
        None => profiles
            .iter()
            .filter(|p| study::has_grid(p))
            .cloned()
            .collect(),
    };
    let grouping = match (by, within.is_empty()) {
        (By::Stage, true) => study::Grouping::Stage,
        (By::Stage, false) => study::Grouping::Within(within.to_vec()),
        (By::Instruction, true) => study::Grouping::Instruction,
        (By::Instruction, false) => {
            return Err(Failure::usage(
                "error: --within refines --by stage; --by instruction already splits every stage",
            ));
        }
    };
    // Every row compiles through the same path as `run`: --scene, then --set, then the row's
    // size and variant overrides (later ones win).
    let compiler = |p: &Profile, extra: &[String]| -> Result<Program, String> {
        let mut a = args.clone();
        a.precision = p.name.clone();
        a.set.extend(extra.iter().cloned());
        compile(&a, None, None)
            .map(|(prog, _)| prog)
            .map_err(|f| f.message)
    };
    // Fail on a bad program or override before anything runs.
    let first = compiler(
        &profiles[0],
        &sizes[0]
            .map(|n| vec![format!("size={n}")])
            .unwrap_or_default(),
    )
    .map_err(Failure::usage)?;
    for v in &vs[1..] {
        compiler(&profiles[0], &v.overrides).map_err(Failure::usage)?;
    }
    let cfg = study::Config {
        profiles,
        sizes,
        variants: vs,
        runs,
        attribute,
        grouping,
    };
    if let study::Grouping::Within(stages) = &cfg.grouping {
        for s in stages {
            if !first
                .instrs
                .iter()
                .any(|li| li.stage.as_deref() == Some(s.as_str()))
            {
                return Err(Failure::usage(format!(
                    "error: --within `{s}`: the program has no stage of that name"
                )));
            }
        }
    }
    let total = study::total_runs(&cfg, study::units(&first, &cfg.grouping).1.len());
    let progress = std::io::stderr().is_terminal().then(|| {
        let pb = indicatif::ProgressBar::new(total);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs {elapsed} {eta}")
                .unwrap(),
        );
        pb
    });
    let name = args.program.display().to_string();
    let result = study::run(&cfg, &name, &compiler, || {
        if let Some(pb) = &progress {
            pb.inc(1);
        }
    });
    if let Some(pb) = progress {
        pb.finish_and_clear();
    }
    let st = result.map_err(|e| Failure::runtime(format!("error: {e}")))?;
    let written = match out {
        Some(dir) => st
            .write(dir)
            .map_err(|e| Failure::runtime(format!("error: {e}")))?,
        None => Vec::new(),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&st.json()).unwrap());
    } else {
        print!("{}", st.markdown());
        for p in &written {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}
