//! Images: named RGBA buffers, stored at the precision of the slot they live in.

use crate::arith::{Arith, Slot};
use rayon::prelude::*;
use std::path::Path;

/// An RGBA image in a VM run. Row 0 is the first row of a PNG (the top): fixedpipe uses
/// image-row order for y everywhere (raster positions included), a consistent flip of GL's
/// bottom-left origin that changes no arithmetic.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<S> {
    pub width: u32,
    pub height: u32,
    /// The format the samples are stored in (transfer for sources, fb for framebuffers).
    pub slot: Slot,
    pub data: Vec<[S; 4]>,
}

/// `vec![v; n]`, or an error naming the size when the allocator cannot give it.
pub fn try_vec<T: Clone>(n: usize, v: T) -> Result<Vec<T>, String> {
    let mut data = Vec::new();
    data.try_reserve_exact(n).map_err(|_| {
        format!(
            "cannot allocate {} for {n} values",
            crate::precision::human_bytes(
                (n as u64).saturating_mul(std::mem::size_of::<T>() as u64)
            )
        )
    })?;
    data.resize(n, v);
    Ok(data)
}

impl<S: Copy + Default> Image<S> {
    pub fn filled(width: u32, height: u32, slot: Slot, px: [S; 4]) -> Self {
        Image {
            width,
            height,
            slot,
            data: vec![px; width as usize * height as usize],
        }
    }
    /// [`Image::filled`] that reports a failed allocation instead of aborting: sizes come
    /// from programs and files, and a profile may raise the limits past what the machine has.
    pub fn try_filled(width: u32, height: u32, slot: Slot, px: [S; 4]) -> Result<Self, String> {
        Ok(Image {
            width,
            height,
            slot,
            data: try_vec(width as usize * height as usize, px)?,
        })
    }
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> [S; 4] {
        self.data[y as usize * self.width as usize + x as usize]
    }
    pub fn row(&self, y: u32) -> &[[S; 4]] {
        let w = self.width as usize;
        &self.data[y as usize * w..(y as usize + 1) * w]
    }
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

impl<S: Copy + Default + Send + Sync> Image<S> {
    /// [`Image::filled`], in the buffer of `old` when it has `width × height` pixels: an
    /// animation remakes its images every frame, and writing into pages already mapped costs
    /// a fill where a fresh allocation of a large image costs a page fault per 4 KiB.
    pub fn refilled(
        old: Option<Self>,
        width: u32,
        height: u32,
        slot: Slot,
        px: [S; 4],
    ) -> Result<Self, String> {
        Ok(match old {
            Some(mut img) if img.width == width && img.height == height => {
                img.slot = slot;
                // Large images on every core: the fill is bound by memory bandwidth, which
                // one core does not saturate.
                img.data
                    .par_chunks_mut(1 << 14)
                    .for_each(|chunk| chunk.fill(px));
                img
            }
            _ => Image::try_filled(width, height, slot, px)?,
        })
    }

    /// Converts to host values (f64 per component).
    pub fn to_host<Ar: Arith<S = S>>(&self, ar: &Ar) -> HostImage {
        HostImage {
            width: self.width,
            height: self.height,
            data: self
                .data
                .iter()
                .map(|p| p.map(|s| ar.value(s, self.slot)))
                .collect(),
        }
    }
    /// [`Image::to_slot`] in place: between equal formats only the label changes.
    pub fn move_to_slot<Ar: Arith<S = S>>(&mut self, ar: &Ar, slot: Slot) {
        if slot == self.slot || ar.convert_is_identity(self.slot, slot) {
            self.slot = slot;
        } else {
            *self = self.to_slot(ar, slot);
        }
    }
    /// [`Image::move_to_slot`] of an image the caller owns (a crop): no copy between equal
    /// formats.
    pub fn into_slot<Ar: Arith<S = S>>(mut self, ar: &Ar, slot: Slot) -> Image<S> {
        self.move_to_slot(ar, slot);
        self
    }
    /// Moves every sample to another slot (a copy).
    pub fn to_slot<Ar: Arith<S = S>>(&self, ar: &Ar, slot: Slot) -> Image<S> {
        if slot == self.slot || ar.convert_is_identity(self.slot, slot) {
            // Equal formats: the same samples, read as the other slot's.
            return Image {
                slot,
                ..self.clone()
            };
        }
        Image {
            width: self.width,
            height: self.height,
            slot,
            data: self
                .data
                .iter()
                .map(|p| p.map(|s| ar.convert(s, self.slot, slot)))
                .collect(),
        }
    }
}

/// An image of f64 values outside the VM: what is loaded, saved and compared. Its `Debug`
/// is short (the size and the top-left corner as 8-bit codes), so a shrunk proptest failure
/// reads at a glance.
#[derive(Clone, PartialEq)]
pub struct HostImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<[f64; 4]>,
}

#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("cannot read image {path}: {why}")]
    Read { path: String, why: String },
    #[error("cannot write image {path}: {why}")]
    Write { path: String, why: String },
}

impl std::fmt::Debug for HostImage {
    /// `HostImage 5×3, 8-bit codes of the top-left 4×4: [r g b a] …`, one row a line, values
    /// outside [0, 1] or not on an 8-bit code written in full.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (cw, ch) = (self.width.min(4), self.height.min(4));
        write!(
            f,
            "HostImage {}×{}, 8-bit codes of the top-left {cw}×{ch}:",
            self.width, self.height
        )?;
        for y in 0..ch {
            f.write_str("\n ")?;
            for x in 0..cw {
                let p = self.at(x, y).map(|v| {
                    let code = v * 255.0;
                    if (0.0..=255.0).contains(&code) && (code - code.round()).abs() < 1e-9 {
                        format!("{}", code.round() as u8)
                    } else {
                        format!("{v}")
                    }
                });
                write!(f, " [{}]", p.join(" "))?;
            }
            if self.width > cw {
                f.write_str(" …")?;
            }
        }
        if self.height > ch {
            f.write_str("\n  …")?;
        }
        Ok(())
    }
}

impl HostImage {
    pub fn new(width: u32, height: u32) -> Self {
        HostImage {
            width,
            height,
            data: vec![[0.0; 4]; width as usize * height as usize],
        }
    }
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> [f64; 4] {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Stores host values in a slot of a run's arithmetic.
    pub fn to_vm<Ar: Arith>(&self, ar: &Ar, slot: Slot) -> Image<Ar::S> {
        Image {
            width: self.width,
            height: self.height,
            slot,
            data: self
                .data
                .iter()
                .map(|p| p.map(|v| ar.store(v, slot)))
                .collect(),
        }
    }

    /// Stores host values as float pixel data ([`Arith::store_float`]): unclamped where the
    /// slot's format does not clamp.
    pub fn to_vm_float<Ar: Arith>(&self, ar: &Ar, slot: Slot) -> Image<Ar::S> {
        Image {
            width: self.width,
            height: self.height,
            slot,
            data: self
                .data
                .iter()
                .map(|p| p.map(|v| ar.store_float(v, slot)))
                .collect(),
        }
    }

    /// Reads the header only, so that a size limit can be checked before decoding.
    pub fn dimensions(path: &Path) -> Result<(u32, u32), ImageIoError> {
        image::image_dimensions(path).map_err(|e| ImageIoError::Read {
            path: path.display().to_string(),
            why: e.to_string(),
        })
    }

    /// [`HostImage::load_kind_within`] without the kind.
    pub fn load_within(
        path: &Path,
        max_side: u32,
        max_pixels: u64,
    ) -> Result<HostImage, ImageIoError> {
        Self::load_kind_within(path, max_side, max_pixels).map(|(img, _)| img)
    }

    /// [`HostImage::load_kind`] of an image no larger than `max_side` on a side and
    /// `max_pixels` in all, checked from the header before anything is decoded (a 16 KB PNG
    /// can claim 4096 × 4097 pixels); the decoder is held to the same size.
    pub fn load_kind_within(
        path: &Path,
        max_side: u32,
        max_pixels: u64,
    ) -> Result<(HostImage, bool), ImageIoError> {
        let img = HostImage::decode_within(path, max_side, max_pixels)?;
        HostImage::from_decoded(img).map_err(|why| ImageIoError::Read {
            path: path.display().to_string(),
            why,
        })
    }

    /// Decodes a file no larger than `max_side` on a side and `max_pixels` in all, checked
    /// from the header first; the decoder is held to the same size.
    fn decode_within(
        path: &Path,
        max_side: u32,
        max_pixels: u64,
    ) -> Result<image::DynamicImage, ImageIoError> {
        let (w, h) = HostImage::dimensions(path)?;
        let rerr = |why: String| ImageIoError::Read {
            path: path.display().to_string(),
            why,
        };
        if w > max_side || h > max_side {
            return Err(rerr(format!(
                "it is {w}×{h}, over the largest side of {max_side} (profile key maxside)"
            )));
        }
        if w as u64 * h as u64 > max_pixels {
            return Err(rerr(format!(
                "it has {w}×{h} = {} pixels, over the limit of {max_pixels} (profile key maxpixels)",
                w as u64 * h as u64
            )));
        }
        let mut reader = image::ImageReader::open(path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| rerr(e.to_string()))?;
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(max_side);
        limits.max_image_height = Some(max_side);
        // The decoder's own buffers: at most 16 bytes a pixel (RGBA f32), twice.
        limits.max_alloc = Some(max_pixels.saturating_mul(32));
        reader.limits(limits);
        reader.decode().map_err(|e| rerr(e.to_string()))
    }

    /// [`HostImage::load_within`], keeping a float image's values as they are (an EXR's
    /// physical values, unclamped — NaN and infinities included, for a comparison to see —
    /// and at f32 precision) instead of going through 16-bit samples in [0, 1]. Integer images
    /// load as with [`HostImage::load_within`]. Only the first frame of an animation is read;
    /// [`HostImage::frame_count`] says how many there are.
    pub fn load_values_within(
        path: &Path,
        max_side: u32,
        max_pixels: u64,
    ) -> Result<HostImage, ImageIoError> {
        let img = HostImage::decode_within(path, max_side, max_pixels)?;
        if matches!(
            img.color(),
            image::ColorType::Rgb32F | image::ColorType::Rgba32F
        ) {
            let f = img.to_rgba32f();
            return Ok(HostImage {
                width: f.width(),
                height: f.height(),
                data: f.pixels().map(|p| p.0.map(f64::from)).collect(),
            });
        }
        HostImage::from_decoded(img)
            .map(|(i, _)| i)
            .map_err(|why| ImageIoError::Read {
                path: path.display().to_string(),
                why,
            })
    }

    /// How many frames an image file holds: a GIF's frame count, 1 for every other format.
    pub fn frame_count(path: &Path) -> Result<usize, ImageIoError> {
        use image::AnimationDecoder;
        if !path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("gif"))
        {
            return Ok(1);
        }
        let rerr = |why: String| ImageIoError::Read {
            path: path.display().to_string(),
            why,
        };
        let file = std::fs::File::open(path).map_err(|e| rerr(e.to_string()))?;
        let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(file))
            .map_err(|e| rerr(e.to_string()))?;
        let mut n = 0;
        for f in dec.into_frames() {
            f.map_err(|e| rerr(e.to_string()))?;
            n += 1;
        }
        Ok(n)
    }

    /// Loads a PNG (or anything `image` reads), 8 or 16 bits, as RGBA values in [0,1]; a float
    /// file (OpenEXR) as its f32 values; within the default size limits
    /// ([`crate::precision::Limits::DEFAULT`]).
    pub fn load(path: &Path) -> Result<HostImage, ImageIoError> {
        Self::load_kind(path).map(|(img, _)| img)
    }

    /// [`HostImage::load`], and whether the file held float samples. Float samples are read
    /// as f32 (no detour through 16 bits) and must be finite and within
    /// ±[`crate::arith::FLOAT_PIXEL_LIMIT`]; integer samples become values in [0,1].
    pub fn load_kind(path: &Path) -> Result<(HostImage, bool), ImageIoError> {
        let l = crate::precision::Limits::DEFAULT;
        HostImage::load_kind_within(path, l.max_side, l.max_pixels)
    }

    fn from_decoded(img: image::DynamicImage) -> Result<(HostImage, bool), String> {
        if matches!(
            img.color(),
            image::ColorType::Rgb32F | image::ColorType::Rgba32F
        ) {
            let rgba = img.to_rgba32f();
            let (w, h) = rgba.dimensions();
            let mut data = crate::image::try_vec(w as usize * h as usize, [0.0; 4])?;
            for ((x, y, p), slot) in rgba.enumerate_pixels().zip(data.iter_mut()) {
                let v = p.0.map(f64::from);
                for (c, &x_c) in v.iter().enumerate() {
                    crate::arith::check_float_pixel(x_c)
                        .map_err(|m| format!("pixel ({x}, {y}) component {c}: {m}"))?;
                }
                *slot = v;
            }
            return Ok((
                HostImage {
                    width: w,
                    height: h,
                    data,
                },
                true,
            ));
        }
        let rgba = img.to_rgba16();
        let (w, h) = rgba.dimensions();
        let data = rgba
            .pixels()
            .map(|p| p.0.map(|c| c as f64 / 65535.0))
            .collect();
        Ok((
            HostImage {
                width: w,
                height: h,
                data,
            },
            false,
        ))
    }

    /// Writes the image in the format its extension names ([`crate::files::ImageFormat`]):
    /// PNG or TIFF of `bits` (8 or 16) per channel, values clamped to [0, 1], or OpenEXR (f32,
    /// unclamped). The file is written through a [`crate::files::Staged`] temporary and renamed,
    /// so a failure (a full disk, a signal) never leaves a partial file, and an unsupported
    /// extension is refused before anything is written.
    pub fn save(&self, path: &Path, bits: u8) -> Result<(), ImageIoError> {
        use crate::files::{ImageFormat, Staged};
        let werr = |why: String| ImageIoError::Write {
            path: path.display().to_string(),
            why,
        };
        let format = ImageFormat::of_still(path).map_err(werr)?;
        let staged = Staged::new(path).map_err(werr)?;
        let fmt = match format {
            ImageFormat::Exr => image::ImageFormat::OpenExr,
            ImageFormat::Tiff => image::ImageFormat::Tiff,
            _ => image::ImageFormat::Png,
        };
        let tmp = staged.path();
        let result = if format == ImageFormat::Exr {
            let buf = image::Rgba32FImage::from_fn(self.width, self.height, |x, y| {
                image::Rgba(self.at(x, y).map(|v| v as f32))
            });
            image::DynamicImage::ImageRgba32F(buf).save_with_format(tmp, fmt)
        } else if bits == 16 {
            let buf = image::ImageBuffer::<image::Rgba<u16>, _>::from_fn(
                self.width,
                self.height,
                |x, y| {
                    image::Rgba(
                        self.at(x, y)
                            .map(|v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16),
                    )
                },
            );
            buf.save_with_format(tmp, fmt)
        } else {
            let buf = image::RgbaImage::from_fn(self.width, self.height, |x, y| {
                image::Rgba(
                    self.at(x, y)
                        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8),
                )
            });
            buf.save_with_format(tmp, fmt)
        };
        result.map_err(|e| werr(e.to_string()))?;
        staged.commit().map_err(werr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A refilled image is the filled image, in the old buffer only when the size matches
    /// (larger than one parallel chunk, so that every chunk is checked).
    #[test]
    fn a_host_image_debugs_short() {
        let mut i = HostImage::new(70, 30);
        i.data[1] = [1.0, 0.5, 2.0 / 255.0, 1.0];
        let text = format!("{i:?}");
        assert!(
            text.starts_with("HostImage 70×30, 8-bit codes of the top-left 4×4:"),
            "{text}"
        );
        assert!(text.contains("[0 0 0 0] [255 0.5 2 255]"), "{text}");
        assert!(text.lines().count() == 6 && text.len() < 400, "{text}");
    }

    #[test]
    fn a_refilled_image_is_a_filled_one() {
        let (w, h) = (300u32, 70u32);
        let mut old = Image::filled(w, h, Slot::Fb, [1u16, 2, 3, 4]);
        old.data[w as usize * h as usize - 1] = [9; 4];
        let buffer = old.data.as_ptr();
        let img = Image::refilled(Some(old), w, h, Slot::Transfer, [5, 6, 7, 8]).unwrap();
        let want = Image::filled(w, h, Slot::Transfer, [5u16, 6, 7, 8]);
        assert_eq!((img.width, img.height, img.slot), (w, h, Slot::Transfer));
        assert!(img.data == want.data);
        assert_eq!(img.data.as_ptr(), buffer, "the same size reuses the buffer");
        // Another size (the same pixel count, transposed) is a new image of that size.
        let other = Image::refilled(Some(img), h, w, Slot::Transfer, [0; 4]).unwrap();
        assert_eq!((other.width, other.height), (h, w));
        assert!(other.data.iter().all(|&p| p == [0; 4]));
        assert_eq!(other.data.len(), (w * h) as usize);
    }

    #[test]
    fn png_round_trip_8_and_16_bit() {
        let dir = std::env::temp_dir().join(format!("fixedpipe-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut img = HostImage::new(3, 2);
        img.data[1] = [1.0, 0.5, 0.25, 1.0];
        img.data[5] = [0.0, 1.0 / 255.0, 1.0, 0.0];
        for bits in [8u8, 16] {
            let p = dir.join(format!("t{bits}.png"));
            img.save(&p, bits).unwrap();
            let back = HostImage::load(&p).unwrap();
            let lsb = if bits == 8 {
                1.0 / 255.0
            } else {
                1.0 / 65535.0
            };
            for (a, b) in img.data.iter().zip(&back.data) {
                for c in 0..4 {
                    assert!(
                        (a[c] - b[c]).abs() <= 0.5 * lsb + 1e-12,
                        "{bits}: {a:?} {b:?}"
                    );
                }
            }
        }
        // A missing directory is an error, and leaves nothing behind.
        assert!(img.save(&dir.join("no/such/dir/x.png"), 8).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
