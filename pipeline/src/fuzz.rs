//! The entry points of the fuzz targets (`pipeline/fuzz/`, run with `cargo fuzz`), one per input
//! kind. The regression test (`tests/stages/fuzz_regressions.rs`) runs every input the fuzzer
//! kept (`fuzz/regressions/TARGET/`) through the same function in CI.
//!
//! Each takes arbitrary bytes, feeds them to the decoder as a user's file would, and then
//! checks what an accepted input promises: a decoded cloud's points can all be walked, a
//! transform is a rigid motion, a config writes back to the same config, a map's cells match
//! its size. A broken promise panics, which the fuzzer reports as a crash, as it does an abort
//! or an allocation beyond its limit.

use std::path::Path;

use crate::ingest::decode::{self, Kind};
use crate::msg::{PointCloud2, TfMessage};

/// A fuzz target: bytes in, a panic on a broken promise.
pub type Target = fn(&[u8]);

/// The input kinds with a fuzz target, by target name.
pub const TARGETS: &[(&str, Target)] = &[
    ("pointcloud2", pointcloud2),
    ("tf_message", tf_message),
    ("foxglove_json", foxglove_json),
    ("mcap_replay", mcap_replay),
    ("map_server", map_server),
    ("scene_toml", scene_toml),
    ("config_toml", config_toml),
];

/// Walks every point of an accepted cloud: as many as it claims, none beyond its data.
fn walk(cloud: &PointCloud2) {
    let mut n = 0usize;
    if cloud.for_each_point(["x", "y", "z"], |_| n += 1).is_ok() {
        assert_eq!(
            n,
            cloud.len(),
            "a decoded cloud yields the points it claims"
        );
    }
}

/// `sensor_msgs/PointCloud2`: the first byte picks the encoding (even: ROS 2 CDR, XCDR1 or
/// XCDR2 by its header; odd: ROS 1), the rest is the message. An accepted CDR cloud must
/// encode back to a message that decodes to itself.
pub fn pointcloud2(data: &[u8]) {
    let Some((&pick, msg)) = data.split_first() else {
        return;
    };
    let decoded = if pick % 2 == 0 {
        PointCloud2::from_cdr(msg)
    } else {
        PointCloud2::from_ros1(msg)
    };
    if let Ok(cloud) = decoded {
        walk(&cloud);
        let again = PointCloud2::from_cdr(&cloud.to_cdr()).expect("our own encoding decodes");
        assert_eq!(again, cloud, "CDR round trip");
    }
}

/// `tf2_msgs/TFMessage`, CDR or ROS 1 as in [`pointcloud2`]: an accepted transform is either
/// refused as a motion (a zero or non-finite quaternion) or is a finite rigid motion.
pub fn tf_message(data: &[u8]) {
    let Some((&pick, msg)) = data.split_first() else {
        return;
    };
    let decoded = if pick % 2 == 0 {
        TfMessage::from_cdr(msg)
    } else {
        TfMessage::from_ros1(msg)
    };
    if let Ok(m) = decoded {
        rigid_all(&m);
    }
}

fn rigid_all(m: &TfMessage) {
    for t in &m.transforms {
        rigid(crate::ingest::tf::isometry(&t.transform));
    }
}

fn rigid(iso: Option<nalgebra::Isometry3<f64>>) {
    if let Some(iso) = iso {
        let q = iso.rotation.quaternion();
        assert!(
            iso.translation.vector.iter().all(|v| v.is_finite()),
            "finite translation"
        );
        assert!((q.norm() - 1.0).abs() < 1e-9, "unit rotation, got {q:?}");
    }
}

/// `foxglove.PointCloud` and `foxglove.FrameTransform(s)` in JSON, as Foxglove writes them.
pub fn foxglove_json(data: &[u8]) {
    if let Ok(d) = decode::cloud(Kind::CloudFoxgloveJson, data) {
        walk(&d.cloud);
        rigid(d.frame_from_cloud);
    }
    if let Ok(m) = decode::tf(Kind::TfFoxgloveJson, data) {
        rigid_all(&m);
    }
}

/// A whole recording through stage one, as `replay` reads it: an accepted one gives a grid
/// whose cells match its size.
pub fn mcap_replay(data: &[u8]) {
    let cfg = crate::Config::default();
    match crate::perception::perceive(data, "fuzz.mcap", &cfg) {
        Ok(p) => {
            let g = &p.grid;
            assert_eq!(g.cells.len(), g.width * g.height, "grid size");
            assert!(g.origin.iter().all(|v| v.is_finite()), "finite origin");
        }
        Err(e) => assert!(e.to_string().contains("fuzz.mcap"), "names the input: {e}"),
    }
}

/// A map_server map: the YAML text, a zero byte, then the image's bytes (whatever the YAML
/// calls it).
pub fn map_server(data: &[u8]) {
    let (yaml, image) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let Ok(text) = std::str::from_utf8(yaml) else {
        return;
    };
    match crate::grid::parse_map(text, Path::new("fuzz/map.yaml"), |_| Ok(image.to_vec())) {
        Ok(g) => {
            assert_eq!(g.cells.len(), g.width * g.height, "grid size");
            assert!(g.resolution_m > 0.0 && g.resolution_m.is_finite());
        }
        // An image error names the image as the YAML names it (it may be an absolute path);
        // any other names the YAML.
        Err(crate::grid::MapError::Pgm { path, msg }) => {
            assert!(
                !path.as_os_str().is_empty() && !msg.to_string().is_empty(),
                "names the image"
            )
        }
        Err(e) => assert!(
            e.to_string().contains("fuzz/map.yaml"),
            "names the file: {e}"
        ),
    }
}

/// A simulator scene: an accepted one has finite, closed solids.
pub fn scene_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scene) = crate::sim::Scene::from_toml(text) {
        for s in scene.solids() {
            assert!(s.footprint.len() >= 3, "a solid has an area");
            assert!(
                s.footprint.iter().flatten().all(|v| v.is_finite()),
                "finite footprint"
            );
        }
    }
}

/// A config file: an accepted one prints as TOML that reads back to the same config.
pub fn config_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cfg) = crate::Config::from_toml(text) {
        let printed = cfg.to_commented_toml();
        let back = crate::Config::from_toml(&printed)
            .unwrap_or_else(|e| panic!("a printed config reads back: {e}\n{printed}"));
        assert_eq!(back.to_commented_toml(), printed, "config round trip");
    }
}
