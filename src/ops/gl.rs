//! The GL enums and state values of the imaging subset: base formats, border modes,
//! capabilities, texture and blend modes, accumulation operations. They mean the same in every
//! layer — the instructions name them, the stages in [`crate::ops`] act on them, the backends
//! encode them — so they live here, below all of those, and depend on nothing.

/// Colour components, in GL order.
pub const R: usize = 0;
pub const G: usize = 1;
pub const B: usize = 2;
pub const A: usize = 3;

/// The pixel-transfer scale/bias pairs (glPixelTransfer *_SCALE / *_BIAS).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScaleBiasStage {
    /// RED_SCALE … ALPHA_BIAS: the first transfer stage.
    Transfer,
    /// POST_CONVOLUTION_*_SCALE/BIAS.
    PostConvolution,
    /// POST_COLOR_MATRIX_*_SCALE/BIAS.
    PostColorMatrix,
}

/// The three colour-table targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TableTarget {
    ColorTable,
    PostConvolution,
    PostColorMatrix,
}

/// The RGBA-to-RGBA pixel maps (glPixelMap PIXEL_MAP_R_TO_R … PIXEL_MAP_A_TO_A), applied
/// when MAP_COLOR is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PixelMapTarget {
    RToR,
    GToG,
    BToB,
    AToA,
}

impl PixelMapTarget {
    /// The component the map reads and replaces.
    pub fn component(self) -> usize {
        match self {
            PixelMapTarget::RToR => R,
            PixelMapTarget::GToG => G,
            PixelMapTarget::BToB => B,
            PixelMapTarget::AToA => A,
        }
    }
    /// The map of component `c` (0–3).
    pub fn of(c: usize) -> Self {
        [
            PixelMapTarget::RToR,
            PixelMapTarget::GToG,
            PixelMapTarget::BToB,
            PixelMapTarget::AToA,
        ][c]
    }
    /// The GL name without the `GL_` prefix, lower case.
    pub fn name(self) -> &'static str {
        match self {
            PixelMapTarget::RToR => "pixel_map_r_to_r",
            PixelMapTarget::GToG => "pixel_map_g_to_g",
            PixelMapTarget::BToB => "pixel_map_b_to_b",
            PixelMapTarget::AToA => "pixel_map_a_to_a",
        }
    }
}

/// Base internal formats of colour tables and convolution filters (GL 1.2.1 tables 3.15–3.17).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    Rgba,
    Rgb,
    Alpha,
    Luminance,
    LuminanceAlpha,
    Intensity,
}

impl Format {
    /// Number of components an entry of this format has (the length of each list entry).
    pub fn components(self) -> usize {
        match self {
            Format::Rgba => 4,
            Format::Rgb => 3,
            Format::Alpha | Format::Luminance | Format::Intensity => 1,
            Format::LuminanceAlpha => 2,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Format::Rgba => "rgba",
            Format::Rgb => "rgb",
            Format::Alpha => "alpha",
            Format::Luminance => "luminance",
            Format::LuminanceAlpha => "luminance_alpha",
            Format::Intensity => "intensity",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BorderMode {
    /// GL_REDUCE: the output shrinks by (filter size − 1).
    Reduce,
    /// GL_CONSTANT_BORDER: samples outside the image are the border colour.
    Constant,
    /// GL_REPLICATE_BORDER: samples outside the image are the nearest edge pixel.
    Replicate,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ConvTarget {
    Convolution1D,
    Convolution2D,
    Separable2D,
}

/// glEnable / glDisable capabilities of the imaging subset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Cap {
    ColorTable,
    PostConvolutionColorTable,
    PostColorMatrixColorTable,
    Convolution1D,
    Convolution2D,
    Separable2D,
    Histogram,
    Minmax,
    PixelTexture,
    Blend,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TexFilter {
    Nearest,
    Linear,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Wrap {
    ClampToEdge,
    Repeat,
}

/// Texture environment modes (glTexEnv TEXTURE_ENV_MODE).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TexEnv {
    Replace,
    Modulate,
    Add,
}

/// Blend equations (glBlendEquation, imaging subset).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BlendEq {
    Add,
    Subtract,
    ReverseSubtract,
    Min,
    Max,
}

impl BlendEq {
    /// Every blend equation.
    pub const ALL: [BlendEq; 5] = [
        BlendEq::Add,
        BlendEq::Subtract,
        BlendEq::ReverseSubtract,
        BlendEq::Min,
        BlendEq::Max,
    ];
}

/// Blend factors (glBlendFunc with the imaging subset's constant-colour factors).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BlendFactor {
    Zero,
    One,
    SrcColor,
    OneMinusSrcColor,
    DstColor,
    OneMinusDstColor,
    SrcAlpha,
    OneMinusSrcAlpha,
    DstAlpha,
    OneMinusDstAlpha,
    ConstantColor,
    OneMinusConstantColor,
    ConstantAlpha,
    OneMinusConstantAlpha,
    SrcAlphaSaturate,
}

impl BlendFactor {
    /// Every factor, in GL table 4.2's order; SRC_ALPHA_SATURATE (a source factor only) last.
    pub const ALL: [BlendFactor; 15] = [
        BlendFactor::Zero,
        BlendFactor::One,
        BlendFactor::SrcColor,
        BlendFactor::OneMinusSrcColor,
        BlendFactor::DstColor,
        BlendFactor::OneMinusDstColor,
        BlendFactor::SrcAlpha,
        BlendFactor::OneMinusSrcAlpha,
        BlendFactor::DstAlpha,
        BlendFactor::OneMinusDstAlpha,
        BlendFactor::ConstantColor,
        BlendFactor::OneMinusConstantColor,
        BlendFactor::ConstantAlpha,
        BlendFactor::OneMinusConstantAlpha,
        BlendFactor::SrcAlphaSaturate,
    ];
}

/// glAccum operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AccumOp {
    Load,
    Accum,
    Add,
    Mult,
    Return,
}
