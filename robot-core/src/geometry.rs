//! Poses and points in the plane. Frames: `map` (the world, metres), `robot` (x forward, y left).

use serde::{Deserialize, Serialize};

/// A point in the plane, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point2 {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
}

impl Point2 {
    /// A point from its coordinates in metres.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// Euclidean distance to `other`, metres.
    pub fn distance_to(self, other: Point2) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// True when both coordinates are finite numbers.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// A 2-D pose: position in metres, heading in radians (counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians, in (−π, π].
    pub theta: f64,
}

impl Pose2 {
    /// A pose; the heading is wrapped into (−π, π].
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// The position part.
    pub fn position(self) -> Point2 {
        Point2::new(self.x, self.y)
    }

    /// Composition `self ⊕ other`: `other` expressed in the frame of `self`, brought to the
    /// frame `self` is expressed in (`map_from_robot.compose(robot_from_sensor)`).
    pub fn compose(self, other: Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }

    /// The inverse transform: `self.compose(self.inverse())` is the identity.
    pub fn inverse(self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            -c * self.x - s * self.y,
            s * self.x - c * self.y,
            -self.theta,
        )
    }

    /// The motion from `self` to `other` in the frame of `self` (`self⁻¹ ⊕ other`).
    pub fn between(self, other: Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    /// A point given in this pose's frame, expressed in the parent frame.
    pub fn transform_point(self, p: Point2) -> Point2 {
        let (s, c) = self.theta.sin_cos();
        Point2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }
}

/// Distance from `p` to the segment `a`–`b`, metres.
pub fn distance_to_segment(p: Point2, a: Point2, b: Point2) -> f64 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let length2 = dx * dx + dy * dy;
    if length2 <= 0.0 {
        return p.distance_to(a);
    }
    let t = (((p.x - a.x) * dx + (p.y - a.y) * dy) / length2).clamp(0.0, 1.0);
    p.distance_to(Point2::new(a.x + t * dx, a.y + t * dy))
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if angle_rad > -PI && angle_rad <= PI {
        return angle_rad;
    }
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn assert_pose_near(a: Pose2, b: Pose2) {
        assert!(
            (a.x - b.x).abs() < 1e-12
                && (a.y - b.y).abs() < 1e-12
                && wrap_angle(a.theta - b.theta).abs() < 1e-12,
            "{a:?} != {b:?}"
        );
    }

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn compose_with_inverse_is_identity() {
        let p = Pose2::new(1.5, -2.0, 0.7);
        assert_pose_near(p.compose(p.inverse()), Pose2::default());
        assert_pose_near(p.inverse().compose(p), Pose2::default());
    }

    #[test]
    fn between_recovers_relative_motion() {
        let a = Pose2::new(1.0, 2.0, PI / 2.0);
        let motion = Pose2::new(0.5, 0.1, -0.3);
        let b = a.compose(motion);
        assert_pose_near(a.between(b), motion);
    }

    #[test]
    fn transform_point_rotates_then_translates() {
        let p = Pose2::new(1.0, 0.0, PI / 2.0);
        let q = p.transform_point(Point2::new(1.0, 0.0));
        assert!((q.x - 1.0).abs() < 1e-12 && (q.y - 1.0).abs() < 1e-12);
    }
}
