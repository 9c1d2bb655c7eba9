//! The VM's instruction set: one variant per GL state setting or command of the imaging subset.
//!
//! This is what a pipeline program expands into (`fixedpipe expand` prints it). Every numeric
//! argument is an [`Expr`]; the front end folds constants, so most are literals, and the rest read
//! run-time results (minmax, histogram, image sizes) when the instruction executes.

use super::expr::Expr;
// The GL enums and state values the instructions carry, defined with the stages that use them.
pub use crate::ops::gl::{
    A, AccumOp, B, BlendEq, BlendFactor, BorderMode, Cap, ConvTarget, Format, G, PixelMapTarget, R,
    ScaleBiasStage, TableTarget, TexEnv, TexFilter, Wrap,
};
use std::path::PathBuf;
use std::sync::Arc;

/// Where an instruction came from, for run-time error messages.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Span {
    pub file: Arc<str>,
    pub line: u32,
    pub col: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Located {
    pub instr: Instr,
    pub span: Span,
    /// The innermost `stage "name"` label in force, used for per-stage timing and attribution.
    pub stage: Option<Arc<str>>,
}

/// A whole expanded program.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Program {
    pub instrs: Vec<Located>,
    /// The run-time inputs (`input name = default`), in declaration order: registers that
    /// hold their default at the start of a run unless the host set them
    /// ([`crate::vm::machine::Machine::set_input`]).
    pub inputs: Vec<Input>,
}

/// A run-time input of a program.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    pub name: String,
    pub default: f64,
}

/// Contents of a table, kernel or texture: explicit entries or an expression per component.
#[derive(Clone, Debug, PartialEq)]
pub enum Body {
    /// Entries in order; each entry has `format.components()` values. For kernels the order is
    /// row by row (j outer, i inner); for textures s fastest, then t, then r.
    List(Vec<Vec<Expr>>),
    /// One expression per component of the format, over the body's coordinates
    /// (x for tables; i, j for kernels; u, v, w for textures).
    Expr(Vec<Expr>),
}

/// How an image is filled when it is created.
#[derive(Clone, Debug, PartialEq)]
pub enum ImageSource {
    /// Every pixel the same RGBA value (values are clamped to [0,1]).
    Constant([Expr; 4]),
    /// R=G=B=A = x/(W−1) along the row (0 for W = 1).
    RampX,
    /// R=G=B=A = y/(H−1) down the columns.
    RampY,
    /// A height field h(x,y) = Σ Aᵢ sin(2π(mᵢ x + nᵢ y)/L − ωᵢ t + φᵢ), ωᵢ = √(g|kᵢ|), sampled at
    /// cell centres ((ix+½)L/W, (iy+½)L/H) in f64, encoded as R=G=B = offset + scale·h, A = 1,
    /// then stored at the profile's transfer precision. An input, not a computation.
    /// `split` stores the value in two images, as a 2ᴺ-level quantity is carried in two N-bit
    /// channels: the code at or below it, and the rest in codes (`WaveSplit`).
    Waves {
        extent: Expr,
        time: Expr,
        scale: Expr,
        offset: Expr,
        split: WaveSplit,
        waves: Vec<Wave>,
    },
    /// A PNG (8- or 16-bit, any colour type; converted to RGBA) loaded from disk.
    Load(PathBuf),
    /// Deterministic pseudo-random values in [0,1] from a seed (for tests and studies).
    Noise { seed: u64 },
    /// Client pixel data given inline, as glDrawPixels takes GL_FLOAT data: one entry of
    /// `format.components()` values per pixel, row by row, expanded to RGBA and stored as
    /// float pixel data (not clamped where the transfer format does not clamp).
    Pixels {
        format: Format,
        entries: Vec<Vec<Expr>>,
    },
}

/// Which part of each encoded height v a `waves` image stores. With C the image's code count
/// (2ᴺ − 1 in unormN) and ⌊·⌋ taken to the code at or below v: `Hi` stores ⌊v·C⌋/C (a code,
/// exact), `Lo` the rest v·C − ⌊v·C⌋ ∈ [0,1) (rounded as any value), so hi + lo/C is v to within
/// half a code of a code (1/(2C²)). A float format has no codes: `Hi` stores v and `Lo` 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaveSplit {
    Whole,
    Hi,
    Lo,
}

impl WaveSplit {
    /// The (hi, lo) parts of v for a store of C `steps` (codes 0..=C; None: a float format).
    pub fn parts(v: f64, steps: Option<f64>) -> (f64, f64) {
        let Some(c) = steps else { return (v, 0.0) };
        let c = c.max(1.0);
        let x = v.clamp(0.0, 1.0) * c;
        // A value a rounding error below a code is that code (128/255·255 is 127.99999999999999
        // in f64): its rest is 0, not 0.99999999.
        let k = (x + 1e-9).floor().min(c);
        (k / c, (x - k).max(0.0))
    }

    pub fn name(self) -> Option<&'static str> {
        match self {
            WaveSplit::Whole => None,
            WaveSplit::Hi => Some("hi"),
            WaveSplit::Lo => Some("lo"),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Wave {
    pub amplitude: Expr,
    pub m: Expr,
    pub n: Expr,
    pub phase: Expr,
}

/// One VM instruction.
///
/// Large operands (expression arrays, image sources, bodies) are boxed so that an instruction
/// stays small: the gather of `programs/caustics.pipe` expands to hundreds of thousands of
/// instructions on steep waves, and [`crate::lang::instruction_limit`] divides a memory budget
/// by `size_of::<Located>()`. The inline variants are those the hot loops emit (`RasterPos`,
/// `Draw`, `ScaleBias`' boxes, `SkipUnless`); the test below holds the size down.
#[derive(Clone, Debug, PartialEq)]
pub enum Instr {
    // ---- resources -------------------------------------------------------------------------
    /// Create (or replace) a named image of the given size.
    Image {
        name: String,
        width: Box<Expr>,
        height: Box<Expr>,
        source: Box<ImageSource>,
    },
    /// Define a named colour table (entries get `scale`/`bias` then clamp to [0,1], then are
    /// stored at the profile's `table` precision).
    Table {
        name: String,
        width: Box<Expr>,
        format: Format,
        body: Body,
        scale: Box<[Expr; 4]>,
        bias: Box<[Expr; 4]>,
    },
    /// Define a named convolution filter (entries get `scale`/`bias`, no clamp, then are stored at
    /// the profile's `kernel` precision). `height` is 1 for 1D filters.
    Kernel {
        name: String,
        width: Box<Expr>,
        height: Box<Expr>,
        format: Format,
        body: Body,
        scale: Box<[Expr; 4]>,
        bias: Box<[Expr; 4]>,
    },
    /// Define a named separable filter: a row filter of `width` and a column filter of `height`.
    Separable {
        name: String,
        width: Box<Expr>,
        height: Box<Expr>,
        format: Format,
        row: Box<Body>,
        column: Box<Body>,
        scale: Box<[Expr; 4]>,
        bias: Box<[Expr; 4]>,
    },
    /// Define a named 1D/2D/3D texture from per-texel expressions of (u,v,w) or a list. Texels
    /// are clamped to [0,1] and stored at the profile's `texel` precision.
    Texture {
        name: String,
        size: Box<[Expr; 3]>,
        dims: u8,
        format: Format,
        body: Body,
    },
    /// glTexImage2D (or 1D, height 1) from an image: the image passes through the enabled
    /// pixel-transfer stages, as in GL, and the result becomes the texture.
    TextureFromImage {
        name: String,
        image: String,
        dims: u8,
    },

    // ---- state ---------------------------------------------------------------------------
    Enable(Cap, bool),
    /// Set some components of a scale/bias pair; `None` leaves that component unchanged.
    ScaleBias {
        stage: ScaleBiasStage,
        scale: Box<[Option<Expr>; 4]>,
        bias: Box<[Option<Expr>; 4]>,
    },
    /// glPixelMap of an RGBA map: `width` entries of one value (body coordinate `x`, as in a
    /// table), clamped to [0,1] and stored at the profile's `table` precision.
    PixelMap {
        target: PixelMapTarget,
        width: Box<Expr>,
        body: Body,
    },
    /// glPixelTransfer(MAP_COLOR): the pixel maps run after the first scale and bias.
    MapColor(bool),
    /// Bind a named table to a colour-table target (glColorTable copies; so does this).
    BindTable {
        target: TableTarget,
        table: String,
    },
    /// Bind a named kernel to a convolution target.
    BindKernel {
        target: ConvTarget,
        kernel: String,
    },
    /// glConvolutionParameter of one target: CONVOLUTION_BORDER_MODE and/or
    /// CONVOLUTION_BORDER_COLOR (`None` leaves that parameter as it is).
    ConvolutionParameter {
        target: ConvTarget,
        mode: Option<BorderMode>,
        color: Option<Box<[Expr; 4]>>,
    },
    /// CONVOLUTION_BORDER_MODE and CONVOLUTION_BORDER_COLOR of all three targets at once.
    ConvolutionBorder {
        mode: BorderMode,
        color: Box<[Expr; 4]>,
    },
    /// Load the colour matrix, row-major: row r gives output component r.
    ColorMatrix(Box<[[Expr; 4]; 4]>),
    /// Histogram width (power of two in GL; here any width ≥ 1 up to the table limit) and sink.
    HistogramParams {
        width: Expr,
        sink: bool,
    },
    MinmaxParams {
        sink: bool,
    },
    ResetHistogram,
    ResetMinmax,
    /// Pixel texture (SGIX): which texture, environment, and the texture's filter and wrap.
    PixelTexture {
        texture: String,
        env: TexEnv,
        filter: TexFilter,
        wrap: Wrap,
    },
    BlendFunc {
        src: BlendFactor,
        dst: BlendFactor,
    },
    BlendEquation(BlendEq),
    BlendColor(Box<[Expr; 4]>),
    ColorMask([bool; 4]),
    /// Select the draw (and read) target: the current framebuffer.
    Target(String),
    /// glWindowPos: integer offset where the next draw or copy lands (pixel (0,0) of the source).
    RasterPos {
        x: Expr,
        y: Expr,
    },

    // ---- commands ------------------------------------------------------------------------
    /// glDrawPixels of an image through pixel transfer and fragment operations.
    Draw {
        image: String,
    },
    /// glCopyPixels of a framebuffer region to the raster position.
    Copy {
        x: Box<Expr>,
        y: Box<Expr>,
        width: Box<Expr>,
        height: Box<Expr>,
    },
    /// glReadPixels of a framebuffer region through pixel transfer into a (new) image.
    Read {
        x: Box<Expr>,
        y: Box<Expr>,
        width: Box<Expr>,
        height: Box<Expr>,
        into: String,
    },
    /// glGetTexImage: a texture's texels, as they were stored (after the pixel transfer of
    /// `texture_from`), into a (new) image; no pixel transfer on the way back (GL 1.2.1
    /// §6.1.4). Components follow GL 1.2.1 table 6.1 (LUMINANCE → (L, 0, 0, 1), …); the slices
    /// of a 3D texture are stacked top to bottom.
    ReadTexture {
        texture: String,
        into: String,
    },
    /// glClear of the colour buffer with the given colour (through the colour mask, as in GL).
    Clear(Box<[Expr; 4]>),
    /// glClear of the accumulation buffer with a colour in [−1,1].
    ClearAccum(Box<[Expr; 4]>),
    Accum {
        op: AccumOp,
        value: Expr,
    },
    /// Write an image to disk (PNG 8/16-bit or EXR by extension). `scale`/`bias` declare the
    /// encoding of its values: physical value = scale·stored + bias (reported by `run --json`).
    Save {
        image: String,
        path: PathBuf,
        bits: u8,
        scale: Box<Expr>,
        bias: Box<Expr>,
    },
    /// Evaluate a scalar now and keep it in a named run-time register (read back by
    /// `Query::Register`), e.g. a range measured by minmax before the next draw resets it.
    Let {
        name: String,
        value: Expr,
    },
    /// Make a named scalar available to the host (reported by `run --json`), e.g. a measured range.
    Report {
        name: String,
        value: Expr,
    },
    /// glGetHistogram: hands the host the whole histogram (every bin's R, G, B, A counts, exact)
    /// as one table; with `reset`, the counters are zeroed afterwards, as GL's reset flag does.
    ReportHistogram {
        name: String,
        reset: bool,
    },
    /// glGetMinmax: hands the host the minimum and the maximum of each component (two rows),
    /// as measured (not clamped); with `reset`, minmax starts again.
    ReportMinmax {
        name: String,
        reset: bool,
    },
    /// A run-time condition (`when COND { … }`): when `cond` evaluates to 0, the next `count`
    /// instructions are skipped. This is how a program culls work that depends on measured
    /// values (e.g. gather passes whose weight is zero over the minmax range).
    SkipUnless {
        cond: Expr,
        count: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An instruction is at most the size of its largest inline variant, `RasterPos` (two
    /// expressions), plus the span and stage label: 2·size_of::<Expr>() + tag + Span + stage.
    /// Unboxed, the colour matrix alone made it 16·size_of::<Expr>() (808 bytes in all).
    #[test]
    fn instructions_stay_small() {
        let expr = std::mem::size_of::<Expr>();
        let bound =
            2 * expr + 8 + std::mem::size_of::<Span>() + std::mem::size_of::<Option<Arc<str>>>();
        let got = std::mem::size_of::<Located>();
        println!(
            "size_of::<Located>() = {got} bytes (Instr {})",
            std::mem::size_of::<Instr>()
        );
        assert!(got <= bound, "size_of::<Located>() = {got} > {bound}");
        assert!(std::mem::size_of::<Instr>() <= 2 * expr + 8);
    }
}
