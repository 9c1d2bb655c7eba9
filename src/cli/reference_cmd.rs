//! `fixedpipe reference`: the f64 photon-tracing reference of a scene, written as an image.

use super::*;

pub(super) fn reference_cmd(
    scene: Option<&Path>,
    out: &Path,
    photons: usize,
    range: f64,
    json: bool,
) -> Result<(), Failure> {
    ImageFormat::of_still(out).map_err(|why| Failure::usage(format!("error: --out: {why}")))?;
    let s = match scene {
        Some(p) => Scene::load(p).map_err(|e| Failure::usage(format!("error: {e}")))?,
        None => Scene::default_pool(),
    };
    if photons == 0 || photons > 64 {
        return Err(Failure::usage(format!(
            "error: --photons must be in 1..=64, got {photons}"
        )));
    }
    if !(range > 0.0 && range.is_finite()) {
        return Err(Failure::usage(format!(
            "error: --range must be positive, got {range}"
        )));
    }
    let start = std::time::Instant::now();
    // One field per colour channel, each traced with its own index of refraction (the three are
    // one field without dispersion, traced once).
    let fields = crate::reference::reference_rgb(&s, photons)
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let seconds = start.elapsed().as_secs_f64();
    let n = fields[0].n as u32;
    let is_exr = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    let scale = if is_exr { 1.0 } else { range };
    let mut img = HostImage::new(n, n);
    for (k, p) in img.data.iter_mut().enumerate() {
        let [r, g, b] = [0, 1, 2].map(|c| fields[c].data[k] / scale);
        *p = [r, g, b, 1.0];
    }
    img.save(out, 16)
        .map_err(|e| Failure::runtime(format!("error: {e}")))?;
    let means = fields.each_ref().map(|f| f.mean());
    let maxes = fields.each_ref().map(|f| f.max());
    let dispersed = s.effects.dispersion
        && (means[0] != means[2] || maxes[0] != maxes[2] || means[0] != means[1]);
    if json {
        let v = json!({"ok": true, "path": out, "width": n, "height": n, "encoding": {"scale": scale, "bias": 0.0},
                       "mean": means[1], "max": maxes.iter().cloned().fold(0.0, f64::max),
                       "channels": {"mean": means, "max": maxes}, "seconds": seconds});
        println!("{}", serde_json::to_string_pretty(&v).unwrap());
    } else if dispersed {
        println!(
            "wrote {} ({n}×{n}; E = {scale}·stored, one ior per channel); mean E R {:.6} G {:.6} B {:.6}, max E R {:.4} G {:.4} B {:.4}, {seconds:.2} s",
            out.display(),
            means[0],
            means[1],
            means[2],
            maxes[0],
            maxes[1],
            maxes[2]
        );
    } else {
        println!(
            "wrote {} ({n}×{n}; E = {scale}·stored); mean E {:.6}, max E {:.4}, {seconds:.2} s",
            out.display(),
            means[0],
            maxes[0]
        );
    }
    Ok(())
}
