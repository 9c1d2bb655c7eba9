//! `image NAME = SOURCE …`: the image sources (`new`, `load`, `ramp_x`, `ramp_y`, `noise`,
//! `waves`, `pixels`), and the body of a waves image, whose `wave` statements collect its
//! waves instead of emitting instructions.

use super::Expander;
use super::args::{Args, describe_arg, zero4};
use super::control::normalize;
use super::eval::is_whole;
use super::scope::Ctx;
use crate::lang::ast::{Arg, ArgKind, Stmt};
use crate::lang::diag::{Error, Pos, Res, WithHelp, num};
use crate::lang::names::{self, did_you_mean, list_words, lookup};
use crate::lang::value::Val;
use crate::vm::expr::Expr;
use crate::vm::instr::*;
use std::path::Path;

/// What may follow `image NAME =`.
const IMAGE_SOURCES: &[&str] = &[
    "new", "load", "ramp_x", "ramp_y", "noise", "waves", "pixels",
];

impl<'r> Expander<'r> {
    pub(super) fn image(&mut self, name: &str, args: &[Arg], at: Pos) -> Res<(Instr, Option<u64>)> {
        let mut a = Args::new(args, at, "image");
        let (src, src_pos) = self.word(
            &mut a,
            "an image source (new, load, ramp_x, ramp_y, noise, waves or pixels)",
        )?;
        let name = name.to_string();
        let instr = match src {
            "new" => {
                let (width, height) = self.image_size(&mut a, "image")?;
                let color = if a.take_word("color") {
                    self.vec4(&mut a, "a fill colour")?
                } else {
                    zero4()
                };
                a.end()?;
                Instr::Image {
                    name,
                    width: Box::new(width),
                    height: Box::new(height),
                    source: Box::new(ImageSource::Constant(color)),
                }
            }
            "ramp_x" | "ramp_y" => {
                let (width, height) = self.image_size(&mut a, "image")?;
                a.end()?;
                let source = if src == "ramp_x" {
                    ImageSource::RampX
                } else {
                    ImageSource::RampY
                };
                Instr::Image {
                    name,
                    width: Box::new(width),
                    height: Box::new(height),
                    source: Box::new(source),
                }
            }
            "pixels" => {
                let (width, height) = self.image_size(&mut a, "image")?;
                let (Expr::Lit(w), Expr::Lit(h)) = (&width, &height) else {
                    return Err(Error::new(
                        at,
                        "inline pixels need the image's size known at compile time",
                    )
                    .with_help("give the width and height as numbers or compile-time values"));
                };
                let n = (*w as u64) * (*h as u64);
                let format = match a.peek_word() {
                    Some((word, pos)) if lookup(names::FORMATS, word).is_some() => {
                        a.next();
                        let f = lookup(names::FORMATS, word).unwrap();
                        if f == Format::Intensity {
                            return Err(Error::new(pos, "glDrawPixels has no intensity format")
                                .with_help("use luminance (L → L L L 1) or rgba"));
                        }
                        f
                    }
                    _ => Format::Rgba,
                };
                let Some(arg) = a.next() else {
                    return Err(a.missing("the pixels, a list `[r g b a, …]`"));
                };
                let ArgKind::Expr(e) = &arg.kind else {
                    return Err(Error::new(
                        arg.pos,
                        format!("expected a list of pixels, found {}", describe_arg(arg)),
                    )
                    .with_help(
                        "write `pixels W H [r g b a, r g b a, …]`, one entry per pixel, row by row",
                    ));
                };
                let v = self.eval(e, Ctx::default())?;
                let Val::List(list) = &v else {
                    return Err(Error::new(
                        arg.pos,
                        format!("expected a list of pixels, found {}", v.describe()),
                    )
                    .with_help(
                        "write `pixels W H [r g b a, r g b a, …]`, one entry per pixel, row by row",
                    ));
                };
                let entries =
                    self.entries(list, format.components(), n, arg.pos, format, "image")?;
                a.end()?;
                Instr::Image {
                    name,
                    width: Box::new(width),
                    height: Box::new(height),
                    source: Box::new(ImageSource::Pixels { format, entries }),
                }
            }
            "noise" => {
                let (width, height) = self.image_size(&mut a, "image")?;
                let seed = if a.take_word("seed") {
                    let (v, pos) = self.const_num(&mut a, "a seed")?;
                    if !is_whole(v) || v < 0.0 {
                        return Err(Error::new(
                            pos,
                            format!("a noise seed is a whole number ≥ 0, got {}", num(v)),
                        )
                        .with_help("write e.g. `seed 7`"));
                    }
                    v as u64
                } else {
                    0
                };
                a.end()?;
                Instr::Image {
                    name,
                    width: Box::new(width),
                    height: Box::new(height),
                    source: Box::new(ImageSource::Noise { seed }),
                }
            }
            "waves" => {
                let (width, height) = self.image_size(&mut a, "image")?;
                let mut opts: [Option<Expr>; 4] = Default::default();
                let mut split: Option<WaveSplit> = None;
                const KEYS: [&str; 5] = ["extent", "time", "scale", "offset", "split"];
                while let Some((w, pos)) = a.peek_word() {
                    let Some(k) = KEYS.iter().position(|key| *key == w) else {
                        return Err(Error::new(pos, format!("unknown waves option `{w}`"))
                            .with_help(did_you_mean(w, KEYS).unwrap_or_else(|| {
                                "the options are extent, time, scale, offset and split".into()
                            })));
                    };
                    a.next();
                    if w == "split" {
                        if split.is_some() {
                            return Err(Error::new(pos, "`split` is given twice")
                                .with_help("give each option once"));
                        }
                        let part = match a.peek_word() {
                            Some(("hi", _)) => WaveSplit::Hi,
                            Some(("lo", _)) => WaveSplit::Lo,
                            Some((other, p)) => {
                                return Err(Error::new(p, format!("unknown split part `{other}`"))
                                    .with_help("`split hi` stores the code at or below each value, `split lo` the rest in codes"));
                            }
                            None => return Err(a.missing("the part, `hi` or `lo`")),
                        };
                        a.next();
                        split = Some(part);
                        continue;
                    }
                    if opts[k].is_some() {
                        return Err(Error::new(pos, format!("`{w}` is given twice"))
                            .with_help("give each option once"));
                    }
                    opts[k] = Some(self.num_arg(&mut a, KEYS[k])?.0);
                }
                let Some(Arg {
                    kind: ArgKind::Block(body),
                    ..
                }) = a.next()
                else {
                    return Err(a.missing("its wave list `{ wave A M N PHASE … }`"));
                };
                a.end()?;
                let waves = self.wave_list(body, at)?;
                let [extent, time, scale, offset] = opts;
                Instr::Image {
                    name,
                    width: Box::new(width),
                    height: Box::new(height),
                    source: Box::new(ImageSource::Waves {
                        extent: extent.unwrap_or(Expr::Lit(1.0)),
                        time: time.unwrap_or(Expr::Lit(0.0)),
                        scale: scale.unwrap_or(Expr::Lit(1.0)),
                        offset: offset.unwrap_or(Expr::Lit(0.5)),
                        split: split.unwrap_or(WaveSplit::Whole),
                        waves,
                    }),
                }
            }
            "load" => {
                let (path, ppos) = self.string(&mut a, "a file name in quotes")?;
                a.end()?;
                // Relative to the file that holds the statement, as `use` is: a program reads
                // its own inputs wherever it is run from (outputs go to the working directory).
                let path = normalize(
                    &self.files[ppos.file as usize]
                        .path
                        .parent()
                        .unwrap_or(Path::new(""))
                        .join(&path),
                );
                // The size comes from the file; 0 × 0 says so.
                Instr::Image {
                    name,
                    width: Box::new(Expr::Lit(0.0)),
                    height: Box::new(Expr::Lit(0.0)),
                    source: Box::new(ImageSource::Load(path)),
                }
            }
            other => {
                return Err(
                    Error::new(src_pos, format!("unknown image source `{other}`")).with_help(
                        did_you_mean(other, IMAGE_SOURCES.iter().copied()).unwrap_or_else(|| {
                            format!(
                                "the sources are {}",
                                list_words(IMAGE_SOURCES.iter().copied())
                            )
                        }),
                    ),
                );
            }
        };
        Ok((instr, None))
    }

    /// Runs a waves body, collecting its `wave` statements.
    fn wave_list(&mut self, body: &[Stmt], at: Pos) -> Res<Vec<Wave>> {
        if self.waves.is_some() {
            return Err(Error::new(
                at,
                "a waves image cannot be defined inside another waves body",
            )
            .with_help("define the image before or after this one"));
        }
        self.waves = Some(Vec::new());
        let r = self.nested(body, at);
        let waves = self.waves.take().unwrap_or_default();
        r.map(|()| waves)
    }

    pub(super) fn wave(&mut self, a: &mut Args, at: Pos) -> Res<()> {
        if self.waves.is_none() {
            return Err(Error::new(
                at,
                "`wave` is only allowed inside the `{ }` of `image NAME = waves …`",
            )
            .with_help("write `image h = waves 256 256 { wave A M N PHASE }`"));
        }
        let vals: Vec<Expr> = if a.remaining() == 1 {
            let (v, pos) = self.expr_arg(a, "a wave")?;
            match &v {
                Val::List(l) if l.items.len() == 4 => l
                    .items
                    .iter()
                    .map(|it| self.numeric(&it.val, it.pos, "a wave value"))
                    .collect::<Res<_>>()?,
                _ => {
                    return Err(Error::new(
                        pos,
                        format!(
                            "a wave is 4 values (amplitude m n phase), found {}",
                            v.describe()
                        ),
                    )
                    .with_help("write `wave A M N PHASE` or `wave w` with w a list of 4"));
                }
            }
        } else {
            let mut v = Vec::new();
            for what in [
                "the wave amplitude",
                "the wave's m",
                "the wave's n",
                "the wave phase",
            ] {
                v.push(self.num_arg(a, what)?.0);
            }
            a.end()?;
            v
        };
        self.spend(4, at)?;
        let [amplitude, m, n, phase]: [Expr; 4] = vals.try_into().expect("four values");
        self.waves.as_mut().expect("in a waves body").push(Wave {
            amplitude,
            m,
            n,
            phase,
        });
        Ok(())
    }
}
