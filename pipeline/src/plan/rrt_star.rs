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

use std::time::Instant;

use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use super::cbf::{State, hocbf_row};
use super::check::{World, reachable};
use super::index::NodeIndex;
use super::qp::{Clarabel, ClosedForm, QpSolver};
use crate::barrier::BarrierSet;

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
    BadEndpoint { which: &'static str, why: String },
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
enum Early {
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

#[derive(Debug, Clone)]
struct Node {
    s: State,
    parent: Option<u32>,
    cost: f64,
    children: Vec<u32>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Where an endpoint joins the tree: itself, or the end of an escape edge.
fn entry(
    world: &World<'_>,
    p: [f64; 2],
    what: &'static str,
    cfg: &PlanConfig,
) -> Result<([f64; 2], bool), Early> {
    let bad = |why: String| Early::Done(Box::new(Outcome::BadEndpoint { which: what, why }));
    if world.point_ok(p) {
        return Ok((p, false));
    }
    let g = world.grid;
    match g.cell_of(p).map(|(c, r)| g.get(c, r)) {
        Some(crate::grid::Cell::Free) => {}
        Some(crate::grid::Cell::Occupied) => return Err(bad("it is inside an obstacle".into())),
        Some(crate::grid::Cell::Unknown) => return Err(bad("it is in unknown space".into())),
        None => return Err(bad("it is off the map".into())),
    }
    let step = g.resolution_m / 2.0;
    let n = (cfg.max_escape_m / step).ceil() as usize;
    for k in 1..=n {
        let d = k as f64 * step;
        for a in 0..64 {
            let th = std::f64::consts::TAU * a as f64 / 64.0;
            let q = [p[0] + d * th.cos(), p[1] + d * th.sin()];
            if world.point_ok(q) && world.escape_ok(p, q) {
                return Ok((q, true));
            }
        }
    }
    Err(bad(format!(
        "it is not in traversable space and no straight edge within {} m leaves the inflated margin with non-decreasing clearance",
        cfg.max_escape_m
    )))
}

struct Tree {
    nodes: Vec<Node>,
    all: NodeIndex,
    tree: NodeIndex,
}

impl Tree {
    fn is_ancestor(&self, anc: u32, mut n: u32) -> bool {
        loop {
            if n == anc {
                return true;
            }
            match self.nodes[n as usize].parent {
                Some(p) => n = p,
                None => return false,
            }
        }
    }

    fn reparent(&mut self, n: u32, new_parent: u32, new_cost: f64) {
        if let Some(old) = self.nodes[n as usize].parent {
            self.nodes[old as usize].children.retain(|&c| c != n);
        }
        self.nodes[n as usize].parent = Some(new_parent);
        self.nodes[new_parent as usize].children.push(n);
        let delta = new_cost - self.nodes[n as usize].cost;
        let mut stack = vec![n];
        while let Some(k) = stack.pop() {
            self.nodes[k as usize].cost += delta;
            stack.extend(self.nodes[k as usize].children.iter().copied());
        }
    }
}

/// The farthest guide index among the cells within two of cell `(c, r)`: how far along the
/// guide a node there has got.
fn guide_progress(
    on_guide: &std::collections::HashMap<usize, usize>,
    width: usize,
    c: usize,
    r: usize,
) -> usize {
    let mut best = 0;
    for dr in -2i64..=2 {
        for dc in -2i64..=2 {
            let (cc, rr) = (c as i64 + dc, r as i64 + dr);
            if cc >= 0
                && rr >= 0
                && let Some(&k) = on_guide.get(&(rr as usize * width + cc as usize))
            {
                best = best.max(k);
            }
        }
    }
    best
}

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

/// One search: the tree, the endpoints as joined, the guide once it is computed, the figures.
struct Planner<'p, 'a> {
    world: &'p World<'a>,
    cfg: &'p PlanConfig,
    start: State,
    goal: [f64; 2],
    /// Where the endpoints join the tree (the end of an escape edge, or themselves).
    root_p: [f64; 2],
    goal_p: [f64; 2],
    escape_start: bool,
    escape_goal: bool,
    /// Traversable cells, the uniform sampler's support.
    free: Vec<usize>,
    /// OMPL's RRT* radius constant for this free area.
    gamma: f64,
    t: Tree,
    stats: PlanStats,
    /// Nodes joined to the goal by a verified edge.
    at_goal: Vec<u32>,
    /// The iteration of the first solution.
    first: Option<usize>,
    /// The grid guide, once computed; the chain index of each of its cells; how far along it
    /// the tree has got.
    guide: Option<Vec<[f64; 2]>>,
    on_guide: std::collections::HashMap<usize, usize>,
    progress: usize,
    t0: Instant,
}

impl<'p, 'a> Planner<'p, 'a> {
    /// Checks the config, joins the endpoints (escape edges where they are in the margin),
    /// decides reachability by a flood fill and plants the root.
    fn new(
        world: &'p World<'a>,
        start: State,
        goal: [f64; 2],
        cfg: &'p PlanConfig,
    ) -> Result<Self, Early> {
        if !(cfg.v_mps > 0.0
            && cfg.dt_s > 0.0
            && cfg.steps >= 1
            && cfg.omega_max > 0.0
            && cfg.goal_tolerance_m > 0.0)
        {
            return Err(Early::Failed(PlanError::Config(
                "v_mps, dt_s, omega_max, goal_tolerance_m must be positive and steps >= 1".into(),
            )));
        }
        let t0 = Instant::now();
        let (root_p, escape_start) = entry(world, start.p(), "start", cfg)?;
        let (goal_p, escape_goal) = entry(world, goal, "goal", cfg)?;
        let g = world.grid;
        let grid_only = || {
            Early::Done(Box::new(Outcome::NoPath {
                why: NoPath::Grid,
                stats: PlanStats::default(),
                edges: Vec::new(),
            }))
        };
        let (Some(rc), Some(gc)) = (g.cell_of(root_p), g.cell_of(goal_p)) else {
            return Err(grid_only());
        };
        if !reachable(g, world.traversable, rc, gc) {
            return Err(grid_only());
        }
        let free: Vec<usize> = (0..world.traversable.len())
            .filter(|&i| world.traversable[i])
            .collect();
        let area = free.len() as f64 * g.resolution_m * g.resolution_m;
        let gamma = 2.0 * (1.5f64).sqrt() * (area / std::f64::consts::PI).sqrt();
        let theta0 = if escape_start {
            (root_p[1] - start.y).atan2(root_p[0] - start.x)
        } else {
            start.theta
        };
        let mut t = Tree {
            nodes: vec![Node {
                s: State {
                    x: root_p[0],
                    y: root_p[1],
                    theta: theta0,
                },
                parent: None,
                cost: 0.0,
                children: vec![],
            }],
            all: NodeIndex::default(),
            tree: NodeIndex::default(),
        };
        t.all.add(root_p, 0);
        t.tree.add(root_p, 0);
        let mut at_goal = Vec::new();
        // The root itself may be near the goal.
        if dist(root_p, goal_p) <= cfg.goal_tolerance_m && world.edge_ok(root_p, goal_p) {
            at_goal.push(0);
        }
        let first = if at_goal.is_empty() { None } else { Some(0) };
        Ok(Planner {
            world,
            cfg,
            start,
            goal,
            root_p,
            goal_p,
            escape_start,
            escape_goal,
            free,
            gamma,
            t,
            stats: PlanStats::default(),
            at_goal,
            first,
            guide: None,
            on_guide: std::collections::HashMap::new(),
            progress: 0,
            t0,
        })
    }

    /// The anytime loop: grow until a first solution (or `max_iterations`), then refine for
    /// `refine_iterations` more, or until the wall-clock cap.
    fn grow(&mut self, rng: &mut ChaCha8Rng, qp: &mut dyn QpSolver) -> Result<(), PlanError> {
        let cfg = self.cfg;
        let mut it = 0;
        loop {
            match self.first {
                Some(f) if it >= f + cfg.refine_iterations => break,
                None if it >= cfg.max_iterations => break,
                _ => {}
            }
            if let Some(ms) = cfg.time_budget_ms
                && self.t0.elapsed().as_millis() as u64 >= ms
            {
                self.stats.time_capped = true;
                break;
            }
            it += 1;
            let wants_guide = cfg.guide_bias > 0.0 || cfg.guide_after_iterations.is_some();
            if it == cfg.guide_from_iteration.max(1) && self.first.is_none() && wants_guide {
                self.search_guide();
            }
            if self.first.is_none()
                && self.guide.is_some()
                && cfg.guide_after_iterations.is_some_and(|after| it > after)
            {
                self.join_guide(it)?;
                continue;
            }
            let sample = self.sample(rng);
            let Some((near, d2)) = self.t.tree.nearest(sample) else {
                break;
            };
            if d2 < 1e-12 {
                continue;
            }
            self.steer(near, sample, qp, it);
        }
        self.stats.iterations = it;
        Ok(())
    }

    /// Computes the grid guide and how far along it the tree already is.
    fn search_guide(&mut self) {
        let g = self.world.grid;
        self.guide = super::guide::chain(self.world, self.root_p, self.goal_p);
        self.stats.guide_searched = true;
        for (k, p) in self.guide.iter().flatten().enumerate() {
            if let Some((c, r)) = g.cell_of(*p) {
                self.on_guide.insert(r * g.width + c, k);
            }
        }
        for n in &self.t.nodes {
            if let Some((c, r)) = g.cell_of(n.s.p()) {
                self.progress = self
                    .progress
                    .max(guide_progress(&self.on_guide, g.width, c, r));
            }
        }
    }

    /// The sampler has not got through: the string-pulled guide joins the tree from the root,
    /// every edge verified, as the first solution.
    fn join_guide(&mut self, it: usize) -> Result<(), PlanError> {
        let Some(chain) = &self.guide else {
            return Ok(());
        };
        let pulled = super::guide::pull(self.world, chain);
        let mut parent = 0u32;
        for w in pulled.windows(2) {
            self.stats.edge_checks += 1;
            if !self.world.edge_ok(w[0], w[1]) {
                return Err(PlanError::Verification(format!(
                    "guide edge ({:.3}, {:.3}) -> ({:.3}, {:.3})",
                    w[0][0], w[0][1], w[1][0], w[1][1]
                )));
            }
            let theta = (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]);
            let cost = self.t.nodes[parent as usize].cost + dist(w[0], w[1]);
            let id = self.add_node(
                State {
                    x: w[1][0],
                    y: w[1][1],
                    theta,
                },
                parent,
                cost,
            );
            self.t.tree.add(w[1], id);
            parent = id;
        }
        self.at_goal.push(parent);
        self.stats.guide_solution = true;
        self.first_solution(it);
        Ok(())
    }

    /// A sample: the goal (goal bias), just ahead of the tree along the guide (guide bias,
    /// once there is one), or uniform over the traversable cells.
    fn sample(&self, rng: &mut ChaCha8Rng) -> [f64; 2] {
        let cfg = self.cfg;
        let res = self.world.grid.resolution_m;
        if rng.random::<f64>() < cfg.goal_bias {
            return self.goal_p;
        }
        if let Some(chain) = self
            .guide
            .as_ref()
            .filter(|_| rng.random::<f64>() < cfg.guide_bias)
        {
            let k = (self.progress + rng.random_range(1..=8usize)).min(chain.len() - 1);
            return [
                chain[k][0] + (rng.random::<f64>() - 0.5) * 2.0 * res,
                chain[k][1] + (rng.random::<f64>() - 0.5) * 2.0 * res,
            ];
        }
        let g = self.world.grid;
        let i = self.free[rng.random_range(0..self.free.len())];
        let (lo, _) = g.cell_box(i % g.width, i / g.width);
        [
            lo[0] + rng.random::<f64>() * res,
            lo[1] + rng.random::<f64>() * res,
        ]
    }

    /// Algorithm 1: from node `near`, the heading reset towards `sample`, up to `steps` small
    /// CBF-QP steps, each verified, each entering `T_all` through ChooseParent and Rewire; the
    /// last enters `T_tree`.
    fn steer(&mut self, near: u32, sample: [f64; 2], qp: &mut dyn QpSolver, it: usize) {
        let (world, cfg) = (self.world, self.cfg);
        let np = self.t.nodes[near as usize].s.p();
        let mut s = State {
            x: np[0],
            y: np[1],
            theta: (sample[1] - np[1]).atan2(sample[0] - np[0]),
        };
        let mut pred = near;
        let mut last = None;
        for _ in 0..cfg.steps {
            let Some(next) = cbf_step(world.barriers, &s, cfg, qp) else {
                self.stats.infeasible_steers += 1;
                break;
            };
            self.stats.edge_checks += 1;
            if !world.edge_ok(s.p(), next.p()) {
                self.stats.rejected_steps += 1;
                break;
            }
            if self
                .t
                .all
                .nearest(next.p())
                .is_some_and(|(_, d2)| d2 < cfg.dedup_m * cfg.dedup_m)
            {
                break;
            }
            let near_set = self.near(next.p());
            let (parent, cost) = self.choose_parent(pred, s.p(), next.p(), &near_set);
            let id = self.add_node(next, parent, cost);
            self.rewire(id, parent, &near_set);
            self.try_goal(id, it);
            pred = id;
            s = next;
            last = Some(id);
        }
        if let Some(l) = last {
            self.t.tree.add(self.t.nodes[l as usize].s.p(), l);
        }
    }

    /// The nodes of `T_all` within OMPL's RRT* radius of `p`.
    fn near(&self, p: [f64; 2]) -> Vec<(u32, f64)> {
        let n = self.t.nodes.len() as f64;
        let step_len = self.cfg.v_mps * self.cfg.dt_s;
        let radius =
            (self.gamma * (n.ln() / n).sqrt()).clamp(1.5 * step_len, self.cfg.max_near_radius_m);
        self.t.all.within(p, radius)
    }

    /// ChooseParent: the steering predecessor `pred` (at `from`), or a cheaper near node with
    /// a verified straight edge to `to` (candidates cheapest first, so most are never checked).
    fn choose_parent(
        &mut self,
        pred: u32,
        from: [f64; 2],
        to: [f64; 2],
        near_set: &[(u32, f64)],
    ) -> (u32, f64) {
        let mut parent = pred;
        let mut cost = self.t.nodes[pred as usize].cost + dist(from, to);
        let mut cands: Vec<(f64, u32)> = near_set
            .iter()
            .map(|&(k, d2)| (self.t.nodes[k as usize].cost + d2.sqrt(), k))
            .filter(|&(c, k)| k != pred && c < cost)
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (c, k) in cands {
            self.stats.edge_checks += 1;
            if self.world.edge_ok(self.t.nodes[k as usize].s.p(), to) {
                parent = k;
                cost = c;
                break;
            }
        }
        (parent, cost)
    }

    /// Adds a node to `T_all` under `parent`, and follows the tree's progress along the guide.
    fn add_node(&mut self, s: State, parent: u32, cost: f64) -> u32 {
        let id = self.t.nodes.len() as u32;
        self.t.nodes.push(Node {
            s,
            parent: Some(parent),
            cost,
            children: vec![],
        });
        self.t.nodes[parent as usize].children.push(id);
        self.t.all.add(s.p(), id);
        let g = self.world.grid;
        if !self.on_guide.is_empty()
            && let Some((c, r)) = g.cell_of(s.p())
        {
            self.progress = self
                .progress
                .max(guide_progress(&self.on_guide, g.width, c, r));
        }
        id
    }

    /// Rewire: the near nodes go through `id` where that is shorter and the edge verifies
    /// (cost changes pass on to every descendant; an ancestor is never made a child).
    fn rewire(&mut self, id: u32, parent: u32, near_set: &[(u32, f64)]) {
        let p = self.t.nodes[id as usize].s.p();
        let cost = self.t.nodes[id as usize].cost;
        for &(k, d2) in near_set {
            let via = cost + d2.sqrt();
            if k == parent
                || via >= self.t.nodes[k as usize].cost - 1e-12
                || self.t.is_ancestor(k, id)
            {
                continue;
            }
            self.stats.edge_checks += 1;
            if self.world.edge_ok(p, self.t.nodes[k as usize].s.p()) {
                self.t.reparent(k, id, via);
            }
        }
    }

    /// NearGoal: a node within the tolerance joins the goal by a verified straight edge.
    fn try_goal(&mut self, id: u32, it: usize) {
        let p = self.t.nodes[id as usize].s.p();
        if dist(p, self.goal_p) <= self.cfg.goal_tolerance_m {
            self.stats.edge_checks += 1;
            if self.world.edge_ok(p, self.goal_p) {
                self.at_goal.push(id);
                if self.first.is_none() {
                    self.first_solution(it);
                }
            }
        }
    }

    fn first_solution(&mut self, it: usize) {
        self.first = Some(it);
        self.stats.first_solution_ms = self.t0.elapsed().as_secs_f64() * 1e3;
        self.stats.first_solution_iteration = it;
    }

    /// FinalPath through `T_all` to the cheapest goal node, with the escape edges, verified
    /// again edge by edge; an unsolved search says why, with its figures and tree.
    fn final_path(mut self, goal_theta: Option<f64>) -> Result<Outcome, PlanError> {
        let t = &self.t;
        self.stats.all_nodes = t.nodes.len();
        self.stats.tree_nodes = t.tree.len();
        self.stats.guide_cells = self.guide.as_ref().map_or(0, |c| c.len());
        let edges = t
            .nodes
            .iter()
            .filter_map(|n| n.parent.map(|p| (t.nodes[p as usize].s.p(), n.s.p())))
            .collect();
        let goal_p = self.goal_p;
        let best = self.at_goal.iter().copied().min_by(|&a, &b| {
            let ca = t.nodes[a as usize].cost + dist(t.nodes[a as usize].s.p(), goal_p);
            let cb = t.nodes[b as usize].cost + dist(t.nodes[b as usize].s.p(), goal_p);
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let Some(best) = best else {
            let why = if self.stats.guide_searched && self.stats.guide_cells == 0 {
                NoPath::Barriers
            } else {
                NoPath::Budget
            };
            return Ok(Outcome::NoPath {
                why,
                stats: self.stats,
                edges,
            });
        };
        let mut chain = vec![best];
        while let Some(p) = t.nodes[*chain.last().unwrap_or(&0) as usize].parent {
            chain.push(p);
        }
        chain.reverse();
        let mut pts: Vec<[f64; 2]> = Vec::new();
        if self.escape_start {
            pts.push(self.start.p());
        }
        pts.extend(chain.iter().map(|&k| t.nodes[k as usize].s.p()));
        if dist(*pts.last().unwrap_or(&goal_p), goal_p) > 1e-12 {
            pts.push(goal_p);
        }
        if self.escape_goal {
            pts.push(self.goal);
        }
        let min_clear = self.verify(&pts)?;
        let n = pts.len();
        let mut waypoints: Vec<State> = Vec::with_capacity(n);
        for k in 0..n {
            let theta = if k + 1 < n {
                (pts[k + 1][1] - pts[k][1]).atan2(pts[k + 1][0] - pts[k][0])
            } else {
                goal_theta.unwrap_or_else(|| {
                    if n >= 2 {
                        (pts[k][1] - pts[k - 1][1]).atan2(pts[k][0] - pts[k - 1][0])
                    } else {
                        self.start.theta
                    }
                })
            };
            waypoints.push(State {
                x: pts[k][0],
                y: pts[k][1],
                theta,
            });
        }
        let stats = &mut self.stats;
        stats.solved = true;
        stats.escape_start = self.escape_start;
        stats.escape_goal = self.escape_goal;
        stats.path_length_m = pts.windows(2).map(|w| dist(w[0], w[1])).sum();
        stats.min_clearance_m = if min_clear.is_finite() {
            min_clear
        } else {
            self.world.clearance(self.start.p())
        };
        Ok(Outcome::Solved(Plan {
            waypoints,
            stats: self.stats,
            edges,
        }))
    }

    /// Every edge of the path again (escape edges against the raw grid); the smallest
    /// clearance to raw obstacles along it.
    fn verify(&self, pts: &[[f64; 2]]) -> Result<f64, PlanError> {
        let world = self.world;
        let res = world.grid.resolution_m;
        let n = pts.len();
        let mut min_clear = f64::INFINITY;
        for k in 0..n.saturating_sub(1) {
            let (a, b) = (pts[k], pts[k + 1]);
            let ok = if self.escape_goal && k == n - 2 {
                world.escape_ok(b, a)
            } else if self.escape_start && k == 0 {
                world.escape_ok(a, b)
            } else {
                world.edge_ok(a, b)
            };
            if !ok {
                return Err(PlanError::Verification(format!(
                    "edge {k} ({:.3}, {:.3}) -> ({:.3}, {:.3})",
                    a[0], a[1], b[0], b[1]
                )));
            }
            let m = (dist(a, b) / (res / 4.0)).ceil().max(1.0) as usize;
            for j in 0..=m {
                let s = j as f64 / m as f64;
                min_clear = min_clear
                    .min(world.clearance([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]));
            }
        }
        Ok(min_clear)
    }
}
