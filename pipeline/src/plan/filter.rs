//! The CBF safety filter of the follower: a reference (forward speed, turn rate) from the path
//! tracker becomes the command closest to it that keeps the robot in the certified safe set.
//!
//! Controls are the forward speed `v` and the turn rate `omega` (speed is a control: a
//! constant-speed filter cannot brake). For each barrier active at the robot, `h` has relative
//! degree one in `v`: `dh/dt = (grad h . e(theta)) v`, and the constraint
//! `(grad h . e(theta)) v >= -alpha h` (hard) keeps `h >= 0`; `v = 0` always satisfies it, so the
//! filter can always stop. For turning, the same constraint at a point `lookahead_m` ahead of
//! the robot, `p = x + l e(theta)`, involves both controls (`dp/dt = e(theta) v + l e'(theta)
//! omega`) and is kept softly (a slack with a large weight), while the reference drives forward:
//! turning in place moves no part of the robot's disc. The QP, `min (v - v_ref)^2 +
//! w_turn (omega - omega_ref)^2 + w_slack s^2` over box limits, is solved by clarabel.
//!
//! The continuous-time constraint does not cover the time between ticks, so the command is
//! then checked exactly: the arc it drives over `horizon_s` (the `action-duration` that bounds
//! it on the robot), as chords, must pass the grid and the exact barrier check; if it does not,
//! the speed is halved until it does or the robot stops (`v = 0`, turning in place only if the
//! footprint stays safe, which it does: the position does not move).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SupportedConeT};

use super::State;
use super::check::World;

/// The filter's settings.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FilterConfig {
    /// Class-K gain of the barrier condition (1/s).
    pub alpha: f64,
    /// Distance of the steering point ahead of the robot (m).
    pub lookahead_m: f64,
    pub v_max: f64,
    pub omega_max: f64,
    /// Weight of the turn-rate deviation against the speed's.
    pub turn_weight: f64,
    /// Weight of the steering point's slack.
    pub slack_weight: f64,
    /// How far ahead each command is checked exactly (its `action-duration`), seconds.
    pub horizon_s: f64,
    /// The checked arc is a tube this wide on each side (pose noise and gait sway), metres.
    pub tube_m: f64,
    /// The robot's braking deceleration (m/s^2): the check covers the stop after the horizon.
    pub decel_mps2: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            alpha: 1.5,
            lookahead_m: 0.15,
            v_max: 0.5,
            omega_max: 1.0,
            turn_weight: 0.1,
            slack_weight: 1e3,
            horizon_s: 0.3,
            tube_m: 0.02,
            decel_mps2: 1.0,
        }
    }
}

/// One tick's filtered command and what the filter saw.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Filtered {
    pub v: f64,
    pub omega: f64,
    /// Barriers active at the robot.
    pub active: usize,
    /// The smallest `h` among them (`None`: none active).
    pub min_h: Option<f64>,
    /// Whether the exact check cut the QP's speed.
    pub braked: bool,
}

/// The filter over a world (grid, inflation, certified barriers).
#[derive(Debug)]
pub struct SafetyFilter<'w> {
    world: &'w World<'w>,
    pub cfg: FilterConfig,
}

impl<'w> SafetyFilter<'w> {
    pub fn new(world: &'w World<'w>, cfg: FilterConfig) -> Self {
        SafetyFilter { world, cfg }
    }

    /// The smallest `h` of the barriers active at `p`.
    pub fn min_h(&self, p: [f64; 2]) -> Option<f64> {
        self.world.barriers.min_h(p)
    }

    /// Whether the robot may stand at `p`: traversable and every active barrier `>= 0`.
    pub fn safe(&self, p: [f64; 2]) -> bool {
        self.world.point_ok(p)
    }

    /// The command for a robot at `s`, moving at `current` (forward speed, turn rate) if
    /// known, asked for (`v_ref`, `omega_ref`).
    pub fn filter(
        &self,
        s: State,
        current: Option<(f64, f64)>,
        v_ref: f64,
        omega_ref: f64,
    ) -> Filtered {
        let c = &self.cfg;
        let v_ref = v_ref.clamp(0.0, c.v_max);
        let omega_ref = omega_ref.clamp(-c.omega_max, c.omega_max);
        let (sin, cos) = s.theta.sin_cos();
        let e = [cos, sin];
        let de = [-sin, cos];
        // Rows a . [v, omega, slack] >= b.
        let mut rows: Vec<([f64; 3], f64)> = Vec::new();
        let mut min_h: Option<f64> = None;
        let mut active = 0;
        for b in self.world.barriers.active(s.p()) {
            let j = b.jet(s.p());
            active += 1;
            min_h = Some(min_h.map_or(j.h, |m: f64| m.min(j.h)));
            let a_v = j.grad[0] * e[0] + j.grad[1] * e[1];
            rows.push(([a_v, 0.0, 0.0], -c.alpha * j.h));
        }
        // The look-ahead point's rows steer motion forward. A reference that only turns
        // (`v_ref = 0`) moves no part of the robot's disc, so they do not hold it: a robot
        // turning in place towards its new path beside an obstacle was held where the point
        // met h = 0, facing neither the path nor away, for as long as the walk lasted.
        if v_ref > 0.0 {
            let ahead = [s.x + c.lookahead_m * cos, s.y + c.lookahead_m * sin];
            for b in self.world.barriers.active(ahead) {
                let j = b.jet(ahead);
                let a_v = j.grad[0] * e[0] + j.grad[1] * e[1];
                let a_w = c.lookahead_m * (j.grad[0] * de[0] + j.grad[1] * de[1]);
                rows.push(([a_v, a_w, 1.0], -c.alpha * j.h));
            }
        }
        let (mut v, mut omega) = self
            .solve(&rows, v_ref, omega_ref)
            .unwrap_or((0.0, omega_ref));
        // The exact check of the arc the command drives until its action-duration ends.
        let mut braked = false;
        while v > 1e-4 && !self.fan_ok(s, current, v, omega) {
            v /= 2.0;
            braked = true;
        }
        if v <= 1e-4 {
            v = 0.0;
            // A robot still moving brakes along the fan of its current and commanded turn
            // rates: a turn that fan does not pass gives way to the current rate, then none.
            if current.is_some_and(|(v0, _)| v0 > 1e-4) && !self.fan_ok(s, current, 0.0, omega) {
                let w0 = current.map_or(0.0, |(_, w0)| w0);
                omega = [w0, 0.0]
                    .into_iter()
                    .find(|&w| self.fan_ok(s, current, 0.0, w))
                    .unwrap_or(w0);
            }
        }
        Filtered {
            v,
            omega,
            active,
            min_h,
            braked,
        }
    }

    /// The robot does not change speed and turn rate at once: between its current motion and
    /// the command, it drives within the fan of arcs from the current turn rate to the
    /// commanded one, at the larger of the two speeds. The fan's two edges and its middle are
    /// checked.
    pub fn fan_ok(&self, s: State, current: Option<(f64, f64)>, v: f64, omega: f64) -> bool {
        let Some((v0, w0)) = current else {
            return self.arc_ok(s, v, omega);
        };
        let vc = v.max(v0.max(0.0));
        [omega, w0, (omega + w0) / 2.0]
            .into_iter()
            .all(|w| self.arc_ok(s, vc, w))
    }

    /// The arc from `s` at (v, omega) over the horizon, as 4 chords, each with its two sides
    /// `tube_m` away, passes the exact checks. A robot that finds itself outside the safe set
    /// (an obstacle appeared inside its margin) may only move away: until a chord passes the
    /// exact check, every chord must be an escape ([`World::escape_ok`]: seen-free cells,
    /// clearance never falling), so the only motion allowed there raises clearance.
    /// (A chord's sagitta is at most v^2 dt^2 |omega| / 8 with dt the horizon / 4: under a
    /// millimetre at Digit's speeds.)
    pub fn arc_ok(&self, s: State, v: f64, omega: f64) -> bool {
        let n = 4;
        // The horizon, then the braking: v / (2 a) more at speed v covers v^2 / (2 a).
        let t = self.cfg.horizon_s + v / (2.0 * self.cfg.decel_mps2);
        let dt = t / f64::from(n);
        let d = self.cfg.tube_m;
        let mut escaping = !self.world.point_ok(s.p());
        let mut a = s;
        for _ in 0..n {
            let b = a.arc(v, omega, dt);
            // The chord and its two sides at the tube's half-width.
            let (sn, c) = a.theta.sin_cos();
            let mut exact = true;
            for k in [0.0, d, -d] {
                let off = [-sn * k, c * k];
                let (pa, pb) = ([a.x + off[0], a.y + off[1]], [b.x + off[0], b.y + off[1]]);
                if !self.world.edge_ok(pa, pb) {
                    if !(escaping && self.world.escape_ok(pa, pb)) {
                        return false;
                    }
                    exact = false;
                }
            }
            escaping &= !exact;
            a = b;
        }
        true
    }

    fn solve(&self, rows: &[([f64; 3], f64)], v_ref: f64, omega_ref: f64) -> Option<(f64, f64)> {
        let c = &self.cfg;
        // P = diag(2, 2 w_turn, 2 w_slack) (upper triangle), q = -2 [v_ref, w_turn omega_ref, 0].
        let p = CscMatrix::new(
            3,
            3,
            vec![0, 1, 2, 3],
            vec![0, 1, 2],
            vec![2.0, 2.0 * c.turn_weight, 2.0 * c.slack_weight],
        );
        let q = [-2.0 * v_ref, -2.0 * c.turn_weight * omega_ref, 0.0];
        // Constraints A x + s = b, s >= 0: -a . x + s = -b_row, then the box.
        let mut dense: Vec<[f64; 3]> = rows.iter().map(|(a, _)| [-a[0], -a[1], -a[2]]).collect();
        let mut b: Vec<f64> = rows.iter().map(|(_, r)| -r).collect();
        for (row, rhs) in [
            ([1.0, 0.0, 0.0], c.v_max),
            ([-1.0, 0.0, 0.0], 0.0),
            ([0.0, 1.0, 0.0], c.omega_max),
            ([0.0, -1.0, 0.0], c.omega_max),
            ([0.0, 0.0, -1.0], 0.0),
        ] {
            dense.push(row);
            b.push(rhs);
        }
        let m = dense.len();
        let (mut colptr, mut rowval, mut nzval) = (vec![0], vec![], vec![]);
        for col in 0..3 {
            for (r, row) in dense.iter().enumerate() {
                if row[col] != 0.0 {
                    rowval.push(r);
                    nzval.push(row[col]);
                }
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, 3, colptr, rowval, nzval);
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let settings = DefaultSettings {
            verbose: false,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
        solver.solve();
        let x = &solver.solution.x;
        match solver.solution.status {
            clarabel::solver::SolverStatus::Solved
            | clarabel::solver::SolverStatus::AlmostSolved => Some((x[0], x[1])),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::{BarrierConfig, build_barriers};
    use crate::grid::{Cell, OccupancyGrid, inflate};

    fn wall_world() -> (
        OccupancyGrid,
        crate::grid::Inflated,
        crate::barrier::BarrierSet,
    ) {
        // A room 6 m x 4 m with a wall at x = 4 m.
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 120, 80, Cell::Free);
        for r in 0..80 {
            for c in 80..84 {
                g.set(c, r, Cell::Occupied);
            }
        }
        let inf = inflate(&g, 0.4);
        let (b, _) = build_barriers(&g, &inf, &[[1.0, 2.0]], &BarrierConfig::default()).unwrap();
        (g, inf, b)
    }

    /// Driving straight at a wall, the filter brakes to a stop and never leaves the safe set.
    #[test]
    fn driving_at_a_wall_brakes_to_a_stop_inside_the_safe_set() {
        let (g, inf, b) = wall_world();
        let world = World::new(&g, &inf, &b);
        let f = SafetyFilter::new(&world, FilterConfig::default());
        let mut s = State {
            x: 1.0,
            y: 2.0,
            theta: 0.0,
        };
        let dt = 0.1;
        let mut stopped_at = None;
        for k in 0..400 {
            let out = f.filter(s, None, 0.5, 0.0);
            s = s.arc(out.v, out.omega, dt);
            assert!(
                world.point_ok(s.p()),
                "tick {k}: left the safe set at {:?}",
                s.p()
            );
            if out.v == 0.0 && stopped_at.is_none() {
                stopped_at = Some(s.x);
            }
        }
        let x = stopped_at.expect("it stops");
        // The inflated wall starts at 4.0 - 0.4 = 3.6 m.
        assert!(x < 3.6 && x > 2.8, "stopped at x = {x}");
    }

    /// Stopped short of a wall and facing along it, a robot asked to turn in place towards the
    /// wall turns at the rate asked (its disc does not move); driving on from there keeps it
    /// inside the safe set.
    #[test]
    fn turning_in_place_beside_a_wall_is_not_held() {
        let (g, inf, b) = wall_world();
        let world = World::new(&g, &inf, &b);
        let f = SafetyFilter::new(&world, FilterConfig::default());
        let mut s = State {
            x: 1.0,
            y: 2.0,
            theta: 0.0,
        };
        loop {
            let v = f.filter(s, None, 0.5, 0.0).v;
            if v == 0.0 {
                break;
            }
            s = s.arc(v, 0.0, 0.1);
        }
        let stopped = s;
        s.theta = std::f64::consts::FRAC_PI_2;
        let mut ticks = 0;
        while s.theta > 0.02 {
            let out = f.filter(s, None, 0.0, -0.8);
            assert!(
                out.v == 0.0 && (out.omega + 0.8).abs() < 1e-6,
                "tick {ticks} at {s:?}: {out:?}"
            );
            s = s.arc(out.v, out.omega, 0.1);
            ticks += 1;
            assert!(ticks <= 20, "still turning at {:?}", s);
        }
        assert_eq!((s.x, s.y), (stopped.x, stopped.y));
        // Facing the wall, driving on stays inside the safe set, short of the inflated wall.
        for _ in 0..100 {
            let out = f.filter(s, None, 0.5, 0.0);
            s = s.arc(out.v, out.omega, 0.1);
            assert!(world.point_ok(s.p()) && s.x < 3.6, "{s:?}");
        }
    }

    /// Braking beside a wall, a stop's turn rate passes the fan of arcs the robot brakes
    /// along (from its current turn rate to the commanded one, at its current speed) whenever
    /// the current rate or none does.
    #[test]
    fn a_stop_while_moving_turns_only_along_arcs_that_pass() {
        let (g, inf, b) = wall_world();
        let world = World::new(&g, &inf, &b);
        let f = SafetyFilter::new(&world, FilterConfig::default());
        let mut cases = 0;
        for k in 0..60 {
            let s = State {
                x: 3.0 + 0.01 * f64::from(k),
                y: 2.0,
                theta: std::f64::consts::FRAC_PI_2,
            };
            if !world.point_ok(s.p()) {
                continue;
            }
            let current = Some((0.4, 0.0));
            let out = f.filter(s, current, 0.0, -0.8);
            assert_eq!(out.v, 0.0);
            if [0.0, -0.8].iter().any(|&w| f.fan_ok(s, current, 0.0, w)) {
                cases += 1;
                assert!(f.fan_ok(s, current, 0.0, out.omega), "{s:?}: {out:?}");
            }
        }
        assert!(cases > 10, "{cases}");
    }

    /// Inside the margin of an obstacle that appeared there (0.3 m from the wall's inflated
    /// edge): driving on towards the wall is refused, turning away and driving off is allowed,
    /// and every tick of it raises the clearance until the robot is back in the safe set.
    #[test]
    fn inside_the_margin_only_motion_that_raises_clearance_is_allowed() {
        let (g, inf, b) = wall_world();
        let world = World::new(&g, &inf, &b);
        let f = SafetyFilter::new(&world, FilterConfig::default());
        let inside = State {
            x: 3.7,
            y: 2.0,
            theta: 0.0,
        };
        assert!(!world.point_ok(inside.p()));
        let toward = f.filter(inside, None, 0.3, 0.0);
        assert_eq!(toward.v, 0.0, "{toward:?}");
        // Sideways along the wall: the clearance would not rise.
        let along = f.filter(
            State {
                theta: std::f64::consts::FRAC_PI_2,
                ..inside
            },
            None,
            0.3,
            0.0,
        );
        assert_eq!(along.v, 0.0, "{along:?}");
        let mut s = State {
            theta: std::f64::consts::PI,
            ..inside
        };
        let mut moved = false;
        for k in 0..40 {
            let before = world.clearance(s.p());
            let out = f.filter(s, None, 0.3, 0.0);
            moved |= out.v > 0.0;
            s = s.arc(out.v, out.omega, 0.1);
            assert!(
                world.clearance(s.p()) >= before,
                "tick {k}: the clearance fell at {:?}",
                s.p()
            );
        }
        assert!(moved, "it never drove away");
        assert!(world.point_ok(s.p()), "still outside the safe set at {s:?}");
    }

    /// Away from obstacles the reference passes unchanged.
    #[test]
    fn in_the_open_the_reference_passes() {
        let (g, inf, b) = wall_world();
        let world = World::new(&g, &inf, &b);
        let f = SafetyFilter::new(&world, FilterConfig::default());
        let s = State {
            x: 1.0,
            y: 2.0,
            theta: std::f64::consts::PI,
        };
        let out = f.filter(s, Some((0.3, 0.2)), 0.3, 0.2);
        assert!(
            (out.v - 0.3).abs() < 1e-3 && (out.omega - 0.2).abs() < 1e-3,
            "{out:?}"
        );
        assert!(!out.braked);
    }
}
