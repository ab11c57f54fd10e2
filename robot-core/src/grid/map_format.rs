//! The course's `.map` text format, byte-compatible with its `OccupancyGrid::saveToFile`:
//! a header `origin_x origin_y width height meters_per_cell` (numbers as C++ `ostream` prints a
//! double), then `height` lines of `width` integers, each followed by a space, row 0 first.

use super::{GridError, OccupancyGrid, MAX_CELLS};
use crate::geometry::Point2;
use std::fmt::Write as _;
use thiserror::Error;

/// A `.map` text that could not be read, with the 1-based line it failed on.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {kind}")]
pub struct MapParseError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub kind: MapParseErrorKind,
}

/// What was wrong with a `.map` text.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapParseErrorKind {
    /// The text is empty.
    #[error("empty file, expected the header `origin_x origin_y width height meters_per_cell`")]
    Empty,
    /// The header does not have five fields.
    #[error("header has {0} fields, expected `origin_x origin_y width height meters_per_cell`")]
    HeaderFields(usize),
    /// A header field is not a number of the right kind.
    #[error("header field {field} is `{token}`, expected {expected}")]
    HeaderField {
        /// The field's name.
        field: &'static str,
        /// The text found.
        token: String,
        /// What it should be.
        expected: &'static str,
    },
    /// The header describes an impossible grid.
    #[error(transparent)]
    Geometry(#[from] GridError),
    /// A cell value is not an integer.
    #[error("value {column} is `{token}`, not an integer")]
    NotAnInteger {
        /// 1-based position in the row.
        column: usize,
        /// The text found.
        token: String,
    },
    /// A cell value is an integer outside the i8 range.
    #[error("value {column} is {token}, outside −128…127")]
    OutOfRange {
        /// 1-based position in the row.
        column: usize,
        /// The text found.
        token: String,
    },
    /// A row has the wrong number of cells.
    #[error("row has {found} cells, expected {expected}")]
    RowLength {
        /// The header's width.
        expected: usize,
        /// Cells on this line.
        found: usize,
    },
    /// The text ends before all rows.
    #[error("file ends after {found} of {expected} rows")]
    MissingRows {
        /// The header's height.
        expected: usize,
        /// Rows read.
        found: usize,
    },
    /// Something other than blank lines follows the last row.
    #[error("unexpected data after the last row")]
    TrailingData,
}

fn err(line: usize, kind: MapParseErrorKind) -> MapParseError {
    MapParseError { line, kind }
}

impl OccupancyGrid {
    /// Reads the `.map` text format.
    pub fn from_map_str(text: &str) -> Result<Self, MapParseError> {
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        let (_, header) = lines.next().ok_or(err(1, MapParseErrorKind::Empty))?;
        let fields: Vec<&str> = header.split_whitespace().collect();
        if fields.len() != 5 {
            return Err(err(1, MapParseErrorKind::HeaderFields(fields.len())));
        }
        let float = |i: usize, field: &'static str| {
            fields[i].parse::<f64>().map_err(|_| {
                err(
                    1,
                    MapParseErrorKind::HeaderField {
                        field,
                        token: fields[i].to_owned(),
                        expected: "a number",
                    },
                )
            })
        };
        let count = |i: usize, field: &'static str| {
            fields[i].parse::<u64>().map_err(|_| {
                err(
                    1,
                    MapParseErrorKind::HeaderField {
                        field,
                        token: fields[i].to_owned(),
                        expected: "a whole number",
                    },
                )
            })
        };
        let origin = Point2::new(float(0, "origin_x")?, float(1, "origin_y")?);
        let (width, height) = (count(2, "width")?, count(3, "height")?);
        let resolution_m = float(4, "meters_per_cell")?;
        OccupancyGrid::check_geometry(width, height, resolution_m, origin)
            .map_err(|e| err(1, e.into()))?;
        let (width, height) = (width as usize, height as usize);
        debug_assert!(width * height <= MAX_CELLS);

        // Each cell takes at least two bytes of text: a header cannot reserve more than the
        // text could fill.
        let mut cells = Vec::with_capacity((width * height).min(text.len() / 2));
        for row in 0..height {
            let (line_no, line) = lines.next().ok_or(err(
                row + 2,
                MapParseErrorKind::MissingRows {
                    expected: height,
                    found: row,
                },
            ))?;
            let before = cells.len();
            for (column, token) in line.split_whitespace().enumerate() {
                if column >= width {
                    return Err(err(
                        line_no,
                        MapParseErrorKind::RowLength {
                            expected: width,
                            found: line.split_whitespace().count(),
                        },
                    ));
                }
                let value = token.parse::<i8>().map_err(|_| {
                    let digits = token.strip_prefix(['-', '+']).unwrap_or(token);
                    let (column, token) = (column + 1, token.to_owned());
                    let kind = if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
                        MapParseErrorKind::OutOfRange { column, token }
                    } else {
                        MapParseErrorKind::NotAnInteger { column, token }
                    };
                    err(line_no, kind)
                })?;
                cells.push(value);
            }
            if cells.len() - before != width {
                return Err(err(
                    line_no,
                    MapParseErrorKind::RowLength {
                        expected: width,
                        found: cells.len() - before,
                    },
                ));
            }
        }
        if let Some((line_no, _)) = lines.find(|(_, l)| !l.trim().is_empty()) {
            return Err(err(line_no, MapParseErrorKind::TrailingData));
        }
        // The geometry was checked above and every row has `width` cells.
        Ok(OccupancyGrid {
            width,
            height,
            resolution_m,
            origin,
            cells,
        })
    }

    /// Writes the `.map` text format, byte for byte as the course's C++ writes it.
    pub fn to_map_string(&self) -> String {
        // Up to 5 bytes per cell ("-127 ").
        let mut out = String::with_capacity(self.cells.len() * 5 + 64);
        let _ = writeln!(
            out,
            "{} {} {} {} {}",
            format_c_double(self.origin.x),
            format_c_double(self.origin.y),
            self.width,
            self.height,
            format_c_double(self.resolution_m)
        );
        for row in self.cells.chunks(self.width) {
            for &v in row {
                let _ = write!(out, "{v} ");
            }
            out.push('\n');
        }
        out
    }
}

/// Formats a double as a default C++ `ostream` does (`%g`, six significant digits).
pub fn format_c_double(v: f64) -> String {
    const PRECISION: i32 = 6;
    if v == 0.0 {
        return if v.is_sign_negative() { "-0" } else { "0" }.to_owned();
    }
    if !v.is_finite() {
        return if v.is_nan() {
            "nan".to_owned()
        } else if v > 0.0 {
            "inf".to_owned()
        } else {
            "-inf".to_owned()
        };
    }
    let scientific = format!("{:.*e}", (PRECISION - 1) as usize, v);
    let (mantissa, exponent) = scientific
        .split_once('e')
        .unwrap_or((scientific.as_str(), "0"));
    let exponent: i32 = exponent.parse().unwrap_or(0);
    if (-4..PRECISION).contains(&exponent) {
        let decimals = (PRECISION - 1 - exponent) as usize;
        strip_zeros(&format!("{v:.decimals$}")).to_owned()
    } else {
        let sign = if exponent < 0 { '-' } else { '+' };
        format!(
            "{}e{sign}{:02}",
            strip_zeros(mantissa),
            exponent.unsigned_abs()
        )
    }
}

fn strip_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    #[test]
    fn c_double_formatting_matches_printf_g() {
        for (v, s) in [
            (-5.0, "-5"),
            (-7.5, "-7.5"),
            (0.05, "0.05"),
            (0.025, "0.025"),
            (-10.0, "-10"),
            (123456.0, "123456"),
            (1234567.0, "1.23457e+06"),
            (0.0001, "0.0001"),
            (0.00001234, "1.234e-05"),
            (1.0 / 3.0, "0.333333"),
            (-0.1, "-0.1"),
            (999999.5, "1e+06"),
            (0.0, "0"),
        ] {
            assert_eq!(format_c_double(v), s, "{v}");
        }
    }

    #[test]
    fn small_map_round_trips_byte_for_byte() {
        let text = "-0.5 -7.5 3 2 0.05\n0 -127 127 \n5 -3 0 \n";
        let grid = OccupancyGrid::from_map_str(text).expect("valid map");
        assert_eq!(grid.width(), 3);
        assert_eq!(grid.get(Cell::new(2, 0)), Some(127));
        assert_eq!(grid.get(Cell::new(0, 1)), Some(5));
        assert_eq!(grid.to_map_string(), text);
    }

    fn parse_error(text: &str) -> MapParseError {
        OccupancyGrid::from_map_str(text).expect_err("malformed map must be rejected")
    }

    #[test]
    fn malformed_maps_name_the_line() {
        assert_eq!(parse_error("").kind, MapParseErrorKind::Empty);
        assert_eq!(
            parse_error("0 0 2 2\n").kind,
            MapParseErrorKind::HeaderFields(4)
        );
        let e = parse_error("0 0 2 2 0.1\n1 2 \n3 \n");
        assert_eq!(e.line, 3);
        assert!(matches!(
            e.kind,
            MapParseErrorKind::RowLength { found: 1, .. }
        ));
        let e = parse_error("0 0 2 2 0.1\n1 2 \n3 4 5\n");
        assert_eq!(e.line, 3);
        assert!(matches!(
            e.kind,
            MapParseErrorKind::RowLength { found: 3, .. }
        ));
        let e = parse_error("0 0 2 2 0.1\n1 x \n3 4\n");
        assert_eq!(e.line, 2);
        assert!(matches!(
            e.kind,
            MapParseErrorKind::NotAnInteger { column: 2, .. }
        ));
        let e = parse_error("0 0 2 2 0.1\n1 2\n3 128\n");
        assert_eq!(e.line, 3);
        assert_eq!(
            e.kind,
            MapParseErrorKind::OutOfRange {
                column: 2,
                token: "128".into()
            }
        );
        for token in ["-129", "99999999999999999999", "+300"] {
            let e = parse_error(&format!("0 0 2 2 0.1\n1 2\n{token} 0\n"));
            assert!(
                matches!(e.kind, MapParseErrorKind::OutOfRange { column: 1, .. }),
                "{token}: {e}"
            );
        }
        assert!(matches!(
            parse_error("0 0 2 2 0.1\n1 2\n1.5 0\n").kind,
            MapParseErrorKind::NotAnInteger { .. }
        ));
        let e = parse_error("0 0 2 3 0.1\n1 2\n3 4\n");
        assert_eq!(e.line, 4);
        assert!(matches!(
            e.kind,
            MapParseErrorKind::MissingRows { found: 2, .. }
        ));
        assert_eq!(
            parse_error("0 0 1 1 0.1\n1\n\n7\n"),
            MapParseError {
                line: 4,
                kind: MapParseErrorKind::TrailingData
            }
        );
    }

    #[test]
    fn absurd_headers_are_rejected_before_allocating() {
        for header in [
            "0 0 100000000 100000000 0.05",
            "0 0 0 10 0.05",
            "0 0 18446744073709551615 2 0.05",
            "0 0 10 10 0",
            "0 0 10 10 -0.05",
            "0 0 10 10 nan",
            "0 0 10 10 0.00001",
            "0 0 10 10 2",
            "inf 0 10 10 0.05",
        ] {
            let e = parse_error(&format!("{header}\n"));
            assert_eq!(e.line, 1, "{header}");
            assert!(
                matches!(e.kind, MapParseErrorKind::Geometry(_)),
                "{header}: {e}"
            );
        }
        assert!(matches!(
            parse_error("0 0 -3 10 0.05\n").kind,
            MapParseErrorKind::HeaderField { field: "width", .. }
        ));
        assert!(matches!(
            parse_error("0 zero 3 10 0.05\n").kind,
            MapParseErrorKind::HeaderField {
                field: "origin_y",
                ..
            }
        ));
    }

    #[test]
    fn trailing_blank_lines_are_accepted() {
        let grid = OccupancyGrid::from_map_str("0 0 1 1 0.1\n-4 \n\n  \n").expect("valid map");
        assert_eq!(grid.cells(), &[-4]);
    }
}
