//! Stage one end to end: recording in, occupancy grid out, streaming (ingest, ground removal
//! and grid accumulation run cloud by cloud, so memory holds one cloud at a time).

use std::io::Read;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

use crate::Config;
use crate::grid::{GridBuilder, OccupancyGrid};
use crate::ground::{GroundEstimator, PlaneSource};
use crate::ingest::{self, IngestError, IngestSummary};

#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    #[error(transparent)]
    Ingest(#[from] IngestError),
    #[error("{path}: no usable point cloud ({why})")]
    Empty { path: String, why: String },
    #[error("{path}: {source}")]
    Grid {
        path: String,
        source: crate::grid::GridError,
    },
}

/// What stage one made, with its counts and timings.
#[derive(Debug, Clone)]
pub struct Perception {
    pub grid: OccupancyGrid,
    pub summary: IngestSummary,
    pub ground_points: usize,
    pub obstacle_points: usize,
    /// The non-ground points in the height band, one per 0.1 m voxel (x, y, height above the
    /// floor), for the Foxglove scene.
    pub obstacle_sample: Vec<[f32; 3]>,
    /// The stamp of the last cloud used (nanoseconds since the epoch): the outputs' time.
    pub last_cloud_ns: u64,
    /// Clouds whose floor was fitted, fell back on the last good plane, or on the floor height.
    pub planes: [usize; 3],
    /// The floor's height in the planning frame (clouds with TF), and where it came from.
    pub floor: Option<crate::ground::Floor>,
    pub ingest: Duration,
    pub ground: Duration,
    pub grid_time: Duration,
}

/// Runs stage one over a recording; `cfg.ground.seed` drives RANSAC (one stream per cloud, in
/// order).
pub fn perceive<R: Read>(r: R, path: &str, cfg: &Config) -> Result<Perception, PerceptionError> {
    let start = Instant::now();
    let mut ground = GroundEstimator::new(cfg.ground.clone());
    let mut builder = GridBuilder::new(cfg.grid.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.ground.seed);
    let (mut t_ground, mut t_grid) = (Duration::ZERO, Duration::ZERO);
    let mut planes = [0usize; 3];
    let mut ground_errors = Vec::new();
    let mut floor_heights = Vec::new();
    let mut last_cloud_ns = 0u64;
    let summary = ingest::ingest(r, path, &cfg.ingest, |cloud| {
        let t0 = Instant::now();
        let seg = ground.segment(&cloud, &mut rng);
        t_ground += t0.elapsed();
        match seg {
            Ok(seg) => {
                if cloud.has_tf
                    && seg.source == PlaneSource::Fitted
                    && let Some(z) = seg.plane.z_at(cloud.origin[0], cloud.origin[1])
                {
                    floor_heights.push(z);
                }
                planes[match seg.source {
                    PlaneSource::Fitted => 0,
                    PlaneSource::LastGood => 1,
                    PlaneSource::Prior => 2,
                }] += 1;
                last_cloud_ns = last_cloud_ns.max(cloud.stamp_ns);
                let t1 = Instant::now();
                builder.advance(cloud.stamp_ns);
                builder.add(&seg);
                t_grid += t1.elapsed();
            }
            Err(e) => ground_errors.push(e.to_string()),
        }
    })?;
    let mut summary = summary;
    summary
        .warnings
        .extend(ground_errors.iter().take(20).cloned());
    if summary.stats.clouds == 0 || planes.iter().sum::<usize>() == 0 {
        let why = if summary.stats.skipped_no_tf > 0 {
            format!(
                "{} cloud(s) had no transform to the planning frame `{}` ({}; frames in the recording: {}); choose one with --frame NAME or [ingest] planning_frame",
                summary.stats.skipped_no_tf,
                summary.frames.planning,
                summary.frames.planning_why,
                summary.frames.in_recording.join(", ")
            )
        } else if let Some(e) = ground_errors.first() {
            e.clone()
        } else {
            format!(
                "{} cloud(s) could not be decoded",
                summary.stats.skipped_undecodable
            )
        };
        return Err(PerceptionError::Empty {
            path: path.to_string(),
            why,
        });
    }
    let t1 = Instant::now();
    for (_, pose) in &summary.trajectory {
        let p = pose.translation.vector;
        builder.add_footprint([p.x, p.y]);
    }
    let grid = builder.finish().map_err(|source| PerceptionError::Grid {
        path: path.to_string(),
        source,
    })?;
    t_grid += t1.elapsed();
    let total = start.elapsed();
    Ok(Perception {
        grid,
        ground_points: builder.ground_points,
        obstacle_points: builder.obstacle_points,
        obstacle_sample: builder.obstacle_sample(),
        last_cloud_ns,
        planes,
        floor: ground.floor().cloned().map(|mut f| {
            floor_heights.sort_by(f64::total_cmp);
            f.fitted_z_m = floor_heights.get(floor_heights.len() / 2).copied();
            f
        }),
        ingest: total.saturating_sub(t_ground + t_grid),
        ground: t_ground,
        grid_time: t_grid,
        summary,
    })
}
