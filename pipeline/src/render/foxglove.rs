//! The scene for Foxglove, in the official Foxglove schemas (the `foxglove` crate: protobuf
//! encoding, each channel's schema embedded as a descriptor set), written to `plan.mcap` or
//! served live (`--view`) on the same channels.
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/map` | `foxglove.Grid` | per cell: `red`, `green`, `blue`, `alpha` (uint8; Foxglove colours the grid by them with no setup: free white, unknown grey, occupied black, inflated margin orange), `occupancy` (int8: -1 unknown, 0 free, 100 occupied) and `inflated` (uint8: 1 inside the inflation); rows from the map's lower edge |
//! | `/barriers` | `foxglove.SceneUpdate` | per barrier, its window (grey loop) and, where it has one, its zero-level curve (blue line list) |
//! | `/tree` | `foxglove.SceneUpdate` | the search tree's edges (green line list) |
//! | `/path` | `foxglove.SceneUpdate` | the path (red line strip), the start (green) and goal (red) as spheres |
//! | `/trajectory` | `foxglove.SceneUpdate` | the recorded trajectory (purple line strip) |
//! | `/points` | `foxglove.PointCloud` | the non-ground points in the height band, one per 0.1 m voxel (`x`, `y`, `z` float32; z above the floor) |
//! | `/tf` | `foxglove.FrameTransforms` | the planning frame to the robot's frame at its last recorded pose (or to `start` at the start) |
//! | `/robot/pose` | `foxglove.PoseInFrame` | live only (`deploy --view`): the robot's pose |
//! | `/deploy/command` | JSON (`digit_planner.Command`) | live only: the commanded and the filtered velocity |
//! | `/deploy/state` | `foxglove.Log` | live only: the deploy's state changes |
//!
//! A channel with nothing to show is not written, and no entity is empty. Every message carries
//! the scene's stamp: the time of the last cloud used (replay), `--stamp` or the map file's
//! modification time (plan), so `plan.mcap` opens on its recording's timeline.

use std::io::{Seek, Write};
use std::sync::{Arc, OnceLock};

use ::foxglove::messages::{
    Color, FrameTransform, FrameTransforms, Grid, LinePrimitive, Log, PackedElementField, Point3,
    PointCloud, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    Timestamp, Vector2, Vector3, line_primitive, log, packed_element_field::NumericType,
};
use ::foxglove::{Channel, Context, FoxgloveError, RawChannel, Schema};

use super::{Overlay, palette};
use crate::barrier::zero_level_segments;
use crate::grid::{Cell, OccupancyGrid};

/// What the scene shows besides the overlay.
#[derive(Debug, Clone, Copy)]
pub struct SceneInfo<'a> {
    /// The planning frame: every message's `frame_id`.
    pub frame_id: &'a str,
    /// Nanoseconds since the epoch, on every message.
    pub stamp_ns: u64,
    /// Non-ground points (x, y, height above the floor), already decimated.
    pub points: &'a [[f32; 3]],
    /// The frame `/tf` places, and its pose in the planning frame (x, y, yaw).
    pub placed: Option<(&'a str, [f64; 3])>,
}

fn stamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
        (ns % 1_000_000_000) as u32,
    ))
}

fn point(p: [f64; 2]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: 0.0,
    }
}

/// A colour of the figure's palette, opaque.
fn color(c: [u8; 3]) -> Option<Color> {
    let f = |v: u8| f64::from(v) / 255.0;
    Some(Color {
        r: f(c[0]),
        g: f(c[1]),
        b: f(c[2]),
        a: 1.0,
    })
}

/// A pose at `p` (z = 0), turned by `yaw` about z.
fn pose(p: [f64; 2], yaw: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 {
            x: p[0],
            y: p[1],
            z: 0.0,
        }),
        orientation: Some(yaw_quaternion(yaw)),
    })
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

fn line(
    kind: line_primitive::Type,
    points: &[[f64; 2]],
    thickness: f64,
    c: Option<Color>,
) -> Option<LinePrimitive> {
    (points.len() >= 2).then(|| LinePrimitive {
        r#type: kind as i32,
        pose: pose([0.0, 0.0], 0.0),
        thickness,
        scale_invariant: false,
        points: points.iter().map(|&p| point(p)).collect(),
        color: c,
        colors: vec![],
        indices: vec![],
    })
}

fn sphere(p: [f64; 2], d: f64, c: Option<Color>) -> SpherePrimitive {
    SpherePrimitive {
        pose: pose(p, 0.0),
        size: Some(Vector3 { x: d, y: d, z: d }),
        color: c,
    }
}

fn entity(
    info: &SceneInfo<'_>,
    id: String,
    lines: Vec<LinePrimitive>,
    spheres: Vec<SpherePrimitive>,
) -> Option<SceneEntity> {
    (!(lines.is_empty() && spheres.is_empty())).then(|| SceneEntity {
        timestamp: stamp(info.stamp_ns),
        frame_id: info.frame_id.to_string(),
        id,
        lines,
        spheres,
        ..Default::default()
    })
}

const fn opaque(c: [u8; 3]) -> [u8; 4] {
    [c[0], c[1], c[2], 255]
}

/// The grid's cell colours, the figure's: free, unknown, occupied, inflated margin (free or
/// unknown cells within the inflation of an obstacle).
pub const GRID_COLOURS: [[u8; 4]; 4] = [
    opaque(palette::FREE),
    opaque(palette::UNKNOWN),
    opaque(palette::OCCUPIED),
    opaque(palette::INFLATED),
];

fn grid_message(grid: &OccupancyGrid, o: &Overlay<'_>, info: &SceneInfo<'_>) -> Grid {
    const STRIDE: usize = 6;
    let mut data = Vec::with_capacity(grid.cells.len() * STRIDE);
    for (i, c) in grid.cells.iter().enumerate() {
        let inflated = o.inflated.is_some_and(|inf| inf.occupied[i]);
        let colour = match c {
            Cell::Occupied => GRID_COLOURS[2],
            _ if inflated => GRID_COLOURS[3],
            Cell::Free => GRID_COLOURS[0],
            Cell::Unknown => GRID_COLOURS[1],
        };
        data.extend_from_slice(&colour);
        data.push(match c {
            Cell::Unknown => -1i8 as u8,
            Cell::Free => 0,
            Cell::Occupied => 100,
        });
        data.push(u8::from(inflated));
    }
    let field = |name: &str, offset: u32, t: NumericType| PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    };
    Grid {
        timestamp: stamp(info.stamp_ns),
        frame_id: info.frame_id.to_string(),
        pose: pose(grid.origin, 0.0),
        column_count: grid.width as u32,
        cell_size: Some(Vector2 {
            x: grid.resolution_m,
            y: grid.resolution_m,
        }),
        row_stride: (STRIDE * grid.width) as u32,
        cell_stride: STRIDE as u32,
        fields: vec![
            field("red", 0, NumericType::Uint8),
            field("green", 1, NumericType::Uint8),
            field("blue", 2, NumericType::Uint8),
            field("alpha", 3, NumericType::Uint8),
            field("occupancy", 4, NumericType::Int8),
            field("inflated", 5, NumericType::Uint8),
        ],
        data: data.into(),
    }
}

fn barriers_message(o: &Overlay<'_>, info: &SceneInfo<'_>, step: f64) -> Option<SceneUpdate> {
    let set = o.barriers?;
    let entities: Vec<SceneEntity> = set
        .barriers
        .iter()
        .enumerate()
        .filter_map(|(k, b)| {
            let curve: Vec<[f64; 2]> = zero_level_segments(b, step).into_iter().flatten().collect();
            let (lo, hi) = (b.window.min, b.window.max);
            let window = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
            let lines = [
                line(
                    line_primitive::Type::LineList,
                    &curve,
                    0.02,
                    color(palette::ZERO_LEVEL),
                ),
                line(
                    line_primitive::Type::LineLoop,
                    &window,
                    0.005,
                    color(palette::WINDOW),
                ),
            ];
            entity(
                info,
                format!("barrier-{k}"),
                lines.into_iter().flatten().collect(),
                vec![],
            )
        })
        .collect();
    (!entities.is_empty()).then_some(SceneUpdate {
        deletions: vec![],
        entities,
    })
}

fn update(e: Option<SceneEntity>) -> Option<SceneUpdate> {
    e.map(|e| SceneUpdate {
        deletions: vec![],
        entities: vec![e],
    })
}

fn points_message(info: &SceneInfo<'_>) -> Option<PointCloud> {
    if info.points.is_empty() {
        return None;
    }
    let mut data = Vec::with_capacity(info.points.len() * 12);
    for p in info.points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    Some(PointCloud {
        timestamp: stamp(info.stamp_ns),
        frame_id: info.frame_id.to_string(),
        pose: pose([0.0, 0.0], 0.0),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: data.into(),
    })
}

/// The schema of `/deploy/command`: a JSON object per control tick.
const COMMAND_SCHEMA: &str = r#"{"title":"digit_planner.Command","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"reference":{"type":"object","description":"the path tracker's command","properties":{"v_mps":{"type":"number"},"omega_rps":{"type":"number"}}},"filtered":{"type":"object","description":"the command after the CBF safety filter, as sent","properties":{"v_mps":{"type":"number"},"omega_rps":{"type":"number"}}},"min_h":{"type":["number","null"]}}}"#;

/// The Foxglove channels of the scene (and of a deploy), on one context: a `plan.mcap` writer
/// or a live WebSocket server receives whatever is logged here. Each channel is made when it is
/// first logged, so a reader sees (and a live client is advertised) only what is sent.
#[derive(Debug)]
pub struct Scene {
    ctx: Arc<Context>,
    map: OnceLock<Channel<Grid>>,
    barriers: OnceLock<Channel<SceneUpdate>>,
    tree: OnceLock<Channel<SceneUpdate>>,
    path: OnceLock<Channel<SceneUpdate>>,
    trajectory: OnceLock<Channel<SceneUpdate>>,
    points: OnceLock<Channel<PointCloud>>,
    tf: OnceLock<Channel<FrameTransforms>>,
    pose: OnceLock<Channel<PoseInFrame>>,
    state: OnceLock<Channel<Log>>,
    command: OnceLock<Option<Arc<RawChannel>>>,
}

/// `slot`'s channel on `ctx` under `topic`, made on first use.
fn channel<'a, T: ::foxglove::Encode>(
    slot: &'a OnceLock<Channel<T>>,
    ctx: &Arc<Context>,
    topic: &str,
) -> &'a Channel<T> {
    slot.get_or_init(|| ctx.channel_builder(topic).build())
}

impl Scene {
    /// The scene on `ctx`; no channel exists until something is logged on it.
    pub fn new(ctx: &Arc<Context>) -> Self {
        Self {
            ctx: ctx.clone(),
            map: OnceLock::new(),
            barriers: OnceLock::new(),
            tree: OnceLock::new(),
            path: OnceLock::new(),
            trajectory: OnceLock::new(),
            points: OnceLock::new(),
            tf: OnceLock::new(),
            pose: OnceLock::new(),
            state: OnceLock::new(),
            command: OnceLock::new(),
        }
    }

    /// The context the channels live on (for a server or writer to attach to).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// Logs the map, barriers, tree, path, trajectory, points and frame of a run.
    pub fn log_plan(&self, grid: &OccupancyGrid, o: &Overlay<'_>, info: &SceneInfo<'_>) {
        let t = info.stamp_ns;
        channel(&self.map, &self.ctx, "/map").log_with_time(&grid_message(grid, o, info), t);
        if let Some(m) = barriers_message(o, info, grid.resolution_m / 2.0) {
            channel(&self.barriers, &self.ctx, "/barriers").log_with_time(&m, t);
        }
        let tree: Vec<[f64; 2]> = o.tree.iter().flat_map(|&(a, b)| [a, b]).collect();
        let tree = line(
            line_primitive::Type::LineList,
            &tree,
            0.01,
            color(palette::TREE),
        );
        if let Some(m) = update(entity(
            info,
            "tree".into(),
            tree.into_iter().collect(),
            vec![],
        )) {
            channel(&self.tree, &self.ctx, "/tree").log_with_time(&m, t);
        }
        let marks: Vec<SpherePrimitive> = [
            o.start.map(|p| sphere(p, 0.15, color(palette::START))),
            o.goal.map(|p| sphere(p, 0.15, color(palette::GOAL))),
        ]
        .into_iter()
        .flatten()
        .collect();
        let path = line(
            line_primitive::Type::LineStrip,
            o.path,
            0.05,
            color(palette::PATH),
        );
        if let Some(m) = update(entity(
            info,
            "path".into(),
            path.into_iter().collect(),
            marks,
        )) {
            channel(&self.path, &self.ctx, "/path").log_with_time(&m, t);
        }
        let trail = line(
            line_primitive::Type::LineStrip,
            o.trail,
            0.03,
            color(palette::TRAIL),
        );
        if let Some(m) = update(entity(
            info,
            "trajectory".into(),
            trail.into_iter().collect(),
            vec![],
        )) {
            channel(&self.trajectory, &self.ctx, "/trajectory").log_with_time(&m, t);
        }
        if let Some(m) = points_message(info) {
            channel(&self.points, &self.ctx, "/points").log_with_time(&m, t);
        }
        if let Some((child, [x, y, yaw])) = info.placed {
            let m = FrameTransforms {
                transforms: vec![FrameTransform {
                    timestamp: stamp(t),
                    parent_frame_id: info.frame_id.to_string(),
                    child_frame_id: child.to_string(),
                    translation: Some(Vector3 { x, y, z: 0.0 }),
                    rotation: Some(yaw_quaternion(yaw)),
                }],
            };
            channel(&self.tf, &self.ctx, "/tf").log_with_time(&m, t);
        }
    }

    /// Makes the live channels of a deploy (the robot's pose and the deploy's state, and with
    /// `command` the velocity commands) before anything is logged on them, so that a server
    /// started afterwards advertises them to every client at once.
    pub fn declare_deploy(&self, command: bool) {
        channel(&self.pose, &self.ctx, "/robot/pose");
        channel(&self.state, &self.ctx, "/deploy/state");
        if command {
            self.command_channel();
        }
    }

    /// Makes the channels of a live map's view (the map, its barriers at the end, the obstacle
    /// points, the robot's frame and pose) before anything is logged on them, for the same
    /// reason as [`Scene::declare_deploy`].
    pub fn declare_live(&self) {
        channel(&self.map, &self.ctx, "/map");
        channel(&self.barriers, &self.ctx, "/barriers");
        channel(&self.points, &self.ctx, "/points");
        channel(&self.tf, &self.ctx, "/tf");
        channel(&self.pose, &self.ctx, "/robot/pose");
    }

    /// Makes the channels of a live walk's view: the live map's, the deploy's with its
    /// commands, and the path, for the same reason as [`Scene::declare_deploy`].
    pub fn declare_live_walk(&self) {
        self.declare_live();
        self.declare_deploy(true);
        channel(&self.path, &self.ctx, "/path");
    }

    fn command_channel(&self) -> Option<&Arc<RawChannel>> {
        self.command
            .get_or_init(|| {
                self.ctx
                    .channel_builder("/deploy/command")
                    .message_encoding("json")
                    .schema(Schema::new(
                        "digit_planner.Command",
                        "jsonschema",
                        COMMAND_SCHEMA.as_bytes().to_vec(),
                    ))
                    .build_raw()
                    .ok()
            })
            .as_ref()
    }

    /// Logs the robot's pose (x, y, yaw in `frame_id`) at `stamp_ns`.
    pub fn log_pose(&self, frame_id: &str, stamp_ns: u64, p: [f64; 3]) {
        let m = PoseInFrame {
            timestamp: stamp(stamp_ns),
            frame_id: frame_id.to_string(),
            pose: pose([p[0], p[1]], p[2]),
        };
        channel(&self.pose, &self.ctx, "/robot/pose").log_with_time(&m, stamp_ns);
    }

    /// Logs one control tick: the reference (v, omega), the filtered command and the smallest h.
    pub fn log_command(
        &self,
        stamp_ns: u64,
        reference: [f64; 2],
        filtered: [f64; 2],
        min_h: Option<f64>,
    ) {
        let ts =
            serde_json::json!({"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000});
        let m = serde_json::json!({
            "timestamp": ts,
            "reference": {"v_mps": reference[0], "omega_rps": reference[1]},
            "filtered": {"v_mps": filtered[0], "omega_rps": filtered[1]},
            "min_h": min_h,
        });
        if let Some(c) = self.command_channel() {
            c.log_with_meta(
                m.to_string().as_bytes(),
                ::foxglove::PartialMetadata::with_log_time(stamp_ns),
            );
        }
    }

    /// Logs a change of the deploy's state (`warning` for faults).
    pub fn log_state(&self, stamp_ns: u64, text: &str, warning: bool) {
        let m = Log {
            timestamp: stamp(stamp_ns),
            level: if warning {
                log::Level::Warning
            } else {
                log::Level::Info
            } as i32,
            message: text.to_string(),
            name: "deploy".into(),
            file: String::new(),
            line: 0,
        };
        channel(&self.state, &self.ctx, "/deploy/state").log_with_time(&m, stamp_ns);
    }
}

/// Writes the scene of a run as `plan.mcap` (zstd chunks, official Foxglove schemas).
pub fn write_plan_mcap<W: Write + Seek + Send + 'static>(
    grid: &OccupancyGrid,
    o: &Overlay<'_>,
    info: &SceneInfo<'_>,
    out: W,
) -> Result<W, FoxgloveError> {
    let ctx = Context::new();
    let opts = ::foxglove::McapWriteOptions::new()
        .library(concat!("digit-planner ", env!("CARGO_PKG_VERSION")))
        .compression(Some(::foxglove::McapCompression::Zstd));
    let writer = ctx.mcap_writer_with_options(opts).create(out)?;
    Scene::new(&ctx).log_plan(grid, o, info);
    writer.close()
}
