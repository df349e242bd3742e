//! Stage three: CBF-RRT* for a unicycle, every path verified.
//!
//! # Layout
//! * `cbf`: the unicycle (exact arcs) and the HOCBF row of each active barrier.
//! * `qp`: the scalar CBF-QP, by a closed form (interval intersection, the default) or by
//!   clarabel, behind the `QpSolver` trait.
//! * `check`: straight-edge checks against the traversability grid (every crossed cell) and
//!   the barriers (exact along the segment); escape edges; the reachability flood fill.
//! * `guide`: a short chain (weighted A*) of traversable, barrier-safe grid squares, which
//!   biases the sampling and, where the sampler has not got through within a budget, joins
//!   the tree.
//! * `index`: kiddo k-d trees of `T_tree` and `T_all`.
//! * `filter`: the follower's CBF safety filter (speed and turn rate), checked exactly ahead.
//! * `rrt_star`: Algorithms 1 and 2, anytime, with verification of the final path.

mod cbf;
mod check;
pub mod filter;
mod guide;
mod index;
mod qp;
mod rrt_star;

pub use cbf::{Row, State, hocbf_row};
pub use check::{UnknownCost, World, reachable};
pub use guide::chain as safe_chain;
pub use index::NodeIndex;
pub use qp::{Clarabel, ClosedForm, QpSolver, ZERO_COEFF};
pub use rrt_star::{
    NoPath, Outcome, Plan, PlanConfig, PlanError, PlanStats, QpKind, Which, cbf_step, plan,
    plan_between,
};
