//! The final fit: Levenberg–Marquardt over the lens and every view's pose, minimising the
//! reprojection error, its normal equations solved with the poses eliminated.

use nalgebra::{
    DMatrix, DVector, Dyn, Isometry3, Matrix2, Matrix2x3, Matrix6, OMatrix, Point3, SMatrix,
    SVector, Translation3, UnitQuaternion, Vector2, Vector3, Vector6, U6,
};

use super::least_squares::{LeastSquares, MIN_DIAGONAL};
use super::{Lens, ViewPoints};
use crate::camera::CameraIntrinsics;

/// The lens and every view's pose: what the final fit adjusts.
#[derive(Debug, Clone)]
pub(super) struct Model {
    pub(super) lens: Lens,
    pub(super) poses: Vec<Isometry3<f64>>,
}

/// Reprojection of every view's corners through the lens model, as [`CameraIntrinsics`]
/// projects them; the parameters adjusted are the lens's `free` ones and every pose (a
/// rotation increment on the left, then the translation).
pub(super) struct Bundle<'a> {
    pub(super) views: &'a [ViewPoints],
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) free: &'a [usize],
}

impl Bundle<'_> {
    pub(super) fn intrinsics(&self, lens: &Lens) -> CameraIntrinsics {
        let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = *lens;
        CameraIntrinsics {
            width: self.width,
            height: self.height,
            fx,
            fy,
            cx,
            cy,
            distortion: Some([k1, k2, p1, p2, k3]),
        }
    }

    fn rows(&self) -> usize {
        2 * self.views.iter().map(|v| v.board.len()).sum::<usize>()
    }

    /// The normal equations with the poses eliminated (the Schur complement): each pose is
    /// coupled to the lens only, so its 6 × 6 block is inverted alone and the lens's system
    /// stays as small as the lens, however many views there are.
    fn reduce(&self, normal: &BundleNormal, damping: f64) -> Option<ReducedNormal> {
        let free = self.free;
        let damped = |i: usize, j: usize, value: f64| {
            if i == j {
                value + damping * value.max(MIN_DIAGONAL)
            } else {
                value
            }
        };
        let mut matrix = DMatrix::from_fn(free.len(), free.len(), |i, j| {
            damped(i, j, normal.lens[(free[i], free[j])])
        });
        let mut gradient = DVector::from_fn(free.len(), |i, _| normal.lens_gradient[free[i]]);
        let mut poses = Vec::with_capacity(normal.poses.len());
        for block in &normal.poses {
            let pose = Matrix6::from_fn(|i, j| damped(i, j, block.normal[(i, j)]));
            let inverse = pose.cholesky()?.inverse();
            let cross =
                OMatrix::<f64, U6, Dyn>::from_fn(free.len(), |i, j| block.cross[(free[j], i)]);
            let weighted = cross.tr_mul(&inverse);
            matrix -= &weighted * &cross;
            gradient -= &weighted * block.gradient;
            poses.push((inverse, cross));
        }
        Some(ReducedNormal {
            matrix,
            gradient,
            poses,
        })
    }

    /// The covariance of the free lens parameters, up to the residuals' variance: the inverse
    /// of the undamped reduced normal matrix.
    pub(super) fn lens_covariance(&self, normal: &BundleNormal) -> Option<DMatrix<f64>> {
        Some(self.reduce(normal, 0.0)?.matrix.cholesky()?.inverse())
    }
}

/// The calibration's normal equations by blocks: the lens's (all nine parameters; the free
/// ones are picked when solving), and for each view its pose's and the pose–lens coupling.
pub(super) struct BundleNormal {
    lens: SMatrix<f64, 9, 9>,
    lens_gradient: SVector<f64, 9>,
    poses: Vec<PoseBlock>,
}

/// One view's share of [`BundleNormal`].
struct PoseBlock {
    normal: Matrix6<f64>,
    gradient: Vector6<f64>,
    /// `J_lensᵀ J_pose`.
    cross: SMatrix<f64, 9, 6>,
}

/// [`BundleNormal`] with the poses eliminated: the free lens parameters' system, and per view
/// its damped pose block's inverse and its coupling to the free parameters (6 × free).
struct ReducedNormal {
    matrix: DMatrix<f64>,
    gradient: DVector<f64>,
    poses: Vec<(Matrix6<f64>, OMatrix<f64, U6, Dyn>)>,
}

impl LeastSquares for Bundle<'_> {
    type State = Model;
    type Normal = BundleNormal;

    fn residuals(&self, model: &Model) -> Option<DVector<f64>> {
        let camera = self.intrinsics(&model.lens);
        let mut r = DVector::zeros(self.rows());
        let mut k = 0;
        for (view, pose) in self.views.iter().zip(&model.poses) {
            for (board, image) in view.board.iter().zip(&view.image) {
                let pixel = camera.project(&(pose * board))?;
                r[k] = pixel.x - image.x;
                r[k + 1] = pixel.y - image.y;
                k += 2;
            }
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn normal(&self, model: &Model, residuals: &DVector<f64>) -> BundleNormal {
        let mut normal = BundleNormal {
            lens: SMatrix::zeros(),
            lens_gradient: SVector::zeros(),
            poses: Vec::with_capacity(self.views.len()),
        };
        let mut k = 0;
        for (view, pose) in self.views.iter().zip(&model.poses) {
            let mut block = PoseBlock {
                normal: Matrix6::zeros(),
                gradient: Vector6::zeros(),
                cross: SMatrix::zeros(),
            };
            for board in &view.board {
                let (by_lens, by_pose) = projection_jacobian(&model.lens, pose, board);
                let r = Vector2::new(residuals[k], residuals[k + 1]);
                normal.lens += by_lens.tr_mul(&by_lens);
                normal.lens_gradient += by_lens.tr_mul(&r);
                block.normal += by_pose.tr_mul(&by_pose);
                block.gradient += by_pose.tr_mul(&r);
                block.cross += by_lens.tr_mul(&by_pose);
                k += 2;
            }
            normal.poses.push(block);
        }
        normal
    }

    fn solve(&self, normal: &BundleNormal, damping: f64) -> Option<DVector<f64>> {
        let reduced = self.reduce(normal, damping)?;
        let lens_step = -reduced.matrix.cholesky()?.solve(&reduced.gradient);
        let mut delta = DVector::zeros(self.free.len() + 6 * normal.poses.len());
        delta.rows_mut(0, self.free.len()).copy_from(&lens_step);
        for (v, (block, (inverse, cross))) in normal.poses.iter().zip(&reduced.poses).enumerate() {
            let pose_step = -inverse * (block.gradient + cross * &lens_step);
            delta
                .fixed_rows_mut::<6>(self.free.len() + 6 * v)
                .copy_from(&pose_step);
        }
        Some(delta)
    }

    fn step(&self, model: &Model, delta: &DVector<f64>) -> Model {
        let mut lens = model.lens;
        for (c, &parameter) in self.free.iter().enumerate() {
            lens[parameter] += delta[c];
        }
        let base = self.free.len();
        let poses = model
            .poses
            .iter()
            .enumerate()
            .map(|(v, pose)| {
                let d = delta.fixed_rows::<6>(base + 6 * v);
                let turn = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
                Isometry3::from_parts(
                    Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
                    turn * pose.rotation,
                )
            })
            .collect();
        Model { lens, poses }
    }
}

/// How the pixel of a board point moves with the lens parameters (`[fx, fy, cx, cy, k1, k2,
/// p1, p2, k3]`) and with the pose (a small rotation ω on the left, then the translation),
/// by the chain rule through [`CameraIntrinsics::distort`]'s plumb-bob formula.
fn projection_jacobian(
    lens: &Lens,
    pose: &Isometry3<f64>,
    board: &Point3<f64>,
) -> (SMatrix<f64, 2, 9>, SMatrix<f64, 2, 6>) {
    let [fx, fy, _, _, k1, k2, p1, p2, k3] = *lens;
    let turned = pose.rotation * board.coords;
    let p = turned + pose.translation.vector;
    let (x, y) = (p.x / p.z, p.y / p.z);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    // d(radial)/d(r²).
    let slope = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let by_lens = SMatrix::<f64, 2, 9>::from_row_slice(&[
        xd,
        0.0,
        1.0,
        0.0,
        fx * x * r2,
        fx * x * r4,
        fx * 2.0 * x * y,
        fx * (r2 + 2.0 * x * x),
        fx * x * r6,
        0.0,
        yd,
        0.0,
        1.0,
        fy * y * r2,
        fy * y * r4,
        fy * (r2 + 2.0 * y * y),
        fy * 2.0 * x * y,
        fy * y * r6,
    ]);
    // The distorted point against the undistorted one.
    let distortion = Matrix2::new(
        radial + 2.0 * x * x * slope + 2.0 * p1 * y + 6.0 * p2 * x,
        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
        radial + 2.0 * y * y * slope + 6.0 * p1 * y + 2.0 * p2 * x,
    );
    let perspective = Matrix2x3::new(1.0 / p.z, 0.0, -x / p.z, 0.0, 1.0 / p.z, -y / p.z);
    let by_point = Matrix2::new(fx, 0.0, 0.0, fy) * distortion * perspective;
    let mut by_pose = SMatrix::<f64, 2, 6>::zeros();
    // Turning by ω moves the point by ω × (R X) = −[R X]× ω.
    by_pose
        .fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(by_point * -turned.cross_matrix()));
    by_pose.fixed_view_mut::<2, 3>(0, 3).copy_from(&by_point);
    (by_lens, by_pose)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::calibration::fixtures::{pi_camera, pose};
    use nalgebra::Point2;

    #[test]
    fn the_projection_jacobian_matches_finite_differences() {
        let camera = pi_camera();
        let [k1, k2, p1, p2, _] = camera.distortion.expect("distorted");
        let lens: Lens = [
            camera.fx, camera.fy, camera.cx, camera.cy, k1, k2, p1, p2, 0.3,
        ];
        let views = [ViewPoints {
            board: vec![Point3::new(0.05, 0.27, 0.0)],
            image: vec![Point2::origin()],
        }];
        let all: Vec<usize> = (0..9).collect();
        let bundle = Bundle {
            views: &views,
            width: 640,
            height: 480,
            free: &all,
        };
        let model = Model {
            lens,
            poses: vec![pose([30.0, -20.0], 10.0, 0.5, [0.1, -0.05])],
        };
        let (by_lens, by_pose) =
            projection_jacobian(&model.lens, &model.poses[0], &views[0].board[0]);
        let column = |c: usize| {
            if c < 9 {
                by_lens.column(c).into_owned()
            } else {
                by_pose.column(c - 9).into_owned()
            }
        };
        for c in 0..15 {
            let h = 1e-7;
            let mut delta = DVector::zeros(15);
            delta[c] = h;
            let ahead = bundle
                .residuals(&bundle.step(&model, &delta))
                .expect("in front");
            delta[c] = -h;
            let behind = bundle
                .residuals(&bundle.step(&model, &delta))
                .expect("in front");
            let numeric = (ahead - behind) / (2.0 * h);
            let numeric = Vector2::new(numeric[0], numeric[1]);
            let analytic = column(c);
            assert!(
                (numeric - analytic).norm() < 1e-5 * (1.0 + numeric.norm()),
                "column {c}: {analytic} against {numeric}"
            );
        }
    }
}
