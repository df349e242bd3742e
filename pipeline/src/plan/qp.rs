//! The CBF-QP (`eq:cbf-qp-final`): `min (u - u_ref)^2` subject to every HOCBF row
//! `a_i u + b_i >= 0` and `u_min <= u <= u_max`. With a scalar control the feasible set is an
//! interval, so the closed form intersects intervals and clamps `u_ref` into the result;
//! clarabel solves the same problem as a general QP (and would take a control of any size).

use super::cbf::Row;

/// Rows whose `|a|` is below this (relative to the row's size) no longer depend on `u`:
/// they hold or they make the QP infeasible.
pub const ZERO_COEFF: f64 = 1e-9;

/// A solver of the scalar CBF-QP; `None` when infeasible.
pub trait QpSolver {
    fn solve(&mut self, rows: &[Row], u_ref: f64, bounds: [f64; 2]) -> Option<f64>;
}

/// Interval intersection.
#[derive(Debug, Clone, Copy, Default)]
pub struct ClosedForm;

impl QpSolver for ClosedForm {
    fn solve(&mut self, rows: &[Row], u_ref: f64, [mut lo, mut hi]: [f64; 2]) -> Option<f64> {
        for r in rows {
            if r.a.abs() <= ZERO_COEFF * (1.0 + r.b.abs()) {
                if r.b < 0.0 {
                    return None;
                }
            } else if r.a > 0.0 {
                lo = lo.max(-r.b / r.a);
            } else {
                hi = hi.min(-r.b / r.a);
            }
        }
        (lo <= hi).then(|| u_ref.clamp(lo, hi))
    }
}

/// Clarabel's interior-point method.
#[derive(Debug, Clone)]
pub struct Clarabel {
    pub tolerance: f64,
}

impl Default for Clarabel {
    fn default() -> Self {
        Clarabel { tolerance: 1e-8 }
    }
}

impl QpSolver for Clarabel {
    fn solve(&mut self, rows: &[Row], u_ref: f64, [lo, hi]: [f64; 2]) -> Option<f64> {
        use clarabel::algebra::CscMatrix;
        use clarabel::solver::{
            DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
        };
        // Constraints as A u + s = b, s >= 0:  -a u <= b,  u <= hi,  -u <= -lo.
        let m = rows.len() + 2;
        let mut vals: Vec<f64> = rows.iter().map(|r| -r.a).collect();
        vals.extend([1.0, -1.0]);
        let mut b: Vec<f64> = rows.iter().map(|r| r.b).collect();
        b.extend([hi, -lo]);
        let a = CscMatrix::new(m, 1, vec![0, m], (0..m).collect(), vals);
        let p = CscMatrix::new(1, 1, vec![0, 1], vec![0], vec![2.0]);
        let q = [-2.0 * u_ref];
        // Tight tolerances first; where the interior-point method stalls on them (it can, near
        // the boundary), once more at clarabel's defaults. Only a proof of infeasibility, or
        // a second failure, is read as infeasible.
        for tol in [self.tolerance, 1e-8] {
            let settings = DefaultSettingsBuilder::default()
                .verbose(false)
                .tol_gap_abs(tol)
                .tol_gap_rel(tol)
                .tol_feas(tol)
                .max_iter(1000)
                // Equilibration makes this one-variable problem stall (seen: MaxIterations
                // far from the optimum on a feasible instance).
                .equilibrate_enable(false)
                .build()
                .ok()?;
            let mut solver =
                DefaultSolver::new(&p, &q, &a, &b, &[NonnegativeConeT(m)], settings).ok()?;
            solver.solve();
            tracing::trace!("clarabel status {:?}", solver.solution.status);
            match solver.solution.status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => {
                    return solver.solution.x.first().copied();
                }
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    return None;
                }
                _ => {}
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn intervals() {
        let mut cf = ClosedForm;
        assert_eq!(cf.solve(&[], 0.3, [-1.0, 1.0]), Some(0.3));
        assert_eq!(
            cf.solve(&[Row { a: 1.0, b: -0.5 }], 0.0, [-1.0, 1.0]),
            Some(0.5)
        );
        assert_eq!(
            cf.solve(&[Row { a: -2.0, b: -1.0 }], 0.0, [-1.0, 1.0]),
            Some(-0.5)
        );
        assert_eq!(cf.solve(&[Row { a: 1.0, b: -2.0 }], 0.0, [-1.0, 1.0]), None);
        // A row that no longer depends on u: it holds, or nothing does.
        assert_eq!(
            cf.solve(&[Row { a: 0.0, b: 0.1 }], 0.2, [-1.0, 1.0]),
            Some(0.2)
        );
        assert_eq!(
            cf.solve(&[Row { a: 1e-15, b: -0.1 }], 0.2, [-1.0, 1.0]),
            None
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// Closed form and clarabel agree on random instances away from the knife edge.
        #[test]
        fn closed_form_agrees_with_clarabel(
            raw in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 0..8),
            u_ref in -1.5f64..1.5,
        ) {
            // Normalised rows, omega coefficients well away from zero.
            let rows: Vec<Row> = raw.iter().map(|&(a, b)| {
                let a = if a.abs() < 0.05 { 0.05f64.copysign(a) } else { a };
                let n = a.hypot(b);
                Row { a: a / n, b: b / n }
            }).collect();
            let bounds = [-1.0, 1.0];
            let cf = ClosedForm.solve(&rows, u_ref, bounds);
            // The feasible interval's width decides the fairness of the test.
            let (mut lo, mut hi) = (bounds[0], bounds[1]);
            for r in &rows {
                if r.a > 0.0 { lo = lo.max(-r.b / r.a) } else { hi = hi.min(-r.b / r.a) }
            }
            prop_assume!((hi - lo).abs() > 1e-6);
            let cl = Clarabel { tolerance: 1e-11 }.solve(&rows, u_ref, bounds);
            prop_assert_eq!(cf.is_some(), cl.is_some(), "verdicts differ: {:?} vs {:?} (interval {} .. {})", cf, cl, lo, hi);
            if let (Some(a), Some(b)) = (cf, cl) {
                prop_assert!((a - b).abs() <= 1e-6, "{} vs {}", a, b);
            }
        }
    }
}
