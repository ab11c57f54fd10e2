//! A tag's pose in the camera frame from its four corners, and the centre of the crate it is
//! stuck on.
//!
//! The tag frame is the AprilRobotics library's (`apriltag_pose.c`): its origin the black
//! square's centre, x to the right and y down as the tag is printed, z into the tag, away from
//! a viewer facing it. The library's corners 0…3 (bottom-left, bottom-right, top-right,
//! top-left as printed) sit at (−s, s), (s, s), (s, −s) and (−s, −s), s half the square's
//! edge. A tag straight ahead of the camera, upright, has the identity rotation.
//!
//! A square seen in perspective fits two poses, mirror images of its normal about the line of
//! sight. Both come from the homography in closed form (IPPE: Collins and Bartoli, "Infinitesimal
//! Plane-Based Pose Estimation", 2014), each is refined by Levenberg–Marquardt on the pixel
//! reprojection error through the lens's distortion, and the one that reprojects better wins.

use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{
    Isometry3, Matrix2, Matrix2x3, Matrix3, Point2 as Pixel, Point3, Rotation3, SMatrix, SVector,
    Vector2, Vector3,
};
use serde::{Serialize, Serializer};
use thiserror::Error;

use super::tags::TagDetection;
use crate::camera::CameraIntrinsics;
use crate::geometry::{Point2, Pose2};

/// The corners in the tag frame, in half edges, in the library's order.
const CORNERS: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];

/// Levenberg–Marquardt iterations at most; from IPPE's start it converges in three or four.
const REFINE_ITERATIONS: usize = 20;

/// The sine of the least turn at a corner of a tag's image: 0.6°, far sharper than a tag the
/// detector still reads.
const MIN_TURN_SIN: f64 = 0.01;

/// Finite-difference step of the refinement's Jacobian, rad or m.
const JACOBIAN_STEP: f64 = 1e-7;

/// A tag's pose in the camera frame (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagPose {
    /// The tag frame's axes in the camera frame, as columns; the third is the tag's normal,
    /// pointing into the tag.
    pub rotation: Rotation3<f64>,
    /// The tag's centre, m.
    pub translation_m: Vector3<f64>,
    /// Root mean square distance between the corners found and the corners the pose images
    /// to, px.
    pub reprojection_px: f64,
}

/// As the command line prints it: `{"t_m": [x, y, z], "R": [3 rows], "reprojection_px"}`
/// (nalgebra's own serialisation is column-major and not enabled).
impl Serialize for TagPose {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Wire {
            t_m: [f64; 3],
            #[serde(rename = "R")]
            r: [[f64; 3]; 3],
            reprojection_px: f64,
        }
        let m = self.rotation.matrix();
        Wire {
            t_m: self.translation_m.into(),
            r: [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]),
            reprojection_px: self.reprojection_px,
        }
        .serialize(serializer)
    }
}

/// Why no pose was found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TagPoseError {
    /// The tag size or the camera is outside its range.
    #[error("tag pose: {0}")]
    Config(#[from] OutOfRange),
    /// The corners are not a quadrilateral a square in front of the camera images to, or lie
    /// far outside the image.
    #[error("tag pose: the corners are not the image of a square in front of the camera")]
    Degenerate,
}

/// The pose of the tag whose black square, `tag_size_m` across, has its corners at
/// `corners_px` (the library's order, OpenCV's pixel convention) in an image from `camera`.
pub fn solve_tag_pose(
    corners_px: &[[f64; 2]; 4],
    camera: &CameraIntrinsics,
    tag_size_m: f64,
) -> Result<TagPose, TagPoseError> {
    check("tag_size_m", tag_size_m, 0.001, 10.0)?;
    camera.validate()?;
    let pixels = corners_px.map(|[u, v]| Pixel::new(u, v));
    // A corner more than the image's size outside it is no tag this camera saw (and far
    // enough out, its reprojection overflows: found by fuzzing).
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    if pixels
        .iter()
        .any(|p| !(-w..=2.0 * w).contains(&p.x) || !(-h..=2.0 * h).contains(&p.y))
    {
        return Err(TagPoseError::Degenerate);
    }
    let rays = pixels.map(|p| {
        camera.undistort(Vector2::new(
            (p.x - camera.cx) / camera.fx,
            (p.y - camera.cy) / camera.fy,
        ))
    });
    if !faces_the_camera(&rays) {
        return Err(TagPoseError::Degenerate);
    }
    let model = CORNERS.map(|[x, y]| Point3::new(x, y, 0.0) * (tag_size_m / 2.0));
    let h = homography(&rays).ok_or(TagPoseError::Degenerate)?;
    ippe_rotations(&h)
        .ok_or(TagPoseError::Degenerate)?
        .into_iter()
        .filter_map(|rotation| {
            let translation = translation_for(&rotation, &model, &rays)?;
            refine(rotation, translation, &model, &pixels, camera)
        })
        .min_by(|a, b| a.reprojection_px.total_cmp(&b.reprojection_px))
        .ok_or(TagPoseError::Degenerate)
}

/// The pose of a detected tag, or none when its corners fit no pose; what perception shows.
pub fn estimate_pose(
    detection: &TagDetection,
    camera: &CameraIntrinsics,
    tag_size_m: f64,
) -> Option<TagPose> {
    solve_tag_pose(&detection.corners_centred_px(), camera, tag_size_m).ok()
}

/// The centre of the crate — a cube `crate_size_m` across with the tag centred on a face — in
/// the robot frame (x forward, y left, z up): half a crate behind the tag along its normal.
pub fn crate_centre_in_robot(
    pose: &TagPose,
    crate_size_m: f64,
    camera_to_robot: &Isometry3<f64>,
) -> Point3<f64> {
    let in_camera = pose.translation_m + pose.rotation * Vector3::z() * (crate_size_m / 2.0);
    camera_to_robot * Point3::from(in_camera)
}

/// The crate's centre on the map's floor, seen from the robot at `robot`.
pub fn crate_centre(
    pose: &TagPose,
    crate_size_m: f64,
    camera_to_robot: &Isometry3<f64>,
    robot: Pose2,
) -> Point2 {
    let c = crate_centre_in_robot(pose, crate_size_m, camera_to_robot);
    robot.transform_point(Point2::new(c.x, c.y))
}

/// Whether the rays make a convex quadrilateral that turns the way the library's corners do on
/// a tag's front (counter-clockwise on the screen: negative turns, as y points down): a square
/// in front of the camera images to nothing else. Each corner must turn by more than MIN_TURN_SIN's angle, so
/// points on a line, bent a little by the lens's distortion, do not pass.
fn faces_the_camera(rays: &[Vector2<f64>; 4]) -> bool {
    (0..4).all(|i| {
        let (a, b, c) = (rays[i], rays[(i + 1) % 4], rays[(i + 2) % 4]);
        let (e1, e2) = (b - a, c - b);
        let turn = e1.x * e2.y - e1.y * e2.x;
        turn < -MIN_TURN_SIN * e1.norm() * e2.norm()
    })
}

/// The homography from the tag plane, in half edges, to the normalised image plane, scaled
/// so that its last entry is 1: the null vector of the DLT's eight equations.
fn homography(rays: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    // Nine rows, the last zero, so the SVD is square and keeps the null vector.
    let mut a = SMatrix::<f64, 9, 9>::zeros();
    for (i, ([x, y], r)) in CORNERS.iter().zip(rays).enumerate() {
        let (u, v) = (r.x, r.y);
        a.set_row(
            2 * i,
            &SMatrix::<f64, 1, 9>::from_row_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]),
        );
        a.set_row(
            2 * i + 1,
            &SMatrix::<f64, 1, 9>::from_row_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]),
        );
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let smallest = svd.singular_values.imin();
    let h = Matrix3::from_row_slice(v_t.row(smallest).transpose().as_slice());
    // The tag's centre images to h · (0, 0, 1); a zero last entry puts it at infinity.
    let scale = h[(2, 2)];
    (scale.abs() > 1e-12 && h.iter().all(|e| e.is_finite())).then(|| h / scale)
}

/// The two rotations whose planes the homography's local affine map at the tag's centre fits:
/// IPPE's closed form.
fn ippe_rotations(h: &Matrix3<f64>) -> Option<[Rotation3<f64>; 2]> {
    let v = Vector2::new(h[(0, 2)], h[(1, 2)]);
    // The homography's Jacobian at the tag's centre.
    let j = Matrix2::new(
        h[(0, 0)] - v.x * h[(2, 0)],
        h[(0, 1)] - v.x * h[(2, 1)],
        h[(1, 0)] - v.y * h[(2, 0)],
        h[(1, 1)] - v.y * h[(2, 1)],
    );
    // A rotation that turns the optical axis onto the ray through the tag's centre.
    let ray = Vector3::new(v.x, v.y, 1.0).normalize();
    let rv = Rotation3::rotation_between(&Vector3::z(), &ray)?;
    let project = Matrix2x3::new(1.0, 0.0, -v.x, 0.0, 1.0, -v.y);
    let b = project * rv.matrix().fixed_columns::<2>(0);
    let a = b.try_inverse()? * j;
    let gamma = a.singular_values().max();
    if !(gamma.is_finite() && gamma > 0.0) {
        return None;
    }
    // The top-left 2 × 2 of the rotation seen along the ray; its third row w, up to sign,
    // follows from the columns being unit and orthogonal: w wᵀ = I − MᵀM.
    let m = a / gamma;
    let ww = Matrix2::identity() - m.transpose() * m;
    let w = if ww[(0, 0)] >= ww[(1, 1)] {
        let w0 = ww[(0, 0)].max(0.0).sqrt();
        Vector2::new(w0, if w0 > 0.0 { ww[(0, 1)] / w0 } else { 0.0 })
    } else {
        let w1 = ww[(1, 1)].max(0.0).sqrt();
        Vector2::new(ww[(0, 1)] / w1, w1)
    };
    let rotation = |w: Vector2<f64>| {
        let c1 = Vector3::new(m[(0, 0)], m[(1, 0)], w.x);
        let c2 = Vector3::new(m[(0, 1)], m[(1, 1)], w.y);
        let along_ray = Matrix3::from_columns(&[c1, c2, c1.cross(&c2)]);
        Rotation3::from_matrix(&(rv.matrix() * along_ray))
    };
    Some([rotation(w), rotation(-w)])
}

/// The translation that, with `rotation`, best images the model to the rays: linear least
/// squares in the normalised image plane. None for a tag behind the camera.
fn translation_for(
    rotation: &Rotation3<f64>,
    model: &[Point3<f64>; 4],
    rays: &[Vector2<f64>; 4],
) -> Option<Vector3<f64>> {
    let mut a = SMatrix::<f64, 8, 3>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for (i, (p, r)) in model.iter().zip(rays).enumerate() {
        let q = rotation * p;
        a.set_row(2 * i, &SMatrix::<f64, 1, 3>::new(1.0, 0.0, -r.x));
        a.set_row(2 * i + 1, &SMatrix::<f64, 1, 3>::new(0.0, 1.0, -r.y));
        b[2 * i] = r.x * q.z - q.x;
        b[2 * i + 1] = r.y * q.z - q.y;
    }
    let t = a.svd(true, true).solve(&b, 1e-12).ok()?;
    (t.z > 0.0).then_some(t)
}

/// Pixel residuals of a pose: found corner minus imaged corner, x and y of each.
fn residuals(
    rotation: &Rotation3<f64>,
    translation: &Vector3<f64>,
    model: &[Point3<f64>; 4],
    pixels: &[Pixel<f64>; 4],
    camera: &CameraIntrinsics,
) -> Option<SVector<f64, 8>> {
    let mut r = SVector::<f64, 8>::zeros();
    for (i, (p, found)) in model.iter().zip(pixels).enumerate() {
        let imaged = camera.project(&(rotation * p + translation))?;
        r[2 * i] = found.x - imaged.x;
        r[2 * i + 1] = found.y - imaged.y;
    }
    r.iter().all(|e| e.is_finite()).then_some(r)
}

/// Levenberg–Marquardt on the reprojection error, the rotation updated by small turns about
/// the camera's axes; none if the pose leaves the camera's front.
fn refine(
    mut rotation: Rotation3<f64>,
    mut translation: Vector3<f64>,
    model: &[Point3<f64>; 4],
    pixels: &[Pixel<f64>; 4],
    camera: &CameraIntrinsics,
) -> Option<TagPose> {
    let step = |rotation: &Rotation3<f64>, translation: &Vector3<f64>, d: &SVector<f64, 6>| {
        let turn = Rotation3::new(Vector3::new(d[0], d[1], d[2]));
        (
            turn * rotation,
            translation + Vector3::new(d[3], d[4], d[5]),
        )
    };
    let mut r = residuals(&rotation, &translation, model, pixels, camera)?;
    let mut damping = 1e-3;
    for _ in 0..REFINE_ITERATIONS {
        let mut jacobian = SMatrix::<f64, 8, 6>::zeros();
        for k in 0..6 {
            let mut d = SVector::<f64, 6>::zeros();
            d[k] = JACOBIAN_STEP;
            let (r_plus, t_plus) = step(&rotation, &translation, &d);
            let (r_minus, t_minus) = step(&rotation, &translation, &-d);
            let plus = residuals(&r_plus, &t_plus, model, pixels, camera)?;
            let minus = residuals(&r_minus, &t_minus, model, pixels, camera)?;
            // The imaged corners' Jacobian: the residuals' with its sign turned.
            jacobian.set_column(k, &((minus - plus) / (2.0 * JACOBIAN_STEP)));
        }
        let jtj = jacobian.transpose() * jacobian;
        let gradient = jacobian.transpose() * r;
        let mut improved = false;
        while damping < 1e12 {
            let damped = jtj + SMatrix::<f64, 6, 6>::from_diagonal(&jtj.diagonal()) * damping;
            let Some(d) = damped.cholesky().map(|c| c.solve(&gradient)) else {
                damping *= 10.0;
                continue;
            };
            let (r_new, t_new) = step(&rotation, &translation, &d);
            match residuals(&r_new, &t_new, model, pixels, camera) {
                Some(res) if res.norm_squared() < r.norm_squared() => {
                    (rotation, translation, r) = (r_new, t_new, res);
                    damping = (damping / 10.0).max(1e-9);
                    improved = d.norm() > 1e-12;
                    break;
                }
                _ => damping *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    let reprojection_px = (r.norm_squared() / 4.0).sqrt();
    reprojection_px.is_finite().then_some(TagPose {
        rotation,
        translation_m: translation,
        reprojection_px,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraMount;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// The crates' tags: an 8 cm black square.
    const TAG_M: f64 = 0.08;

    /// A Pi camera module v2 at 640 × 480, with the distortion of a typical calibration: the
    /// simulated camera's.
    fn pi_camera() -> CameraIntrinsics {
        CameraIntrinsics::default()
    }

    /// A tag `distance_m` ahead, `right_m` to the side, turned `turn_deg` about its vertical
    /// axis and `tilt_deg` about its horizontal one.
    fn placed(distance_m: f64, right_m: f64, turn_deg: f64, tilt_deg: f64) -> TagPose {
        let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), turn_deg.to_radians());
        let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians());
        TagPose {
            rotation: turn * tilt,
            translation_m: Vector3::new(right_m, 0.02, distance_m),
            reprojection_px: 0.0,
        }
    }

    /// The corners `pose` images to, with Gaussian noise of `sigma_px`.
    fn corners(
        pose: &TagPose,
        camera: &CameraIntrinsics,
        sigma_px: f64,
        rng: &mut StdRng,
    ) -> [[f64; 2]; 4] {
        let noise = Normal::new(0.0, sigma_px).expect("a deviation");
        CORNERS.map(|[x, y]| {
            let p = Point3::new(x, y, 0.0) * (TAG_M / 2.0);
            let pixel = camera
                .project(&(pose.rotation * p + pose.translation_m))
                .expect("in front");
            [pixel.x + noise.sample(rng), pixel.y + noise.sample(rng)]
        })
    }

    /// Translation error, m, and rotation error, degrees.
    fn errors(found: &TagPose, truth: &TagPose) -> (f64, f64) {
        let t = (found.translation_m - truth.translation_m).norm();
        let q = |r: &Rotation3<f64>| UnitQuaternion::from_rotation_matrix(r);
        let r = q(&found.rotation)
            .angle_to(&q(&truth.rotation))
            .to_degrees();
        (t, r)
    }

    #[test]
    fn exact_corners_give_back_the_pose() {
        let camera = pi_camera();
        let mut rng = StdRng::seed_from_u64(1);
        for truth in [
            placed(0.3, 0.0, 0.0, 0.0),
            placed(0.5, 0.1, 40.0, -10.0),
            placed(1.2, -0.3, -60.0, 20.0),
            placed(2.0, 0.4, 25.0, 35.0),
        ] {
            let found = solve_tag_pose(&corners(&truth, &camera, 0.0, &mut rng), &camera, TAG_M)
                .expect("a pose");
            let (t, r) = errors(&found, &truth);
            assert!(t < 1e-7 && r < 1e-5, "{truth:?}: {t} m, {r}°");
            assert!(found.reprojection_px < 1e-6, "{found:?}");
        }
    }

    /// Root mean square translation error (percent of the distance) and rotation error
    /// (degrees) over `trials` noisy views of `truth`, and how many views took the mirror pose
    /// (over 20° off).
    fn scatter(
        truth: &TagPose,
        sigma_px: f64,
        trials: usize,
        rng: &mut StdRng,
    ) -> (f64, f64, usize) {
        let camera = pi_camera();
        let (mut t2, mut r2, mut mirrored) = (0.0, 0.0, 0);
        for _ in 0..trials {
            let found = solve_tag_pose(&corners(truth, &camera, sigma_px, rng), &camera, TAG_M)
                .expect("a pose");
            let (t, r) = errors(&found, truth);
            t2 += (t / truth.translation_m.norm() * 100.0).powi(2);
            r2 += r * r;
            mirrored += usize::from(r > 20.0);
        }
        let n = trials as f64;
        ((t2 / n).sqrt(), (r2 / n).sqrt(), mirrored)
    }

    #[test]
    fn noisy_corners_give_the_pose_within_one_percent_and_two_degrees() {
        // A tag 8 cm across on a 640 px camera: up to 0.75 m and seen at 30° or more, the
        // corners' noise allows this; nearer frontal the tilt itself is barely visible.
        let mut rng = StdRng::seed_from_u64(2);
        for sigma_px in [0.2, 0.5] {
            for (distance_m, turn_deg) in [
                (0.3, 30.0),
                (0.3, 60.0),
                (0.5, 45.0),
                (0.75, 45.0),
                (0.75, 60.0),
            ] {
                for tilt_deg in [-15.0, 5.0] {
                    let truth = placed(distance_m, 0.2 * distance_m, turn_deg, tilt_deg);
                    let (t, r, mirrored) = scatter(&truth, sigma_px, 100, &mut rng);
                    let at = format!("{sigma_px} px, {distance_m} m, {turn_deg}°, {tilt_deg}°");
                    assert!(
                        t < 1.0 && r < 2.0 && mirrored == 0,
                        "{at}: {t:.2} %, {r:.2}°, {mirrored} mirrored"
                    );
                }
            }
        }
    }

    #[test]
    fn oblique_views_take_the_pose_not_its_mirror() {
        let camera = pi_camera();
        let mut rng = StdRng::seed_from_u64(4);
        for (distance_m, turn_deg, sigma_px) in [
            (0.5, 30.0, 0.5),
            (0.75, 45.0, 0.5),
            (1.0, 45.0, 0.2),
            (1.0, 60.0, 0.2),
        ] {
            let truth = placed(distance_m, 0.1, turn_deg, 0.0);
            // Both candidates exist: the other's normal is turned by about twice the angle
            // between the tag's normal and the line of sight.
            let seen = corners(&truth, &camera, 0.0, &mut rng);
            let rays = seen.map(|[u, v]| {
                camera.undistort(Vector2::new(
                    (u - camera.cx) / camera.fx,
                    (v - camera.cy) / camera.fy,
                ))
            });
            let h = homography(&rays).expect("a homography");
            let view = (truth.rotation * Vector3::z())
                .angle(&truth.translation_m)
                .to_degrees();
            let mut off: Vec<f64> = ippe_rotations(&h)
                .expect("two rotations")
                .iter()
                .map(|r| {
                    errors(
                        &TagPose {
                            rotation: *r,
                            ..truth
                        },
                        &truth,
                    )
                    .1
                })
                .collect();
            off.sort_by(f64::total_cmp);
            assert!(
                off[0] < 1e-6 && off[1] > 1.5 * view,
                "{off:?}, view {view}°"
            );
            let (_, _, mirrored) = scatter(&truth, sigma_px, 200, &mut rng);
            assert_eq!(mirrored, 0, "{distance_m} m, {turn_deg}°, {sigma_px} px");
        }
    }

    #[test]
    fn corners_no_square_images_to_are_refused() {
        let camera = pi_camera();
        let line = [
            [100.0, 100.0],
            [150.0, 100.0],
            [200.0, 100.0],
            [250.0, 100.0],
        ];
        let point = [[300.0, 200.0]; 4];
        let nan = [[f64::NAN, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]];
        // A tag's corners in the library's order, read backwards: its back, seen through it.
        let back = [
            [300.0, 220.0],
            [340.0, 220.0],
            [340.0, 260.0],
            [300.0, 260.0],
        ];
        // The fuzzer's: two corners 1e154 px away.
        let far = [
            [300.0, 2.7e154],
            [2.7e154, 8.2e-320],
            [2.0, -2.0],
            [1.7e-77, 0.16],
        ];
        for corners in [line, point, nan, back, far] {
            assert_eq!(
                solve_tag_pose(&corners, &camera, TAG_M),
                Err(TagPoseError::Degenerate),
                "{corners:?}"
            );
        }
    }

    #[test]
    fn a_tag_size_or_camera_out_of_range_is_refused_naming_the_field() {
        let square = [
            [300.0, 260.0],
            [340.0, 260.0],
            [340.0, 220.0],
            [300.0, 220.0],
        ];
        let e = solve_tag_pose(&square, &pi_camera(), 0.0).expect_err("no size");
        assert!(e.to_string().contains("tag_size_m = 0"), "{e}");
        let camera = CameraIntrinsics {
            fx: -505.0,
            ..pi_camera()
        };
        let e = solve_tag_pose(&square, &camera, TAG_M).expect_err("no focal length");
        assert!(e.to_string().contains("fx = -505"), "{e}");
    }

    /// A crate 15 cm across whose centre is 0.6 m ahead of the robot at (2, 1) facing +y, its
    /// tag on the face toward the robot; the tag's pose as the default mount's camera sees it.
    fn crate_ahead() -> (Pose2, Isometry3<f64>, TagPose) {
        let robot = Pose2::new(2.0, 1.0, std::f64::consts::FRAC_PI_2);
        let size = 0.15;
        // In the map: the tag's z (into the crate) is +y, its y (down) is −z, its x is +x.
        let tag_in_map = Isometry3::from_parts(
            Translation3::new(2.0, 1.6 - size / 2.0, size / 2.0),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::new(
                1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0,
            ))),
        );
        let robot_in_map = Isometry3::from_parts(
            Translation3::new(robot.x, robot.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), robot.theta),
        );
        let camera_to_robot = CameraMount::default().camera_to_robot();
        let tag_in_camera = (robot_in_map * camera_to_robot).inverse() * tag_in_map;
        let pose = TagPose {
            rotation: tag_in_camera.rotation.to_rotation_matrix(),
            translation_m: tag_in_camera.translation.vector,
            reprojection_px: 0.0,
        };
        (robot, camera_to_robot, pose)
    }

    #[test]
    fn the_crate_centre_is_half_a_crate_behind_its_tag() {
        let (robot, camera_to_robot, pose) = crate_ahead();
        let in_robot = crate_centre_in_robot(&pose, 0.15, &camera_to_robot);
        assert!(
            (in_robot - Point3::new(0.6, 0.0, 0.075)).norm() < 1e-12,
            "{in_robot}"
        );
        let in_map = crate_centre(&pose, 0.15, &camera_to_robot, robot);
        assert!(
            in_map.distance_to(Point2::new(2.0, 1.6)) < 1e-12,
            "{in_map:?}"
        );
    }

    #[test]
    fn a_crate_seen_through_the_camera_is_placed_within_a_centimetre() {
        let (robot, camera_to_robot, truth) = crate_ahead();
        let camera = pi_camera();
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..50 {
            let pose = solve_tag_pose(&corners(&truth, &camera, 0.3, &mut rng), &camera, TAG_M)
                .expect("a pose");
            let at = crate_centre(&pose, 0.15, &camera_to_robot, robot);
            assert!(at.distance_to(Point2::new(2.0, 1.6)) < 0.01, "{at:?}");
        }
    }
}
