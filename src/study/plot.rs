//! The figures, drawn with plotters into an RGB buffer and written by the `image` crate.

use super::{Attribution, Row, file_safe};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");
const FAMILY: &str = "fixedpipe-sans";

fn font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn save(buf: Vec<u8>, w: u32, h: u32, path: &Path) -> Result<PathBuf, String> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or("plot buffer size")?;
    img.save(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path.to_path_buf())
}

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plotting: {e:?}")
}

/// RMS errors below this (LSB) are f64 rounding, plotted as exact.
const EXACT: f64 = 1e-6;

fn tick(v: f64) -> String {
    if v >= 0.01 {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// RMS error (log) against time (linear), one figure per output size; the Pareto front joined in
/// red. Rows with no error sit on the bottom edge, labelled "(exact)".
pub fn error_vs_time(rows: &[Row], dir: &Path) -> Result<Vec<PathBuf>, String> {
    font();
    let mut sizes: Vec<(u32, u32)> = rows.iter().map(|r| (r.width, r.height)).collect();
    sizes.dedup();
    sizes.sort();
    sizes.dedup();
    let mut out = Vec::new();
    for (w, h) in sizes {
        let rs: Vec<&Row> = rows
            .iter()
            .filter(|r| (r.width, r.height) == (w, h) && r.median_ms.is_finite())
            .collect();
        if rs.is_empty() {
            continue;
        }
        // Below a millionth of an LSB a difference is f64 rounding: drawn as exact.
        let pos: Vec<f64> = rs
            .iter()
            .map(|r| r.rms_lsb)
            .filter(|&e| e > EXACT)
            .collect();
        let ylo = pos.iter().cloned().fold(f64::INFINITY, f64::min);
        let yhi = pos.iter().cloned().fold(0.0, f64::max);
        let (ylo, yhi) = if pos.is_empty() {
            (1e-3, 1.0)
        } else {
            (ylo / 4.0, yhi * 2.0)
        };
        // Headroom above the highest point for the legend (upper right): its lines (the
        // front and one per variant) take `need` pixels of the ~480-pixel plot, which on
        // the log axis is this many more decades above the data's — so no point or label
        // lies under it.
        let lines = 1 + {
            let mut v: Vec<&str> = rs.iter().map(|r| r.variant.as_str()).collect();
            v.sort();
            v.dedup();
            v.len()
        };
        let need = (22 * lines + 30) as f64 / 480.0;
        let yhi = yhi * (yhi / ylo).powf(need.min(0.8) / (1.0 - need.min(0.8)));
        let tlo = rs.iter().map(|r| r.median_ms).fold(f64::INFINITY, f64::min);
        let thi = rs.iter().map(|r| r.median_ms).fold(0.0, f64::max);
        let _ = tlo;
        let thi = thi * 1.2;
        let y_of = |e: f64| if e > EXACT { e } else { ylo };
        let (pw, ph) = (900u32, 600u32);
        let mut buf = vec![0u8; (pw * ph * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
            root.fill(&WHITE).map_err(err)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!("RMS error vs time per frame ({w}x{h})"),
                    (FAMILY, 22),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..thi, (ylo..yhi).log_scale())
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("median time per frame (ms)")
                .y_desc("RMS error vs ideal (8-bit LSB)")
                .y_label_formatter(&|v| tick(*v))
                .label_style((FAMILY, 14))
                .axis_desc_style((FAMILY, 16))
                .draw()
                .map_err(err)?;
            let mut front: Vec<(f64, f64)> = rs
                .iter()
                .filter(|r| r.pareto)
                .map(|r| (r.median_ms, y_of(r.rms_lsb)))
                .collect();
            front.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(front.clone(), RED.stroke_width(2)))
                .map_err(err)?
                .label("Pareto front")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
            let mut variants: Vec<&str> = rs.iter().map(|r| r.variant.as_str()).collect();
            variants.dedup();
            let mut seen = Vec::new();
            for v in variants {
                if !seen.contains(&v) {
                    seen.push(v);
                }
            }
            for (vi, v) in seen.iter().enumerate() {
                let c = PALETTE[vi % PALETTE.len()];
                let pts: Vec<&&Row> = rs.iter().filter(|r| r.variant == *v).collect();
                chart
                    .draw_series(
                        pts.iter()
                            .map(|r| Circle::new((r.median_ms, y_of(r.rms_lsb)), 5, c.filled())),
                    )
                    .map_err(err)?
                    .label(v.to_string())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
                chart
                    .draw_series(pts.iter().map(|r| {
                        let name = if r.rms_lsb > EXACT {
                            r.profile.clone()
                        } else {
                            format!("{} (exact)", r.profile)
                        };
                        Text::new(
                            name,
                            (r.median_ms * 1.03, y_of(r.rms_lsb) * 1.08),
                            (FAMILY, 13).into_font().color(&BLACK),
                        )
                    }))
                    .map_err(err)?;
            }
            chart
                .draw_series(
                    front
                        .iter()
                        .map(|&p| Circle::new(p, 8, RED.stroke_width(2))),
                )
                .map_err(err)?;
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FAMILY, 14))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(err)?;
            root.present().map_err(err)?;
        }
        out.push(save(
            buf,
            pw,
            ph,
            &dir.join(format!("error_vs_time_{w}x{h}.png")),
        )?);
    }
    Ok(out)
}

/// Horizontal bars: each unit's error alone (filled) and the cumulative error up to it
/// (outlined).
pub fn attribution(a: &Attribution, dir: &Path) -> Result<PathBuf, String> {
    font();
    let n = a.units.len().max(1);
    let (pw, ph) = (900u32, (140 + 46 * n as u32).max(300));
    let xmax = a
        .units
        .iter()
        .map(|u| u.alone_rms_lsb.max(u.cumulative_rms_lsb))
        .fold(a.actual_rms_lsb, f64::max)
        .max(1e-9)
        * 2.0; // room on the right for the legend
    let mut buf = vec![0u8; (pw * ph * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let names: Vec<String> = a.units.iter().map(|u| u.unit.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Where {} loses precision ({}x{}, by {})",
                    a.profile,
                    a.width,
                    a.height,
                    a.grouping.describe()
                ),
                (FAMILY, 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(230)
            .build_cartesian_2d(0.0..xmax, -0.5..(n as f64 - 0.5))
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(n)
            .y_label_formatter(&|y| {
                let k = y.round();
                if (y - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                    let s = &names[names.len() - 1 - k as usize];
                    if s.chars().count() > 30 {
                        format!("{}…", s.chars().take(29).collect::<String>())
                    } else {
                        s.clone()
                    }
                } else {
                    String::new()
                }
            })
            .x_desc("RMS error of the output vs ideal (8-bit LSB)")
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .draw()
            .map_err(err)?;
        let row = |k: usize| (n - 1 - k) as f64;
        chart
            .draw_series(a.units.iter().enumerate().map(|(k, u)| {
                Rectangle::new(
                    [(0.0, row(k) - 0.35), (u.alone_rms_lsb, row(k) + 0.05)],
                    PALETTE[0].filled(),
                )
            }))
            .map_err(err)?
            .label("this unit alone at the profile's precision")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], PALETTE[0].filled()));
        chart
            .draw_series(a.units.iter().enumerate().map(|(k, u)| {
                Rectangle::new(
                    [(0.0, row(k) + 0.08), (u.cumulative_rms_lsb, row(k) + 0.38)],
                    PALETTE[1].filled(),
                )
            }))
            .map_err(err)?
            .label("cumulative: every unit up to this one")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], PALETTE[1].filled()));
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(a.actual_rms_lsb, -0.5), (a.actual_rms_lsb, n as f64 - 0.5)],
                BLACK.stroke_width(2),
            )))
            .map_err(err)?
            .label(format!(
                "the profile's own run: {:.3} LSB",
                a.actual_rms_lsb
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FAMILY, 13))
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    save(
        buf,
        pw,
        ph,
        &dir.join(format!("attribution_{}.png", file_safe(&a.profile))),
    )
}
