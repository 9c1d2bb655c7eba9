//! Pixel transfer on the GPU: mirrors `backend::cpu::run_transfer`, stage for stage, with one
//! dispatch per stage over a pixel buffer that stays on the GPU until the end.

use super::arith::{GpuArith, word};
use super::device::Job;
use super::{Resources, WgpuExecutor};
use crate::arith::Slot;
use crate::image::Image;
use crate::ops::convolution::Taps;
use crate::ops::gl::BorderMode;
use crate::ops::histogram::{Histogram, Minmax};
use crate::ops::touched;
use crate::pipeline::draw::TransferResult;
use crate::pipeline::{ConvStage, PointStage, Transfer};

/// Samples as the shaders' `array<vec4<S>>` (one 32-bit word per component).
pub fn sample_bytes<Ar: GpuArith>(data: &[[Ar::S; 4]]) -> Vec<u8> {
    data.iter()
        .flatten()
        .flat_map(|&s| Ar::sample_word(s).to_ne_bytes())
        .collect()
}

/// The samples of a read-back `array<vec4<S>>`.
pub fn samples_from<Ar: GpuArith>(bytes: &[u8]) -> Result<Vec<[Ar::S; 4]>, String> {
    let word = |b: &[u8]| Ar::word_sample(u32::from_ne_bytes(b.try_into().expect("4 bytes")));
    bytes
        .chunks_exact(16)
        .map(|p| {
            Ok([
                word(&p[0..4])?,
                word(&p[4..8])?,
                word(&p[8..12])?,
                word(&p[12..16])?,
            ])
        })
        .collect()
}

/// Accumulation-buffer values (4-byte plain data) as the shaders' `array<vec4<A>>`.
pub fn pixel_bytes<A: bytemuck::Pod>(data: &[[A; 4]]) -> &[u8] {
    bytemuck::cast_slice(data)
}

pub fn pixels_from<A: bytemuck::Pod>(bytes: &[u8]) -> Vec<[A; 4]> {
    bytemuck::pod_collect_to_vec(bytes)
}

fn mask_words(m: [bool; 4]) -> [u32; 4] {
    m.map(|b| b as u32)
}

/// Runs the compiled stages on `img` (transfer slot).
pub fn run<Ar: GpuArith>(
    ex: &mut WgpuExecutor,
    ar: &Ar,
    t: &Transfer<Ar>,
    img: Image<Ar::S>,
) -> Result<TransferResult<Ar::S>, String> {
    debug_assert_eq!(img.slot, Slot::Transfer);
    let out_size = match &t.conv {
        Some(c) => c.filter.output_size(img.width, img.height, c.mode),
        None => (img.width, img.height),
    };
    let nothing_runs = t.is_empty() && t.histogram.is_none() && !t.minmax;
    if nothing_runs || img.is_empty() || out_size.0 == 0 || out_size.1 == 0 {
        // No stage runs, or no pixel reaches one: nothing is computed, so the CPU's answer (the
        // image unchanged, or an empty image and empty counts) is the only one.
        return Ok(crate::backend::cpu::run_transfer(ar, t, img));
    }
    let ctx = ex.ctx.clone();
    let mut job = Job::new(&ctx, Ar::KIND, &ar.params_words()?, ar.nearest());
    let (mut w, mut h) = (img.width, img.height);
    let mut pixels = job.storage(&sample_bytes::<Ar>(&img.data), "pixels")?;

    for s in &t.before_conv {
        point_stage(&mut job, &mut ex.resources, ar, s, &pixels, w, h)?;
    }
    if let Some(c) = &t.conv {
        pixels = convolution(&mut job, &mut ex.resources, ar, c, &pixels, w, h, out_size)?;
        (w, h) = out_size;
    }
    for s in &t.after_conv {
        point_stage(&mut job, &mut ex.resources, ar, s, &pixels, w, h)?;
    }

    let n = w as u64 * h as u64;
    let mut counts_read = None;
    let mut extremes_read = None;
    if t.histogram.is_some() || t.minmax {
        let width = t.histogram.unwrap_or(1) as u32;
        let flags = t.histogram.is_some() as u32 | (t.minmax as u32) << 1;
        let params = job.uniform(&[w, h, width, flags]);
        let counts = job.zeroed(width as u64 * 16, "histogram")?;
        let initial: [u32; 8] = [u32::MAX, u32::MAX, u32::MAX, u32::MAX, 0, 0, 0, 0];
        let extremes = job.storage(bytemuck::cast_slice(&initial), "minmax")?;
        job.dispatch(
            "histogram_minmax",
            &[(1, &params), (2, &pixels), (3, &counts), (4, &extremes)],
            w,
            h,
        )?;
        counts_read = t
            .histogram
            .map(|hw| (job.read_back(&counts, hw as u64 * 16), hw));
        extremes_read = t.minmax.then(|| job.read_back(&extremes, 32));
    }
    if t.final_clamp {
        let params = job.uniform(&[w, h, 0, 0]);
        job.dispatch("final_clamp", &[(1, &params), (2, &pixels)], w, h)?;
    }
    let pixels_read = job.read_back(&pixels, n * 16);
    let results = job.finish()?;

    let image = Image {
        width: w,
        height: h,
        slot: Slot::Transfer,
        data: samples_from::<Ar>(&results[pixels_read])?,
    };
    let histogram = counts_read.map(|(k, width)| {
        let raw: Vec<u32> = bytemuck::pod_collect_to_vec(&results[k]);
        let mut hist = Histogram::new(width);
        for (bin, c) in hist.counts.iter_mut().enumerate() {
            *c = [0, 1, 2, 3].map(|ch| raw[bin * 4 + ch] as u64);
        }
        hist
    });
    let minmax = extremes_read.map(|k| {
        let keys: Vec<u32> = bytemuck::pod_collect_to_vec(&results[k]);
        let mut m = Minmax {
            count: n,
            ..Minmax::default()
        };
        for c in 0..4 {
            (m.min[c], m.max[c]) = ar.minmax_values(keys[c], keys[4 + c]);
        }
        m
    });
    Ok(TransferResult {
        image,
        histogram,
        minmax,
    })
}

/// One per-pixel stage, in place.
fn point_stage<Ar: GpuArith>(
    job: &mut Job,
    resources: &mut Resources,
    ar: &Ar,
    s: &PointStage<Ar>,
    pixels: &wgpu::Buffer,
    w: u32,
    h: u32,
) -> Result<(), String> {
    let coefs =
        |k: &[Ar::K]| -> Result<Vec<u32>, String> { k.iter().map(|&k| ar.coef_word(k)).collect() };
    match s {
        PointStage::ScaleBias(sb, _) => {
            let mut words = vec![w, h, 0, 0];
            words.extend(coefs(&sb.scale)?);
            words.extend(coefs(&sb.bias)?);
            let params = job.uniform(&words);
            job.dispatch("scale_bias", &[(1, &params), (2, pixels)], w, h)
        }
        PointStage::ColorTable(table, _) => {
            if table.width > 1 << 16 {
                return Err(format!(
                    "the wgpu backend indexes tables of at most 65536 entries, not {}",
                    table.width
                ));
            }
            let entries = resources.upload(job, table, || Ok(sample_bytes::<Ar>(&table.stored)))?;
            let mut words = vec![w, h, table.width as u32, 0];
            // A pixel map is a table that replaces its one component.
            words.extend(mask_words(table.replaced()));
            let params = job.uniform(&words);
            job.dispatch(
                "color_table",
                &[(1, &params), (2, pixels), (3, &entries)],
                w,
                h,
            )
        }
        PointStage::ColorMatrix(m) => {
            let mut words = vec![w, h, 0, 0];
            for row in &m.m {
                words.extend(coefs(row)?);
            }
            let params = job.uniform(&words);
            job.dispatch("color_matrix", &[(1, &params), (2, pixels)], w, h)
        }
    }
}

/// The convolution stage: returns the buffer holding the `out`-sized result.
#[allow(clippy::too_many_arguments)]
fn convolution<Ar: GpuArith>(
    job: &mut Job,
    resources: &mut Resources,
    ar: &Ar,
    c: &ConvStage<Ar>,
    pixels: &wgpu::Buffer,
    w: u32,
    h: u32,
    (ow, oh): (u32, u32),
) -> Result<wgpu::Buffer, String> {
    let f = &c.filter;
    let taps = resources.upload(job, f, || {
        let flat: Vec<[Ar::K; 4]> = match &f.taps {
            Taps::Full(t) => t.clone(),
            Taps::Separable { row, column } => row.iter().chain(column).copied().collect(),
        };
        let mut words = Vec::with_capacity(flat.len() * 4);
        for t in &flat {
            for &k in t {
                words.push(ar.coef_word(k)?);
            }
        }
        Ok(bytemuck::cast_slice(&words).to_vec())
    })?;
    let (cx, cy) = ((f.width / 2) as i32, (f.height / 2) as i32);
    let (ox, oy) = if c.mode == BorderMode::Reduce {
        (0, 0)
    } else {
        (-cx, -cy)
    };
    let mode = match c.mode {
        BorderMode::Reduce => 0,
        BorderMode::Constant => 1,
        BorderMode::Replicate => 2,
    };
    let rows_needed = oh + f.height - 1;
    let mut words = vec![w, h, ow, oh, f.width, f.height, mode, rows_needed];
    words.extend([ox, oy, cx, cy].map(word));
    words.extend(mask_words(touched(f.format)));
    words.extend(c.border.map(Ar::sample_word));
    let params = job.uniform(&words);
    let out = job.zeroed(ow as u64 * oh as u64 * 16, "convolution output")?;
    match &f.taps {
        Taps::Full(_) => {
            job.dispatch(
                "convolution_full",
                &[(1, &params), (2, pixels), (3, &out), (4, &taps)],
                ow,
                oh,
            )?;
        }
        Taps::Separable { .. } => {
            let sums = job.zeroed(
                rows_needed as u64 * ow as u64 * 4 * Ar::WIDE_BYTES,
                "separable row sums",
            )?;
            let res = [(1, &params), (2, pixels), (3, &out), (4, &taps), (5, &sums)];
            job.dispatch("separable_rows", &res, ow, rows_needed)?;
            job.dispatch("separable_columns", &res, ow, oh)?;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::{Fixed, Float};

    /// Codes travel as zero-extended words and come back as they went; a word above every code
    /// (what only a faulty shader writes) is an error naming it, never a truncated sample.
    #[test]
    fn samples_cross_as_words_and_a_word_above_every_code_is_refused() {
        let px = [[0u16, 1, 0x8000, u16::MAX], [7, 255, 4095, 65534]];
        let bytes = sample_bytes::<Fixed>(&px);
        assert_eq!(bytes.len(), 32);
        assert_eq!(&bytes[12..16], &65535u32.to_ne_bytes());
        assert_eq!(samples_from::<Fixed>(&bytes).unwrap(), px);
        let mut bad = bytes.clone();
        bad[16..20].copy_from_slice(&0x1_0007u32.to_ne_bytes());
        let e = samples_from::<Fixed>(&bad).unwrap_err();
        assert!(e.contains("0x10007"), "{e}");
        let f = [[0.25f32, -1.5, 1e-30, f32::MAX]];
        assert_eq!(
            samples_from::<Float<f32>>(&sample_bytes::<Float<f32>>(&f)).unwrap(),
            f
        );
    }
}
