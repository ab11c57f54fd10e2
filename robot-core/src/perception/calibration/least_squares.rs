//! Levenberg–Marquardt for the calibration's least-squares problems: the homographies' and
//! the final fit's.

use nalgebra::{DMatrix, DVector};

/// A dense problem's normal equations: `JᵀJ` and `Jᵀr`.
pub(super) struct DenseNormal {
    pub(super) matrix: DMatrix<f64>,
    pub(super) gradient: DVector<f64>,
}

/// Damping is proportional to the normal matrix's diagonal, at least this: a parameter
/// nothing depends on still gets a finite step.
pub(super) const MIN_DIAGONAL: f64 = 1e-12;

/// A nonlinear least-squares problem: residuals, the normal equations of their linearisation
/// (in whatever form solves fastest), and how a step changes the state (rotations do not add).
pub(super) trait LeastSquares {
    type State: Clone;
    type Normal;
    /// The residuals; `None` where the state has none (a point behind the camera).
    fn residuals(&self, state: &Self::State) -> Option<DVector<f64>>;
    /// `JᵀJ` and `Jᵀr` at `state`, whose residuals are `residuals`.
    fn normal(&self, state: &Self::State, residuals: &DVector<f64>) -> Self::Normal;
    /// The step δ solving `(JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr`; `None` if singular.
    fn solve(&self, normal: &Self::Normal, damping: f64) -> Option<DVector<f64>>;
    /// The state after a step.
    fn step(&self, state: &Self::State, delta: &DVector<f64>) -> Self::State;
}

/// Where Levenberg–Marquardt stopped, with the residuals and normal equations there.
pub(super) struct Minimum<S, N> {
    pub(super) state: S,
    pub(super) residuals: DVector<f64>,
    pub(super) normal: N,
    pub(super) iterations: u32,
}

/// Converged when a step lowers the sum of squares by less than this share.
const CONVERGED: f64 = 1e-12;

/// Damping beyond this and still no step lowers the cost: a minimum.
const MAX_DAMPING: f64 = 1e10;

/// Levenberg–Marquardt with Marquardt's scaling (the damping proportional to the normal
/// matrix's diagonal, so that parameters of any unit are damped alike). `None` if the start
/// has no residuals.
pub(super) fn levenberg_marquardt<P: LeastSquares>(
    problem: &P,
    start: P::State,
    max_iterations: u32,
) -> Option<Minimum<P::State, P::Normal>> {
    let mut state = start;
    let mut residuals = problem.residuals(&state)?;
    let mut normal = problem.normal(&state, &residuals);
    let mut cost = residuals.norm_squared();
    let mut damping = 1e-3;
    let mut iterations = 0;
    while iterations < max_iterations && cost > 0.0 {
        iterations += 1;
        let mut accepted = None;
        while accepted.is_none() && damping < MAX_DAMPING {
            let candidate = problem
                .solve(&normal, damping)
                .map(|delta| problem.step(&state, &delta));
            match candidate.and_then(|c| problem.residuals(&c).map(|r| (c, r))) {
                Some((c, r)) if r.norm_squared() < cost => accepted = Some((c, r)),
                _ => damping *= 10.0,
            }
        }
        let Some((next, next_residuals)) = accepted else {
            break;
        };
        let next_cost = next_residuals.norm_squared();
        let converged = cost - next_cost <= CONVERGED * cost;
        normal = problem.normal(&next, &next_residuals);
        state = next;
        residuals = next_residuals;
        cost = next_cost;
        damping = (damping / 10.0).max(1e-12);
        if converged {
            break;
        }
    }
    Some(Minimum {
        state,
        residuals,
        normal,
        iterations,
    })
}
