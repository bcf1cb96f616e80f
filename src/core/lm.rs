//! Levenberg–Marquardt for small dense least-squares problems: the one loop behind the
//! bar-and-room calibration ([`super::calibration`]) and the hand-eye refinement
//! ([`super::handeye`]). Each step solves the damped normal equations in their
//! square-root form, `[J; √λ·I] d = [−r; 0]`, by SVD: better conditioned than forming JᵀJ,
//! which squares the condition number of problems that are weak in some direction (the
//! bilinear calibration, a hand-eye set whose bar turned little).

use nalgebra::{DMatrix, DVector};

/// How the damping starts and when the search ends.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// The first damping λ.
    pub lambda: f64,
    /// An accepted step that lowers the cost by no more than this fraction of it ends the
    /// search.
    pub rel_tol: f64,
    /// At most this many linearisations.
    pub max_iterations: usize,
}

/// Where the search ended.
#[derive(Debug, Clone)]
pub struct Outcome<S> {
    pub x: S,
    pub cost: f64,
    /// Linearisations made (the last one found no step that lowers the cost, or a step
    /// within `rel_tol`).
    pub iterations: usize,
}

/// Minimises `cost` from `x0`. `linearise(x)` gives the Jacobian and the residuals at `x`,
/// whose squares sum to `cost(x)` (data rows and any prior rows alike); `step(x, d)` moves
/// `x` by the solution `d` of the damped system. A step is kept if the cost does not grow
/// (then λ ← max(λ/3, 1e-12)), else λ ← 10·λ and the step is solved again, ten times at most.
/// `None` if a damped system cannot be solved.
pub fn minimise<S: Clone>(
    x0: S,
    settings: &Settings,
    mut linearise: impl FnMut(&S) -> (DMatrix<f64>, DVector<f64>),
    step: impl Fn(&S, &[f64]) -> S,
    cost: impl Fn(&S) -> f64,
) -> Option<Outcome<S>> {
    let mut x = x0;
    let mut c = cost(&x);
    let mut lambda = settings.lambda;
    let mut iterations = 0;
    for it in 0..settings.max_iterations {
        iterations = it + 1;
        let (jac, r) = linearise(&x);
        let (rows, params) = jac.shape();
        let mut damped = DMatrix::zeros(rows + params, params);
        damped.rows_mut(0, rows).copy_from(&jac);
        let mut rhs = DVector::zeros(rows + params);
        rhs.rows_mut(0, rows).copy_from(&(-&r));
        let mut improved = false;
        for _ in 0..10 {
            for p in 0..params {
                damped[(rows + p, p)] = lambda.sqrt();
            }
            let d = damped.clone().svd(true, true).solve(&rhs, 1e-14).ok()?;
            let trial = step(&x, d.as_slice());
            let tc = cost(&trial);
            if tc.is_finite() && tc <= c {
                let done = c - tc <= settings.rel_tol * c.max(1e-30);
                x = trial;
                c = tc;
                lambda = (lambda / 3.0).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    Some(Outcome {
        x,
        cost: c,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares (r = [10(y − x²), 1 − x]): the minimum is (1, 1), down
    /// a curved valley that plain Gauss–Newton steps overshoot.
    #[test]
    fn finds_the_rosenbrock_minimum() {
        let res = |x: &[f64; 2]| DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]);
        let out = minimise(
            [-1.2, 1.0],
            &Settings {
                lambda: 1e-3,
                rel_tol: 1e-15,
                max_iterations: 200,
            },
            |x| {
                let jac = DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]);
                (jac, res(x))
            },
            |x, d| [x[0] + d[0], x[1] + d[1]],
            |x| res(x).norm_squared(),
        )
        .unwrap();
        assert!(
            (out.x[0] - 1.0).abs() < 1e-6 && (out.x[1] - 1.0).abs() < 1e-6,
            "{:?}",
            out.x
        );
        assert!(out.cost < 1e-12);
        assert!(out.iterations > 1 && out.iterations < 200);
    }

    /// A linear problem is solved in one accepted step (λ tiny against JᵀJ), and the next
    /// linearisation finds nothing left to gain.
    #[test]
    fn a_linear_problem_takes_one_step() {
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 2.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![1.0, 2.0, 4.0]);
        let res = |x: &DVector<f64>| &a * x - &b;
        let out = minimise(
            DVector::zeros(2),
            &Settings {
                lambda: 1e-12,
                rel_tol: 1e-12,
                max_iterations: 100,
            },
            |x| (a.clone(), res(x)),
            |x, d| x + DVector::from_column_slice(d),
            |x| res(x).norm_squared(),
        )
        .unwrap();
        let exact = a.clone().svd(true, true).solve(&b, 1e-14).unwrap();
        assert!((&out.x - &exact).norm() < 1e-9);
        assert_eq!(out.iterations, 2);
    }

    /// A cost that is NaN everywhere but at the start: no step is kept, the start comes back.
    #[test]
    fn a_cost_that_never_improves_keeps_the_start() {
        let out = minimise(
            [3.0],
            &Settings {
                lambda: 1e-3,
                rel_tol: 1e-12,
                max_iterations: 100,
            },
            |x| {
                (
                    DMatrix::from_element(1, 1, 1.0),
                    DVector::from_element(1, x[0]),
                )
            },
            |x, d| [x[0] + d[0]],
            |x| if x[0] == 3.0 { 9.0 } else { f64::NAN },
        )
        .unwrap();
        assert_eq!(out.x, [3.0]);
        assert_eq!(out.iterations, 1);
    }
}
