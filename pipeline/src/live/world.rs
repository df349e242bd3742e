//! The worlds a walk on a live map plans and filters in, one version per map update: the live
//! grid over a fixed area, inflated twice (at the inflation, for the follower's filter; at the
//! inflation plus the following margin, for the planner), each with barriers refitted only
//! where its cells changed ([`crate::barrier::refit`]), with the same certificate as a full fit.
//!
//! Unknown space: barriers stand for obstacles, so both sides fit them with unknown cells read
//! as free, and inflate only what was seen occupied. The planner may plan through unknown
//! cells inside the area (an optimistic assumption, `optimistic_unknown`; else only through
//! known-free cells); the filter's world is the map as seen, where only known-free cells are
//! traversable, so the robot only walks where it has seen free floor (its look-ahead stops at
//! unknown space), and the path is checked again as the sensors see ahead.

use std::time::Instant;

use crate::Config;
use crate::barrier::{BarrierError, Certified, RefitStats, certify_map, refit};
use crate::grid::{Cell, Inflated, OccupancyGrid, inflate_capped, inflate_update};
use crate::plan::{Outcome, State, World};

/// How the worlds are made.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WorldConfig {
    /// The filter's inflation (robot radius plus safety distance), metres.
    pub inflation_m: f64,
    /// Paths are planned this much further out.
    pub follow_margin_m: f64,
    /// The planner reads unknown cells as free (the filter never does).
    pub optimistic_unknown: bool,
    /// The goal (certified strictly safe in both barrier sets where it is traversable).
    pub goal: [f64; 2],
}

/// Clearances of live worlds are kept up to this (m): an update recomputes them only this far
/// around what changed.
pub const CLEARANCE_CAP_M: f64 = 2.0;

/// One side's world: the grid it reads, its inflation and its barriers.
#[derive(Debug, Clone)]
pub struct Side {
    pub grid: OccupancyGrid,
    /// The grid that was inflated and fitted (unknown read as free).
    pub fitted: OccupancyGrid,
    /// Its inflation.
    pub inflated: Inflated,
    /// Where the side's world may go: the inflation's traversable cells, and with a seen grid
    /// only its known-free ones.
    pub traversable: Vec<bool>,
    pub barriers: Certified,
    pub refit: RefitStats,
}

impl Side {
    pub fn world(&self) -> World<'_> {
        World {
            grid: &self.grid,
            traversable: &self.traversable,
            barriers: &self.barriers.set,
            clearance_m: &self.inflated.clearance_to_occupied_m,
            clearance_blocked_m: &self.inflated.clearance_to_blocked_m,
            unknown_cost: None,
        }
    }

    /// Inflates `grid` and refits its barriers; with `seen`, the side reads that grid instead
    /// and only its known-free cells are traversable (unknown space is blocked on the robot's
    /// way, not inflated as an obstacle).
    fn make(
        prev: Option<&Side>,
        grid: OccupancyGrid,
        seen: Option<OccupancyGrid>,
        inflation_m: f64,
        goal: [f64; 2],
        cfg: &Config,
    ) -> Result<Side, BarrierError> {
        let inflated = match prev {
            Some(p) if p.inflated.radius_m == inflation_m => {
                inflate_update(&p.inflated, &p.fitted, &grid, CLEARANCE_CAP_M)
            }
            _ => inflate_capped(&grid, inflation_m, CLEARANCE_CAP_M),
        };
        let points: Vec<[f64; 2]> = (inflated.place(&grid, goal)
            == crate::grid::Place::Traversable)
            .then_some(goal)
            .into_iter()
            .collect();
        let (barriers, refit) = match prev {
            Some(p) => refit(&p.barriers, &grid, &inflated, &points, &cfg.barrier)?,
            None => {
                let (c, stats) = certify_map(&grid, &inflated, &points, &cfg.barrier)?;
                (
                    c,
                    RefitStats {
                        full: true,
                        fitted: stats.barriers,
                        region_cells: grid.cells.len(),
                        changed_cells: grid.cells.len(),
                        barriers: stats,
                        ..Default::default()
                    },
                )
            }
        };
        let fitted = grid;
        let mut traversable = inflated.traversable.clone();
        let grid = match seen {
            Some(seen) => {
                for (t, c) in traversable.iter_mut().zip(&seen.cells) {
                    *t &= *c == Cell::Free;
                }
                seen
            }
            None => fitted.clone(),
        };
        Ok(Side {
            grid,
            fitted,
            inflated,
            traversable,
            barriers,
            refit,
        })
    }
}

/// Milliseconds spent making a version.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct VersionTimings {
    /// Refitting the planner's barriers, and the filter's.
    pub refit_plan_ms: f64,
    pub refit_filter_ms: f64,
    pub total_ms: f64,
}

/// One version of the live worlds.
#[derive(Debug, Clone)]
pub struct Version {
    /// Counts from 1.
    pub number: u64,
    /// The planner's world (unknown read as free when optimistic), at the inflation plus the
    /// following margin.
    pub plan: Side,
    /// The filter's world: the map as seen, at the inflation.
    pub filter: Side,
    /// The planner plans through unknown cells (at `plan.unknown_cost`).
    pub optimistic: bool,
    /// The cells both sides let through: the planner's (clear by the inflation plus the
    /// margin) that the robot has seen free (`Version::world_on`, `PlannedOn::FilterBarriers`).
    pub narrow_traversable: Vec<bool>,
    pub timings: VersionTimings,
    /// The filter grid's cells that hold a mover (`GridBuilder::movers`), when the caller
    /// knows them (empty: none known).
    pub movers: Vec<bool>,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Version {
    /// The next version for `grid` (the live map over the area, the same shape every time),
    /// refitted from `prev` where it changed.
    pub fn next(
        prev: Option<&Version>,
        grid: OccupancyGrid,
        wc: &WorldConfig,
        cfg: &Config,
    ) -> Result<Version, BarrierError> {
        let t0 = Instant::now();
        // Unknown read as free: what the barriers are fitted on (they stand for obstacles).
        let mut open = grid.clone();
        for c in &mut open.cells {
            if *c == Cell::Unknown {
                *c = Cell::Free;
            }
        }
        // The two sides do not depend on each other: made side by side.
        let plan_grid = (!wc.optimistic_unknown).then(|| grid.clone());
        let (plan, filter) = std::thread::scope(|s| {
            let open2 = open.clone();
            let plan = s.spawn(move || {
                let t = Instant::now();
                let side = Side::make(
                    prev.map(|p| &p.plan),
                    open2,
                    plan_grid,
                    wc.inflation_m + wc.follow_margin_m,
                    wc.goal,
                    cfg,
                );
                (side, ms(t))
            });
            let t = Instant::now();
            let filter = Side::make(
                prev.map(|p| &p.filter),
                open,
                Some(grid),
                wc.inflation_m,
                wc.goal,
                cfg,
            );
            let filter = (filter, ms(t));
            let plan = plan.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            (plan, filter)
        });
        let ((plan, refit_plan_ms), (filter, refit_filter_ms)) = (plan, filter);
        let (plan, filter) = (plan?, filter?);
        let narrow_traversable = (plan.traversable.iter().zip(&filter.traversable))
            .map(|(a, b)| *a && *b)
            .collect();
        Ok(Version {
            number: prev.map_or(1, |p| p.number + 1),
            plan,
            filter,
            optimistic: wc.optimistic_unknown,
            narrow_traversable,
            timings: VersionTimings {
                refit_plan_ms,
                refit_filter_ms,
                total_ms: ms(t0),
            },
            movers: vec![],
        })
    }

    /// The first segment of `path` (from `from`, the robot's place on it) that the world it
    /// was planned on (`on`) no longer lets through (its cells and every active barrier,
    /// exactly), if any.
    pub fn blocked_segment(&self, path: &[[f64; 2]], on: PlannedOn) -> Option<usize> {
        let w = self.world_on(on);
        path.windows(2)
            .position(|s| !w.edge_ok(s[0], s[1]) && !w.escape_ok(s[0], s[1]))
    }

    /// The world a path planned on `on` is checked in.
    pub fn world_on(&self, on: PlannedOn) -> World<'_> {
        match on {
            PlannedOn::Planner => self.plan.world(),
            PlannedOn::FilterBarriers => World {
                grid: &self.filter.grid,
                traversable: &self.narrow_traversable,
                barriers: &self.filter.barriers.set,
                clearance_m: &self.filter.inflated.clearance_to_occupied_m,
                clearance_blocked_m: &self.filter.inflated.clearance_to_blocked_m,
                unknown_cost: None,
            },
        }
    }

    /// A new path from `start` (the robot's predicted pose) to the goal, seeded `seed`, and
    /// the world it was planned on: the planner's, through unknown cells (when optimistic) at
    /// `cfg.unknown_cost` per metre beyond the length, read from the map as seen (the filter's
    /// grid). When the planner's barriers close the way there (`NoPath::Barriers` or
    /// `Budget`), it is tried once more through the same cells (clear by the inflation plus
    /// the margin, and seen free) against the filter's barriers, the ones every command is
    /// filtered by: the planner's barriers, fitted at 0.5 m, are negative where they like
    /// within their 0.1 m tolerance band, and so can close a passage that the margin leaves
    /// 0.19 m of (random scene 103: a 1.19 m gap); the filter's, fitted at 0.4 m, must be
    /// positive there. The path keeps the margin on the grid, so the filter leaves the follower
    /// its usual room. Not when the grid does not connect them.
    pub fn replan(
        &self,
        start: State,
        goal: [f64; 2],
        goal_theta: Option<f64>,
        cfg: &crate::plan::PlanConfig,
        seed: u64,
    ) -> Result<(Outcome, PlannedOn), crate::plan::PlanError> {
        let mut world = self.plan.world();
        if self.optimistic {
            world.unknown_cost = Some(crate::plan::UnknownCost {
                seen: &self.filter.grid,
                extra_per_m: cfg.unknown_cost,
            });
        }
        let on = |world: &World<'_>| {
            crate::plan::plan_between(
                world,
                start.p(),
                Some(start.theta),
                goal,
                goal_theta,
                cfg,
                seed,
            )
        };
        let out = on(&world)?;
        if !matches!(
            out,
            Outcome::NoPath {
                why: crate::plan::NoPath::Barriers | crate::plan::NoPath::Budget,
                ..
            }
        ) {
            return Ok((out, PlannedOn::Planner));
        }
        match on(&self.world_on(PlannedOn::FilterBarriers))? {
            solved @ Outcome::Solved(_) => Ok((solved, PlannedOn::FilterBarriers)),
            _ => Ok((out, PlannedOn::Planner)),
        }
    }
}

/// The world a path was planned on (`Version::replan`), and so the one that checks it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannedOn {
    /// The planner's world: its cells (the inflation plus the following margin) and barriers.
    #[default]
    Planner,
    /// The planner's cells that were seen free, and the filter's barriers (a passage the
    /// planner's barriers close).
    FilterBarriers,
}
