//! glAccum on the GPU: mirrors `ops::accum::apply`.

use super::WgpuExecutor;
use super::arith::{GpuArith, word};
use super::device::Job;
use super::transfer::{pixel_bytes, pixels_from, sample_bytes, samples_from};
use crate::arith::CoefKind;
use crate::image::Image;
use crate::ops::accum::AccumBuffer;
use crate::ops::gl::AccumOp;

pub fn run<Ar: GpuArith>(
    ex: &mut WgpuExecutor,
    ar: &Ar,
    op: AccumOp,
    value: f64,
    acc: &mut AccumBuffer<Ar::A>,
    fb: &mut Image<Ar::S>,
    mask: [bool; 4],
) -> Result<(), String> {
    // The same conversion, and the same error for a value the format cannot hold, as the CPU.
    let v = ar.coef(value, CoefKind::Matrix)?;
    if acc.data.len() != fb.data.len() {
        return Err(format!(
            "the accumulation buffer has {} pixels, the framebuffer {}",
            acc.data.len(),
            fb.data.len()
        ));
    }
    if acc.data.is_empty() {
        return Ok(());
    }
    let code = match op {
        AccumOp::Load => 0,
        AccumOp::Accum => 1,
        AccumOp::Add => 2,
        AccumOp::Mult => 3,
        AccumOp::Return => 4,
    };
    let ctx = ex.ctx.clone();
    let mut job = Job::new(&ctx, Ar::KIND, &ar.params_words()?, ar.nearest());
    let acc_buf = job.storage(pixel_bytes(&acc.data), "accumulation buffer")?;
    let fb_buf = job.storage(&sample_bytes::<Ar>(&fb.data), "framebuffer")?;
    let mut words = vec![acc.width, acc.height, code, 0];
    words.extend(mask.map(|m| m as u32));
    words.extend([ar.coef_word(v)?, 0, 0, 0]);
    words.extend([word(ar.accum_const(value)), 0, 0, 0]);
    let params = job.uniform(&words);
    job.dispatch_with(
        "accum",
        &[("ACCUM_OP", code as f64)],
        &[(1, &params), (2, &acc_buf), (3, &fb_buf)],
        acc.width,
        acc.height,
    )?;
    let returns = op == AccumOp::Return;
    let read = job.read_back(
        if returns { &fb_buf } else { &acc_buf },
        acc.data.len() as u64 * 16,
    );
    let results = job.finish()?;
    if returns {
        fb.data = samples_from::<Ar>(&results[read])?;
    } else {
        acc.data = pixels_from(&results[read]);
    }
    Ok(())
}
