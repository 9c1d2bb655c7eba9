//! `print_program` round trip: every sample program and every `programs/*.pipe` compiles, and
//! printing the expanded program and compiling the text again gives the same instructions and
//! stage labels (spans differ: they point into the printed text).

mod common;

use common::root;
use fixedpipe::lang::{CompileOptions, compile, compile_file, print_program};
use fixedpipe::vm::instr::Program;
use std::path::{Path, PathBuf};

/// The language's sample programs and the project's programs.
fn programs() -> Vec<PathBuf> {
    let mut files = Vec::new();
    for dir in ["src/lang/samples", "programs"] {
        let Ok(entries) = std::fs::read_dir(root().join(dir)) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "pipe") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

fn assert_round_trip(name: &Path, p: &Program) {
    let text = print_program(p);
    let again = compile(
        &text,
        Path::new("expanded.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_or_else(|d| {
        panic!(
            "{}: the printed program does not compile:\n{d}\n--- printed:\n{text}",
            name.display()
        )
    });
    assert_eq!(p.instrs.len(), again.instrs.len(), "{}", name.display());
    for (k, (a, b)) in p.instrs.iter().zip(&again.instrs).enumerate() {
        assert_eq!(
            (&a.instr, &a.stage),
            (&b.instr, &b.stage),
            "{}: instruction {k} ({})",
            name.display(),
            text.lines().nth(k + 1).unwrap_or("")
        );
    }
    // Printing is a fixed point: the reprinted text differs only in its location comments.
    let strip = |t: &str| {
        t.lines()
            .map(|l| l.split("  # ").next().unwrap_or("").to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(
        strip(&text),
        strip(&print_program(&again)),
        "{}",
        name.display()
    );
}

#[test]
fn every_program_round_trips() {
    let files = programs();
    assert!(files.len() >= 3, "the sample programs are missing");
    for path in &files {
        let p = compile_file(path, &CompileOptions::default())
            .unwrap_or_else(|d| panic!("{}:\n{d}", path.display()));
        // (A library of blocks and params, like common.pipe, may expand to nothing.)
        assert!(p.instrs.iter().all(|l| l.span.line >= 1 && l.span.col >= 1));
        assert_round_trip(path, &p);
        if std::env::var_os("FIXEDPIPE_SHOW_EXPANDED").is_some() {
            println!("==== {}\n{}", path.display(), print_program(&p));
        }
    }
}
