//! Zhang's closed-form start: each view's homography (Hartley's normalised DLT, then refined),
//! the intrinsics from all of them, and each view's pose from its homography.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion,
    Vector2, Vector3,
};

use super::least_squares::{levenberg_marquardt, DenseNormal, LeastSquares, MIN_DIAGONAL};
use super::{CalibrationError, Lens};

/// A similarity taking `points` to their centroid at the origin and mean distance √2, as
/// Hartley's normalised DLT needs; `None` if they all coincide.
fn normalising_transform(
    points: impl Iterator<Item = Point2<f64>> + Clone,
) -> Option<Matrix3<f64>> {
    let n = points.clone().count() as f64;
    let centroid = points.clone().fold(Vector2::zeros(), |s, p| s + p.coords) / n;
    let spread = points.map(|p| (p.coords - centroid).norm()).sum::<f64>() / n;
    if !spread.is_finite() || spread <= 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / spread;
    Some(Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Applies a plane homography to a point.
fn transfer(h: &Matrix3<f64>, p: &Point2<f64>) -> Option<Point2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    let z = q.z;
    (z.abs() > 1e-12).then(|| Point2::new(q.x / z, q.y / z))
}

/// A view whose DLT solution is not this much better than the next is not a plane seen
/// face-on enough: its points are (nearly) in a line.
const MIN_NULL_SPACE_GAP: f64 = 1e-6;

/// The homography taking the board's plane (x, y) to the image: Hartley's normalised DLT,
/// then refined by minimising the transfer error as Zhang does. `None` if the points do not
/// fix one.
pub(super) fn fit_homography(board: &[Point3<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    if board.len() < 4 || board.len() != image.len() {
        return None;
    }
    let from_board = normalising_transform(board.iter().map(|p| Point2::new(p.x, p.y)))?;
    let from_image = normalising_transform(image.iter().copied())?;
    let to_image = from_image.try_inverse()?;
    let from = board
        .iter()
        .map(|p| transfer(&from_board, &Point2::new(p.x, p.y)))
        .collect::<Option<Vec<_>>>()?;
    let to = image
        .iter()
        .map(|p| transfer(&from_image, p))
        .collect::<Option<Vec<_>>>()?;
    // Two rows a point; at least nine, so that the SVD has the null vector.
    let rows = (2 * from.len()).max(9);
    let mut a = DMatrix::zeros(rows, 9);
    for (k, (p, q)) in from.iter().zip(&to).enumerate() {
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r = 2 * k;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v]);
    }
    let h = smallest_singular_vector(a, MIN_NULL_SPACE_GAP)?;
    let start = Matrix3::from_row_slice(h.as_slice());
    let problem = HomographyFit {
        from: &from,
        to: &to,
    };
    let refined = levenberg_marquardt(&problem, start, HOMOGRAPHY_ITERATIONS)?.state;
    let h = to_image * refined * from_board;
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// Iterations refining a homography: it starts close, a few suffice.
const HOMOGRAPHY_ITERATIONS: u32 = 20;

/// The unit vector `a` shrinks most, if only one does: the next smallest singular value must
/// be at least `gap` times the largest, else a whole plane of vectors fits about as well.
fn smallest_singular_vector(a: DMatrix<f64>, gap: f64) -> Option<DVector<f64>> {
    let svd = a.try_svd(false, true, f64::EPSILON, 10_000)?;
    let v_t = svd.v_t.as_ref()?;
    let values = &svd.singular_values;
    let n = values.len();
    let (largest, next) = (values[0], values[n.checked_sub(2)?]);
    (next > gap * largest).then(|| v_t.row(n - 1).transpose())
}

/// The minimisation of a homography's transfer error (in normalised coordinates).
struct HomographyFit<'a> {
    from: &'a [Point2<f64>],
    to: &'a [Point2<f64>],
}

impl LeastSquares for HomographyFit<'_> {
    type State = Matrix3<f64>;
    type Normal = DenseNormal;

    fn residuals(&self, h: &Matrix3<f64>) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(2 * self.from.len());
        for (k, (p, q)) in self.from.iter().zip(self.to).enumerate() {
            let image = transfer(h, p)?;
            r[2 * k] = image.x - q.x;
            r[2 * k + 1] = image.y - q.y;
        }
        Some(r)
    }

    fn normal(&self, h: &Matrix3<f64>, residuals: &DVector<f64>) -> DenseNormal {
        let mut j = DMatrix::zeros(2 * self.from.len(), 9);
        for (k, p) in self.from.iter().enumerate() {
            let q = h * Vector3::new(p.x, p.y, 1.0);
            let (u, v) = (q.x / q.z, q.y / q.z);
            let point = [p.x / q.z, p.y / q.z, 1.0 / q.z];
            for (c, &d) in point.iter().enumerate() {
                j[(2 * k, c)] = d;
                j[(2 * k, 6 + c)] = -u * d;
                j[(2 * k + 1, 3 + c)] = d;
                j[(2 * k + 1, 6 + c)] = -v * d;
            }
        }
        DenseNormal {
            matrix: j.tr_mul(&j),
            gradient: j.tr_mul(residuals),
        }
    }

    fn solve(&self, normal: &DenseNormal, damping: f64) -> Option<DVector<f64>> {
        let mut damped = normal.matrix.clone();
        for i in 0..damped.nrows() {
            damped[(i, i)] += damping * normal.matrix[(i, i)].max(MIN_DIAGONAL);
        }
        Some(-damped.cholesky()?.solve(&normal.gradient))
    }

    fn step(&self, h: &Matrix3<f64>, delta: &DVector<f64>) -> Matrix3<f64> {
        let stepped = h + Matrix3::from_row_slice(delta.as_slice());
        // The scale is free; keeping it at 1 keeps the steps comparable.
        stepped / stepped.norm()
    }
}

/// Zhang's closed form with zero skew: each homography `[h1 h2 h3]` constrains
/// `B = K⁻ᵀ K⁻¹` by `h1ᵀ B h2 = 0` and `h1ᵀ B h1 = h2ᵀ B h2`; `b = (B11, B22, B13, B23, B33)`
/// is the null vector of the stacked constraints. `[fx, fy, cx, cy]`, px.
pub(super) fn closed_form_intrinsics(
    homographies: &[Matrix3<f64>],
    width: u32,
    height: u32,
) -> Result<[f64; 4], CalibrationError> {
    // Pixels centred and scaled to about ±1, so that the constraints' terms are comparable.
    let (w, h) = (f64::from(width), f64::from(height));
    let s = 2.0 / (w + h);
    let to_unit = Matrix3::new(s, 0.0, -s * w / 2.0, 0.0, s, -s * h / 2.0, 0.0, 0.0, 1.0);
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (a, b) = (h.column(i), h.column(j));
        [
            a[0] * b[0],
            a[1] * b[1],
            a[2] * b[0] + a[0] * b[2],
            a[2] * b[1] + a[1] * b[2],
            a[2] * b[2],
        ]
    };
    let mut constraints = DMatrix::zeros(2 * homographies.len(), 5);
    for (k, homography) in homographies.iter().enumerate() {
        let unit = to_unit * homography;
        let unit = unit / unit.norm();
        let (v11, v12, v22) = (v(&unit, 0, 0), v(&unit, 0, 1), v(&unit, 1, 1));
        constraints.row_mut(2 * k).copy_from_slice(&v12);
        for c in 0..5 {
            constraints[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    let b = smallest_singular_vector(constraints, MIN_CONSTRAINT_GAP).ok_or(
        CalibrationError::Degenerate("the board's orientations are too alike"),
    )?;
    let b = if b[0] < 0.0 { -b } else { b };
    let (b11, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4]);
    // B is positive definite up to its scale, `scale` > 0.
    let scale = b33 - b13 * b13 / b11 - b23 * b23 / b22;
    let definite = b11 > 0.0 && b22 > 0.0 && scale > 0.0;
    let (fx, fy) = ((scale / b11).sqrt() / s, (scale / b22).sqrt() / s);
    let (cx, cy) = (-b13 / b11 / s + w / 2.0, -b23 / b22 / s + h / 2.0);
    let inside = (0.0..=w).contains(&cx) && (0.0..=h).contains(&cy);
    if definite && inside && fx.is_finite() && fy.is_finite() {
        Ok([fx, fy, cx, cy])
    } else {
        Err(CalibrationError::Degenerate(
            "the homographies fit no pinhole camera",
        ))
    }
}

/// Zhang's constraints must single out one `b`: the next smallest singular value at least this
/// share of the largest. Views of the board all facing the camera the same way leave several.
const MIN_CONSTRAINT_GAP: f64 = 1e-3;

/// The board's pose from its homography `H ~ K [r1 r2 t]`, the rotation made orthonormal;
/// `None` if `K` does not explain it.
pub(super) fn pose_from_homography(h: &Matrix3<f64>, lens: &Lens) -> Option<Isometry3<f64>> {
    let k = Matrix3::new(lens[0], 0.0, lens[2], 0.0, lens[1], lens[3], 0.0, 0.0, 1.0);
    let m = k.try_inverse()? * h;
    let norm = m.column(0).norm();
    if norm.is_nan() || norm <= 0.0 {
        return None;
    }
    // The board is in front of the camera: t has positive depth.
    let scale = if m[(2, 2)] < 0.0 { -1.0 } else { 1.0 } / norm;
    let (r1, r2) = (m.column(0) * scale, m.column(1) * scale);
    let approximate = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = approximate.try_svd(true, true, f64::EPSILON, 10_000)?;
    let (mut u, v_t) = (svd.u?, svd.v_t?);
    if (u * v_t).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    let rotation = Rotation3::from_matrix_unchecked(u * v_t);
    let translation = m.column(2) * scale;
    Some(Isometry3::from_parts(
        Translation3::from(translation.into_owned()),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_homography_is_recovered() {
        let truth = Matrix3::new(500.0, 20.0, 300.0, -10.0, 480.0, 200.0, 0.1, 0.2, 1.0);
        let board: Vec<Point3<f64>> = (0..20)
            .map(|k| Point3::new(f64::from(k % 5) * 0.05, f64::from(k / 5) * 0.07, 0.0))
            .collect();
        let image: Vec<Point2<f64>> = board
            .iter()
            .map(|p| transfer(&truth, &Point2::new(p.x, p.y)).expect("finite"))
            .collect();
        let h = fit_homography(&board, &image).expect("a homography");
        let (a, b) = (h / h[(2, 2)], truth / truth[(2, 2)]);
        assert!((a - b).norm() < 1e-8 * b.norm(), "{a} against {b}");
        // Points in a line fix no homography.
        let line: Vec<Point3<f64>> = (0..8)
            .map(|k| Point3::new(f64::from(k), 0.0, 0.0))
            .collect();
        let seen: Vec<Point2<f64>> = (0..8).map(|k| Point2::new(f64::from(k), 1.0)).collect();
        assert_eq!(fit_homography(&line, &seen), None);
    }
}
