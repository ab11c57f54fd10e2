//! A path prepared for following: duplicate points dropped, arc lengths, and the stops — the
//! sharp corners and the goal, where the robot must arrive before it may turn onto what follows.

use super::PathError;
use crate::geometry::{distance_to_segment, wrap_angle, Point2, Pose2};

/// Consecutive points closer than this are one point: a zero-length segment has no direction.
const MIN_SEGMENT_M: f64 = 1e-6;

/// A polyline with arc lengths and stops. Never empty.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Track {
    points: Vec<Point2>,
    /// Arc length from the first point to each point, metres.
    arc_m: Vec<f64>,
    /// Indices into `points`, ascending: the sharp corners, then the last point.
    stops: Vec<usize>,
    /// How much the heading turns at each point, radians (0 at the ends).
    turn_rad: Vec<f64>,
    /// The heading wanted at the goal: the last pose's, radians.
    final_heading_rad: f64,
}

impl Track {
    /// Prepares `path`. `Ok(None)` for an empty path; a non-finite pose refuses the whole path
    /// (dropping it could join its neighbours by a line nobody planned). A vertex where the
    /// heading turns by more than `corner_angle_rad` is a stop. With `simplify_tolerance_m > 0`
    /// the polyline is first reduced to the points that deviate more than that from the chords
    /// between their neighbours (Ramer–Douglas–Peucker).
    pub(super) fn new(
        path: &[Pose2],
        corner_angle_rad: f64,
        simplify_tolerance_m: f64,
    ) -> Result<Option<Track>, PathError> {
        if let Some(index) = path
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()))
        {
            return Err(PathError::NonFinitePose { index });
        }
        let Some(last) = path.last() else {
            return Ok(None);
        };
        let mut points: Vec<Point2> = Vec::with_capacity(path.len());
        for pose in path {
            let p = pose.position();
            if points
                .last()
                .is_none_or(|q: &Point2| q.distance_to(p) > MIN_SEGMENT_M)
            {
                points.push(p);
            }
        }
        if simplify_tolerance_m > 0.0 {
            points = simplify(&points, simplify_tolerance_m);
        }
        let mut arc_m = Vec::with_capacity(points.len());
        let mut total = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                total += points[i - 1].distance_to(*p);
            }
            arc_m.push(total);
        }
        let turn_rad: Vec<f64> = (0..points.len())
            .map(|i| {
                if i == 0 || i + 1 >= points.len() {
                    return 0.0;
                }
                let a = heading(points[i - 1], points[i]);
                let b = heading(points[i], points[i + 1]);
                wrap_angle(b - a).abs()
            })
            .collect();
        let mut stops: Vec<usize> = (0..points.len())
            .filter(|&i| turn_rad[i] > corner_angle_rad)
            .collect();
        stops.push(points.len() - 1);
        Ok(Some(Track {
            points,
            arc_m,
            stops,
            turn_rad,
            final_heading_rad: wrap_angle(last.theta),
        }))
    }

    /// The `i`-th point.
    pub(super) fn point(&self, i: usize) -> Point2 {
        self.points[i]
    }

    /// Arc length from the first point to the `i`-th, metres.
    pub(super) fn arc_m(&self, i: usize) -> f64 {
        self.arc_m[i]
    }

    /// Index of the last point.
    pub(super) fn last_index(&self) -> usize {
        self.points.len() - 1
    }

    /// The stops: indices of the sharp corners, then of the last point.
    pub(super) fn stops(&self) -> &[usize] {
        &self.stops
    }

    /// The arc length of the first point after `from_m` by which the path has turned more than
    /// `max_turn_rad` in all (the end if it never does): a curve made of many small turns, none
    /// of them a stop, still bends away from a straight line aimed past this point.
    pub(super) fn turn_limit_m(&self, from_m: f64, max_turn_rad: f64) -> f64 {
        let last = self.last_index();
        let mut turned = 0.0;
        for i in 1..last {
            if self.arc_m[i] <= from_m {
                continue;
            }
            turned += self.turn_rad[i];
            if turned > max_turn_rad {
                return self.arc_m[i];
            }
        }
        self.arc_m[last]
    }

    /// The heading wanted at the goal, radians.
    pub(super) fn final_heading_rad(&self) -> f64 {
        self.final_heading_rad
    }

    /// The point at arc length `s_m`, clamped to the path.
    pub(super) fn point_at(&self, s_m: f64) -> Point2 {
        let last = self.last_index();
        let i = self.arc_m.partition_point(|&s| s <= s_m);
        if i == 0 {
            return self.points[0];
        }
        if i > last {
            return self.points[last];
        }
        let (a, b) = (self.points[i - 1], self.points[i]);
        let (s0, s1) = (self.arc_m[i - 1], self.arc_m[i]);
        let t = (s_m - s0) / (s1 - s0);
        Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y))
    }

    /// The arc length of the point of the path between `from_m` and `to_m` nearest to `p`; the
    /// earliest on a tie, so a path that passes a place twice is followed in order.
    pub(super) fn project(&self, p: Point2, from_m: f64, to_m: f64) -> f64 {
        let mut best = (f64::INFINITY, from_m);
        for i in 1..self.points.len() {
            let (s0, s1) = (self.arc_m[i - 1], self.arc_m[i]);
            if s1 < from_m {
                continue;
            }
            if s0 > to_m {
                break;
            }
            let (a, b) = (self.points[i - 1], self.points[i]);
            let length = s1 - s0;
            let along = ((p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y)) / length;
            let s = (s0 + along).max(from_m).min(to_m).max(s0).min(s1);
            let distance = p.distance_to(self.point_on_segment(i, s));
            if distance < best.0 {
                best = (distance, s);
            }
        }
        best.1
    }

    /// True once `p` is past the line through point `i` square to the path there (the incoming
    /// segment; the outgoing one at the first point).
    pub(super) fn passed(&self, i: usize, p: Point2) -> bool {
        let (a, b) = if i > 0 {
            (self.points[i - 1], self.points[i])
        } else if self.points.len() > 1 {
            (self.points[0], self.points[1])
        } else {
            return false;
        };
        let q = self.points[i];
        (p.x - q.x) * (b.x - a.x) + (p.y - q.y) * (b.y - a.y) >= 0.0
    }

    fn point_on_segment(&self, i: usize, s_m: f64) -> Point2 {
        let (a, b) = (self.points[i - 1], self.points[i]);
        let t = (s_m - self.arc_m[i - 1]) / (self.arc_m[i] - self.arc_m[i - 1]);
        Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y))
    }
}

/// Direction from `a` to `b`, radians.
fn heading(a: Point2, b: Point2) -> f64 {
    (b.y - a.y).atan2(b.x - a.x)
}

/// Ramer–Douglas–Peucker with an explicit stack: long planner paths must not overflow it.
fn simplify(points: &[Point2], tolerance_m: f64) -> Vec<Point2> {
    if points.len() < 3 {
        return points.to_vec();
    }
    let mut keep = vec![false; points.len()];
    keep[0] = true;
    keep[points.len() - 1] = true;
    let mut stack = vec![(0, points.len() - 1)];
    while let Some((first, last)) = stack.pop() {
        let mut farthest = (0.0, first);
        for i in first + 1..last {
            let d = distance_to_segment(points[i], points[first], points[last]);
            if d > farthest.0 {
                farthest = (d, i);
            }
        }
        if farthest.0 > tolerance_m {
            keep[farthest.1] = true;
            stack.push((first, farthest.1));
            stack.push((farthest.1, last));
        }
    }
    points
        .iter()
        .zip(&keep)
        .filter_map(|(p, &k)| k.then_some(*p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_6;

    fn poses(xy: &[(f64, f64)]) -> Vec<Pose2> {
        xy.iter().map(|&(x, y)| Pose2::new(x, y, 0.0)).collect()
    }

    fn track(xy: &[(f64, f64)], simplify_m: f64) -> Track {
        match Track::new(&poses(xy), FRAC_PI_6, simplify_m) {
            Ok(Some(t)) => t,
            other => panic!("no track: {other:?}"),
        }
    }

    #[test]
    fn sharp_vertices_are_stops_and_gentle_ones_are_not() {
        let t = track(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.2), (2.0, 1.0)], 0.0);
        // 0→1→2 bends by ~11°, 1→2→3 by ~79°.
        assert_eq!(t.stops(), &[2, 3]);
    }

    #[test]
    fn duplicate_points_are_dropped() {
        let t = track(&[(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.0, 0.0)], 0.0);
        assert_eq!(t.last_index(), 1);
        assert_eq!(t.stops(), &[1]);
    }

    #[test]
    fn empty_path_has_no_track_and_nan_is_refused() {
        assert_eq!(Track::new(&[], FRAC_PI_6, 0.0), Ok(None));
        let bad = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(f64::NAN, 0.0, 0.0)];
        assert_eq!(
            Track::new(&bad, FRAC_PI_6, 0.0),
            Err(PathError::NonFinitePose { index: 1 })
        );
    }

    #[test]
    fn point_at_interpolates_and_clamps() {
        let t = track(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], 0.0);
        assert_eq!(t.point_at(-1.0), Point2::new(0.0, 0.0));
        assert_eq!(t.point_at(0.5), Point2::new(0.5, 0.0));
        assert_eq!(t.point_at(1.5), Point2::new(1.0, 0.5));
        assert_eq!(t.point_at(9.0), Point2::new(1.0, 1.0));
    }

    #[test]
    fn projection_stays_in_its_window_on_a_closed_loop() {
        let t = track(
            &[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)],
            0.0,
        );
        // At the start of the loop the end is as near, but outside the window.
        assert_eq!(t.project(Point2::new(0.0, 0.01), 0.0, 1.0), 0.0);
        assert!((t.project(Point2::new(0.0, 0.01), 3.0, 4.0) - 3.99).abs() < 1e-12);
        assert!((t.project(Point2::new(0.4, -0.1), 0.0, 1.0) - 0.4).abs() < 1e-12);
        assert!((t.project(Point2::new(0.4, -0.1), 0.5, 1.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn simplification_keeps_corners_of_a_dense_path() {
        let mut xy: Vec<(f64, f64)> = (0..=20).map(|i| (f64::from(i) * 0.05, 0.0)).collect();
        xy.extend((1..=20).map(|i| (1.0, f64::from(i) * 0.05)));
        let t = track(&xy, 0.01);
        assert_eq!(t.last_index(), 2);
        assert_eq!(t.point(1), Point2::new(1.0, 0.0));
        assert_eq!(t.stops(), &[1, 2]);
    }

    #[test]
    fn passed_is_measured_square_to_the_incoming_segment() {
        let t = track(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], 0.0);
        assert!(!t.passed(1, Point2::new(0.99, 0.3)));
        assert!(t.passed(1, Point2::new(1.01, 0.3)));
        assert!(t.passed(0, Point2::new(0.01, -0.3)));
    }
}
