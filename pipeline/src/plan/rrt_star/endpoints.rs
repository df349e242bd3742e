//! Where a start or goal joins the tree: itself when it is traversable and barrier-safe, or
//! the end of one straight escape edge out of the inflated margin along which the clearance
//! to occupied and unknown cells never decreases.

use super::super::check::World;
use super::{Early, Outcome, PlanConfig, Which};

/// Where an endpoint joins the tree: itself, or the end of an escape edge.
pub(super) fn entry(
    world: &World<'_>,
    p: [f64; 2],
    what: Which,
    cfg: &PlanConfig,
) -> Result<([f64; 2], bool), Early> {
    let bad = |why: String| Early::Done(Box::new(Outcome::BadEndpoint { which: what, why }));
    if world.point_ok(p) {
        return Ok((p, false));
    }
    let g = world.grid;
    match g.cell_of(p).map(|(c, r)| g.get(c, r)) {
        Some(crate::grid::Cell::Free) => {}
        Some(crate::grid::Cell::Occupied) => return Err(bad("it is inside an obstacle".into())),
        Some(crate::grid::Cell::Unknown) => return Err(bad("it is in unknown space".into())),
        None => return Err(bad("it is off the map".into())),
    }
    let step = g.resolution_m / 2.0;
    let n = (cfg.max_escape_m / step).ceil() as usize;
    for k in 1..=n {
        let d = k as f64 * step;
        for a in 0..64 {
            let th = std::f64::consts::TAU * a as f64 / 64.0;
            let q = [p[0] + d * th.cos(), p[1] + d * th.sin()];
            if world.point_ok(q) && world.escape_ok(p, q) {
                return Ok((q, true));
            }
        }
    }
    Err(bad(format!(
        "it is not in traversable space and no straight edge within {} m leaves the inflated margin with non-decreasing clearance",
        cfg.max_escape_m
    )))
}
