//! The language's fixed vocabulary — GL enum names without the `GL_` prefix — and "did you
//! mean" suggestions for misspellings.

use crate::vm::instr::{
    AccumOp, BlendEq, BlendFactor, BorderMode, Cap, ConvTarget, Format, PixelMapTarget,
    TableTarget, TexEnv, TexFilter, Wrap,
};

/// Every statement keyword, for "unknown statement" suggestions.
pub const STATEMENTS: &[&str] = &[
    "param",
    "input",
    "let",
    "set",
    "report",
    "report_histogram",
    "report_minmax",
    "image",
    "table",
    "kernel",
    "separable",
    "texture",
    "enable",
    "disable",
    "color_table",
    "pixel_transfer",
    "pixel_map",
    "convolution_filter",
    "convolution_border",
    "convolution_parameter",
    "color_matrix",
    "histogram",
    "minmax",
    "reset_histogram",
    "reset_minmax",
    "pixel_texture",
    "blend_func",
    "blend_equation",
    "blend_color",
    "color_mask",
    "target",
    "raster_pos",
    "draw",
    "copy",
    "read",
    "read_texture",
    "clear",
    "clear_accum",
    "accum",
    "save",
    "stage",
    "for",
    "if",
    "when",
    "def",
    "block",
    "call",
    "use",
    "assert",
    "wave",
];

/// Words that can never name a value, an image or a register.
pub const RESERVED: &[&str] = &["pi", "true", "false", "and", "or", "not", "in"];

pub const CAPS: &[(&str, Cap)] = &[
    ("color_table", Cap::ColorTable),
    (
        "post_convolution_color_table",
        Cap::PostConvolutionColorTable,
    ),
    (
        "post_color_matrix_color_table",
        Cap::PostColorMatrixColorTable,
    ),
    ("convolution_1d", Cap::Convolution1D),
    ("convolution_2d", Cap::Convolution2D),
    ("separable_2d", Cap::Separable2D),
    ("histogram", Cap::Histogram),
    ("minmax", Cap::Minmax),
    ("pixel_texture", Cap::PixelTexture),
    ("blend", Cap::Blend),
];

pub const TABLE_TARGETS: &[(&str, TableTarget)] = &[
    ("color_table", TableTarget::ColorTable),
    ("post_convolution_color_table", TableTarget::PostConvolution),
    (
        "post_color_matrix_color_table",
        TableTarget::PostColorMatrix,
    ),
];

/// The GL names first (they are what `print_program` writes), then short aliases.
pub const PIXEL_MAPS: &[(&str, PixelMapTarget)] = &[
    ("pixel_map_r_to_r", PixelMapTarget::RToR),
    ("pixel_map_g_to_g", PixelMapTarget::GToG),
    ("pixel_map_b_to_b", PixelMapTarget::BToB),
    ("pixel_map_a_to_a", PixelMapTarget::AToA),
    ("r_to_r", PixelMapTarget::RToR),
    ("g_to_g", PixelMapTarget::GToG),
    ("b_to_b", PixelMapTarget::BToB),
    ("a_to_a", PixelMapTarget::AToA),
];

pub const CONV_TARGETS: &[(&str, ConvTarget)] = &[
    ("convolution_1d", ConvTarget::Convolution1D),
    ("convolution_2d", ConvTarget::Convolution2D),
    ("separable_2d", ConvTarget::Separable2D),
];

pub const FORMATS: &[(&str, Format)] = &[
    ("rgba", Format::Rgba),
    ("rgb", Format::Rgb),
    ("alpha", Format::Alpha),
    ("luminance", Format::Luminance),
    ("luminance_alpha", Format::LuminanceAlpha),
    ("intensity", Format::Intensity),
];

pub const BORDERS: &[(&str, BorderMode)] = &[
    ("reduce", BorderMode::Reduce),
    ("constant_border", BorderMode::Constant),
    ("replicate_border", BorderMode::Replicate),
];

pub const FACTORS: &[(&str, BlendFactor)] = &[
    ("zero", BlendFactor::Zero),
    ("one", BlendFactor::One),
    ("src_color", BlendFactor::SrcColor),
    ("one_minus_src_color", BlendFactor::OneMinusSrcColor),
    ("dst_color", BlendFactor::DstColor),
    ("one_minus_dst_color", BlendFactor::OneMinusDstColor),
    ("src_alpha", BlendFactor::SrcAlpha),
    ("one_minus_src_alpha", BlendFactor::OneMinusSrcAlpha),
    ("dst_alpha", BlendFactor::DstAlpha),
    ("one_minus_dst_alpha", BlendFactor::OneMinusDstAlpha),
    ("constant_color", BlendFactor::ConstantColor),
    (
        "one_minus_constant_color",
        BlendFactor::OneMinusConstantColor,
    ),
    ("constant_alpha", BlendFactor::ConstantAlpha),
    (
        "one_minus_constant_alpha",
        BlendFactor::OneMinusConstantAlpha,
    ),
    ("src_alpha_saturate", BlendFactor::SrcAlphaSaturate),
];

/// The GL names first (they are what `print_program` writes), then short aliases.
pub const EQUATIONS: &[(&str, BlendEq)] = &[
    ("func_add", BlendEq::Add),
    ("func_subtract", BlendEq::Subtract),
    ("func_reverse_subtract", BlendEq::ReverseSubtract),
    ("min", BlendEq::Min),
    ("max", BlendEq::Max),
    ("add", BlendEq::Add),
    ("subtract", BlendEq::Subtract),
    ("reverse_subtract", BlendEq::ReverseSubtract),
];

pub const ENVS: &[(&str, TexEnv)] = &[
    ("replace", TexEnv::Replace),
    ("modulate", TexEnv::Modulate),
    ("add", TexEnv::Add),
];
pub const FILTERS: &[(&str, TexFilter)] = &[
    ("nearest", TexFilter::Nearest),
    ("linear", TexFilter::Linear),
];
pub const WRAPS: &[(&str, Wrap)] = &[
    ("clamp_to_edge", Wrap::ClampToEdge),
    ("repeat", Wrap::Repeat),
];

pub const ACCUM_OPS: &[(&str, AccumOp)] = &[
    ("load", AccumOp::Load),
    ("accum", AccumOp::Accum),
    ("add", AccumOp::Add),
    ("mult", AccumOp::Mult),
    ("return", AccumOp::Return),
];

/// Colour components as written in queries: `minmax_min(r)`.
pub const COMPONENTS: &[(&str, usize)] = &[
    ("r", 0),
    ("g", 1),
    ("b", 2),
    ("a", 3),
    ("red", 0),
    ("green", 1),
    ("blue", 2),
    ("alpha", 3),
];

/// The functions of `vm::expr::Func`, for suggestions.
pub const MATH_FUNCTIONS: &[&str] = &[
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "log", "sqrt", "abs", "min",
    "max", "clamp", "floor", "ceil", "round", "sign",
];

/// Functions that are not in `vm::expr::Func`: list length, choice, the reduction `sum` and
/// run-time queries.
pub const SPECIAL_FUNCTIONS: &[&str] = &[
    "len",
    "sum",
    "select",
    "minmax_min",
    "minmax_max",
    "histogram",
    "width",
    "height",
    "pixel",
];

pub fn lookup<T: Copy>(table: &[(&str, T)], word: &str) -> Option<T> {
    table
        .iter()
        .find(|(name, _)| *name == word)
        .map(|&(_, v)| v)
}

/// The canonical (first) name of a value in a table.
pub fn name_of<T: PartialEq>(table: &[(&'static str, T)], value: T) -> &'static str {
    table
        .iter()
        .find(|(_, v)| *v == value)
        .map_or("?", |(name, _)| name)
}

/// "`a`, `b` or `c`" from a table's names (aliases included).
pub fn one_of<T>(table: &[(&str, T)]) -> String {
    list_words(table.iter().map(|(n, _)| *n))
}

pub fn list_words<'a>(words: impl IntoIterator<Item = &'a str>) -> String {
    let words: Vec<String> = words.into_iter().map(|w| format!("`{w}`")).collect();
    match words.len() {
        0 => "nothing".into(),
        1 => words[0].clone(),
        n => format!("{} or {}", words[..n - 1].join(", "), words[n - 1]),
    }
}

/// Levenshtein distance, counting an adjacent swap as one edit (the optimal string alignment
/// distance, as `strsim` computes it).
fn edit_distance(a: &str, b: &str) -> usize {
    strsim::osa_distance(a, b)
}

/// The closest candidate to a misspelt word, if one is close enough to be a plausible typo.
pub fn suggest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    // Long words are compared in full only when short enough to keep this cheap on fuzz input.
    if word.len() > 64 {
        return None;
    }
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .filter(|c| *c != word && c.len() <= 64)
        .map(|c| (edit_distance(word, c), c))
        .filter(|&(d, c)| d <= limit || (c.starts_with(word) && word.len() >= 3))
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}

/// "did you mean `x`?" or nothing.
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    suggest(word, candidates).map(|s| format!("did you mean `{s}`?"))
}

/// A help line for a word that is not one of `table`'s names: a suggestion if there is one,
/// and the full list.
pub fn help_for<T>(word: &str, table: &[(&str, T)]) -> String {
    match suggest(word, table.iter().map(|(n, _)| *n)) {
        Some(s) => format!("did you mean `{s}`? (expected {})", one_of(table)),
        None => format!("expected {}", one_of(table)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_catch_typos_but_not_unrelated_words() {
        assert_eq!(suggest("blnd", CAPS.iter().map(|c| c.0)), Some("blend"));
        assert_eq!(
            suggest("colour_table", CAPS.iter().map(|c| c.0)),
            Some("color_table")
        );
        assert_eq!(
            suggest("one_minus_src_aplha", FACTORS.iter().map(|c| c.0)),
            Some("one_minus_src_alpha")
        );
        assert_eq!(
            suggest("enabel", STATEMENTS.iter().copied()),
            Some("enable")
        );
        assert_eq!(suggest("zzzzzz", STATEMENTS.iter().copied()), None);
    }

    #[test]
    fn canonical_names_come_first() {
        assert_eq!(name_of(EQUATIONS, BlendEq::Add), "func_add");
        assert_eq!(lookup(EQUATIONS, "add"), Some(BlendEq::Add));
        assert_eq!(list_words(["a", "b", "c"]), "`a`, `b` or `c`");
    }
}
