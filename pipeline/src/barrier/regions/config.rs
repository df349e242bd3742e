//! The barriers' config (`[barrier]`), their errors and the figures a build reports.

use super::*;

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct BarrierConfig {
    pub degree: u32,
    pub solver: Solver,
    /// L2 weight, relative to the total sample weight.
    pub lambda: f64,
    /// Free margin around each obstacle piece (at least one planner extension).
    pub margin_m: f64,
    /// Width of the border strip where `h > 0` must hold on free cells.
    pub strip_m: f64,
    /// Free strip cells this close to an inflated-occupied cell are exempt: where an obstacle
    /// crosses the window's edge no polynomial can change sign exactly on a cell boundary.
    pub strip_exempt_m: f64,
    /// Weight of occupied samples relative to the class balance (above 1 errs on the safe side).
    pub occupied_weight: f64,
    /// Windows are not split below this size.
    pub min_window_m: f64,
    /// Windows larger than this are split before any fit.
    pub max_window_m: f64,
    /// Largest share of a window's free cells the lowered offset may give up.
    pub max_false_unsafe: f64,
    /// How far below zero the worst occupied cell is pushed.
    pub offset_margin: f64,
    /// Refits with heavier weights on the occupied cells that came out safe, before lowering.
    pub refits: usize,
    /// How much heavier each refit weighs the occupied cells that came out safe.
    pub refit_factor: f64,
    /// Solver iterations per refit (the first fit runs to convergence).
    pub refit_iterations: usize,
    /// Worker threads for fitting windows, 1 to 64 (results do not depend on it).
    pub threads: usize,
}

impl Default for BarrierConfig {
    fn default() -> Self {
        BarrierConfig {
            degree: 4,
            solver: Solver::Newton,
            lambda: 1e-4,
            margin_m: 0.5,
            strip_m: 0.4,
            strip_exempt_m: 0.1,
            occupied_weight: 1.0,
            min_window_m: 0.4,
            max_window_m: 1.5,
            max_false_unsafe: 0.05,
            offset_margin: 1e-3,
            refits: 8,
            refit_factor: 4.0,
            refit_iterations: 2,
            threads: 2,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BarrierError {
    /// A setting the barriers cannot work with (the config's checks refuse it first; this is
    /// for callers that build a `BarrierConfig` by hand).
    #[error("barrier config `{key}`: {why}")]
    Config { key: &'static str, why: String },
    /// A window's logistic fit could not run (a bug: every fitted window has samples).
    #[error(
        "the fit of the window x {:.2}..{:.2} m, y {:.2}..{:.2} m: {why}",
        window.min[0], window.max[0], window.min[1], window.max[1]
    )]
    Fit { window: Window, why: FitError },
    /// The fitting threads could not be had.
    #[error("the barrier fitting threads: {0}")]
    Threads(String),
}

/// The figures of `report.json`'s `barriers` key, and more.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BarrierStats {
    pub regions: usize,
    pub barriers: usize,
    pub false_safe_cells: usize,
    pub false_unsafe_cells: usize,
    pub free_cells_in_windows: usize,
    /// Logistic fits run (first fits and refits), in kept and in split windows.
    pub fits: usize,
    pub splits: usize,
    pub lowered_offsets: usize,
    /// Solver iterations over all those fits.
    pub solver_iterations: usize,
    /// Free cells beyond the tolerance band (`strip_exempt_m`) from the inflated set, in some
    /// window, that are not barrier-safe over their whole square: passages the barriers close
    /// (0 by construction: where a polynomial would, constant windows cover the inflated cells
    /// instead).
    pub core_cells_given_up: usize,
    pub warnings: Vec<String>,
}
