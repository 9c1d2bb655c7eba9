//! One instruction (`Machine::step`), dispatched by family to the files beside this one: state
//! (`state.rs`), resources — tables, kernels, textures (`resources.rs`), pixel passes — draw,
//! copy, read (`passes.rs`), clears and the accumulation buffer (`accum.rs`), and registers,
//! reports and saves (`results.rs`). The `image` instruction is in `vm/sources.rs`.

mod accum;
mod passes;
mod resources;
mod results;
mod state;

use crate::arith::Arith;
use crate::vm::instr::Instr;
use crate::vm::machine::Machine;

impl<Ar: Arith> Machine<Ar> {
    pub(in crate::vm) fn step(&mut self, index: usize, instr: &Instr) -> Result<(), String> {
        let lim = self.limits();
        if !matches!(instr, Instr::Draw { .. } | Instr::RasterPos { .. }) {
            self.draw_state = None;
        }
        match instr {
            Instr::Image { .. } => self.define_image(index, instr, lim),
            Instr::Table { .. }
            | Instr::Kernel { .. }
            | Instr::Separable { .. }
            | Instr::Texture { .. }
            | Instr::TextureFromImage { .. } => self.step_resource(index, instr, lim),
            Instr::Enable(..)
            | Instr::ScaleBias { .. }
            | Instr::PixelMap { .. }
            | Instr::MapColor(_)
            | Instr::BindTable { .. }
            | Instr::BindKernel { .. }
            | Instr::ConvolutionBorder { .. }
            | Instr::ConvolutionParameter { .. }
            | Instr::ColorMatrix(_)
            | Instr::HistogramParams { .. }
            | Instr::MinmaxParams { .. }
            | Instr::ResetHistogram
            | Instr::ResetMinmax
            | Instr::PixelTexture { .. }
            | Instr::BlendFunc { .. }
            | Instr::BlendEquation(_)
            | Instr::BlendColor(_)
            | Instr::ColorMask(_)
            | Instr::Target(_)
            | Instr::RasterPos { .. } => self.step_state(index, instr, lim),
            Instr::Draw { .. }
            | Instr::Copy { .. }
            | Instr::Read { .. }
            | Instr::ReadTexture { .. } => self.step_pass(index, instr, lim),
            Instr::Clear(_) | Instr::ClearAccum(_) | Instr::Accum { .. } => {
                self.step_accum(instr, lim)
            }
            Instr::Save { .. }
            | Instr::Let { .. }
            | Instr::Report { .. }
            | Instr::ReportHistogram { .. }
            | Instr::ReportMinmax { .. } => self.step_result(instr, lim),
            Instr::SkipUnless { .. } => unreachable!("handled by Machine::run"),
        }
    }
}
