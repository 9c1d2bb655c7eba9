//! `fixedpipe compare`: two images decoded to physical values, thresholds, the picture.

use super::*;

/// The heat map's full scale when `--heat-scale` is not given: 16 LSB (yellow), so one LSB is a
/// sixteenth of the way to red's full brightness and the common gl8 errors stay distinct.
pub(super) const DEFAULT_HEAT_SCALE_LSB: f64 = 16.0;

pub(super) struct CompareArgs<'a> {
    pub(super) a: &'a Path,
    pub(super) b: &'a Path,
    pub(super) max_lsb: Option<f64>,
    pub(super) rms: Option<f64>,
    pub(super) channels: &'a str,
    pub(super) encoding_a: Option<&'a str>,
    pub(super) encoding_b: Option<&'a str>,
    pub(super) picture: Option<&'a Path>,
    pub(super) heat_scale: Option<f64>,
    pub(super) gain: f64,
    pub(super) json: bool,
}

/// `SCALE[,BIAS]` of `--encoding-a/-b`.
pub(super) fn parse_encoding(flag: &str, text: &str) -> Result<(f64, f64), Failure> {
    let bad = || {
        Failure::usage(format!(
            "error: {flag} {}: expected SCALE or SCALE,BIAS with SCALE > 0 (e.g. 63.75 or 2,-1)",
            lang::quote(text)
        ))
    };
    let mut parts = text.split(',').map(|p| p.trim().parse::<f64>());
    let scale = parts.next().and_then(Result::ok).ok_or_else(bad)?;
    let bias = match parts.next() {
        Some(b) => b.map_err(|_| bad())?,
        None => 0.0,
    };
    if parts.next().is_some() || !(scale.is_finite() && scale > 0.0) || !bias.is_finite() {
        return Err(bad());
    }
    Ok((scale, bias))
}

/// Loads an image for `compare`: its values (an EXR's unclamped), one still image only, within
/// the default size limits.
pub(super) fn load_for_compare(p: &Path) -> Result<HostImage, Failure> {
    let e = |e: crate::image::ImageIoError| Failure::usage(format!("error: {e}"));
    let frames = HostImage::frame_count(p).map_err(e)?;
    if frames > 1 {
        return Err(Failure::usage(format!(
            "error: {} has {frames} frames; compare compares still images (`run --frames N -o x.png` writes one PNG a frame)",
            p.display()
        )));
    }
    let l = crate::precision::Limits::DEFAULT;
    HostImage::load_values_within(p, l.max_side, l.max_pixels).map_err(e)
}

pub(super) fn compare_cmd(c: &CompareArgs) -> Result<(), Failure> {
    let (a, b, picture) = (c.a, c.b, c.picture);
    let (heat_scale, gain, json) = (c.heat_scale, c.gain, c.json);
    if let Some(s) = heat_scale
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Failure::usage(format!(
            "error: --heat-scale must be a positive number of LSBs, not {s}"
        )));
    }
    if !(gain.is_finite() && gain > 0.0) {
        return Err(Failure::usage(format!(
            "error: --gain must be a positive number, not {gain}"
        )));
    }
    for (flag, v) in [("--max-lsb", c.max_lsb), ("--rms", c.rms)] {
        if let Some(v) = v
            && !(v >= 0.0)
        {
            return Err(Failure::usage(format!(
                "error: {flag} must be a number of LSBs ≥ 0, not {v}"
            )));
        }
    }
    let mask = compare::parse_channels(c.channels)
        .map_err(|e| Failure::usage(format!("error: --channels {e}")))?;
    let enc_a = c
        .encoding_a
        .map(|t| parse_encoding("--encoding-a", t))
        .transpose()?;
    let enc_b = c
        .encoding_b
        .map(|t| parse_encoding("--encoding-b", t))
        .transpose()?;
    if let Some(p) = picture {
        ImageFormat::of_still(p)
            .map_err(|why| Failure::usage(format!("error: --picture: {why}")))?;
    }
    // Both images and the picture (three panels and the colour bar, f64 RGBA) within the
    // memory budget, from the headers, before anything is decoded.
    let pixels = |p: &Path| {
        HostImage::dimensions(p)
            .map(|(w, h)| w as u64 * h as u64)
            .map_err(|e| Failure::usage(format!("error: {e}")))
    };
    let (na, nb) = (pixels(a)?, pixels(b)?);
    let picture_pixels = if picture.is_some() { 4 * na.max(nb) } else { 0 };
    crate::precision::Limits::DEFAULT
        .reserve(
            "compare",
            0,
            (na + nb + picture_pixels).saturating_mul(32 + 8),
        )
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let (mut ia, mut ib) = (load_for_compare(a)?, load_for_compare(b)?);
    // Values in units of the coarser encoding: its 8-bit code is the LSB.
    let unit = enc_a.map_or(1.0, |e| e.0).max(enc_b.map_or(1.0, |e| e.0));
    for (img, enc) in [(&mut ia, enc_a), (&mut ib, enc_b)] {
        let (s, o) = enc.unwrap_or((1.0, 0.0));
        compare::decode_rgb(img, s, o, unit);
    }
    let cmp = compare::compare_mask(&ia, &ib, 0.0, mask)
        .map_err(|e| Failure::usage(format!("error: {e}")))?;
    let ssim = compare::ssim(&ia, &ib).ok();
    let mut wrote = None;
    if let Some(p) = picture {
        // A fixed scale unless asked otherwise: one picture's colours mean what another's do
        // (scaled to its own maximum, a 1-LSB difference would look like a 73-LSB one).
        let full = heat_scale.unwrap_or(DEFAULT_HEAT_SCALE_LSB);
        let pic = compare::picture(&ia, &ib, full, gain).unwrap();
        pic.save(p, 8)
            .map_err(|e| Failure::runtime(format!("error: {e}")))?;
        wrote = Some((p, full));
    }
    // The thresholds: by default, any difference in the compared channels fails.
    let max_allowed = c
        .max_lsb
        .unwrap_or(if c.rms.is_some() { f64::INFINITY } else { 0.0 });
    // The LSB figures carry the f64 rounding of (a − b)·255 (3 codes read 3.0000000000000036).
    const SLACK: f64 = 1e-9;
    let mut failed = Vec::new();
    if !(cmp.max_lsb <= max_allowed + SLACK) {
        failed.push(format!("max {:.6} LSB > {max_allowed}", cmp.max_lsb));
    }
    if let Some(r) = c.rms
        && !(cmp.rms_lsb <= r + SLACK)
    {
        failed.push(format!("RMS {:.6} LSB > {r}", cmp.rms_lsb));
    }
    if json {
        let mut v = serde_json::to_value(&cmp).unwrap();
        v["ssim"] = json!(ssim);
        v["lsb"] = json!(unit / 255.0);
        v["pass"] = json!(failed.is_empty());
        v["picture"] = json!(wrote.map(|(p, _)| p));
        v["heat_scale_lsb"] = json!(wrote.map(|(_, full)| full));
        println!("{}", serde_json::to_string_pretty(&v).unwrap());
    } else {
        println!(
            "{}×{} ({}): max {:.3} LSB, RMS {:.4} LSB, PSNR {:.2} dB, SSIM {}, {} differing pixels",
            cmp.width,
            cmp.height,
            cmp.channels,
            cmp.max_lsb,
            cmp.rms_lsb,
            cmp.psnr_db,
            ssim.map_or("n/a".into(), |s| format!("{s:.5}")),
            cmp.differing_pixels
        );
        let names = ["R", "G", "B", "A"];
        let per: Vec<String> = (0..4)
            .map(|k| {
                format!(
                    "{} max {:.3} RMS {:.4}",
                    names[k], cmp.per_channel[k].max_lsb, cmp.per_channel[k].rms_lsb
                )
            })
            .collect();
        println!("per channel: {}", per.join(" · "));
        if unit != 1.0 {
            println!(
                "1 LSB = {} in value (one 8-bit code at scale {unit})",
                unit / 255.0
            );
        }
        if let Some(f) = &cmp.first_difference {
            println!(
                "first difference at ({}, {}): {:?} vs {:?}",
                f.x, f.y, f.a, f.b
            );
        }
        if let Some((p, full)) = wrote {
            println!(
                "wrote {} (A | B | heat map: black 0 to yellow at {full} LSB and above, colour bar below it)",
                p.display()
            );
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        let mut f = Failure::runtime(format!(
            "compare: {} and {} differ: {}",
            a.display(),
            b.display(),
            failed.join(", ")
        ));
        f.json_done = json; // the report above says `"pass": false`
        Err(f)
    }
}
