//! Compiling a program for a [`Scene`]: the scene's fields as the params the shipped programs
//! declare (`size`, `waves`, `ior`, …).

use super::{CompileOptions, Diagnostics, ParamValue, compile, params_of, read_source};
use crate::precision::Limits;
use crate::scene::Scene;
use crate::vm::instr::Program;
use std::path::Path;

/// The params a scene binds (names the shipped programs declare).
pub fn scene_params(s: &Scene) -> Vec<(String, ParamValue)> {
    let n = |v: f64| ParamValue::Num(v);
    let waves = s
        .water
        .waves
        .iter()
        .map(|w| {
            ParamValue::List(vec![
                n(w.amplitude),
                n(w.m as f64),
                n(w.n as f64),
                n(w.phase),
            ])
        })
        .collect();
    vec![
        ("size".into(), n(s.grid.size as f64)),
        ("extent".into(), n(s.grid.extent)),
        ("depth".into(), n(s.water.depth)),
        ("ior".into(), n(s.water.ior)),
        ("ior_r".into(), n(s.water.ior_r)),
        ("ior_g".into(), n(s.water.ior_g)),
        ("ior_b".into(), n(s.water.ior_b)),
        ("waves".into(), ParamValue::List(waves)),
        ("elevation".into(), n(s.light.elevation)),
        ("azimuth".into(), n(s.light.azimuth)),
        ("intensity".into(), n(s.light.intensity)),
        (
            "fresnel".into(),
            n(if s.effects.fresnel { 1.0 } else { 0.0 }),
        ),
        ("extinction".into(), n(s.effects.extinction)),
        ("diffusion".into(), n(s.effects.diffusion)),
        (
            "dispersion".into(),
            n(if s.effects.dispersion { 1.0 } else { 0.0 }),
        ),
        ("t".into(), n(s.time.t)),
    ]
}

/// Compiles the program at `path` for a scene, as `run --scene` does: the scene's params that the
/// program declares, then `extra` overrides, which win (a scene param they name is not bound).
/// For library users, tests and benches that run a program on a [`Scene`].
pub fn compile_for_scene(
    path: &Path,
    scene: &Scene,
    limits: Limits,
    extra: &[(&str, f64)],
) -> Result<Program, Diagnostics> {
    let mut opts = CompileOptions {
        overrides: Vec::new(),
        limits,
        ..Default::default()
    };
    let source = read_source(path, &opts)?;
    let declared = params_of(&source, path, &opts)?;
    opts.overrides = scene_params(scene)
        .into_iter()
        .filter(|(n, _)| declared.iter().any(|(d, _)| d == n) && !extra.iter().any(|(e, _)| e == n))
        .chain(
            extra
                .iter()
                .map(|(n, v)| (n.to_string(), ParamValue::Num(*v))),
        )
        .collect();
    compile(&source, path, &opts)
}
