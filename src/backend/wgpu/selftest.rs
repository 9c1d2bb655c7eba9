//! A self-test of the wide integers on the device: runs `selftest.wgsl` on random and
//! adversarial cases (remainders of 0, 1 and d − 1; divisors on both sides of 2^16; every shift)
//! and compares each result with Rust's own i64/i128 arithmetic.

use super::arith::divisor;
use super::device::{GpuContext, Job};
use super::shaders::ArithKind;

/// One input of `selftest.wgsl`, as the host builds it.
#[derive(Clone, Copy, Debug)]
struct Case {
    a: i128,
    b: i128,
    d: u32,
    s: u32,
}

fn words(v: i128) -> [u32; 4] {
    let u = v as u128;
    [
        u as u32,
        (u >> 32) as u32,
        (u >> 64) as u32,
        (u >> 96) as u32,
    ]
}

fn from_words(w: &[u32]) -> i128 {
    (w[0] as u128 | (w[1] as u128) << 32 | (w[2] as u128) << 64 | (w[3] as u128) << 96) as i128
}

/// splitmix64.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// A number of a random bit length (so that small and large values are both common).
    fn wide(&mut self) -> i128 {
        let v = ((self.next() as u128) << 64 | self.next() as u128) as i128;
        let bits = self.next() % 128;
        if bits == 0 { 0 } else { v >> (128 - bits) }
    }
}

fn cases(n: usize, seed: u64) -> Vec<Case> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|k| {
            let d = match k % 4 {
                0 => 1 + (rng.next() % 0xffff) as u32,
                1 => 0x10000 + (rng.next() % 0x7fff_0000) as u32,
                2 => [1, 2, 3, 255, 0xffff, 0x10000, 0x4000_0001, 0x7fff_ffff]
                    [(rng.next() % 8) as usize],
                _ => (rng.next() as u32 >> 1).max(1),
            };
            // Half the numerators are q·d + r with r ∈ {0, 1, d − 1}: the boundaries of every
            // division step.
            let a = if k % 2 == 0 {
                rng.wide()
            } else {
                let q = rng.wide() >> 33;
                let r = [0i128, 1, d as i128 - 1][(rng.next() % 3) as usize];
                let v = q.wrapping_mul(d as i128).wrapping_add(r);
                if rng.next().is_multiple_of(2) {
                    v
                } else {
                    v.wrapping_neg()
                }
            };
            Case {
                a,
                b: rng.wide(),
                d,
                s: (rng.next() % 128) as u32,
            }
        })
        .collect()
}

/// Rust's answers for one case, in `Outcome` order (9 × 4 words).
fn expected(c: &Case, nearest: bool) -> [u32; OUT_WORDS] {
    let mut out = [0u32; OUT_WORDS];
    let mut put = |k: usize, w: [u32; 4]| out[k * 4..k * 4 + 4].copy_from_slice(&w);
    put(0, words(c.a.wrapping_mul(c.b)));
    put(1, words(c.a.div_euclid(c.d as i128)));
    put(2, words(c.a >> c.s));
    put(3, words(c.a.wrapping_shl(c.s)));
    put(4, words(c.a.wrapping_add(c.b)));
    let n = c.a >> 24;
    let s = c.s % 64;
    let den = (c.d as i128) << s;
    put(
        5,
        words(if nearest {
            (2 * n + den).div_euclid(2 * den)
        } else {
            n.div_euclid(den)
        }),
    );
    let (a32, b32) = (c.a as u32 as i32, c.b as u32 as i32);
    let m = a32 as i64 * b32 as i64;
    let r = (c.a as u64 as i64) >> s;
    put(
        6,
        [
            m as u32,
            (m as u64 >> 32) as u32,
            r as u32,
            (r as u64 >> 32) as u32,
        ],
    );
    let lim = (c.b as u32 & 0x7fff_ffff) as i32 as i128;
    let clamped = c.a.clamp(-lim, lim) as i32;
    let w = (c.a as u32 as u64) * (c.b as u32 as u64);
    put(
        7,
        [
            (c.a < c.b) as u32,
            clamped as u32,
            w as u32,
            (w >> 32) as u32,
        ],
    );
    let d16 = (c.d & 0xffff).max(1) as i64;
    let q = (c.a as u64 as i64).div_euclid(d16);
    let p = (c.a as u64).wrapping_mul(c.b as u32 as u64);
    put(
        8,
        [
            q as u32,
            (q as u64 >> 32) as u32,
            p as u32,
            (p >> 32) as u32,
        ],
    );
    put(
        9,
        [
            c.a as u32 / c.d,
            (c.a >> 32) as u32 / (d16 as u32),
            (c.a as u32 as i32 as i64).rem_euclid(c.d as i64) as u32,
            (c.b as u32 as i32 as i64).rem_euclid(d16) as u32,
        ],
    );
    out
}

/// Words of one `Outcome`.
const OUT_WORDS: usize = 40;

const NAMES: [&str; OUT_WORDS / 4] = [
    "i128_mul",
    "i128_div_floor_u32",
    "i128_shr",
    "i128_shl",
    "i128_add",
    "rdiv_wide",
    "i64 mul/shr",
    "lt/clamp/u32_mul_wide",
    "i64_div_floor_small/u64_mul_u32",
    "div_u32/floor_mod",
];

/// Runs `n` cases (in both roundings); the error names the first wrong operation with its inputs.
pub fn wide_arithmetic(ctx: &GpuContext, n: usize, seed: u64) -> Result<(), String> {
    let cases = cases(n.max(1), seed);
    let mut input = Vec::with_capacity(cases.len() * 20);
    for c in &cases {
        input.extend(words(c.a));
        input.extend(words(c.b));
        input.extend([c.s, 0, 0, 0]);
        input.extend(divisor(c.d));
        input.extend(divisor((c.d & 0xffff).max(1)));
    }
    let width = cases.len().min(256) as u32;
    let height = cases.len().div_ceil(256) as u32;
    for nearest in [true, false] {
        // The arithmetic uniform is not read by this shader; the fixed prelude needs one.
        let mut job = Job::new(ctx, ArithKind::Fixed, &[0; 12], nearest);
        let count = job.uniform(&[cases.len() as u32, width, 0, 0]);
        let inp = job.storage(bytemuck::cast_slice(&input), "selftest cases")?;
        let out = job.zeroed(
            cases.len() as u64 * OUT_WORDS as u64 * 4,
            "selftest outcomes",
        )?;
        job.dispatch(
            "wide_selftest",
            &[(1, &count), (2, &inp), (3, &out)],
            width,
            height,
        )?;
        let k = job.read_back(&out, cases.len() as u64 * OUT_WORDS as u64 * 4);
        let got: Vec<u32> = bytemuck::pod_collect_to_vec(&job.finish()?[k]);
        for (i, c) in cases.iter().enumerate() {
            let want = expected(c, nearest);
            let have = &got[i * OUT_WORDS..(i + 1) * OUT_WORDS];
            for op in 0..NAMES.len() {
                if have[op * 4..op * 4 + 4] != want[op * 4..op * 4 + 4] {
                    return Err(format!(
                        "{} wrong on the GPU (nearest = {nearest}) for a = {}, b = {}, d = {}, s = {}: got {:?} ({}), want {:?} ({})",
                        NAMES[op],
                        c.a,
                        c.b,
                        c.d,
                        c.s,
                        &have[op * 4..op * 4 + 4],
                        from_words(&have[op * 4..op * 4 + 4]),
                        &want[op * 4..op * 4 + 4],
                        from_words(&want[op * 4..op * 4 + 4]),
                    ));
                }
            }
        }
    }
    Ok(())
}
