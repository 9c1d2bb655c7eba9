//! Cross-checking the CPU VM against the wgpu backend: run one program on both, compare every
//! image they hold, and when any differs, find the first instruction after which they diverge.
//!
//! In fixed-point profiles the two must agree exactly (tolerance 0: the shaders evaluate the
//! same integer formulas). In f32 profiles they must agree within [`F32_TOLERANCE`], the figure
//! measured and explained in docs/gpu.md.

use crate::arith::Slot;
use crate::backend::wgpu::arith::GpuArith;
use crate::backend::wgpu::{AdapterReport, Fault, WgpuExecutor, f64_unsupported};
use crate::compare::compare;
use crate::image::HostImage;
use crate::precision::{Arithmetic, Format, Profile};
use crate::vm::instr::Program;
use crate::vm::machine::{Machine, instr_name};
use crate::vm::run::{AnyMachine, gpu_machine_with};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::hash::{Hash, Hasher};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Largest per-component difference (in value units, i.e. 1.0 = full scale) the f32 path may
/// show between CPU and GPU. Measured on lavapipe as 0 (see docs/gpu.md); the allowance covers
/// GPUs that flush f32 subnormals to zero or round a last bit differently, and is 1/16 of an
/// 8-bit LSB.
pub const F32_TOLERANCE: f64 = 1.0 / (16.0 * 255.0);

/// Options of a cross-check.
#[derive(Clone, Debug, Default)]
pub struct CrossOptions {
    /// Replaces the profile's tolerance (0 for fixed point, [`F32_TOLERANCE`] for f32).
    pub tolerance: Option<f64>,
    /// A deliberate wrong value in the GPU run, to test the comparator.
    pub fault: Option<Fault>,
}

/// The outcome of one cross-check, for `fixedpipe crosscheck [--json]`.
#[derive(Clone, Debug, Serialize)]
pub struct CrossReport {
    pub profile: String,
    /// "integer" or "f32".
    pub arithmetic: &'static str,
    /// The GPU adapter, in words: "name (type, backend, driver)".
    pub adapter: String,
    /// The same, field by field: name, backend ("vulkan", "gl", …), device type, driver, and
    /// what chose the backend.
    pub gpu: AdapterReport,
    /// True when the adapter is a CPU (llvmpipe through Vulkan or GL): its timings are a CPU's.
    pub software_adapter: bool,
    pub instructions: usize,
    /// Largest allowed per-component difference, in value units and in 8-bit LSBs.
    pub tolerance: f64,
    pub tolerance_lsb: f64,
    /// Every image within tolerance, the same images on both sides, and no run error on
    /// either side (or the same error on both).
    pub agree: bool,
    /// Per image, sorted by name.
    pub images: Vec<ImageCheck>,
    /// Histogram counts and minmax extremes equal (they feed later instructions).
    pub histogram_equal: bool,
    pub minmax_equal: bool,
    pub cpu_error: Option<String>,
    pub gpu_error: Option<String>,
    /// The first instruction after which the two machines disagree, when they do.
    pub divergence: Option<Divergence>,
    pub cpu_seconds: f64,
    pub gpu_seconds: f64,
}

/// How one image compares.
#[derive(Clone, Debug, Serialize)]
pub struct ImageCheck {
    pub image: String,
    /// "both", "cpu only" or "gpu only".
    pub present: &'static str,
    pub width: u32,
    pub height: u32,
    /// Set when the two copies have different sizes (then nothing else is compared).
    pub size_mismatch: Option<String>,
    /// Largest difference in 8-bit LSBs (|a − b|·255), over all four channels.
    pub max_lsb: f64,
    /// Largest difference in LSBs of the image's own format (fixed-point profiles).
    pub max_codes: Option<f64>,
    /// Pixels where some channel differs by more than the tolerance.
    pub differing_pixels: u64,
    pub first_difference: Option<PixelDifference>,
    pub agree: bool,
}

/// The first differing pixel (row-major) with both values.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PixelDifference {
    pub x: u32,
    pub y: u32,
    pub cpu: [f64; 4],
    pub gpu: [f64; 4],
    /// The stored codes, in fixed-point profiles.
    pub cpu_codes: Option<[i64; 4]>,
    pub gpu_codes: Option<[i64; 4]>,
}

/// Where two runs first disagree.
#[derive(Clone, Debug, Serialize)]
pub struct Divergence {
    /// Index of the instruction in the expanded program (0-based).
    pub index: usize,
    /// Its source line.
    pub line: u32,
    pub instruction: &'static str,
    /// The first image (by name) that differs after it.
    pub image: String,
    pub check: ImageCheck,
}

impl ImageCheck {
    fn line(&self) -> String {
        if self.present != "both" {
            return format!(
                "{:<16} {}×{}  {}",
                self.image, self.width, self.height, self.present
            );
        }
        if let Some(m) = &self.size_mismatch {
            return format!("{:<16} size differs: {m}", self.image);
        }
        let codes = self
            .max_codes
            .map_or(String::new(), |c| format!(" ({c} codes)"));
        let mut s = format!(
            "{:<16} {}×{}  max {:.4} LSB{codes}, {} differing pixel{}",
            self.image,
            self.width,
            self.height,
            self.max_lsb,
            self.differing_pixels,
            if self.differing_pixels == 1 { "" } else { "s" }
        );
        if let Some(f) = &self.first_difference {
            s += &format!(
                ", first at ({}, {}): cpu {:?} gpu {:?}",
                f.x, f.y, f.cpu, f.gpu
            );
            if let (Some(c), Some(g)) = (f.cpu_codes, f.gpu_codes) {
                s += &format!(" (codes {c:?} vs {g:?})");
            }
        }
        s
    }
}

impl CrossReport {
    /// The report as text, one image per line, for the terminal.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "crosscheck {} ({} path) on {}: {}\n  {} instructions, tolerance {} per component ({:.4} 8-bit LSB)\n",
            self.profile,
            self.arithmetic,
            self.adapter,
            if self.agree {
                "CPU and GPU agree"
            } else {
                "CPU and GPU DIFFER"
            },
            self.instructions,
            self.tolerance,
            self.tolerance_lsb
        );
        for c in &self.images {
            s += &format!("  {}{}\n", if c.agree { "  " } else { "✗ " }, c.line());
        }
        if !self.histogram_equal {
            s += "  ✗ histograms differ\n";
        }
        if !self.minmax_equal {
            s += "  ✗ minmax results differ\n";
        }
        for (who, e) in [("cpu", &self.cpu_error), ("gpu", &self.gpu_error)] {
            if let Some(e) = e {
                s += &format!("  {who} error: {e}\n");
            }
        }
        if let Some(d) = &self.divergence {
            s += &format!(
                "  first divergence after instruction {} (line {}, {}): {}\n",
                d.index,
                d.line,
                d.instruction,
                d.check.line()
            );
        }
        s += &format!(
            "  time: cpu {:.1} ms, gpu {:.1} ms{}\n",
            self.cpu_seconds * 1e3,
            self.gpu_seconds * 1e3,
            if self.software_adapter {
                format!(
                    " (the adapter is a CPU: software rendering through {})",
                    self.gpu.backend
                )
            } else {
                String::new()
            }
        );
        s
    }
}

/// Runs `program` under `profile` on the CPU and on the GPU and compares the results.
/// Errors only when the check cannot run (no adapter, an f64 profile); run errors of either
/// machine are part of the report.
pub fn crosscheck(profile: &Profile, program: &Program) -> Result<CrossReport, String> {
    crosscheck_with(profile, program, &CrossOptions::default())
}

/// [`crosscheck`] with options.
pub fn crosscheck_with(
    profile: &Profile,
    program: &Program,
    opts: &CrossOptions,
) -> Result<CrossReport, String> {
    if profile.arithmetic() == Arithmetic::F64 {
        return Err(f64_unsupported(profile));
    }
    let tolerance = opts
        .tolerance
        .unwrap_or(if profile.arithmetic() == Arithmetic::Integer {
            0.0
        } else {
            F32_TOLERANCE
        });
    let make_gpu = || -> Result<AnyMachine, String> {
        let mut ex = WgpuExecutor::new().map_err(|e| e.to_string())?;
        ex.fault = opts.fault;
        gpu_machine_with(profile, ex)
    };
    let adapter_probe = WgpuExecutor::new().map_err(|e| e.to_string())?;

    let mut cpu = AnyMachine::new(profile);
    let mut gpu = make_gpu()?;
    cpu.set_write_files(false);
    gpu.set_write_files(false);
    let t = Instant::now();
    let cpu_error = cpu.run(program).err().map(|e| e.to_string());
    let cpu_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let gpu_error = gpu.run(program).err().map(|e| e.to_string());
    let gpu_seconds = t.elapsed().as_secs_f64();

    let images = compare_machines(&cpu, &gpu, tolerance);
    let histogram_equal = cpu.histogram() == gpu.histogram();
    let minmax_equal = minmax_eq(&cpu, &gpu);
    let agree =
        images.iter().all(|c| c.agree) && histogram_equal && minmax_equal && cpu_error == gpu_error;
    let divergence = if agree {
        None
    } else {
        let (c, g) = (AnyMachine::new(profile), make_gpu()?);
        match (c, g) {
            (AnyMachine::Fixed(c), AnyMachine::Fixed(g)) => {
                first_divergence(c, g, program, tolerance)
            }
            (AnyMachine::F32(c), AnyMachine::F32(g)) => first_divergence(c, g, program, tolerance),
            _ => None,
        }
    };
    Ok(CrossReport {
        profile: profile.name.clone(),
        arithmetic: cpu.arithmetic(),
        adapter: adapter_probe.adapter_info(),
        gpu: adapter_probe.adapter_report(),
        software_adapter: adapter_probe.is_software(),
        instructions: program.instrs.len(),
        tolerance,
        tolerance_lsb: tolerance * 255.0,
        agree,
        images,
        histogram_equal,
        minmax_equal,
        cpu_error,
        gpu_error,
        divergence,
        cpu_seconds,
        gpu_seconds,
    })
}

fn minmax_eq(a: &AnyMachine, b: &AnyMachine) -> bool {
    let (x, y) = (a.minmax(), b.minmax());
    // Bit equality, so that NaN = NaN and −0 ≠ +0 would show.
    x.count == y.count
        && x.min
            .iter()
            .zip(&y.min)
            .all(|(p, q)| p.to_bits() == q.to_bits() || p == q)
        && x.max
            .iter()
            .zip(&y.max)
            .all(|(p, q)| p.to_bits() == q.to_bits() || p == q)
}

/// The largest code of the format an image in `slot` is stored in (fixed-point profiles).
fn slot_max(profile: &Profile, slot: Slot) -> Option<f64> {
    let f = match slot {
        Slot::Transfer => profile.transfer,
        Slot::Table => profile.table,
        Slot::Texel => profile.texel,
        Slot::Fb => profile.fb,
    };
    match f {
        Format::Unorm(n) if profile.arithmetic() == Arithmetic::Integer => {
            Some(((1u64 << n) - 1) as f64)
        }
        _ => None,
    }
}

/// Compares one image; `max` is its format's largest code in fixed-point profiles.
pub fn compare_image(
    name: &str,
    cpu: &HostImage,
    gpu: &HostImage,
    max: Option<f64>,
    tolerance: f64,
) -> ImageCheck {
    let mut check = ImageCheck {
        image: name.to_string(),
        present: "both",
        width: cpu.width,
        height: cpu.height,
        size_mismatch: None,
        max_lsb: 0.0,
        max_codes: None,
        differing_pixels: 0,
        first_difference: None,
        agree: false,
    };
    let c = match compare(gpu, cpu, tolerance) {
        Ok(c) => c,
        Err(e) => {
            check.size_mismatch = Some(format!(
                "cpu {}×{}, gpu {}×{} ({e})",
                cpu.width, cpu.height, gpu.width, gpu.height
            ));
            return check;
        }
    };
    let codes = |p: [f64; 4]| max.map(|m| p.map(|v| (v * m).round() as i64));
    check.max_lsb = c.max_lsb;
    // Values are codes / M, so the difference in codes is a whole number.
    check.max_codes = max.map(|m| (c.max_lsb / 255.0 * m).round());
    check.differing_pixels = c.differing_pixels;
    check.first_difference = c.first_difference.map(|f| PixelDifference {
        x: f.x,
        y: f.y,
        cpu: f.b,
        gpu: f.a,
        cpu_codes: codes(f.b),
        gpu_codes: codes(f.a),
    });
    check.agree = c.differing_pixels == 0;
    check
}

/// Compares every image either machine holds (all four channels), sorted by name.
pub fn compare_machines(cpu: &AnyMachine, gpu: &AnyMachine, tolerance: f64) -> Vec<ImageCheck> {
    let slots = |m: &AnyMachine| -> HashMap<String, Slot> {
        match m {
            AnyMachine::Fixed(m) => m.images.iter().map(|(k, v)| (k.clone(), v.slot)).collect(),
            AnyMachine::F32(m) => m.images.iter().map(|(k, v)| (k.clone(), v.slot)).collect(),
            AnyMachine::F64(m) => m.images.iter().map(|(k, v)| (k.clone(), v.slot)).collect(),
        }
    };
    let (cs, gs) = (slots(cpu), slots(gpu));
    let names: BTreeSet<&String> = cs.keys().chain(gs.keys()).collect();
    names
        .into_iter()
        .map(|name| match (cpu.host_image(name), gpu.host_image(name)) {
            (Some(c), Some(g)) => {
                compare_image(name, &c, &g, slot_max(cpu.profile(), cs[name]), tolerance)
            }
            (c, g) => {
                let one = c.as_ref().or(g.as_ref()).unwrap();
                ImageCheck {
                    image: name.clone(),
                    present: if c.is_some() { "cpu only" } else { "gpu only" },
                    width: one.width,
                    height: one.height,
                    size_mismatch: None,
                    max_lsb: f64::INFINITY,
                    max_codes: None,
                    differing_pixels: one.data.len() as u64,
                    first_difference: None,
                    agree: false,
                }
            }
        })
        .collect()
}

/// What one machine reports after an instruction: the images that changed, as host values.
struct Step {
    index: usize,
    changed: Vec<(String, HostImage, Slot)>,
}

/// Installs an `on_step` hook that sends the images each instruction changed (found by hashing
/// their stored values) until `stop` is set.
fn install_reporter<Ar: GpuArith>(
    m: &mut Machine<Ar>,
    tx: std::sync::mpsc::SyncSender<Step>,
    stop: Arc<AtomicBool>,
) {
    let mut hashes: HashMap<String, u64> = HashMap::new();
    m.on_step = Some(Box::new(move |index, m: &Machine<Ar>| {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let mut changed = Vec::new();
        for (name, img) in &m.images {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            (img.width, img.height, img.slot as u8).hash(&mut h);
            bytemuck::cast_slice::<[Ar::S; 4], u8>(&img.data).hash(&mut h);
            let h = h.finish();
            if hashes.insert(name.clone(), h) != Some(h) {
                changed.push((name.clone(), img.to_host(&m.ar), img.slot));
            }
        }
        let _ = tx.send(Step { index, changed });
    }));
}

/// Runs both machines in lock step (each in its own thread, reporting after every instruction)
/// and returns the first instruction after which some image differs beyond `tolerance`.
fn first_divergence<Ar: GpuArith>(
    mut cpu: Machine<Ar>,
    mut gpu: Machine<Ar>,
    program: &Program,
    tolerance: f64,
) -> Option<Divergence> {
    cpu.write_files = false;
    gpu.write_files = false;
    let profile = cpu.profile.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx_c, rx_c) = std::sync::mpsc::sync_channel::<Step>(0);
    let (tx_g, rx_g) = std::sync::mpsc::sync_channel::<Step>(0);
    install_reporter(&mut cpu, tx_c, stop.clone());
    install_reporter(&mut gpu, tx_g, stop.clone());
    std::thread::scope(|s| {
        s.spawn(move || {
            let _ = cpu.run(program);
        });
        s.spawn(move || {
            let _ = gpu.run(program);
        });
        let mut cpu_imgs: BTreeMap<String, (HostImage, Slot)> = BTreeMap::new();
        let mut gpu_imgs: BTreeMap<String, (HostImage, Slot)> = BTreeMap::new();
        let mut found = None;
        while let (Ok(a), Ok(b)) = (rx_c.recv(), rx_g.recv()) {
            debug_assert_eq!(a.index, b.index);
            let mut names: BTreeSet<String> = BTreeSet::new();
            for (name, img, slot) in a.changed {
                names.insert(name.clone());
                cpu_imgs.insert(name, (img, slot));
            }
            for (name, img, slot) in b.changed {
                names.insert(name.clone());
                gpu_imgs.insert(name, (img, slot));
            }
            for name in names {
                let check = match (cpu_imgs.get(&name), gpu_imgs.get(&name)) {
                    (Some((c, slot)), Some((g, _))) => {
                        compare_image(&name, c, g, slot_max(&profile, *slot), tolerance)
                    }
                    (c, _) => ImageCheck {
                        image: name.clone(),
                        present: if c.is_some() { "cpu only" } else { "gpu only" },
                        width: 0,
                        height: 0,
                        size_mismatch: None,
                        max_lsb: f64::INFINITY,
                        max_codes: None,
                        differing_pixels: 0,
                        first_difference: None,
                        agree: false,
                    },
                };
                if !check.agree {
                    let li = &program.instrs[a.index];
                    found = Some(Divergence {
                        index: a.index,
                        line: li.span.line,
                        instruction: instr_name(&li.instr),
                        image: name,
                        check,
                    });
                    break;
                }
            }
            if found.is_some() {
                break;
            }
        }
        // Let both machines finish without reporting; draining unblocks a pending send.
        stop.store(true, Ordering::Relaxed);
        for _ in rx_c.iter() {}
        for _ in rx_g.iter() {}
        found
    })
}
