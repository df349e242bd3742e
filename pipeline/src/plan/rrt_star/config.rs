//! The planner's settings.

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum QpKind {
    #[default]
    ClosedForm,
    Clarabel,
}

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanConfig {
    pub v_mps: f64,
    pub dt_s: f64,
    pub steps: usize,
    pub omega_max: f64,
    pub u_ref: f64,
    pub k0: f64,
    pub k1: f64,
    pub goal_bias: f64,
    pub goal_tolerance_m: f64,
    pub max_iterations: usize,
    pub refine_iterations: usize,
    pub time_budget_ms: Option<u64>,
    pub qp: QpKind,
    /// Upper bound of the RRT* near radius.
    pub max_near_radius_m: f64,
    /// A new node closer than this to an existing one is dropped.
    pub dedup_m: f64,
    /// How far an escape edge may reach out of the inflated margin.
    pub max_escape_m: f64,
    /// Share of the samples drawn just ahead of the tree along the grid guide ([`super::guide`]).
    pub guide_bias: f64,
    /// Iterations the sampler runs alone before the guide is computed (most maps are solved
    /// by then, and a map with no chain costs the guide's whole search).
    pub guide_from_iteration: usize,
    /// Iterations after which, with no solution yet, the grid guide (string-pulled, every edge
    /// verified) joins the tree as the first solution; refinement then goes on as usual.
    /// `None`: never (the sampler alone, as in the paper).
    pub guide_after_iterations: Option<usize>,
    /// Where unknown space is planned through (a live deploy's optimistic planner): a metre
    /// through unknown cells costs `1 + unknown_cost` metres, so paths keep to space seen free
    /// where that costs no long detour. 0: unknown costs as much as known free space.
    pub unknown_cost: f64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            v_mps: 0.2,
            dt_s: 0.5,
            steps: 4,
            omega_max: 1.0,
            u_ref: 0.0,
            k0: 4.0,
            k1: 4.0,
            goal_bias: 0.05,
            goal_tolerance_m: 0.25,
            max_iterations: 50_000,
            refine_iterations: 1000,
            time_budget_ms: None,
            qp: QpKind::ClosedForm,
            max_near_radius_m: 1.0,
            dedup_m: 0.01,
            max_escape_m: 1.5,
            guide_bias: 0.25,
            guide_from_iteration: 200,
            guide_after_iterations: Some(1000),
            unknown_cost: 1.0,
        }
    }
}

impl PlanConfig {
    /// The paper's values (Table I/II): gains k0 = 4, k1 = 2 (complex roots), and the
    /// sampler alone (no grid guide).
    pub fn paper() -> Self {
        PlanConfig {
            k0: 4.0,
            k1: 2.0,
            guide_bias: 0.0,
            guide_after_iterations: None,
            ..Default::default()
        }
    }
}
