//! The joint-velocity QP: an exact active-set solver for its structure (the default), and
//! clarabel with the solver built once and its data updated in place (the cross-check, or
//! `qp_backend = "clarabel"`).
//!
//! Why two: clarabel 0.11 resets its internal timers at every solve and re-creates a nested
//! timer map, which allocates once per solve (and reads the clock), so it cannot be the hot
//! path of a tick that must not allocate. The problem here is small and structured — six
//! box-bounded variables and one soft row — so an active-set method solves it exactly, in a
//! few iterations, without allocating; tests check it against clarabel and against the
//! KKT conditions.
//!
//! Variables `x = [q̇ (6), s]`, `s ≥ 0` the slack of the separation row.
//! minimise ½ xᵀ P x + qᵀ x with
//!   P = Jᵀ W J + (λ + μ) I  (and ρ on s),   q = −Jᵀ W v_des − μ q̇_posture
//! subject to  lo ≤ q̇ ≤ hi                     (velocity, acceleration, braking-distance bounds)
//!             −nᵀ J_v q̇ − s ≤ b_sep            (do not close on the subject faster than allowed)
//!             s ≥ 0.
//! The task is soft (in the cost) and `lo ≤ hi` holds by construction, so the problem is
//! always feasible. When the unconstrained optimum already satisfies every row it *is* the
//! solution, and the solver is skipped.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Matrix6, Vector6};

use crate::core::kinematics::N_JOINTS;

const N: usize = N_JOINTS + 1;
const ROWS: usize = 2 * N_JOINTS + 2;
/// Nonzeros of P's upper triangle: 6×6 dense upper (21) and the slack.
const P_NNZ: usize = N_JOINTS * (N_JOINTS + 1) / 2 + 1;
/// Nonzeros of A: per joint column (+1, −1, separation), slack column (−1, −1).
const A_NNZ: usize = 3 * N_JOINTS + 2;
/// Penalty on the separation slack.
const SLACK_WEIGHT: f64 = 1e6;

/// One tick's problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpProblem {
    /// Hessian of the joint part (symmetric positive definite).
    pub hessian: Matrix6<f64>,
    /// Linear term of the joint part.
    pub linear: Vector6<f64>,
    pub lower: Vector6<f64>,
    pub upper: Vector6<f64>,
    /// Separation row: `sep_row · q̇ ≤ sep_rhs` (zero row when inactive).
    pub sep_row: Vector6<f64>,
    pub sep_rhs: f64,
}

/// How the tick's velocities were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpPath {
    /// The unconstrained optimum satisfied every constraint.
    Unconstrained,
    /// The backend (active set or clarabel) solved it in this many iterations.
    Solved { iterations: u32 },
    /// The backend did not report success; the caller falls back to a safe command.
    Failed { status: QpFailure },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpFailure {
    AlmostSolved,
    MaxIterations,
    Infeasible,
    Numerical,
    Other,
}

/// Where the solution sits against the rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSolution {
    pub qd: Vector6<f64>,
    pub path: QpPath,
    /// Joints at a bound (bit i = joint i), bit 6 = separation row.
    pub active: u8,
}

/// Which solver runs when the unconstrained optimum is not feasible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum QpBackend {
    #[default]
    ActiveSet,
    Clarabel,
}

pub struct QpSolver {
    backend: QpBackend,
    solver: DefaultSolver<f64>,
    // Vecs (clarabel's update_* take sized containers), allocated once in `new`.
    p_vals: Vec<f64>,
    q_vals: Vec<f64>,
    a_vals: Vec<f64>,
    b_vals: Vec<f64>,
}

fn settings() -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(50)
        .build()
        .expect("static clarabel settings are valid")
}

impl QpSolver {
    /// Builds the solvers once (clarabel with the fixed sparsity pattern).
    pub fn new() -> Self {
        Self::with_backend(QpBackend::ActiveSet)
    }

    pub fn backend(&self) -> QpBackend {
        self.backend
    }

    pub fn with_backend(backend: QpBackend) -> Self {
        // P: upper triangle, column-major: column j holds rows 0..=j.
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        for j in 0..N_JOINTS {
            for i in 0..=j {
                rowval.push(i);
            }
            colptr.push(rowval.len());
        }
        rowval.push(N_JOINTS);
        colptr.push(rowval.len());
        let mut nz = vec![0.0; P_NNZ];
        let mut k = 0;
        for j in 0..N_JOINTS {
            for i in 0..=j {
                nz[k] = if i == j { 1.0 } else { 0.0 };
                k += 1;
            }
        }
        nz[P_NNZ - 1] = SLACK_WEIGHT;
        let p = CscMatrix::new(N, N, colptr, rowval, nz);
        // A: column j (joint) rows j (+1), 6+j (−1), 12 (separation); column 6 rows 12, 13.
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        let mut nz = Vec::new();
        for j in 0..N_JOINTS {
            rowval.extend_from_slice(&[j, N_JOINTS + j, 2 * N_JOINTS]);
            nz.extend_from_slice(&[1.0, -1.0, 0.0]);
            colptr.push(rowval.len());
        }
        rowval.extend_from_slice(&[2 * N_JOINTS, 2 * N_JOINTS + 1]);
        nz.extend_from_slice(&[-1.0, -1.0]);
        colptr.push(rowval.len());
        let a = CscMatrix::new(ROWS, N, colptr, rowval, nz);
        let q = [0.0; N];
        let mut b = [1.0; ROWS];
        b[ROWS - 1] = 0.0;
        let cones = [SupportedConeT::NonnegativeConeT(ROWS)];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings())
            .expect("the QP's fixed structure is valid");
        Self {
            backend,
            solver,
            p_vals: vec![0.0; P_NNZ],
            q_vals: vec![0.0; N],
            a_vals: vec![0.0; A_NNZ],
            b_vals: vec![0.0; ROWS],
        }
    }

    /// Solves one tick's problem. Never allocates once built.
    pub fn solve(&mut self, pb: &QpProblem) -> QpSolution {
        let tol = 1e-9;
        // The unconstrained optimum of the joint part (s = 0); the active-set solver starts
        // from it rather than factorising the same matrix again.
        let mut unconstrained = None;
        if let Some(chol) = pb.hessian.cholesky() {
            let x = chol.solve(&(-pb.linear));
            unconstrained = Some(x);
            let inside = (0..N_JOINTS)
                .all(|i| x[i] >= pb.lower[i] - tol && x[i] <= pb.upper[i] + tol)
                && pb.sep_row.dot(&x) <= pb.sep_rhs + tol;
            if inside && x.iter().all(|v| v.is_finite()) {
                return QpSolution {
                    qd: x,
                    path: QpPath::Unconstrained,
                    active: 0,
                };
            }
        }
        match self.backend {
            QpBackend::ActiveSet => active_set(pb, unconstrained),
            QpBackend::Clarabel => self.solve_clarabel(pb),
        }
    }

    /// The same problem by clarabel's interior-point method.
    pub fn solve_clarabel(&mut self, pb: &QpProblem) -> QpSolution {
        let mut k = 0;
        for j in 0..N_JOINTS {
            for i in 0..=j {
                self.p_vals[k] = pb.hessian[(i, j)];
                k += 1;
            }
        }
        self.p_vals[P_NNZ - 1] = SLACK_WEIGHT;
        for i in 0..N_JOINTS {
            self.q_vals[i] = pb.linear[i];
            self.a_vals[3 * i] = 1.0;
            self.a_vals[3 * i + 1] = -1.0;
            self.a_vals[3 * i + 2] = pb.sep_row[i];
            self.b_vals[i] = pb.upper[i];
            self.b_vals[N_JOINTS + i] = -pb.lower[i];
        }
        self.q_vals[N_JOINTS] = 0.0;
        self.a_vals[3 * N_JOINTS] = -1.0;
        self.a_vals[3 * N_JOINTS + 1] = -1.0;
        self.b_vals[2 * N_JOINTS] = pb.sep_rhs;
        self.b_vals[2 * N_JOINTS + 1] = 0.0;
        let updated = self.solver.update_P(&self.p_vals).is_ok()
            && self.solver.update_q(&self.q_vals).is_ok()
            && self.solver.update_A(&self.a_vals).is_ok()
            && self.solver.update_b(&self.b_vals).is_ok();
        if !updated {
            return QpSolution {
                qd: Vector6::zeros(),
                path: QpPath::Failed {
                    status: QpFailure::Other,
                },
                active: 0,
            };
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = sol.status;
        let x = &sol.x;
        let mut qd = Vector6::zeros();
        for i in 0..N_JOINTS {
            qd[i] = x.get(i).copied().unwrap_or(0.0);
        }
        let path = match status {
            SolverStatus::Solved => QpPath::Solved {
                iterations: sol.iterations,
            },
            other => QpPath::Failed {
                status: match other {
                    SolverStatus::AlmostSolved => QpFailure::AlmostSolved,
                    SolverStatus::MaxIterations | SolverStatus::MaxTime => QpFailure::MaxIterations,
                    SolverStatus::PrimalInfeasible
                    | SolverStatus::DualInfeasible
                    | SolverStatus::AlmostPrimalInfeasible
                    | SolverStatus::AlmostDualInfeasible => QpFailure::Infeasible,
                    SolverStatus::NumericalError | SolverStatus::InsufficientProgress => {
                        QpFailure::Numerical
                    }
                    _ => QpFailure::Other,
                },
            },
        };
        if !qd.iter().all(|v| v.is_finite()) {
            return QpSolution {
                qd: Vector6::zeros(),
                path: QpPath::Failed {
                    status: QpFailure::Numerical,
                },
                active: 0,
            };
        }
        // clamp the interior-point solution onto the box (it is within tolerance of it)
        for i in 0..N_JOINTS {
            qd[i] = qd[i].clamp(pb.lower[i], pb.upper[i]);
        }
        QpSolution {
            qd,
            path,
            active: active_rows(pb, &qd),
        }
    }
}

impl Default for QpSolver {
    fn default() -> Self {
        Self::new()
    }
}

fn active_rows(pb: &QpProblem, qd: &Vector6<f64>) -> u8 {
    let mut active = 0u8;
    for i in 0..N_JOINTS {
        let span = 1e-6 * (1.0 + pb.upper[i].abs().max(pb.lower[i].abs()));
        if qd[i] <= pb.lower[i] + span || qd[i] >= pb.upper[i] - span {
            active |= 1 << i;
        }
    }
    if pb.sep_row.dot(qd) >= pb.sep_rhs - 1e-6 && pb.sep_row.norm() > 0.0 {
        active |= 1 << N_JOINTS;
    }
    active
}

/// Exact solution of `min ½xᵀHx + gᵀx + ½ρ·max(0, aᵀx − b)²` on the box `lo ≤ x ≤ hi` —
/// the QP above with its slack eliminated (`s = max(0, aᵀx − b)`), so both solvers solve the
/// same problem. The soft row is either slack at the optimum (then the box problem without it
/// is the answer) or active (then the box problem with its penalty always on is); at most
/// two box problems are solved.
/// `unconstrained`: the minimiser of the cost without bounds or row, if already known.
fn active_set(pb: &QpProblem, unconstrained: Option<Vector6<f64>>) -> QpSolution {
    let Some((x, it)) = box_qp(&pb.hessian, &pb.linear, &pb.lower, &pb.upper, unconstrained) else {
        return QpSolution {
            qd: Vector6::zeros(),
            path: QpPath::Failed {
                status: QpFailure::Numerical,
            },
            active: 0,
        };
    };
    let a = pb.sep_row;
    if a.norm() == 0.0 || a.dot(&x) <= pb.sep_rhs {
        return QpSolution {
            qd: x,
            path: QpPath::Solved { iterations: it },
            active: active_rows(pb, &x),
        };
    }
    let h = pb.hessian + a * a.transpose() * SLACK_WEIGHT;
    let g = pb.linear - a * (SLACK_WEIGHT * pb.sep_rhs);
    match box_qp(&h, &g, &pb.lower, &pb.upper, None) {
        Some((x, it2)) => QpSolution {
            qd: x,
            path: QpPath::Solved {
                iterations: it + it2,
            },
            active: active_rows(pb, &x),
        },
        None => QpSolution {
            qd: Vector6::zeros(),
            path: QpPath::Failed {
                status: QpFailure::Numerical,
            },
            active: 0,
        },
    }
}

/// `min ½xᵀHx + gᵀx` on a box, H positive definite: the primal active-set method with
/// feasible iterates (a step to the subspace minimiser stops at the first bound it meets and
/// pins it; at a subspace minimiser the pinned variable whose multiplier has the wrong sign
/// is released). Allocation-free; `None` if H is not positive definite or it does not
/// converge in 100 iterations.
fn box_qp(
    h: &Matrix6<f64>,
    g: &Vector6<f64>,
    lo: &Vector6<f64>,
    hi: &Vector6<f64>,
    unconstrained: Option<Vector6<f64>>,
) -> Option<(Vector6<f64>, u32)> {
    // 0: free, -1: at lower, +1: at upper
    let mut pinned = [0i8; N_JOINTS];
    let x_u = match unconstrained {
        Some(x) => x,
        None => h.cholesky()?.solve(&(-g)),
    };
    let mut x = Vector6::zeros();
    for i in 0..N_JOINTS {
        x[i] = x_u[i].clamp(lo[i], hi[i]);
        if x[i] <= lo[i] && x_u[i] < lo[i] {
            pinned[i] = -1;
        } else if x[i] >= hi[i] && x_u[i] > hi[i] {
            pinned[i] = 1;
        }
    }
    for it in 1..=100u32 {
        // Subspace minimiser with the pinned variables at their bounds.
        let mut m = *h;
        let mut rhs = -g;
        for i in (0..N_JOINTS).filter(|&i| pinned[i] != 0) {
            for j in 0..N_JOINTS {
                rhs[j] -= h[(j, i)] * x[i];
            }
        }
        for i in (0..N_JOINTS).filter(|&i| pinned[i] != 0) {
            for j in 0..N_JOINTS {
                m[(i, j)] = 0.0;
                m[(j, i)] = 0.0;
            }
            m[(i, i)] = 1.0;
            rhs[i] = x[i];
        }
        let target = m.cholesky()?.solve(&rhs);
        let step = target - x;
        if step.norm() <= 1e-13 * (1.0 + x.norm()) {
            // At the subspace minimiser: check the pinned variables' multipliers.
            let grad = h * x + g;
            let mut release = (1e-12, N_JOINTS);
            for i in 0..N_JOINTS {
                let wrong = match pinned[i] {
                    -1 => -grad[i], // at a lower bound the gradient must be ≥ 0
                    1 => grad[i],   // at an upper bound it must be ≤ 0
                    _ => 0.0,
                };
                if wrong > release.0 {
                    release = (wrong, i);
                }
            }
            if release.1 == N_JOINTS {
                return x.iter().all(|v| v.is_finite()).then_some((x, it));
            }
            pinned[release.1] = 0;
            continue;
        }
        // Step towards it, stopping at the first bound met.
        let mut alpha = 1.0;
        let mut block = (N_JOINTS, 0i8);
        for i in 0..N_JOINTS {
            if pinned[i] != 0 {
                continue;
            }
            if step[i] < 0.0 {
                let t = (lo[i] - x[i]) / step[i];
                if t < alpha {
                    alpha = t.max(0.0);
                    block = (i, -1);
                }
            } else if step[i] > 0.0 {
                let t = (hi[i] - x[i]) / step[i];
                if t < alpha {
                    alpha = t.max(0.0);
                    block = (i, 1);
                }
            }
        }
        x += step * alpha;
        if block.0 < N_JOINTS {
            let i = block.0;
            x[i] = if block.1 < 0 { lo[i] } else { hi[i] };
            pinned[i] = block.1;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::rng::Rng;

    fn random_problem(rng: &mut Rng, tight: bool) -> QpProblem {
        let m = Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0));
        let hessian = m.transpose() * m + Matrix6::identity() * 0.1;
        let linear = Vector6::from_fn(|_, _| rng.range(-1.0, 1.0));
        let half = if tight { 0.2 } else { 100.0 };
        QpProblem {
            hessian,
            linear,
            lower: Vector6::repeat(-half),
            upper: Vector6::repeat(half),
            sep_row: Vector6::zeros(),
            sep_rhs: 1.0,
        }
    }

    /// The KKT conditions of a box-constrained QP: for each coordinate, the gradient is zero
    /// inside the box and points outwards at an active bound.
    fn kkt_ok(pb: &QpProblem, x: &Vector6<f64>) -> bool {
        let g = pb.hessian * x + pb.linear;
        (0..6).all(|i| {
            let at_lo = x[i] <= pb.lower[i] + 1e-5;
            let at_hi = x[i] >= pb.upper[i] - 1e-5;
            (at_lo && g[i] >= -1e-4) || (at_hi && g[i] <= 1e-4) || g[i].abs() < 1e-4
        })
    }

    #[test]
    fn unconstrained_skip_and_solver_agree() {
        let mut s = QpSolver::new();
        let mut rng = Rng::new(3);
        for _ in 0..50 {
            let pb = random_problem(&mut rng, false);
            let fast = s.solve(&pb);
            assert_eq!(fast.path, QpPath::Unconstrained);
            // force the solver: a row that cuts the optimum by 1e-6, so the constrained
            // solution moves by about that much
            let mut forced = pb;
            forced.sep_row = Vector6::from_fn(|i, _| if i == 0 { 1.0 } else { 0.0 });
            forced.sep_rhs = fast.qd[0] - 1e-6;
            let slow = s.solve_clarabel(&forced);
            assert!(
                matches!(slow.path, QpPath::Solved { .. }),
                "{:?}",
                slow.path
            );
            assert!(
                (slow.qd - fast.qd).norm() < 1e-5,
                "{} vs {}",
                slow.qd,
                fast.qd
            );
        }
    }

    #[test]
    fn box_constrained_solutions_satisfy_kkt() {
        let mut s = QpSolver::new();
        let mut rng = Rng::new(4);
        for _ in 0..100 {
            let pb = random_problem(&mut rng, true);
            let sol = s.solve(&pb);
            assert!(
                (0..6).all(|i| sol.qd[i] >= pb.lower[i] - 1e-9 && sol.qd[i] <= pb.upper[i] + 1e-9)
            );
            assert!(kkt_ok(&pb, &sol.qd), "{:?} {}", sol.path, sol.qd);
        }
    }

    #[test]
    fn active_set_agrees_with_clarabel() {
        let mut s = QpSolver::new();
        let mut rng = Rng::new(5);
        for k in 0..300 {
            let mut pb = random_problem(&mut rng, k % 2 == 0);
            if k % 3 == 0 {
                pb.sep_row = Vector6::from_fn(|_, _| rng.range(-1.0, 1.0));
                pb.sep_rhs = rng.range(-0.2, 0.2);
            }
            let a = active_set(&pb, None);
            let c = s.solve_clarabel(&pb);
            assert!(matches!(a.path, QpPath::Solved { .. }), "{:?}", a.path);
            assert!(matches!(c.path, QpPath::Solved { .. }), "{:?}", c.path);
            let cost = |x: &Vector6<f64>| {
                0.5 * x.dot(&(pb.hessian * x))
                    + pb.linear.dot(x)
                    + 0.5 * SLACK_WEIGHT * (pb.sep_row.dot(x) - pb.sep_rhs).max(0.0).powi(2)
            };
            assert!(
                (a.qd - c.qd).norm() < 1e-4,
                "problem {k}: {} vs {}",
                a.qd,
                c.qd
            );
            assert!(
                cost(&a.qd) <= cost(&c.qd) + 1e-7,
                "problem {k}: active set cost {} above clarabel's {}",
                cost(&a.qd),
                cost(&c.qd)
            );
        }
    }

    #[test]
    fn separation_row_holds_via_the_slack_when_it_can() {
        let mut s = QpSolver::with_backend(QpBackend::Clarabel);
        let pb = QpProblem {
            hessian: Matrix6::identity(),
            linear: -Vector6::repeat(1.0),
            lower: Vector6::repeat(-2.0),
            upper: Vector6::repeat(2.0),
            sep_row: Vector6::new(1.0, 1.0, 0.0, 0.0, 0.0, 0.0),
            sep_rhs: 0.5,
        };
        let sol = s.solve(&pb);
        assert!(matches!(sol.path, QpPath::Solved { .. }));
        assert!(pb.sep_row.dot(&sol.qd) <= 0.5 + 1e-5, "{}", sol.qd);
        assert!(sol.active & (1 << 6) != 0);
    }
}
