//! Expansion tests: folding, loops, `if`, blocks, `use`, spans, stages, params, checks, and
//! the print round trip.

use super::*;
use crate::vm::expr::{BinOp, Coord, Expr, Query};
use crate::vm::instr::*;
use std::collections::HashMap;
use std::io;
use std::path::PathBuf;

const COMMON: &str = include_str!("samples/common.pipe");
const SKETCH: &str = include_str!("samples/caustics_sketch.pipe");
const FEATURES: &str = include_str!("samples/features.pipe");

/// Reads from an in-memory file system.
fn vfs(files: &[(&str, &str)]) -> impl Fn(&Path) -> io::Result<String> {
    let map: HashMap<PathBuf, String> = files
        .iter()
        .map(|(p, t)| (PathBuf::from(p), t.to_string()))
        .collect();
    move |p: &Path| {
        map.get(p)
            .cloned()
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "no such file"))
    }
}

fn compile_with(
    src: &str,
    files: &[(&str, &str)],
    overrides: &[(&str, ParamValue)],
) -> Result<Program, Diagnostics> {
    let read = vfs(files);
    let opts = CompileOptions {
        overrides: overrides
            .iter()
            .map(|(n, v)| (n.to_string(), v.clone()))
            .collect(),
        read_file: &read,
        ..Default::default()
    };
    compile(src, Path::new("main.pipe"), &opts)
}

fn ok(src: &str) -> Program {
    compile_with(src, &[], &[]).unwrap_or_else(|d| panic!("{d}"))
}

fn instrs(src: &str) -> Vec<Instr> {
    ok(src).instrs.into_iter().map(|l| l.instr).collect()
}

fn first_error(src: &str) -> Diagnostic {
    match compile_with(src, &[], &[]) {
        Ok(_) => panic!("expected an error from:\n{src}"),
        Err(d) => d.0[0].clone(),
    }
}

fn lit(v: f64) -> Expr {
    Expr::Lit(v)
}

/// Prints, re-parses and compares instructions and stage labels (spans differ).
fn assert_round_trip(p: &Program) {
    let text = print_program(p);
    let again = compile(
        &text,
        Path::new("expanded.pipe"),
        &CompileOptions::default(),
    )
    .unwrap_or_else(|d| panic!("{d}\n--- printed:\n{text}"));
    assert_eq!(p.instrs.len(), again.instrs.len(), "{text}");
    assert_eq!(p.inputs, again.inputs, "{text}");
    for (a, b) in p.instrs.iter().zip(&again.instrs) {
        assert_eq!(
            (&a.instr, &a.stage),
            (&b.instr, &b.stage),
            "\n--- printed:\n{text}"
        );
    }
}

const HEADER: &str = "image fb = new 8 8\ntarget fb\n";

#[test]
fn constants_fold_to_literals() {
    let is = instrs(&format!(
        "{HEADER}param size = 256\nlet half = size / 2\nraster_pos half -half\nraster_pos (-2^2) 2^-1*4\ncopy 0 0 max(1, 3) floor(pi)"
    ));
    assert_eq!(
        is[2],
        Instr::RasterPos {
            x: lit(128.0),
            y: lit(-128.0)
        }
    );
    assert_eq!(
        is[3],
        Instr::RasterPos {
            x: lit(-4.0),
            y: lit(2.0)
        }
    );
    assert_eq!(
        is[4],
        Instr::Copy {
            x: Box::new(lit(0.0)),
            y: Box::new(lit(0.0)),
            width: Box::new(lit(3.0)),
            height: Box::new(lit(3.0))
        }
    );
}

#[test]
fn run_time_parts_stay_trees() {
    let is = instrs(
        "set lo = minmax_min(r)\nset range = minmax_max(red) - lo + 2 * 3\nreport r = histogram(b, 4 + 1)",
    );
    assert_eq!(
        is[0],
        Instr::Let {
            name: "lo".into(),
            value: Expr::Query(Query::MinmaxMin(0))
        }
    );
    let expect = Expr::Bin(
        BinOp::Add,
        Box::new(Expr::Bin(
            BinOp::Sub,
            Box::new(Expr::Query(Query::MinmaxMax(0))),
            Box::new(Expr::Query(Query::Register("lo".into()))),
        )),
        Box::new(lit(6.0)),
    );
    assert_eq!(
        is[1],
        Instr::Let {
            name: "range".into(),
            value: expect
        }
    );
    assert_eq!(
        is[2],
        Instr::Report {
            name: "r".into(),
            value: Expr::Query(Query::Histogram {
                component: 2,
                bin: Box::new(lit(5.0))
            })
        }
    );
}

#[test]
fn bodies_use_coordinates_and_lists_group_entries() {
    let is = instrs(
        "table sq = table 4 luminance { x * x }\ntable c = table 2 rgba { x }\ntable l = table 2 rgba [0 0 0 1, 1 1 1 1]\n\
         table f = table 2 rgba [0 0 0 1 1 1 1 1]\nkernel k = kernel 3 1 luminance [-0.5 0 0.5]\ntexture t = texture 2d 2 2 luminance_alpha { u, v }",
    );
    let xx = Expr::Bin(
        BinOp::Mul,
        Box::new(Expr::Var(Coord::X)),
        Box::new(Expr::Var(Coord::X)),
    );
    let Instr::Table {
        body: Body::Expr(e),
        width,
        ..
    } = &is[0]
    else {
        panic!()
    };
    assert_eq!((e.as_slice(), &**width), (&[xx][..], &lit(4.0)));
    let Instr::Table {
        body: Body::Expr(e),
        ..
    } = &is[1]
    else {
        panic!()
    };
    assert_eq!(e.len(), 4, "one expression serves every component");
    let entries = vec![
        vec![lit(0.0), lit(0.0), lit(0.0), lit(1.0)],
        vec![lit(1.0); 4],
    ];
    assert!(matches!(&is[2], Instr::Table { body: Body::List(l), .. } if *l == entries));
    assert!(matches!(&is[3], Instr::Table { body: Body::List(l), .. } if *l == entries));
    assert!(
        matches!(&is[4], Instr::Kernel { body: Body::List(l), height, .. } if l.len() == 3 && **height == lit(1.0))
    );
    assert!(
        matches!(&is[5], Instr::Texture { dims: 2, body: Body::Expr(e), .. } if e[1] == Expr::Var(Coord::V))
    );
}

#[test]
fn loops_unroll_with_spans_of_the_body() {
    let p = ok(&format!(
        "{HEADER}for k in 0..3 {{\n  raster_pos k 0\n}}\nfor w in [[1, 2], [3, 4]] {{ raster_pos w[0] w[1] }}\nfor k in 2..=2 {{ draw fb }}\nfor k in 3..0 {{ draw fb }}"
    ));
    let xs: Vec<(Instr, u32, u32)> = p.instrs[2..]
        .iter()
        .map(|l| (l.instr.clone(), l.span.line, l.span.col))
        .collect();
    assert_eq!(xs.len(), 6);
    for (k, x) in xs.iter().take(3).enumerate() {
        assert_eq!(
            *x,
            (
                Instr::RasterPos {
                    x: lit(k as f64),
                    y: lit(0.0)
                },
                4,
                3
            )
        );
    }
    assert_eq!(
        xs[4].0,
        Instr::RasterPos {
            x: lit(3.0),
            y: lit(4.0)
        }
    );
    assert_eq!(xs[5].0, Instr::Draw { image: "fb".into() });
    assert_eq!(&*p.instrs[0].span.file, "main.pipe");
}

#[test]
fn ranges_step_up_and_down() {
    let xs = |src: &str| -> Vec<f64> {
        instrs(&format!("for k in {src} {{ set r = k }}"))
            .into_iter()
            .map(|i| match i {
                Instr::Let {
                    value: Expr::Lit(v),
                    ..
                } => v,
                other => panic!("{other:?}"),
            })
            .collect()
    };
    assert_eq!(xs("0..3"), [0.0, 1.0, 2.0]);
    assert_eq!(xs("0..=3"), [0.0, 1.0, 2.0, 3.0]);
    assert_eq!(xs("0..7 step 3"), [0.0, 3.0, 6.0]);
    assert_eq!(xs("0..=6 step 3"), [0.0, 3.0, 6.0]);
    assert_eq!(xs("5..0 step -2"), [5.0, 3.0, 1.0]);
    assert_eq!(xs("5..=1 step -2"), [5.0, 3.0, 1.0]);
    assert_eq!(xs("3..0"), Vec::<f64>::new());
    assert_eq!(xs("0..3 step -1"), Vec::<f64>::new());
    assert!(
        first_error("for k in 0..3 step 0 { }")
            .message
            .contains("step cannot be 0")
    );
    assert!(
        first_error("for k in 0..1000000000 step 2 { }")
            .message
            .contains("runaway loop: 500000000 iterations")
    );
}

#[test]
fn ifs_resolve_at_compile_time() {
    let src = |n: i32| {
        format!(
            "{HEADER}param n = {n}\nif n > 2 {{ raster_pos 1 0 }} else if n == 2 or n < 0 {{ raster_pos 2 0 }}\nelse {{ raster_pos 3 0 }}"
        )
    };
    for (n, x) in [(5, 1.0), (2, 2.0), (-1, 2.0), (0, 3.0)] {
        assert_eq!(
            instrs(&src(n))[2],
            Instr::RasterPos {
                x: lit(x),
                y: lit(0.0)
            },
            "n = {n}"
        );
    }
    // The left side of `and` decides alone, so the right side may be invalid.
    assert_eq!(
        instrs("let l = []\nif len(l) > 0 and l[0] > 1 { set a = 1 }").len(),
        0
    );
}

#[test]
fn blocks_substitute_names_and_numbers() {
    let p = ok(&format!(
        "{HEADER}image src = ramp_x 8 8\nblock blit(img, dx) {{\n  raster_pos dx 0\n  draw img\n  image out = new dx 1\n}}\ncall blit(src, 3)\ncall blit(fb, 2)\ncall blit(src, 1)"
    ));
    let is: Vec<&Instr> = p.instrs.iter().map(|l| &l.instr).collect();
    assert_eq!(
        is[3],
        &Instr::RasterPos {
            x: lit(3.0),
            y: lit(0.0)
        }
    );
    assert_eq!(
        is[4],
        &Instr::Draw {
            image: "src".into()
        }
    );
    assert!(
        matches!(is[5], Instr::Image { name, width, .. } if name == "out" && **width == lit(3.0))
    );
    assert_eq!(is[7], &Instr::Draw { image: "fb".into() });
    assert_eq!(
        (p.instrs[4].span.line, p.instrs[4].span.col),
        (6, 3),
        "spans point into the block"
    );
    // A block parameter bound to a name defines that name.
    let is = instrs(
        "block make(name, v) { image name = new 2 2 color v v v 1 }\ncall make(a, 0.5)\ncall make(b, 1)\ntarget b\ndraw a",
    );
    assert!(matches!(&is[0], Instr::Image { name, .. } if name == "a"));
    assert_eq!(is[3], Instr::Draw { image: "a".into() });
}

#[test]
fn recursion_is_bounded_and_reported() {
    let d = first_error("block f(n) { if n > 0 { call f(n - 1) } }\ncall f(1000)");
    assert!(
        d.message.contains("nested more than 64 deep"),
        "{}",
        d.message
    );
    assert_eq!((d.line, d.col), (1, 25));
    // Exponential recursion that emits nothing still ends, with a runaway error.
    let d = first_error("block f(n) { if n > 0 { call f(n - 1)\n call f(n - 1) } }\ncall f(60)");
    assert!(d.message.starts_with("runaway loop"), "{}", d.message);
    // Recursion with a compile-time end is fine.
    assert_eq!(
        instrs("block f(n) { if n > 0 { set r = n\n call f(n - 1) } }\ncall f(10)").len(),
        10
    );
}

#[test]
fn use_splices_files_relative_to_the_includer() {
    let files = [
        (
            "lib/common.pipe",
            "param gain = 2\nuse \"inner/leaf.pipe\"\nblock show(img) { draw img }",
        ),
        (
            "lib/inner/leaf.pipe",
            "image tex = load \"tex.png\"\nlet leaf = 7",
        ),
    ];
    let p = compile_with(&format!("use \"lib/common.pipe\"\n{HEADER}call show(tex)\nraster_pos gain leaf\nsave fb \"out.png\""), &files, &[]).unwrap_or_else(|d| panic!("{d}"));
    let Instr::Image { source, .. } = &p.instrs[0].instr else {
        panic!()
    };
    let ImageSource::Load(path) = &**source else {
        panic!()
    };
    assert_eq!(
        path,
        Path::new("lib/inner/tex.png"),
        "load paths are relative to the file that holds the `load`, as `use` paths are"
    );
    assert_eq!(&*p.instrs[0].span.file, "lib/inner/leaf.pipe");
    assert_eq!(
        p.instrs[3].instr,
        Instr::Draw {
            image: "tex".into()
        }
    );
    assert_eq!(&*p.instrs[3].span.file, "lib/common.pipe");
    assert_eq!(
        p.instrs[4].instr,
        Instr::RasterPos {
            x: lit(2.0),
            y: lit(7.0)
        }
    );
    assert!(matches!(&p.instrs[5].instr, Instr::Save { path, .. } if path == Path::new("out.png")));
    let params = params_of(
        "use \"lib/common.pipe\"\nparam size = 8",
        Path::new("main.pipe"),
        &CompileOptions {
            read_file: &vfs(&files),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        params,
        vec![
            ("gain".into(), ParamValue::Num(2.0)),
            ("size".into(), ParamValue::Num(8.0))
        ]
    );
}

#[test]
fn include_cycles_and_missing_files_are_located() {
    let files = [
        ("a.pipe", "let a = 1\nuse \"b.pipe\""),
        ("b.pipe", "\n  use \"a.pipe\""),
    ];
    let d = compile_with("use \"a.pipe\"", &files, &[])
        .unwrap_err()
        .0
        .remove(0);
    assert!(
        d.message
            .starts_with("include cycle: a.pipe → b.pipe → a.pipe"),
        "{}",
        d.message
    );
    assert_eq!(
        (d.file.as_path(), d.line, d.col),
        (Path::new("b.pipe"), 2, 3)
    );
    let d = compile_with("let x = 1\nuse \"main.pipe\"", &[], &[])
        .unwrap_err()
        .0
        .remove(0);
    assert!(d.message.starts_with("include cycle"), "{}", d.message);
    let d = compile_with("use \"nope.pipe\"", &[], &[])
        .unwrap_err()
        .0
        .remove(0);
    assert!(
        d.message.contains("cannot read `nope.pipe`"),
        "{}",
        d.message
    );
    // Syntax errors in a used file are reported in that file.
    let d = compile_with("use \"bad.pipe\"", &[("bad.pipe", "let x = (1")], &[])
        .unwrap_err()
        .0
        .remove(0);
    assert_eq!(
        (d.file.as_path(), d.line, d.col, d.message.as_str()),
        (Path::new("bad.pipe"), 1, 9, "unclosed `(`")
    );
}

#[test]
fn stages_label_instructions_innermost_first() {
    let p = ok(&format!(
        "{HEADER}stage \"A\" {{\n draw fb\n stage \"B\" {{ draw fb }}\n draw fb\n}}\ndraw fb"
    ));
    let labels: Vec<Option<&str>> = p.instrs.iter().map(|l| l.stage.as_deref()).collect();
    assert_eq!(labels, [None, None, Some("A"), Some("B"), Some("A"), None]);
}

#[test]
fn overrides_replace_defaults_and_are_checked() {
    let src = "param size = 4\nparam waves = [1, 2]\nimage a = new size len(waves)";
    let p = compile_with(
        src,
        &[],
        &[
            ("size", ParamValue::Num(16.0)),
            ("waves", ParamValue::List(vec![ParamValue::Num(1.0); 3])),
        ],
    )
    .unwrap();
    assert!(
        matches!(&p.instrs[0].instr, Instr::Image { width, height, .. } if **width == lit(16.0) && **height == lit(3.0))
    );
    let d = compile_with(src, &[], &[("sise", ParamValue::Num(1.0))])
        .unwrap_err()
        .0
        .remove(0);
    assert_eq!(d.message, "the program has no param or input `sise`");
    // A command-line error: no source location; the command line names the flag.
    assert_eq!(d.command_line.as_deref(), Some("sise"));
    assert_eq!((d.line, d.col), (0, 0));
    assert!(!d.to_string().contains("-->"), "{d}");
    assert!(
        d.clone()
            .for_flag("--set sise=1")
            .to_string()
            .starts_with("error: --set sise=1: the program has no param")
    );
    assert_eq!(
        d.help.as_deref(),
        Some("did you mean `size`? the declared params are `size` or `waves`")
    );
    let d = compile_with(src, &[], &[("size", ParamValue::List(vec![]))])
        .unwrap_err()
        .0
        .remove(0);
    assert!(
        d.message
            .contains("gives a list, but the param is a number"),
        "{}",
        d.message
    );
    assert_eq!(
        params_of(src, Path::new("x"), &CompileOptions::default()).unwrap()[1],
        (
            "waves".into(),
            ParamValue::List(vec![ParamValue::Num(1.0), ParamValue::Num(2.0)])
        )
    );
}

#[test]
fn overrides_parse_from_the_command_line() {
    assert_eq!(
        parse_override("size=128"),
        Ok(("size".into(), ParamValue::Num(128.0)))
    );
    assert_eq!(
        parse_override("waves=[[0.5, 1], [2 -3]]"),
        Ok((
            "waves".into(),
            ParamValue::List(vec![
                ParamValue::List(vec![ParamValue::Num(0.5), ParamValue::Num(1.0)]),
                ParamValue::List(vec![ParamValue::Num(2.0), ParamValue::Num(-3.0)])
            ])
        ))
    );
    assert_eq!(parse_override("d = 2 * pi").map(|p| p.0), Ok("d".into()));
    assert!(parse_override("size").is_err());
    assert!(parse_override("size=[1").unwrap_err().contains("unclosed"));
    assert_eq!(
        ParamValue::List(vec![ParamValue::Num(0.25), ParamValue::List(vec![])]).to_string(),
        "[0.25, []]"
    );
}

#[test]
fn semantic_errors_name_the_problem_and_the_place() {
    let cases: &[(&str, (u32, u32), &str)] = &[
        (
            "table t = table 4 luminance { x }\ncolor_table color_table tt",
            (2, 25),
            "unknown table `tt`",
        ),
        (
            "image src = new 2 2\ncolor_table color_table src",
            (2, 25),
            "`src` is an image, not a table",
        ),
        (
            "image big = new 100000 100000",
            (1, 17),
            "image width 100000 is over the limit max_side = 8192",
        ),
        (
            "image big = new 8000 8000",
            (1, 17),
            "over the limit max_pixels = 16777216",
        ),
        ("let a = min(1)", (1, 9), "`min` takes 2 arguments, got 1"),
        (
            "table t = table 2 rgba [0 0 0 1, 1 1 1]",
            (1, 34),
            "entry 2 has 3 components; rgba entries have 4",
        ),
        (
            "kernel k = kernel 3 3 luminance [1 2 3]",
            (1, 33),
            "needs 9 values, got 3",
        ),
        ("color_matrix [1 0 0 1]", (1, 14), "needs 16 numbers"),
        ("enable blnd", (1, 8), "unknown capability `blnd`"),
        (
            "image a = new 2 2\ntarget a\nsave a \"x.png\" bits 12",
            (3, 21),
            "bits must be 8 or 16",
        ),
        ("for k in 0..1000000 { }", (1, 10), "runaway loop"),
        ("draw x", (1, 6), "unknown image `x`"),
        (
            "image a = new 2 2\ndraw a",
            (2, 1),
            "no `target` has been set",
        ),
        (
            "set lo = minmax_min(r)\nfor k in 0..lo { }",
            (2, 13),
            "must be known at compile time",
        ),
        ("let t = table", (1, 9), "unknown name `table`"),
        (
            "table t = table 4 luminance { u }",
            (1, 31),
            "`u` is not defined here",
        ),
        (
            "param x = 1\ntable t = table 4 luminance { x }",
            (2, 31),
            "ambiguous",
        ),
        (
            "kernel k = kernel 40 1 luminance { 1 }",
            (1, 19),
            "over the limit max_kernel = 31",
        ),
        (
            "texture t = texture 3d 512 4 4 rgba { 1 }",
            (1, 24),
            "over the limit max_3d = 256",
        ),
        (
            "let a = [1, 2]\nlet b = a[2]",
            (2, 11),
            "index 2 is out of range",
        ),
        ("let a = 1 / 0", (1, 9), "arithmetic error"),
        (
            "block b(x) { }\nblock b(y) { }",
            (2, 7),
            "block `b` is already defined",
        ),
        ("call nothing(1)", (1, 6), "unknown block `nothing`"),
        (
            "block b(x) { }\ncall b(1, 2)",
            (2, 6),
            "takes 1 argument (x), got 2",
        ),
        (
            "blend_func one src_alpha_saturate",
            (1, 16),
            "only a source factor",
        ),
        (
            "blend_equation func_ad",
            (1, 16),
            "unknown blend equation `func_ad`",
        ),
        (
            "image a = new 4 4\ntable a = table 2 luminance { x }",
            (2, 7),
            "`a` is already an image",
        ),
        (
            "let lst = [1, 2]\nraster_pos lst 0",
            (2, 12),
            "found a list of 2 items",
        ),
        (
            "assert 1 > 2 \"one is not more than two\"",
            (1, 8),
            "one is not more than two",
        ),
        ("wave 1 2 3 4", (1, 1), "only allowed inside"),
    ];
    for (src, (line, col), fragment) in cases {
        let d = first_error(src);
        assert!(
            d.message.contains(fragment),
            "{src}\n  got: {}\n  want: {fragment}",
            d.message
        );
        assert_eq!((d.line, d.col), (*line, *col), "{src}: {}", d.message);
        assert!(d.help.is_some(), "{src}: no help for {}", d.message);
    }
    assert_eq!(
        first_error("enable blnd")
            .help
            .as_deref()
            .map(|h| h.starts_with("did you mean `blend`?")),
        Some(true)
    );
}

#[test]
fn several_errors_are_collected_and_rendered() {
    let d = compile_with(
        "image a = new 0 4\ndraw a\ncolor_table color_table nope\nenable blnd",
        &[],
        &[],
    )
    .unwrap_err();
    assert_eq!(d.0.len(), 4, "{d}");
    // The broken image is still defined, so only its size is reported, not its uses.
    assert!(d.0[0].message.contains("must be a whole number ≥ 1"));
    assert!(d.0[1].message.contains("no `target`"));
    let text = d.to_string();
    assert!(
        text.contains(" --> main.pipe:1:15\n  |\n1 | image a = new 0 4\n  |               ^\n"),
        "{text}"
    );
    assert!(text.ends_with("error: 4 errors"));
}

#[test]
fn resources_are_checked_before_allocation() {
    // A list body is checked against its declared size before any entry is built.
    let d = first_error("table t = table 5000 luminance { x }");
    assert!(d.message.contains("over the limit max_table = 4096"));
    let mut limits = Limits::DEFAULT;
    limits.max_table = 16;
    let opts = CompileOptions {
        limits,
        ..Default::default()
    };
    let d = compile("histogram 32", Path::new("m"), &opts).unwrap_err();
    assert!(
        d.0[0].message.contains("max_table = 16"),
        "{}",
        d.0[0].message
    );
    // Runaway nested loops stop at the instruction limit, reported at the outermost loop.
    let d = first_error(
        "image a = new 2 2\ntarget a\nfor i in 0..10000 {\n for j in 0..10000 { draw a } }",
    );
    assert!(
        d.message
            .contains(&format!("more than {} instructions", instruction_limit())),
        "{}",
        d.message
    );
    assert_eq!((d.line, d.col), (3, 1));
}

#[test]
fn run_time_sizes_and_registers() {
    let is = instrs(
        "image a = new 4 4\nimage b = new width(a) height(a) * 2\ntarget b\nset s = 3\nraster_pos s -s\naccum load s / 2",
    );
    assert!(
        matches!(&is[1], Instr::Image { width, .. } if matches!(&**width, Expr::Query(Query::ImageWidth(n)) if n == "a"))
    );
    assert_eq!(
        is[4],
        Instr::RasterPos {
            x: Expr::Query(Query::Register("s".into())),
            y: Expr::Neg(Box::new(Expr::Query(Query::Register("s".into()))))
        }
    );
}

#[test]
fn samples_compile_and_round_trip() {
    let files = [("common.pipe", COMMON)];
    for (name, src) in [
        ("caustics_sketch.pipe", SKETCH),
        ("features.pipe", FEATURES),
        ("common.pipe", COMMON),
    ] {
        let read = vfs(&files);
        let opts = CompileOptions {
            read_file: &read,
            ..Default::default()
        };
        let p = compile(src, Path::new(name), &opts).unwrap_or_else(|d| panic!("{name}:\n{d}"));
        assert_round_trip(&p);
    }
}

#[test]
fn pixel_maps_and_map_color() {
    let v = instrs(
        "pixel_map pixel_map_g_to_g 3 [0, 0.5, 1]\npixel_map a_to_a 2 { 1 - x }\npixel_transfer red_scale 2 map_color true",
    );
    assert_eq!(
        v[0],
        Instr::PixelMap {
            target: PixelMapTarget::GToG,
            width: Box::new(lit(3.0)),
            body: Body::List(vec![vec![lit(0.0)], vec![lit(0.5)], vec![lit(1.0)]]),
        }
    );
    assert!(matches!(
        &v[1],
        Instr::PixelMap { target: PixelMapTarget::AToA, body: Body::Expr(e), .. } if e.len() == 1
    ));
    assert_eq!(v[2], Instr::MapColor(true));
    assert!(matches!(v[3], Instr::ScaleBias { .. }));
    let e = first_error("pixel_map r_to_r 3 [0 1]");
    assert!(e.message.contains("needs 3 values"), "{}", e.message);
    let e = first_error("pixel_map r_to_r 5000 { x }");
    assert!(e.message.contains("max_table = 4096"), "{}", e.message);
    assert_eq!((e.line, e.col), (1, 18));
    let e = first_error("pixel_map r_to_r 0 { x }");
    assert!(e.message.contains("whole number"), "{}", e.message);
    let e = first_error("pixel_map i_to_r 2 [0 1]");
    assert!(e.message.contains("pixel map"), "{}", e.message);
    assert_eq!((e.line, e.col), (1, 11));
    let e = first_error("pixel_map r_to_r 2 { x, x }");
    assert!(
        e.message.contains("1 expressions") || e.message.contains("needs 1"),
        "{}",
        e.message
    );
    let e = first_error("input t = 0\npixel_transfer map_color t");
    assert!(e.message.contains("compile-time 0 or 1"), "{}", e.message);
    assert_eq!((e.line, e.col), (2, 26));
    let e = first_error("pixel_transfer map_color 1 map_color 0");
    assert!(e.message.contains("already set"), "{}", e.message);
}

#[test]
fn printing_is_readable() {
    let p = ok(
        "image fb = new 8 8\ntarget fb\nstage \"s1\" { raster_pos 3 -2\n set lo = minmax_min(r) * -2 + 2^-1 }\ntable t = table 2 rgba [0 0 0 1, 1 1 1 1] scale 2 2 2 2",
    );
    let text = print_program(&p);
    let expected = "# expanded program: 5 instructions\n\
                    image fb = new 8 8 color 0 0 0 0  # main.pipe:1:1\n\
                    target fb  # main.pipe:2:1\n\
                    stage \"s1\" {\n  raster_pos 3 -2  # main.pipe:3:14\n  set lo = minmax_min(r) * -2 + 0.5  # main.pipe:4:2\n}\n\
                    table t = table 2 rgba [0 0 0 1, 1 1 1 1] scale 2 2 2 2  # main.pipe:5:1\n";
    assert_eq!(text, expected);
    assert_round_trip(&p);
}

#[test]
fn printed_expressions_read_back_identically() {
    use crate::vm::expr::Func;
    let q = |n: &str| Expr::Query(Query::Register(n.into()));
    let b = |op, l: Expr, r: Expr| Expr::Bin(op, Box::new(l), Box::new(r));
    let cases = vec![
        b(BinOp::Sub, q("a"), b(BinOp::Sub, q("b"), q("c"))),
        b(BinOp::Pow, lit(-2.0), q("a")),
        b(BinOp::Pow, q("a"), b(BinOp::Pow, q("b"), lit(-1.5))),
        Expr::Neg(Box::new(b(BinOp::Pow, q("a"), lit(2.0)))),
        b(BinOp::Lt, b(BinOp::Lt, q("a"), q("b")), q("c")),
        b(
            BinOp::Or,
            b(BinOp::And, q("a"), q("b")),
            b(BinOp::Eq, q("c"), lit(0.0)),
        ),
        b(BinOp::And, q("a"), b(BinOp::Or, q("b"), q("c"))),
        Expr::Select(
            Box::new(q("a")),
            Box::new(lit(1e-7)),
            Box::new(Expr::Call(Func::Atan2, vec![q("b"), lit(1e300)])),
        ),
        b(
            BinOp::Mul,
            Expr::Neg(Box::new(q("a"))),
            b(BinOp::Div, q("b"), b(BinOp::Mul, q("c"), lit(0.1))),
        ),
    ];
    for e in cases {
        let src = format!(
            "set a = 1\nset b = 2\nset c = 3\nset out = {}",
            print_expr(&e)
        );
        let got = instrs(&src).pop().unwrap();
        assert_eq!(
            got,
            Instr::Let {
                name: "out".into(),
                value: e.clone()
            },
            "{src}"
        );
    }
}

/// Example lines of the surface language (docs/language.md), kept verbatim, compile: that surface
/// is what other programs are written in.
#[test]
fn the_briefs_example_lines_compile() {
    let src = r#"
# header comment
param size = 256            # overridable: --set size=128 ; params are compile-time numbers or lists
param waves = [[0.004, 1, 2, 0.0], [0.002, 3, -1, 1.0]]   # list params (scene binding supplies lists)
param fresnel = 1
let half = size / 2         # compile-time constant
image h = waves size size extent 1 time 0 scale 20 offset 0.5 { for w in waves { wave w[0] w[1] w[2] w[3] } }
image src = load "input.png"
image fb = new size size color 0 0 0 1     # constant fill; also: ramp_x W H, ramp_y W H, noise W H seed 7
image r = ramp_x 4 4
image n = noise 4 4 seed 7
table sq = table 256 luminance { x * x }   # expression body per component; x = k/(W−1)
table lut = table 4 rgba [ 0 0 0 1, 0.3 0.3 0.3 1, 0.6 0.6 0.6 1, 1 1 1 1 ] scale 1 1 1 1 bias 0 0 0 0
kernel dx = kernel 3 1 luminance [ -0.5 0 0.5 ]      # taps row by row; or { expr of i, j }
separable gs = separable 5 5 luminance row [ 1 4 6 4 1 ] column [ 1 4 6 4 1 ]
texture nrm = texture 2d 64 64 rgba { u, v, sqrt(u*v), 1 }    # 1d W / 2d W H / 3d W H D ; coords u,v,w
texture t2 = texture_from src 2d         # glTexImage2D through pixel transfer
enable color_table          # caps: color_table post_convolution_color_table post_color_matrix_color_table
disable blend               #       convolution_1d convolution_2d separable_2d histogram minmax pixel_texture blend
color_table color_table sq  # bind table to target (color_table | post_convolution_color_table | post_color_matrix_color_table)
pixel_transfer red_scale 2 red_bias -0.5 post_convolution_green_bias 0.5 post_color_matrix_alpha_scale 1
convolution_filter convolution_2d dx      # bind a kernel to convolution_1d | convolution_2d | separable_2d
convolution_border replicate_border       # reduce | constant_border [r g b a] | replicate_border
convolution_border constant_border [0 0 0 1]
color_matrix [ 1 0 0 0   0 1 0 0   0 0 1 0   0 0 0 1 ]   # row-major
histogram 256 sink          # or: histogram 256 ; minmax sink ; minmax ; reset_histogram ; reset_minmax
histogram 256 ; minmax sink ; minmax ; reset_histogram ; reset_minmax
pixel_texture nrm replace linear clamp_to_edge     # env replace|modulate|add ; nearest|linear ; clamp_to_edge|repeat
blend_func src_alpha one_minus_src_alpha   # all 15 factors incl. constant_color, src_alpha_saturate
blend_equation func_add     # func_add func_subtract func_reverse_subtract min max
blend_color 0 0 0 1
color_mask 1 1 1 0
target fb                   # current framebuffer (draw and read target)
raster_pos 3 -2
draw h
copy 0 0 size size
read 0 0 16 16 into small
clear 0 0 0 1
clear_accum 0 0 0 0
accum load 1.0              # load accum add mult return
set lo = minmax_min(r)      # RUN-TIME register (Instr::Let); later expressions may use `lo`
set hi = minmax_max(g)
report range = hi - lo      # Instr::Report
save fb "out.png" bits 8 encoding scale 2 bias -1     # Instr::Save; bits 8|16; encoding optional (default scale 1 bias 0)
stage "Stage 1: normals" { draw h }   # labels instructions (Located.stage) for timing/attribution; nests
for k in 0..8 { raster_pos k 0 }       # bounded integer range loops (bounds must be compile-time); also for x in LIST
if fresnel > 0 { draw h } else { draw src }    # condition must be compile-time
block blur(img, n) { raster_pos n 0
  draw img }  # reusable block with parameters (names or numbers substituted)
call blur(h, 3)
report q = histogram(r, 3) + width(h) + height(h) + pixel(h, 1, 2, r) - -2^2
"#;
    let p = ok(src);
    assert_round_trip(&p);
}

#[test]
fn include_depth_is_limited() {
    // f0 uses f1 uses … f17: 17 levels of `use` below the main program.
    let names: Vec<String> = (0..=17).map(|k| format!("f{k}.pipe")).collect();
    let texts: Vec<String> = (0..=17)
        .map(|k| {
            if k < 17 {
                format!("use \"f{}.pipe\"", k + 1)
            } else {
                "let deep = 1".into()
            }
        })
        .collect();
    let files: Vec<(&str, &str)> = names
        .iter()
        .map(String::as_str)
        .zip(texts.iter().map(String::as_str))
        .collect();
    let d = compile_with("use \"f0.pipe\"", &files, &[])
        .unwrap_err()
        .0
        .remove(0);
    assert!(
        d.message.contains("nested more than 16 files deep"),
        "{}",
        d.message
    );
    assert_eq!(d.file, Path::new("f15.pipe"));
    assert!(
        compile_with("use \"f2.pipe\"", &files, &[]).is_ok(),
        "16 levels are allowed"
    );
}

// ---- defs, reductions, `when` -------------------------------------------------------------------

fn reg(n: &str) -> Expr {
    Expr::Query(Query::Register(n.into()))
}
fn bin(op: BinOp, l: Expr, r: Expr) -> Expr {
    Expr::Bin(op, Box::new(l), Box::new(r))
}
/// The component expressions of an instruction's expression body.
fn body_exprs(i: &Instr) -> &[Expr] {
    match i {
        Instr::Table {
            body: Body::Expr(es),
            ..
        }
        | Instr::Kernel {
            body: Body::Expr(es),
            ..
        }
        | Instr::Texture {
            body: Body::Expr(es),
            ..
        } => es,
        other => panic!("no expression body: {other:?}"),
    }
}

#[test]
fn defs_inline_their_arguments_and_fold() {
    // Constant arguments fold; a def may call the defs before it and take none.
    let is = instrs(&format!(
        "{HEADER}def sq(a) = a * a\ndef norm2(a, b) = sq(a) + sq(b)\ndef two() = 2\nraster_pos norm2(3, 4) two()"
    ));
    assert_eq!(
        is[2],
        Instr::RasterPos {
            x: lit(25.0),
            y: lit(2.0)
        }
    );
    // Arguments may be body coordinates: the body's tree is what substitution gives.
    let is = instrs("def lift(t, k) = t * k + 1\ntable t = table 4 luminance { lift(x, 2) }");
    assert_eq!(
        body_exprs(&is[0])[0],
        bin(
            BinOp::Add,
            bin(BinOp::Mul, Expr::Var(Coord::X), lit(2.0)),
            lit(1.0)
        )
    );
    // … or registers, in `set`.
    let is = instrs("set lo = minmax_min(r)\ndef off(v) = v - 1\nset hi = off(lo) * 2");
    assert_eq!(
        is[1],
        Instr::Let {
            name: "hi".into(),
            value: bin(BinOp::Mul, bin(BinOp::Sub, reg("lo"), lit(1.0)), lit(2.0))
        }
    );
    // Component words and image names pass through parameters.
    let is = instrs(
        "image img = new 4 2\ndef top(c) = minmax_max(c)\ndef aspect(i) = width(i) / height(i)\nset a = top(g)\nset q = aspect(img)",
    );
    assert_eq!(
        is[1],
        Instr::Let {
            name: "a".into(),
            value: Expr::Query(Query::MinmaxMax(1))
        }
    );
    assert_eq!(
        is[2],
        Instr::Let {
            name: "q".into(),
            value: bin(
                BinOp::Div,
                Expr::Query(Query::ImageWidth("img".into())),
                Expr::Query(Query::ImageHeight("img".into()))
            )
        }
    );
}

#[test]
fn defs_are_lexically_scoped() {
    // The body's `k` is the one where the def was written; the loop's `k` comes in as the
    // argument.
    let is = instrs(&format!(
        "{HEADER}let k = 2\ndef f(a) = a * k\nfor k in 0..2 {{ raster_pos f(k) 0 }}"
    ));
    assert_eq!(
        is[2],
        Instr::RasterPos {
            x: lit(0.0),
            y: lit(0.0)
        }
    );
    assert_eq!(
        is[3],
        Instr::RasterPos {
            x: lit(2.0),
            y: lit(0.0)
        }
    );
    // A reduction inside a def does not capture the caller's `k`.
    let is = instrs(&format!(
        "{HEADER}def total(e) = sum(k in 0..3: e)\nlet k = 10\nraster_pos total(k) 0"
    ));
    assert_eq!(
        is[2],
        Instr::RasterPos {
            x: lit(30.0),
            y: lit(0.0)
        }
    );
    // Defs are visible after their definition in the same and nested scopes, in blocks (when
    // at the top level) and through `use`; an inner scope may shadow one.
    let is = compile_with(
        &format!(
            "{HEADER}use \"lib.pipe\"\nblock b(n) {{ def g(a) = a + n\n raster_pos g(1) twice(n) }}\ncall b(3)\nfor k in 0..1 {{ def twice(a) = a * 20\n raster_pos twice(1) 0 }}\nraster_pos twice(1) 0"
        ),
        &[("lib.pipe", "def twice(a) = 2 * a")],
        &[],
    )
    .unwrap_or_else(|d| panic!("{d}"));
    let xs: Vec<&Instr> = is.instrs.iter().skip(2).map(|l| &l.instr).collect();
    assert_eq!(
        xs[0],
        &Instr::RasterPos {
            x: lit(4.0),
            y: lit(6.0)
        }
    );
    assert_eq!(
        xs[1],
        &Instr::RasterPos {
            x: lit(20.0),
            y: lit(0.0)
        }
    );
    assert_eq!(
        xs[2],
        &Instr::RasterPos {
            x: lit(2.0),
            y: lit(0.0)
        }
    );
    let d = first_error("for k in 0..1 { def f(a) = a }\nlet y = f(1)");
    assert_eq!(
        (d.line, d.col, d.message.as_str()),
        (2, 9, "unknown function `f`")
    );
    // Arguments are evaluated only where the body uses them, as if substituted.
    let is = instrs(&format!(
        "{HEADER}def pick(c, a, b) = select(c, a, b)\nlet l = []\nraster_pos pick(len(l) > 0, l[0], 7) 0"
    ));
    assert_eq!(
        is[2],
        Instr::RasterPos {
            x: lit(7.0),
            y: lit(0.0)
        }
    );
}

#[test]
fn def_errors_are_located() {
    let cases: &[(&str, (u32, u32), &str)] = &[
        (
            "def f(a, b) = a + b\nlet y = f(1)",
            (2, 9),
            "def `f` takes 2 arguments, got 1",
        ),
        ("def f(a) = f(a) + 1", (1, 12), "def `f` calls itself"),
        (
            "def f(a) = g(a)\ndef g(a) = f(a)",
            (1, 12),
            "def `f` calls `g`, which is not a function defined before it",
        ),
        ("def sqrt(a) = a", (1, 5), "`sqrt` is a builtin function"),
        ("def sum(a) = a", (1, 5), "`sum` is a builtin function"),
        ("def pi(a) = a", (1, 5), "`pi` is a reserved word"),
        (
            "def f(a, a) = a",
            (1, 10),
            "def parameter `a` is listed twice",
        ),
        ("def f(in) = 1", (1, 7), "`in` is a reserved word"),
        (
            "def f(a) = a\ndef f(b) = b",
            (2, 5),
            "`f` is already defined here as a def",
        ),
        (
            "let f = 1\ndef f(a) = a",
            (2, 5),
            "`f` is already defined here",
        ),
        (
            "def f(a) = a\nlet y = f",
            (2, 9),
            "`f` is a def, not a value",
        ),
        (
            "let k = 1\nlet y = k(2)",
            (2, 9),
            "`k` is a `let` constant, not a function",
        ),
        (
            "def f(a) = a(1)",
            (1, 12),
            "`a` is a parameter of def `f`, not a function",
        ),
        (
            "def f(a) = a * s\nlet s = 2\nlet y = f(1)",
            (1, 16),
            "unknown name `s` in def `f`",
        ),
        (
            "set lo = 1\ndef f(a) = a + lo\nset z = f(1)",
            (2, 16),
            "cannot read the run-time register `lo`",
        ),
        (
            "def f(a) = a * x\ntable t = table 4 luminance { f(2) }",
            (1, 16),
            "`x` is not defined in the body of def `f`",
        ),
        (
            "def f(a) = 1 / a\nlet y = f(0)",
            (1, 12),
            "arithmetic error",
        ),
    ];
    for (src, (line, col), fragment) in cases {
        let d = first_error(src);
        assert!(
            d.message.contains(fragment),
            "{src}\n  got: {}\n  want: {fragment}",
            d.message
        );
        assert_eq!((d.line, d.col), (*line, *col), "{src}: {}", d.message);
        assert!(d.help.is_some(), "{src}: no help for {}", d.message);
    }
    // An error inside a def's body names the call; an error in an argument does not.
    let d = first_error("set lo = 1\ndef f(a) = a + lo\nset z = f(1)");
    assert!(
        d.help
            .as_deref()
            .unwrap()
            .ends_with("(in def `f` called at main.pipe:3:9)"),
        "{:?}",
        d.help
    );
    let d = first_error("def f(a) = a + 1\nlet y = f(1 / 0)");
    assert_eq!((d.line, d.col), (2, 11));
    assert!(!d.help.unwrap().contains("in def"));
    // Mutual recursion is reported at both defs; calls of a broken def add nothing.
    let d = compile_with(
        "def f(a) = g(a)\ndef g(a) = f(a)\nlet y = g(1)\nlet z = f(1)",
        &[],
        &[],
    )
    .unwrap_err();
    assert_eq!(d.0.len(), 2, "{d}");
    assert_eq!((d.0[1].line, d.0[1].col), (2, 12));
    assert!(
        d.0[1]
            .message
            .contains("def `g` calls `f`, which calls `g`: defs cannot be recursive"),
        "{}",
        d.0[1].message
    );
}

#[test]
fn inlining_is_bounded() {
    // Every level repeats its argument eight times: 8^6 copies of the innermost, refused
    // quickly at the outermost call.
    let src = "def d(a) = a + a + a + a + a + a + a + a\nlet y = 1 + d(d(d(d(d(d(1))))))";
    let start = std::time::Instant::now();
    let d = first_error(src);
    assert!(start.elapsed().as_secs() < 10);
    assert!(
        d.message.starts_with("expression too large"),
        "{}",
        d.message
    );
    assert_eq!((d.line, d.col), (2, 13));
    assert_eq!(
        instrs("def d(a) = a + a + a + a + a + a + a + a\nset y = d(d(d(1)))"),
        [Instr::Let {
            name: "y".into(),
            value: lit(512.0)
        }]
    );
    // So are nested reductions, and chains of defs calling defs.
    let d = first_error("let s = sum(a in 0..1000: sum(b in 0..1000: a * b))");
    assert!(
        d.message.starts_with("expression too large"),
        "{}",
        d.message
    );
    assert_eq!((d.line, d.col), (1, 9));
    let mut src = String::from("def f0(a) = a\n");
    for k in 1..=70 {
        src.push_str(&format!("def f{k}(a) = f{}(a) + 1\n", k - 1));
    }
    src.push_str("let y = f70(1)");
    let d = first_error(&src);
    assert!(
        d.message.contains("defs inlined more than 64 deep"),
        "{}",
        d.message
    );
    // A run-time result is still bounded by the size of one run-time expression.
    let d = first_error(
        "def d(a) = a * a\nset lo = 1\nset y = d(d(d(d(d(d(d(d(d(d(d(d(d(d(lo))))))))))))))",
    );
    assert!(
        d.message.contains("run-time expression too large"),
        "{}",
        d.message
    );
}

#[test]
fn reductions_fold_or_build_chains() {
    let is = instrs(&format!(
        "{HEADER}param waves = [[0.5, 1], [-0.25, 2]]\nraster_pos sum(w in waves: abs(w[0])) * 4 max(k in 0..5: (k - 2)^2)\n\
         raster_pos min(k in [3, 1, 2]: k) max(1, 3)\nraster_pos sum(k in 0..0: k) sum(k in 0..=10 step 5: k)\nraster_pos sum(k in 3..0 step -1: k) 0"
    ));
    let pos = |x: f64, y: f64| Instr::RasterPos {
        x: lit(x),
        y: lit(y),
    };
    assert_eq!(is[2], pos(3.0, 4.0));
    assert_eq!(is[3], pos(1.0, 3.0));
    assert_eq!(is[4], pos(0.0, 15.0), "an empty sum is 0");
    assert_eq!(is[5], pos(6.0, 0.0));
    // A normalising sum in a kernel body folds to one constant.
    let is = instrs(
        "let s = 1.5\nkernel g = kernel 5 1 luminance { exp(-i^2 / (2 * s^2)) / sum(k in -2..=2: exp(-k^2 / (2 * s^2))) }",
    );
    let total: f64 = (-2..=2)
        .map(|k: i32| (-f64::from(k * k) / 4.5).exp())
        .fold(0.0, |a, b| a + b);
    let Expr::Bin(BinOp::Div, _, den) = &body_exprs(&is[0])[0] else {
        panic!("{:?}", is[0])
    };
    assert_eq!(**den, lit(total));
    // With coordinates or registers the terms chain left to right; known neighbours fold.
    let is = instrs(
        "table t = table 4 luminance { sum(k in 1..=3: x^k) }\ntable u = table 4 luminance { sum(k in 0..3: select(k == 1, x, k)) }\n\
         set lo = minmax_min(r)\nset m = max(k in [1, 2]: lo * k)",
    );
    let xk = |k: f64| bin(BinOp::Pow, Expr::Var(Coord::X), lit(k));
    assert_eq!(
        body_exprs(&is[0])[0],
        bin(BinOp::Add, bin(BinOp::Add, xk(1.0), xk(2.0)), xk(3.0))
    );
    assert_eq!(
        body_exprs(&is[1])[0],
        bin(
            BinOp::Add,
            bin(BinOp::Add, lit(0.0), Expr::Var(Coord::X)),
            lit(2.0)
        )
    );
    use crate::vm::expr::Func;
    assert_eq!(
        is[3],
        Instr::Let {
            name: "m".into(),
            value: Expr::Call(
                Func::Max,
                vec![
                    bin(BinOp::Mul, reg("lo"), lit(1.0)),
                    bin(BinOp::Mul, reg("lo"), lit(2.0))
                ]
            )
        }
    );
    // Reductions over names, inside defs, and with defs inside.
    let is = instrs(&format!(
        "{HEADER}image a = new 2 2\ndef total(ws) = sum(w in ws: width(w))\nset t = total([a, fb])\ndef sq(v) = v * v\nraster_pos sum(k in 1..=3: sq(k)) 0"
    ));
    assert_eq!(
        is[3],
        Instr::Let {
            name: "t".into(),
            value: bin(
                BinOp::Add,
                Expr::Query(Query::ImageWidth("a".into())),
                Expr::Query(Query::ImageWidth("fb".into()))
            )
        }
    );
    assert_eq!(is[4], pos(14.0, 0.0));
}

#[test]
fn reduction_errors_are_located() {
    let cases: &[(&str, (u32, u32), &str)] = &[
        (
            "let m = max(k in 0..0: k)",
            (1, 9),
            "`max` over nothing: the range is empty",
        ),
        (
            "let m = min(k in []: k)",
            (1, 9),
            "`min` over nothing: the list is empty",
        ),
        (
            "param n = 3\nlet s = sum(k in n: k)",
            (2, 18),
            "a reduction needs a range `a..b` or a list, found the number 3",
        ),
        (
            "set n = 3\nset s = sum(k in 0..n: k)",
            (2, 21),
            "a range bound must be known at compile time",
        ),
        (
            "let s = sum(k in 0..3 step 0: k)",
            (1, 28),
            "a range step cannot be 0",
        ),
        (
            "let s = sum(k in 0..1000000: k)",
            (1, 18),
            "a reduction over 1000000 items",
        ),
        (
            "table t = table 4 luminance { sum(x in [1, 2]: x) }",
            (1, 48),
            "`x` is ambiguous",
        ),
        (
            "let s = sum(w in [[1, 2]]: w)",
            (1, 28),
            "expected a number for a term of `sum`",
        ),
        (
            "let s = sum(pi in [1]: 1)",
            (1, 13),
            "`pi` is a reserved word",
        ),
        (
            "set lo = 1\nlet s = sum(lo in [1]: 1)",
            (2, 13),
            "already a run-time register",
        ),
        (
            "let s = sum(k in [1e308, 1e308]: k)",
            (1, 9),
            "arithmetic error",
        ),
        ("let s = sum(1, 2)", (1, 9), "unknown function `sum`"),
    ];
    for (src, (line, col), fragment) in cases {
        let d = first_error(src);
        assert!(
            d.message.contains(fragment),
            "{src}\n  got: {}\n  want: {fragment}",
            d.message
        );
        assert_eq!((d.line, d.col), (*line, *col), "{src}: {}", d.message);
        assert!(d.help.is_some(), "{src}: no help for {}", d.message);
    }
}

#[test]
fn when_blocks_skip_counted_instructions() {
    let is = instrs(&format!(
        "{HEADER}set lo = minmax_min(r)\nwhen lo < 0.5 {{ draw fb; when lo > 0.1 {{ draw fb }} }}\ndraw fb\nwhen lo > 1 {{ }}"
    ));
    let cond = |op, v: f64| bin(op, Expr::Query(Query::Register("lo".into())), lit(v));
    assert_eq!(
        is[3],
        Instr::SkipUnless {
            cond: cond(BinOp::Lt, 0.5),
            count: 3
        }
    );
    assert_eq!(
        is[5],
        Instr::SkipUnless {
            cond: cond(BinOp::Gt, 0.1),
            count: 1
        }
    );
    assert_eq!(is[7], Instr::Draw { image: "fb".into() });
    assert_eq!(
        is[8],
        Instr::SkipUnless {
            cond: cond(BinOp::Gt, 1.0),
            count: 0
        }
    );
    // A compile-time condition chooses like `if`: the block or nothing, no SkipUnless.
    let is = instrs(&format!(
        "{HEADER}param n = 2\nwhen n > 1 {{ draw fb }}\nwhen n > 3 {{ draw fb }}"
    ));
    assert_eq!(&is[2..], [Instr::Draw { image: "fb".into() }]);
    // Inside loops, stages and blocks; the count covers what loops and calls expand to.
    let p = ok(&format!(
        "{HEADER}block b(n) {{ for k in 0..n {{ draw fb }} }}\nset lo = 1\nstage \"s\" {{ for k in 0..2 {{ when lo > k {{ call b(k + 1); raster_pos k 0 }} }} }}"
    ));
    let counts: Vec<usize> = p
        .instrs
        .iter()
        .filter_map(|l| match &l.instr {
            Instr::SkipUnless { count, .. } => Some(*count),
            _ => None,
        })
        .collect();
    assert_eq!(counts, [2, 3]);
    assert!(
        p.instrs[3..]
            .iter()
            .all(|l| l.stage.as_deref() == Some("s"))
    );
    assert_eq!((p.instrs[3].span.line, p.instrs[3].span.col), (5, 29));
    assert_round_trip(&p);
    // Errors.
    let cases: &[(&str, (u32, u32), &str)] = &[
        (
            "when [1, 2] { }",
            (1, 6),
            "the condition of `when` must be a number, found a list of 2 items",
        ),
        (
            "set lo = 1\nimage h = waves 4 4 { when lo > 0 { wave 1 1 1 1 } }",
            (2, 23),
            "only `wave` statements",
        ),
        ("when nope > 1 { }", (1, 6), "unknown name `nope`"),
    ];
    for (src, (line, col), fragment) in cases {
        let d = first_error(src);
        assert!(d.message.contains(fragment), "{src}: {}", d.message);
        assert_eq!((d.line, d.col), (*line, *col), "{src}: {}", d.message);
    }
    let d = first_error("set lo = 1\nif lo > 0 { }");
    assert!(d.help.unwrap().contains("when COND"));
}

#[test]
fn whens_and_stages_nest_in_print() {
    // A stage inside a when inside a stage, a when ending inside a stage, and a when whose
    // block starts with another stage: each prints nested and reads back the same.
    let p = ok(&format!(
        "{HEADER}set lo = 1\nstage \"a\" {{\n draw fb\n when lo > 0 {{ stage \"b\" {{ draw fb }}; draw fb }}\n draw fb\n}}\nwhen lo > 1 {{ stage \"c\" {{ draw fb }} }}\nwhen lo > 2 {{ draw fb; stage \"d\" {{ when lo > 3 {{ draw fb }} }} }}\ndraw fb"
    ));
    let text = print_program(&p);
    let shape: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split("  # ").next().unwrap())
        .collect();
    assert_eq!(
        shape,
        [
            "image fb = new 8 8 color 0 0 0 0",
            "target fb",
            "set lo = 1",
            "stage \"a\" {",
            "  draw fb",
            "  when lo > 0 {",
            "    stage \"b\" {",
            "      draw fb",
            "    }",
            "    draw fb",
            "  }",
            "  draw fb",
            "}",
            "when lo > 1 {",
            "  stage \"c\" {",
            "    draw fb",
            "  }",
            "}",
            "when lo > 2 {",
            "  draw fb",
            "  stage \"d\" {",
            "    when lo > 3 {",
            "      draw fb",
            "    }",
            "  }",
            "}",
            "draw fb",
        ],
        "{text}"
    );
    assert_round_trip(&p);
}

/// `input`: a register the host sets, holding its default (or `--set`'s value) otherwise; it
/// reads as a register wherever run-time values may go and nowhere else.
#[test]
fn an_input_is_a_register_with_a_default() {
    let src = "input t = 0.25\nimage a = new 4 4\ntarget a\nraster_pos t 0\nset speed = 2 * t";
    let p = ok(src);
    assert_eq!(
        p.inputs,
        vec![Input {
            name: "t".into(),
            default: 0.25
        }]
    );
    let reg = || Expr::Query(Query::Register("t".into()));
    let is = instrs(src);
    assert!(
        is.contains(&Instr::RasterPos {
            x: reg(),
            y: lit(0.0)
        }),
        "{is:?}"
    );
    assert!(is.contains(&Instr::Let {
        name: "speed".into(),
        value: Expr::Bin(BinOp::Mul, Box::new(lit(2.0)), Box::new(reg())),
    }));
    // `--set` moves the default; a list is refused.
    let moved = compile_with(src, &[], &[("t", ParamValue::Num(3.5))]).unwrap();
    assert_eq!(moved.inputs[0].default, 3.5);
    let e = compile_with(src, &[], &[("t", ParamValue::List(vec![]))]).unwrap_err();
    assert!(
        e.0[0].message.contains("gives a list"),
        "{}",
        e.0[0].message
    );
    // Declared params list it with its own default (what `--scene` binds against).
    let declared = params_of(src, Path::new("main.pipe"), &CompileOptions::default()).unwrap();
    assert!(matches!(declared.as_slice(), [(n, ParamValue::Num(v))] if n == "t" && *v == 0.25));
    assert_round_trip(&moved);
}

#[test]
fn an_input_is_not_a_compile_time_value_nor_a_register_to_set() {
    let cases: [(&str, (u32, u32), &str); 6] = [
        ("input t = 0\nlet x = t + 1", (2, 9), "compile time"),
        ("input t = 0\nfor k in 0..t { }", (2, 13), ""),
        (
            "input t = 0\nset t = 1",
            (2, 5),
            "run-time input (declared at main.pipe:1:7)",
        ),
        ("param t = 1\ninput t = 0", (2, 7), "already a param"),
        ("input t = [1, 2]", (1, 11), "one number"),
        ("stage \"s\" { input t = 0 }", (1, 13), "top level"),
    ];
    for (src, (line, col), says) in cases {
        let d = first_error(src);
        assert_eq!((d.line, d.col), (line, col), "{src}: {}", d.message);
        assert!(d.message.contains(says), "{src}: {}", d.message);
    }
}

#[test]
fn a_register_whose_value_fails_is_reported_once() {
    // The failing `set` still declares its register: its later uses are not each reported as
    // an unknown name (one typo used to give an error per use).
    let src = "set a = max(1, 2, 3)\nset b = a + 1\nset c = b * a\nreport c = c\n";
    let errors = compile_with(src, &[], &[]).unwrap_err().0;
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].message.contains("`max` takes 2 arguments"),
        "{errors:?}"
    );
    // A name never declared is still unknown.
    let errors = compile_with("set a = max(1, 2, 3)\nset b = zz + 1\n", &[], &[])
        .unwrap_err()
        .0;
    assert_eq!(errors.len(), 2, "{errors:?}");
    assert!(
        errors[1].message.contains("unknown name `zz`"),
        "{errors:?}"
    );
}
