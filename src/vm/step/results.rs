//! What a program hands back: registers (`set`), reports (`report`, `report_histogram`,
//! `report_minmax`) and saved images (`save`).

use crate::arith::Arith;
use crate::ops::histogram::{Histogram, Minmax};
use crate::precision::Limits;
use crate::vm::budget::SAVE_BYTES_PER_PIXEL;
use crate::vm::instr::*;
use crate::vm::machine::{Machine, Saved, TableReport};

impl<Ar: Arith> Machine<Ar> {
    /// An instruction that sets a register, reports or saves.
    pub(super) fn step_result(&mut self, instr: &Instr, lim: Limits) -> Result<(), String> {
        match instr {
            Instr::Save {
                image,
                path,
                bits,
                scale,
                bias,
            } => {
                let img = self.image(image)?;
                let (scale, bias) = (self.eval(scale)?, self.eval(bias)?);
                if *bits != 8 && *bits != 16 {
                    return Err(format!("save bits must be 8 or 16, got {bits}"));
                }
                let (width, height) = (img.width, img.height);
                lim.reserve(
                    &format!("save {image}"),
                    self.held_bytes(),
                    width as u64 * height as u64 * SAVE_BYTES_PER_PIXEL,
                )?;
                let img = self.image(image)?;
                let is_exr = path
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
                // The host image feeds only the encoder: a run that writes no files (the
                // benches, callers that read the image from the machine) skips the conversion,
                // 3 ms of a 256² frame.
                if self.capture.as_ref() == Some(path) {
                    self.captured = Some(img.to_host(&self.ar));
                } else if self.write_files {
                    let host = img.to_host(&self.ar);
                    if is_exr {
                        // EXR holds floats: write physical values, so its encoding is the identity.
                        let mut phys = host.clone();
                        phys.data.iter_mut().for_each(|p| {
                            p.iter_mut().take(3).for_each(|v| *v = scale * *v + bias)
                        });
                        phys.save(path, 32).map_err(|e| e.to_string())?;
                    } else {
                        host.save(path, *bits).map_err(|e| e.to_string())?;
                    }
                }
                let (scale, bias) = if is_exr { (1.0, 0.0) } else { (scale, bias) };
                self.saved.push(Saved {
                    image: image.clone(),
                    path: path.clone(),
                    width,
                    height,
                    bits: if is_exr { 32 } else { *bits },
                    scale,
                    bias,
                });
            }
            Instr::Let { name, value } => {
                let v = self.eval(value)?;
                self.registers.insert(name.clone(), v);
            }
            Instr::Report { name, value } => {
                let v = self.eval(value)?;
                self.reports.push((name.clone(), v));
            }
            Instr::ReportHistogram { name, reset } => {
                let h = self.histogram.as_mut().ok_or_else(|| {
                    "report_histogram: no histogram has been collected (define one with `histogram W` and enable histogram)".to_string()
                })?;
                let rows = h.counts.iter().map(|c| c.map(|n| n as f64)).collect();
                if *reset {
                    *h = Histogram::new(h.width);
                }
                self.table_reports.push(TableReport {
                    name: name.clone(),
                    kind: "histogram",
                    rows,
                });
            }
            Instr::ReportMinmax { name, reset } => {
                if self.minmax.count == 0 {
                    return Err("report_minmax: no pixels have passed minmax since it was last reset (enable minmax before the draw)".into());
                }
                let rows = vec![self.minmax.min, self.minmax.max];
                if *reset {
                    self.minmax = Minmax::default();
                }
                self.table_reports.push(TableReport {
                    name: name.clone(),
                    kind: "minmax",
                    rows,
                });
            }
            _ => unreachable!("not a register, report or save instruction"),
        }
        Ok(())
    }
}
