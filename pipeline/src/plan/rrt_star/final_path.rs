//! The final path: through `T_all` to the cheapest goal node, with the escape edges, every
//! edge verified again before it leaves the planner.

use super::super::cbf::State;
use super::planner::Planner;
use super::tree::dist;
use super::{NoPath, Outcome, Plan, PlanError};

impl Planner<'_, '_> {
    /// FinalPath through `T_all` to the cheapest goal node, with the escape edges, verified
    /// again edge by edge; an unsolved search says why, with its figures and tree.
    pub(super) fn final_path(mut self, goal_theta: Option<f64>) -> Result<Outcome, PlanError> {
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
            let to_goal = |k: u32| {
                let p = t.nodes[k as usize].s.p();
                let len = dist(p, goal_p);
                t.nodes[k as usize].cost + len + self.world.extra_cost(p, goal_p, len)
            };
            let (ca, cb) = (to_goal(a), to_goal(b));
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
