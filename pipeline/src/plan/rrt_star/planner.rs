//! One search: ChooseParent and Rewire over `T_all`, steering from `T_tree`, the goal bias
//! and the grid guide, anytime refinement.

use std::time::Instant;

use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use super::super::cbf::State;
use super::super::check::{World, reachable};
use super::super::index::NodeIndex;
use super::super::qp::QpSolver;
use super::endpoints::entry;
use super::tree::{Node, Tree, dist};
use super::{Early, NoPath, Outcome, PlanConfig, PlanError, PlanStats, Which, cbf_step};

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

/// One search: the tree, the endpoints as joined, the guide once it is computed, the figures.
pub(super) struct Planner<'p, 'a> {
    pub(super) world: &'p World<'a>,
    pub(super) cfg: &'p PlanConfig,
    pub(super) start: State,
    pub(super) goal: [f64; 2],
    /// Where the endpoints join the tree (the end of an escape edge, or themselves).
    pub(super) root_p: [f64; 2],
    pub(super) goal_p: [f64; 2],
    pub(super) escape_start: bool,
    pub(super) escape_goal: bool,
    /// Traversable cells, the uniform sampler's support.
    pub(super) free: Vec<usize>,
    /// OMPL's RRT* radius constant for this free area.
    pub(super) gamma: f64,
    pub(super) t: Tree,
    pub(super) stats: PlanStats,
    /// Nodes joined to the goal by a verified edge.
    pub(super) at_goal: Vec<u32>,
    /// The iteration of the first solution.
    pub(super) first: Option<usize>,
    /// The grid guide, once computed; the chain index of each of its cells; how far along it
    /// the tree has got.
    pub(super) guide: Option<Vec<[f64; 2]>>,
    pub(super) on_guide: std::collections::HashMap<usize, usize>,
    pub(super) progress: usize,
    pub(super) t0: Instant,
}

impl<'p, 'a> Planner<'p, 'a> {
    /// Checks the config, joins the endpoints (escape edges where they are in the margin),
    /// decides reachability by a flood fill and plants the root.
    pub(super) fn new(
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
        let (root_p, escape_start) = entry(world, start.p(), Which::Start, cfg)?;
        let (goal_p, escape_goal) = entry(world, goal, Which::Goal, cfg)?;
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
    pub(super) fn grow(
        &mut self,
        rng: &mut ChaCha8Rng,
        qp: &mut dyn QpSolver,
    ) -> Result<(), PlanError> {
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
        self.guide = super::super::guide::chain(self.world, self.root_p, self.goal_p);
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
        let pulled = super::super::guide::pull(self.world, chain);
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
            let len = dist(w[0], w[1]);
            let cost =
                self.t.nodes[parent as usize].cost + len + self.world.extra_cost(w[0], w[1], len);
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
    /// a verified straight edge to `to` (candidates by the lower bound of their cost, the
    /// straight length, cheapest first, so most are never checked).
    fn choose_parent(
        &mut self,
        pred: u32,
        from: [f64; 2],
        to: [f64; 2],
        near_set: &[(u32, f64)],
    ) -> (u32, f64) {
        let mut parent = pred;
        let len = dist(from, to);
        let mut cost =
            self.t.nodes[pred as usize].cost + len + self.world.extra_cost(from, to, len);
        let mut cands: Vec<(f64, f64, u32)> = near_set
            .iter()
            .map(|&(k, d2)| (self.t.nodes[k as usize].cost + d2.sqrt(), d2.sqrt(), k))
            .filter(|&(c, _, k)| k != pred && c < cost)
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
        for (bound, len, k) in cands {
            if bound >= cost {
                break;
            }
            let at = self.t.nodes[k as usize].s.p();
            let c = bound + self.world.extra_cost(at, to, len);
            if c >= cost {
                continue;
            }
            self.stats.edge_checks += 1;
            if self.world.edge_ok(at, to) {
                parent = k;
                cost = c;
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
            let old = self.t.nodes[k as usize].cost - 1e-12;
            let len = d2.sqrt();
            if k == parent || cost + len >= old || self.t.is_ancestor(k, id) {
                continue;
            }
            let at = self.t.nodes[k as usize].s.p();
            let via = cost + len + self.world.extra_cost(p, at, len);
            if via >= old {
                continue;
            }
            self.stats.edge_checks += 1;
            if self.world.edge_ok(p, at) {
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
}
