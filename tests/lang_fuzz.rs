//! Fuzzing the front end: random bytes, random token soups and random mutations of every
//! known program go to `compile`. It must never panic or hang, every error must be located
//! (line ≥ 1, col ≥ 1) with a message, and whatever compiles must survive the print round trip.

use fixedpipe::lang::{CompileOptions, compile, print_program};
use proptest::prelude::*;
use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Every `.pipe` file the project has: the language samples, `programs/`, the broken corpus.
fn corpus() -> &'static Vec<(PathBuf, String)> {
    static FILES: OnceLock<Vec<(PathBuf, String)>> = OnceLock::new();
    FILES.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let mut files = Vec::new();
        for dir in [
            "src/lang/samples",
            "programs",
            "tests/broken",
            "tests/broken/include",
        ] {
            let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                if p.extension().is_some_and(|x| x == "pipe")
                    && let Ok(text) = std::fs::read_to_string(&p)
                {
                    files.push((p, text));
                }
            }
        }
        files.sort();
        files
    })
}

/// `use` reads only from the in-memory corpus: a mutated path can never reach a device file.
fn read_corpus(path: &Path) -> io::Result<String> {
    static MAP: OnceLock<HashMap<PathBuf, String>> = OnceLock::new();
    let map = MAP.get_or_init(|| corpus().iter().cloned().collect());
    map.get(path)
        .cloned()
        .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "not in the fuzz corpus"))
}

/// The properties every input must have.
fn check(source: &str, file: &Path) {
    let opts = CompileOptions {
        read_file: &read_corpus,
        ..Default::default()
    };
    let start = Instant::now();
    let result = compile(source, file, &opts);
    let took = start.elapsed();
    assert!(took < Duration::from_secs(30), "compile took {took:?}");
    match result {
        Err(diags) => {
            assert!(!diags.0.is_empty(), "an error without diagnostics");
            for d in &diags.0 {
                assert!(d.line >= 1 && d.col >= 1, "unlocated diagnostic {d:?}");
                assert!(!d.message.is_empty(), "empty message {d:?}");
            }
            let _ = diags.to_string();
        }
        Ok(program) => {
            // Whatever compiles must print and read back to the same instructions.
            if program.instrs.len() <= 20_000 {
                let text = print_program(&program);
                let again = compile(&text, Path::new("expanded.pipe"), &CompileOptions::default())
                    .unwrap_or_else(|d| panic!("printed program does not compile:\n{d}\n--- printed:\n{text}\n--- from:\n{source}"));
                assert_eq!(program.instrs.len(), again.instrs.len(), "\n{text}");
                for (a, b) in program.instrs.iter().zip(&again.instrs) {
                    assert_eq!(
                        (&a.instr, &a.stage),
                        (&b.instr, &b.stage),
                        "\n--- printed:\n{text}"
                    );
                }
            }
        }
    }
}

const VOCAB: &[&str] = &[
    "param",
    "let",
    "set",
    "report",
    "image",
    "table",
    "kernel",
    "separable",
    "texture",
    "texture_from",
    "enable",
    "disable",
    "color_table",
    "post_convolution_color_table",
    "pixel_transfer",
    "red_scale",
    "post_color_matrix_alpha_bias",
    "convolution_filter",
    "convolution_2d",
    "separable_2d",
    "convolution_border",
    "constant_border",
    "color_matrix",
    "identity",
    "histogram",
    "minmax",
    "sink",
    "pixel_texture",
    "replace",
    "linear",
    "repeat",
    "blend_func",
    "src_alpha",
    "one_minus_src_alpha",
    "blend_equation",
    "func_add",
    "blend_color",
    "color_mask",
    "target",
    "raster_pos",
    "draw",
    "copy",
    "read",
    "into",
    "clear",
    "clear_accum",
    "accum",
    "load",
    "return",
    "save",
    "bits",
    "encoding",
    "scale",
    "bias",
    "stage",
    "for",
    "in",
    "if",
    "else",
    "block",
    "call",
    "use",
    "assert",
    "def",
    "when",
    "sum",
    "max",
    "f",
    ":",
    "wave",
    "waves",
    "new",
    "ramp_x",
    "noise",
    "seed",
    "color",
    "rgba",
    "luminance",
    "1d",
    "2d",
    "3d",
    "row",
    "column",
    "fb",
    "h",
    "size",
    "x",
    "u",
    "v",
    "i",
    "j",
    "k",
    "w",
    "lo",
    "pi",
    "and",
    "or",
    "not",
    "minmax_min",
    "width",
    "pixel",
    "select",
    "len",
    "sqrt",
    "min",
    "0",
    "1",
    "-1",
    "2",
    "3",
    "256",
    "0.5",
    "1e9",
    "100000",
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    ",",
    ";",
    "=",
    "==",
    "+",
    "-",
    "*",
    "/",
    "^",
    "<",
    "..",
    "..=",
    "\"out.png\"",
    "\"common.pipe\"",
    "\"s\"",
    "#",
    "\\",
    "\"",
];

fn fuzz_cases() -> u32 {
    std::env::var("LANG_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(500)
}

/// A fixed seed (`LANG_FUZZ_SEED` changes it), so that CI runs the same cases every time and
/// a failure there reproduces here.
fn fuzz_config() -> ProptestConfig {
    ProptestConfig {
        cases: fuzz_cases(),
        rng_seed: proptest::test_runner::RngSeed::Fixed(
            std::env::var("LANG_FUZZ_SEED")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0x1A6F),
        ),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// True once `LANG_FUZZ_SECONDS` (default 60) have passed since the first case: later cases
/// return at once, so the fuzz's time is capped on a slow machine.
fn out_of_time() -> bool {
    static START: OnceLock<Instant> = OnceLock::new();
    let start = *START.get_or_init(Instant::now);
    let cap = std::env::var("LANG_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    start.elapsed() > Duration::from_secs(cap)
}

#[derive(Clone, Debug)]
enum Mutation {
    DeleteChar(prop::sample::Index),
    InsertChar(prop::sample::Index, char),
    DuplicateChar(prop::sample::Index),
    SwapChars(prop::sample::Index, prop::sample::Index),
    DeleteLine(prop::sample::Index),
    DuplicateLine(prop::sample::Index),
    SwapLines(prop::sample::Index, prop::sample::Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    use prop::sample::Index;
    let ch = prop_oneof![
        prop::sample::select(vec![
            '(', ')', '[', ']', '{', '}', '"', '#', '-', '0', '9', '.', ',', '=', '\n', ' ', 'x',
            'é'
        ]),
        any::<char>(),
    ];
    prop_oneof![
        any::<Index>().prop_map(Mutation::DeleteChar),
        (any::<Index>(), ch).prop_map(|(i, c)| Mutation::InsertChar(i, c)),
        any::<Index>().prop_map(Mutation::DuplicateChar),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::SwapChars(a, b)),
        any::<Index>().prop_map(Mutation::DeleteLine),
        any::<Index>().prop_map(Mutation::DuplicateLine),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
    ]
}

fn apply(text: &str, muts: &[Mutation]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for m in muts {
        match m {
            Mutation::DeleteChar(i) if !chars.is_empty() => {
                chars.remove(i.index(chars.len()));
            }
            Mutation::InsertChar(i, c) => {
                let k = i.index(chars.len() + 1);
                chars.insert(k, *c);
            }
            Mutation::DuplicateChar(i) if !chars.is_empty() => {
                let k = i.index(chars.len());
                chars.insert(k, chars[k]);
            }
            Mutation::SwapChars(a, b) if !chars.is_empty() => {
                let (a, b) = (a.index(chars.len()), b.index(chars.len()));
                chars.swap(a, b);
            }
            Mutation::DeleteLine(i) | Mutation::DuplicateLine(i) | Mutation::SwapLines(i, _) => {
                let s: String = chars.iter().collect();
                let mut lines: Vec<&str> = s.split('\n').collect();
                let k = i.index(lines.len());
                match m {
                    Mutation::DeleteLine(_) => {
                        lines.remove(k);
                    }
                    Mutation::DuplicateLine(_) => lines.insert(k, lines[k]),
                    Mutation::SwapLines(_, j) => {
                        let j = j.index(lines.len());
                        lines.swap(k, j);
                    }
                    _ => {}
                }
                chars = lines.join("\n").chars().collect();
            }
            _ => {}
        }
    }
    chars.into_iter().collect()
}

/// A statement tree of `stage`, `when`, `for` and `draw`, for the printer's nesting.
#[derive(Clone, Debug)]
enum Nest {
    Draw,
    Stage(&'static str, Vec<Nest>),
    When(u8, Vec<Nest>),
    For(Vec<Nest>),
}

fn nest() -> impl Strategy<Value = Nest> {
    let leaf = Just(Nest::Draw);
    leaf.prop_recursive(5, 40, 4, |inner| {
        let kids = prop::collection::vec(inner, 0..4);
        prop_oneof![
            (prop::sample::select(vec!["a", "b", "c"]), kids.clone())
                .prop_map(|(l, k)| Nest::Stage(l, k)),
            (0u8..4, kids.clone()).prop_map(|(c, k)| Nest::When(c, k)),
            kids.prop_map(Nest::For),
        ]
    })
}

fn render(n: &Nest, out: &mut String) {
    let block = |kids: &[Nest], out: &mut String| {
        out.push_str(" {\n");
        for k in kids {
            render(k, out);
        }
        out.push_str("}\n");
    };
    match n {
        Nest::Draw => out.push_str("draw fb\n"),
        Nest::Stage(l, kids) => {
            out.push_str(&format!("stage \"{l}\""));
            block(kids, out);
        }
        // Conditions 0 and 1 are run-time; 2 and 3 are known at compile time.
        Nest::When(c, kids) => {
            out.push_str(match c {
                0 => "when lo > 0.5",
                1 => "when lo < 1 and lo > 0",
                2 => "when 1 > 0",
                _ => "when false",
            });
            block(kids, out);
        }
        Nest::For(kids) => {
            out.push_str("for k in 0..2");
            block(kids, out);
        }
    }
}

proptest! {
    #![proptest_config(fuzz_config())]

    /// `when` blocks and stage labels nest in any order and still print and read back the same
    /// (`check` compares instructions and stage labels after the round trip).
    #[test]
    fn nested_whens_and_stages_round_trip(tree in prop::collection::vec(nest(), 1..4)) {
        if out_of_time() { return Ok(()); }
        let mut src = String::from("image fb = new 2 2\ntarget fb\nset lo = minmax_max(r)\n");
        for n in &tree {
            render(n, &mut src);
        }
        check(&src, Path::new("nest.pipe"));
        let program = compile(&src, Path::new("nest.pipe"), &CompileOptions::default())
            .unwrap_or_else(|d| panic!("{d}\n{src}"));
        // Every count stays inside the program.
        for (k, l) in program.instrs.iter().enumerate() {
            if let fixedpipe::vm::instr::Instr::SkipUnless { count, .. } = l.instr {
                prop_assert!(k + count < program.instrs.len());
            }
        }
    }
}

proptest! {
    // LANG_FUZZ_CASES=100000 for a long campaign.
    #![proptest_config(fuzz_config())]

    #[test]
    fn random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..1500)) {
        if out_of_time() { return Ok(()); }
        check(&String::from_utf8_lossy(&bytes), Path::new("bytes.pipe"));
    }

    #[test]
    fn random_printable_text(text in "[ -~\n\t]{0,800}") {
        if out_of_time() { return Ok(()); }
        check(&text, Path::new("text.pipe"));
    }

    #[test]
    fn token_soup(tokens in prop::collection::vec((prop::sample::select(VOCAB), prop::sample::select(vec![" ", " ", "", "\n", "  "])), 0..150)) {
        if out_of_time() { return Ok(()); }
        let text: String = tokens.iter().map(|(t, sep)| format!("{t}{sep}")).collect();
        check(&text, Path::new("soup.pipe"));
    }

    #[test]
    fn mutated_programs(file in any::<prop::sample::Index>(), muts in prop::collection::vec(mutation(), 1..8)) {
        if out_of_time() { return Ok(()); }
        let files = corpus();
        let (path, text) = &files[file.index(files.len())];
        check(&apply(text, &muts), path);
    }
}

#[test]
fn corpus_is_present() {
    let n = corpus().len();
    assert!(n >= 40, "only {n} programs to mutate");
}

/// Inputs built to break recursive parsers and naive expanders.
#[test]
fn pathological_inputs_are_refused_quickly() {
    let long = "x".repeat(100_000);
    let cases = [
        "(".repeat(100_000),
        "[".repeat(100_000),
        "{".repeat(100_000),
        format!("let a = {}1", "-".repeat(100_000)),
        format!("let a = {}1", "not ".repeat(50_000)),
        format!("let a = 2{}", "^2".repeat(50_000)),
        format!("for k in 0..2 {{\n{}", "for j in 0..2 {\n".repeat(5_000)),
        format!("let {long} = 1\ndraw {long}"),
        "param l = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]".into(),
        "block f(e, n) { if n > 0 { call f([e, e], n - 1) } }\ncall f(1, 60)".into(),
        "block f(e, n) { if n > 0 { call f(e + e, n - 1) } else { set r = e } }\nset s = 1\ncall f(s, 60)".into(),
        // Each table holds 16384 values: the loop would define 1.6 billion.
        format!("let l = [{}]\nfor i in 0..100000 {{ table t = table 4096 rgba l }}", "0.5 ".repeat(16384)),
        "let l = [1 2 3 4 5 6 7 8]\nfor a in l { for b in l { for c in l { for d in l { for e in l { for f in l { for g in l { set r = a } } } } } } }".into(),
        // Defs that double their argument, nested: 2^60 nodes if inlined naively.
        format!("def d(a) = a + a\nlet y = {}1{}", "d(".repeat(60), ")".repeat(60)),
        // Each def squares the one before it; reductions nested four deep.
        format!(
            "def f0(a) = a * a\n{}let y = f20(1)",
            (1..=20).map(|k| format!("def f{k}(a) = f{}(f{}(a))\n", k - 1, k - 1)).collect::<String>()
        ),
        "let s = sum(a in 0..99999: sum(b in 0..99999: sum(c in 0..99999: sum(d in 0..99999: a))))".into(),
        // A long chain of defs, and a run-time tree that doubles in a table body.
        format!(
            "def f0(a) = a\n{}let y = f999(1)",
            (1..1000).map(|k| format!("def f{k}(a) = f{}(a) + 1\n", k - 1)).collect::<String>()
        ),
        format!("def d(a) = a * a\ntable t = table 4 luminance {{ {}x{} }}", "d(".repeat(40), ")".repeat(40)),
        // A `when` per iteration, nested: the instruction limit still holds.
        "image a = new 2 2\ntarget a\nset lo = 1\nfor i in 0..10000 { when lo > i { for j in 0..10000 { when lo > j { draw a } } } }".into(),
    ];
    for src in &cases {
        let start = Instant::now();
        let r = compile(src, Path::new("p.pipe"), &CompileOptions::default());
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{}…",
            &src[..40.min(src.len())]
        );
        let Err(d) = r else {
            panic!(
                "pathological input compiled: {}…",
                &src[..60.min(src.len())]
            )
        };
        assert!(
            d.0.iter()
                .all(|d| d.line >= 1 && d.col >= 1 && !d.message.is_empty())
        );
    }
}

/// `compile` runs on its own large stack, so a small caller stack is safe.
#[test]
fn small_caller_stacks_are_safe() {
    let src = format!("let a = {}1{}", "(".repeat(99), ")".repeat(99));
    std::thread::Builder::new()
        .stack_size(64 * 1024)
        .spawn(move || {
            compile(&src, Path::new("p.pipe"), &CompileOptions::default())
                .expect("99 levels are allowed");
        })
        .unwrap()
        .join()
        .unwrap();
}
