//! The live map is `replay`'s stage one fed frame by frame: the bundled recordings' clouds,
//! given as a robot's frames (points in the sensor's frame, the sensor's pose in `world`), make
//! the map `replay` makes of the same recording.

#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Translation3};
use pipeline::grid::Cell;
use pipeline::live::{LiveFrame, LiveMap};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn frames_of_a_recording_make_replays_map() {
    for name in ["lab_room", "paper_single"] {
        let path = root().join(format!("recordings/{name}.mcap"));
        let cfg = pipeline::Config::default();
        let bytes = std::fs::read(&path).unwrap();
        let replay =
            pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg).unwrap();
        let mut live = LiveMap::new(&cfg);
        let mut frames = 0;
        let summary =
            pipeline::ingest::ingest(std::io::Cursor::new(&bytes), name, &cfg.ingest, |cloud| {
                // The cloud as its sensor gave it: relative to the sensor's origin (the
                // recording carries no sensor rotation apart from the points).
                let o = cloud.origin;
                let pts: Vec<[f32; 3]> = cloud
                    .points
                    .iter()
                    .map(|p| {
                        [
                            (p[0] - o[0]) as f32,
                            (p[1] - o[1]) as f32,
                            (p[2] - o[2]) as f32,
                        ]
                    })
                    .collect();
                let f = LiveFrame {
                    stream: &cloud.topic,
                    kind: cloud.kind,
                    stamp_ns: cloud.stamp_ns,
                    points: &pts,
                    world_from_base: Isometry3::from_parts(
                        Translation3::new(o[0], o[1], o[2]),
                        Default::default(),
                    ),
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
        // boundary: a handful of cells, never more.
        assert!(
            differ * 1000 <= a.width * a.height,
            "{name}: {differ} of {} cells differ",
            a.width * a.height
        );
        assert_eq!(live.stats.frames, frames);
        assert_eq!(live.stats.ground_errors, 0);
    }
}
