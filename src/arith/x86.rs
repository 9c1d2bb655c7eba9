//! The AVX2 kernels of the integer path (`fixed.rs`): its span loops compiled for AVX2 (the
//! crate's baseline is SSE2), or the same integers written in AVX2 intrinsics. `Fixed` calls
//! them only where the CPU has AVX2 and the environment allows it (`use_avx2`); either way the
//! bits are the same.

use super::fixed::{
    ShiftToCode, column_sums_loop, conv_span_i32, finish_span_u16, mac_span_u16, matrix_span_i32,
    matrix_span_u16,
};

/// [`mac_span_u16`] compiled for AVX2 (the crate's baseline is SSE2, which has no signed
/// 32×32→64 vector multiply).
#[target_feature(enable = "avx2")]
pub(super) fn mac_span_avx2(acc: &mut [[i64; 4]], line: &[[u16; 4]], k: [i32; 4]) {
    mac_span_u16(acc, line, k)
}

/// `column_sums_loop::<true>` four outputs at a time, their sums in registers across the
/// taps, each product one `vpmuldq` of the low 32 bits (which hold the narrow sums and taps).
#[target_feature(enable = "avx2")]
pub(super) fn column_sums_avx2(
    rows: &[&[[i64; 4]]],
    ks: &[[i64; 4]],
    lo: usize,
    acc: &mut [[i64; 4]],
) {
    use std::arch::x86_64::*;
    let n = acc.len();
    assert!(ks.len() == rows.len() && rows.iter().all(|r| r.len() >= lo + n));
    let mut i = 0;
    while i + 4 <= n {
        let mut a = [_mm256_setzero_si256(); 4];
        for (r, k) in rows.iter().zip(ks) {
            let w = r[lo + i..lo + i + 4].as_ptr();
            // SAFETY: `k` is 4 i64 and `w` points at 4 pixels of 4 i64 (the slice above).
            unsafe {
                let kv = _mm256_loadu_si256(k.as_ptr().cast());
                for (q, a) in a.iter_mut().enumerate() {
                    let wv = _mm256_loadu_si256(w.add(q).cast());
                    *a = _mm256_add_epi64(*a, _mm256_mul_epi32(wv, kv));
                }
            }
        }
        add_sums_avx2(&mut acc[i..i + 4], &a);
        i += 4;
    }
    let rows: Vec<&[[i64; 4]]> = rows.iter().map(|r| &r[lo + i..]).collect();
    column_sums_loop::<true>(&rows, ks, 0, &mut acc[i..])
}

/// [`finish_span_u16`] compiled for AVX2 (64-bit compares: SSE2 has none, so its loop is
/// scalar with a branch per sample).
#[target_feature(enable = "avx2")]
pub(super) fn finish_span_avx2(
    acc: &[[i64; 4]],
    keep: &[[u16; 4]],
    out: &mut [[u16; 4]],
    conv: [bool; 4],
    to_code: ShiftToCode,
) {
    finish_span_u16(acc, keep, out, conv, to_code)
}

/// [`conv_span_i32`] on AVX2, four outputs a step: each tap adds its coefficients (`taps[t]`,
/// four repeated twice) times pixels i+t … i+t+3 (two vectors of two pixels' 32-bit lanes) to
/// two vectors of sums, which are rounded as [`ShiftToCode`] does and packed to codes. The
/// same integers as [`conv_span_i32`]; its loop does the last outputs.
#[target_feature(enable = "avx2")]
pub(super) fn conv_span_avx2(
    lines: &[&[[u16; 4]]],
    taps: &[[i32; 8]],
    fw: usize,
    keep: &[[u16; 4]],
    out: &mut [[u16; 4]],
    conv: [bool; 4],
    to_code: ShiftToCode,
) {
    use std::arch::x86_64::*;
    let n = out.len();
    assert!(keep.len() == n && taps.len() == lines.len() * fw);
    assert!(lines.iter().all(|l| l.len() == n + fw - 1));
    let bias = _mm256_set1_epi32(to_code.bias as i32);
    let top = _mm256_set1_epi32(to_code.m as i32);
    let shift = _mm_cvtsi32_si128(to_code.f as i32);
    let zero = _mm256_setzero_si256();
    // Per 16-bit lane of four packed pixels: all ones where the component is convolved.
    let lane = |c: usize| if conv[c] { -1i16 } else { 0 };
    let (r, g, b, a) = (lane(0), lane(1), lane(2), lane(3));
    let pick = _mm256_setr_epi16(r, g, b, a, r, g, b, a, r, g, b, a, r, g, b, a);
    let mut i = 0;
    while i + 4 <= n {
        let (mut a0, mut a1) = (zero, zero);
        for (line, row) in lines.iter().zip(taps.chunks_exact(fw)) {
            let px = line[i..i + fw + 3].as_flattened().as_ptr();
            for (t, k) in row.iter().enumerate() {
                // SAFETY: pixels i+t … i+t+3 lie in `line[i..i + fw + 3]` (t < fw): 16
                // samples from sample 4t of that slice; `k` is 8 i32.
                unsafe {
                    let kv = _mm256_loadu_si256(k.as_ptr().cast());
                    let s0 = _mm256_cvtepu16_epi32(_mm_loadu_si128(px.add(4 * t).cast()));
                    let s1 = _mm256_cvtepu16_epi32(_mm_loadu_si128(px.add(4 * t + 8).cast()));
                    a0 = _mm256_add_epi32(a0, _mm256_mullo_epi32(s0, kv));
                    a1 = _mm256_add_epi32(a1, _mm256_mullo_epi32(s1, kv));
                }
            }
        }
        let code = |a| {
            let q = _mm256_srl_epi32(_mm256_max_epi32(_mm256_add_epi32(a, bias), zero), shift);
            _mm256_min_epi32(q, top)
        };
        // packus interleaves the 128-bit halves: [a0 lo, a1 lo, a0 hi, a1 hi] → reorder.
        let codes = _mm256_permute4x64_epi64(_mm256_packus_epi32(code(a0), code(a1)), 0xD8);
        let dst = out[i..i + 4].as_flattened_mut().as_mut_ptr();
        // SAFETY: out[i..i + 4] and keep[i..i + 4] are 16 u16 each.
        unsafe {
            let kept = _mm256_loadu_si256(keep[i..i + 4].as_flattened().as_ptr().cast());
            _mm256_storeu_si256(dst.cast(), _mm256_blendv_epi8(kept, codes, pick));
        }
        i += 4;
    }
    if i < n {
        let lines: Vec<&[[u16; 4]]> = lines.iter().map(|l| &l[i..]).collect();
        conv_span_i32(&lines, taps, fw, &keep[i..], &mut out[i..], conv, to_code);
    }
}

/// `dst[q] += a[q]` for four pixels of 64-bit sums (the AVX2 loops' registers added back).
#[target_feature(enable = "avx2")]
pub(super) fn add_sums_avx2(dst: &mut [[i64; 4]], a: &[std::arch::x86_64::__m256i; 4]) {
    use std::arch::x86_64::*;
    for (d, a) in dst[..4].iter_mut().zip(a) {
        let p = d.as_mut_ptr();
        // SAFETY: `p` points at one pixel's 4 i64.
        unsafe { _mm256_storeu_si256(p.cast(), _mm256_add_epi64(_mm256_loadu_si256(p.cast()), *a)) }
    }
}

/// [`Fixed::row_sums`](super::Fixed::row_sums)'s AVX2 loop (the taps' coefficients fit i32: the
/// profile's check).
#[target_feature(enable = "avx2")]
pub(super) fn row_sums_avx2(line: &[[u16; 4]], taps: &[[i64; 4]], out: &mut [[i64; 4]]) {
    use std::arch::x86_64::*;
    let (n, fw) = (out.len(), taps.len());
    assert!(line.len() == n + fw - 1);
    let mut i = 0;
    while i + 4 <= n {
        let mut a = [_mm256_setzero_si256(); 4];
        let px = line[i..i + fw + 3].as_flattened().as_ptr();
        for (t, k) in taps.iter().enumerate() {
            // SAFETY: `k` is 4 i64; pixels i+t … i+t+3 lie in `line[i..i + fw + 3]` (t < fw),
            // 4 u16 (8 bytes) each.
            unsafe {
                let kv = _mm256_loadu_si256(k.as_ptr().cast());
                for (q, a) in a.iter_mut().enumerate() {
                    let s = _mm256_cvtepu16_epi64(_mm_loadl_epi64(px.add(4 * (t + q)).cast()));
                    *a = _mm256_add_epi64(*a, _mm256_mul_epi32(s, kv));
                }
            }
        }
        add_sums_avx2(&mut out[i..i + 4], &a);
        i += 4;
    }
    for (t, k) in taps.iter().enumerate() {
        let k = k.map(|k| k as i32);
        mac_span_u16(&mut out[i..], &line[i + t..n + t], k);
    }
}

/// [`matrix_span_i32`] compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(super) fn matrix_span_i32_avx2(m: &[[i32; 4]; 4], span: &mut [[u16; 4]], to_code: ShiftToCode) {
    matrix_span_i32(m, span, to_code)
}

/// [`matrix_span_u16`] compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(super) fn matrix_span_avx2(m: &[[i32; 4]; 4], span: &mut [[u16; 4]], to_code: ShiftToCode) {
    matrix_span_u16(m, span, to_code)
}
