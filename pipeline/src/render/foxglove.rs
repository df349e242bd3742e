//! `plan.mcap`: the figure's content for Foxglove, as Foxglove schemas in JSON encoding.
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/map` | `foxglove.Grid` | field `occupancy` (int8: -1 unknown, 0 free, 100 occupied) and `inflated` (uint8: 1 inside the inflation) per cell, rows from the map's lower edge |
//! | `/barriers` | `foxglove.SceneUpdate` | per barrier, its zero-level curve (blue line list) and its window (grey loop) |
//! | `/tree` | `foxglove.SceneUpdate` | the search tree's edges (green line list) |
//! | `/path` | `foxglove.SceneUpdate` | the path (red line strip), the start (green) and goal (red) as spheres |
//!
//! Every message is logged at time 0: the file is one static scene.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use base64::Engine;
use serde_json::{Value, json};

use super::Overlay;
use crate::barrier::Barrier;
use crate::grid::{Cell, OccupancyGrid};

/// Minimal JSON Schemas naming the Foxglove types (Foxglove picks its panels by the name).
fn schema(name: &str, description: &str) -> String {
    json!({"title": name, "description": description, "type": "object"}).to_string()
}

fn point(p: [f64; 2]) -> Value {
    json!({"x": p[0], "y": p[1], "z": 0.0})
}

fn color(r: f64, g: f64, b: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": 1.0})
}

/// A `foxglove.Pose` at `p` (z = 0), not rotated.
fn pose(p: [f64; 2]) -> Value {
    json!({"position": point(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

/// A `foxglove.LinePrimitive`: `kind` 0 strip, 1 loop, 2 list.
fn line(kind: u8, points: &[[f64; 2]], thickness: f64, c: Value) -> Value {
    json!({"type": kind, "pose": pose([0.0, 0.0]), "thickness": thickness, "scale_invariant": false,
           "points": points.iter().map(|&p| point(p)).collect::<Vec<_>>(),
           "color": c, "colors": [], "indices": []})
}

fn sphere(p: [f64; 2], d: f64, c: Value) -> Value {
    json!({"pose": pose(p),
           "size": {"x": d, "y": d, "z": d}, "color": c})
}

fn entity(frame: &str, id: &str, lines: Vec<Value>, spheres: Vec<Value>) -> Value {
    json!({"timestamp": {"sec": 0, "nsec": 0}, "frame_id": frame, "id": id,
           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
           "arrows": [], "cubes": [], "spheres": spheres, "cylinders": [], "lines": lines,
           "triangles": [], "texts": [], "models": []})
}

fn scene(entities: Vec<Value>) -> Value {
    json!({"deletions": [], "entities": entities})
}

/// The zero-level curve of `b` inside its window, as segments (marching squares on a lattice
/// of `step` metres; a saddle is resolved by the value at the square's centre).
pub fn zero_level_segments(b: &Barrier, step: f64) -> Vec<[[f64; 2]; 2]> {
    let (lo, hi) = (b.window.min, b.window.max);
    if !(step > 0.0 && hi[0] > lo[0] && hi[1] > lo[1]) {
        return Vec::new();
    }
    let nx = (((hi[0] - lo[0]) / step).ceil() as usize).clamp(1, 4096);
    let ny = (((hi[1] - lo[1]) / step).ceil() as usize).clamp(1, 4096);
    let at = |i: usize, j: usize| {
        [
            lo[0] + (hi[0] - lo[0]) * i as f64 / nx as f64,
            lo[1] + (hi[1] - lo[1]) * j as f64 / ny as f64,
        ]
    };
    let v: Vec<f64> = (0..=ny)
        .flat_map(|j| (0..=nx).map(move |i| (i, j)))
        .map(|(i, j)| b.h(at(i, j)))
        .collect();
    let val = |i: usize, j: usize| v[j * (nx + 1) + i];
    // Where the sign changes along the edge from corner a to corner b.
    let cross = |pa: [f64; 2], ha: f64, pb: [f64; 2], hb: f64| {
        let t = if ha == hb { 0.5 } else { ha / (ha - hb) };
        [pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1])]
    };
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            // Corners counter-clockwise from the lower left.
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let p = c.map(|(a, b)| at(a, b));
            let h = c.map(|(a, b)| val(a, b));
            let mut hits = Vec::with_capacity(4);
            for e in 0..4 {
                let f = (e + 1) % 4;
                if (h[e] >= 0.0) != (h[f] >= 0.0) {
                    hits.push(cross(p[e], h[e], p[f], h[f]));
                }
            }
            match hits.len() {
                2 => out.push([hits[0], hits[1]]),
                4 => {
                    // A saddle: pair the crossings around the corners that share the centre's sign.
                    let mid = [(p[0][0] + p[2][0]) / 2.0, (p[0][1] + p[2][1]) / 2.0];
                    if (b.h(mid) >= 0.0) == (h[0] >= 0.0) {
                        out.push([hits[0], hits[1]]);
                        out.push([hits[2], hits[3]]);
                    } else {
                        out.push([hits[3], hits[0]]);
                        out.push([hits[1], hits[2]]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// Writes the grid and the overlay's barriers, tree, path, start and goal as `plan.mcap`.
pub fn write_plan_mcap<W: Write + Seek>(
    grid: &OccupancyGrid,
    o: &Overlay<'_>,
    frame_id: &str,
    out: W,
) -> Result<W, mcap::McapError> {
    let opts = mcap::WriteOptions::new()
        .library(concat!("digit-planner ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0);
    let mut w = mcap::Writer::with_options(out, opts)?;
    let grid_schema = w.add_schema(
        "foxglove.Grid",
        "jsonschema",
        schema("foxglove.Grid", "A 2D grid of data").as_bytes(),
    )?;
    let scene_schema = w.add_schema(
        "foxglove.SceneUpdate",
        "jsonschema",
        schema(
            "foxglove.SceneUpdate",
            "An update to the entities displayed in a 3D scene",
        )
        .as_bytes(),
    )?;
    let none = BTreeMap::new();
    let map_ch = w.add_channel(grid_schema, "/map", "json", &none)?;
    let barriers_ch = w.add_channel(scene_schema, "/barriers", "json", &none)?;
    let tree_ch = w.add_channel(scene_schema, "/tree", "json", &none)?;
    let path_ch = w.add_channel(scene_schema, "/path", "json", &none)?;

    let mut data = Vec::with_capacity(grid.cells.len() * 2);
    for (i, c) in grid.cells.iter().enumerate() {
        data.push(match c {
            Cell::Unknown => -1i8 as u8,
            Cell::Free => 0,
            Cell::Occupied => 100,
        });
        data.push(u8::from(o.inflated.is_some_and(|inf| inf.occupied[i])));
    }
    let map = json!({
        "timestamp": {"sec": 0, "nsec": 0}, "frame_id": frame_id,
        "pose": pose(grid.origin),
        "column_count": grid.width,
        "cell_size": {"x": grid.resolution_m, "y": grid.resolution_m},
        "row_stride": 2 * grid.width, "cell_stride": 2,
        "fields": [{"name": "occupancy", "offset": 0, "type": 2}, {"name": "inflated", "offset": 1, "type": 1}],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    });

    let step = grid.resolution_m / 2.0;
    let barriers: Vec<Value> = o
        .barriers
        .map(|set| {
            set.barriers
                .iter()
                .enumerate()
                .map(|(k, b)| {
                    let curve: Vec<[f64; 2]> =
                        zero_level_segments(b, step).into_iter().flatten().collect();
                    let (lo, hi) = (b.window.min, b.window.max);
                    let window = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
                    entity(
                        frame_id,
                        &format!("barrier-{k}"),
                        vec![
                            line(2, &curve, 0.02, color(0.12, 0.24, 0.86)),
                            line(1, &window, 0.005, color(0.6, 0.6, 0.6)),
                        ],
                        Vec::new(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let tree: Vec<[f64; 2]> = o.tree.iter().flat_map(|&(a, b)| [a, b]).collect();
    let tree = vec![entity(
        frame_id,
        "tree",
        vec![line(2, &tree, 0.01, color(0.47, 0.75, 0.47))],
        Vec::new(),
    )];
    let mut marks = Vec::new();
    if let Some(p) = o.start {
        marks.push(sphere(p, 0.15, color(0.12, 0.63, 0.12)));
    }
    if let Some(p) = o.goal {
        marks.push(sphere(p, 0.15, color(0.78, 0.12, 0.12)));
    }
    let path = vec![entity(
        frame_id,
        "path",
        vec![line(0, o.path, 0.05, color(0.86, 0.12, 0.12))],
        marks,
    )];

    for (seq, (ch, msg)) in [
        (map_ch, map),
        (barriers_ch, scene(barriers)),
        (tree_ch, scene(tree)),
        (path_ch, scene(path)),
    ]
    .into_iter()
    .enumerate()
    {
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: seq as u32,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, msg.to_string().as_bytes())?;
    }
    w.finish()?;
    Ok(w.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::Window;

    /// The zero-level curve of a disc barrier lies on its circle.
    #[test]
    fn zero_level_of_a_disc_is_its_circle() {
        // h = u^2 + w^2 - 0.25 on the window [-1, 1]^2 (centre 0, scale 1): a circle of radius 0.5.
        let b = Barrier {
            window: Window {
                min: [-1.0, -1.0],
                max: [1.0, 1.0],
            },
            center: [0.0, 0.0],
            scale: [1.0, 1.0],
            monomials: vec![[0, 0], [2, 0], [0, 2]],
            coefficients: vec![-0.25, 1.0, 1.0],
        };
        let segs = zero_level_segments(&b, 0.05);
        assert!(segs.len() > 40, "{} segments", segs.len());
        for s in &segs {
            for p in s {
                let r = p[0].hypot(p[1]);
                assert!((r - 0.5).abs() < 0.01, "point at radius {r}");
            }
        }
        // The segments add up to the circle's length.
        let total: f64 = segs
            .iter()
            .map(|s| (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]))
            .sum();
        assert!(
            (total - std::f64::consts::PI).abs() < 0.02,
            "length {total}"
        );
    }
}
