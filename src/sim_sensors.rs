//! The mock robot's eyes: a simulator scene's sensors as Digit's perception streams
//! (`mock-robot --scene SCENE.toml`), rendered from the robot's true pose. The VLP-16 is
//! `XYZIRT` at 10 Hz, each point in the sensor's frame at its own time (a turning robot
//! smears its sweep as a real one does; the time channel is seconds relative to the frame's
//! stamp, the sweep's end); the depth cameras are `XYZ` in their optical frames with
//! invalid pixels at (0, 0, 0), as the RealSense SDK marks them.

use std::sync::Mutex;

use digit_bridge::mock::{Sensors, StreamSpec};
use digit_bridge::perception::Format;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use pipeline::sim::{Scene, Sensor, World, body_from_optical, render_moving};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

/// Depth frames per second.
pub const DEPTH_RATE_HZ: f64 = 15.0;

/// The world as the dynamic obstacles and people at these centres make it.
type MovedWorld = (Vec<[f64; 2]>, std::sync::Arc<World>);

/// The robot's radius (m) people stop for (the planner's default `robot_radius_m`).
const ROBOT_RADIUS_M: f64 = 0.25;

/// A dynamic obstacle or a person where it is now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Present {
    pub center: [f64; 2],
    pub shape: Shape,
    /// Bottom and top heights above the floor.
    pub z: [f64; 2],
    /// Seen by the robot's own avoidance only (`Dynamic::unseen`).
    pub unseen: bool,
}

/// A footprint: an axis-aligned box's size, or a person's radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Box([f64; 2]),
    Disc(f64),
}

impl Present {
    /// The distance from `xy` to its footprint (0 inside).
    pub fn distance(&self, xy: [f64; 2]) -> f64 {
        let (dx, dy) = (xy[0] - self.center[0], xy[1] - self.center[1]);
        match self.shape {
            Shape::Box(size) => {
                let ex = (dx.abs() - size[0] / 2.0).max(0.0);
                let ey = (dy.abs() - size[1] / 2.0).max(0.0);
                ex.hypot(ey)
            }
            Shape::Disc(r) => (dx.hypot(dy) - r).max(0.0),
        }
    }

    /// As a scene obstacle (a person an upright cylinder).
    fn obstacle(&self) -> pipeline::sim::Obstacle {
        let (center, z) = (self.center, self.z);
        match self.shape {
            Shape::Box(size) => pipeline::sim::Obstacle::Box {
                center,
                size,
                yaw: 0.0,
                z,
            },
            Shape::Disc(radius) => pipeline::sim::Obstacle::Cylinder { center, radius, z },
        }
    }
}

/// What moves in the scene: when each dynamic obstacle appeared (the mock's clock), each
/// person's walk, where the robot was last seen, and the world with those present now
/// (rebuilt when they change).
#[derive(Default)]
struct Moving {
    appeared: Vec<Option<f64>>,
    walkers: Vec<pipeline::sim::Walker>,
    robot: Option<[f64; 2]>,
    world: Option<MovedWorld>,
}

/// A scene whose solids make no mesh to cast rays at.
#[derive(Debug, Clone, thiserror::Error)]
#[error("the scene's geometry: {0}")]
pub struct SceneGeometryError(String);

/// A scene's sensors behind the mock's trait.
pub struct SceneSensors {
    scene: Scene,
    world: World,
    streams: Vec<(StreamSpec, Sensor)>,
    rng: Mutex<ChaCha8Rng>,
    moving: Mutex<Moving>,
    /// The footprints of the scene's solids in the body's height band (what Digit's own
    /// obstacle map holds of the fixed scene).
    footprints: Vec<Vec<[f64; 2]>>,
}

impl std::fmt::Debug for SceneSensors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneSensors")
            .field("scene", &self.scene.name)
            .field("streams", &self.streams.len())
            .finish_non_exhaustive()
    }
}

/// The name Digit gives a sensor's point stream.
fn stream_name(s: &Sensor) -> String {
    match s {
        Sensor::Vlp16 { .. } => "upper-velodyne-vlp16/depth/points".into(),
        Sensor::Depth { frame_id, .. } => {
            // Agility names the rear camera `backward`.
            let place = frame_id
                .trim_end_matches("_depth")
                .replace('_', "-")
                .replace("rear-", "backward-");
            format!("{place}-realsense-d430/depth/points")
        }
    }
}

impl SceneSensors {
    pub fn new(scene: Scene) -> Result<Self, SceneGeometryError> {
        let world = World::new(&scene).map_err(|e| SceneGeometryError(e.to_string()))?;
        // The scene mounts its sensors on base_link at the scene's pelvis height; the mock's
        // base stands at its own (`MOCK_PELVIS_M`): the difference goes into each mount.
        let lift = Isometry3::translation(
            0.0,
            0.0,
            scene.trajectory.base_height_m - digit_bridge::mock::PELVIS_HEIGHT_M,
        );
        let streams = scene
            .sensors
            .iter()
            .map(|s| {
                let (xyz, rpy) = s.mount();
                let base_from_body = lift
                    * Isometry3::from_parts(
                        Translation3::new(xyz[0], xyz[1], xyz[2]),
                        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                    );
                let (format, rate_hz, base_from_sensor) = match s {
                    Sensor::Vlp16 { .. } => {
                        (Format::Xyzirt, pipeline::sim::VLP16_RATE_HZ, base_from_body)
                    }
                    Sensor::Depth { .. } => (
                        Format::Xyz,
                        DEPTH_RATE_HZ,
                        base_from_body * body_from_optical(),
                    ),
                };
                let spec = StreamSpec {
                    name: stream_name(s),
                    format,
                    rate_hz,
                    base_from_sensor,
                };
                (spec, s.clone())
            })
            .collect();
        let rng = Mutex::new(ChaCha8Rng::seed_from_u64(scene.seed));
        let moving = Mutex::new(Moving {
            appeared: vec![None; scene.dynamic.len()],
            walkers: vec![Default::default(); scene.people.len()],
            ..Moving::default()
        });
        let footprints = scene
            .solids()
            .into_iter()
            .filter(|s| in_body_band(s.z))
            .map(|s| s.footprint)
            .collect();
        Ok(SceneSensors {
            scene,
            world,
            streams,
            rng,
            moving,
            footprints,
        })
    }

    /// The scene seen.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The dynamic obstacles and people present at `t_s` (the mock's clock) with the robot's
    /// base at `base_xy`. An obstacle appears at its time, or the first time this is asked
    /// with the robot within its distance; people walk on, stopping for the robot.
    pub fn dynamic_at(&self, t_s: f64, base_xy: [f64; 2]) -> Vec<Present> {
        self.present(t_s, Some(base_xy))
    }

    /// What moves, present at `t_s`, where it is now; with the base at `base_xy` (else where
    /// it was last seen), those it comes near appear, and people step on.
    fn present(&self, t_s: f64, base_xy: Option<[f64; 2]>) -> Vec<Present> {
        let Ok(mut guard) = self.moving.lock() else {
            return vec![];
        };
        let m = &mut *guard;
        if base_xy.is_some() {
            m.robot = base_xy;
        }
        let mut out: Vec<Present> = self
            .scene
            .dynamic
            .iter()
            .zip(m.appeared.iter_mut())
            .filter_map(|(o, appeared)| {
                let near = o
                    .appear_within_m
                    .zip(base_xy)
                    .is_some_and(|(r, b)| (b[0] - o.center[0]).hypot(b[1] - o.center[1]) <= r);
                if appeared.is_none() && (o.appear_at_s.is_some_and(|a| t_s >= a) || near) {
                    *appeared = Some(t_s);
                }
                Some(Present {
                    center: o.center_after(t_s - (*appeared)?)?,
                    shape: Shape::Box(o.size),
                    z: o.z,
                    unseen: o.unseen,
                })
            })
            .collect();
        // Before the robot is seen, people appear by their time only.
        let robot = m.robot.unwrap_or([f64::INFINITY; 2]);
        for (p, w) in self.scene.people.iter().zip(m.walkers.iter_mut()) {
            if let Some(at) = w.step(p, t_s, robot, ROBOT_RADIUS_M) {
                out.push(Present {
                    center: at.center,
                    shape: Shape::Disc(p.radius),
                    z: [0.0, p.height],
                    unseen: false,
                });
            }
        }
        out
    }

    /// What the sensors see at `t_s`: the scene, with its dynamic obstacles and people where
    /// they are (the `unseen` ones left out).
    fn world_at(&self, t_s: f64, base_xy: [f64; 2]) -> Option<std::sync::Arc<World>> {
        if self.scene.people.is_empty() && self.scene.dynamic.iter().all(|o| o.unseen) {
            return None;
        }
        let present: Vec<Present> = self
            .present(t_s, Some(base_xy))
            .into_iter()
            .filter(|o| !o.unseen)
            .collect();
        let centers: Vec<[f64; 2]> = present.iter().map(|p| p.center).collect();
        let mut m = self.moving.lock().ok()?;
        if let Some((c, w)) = &m.world
            && *c == centers
        {
            return Some(w.clone());
        }
        let mut scene = self.scene.clone();
        scene
            .obstacles
            .extend(present.iter().map(Present::obstacle));
        let w = std::sync::Arc::new(World::new(&scene).ok()?);
        m.world = Some((centers, w.clone()));
        Some(w)
    }
}

/// The heights Digit's own obstacle map holds (m above the floor): anything the body could
/// meet, from just above the floor to above its head.
const BODY_BAND_M: [f64; 2] = [0.05, 1.8];

fn in_body_band(z: [f64; 2]) -> bool {
    z[0] < BODY_BAND_M[1] && z[1] > BODY_BAND_M[0]
}

impl Sensors for SceneSensors {
    fn streams(&self) -> Vec<StreamSpec> {
        self.streams.iter().map(|(s, _)| s.clone()).collect()
    }

    /// Every solid of the scene in the body's height band (walls, furniture), the dynamic
    /// obstacles and people present (the `unseen` ones too): the nearest's distance from `xy`.
    fn clearance_m(&self, t_s: f64, xy: [f64; 2]) -> f64 {
        let fixed = self
            .footprints
            .iter()
            .map(|f| pipeline::geom::distance_to_polygon(f, xy))
            .fold(f64::INFINITY, f64::min);
        // A point looked at ahead makes nothing appear: only the base does, as it renders.
        self.present(t_s, None)
            .into_iter()
            .filter(|o| in_body_band(o.z))
            .map(|o| o.distance(xy))
            .fold(fixed, f64::min)
    }

    fn render(
        &self,
        stream: &StreamSpec,
        t_s: f64,
        pose_at: &dyn Fn(f64) -> Isometry3<f64>,
    ) -> Vec<f32> {
        let Some((spec, sensor)) = self.streams.iter().find(|(s, _)| s.name == stream.name) else {
            return vec![];
        };
        let sweep_s = 1.0 / pipeline::sim::VLP16_RATE_HZ;
        let (sensor_at, t_end): (Box<dyn Fn(f64) -> Isometry3<f64>>, f64) = match sensor {
            // t seconds into the sweep, which ends now.
            Sensor::Vlp16 { .. } => (
                Box::new(|t: f64| pose_at(t - sweep_s) * spec.base_from_sensor),
                sweep_s,
            ),
            Sensor::Depth { .. } => (Box::new(|_| pose_at(0.0) * spec.base_from_sensor), 0.0),
        };
        let header = pipeline::msg::Header {
            stamp: Default::default(),
            frame_id: spec.name.clone(),
        };
        let base = pose_at(0.0).translation.vector;
        let moving = self.world_at(t_s, [base.x, base.y]);
        let world = moving.as_deref().unwrap_or(&self.world);
        let cloud = {
            let Ok(mut rng) = self.rng.lock() else {
                return vec![];
            };
            render_moving(
                sensor,
                world,
                &*sensor_at,
                header,
                &self.scene.noise,
                &mut rng,
            )
        };
        let mut out = Vec::with_capacity(cloud.len() * spec.format.channels());
        match spec.format {
            Format::Xyzirt => {
                let _ = cloud.for_each_point(
                    ["x", "y", "z", "intensity", "ring", "time"],
                    |[x, y, z, i, r, t]| {
                        out.extend([x, y, z, i, r, t - t_end].map(|v| v as f32));
                    },
                );
            }
            _ => {
                let _ = cloud.for_each_point(["x", "y", "z"], |[x, y, z]| {
                    if x.is_finite() && y.is_finite() && z.is_finite() {
                        let p = legs(&spec.base_from_sensor, [x, y, z]);
                        out.extend(p.map(|v| v as f32));
                    } else {
                        // No return: the RealSense SDK's (0, 0, 0).
                        out.extend([0.0f32; 3]);
                    }
                });
            }
        }
        out
    }
}

/// Digit's legs as its cameras see them, in the base (pelvis) frame: two upright cylinders
/// beside the pelvis, a little ahead of it (the knees bend forward), from the floor to just
/// under it; the downward camera sees them. Returns `p` (a camera's return, in its
/// frame) or, when the ray to it meets a leg first, that point on the leg.
fn legs(base_from_sensor: &Isometry3<f64>, p: [f64; 3]) -> [f64; 3] {
    const LEGS: [[f64; 2]; 2] = [[0.08, 0.12], [0.08, -0.12]];
    const RADIUS_M: f64 = 0.07;
    let (z_lo, z_hi) = (-digit_bridge::mock::PELVIS_HEIGHT_M, -0.1);
    let o = base_from_sensor.translation.vector;
    let d = base_from_sensor.rotation * nalgebra::Vector3::new(p[0], p[1], p[2]);
    let mut t_hit = 1.0f64;
    for c in LEGS {
        // |o + t d - c|^2 = r^2 in the plane.
        let (ox, oy) = (o.x - c[0], o.y - c[1]);
        let a = d.x * d.x + d.y * d.y;
        let b = 2.0 * (ox * d.x + oy * d.y);
        let k = ox * ox + oy * oy - RADIUS_M * RADIUS_M;
        let disc = b * b - 4.0 * a * k;
        if a < 1e-12 || disc < 0.0 {
            continue;
        }
        let t = (-b - disc.sqrt()) / (2.0 * a);
        let z = o.z + t * d.z;
        if t > 0.0 && t < t_hit && z > z_lo && z < z_hi {
            t_hit = t;
        }
    }
    p.map(|v| v * t_hit)
}
