//! Every config rule: the key it checks, what a good value is, and whether the value is one,
//! one function a section, in the order of the struct's fields. `Config::validate` reports the
//! first broken rule; `config` prints each key's `want`.

use super::Config;

/// One rule: the key it checks, what a good value is, and whether the value is one.
pub(super) struct Rule {
    pub(super) key: String,
    pub(super) want: &'static str,
    pub(super) ok: bool,
}

fn pos(v: f64) -> bool {
    v > 0.0 && v.is_finite()
}

fn nonneg(v: f64) -> bool {
    v >= 0.0 && v.is_finite()
}

fn unit_open(v: f64) -> bool {
    v > 0.0 && v < 1.0
}

/// Every rule, in the order of the struct's fields.
pub(super) fn rules(c: &Config) -> Vec<Rule> {
    let mut v = Vec::new();
    let mut r = |key: &str, want: &'static str, ok: bool| {
        v.push(Rule {
            key: key.to_string(),
            want,
            ok,
        })
    };
    ingest_rules(c, &mut r);
    ground_rules(c, &mut r);
    grid_rules(c, &mut r);
    barrier_rules(c, &mut r);
    robot_rules(c, &mut r);
    plan_rules(c, &mut r);
    top_rules(c, &mut r);
    v
}

/// `[ingest]`'s rules.
fn ingest_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let i = &c.ingest;
    r(
        "ingest.planning_frame",
        "a frame name, not empty",
        i.planning_frame
            .as_ref()
            .is_none_or(|f| !f.trim().is_empty()),
    );
    r(
        "ingest.base_frame",
        "a frame name, not empty",
        i.base_frame.as_ref().is_none_or(|f| !f.trim().is_empty()),
    );
    r(
        "ingest.topics",
        "topic names, none empty",
        i.topics.iter().all(|t| !t.trim().is_empty()),
    );
    r(
        "ingest.tf_tolerance_s",
        "seconds, > 0 and finite",
        pos(i.tf_tolerance_s),
    );
    r(
        "ingest.max_pending_clouds",
        "at least 1",
        i.max_pending_clouds >= 1,
    );
    r(
        "ingest.lidar_max_range_m",
        "metres, > 0 and finite",
        pos(i.lidar_max_range_m),
    );
    r(
        "ingest.depth_max_range_m",
        "metres, > 0 and finite",
        pos(i.depth_max_range_m),
    );
    r(
        "ingest.lidar_sigma_m",
        "metres, >= 0 and finite (0: beams clear up to their points)",
        i.lidar_sigma_m.is_none_or(nonneg),
    );
    r(
        "ingest.depth_sigma_per_m2",
        "per metre, >= 0 and finite (0: beams clear up to their points)",
        i.depth_sigma_per_m2.is_none_or(nonneg),
    );
    r(
        "ingest.depth_voxel_m",
        "metres, >= 0 and finite (0: no decimation)",
        i.depth_voxel_m.is_none_or(|v| v == 0.0 || pos(v)),
    );
    r(
        "ingest.live_point_step_m",
        "metres, >= 0 and at most 0.01 (0: not rounded)",
        i.live_point_step_m
            .is_none_or(|v| v == 0.0 || (pos(v) && v <= 0.01)),
    );
    for (k, s) in i.sensors.iter().enumerate() {
        r(
            &format!("ingest.sensors[{k}].topic"),
            "a topic name, not empty",
            !s.topic.trim().is_empty(),
        );
        r(
            &format!("ingest.sensors[{k}].max_range_m"),
            "metres, > 0 and finite",
            s.max_range_m.is_none_or(pos),
        );
        r(
            &format!("ingest.sensors[{k}].min_range_m"),
            "metres, >= 0, finite and below max_range_m",
            s.min_range_m
                .is_none_or(|m| nonneg(m) && m < s.max_range_m.unwrap_or(f64::INFINITY)),
        );
    }
}

/// `[ground]`'s rules.
fn ground_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let g = &c.ground;
    r(
        "ground.max_tilt_deg",
        "degrees, > 0 and < 90",
        g.max_tilt_deg > 0.0 && g.max_tilt_deg < 90.0,
    );
    r(
        "ground.inlier_threshold_m",
        "metres, > 0 and finite",
        pos(g.inlier_threshold_m),
    );
    r(
        "ground.ground_tolerance_m",
        "metres, > 0 and finite",
        pos(g.ground_tolerance_m),
    );
    r(
        "ground.prior_floor_z_m",
        "metres, finite",
        g.prior_floor_z_m.is_none_or(f64::is_finite),
    );
    r(
        "ground.base_height_m",
        "metres, > 0 and finite",
        g.base_height_m.is_none_or(pos),
    );
    r(
        "ground.prior_tolerance_m",
        "metres, > 0 and finite",
        pos(g.prior_tolerance_m),
    );
    r(
        "ground.min_drop_below_sensor_m",
        "metres, >= 0 and finite",
        nonneg(g.min_drop_below_sensor_m),
    );
    r(
        "ground.no_tf_max_tilt_deg",
        "degrees, > 0 and < 90",
        g.no_tf_max_tilt_deg > 0.0 && g.no_tf_max_tilt_deg < 90.0,
    );
    r("ground.max_iterations", "at least 1", g.max_iterations >= 1);
    r(
        "ground.confidence",
        "a probability, > 0 and < 1",
        unit_open(g.confidence),
    );
    r(
        "ground.score_subsample",
        "at least 3",
        g.score_subsample >= 3,
    );
    r("ground.min_inliers", "at least 3", g.min_inliers >= 3);
    r(
        "ground.seed",
        "RANSAC's seed, a whole number (perception's own; --seed is the planner's)",
        true,
    );
}

/// `[grid]`'s rules.
fn grid_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let gr = &c.grid;
    r(
        "grid.resolution_m",
        "metres per cell, >= 0.005, <= 1 and finite",
        gr.resolution_m >= 0.005 && gr.resolution_m <= 1.0,
    );
    r(
        "grid.band_m",
        "[lower, upper] heights above the floor, finite, lower < upper",
        gr.band_m.iter().all(|b| b.is_finite()) && gr.band_m[0] < gr.band_m[1],
    );
    r(
        "grid.clearing_height_m",
        "metres, > 0 and finite",
        pos(gr.clearing_height_m),
    );
    r("grid.min_hits", "at least 1", gr.min_hits >= 1);
    r(
        "grid.robot_radius_m",
        "metres, >= 0 and finite",
        nonneg(gr.robot_radius_m),
    );
    r(
        "grid.extents",
        "[[x0, y0], [x1, y1]], finite, x0 < x1 and y0 < y1",
        gr.extents.is_none_or(|[lo, hi]| {
            lo.iter().chain(&hi).all(|v| v.is_finite()) && lo[0] < hi[0] && lo[1] < hi[1]
        }),
    );
    r("grid.max_cells", "at least 1", gr.max_cells >= 1);
    r(
        "grid.live_extent_m",
        "metres, > 0 and finite",
        pos(gr.live_extent_m),
    );
    for (key, v) in [
        ("grid.age_obstacles_s", gr.age_obstacles_s),
        ("grid.age_movers_s", gr.age_movers_s),
        ("grid.age_free_s", gr.age_free_s),
    ] {
        r(
            key,
            "seconds, > 0 and finite (unset: never ages)",
            v.is_none_or(pos),
        );
    }
    r(
        "grid.forget_voxel_m",
        "metres, > 0 and at most the band's height",
        pos(gr.forget_voxel_m) && gr.forget_voxel_m <= gr.band_m[1] - gr.band_m[0],
    );
}

/// `[barrier]`'s rules.
fn barrier_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let b = &c.barrier;
    r(
        "barrier.degree",
        "2 to 6 (the supported degrees)",
        (2..=crate::barrier::MAX_DEGREE as u32).contains(&b.degree),
    );
    r("barrier.lambda", ">= 0 and finite", nonneg(b.lambda));
    r(
        "barrier.margin_m",
        "metres, > 0 and finite",
        pos(b.margin_m),
    );
    r(
        "barrier.strip_m",
        "metres, >= 0 and finite",
        nonneg(b.strip_m),
    );
    r(
        "barrier.strip_exempt_m",
        "metres, >= 0 and finite",
        nonneg(b.strip_exempt_m),
    );
    r(
        "barrier.occupied_weight",
        "> 0 and finite",
        pos(b.occupied_weight),
    );
    r(
        "barrier.min_window_m",
        "metres, > 0 and finite",
        pos(b.min_window_m),
    );
    r(
        "barrier.max_window_m",
        "metres, finite and >= min_window_m",
        b.max_window_m.is_finite() && b.max_window_m >= b.min_window_m,
    );
    r(
        "barrier.max_false_unsafe",
        "a share, >= 0 and <= 1",
        (0.0..=1.0).contains(&b.max_false_unsafe),
    );
    r(
        "barrier.offset_margin",
        ">= 0 and finite",
        nonneg(b.offset_margin),
    );
    r(
        "barrier.refit_factor",
        "> 1 and finite",
        b.refit_factor > 1.0 && b.refit_factor.is_finite(),
    );
    r(
        "barrier.refit_iterations",
        "at least 1",
        b.refit_iterations >= 1,
    );
}

/// `[robot]`'s rules.
fn robot_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let lim = &c.robot;
    r(
        "robot.max_speed_mps",
        "m/s, > 0 and finite",
        pos(lim.max_speed_mps),
    );
    r(
        "robot.max_turn_rps",
        "rad/s, > 0 and finite",
        pos(lim.max_turn_rps),
    );
    r(
        "robot.obstacle_threshold_m",
        "metres, >= 0, with grid.robot_radius_m + it <= inflation_m (else the robot's own avoidance stops the walks the planner plans)",
        lim.obstacle_threshold_m.is_none_or(|t| {
            nonneg(t)
                && (!lim.avoid_obstacles
                    || !nonneg(c.inflation_m)
                    || c.grid.robot_radius_m + t <= c.inflation_m + 1e-9)
        }),
    );
}

/// `[plan]`'s rules.
fn plan_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    let p = &c.plan;
    let lim = &c.robot;
    r(
        "plan.v_mps",
        "m/s, > 0 and at most robot.max_speed_mps",
        pos(p.v_mps) && p.v_mps <= lim.max_speed_mps,
    );
    r("plan.dt_s", "seconds, > 0 and finite", pos(p.dt_s));
    r("plan.steps", "at least 1", p.steps >= 1);
    r(
        "plan.omega_max",
        "rad/s, > 0 and at most robot.max_turn_rps",
        pos(p.omega_max) && p.omega_max <= lim.max_turn_rps,
    );
    r(
        "plan.u_ref",
        "rad/s, finite and within omega_max",
        p.u_ref.is_finite() && p.u_ref.abs() <= p.omega_max,
    );
    r("plan.k0", "> 0 and finite", pos(p.k0));
    r("plan.k1", "> 0 and finite", pos(p.k1));
    r(
        "plan.goal_bias",
        "a probability, >= 0 and < 1",
        (0.0..1.0).contains(&p.goal_bias),
    );
    r(
        "plan.goal_tolerance_m",
        "metres, > 0 and finite",
        pos(p.goal_tolerance_m),
    );
    r("plan.max_iterations", "at least 1", p.max_iterations >= 1);
    r(
        "plan.time_budget_ms",
        "milliseconds, at least 1",
        p.time_budget_ms.is_none_or(|t| t >= 1),
    );
    r(
        "plan.max_near_radius_m",
        "metres, > 0 and finite",
        pos(p.max_near_radius_m),
    );
    r("plan.dedup_m", "metres, >= 0 and finite", nonneg(p.dedup_m));
    r(
        "plan.max_escape_m",
        "metres, >= 0 and finite",
        nonneg(p.max_escape_m),
    );
    r(
        "plan.guide_bias",
        "a probability, >= 0 and < 1",
        (0.0..1.0).contains(&p.guide_bias) && p.guide_bias + p.goal_bias < 1.0,
    );
    r(
        "plan.unknown_cost",
        "extra cost per metre through unknown space, >= 0 and finite",
        nonneg(p.unknown_cost),
    );
}

/// The top level's rules.
fn top_rules(c: &Config, r: &mut impl FnMut(&str, &'static str, bool)) {
    r(
        "inflation_m",
        "metres, >= 0 and finite",
        nonneg(c.inflation_m),
    );
}
