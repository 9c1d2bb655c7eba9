//! The broken-program corpus: every `tests/broken/*.pipe` must fail to compile, and its first
//! diagnostic must be where, and say what, the file's first line expects:
//!
//! ```text
//! # expect: [FILE:]LINE:COL MESSAGE FRAGMENT
//! ```
//!
//! FILE (a path suffix) is given when the error is in a `use`d file (`tests/broken/include/`).

use fixedpipe::lang::{CompileOptions, Diagnostics, compile_file};
use std::path::PathBuf;

struct Expect {
    file: Option<String>,
    line: u32,
    col: u32,
    fragment: String,
}

fn parse_expect(first_line: &str) -> Option<Expect> {
    let rest = first_line.strip_prefix("# expect: ")?;
    let (loc, fragment) = rest.split_once(' ')?;
    let mut parts: Vec<&str> = loc.rsplitn(3, ':').collect();
    parts.reverse();
    let (file, line, col) = match parts.as_slice() {
        [file, line, col] => (Some(file.to_string()), line, col),
        [line, col] => (None, line, col),
        _ => return None,
    };
    Some(Expect {
        file,
        line: line.parse().ok()?,
        col: col.parse().ok()?,
        fragment: fragment.to_string(),
    })
}

fn corpus() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/broken");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("tests/broken exists")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "pipe"))
        .collect();
    files.sort();
    files
}

#[test]
fn corpus_is_large_enough() {
    let n = corpus().len();
    assert!(n >= 35, "the broken corpus has only {n} programs");
}

#[test]
fn every_broken_program_fails_where_expected() {
    let mut failures = Vec::new();
    for path in corpus() {
        let text = std::fs::read_to_string(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let Some(expect) = parse_expect(text.lines().next().unwrap_or("")) else {
            failures.push(format!(
                "{name}: the first line is not `# expect: LINE:COL FRAGMENT`"
            ));
            continue;
        };
        let diags: Diagnostics = match compile_file(&path, &CompileOptions::default()) {
            Ok(_) => {
                failures.push(format!("{name}: compiled without errors"));
                continue;
            }
            Err(d) => d,
        };
        let d = &diags.0[0];
        let file_ok = match &expect.file {
            Some(f) => d.file.to_string_lossy().ends_with(f.as_str()),
            None => d.file == path,
        };
        if !file_ok
            || (d.line, d.col) != (expect.line, expect.col)
            || !d.message.contains(&expect.fragment)
        {
            failures.push(format!(
                "{name}: expected {}{}:{} `{}`, got {}:{}:{} `{}`",
                expect
                    .file
                    .as_deref()
                    .map(|f| format!("{f}:"))
                    .unwrap_or_default(),
                expect.line,
                expect.col,
                expect.fragment,
                d.file.display(),
                d.line,
                d.col,
                d.message
            ));
        }
        // Every diagnostic is usable: located, explained, with the source line for the caret.
        for d in &diags.0 {
            if d.line < 1
                || d.col < 1
                || d.message.is_empty()
                || d.help.as_deref().is_none_or(str::is_empty)
                || d.source_line.is_empty()
            {
                failures.push(format!("{name}: incomplete diagnostic {d:?}"));
            }
        }
        let rendered = diags.to_string();
        if !rendered.contains(&format!("{}:{}:{}", d.file.display(), d.line, d.col))
            || !rendered.contains('^')
            || !rendered.contains("= help: ")
        {
            failures.push(format!(
                "{name}: rendering lacks location, caret or help:\n{rendered}"
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of the corpus failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
