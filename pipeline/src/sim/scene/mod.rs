//! The scene file: a room, its obstacles, the robot's walk, its sensors and the recording plan.
//!
//! Every obstacle becomes one or more [`Solid`]s: vertical prisms over a simple polygon
//! footprint, between a bottom and a top height. Boxes, cylinders (a circumscribed 24-gon),
//! extruded polygons, tables (a top on four legs) and chairs (seat, four legs, backrest) all
//! reduce to prisms, so the ray caster and the ground truth see exactly the same shapes.

use serde::Deserialize;

use crate::geom::{self, P2};

mod people;
mod validate;

pub use people::{Person, Place, STOP_AHEAD_M, Speed, Walker};

/// Why a scene file was refused; names the TOML key (and line, for syntax errors).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{0}")]
    Toml(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("scene key `{key}`: {msg}")]
    Invalid { key: String, msg: String },
}

fn invalid(key: impl Into<String>, msg: impl Into<String>) -> SceneError {
    SceneError::Invalid {
        key: key.into(),
        msg: msg.into(),
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    /// Seeds the sensor noise.
    pub seed: u64,
    pub room: Room,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Obstacles that come, go or move while the mock robot walks (the mock's sensors see
    /// them; recordings of the scene do not).
    #[serde(default)]
    pub dynamic: Vec<Dynamic>,
    /// People who come, walk their paths and go (the mock's sensors and its avoidance see
    /// them; recordings of the scene do not).
    #[serde(default)]
    pub people: Vec<Person>,
    pub trajectory: Trajectory,
    pub sensors: Vec<Sensor>,
    #[serde(default)]
    pub noise: Noise,
    pub planning: Planning,
    #[serde(default)]
    pub recording: Recording,
}

/// The room's interior `[min, max]` (metres, `map` frame); walls stand outside it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Room {
    pub min: P2,
    pub max: P2,
    #[serde(default = "default_wall_height")]
    pub wall_height_m: f64,
    #[serde(default = "default_wall_thickness")]
    pub wall_thickness_m: f64,
    /// Leave the walls out (an open field).
    #[serde(default)]
    pub no_walls: bool,
}

fn default_wall_height() -> f64 {
    2.5
}
fn default_wall_thickness() -> f64 {
    0.15
}

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    Box {
        center: P2,
        size: P2,
        #[serde(default)]
        yaw: f64,
        /// Bottom and top heights, metres above the floor.
        z: P2,
    },
    Cylinder {
        center: P2,
        radius: f64,
        z: P2,
    },
    Polygon {
        points: Vec<P2>,
        z: P2,
    },
    Table {
        center: P2,
        size: P2,
        #[serde(default)]
        yaw: f64,
        #[serde(default = "default_table_height")]
        height: f64,
        #[serde(default = "default_top_thickness")]
        top_thickness: f64,
        #[serde(default = "default_leg_width")]
        leg_width: f64,
    },
    Chair {
        center: P2,
        #[serde(default)]
        yaw: f64,
        #[serde(default = "default_seat")]
        seat: P2,
        #[serde(default = "default_seat_height")]
        seat_height: f64,
        #[serde(default = "default_back_height")]
        back_height: f64,
        #[serde(default = "default_chair_leg")]
        leg_width: f64,
    },
}

/// A box that appears at a time or when the robot comes within a distance of it, may vanish
/// after a time, and moves at a constant velocity from when it appears (a person crossing).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dynamic {
    /// Where it appears (its centre), metres in the scene's frame.
    pub center: P2,
    pub size: P2,
    /// Bottom and top heights above the floor.
    #[serde(default = "default_dynamic_z")]
    pub z: P2,
    /// Appears this many seconds after the mock starts...
    #[serde(default)]
    pub appear_at_s: Option<f64>,
    /// ...or once the robot's base is within this distance of its centre.
    #[serde(default)]
    pub appear_within_m: Option<f64>,
    /// Gone this long after it appeared.
    #[serde(default)]
    pub vanish_after_s: Option<f64>,
    /// Its velocity from when it appears (m/s).
    #[serde(default)]
    pub velocity: P2,
    /// Seen only by Digit's own obstacle avoidance (the mock's), never rendered by its
    /// sensors: a test's way of putting something in front of the robot that only the
    /// robot's own layer sees (a person our map missed). With `appear_at_s = 0` and no
    /// velocity it stands still all along.
    #[serde(default)]
    pub unseen: bool,
}

fn default_dynamic_z() -> P2 {
    [0.0, 1.0]
}

impl Dynamic {
    /// Its centre `dt` seconds after it appeared, or `None` once it vanished.
    pub fn center_after(&self, dt: f64) -> Option<P2> {
        if self.vanish_after_s.is_some_and(|v| dt >= v) || dt < 0.0 {
            return None;
        }
        Some([
            self.center[0] + self.velocity[0] * dt,
            self.center[1] + self.velocity[1] * dt,
        ])
    }
}

fn default_table_height() -> f64 {
    0.75
}
fn default_top_thickness() -> f64 {
    0.04
}
fn default_leg_width() -> f64 {
    0.05
}
fn default_seat() -> P2 {
    [0.45, 0.45]
}
fn default_seat_height() -> f64 {
    0.45
}
fn default_back_height() -> f64 {
    0.9
}
fn default_chair_leg() -> f64 {
    0.03
}

/// Timed poses of `base_link` in `map`: `[t_s, x, y, yaw]`, linearly interpolated.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    pub poses: Vec<[f64; 4]>,
    /// Height of `base_link` (Digit's pelvis) above the floor.
    #[serde(default = "default_base_height")]
    pub base_height_m: f64,
    /// Amplitude of the gait's roll and pitch sway of `base_link`.
    #[serde(default = "default_sway")]
    pub sway_rad: f64,
    /// Step frequency of that sway.
    #[serde(default = "default_step_hz")]
    pub step_hz: f64,
}

fn default_base_height() -> f64 {
    0.95
}
fn default_sway() -> f64 {
    0.015
}
fn default_step_hz() -> f64 {
    1.6
}

/// A sensor on the robot; `xyz` and `rpy` place its body frame (x forward, z up) in `base_link`.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Sensor {
    /// A Velodyne VLP-16, published as the ROS 2 velodyne driver does.
    Vlp16 {
        topic: String,
        frame_id: String,
        xyz: [f64; 3],
        rpy: [f64; 3],
        #[serde(default = "default_vlp_min")]
        min_range_m: f64,
        #[serde(default = "default_vlp_max")]
        max_range_m: f64,
        #[serde(default = "default_azimuth_step")]
        azimuth_step_deg: f64,
    },
    /// A RealSense D430-like depth camera after the decimation filter; published in its optical
    /// frame `<frame_id>_optical` (z forward, x right, y down).
    Depth {
        topic: String,
        frame_id: String,
        xyz: [f64; 3],
        rpy: [f64; 3],
        #[serde(default = "default_depth_width")]
        width: u32,
        #[serde(default = "default_depth_height")]
        height: u32,
        #[serde(default = "default_hfov")]
        hfov_deg: f64,
        #[serde(default = "default_vfov")]
        vfov_deg: f64,
        #[serde(default = "default_depth_min")]
        min_range_m: f64,
        #[serde(default = "default_depth_max")]
        max_range_m: f64,
    },
}

fn default_vlp_min() -> f64 {
    0.9
}
fn default_vlp_max() -> f64 {
    100.0
}
fn default_azimuth_step() -> f64 {
    0.2
}
fn default_depth_width() -> u32 {
    212
}
fn default_depth_height() -> u32 {
    120
}
fn default_hfov() -> f64 {
    87.0
}
fn default_vfov() -> f64 {
    58.0
}
fn default_depth_min() -> f64 {
    0.2
}
fn default_depth_max() -> f64 {
    6.0
}

impl Sensor {
    pub fn topic(&self) -> &str {
        match self {
            Sensor::Vlp16 { topic, .. } | Sensor::Depth { topic, .. } => topic,
        }
    }
    pub fn frame_id(&self) -> &str {
        match self {
            Sensor::Vlp16 { frame_id, .. } | Sensor::Depth { frame_id, .. } => frame_id,
        }
    }
    pub fn mount(&self) -> ([f64; 3], [f64; 3]) {
        match self {
            Sensor::Vlp16 { xyz, rpy, .. } | Sensor::Depth { xyz, rpy, .. } => (*xyz, *rpy),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// LiDAR range noise, standard deviation.
    pub lidar_range_sigma_m: f64,
    /// Depth noise: sigma = k * depth^2.
    pub depth_sigma_per_m2: f64,
    /// Probability that a LiDAR return is lost.
    pub lidar_dropout: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            lidar_range_sigma_m: 0.02,
            depth_sigma_per_m2: 0.004,
            lidar_dropout: 0.01,
        }
    }
}

/// The default start and goal: `[x, y]` or `[x, y, theta]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Planning {
    pub start: Vec<f64>,
    pub goal: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recording {
    pub lidar_sweeps: usize,
    pub depth_frames: usize,
    pub tf_rate_hz: f64,
    /// Time stamp of the trajectory's t = 0, seconds since the epoch.
    pub start_stamp_s: u64,
    /// Ground-truth map resolution.
    pub gt_resolution_m: f64,
    /// The root of the TF tree the recording publishes.
    pub tf_root: TfRoot,
    /// How fast odometry drifts from the truth with `tf_root = "map_odom"`: `[x m/s, y m/s,
    /// yaw rad/s]`, in `map`.
    pub odom_drift: [f64; 3],
}

/// The TF tree a recording publishes above `base_link`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TfRoot {
    /// `map -> base_link`: a localised robot.
    #[default]
    Map,
    /// `odom -> base_link`: odometry only, no localiser (taken as exact here).
    Odom,
    /// `map -> odom -> base_link`: odometry that drifts by `odom_drift`, and a localiser whose
    /// `map -> odom` corrects it, so `map -> base_link` is the truth.
    MapOdom,
}

impl Default for Recording {
    fn default() -> Self {
        Recording {
            lidar_sweeps: 5,
            depth_frames: 3,
            tf_rate_hz: 50.0,
            start_stamp_s: 1_700_000_000,
            gt_resolution_m: 0.05,
            tf_root: TfRoot::Map,
            odom_drift: [0.01, -0.005, 0.002],
        }
    }
}

/// A vertical prism: a simple counter-clockwise footprint between two heights.
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    pub footprint: Vec<P2>,
    pub z: P2,
}

/// A scene that adds to another: `extends = "OTHER.toml"` (relative to this file) and more
/// `[[obstacles]]`, `[[dynamic]]` and `[[people]]`, nothing else.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extension {
    extends: std::path::PathBuf,
    #[serde(default)]
    obstacles: Vec<Obstacle>,
    #[serde(default)]
    dynamic: Vec<Dynamic>,
    #[serde(default)]
    people: Vec<Person>,
}

impl Scene {
    /// Reads, parses and validates the scene at `path`. A file with an `extends` key is the
    /// scene it names (relative to the file; one that extends none) with the file's
    /// `[[obstacles]]`, `[[dynamic]]` and `[[people]]` added, so that a scene with people in it is the
    /// room's file and the people, not a copy of the room.
    pub fn read(path: &std::path::Path) -> Result<Self, SceneError> {
        let text = |p: &std::path::Path| {
            std::fs::read_to_string(p).map_err(|source| SceneError::Io {
                path: p.to_path_buf(),
                source,
            })
        };
        let this = text(path)?;
        let is_extension = toml::from_str::<toml::Table>(&this)
            .map_err(|e| SceneError::Toml(e.to_string()))?
            .contains_key("extends");
        if !is_extension {
            return Self::from_toml(&this);
        }
        let ext: Extension = toml::from_str(&this).map_err(|e| SceneError::Toml(e.to_string()))?;
        let base_path = path
            .parent()
            .unwrap_or(std::path::Path::new(""))
            .join(&ext.extends);
        let mut scene: Scene = toml::from_str(&text(&base_path)?)
            .map_err(|e| SceneError::Toml(format!("{} (extended): {e}", base_path.display())))?;
        scene.obstacles.extend(ext.obstacles);
        scene.dynamic.extend(ext.dynamic);
        scene.people.extend(ext.people);
        scene.validate()?;
        Ok(scene)
    }

    /// Parses and validates a scene.
    pub fn from_toml(text: &str) -> Result<Self, SceneError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SceneError::Toml(e.to_string()))?;
        scene.validate()?;
        Ok(scene)
    }

    /// The walls: four prisms around the room's interior.
    pub fn walls(&self) -> Vec<Solid> {
        let r = &self.room;
        if r.no_walls {
            return Vec::new();
        }
        let t = r.wall_thickness_m;
        let z = [0.0, r.wall_height_m];
        let (x0, y0, x1, y1) = (r.min[0], r.min[1], r.max[0], r.max[1]);
        let bx = |a: P2, b: P2| Solid {
            footprint: vec![a, [b[0], a[1]], b, [a[0], b[1]]],
            z,
        };
        vec![
            bx([x0 - t, y0 - t], [x1 + t, y0]),
            bx([x0 - t, y1], [x1 + t, y1 + t]),
            bx([x0 - t, y0], [x0, y1]),
            bx([x1, y0], [x1 + t, y1]),
        ]
    }

    /// Every solid in the scene, walls included.
    pub fn solids(&self) -> Vec<Solid> {
        let mut out = self.walls();
        for o in &self.obstacles {
            out.extend(o.solids());
        }
        out
    }
}

impl Obstacle {
    /// The prisms that make up this obstacle.
    pub fn solids(&self) -> Vec<Solid> {
        match self {
            Obstacle::Box {
                center,
                size,
                yaw,
                z,
            } => vec![Solid {
                footprint: geom::rect(*center, *size, *yaw),
                z: *z,
            }],
            Obstacle::Cylinder { center, radius, z } => {
                vec![Solid {
                    footprint: geom::circle(*center, *radius, 24),
                    z: *z,
                }]
            }
            Obstacle::Polygon { points, z } => vec![Solid {
                footprint: geom::ccw(points.clone()),
                z: *z,
            }],
            Obstacle::Table {
                center,
                size,
                yaw,
                height,
                top_thickness,
                leg_width,
            } => {
                let mut v = vec![Solid {
                    footprint: geom::rect(*center, *size, *yaw),
                    z: [height - top_thickness, *height],
                }];
                v.extend(legs(
                    *center,
                    *size,
                    *yaw,
                    *leg_width,
                    height - top_thickness,
                ));
                v
            }
            Obstacle::Chair {
                center,
                yaw,
                seat,
                seat_height,
                back_height,
                leg_width,
            } => {
                let seat_t = 0.04;
                let mut v = vec![Solid {
                    footprint: geom::rect(*center, *seat, *yaw),
                    z: [seat_height - seat_t, *seat_height],
                }];
                v.extend(legs(*center, *seat, *yaw, *leg_width, seat_height - seat_t));
                // The backrest: a thin slab along the chair's back edge (its -x side).
                let back_t = 0.04;
                let (s, c) = yaw.sin_cos();
                let off = -(seat[0] - back_t) / 2.0;
                let bc = [center[0] + c * off, center[1] + s * off];
                v.push(Solid {
                    footprint: geom::rect(bc, [back_t, seat[1]], *yaw),
                    z: [*seat_height, *back_height],
                });
                v
            }
        }
    }
}

/// Four square legs at the corners of a rotated rectangle, from the floor to `top`.
fn legs(center: P2, size: P2, yaw: f64, w: f64, top: f64) -> Vec<Solid> {
    let (s, c) = yaw.sin_cos();
    let (hx, hy) = ((size[0] - w) / 2.0, (size[1] - w) / 2.0);
    [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]
        .iter()
        .map(|p| {
            let lc = [
                center[0] + c * p[0] - s * p[1],
                center[1] + s * p[0] + c * p[1],
            ];
            Solid {
                footprint: geom::rect(lc, [w, w], yaw),
                z: [0.0, top],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bundled scene with a person is lab_room and the person; an extension holds only
    /// `extends` and more obstacles (anything else refused by name), and a base that is not
    /// there is named.
    #[test]
    fn a_scene_extends_another_with_obstacles_only() {
        let scenes = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/scenes");
        let base = Scene::read(&scenes.join("lab_room.toml")).unwrap();
        let people = Scene::read(&scenes.join("lab_room_people.toml")).unwrap();
        assert_eq!(people.name, base.name);
        assert_eq!(people.obstacles.len(), base.obstacles.len());
        assert_eq!(people.dynamic.len(), base.dynamic.len() + 1);
        assert_eq!(people.planning.goal, base.planning.goal);
        let tmp = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let p = tmp.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let base_path = scenes.join("lab_room.toml");
        let e = Scene::read(&write(
            "room.toml",
            &format!(
                "extends = {:?}\n[room]\nmin = [0.0, 0.0]\nmax = [1.0, 1.0]\n",
                base_path
            ),
        ))
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `room`"), "{e}");
        let e = Scene::read(&write("gone.toml", "extends = \"nowhere.toml\"\n")).unwrap_err();
        assert!(
            matches!(&e, SceneError::Io { path, .. } if path.ends_with("nowhere.toml")),
            "{e}"
        );
    }
}
