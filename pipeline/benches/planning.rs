//! Criterion benches of stage three: `cargo bench -p pipeline --bench planning`.

#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::inflate;
use pipeline::plan::{ClosedForm, PlanConfig, State, World, cbf_step, plan};
use rand::SeedableRng;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    for (name, start, goal) in [
        ("paper_single", [0.9, 0.8], [7.45, 6.8]),
        ("paper_three", [0.9, 0.8], [7.45, 6.8]),
        ("lab_room", [6.5, 4.0], [3.6, 3.0]),
    ] {
        let bytes = std::fs::read(format!(
            "{}/../recordings/{name}.mcap",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let cfg = pipeline::Config::default();
        let grid = pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg)
            .unwrap()
            .grid;
        let inflated = inflate(&grid, 0.4);
        let (barriers, _) =
            build_barriers(&grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap();
        let world = World::new(&grid, &inflated, &barriers);
        let theta = (goal[1] - start[1]).atan2(goal[0] - start[0]);
        let s0 = State {
            x: start[0],
            y: start[1],
            theta,
        };
        // Steering as the planner does it: one small step (rows of every active barrier, the
        // QP, the arc), and a whole 4-step steer, at the free state of the map where the most
        // barriers are active.
        if name == "lab_room" {
            let mut busiest = (0, s0);
            for i in (0..grid.width * grid.height).filter(|&i| inflated.traversable[i]) {
                let p = grid.cell_center(i % grid.width, i / grid.width);
                let n = barriers.active(p).count();
                if n > busiest.0 {
                    busiest = (
                        n,
                        State {
                            x: p[0],
                            y: p[1],
                            theta: 0.0,
                        },
                    );
                }
            }
            let (n, mut p) = busiest;
            let cfg = PlanConfig::default();
            // Head where the first step stays feasible.
            p.theta = (0..16)
                .map(|k| k as f64 * std::f64::consts::PI / 8.0)
                .find(|&th| {
                    cbf_step(&barriers, &State { theta: th, ..p }, &cfg, &mut ClosedForm).is_some()
                })
                .unwrap_or(0.0);
            println!(
                "steer benches at ({:.2}, {:.2}), {n} barriers active",
                p.x, p.y
            );
            c.bench_function("steer/one_small_step", |b| {
                b.iter(|| cbf_step(&barriers, black_box(&p), &cfg, &mut ClosedForm))
            });
            c.bench_function("steer/four_steps", |b| {
                b.iter(|| {
                    let mut s = *black_box(&p);
                    for _ in 0..cfg.steps {
                        match cbf_step(&barriers, &s, &cfg, &mut ClosedForm) {
                            Some(n) => s = n,
                            None => break,
                        }
                    }
                    s
                })
            });
        }
        let first_only = PlanConfig {
            refine_iterations: 0,
            ..Default::default()
        };
        for (what, cfg) in [
            ("plan_first_solution", first_only),
            ("plan_first_plus_1000", PlanConfig::default()),
        ] {
            c.bench_function(&format!("{what}/{name}"), |b| {
                b.iter(|| {
                    plan(
                        &world,
                        s0,
                        goal,
                        None,
                        &cfg,
                        &mut rand::rngs::ChaCha8Rng::seed_from_u64(1),
                    )
                    .unwrap()
                    .into_plan()
                    .unwrap()
                })
            });
        }
    }
}

criterion_group! {
    name = planning;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(planning);
