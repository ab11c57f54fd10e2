//! PNG export of a grid: free white, occupied black, unknown grey, north (+y) up.

use super::{is_free, is_occupied, OccupancyGrid};
use thiserror::Error;

/// The PNG encoder failed.
#[derive(Debug, Error)]
#[error("PNG encoding failed: {0}")]
pub struct PngError(#[from] png::EncodingError);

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
}

#[cfg(test)]
mod tests {
    use crate::geometry::Point2;
    use crate::grid::{Cell, OccupancyGrid};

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
}
