//! How a search ends: a verified path with its figures, no path (and why), a bad endpoint,
//! or an error.

use super::super::cbf::State;

/// Which endpoint of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Which {
    Start,
    Goal,
}

impl std::fmt::Display for Which {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Which::Start => "start",
            Which::Goal => "goal",
        })
    }
}

/// A planner that could not do its job: a bad config, or a bug caught by verification.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("bug: a planned edge failed verification ({0}); no path is returned")]
    Verification(String),
    #[error("bad planner config: {0}")]
    Config(String),
}

/// How a search ended.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// A verified path.
    Solved(Plan),
    /// No path, and why; the search's figures and tree, for the report and the figures.
    NoPath {
        why: NoPath,
        stats: PlanStats,
        edges: Vec<([f64; 2], [f64; 2])>,
    },
    /// The start or the goal (`which`) cannot be planned from or to.
    BadEndpoint { which: Which, why: String },
}

/// Why there is no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoPath {
    /// The traversable grid does not connect start and goal (a flood fill says so at once).
    Grid,
    /// The grid connects them, but no chain of squares traversable and barrier-safe over their
    /// whole area does, and the sampler found no way either.
    Barriers,
    /// The iteration budget (or the wall-clock cap) ran out.
    Budget,
}

impl NoPath {
    /// What to tell the user, with the search's figures.
    pub fn explain(self, stats: &PlanStats) -> String {
        match self {
            NoPath::Grid => "the goal cannot be reached from the start: the traversable space does not connect them".into(),
            NoPath::Barriers => format!(
                "no path found in {} iterations, and none is certain to exist: the traversable grid connects start and goal, but no chain of squares that are traversable and barrier-safe over their whole area does (the passage is narrower than the barriers' 0.1 m tolerance band allows)",
                stats.iterations
            ),
            NoPath::Budget => format!(
                "no path found within the budget ({} iterations{})",
                stats.iterations,
                if stats.time_capped { ", stopped by the wall-clock cap" } else { "" }
            ),
        }
    }
}

impl Outcome {
    /// The path, if solved.
    pub fn plan(&self) -> Option<&Plan> {
        match self {
            Outcome::Solved(p) => Some(p),
            _ => None,
        }
    }

    /// The path, if solved.
    pub fn into_plan(self) -> Option<Plan> {
        match self {
            Outcome::Solved(p) => Some(p),
            _ => None,
        }
    }
}

/// A search that ends before it starts: with an outcome, or with an error.
pub(super) enum Early {
    Done(Box<Outcome>),
    Failed(PlanError),
}

/// Figures of the `plan` key of `report.json`.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlanStats {
    pub solved: bool,
    pub iterations: usize,
    pub tree_nodes: usize,
    pub all_nodes: usize,
    pub infeasible_steers: usize,
    pub rejected_steps: usize,
    pub first_solution_ms: f64,
    pub first_solution_iteration: usize,
    pub path_length_m: f64,
    pub min_clearance_m: f64,
    pub escape_start: bool,
    pub escape_goal: bool,
    /// The wall-clock cap stopped the search: the result depends on the machine.
    pub time_capped: bool,
    pub edge_checks: usize,
    /// The grid guide was searched for (the sampler had not solved it by
    /// `guide_from_iteration`).
    pub guide_searched: bool,
    /// Cells of the grid guide (0: none, or no chain of traversable, barrier-safe squares).
    pub guide_cells: usize,
    /// The first solution came from the grid guide, not the sampler.
    pub guide_solution: bool,
}

/// A planned path and how it was found.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Start, every node, goal; `theta` is the heading leaving each waypoint (the goal's: its
    /// given heading or the arrival heading).
    pub waypoints: Vec<State>,
    pub stats: PlanStats,
    /// Tree edges, for figures.
    pub edges: Vec<([f64; 2], [f64; 2])>,
}
