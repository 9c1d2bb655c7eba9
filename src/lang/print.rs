//! Printing an expanded program back in the language itself: one instruction per line, no
//! params, loops or blocks, each line tagged `# file:line:col` with where it came from.
//! Parsing the output gives the same instructions and stage labels (only spans differ).

use super::names;
use crate::vm::expr::Expr;
use crate::vm::instr::*;
use crate::vm::print::print_expr;
use std::fmt::Write;

/// An expression as one space-separated argument: atoms and signed numbers bare, anything
/// else in parentheses.
fn arg(e: &Expr) -> String {
    match e {
        Expr::Lit(_) | Expr::Var(_) | Expr::Query(_) | Expr::Call(..) | Expr::Select(..) => {
            print_expr(e)
        }
        _ => format!("({})", print_expr(e)),
    }
}

fn args(es: &[Expr]) -> String {
    es.iter().map(arg).collect::<Vec<_>>().join(" ")
}

fn quote(s: &str) -> String {
    let mut q = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => q.push_str("\\\""),
            '\\' => q.push_str("\\\\"),
            '\n' => q.push_str("\\n"),
            '\t' => q.push_str("\\t"),
            c => q.push(c),
        }
    }
    q.push('"');
    q
}

fn body(b: &Body) -> String {
    match b {
        Body::Expr(es) => format!(
            "{{ {} }}",
            es.iter().map(print_expr).collect::<Vec<_>>().join(", ")
        ),
        Body::List(entries) => {
            // Single values read best space-separated, `[-0.5 0 0.5]`; entries of several
            // components are separated by commas, `[0 0 0 1, 1 1 1 1]`.
            let sep = if entries.iter().all(|e| e.len() == 1) {
                " "
            } else {
                ", "
            };
            let mut s = String::from("[");
            for (k, entry) in entries.iter().enumerate() {
                if k > 0 {
                    s.push_str(if k % 16 == 0 { sep.trim_end() } else { sep });
                    if k % 16 == 0 {
                        s.push_str("\n    ");
                    }
                }
                s.push_str(&args(entry));
            }
            s.push(']');
            s
        }
    }
}

fn is_lit(es: &[Expr], v: f64) -> bool {
    es.iter().all(|e| *e == Expr::Lit(v))
}

fn scale_bias(scale: &[Expr; 4], bias: &[Expr; 4]) -> String {
    let mut s = String::new();
    if !is_lit(scale, 1.0) {
        let _ = write!(s, " scale {}", args(scale));
    }
    if !is_lit(bias, 0.0) {
        let _ = write!(s, " bias {}", args(bias));
    }
    s
}

/// One instruction as source text (more than one line only for wave lists and long lists).
fn instr_text(i: &Instr) -> String {
    let dims = |d: u8| format!("{d}d");
    match i {
        Instr::SkipUnless { cond, .. } => format!("when {} {{", print_expr(cond)),
        Instr::Image {
            name,
            width,
            height,
            source,
        } => {
            let size = format!("{} {}", arg(width), arg(height));
            match &**source {
                ImageSource::Constant(c) => format!("image {name} = new {size} color {}", args(c)),
                ImageSource::RampX => format!("image {name} = ramp_x {size}"),
                ImageSource::RampY => format!("image {name} = ramp_y {size}"),
                ImageSource::Noise { seed } => format!("image {name} = noise {size} seed {seed}"),
                ImageSource::Pixels { format, entries } => format!(
                    "image {name} = pixels {size} {} {}",
                    format.name(),
                    body(&Body::List(entries.clone()))
                ),
                ImageSource::Load(p) => {
                    format!("image {name} = load {}", quote(&p.to_string_lossy()))
                }
                ImageSource::Waves {
                    extent,
                    time,
                    scale,
                    offset,
                    split,
                    waves,
                } => {
                    let part = split
                        .name()
                        .map(|p| format!(" split {p}"))
                        .unwrap_or_default();
                    let mut s = format!(
                        "image {name} = waves {size} extent {} time {} scale {} offset {}{part} {{",
                        arg(extent),
                        arg(time),
                        arg(scale),
                        arg(offset)
                    );
                    for w in waves {
                        let _ = write!(
                            s,
                            "\n  wave {} {} {} {}",
                            arg(&w.amplitude),
                            arg(&w.m),
                            arg(&w.n),
                            arg(&w.phase)
                        );
                    }
                    s.push_str("\n}");
                    s
                }
            }
        }
        Instr::Table {
            name,
            width,
            format,
            body: b,
            scale,
            bias,
        } => {
            format!(
                "table {name} = table {} {} {}{}",
                arg(width),
                format.name(),
                body(b),
                scale_bias(scale, bias)
            )
        }
        Instr::Kernel {
            name,
            width,
            height,
            format,
            body: b,
            scale,
            bias,
        } => {
            format!(
                "kernel {name} = kernel {} {} {} {}{}",
                arg(width),
                arg(height),
                format.name(),
                body(b),
                scale_bias(scale, bias)
            )
        }
        Instr::Separable {
            name,
            width,
            height,
            format,
            row,
            column,
            scale,
            bias,
        } => format!(
            "separable {name} = separable {} {} {} row {} column {}{}",
            arg(width),
            arg(height),
            format.name(),
            body(row),
            body(column),
            scale_bias(scale, bias)
        ),
        Instr::Texture {
            name,
            size,
            dims: d,
            format,
            body: b,
        } => {
            let n = (*d as usize).clamp(1, 3);
            format!(
                "texture {name} = texture {} {} {} {}",
                dims(*d),
                args(&size[..n]),
                format.name(),
                body(b)
            )
        }
        Instr::TextureFromImage {
            name,
            image,
            dims: d,
        } => format!("texture {name} = texture_from {image} {}", dims(*d)),
        Instr::Enable(cap, on) => format!(
            "{} {}",
            if *on { "enable" } else { "disable" },
            names::name_of(names::CAPS, *cap)
        ),
        Instr::ScaleBias { stage, scale, bias } => {
            let prefix = match stage {
                ScaleBiasStage::Transfer => "",
                ScaleBiasStage::PostConvolution => "post_convolution_",
                ScaleBiasStage::PostColorMatrix => "post_color_matrix_",
            };
            let mut s = String::from("pixel_transfer");
            for (kind, vals) in [("scale", scale), ("bias", bias)] {
                for (c, v) in vals.iter().enumerate() {
                    if let Some(v) = v {
                        let _ = write!(
                            s,
                            " {prefix}{}_{kind} {}",
                            ["red", "green", "blue", "alpha"][c],
                            arg(v)
                        );
                    }
                }
            }
            s
        }
        Instr::PixelMap {
            target,
            width,
            body: b,
        } => format!("pixel_map {} {} {}", target.name(), arg(width), body(b)),
        Instr::MapColor(on) => format!("pixel_transfer map_color {on}"),
        Instr::BindTable { target, table } => format!(
            "color_table {} {table}",
            names::name_of(names::TABLE_TARGETS, *target)
        ),
        Instr::BindKernel { target, kernel } => format!(
            "convolution_filter {} {kernel}",
            names::name_of(names::CONV_TARGETS, *target)
        ),
        Instr::ConvolutionParameter {
            target,
            mode,
            color,
        } => {
            let mut s = format!(
                "convolution_parameter {}",
                names::name_of(names::CONV_TARGETS, *target)
            );
            if let Some(m) = mode {
                let _ = write!(s, " border_mode {}", names::name_of(names::BORDERS, *m));
            }
            if let Some(c) = color {
                let _ = write!(s, " border_color {}", args(&c[..]));
            }
            s
        }
        Instr::ConvolutionBorder { mode, color } => match mode {
            BorderMode::Constant => {
                format!("convolution_border constant_border {}", args(&color[..]))
            }
            _ => format!(
                "convolution_border {}",
                names::name_of(names::BORDERS, *mode)
            ),
        },
        Instr::ColorMatrix(m) => {
            let rows: Vec<String> = m.iter().map(|r| args(r)).collect();
            format!("color_matrix [{}]", rows.join(", "))
        }
        Instr::HistogramParams { width, sink } => format!(
            "histogram {}{}",
            arg(width),
            if *sink { " sink" } else { "" }
        ),
        Instr::MinmaxParams { sink } => format!("minmax{}", if *sink { " sink" } else { "" }),
        Instr::ResetHistogram => "reset_histogram".into(),
        Instr::ResetMinmax => "reset_minmax".into(),
        Instr::PixelTexture {
            texture,
            env,
            filter,
            wrap,
        } => format!(
            "pixel_texture {texture} {} {} {}",
            names::name_of(names::ENVS, *env),
            names::name_of(names::FILTERS, *filter),
            names::name_of(names::WRAPS, *wrap)
        ),
        Instr::BlendFunc { src, dst } => {
            format!(
                "blend_func {} {}",
                names::name_of(names::FACTORS, *src),
                names::name_of(names::FACTORS, *dst)
            )
        }
        Instr::BlendEquation(eq) => {
            format!("blend_equation {}", names::name_of(names::EQUATIONS, *eq))
        }
        Instr::BlendColor(c) => format!("blend_color {}", args(&c[..])),
        Instr::ColorMask(m) => {
            format!(
                "color_mask {}",
                m.iter()
                    .map(|&b| if b { "1" } else { "0" })
                    .collect::<Vec<_>>()
                    .join(" ")
            )
        }
        Instr::Target(n) => format!("target {n}"),
        Instr::RasterPos { x, y } => format!("raster_pos {} {}", arg(x), arg(y)),
        Instr::Draw { image } => format!("draw {image}"),
        Instr::Copy {
            x,
            y,
            width,
            height,
        } => format!("copy {} {} {} {}", arg(x), arg(y), arg(width), arg(height)),
        Instr::ReadTexture { texture, into } => format!("read_texture {texture} into {into}"),
        Instr::Read {
            x,
            y,
            width,
            height,
            into,
        } => {
            format!(
                "read {} {} {} {} into {into}",
                arg(x),
                arg(y),
                arg(width),
                arg(height)
            )
        }
        Instr::Clear(c) => format!("clear {}", args(&c[..])),
        Instr::ClearAccum(c) => format!("clear_accum {}", args(&c[..])),
        Instr::Accum { op, value } => format!(
            "accum {} {}",
            names::name_of(names::ACCUM_OPS, *op),
            arg(value)
        ),
        Instr::Save {
            image,
            path,
            bits,
            scale,
            bias,
        } => {
            let mut s = format!(
                "save {image} {} bits {bits}",
                quote(&path.to_string_lossy())
            );
            if **scale != Expr::Lit(1.0) || **bias != Expr::Lit(0.0) {
                let _ = write!(s, " encoding scale {} bias {}", arg(scale), arg(bias));
            }
            s
        }
        Instr::Let { name, value } => format!("set {name} = {}", print_expr(value)),
        Instr::Report { name, value } => format!("report {name} = {}", print_expr(value)),
        Instr::ReportHistogram { name, reset } => {
            format!(
                "report_histogram {name}{}",
                if *reset { " reset" } else { "" }
            )
        }
        Instr::ReportMinmax { name, reset } => {
            format!("report_minmax {name}{}", if *reset { " reset" } else { "" })
        }
    }
}

/// The expanded program in the surface language, one instruction per line with its origin as a
/// `# file:line:col` comment, consecutive instructions of one stage grouped in `stage "…" { }`,
/// and the instructions a `SkipUnless` covers inside `when COND { }`.
///
/// Stages and `when` blocks nest: an instruction's stage is the innermost `stage` around it,
/// so a stage that changes inside a `when` opens (and closes) inside it, and a `when` that ends
/// closes the stages opened inside it first.
pub fn print_program(p: &Program) -> String {
    /// An open `{`: a stage (its label) or a `when` (the index of its last instruction).
    enum Open<'a> {
        Stage(&'a str),
        When(usize),
    }
    let mut out = format!("# expanded program: {} instructions\n", p.instrs.len());
    for i in &p.inputs {
        let _ = writeln!(
            out,
            "input {} = {}",
            i.name,
            print_expr(&Expr::Lit(i.default))
        );
    }
    let mut open: Vec<Open> = Vec::new();
    let close = |out: &mut String, open: &mut Vec<Open>| {
        open.pop();
        let _ = writeln!(out, "{}}}", "  ".repeat(open.len()));
    };
    /// The innermost open stage.
    fn innermost<'a>(open: &[Open<'a>]) -> Option<&'a str> {
        open.iter().rev().find_map(|o| match o {
            Open::Stage(s) => Some(*s),
            Open::When(_) => None,
        })
    }
    for (index, l) in p.instrs.iter().enumerate() {
        // Close the `when` blocks that ended before this instruction (and what opened inside).
        while let Some(k) = open
            .iter()
            .rposition(|o| matches!(o, Open::When(end) if *end < index))
        {
            while open.len() > k {
                close(&mut out, &mut open);
            }
        }
        // Reach this instruction's stage: leave stages opened since the last `when`, then
        // open its own if that is still not the innermost.
        let this = l.stage.as_deref();
        while innermost(&open) != this && matches!(open.last(), Some(Open::Stage(_))) {
            close(&mut out, &mut open);
        }
        if innermost(&open) != this
            && let Some(s) = this
        {
            let _ = writeln!(out, "{}stage {} {{", "  ".repeat(open.len()), quote(s));
            open.push(Open::Stage(s));
        }
        let indent = "  ".repeat(open.len());
        for (k, line) in instr_text(&l.instr).lines().enumerate() {
            out.push_str(&indent);
            out.push_str(line);
            if k == 0 {
                let _ = write!(out, "  # {}:{}:{}", l.span.file, l.span.line, l.span.col);
            }
            out.push('\n');
        }
        if let Instr::SkipUnless { count, .. } = &l.instr {
            open.push(Open::When(index.saturating_add(*count)));
        }
    }
    while !open.is_empty() {
        close(&mut out, &mut open);
    }
    out
}
