//! Criterion benches of stage three: `cargo bench -p pipeline --bench planning`.

#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::inflate;
use pipeline::plan::{ClosedForm, PlanConfig, QpSolver, Row, State, World, hocbf_row, plan};
use rand::SeedableRng;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let rows: Vec<Row> = (0..10)
        .map(|k| Row {
            a: 0.3 + 0.05 * k as f64,
            b: -0.1 + 0.02 * k as f64,
        })
        .collect();
    c.bench_function("qp/closed_form_10_rows", |b| {
        b.iter(|| ClosedForm.solve(black_box(&rows), 0.0, [-1.0, 1.0]))
    });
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
        let grid = pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg, 1)
            .unwrap()
            .grid;
        let inflated = inflate(&grid, 0.4);
        let (barriers, _) =
            build_barriers(&grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap();
        let world = World {
            grid: &grid,
            traversable: &inflated.traversable,
            barriers: &barriers,
            clearance_m: &inflated.clearance_to_occupied_m,
            clearance_blocked_m: &inflated.clearance_to_blocked_m,
        };
        let theta = (goal[1] - start[1]).atan2(goal[0] - start[0]);
        let s0 = State {
            x: start[0],
            y: start[1],
            theta,
        };
        // One small step: the rows of every active barrier at the predicted state, the QP, the arc.
        if name == "lab_room" {
            let p = State {
                x: 5.5,
                y: 3.0,
                theta: 2.5,
            };
            println!(
                "barriers active at the step bench point: {}",
                barriers.active(p.p()).count()
            );
            c.bench_function("steer/one_small_step", |b| {
                b.iter(|| {
                    let ahead = p.arc(0.2, 0.0, 0.5);
                    let rows: Vec<Row> = barriers
                        .active(ahead.p())
                        .map(|bb| hocbf_row(&bb.jet(ahead.p()), &p, 0.2, 4.0, 4.0))
                        .collect();
                    let w = ClosedForm.solve(&rows, 0.0, [-1.0, 1.0]).unwrap_or(0.0);
                    black_box(p.arc(0.2, w, 0.5))
                })
            });
        }
        let first_only = PlanConfig {
            refine_iterations: 0,
            ..Default::default()
        };
        c.bench_function(&format!("plan_first_solution/{name}"), |b| {
            b.iter(|| {
                plan(
                    &world,
                    s0,
                    goal,
                    None,
                    &first_only,
                    &mut rand::rngs::ChaCha8Rng::seed_from_u64(1),
                )
                .unwrap()
            })
        });
        c.bench_function(&format!("plan_first_plus_1000/{name}"), |b| {
            b.iter(|| {
                plan(
                    &world,
                    s0,
                    goal,
                    None,
                    &PlanConfig::default(),
                    &mut rand::rngs::ChaCha8Rng::seed_from_u64(1),
                )
                .unwrap()
            })
        });
    }
}

criterion_group! {
    name = planning;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(planning);
