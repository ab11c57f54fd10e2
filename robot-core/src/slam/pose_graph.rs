//! A 2-D pose graph and its least-squares optimisation (Gauss–Newton; each step solved by
//! preconditioned conjugate gradients on the sparse normal equations). The first node is held
//! fixed.

use crate::geometry::{wrap_angle, Pose2};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// A measured relative pose between two nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The node the measurement is expressed in.
    pub from: usize,
    /// The node it measures.
    pub to: usize,
    /// The pose of `to` in the frame of `from`.
    pub measurement: Pose2,
    /// Inverse variances of x, y (metres⁻²) and heading (rad⁻²).
    pub information: [f64; 3],
    /// The scale of a Cauchy kernel on this edge's χ², or `None` for plain least squares: an
    /// edge that disagrees with the rest by many σ then pulls less (loop closures that may be
    /// false matches).
    pub robust_scale: Option<f64>,
}

/// Nodes (poses in the map frame) and the edges between them.
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    /// The node poses.
    pub nodes: Vec<Pose2>,
    /// The measurements.
    pub edges: Vec<Edge>,
}

impl PoseGraph {
    /// The residual of an edge: the measured pose of `to` against the one the nodes imply,
    /// in the frame of the measurement.
    fn residual(&self, e: &Edge) -> Vector3<f64> {
        let predicted = self.nodes[e.from].between(self.nodes[e.to]);
        let r = e.measurement.between(predicted);
        Vector3::new(r.x, r.y, wrap_angle(r.theta))
    }

    fn edge_chi2(&self, e: &Edge) -> f64 {
        let r = self.residual(e);
        r.component_mul(&r).dot(&Vector3::from(e.information))
    }

    /// The cost minimised: Σ eᵀ Ω e, through the Cauchy kernel ρ(s) = c² ln(1 + s/c²) on
    /// robust edges.
    pub fn chi2(&self) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let s = self.edge_chi2(e);
                e.robust_scale
                    .map_or(s, |c| c * c * (1.0 + s / (c * c)).ln())
            })
            .sum()
    }

    /// The plain weighted squared error Σ eᵀ Ω e, every edge at full weight: how much the
    /// nodes disagree with all the measurements, false ones included.
    pub fn least_squares_chi2(&self) -> f64 {
        self.edges.iter().map(|e| self.edge_chi2(e)).sum()
    }

    /// Jacobians of the residual with respect to the two nodes.
    fn jacobians(&self, e: &Edge) -> (Matrix3<f64>, Matrix3<f64>) {
        let (xi, xj) = (self.nodes[e.from], self.nodes[e.to]);
        let (si, ci) = xi.theta.sin_cos();
        let (sz, cz) = e.measurement.theta.sin_cos();
        let (dx, dy) = (xj.x - xi.x, xj.y - xi.y);
        // Rzᵀ·Riᵀ and Rzᵀ·(dRiᵀ/dθ)·(tj − ti).
        let rzt = Matrix2::new(cz, sz, -sz, cz);
        let rr = rzt * Matrix2::new(ci, si, -si, ci);
        let d = rzt * Vector2::new(-si * dx + ci * dy, -ci * dx - si * dy);
        let a = Matrix3::new(
            -rr.m11, -rr.m12, d.x, //
            -rr.m21, -rr.m22, d.y, //
            0.0, 0.0, -1.0,
        );
        let b = Matrix3::new(
            rr.m11, rr.m12, 0.0, //
            rr.m21, rr.m22, 0.0, //
            0.0, 0.0, 1.0,
        );
        (a, b)
    }

    /// Runs up to `iterations` Gauss–Newton steps; stops early when the error stops falling.
    /// Returns the final χ².
    pub fn optimize(&mut self, iterations: usize) -> f64 {
        let n = self.nodes.len();
        let mut chi2 = self.chi2();
        if n < 2 || self.edges.is_empty() {
            return chi2;
        }
        for _ in 0..iterations {
            let mut diagonal = vec![Matrix3::zeros(); n];
            let mut off: Vec<(usize, usize, Matrix3<f64>)> = Vec::with_capacity(self.edges.len());
            let mut b = vec![Vector3::zeros(); n];
            for e in &self.edges {
                let r = self.residual(e);
                let (ja, jb) = self.jacobians(e);
                // Iteratively reweighted: the Cauchy kernel's weight at the current residual.
                let chi2 = self.edge_chi2(e);
                let weight = e.robust_scale.map_or(1.0, |c| 1.0 / (1.0 + chi2 / (c * c)));
                let w = Matrix3::from_diagonal(&(Vector3::from(e.information) * weight));
                diagonal[e.from] += ja.transpose() * w * ja;
                diagonal[e.to] += jb.transpose() * w * jb;
                off.push((e.from, e.to, ja.transpose() * w * jb));
                let wr = w * r;
                b[e.from] += ja.transpose() * wr;
                b[e.to] += jb.transpose() * wr;
            }
            // Hold the first node: its row and column become the identity.
            off.retain(|&(i, j, _)| i != 0 && j != 0);
            diagonal[0] = Matrix3::identity();
            b[0] = Vector3::zeros();
            let rhs: Vec<Vector3<f64>> = b.iter().map(|v| -v).collect();
            let step = conjugate_gradients(&diagonal, &off, &rhs, 4 * n + 100, 1e-10);
            let previous = self.nodes.clone();
            for (node, d) in self.nodes.iter_mut().zip(&step) {
                *node = Pose2::new(node.x + d.x, node.y + d.y, node.theta + d.z);
            }
            let next = self.chi2();
            if !next.is_finite() || next > chi2 {
                self.nodes = previous;
                break;
            }
            let converged = chi2 - next < 1e-6 * chi2.max(1e-12);
            chi2 = next;
            if converged {
                break;
            }
        }
        chi2
    }
}

/// Solves H x = rhs for the block-sparse symmetric H given by its diagonal blocks and its
/// upper off-diagonal blocks, with block-Jacobi preconditioning.
fn conjugate_gradients(
    diagonal: &[Matrix3<f64>],
    off: &[(usize, usize, Matrix3<f64>)],
    rhs: &[Vector3<f64>],
    iterations: usize,
    tolerance: f64,
) -> Vec<Vector3<f64>> {
    let multiply = |x: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
        let mut y: Vec<Vector3<f64>> = diagonal.iter().zip(x).map(|(m, v)| m * v).collect();
        for &(i, j, ref m) in off {
            y[i] += m * x[j];
            y[j] += m.transpose() * x[i];
        }
        y
    };
    let dot = |a: &[Vector3<f64>], b: &[Vector3<f64>]| -> f64 {
        a.iter().zip(b).map(|(u, v)| u.dot(v)).sum()
    };
    // Block Jacobi; a singular block (a node no edge reaches) contributes nothing.
    let preconditioner: Vec<Matrix3<f64>> = diagonal
        .iter()
        .map(|m| m.try_inverse().unwrap_or_else(Matrix3::zeros))
        .collect();
    let precondition = |r: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
        preconditioner.iter().zip(r).map(|(m, v)| m * v).collect()
    };
    let mut x = vec![Vector3::zeros(); rhs.len()];
    let mut r = rhs.to_vec();
    let mut z = precondition(&r);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let target = tolerance * dot(rhs, rhs).max(1e-300);
    for _ in 0..iterations {
        if dot(&r, &r) <= target {
            break;
        }
        let hp = multiply(&p);
        let php = dot(&p, &hp);
        if php.abs() < 1e-300 {
            break;
        }
        let alpha = rz / php;
        for ((xi, ri), (pi, hpi)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&hp)) {
            *xi += alpha * pi;
            *ri -= alpha * hpi;
        }
        z = precondition(&r);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for (pi, zi) in p.iter_mut().zip(&z) {
            *pi = zi + beta * *pi;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight drive with exact odometry and one wrong closure claiming the end is back at
    /// the start: least squares bends the path towards it, the Cauchy kernel barely does.
    #[test]
    fn a_robust_kernel_resists_a_false_closure() {
        let run = |robust_scale: Option<f64>| {
            let mut graph = PoseGraph::default();
            for k in 0..20 {
                graph.nodes.push(Pose2::new(k as f64 * 0.5, 0.0, 0.0));
                if k > 0 {
                    graph.edges.push(Edge {
                        from: k - 1,
                        to: k,
                        measurement: Pose2::new(0.5, 0.0, 0.0),
                        information: [100.0, 100.0, 400.0],
                        robust_scale: None,
                    });
                }
            }
            graph.edges.push(Edge {
                from: 0,
                to: 19,
                measurement: Pose2::new(0.0, 0.0, 0.0),
                information: [400.0, 400.0, 2500.0],
                robust_scale,
            });
            graph.optimize(30);
            graph.nodes[19].x
        };
        let (plain, robust) = (run(None), run(Some(3.0)));
        assert!(plain < 5.0, "least squares should give way: {plain}");
        assert!(robust > 9.0, "the kernel should hold the path: {robust}");
    }

    /// A square loop driven with odometry that turns 5 % too little, closed by one edge.
    #[test]
    fn a_loop_closure_pulls_a_drifting_square_shut() {
        let truth: Vec<Pose2> = (0..40)
            .map(|k| {
                let side = k / 10;
                let s = (k % 10) as f64 * 0.4;
                match side {
                    0 => Pose2::new(s, 0.0, 0.0),
                    1 => Pose2::new(4.0, s, std::f64::consts::FRAC_PI_2),
                    2 => Pose2::new(4.0 - s, 4.0, std::f64::consts::PI),
                    _ => Pose2::new(0.0, 4.0 - s, -std::f64::consts::FRAC_PI_2),
                }
            })
            .collect();
        let mut graph = PoseGraph::default();
        let mut pose = truth[0];
        graph.nodes.push(pose);
        for k in 1..truth.len() {
            let true_motion = truth[k - 1].between(truth[k]);
            let odometry = Pose2::new(true_motion.x, true_motion.y, true_motion.theta * 0.95);
            pose = pose.compose(odometry);
            graph.nodes.push(pose);
            graph.edges.push(Edge {
                from: k - 1,
                to: k,
                measurement: odometry,
                information: [100.0, 100.0, 400.0],
                robust_scale: None,
            });
        }
        let drift = graph.nodes[39].position().distance_to(truth[39].position());
        assert!(drift > 0.5, "the test needs drift: {drift}");
        graph.edges.push(Edge {
            from: 0,
            to: 39,
            measurement: truth[0].between(truth[39]),
            information: [1e4, 1e4, 1e4],
            robust_scale: None,
        });
        let before = graph.chi2();
        let after = graph.optimize(20);
        assert!(after < before * 0.1, "{before} → {after}");
        let closed = graph.nodes[39].position().distance_to(truth[39].position());
        assert!(closed < 0.1, "end still {closed} m off");
        assert_eq!(graph.nodes[0], truth[0]);
    }
}
