//! The per-fragment operations on the GPU: mirrors `backend::cpu::rasterize`. The host clips the
//! source at the raster position (as the CPU does), uploads the covered part of the source and
//! of the framebuffer, and writes the result back into that rectangle.

use super::arith::GpuArith;
use super::device::Job;
use super::transfer::{sample_bytes, samples_from};
use super::{Resources, WgpuExecutor};
use crate::arith::Slot;
use crate::image::Image;
use crate::ops::BaseFormat;
use crate::ops::gl::{BlendEq, BlendFactor, TexEnv, TexFilter, Wrap};
use crate::pipeline::draw::Fragment;

pub fn format_code(f: BaseFormat) -> u32 {
    match f {
        BaseFormat::Rgba => 0,
        BaseFormat::Rgb => 1,
        BaseFormat::Alpha => 2,
        BaseFormat::Luminance => 3,
        BaseFormat::LuminanceAlpha => 4,
        BaseFormat::Intensity => 5,
    }
}

fn equation_code(e: BlendEq) -> u32 {
    match e {
        BlendEq::Add => 0,
        BlendEq::Subtract => 1,
        BlendEq::ReverseSubtract => 2,
        BlendEq::Min => 3,
        BlendEq::Max => 4,
    }
}

/// The FACTOR_* constants of blend.wgsl (the order of `BlendFactor`).
fn factor_code(f: BlendFactor) -> u32 {
    use BlendFactor::*;
    match f {
        Zero => 0,
        One => 1,
        SrcColor => 2,
        OneMinusSrcColor => 3,
        DstColor => 4,
        OneMinusDstColor => 5,
        SrcAlpha => 6,
        OneMinusSrcAlpha => 7,
        DstAlpha => 8,
        OneMinusDstAlpha => 9,
        ConstantColor => 10,
        OneMinusConstantColor => 11,
        ConstantAlpha => 12,
        OneMinusConstantAlpha => 13,
        SrcAlphaSaturate => 14,
    }
}

/// Largest texture side for which fixed.wgsl's c·size stays below 2^30 (c < 2^16).
const MAX_TEXTURE_SIDE: u32 = 1 << 14;

/// Rasterises `src` with its pixel (0,0) at (x0, y0) of `fb`.
pub fn run<Ar: GpuArith>(
    ex: &mut WgpuExecutor,
    ar: &Ar,
    frag: &Fragment<Ar>,
    src: &Image<Ar::S>,
    x0: i64,
    y0: i64,
    fb: &mut Image<Ar::S>,
) -> Result<(), String> {
    debug_assert_eq!(fb.slot, Slot::Fb);
    let (fw, fh) = (fb.width as i64, fb.height as i64);
    let (sw, sh) = (src.width as i64, src.height as i64);
    let (xa, xb) = (x0.max(0), (x0 + sw).min(fw));
    let (ya, yb) = (y0.max(0), (y0 + sh).min(fh));
    if xa >= xb || ya >= yb {
        return Ok(());
    }
    let (rw, rh) = ((xb - xa) as usize, (yb - ya) as usize);
    let (sx, sy) = ((xa - x0) as usize, (ya - y0) as usize);
    let mut src_rect = Vec::with_capacity(rw * rh);
    let mut fb_rect = Vec::with_capacity(rw * rh);
    for r in 0..rh {
        let s0 = (sy + r) * src.width as usize + sx;
        src_rect.extend_from_slice(&src.data[s0..s0 + rw]);
        let f0 = (ya as usize + r) * fb.width as usize + xa as usize;
        fb_rect.extend_from_slice(&fb.data[f0..f0 + rw]);
    }

    let ctx = ex.ctx.clone();
    let mut job = Job::new(&ctx, Ar::KIND, &ar.params_words()?, ar.nearest());
    let src_buf = job.storage(&sample_bytes::<Ar>(&src_rect), "fragments")?;
    let fb_buf = job.storage(&sample_bytes::<Ar>(&fb_rect), "framebuffer")?;
    let mut words = vec![rw as u32, rh as u32, rw as u32, 0, 0, 0, 0, 0];
    words.extend([0, 0, 0, 0]);
    let mut constants = vec![
        ("TEXTURE_DIMS", 0.0),
        ("TEXTURE_LINEAR", 0.0),
        ("BLEND_EQUATION", 5.0),
    ];
    words.extend(frag.mask.map(|m| m as u32));
    let texels = match &frag.pixel_texture {
        Some(pt) => {
            let t = &pt.texture;
            if t.size.iter().any(|&s| s > MAX_TEXTURE_SIDE) {
                return Err(format!(
                    "the wgpu backend addresses textures of at most {MAX_TEXTURE_SIDE} texels a side, not {:?}",
                    t.size
                ));
            }
            words.extend([t.size[0], t.size[1], t.size[2], t.dims as u32]);
            constants[0].1 = t.dims as f64;
            constants[1].1 = (pt.filter == TexFilter::Linear) as u32 as f64;
            constants.push((
                "TEX_FILTER_IN_64_BITS",
                ar.tex_filter_fits_64(t.dims as u32) as u32 as f64,
            ));
            let env = match pt.env {
                TexEnv::Replace => 0,
                TexEnv::Modulate => 1,
                TexEnv::Add => 2,
            };
            words.extend([
                format_code(t.format),
                env,
                (pt.filter == TexFilter::Linear) as u32,
                (pt.wrap == Wrap::Repeat) as u32,
            ]);
            upload_texture(&mut job, &mut ex.resources, t)?
        }
        None => {
            words.extend([1, 1, 1, 1, 0, 0, 0, 0]);
            job.placeholder()
        }
    };
    match &frag.blend {
        Some(b) => {
            words.extend([
                1,
                equation_code(b.state.equation),
                factor_code(b.state.src),
                factor_code(b.state.dst),
            ]);
            constants[2].1 = equation_code(b.state.equation) as f64;
            words.extend(b.constant.map(Ar::sample_word));
        }
        None => words.extend([0; 8]),
    }
    let zero_one = [ar.store(0.0, Slot::Fb), ar.one(Slot::Fb)];
    words.extend([
        Ar::sample_word(zero_one[0]),
        Ar::sample_word(zero_one[1]),
        0,
        0,
    ]);
    let params = job.uniform(&words);
    job.dispatch_with(
        "rasterize",
        &constants,
        &[(1, &params), (2, &src_buf), (3, &fb_buf), (4, &texels)],
        rw as u32,
        rh as u32,
    )?;
    let read = job.read_back(&fb_buf, (rw * rh * 16) as u64);
    let results = job.finish()?;
    let out: Vec<[Ar::S; 4]> = samples_from::<Ar>(&results[read])?;
    for r in 0..rh {
        let f0 = (ya as usize + r) * fb.width as usize + xa as usize;
        fb.data[f0..f0 + rw].copy_from_slice(&out[r * rw..(r + 1) * rw]);
    }
    Ok(())
}

fn upload_texture<Ar: GpuArith>(
    job: &mut Job,
    resources: &mut Resources,
    t: &std::sync::Arc<crate::ops::pixel_texture::Texture<Ar>>,
) -> Result<wgpu::Buffer, String> {
    resources.upload(job, t, || Ok(sample_bytes::<Ar>(&t.texels)))
}
