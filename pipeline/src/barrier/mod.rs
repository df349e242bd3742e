//! Stage two: polynomial barrier functions fitted by logistic regression, certified.
//!
//! A barrier is a polynomial of degree `d` (4 by default: 15 monomials, the paper's
//! `eq:states`) in coordinates normalised over its window:
//!
//! ```text
//! h(x, y) = sum_k c_k u^i_k w^j_k,   u = (x - cx) / sx,   w = (y - cy) / sy
//! ```
//!
//! active for states inside its window (an axis-aligned box, closed: edges inclusive, so a point
//! on an edge two windows share is under both) and ignored outside it. The safe set is where
//! every active barrier has `h >= 0`; along a segment that is decided exactly (`segment`), and
//! `set` answers it at a point, along a segment and over a grid cell.
//!
//! # How windows are made (`regions`)
//! The inflated obstacles (occupied cells grown by robot radius plus safety distance) are split
//! into 8-connected components; each component's bounding box, grown by a free margin
//! (`margin_m`, at least one planner extension) and clipped to the map, is a window. Each window
//! is fitted (`fit`: labels free = 1, inflated-occupied = 0 over its known cells, L2-regularised,
//! class-weighted logistic regression, by Newton/IRLS or BFGS) and certified (`certify`). A
//! window that cannot be certified at an acceptable cost is cut in two across its longer axis
//! and each half, shrunk to its occupied cells plus the margin, is fitted again, down to
//! `min_window_m`. Rings of wall and long walls end up as a chain of windows; every
//! inflated-occupied cell of the map lies in a leaf window.
//!
//! # What certification guarantees (`certify`)
//! * `h < 0` over the whole of every inflated-occupied cell of the window, proved by an exact
//!   bound of the polynomial over the cell's square (re-expansion about the cell centre), not at
//!   sample points. Where the fit misses, the offset `c_0` is lowered by the worst violation
//!   plus a margin: so `false_safe_cells` is 0 by construction.
//! * `h > 0` over the known-free cells (outside the inflation) of the window's border strip
//!   (`strip_m` wide), so a barrier never switches on inside its own unsafe set. Occupied strip
//!   cells belong to a neighbouring window; unknown cells are exempt.
//! * `h > 0` over the whole square of every known-free cell more than `strip_exempt_m` (0.1 m)
//!   beyond the inflated set (a core cell), and over the edge where a core cell just outside
//!   the window touches it: passages the grid leaves open with that much room stay open.
//! * The start and the goal, where they lie in traversable cells, are strictly safe.
//!
//! # The fit loop of one window
//! The first fit runs to convergence (warm-started, for a half, from its parent window's first
//! fit re-expanded in the half's coordinates). While occupied cells come out safe, up to
//! `refits` refits weigh those cells `refit_factor` times more and take `refit_iterations`
//! Newton steps from where the last fit ended (the weights change, so the gradient and
//! Hessian are updated for those cells only). Every round yields a candidate: the fit itself if
//! it is certified, otherwise the fit with its offset lowered. The window keeps the candidate
//! that gives up the least, and stops early when lowering costs no free cell the fit has not
//! already given up, or when the fit already fails the free side (refits only add to that) and
//! the window can still be split. A window with no free cell and no start or goal is covered
//! without a fit (below).
//!
//! A window whose best candidate gives up more than `max_false_unsafe` of its free cells, or
//! breaks the strip, a core cell or the start and goal, is split; one at the minimum size is
//! replaced by constant windows (`h = -1`, one monomial) covering exactly its inflated cells,
//! row runs stacked into rectangles, which hold no free point. A window is never dropped.

mod certify;
mod contour;
mod fit;
pub mod poly;
mod refit;
mod regions;

pub mod segment;
mod set;

pub use certify::{CellLabel, Certificate, certify_window};
pub use contour::zero_level_segments;
pub use fit::{
    Fit, FitError, FitOptions, Row, Solver, Start, fit_logistic, logistic_loss, reweight,
};
pub use poly::MAX_DEGREE;
pub use refit::{Certified, RefitStats, certify_map, check_whole_map, refit};
pub use regions::{BarrierConfig, BarrierError, BarrierStats, build_barriers};
pub use set::BarrierSet;

/// One fitted barrier, with everything needed to evaluate it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Barrier {
    pub window: Window,
    pub center: [f64; 2],
    pub scale: [f64; 2],
    pub monomials: Vec<[u32; 2]>,
    pub coefficients: Vec<f64>,
}

/// An axis-aligned box in the map frame, edges inclusive.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Window {
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }
}

/// The value, gradient and Hessian (`[h_xx, h_xy, h_yy]`) of a barrier at a map point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    pub h: f64,
    pub grad: [f64; 2],
    pub hess: [f64; 3],
}

impl Barrier {
    fn uw(&self, p: [f64; 2]) -> (f64, f64) {
        (
            (p[0] - self.center[0]) / self.scale[0],
            (p[1] - self.center[1]) / self.scale[1],
        )
    }

    /// `h` at a map point (whether or not the point is in the window).
    pub fn h(&self, p: [f64; 2]) -> f64 {
        let (u, w) = self.uw(p);
        poly::eval(&self.monomials, &self.coefficients, u, w)
    }

    /// `h`, its gradient and Hessian in map coordinates (chain rule through the normalisation).
    pub fn jet(&self, p: [f64; 2]) -> Jet {
        let (u, w) = self.uw(p);
        let (h, g, [huu, huw, hww]) = poly::eval_d2(&self.monomials, &self.coefficients, u, w);
        let (sx, sy) = (self.scale[0], self.scale[1]);
        Jet {
            h,
            grad: [g[0] / sx, g[1] / sy],
            hess: [huu / (sx * sx), huw / (sx * sy), hww / (sy * sy)],
        }
    }

    /// A bounder for many boxes of the same size inside the window (see [`poly::CellBounds`]).
    pub fn cell_bounds(&self, size: [f64; 2]) -> poly::CellBounds {
        poly::CellBounds::new(
            &self.monomials,
            &self.coefficients,
            size[0] / 2.0 / self.scale[0],
            size[1] / 2.0 / self.scale[1],
        )
    }

    /// An upper bound of `h` over the cell `[lo, hi]` (of the bounder's size, inside the
    /// window): the cheap bound where it already proves `h < 0`, the exact one otherwise.
    pub fn upper_over_cell(&self, cb: &poly::CellBounds, lo: [f64; 2], hi: [f64; 2]) -> f64 {
        let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let (u, w) = self.uw(mid);
        let cheap = cb.bound(u, w).1.1;
        if cheap < 0.0 {
            cheap
        } else {
            self.bound(lo, hi).1
        }
    }

    /// A lower bound of `h` over the cell `[lo, hi]` (of the bounder's size, inside the
    /// window): the cheap bound where it already proves `h > 0`, the exact one otherwise.
    pub fn lower_over_cell(&self, cb: &poly::CellBounds, lo: [f64; 2], hi: [f64; 2]) -> f64 {
        let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let (u, w) = self.uw(mid);
        let cheap = cb.bound(u, w).1.0;
        if cheap > 0.0 {
            cheap
        } else {
            self.bound(lo, hi).0
        }
    }

    /// The constant barrier `h = -1` over `window`: where no polynomial keeps the free space
    /// of a window free, its inflated cells are covered by such windows instead, each holding
    /// inflated cells only (exactly certified, and no free space given up).
    pub fn constant(window: Window) -> Barrier {
        Barrier {
            window,
            center: [
                (window.min[0] + window.max[0]) / 2.0,
                (window.min[1] + window.max[1]) / 2.0,
            ],
            scale: [
                ((window.max[0] - window.min[0]) / 2.0).max(1e-9),
                ((window.max[1] - window.min[1]) / 2.0).max(1e-9),
            ],
            monomials: vec![[0, 0]],
            coefficients: vec![-1.0],
        }
    }

    /// `h` at a point, by the bounder's faster evaluation.
    pub fn h_with(&self, cb: &poly::CellBounds, p: [f64; 2]) -> f64 {
        let (u, w) = self.uw(p);
        cb.value(u, w)
    }

    /// `h` restricted to the part of the segment `[a, b]` inside the closed window, as Bernstein
    /// coefficients on that part (`None`: the segment misses the window).
    fn on_segment(&self, a: [f64; 2], b: [f64; 2]) -> Option<segment::Uni> {
        let (t0, t1) = segment::clip(&self.window, a, b)?;
        let at = |t: f64| [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
        let (p, q) = (self.uw(at(t0)), self.uw(at(t1)));
        let power = segment::restrict(
            &self.monomials,
            &self.coefficients,
            (p.0, q.0 - p.0),
            (p.1, q.1 - p.1),
        );
        Some(segment::bernstein(&power))
    }

    /// `h >= 0` at every point of the segment `[a, b]` where this barrier is active (window
    /// edges included), decided exactly ([`segment`]).
    pub fn safe_on_segment(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.on_segment(a, b).is_none_or(|bz| segment::nonneg(&bz))
    }

    /// A lower bound, within `1e-9`, of `h` along the part of `[a, b]` in the window.
    pub fn min_on_segment(&self, a: [f64; 2], b: [f64; 2]) -> Option<f64> {
        self.on_segment(a, b)
            .map(|bz| segment::min_bound(&bz, 1e-9))
    }

    /// Exact bounds of `h` over the axis-aligned box `[lo, hi]`.
    pub fn bound(&self, lo: [f64; 2], hi: [f64; 2]) -> (f64, f64) {
        let (uc, wc) = self.uw([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]);
        let du = (hi[0] - lo[0]) / 2.0 / self.scale[0];
        let dw = (hi[1] - lo[1]) / 2.0 / self.scale[1];
        poly::bound_box(&self.monomials, &self.coefficients, uc, wc, du, dw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_derivatives_match_finite_differences() {
        let b = Barrier {
            window: Window {
                min: [1.0, 2.0],
                max: [4.0, 3.0],
            },
            center: [2.5, 2.5],
            scale: [1.5, 0.5],
            monomials: poly::monomials(4),
            coefficients: (0..15).map(|k| ((k * 7 % 5) as f64 - 2.0) * 0.3).collect(),
        };
        let p = [2.1, 2.8];
        let j = b.jet(p);
        let e = 1e-6;
        let gx = (b.h([p[0] + e, p[1]]) - b.h([p[0] - e, p[1]])) / (2.0 * e);
        let gy = (b.h([p[0], p[1] + e]) - b.h([p[0], p[1] - e])) / (2.0 * e);
        assert!((gx - j.grad[0]).abs() < 1e-6 && (gy - j.grad[1]).abs() < 1e-6);
        let hxx = (b.jet([p[0] + e, p[1]]).grad[0] - b.jet([p[0] - e, p[1]]).grad[0]) / (2.0 * e);
        let hxy = (b.jet([p[0], p[1] + e]).grad[0] - b.jet([p[0], p[1] - e]).grad[0]) / (2.0 * e);
        let hyy = (b.jet([p[0], p[1] + e]).grad[1] - b.jet([p[0], p[1] - e]).grad[1]) / (2.0 * e);
        assert!(
            (hxx - j.hess[0]).abs() < 1e-4
                && (hxy - j.hess[1]).abs() < 1e-4
                && (hyy - j.hess[2]).abs() < 1e-4
        );
    }
}
