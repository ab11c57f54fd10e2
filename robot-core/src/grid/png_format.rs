//! Grids as PNG images: free white, occupied black, unknown grey, north (+y) up. Written for
//! viewing; read so a drawn image can be a simulator world.

use super::{is_free, is_occupied, GridError, OccupancyGrid};
use crate::geometry::Point2;
use thiserror::Error;

/// The PNG encoder failed.
#[derive(Debug, Error)]
#[error("PNG encoding failed: {0}")]
pub struct PngError(#[from] png::EncodingError);

/// A PNG could not be read as a grid.
#[derive(Debug, Error)]
pub enum PngReadError {
    /// Not a PNG, or a corrupt one.
    #[error("not a readable PNG: {0}")]
    Decode(#[from] png::DecodingError),
    /// A palette (`PLTE`) that is not whole RGB entries, which the PNG spec forbids.
    #[error("the palette has {0} bytes, not a whole number of RGB entries")]
    Palette(usize),
    /// A pixel format other than 8-bit grey, grey+alpha, RGB or RGBA.
    #[error("unsupported PNG pixel format {0:?} at {1:?} (use 8-bit grey or RGB)")]
    Format(png::ColorType, png::BitDepth),
    /// The image's size or the given resolution or origin make no grid.
    #[error(transparent)]
    Grid(#[from] GridError),
}

/// Pixels darker than this are obstacles; lighter than [`FREE_ABOVE`] free; between, unknown.
const OCCUPIED_BELOW: u8 = 100;
const FREE_ABOVE: u8 = 200;

/// Grey level of unknown cells.
const UNKNOWN_GREY: u8 = 128;

impl OccupancyGrid {
    /// The grid as an 8-bit greyscale PNG, one pixel per cell.
    pub fn to_png(&self) -> Result<Vec<u8>, PngError> {
        let mut pixels = Vec::with_capacity(self.cells().len());
        // PNG rows go top-down; grid row 0 is the lowest y.
        for row in self.cells().chunks(self.width()).rev() {
            pixels.extend(row.iter().map(|&v| {
                if is_occupied(v) {
                    0
                } else if is_free(v) {
                    255
                } else {
                    UNKNOWN_GREY
                }
            }));
        }
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width() as u32, self.height() as u32);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&pixels)?;
        writer.finish()?;
        Ok(out)
    }

    /// Reads a PNG as a grid of `resolution_m` per pixel with its lower-left corner at `origin`:
    /// dark pixels occupied, light ones free, mid-grey unknown.
    pub fn from_png(bytes: &[u8], resolution_m: f64, origin: Point2) -> Result<Self, PngReadError> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info()?;
        // png 0.18.1 panics expanding such a palette (image-rs/image-png#694): refuse it first.
        if let Some(len) = reader.info().palette.as_ref().map(|p| p.len()) {
            if len % 3 != 0 {
                return Err(PngReadError::Palette(len));
            }
        }
        let (width, height) = (reader.info().width as usize, reader.info().height as usize);
        // Check the size before allocating the frame buffer.
        let mut grid = OccupancyGrid::new(width, height, resolution_m, origin)?;
        let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
        let info = reader.next_frame(&mut buf)?;
        let channels = match (info.color_type, info.bit_depth) {
            (png::ColorType::Grayscale, png::BitDepth::Eight) => 1,
            (png::ColorType::GrayscaleAlpha, png::BitDepth::Eight) => 2,
            (png::ColorType::Rgb, png::BitDepth::Eight) => 3,
            (png::ColorType::Rgba, png::BitDepth::Eight) => 4,
            (c, d) => return Err(PngReadError::Format(c, d)),
        };
        for (row, line) in buf.chunks(info.line_size).take(height).enumerate() {
            // PNG rows go top-down; grid row 0 is the lowest y.
            let y = height - 1 - row;
            for x in 0..width {
                let px = &line[x * channels..(x + 1) * channels];
                let grey = if channels >= 3 {
                    ((u16::from(px[0]) * 3 + u16::from(px[1]) * 6 + u16::from(px[2])) / 10) as u8
                } else {
                    px[0]
                };
                grid.cells_mut()[y * width + x] = if grey < OCCUPIED_BELOW {
                    100
                } else if grey > FREE_ABOVE {
                    -100
                } else {
                    0
                };
            }
        }
        Ok(grid)
    }
}

#[cfg(test)]
mod tests {
    use crate::geometry::Point2;
    use crate::grid::{Cell, OccupancyGrid};
    use flate2::write::ZlibEncoder;
    use flate2::Compression;
    use std::io::Write;

    #[test]
    fn png_has_grid_size_and_three_levels_with_north_up() {
        let mut grid = OccupancyGrid::new(3, 2, 0.1, Point2::default()).expect("valid grid");
        grid.set(Cell::new(0, 0), 100);
        grid.set(Cell::new(1, 0), -100);
        let bytes = grid.to_png().expect("encodes");
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().expect("valid png");
        let mut buf = vec![0; reader.output_buffer_size().expect("size")];
        let info = reader.next_frame(&mut buf).expect("frame");
        assert_eq!((info.width, info.height), (3, 2));
        // Top image row is grid row 1 (unknown); bottom row holds the occupied and free cells.
        assert_eq!(&buf[..6], &[128, 128, 128, 0, 255, 128]);
    }

    #[test]
    fn a_written_png_reads_back_as_the_same_grid() {
        let mut grid = OccupancyGrid::new(5, 3, 0.05, Point2::new(-1.0, 2.0)).expect("valid grid");
        grid.set(Cell::new(0, 0), 100);
        grid.set(Cell::new(4, 2), 100);
        grid.set(Cell::new(2, 1), -100);
        let back = OccupancyGrid::from_png(
            &grid.to_png().expect("encodes"),
            0.05,
            Point2::new(-1.0, 2.0),
        )
        .expect("decodes");
        assert_eq!(back.cells(), grid.cells());
    }

    /// Appends a PNG chunk: length, type, data, CRC.
    fn chunk(png: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        let mut crc = flate2::Crc::new();
        crc.update(kind);
        crc.update(data);
        png.extend_from_slice(&(data.len() as u32).to_be_bytes());
        png.extend_from_slice(kind);
        png.extend_from_slice(data);
        png.extend_from_slice(&crc.sum().to_be_bytes());
    }

    #[test]
    fn a_palette_of_partial_rgb_entries_is_refused_rather_than_panicking() {
        // fuzz/run map_png's finding: an indexed PNG (here 2×2) whose PLTE chunk is four RGB
        // entries and one byte.
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        chunk(&mut png, b"IHDR", &[0, 0, 0, 2, 0, 0, 0, 2, 8, 3, 0, 0, 0]);
        let palette = [0, 0, 0, 26, 255, 255, 128, 128, 128, 68, 200, 131, 154];
        chunk(&mut png, b"PLTE", &palette);
        let mut rows = ZlibEncoder::new(Vec::new(), Compression::default());
        rows.write_all(&[0, 0, 1, 0, 2, 3]).expect("in memory");
        chunk(&mut png, b"IDAT", &rows.finish().expect("in memory"));
        chunk(&mut png, b"IEND", &[]);
        let err = OccupancyGrid::from_png(&png, 0.05, Point2::default());
        assert!(
            matches!(err, Err(super::PngReadError::Palette(13))),
            "{err:?}"
        );
    }

    #[test]
    fn garbage_is_not_a_png() {
        let err = OccupancyGrid::from_png(b"not a png at all", 0.05, Point2::default());
        assert!(matches!(err, Err(super::PngReadError::Decode(_))));
    }
}
