//! Endpoints the robot cannot stand on: closer to a raw obstacle (or unknown space) than the
//! robot's radius is refused; between the radius and the inflation, the escape rule applies.

#![allow(clippy::unwrap_used)]

use std::sync::OnceLock;

use pipeline::Config;
use pipeline::grid::OccupancyGrid;
use pipeline::plan::Which;
use pipeline::run::{Endpoint, RunError, RunOutcome, Source, run};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// lab_room's map as `replay` perceives it.
fn lab_room() -> &'static OccupancyGrid {
    static GRID: OnceLock<OccupancyGrid> = OnceLock::new();
    GRID.get_or_init(|| {
        let f = std::fs::File::open(root().join("recordings/lab_room.mcap")).unwrap();
        pipeline::perception::perceive(std::io::BufReader::new(f), "lab_room", &Config::default())
            .unwrap()
            .grid
    })
}

/// Walking from `from` along `dir` in 1 mm steps, the first point whose clearance reaches
/// `want`: its clearance lies in [want, want + 1 mm).
fn at_clearance(g: &OccupancyGrid, from: [f64; 2], dir: [f64; 2], want: f64) -> [f64; 2] {
    for k in 0..2000 {
        let p = [
            from[0] + k as f64 * 1e-3 * dir[0],
            from[1] + k as f64 * 1e-3 * dir[1],
        ];
        if g.clearance_at(p, 1.0) >= want {
            return p;
        }
    }
    panic!("no point at clearance {want} from {from:?}");
}

fn endpoint(p: [f64; 2]) -> Option<Endpoint> {
    Some(Endpoint {
        x: p[0],
        y: p[1],
        theta: None,
    })
}

fn plan(start: [f64; 2], goal: [f64; 2]) -> Result<pipeline::run::Run, RunError> {
    let source = Source::<std::io::Empty>::Map {
        grid: lab_room().clone(),
        frame: "map".into(),
    };
    run(
        "lab_room",
        source,
        &Config::default(),
        endpoint(start),
        endpoint(goal),
        1,
    )
}

/// In front of the desk at (3.5, 0.4) (its front edge at y = 0.8), walking away from it.
const DESK_SOUTH: ([f64; 2], [f64; 2]) = ([3.5, 0.8], [0.0, 1.0]);
/// In front of the desk at (1.3, 5.6) (its front edge at y = 5.2).
const DESK_NORTH: ([f64; 2], [f64; 2]) = ([1.3, 5.2], [0.0, -1.0]);

fn assert_too_close(r: Result<pipeline::run::Run, RunError>, want_which: Which, near: f64) {
    match r {
        Err(e @ RunError::TooClose { .. }) => {
            let RunError::TooClose {
                which,
                clearance_m,
                radius_m,
                ..
            } = &e
            else {
                unreachable!()
            };
            assert_eq!(*which, want_which);
            assert_eq!(*radius_m, 0.25);
            assert!((clearance_m - near).abs() < 2e-3, "{e}");
            let msg = e.to_string();
            assert!(
                msg.contains(&format!("{clearance_m:.3} m")) && msg.contains("radius 0.25 m"),
                "the message gives the clearance and the radius: {msg}"
            );
        }
        Err(e) => panic!("{want_which}: refused for another reason: {e}"),
        Ok(r) => panic!(
            "{want_which} {near} m from a desk accepted: {:?}",
            r.plan().map(|p| p.stats.min_clearance_m)
        ),
    }
}

#[test]
fn an_endpoint_one_centimetre_inside_the_robot_radius_is_refused_at_either_desk() {
    let g = lab_room();
    for (from, dir) in [DESK_SOUTH, DESK_NORTH] {
        let p = at_clearance(g, from, dir, 0.24);
        assert_too_close(plan(p, [3.6, 3.0]), Which::Start, 0.2405);
        assert_too_close(plan([6.5, 4.0], p), Which::Goal, 0.2405);
    }
    // The case of the report: a goal 0.14 m from a chair.
    let r = plan([6.5, 4.0], [4.525, 3.575]);
    assert!(
        matches!(
            r,
            Err(RunError::TooClose {
                which: Which::Goal,
                ..
            })
        ),
        "{:?}",
        r.err()
    );
}

#[test]
fn between_the_radius_and_the_inflation_an_endpoint_escapes() {
    let g = lab_room();
    let (from, dir) = DESK_SOUTH;
    // Just outside the radius, well inside the 0.4 m inflation.
    let p = at_clearance(g, from, dir, 0.26);
    assert!(g.clearance_at(p, 1.0) < 0.4);
    for (start, goal, which) in [(p, [3.6, 3.0], Which::Start), ([3.6, 3.0], p, Which::Goal)] {
        let r = plan(start, goal).unwrap_or_else(|e| panic!("{which} refused: {e}"));
        assert_eq!(r.margin, vec![which]);
        let RunOutcome::Solved(path) = &r.outcome else {
            panic!("{which}: no path");
        };
        // The escape leaves the robot's body clear of the desk at every waypoint.
        for w in &path.waypoints {
            assert!(g.clearance_at([w.x, w.y], 1.0) >= 0.25, "{which}: {w:?}");
        }
    }
}
