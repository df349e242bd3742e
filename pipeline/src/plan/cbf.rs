//! The unicycle and its HOCBF rows.
//!
//! State `(x1, x2, theta)`, dynamics `(v cos theta, v sin theta, omega)` with `v` constant and
//! the control `u = omega` (the paper's `eq:system_dynamics`). For a barrier `h(x1, x2)` of
//! relative degree two:
//!
//! ```text
//! L_f h     = v (h_x cos + h_y sin)
//! L_f^2 h   = v^2 (h_xx cos^2 + 2 h_xy sin cos + h_yy sin^2)
//! L_g L_f h = v (-h_x sin + h_y cos)
//! row:  L_f^2 h + L_g L_f h u + k1 L_f h + k0 h >= 0
//! ```
//!
//! With `k1^2 >= 4 k0` the characteristic roots are real (the default gains 4, 4 give a double
//! root at -2); the paper's 4, 2 have complex roots, under which `h` can cross zero while the
//! row holds. Either way the planner checks every accepted step.

use crate::barrier::Jet;

/// A planar pose: position and heading (radians, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl State {
    pub fn p(&self) -> [f64; 2] {
        [self.x, self.y]
    }

    /// The exact unicycle arc over `dt` at speed `v` and turn rate `omega`.
    pub fn arc(&self, v: f64, omega: f64, dt: f64) -> State {
        let th1 = self.theta + omega * dt;
        let (dx, dy) = if (omega * dt).abs() < 1e-9 {
            let m = (self.theta + th1) / 2.0;
            (v * dt * m.cos(), v * dt * m.sin())
        } else {
            (
                v / omega * (th1.sin() - self.theta.sin()),
                -v / omega * (th1.cos() - self.theta.cos()),
            )
        };
        State {
            x: self.x + dx,
            y: self.y + dy,
            theta: crate::geom::wrap_angle(th1),
        }
    }
}

/// One constraint `a u + b >= 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub a: f64,
    pub b: f64,
}

/// The HOCBF row of one barrier at a state.
pub fn hocbf_row(j: &Jet, s: &State, v: f64, k0: f64, k1: f64) -> Row {
    let (sn, cs) = s.theta.sin_cos();
    let lf = v * (j.grad[0] * cs + j.grad[1] * sn);
    let lf2 = v * v * (j.hess[0] * cs * cs + 2.0 * j.hess[1] * sn * cs + j.hess[2] * sn * sn);
    let lglf = v * (-j.grad[0] * sn + j.grad[1] * cs);
    Row {
        a: lglf,
        b: lf2 + k1 * lf + k0 * j.h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::{Barrier, Window, poly};

    fn barrier() -> Barrier {
        Barrier {
            window: Window {
                min: [-5.0, -5.0],
                max: [5.0, 5.0],
            },
            center: [0.3, -0.2],
            scale: [2.0, 1.5],
            monomials: poly::monomials(4),
            coefficients: (0..15).map(|k| ((k * 5 % 7) as f64 - 3.0) * 0.2).collect(),
        }
    }

    /// The Lie derivatives match finite differences of h along simulated trajectories.
    #[test]
    fn lie_derivatives_match_finite_differences_along_trajectories() {
        let b = barrier();
        let v = 0.2;
        for (k, omega) in [-1.0, -0.3, 0.0, 0.4, 1.0].into_iter().enumerate() {
            let s = State {
                x: 0.5 - 0.1 * k as f64,
                y: 0.2 * k as f64,
                theta: 0.7 * k as f64 - 1.0,
            };
            let dt = 1e-4;
            let h = |s: &State| b.h(s.p());
            let hdot = |s: &State| {
                let j = b.jet(s.p());
                v * (j.grad[0] * s.theta.cos() + j.grad[1] * s.theta.sin())
            };
            let fwd = s.arc(v, omega, dt);
            let bwd = s.arc(v, omega, -dt);
            let hd_fd = (h(&fwd) - h(&bwd)) / (2.0 * dt);
            assert!((hd_fd - hdot(&s)).abs() < 1e-6, "h-dot");
            // d/dt h-dot = L_f^2 h + L_g L_f h omega.
            let hdd_fd = (hdot(&fwd) - hdot(&bwd)) / (2.0 * dt);
            let r = hocbf_row(&b.jet(s.p()), &s, v, 0.0, 0.0);
            assert!(
                (hdd_fd - (r.b + r.a * omega)).abs() < 1e-6,
                "h-ddot: {hdd_fd} vs {}",
                r.b + r.a * omega
            );
        }
    }

    #[test]
    fn arcs_are_exact() {
        let s = State {
            x: 1.0,
            y: 2.0,
            theta: 0.3,
        };
        let a = s.arc(0.2, 1.0, 0.5);
        // Integrate finely.
        let mut t = s;
        for _ in 0..100_000 {
            t = State {
                x: t.x + 0.2 * t.theta.cos() * 5e-6,
                y: t.y + 0.2 * t.theta.sin() * 5e-6,
                theta: t.theta + 5e-6,
            };
        }
        assert!(
            (a.x - t.x).abs() < 1e-6
                && (a.y - t.y).abs() < 1e-6
                && (a.theta - t.theta).abs() < 1e-9
        );
        let straight = s.arc(0.2, 0.0, 0.5);
        assert!(((straight.x - 1.0).hypot(straight.y - 2.0) - 0.1).abs() < 1e-12);
    }
}
