//! 3 × 3 matrices and 3-vectors: the blocks of the pose graph's normal equations and the
//! small least-squares fits.

/// A 3 × 3 matrix, row-major.
pub(crate) type Mat3 = [[f64; 3]; 3];
/// A 3-vector.
pub(crate) type Vec3 = [f64; 3];

/// The zero matrix.
pub(crate) const ZERO3: Mat3 = [[0.0; 3]; 3];

/// `m · v`.
pub(crate) fn mat_vec(m: &Mat3, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

/// `mᵀ · v`.
pub(crate) fn mat_t_vec(m: &Mat3, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|c| m[0][c] * v[0] + m[1][c] * v[1] + m[2][c] * v[2])
}

/// `aᵀ · diag(w) · b`.
pub(crate) fn at_w_b(a: &Mat3, w: &Vec3, b: &Mat3) -> Mat3 {
    let mut out = ZERO3;
    for (r, row) in out.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[k][r] * w[k] * b[k][c]).sum();
        }
    }
    out
}

/// `a += b`.
pub(crate) fn add(a: &mut Mat3, b: &Mat3) {
    for r in 0..3 {
        for c in 0..3 {
            a[r][c] += b[r][c];
        }
    }
}

/// The determinant.
pub(crate) fn det(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The inverse; the zero matrix for a singular `m`.
pub(crate) fn invert(m: &Mat3) -> Mat3 {
    let det = det(m);
    if det.abs() < 1e-300 {
        return ZERO3;
    }
    let inv = 1.0 / det;
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    [
        [
            c(1, 1, 2, 2) * inv,
            -c(0, 1, 2, 2) * inv,
            c(0, 1, 1, 2) * inv,
        ],
        [
            -c(1, 0, 2, 2) * inv,
            c(0, 0, 2, 2) * inv,
            -c(0, 0, 1, 2) * inv,
        ],
        [
            c(1, 0, 2, 1) * inv,
            -c(0, 0, 2, 1) * inv,
            c(0, 0, 1, 1) * inv,
        ],
    ]
}
