//! A compiled draw: what the interpreter hands a backend for one command — the image leaving
//! pixel transfer ([`TransferResult`]), the fragment operations ([`Fragment`], with its
//! [`PixelTexture`] binding), a point draw of a batch ([`PointDraw`]) — and the clipping of a
//! draw to the framebuffer ([`clip`]). Every backend runs these; none owns them.

use crate::arith::Arith;
use crate::image::Image;
use crate::ops::blend::Blend;
use crate::ops::gl::{TexEnv, TexFilter, Wrap};
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::pixel_texture::{AxisTables, CodeTable, Texture, ZeroCoords, combine_wanted};
use crate::pipeline::Transfer;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// The image leaving pixel transfer, and what histogram/minmax saw.
pub struct TransferResult<S> {
    pub image: Image<S>,
    pub histogram: Option<Histogram>,
    pub minmax: Option<Minmax>,
}

/// The pixel-texture state of a draw.
#[derive(Debug)]
pub struct PixelTexture<Ar: Arith> {
    pub texture: Arc<Texture<Ar>>,
    pub env: TexEnv,
    pub filter: TexFilter,
    pub wrap: Wrap,
    /// The texture's addresses tabulated per transfer code (integer profiles).
    pub axes: Option<Arc<AxisTables<Ar>>>,
    /// The filtered texel of every code combination, built once it pays (shared by the
    /// clones of this binding, i.e. by every draw until the next `pixel_texture`).
    codes: Arc<CodeTableCache<Ar>>,
    /// Where the filtered texel is 0 whatever the other coordinates (integer profiles), built
    /// on first use and shared like `codes`.
    zeros: Arc<OnceLock<Option<ZeroCoords>>>,
}

/// A [`CodeTable`] built lazily: once the pixels drawn through the binding reach the table's
/// size, so building it costs at most what the draws so far cost and a binding used for one
/// small draw never builds it. Exact either way, so when it is built changes no output.
#[derive(Debug)]
struct CodeTableCache<Ar: Arith> {
    entries: Option<usize>,
    seen: AtomicUsize,
    table: OnceLock<Option<CodeTable<Ar>>>,
}

impl<Ar: Arith> PixelTexture<Ar> {
    pub fn new(
        ar: &Ar,
        texture: Arc<Texture<Ar>>,
        env: TexEnv,
        filter: TexFilter,
        wrap: Wrap,
    ) -> Self {
        let axes = AxisTables::build(ar, &texture, filter, wrap).map(Arc::new);
        let entries = axes.as_ref().and(CodeTable::entries(ar, &texture));
        PixelTexture {
            texture,
            env,
            filter,
            wrap,
            axes,
            codes: Arc::new(CodeTableCache {
                entries,
                seen: AtomicUsize::new(0),
                table: OnceLock::new(),
            }),
            zeros: Arc::new(OnceLock::new()),
        }
    }

    /// The coordinates at which the filtered texel is 0 ([`ZeroCoords`]); `None` in float
    /// profiles.
    pub fn zero_coords(&self, ar: &Ar) -> Option<&ZeroCoords> {
        self.zeros
            .get_or_init(|| {
                let axes = self.axes.as_ref()?;
                Some(ZeroCoords::build(ar, &self.texture, axes))
            })
            .as_ref()
    }

    /// The code table for a draw of `pixels` fragments, if there is one and it pays (or
    /// `force`, for tests); counts the pixels towards paying.
    pub fn code_table(&self, ar: &Ar, pixels: usize, force: bool) -> Option<&CodeTable<Ar>> {
        let cache = &*self.codes;
        let entries = cache.entries?;
        if let Some(t) = cache.table.get() {
            return t.as_ref();
        }
        let seen = cache.seen.fetch_add(pixels, Ordering::Relaxed) + pixels;
        if !force && seen < entries {
            return None;
        }
        let axes = self.axes.as_ref()?;
        cache
            .table
            .get_or_init(|| {
                CodeTable::build(ar, &self.texture, axes, self.filter == TexFilter::Linear)
            })
            .as_ref()
    }

    /// The filtered texel for a fragment colour; only the components in `wanted` are
    /// filtered (the others come back unspecified and must not be used).
    #[inline]
    pub fn sample(&self, ar: &Ar, px: &[Ar::S; 4], wanted: [bool; 4]) -> [Ar::S; 4] {
        let linear = self.filter == TexFilter::Linear;
        let axes = match &self.axes {
            Some(tables) => tables.address(ar, px),
            None => self
                .texture
                .address(ar, px, linear, self.wrap == Wrap::Repeat),
        };
        self.texture.filter(ar, &axes, linear, wanted)
    }

    /// The texture environment's result for a fragment colour, for the components in
    /// `wanted` (the others come back unspecified and must not be used).
    #[inline]
    pub fn apply(&self, ar: &Ar, px: [Ar::S; 4], wanted: [bool; 4]) -> [Ar::S; 4] {
        let t = self.sample(ar, &px, wanted);
        combine_wanted(ar, self.env, self.texture.format, px, t, wanted)
    }
}

impl<Ar: Arith> Clone for PixelTexture<Ar> {
    fn clone(&self) -> Self {
        PixelTexture {
            texture: self.texture.clone(),
            env: self.env,
            filter: self.filter,
            wrap: self.wrap,
            axes: self.axes.clone(),
            codes: self.codes.clone(),
            zeros: self.zeros.clone(),
        }
    }
}

/// The per-fragment operations of a draw, in GL order.
#[derive(Debug)]
pub struct Fragment<Ar: Arith> {
    pub pixel_texture: Option<PixelTexture<Ar>>,
    pub blend: Option<Blend<Ar>>,
    pub mask: [bool; 4],
}

impl<Ar: Arith> Fragment<Ar> {
    pub fn stage_names(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(p) = &self.pixel_texture {
            v.push(format!(
                "pixel_texture ({}d {:?} {:?} {:?})",
                p.texture.dims, p.env, p.filter, p.wrap
            ));
        }
        if let Some(b) = &self.blend {
            v.push(format!(
                "blend ({:?} {:?} {:?})",
                b.state.equation, b.state.src, b.state.dst
            ));
        }
        if self.mask != [true; 4] {
            v.push(format!("color_mask {:?}", self.mask));
        }
        v
    }
}

impl<Ar: Arith> Fragment<Ar> {
    /// The components the fragment stages must compute: those the colour mask writes, and
    /// source alpha when a blend factor reads it. The rest are never stored.
    pub fn wanted(&self) -> [bool; 4] {
        let mut w = self.mask;
        if self.blend.as_ref().is_some_and(|b| b.reads_src_alpha()) {
            w[3] = true;
        }
        w
    }

    /// True when the fragment stages store the fragment colour unchanged: no pixel texture,
    /// no blend, every component written.
    pub fn is_plain_store(&self) -> bool {
        self.pixel_texture.is_none() && self.blend.is_none() && self.mask == [true; 4]
    }

    /// The components the transfer must deliver to the fragment stages: the wanted ones and
    /// the pixel texture's coordinates.
    pub fn needed(&self) -> [bool; 4] {
        let mut n = self.wanted();
        if let Some(pt) = &self.pixel_texture {
            for c in n.iter_mut().take(pt.texture.dims as usize) {
                *c = true;
            }
        }
        n
    }
}

/// One point draw of a batch: a transfer with only per-pixel stages (no convolution,
/// histogram or minmax), the fragment operations, and a source with its pixel (0,0) at
/// (`x0`, `y0`) of the framebuffer.
pub struct PointDraw<'a, Ar: Arith> {
    pub t: &'a Transfer<Ar>,
    pub frag: &'a Fragment<Ar>,
    pub src: &'a Image<Ar::S>,
    pub x0: i64,
    pub y0: i64,
}

/// A pixel-local operation on the framebuffer of a batch of point draws, run in its place among
/// them: glAccum (any op: each pixel's buffer value depends only on that pixel) or glClear
/// through the colour mask. `at` is the number of the batch's draws before it.
#[derive(Clone, Copy, Debug)]
pub struct BatchOp<S> {
    pub at: usize,
    pub kind: BatchOpKind<S>,
}

#[derive(Clone, Copy, Debug)]
pub enum BatchOpKind<S> {
    Accum {
        op: crate::ops::gl::AccumOp,
        value: f64,
        mask: [bool; 4],
    },
    /// The colour already in the framebuffer's format.
    Clear { color: [S; 4], mask: [bool; 4] },
}

/// The framebuffer rectangle `[xa, xb) × [ya, yb)` that an image of `sw × sh` pixels drawn at
/// `(x0, y0)` covers after clipping, or `None` when nothing survives.
pub fn clip(x0: i64, y0: i64, sw: i64, sh: i64, fw: i64, fh: i64) -> Option<(i64, i64, i64, i64)> {
    let (xa, xb) = (x0.max(0), (x0 + sw).min(fw));
    let (ya, yb) = (y0.max(0), (y0 + sh).min(fh));
    (xa < xb && ya < yb).then_some((xa, xb, ya, yb))
}
