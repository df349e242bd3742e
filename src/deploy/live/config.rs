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
    /// The prior's cell at each cell centre of `shape` (its frame placed in `world`).
    pub(super) fn resample(
        &self,
        shape: &pipeline::grid::OccupancyGrid,
    ) -> Vec<pipeline::grid::Cell> {
        let mut out = Vec::with_capacity(shape.cells.len());
        for r in 0..shape.height {
            for c in 0..shape.width {
                let p = shape.cell_center(c, r);
                let m = self.world_from_map.to_map(Pose2 {
                    x: p[0],
                    y: p[1],
                    yaw: 0.0,
                });
                out.push(
                    self.grid
                        .cell_of([m.x, m.y])
                        .map_or(pipeline::grid::Cell::Unknown, |(pc, pr)| {
                            self.grid.get(pc, pr)
                        }),
                );
            }
        }
        out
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
    /// The map's area is the box around the start and the goal grown by this (m).
    pub area_margin_m: f64,
    /// A map made earlier, if any.
    pub prior: Option<Prior>,
}

impl LiveConfig {
    pub fn new(velocity: VelocityConfig, goal: [f64; 2], goal_theta: Option<f64>) -> Self {
        LiveConfig {
            velocity,
            follow_margin_m: 0.1,
            goal,
            goal_theta,
            seed: 1,
            optimistic_unknown: true,
            wait: Duration::from_secs(10),
            area_margin_m: 4.0,
            prior: None,
        }
    }
}
