//! One module per imaging stage. Each stage is written once against [`crate::arith::Arith`];
//! [`crate::pipeline`] fixes their order.
pub mod accum;
pub mod blend;
pub mod color_matrix;
pub mod color_table;
pub mod convolution;
pub mod gl;
pub mod histogram;
pub mod pixel_map;
pub mod pixel_texture;
pub mod scale_bias;

/// Component masks: which of R, G, B, A a table or filter format touches.
pub use gl::Format as BaseFormat;

/// Which components a colour table of this base format replaces (GL 1.2.1 table 3.15), and
/// which components a convolution filter of this format convolves (table 3.17): the same sets.
pub fn touched(f: BaseFormat) -> [bool; 4] {
    match f {
        BaseFormat::Rgba | BaseFormat::LuminanceAlpha | BaseFormat::Intensity => [true; 4],
        BaseFormat::Rgb | BaseFormat::Luminance => [true, true, true, false],
        BaseFormat::Alpha => [false, false, false, true],
    }
}

/// Expands one entry of a base format to RGBA positions: L → R,G,B; I → R,G,B,A;
/// LA → (L,L,L,A); A → A. Untouched positions get `fill`.
pub fn expand<T: Copy>(f: BaseFormat, entry: &[T], fill: T) -> [T; 4] {
    match f {
        BaseFormat::Rgba => [entry[0], entry[1], entry[2], entry[3]],
        BaseFormat::Rgb => [entry[0], entry[1], entry[2], fill],
        BaseFormat::Alpha => [fill, fill, fill, entry[0]],
        BaseFormat::Luminance => [entry[0], entry[0], entry[0], fill],
        BaseFormat::LuminanceAlpha => [entry[0], entry[0], entry[0], entry[1]],
        BaseFormat::Intensity => [entry[0]; 4],
    }
}

/// Which RGBA scale/bias applies to each component of a format's entry when it is defined:
/// GL converts the data to RGBA first, so L and I take R's, A takes A's.
pub fn source_component(f: BaseFormat, k: usize) -> usize {
    match f {
        BaseFormat::Rgba | BaseFormat::Rgb => k,
        BaseFormat::Alpha => 3,
        BaseFormat::Luminance | BaseFormat::Intensity => 0,
        BaseFormat::LuminanceAlpha => [0, 3][k],
    }
}
