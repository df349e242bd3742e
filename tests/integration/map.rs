//! `map --robot`: a live map from the mock's perception streams (the lab_room scene rendered
//! from the robot's pose), scored against the scene's ground truth; either matrix layout.

use pipeline::grid::{Cell, OccupancyGrid, read_map};

use super::{root, run, text};

/// Occupied cells of `live` with an occupied ground-truth cell within one cell.
fn precision(live: &OccupancyGrid, gt: &OccupancyGrid) -> (f64, usize) {
    let (mut occ, mut hit) = (0usize, 0usize);
    let res = gt.resolution_m;
    for r in 0..live.height {
        for c in 0..live.width {
            if live.get(c, r) != Cell::Occupied {
                continue;
            }
            occ += 1;
            let p = live.cell_center(c, r);
            let near = (-1..=1).any(|dy| {
                (-1..=1).any(|dx| {
                    gt.cell_of([p[0] + dx as f64 * res, p[1] + dy as f64 * res])
                        .is_some_and(|(c, r)| gt.get(c, r) == Cell::Occupied)
                })
            });
            hit += usize::from(near);
        }
    }
    (hit as f64 / occ.max(1) as f64, occ)
}

#[test]
fn map_from_the_mocks_streams_matches_the_scene() {
    let scene = root().join("recordings/scenes/lab_room.toml");
    let gt = read_map(&root().join("recordings/lab_room_gt.yaml")).unwrap();
    for layout in ["row", "column"] {
        let mock = super::deploy::mock_with(
            "6.5,4.0,3.0",
            &[
                "--scene",
                scene.to_str().unwrap(),
                "--stream-layout",
                layout,
            ],
        );
        let tmp = tempfile::tempdir().unwrap();
        let o = run(
            tmp.path(),
            &[
                "map",
                "--robot",
                &mock.url,
                "--streams",
                "upper-velodyne-vlp16/depth/points,forward-pelvis-realsense-d430/depth/points",
                "--seconds",
                "3",
                "--out",
                "o",
                "--record",
                "s.mcap",
            ],
        );
        assert!(o.status.success(), "{layout}: {}", text(&o));
        let live = read_map(&tmp.path().join("o/map.yaml")).unwrap();
        let (p, occ) = precision(&live, &gt);
        println!("{layout}: precision {p:.3} over {occ} occupied cells");
        assert!(occ > 200, "{layout}: {occ} occupied cells");
        assert!(p >= 0.9, "{layout}: precision {p:.3}");
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap())
                .unwrap();
        let lidar = &report["live"]["streams"][0];
        assert!(lidar["mapped"].as_u64().unwrap() >= 3, "{report}");
        let want = if layout == "row" {
            "row-vector"
        } else {
            "column-vector"
        };
        assert_eq!(lidar["stats"]["layout"], want, "{report}");
        assert_eq!(lidar["stats"]["not_rigid"], 0);
        // The robot's footprint is free where it stands.
        let (c, r) = live.cell_of([6.5, 4.0]).unwrap();
        assert_eq!(live.get(c, r), Cell::Free);
        // Record, then replay (with the live map's rule: evidence forgets at its height): the
        // same map, cell for cell.
        std::fs::write(tmp.path().join("f.toml"), "[grid]\nforget = true\n").unwrap();
        let o = run(
            tmp.path(),
            &["replay", "s.mcap", "--config", "f.toml", "--out", "r"],
        );
        assert!(o.status.success(), "{layout}: {}", text(&o));
        let again = read_map(&tmp.path().join("r/map.yaml")).unwrap();
        assert_eq!(
            (again.width, again.height, again.origin),
            (live.width, live.height, live.origin),
            "{layout}"
        );
        let differ = (0..live.height)
            .flat_map(|r| (0..live.width).map(move |c| (c, r)))
            .filter(|&(c, r)| live.get(c, r) != again.get(c, r))
            .count();
        assert_eq!(
            differ, 0,
            "{layout}: replay of the session differs in {differ} cells"
        );
    }
}

/// A mock without a scene offers no streams: `map` names what it tried and exits 1.
#[test]
fn map_without_streams_is_a_clear_error() {
    let robot = super::deploy::mock("1,1,0");
    let tmp = tempfile::tempdir().unwrap();
    let o = run(
        tmp.path(),
        &["map", "--robot", &robot.url, "--seconds", "1"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("offers no point streams"), "{}", text(&o));
    let o = run(
        tmp.path(),
        &[
            "map",
            "--robot",
            &robot.url,
            "--streams",
            "upper-velodyne-vlp16/depth/points",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("is not among the robot's streams"),
        "{}",
        text(&o)
    );
}

/// Streams that misbehave as a real robot's might (torn frames, a non-rigid matrix, garbage
/// between frames, a cut connection, a stall): each is counted and named in the report, the
/// map keeps what it had, and `map` still writes its outputs and exits 0.
#[test]
fn stream_faults_are_counted_and_named_and_the_map_survives() {
    let scene = root().join("recordings/scenes/lab_room.toml");
    let gt = read_map(&root().join("recordings/lab_room_gt.yaml")).unwrap();
    let mock = super::deploy::mock_with(
        "6.5,4.0,3.0",
        &[
            "--scene",
            scene.to_str().unwrap(),
            "--faults",
            "stream-torn=7,stream-skew=5,stream-garbage=11,stream-cut=1.0,stream-stall=1:1.5",
        ],
    );
    let tmp = tempfile::tempdir().unwrap();
    let o = run(
        tmp.path(),
        &[
            "map",
            "--robot",
            &mock.url,
            "--streams",
            "upper-velodyne-vlp16/depth/points",
            "--seconds",
            "4.5",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    let s = &report["live"]["streams"][0];
    println!("{}", serde_json::to_string_pretty(s).unwrap());
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let st = &s["stats"];
    assert!(n(&s["mapped"]) >= 5, "{s}");
    assert!(n(&st["decode"]["torn"]) >= 1, "torn frames counted: {s}");
    assert!(n(&st["not_rigid"]) >= 1, "non-rigid frames counted: {s}");
    assert!(
        st["last_not_rigid"]
            .as_str()
            .is_some_and(|m| m.contains("not a rigid transform")),
        "and named: {s}"
    );
    assert!(
        n(&st["decode"]["skipped_bytes"]) >= 100,
        "garbage skipped: {s}"
    );
    assert!(n(&st["restarts"]) >= 1, "the cut stream restarted: {s}");
    assert!(n(&st["stale"]) >= 1, "the stall seen: {s}");
    // The console names them too.
    for what in ["torn", "not a rigid transform", "cut", "stale"] {
        assert!(text(&o).contains(what), "{what}: {}", text(&o));
    }
    let live = read_map(&tmp.path().join("o/map.yaml")).unwrap();
    let (p, occ) = precision(&live, &gt);
    println!("precision {p:.3} over {occ} occupied cells");
    assert!(occ > 100 && p >= 0.9, "precision {p:.3} over {occ} cells");
}
