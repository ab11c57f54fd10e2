//! Camera frames from outside: PNG or JPEG bytes, decoded only when their size is one a camera
//! delivers, so a hostile header cannot make the decoder allocate gigabytes.

use std::io::Cursor;

use image::{DynamicImage, GrayImage, ImageError, ImageFormat, ImageReader, Limits, RgbImage};
use thiserror::Error;

use crate::camera::MAX_SIDE_PX;

/// The most a decode may allocate, bytes: an RGBA frame of the largest side.
pub const MAX_DECODE_BYTES: u64 = MAX_SIDE_PX as u64 * MAX_SIDE_PX as u64 * 4;

/// Why bytes are not a frame.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImageInputError {
    /// The bytes start like neither a PNG nor a JPEG.
    #[error("not a PNG or JPEG image")]
    Format,
    /// The header's size is empty or larger than a camera delivers.
    #[error("{format} image is {width} × {height} px; sides must be 1…{MAX_SIDE_PX}")]
    Size {
        /// "PNG" or "JPEG".
        format: &'static str,
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// Decoding would take more than the limits allow: [`MAX_SIDE_PX`] a side,
    /// [`MAX_DECODE_BYTES`] in all.
    #[error("{format} image needs more than {MAX_DECODE_BYTES} bytes to decode")]
    Memory {
        /// "PNG" or "JPEG".
        format: &'static str,
    },
    /// The file ends before the image does.
    #[error("{format} image is truncated")]
    Truncated {
        /// "PNG" or "JPEG".
        format: &'static str,
    },
    /// The decoder refused the data.
    #[error("{format} image is corrupt: {reason}")]
    Corrupt {
        /// "PNG" or "JPEG".
        format: &'static str,
        /// The decoder's words.
        reason: String,
    },
}

/// Decodes a PNG or JPEG (told apart by their first bytes). The size is read from the header
/// and checked before any pixel buffer exists; the decoder also runs under [`Limits`] of
/// [`MAX_SIDE_PX`] a side and [`MAX_DECODE_BYTES`].
pub fn load_image(bytes: &[u8]) -> Result<DynamicImage, ImageInputError> {
    let (format, name) = match image::guess_format(bytes) {
        Ok(ImageFormat::Png) => (ImageFormat::Png, "PNG"),
        Ok(ImageFormat::Jpeg) => (ImageFormat::Jpeg, "JPEG"),
        _ => return Err(ImageInputError::Format),
    };
    if !ends_whole(format, bytes) {
        // Both decoders return an image cut short without complaint, the rest filled in.
        return Err(ImageInputError::Truncated { format: name });
    }
    let reader = |limits: Limits| {
        let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
        reader.limits(limits);
        reader
    };
    let mut header_limits = Limits::no_limits();
    header_limits.max_alloc = Some(MAX_DECODE_BYTES);
    // PNG's decoder refuses a zero side as corrupt; IHDR says which side it was.
    let (width, height) = match png_header_size(bytes) {
        Some(size) if format == ImageFormat::Png => size,
        _ => reader(header_limits.clone())
            .into_dimensions()
            .map_err(|e| decode_error(name, e))?,
    };
    let sides = 1..=MAX_SIDE_PX;
    if !sides.contains(&width) || !sides.contains(&height) {
        return Err(ImageInputError::Size {
            format: name,
            width,
            height,
        });
    }
    if format == ImageFormat::Png && png_palette_is_partial(bytes) {
        return Err(ImageInputError::Corrupt {
            format: name,
            reason: "its palette (PLTE) is not whole RGB entries".into(),
        });
    }
    let mut limits = header_limits;
    limits.max_image_width = Some(MAX_SIDE_PX);
    limits.max_image_height = Some(MAX_SIDE_PX);
    reader(limits).decode().map_err(|e| decode_error(name, e))
}

/// The grey levels the AprilRobotics library sees: colour is reduced with the BT.601 weights a
/// JPEG's YCbCr uses, so a decoded JPEG gets back its own luma plane (the library's test reads
/// that plane). `DynamicImage::to_luma8` uses the Rec. 709 weights, a different grey.
pub fn to_grey(image: &DynamicImage) -> GrayImage {
    if let DynamicImage::ImageLuma8(grey) = image {
        return grey.clone();
    }
    if !image.color().has_color() {
        return image.to_luma8();
    }
    rgb_to_grey(&image.to_rgb8())
}

/// A colour frame's BT.601 grey (see [`to_grey`]): what the detector is given.
pub fn rgb_to_grey(rgb: &RgbImage) -> GrayImage {
    GrayImage::from_fn(rgb.width(), rgb.height(), |x, y| {
        let [r, g, b] = rgb.get_pixel(x, y).0.map(u32::from);
        let luma = (299 * r + 587 * g + 114 * b + 500) / 1000;
        image::Luma([u8::try_from(luma).unwrap_or(u8::MAX)])
    })
}

/// Width and height from the IHDR chunk, which the PNG standard puts first.
fn png_header_size(bytes: &[u8]) -> Option<(u32, u32)> {
    let ihdr = bytes.get(8..24)?;
    if &ihdr[4..8] != b"IHDR" {
        return None;
    }
    let word = |at: usize| u32::from_be_bytes([ihdr[at], ihdr[at + 1], ihdr[at + 2], ihdr[at + 3]]);
    Some((word(8), word(12)))
}

/// Whether a PLTE chunk's length is not a multiple of three, which the PNG standard forbids
/// and png 0.18.1 panics expanding (image-rs/image-png#694; found again by fuzzing here).
fn png_palette_is_partial(bytes: &[u8]) -> bool {
    let mut at = 8;
    while let Some(header) = bytes.get(at..at + 8) {
        let length = u32::from_be_bytes([header[0], header[1], header[2], header[3]]) as usize;
        if &header[4..8] == b"PLTE" && length % 3 != 0 {
            return true;
        }
        // Length, type, data and CRC.
        at = at.saturating_add(12).saturating_add(length);
    }
    false
}

/// Whether the file ends as a whole one does: a PNG with its IEND chunk, a JPEG with its
/// end-of-image marker (camera padding of zero bytes after it allowed).
fn ends_whole(format: ImageFormat, bytes: &[u8]) -> bool {
    if format == ImageFormat::Png {
        return bytes.ends_with(&[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82]);
    }
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    bytes[..end].ends_with(&[0xFF, 0xD9])
}

fn decode_error(format: &'static str, e: ImageError) -> ImageInputError {
    match e {
        ImageError::Limits(_) => ImageInputError::Memory { format },
        ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            ImageInputError::Truncated { format }
        }
        other => ImageInputError::Corrupt {
            format,
            reason: other.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Rgb, Rgba};

    /// A 6 × 4 gradient, encoded as `format`.
    fn encoded(format: ImageFormat) -> Vec<u8> {
        let image = DynamicImage::ImageRgb8(ImageBuffer::from_fn(6, 4, |x, y| {
            Rgb([(x * 40) as u8, (y * 60) as u8, 128])
        }));
        let mut bytes = Cursor::new(Vec::new());
        image.write_to(&mut bytes, format).expect("encodes");
        bytes.into_inner()
    }

    /// `png` with its IHDR size replaced and the chunk's CRC recomputed, so only the size is
    /// wrong.
    fn with_png_size(mut png: Vec<u8>, width: u32, height: u32) -> Vec<u8> {
        png[16..20].copy_from_slice(&width.to_be_bytes());
        png[20..24].copy_from_slice(&height.to_be_bytes());
        let mut crc = flate2::Crc::new();
        crc.update(&png[12..29]);
        png[29..33].copy_from_slice(&crc.sum().to_be_bytes());
        png
    }

    #[test]
    fn a_png_and_a_jpeg_decode_to_their_size() {
        for format in [ImageFormat::Png, ImageFormat::Jpeg] {
            let image = load_image(&encoded(format)).expect("decodes");
            assert_eq!((image.width(), image.height()), (6, 4), "{format:?}");
        }
    }

    #[test]
    fn a_huge_png_header_is_refused_before_decoding() {
        let bytes = with_png_size(encoded(ImageFormat::Png), 50_000, 50_000);
        assert_eq!(
            load_image(&bytes),
            Err(ImageInputError::Size {
                format: "PNG",
                width: 50_000,
                height: 50_000
            })
        );
    }

    #[test]
    fn a_huge_jpeg_header_is_refused_before_decoding() {
        let mut bytes = encoded(ImageFormat::Jpeg);
        // Baseline SOF0: marker, length, precision, then height and width.
        let sof = bytes
            .windows(2)
            .position(|w| w == [0xFF, 0xC0])
            .expect("a SOF0 segment");
        bytes[sof + 5..sof + 9].copy_from_slice(&[0xC3, 0x50, 0xC3, 0x50]);
        assert_eq!(
            load_image(&bytes),
            Err(ImageInputError::Size {
                format: "JPEG",
                width: 50_000,
                height: 50_000
            })
        );
    }

    #[test]
    fn a_zero_size_png_header_is_refused() {
        let bytes = with_png_size(encoded(ImageFormat::Png), 0, 4);
        let e = load_image(&bytes).expect_err("no pixels");
        assert_eq!(e.to_string(), "PNG image is 0 × 4 px; sides must be 1…8192");
    }

    #[test]
    fn a_frame_whose_pixels_need_more_than_the_budget_is_refused() {
        // 8192 × 8192 at 16-bit RGBA is 512 MiB: each side passes, the total does not.
        let small = DynamicImage::ImageRgba16(ImageBuffer::from_pixel(2, 2, Rgba([1u16; 4])));
        let mut png = Cursor::new(Vec::new());
        small.write_to(&mut png, ImageFormat::Png).expect("encodes");
        let bytes = with_png_size(png.into_inner(), 8192, 8192);
        assert_eq!(
            load_image(&bytes),
            Err(ImageInputError::Memory { format: "PNG" })
        );
    }

    #[test]
    fn truncated_files_are_refused() {
        for (format, name) in [(ImageFormat::Png, "PNG"), (ImageFormat::Jpeg, "JPEG")] {
            let bytes = encoded(format);
            for keep in [bytes.len() / 2, bytes.len() - 2] {
                let e = load_image(&bytes[..keep]).expect_err(name);
                assert_eq!(
                    e,
                    ImageInputError::Truncated { format: name },
                    "{keep} bytes"
                );
            }
        }
    }

    #[test]
    fn a_palette_of_partial_rgb_entries_is_refused_rather_than_panicking() {
        // fuzz/run image_input's finding, as map_png's before it: a 2 × 2 indexed PNG whose
        // PLTE chunk is four RGB entries and one byte.
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut chunk = |kind: &[u8; 4], data: &[u8]| {
            png.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let mut crc = flate2::Crc::new();
            crc.update(kind);
            crc.update(data);
            png.extend_from_slice(kind);
            png.extend_from_slice(data);
            png.extend_from_slice(&crc.sum().to_be_bytes());
        };
        chunk(b"IHDR", &[0, 0, 0, 2, 0, 0, 0, 2, 8, 3, 0, 0, 0]);
        chunk(
            b"PLTE",
            &[0, 0, 0, 26, 255, 255, 128, 128, 128, 68, 200, 131, 154],
        );
        let mut rows = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut rows, &[0, 0, 1, 0, 2, 3]).expect("in memory");
        chunk(b"IDAT", &rows.finish().expect("in memory"));
        chunk(b"IEND", &[]);
        let e = load_image(&png).expect_err("a partial palette");
        assert!(e.to_string().contains("palette"), "{e}");
    }

    #[test]
    fn bytes_that_are_no_image_are_refused() {
        for bytes in [&b""[..], b"P6 1 1 255 abc", b"GIF89a", &[0xFF, 0xD8]] {
            assert!(load_image(bytes).is_err(), "{bytes:?}");
        }
        assert_eq!(load_image(b"hello"), Err(ImageInputError::Format));
    }

    #[test]
    fn grey_is_the_jpeg_luma_of_a_colour() {
        let image = DynamicImage::ImageRgb8(ImageBuffer::from_pixel(1, 1, Rgb([200, 100, 50])));
        // 0.299 · 200 + 0.587 · 100 + 0.114 · 50 = 124.2
        assert_eq!(to_grey(&image).get_pixel(0, 0).0, [124]);
    }
}
