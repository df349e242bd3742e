//! The grid's config (`[grid]`) and its errors.

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    pub resolution_m: f64,
    /// Heights above the floor that are obstacles for Digit.
    pub band_m: [f64; 2],
    pub clearing_height_m: f64,
    pub min_hits: u32,
    /// Footprint cleared along the robot's trajectory.
    pub robot_radius_m: f64,
    /// Fixed extents `[[min_x, min_y], [max_x, max_y]]`; empty: from the data.
    pub extents: Option<[[f64; 2]; 2]>,
    /// Largest grid accepted (cells), so a stray point far away cannot exhaust memory.
    pub max_cells: usize,
    /// Evidence forgets, at its own height: in each cell, every height voxel of
    /// `forget_voxel_m` keeps a score that a hit raises by 3 (up to 12) and a beam passing
    /// through it within 1 cm of where its hits were lowers by 1 (one beam per end cell and
    /// height voxel per cloud: the beams of a sweep that end together cross the same cells; a
    /// beam through only the empty part of a voxel, over a desk top at its bottom, lowers
    /// nothing; a cloud's beams before its hits), and the cell's hits count while a voxel
    /// scores 3 or more. A point beyond its sensor's marking range marks nothing, but its beam
    /// clears (and forgets) up to that range. So a person who walked away is cleared once the sensors see through where they
    /// stood (a few sweeps), a surface hit again at every sweep outlasts the beams that graze
    /// it, and a desk top is never erased by the beams under it (other voxels). On for live
    /// maps; off by default, so that a recording of a still room keeps every hit ("a hit beats
    /// a pass").
    pub forget: bool,
    /// The height voxels of `forget` (m).
    pub forget_voxel_m: f64,
    /// A live map keeps evidence only within a square of this side centred where the robot
    /// first stood (unless `extents` fixes the map), so its memory is bounded by an area (at
    /// most (side / resolution)^2 cells, 28 bytes each and 10 more in tiles hits landed in),
    /// not by how long it runs.
    pub live_extent_m: f64,
    /// Evidence ages to unknown, never to free (`age`; off unless set, on for live maps:
    /// `LiveMap::config`), on the clouds' stamps: an occupied cell no hit has confirmed for
    /// `age_obstacles_s` (a mover's, hit where the map saw free floor, for `age_movers_s`),
    /// and a free cell no floor return, beam or footprint has confirmed for `age_free_s`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub age_obstacles_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub age_movers_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub age_free_s: Option<f64>,
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            resolution_m: 0.05,
            band_m: [0.05, 1.8],
            clearing_height_m: 0.3,
            min_hits: 2,
            robot_radius_m: 0.25,
            extents: None,
            max_cells: 50_000_000,
            forget: false,
            forget_voxel_m: 0.1,
            live_extent_m: 100.0,
            age_obstacles_s: None,
            age_movers_s: None,
            age_free_s: None,
        }
    }
}

/// A grid that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("no evidence at all: every point was filtered out")]
    NoEvidence,
    #[error(
        "the grid would be {width} x {height} cells ({:.0} x {:.0} m), more than max_cells {max_cells}: set grid.extents",
        *width as f64 * resolution_m,
        *height as f64 * resolution_m
    )]
    TooLarge {
        width: usize,
        height: usize,
        resolution_m: f64,
        max_cells: usize,
    },
}
