//! What a replan on a live map costs, on generated dynamic scenes: 30 m x 30 m rooms of
//! scattered obstacles (`sim::maps::scattered`, one per 16 m^2) where a box is put down on the
//! planned path, 2 m ahead of a robot walking it. For each case: the incremental refit of both
//! barrier sets (the planner's, at the inflation plus the following margin, and the filter's),
//! the full refit they replace, the replan from the robot's pose, and their sum (from the new
//! map to a new certified path).
//!
//! `cargo run --release -p pipeline --example replan_timing -- [CASES]` prints medians and
//! 95th percentiles (the table of `BENCHMARKS.md`).

#![allow(clippy::unwrap_used, missing_docs)]

use std::time::Instant;

use pipeline::Config;
use pipeline::grid::Cell;
use pipeline::live::{Version, WorldConfig};
use pipeline::plan::{Outcome, State};
use pipeline::sim::maps;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let cases: u64 = std::env::args()
        .nth(1)
        .map_or(20, |s| s.parse().expect("CASES is a number"));
    let cfg = Config::default();
    let (mut inc, mut full, mut replan, mut total) = (vec![], vec![], vec![], vec![]);
    let (mut fitted, mut kept) = (vec![], vec![]);
    let mut solved = 0;
    for seed in 0..cases {
        let m = maps::scattered(seed, (30.0, 30.0), 56);
        let wc = WorldConfig {
            inflation_m: cfg.inflation_m,
            follow_margin_m: 0.1,
            optimistic_unknown: true,
            goal: m.goal,
        };
        let v0 = Version::next(None, m.grid.clone(), &wc, &cfg).unwrap();
        let start = State {
            x: m.start[0],
            y: m.start[1],
            theta: 0.8,
        };
        let Ok((Outcome::Solved(plan), on)) = v0.replan(start, m.goal, None, &cfg.plan, seed)
        else {
            continue;
        };
        // The robot 4 m along the path; the box 2 m further on.
        let along = |d: f64| {
            let mut left = d;
            for w in plan.waypoints.windows(2) {
                let l = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
                if left <= l {
                    let s = left / l;
                    return State {
                        x: w[0].x + s * (w[1].x - w[0].x),
                        y: w[0].y + s * (w[1].y - w[0].y),
                        theta: (w[1].y - w[0].y).atan2(w[1].x - w[0].x),
                    };
                }
                left -= l;
            }
            *plan.waypoints.last().unwrap()
        };
        let robot = along(4.0);
        let b = along(6.0);
        let mut grid = m.grid.clone();
        maps::fill(
            &mut grid,
            b.x - 0.25,
            b.y - 0.25,
            b.x + 0.25,
            b.y + 0.25,
            Cell::Occupied,
        );
        let t = Instant::now();
        let v1 = Version::next(Some(&v0), grid.clone(), &wc, &cfg).unwrap();
        let t_inc = ms(t);
        let t = Instant::now();
        let _ = Version::next(None, grid, &wc, &cfg).unwrap();
        full.push(ms(t));
        let path: Vec<[f64; 2]> = plan.waypoints.iter().map(|s| s.p()).collect();
        assert!(
            v1.blocked_segment(&path, on).is_some(),
            "seed {seed}: the box is not on the path"
        );
        let t = Instant::now();
        let (out, _) = v1.replan(robot, m.goal, None, &cfg.plan, seed + 1).unwrap();
        let t_plan = ms(t);
        if matches!(out, Outcome::Solved(_)) {
            solved += 1;
        }
        inc.push(t_inc);
        replan.push(t_plan);
        total.push(t_inc + t_plan);
        fitted.push((v1.plan.refit.fitted + v1.filter.refit.fitted) as f64);
        kept.push((v1.plan.refit.kept + v1.filter.refit.kept) as f64);
    }
    let n = inc.len();
    println!("{n} cases on 30 m x 30 m maps, {solved} replans solved");
    println!("| step | median | p95 |");
    println!("|---|---|---|");
    for (name, v) in [
        ("incremental refit, both barrier sets (ms)", &mut inc),
        ("full refit, both barrier sets (ms)", &mut full),
        ("replan from the robot's pose (ms)", &mut replan),
        ("new map to a new certified path (ms)", &mut total),
        ("windows fitted anew (both sets)", &mut fitted),
        ("windows kept (both sets)", &mut kept),
    ] {
        println!("| {name} | {:.1} | {:.1} |", pct(v, 0.5), pct(v, 0.95));
    }
}
