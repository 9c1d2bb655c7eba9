//! Statements that set the imaging pipeline's state: capabilities, colour tables, convolution
//! filters and their borders, pixel transfer and pixel maps, the colour matrix, the histogram
//! and minmax sinks (and their reports), pixel textures, blending and the colour mask. Each
//! reads its arguments and emits the one or few instructions that set that state; the dispatch
//! on the statement's keyword is `Expander::command`.

use super::Expander;
use super::args::{Args, describe_arg, zero4};
use super::resources::ResKind;
use super::scope::BodyKind;
use crate::lang::ast::{self, Arg, ArgKind, ExprKind};
use crate::lang::diag::{Error, Pos, Res, WithHelp};
use crate::lang::names::{self, did_you_mean, lookup};
use crate::vm::expr::Expr;
use crate::vm::instr::*;

impl<'r> Expander<'r> {
    /// `enable CAP …` and `disable CAP …`: one instruction per capability, in the order given.
    pub(super) fn enable_caps(&mut self, a: &mut Args, what: &str, at: Pos) -> Res<()> {
        if a.remaining() == 0 {
            return Err(a
                .missing("a capability such as `blend`")
                .with_help(format!("expected {}", names::one_of(names::CAPS))));
        }
        let mut caps = Vec::new();
        while a.peek().is_some() {
            caps.push(self.keyword(a, names::CAPS, "capability")?.0);
        }
        for cap in caps {
            self.emit(Instr::Enable(cap, what == "enable"), at)?;
        }
        Ok(())
    }

    /// `color_table TARGET TABLE`: binds a table to a colour-table target.
    pub(super) fn color_table(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (target, _) = self.keyword(a, names::TABLE_TARGETS, "colour-table target")?;
        let (table, _) = self.resource(a, ResKind::Table)?;
        a.end()?;
        self.emit(Instr::BindTable { target, table }, at)
    }

    /// `convolution_filter TARGET FILTER`: binds a kernel, or for `separable_2d` a separable
    /// filter; `convolution_1d` takes a filter of height 1.
    pub(super) fn convolution_filter(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (target, _) = self.keyword(a, names::CONV_TARGETS, "convolution target")?;
        let want = if target == ConvTarget::Separable2D {
            ResKind::Separable
        } else {
            ResKind::Kernel
        };
        let (kernel, pos) = self.name_arg(a, &want.noun())?;
        let r = self.expect_kind(&kernel, pos, want).map_err(|e| {
            let help = if want == ResKind::Separable {
                "separable_2d takes a filter defined with `separable`"
            } else {
                "separable filters are bound to separable_2d; convolution_1d and convolution_2d take a `kernel`"
            };
            if e.msg.starts_with("unknown") { e } else { e.with_help(help) }
        })?;
        if let (ConvTarget::Convolution1D, Some(h)) = (target, r.height)
            && h != 1
        {
            return Err(Error::new(
                pos,
                format!("convolution_1d needs a filter of height 1; `{kernel}` has height {h}"),
            )
            .with_help("bind 2D kernels to convolution_2d"));
        }
        a.end()?;
        self.emit(Instr::BindKernel { target, kernel }, at)
    }

    pub(super) fn pixel_transfer(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        if a.remaining() == 0 {
            return Err(a.missing("a setting such as `red_scale 2`"));
        }
        type Pair = ([Option<Expr>; 4], [Option<Expr>; 4]);
        let mut stages: Vec<(ScaleBiasStage, Pair)> = Vec::new();
        let mut map_color: Option<bool> = None;
        while let Some(arg) = a.peek() {
            let Some((w, pos)) = a.peek_word() else {
                return Err(Error::new(
                    arg.pos,
                    format!(
                        "expected a pixel-transfer setting such as `red_scale`, found {}",
                        describe_arg(arg)
                    ),
                )
                .with_help("settings come in pairs: `pixel_transfer red_scale 2 red_bias -0.5`"));
            };
            if w == "map_color" {
                a.next();
                let (e, vpos) = self.num_arg(a, w)?;
                let on = match e {
                    Expr::Lit(x) if x == 0.0 || x == 1.0 => x == 1.0,
                    _ => {
                        return Err(Error::new(
                            vpos,
                            "map_color is a compile-time 0 or 1 (`true` or `false`)",
                        )
                        .with_help("write `pixel_transfer map_color true`"));
                    }
                };
                if map_color.replace(on).is_some() {
                    return Err(Error::new(
                        pos,
                        "`map_color` sets a value this statement already set",
                    )
                    .with_help("set each component once per statement"));
                }
                continue;
            }
            let Some((stage, comp, is_bias)) = transfer_key(w) else {
                let keys = transfer_keys();
                return Err(Error::new(pos, format!("unknown pixel-transfer setting `{w}`")).with_help(
                    did_you_mean(w, keys.iter().map(String::as_str))
                        .unwrap_or_else(|| "settings are [post_convolution_|post_color_matrix_](red|green|blue|alpha)_(scale|bias), or scale/bias with 4 values, or map_color 0|1".into()),
                ));
            };
            a.next();
            let values: Vec<(usize, Expr)> = match comp {
                Some(c) => vec![(c, self.num_arg(a, w)?.0)],
                None => self.vec4(a, w)?.into_iter().enumerate().collect(),
            };
            let k = match stages.iter().position(|s| s.0 == stage) {
                Some(k) => k,
                None => {
                    stages.push((stage, Default::default()));
                    stages.len() - 1
                }
            };
            for (c, e) in values {
                let slot = if is_bias {
                    &mut stages[k].1.1[c]
                } else {
                    &mut stages[k].1.0[c]
                };
                if slot.is_some() {
                    return Err(Error::new(
                        pos,
                        format!("`{w}` sets a value this statement already set"),
                    )
                    .with_help("set each component once per statement"));
                }
                *slot = Some(e);
            }
        }
        if let Some(on) = map_color {
            self.emit(Instr::MapColor(on), at)?;
        }
        for (stage, (scale, bias)) in stages {
            self.emit(
                Instr::ScaleBias {
                    stage,
                    scale: Box::new(scale),
                    bias: Box::new(bias),
                },
                at,
            )?;
        }
        Ok(())
    }

    /// `pixel_map MAP SIZE CONTENTS`: a pixel map's entries, given like a luminance table's.
    pub(super) fn pixel_map(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (target, _) = self.keyword(a, names::PIXEL_MAPS, "pixel map")?;
        let max = self.limits.max_table;
        let (width, w) = self.dimension(a, "pixel map size", max, "max_table", "maxtable")?;
        let body = self.body(a, BodyKind::Table, Format::Luminance, w, "pixel map")?;
        a.end()?;
        self.emit(
            Instr::PixelMap {
                target,
                width: Box::new(width),
                body,
            },
            at,
        )
    }

    /// `convolution_parameter TARGET [border_mode MODE] [border_color R G B A]`: one target's
    /// border, each setting at most once.
    pub(super) fn convolution_parameter(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (target, _) = self.keyword(a, names::CONV_TARGETS, "convolution target")?;
        let (mut mode, mut color) = (None, None);
        if a.remaining() == 0 {
            return Err(a.missing("`border_mode MODE` or `border_color R G B A`"));
        }
        while let Some(arg) = a.peek() {
            let Some((w, pos)) = a.peek_word() else {
                return Err(Error::new(
                    arg.pos,
                    format!(
                        "expected `border_mode` or `border_color`, found {}",
                        describe_arg(arg)
                    ),
                )
                .with_help("write e.g. `convolution_parameter convolution_2d border_mode constant_border border_color 0 0 0 1`"));
            };
            let twice = || {
                Error::new(
                    pos,
                    format!("`{w}` sets a value this statement already set"),
                )
                .with_help("set each parameter once per statement")
            };
            match w {
                "border_mode" => {
                    a.next();
                    let (m, _) = self.keyword(a, names::BORDERS, "border mode")?;
                    if mode.replace(m).is_some() {
                        return Err(twice());
                    }
                }
                "border_color" => {
                    a.next();
                    let c = self.vec4(a, "the border colour")?;
                    if color.replace(Box::new(c)).is_some() {
                        return Err(twice());
                    }
                }
                _ => {
                    return Err(Error::new(
                        pos,
                        format!("unknown convolution parameter `{w}`"),
                    )
                    .with_help(
                        did_you_mean(w, ["border_mode", "border_color"])
                            .unwrap_or_else(|| {
                                "the parameters are border_mode and border_color (filter scale and bias are given with the kernel)".into()
                            }),
                    ));
                }
            }
        }
        self.emit(
            Instr::ConvolutionParameter {
                target,
                mode,
                color,
            },
            at,
        )
    }

    /// `convolution_border MODE [R G B A]`: the border of all three convolution targets; only a
    /// constant border takes a colour (default 0 0 0 0).
    pub(super) fn convolution_border(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (mode, _) = self.keyword(a, names::BORDERS, "border mode")?;
        let color = if mode == BorderMode::Constant && a.remaining() > 0 {
            self.vec4(a, "the border colour")?
        } else {
            zero4()
        };
        a.end()?;
        self.emit(
            Instr::ConvolutionBorder {
                mode,
                color: Box::new(color),
            },
            at,
        )
    }

    /// `color_matrix identity`, or 16 values row by row.
    pub(super) fn color_matrix(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let m = if a.take_word("identity") {
            std::array::from_fn(|r| {
                std::array::from_fn(|c| Expr::Lit(if r == c { 1.0 } else { 0.0 }))
            })
        } else {
            self.matrix(a)?
        };
        a.end()?;
        self.emit(Instr::ColorMatrix(Box::new(m)), at)
    }

    /// `histogram WIDTH [sink]`.
    pub(super) fn histogram_params(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let max = self.limits.max_table;
        let (width, _) = self.dimension(a, "histogram width", max, "max_table", "maxtable")?;
        let sink = a.take_word("sink");
        a.end()?;
        self.emit(Instr::HistogramParams { width, sink }, at)
    }

    /// `minmax [sink]`.
    pub(super) fn minmax_params(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let sink = a.take_word("sink");
        a.end()?;
        self.emit(Instr::MinmaxParams { sink }, at)
    }

    /// `reset_histogram` and `reset_minmax`.
    pub(super) fn reset_sink(&mut self, a: &mut Args, what: &str, at: Pos) -> Res<()> {
        a.end()?;
        self.emit(
            if what == "reset_histogram" {
                Instr::ResetHistogram
            } else {
                Instr::ResetMinmax
            },
            at,
        )
    }

    /// `report_histogram NAME [reset]` and `report_minmax NAME [reset]`: hands the host the
    /// sink's contents as a table `NAME`.
    pub(super) fn report_sink(&mut self, a: &mut Args, what: &str, at: Pos) -> Res<()> {
        let name = match a.next() {
            Some(Arg {
                kind:
                    ArgKind::Expr(ast::Expr {
                        kind: ExprKind::Ident(n),
                        ..
                    }),
                ..
            }) if n != "reset" => n.clone(),
            Some(arg) => {
                return Err(Error::new(
                    arg.pos,
                    format!("expected the report's name, found {}", describe_arg(arg)),
                )
                .with_help(format!("write `{what} NAME [reset]`")));
            }
            None => return Err(a.missing("the report's name")),
        };
        let reset = a.take_word("reset");
        a.end()?;
        self.emit(
            if what == "report_histogram" {
                Instr::ReportHistogram { name, reset }
            } else {
                Instr::ReportMinmax { name, reset }
            },
            at,
        )
    }

    pub(super) fn pixel_texture(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (texture, _) = self.resource(a, ResKind::Texture)?;
        let (mut env, mut filter, mut wrap) = (None, None, None);
        while let Some(arg) = a.peek() {
            let Some((w, pos)) = a.peek_word() else {
                return Err(Error::new(
                    arg.pos,
                    format!(
                        "expected a texture environment, filter or wrap mode, found {}",
                        describe_arg(arg)
                    ),
                )
                .with_help("write e.g. `pixel_texture NAME replace linear clamp_to_edge`"));
            };
            a.next();
            let twice = || {
                Error::new(pos, format!("`{w}` sets a mode this statement already set"))
                    .with_help("give one environment, one filter and one wrap mode")
            };
            if let Some(v) = lookup(names::ENVS, w) {
                if env.replace(v).is_some() {
                    return Err(twice());
                }
            } else if let Some(v) = lookup(names::FILTERS, w) {
                if filter.replace(v).is_some() {
                    return Err(twice());
                }
            } else if let Some(v) = lookup(names::WRAPS, w) {
                if wrap.replace(v).is_some() {
                    return Err(twice());
                }
            } else {
                let all = names::ENVS
                    .iter()
                    .map(|e| e.0)
                    .chain(names::FILTERS.iter().map(|e| e.0))
                    .chain(names::WRAPS.iter().map(|e| e.0));
                let hint = did_you_mean(w, all)
                    .map(|s| format!("{s} "))
                    .unwrap_or_default();
                return Err(Error::new(pos, format!("unknown pixel-texture mode `{w}`"))
                    .with_help(format!("{hint}(environment replace|modulate|add, filter nearest|linear, wrap clamp_to_edge|repeat)")));
            }
        }
        self.emit(
            Instr::PixelTexture {
                texture,
                env: env.unwrap_or(TexEnv::Replace),
                filter: filter.unwrap_or(TexFilter::Nearest),
                wrap: wrap.unwrap_or(Wrap::ClampToEdge),
            },
            at,
        )
    }

    /// `blend_func SRC DST`: `src_alpha_saturate` is a source factor only.
    pub(super) fn blend_func(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (src, _) = self.keyword(a, names::FACTORS, "source blend factor")?;
        let (dst, dpos) = self.keyword(a, names::FACTORS, "destination blend factor")?;
        if dst == BlendFactor::SrcAlphaSaturate {
            return Err(
                Error::new(dpos, "src_alpha_saturate is only a source factor")
                    .with_help("GL 1.2.1 (table 4.2) does not allow it as the destination factor"),
            );
        }
        a.end()?;
        self.emit(Instr::BlendFunc { src, dst }, at)
    }

    /// `blend_equation EQUATION`.
    pub(super) fn blend_equation(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (eq, _) = self.keyword(a, names::EQUATIONS, "blend equation")?;
        a.end()?;
        self.emit(Instr::BlendEquation(eq), at)
    }

    /// `blend_color R G B A`.
    pub(super) fn blend_color(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let c = self.vec4(a, "the blend colour")?;
        a.end()?;
        self.emit(Instr::BlendColor(Box::new(c)), at)
    }

    /// `color_mask R G B A`: each a compile-time 0 or 1.
    pub(super) fn color_mask(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let pos = a.peek().map_or(at, |x| x.pos);
        let v = self.vec4(a, "the colour mask")?;
        a.end()?;
        let mut mask = [true; 4];
        for (k, e) in v.iter().enumerate() {
            mask[k] = match e {
                Expr::Lit(x) if *x == 0.0 || *x == 1.0 => *x == 1.0,
                _ => {
                    return Err(Error::new(
                        pos,
                        "a colour mask is four compile-time values, each 0 or 1",
                    )
                    .with_help(
                        "write e.g. `color_mask 1 1 1 0` (1 lets the component be written)",
                    ));
                }
            };
        }
        self.emit(Instr::ColorMask(mask), at)
    }
}

const TRANSFER_STAGES: [(&str, ScaleBiasStage); 3] = [
    ("", ScaleBiasStage::Transfer),
    ("post_convolution_", ScaleBiasStage::PostConvolution),
    ("post_color_matrix_", ScaleBiasStage::PostColorMatrix),
];

const COMPONENT_WORDS: [&str; 4] = ["red", "green", "blue", "alpha"];

/// `red_scale` → (Transfer, Some(0), false); `post_convolution_bias` → (PostConvolution, None, true).
fn transfer_key(word: &str) -> Option<(ScaleBiasStage, Option<usize>, bool)> {
    let (stage, rest) = TRANSFER_STAGES
        .iter()
        .rev()
        .find_map(|(prefix, stage)| word.strip_prefix(prefix).map(|r| (*stage, r)))?;
    let (comp, kind) = match rest.split_once('_') {
        Some((c, k)) => (Some(COMPONENT_WORDS.iter().position(|w| *w == c)?), k),
        None => (None, rest),
    };
    match kind {
        "scale" => Some((stage, comp, false)),
        "bias" => Some((stage, comp, true)),
        _ => None,
    }
}

/// Every pixel-transfer setting name, for suggestions.
pub(crate) fn transfer_keys() -> Vec<String> {
    let mut keys = vec!["map_color".to_string()];
    for (prefix, _) in TRANSFER_STAGES {
        for kind in ["scale", "bias"] {
            keys.push(format!("{prefix}{kind}"));
            for c in COMPONENT_WORDS {
                keys.push(format!("{prefix}{c}_{kind}"));
            }
        }
    }
    keys
}
