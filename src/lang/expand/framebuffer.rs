//! Statements that work on the framebuffer and on images: `target`, `raster_pos`, `draw`,
//! `copy`, `read … into`, `read_texture … into`, `clear`, `clear_accum`, `accum` and `save`,
//! with the checks they share (a target set before drawing, a region's bounds, the name of the
//! image a read creates).

use super::Expander;
use super::args::{Args, describe_arg, zero4};
use super::resources::ResKind;
use crate::lang::ast::{self, Arg, ArgKind, ExprKind, Name};
use crate::lang::diag::{Error, Pos, Res, WithHelp, num};
use crate::lang::names::{self, did_you_mean};
use crate::vm::expr::Expr;
use crate::vm::instr::*;
use std::path::{Path, PathBuf};

impl<'r> Expander<'r> {
    fn need_target(&self, pos: Pos, what: &str) -> Res<()> {
        if self.target_set {
            return Ok(());
        }
        Err(Error::new(
            pos,
            format!("`{what}` needs a framebuffer, and no `target` has been set"),
        )
        .with_help("select the framebuffer first: `target NAME`"))
    }

    /// `target IMAGE`: the framebuffer the commands after it draw into and read from.
    pub(super) fn target(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (image, _) = self.resource(a, ResKind::Image)?;
        a.end()?;
        self.target_set = true;
        self.emit(Instr::Target(image), at)
    }

    /// `raster_pos X Y`, in whole pixels.
    pub(super) fn raster_pos(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let x = self.int_arg(a, "the raster x position")?;
        let y = self.int_arg(a, "the raster y position")?;
        a.end()?;
        self.emit(Instr::RasterPos { x, y }, at)
    }

    /// `draw IMAGE` (glDrawPixels): needs a target.
    pub(super) fn draw_pixels(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (image, _) = self.resource(a, ResKind::Image)?;
        a.end()?;
        self.need_target(at, "draw")?;
        self.emit(Instr::Draw { image }, at)
    }

    /// `copy X Y W H` (glCopyPixels): needs a target.
    pub(super) fn copy_pixels(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let [x, y, width, height] = self.region(a, false)?;
        a.end()?;
        self.need_target(at, "copy")?;
        self.emit(
            Instr::Copy {
                x: Box::new(x),
                y: Box::new(y),
                width: Box::new(width),
                height: Box::new(height),
            },
            at,
        )
    }

    /// `read X Y W H into NAME` (glReadPixels): a region of the target as an image `NAME`.
    pub(super) fn read_pixels(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let [x, y, width, height] = self.region(a, true)?;
        let (into, pos) = self.new_image_name(a, "read X Y W H into NAME")?;
        a.end()?;
        self.need_target(at, "read")?;
        self.check_definable(&into, pos, ResKind::Image)?;
        self.emit(
            Instr::Read {
                x: Box::new(x),
                y: Box::new(y),
                width: Box::new(width),
                height: Box::new(height),
                into: into.clone(),
            },
            at,
        )?;
        self.declare(&into, pos, ResKind::Image, None);
        Ok(())
    }

    /// `read_texture TEXTURE into NAME`: a texture's texels as an image `NAME`; needs no target.
    pub(super) fn read_texture(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (texture, _) = self.resource(a, ResKind::Texture)?;
        let (into, pos) = self.new_image_name(a, "read_texture TEXTURE into NAME")?;
        a.end()?;
        self.check_definable(&into, pos, ResKind::Image)?;
        self.emit(
            Instr::ReadTexture {
                texture,
                into: into.clone(),
            },
            at,
        )?;
        self.declare(&into, pos, ResKind::Image, None);
        Ok(())
    }

    /// `clear [R G B A]` and `clear_accum [R G B A]` (default 0 0 0 0).
    pub(super) fn clear(&mut self, a: &mut Args, what: &str, at: Pos) -> Res<()> {
        let c = if a.remaining() > 0 {
            self.vec4(a, "the clear colour")?
        } else {
            zero4()
        };
        a.end()?;
        // The accumulation buffer belongs to the target image (docs/pipeline.md).
        self.need_target(at, what)?;
        self.emit(
            if what == "clear" {
                Instr::Clear(Box::new(c))
            } else {
                Instr::ClearAccum(Box::new(c))
            },
            at,
        )
    }

    /// `accum OP VALUE`: needs a target.
    pub(super) fn accum(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (op, _) = self.keyword(a, names::ACCUM_OPS, "accumulation operation")?;
        let (value, _) = self.num_arg(a, "the accum value")?;
        a.end()?;
        self.need_target(at, "accum")?;
        self.emit(Instr::Accum { op, value }, at)
    }

    pub(super) fn save(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        let (image, _) = self.resource(a, ResKind::Image)?;
        let (path, ppos) = self.string(a, "a file name in quotes")?;
        if path.is_empty() {
            return Err(Error::new(ppos, "the file name is empty")
                .with_help("write e.g. `save fb \"out.png\"`"));
        }
        if let Err(why) = crate::files::ImageFormat::of_still(Path::new(&path)) {
            return Err(Error::new(ppos, why).with_help("name the file .png, .tif or .exr"));
        }
        let (mut bits, mut scale, mut bias) = (None, None, None);
        while let Some(arg) = a.peek() {
            let Some((w, pos)) = a.peek_word() else {
                return Err(Error::new(
                    arg.pos,
                    format!("unexpected {} in `save`", describe_arg(arg)),
                )
                .with_help("options are bits N, encoding scale S bias B"));
            };
            a.next();
            let twice = || {
                Error::new(pos, format!("`{w}` is given twice")).with_help("give each option once")
            };
            match w {
                "bits" => {
                    let (v, vpos) = self.const_num(a, "the bit depth")?;
                    if v != 8.0 && v != 16.0 {
                        return Err(Error::new(
                            vpos,
                            format!("bits must be 8 or 16, got {}", num(v)),
                        )
                        .with_help("PNG files hold 8 or 16 bits per component"));
                    }
                    if bits.replace(v as u8).is_some() {
                        return Err(twice());
                    }
                }
                "encoding" => {}
                "scale" | "bias" => {
                    let (e, _) = self.num_arg(a, w)?;
                    let slot = if w == "scale" { &mut scale } else { &mut bias };
                    if slot.replace(e).is_some() {
                        return Err(twice());
                    }
                }
                _ => {
                    return Err(
                        Error::new(pos, format!("unknown save option `{w}`")).with_help(
                            did_you_mean(w, ["bits", "encoding", "scale", "bias"]).unwrap_or_else(
                                || "options are bits N, encoding scale S bias B".into(),
                            ),
                        ),
                    );
                }
            }
        }
        let path = PathBuf::from(path);
        self.emit(
            Instr::Save {
                image,
                path,
                bits: bits.unwrap_or(8),
                scale: Box::new(scale.unwrap_or(Expr::Lit(1.0))),
                bias: Box::new(bias.unwrap_or(Expr::Lit(0.0))),
            },
            at,
        )
    }

    /// `x y w h` of copy/read: whole numbers; sizes ≥ 0 (copy) or ≥ 1 within limits (read).
    fn region(&mut self, a: &mut Args, read: bool) -> Res<[Expr; 4]> {
        let x = self.int_arg(a, "the region's x")?;
        let y = self.int_arg(a, "the region's y")?;
        if read {
            let (w, h) = self.image_size(a, "read")?;
            return Ok([x, y, w, h]);
        }
        let mut wh = Vec::new();
        for what in ["the region's width", "the region's height"] {
            let pos = a.peek().map_or(a.at, |x| x.pos);
            let e = self.int_arg(a, what)?;
            if let Expr::Lit(v) = e
                && v < 0.0
            {
                return Err(
                    Error::new(pos, format!("{what} cannot be negative, got {}", num(v)))
                        .with_help("a region is x y width height with width, height ≥ 0"),
                );
            }
            wh.push(e);
        }
        let h = wh.pop().expect("height");
        let w = wh.pop().expect("width");
        Ok([x, y, w, h])
    }

    /// `into NAME`: the name of an image a command creates.
    fn new_image_name(&mut self, a: &mut Args, usage: &str) -> Res<(String, Pos)> {
        if !a.take_word("into") {
            return Err(match a.peek() {
                Some(arg) => Error::new(
                    arg.pos,
                    format!("expected `into`, found {}", describe_arg(arg)),
                ),
                None => a.missing("`into NAME`"),
            }
            .with_help(format!("write `{usage}`")));
        }
        let named = match a.next() {
            Some(Arg {
                kind:
                    ArgKind::Expr(ast::Expr {
                        kind: ExprKind::Ident(n),
                        pos,
                    }),
                ..
            }) => (
                self.target_name(
                    &Name {
                        text: n.clone(),
                        pos: *pos,
                    },
                    "an image",
                )?,
                *pos,
            ),
            Some(arg) => {
                return Err(Error::new(
                    arg.pos,
                    format!(
                        "expected the name of the new image, found {}",
                        describe_arg(arg)
                    ),
                )
                .with_help(format!("write `{usage}`")));
            }
            None => return Err(a.missing("the name of the image to read into")),
        };
        Ok(named)
    }
}
