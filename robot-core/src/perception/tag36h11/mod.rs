//! The tag36h11 family: its 587 codewords and the layout of their 36 bits on the tag, so that
//! the simulator can draw real tags and tests can check what the detector reads.
//!
//! The codewords, in `codes`, are the AprilRobotics library's (`tag36h11.c`, BSD-2-Clause,
//! © The Regents of the University of Michigan), copied as data: a tag is only a tag36h11 if its
//! bits are these.

mod codes;

use codes::CODES;

/// How many codes the family has: the largest ID is one less.
pub const CODE_COUNT: u32 = 587;

/// Cells across the whole tag, white border included (the library's `total_width`).
pub const TOTAL_CELLS: usize = 10;

/// Cells across the black border's outside edge (the library's `width_at_border`): the tag's
/// size in a pose estimate is this square's edge.
pub const BORDER_CELLS: usize = 8;

/// The first quarter of the data bits, `(x, y)` in cells from the black border's top-left
/// corner; the other three quarters are this one turned by 90°, 180° and 270° clockwise.
const FIRST_QUARTER: [(usize, usize); 9] = [
    (1, 1),
    (2, 1),
    (3, 1),
    (4, 1),
    (5, 1),
    (2, 2),
    (3, 2),
    (4, 2),
    (3, 3),
];

/// The codeword of `id`, if the family has it.
pub fn code(id: u32) -> Option<u64> {
    CODES.get(id as usize).copied()
}

/// The tag `id` as cells, `cells[y][x]` true where white, the white border included (row 0 is
/// the top as the tag is printed).
pub fn cells(id: u32) -> Option<[[bool; TOTAL_CELLS]; TOTAL_CELLS]> {
    let code = code(id)?;
    let mut cells = [[false; TOTAL_CELLS]; TOTAL_CELLS];
    for (i, row) in cells.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = i == 0 || j == 0 || i == TOTAL_CELLS - 1 || j == TOTAL_CELLS - 1;
        }
    }
    let last = BORDER_CELLS - 1;
    for bit in 0..36 {
        let (mut x, mut y) = FIRST_QUARTER[bit % 9];
        for _ in 0..bit / 9 {
            (x, y) = (last - y, x);
        }
        if code >> (35 - bit) & 1 == 1 {
            // One cell of white border before the black one.
            cells[y + 1][x + 1] = true;
        }
    }
    Some(cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_family_has_587_distinct_codes_at_least_11_bits_apart() {
        for (i, a) in CODES.iter().enumerate() {
            for b in &CODES[i + 1..] {
                assert!((a ^ b).count_ones() >= 11, "{a:#x} and {b:#x}");
            }
        }
        assert_eq!(code(CODE_COUNT), None);
    }

    #[test]
    fn a_tag_has_a_white_border_around_a_black_one() {
        let cells = cells(0).expect("tag 0");
        let (first, last) = (0, TOTAL_CELLS - 1);
        for (k, row) in cells.iter().enumerate() {
            assert!(cells[first][k] && cells[last][k] && row[first] && row[last]);
            if (1..last).contains(&k) {
                assert!(!cells[1][k] && !cells[last - 1][k] && !row[1] && !row[last - 1]);
            }
        }
        let white = cells.iter().flatten().filter(|&&c| c).count();
        let data_white = code(0).expect("code").count_ones() as usize;
        assert_eq!(white, 36 + data_white);
    }
}
