//! Logistic regression (the paper's `eq:gradient_decend`), L2-regularised and class-weighted:
//!
//! ```text
//! min_beta  sum_n w_n (ln(1 + e^{t_n}) - y_n t_n) + lambda/2 |beta|^2,   t_n = sum_k beta_k u_n^i_k v_n^j_k
//! ```
//!
//! with labels `y = 1` (free) and `y = 0` (occupied). Without the regulariser, separable data
//! (the usual case on a clean map) drives `|beta|` to infinity. Two solvers: Newton/IRLS (the
//! default; with 15 unknowns the exact Hessian is cheap and about 8 iterations suffice) and
//! BFGS (the paper's, several times more iterations), both with a backtracking line search.
//!
//! Samples come in rows of equal `v` (a grid row), so every sum over samples is a sum over
//! rows of per-row power sums of `u`: the Hessian entry for monomials `a`, `b` is
//! `sum_rows v^(j_a + j_b) sum_n c_n u_n^(i_a + i_b)`. That costs about 25 operations per
//! sample instead of the 120 of the dense outer product.

use nalgebra::{DMatrix, DVector};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    #[default]
    Newton,
    Bfgs,
}

/// Samples sharing one `v`.
#[derive(Debug, Clone, Default)]
pub struct Row {
    pub v: f64,
    pub u: Vec<f64>,
    pub y: Vec<f64>,
    pub w: Vec<f64>,
}

/// The result of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    pub beta: Vec<f64>,
    pub iterations: usize,
    /// The gradient and (Newton) Hessian at `beta`, for continuing after [`reweight`].
    grad: DVector<f64>,
    hess: Option<DMatrix<f64>>,
}

/// Where a fit starts.
#[derive(Debug, Clone)]
pub enum Start<'a> {
    /// The constant that fits the label balance.
    Balance,
    /// Given coefficients (for example a fit over a larger window, re-expanded).
    Coefficients(&'a [f64]),
    /// Where an earlier fit on the same samples ended, after [`reweight`] if the weights changed.
    Continue(Fit),
}

fn softplus(t: f64) -> f64 {
    // ln(1 + e) = e to double precision for e < 1e-9 (saves a log per far sample).
    let e = (-t.abs()).exp();
    t.max(0.0) + if e < 1e-9 { e } else { e.ln_1p() }
}

const D: usize = super::poly::MAX_DEGREE + 1;

/// The highest total degree of the monomials.
fn degree_of(mono: &[[u32; 2]]) -> usize {
    mono.iter()
        .map(|m| (m[0] + m[1]) as usize)
        .max()
        .unwrap_or(0)
}

/// `1 / (1 + e^-t)` from one exponential of a non-positive number (no overflow).
#[inline]
fn sigmoid(t: f64) -> f64 {
    let e = (-t.abs()).exp();
    if t >= 0.0 {
        1.0 / (1.0 + e)
    } else {
        e / (1.0 + e)
    }
}

/// Weighted moments `sum_n r_n u^a v^b` (a + b <= degree) and `sum_n c_n u^a v^b`
/// (a + b <= 2 degree) of residuals `r` and curvatures `c`: every gradient entry is one of the
/// first, every Hessian entry one of the second.
struct Moments<const DEG: usize> {
    r: [[f64; 2 * D]; 2 * D],
    c: [[f64; 2 * D]; 2 * D],
}

impl<const DEG: usize> Moments<DEG> {
    fn new() -> Self {
        Moments {
            r: [[0.0; 2 * D]; 2 * D],
            c: [[0.0; 2 * D]; 2 * D],
        }
    }

    /// Adds one row of samples at `v`, given its power sums `sum r u^a` and `sum c u^a`.
    #[inline]
    fn add_row(&mut self, v: f64, r_sum: &[f64], c_sum: &[f64]) {
        let mut pv = 1.0;
        for b in 0..=2 * DEG {
            for a in 0..=2 * DEG - b {
                self.c[a][b] += pv * c_sum[a];
                if a + b <= DEG {
                    self.r[a][b] += pv * r_sum[a];
                }
            }
            pv *= v;
        }
    }

    fn gradient(&self, mono: &[[u32; 2]]) -> DVector<f64> {
        DVector::from_iterator(
            mono.len(),
            mono.iter().map(|m| self.r[m[0] as usize][m[1] as usize]),
        )
    }

    fn hessian(&self, mono: &[[u32; 2]]) -> DMatrix<f64> {
        DMatrix::from_fn(mono.len(), mono.len(), |a, b| {
            let (ma, mb) = (mono[a], mono[b]);
            self.c[(ma[0] + mb[0]) as usize][(ma[1] + mb[1]) as usize]
        })
    }
}

struct Problem<'a> {
    rows: &'a [Row],
    mono: &'a [[u32; 2]],
    degree: usize,
    lambda: f64,
}

/// The BFGS update of the inverse Hessian `hinv` after a step from `beta` (gradient `g`) to
/// `b` (gradient `g_new`); none where the curvature `s . y` is not positive.
fn bfgs_update(
    hinv: &mut DMatrix<f64>,
    b: &[f64],
    beta: &[f64],
    g_new: &DVector<f64>,
    g: &DVector<f64>,
) {
    let k = b.len();
    let s = DVector::from_iterator(k, b.iter().zip(beta).map(|(a, c)| a - c));
    let yv = g_new - g;
    let sy = s.dot(&yv);
    if sy > 1e-300 {
        let rho = 1.0 / sy;
        let i = DMatrix::<f64>::identity(k, k);
        let left = &i - rho * &s * yv.transpose();
        let right = &i - rho * &yv * s.transpose();
        *hinv = &left * &*hinv * &right + rho * &s * s.transpose();
    }
}

impl Problem<'_> {
    /// Where a fit begins, with its derivatives there: an earlier fit's end (`Continue`, of
    /// the same size and solver), given finite coefficients, else the constant that fits the
    /// label balance.
    fn start(&self, start: Start<'_>, newton: bool) -> Fit {
        let k = self.mono.len();
        let (beta, grad, hess) = match start {
            Start::Continue(f) if f.beta.len() == k && f.hess.is_some() == newton => {
                (f.beta, f.grad, f.hess)
            }
            Start::Coefficients(b) if b.len() == k && b.iter().all(|x| x.is_finite()) => {
                let (g, h) = self.derivatives(b, newton);
                (b.to_vec(), g, h)
            }
            _ => {
                let (sw, swy) = self
                    .rows
                    .iter()
                    .flat_map(|r| r.w.iter().zip(&r.y))
                    .fold((0.0, 0.0), |(a, b), (w, y)| (a + w, b + w * y));
                let pbar = (swy / sw).clamp(1e-6, 1.0 - 1e-6);
                let mut b = vec![0.0; k];
                b[0] = (pbar / (1.0 - pbar)).ln();
                let (g, h) = self.derivatives(&b, newton);
                (b, g, h)
            }
        };
        Fit {
            beta,
            iterations: 0,
            grad,
            hess,
        }
    }

    /// Per-row coefficients of `t` as a polynomial in `u`: `q_i = sum_{k: i_k = i} beta_k v^j_k`.
    fn q(&self, beta: &[f64], v: f64) -> [f64; D] {
        let pv = super::poly::powers::<D>(v);
        let mut q = [0.0; D];
        for (m, b) in self.mono.iter().zip(beta) {
            q[m[0] as usize] += b * pv[m[1] as usize];
        }
        q
    }

    fn t(&self, q: &[f64; D], u: f64) -> f64 {
        let mut t = 0.0;
        for i in (0..=self.degree).rev() {
            t = t * u + q[i];
        }
        t
    }

    /// The loss.
    fn loss(&self, beta: &[f64]) -> f64 {
        let mut f = 0.5 * self.lambda * beta.iter().map(|b| b * b).sum::<f64>();
        for row in self.rows {
            let q = self.q(beta, row.v);
            for n in 0..row.u.len() {
                let t = self.t(&q, row.u[n]);
                f += row.w[n] * (softplus(t) - row.y[n] * t);
            }
        }
        f
    }

    /// The gradient, and with `hess` the Hessian, in one pass of per-row power sums. The loss
    /// itself is not needed by the line search (see `step`) and costs a log per sample.
    fn derivatives(&self, beta: &[f64], hess: bool) -> (DVector<f64>, Option<DMatrix<f64>>) {
        // The per-sample loop is the hot spot: with the degree known at compile time it unrolls.
        match self.degree {
            1 => self.derivatives_of::<1>(beta, hess),
            2 => self.derivatives_of::<2>(beta, hess),
            3 => self.derivatives_of::<3>(beta, hess),
            4 => self.derivatives_of::<4>(beta, hess),
            5 => self.derivatives_of::<5>(beta, hess),
            _ => self.derivatives_of::<6>(beta, hess),
        }
    }

    fn derivatives_of<const DEG: usize>(
        &self,
        beta: &[f64],
        hess: bool,
    ) -> (DVector<f64>, Option<DMatrix<f64>>) {
        assert!(
            self.degree == DEG && DEG < D,
            "moments dispatched at degree {DEG} for a degree-{} fit",
            self.degree
        );
        let mut mom = Moments::<DEG>::new();
        for row in self.rows {
            let q = self.q(beta, row.v);
            let mut r_sum = [0.0; D];
            let mut c_sum = [0.0; 2 * D];
            for ((&u, &y), &w) in row.u.iter().zip(&row.y).zip(&row.w) {
                let mut t = 0.0;
                for i in (0..=DEG).rev() {
                    t = t * u + q[i];
                }
                let s = sigmoid(t);
                let r = w * (s - y);
                let c = w * s * (1.0 - s);
                let mut p = 1.0;
                for e in 0..=2 * DEG {
                    if e <= DEG {
                        r_sum[e] += r * p;
                    }
                    c_sum[e] += c * p;
                    p *= u;
                }
            }
            mom.add_row(row.v, &r_sum, &c_sum);
        }
        let mut g = mom.gradient(self.mono);
        for (g, b) in g.iter_mut().zip(beta) {
            *g += self.lambda * b;
        }
        let h = hess.then(|| {
            let mut h = mom.hessian(self.mono);
            h.set_diagonal(&(h.diagonal().add_scalar(self.lambda)));
            h
        });
        (g, h)
    }

    /// Backtracking (Armijo) along the descent direction `dir`: the accepted step length and
    /// point with its derivatives.
    ///
    /// The loss is convex, so `f(b + a d) <= f(b) + a g(b + a d).d`: a candidate whose
    /// directional derivative is already at most `c` times the starting one meets Armijo's
    /// condition without evaluating the loss. Only when that test fails (the step overshot the
    /// minimum along the line) is the loss itself compared.
    #[allow(clippy::type_complexity)]
    fn step(
        &self,
        beta: &[f64],
        g: &DVector<f64>,
        dir: &DVector<f64>,
        hess: bool,
    ) -> Option<(f64, Vec<f64>, DVector<f64>, Option<DMatrix<f64>>)> {
        const C: f64 = 1e-4;
        let slope = g.dot(dir);
        if !(slope < 0.0) {
            return None;
        }
        let mut f0 = None;
        let mut step = 1.0;
        for _ in 0..40 {
            let cand: Vec<f64> = beta
                .iter()
                .zip(dir.iter())
                .map(|(b, d)| b + step * d)
                .collect();
            let (g1, h1) = self.derivatives(&cand, hess);
            if g1.dot(dir) <= C * slope {
                return Some((step, cand, g1, h1));
            }
            let f0 = *f0.get_or_insert_with(|| self.loss(beta));
            if self.loss(&cand) <= f0 + C * step * slope {
                return Some((step, cand, g1, h1));
            }
            step *= 0.5;
        }
        None
    }
}

/// Multiplies the weights of `samples` (row, place in the row) by `factor` and updates the
/// gradient and Hessian that `fit` ended with to match, so that a fit started from it with
/// [`Start::Continue`] needs no pass over all samples first.
pub fn reweight(
    fit: &mut Fit,
    rows: &mut [Row],
    mono: &[[u32; 2]],
    samples: &[(usize, usize)],
    factor: f64,
) {
    match degree_of(mono) {
        0 | 1 => reweight_of::<1>(fit, rows, mono, samples, factor),
        2 => reweight_of::<2>(fit, rows, mono, samples, factor),
        3 => reweight_of::<3>(fit, rows, mono, samples, factor),
        4 => reweight_of::<4>(fit, rows, mono, samples, factor),
        5 => reweight_of::<5>(fit, rows, mono, samples, factor),
        _ => reweight_of::<6>(fit, rows, mono, samples, factor),
    }
}

fn reweight_of<const DEG: usize>(
    fit: &mut Fit,
    rows: &mut [Row],
    mono: &[[u32; 2]],
    samples: &[(usize, usize)],
    factor: f64,
) {
    let mut mom = Moments::<DEG>::new();
    let dense = super::poly::Dense::new(mono, &fit.beta);
    for &(r, n) in samples {
        let Some(row) = rows.get_mut(r) else { continue };
        let (Some(&u), Some(&y), Some(w)) = (row.u.get(n), row.y.get(n), row.w.get_mut(n)) else {
            continue;
        };
        let dw = *w * (factor - 1.0);
        *w *= factor;
        let s = sigmoid(dense.value(u, row.v));
        let pu = super::poly::powers::<{ 2 * D }>(u);
        let r_sum = pu.map(|p| dw * (s - y) * p);
        let c_sum = pu.map(|p| dw * s * (1.0 - s) * p);
        mom.add_row(row.v, &r_sum, &c_sum);
    }
    fit.grad += mom.gradient(mono);
    if let Some(h) = fit.hess.as_mut() {
        *h += mom.hessian(mono);
    }
}

/// The loss `sum_n w_n (ln(1 + e^t_n) - y_n t_n) + lambda/2 |beta|^2` of `beta`.
pub fn logistic_loss(rows: &[Row], mono: &[[u32; 2]], lambda: f64, beta: &[f64]) -> f64 {
    let degree = degree_of(mono);
    Problem {
        rows,
        mono,
        degree: degree.min(D - 1),
        lambda,
    }
    .loss(beta)
}

/// How a fit runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    pub solver: Solver,
    /// Stop when a step lowers the loss, to first order, by at most this share of the total
    /// sample weight (or when the gradient vanishes to 1e-9 of it).
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl FitOptions {
    /// The defaults of a solver. Newton converges quadratically, so a loose tolerance costs
    /// little accuracy: a barrier is certified after the fit, not trusted for being optimal.
    /// BFGS takes many small steps, and only a tight tolerance brings it near the optimum.
    pub fn new(solver: Solver) -> Self {
        match solver {
            Solver::Newton => FitOptions {
                solver,
                tolerance: 1e-5,
                max_iterations: 50,
            },
            Solver::Bfgs => FitOptions {
                solver,
                tolerance: 1e-17,
                max_iterations: 5000,
            },
        }
    }
}

/// A fit that cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error(
        "{samples} samples, {monomials} monomials of degree {degree} (needs samples, monomials, degree below {D})"
    )]
    Problem {
        samples: usize,
        monomials: usize,
        degree: usize,
    },
    #[error("row {row}'s labels or weights do not match its samples")]
    RowShape { row: usize },
}

/// Fits the coefficients of `mono` (degree at most `MAX_DEGREE`) to the samples, from `start`.
pub fn fit_logistic(
    rows: &[Row],
    mono: &[[u32; 2]],
    lambda: f64,
    start: Start<'_>,
    opts: &FitOptions,
) -> Result<Fit, FitError> {
    let n: usize = rows.iter().map(|r| r.u.len()).sum();
    let degree = degree_of(mono);
    if n == 0 || mono.is_empty() || degree >= D {
        return Err(FitError::Problem {
            samples: n,
            monomials: mono.len(),
            degree,
        });
    }
    if let Some(row) = rows
        .iter()
        .position(|r| r.y.len() != r.u.len() || r.w.len() != r.u.len())
    {
        return Err(FitError::RowShape { row });
    }
    let p = Problem {
        rows,
        mono,
        degree,
        lambda,
    };
    let k = mono.len();
    let newton = opts.solver == Solver::Newton;
    let Fit {
        mut beta,
        grad: mut g,
        hess: mut h,
        ..
    } = p.start(start, newton);
    let total_w: f64 = rows.iter().flat_map(|r| &r.w).sum::<f64>().max(1.0);
    let tol = 1e-9 * total_w;
    let tol_decrease = opts.tolerance * total_w;
    let mut hinv = DMatrix::<f64>::identity(k, k) * (1.0 / total_w);
    let max_iter = opts.max_iterations;
    let fit = |beta, iterations, grad, hess| Fit {
        beta,
        iterations,
        grad,
        hess,
    };
    for it in 1..=max_iter {
        if g.amax() < tol {
            return Ok(fit(beta, it - 1, g, h));
        }
        let dir = if newton {
            match h.as_ref().and_then(|h| h.clone().cholesky()) {
                Some(ch) => -ch.solve(&g),
                None => -g.clone(),
            }
        } else {
            -(&hinv * &g)
        };
        let Some((alpha, b, g_new, h_new)) = p.step(&beta, &g, &dir, newton) else {
            return Ok(fit(beta, it, g, h));
        };
        if !newton {
            bfgs_update(&mut hinv, &b, &beta, &g_new, &g);
        }
        let stop = -alpha * g.dot(&dir) <= tol_decrease;
        (beta, g, h) = (b, g_new, h_new);
        if stop {
            return Ok(fit(beta, it, g, h));
        }
    }
    Ok(fit(beta, max_iter, g, h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::poly;

    /// A disc of label 0 inside label 1, on a 41 x 41 lattice of [-1, 1]^2.
    fn disc() -> Vec<Row> {
        (0..41)
            .map(|b| {
                let v = b as f64 / 20.0 - 1.0;
                let u: Vec<f64> = (0..41).map(|a| a as f64 / 20.0 - 1.0).collect();
                let y = u
                    .iter()
                    .map(|u| if u * u + v * v < 0.25 { 0.0 } else { 1.0 })
                    .collect();
                Row {
                    v,
                    w: vec![1.0; u.len()],
                    u,
                    y,
                }
            })
            .collect()
    }

    #[test]
    fn newton_and_bfgs_reach_the_same_optimum() {
        let m = poly::monomials(4);
        let rows = disc();
        // Both run to a tight tolerance here.
        let newton = FitOptions {
            tolerance: 1e-12,
            ..FitOptions::new(Solver::Newton)
        };
        let a = fit_logistic(&rows, &m, 1e-2, Start::Balance, &newton).unwrap();
        let bfgs = FitOptions::new(Solver::Bfgs);
        let b = fit_logistic(&rows, &m, 1e-2, Start::Balance, &bfgs).unwrap();
        let (la, lb) = (
            logistic_loss(&rows, &m, 1e-2, &a.beta),
            logistic_loss(&rows, &m, 1e-2, &b.beta),
        );
        assert!((la - lb).abs() < 1e-6 * la, "{la} vs {lb}");
        let d = a
            .beta
            .iter()
            .zip(&b.beta)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-3, "beta differ by {d}");
        assert!(
            a.iterations < 20 && b.iterations > a.iterations,
            "{} vs {}",
            a.iterations,
            b.iterations
        );
        assert!(poly::eval(&m, &a.beta, 0.0, 0.0) < 0.0 && poly::eval(&m, &a.beta, 0.9, 0.9) > 0.0);
    }

    /// The row-sum derivatives equal the dense ones (finite differences of the loss).
    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let m = poly::monomials(4);
        let rows = disc();
        let p = Problem {
            rows: &rows,
            mono: &m,
            degree: 4,
            lambda: 0.1,
        };
        let beta: Vec<f64> = (0..15).map(|k| (k as f64 * 0.37).sin()).collect();
        let (g, h) = p.derivatives(&beta, true);
        let h = h.unwrap();
        let e = 1e-6;
        for a in 0..15 {
            let mut bp = beta.clone();
            bp[a] += e;
            let mut bm = beta.clone();
            bm[a] -= e;
            let fd = (p.loss(&bp) - p.loss(&bm)) / (2.0 * e);
            assert!(
                (fd - g[a]).abs() < 1e-4 * g[a].abs().max(1.0),
                "g[{a}]: {fd} vs {}",
                g[a]
            );
            let (gp, _) = p.derivatives(&bp, false);
            let (gm, _) = p.derivatives(&bm, false);
            for b in 0..15 {
                let fd = (gp[b] - gm[b]) / (2.0 * e);
                assert!(
                    (fd - h[(a, b)]).abs() < 1e-4 * h[(a, b)].abs().max(1.0),
                    "H[{a},{b}]"
                );
            }
        }
    }

    /// `reweight` leaves the fit's gradient and Hessian equal to a fresh pass over the samples.
    #[test]
    fn reweight_updates_the_derivatives_exactly() {
        let m = poly::monomials(4);
        let mut rows = disc();
        let opts = FitOptions::new(Solver::Newton);
        let mut fit = fit_logistic(&rows, &m, 1e-2, Start::Balance, &opts).unwrap();
        let samples = [(3, 7), (20, 20), (20, 21), (40, 0)];
        reweight(&mut fit, &mut rows, &m, &samples, 4.0);
        assert_eq!(rows[20].w[20], 4.0);
        let p = Problem {
            rows: &rows,
            mono: &m,
            degree: 4,
            lambda: 1e-2,
        };
        let (g, h) = p.derivatives(&fit.beta, true);
        let scale = g.amax().max(1.0);
        assert!((&g - &fit.grad).amax() < 1e-9 * scale, "gradient");
        let h = h.unwrap();
        assert!(
            (&h - fit.hess.as_ref().unwrap()).amax() < 1e-9 * h.amax(),
            "Hessian"
        );
        // Continuing from it converges like a fresh start on the new weights.
        let a = fit_logistic(&rows, &m, 1e-2, Start::Continue(fit), &opts).unwrap();
        let b = fit_logistic(&rows, &m, 1e-2, Start::Balance, &opts).unwrap();
        let (la, lb) = (
            logistic_loss(&rows, &m, 1e-2, &a.beta),
            logistic_loss(&rows, &m, 1e-2, &b.beta),
        );
        assert!((la - lb).abs() < 1e-5 * la, "{la} vs {lb}");
    }

    #[test]
    fn one_class_and_empty_inputs() {
        let m = poly::monomials(4);
        let mut rows = disc();
        for r in &mut rows {
            r.y.fill(1.0);
        }
        let opts = FitOptions::new(Solver::Newton);
        let f = fit_logistic(&rows, &m, 1e-2, Start::Balance, &opts).unwrap();
        assert!(f.beta.iter().all(|b| b.is_finite()) && f.beta[0] > 0.0);
        assert!(fit_logistic(&[], &m, 1e-2, Start::Balance, &opts).is_err());
    }
}
