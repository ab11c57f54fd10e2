//! The search kernels behind [`super::Planner`]: A* on a radix heap, and jump point search
//! (Harabor & Grastien's no-corner-cutting rules) for the uniform-cost case.

use super::PlanError;
use crate::grid::NEIGHBOURS_8;
use std::f64::consts::SQRT_2;

/// The penalty of a cell the robot may not enter.
pub(super) const FORBIDDEN: f32 = f32::INFINITY;

/// Per-cell entry penalties on a grid padded with one forbidden cell all round, so that
/// neighbour lookups need no bounds checks. Indices here are padded indices.
#[derive(Debug, Clone)]
pub(super) struct CostGrid {
    width: usize,
    stride: usize,
    penalty: Vec<f32>,
}

impl CostGrid {
    /// A grid from the row-major penalties of a `width`-column grid.
    pub fn new(width: usize, height: usize, penalties: impl Iterator<Item = f32>) -> Self {
        let stride = width + 2;
        let penalty = vec![FORBIDDEN; stride * (height + 2)];
        let mut grid = Self {
            width,
            stride,
            penalty,
        };
        for (i, p) in penalties.enumerate() {
            let padded = grid.pad(i);
            grid.penalty[padded] = p;
        }
        grid
    }

    /// The padded index of an unpadded one.
    pub fn pad(&self, index: usize) -> usize {
        (index / self.width + 1) * self.stride + index % self.width + 1
    }

    /// The unpadded index of a padded one inside the grid.
    pub fn unpad(&self, padded: usize) -> usize {
        let (x, y) = self.xy(padded);
        y as usize * self.width + x as usize
    }

    /// The padded array's length.
    pub fn len(&self) -> usize {
        self.penalty.len()
    }

    fn xy(&self, padded: usize) -> (i64, i64) {
        (
            (padded % self.stride) as i64 - 1,
            (padded / self.stride) as i64 - 1,
        )
    }

    /// Whether the robot may enter the cell.
    pub fn passable(&self, padded: usize) -> bool {
        self.penalty[padded] != FORBIDDEN
    }

    fn offset(&self, dx: i64, dy: i64) -> isize {
        dy as isize * self.stride as isize + dx as isize
    }

    /// The padded indices of the 8 neighbours, with dx, dy.
    pub fn neighbour_offsets(&self) -> [(i64, i64, isize); 8] {
        NEIGHBOURS_8.map(|(dx, dy)| (dx, dy, self.offset(dx, dy)))
    }
}

fn step(i: usize, offset: isize) -> usize {
    i.wrapping_add_signed(offset)
}

/// A path found by a kernel: padded cell indices, each an 8-neighbour of the next.
pub(super) struct Found {
    pub cells: Vec<usize>,
    pub cost: f64,
    pub expansions: u64,
}

/// What a search needs besides the grid.
pub(super) struct Query {
    pub start: usize,
    pub goal: usize,
    pub corner_cutting: bool,
    pub budget: u64,
}

/// Node records and the open list, reused across queries: a stamp says whether a record is of
/// the current query (even: seen, odd: closed), so nothing is cleared between queries.
#[derive(Debug, Clone)]
pub(super) struct Scratch {
    nodes: Vec<Node>,
    generation: u32,
    open: RadixHeap,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    g: f64,
    parent: u32,
    stamp: u32,
}

const NO_PARENT: u32 = u32::MAX;

impl Scratch {
    pub fn new(cells: usize) -> Self {
        Self {
            nodes: vec![
                Node {
                    g: f64::INFINITY,
                    parent: NO_PARENT,
                    stamp: 0,
                };
                cells
            ],
            generation: 0,
            open: RadixHeap::default(),
        }
    }

    /// Starts a query: forgets the previous one and queues `start` at cost 0.
    fn begin(&mut self, start: usize) {
        self.open.clear();
        if self.generation >= u32::MAX - 2 {
            self.nodes.iter_mut().for_each(|n| n.stamp = 0);
            self.generation = 0;
        }
        self.generation += 2;
        self.nodes[start] = Node {
            g: 0.0,
            parent: NO_PARENT,
            stamp: self.generation,
        };
        self.open.push(0.0, start as u32);
    }

    fn g(&self, i: usize) -> f64 {
        let n = &self.nodes[i];
        if n.stamp & !1 == self.generation {
            n.g
        } else {
            f64::INFINITY
        }
    }

    fn is_closed(&self, i: usize) -> bool {
        self.nodes[i].stamp == self.generation + 1
    }

    fn close(&mut self, i: usize) {
        self.nodes[i].stamp = self.generation + 1;
    }

    /// Records a better g for `i` and queues it with priority `f`.
    fn relax(&mut self, i: usize, g: f64, parent: usize, f: f64) {
        self.nodes[i] = Node {
            g,
            parent: parent as u32,
            stamp: self.generation,
        };
        self.open.push(f, i as u32);
    }

    /// The chain of parents from the start to `goal`.
    fn trace(&self, goal: usize) -> Vec<usize> {
        let mut cells = vec![goal];
        let mut at = goal;
        while self.nodes[at].parent != NO_PARENT {
            at = self.nodes[at].parent as usize;
            cells.push(at);
        }
        cells.reverse();
        cells
    }
}

/// Octile distance in cells between padded indices.
fn octile(grid: &CostGrid, a: usize, b: usize) -> f64 {
    let ((ax, ay), (bx, by)) = (grid.xy(a), grid.xy(b));
    octile_dxdy((ax - bx).abs(), (ay - by).abs())
}

fn octile_dxdy(dx: i64, dy: i64) -> f64 {
    let (dx, dy) = (dx as f64, dy as f64);
    dx.max(dy) + (SQRT_2 - 1.0) * dx.min(dy)
}

/// A* with the octile heuristic, in cell units: each step costs its length in cells (1 or √2)
/// plus the entered cell's penalty (a ratio of distances, so the two terms add up).
pub(super) fn astar(grid: &CostGrid, scratch: &mut Scratch, q: &Query) -> Result<Found, PlanError> {
    let neighbours = grid.neighbour_offsets();
    let (gx, gy) = grid.xy(q.goal);
    scratch.begin(q.start);
    let mut expansions = 0;
    while let Some(i) = scratch.open.pop() {
        let i = i as usize;
        if scratch.is_closed(i) {
            continue;
        }
        let g = scratch.nodes[i].g;
        if i == q.goal {
            return Ok(Found {
                cells: scratch.trace(i),
                cost: g,
                expansions,
            });
        }
        if expansions >= q.budget {
            return Err(PlanError::BudgetExhausted { expansions });
        }
        expansions += 1;
        scratch.close(i);
        let (x, y) = grid.xy(i);
        for &(dx, dy, offset) in &neighbours {
            let n = step(i, offset);
            if !grid.passable(n) || scratch.is_closed(n) {
                continue;
            }
            let diagonal = dx != 0 && dy != 0;
            if diagonal
                && !q.corner_cutting
                && !(grid.passable(step(i, dx as isize)) && grid.passable(step(n, -dx as isize)))
            {
                continue;
            }
            let length = if diagonal { SQRT_2 } else { 1.0 };
            let candidate = g + length + f64::from(grid.penalty[n]);
            if candidate < scratch.g(n) {
                let h = octile_dxdy((x + dx - gx).abs(), (y + dy - gy).abs());
                scratch.relax(n, candidate, i, candidate + h);
            }
        }
    }
    Err(PlanError::Unreachable)
}

/// Jump point search over uniform costs, diagonal moves only past two free orthogonal
/// cells. Expands only jump points, so far fewer nodes go through the open list than in A*.
pub(super) fn jps(grid: &CostGrid, scratch: &mut Scratch, q: &Query) -> Result<Found, PlanError> {
    scratch.begin(q.start);
    let mut expansions = 0;
    let mut directions = Vec::with_capacity(8);
    let jump = Jump { grid, goal: q.goal };
    while let Some(i) = scratch.open.pop() {
        let i = i as usize;
        if scratch.is_closed(i) {
            continue;
        }
        let node = scratch.nodes[i];
        if i == q.goal {
            return Ok(Found {
                cells: fill_lines(grid, &scratch.trace(i)),
                cost: node.g,
                expansions,
            });
        }
        if expansions >= q.budget {
            return Err(PlanError::BudgetExhausted { expansions });
        }
        expansions += 1;
        scratch.close(i);
        successor_directions(grid, i, node.parent, &mut directions);
        for &(dx, dy) in &directions {
            let jumped = if dx != 0 && dy != 0 {
                jump.diagonal(i, dx, dy)
            } else {
                jump.straight(i, dx, dy)
            };
            let Some((j, steps)) = jumped else { continue };
            if scratch.is_closed(j) {
                continue;
            }
            let length = if dx != 0 && dy != 0 { SQRT_2 } else { 1.0 };
            let candidate = node.g + f64::from(steps) * length;
            if candidate < scratch.g(j) {
                let f = candidate + octile(grid, j, q.goal);
                scratch.relax(j, candidate, i, f);
            }
        }
    }
    Err(PlanError::Unreachable)
}

/// The directions worth searching from `i` given where it was reached from.
fn successor_directions(grid: &CostGrid, i: usize, parent: u32, out: &mut Vec<(i64, i64)>) {
    out.clear();
    if parent == NO_PARENT {
        out.extend_from_slice(&NEIGHBOURS_8);
        return;
    }
    let ((x, y), (px, py)) = (grid.xy(i), grid.xy(parent as usize));
    let (dx, dy) = ((x - px).signum(), (y - py).signum());
    if dx != 0 && dy != 0 {
        out.extend_from_slice(&[(dx, 0), (0, dy), (dx, dy)]);
        return;
    }
    out.push((dx, dy));
    // A side cell is forced when the cell behind it is blocked: the parent could not have
    // stepped there diagonally.
    let back = grid.offset(-dx, -dy);
    for (sx, sy) in [(dy, dx), (-dy, -dx)] {
        let side = grid.offset(sx, sy);
        if !grid.passable(step(step(i, back), side)) && grid.passable(step(i, side)) {
            out.push((sx, sy));
            out.push((dx + sx, dy + sy));
        }
    }
}

/// The jumps of one search: from a cell in a direction to the next jump point, as the cell
/// and the steps taken to it.
struct Jump<'a> {
    grid: &'a CostGrid,
    goal: usize,
}

impl Jump<'_> {
    /// Steps from `i` along a straight direction until a jump point, the goal, or a wall.
    fn straight(&self, mut i: usize, dx: i64, dy: i64) -> Option<(usize, u32)> {
        let grid = self.grid;
        let forward = grid.offset(dx, dy);
        let (left, right) = (grid.offset(dy, dx), grid.offset(-dy, -dx));
        let mut steps = 0;
        loop {
            let next = step(i, forward);
            if !grid.passable(next) {
                return None;
            }
            steps += 1;
            if next == self.goal {
                return Some((next, steps));
            }
            let forced = (!grid.passable(step(i, left)) && grid.passable(step(next, left)))
                || (!grid.passable(step(i, right)) && grid.passable(step(next, right)));
            if forced {
                return Some((next, steps));
            }
            i = next;
        }
    }

    /// Steps from `i` diagonally until a cell from which a straight jump finds something.
    fn diagonal(&self, mut i: usize, dx: i64, dy: i64) -> Option<(usize, u32)> {
        let grid = self.grid;
        let (horizontal, vertical) = (grid.offset(dx, 0), grid.offset(0, dy));
        let diagonal = grid.offset(dx, dy);
        let mut steps = 0;
        loop {
            let next = step(i, diagonal);
            if !(grid.passable(next)
                && grid.passable(step(i, horizontal))
                && grid.passable(step(i, vertical)))
            {
                return None;
            }
            steps += 1;
            if next == self.goal
                || self.straight(next, dx, 0).is_some()
                || self.straight(next, 0, dy).is_some()
            {
                return Some((next, steps));
            }
            i = next;
        }
    }
}

/// Expands a chain of jump points into every cell on the straight or diagonal lines between.
fn fill_lines(grid: &CostGrid, jump_points: &[usize]) -> Vec<usize> {
    let mut cells = vec![jump_points[0]];
    for pair in jump_points.windows(2) {
        let ((ax, ay), (bx, by)) = (grid.xy(pair[0]), grid.xy(pair[1]));
        let offset = grid.offset((bx - ax).signum(), (by - ay).signum());
        let mut at = pair[0];
        while at != pair[1] {
            at = step(at, offset);
            cells.push(at);
        }
    }
    cells
}

/// The open list: a monotone radix heap (Ahuja et al.) on f rounded to f32, whose bit
/// patterns order like the non-negative numbers they encode. Amortised constant time per
/// operation where a binary heap pays log n; equal keys come out last in, first out, which
/// favours the deepest node on a plateau of equal f. Rounding f to 24 bits reorders only keys
/// within a relative 6e-8 of each other.
#[derive(Debug, Clone)]
struct RadixHeap {
    last: u32,
    len: usize,
    /// Bucket b > 0 holds keys whose highest bit differing from `last` is bit b − 1; bucket 0
    /// holds keys equal to `last`. Non-negative f32 patterns never differ in bit 31.
    buckets: [Vec<(u32, u32)>; 32],
    /// Bit b set when bucket b is not empty.
    occupied: u32,
}

impl Default for RadixHeap {
    fn default() -> Self {
        Self {
            last: 0,
            len: 0,
            buckets: std::array::from_fn(|_| Vec::new()),
            occupied: 0,
        }
    }
}

impl RadixHeap {
    fn clear(&mut self) {
        self.buckets.iter_mut().for_each(Vec::clear);
        self.last = 0;
        self.len = 0;
        self.occupied = 0;
    }

    fn insert(&mut self, key: u32, item: u32) {
        let b = (32 - (key ^ self.last).leading_zeros()) as usize;
        self.buckets[b].push((key, item));
        self.occupied |= 1 << b;
    }

    /// Queues `item`; a key below the last popped (float rounding of a consistent heuristic)
    /// is raised to it.
    fn push(&mut self, key: f64, item: u32) {
        let key = (key.max(0.0) as f32).to_bits().max(self.last);
        self.insert(key, item);
        self.len += 1;
    }

    fn pop(&mut self) -> Option<u32> {
        if self.len == 0 {
            return None;
        }
        if self.occupied & 1 == 0 {
            let b = self.occupied.trailing_zeros() as usize;
            let mut moved = std::mem::take(&mut self.buckets[b]);
            self.occupied &= !(1 << b);
            self.last = moved.iter().map(|&(k, _)| k).min()?;
            for &(key, item) in &moved {
                self.insert(key, item);
            }
            // Keep the emptied bucket's allocation.
            moved.clear();
            self.buckets[b] = moved;
        }
        self.len -= 1;
        let popped = self.buckets[0].pop().map(|(_, item)| item);
        if self.buckets[0].is_empty() {
            self.occupied &= !1;
        }
        popped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radix_heap_pops_in_key_order_and_lifo_among_equals() {
        let mut heap = RadixHeap::default();
        for (k, item) in [
            (5.0, 1),
            (1.5, 2),
            (3.25, 3),
            (1.5, 4),
            (100.0, 5),
            (0.0, 6),
        ] {
            heap.push(k, item);
        }
        let mut order = Vec::new();
        while let Some(item) = heap.pop() {
            order.push(item);
            if item == 3 {
                heap.push(4.0, 7);
                heap.push(1.0, 8); // below the last key: raised to 3.25
            }
        }
        assert_eq!(order, vec![6, 4, 2, 3, 8, 7, 1, 5]);
    }
}
