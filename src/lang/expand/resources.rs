//! Resources: the images, tables, kernels, separable filters and textures a program defines by
//! name. Here are the record of which name is which kind of resource (so that a statement can
//! check what it is given), `NAME = …` definitions and their dispatch, and the table, kernel,
//! separable and texture definitions with the readers they share: sizes checked against the
//! precision profile's limits, `scale`/`bias`, expression bodies and lists of entries. Image
//! sources are in [`super::images`].

use super::Expander;
use super::args::{Args, describe_arg, one4, zero4};
use super::diagnostics::article;
use super::eval::is_whole;
use super::scope::{BodyKind, Ctx};
use crate::lang::ast::{Arg, ArgKind, DefKind, Name};
use crate::lang::diag::{Error, Pos, Res, WithHelp, num};
use crate::lang::names::{self, list_words, lookup};
use crate::lang::value::{Item, List, Val};
use crate::vm::expr::Expr;
use crate::vm::instr::*;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum ResKind {
    Image,
    Table,
    Kernel,
    Separable,
    Texture,
}

impl ResKind {
    fn word(self) -> &'static str {
        match self {
            ResKind::Image => "image",
            ResKind::Table => "table",
            ResKind::Kernel => "kernel",
            ResKind::Separable => "separable filter",
            ResKind::Texture => "texture",
        }
    }
    pub(super) fn noun(self) -> String {
        let w = self.word();
        if w.starts_with(['a', 'e', 'i', 'o', 'u']) {
            format!("an {w}")
        } else {
            format!("a {w}")
        }
    }
}

#[derive(Clone, Debug)]
pub(super) struct Resource {
    pub(super) kind: ResKind,
    pub(super) pos: Pos,
    /// Filter height, where known at compile time (CONVOLUTION_1D needs height 1).
    pub(super) height: Option<u64>,
}

impl<'r> Expander<'r> {
    /// Checks that `name` may be (re)defined as a resource of `kind`.
    pub(super) fn check_definable(&self, name: &str, pos: Pos, kind: ResKind) -> Res<()> {
        if let Some(r) = self.resources.get(name)
            && r.kind != kind
        {
            return Err(Error::new(
                pos,
                format!(
                    "`{name}` is already {} (defined at {})",
                    r.kind.noun(),
                    self.place(r.pos)
                ),
            )
            .with_help(format!("use another name for the {}", kind.word())));
        }
        if let Some(at) = self.registers.get(name) {
            return Err(Error::new(
                pos,
                format!(
                    "`{name}` is already a run-time register (set at {})",
                    self.place(*at)
                ),
            )
            .with_help(format!("use another name for the {}", kind.word())));
        }
        Ok(())
    }

    pub(super) fn declare(&mut self, name: &str, pos: Pos, kind: ResKind, height: Option<u64>) {
        match self.resources.get_mut(name) {
            Some(r) if r.kind == kind => r.height = height,
            Some(_) => {}
            None => {
                self.resources
                    .insert(name.to_string(), Resource { kind, pos, height });
            }
        }
    }

    /// Looks up a resource that a statement uses, checking its kind.
    pub(super) fn expect_kind(&self, name: &str, pos: Pos, kind: ResKind) -> Res<&Resource> {
        match self.resources.get(name) {
            Some(r) if r.kind == kind => Ok(r),
            Some(r) => Err(Error::new(
                pos,
                format!("`{name}` is {}, not {}", r.kind.noun(), kind.noun()),
            )
            .with_help(format!("`{name}` was defined at {}", self.place(r.pos)))),
            None => {
                let mut same: Vec<&str> = self
                    .resources
                    .iter()
                    .filter(|(_, r)| r.kind == kind)
                    .map(|(n, _)| n.as_str())
                    .collect();
                same.sort_unstable();
                let help = if let Some(s) = names::suggest(name, same.iter().copied()) {
                    format!("did you mean `{s}`?")
                } else if same.is_empty() {
                    format!(
                        "no {} is defined before this line; define it first",
                        kind.word()
                    )
                } else if same.len() <= 8 {
                    format!(
                        "the {}s defined so far are {}",
                        kind.word(),
                        list_words(same.iter().copied())
                    )
                } else {
                    format!("define the {} before this line", kind.word())
                };
                Err(Error::new(pos, format!("unknown {} `{name}`", kind.word())).with_help(help))
            }
        }
    }

    pub(super) fn define(&mut self, kind: DefKind, name: &Name, args: &[Arg], at: Pos) -> Res<()> {
        let rkind = match kind {
            DefKind::Image => ResKind::Image,
            DefKind::Table => ResKind::Table,
            DefKind::Kernel => ResKind::Kernel,
            DefKind::Separable => ResKind::Separable,
            DefKind::Texture => ResKind::Texture,
        };
        let what = rkind.noun();
        let rname = self.target_name(name, &what)?;
        self.check_definable(&rname, name.pos, rkind)?;
        let result = match kind {
            DefKind::Image => self.image(&rname, args, at),
            DefKind::Table => self.table(&rname, args, at),
            DefKind::Kernel => self.kernel(&rname, args, at),
            DefKind::Separable => self.separable(&rname, args, at),
            DefKind::Texture => self.texture(&rname, args, at),
        };
        // Defined even when its definition is broken, so later uses do not add errors.
        match result {
            Ok((instr, height)) => {
                self.emit(instr, at)?;
                self.declare(&rname, name.pos, rkind, height);
                Ok(())
            }
            Err(e) => {
                self.declare(&rname, name.pos, rkind, None);
                Err(e)
            }
        }
    }

    fn table(&mut self, name: &str, args: &[Arg], at: Pos) -> Res<(Instr, Option<u64>)> {
        let mut a = Args::new(args, at, "table");
        a.take_word("table");
        let max = self.limits.max_table;
        let (width, w) = self.dimension(&mut a, "table width", max, "max_table", "maxtable")?;
        let (format, _) = self.keyword(&mut a, names::FORMATS, "table format")?;
        let body = self.body(&mut a, BodyKind::Table, format, w, "table")?;
        let (scale, bias) = self.scale_bias(&mut a)?;
        a.end()?;
        Ok((
            Instr::Table {
                name: name.to_string(),
                width: Box::new(width),
                format,
                body,
                scale: Box::new(scale),
                bias: Box::new(bias),
            },
            None,
        ))
    }

    fn kernel(&mut self, name: &str, args: &[Arg], at: Pos) -> Res<(Instr, Option<u64>)> {
        let mut a = Args::new(args, at, "kernel");
        a.take_word("kernel");
        let max = self.limits.max_kernel;
        let (width, w) = self.dimension(&mut a, "kernel width", max, "max_kernel", "maxkernel")?;
        // The height may be left out for a 1D filter: `kernel 3 luminance [...]`.
        let (height, h) = match a.peek_word() {
            Some((word, _)) if lookup(names::FORMATS, word).is_some() => (Expr::Lit(1.0), Some(1)),
            _ => self.dimension(&mut a, "kernel height", max, "max_kernel", "maxkernel")?,
        };
        let (format, _) = self.keyword(&mut a, names::FORMATS, "filter format")?;
        let count = w.zip(h).map(|(w, h)| w * h);
        let body = self.body(&mut a, BodyKind::Kernel, format, count, "kernel")?;
        let (scale, bias) = self.scale_bias(&mut a)?;
        a.end()?;
        Ok((
            Instr::Kernel {
                name: name.to_string(),
                width: Box::new(width),
                height: Box::new(height),
                format,
                body,
                scale: Box::new(scale),
                bias: Box::new(bias),
            },
            h,
        ))
    }

    fn separable(&mut self, name: &str, args: &[Arg], at: Pos) -> Res<(Instr, Option<u64>)> {
        let mut a = Args::new(args, at, "separable");
        a.take_word("separable");
        let max = self.limits.max_kernel;
        let (width, w) = self.dimension(&mut a, "filter width", max, "max_kernel", "maxkernel")?;
        let (height, h) =
            self.dimension(&mut a, "filter height", max, "max_kernel", "maxkernel")?;
        let (format, _) = self.keyword(&mut a, names::FORMATS, "filter format")?;
        self.expect_word(&mut a, "row", "the row filter: `row [ … ]`")?;
        let row = self.body(&mut a, BodyKind::Row, format, w, "row filter")?;
        self.expect_word(&mut a, "column", "the column filter: `column [ … ]`")?;
        let column = self.body(&mut a, BodyKind::Column, format, h, "column filter")?;
        let (scale, bias) = self.scale_bias(&mut a)?;
        a.end()?;
        Ok((
            Instr::Separable {
                name: name.to_string(),
                width: Box::new(width),
                height: Box::new(height),
                format,
                row: Box::new(row),
                column: Box::new(column),
                scale: Box::new(scale),
                bias: Box::new(bias),
            },
            h,
        ))
    }

    fn texture(&mut self, name: &str, args: &[Arg], at: Pos) -> Res<(Instr, Option<u64>)> {
        let mut a = Args::new(args, at, "texture");
        let name = name.to_string();
        if a.take_word("texture_from") {
            let (image, _) = self.resource(&mut a, ResKind::Image)?;
            let dims = match a.peek_word() {
                Some(("1d", _)) => 1,
                Some(("2d", _)) => 2,
                Some(("3d", pos)) => {
                    return Err(Error::new(pos, "`texture_from` makes a 1d or 2d texture (an image is 2D)")
                        .with_help("write `texture_from IMAGE 2d`, or define a 3d texture with `texture 3d W H D …`"));
                }
                _ => 0,
            };
            if dims > 0 {
                a.next();
            }
            a.end()?;
            return Ok((
                Instr::TextureFromImage {
                    name,
                    image,
                    dims: if dims == 0 { 2 } else { dims },
                },
                None,
            ));
        }
        a.take_word("texture");
        let (dims, dpos) = match a.peek_word() {
            Some(("1d", p)) => (1u8, p),
            Some(("2d", p)) => (2, p),
            Some(("3d", p)) => (3, p),
            _ => {
                let at = a.peek().map_or(at, |x| x.pos);
                return Err(Error::new(at, "expected the texture's dimensions: `1d`, `2d` or `3d`")
                    .with_help("write `texture NAME = texture 2d 64 64 rgba { u, v, 0, 1 }` or `texture NAME = texture_from IMAGE 2d`"));
            }
        };
        a.next();
        let (max, limit, key) = if dims == 3 {
            (self.limits.max_3d, "max_3d", "max3d")
        } else {
            (self.limits.max_texture, "max_texture", "maxtexture")
        };
        let mut size = [Expr::Lit(1.0), Expr::Lit(1.0), Expr::Lit(1.0)];
        let mut count = Some(1u64);
        for (k, axis) in ["texture width", "texture height", "texture depth"]
            .iter()
            .take(dims as usize)
            .enumerate()
        {
            let (e, n) = self.dimension(&mut a, axis, max, limit, key)?;
            size[k] = e;
            count = count.zip(n).map(|(c, n)| c * n);
        }
        if let Some(n) = count
            && n > self.limits.max_pixels
        {
            return Err(Error::new(
                dpos,
                format!(
                    "a texture of {n} texels is over the limit max_pixels = {}",
                    self.limits.max_pixels
                ),
            )
            .with_help(
                "use a smaller texture, or raise the limit with a custom profile (maxpixels=…)",
            ));
        }
        let (format, _) = self.keyword(&mut a, names::FORMATS, "texture format")?;
        let body = self.body(&mut a, BodyKind::Texture(dims), format, count, "texture")?;
        a.end()?;
        Ok((
            Instr::Texture {
                name,
                size: Box::new(size),
                dims,
                format,
                body,
            },
            None,
        ))
    }

    /// `scale r g b a` and `bias r g b a`, each optional (defaults 1 and 0).
    fn scale_bias(&mut self, a: &mut Args) -> Res<([Expr; 4], [Expr; 4])> {
        let (mut scale, mut bias): (Option<[Expr; 4]>, Option<[Expr; 4]>) = (None, None);
        while let Some((w, pos)) = a.peek_word() {
            let is_scale = match w {
                "scale" => true,
                "bias" => false,
                _ => break,
            };
            if (is_scale && scale.is_some()) || (!is_scale && bias.is_some()) {
                return Err(Error::new(pos, format!("`{w}` is given twice"))
                    .with_help("give each option once"));
            }
            a.next();
            let v = self.vec4(a, w)?;
            if is_scale {
                scale = Some(v);
            } else {
                bias = Some(v);
            }
        }
        Ok((scale.unwrap_or_else(one4), bias.unwrap_or_else(zero4)))
    }

    /// A size: a whole number from 1 to `max` when known at compile time (else the VM checks).
    pub(super) fn dimension(
        &mut self,
        a: &mut Args,
        what: &str,
        max: u32,
        limit: &str,
        key: &str,
    ) -> Res<(Expr, Option<u64>)> {
        let (e, pos) = self.num_arg(a, what)?;
        let Expr::Lit(n) = e else {
            return Ok((e, None));
        };
        if !is_whole(n) || n < 1.0 {
            return Err(Error::new(
                pos,
                format!("{what} must be a whole number ≥ 1, got {}", num(n)),
            )
            .with_help(format!(
                "sizes count pixels or entries; the largest allowed is {max}"
            )));
        }
        if n > f64::from(max) {
            return Err(Error::new(pos, format!("{what} {n} is over the limit {limit} = {max}"))
                .with_help(format!("use at most {max}, or raise the limit with a custom precision profile ({key}=…)")));
        }
        Ok((e, Some(n as u64)))
    }

    /// Image width and height, checked against max_side and max_pixels before anything exists.
    pub(super) fn image_size(&mut self, a: &mut Args, what: &str) -> Res<(Expr, Expr)> {
        let pos = a.peek().map_or(a.at, |x| x.pos);
        let side = self.limits.max_side;
        let (w, wn) = self.dimension(a, &format!("{what} width"), side, "max_side", "maxside")?;
        let (h, hn) = self.dimension(a, &format!("{what} height"), side, "max_side", "maxside")?;
        if let (Some(wn), Some(hn)) = (wn, hn) {
            let max = self.limits.max_pixels;
            if wn * hn > max {
                return Err(Error::new(pos, format!("an image of {wn} × {hn} = {} pixels is over the limit max_pixels = {max}", wn * hn))
                    .with_help("use a smaller image, or raise the limit with a custom precision profile (maxpixels=…)"));
            }
        }
        Ok((w, h))
    }

    /// A table, kernel or texture body: `{ expr per component }` or a list of entries.
    pub(super) fn body(
        &mut self,
        a: &mut Args,
        kind: BodyKind,
        format: Format,
        count: Option<u64>,
        what: &str,
    ) -> Res<Body> {
        let Some(arg) = a.next() else {
            return Err(a.missing(&format!(
                "the {what}'s contents: `{{ expression }}` or `[ entries ]`"
            )));
        };
        let comps = format.components();
        match &arg.kind {
            ArgKind::Body(exprs) => {
                if exprs.len() != 1 && exprs.len() != comps {
                    return Err(Error::new(arg.pos, format!(
                        "{} {what} body needs {comps} expressions (one per component) or 1 for all components, got {}",
                        article(format.name()),
                        exprs.len()
                    ))
                    .with_help("separate the component expressions with commas: `{ u, v, 0, 1 }`"));
                }
                let mut out = Vec::with_capacity(comps);
                for e in exprs {
                    let v = self.eval(e, Ctx::body(kind))?;
                    out.push(self.numeric(&v, e.pos, "a body expression")?);
                }
                if out.len() == 1 && comps > 1 {
                    out = vec![out[0].clone(); comps];
                }
                self.spend(comps as u64, arg.pos)?;
                Ok(Body::Expr(out))
            }
            ArgKind::Expr(e) => {
                let v = self.eval(e, Ctx::default())?;
                let Val::List(list) = &v else {
                    return Err(Error::new(arg.pos, format!("expected the {what}'s contents, `{{ expression }}` or `[ entries ]`, found {}", v.describe()))
                        .with_help("write an expression body `{ x * x }` or a list `[0 0.5 1]`"));
                };
                let Some(n) = count else {
                    return Err(Error::new(
                        arg.pos,
                        format!("a list of entries needs the {what}'s size known at compile time"),
                    )
                    .with_help("use an expression body `{ … }` instead"));
                };
                self.entries(list, comps, n, arg.pos, format, what)
                    .map(Body::List)
            }
            ArgKind::Str(_) | ArgKind::Block(_) => Err(Error::new(
                arg.pos,
                format!(
                    "expected the {what}'s contents, `{{ expression }}` or `[ entries ]`, found {}",
                    describe_arg(arg)
                ),
            )
            .with_help("write an expression body `{ x * x }` or a list `[0 0.5 1]`")),
        }
    }

    /// Splits a list into `n` entries of `comps` values: either a flat list of n·comps values
    /// or n comma-separated (or bracketed) entries of `comps` values each.
    pub(super) fn entries(
        &mut self,
        list: &List,
        comps: usize,
        n: u64,
        pos: Pos,
        format: Format,
        what: &str,
    ) -> Res<Vec<Vec<Expr>>> {
        let fmt = format.name();
        let grouped = comps > 1 && list.items.iter().any(|it| matches!(it.val, Val::List(_)));
        if !grouped {
            let need = n * comps as u64;
            if list.leaves != need {
                let (msg, help) = if comps > 1 {
                    (
                        format!(
                            "the {what} needs {need} values ({n} entries × {comps} components), got {}",
                            list.leaves
                        ),
                        format!(
                            "{fmt} entries have {comps} values; separate the values with spaces and the entries with commas: `[0 0 0 1, 1 1 1 1]`"
                        ),
                    )
                } else {
                    (
                        format!("the {what} needs {n} values, got {}", list.leaves),
                        if what == "kernel" {
                            "a kernel lists its taps row by row: width × height values".to_string()
                        } else {
                            format!("{} {what} has one value per entry", article(fmt))
                        },
                    )
                };
                return Err(Error::new(pos, msg).with_help(help));
            }
            self.spend(need, pos)?;
            let flat = list.flatten();
            let mut out = Vec::with_capacity(n as usize);
            for chunk in flat.chunks(comps) {
                out.push(
                    chunk
                        .iter()
                        .map(|it| self.numeric(&it.val, it.pos, "an entry"))
                        .collect::<Res<Vec<_>>>()?,
                );
            }
            return Ok(out);
        }
        if list.items.len() as u64 != n {
            return Err(Error::new(
                pos,
                format!("the {what} needs {n} entries, got {}", list.items.len()),
            )
            .with_help(format!(
                "write {n} entries of {comps} values, separated by commas"
            )));
        }
        self.spend(n * comps as u64, pos)?;
        let mut out = Vec::with_capacity(n as usize);
        for (k, it) in list.items.iter().enumerate() {
            let vals: Vec<&Item> = match &it.val {
                Val::List(l) if l.leaves <= comps as u64 => l.flatten(),
                Val::List(l) => {
                    return Err(Error::new(
                        it.pos,
                        format!(
                            "entry {} has {} components; {fmt} entries have {comps}",
                            k + 1,
                            l.leaves
                        ),
                    )
                    .with_help(format!("give every entry {comps} values")));
                }
                _ => vec![it],
            };
            if vals.len() != comps {
                return Err(Error::new(
                    it.pos,
                    format!(
                        "entry {} has {} component{}; {fmt} entries have {comps}",
                        k + 1,
                        vals.len(),
                        if vals.len() == 1 { "" } else { "s" }
                    ),
                )
                .with_help(format!(
                    "give every entry {comps} values, or choose the format that matches them"
                )));
            }
            out.push(
                vals.iter()
                    .map(|v| self.numeric(&v.val, v.pos, "an entry"))
                    .collect::<Res<Vec<_>>>()?,
            );
        }
        Ok(out)
    }
}
