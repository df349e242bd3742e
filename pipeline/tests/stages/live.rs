//! The live map is `replay`'s stage one fed frame by frame: the bundled recordings' clouds,
//! given as a robot's frames (points in the sensor's frame, the sensor's pose in `world`), make
//! the map `replay` makes of the same recording.

#![allow(clippy::unwrap_used)]

use nalgebra::Isometry3;
use pipeline::grid::Cell;
use pipeline::live::{LiveFrame, LiveMap};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn frames_of_a_recording_make_replays_map() {
    for name in ["lab_room", "paper_single"] {
        let path = root().join(format!("recordings/{name}.mcap"));
        // The live map forgets at its height and clears 3 sigma short of its points; replay
        // does when the config says so (`LiveMap::config`).
        let cfg = LiveMap::config(&pipeline::Config::default());
        let bytes = std::fs::read(&path).unwrap();
        let replay =
            pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg).unwrap();
        let mut live = LiveMap::new(&cfg);
        let mut frames = 0;
        let summary =
            pipeline::ingest::ingest(std::io::Cursor::new(&bytes), name, &cfg.ingest, |cloud| {
                // The cloud as its sensor gave it: relative to the sensor's origin.
                let (pts, world_from_base) = pipeline::live::frame_points(&cloud);
                let f = LiveFrame {
                    stream: &cloud.topic,
                    kind: cloud.kind,
                    stamp_ns: cloud.stamp_ns,
                    points: &pts,
                    world_from_base,
                    base_from_sensor: Isometry3::identity(),
                };
                let _ = live.add(&f);
                frames += 1;
            })
            .unwrap();
        // replay clears the footprint along the recorded trajectory; so does the robot's pose
        // stream between frames.
        for (_, pose) in &summary.trajectory {
            let p = pose.translation.vector;
            live.add_footprint([p.x, p.y]);
        }
        let a = &replay.grid;
        let b = live.grid().unwrap();
        assert_eq!(
            (a.width, a.height, a.origin),
            (b.width, b.height, b.origin),
            "{name}"
        );
        let mut differ = 0;
        let mut occupied = 0;
        for r in 0..a.height {
            for c in 0..a.width {
                if a.get(c, r) == Cell::Occupied {
                    occupied += 1;
                }
                if a.get(c, r) != b.get(c, r) {
                    differ += 1;
                }
            }
        }
        assert!(occupied > 100, "{name}");
        // Points given as f32 relative to their sensor may land in the neighbouring cell of a
        // boundary: a handful of cells, never more. (Ageing spreads such a cell's difference
        // to when its neighbours were hit or seen free: 44 of 33,456 cells for paper_single,
        // 1 in 1,000 before it aged.)
        assert!(
            differ * 500 <= a.width * a.height,
            "{name}: {differ} of {} cells differ",
            a.width * a.height
        );
        assert_eq!(live.stats.frames, frames);
        assert_eq!(live.stats.ground_errors, 0);
    }
}

/// A LiDAR-like ring of beams at a standing robot, in `world` (the sensor 1.2 m up): a
/// "person" (a cylinder 0.3 m across, 1.8 m tall) 2 m ahead for a second, then gone, and a desk
/// top (0.72 to 0.76 m up) 3 m to the left, with a wall 5 m away all round.
fn sweep(person: bool) -> Vec<[f32; 3]> {
    let mut pts = vec![];
    for k in 0..720 {
        let az = k as f64 / 720.0 * std::f64::consts::TAU;
        let (ca, sa) = (az.cos(), az.sin());
        for ring in 0..29 {
            let el = (-25.0 + ring as f64).to_radians();
            let dir = [ca * el.cos(), sa * el.cos(), el.sin()];
            // Range to the first thing the beam meets.
            let mut r = 5.0 / el.cos();
            // The floor, 1.2 m below the sensor.
            if dir[2] < 0.0 {
                r = r.min(-1.2 / dir[2]);
            }
            // The person: the disc about (2, 0), radius 0.15.
            if person {
                let (b, c) = (-(2.0 * dir[0]) * 2.0, 4.0 - 0.0225);
                let a = dir[0] * dir[0] + dir[1] * dir[1];
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    if t > 0.0 && 1.2 + t * dir[2] > 0.0 {
                        r = r.min(t);
                    }
                }
            }
            // The desk top: the box x in [-0.5, 0.5], y in [2.6, 3.4], z in [0.72, 0.76] above
            // the floor (sensor-relative: -0.48 to -0.44).
            if dir[2] < 0.0 {
                let t = -0.44 / dir[2];
                let (x, y) = (t * dir[0], t * dir[1]);
                if (-0.5..=0.5).contains(&x) && (2.6..=3.4).contains(&y) {
                    r = r.min(t);
                }
            }
            pts.push([
                (r * dir[0]) as f32,
                (r * dir[1]) as f32,
                (r * dir[2]) as f32,
            ]);
        }
    }
    pts
}

/// A person who walks away is cleared once the sensors see through where they stood; a desk
/// top seen once is kept, whatever the beams passing under it say.
#[test]
fn a_person_who_leaves_is_forgotten_a_desk_top_is_not() {
    let cfg = pipeline::Config::default();
    let mut live = LiveMap::new(&cfg);
    let world_from_base = Isometry3::translation(0.0, 0.0, 0.95);
    let base_from_sensor = Isometry3::translation(0.0, 0.0, 0.25);
    // Occupied cells within the rectangle [x0, x1] x [y0, y1].
    let occupied = |live: &LiveMap, [x0, x1, y0, y1]: [f64; 4]| {
        let g = live.grid().unwrap();
        (0..g.height)
            .flat_map(|r| (0..g.width).map(move |c| (c, r)))
            .filter(|&(c, r)| {
                let p = g.cell_center(c, r);
                (x0..=x1).contains(&p[0])
                    && (y0..=y1).contains(&p[1])
                    && g.get(c, r) == Cell::Occupied
            })
            .count()
    };
    let person = [1.7, 2.3, -0.3, 0.3];
    let desk = [-0.55, 0.55, 2.55, 3.45];
    let wall = [4.9, 5.2, -1.0, 1.0];
    let add = |live: &mut LiveMap, person: bool, k: u64| {
        let pts = sweep(person);
        live.add(&LiveFrame {
            stream: "lidar",
            kind: pipeline::ingest::SensorKind::Lidar,
            stamp_ns: k * 100_000_000,
            points: &pts,
            world_from_base,
            base_from_sensor,
        })
        .unwrap();
    };
    // One second with the person there (10 sweeps at 10 Hz).
    for k in 0..10 {
        add(&mut live, true, k);
    }
    let seen = (
        occupied(&live, person),
        occupied(&live, desk),
        occupied(&live, wall),
    );
    println!("person, desk, wall cells with the person there: {seen:?}");
    assert!(seen.0 >= 3 && seen.1 >= 10 && seen.2 >= 10, "{seen:?}");
    // The obstacle points shown in Foxglove: what the map holds.
    let sampled = |live: &LiveMap, [x0, x1, y0, y1]: [f64; 4]| {
        live.obstacle_sample()
            .iter()
            .filter(|p| {
                (x0..=x1).contains(&f64::from(p[0])) && (y0..=y1).contains(&f64::from(p[1]))
            })
            .count()
    };
    assert!(sampled(&live, person) > 0 && sampled(&live, desk) > 0);
    // The person leaves: within 2 s (20 sweeps) their cells are free again.
    let mut cleared_after = None;
    for k in 10..30 {
        add(&mut live, false, k);
        if cleared_after.is_none() && occupied(&live, person) == 0 {
            cleared_after = Some(k - 9);
        }
    }
    let n = cleared_after.expect("the person's cells are cleared within 2 s");
    let after = (
        occupied(&live, person),
        occupied(&live, desk),
        occupied(&live, wall),
    );
    println!("the person's cells were cleared after {n} sweeps; then {after:?}");
    assert_eq!(after.0, 0);
    assert_eq!(
        sampled(&live, person),
        0,
        "the person's points are gone from the view"
    );
    assert!(sampled(&live, desk) > 0, "the desk top's are not");
    assert!(
        after.1 * 10 >= seen.1 * 9,
        "the desk top is kept: {seen:?} -> {after:?}"
    );
    assert!(
        after.2 * 10 >= seen.2 * 9,
        "the wall is kept: {seen:?} -> {after:?}"
    );
}

/// The live map's memory is bounded by an area: a robot that walks far from where it started
/// (or a stray pose) adds nothing beyond `grid.live_extent_m`, and the map stays the size of
/// that square at most.
#[test]
fn the_live_map_keeps_only_its_extent() {
    let mut cfg = pipeline::Config::default();
    cfg.grid.live_extent_m = 20.0;
    let mut live = LiveMap::new(&cfg);
    // A wall all round, 2 m from the sensor and 1 m up, over a floor seen from 1 m to 1.9 m
    // (sensor frame: z up, 1.2 m above the floor).
    let mut posts: Vec<[f32; 3]> = (0..720)
        .map(|k| {
            let a = k as f32 * std::f32::consts::TAU / 720.0;
            [2.0 * a.cos(), 2.0 * a.sin(), -0.2]
        })
        .collect();
    for ring in 0..10 {
        let r = 1.0 + 0.1 * ring as f32;
        posts.extend((0..360).map(|k| {
            let a = k as f32 * std::f32::consts::TAU / 360.0;
            [r * a.cos(), r * a.sin(), -1.2]
        }));
    }
    let frame = |x: f64| LiveFrame {
        stream: "lidar",
        kind: pipeline::ingest::SensorKind::Lidar,
        stamp_ns: 0,
        points: &posts,
        world_from_base: Isometry3::translation(x, 0.0, 0.95),
        base_from_sensor: Isometry3::translation(0.0, 0.0, 0.25),
    };
    for x in [0.0, 0.0, 5.0, 5.0, 40.0, 40.0, 500.0, 500.0] {
        live.add(&frame(x)).unwrap();
    }
    let g = live.grid().unwrap();
    let (w, h) = (
        g.width as f64 * g.resolution_m,
        g.height as f64 * g.resolution_m,
    );
    println!("the map: {w:.2} x {h:.2} m");
    assert!(w <= 20.0 + 1e-9 && h <= 20.0 + 1e-9, "{w} x {h} m");
    // The wall seen from x = 5 is in it (within 10 m of the first pose), those from 40 m not.
    let occupied_at = |x: f64| {
        g.cell_of([x + 2.0, 0.0])
            .is_some_and(|(c, r)| g.get(c, r) == Cell::Occupied)
    };
    assert!(occupied_at(0.0) && occupied_at(5.0));
    assert!(g.cell_of([42.0, 0.0]).is_none());
}

/// The resident memory of this process (bytes), from /proc (Linux); 0 elsewhere.
fn resident_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok())
        .map_or(0, |pages| pages * 4096)
}

/// An hour of sweeps at 10 Hz (36,000) from a robot patrolling lab_room (a 3 m x 1.6 m loop
/// round its chairs, once every 20 s, each sweep rendered by the simulator at its pose): the
/// process stays under 150 MB. Opt-in (a few minutes): `cargo test --release -p pipeline
/// --test stages -- --ignored an_hour --nocapture`.
#[test]
#[ignore]
fn an_hour_of_sweeps_stays_within_150_mb() {
    use rand::SeedableRng;
    let text = std::fs::read_to_string(root().join("recordings/scenes/lab_room.toml")).unwrap();
    let scene = pipeline::sim::Scene::from_toml(&text).unwrap();
    let world = pipeline::sim::World::new(&scene).unwrap();
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(1);
    // 200 poses round the loop (x 3.5..6.5, y 2.9..4.5): one lap is 20 s at 10 Hz.
    let patrol =
        pipeline::sim::patrol(&scene, &world, [5.0, 3.7], [1.5, 0.8], 200, &mut rng).unwrap();
    let (base_from_sensor, lap) = (patrol.base_from_sensor, patrol.sweeps);
    let cfg = pipeline::Config::default();
    let mut live = LiveMap::new(&cfg);
    let before = resident_bytes();
    let started = std::time::Instant::now();
    for k in 0..36_000usize {
        let (base, pts) = &lap[k % lap.len()];
        live.add(&LiveFrame {
            stream: "lidar",
            kind: pipeline::ingest::SensorKind::Lidar,
            stamp_ns: k as u64 * 100_000_000,
            points: pts,
            world_from_base: *base,
            base_from_sensor,
        })
        .unwrap();
        if k % 6000 == 5999 {
            println!(
                "{} sweeps: {:.1} MB resident, {:.0} s",
                k + 1,
                resident_bytes() as f64 / 1e6,
                started.elapsed().as_secs_f64()
            );
        }
    }
    let g = live.grid().unwrap();
    let after = resident_bytes();
    println!(
        "after 36,000 sweeps: {:.1} MB resident ({:.1} MB before, the lap's sweeps included), a {} x {} map, {:.1} ms a sweep",
        after as f64 / 1e6,
        before as f64 / 1e6,
        g.width,
        g.height,
        started.elapsed().as_secs_f64() * 1e3 / 36_000.0
    );
    assert!(after <= 150_000_000, "{after} bytes");
}

/// A live world plans through unknown space at a cost: with a known-free way round a patch
/// never seen, the path keeps to what was seen when the detour is short, and crosses the patch
/// when unknown space costs as much as free space.
#[test]
fn unknown_space_costs_extra_and_paths_keep_to_what_was_seen() {
    use pipeline::grid::OccupancyGrid;
    use pipeline::live::{Version, WorldConfig};
    use pipeline::plan::{Outcome, State};
    // 12 m x 8 m, all seen free but a 4 m x 3 m patch across the straight line.
    let mut seen = OccupancyGrid::new([0.0, 0.0], 0.05, 240, 160, Cell::Free);
    pipeline::sim::maps::fill(&mut seen, 4.0, 2.5, 8.0, 5.5, Cell::Unknown);
    let (start, goal) = ([1.0, 4.0], [11.0, 4.0]);
    let wc = WorldConfig {
        inflation_m: 0.4,
        follow_margin_m: 0.1,
        optimistic_unknown: true,
        goal,
    };
    let through_unknown = |unknown_cost: f64| {
        let mut cfg = pipeline::Config::default();
        cfg.plan.unknown_cost = unknown_cost;
        let v = Version::next(None, seen.clone(), &wc, &cfg).unwrap();
        let from = State {
            x: start[0],
            y: start[1],
            theta: 0.0,
        };
        let Ok((Outcome::Solved(plan), _)) = v.replan(from, goal, None, &cfg.plan, 7) else {
            panic!("no path at unknown_cost {unknown_cost}");
        };
        // Metres of the path over unknown cells, sampled every 1 cm.
        let mut metres = 0.0;
        for w in plan.waypoints.windows(2) {
            let (a, b) = (w[0].p(), w[1].p());
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let n = (len / 0.01).ceil().max(1.0) as usize;
            for k in 0..n {
                let s = (k as f64 + 0.5) / n as f64;
                let p = [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
                let (c, r) = seen.cell_of(p).unwrap();
                if seen.get(c, r) == Cell::Unknown {
                    metres += len / n as f64;
                }
            }
        }
        metres
    };
    let free = through_unknown(0.0);
    let costly = through_unknown(1.0);
    assert!(
        free > 3.0,
        "at no cost the path crosses the patch: {free:.2} m"
    );
    assert!(costly < 0.5, "at a cost it goes round: {costly:.2} m");
}

/// Random dynamic scene 103's live map at the end of a walk (`pipeline/tests/data/
/// scene103_live.yaml`): the way from (0.6, 2.0) to (5.0, 2.0) runs through a 1.19 m gap
/// between a box and the room's wall. At the planner's 0.5 m (the inflation and the following
/// margin) 0.19 m of it is traversable, all within the barriers' 0.1 m tolerance band, where
/// the planner's barriers (fitted at 0.5 m) may be negative, and are: the way is closed to
/// them. The filter's barriers (fitted at 0.4 m) must be positive there, so the replan walks
/// the same cells against those, keeping the margin on the grid, and the path is checked in
/// that world from then on. An open room is planned as before; a gap the grid closes stays
/// closed.
#[test]
fn a_passage_the_planners_barriers_close_is_planned_against_the_filters() {
    use pipeline::grid::OccupancyGrid;
    use pipeline::live::{PlannedOn, Version, WorldConfig};
    use pipeline::plan::{NoPath, Outcome, State};
    let (start, goal) = ([0.6, 2.0], [5.0, 2.0]);
    let wc = WorldConfig {
        inflation_m: 0.4,
        follow_margin_m: 0.1,
        optimistic_unknown: true,
        goal,
    };
    let cfg = pipeline::Config::default();
    let from = State {
        x: start[0],
        y: start[1],
        theta: 0.0,
    };
    let map = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/scene103_live.yaml");
    let v = Version::next(
        None,
        pipeline::grid::read_map(std::path::Path::new(map)).unwrap(),
        &wc,
        &cfg,
    )
    .unwrap();
    // The planner's world alone has no way (it was the end of the walk, before).
    let alone =
        pipeline::plan::plan_between(&v.plan.world(), start, Some(0.0), goal, None, &cfg.plan, 7)
            .unwrap();
    assert!(
        matches!(
            alone,
            Outcome::NoPath {
                why: NoPath::Barriers | NoPath::Budget,
                ..
            }
        ),
        "the planner's world found a way"
    );
    let (out, on) = v.replan(from, goal, None, &cfg.plan, 7).unwrap();
    let Outcome::Solved(plan) = out else {
        panic!("no path through the 1.19 m gap");
    };
    assert_eq!(on, PlannedOn::FilterBarriers);
    let path: Vec<[f64; 2]> = plan.waypoints.iter().map(|w| w.p()).collect();
    assert_eq!(v.blocked_segment(&path, PlannedOn::FilterBarriers), None);
    assert!(v.blocked_segment(&path, PlannedOn::Planner).is_some());
    // The margin is kept on the grid: 0.5 m from every obstacle (to within a cell's
    // rounding of the clearances).
    assert!(
        plan.stats.min_clearance_m >= 0.5 - 1e-9,
        "{}",
        plan.stats.min_clearance_m
    );
    // Every waypoint on a cell the robot has seen free.
    for p in &path {
        let (c, r) = v.filter.grid.cell_of(*p).unwrap();
        assert_eq!(v.filter.grid.get(c, r), Cell::Free, "{p:?}");
    }
    // A wall across a room with a gap: 3 m wide, planned on the planner's world as before;
    // 0.75 m, closed to both (the grid does not connect them).
    let room = |gap_m: f64| {
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 160, 120, Cell::Free);
        pipeline::sim::maps::fill(&mut g, 3.9, 0.0, 4.1, 3.0 - gap_m / 2.0, Cell::Occupied);
        pipeline::sim::maps::fill(&mut g, 3.9, 3.0 + gap_m / 2.0, 4.1, 6.0, Cell::Occupied);
        let wc = WorldConfig {
            goal: [7.0, 3.0],
            ..wc.clone()
        };
        Version::next(None, g, &wc, &cfg).unwrap()
    };
    let from = State {
        x: 1.0,
        y: 3.0,
        theta: 0.0,
    };
    let (out, on) = room(3.0)
        .replan(from, [7.0, 3.0], None, &cfg.plan, 7)
        .unwrap();
    assert!(matches!(out, Outcome::Solved(_)) && on == PlannedOn::Planner);
    let (out, on) = room(0.75)
        .replan(from, [7.0, 3.0], None, &cfg.plan, 7)
        .unwrap();
    assert!(
        matches!(
            out,
            Outcome::NoPath {
                why: NoPath::Grid,
                ..
            }
        ) && on == PlannedOn::Planner
    );
}

/// A first LiDAR sweep that sees no floor, only the top of a 1 m screen 0.35 m under the
/// sensor (the LiDAR sees the floor from about 4 m out, and the screen hides it), then a depth
/// frame that sees the floor and the screen's face. Found in a walk: the first sweep made the
/// screen's top the floor of the whole session, its face fell below the obstacle band and the
/// robot walked into it. With `[ground] base_height_m` (maps from Digit's streams set it) the
/// floor lies that far under the base and the screen is an obstacle; unset, as for
/// recordings, the first sweep decides.
#[test]
fn a_first_sweep_with_no_floor_in_it_does_not_set_the_floor_under_the_base() {
    let world_from_base = Isometry3::translation(0.0, 0.0, 0.95);
    let lidar = Isometry3::translation(0.0, 0.0, 0.4);
    let camera = Isometry3::translation(0.1, 0.0, 0.0);
    // The screen: x in [1.5, 1.8], y in [-2, 2], z in [0, 1] (world).
    let top: Vec<[f32; 3]> = (0..15)
        .flat_map(|i| (0..200).map(move |j| (i, j)))
        .map(|(i, j)| [1.5 + 0.02 * i as f32, -2.0 + 0.02 * j as f32, 1.0 - 1.35])
        .collect();
    // The depth frame (sensor at 0.95 m): floor from 0.3 m to the screen, and its face.
    let mut depth: Vec<[f32; 3]> = (0..60)
        .flat_map(|i| (0..100).map(move |j| (i, j)))
        .map(|(i, j)| [0.2 + 0.02 * i as f32, -1.0 + 0.02 * j as f32, -0.95])
        .collect();
    depth.extend(
        (0..100)
            .flat_map(|j| (0..50).map(move |k| (j, k)))
            .map(|(j, k)| [1.4, -1.0 + 0.02 * j as f32, -0.95 + 0.02 * k as f32]),
    );
    // The live map, and `replay` of the session it recorded (the base from its `/tf`).
    let face_cells = |base_height_m: Option<f64>, replay: bool| {
        let mut cfg = pipeline::Config::default();
        cfg.ground.base_height_m = base_height_m;
        cfg.grid.forget = true;
        let mut live = LiveMap::new(&cfg);
        let mut session = pipeline::live::SessionRecorder::new(
            std::io::Cursor::new(Vec::new()),
            Default::default(),
        )
        .unwrap();
        for (k, (stream, kind, points, base_from_sensor)) in [
            ("lidar", pipeline::ingest::SensorKind::Lidar, &top, lidar),
            ("depth", pipeline::ingest::SensorKind::Depth, &depth, camera),
        ]
        .into_iter()
        .enumerate()
        {
            let f = LiveFrame {
                stream,
                kind,
                stamp_ns: 1_000_000_000 + k as u64 * 50_000_000,
                points,
                world_from_base,
                base_from_sensor,
            };
            let _ = live.add(&f);
            session
                .add(
                    stream,
                    kind,
                    f.stamp_ns,
                    points,
                    &world_from_base,
                    &base_from_sensor,
                )
                .unwrap();
        }
        let (g, floor) = if replay {
            let bytes = session.finish().unwrap().into_inner();
            let p = pipeline::perception::perceive(std::io::Cursor::new(&bytes), "session", &cfg)
                .unwrap();
            (p.grid, p.floor.map(|f| f.z_m))
        } else {
            (live.grid().unwrap(), live.floor().map(|f| f.z_m))
        };
        let occupied = (0..20)
            .filter(|j| {
                let y = -0.5 + 0.05 * f64::from(*j);
                g.cell_of([1.51, y])
                    .is_some_and(|(c, r)| g.get(c, r) == Cell::Occupied)
            })
            .count();
        (floor, occupied)
    };
    for replay in [false, true] {
        let (floor, occupied) = face_cells(Some(0.95), replay);
        assert!(floor.is_some_and(|z| z.abs() < 1e-6), "{floor:?}");
        assert_eq!(
            occupied, 20,
            "the screen's face, 20 cells along it (replay {replay})"
        );
        let (floor, occupied) = face_cells(None, replay);
        println!("unset: the floor at {floor:?}, {occupied} of 20 face cells occupied");
    }
}

/// A depth camera whose near floor patch reads 1 degree tilted, falling away (calibration or
/// noise), then a LiDAR sweep with too few floor returns of its own (70 cells, 5 m out, two
/// each) that takes the last good plane. Carried 5 m, the tilt puts those returns 9 cm up, in the obstacle
/// band; with `[ground] level_floor` (maps from Digit's streams) the floor is a level plane and
/// they stay floor.
#[test]
fn a_tilt_fitted_near_one_camera_does_not_raise_far_floor_returns_with_a_level_floor() {
    let world_from_base = Isometry3::translation(0.0, 0.0, 0.95);
    let tilt = 1f32.to_radians().tan();
    let depth: Vec<[f32; 3]> = (0..60)
        .flat_map(|i| (0..100).map(move |j| (i, j)))
        .map(|(i, j)| {
            let x = 0.3 + 0.02 * i as f32;
            [x, -1.0 + 0.02 * j as f32, -0.95 - tilt * x]
        })
        .collect();
    let lidar: Vec<[f32; 3]> = (0..140)
        .map(|k| {
            let a = (k / 2) as f32 * 0.014 - 0.5;
            [5.0 * a.cos(), 5.0 * a.sin(), -1.35]
        })
        .collect();
    let occupied_far = |level_floor: bool| {
        let mut cfg = pipeline::Config::default();
        cfg.ground.base_height_m = Some(0.95);
        cfg.ground.level_floor = level_floor;
        let mut live = LiveMap::new(&cfg);
        for (k, (kind, points, z)) in [
            (pipeline::ingest::SensorKind::Depth, &depth, 0.0),
            (pipeline::ingest::SensorKind::Lidar, &lidar, 0.4),
        ]
        .into_iter()
        .enumerate()
        {
            live.add(&LiveFrame {
                stream: "s",
                kind,
                stamp_ns: k as u64,
                points,
                world_from_base,
                base_from_sensor: Isometry3::translation(0.0, 0.0, z),
            })
            .unwrap();
        }
        let g = live.grid().unwrap();
        (0..g.height)
            .flat_map(|r| (0..g.width).map(move |c| (c, r)))
            .filter(|&(c, r)| g.get(c, r) == Cell::Occupied)
            .count()
    };
    let tilted = occupied_far(false);
    println!("with the tilted plane: {tilted} cells occupied");
    assert!(tilted > 0, "the case does not arise");
    assert_eq!(occupied_far(true), 0);
}
