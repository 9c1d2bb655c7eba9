//! The WGSL sources, how they are put together, and their validation with naga.
//!
//! Each stage shader (`scale_bias.wgsl`, `convolution.wgsl`, …, named after the `src/ops/*.rs`
//! module it mirrors) is written once against the `ar_*` functions and the `S`/`K`/`W`/`A`/`Wt`
//! aliases, as each CPU stage is written once against [`crate::arith::Arith`]. A module is the
//! concatenation
//!
//! ```text
//! wide.wgsl + (fixed.wgsl | float.wgsl) + libraries (pixel_texture, blend) + stage file
//! ```
//!
//! so every stage exists twice, once per arithmetic. naga parses and validates every module in a
//! unit test (no GPU needed), and reflects the bindings each entry point uses so that the bind
//! group layouts are derived from the shaders rather than written twice.

use std::collections::BTreeMap;

/// Which arithmetic a module is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ArithKind {
    /// `crate::arith::Fixed`: integer formulas, bit-exact with the CPU.
    Fixed,
    /// `crate::arith::Float<f32>`.
    Float,
}

impl ArithKind {
    pub const ALL: [ArithKind; 2] = [ArithKind::Fixed, ArithKind::Float];
    pub fn name(self) -> &'static str {
        match self {
            ArithKind::Fixed => "fixed",
            ArithKind::Float => "float",
        }
    }
}

pub const WIDE: &str = include_str!("wide.wgsl");
pub const FIXED: &str = include_str!("fixed.wgsl");
pub const FLOAT: &str = include_str!("float.wgsl");
pub const PIXEL_TEXTURE: &str = include_str!("pixel_texture.wgsl");
pub const BLEND: &str = include_str!("blend.wgsl");

/// One stage shader file and the entry points it defines.
#[derive(Clone, Copy, Debug)]
pub struct StageShader {
    /// The file name without `.wgsl`, the same as the CPU module it mirrors.
    pub name: &'static str,
    pub source: &'static str,
    /// Function-only files prepended before the stage (and after the arithmetic).
    pub libraries: &'static [(&'static str, &'static str)],
    pub entry_points: &'static [&'static str],
    /// The arithmetics it is built for.
    pub kinds: &'static [ArithKind],
}

const BOTH: &[ArithKind] = &ArithKind::ALL;

/// Every stage shader, in pipeline order.
pub const STAGES: &[StageShader] = &[
    StageShader {
        name: "scale_bias",
        source: include_str!("scale_bias.wgsl"),
        libraries: &[],
        entry_points: &["scale_bias"],
        kinds: BOTH,
    },
    StageShader {
        name: "color_table",
        source: include_str!("color_table.wgsl"),
        libraries: &[],
        entry_points: &["color_table"],
        kinds: BOTH,
    },
    StageShader {
        name: "convolution",
        source: include_str!("convolution.wgsl"),
        libraries: &[],
        entry_points: &["convolution_full", "separable_rows", "separable_columns"],
        kinds: BOTH,
    },
    StageShader {
        name: "color_matrix",
        source: include_str!("color_matrix.wgsl"),
        libraries: &[],
        entry_points: &["color_matrix"],
        kinds: BOTH,
    },
    StageShader {
        name: "histogram",
        source: include_str!("histogram.wgsl"),
        libraries: &[],
        entry_points: &["histogram_minmax", "final_clamp"],
        kinds: BOTH,
    },
    StageShader {
        name: "rasterize",
        source: include_str!("rasterize.wgsl"),
        libraries: &[("pixel_texture", PIXEL_TEXTURE), ("blend", BLEND)],
        entry_points: &["rasterize"],
        kinds: BOTH,
    },
    StageShader {
        name: "accum",
        source: include_str!("accum.wgsl"),
        libraries: &[],
        entry_points: &["accum"],
        kinds: BOTH,
    },
    // Not a stage: the wide-integer self-test (selftest.rs).
    StageShader {
        name: "selftest",
        source: include_str!("selftest.wgsl"),
        libraries: &[],
        entry_points: &["wide_selftest"],
        kinds: &[ArithKind::Fixed],
    },
];

/// The stage shader that defines `entry`.
pub fn stage_of(entry: &str) -> Option<&'static StageShader> {
    STAGES.iter().find(|s| s.entry_points.contains(&entry))
}

/// The full WGSL text of a stage for an arithmetic.
pub fn compose(kind: ArithKind, stage: &StageShader) -> String {
    let arith = match kind {
        ArithKind::Fixed => FIXED,
        ArithKind::Float => FLOAT,
    };
    let mut s = String::new();
    let mut part = |name: &str, text: &str| {
        s.push_str(&format!("// ==== {name}.wgsl ====\n"));
        s.push_str(text);
        s.push('\n');
    };
    part("wide", WIDE);
    part(kind.name(), arith);
    for (name, text) in stage.libraries {
        part(name, text);
    }
    part(stage.name, stage.source);
    s
}

/// How a binding is declared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    Uniform,
    Storage { read_only: bool },
}

/// A validated module: the bindings each entry point uses, by binding number.
#[derive(Clone, Debug)]
pub struct Reflection {
    pub entry_bindings: BTreeMap<String, Vec<(u32, BindingKind)>>,
}

/// Parses and validates a module with naga and lists the bindings each entry point uses.
/// Errors carry naga's report with the offending line.
pub fn reflect(label: &str, source: &str) -> Result<Reflection, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{label}: WGSL parse error:\n{}", e.emit_to_string(source)))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| {
        format!(
            "{label}: WGSL validation error:\n{}",
            e.emit_to_string(source)
        )
    })?;
    let mut seen = BTreeMap::new();
    for (_, var) in module.global_variables.iter() {
        if let Some(b) = &var.binding
            && let Some(other) = seen.insert(b.binding, var.name.clone())
        {
            return Err(format!(
                "{label}: binding {} is declared twice ({other:?} and {:?})",
                b.binding, var.name
            ));
        }
    }
    let mut entry_bindings = BTreeMap::new();
    for (index, ep) in module.entry_points.iter().enumerate() {
        let uses = info.get_entry_point(index);
        let mut bindings = Vec::new();
        for (handle, var) in module.global_variables.iter() {
            let Some(binding) = &var.binding else {
                continue;
            };
            if uses[handle].is_empty() {
                continue;
            }
            if binding.group != 0 {
                return Err(format!(
                    "{label}: binding {} is in group {}; all bindings are in group 0",
                    binding.binding, binding.group
                ));
            }
            let kind = match var.space {
                naga::AddressSpace::Uniform => BindingKind::Uniform,
                naga::AddressSpace::Storage { access } => BindingKind::Storage {
                    read_only: !access.contains(naga::StorageAccess::STORE),
                },
                other => {
                    return Err(format!(
                        "{label}: binding {} has unsupported address space {other:?}",
                        binding.binding
                    ));
                }
            };
            bindings.push((binding.binding, kind));
        }
        bindings.sort_by_key(|b| b.0);
        entry_bindings.insert(ep.name.clone(), bindings);
    }
    Ok(Reflection { entry_bindings })
}

/// Validates every stage in both arithmetics; the error names the module and the line.
pub fn validate_all() -> Result<(), String> {
    let mut errors = Vec::new();
    for kind in ArithKind::ALL {
        for stage in STAGES.iter().filter(|s| s.kinds.contains(&kind)) {
            let label = format!("{}/{}", kind.name(), stage.name);
            match reflect(&label, &compose(kind, stage)) {
                Ok(r) => {
                    for ep in stage.entry_points {
                        if !r.entry_bindings.contains_key(*ep) {
                            errors.push(format!("{label}: no entry point `{ep}`"));
                        }
                    }
                }
                Err(e) => errors.push(e),
            }
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors.join("\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shader_parses_and_validates_in_both_arithmetics() {
        if let Err(e) = validate_all() {
            panic!("{e}");
        }
    }
}
