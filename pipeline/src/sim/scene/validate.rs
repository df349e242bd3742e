//! A scene's rules, one method a section (room, dynamic obstacles, obstacles, trajectory,
//! sensors, planning, recording): each names the key it refuses and why.

use super::*;

impl Scene {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        self.validate_room()?;
        self.validate_dynamic()?;
        self.validate_people()?;
        self.validate_obstacles()?;
        self.validate_trajectory()?;
        self.validate_sensors()?;
        self.validate_planning()?;
        self.validate_recording()?;
        Ok(())
    }

    /// Validates the room.
    fn validate_room(&self) -> Result<(), SceneError> {
        let r = &self.room;
        if !(r.max[0] > r.min[0] && r.max[1] > r.min[1]) {
            return Err(invalid("room.max", "must exceed room.min on both axes"));
        }
        if !(r.wall_height_m > 0.0 && r.wall_thickness_m > 0.0) {
            return Err(invalid(
                "room",
                "wall height and thickness must be positive",
            ));
        }
        Ok(())
    }

    /// Validates the `[[people]]`.
    fn validate_people(&self) -> Result<(), SceneError> {
        for (i, p) in self.people.iter().enumerate() {
            let key = format!("people[{i}]");
            let n = p.path.len();
            if n == 0 || !p.path.iter().flatten().all(|x| x.is_finite()) {
                return Err(invalid(
                    format!("{key}.path"),
                    "give at least one waypoint, every coordinate finite",
                ));
            }
            for (k, v) in [("radius", p.radius), ("height", p.height)] {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(invalid(format!("{key}.{k}"), "must be positive and finite"));
                }
            }
            let legs = n - 1;
            let speeds = match &p.speed {
                Speed::All(v) => vec![*v],
                Speed::Legs(v) if v.len() == legs => v.clone(),
                Speed::Legs(v) => {
                    return Err(invalid(
                        format!("{key}.speed"),
                        format!("one speed, or one per leg ({legs}), not {}", v.len()),
                    ));
                }
            };
            if !speeds.iter().all(|v| *v > 0.0 && v.is_finite()) {
                return Err(invalid(
                    format!("{key}.speed"),
                    "must be positive and finite (m/s)",
                ));
            }
            if !(p.stand_s.is_empty() || p.stand_s.len() == n) {
                return Err(invalid(
                    format!("{key}.stand_s"),
                    format!("one per waypoint ({n}), or none, not {}", p.stand_s.len()),
                ));
            }
            if !p.stand_s.iter().all(|v| *v >= 0.0 && v.is_finite()) {
                return Err(invalid(format!("{key}.stand_s"), "must be >= 0 and finite"));
            }
            appearing(&key, p.appear_at_s, p.appear_within_m, None)?;
        }
        Ok(())
    }

    /// Validates the `[[dynamic]]` obstacles.
    fn validate_dynamic(&self) -> Result<(), SceneError> {
        for (i, d) in self.dynamic.iter().enumerate() {
            let key = format!("dynamic[{i}]");
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            if !(d.size[0] > 0.0 && d.size[1] > 0.0 && finite(&d.size)) {
                return Err(invalid(format!("{key}.size"), "must be positive"));
            }
            if !(finite(&d.center) && finite(&d.velocity) && d.z[1] > d.z[0] && finite(&d.z)) {
                return Err(invalid(
                    key,
                    "center, velocity and z must be finite, z rising",
                ));
            }
            appearing(&key, d.appear_at_s, d.appear_within_m, d.vanish_after_s)?;
        }
        Ok(())
    }

    /// Validates the `[[obstacles]]`.
    fn validate_obstacles(&self) -> Result<(), SceneError> {
        for (i, o) in self.obstacles.iter().enumerate() {
            let key = format!("obstacles[{i}]");
            let z = match o {
                Obstacle::Box { size, .. } if !(size[0] > 0.0 && size[1] > 0.0) => {
                    return Err(invalid(format!("{key}.size"), "must be positive"));
                }
                Obstacle::Cylinder { radius, .. } if !(*radius > 0.0) => {
                    return Err(invalid(format!("{key}.radius"), "must be positive"));
                }
                Obstacle::Polygon { points, .. } => {
                    geom::check_simple(points)
                        .map_err(|m| invalid(format!("{key}.points"), m.to_string()))?;
                    None
                }
                Obstacle::Box { z, .. } | Obstacle::Cylinder { z, .. } => Some(z),
                Obstacle::Table {
                    size,
                    height,
                    top_thickness,
                    leg_width,
                    ..
                } => {
                    if !(size[0] > 2.0 * leg_width && size[1] > 2.0 * leg_width && *leg_width > 0.0)
                    {
                        return Err(invalid(
                            format!("{key}.size"),
                            "must be positive and wider than two legs",
                        ));
                    }
                    if !(*height > *top_thickness && *top_thickness > 0.0) {
                        return Err(invalid(
                            format!("{key}.height"),
                            "must exceed top_thickness > 0",
                        ));
                    }
                    None
                }
                Obstacle::Chair {
                    seat,
                    seat_height,
                    back_height,
                    leg_width,
                    ..
                } => {
                    if !(seat[0] > 2.0 * leg_width && seat[1] > 2.0 * leg_width && *leg_width > 0.0)
                    {
                        return Err(invalid(
                            format!("{key}.seat"),
                            "must be positive and wider than two legs",
                        ));
                    }
                    if !(*back_height > *seat_height && *seat_height > 0.05) {
                        return Err(invalid(
                            format!("{key}.back_height"),
                            "must exceed seat_height > 0.05",
                        ));
                    }
                    None
                }
            };
            if let Some(z) = z
                && !(z[1] > z[0] && z[0] >= 0.0)
            {
                return Err(invalid(format!("{key}.z"), "needs 0 <= bottom < top"));
            }
            if let Obstacle::Polygon { z, .. } = o
                && !(z[1] > z[0] && z[0] >= 0.0)
            {
                return Err(invalid(format!("{key}.z"), "needs 0 <= bottom < top"));
            }
        }
        Ok(())
    }

    /// Validates the trajectory.
    fn validate_trajectory(&self) -> Result<(), SceneError> {
        let t = &self.trajectory;
        if t.poses.is_empty() {
            return Err(invalid("trajectory.poses", "needs at least one pose"));
        }
        if t.poses.iter().flatten().any(|v| !v.is_finite()) {
            return Err(invalid(
                "trajectory.poses",
                "holds a value that is not finite",
            ));
        }
        if let Some(k) = t.poses.windows(2).position(|w| !(w[1][0] > w[0][0])) {
            return Err(invalid(
                format!("trajectory.poses[{}]", k + 1),
                "times must increase strictly",
            ));
        }
        if t.poses[0][0] < 0.0 {
            return Err(invalid("trajectory.poses[0]", "time must be >= 0"));
        }
        Ok(())
    }

    /// Validates the sensors.
    fn validate_sensors(&self) -> Result<(), SceneError> {
        if self.sensors.is_empty() {
            return Err(invalid("sensors", "needs at least one sensor"));
        }
        let mut topics = std::collections::BTreeSet::new();
        for (i, s) in self.sensors.iter().enumerate() {
            let key = format!("sensors[{i}]");
            if !topics.insert(s.topic()) {
                return Err(invalid(
                    format!("{key}.topic"),
                    format!("`{}` is used twice", s.topic()),
                ));
            }
            if s.frame_id().is_empty() || s.frame_id() == "map" || s.frame_id() == "base_link" {
                return Err(invalid(
                    format!("{key}.frame_id"),
                    "must name a frame of its own",
                ));
            }
            let (min, max) = match s {
                Sensor::Vlp16 {
                    min_range_m,
                    max_range_m,
                    azimuth_step_deg,
                    ..
                } => {
                    if !(*azimuth_step_deg >= 0.01 && *azimuth_step_deg <= 10.0) {
                        return Err(invalid(
                            format!("{key}.azimuth_step_deg"),
                            "must be in [0.01, 10]",
                        ));
                    }
                    (min_range_m, max_range_m)
                }
                Sensor::Depth {
                    width,
                    height,
                    hfov_deg,
                    vfov_deg,
                    min_range_m,
                    max_range_m,
                    ..
                } => {
                    if *width == 0 || *height == 0 || *width > 4096 || *height > 4096 {
                        return Err(invalid(
                            format!("{key}.width"),
                            "image size must be 1..=4096",
                        ));
                    }
                    if !(*hfov_deg > 1.0
                        && *hfov_deg < 170.0
                        && *vfov_deg > 1.0
                        && *vfov_deg < 170.0)
                    {
                        return Err(invalid(
                            format!("{key}.hfov_deg"),
                            "fields of view must lie in (1, 170) degrees",
                        ));
                    }
                    (min_range_m, max_range_m)
                }
            };
            if !(*max > *min && *min >= 0.0) {
                return Err(invalid(
                    format!("{key}.max_range_m"),
                    "needs 0 <= min_range_m < max_range_m",
                ));
            }
        }
        Ok(())
    }

    /// Validates the start and goal.
    fn validate_planning(&self) -> Result<(), SceneError> {
        for (key, p) in [
            ("planning.start", &self.planning.start),
            ("planning.goal", &self.planning.goal),
        ] {
            if !(p.len() == 2 || p.len() == 3) || p.iter().any(|v| !v.is_finite()) {
                return Err(invalid(key, "must be [x, y] or [x, y, theta], finite"));
            }
        }
        Ok(())
    }

    /// Validates the recording's settings.
    fn validate_recording(&self) -> Result<(), SceneError> {
        let rec = &self.recording;
        if rec.lidar_sweeps > 1000 || rec.depth_frames > 1000 {
            return Err(invalid(
                "recording",
                "at most 1000 sweeps or frames per sensor",
            ));
        }
        if !(rec.tf_rate_hz > 0.0 && rec.tf_rate_hz <= 1000.0) {
            return Err(invalid("recording.tf_rate_hz", "must lie in (0, 1000]"));
        }
        if rec.odom_drift.iter().any(|v| !(v.abs() <= 1.0)) {
            return Err(invalid(
                "recording.odom_drift",
                "each of [x m/s, y m/s, yaw rad/s] must be finite and at most 1 in size",
            ));
        }
        if !(rec.gt_resolution_m >= 0.005) {
            return Err(invalid(
                "recording.gt_resolution_m",
                "must be at least 0.005",
            ));
        }
        Ok(())
    }
}

/// When something that moves (`key`) appears and vanishes: each time given >= 0 and finite,
/// and a way to appear.
fn appearing(
    key: &str,
    at_s: Option<f64>,
    within_m: Option<f64>,
    vanish_after_s: Option<f64>,
) -> Result<(), SceneError> {
    for (k, v) in [
        ("appear_at_s", at_s),
        ("appear_within_m", within_m),
        ("vanish_after_s", vanish_after_s),
    ] {
        if v.is_some_and(|v| !(v >= 0.0 && v.is_finite())) {
            return Err(invalid(format!("{key}.{k}"), "must be >= 0 and finite"));
        }
    }
    if at_s.is_none() && within_m.is_none() {
        return Err(invalid(key, "give appear_at_s or appear_within_m"));
    }
    Ok(())
}
