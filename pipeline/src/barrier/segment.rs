//! Exact barrier checks along straight segments.
//!
//! Restricted to a segment, a barrier is a univariate polynomial: with `u(s) = u_a + (u_b -
//! u_a) s` and `w(s)` likewise over the part `s in [0, 1]` of the segment inside the window,
//! `h(s) = sum_k c_k u(s)^i_k w(s)^j_k` has degree at most the barrier's (4 by default). Written
//! in the Bernstein basis of `[0, 1]`, `h(s) = sum_i b_i C(n, i) s^i (1 - s)^(n - i)`, its
//! coefficients bound it: `min_i b_i <= h(s)` everywhere on `[0, 1]`, and `b_0 = h(0)`,
//! `b_n = h(1)` exactly. So `h >= 0` on the whole piece is decided by subdivision (de
//! Casteljau at the midpoint): every coefficient `>= 0` proves it; a negative end coefficient
//! is a point where `h < 0`, which disproves it; otherwise both halves are tried, to a depth
//! of 40 halvings (pieces of 1e-12 of the segment), past which the piece is refused. The
//! answer `true` is therefore a proof up to the rounding of evaluating `h` itself, never a
//! sample.
//!
//! Windows are closed: the piece of a segment inside a window includes the points on its
//! edges, so a segment along an edge two windows share is checked against both.

use super::Window;

/// The part `[t0, t1]` of the segment `a + t (b - a)`, `t in [0, 1]`, inside the closed
/// window, if any (Liang-Barsky).
pub fn clip(w: &Window, a: [f64; 2], b: [f64; 2]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        let d = b[k] - a[k];
        if d == 0.0 {
            if a[k] < w.min[k] || a[k] > w.max[k] {
                return None;
            }
            continue;
        }
        let (mut lo, mut hi) = ((w.min[k] - a[k]) / d, (w.max[k] - a[k]) / d);
        if lo > hi {
            std::mem::swap(&mut lo, &mut hi);
        }
        t0 = t0.max(lo);
        t1 = t1.min(hi);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

/// Coefficients of a univariate polynomial of degree at most [`N`]` - 1` (fixed size, no
/// allocation: this runs for every edge check).
pub const N: usize = super::poly::MAX_DEGREE + 1;

/// A univariate polynomial's coefficients and its degree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Uni {
    pub c: [f64; N],
    pub degree: usize,
}

/// Power-basis coefficients in `s` of `sum_k c_k u(s)^i w(s)^j`, `u(s) = u0 + du s`,
/// `w(s) = w0 + dw s`.
pub fn restrict(
    mono: &[[u32; 2]],
    coef: &[f64],
    (u0, du): (f64, f64),
    (w0, dw): (f64, f64),
) -> Uni {
    let degree = mono
        .iter()
        .map(|m| (m[0] + m[1]) as usize)
        .max()
        .unwrap_or(0)
        .min(N - 1);
    // Powers of u(s) and w(s) as polynomials in s: row k holds (c0 + c1 s)^k.
    let powers = |c0: f64, c1: f64| {
        let mut p = [[0.0f64; N]; N];
        p[0][0] = 1.0;
        for k in 1..=degree {
            for i in 0..k {
                p[k][i] += p[k - 1][i] * c0;
                p[k][i + 1] += p[k - 1][i] * c1;
            }
        }
        p
    };
    let (pu, pw) = (powers(u0, du), powers(w0, dw));
    let mut out = [0.0; N];
    for (m, &c) in mono.iter().zip(coef) {
        let (i, j) = (m[0] as usize, m[1] as usize);
        if i + j > degree {
            continue;
        }
        for a in 0..=i {
            for b in 0..=j {
                out[a + b] += c * pu[i][a] * pw[j][b];
            }
        }
    }
    Uni { c: out, degree }
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// Bernstein coefficients on `[0, 1]` of the polynomial `a` (same degree).
pub fn bernstein(a: &Uni) -> Uni {
    let n = a.degree;
    let mut out = [0.0; N];
    for (i, o) in out.iter_mut().enumerate().take(n + 1) {
        *o = (0..=i)
            .map(|k| binomial(i, k) / binomial(n, k) * a.c[k])
            .sum();
    }
    Uni { c: out, degree: n }
}

/// The two halves' Bernstein coefficients (de Casteljau at `s = 1/2`).
fn split(b: &Uni) -> (Uni, Uni) {
    let n = b.degree + 1;
    let mut work = b.c;
    let (mut left, mut right) = (*b, *b);
    for level in 0..n {
        left.c[level] = work[0];
        right.c[n - 1 - level] = work[n - 1 - level];
        for i in 0..n - 1 - level {
            work[i] = 0.5 * (work[i] + work[i + 1]);
        }
    }
    (left, right)
}

impl Uni {
    fn coefs(&self) -> &[f64] {
        &self.c[..=self.degree]
    }
}

const MAX_DEPTH: u32 = 40;

/// Whether the polynomial with Bernstein coefficients `b` is `>= 0` on all of `[0, 1]`
/// (`false` also when undecided at the depth limit).
pub fn nonneg(b: &Uni) -> bool {
    fn go(b: &Uni, depth: u32) -> bool {
        let c = b.coefs();
        if c.iter().all(|&x| x >= 0.0) {
            return true;
        }
        if !(c[0] >= 0.0 && c[c.len() - 1] >= 0.0) || depth == 0 {
            return false;
        }
        let (l, r) = split(b);
        go(&l, depth - 1) && go(&r, depth - 1)
    }
    go(b, MAX_DEPTH)
}

/// A lower bound of the polynomial with Bernstein coefficients `b` on `[0, 1]`, within `tol`
/// of its minimum.
pub fn min_bound(b: &Uni, tol: f64) -> f64 {
    fn go(b: &Uni, depth: u32, tol: f64, best_upper: &mut f64) -> f64 {
        let c = b.coefs();
        let lower = c.iter().copied().fold(f64::INFINITY, f64::min);
        *best_upper = best_upper.min(c[0].min(c[c.len() - 1]));
        if lower >= *best_upper - tol || depth == 0 {
            return lower;
        }
        let (l, r) = split(b);
        go(&l, depth - 1, tol, best_upper).min(go(&r, depth - 1, tol, best_upper))
    }
    let mut upper = f64::INFINITY;
    go(b, MAX_DEPTH, tol, &mut upper)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::poly;
    use proptest::prelude::*;

    fn eval(a: &Uni, s: f64) -> f64 {
        a.coefs().iter().rev().fold(0.0, |acc, c| acc * s + c)
    }

    fn uni(c: &[f64]) -> Uni {
        let mut u = Uni {
            c: [0.0; N],
            degree: c.len() - 1,
        };
        u.c[..c.len()].copy_from_slice(c);
        u
    }

    #[test]
    fn restriction_and_bernstein_agree_with_evaluation() {
        let mono = poly::monomials(4);
        let coef: Vec<f64> = (0..15).map(|k| ((k * 7 % 5) as f64 - 2.0) * 0.3).collect();
        let a = restrict(&mono, &coef, (0.2, -0.7), (-0.4, 0.9));
        let b = bernstein(&a);
        for k in 0..=10 {
            let s = k as f64 / 10.0;
            let direct = poly::eval(&mono, &coef, 0.2 - 0.7 * s, -0.4 + 0.9 * s);
            assert!((eval(&a, s) - direct).abs() < 1e-12);
        }
        assert_eq!(b.degree, 4);
        assert!((b.c[0] - eval(&a, 0.0)).abs() < 1e-12);
        assert!((b.c[4] - eval(&a, 1.0)).abs() < 1e-12);
        let (l, r) = split(&b);
        assert!((l.c[4] - eval(&a, 0.5)).abs() < 1e-12 && (r.c[0] - l.c[4]).abs() < 1e-15);
    }

    #[test]
    fn a_thin_negative_dip_is_found() {
        // (s - 0.5)^2 - 1e-6: negative only on |s - 0.5| < 1e-3.
        let a = uni(&[0.25 - 1e-6, -1.0, 1.0]);
        assert!(!nonneg(&bernstein(&a)));
        assert!(nonneg(&bernstein(&uni(&[0.25 + 1e-9, -1.0, 1.0]))));
        assert!((min_bound(&bernstein(&a), 1e-9) + 1e-6).abs() < 2e-9);
    }

    #[test]
    fn clipping_is_closed() {
        let w = Window {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        assert_eq!(
            clip(&w, [-1.0, 0.5], [2.0, 0.5]),
            Some((1.0 / 3.0, 2.0 / 3.0))
        );
        // Along the top edge: inside (edges inclusive).
        assert_eq!(clip(&w, [-1.0, 1.0], [3.0, 1.0]), Some((0.25, 0.5)));
        // Touching a corner.
        assert_eq!(clip(&w, [1.0, 1.0], [2.0, 2.0]), Some((0.0, 0.0)));
        assert_eq!(clip(&w, [1.1, 0.0], [2.0, 2.0]), None);
    }

    proptest! {
        /// Sound and tight: `nonneg` never says yes where a dense sample is negative, and the
        /// minimum bound lies below every sample and close to the smallest.
        #[test]
        fn decision_matches_dense_samples(
            coef in proptest::collection::vec(-1.0f64..1.0, 15),
            u0 in -1.0f64..1.0, du in -2.0f64..2.0, w0 in -1.0f64..1.0, dw in -2.0f64..2.0,
        ) {
            let mono = poly::monomials(4);
            let a = restrict(&mono, &coef, (u0, du), (w0, dw));
            let b = bernstein(&a);
            let samples: Vec<f64> = (0..=2000).map(|k| eval(&a, k as f64 / 2000.0)).collect();
            let smallest = samples.iter().copied().fold(f64::INFINITY, f64::min);
            if nonneg(&b) {
                prop_assert!(smallest >= -1e-12, "{smallest}");
            }
            if smallest > 1e-6 {
                prop_assert!(nonneg(&b));
            }
            let lo = min_bound(&b, 1e-9);
            prop_assert!(lo <= smallest + 1e-12 && lo >= smallest - 1e-3, "{lo} vs {smallest}");
        }
    }
}
