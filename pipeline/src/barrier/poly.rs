//! Bivariate polynomials of degree `d` in window-normalised coordinates, with their
//! derivatives in map coordinates and exact bounds over axis-aligned boxes.

/// The monomials `u^i w^j` with `i + j <= degree`, by total degree then falling `i`:
/// `[0,0], [1,0], [0,1], [2,0], [1,1], [0,2], ...` (the paper's `eq:states`).
pub fn monomials(degree: u32) -> Vec<[u32; 2]> {
    let mut v = Vec::new();
    for total in 0..=degree {
        for j in 0..=total {
            v.push([total - j, j]);
        }
    }
    v
}

/// Powers `x^0 .. x^n`.
#[inline]
pub fn powers<const N: usize>(x: f64) -> [f64; N] {
    let mut p = [1.0; N];
    for k in 1..N {
        p[k] = p[k - 1] * x;
    }
    p
}

/// Maximum supported degree (coefficient re-expansion uses fixed arrays).
pub const MAX_DEGREE: usize = 6;
const P: usize = MAX_DEGREE + 1;

/// `sum_k c_k u^i_k w^j_k`.
pub fn eval(mono: &[[u32; 2]], coef: &[f64], u: f64, w: f64) -> f64 {
    let pu = powers::<P>(u);
    let pw = powers::<P>(w);
    mono.iter()
        .zip(coef)
        .map(|(m, c)| c * pu[m[0] as usize] * pw[m[1] as usize])
        .sum()
}

/// Value, gradient and Hessian with respect to (u, w).
pub fn eval_d2(mono: &[[u32; 2]], coef: &[f64], u: f64, w: f64) -> (f64, [f64; 2], [f64; 3]) {
    let pu = powers::<P>(u);
    let pw = powers::<P>(w);
    let (mut h, mut gu, mut gw, mut huu, mut huw, mut hww) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (m, &c) in mono.iter().zip(coef) {
        let (i, j) = (m[0] as usize, m[1] as usize);
        let (fi, fj) = (i as f64, j as f64);
        h += c * pu[i] * pw[j];
        if i >= 1 {
            gu += c * fi * pu[i - 1] * pw[j];
        }
        if j >= 1 {
            gw += c * fj * pu[i] * pw[j - 1];
        }
        if i >= 2 {
            huu += c * fi * (fi - 1.0) * pu[i - 2] * pw[j];
        }
        if i >= 1 && j >= 1 {
            huw += c * fi * fj * pu[i - 1] * pw[j - 1];
        }
        if j >= 2 {
            hww += c * fj * (fj - 1.0) * pu[i] * pw[j - 2];
        }
    }
    (h, [gu, gw], [huu, huw, hww])
}

fn binom(n: usize, k: usize) -> f64 {
    const T: [[f64; P]; P] = {
        let mut t = [[0.0; P]; P];
        let mut n = 0;
        while n < P {
            t[n][0] = 1.0;
            let mut k = 1;
            while k <= n {
                t[n][k] = t[n - 1][k - 1] + if k < n { t[n - 1][k] } else { 0.0 };
                k += 1;
            }
            n += 1;
        }
        t
    };
    T[n][k]
}

/// Exact range bound of the polynomial over the box `[uc - du, uc + du] x [wc - dw, wc + dw]`:
/// the polynomial is re-expanded about the box centre, `p(uc + a, wc + b) = sum a_pq a^p b^q`,
/// and every non-constant term is bounded by `|a_pq| du^p dw^q`. Returns (lower, upper).
pub fn bound_box(
    mono: &[[u32; 2]],
    coef: &[f64],
    uc: f64,
    wc: f64,
    du: f64,
    dw: f64,
) -> (f64, f64) {
    let pu = powers::<P>(uc);
    let pw = powers::<P>(wc);
    let a = reexpand_dense(mono, coef, [uc, wc], [1.0, 1.0]);
    let du_p = powers::<P>(du);
    let dw_p = powers::<P>(dw);
    let mut spread = 0.0;
    for p in 0..P {
        for q in 0..P - p {
            if p + q > 0 {
                spread += a[p][q].abs() * du_p[p] * dw_p[q];
            }
        }
    }
    // The re-expansion rounds a little: widen by a relative epsilon of the terms' size.
    let scale: f64 = mono
        .iter()
        .zip(coef)
        .map(|(m, c)| c.abs() * pu[m[0] as usize].abs().max(1.0) * pw[m[1] as usize].abs().max(1.0))
        .sum();
    let eps = 1e-12 * scale;
    (a[0][0] - spread - eps, a[0][0] + spread + eps)
}

/// The coefficients, on the same monomials, of `q(u, w) = p(a_u + b_u u, a_w + b_w w)`: the
/// polynomial `p` seen from another window (`a` is the new window's centre and `b` its half-size,
/// both in `p`'s normalised coordinates).
pub fn reexpand(mono: &[[u32; 2]], coef: &[f64], a: [f64; 2], b: [f64; 2]) -> Vec<f64> {
    let t = reexpand_dense(mono, coef, a, b);
    mono.iter()
        .map(|m| t[m[0] as usize][m[1] as usize])
        .collect()
}

/// [`reexpand`] as a dense table `t[p][q]` of the coefficients of `u^p w^q`.
fn reexpand_dense(mono: &[[u32; 2]], coef: &[f64], a: [f64; 2], b: [f64; 2]) -> [[f64; P]; P] {
    let (au, aw) = (powers::<P>(a[0]), powers::<P>(a[1]));
    let (bu, bw) = (powers::<P>(b[0]), powers::<P>(b[1]));
    let mut t = [[0.0f64; P]; P];
    for (m, &c) in mono.iter().zip(coef) {
        let (i, j) = (m[0] as usize, m[1] as usize);
        for p in 0..=i {
            let cu = c * binom(i, p) * au[i - p] * bu[p];
            for q in 0..=j {
                t[p][q] += cu * binom(j, q) * aw[j - q] * bw[q];
            }
        }
    }
    t
}

/// A polynomial as a dense triangle of coefficients `a[i][j]` of `u^i w^j`, for evaluating one
/// polynomial at many points: nested Horner, no powers and no branches per term.
#[derive(Debug, Clone, Copy)]
pub struct Dense {
    a: [[f64; P]; P],
    degree: usize,
}

impl Dense {
    pub fn new(mono: &[[u32; 2]], coef: &[f64]) -> Self {
        let mut a = [[0.0; P]; P];
        let mut degree = 0;
        for (m, &c) in mono.iter().zip(coef) {
            let (i, j) = (m[0] as usize, m[1] as usize);
            a[i][j] += c;
            degree = degree.max(i + j);
        }
        Dense { a, degree }
    }

    /// The value.
    #[inline]
    pub fn value(&self, u: f64, w: f64) -> f64 {
        let d = self.degree;
        let mut h = 0.0;
        for i in (0..=d).rev() {
            let mut q = 0.0;
            for j in (0..=d - i).rev() {
                q = q * w + self.a[i][j];
            }
            h = h * u + q;
        }
        h
    }

    /// The value and the gradient with respect to (u, w).
    #[inline]
    pub fn value_grad(&self, u: f64, w: f64) -> (f64, [f64; 2]) {
        let d = self.degree;
        // q_i(w) = sum_j a_ij w^j and its derivative, then Horner in u over the q_i.
        let (mut h, mut hu, mut hw) = (0.0, 0.0, 0.0);
        for i in (0..=d).rev() {
            let (mut q, mut dq) = (0.0, 0.0);
            for j in (0..=d - i).rev() {
                dq = dq * w + q;
                q = q * w + self.a[i][j];
            }
            hu = hu * u + h;
            h = h * u + q;
            hw = hw * u + dq;
        }
        (h, [hu, hw])
    }
}

/// A cheaper bound for many small boxes of one polynomial: first-order terms exactly at each
/// box centre, every higher-order term bounded once for the whole window.
///
/// For `|uc|, |wc| <= 1` (box centres inside the window) the Taylor coefficient `a_pq` of the
/// re-expansion is at most `sum_k |c_k| C(i_k, p) C(j_k, q)` in magnitude, so the terms of order
/// two and more add at most `M2 = sum_{p+q>=2} du^p dw^q sum_k |c_k| C(i_k, p) C(j_k, q)`.
#[derive(Debug, Clone, Copy)]
pub struct CellBounds {
    dense: Dense,
    du: f64,
    dw: f64,
    m2: f64,
}

impl CellBounds {
    pub fn new(mono: &[[u32; 2]], coef: &[f64], du: f64, dw: f64) -> Self {
        let du_p = powers::<P>(du);
        let dw_p = powers::<P>(dw);
        let mut m2 = 0.0;
        for (m, &c) in mono.iter().zip(coef) {
            let (i, j) = (m[0] as usize, m[1] as usize);
            for (p, dup) in du_p.iter().enumerate().take(i + 1) {
                for (q, dwq) in dw_p.iter().enumerate().take(j + 1) {
                    if p + q >= 2 {
                        m2 += c.abs() * binom(i, p) * binom(j, q) * dup * dwq;
                    }
                }
            }
        }
        CellBounds {
            dense: Dense::new(mono, coef),
            du,
            dw,
            m2: m2 * (1.0 + 1e-12),
        }
    }

    /// The value at (u, w).
    pub fn value(&self, u: f64, w: f64) -> f64 {
        self.dense.value(u, w)
    }

    /// The value at the box centre (uc, wc), `|uc|, |wc| <= 1`, and (lower, upper) bounds over
    /// the box of half-widths (du, dw) around it.
    pub fn bound(&self, uc: f64, wc: f64) -> (f64, (f64, f64)) {
        let (h, g) = self.dense.value_grad(uc, wc);
        // The remainder bound holds inside the window only: outside it, claim nothing (a
        // check in every build, so the release-built tests keep it).
        if !(uc.abs() <= 1.0 + 1e-9 && wc.abs() <= 1.0 + 1e-9) {
            return (h, (f64::NEG_INFINITY, f64::INFINITY));
        }
        let spread = g[0].abs() * self.du + g[1].abs() * self.dw + self.m2;
        let eps = 1e-12 * (h.abs() + spread + 1.0);
        (h, (h - spread - eps, h + spread + eps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn degree_four_has_fifteen_monomials_in_the_paper_order() {
        let m = monomials(4);
        assert_eq!(m.len(), 15);
        assert_eq!(&m[..6], &[[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]);
        assert_eq!(m[14], [0, 4]);
    }

    proptest! {
        // Seeded, like every random choice here: a failure reproduces on every machine.
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        #[test]
        fn derivatives_match_finite_differences(coef in proptest::collection::vec(-3.0f64..3.0, 15), u in -1.0f64..1.0, w in -1.0f64..1.0) {
            let m = monomials(4);
            let (h, g, [huu, huw, hww]) = eval_d2(&m, &coef, u, w);
            prop_assert!((h - eval(&m, &coef, u, w)).abs() < 1e-12);
            let dense = Dense::new(&m, &coef);
            let (hd, gd) = dense.value_grad(u, w);
            prop_assert!((dense.value(u, w) - h).abs() < 1e-12);
            prop_assert!((hd - h).abs() < 1e-12 && (gd[0] - g[0]).abs() < 1e-11 && (gd[1] - g[1]).abs() < 1e-11);
            let e = 1e-5;
            let f = |a: f64, b: f64| eval(&m, &coef, a, b);
            let gu = (f(u + e, w) - f(u - e, w)) / (2.0 * e);
            let gw = (f(u, w + e) - f(u, w - e)) / (2.0 * e);
            prop_assert!((gu - g[0]).abs() < 1e-6 && (gw - g[1]).abs() < 1e-6);
            let d = |a: f64, b: f64| eval_d2(&m, &coef, a, b).1;
            prop_assert!(((d(u + e, w)[0] - d(u - e, w)[0]) / (2.0 * e) - huu).abs() < 1e-5);
            prop_assert!(((d(u, w + e)[0] - d(u, w - e)[0]) / (2.0 * e) - huw).abs() < 1e-5);
            prop_assert!(((d(u, w + e)[1] - d(u, w - e)[1]) / (2.0 * e) - hww).abs() < 1e-5);
        }

        /// Re-expanding for another window gives the same values at the same points.
        #[test]
        fn reexpansion_keeps_the_values(coef in proptest::collection::vec(-3.0f64..3.0, 15), a in proptest::array::uniform2(-1.0f64..1.0), b in proptest::array::uniform2(0.1f64..1.0), u in -1.0f64..1.0, w in -1.0f64..1.0) {
            let m = monomials(4);
            let q = reexpand(&m, &coef, a, b);
            let direct = eval(&m, &coef, a[0] + b[0] * u, a[1] + b[1] * w);
            prop_assert!((eval(&m, &q, u, w) - direct).abs() < 1e-10 * (1.0 + direct.abs()));
        }

        /// The box bound contains every value sampled in the box, and is tight for small boxes.
        #[test]
        fn box_bound_contains_the_range(coef in proptest::collection::vec(-3.0f64..3.0, 15), uc in -1.0f64..1.0, wc in -1.0f64..1.0, du in 0.0f64..0.3, dw in 0.0f64..0.3) {
            let m = monomials(4);
            let (lo, hi) = bound_box(&m, &coef, uc, wc, du, dw);
            for a in 0..=10 {
                for b in 0..=10 {
                    let (u, w) = (uc - du + 2.0 * du * a as f64 / 10.0, wc - dw + 2.0 * dw * b as f64 / 10.0);
                    let v = eval(&m, &coef, u, w);
                    prop_assert!(v >= lo && v <= hi, "{v} outside [{lo}, {hi}]");
                }
            }
            let c = eval(&m, &coef, uc, wc);
            prop_assert!((c - (lo + hi) / 2.0).abs() < 1e-9);
            // The cheaper window-wide bound contains the exact one.
            let cb = CellBounds::new(&m, &coef, du, dw);
            let (mid, (lo2, hi2)) = cb.bound(uc, wc);
            prop_assert!((mid - c).abs() < 1e-12 * (1.0 + c.abs()) * 100.0);
            prop_assert!(lo2 <= lo + 1e-9 && hi2 >= hi - 1e-9, "[{lo2}, {hi2}] vs [{lo}, {hi}]");
        }
    }
}
