//! The live map: frames from a robot's own sensors while it stands or walks (points in the
//! sensor's frame, the sensor's and the base's poses in the robot's `world`) through the same
//! ground removal and grid update as `replay`, in `world`. The map starts all unknown; at every
//! frame the robot's footprint is cleared where its base stands. Its grid can be taken at any
//! time, as often as wanted; each frame makes a new version.
//!
//! The source of the frames (Digit's perception streams, in the binary) is not known here.

use nalgebra::{Isometry3, Point3};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

use crate::Config;
use crate::grid::{GridBuilder, GridError, OccupancyGrid};
use crate::ground::{GroundError, GroundEstimator, PlaneSource};
use crate::ingest::{SensorCloud, SensorKind};

pub mod record;
pub mod world;

pub use record::{SESSION_METADATA, SessionRecorder, sensor_frame, topic_of};
pub use world::{PlannedOn, Side, Version, VersionTimings, WorldConfig};

/// The depth decimation of live maps: `ingest.depth_voxel_m`, else half a grid cell.
pub fn depth_voxel_m(cfg: &Config) -> f64 {
    cfg.ingest
        .depth_voxel_m
        .unwrap_or(cfg.grid.resolution_m / 2.0)
}

/// The step live maps round points to when `ingest.live_point_step_m` is unset: 2^-7 m
/// (7.8 mm; an error of at most 3.9 mm, RMS 2.3 mm, under a VLP-16's +-3 cm and a
/// RealSense's 1 cm at 1 m by far). A session recording of the LiDAR and two depth cameras is
/// 2.26 MB/s at this step; 2^-6 m would make it 1.77 MB/s, but the desk test in
/// `tests/integration/map.rs` then sees a desk-top cell read free while the robot walks in
/// (README, "Session recordings").
pub const LIVE_POINT_STEP_M: f64 = 1.0 / 128.0;

/// The step live maps round points to: `ingest.live_point_step_m`, else
/// [`LIVE_POINT_STEP_M`].
pub fn point_step_m(cfg: &Config) -> f64 {
    cfg.ingest.live_point_step_m.unwrap_or(LIVE_POINT_STEP_M)
}

/// How long a live map's evidence lives unconfirmed (`[grid] age_*`, on the clouds' stamps):
/// an obstacle no hit has confirmed for 30 s is unknown (a desk top the robot walked past and
/// turns back to after a minute is unknown until a sensor sees it again, never free, so the
/// filter stops short of it); a mover's cells (hit where the floor was seen free) after 2 s
/// (a person who walked away, below the LiDAR and out of the cameras' view); free floor no
/// sensor has confirmed for 10 s (beside and behind the robot, where a person may have stepped
/// since), but for the robot's own footprint.
pub const LIVE_AGE_OBSTACLES_S: f64 = 30.0;
pub const LIVE_AGE_MOVERS_S: f64 = 2.0;
pub const LIVE_AGE_FREE_S: f64 = 10.0;

/// One frame of one sensor.
#[derive(Debug, Clone, Copy)]
pub struct LiveFrame<'a> {
    /// The stream's (or topic's) name.
    pub stream: &'a str,
    pub kind: SensorKind,
    pub stamp_ns: u64,
    /// The valid points, in the sensor's frame.
    pub points: &'a [[f32; 3]],
    /// The base in `world` (where it stands clears the footprint).
    pub world_from_base: Isometry3<f64>,
    /// The sensor on the base.
    pub base_from_sensor: Isometry3<f64>,
}

/// What the live map took in.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LiveStats {
    pub frames: u64,
    pub points: u64,
    /// Frames whose floor was fitted, fell back on the last good plane, or on the floor height.
    pub planes: [u64; 3],
    /// Frames ground removal could not use (each named in the log).
    pub ground_errors: u64,
    pub last_stamp_ns: u64,
}

/// The map, built frame by frame.
#[derive(Debug)]
pub struct LiveMap {
    ground: GroundEstimator,
    builder: GridBuilder,
    rng: ChaCha8Rng,
    /// The sensors' ranges and noise.
    ingest: crate::ingest::IngestConfig,
    pub stats: LiveStats,
    /// Where the base stood at the last frame (x, y, yaw in `world`).
    pub last_base: Option<[f64; 3]>,
    /// The last frame's points in `world`, a buffer kept for the next.
    points: Vec<[f64; 3]>,
}

impl LiveMap {
    /// The config a live map made with `cfg` uses: evidence forgets at its own height
    /// (`grid.forget`) whatever `cfg` says, for the world a robot walks in changes; beams
    /// clear 3 sigma short of their points, with the sensors' noise unless `cfg` sets it
    /// (`[ingest] lidar_sigma_m`, `depth_sigma_per_m2`). A session recording's metadata holds
    /// this one, so that `replay` with it gives the map.
    pub fn config(cfg: &Config) -> Config {
        let mut cfg = cfg.clone();
        cfg.grid.forget = true;
        let g = &mut cfg.grid;
        g.age_obstacles_s.get_or_insert(LIVE_AGE_OBSTACLES_S);
        g.age_movers_s.get_or_insert(LIVE_AGE_MOVERS_S);
        g.age_free_s.get_or_insert(LIVE_AGE_FREE_S);
        let i = &mut cfg.ingest;
        i.lidar_sigma_m
            .get_or_insert(crate::ingest::LIVE_LIDAR_SIGMA_M);
        i.depth_sigma_per_m2
            .get_or_insert(crate::ingest::LIVE_DEPTH_SIGMA_PER_M2);
        cfg
    }

    /// An empty map with `LiveMap::config(cfg)`'s ground and grid settings (RANSAC seeded
    /// `cfg.ground.seed`).
    pub fn new(cfg: &Config) -> Self {
        let cfg = Self::config(cfg);
        LiveMap {
            ground: GroundEstimator::new(cfg.ground.clone()),
            builder: GridBuilder::new(cfg.grid.clone()),
            rng: ChaCha8Rng::seed_from_u64(cfg.ground.seed),
            ingest: cfg.ingest.clone(),
            stats: LiveStats::default(),
            last_base: None,
            points: Vec::new(),
        }
    }

    /// Adds a frame: its ground removed, its evidence in the grid, the footprint cleared.
    pub fn add(&mut self, f: &LiveFrame<'_>) -> Result<(), GroundError> {
        // Composed as `replay` composes a recording's transforms, so that a session recorded
        // and replayed gives this map.
        self.builder.advance(f.stamp_ns);
        let world_from_sensor = f.world_from_base * f.base_from_sensor;
        let mut points = std::mem::take(&mut self.points);
        points.clear();
        points.extend(f.points.iter().map(|p| {
            let q =
                world_from_sensor * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            [q.x, q.y, q.z]
        }));
        let o = world_from_sensor.translation.vector;
        let b = f.world_from_base.translation.vector;
        let base_xy = [b.x, b.y];
        self.last_base = Some([b.x, b.y, f.world_from_base.rotation.euler_angles().2]);
        if self.stats.frames == 0 && self.builder.cfg.extents.is_none() {
            let half = self.builder.cfg.live_extent_m / 2.0;
            self.builder.bound([
                [base_xy[0] - half, base_xy[1] - half],
                [base_xy[0] + half, base_xy[1] + half],
            ]);
        }
        let cloud = SensorCloud {
            topic: f.stream.to_string(),
            index: self.stats.frames as usize,
            stamp_ns: f.stamp_ns,
            frame_id: f.stream.to_string(),
            points,
            origin: [o.x, o.y, o.z],
            kind: f.kind,
            max_range_m: match f.kind {
                SensorKind::Lidar => self.ingest.lidar_max_range_m,
                SensorKind::Depth => self.ingest.depth_max_range_m,
            },
            noise: self.ingest.noise(f.kind),
            has_tf: true,
            base_z: Some(b.z),
        };
        self.stats.frames += 1;
        self.stats.points += f.points.len() as u64;
        self.stats.last_stamp_ns = self.stats.last_stamp_ns.max(f.stamp_ns);
        let seg = self.ground.segment(&cloud, &mut self.rng);
        self.points = cloud.points;
        let seg = match seg {
            Ok(s) => s,
            Err(e) => {
                self.stats.ground_errors += 1;
                self.builder.add_footprint(base_xy);
                return Err(e);
            }
        };
        self.stats.planes[match seg.source {
            PlaneSource::Fitted => 0,
            PlaneSource::LastGood => 1,
            PlaneSource::Prior => 2,
        }] += 1;
        self.builder.add(&seg);
        self.ground.recycle(seg);
        self.builder.add_footprint(base_xy);
        Ok(())
    }

    /// Clears the robot's footprint at `xy` (world) without a frame: a pose reported between
    /// frames.
    pub fn add_footprint(&mut self, xy: [f64; 2]) {
        self.builder.add_footprint(xy);
    }

    /// The map as it is now: the configured extent, or the cells seen so far.
    pub fn grid(&self) -> Result<OccupancyGrid, GridError> {
        self.builder.finish()
    }

    /// [`LiveMap::grid`], and the cells ageing read unknown in it.
    pub fn grid_aged(&self) -> Result<(OccupancyGrid, crate::grid::Aged), GridError> {
        self.builder.finish_aged()
    }

    /// The cells of `grid` (this map's) that hold a mover (`GridBuilder::movers`).
    pub fn movers(&self, grid: &OccupancyGrid) -> Vec<bool> {
        self.builder.movers(grid)
    }

    /// The obstacle points the map holds now (`GridBuilder::obstacle_sample`).
    pub fn obstacle_sample(&self) -> Vec<[f32; 3]> {
        self.builder.obstacle_sample()
    }

    /// The floor's height in `world`, once known.
    pub fn floor(&self) -> Option<&crate::ground::Floor> {
        self.ground.floor()
    }
}

/// A recording's cloud (points in the planning frame) as a robot's frame would give it: the
/// points relative to the sensor's origin, in float32, and the base placed at that origin (the
/// sensor on it with no offset). For feeding recordings through the live map.
pub fn frame_points(cloud: &SensorCloud) -> (Vec<[f32; 3]>, Isometry3<f64>) {
    let o = cloud.origin;
    let points = cloud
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
    (points, Isometry3::translation(o[0], o[1], o[2]))
}
