//! CBF-RRT* (the paper's Algorithms 1 and 2) with verified straight edges.
//!
//! * Sampling: uniform over traversable cells, with a goal bias.
//! * Steering (Algorithm 1): from the nearest node of `T_tree`, heading reset towards the
//!   sample, `steps` small steps; each solves the CBF-QP at the predicted state, turns by the
//!   QP's omega and advances along the exact arc. An infeasible QP ends the extension
//!   (`infeasible_steers`); so does a step whose chord fails the edge check (the heading reset
//!   and the discrete steps void the continuous-time guarantee, so nothing is assumed).
//! * Every small-step node enters `T_all` through ChooseParent (the cheapest near node, by
//!   OMPL's RRT* radius, whose straight edge passes: candidates are checked cheapest first, so
//!   most are never checked) and is followed by Rewire (cost changes passed on to every
//!   descendant; an ancestor is never made a child, so there are no cycles). The last node of
//!   the extension enters `T_tree`.
//! * NearGoal within `goal_tolerance_m`, then a verified straight edge to the goal itself.
//! * Anytime: grow until a first solution (at most `max_iterations`), then refine for
//!   `refine_iterations` more; an optional wall-clock cap stops earlier and says so.
//! * A start or goal in the inflated margin is joined by one escape edge along which the
//!   clearance to raw obstacles never decreases. A flood fill decides reachability first.
//!
//! Every edge of the returned path is checked again before it leaves the planner.
//!
//! # Layout
//! * `config`: [`PlanConfig`] and the QP kind; `outcome`: [`Outcome`], [`Plan`], [`PlanStats`],
//!   [`NoPath`], [`PlanError`].
//! * `tree`: the nodes, the k-d indexes, reparenting; `endpoints`: where a start or goal
//!   joins the tree (escape edges).
//! * `planner`: the search; `final_path`: the path out of the tree, verified again.

use rand::rngs::ChaCha8Rng;

use super::cbf::{State, hocbf_row};
use super::check::World;
use super::qp::{Clarabel, ClosedForm, QpSolver};
use crate::barrier::BarrierSet;

mod config;
mod endpoints;
mod final_path;
mod outcome;
mod planner;
mod tree;

pub use config::{PlanConfig, QpKind};
use outcome::Early;
pub use outcome::{NoPath, Outcome, Plan, PlanError, PlanStats, Which};
use planner::Planner;

/// One small step of the steering (Algorithm 1's inner loop): the HOCBF rows of every barrier
/// active where the step would end with `u = 0`, the CBF-QP for the turn rate, and the exact
/// arc under it. `None`: the QP is infeasible.
pub fn cbf_step(
    barriers: &BarrierSet,
    s: &State,
    cfg: &PlanConfig,
    qp: &mut dyn QpSolver,
) -> Option<State> {
    let ahead = s.arc(cfg.v_mps, 0.0, cfg.dt_s);
    let at = State {
        x: ahead.x,
        y: ahead.y,
        theta: s.theta,
    };
    let rows: Vec<_> = barriers
        .active(at.p())
        .map(|b| hocbf_row(&b.jet(at.p()), &at, cfg.v_mps, cfg.k0, cfg.k1))
        .collect();
    let omega = qp.solve(&rows, cfg.u_ref, [-cfg.omega_max, cfg.omega_max])?;
    Some(s.arc(cfg.v_mps, omega, cfg.dt_s))
}

/// Plans from `start` to `goal` (a goal heading is only reported, not enforced).
pub fn plan(
    world: &World<'_>,
    start: State,
    goal: [f64; 2],
    goal_theta: Option<f64>,
    cfg: &PlanConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Outcome, PlanError> {
    let mut planner = match Planner::new(world, start, goal, cfg) {
        Ok(p) => p,
        Err(Early::Done(o)) => return Ok(*o),
        Err(Early::Failed(e)) => return Err(e),
    };
    let mut qp_cf = ClosedForm;
    let mut qp_cl = Clarabel::default();
    let qp: &mut dyn QpSolver = match cfg.qp {
        QpKind::ClosedForm => &mut qp_cf,
        QpKind::Clarabel => &mut qp_cl,
    };
    planner.grow(rng, qp)?;
    planner.final_path(goal_theta)
}

/// Plans from `start` to `goal` on `world` with a fresh RNG seeded `seed`; the start's
/// heading is its own, else the one towards the goal.
pub fn plan_between(
    world: &World<'_>,
    start: [f64; 2],
    start_theta: Option<f64>,
    goal: [f64; 2],
    goal_theta: Option<f64>,
    cfg: &PlanConfig,
    seed: u64,
) -> Result<Outcome, PlanError> {
    let theta = start_theta.unwrap_or_else(|| (goal[1] - start[1]).atan2(goal[0] - start[0]));
    let state = State {
        x: start[0],
        y: start[1],
        theta,
    };
    plan(
        world,
        state,
        goal,
        goal_theta,
        cfg,
        &mut <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed),
    )
}
