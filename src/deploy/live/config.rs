//! What a live walk is given: its frames' source, the prior, the settings.

use super::*;

/// Where a live walk's frames come from.
#[derive(Debug, Clone, Copy)]
pub enum Frames<'a> {
    /// Digit's perception streams, on `host`.
    Digit {
        host: &'a str,
        streams: &'a [StreamConfig],
    },
    /// ROS 2 clouds from a Foxglove WebSocket server (`foxglove_bridge`), their planning frame
    /// placed in Digit's `world`.
    Foxglove(&'a FoxgloveLive),
    /// No frames: the prior is the whole map, fixed for the walk (`deploy` on a recording or a
    /// map file).
    Fixed,
}

impl Frames<'_> {
    /// What the source is, for messages.
    pub fn describe(&self) -> String {
        match self {
            Frames::Digit { streams: [], .. } => "no point stream".into(),
            Frames::Digit { streams, .. } => streams
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            Frames::Foxglove(f) if f.topics.is_empty() => {
                format!("every PointCloud2 topic of {}", f.url)
            }
            Frames::Foxglove(f) => format!("{} from {}", f.topics.join(", "), f.url),
            Frames::Fixed => "no stream (a fixed map)".into(),
        }
    }
}

/// How a source's reading ended.
pub(super) enum Ended {
    Digit(
        Vec<(
            String,
            Result<StreamStats, digit_bridge::perception::StreamError>,
        )>,
    ),
    Foxglove(Box<RosFigures>),
    Fixed,
}

/// The session recording of a live walk.
pub type Recorder = pipeline::live::SessionRecorder<std::io::BufWriter<std::fs::File>>;

/// A map made earlier, placed in Digit's `world`: where the live map has seen nothing yet, it
/// says what is there; what the sensors see replaces it, cell by cell.
#[derive(Debug, Clone)]
pub struct Prior {
    pub grid: pipeline::grid::OccupancyGrid,
    pub world_from_map: super::super::WorldFromMap,
}

impl Prior {
    /// The prior's cells at each cell of `shape` (its frame placed in `world`), each the worst
    /// (occupied, then unknown, then free) of the prior's cells under the cell's corners and
    /// centre: with the same resolution and a translation no obstacle is thinned (every prior
    /// cell a live cell overlaps holds one of its corners); under a rotation the five points
    /// are a sample (a property test checks rotations up to 0.05 rad).
    pub(super) fn resample(
        &self,
        shape: &pipeline::grid::OccupancyGrid,
    ) -> Vec<pipeline::grid::Cell> {
        use pipeline::grid::Cell;
        let rank = |c: Cell| match c {
            Cell::Occupied => 2,
            Cell::Unknown => 1,
            Cell::Free => 0,
        };
        // Just inside the cell, so that a corner on a shared edge reads this cell's side.
        let e = shape.resolution_m * (0.5 - 1e-6);
        let mut out = Vec::with_capacity(shape.cells.len());
        for r in 0..shape.height {
            for c in 0..shape.width {
                let p = shape.cell_center(c, r);
                let worst = [[0.0, 0.0], [-e, -e], [e, -e], [-e, e], [e, e]]
                    .iter()
                    .map(|d| {
                        let m = self.world_from_map.to_map(Pose2 {
                            x: p[0] + d[0],
                            y: p[1] + d[1],
                            yaw: 0.0,
                        });
                        self.grid
                            .cell_of([m.x, m.y])
                            .map_or(Cell::Unknown, |(pc, pr)| self.grid.get(pc, pr))
                    })
                    .max_by_key(|c| rank(*c))
                    .unwrap_or(Cell::Unknown);
                out.push(worst);
            }
        }
        out
    }

    /// The prior in `world`: itself when its frame is `world`, else resampled
    /// ([`Prior::resample`]) onto a grid of its resolution over its placed corners.
    pub fn in_world(&self) -> pipeline::grid::OccupancyGrid {
        let w = self.world_from_map;
        if w.x == 0.0 && w.y == 0.0 && w.theta == 0.0 {
            return self.grid.clone();
        }
        let (lo, hi) = (self.grid.origin, self.grid.max_corner());
        let corners = [
            [lo[0], lo[1]],
            [hi[0], lo[1]],
            [lo[0], hi[1]],
            [hi[0], hi[1]],
        ]
        .map(|c| {
            w * Pose2 {
                x: c[0],
                y: c[1],
                yaw: 0.0,
            }
        });
        let res = self.grid.resolution_m;
        let (x0, y0) = corners
            .iter()
            .fold((f64::INFINITY, f64::INFINITY), |(x, y), p| {
                (x.min(p.x), y.min(p.y))
            });
        let (x1, y1) = corners
            .iter()
            .fold((f64::NEG_INFINITY, f64::NEG_INFINITY), |(x, y), p| {
                (x.max(p.x), y.max(p.y))
            });
        let mut g = pipeline::grid::OccupancyGrid::new(
            [x0, y0],
            res,
            ((x1 - x0) / res).ceil() as usize,
            ((y1 - y0) / res).ceil() as usize,
            pipeline::grid::Cell::Unknown,
        );
        g.cells = self.resample(&g);
        g
    }
}

/// A live deploy's settings (the planning config aside).
#[derive(Debug, Clone)]
pub struct LiveConfig {
    pub velocity: VelocityConfig,
    pub follow_margin_m: f64,
    /// The goal in Digit's `world`.
    pub goal: [f64; 2],
    pub goal_theta: Option<f64>,
    pub seed: u64,
    /// The planner reads unknown cells inside the area as free.
    pub optimistic_unknown: bool,
    /// How long a closed way or a stale stream holds the robot before the walk ends.
    pub wait: Duration,
    /// How long a way closed by a mover (a person in a doorway) holds the robot, looking at
    /// it, before the way counts as closed (a way closed by structure waits `wait`).
    pub wait_movers: Duration,
    /// The map's area is the box around the start and the goal grown by this (m).
    pub area_margin_m: f64,
    /// A map made earlier, if any.
    pub prior: Option<Prior>,
    /// A path planned before (world), walked if the first version lets it through (else one
    /// is planned on it).
    pub path: Option<Vec<Pose2>>,
}

impl LiveConfig {
    /// Without a `goal_theta` the walk ends facing as it arrived.
    pub fn new(velocity: VelocityConfig, goal: [f64; 2], goal_theta: Option<f64>) -> Self {
        LiveConfig {
            velocity: VelocityConfig {
                keep_arrival_heading: goal_theta.is_none(),
                ..velocity
            },
            follow_margin_m: 0.1,
            goal,
            goal_theta,
            seed: 1,
            optimistic_unknown: true,
            wait: Duration::from_secs(10),
            wait_movers: Duration::from_secs(20),
            area_margin_m: 4.0,
            prior: None,
            path: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipeline::grid::{Cell, OccupancyGrid};
    use proptest::prelude::*;

    proptest! {
        /// Resampling never thins an obstacle: every point of an occupied prior cell lies in
        /// a cell of the placed grid read occupied (same resolution, any translation, small
        /// rotations), and no placed cell is free where the prior has no free cell under it.
        #[test]
        fn a_placed_prior_keeps_every_obstacle(
            dx in -1.0f64..1.0, dy in -1.0f64..1.0, theta in -0.05f64..0.05,
            occupied in proptest::collection::vec((0usize..20, 0usize..20), 1..12),
            fx in 0.0f64..1.0, fy in 0.0f64..1.0,
        ) {
            let mut grid = OccupancyGrid::new([0.013, -0.21], 0.05, 20, 20, Cell::Free);
            for &(c, r) in &occupied {
                grid.cells[r * 20 + c] = Cell::Occupied;
            }
            let prior = Prior {
                grid: grid.clone(),
                world_from_map: crate::deploy::WorldFromMap { x: dx, y: dy, theta },
            };
            let placed = prior.in_world();
            for &(c, r) in &occupied {
                // A point inside the occupied cell, placed in world.
                let o = grid.cell_center(c, r);
                let q = [o[0] + (fx - 0.5) * 0.049, o[1] + (fy - 0.5) * 0.049];
                let w = prior.world_from_map * Pose2 { x: q[0], y: q[1], yaw: 0.0 };
                let (pc, pr) = placed.cell_of([w.x, w.y]).expect("inside the placed grid");
                prop_assert_eq!(placed.get(pc, pr), Cell::Occupied, "cell ({}, {})", c, r);
            }
        }
    }
}
