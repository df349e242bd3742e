//! Every stage's settings in one TOML-readable struct, checked once where they enter: a bad
//! value is refused before any work or output, with the key that holds it and why.

use crate::{barrier, grid, ground, ingest, plan};

mod rules;
use rules::rules;

/// Every stage's settings; a TOML file with any subset of these sections and keys overrides
/// the defaults (unknown keys are refused, naming key and line).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub ingest: ingest::IngestConfig,
    pub ground: ground::GroundConfig,
    pub grid: grid::GridConfig,
    pub barrier: barrier::BarrierConfig,
    pub plan: plan::PlanConfig,
    pub robot: RobotConfig,
    /// Robot radius plus safety distance (0.25 + 0.15 m).
    pub inflation_m: f64,
}

/// The robot: what it may be asked for (the planner's and the follower's speeds are checked
/// against these; a cap chosen for walking among people, not Digit's top speed), and how its
/// own obstacle avoidance is set.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The fastest walk any command may ask for (m/s).
    pub max_speed_mps: f64,
    /// The fastest turn any command may ask for (rad/s).
    pub max_turn_rps: f64,
    /// Digit's own obstacle avoidance (`mobility-parameters.avoid-obstacles`), a second layer
    /// under the CBF filter: on unless set false. Agility's manual: "Disabling
    /// avoid-obstacles is not advised and can lead to unsafe behavior. Only expert users that
    /// have a good reason to disable avoid-obstacles should do so."
    pub avoid_obstacles: bool,
    /// The distance Digit's avoidance keeps from obstacles (`obstacle-threshold`, m, sent with
    /// every motion). `grid.robot_radius_m` plus this must not exceed `inflation_m`, or the
    /// robot's own avoidance would stop the walks the planner plans. Unset: 0.1 m, less
    /// where the inflation leaves less room (see [`Config::obstacle_threshold_m`]).
    pub obstacle_threshold_m: Option<f64>,
}

/// The room the default obstacle threshold leaves between the robot's avoidance and the
/// planner's inflation, for pose noise and sway (m).
const THRESHOLD_SLACK_M: f64 = 0.05;

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            max_speed_mps: 1.0,
            max_turn_rps: 1.0,
            avoid_obstacles: true,
            obstacle_threshold_m: None,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            ingest: Default::default(),
            ground: Default::default(),
            grid: Default::default(),
            barrier: Default::default(),
            plan: Default::default(),
            robot: Default::default(),
            inflation_m: 0.4,
        }
    }
}

/// A config value that cannot be used: its dotted key (`grid.resolution_m`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {why}")]
pub struct ConfigError {
    pub key: String,
    pub why: String,
}

/// The value at a dotted key (`ingest.sensors[0].topic`), as TOML, for messages.
fn value_at(c: &Config, key: &str) -> String {
    let Ok(mut v) = toml::Value::try_from(c) else {
        return "?".into();
    };
    for part in key.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        v = match v.get(name) {
            Some(x) => x.clone(),
            None => return "none".into(),
        };
        if let Some(i) = index {
            v = match v.get(i) {
                Some(x) => x.clone(),
                None => return "none".into(),
            };
        }
    }
    v.to_string()
}

impl Config {
    /// Parses TOML over the defaults and checks every value.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        Self::from_toml_over(&Config::default(), text)
    }

    /// The obstacle threshold Digit's own avoidance is sent: `robot.obstacle_threshold_m`, or
    /// unset 0.1 m, less where the inflation leaves less room beyond the robot's radius
    /// (keeping 5 cm for pose noise and sway), never below 0.
    pub fn obstacle_threshold_m(&self) -> f64 {
        self.robot.obstacle_threshold_m.unwrap_or_else(|| {
            (self.inflation_m - self.grid.robot_radius_m - THRESHOLD_SLACK_M).clamp(0.0, 0.1)
        })
    }

    /// The preset `name`: `default`, or `paper` (the paper's Table I/II planner values).
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        match name {
            "default" => Ok(Config::default()),
            "paper" => Ok(Config {
                plan: plan::PlanConfig::paper(),
                ..Config::default()
            }),
            other => Err(ConfigError {
                key: "--preset".into(),
                why: format!("unknown preset `{other}` (presets: default, paper)"),
            }),
        }
    }

    /// The preset a config file names as its base (`preset = "paper"` at the top), if any.
    pub fn file_preset(text: &str) -> Result<Option<String>, ConfigError> {
        let file: toml::Table = toml::from_str(text).map_err(|e| parse_error(text, &e))?;
        match file.get("preset") {
            None => Ok(None),
            Some(toml::Value::String(name)) => Config::preset(name).map(|_| Some(name.clone())),
            Some(other) => Err(ConfigError {
                key: "preset".into(),
                why: format!("must be a preset's name (default, paper), got {other}"),
            }),
        }
    }

    /// Parses TOML over `base` (a preset), key by key, and checks every value: a key the file
    /// does not hold keeps the base's value, unset (`None`) ones included. A top-level
    /// `preset` key names the base; the caller resolves it ([`Config::file_preset`]).
    pub fn from_toml_over(base: &Config, text: &str) -> Result<Self, ConfigError> {
        let mut file: toml::Table = toml::from_str(text).map_err(|e| parse_error(text, &e))?;
        file.remove("preset");
        let text = &without_preset(text);
        let mut merged = toml::Table::try_from(base).map_err(|e| ConfigError {
            key: "config".into(),
            why: e.to_string(),
        })?;
        merge(&mut merged, file.clone());
        let merged = toml::to_string(&merged).map_err(|e| ConfigError {
            key: "config".into(),
            why: e.to_string(),
        })?;
        let c: Config = toml::from_str(&merged).map_err(|e| {
            // Report against the user's text where the key is found there.
            match toml::from_str::<Config>(text) {
                Err(e2) => parse_error(text, &e2),
                Ok(_) => parse_error(&merged, &e),
            }
        })?;
        c.validate()?;
        let c = keep_unset(base, &file, c)?;
        c.validate()?;
        Ok(c)
    }

    /// Every value checked: the first bad one named with its key, its value and what it must be.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match rules(self).into_iter().find(|r| !r.ok) {
            None => Ok(()),
            Some(r) => Err(ConfigError {
                why: format!("must be {}, got {}", r.want, value_at(self, &r.key)),
                key: r.key,
            }),
        }
    }

    /// The config as TOML, each key preceded by what a good value is.
    pub fn to_commented_toml(&self) -> String {
        self.to_commented_toml_for(None)
    }

    /// The config as TOML (`digit-planner config`), each key preceded by what a good value is;
    /// a key the config leaves unset is a commented line in its section; with `preset`, a
    /// `preset = "NAME"` line names the base, so the file reads back as exactly this config.
    pub fn to_commented_toml_for(&self, preset: Option<&str>) -> String {
        let wants: std::collections::HashMap<String, &'static str> =
            rules(self).into_iter().map(|r| (r.key, r.want)).collect();
        let text = toml::to_string_pretty(self).unwrap_or_default();
        let mut out = String::from(
            "# digit-planner config: every key with its value; a file may hold any subset.\n",
        );
        if let Some(p) = preset {
            out.push_str(&format!(
                "# The base the keys below are read over (a key the file leaves out keeps its value).\npreset = \"{p}\"\n"
            ));
        }
        let unset = unset_keys(self);
        let unset_in = |section: &str| -> String {
            unset
                .iter()
                .filter(|(s, _)| s == section)
                .map(|(_, k)| format!("# {k}: unset (a value here sets it)\n"))
                .collect()
        };
        let mut section = String::new();
        for line in text.lines() {
            let t = line.trim();
            if t.starts_with('[') {
                section = t.trim_matches(|c| c == '[' || c == ']').to_string();
                out.push('\n');
                out.push_str(line);
                out.push('\n');
                out.push_str(&unset_in(&section));
                continue;
            } else if let Some((k, _)) = t.split_once(" = ") {
                let key = if section.is_empty() {
                    k.to_string()
                } else {
                    format!("{section}.{k}")
                };
                if let Some(w) = wants.get(&key) {
                    out.push_str(&format!("# {w}\n"));
                }
            }
            out.push_str(line);
            out.push('\n');
        }
        out.push_str(
            "\n# Optional keys, unset by default: ingest.planning_frame, ingest.base_frame, ingest.depth_voxel_m,\n\
             # ingest.live_point_step_m,\n\
             # ingest.lidar_sigma_m, ingest.depth_sigma_per_m2,\n\
             # ground.prior_floor_z_m, ground.base_height_m,\n\
             # grid.extents = [[x0, y0], [x1, y1]], plan.time_budget_ms; per-topic sensor rules:\n\
             # [[ingest.sensors]]\n# topic = \"/lidar/points\"\n# kind = \"lidar\"   # or \"depth\"\n# max_range_m = 12.0\n# min_range_m = 0.3\n",
        );
        out
    }
}

/// The keys `c` leaves unset (`None`), as (section, key); the top level is section "".
fn unset_keys(c: &Config) -> Vec<(String, String)> {
    let Ok(serde_json::Value::Object(top)) = serde_json::to_value(c) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (k, v) in &top {
        match v {
            serde_json::Value::Null => out.push((String::new(), k.clone())),
            serde_json::Value::Object(m) => {
                for (kk, vv) in m {
                    if vv.is_null() {
                        out.push((k.clone(), kk.clone()));
                    }
                }
            }
            _ => {}
        }
    }
    out
}

/// `text` with its top-level `preset = ...` line blanked (same length, so that error offsets
/// still point into the user's text).
fn without_preset(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut top = true;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        if t.starts_with('[') {
            top = false;
        }
        let is_preset = top
            && t.strip_prefix("preset")
                .is_some_and(|r| r.trim_start().starts_with('='));
        if is_preset {
            out.extend(line.chars().map(|c| if c == '\n' { '\n' } else { ' ' }));
        } else {
            out.push_str(line);
        }
    }
    out
}

/// Keys the base leaves unset and the file does not mention stay unset in `c`: TOML has no
/// null, so the merged table lacks them and serde's defaults would set them again.
fn keep_unset(base: &Config, file: &toml::Table, c: Config) -> Result<Config, ConfigError> {
    fn walk(base: &serde_json::Value, file: Option<&toml::Table>, out: &mut serde_json::Value) {
        let (serde_json::Value::Object(b), serde_json::Value::Object(o)) = (base, out) else {
            return;
        };
        for (k, bv) in b {
            let in_file = file.and_then(|f| f.get(k));
            match bv {
                serde_json::Value::Null if in_file.is_none() => {
                    o.insert(k.clone(), serde_json::Value::Null);
                }
                serde_json::Value::Object(_) => {
                    if let Some(ov) = o.get_mut(k) {
                        walk(bv, in_file.and_then(toml::Value::as_table), ov);
                    }
                }
                _ => {}
            }
        }
    }
    let internal = |e: serde_json::Error| ConfigError {
        key: "config".into(),
        why: e.to_string(),
    };
    let b = serde_json::to_value(base).map_err(internal)?;
    let mut out = serde_json::to_value(&c).map_err(internal)?;
    walk(&b, Some(file), &mut out);
    serde_json::from_value(out).map_err(internal)
}

/// `over`'s keys put into `base`, tables merged key by key.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn parse_error(text: &str, e: &toml::de::Error) -> ConfigError {
    let key = e.span().and_then(|s| text.get(..s.start)).map_or_else(
        || "config".to_string(),
        |before| key_before(text, before.len()),
    );
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
    ConfigError {
        key,
        why: match line {
            Some(l) => format!("{} (line {l})", e.message()),
            None => e.message().to_string(),
        },
    }
}

/// The dotted key of the `key = value` line holding byte `at` of `text` (or `config`).
fn key_before(text: &str, at: usize) -> String {
    let mut section = String::new();
    let mut key = String::new();
    let mut pos = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if t.starts_with('[') {
            section = t.trim_matches(|c| c == '[' || c == ']').to_string();
            key.clear();
        } else if let Some((k, _)) = t.split_once('=') {
            key = k.trim().to_string();
        }
        pos += line.len();
        if pos > at {
            break;
        }
    }
    match (section.is_empty(), key.is_empty()) {
        (_, true) if section.is_empty() => "config".into(),
        (_, true) => section,
        (true, false) => key,
        (false, false) => format!("{section}.{key}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every leaf of a config as (dotted key, value), unset ones as null.
    fn leaves(c: &Config) -> Vec<(String, serde_json::Value)> {
        fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
            match v {
                serde_json::Value::Object(m) => {
                    for (k, vv) in m {
                        let key = if prefix.is_empty() {
                            k.clone()
                        } else {
                            format!("{prefix}.{k}")
                        };
                        walk(&key, vv, out);
                    }
                }
                other => out.push((prefix.to_string(), other.clone())),
            }
        }
        let mut out = Vec::new();
        walk("", &serde_json::to_value(c).unwrap(), &mut out);
        out
    }

    /// Layers go key by key: over the paper preset, a file that sets one key changes that key
    /// only; every other key keeps the preset's value, unset ones (the guide) included.
    #[test]
    fn a_preset_value_survives_a_file_that_does_not_mention_it() {
        let paper = Config::preset("paper").unwrap();
        assert!(paper.plan.guide_after_iterations.is_none());
        let base = leaves(&paper);
        for (file, set) in [
            ("inflation_m = 0.45", "inflation_m"),
            ("[grid]\nresolution_m = 0.1", "grid.resolution_m"),
            ("[plan]\nk0 = 5.0", "plan.k0"),
            ("", ""),
        ] {
            let got = leaves(&Config::from_toml_over(&paper, file).unwrap());
            assert_eq!(got.len(), base.len(), "{file}");
            for ((k, want), (k2, v)) in base.iter().zip(&got) {
                assert_eq!(k, k2);
                if k != set {
                    assert_eq!(v, want, "`{k}` after a file holding `{file}`");
                } else {
                    assert_ne!(v, want, "`{k}` is the file's");
                }
            }
        }
        // A file may set an unset key, and it holds.
        let c = Config::from_toml_over(&paper, "[plan]\nguide_after_iterations = 300").unwrap();
        assert_eq!(c.plan.guide_after_iterations, Some(300));
    }

    /// `digit-planner config --preset P` prints every key (unset ones as comments) and a
    /// `preset` line, and the file reads back as exactly the preset.
    #[test]
    fn a_printed_preset_reads_back_as_itself() {
        for name in ["default", "paper"] {
            let preset = Config::preset(name).unwrap();
            let text = preset.to_commented_toml_for(Some(name));
            assert_eq!(Config::file_preset(&text).unwrap().as_deref(), Some(name));
            let back = Config::from_toml_over(&Config::preset(name).unwrap(), &text).unwrap();
            assert_eq!(leaves(&back), leaves(&preset), "{name}");
            // Every set key is printed; every unset one is a commented line in its section.
            for (k, v) in leaves(&preset) {
                let last = k.rsplit('.').next().unwrap();
                if v.is_null() {
                    assert!(text.contains(&format!("# {last}: unset")), "{name}: {k}");
                } else if !k.contains("sensors") {
                    assert!(text.contains(&format!("{last} = ")), "{name}: {k}");
                }
            }
        }
        let paper = Config::preset("paper")
            .unwrap()
            .to_commented_toml_for(Some("paper"));
        assert!(paper.contains("# guide_after_iterations: unset"), "{paper}");
        // A bad preset line is named.
        let e = Config::file_preset("preset = \"fast\"").unwrap_err();
        assert!(e.why.contains("unknown preset `fast`"), "{e}");
        let e = Config::file_preset("preset = 3").unwrap_err();
        assert_eq!(e.key, "preset");
        // A preset line does not upset the error's key and line for the rest.
        let e =
            Config::from_toml_over(&Config::default(), "preset = \"paper\"\n[plan]\nk0 = \"x\"")
                .unwrap_err();
        assert!(
            e.key.starts_with("plan.k0") && e.why.contains("line 3"),
            "{e:?}"
        );
    }

    #[test]
    fn the_defaults_and_the_paper_preset_pass() {
        Config::default().validate().unwrap();
        Config::preset("paper").unwrap().validate().unwrap();
    }

    /// A bad value for every key the rules check: each is refused and named.
    #[test]
    fn every_bad_value_is_refused_with_its_key() {
        let cases: &[(&str, &str)] = &[
            ("ingest.planning_frame", "[ingest]\nplanning_frame = \" \""),
            ("ingest.base_frame", "[ingest]\nbase_frame = \"\""),
            ("ingest.topics", "[ingest]\ntopics = [\"\"]"),
            ("ingest.tf_tolerance_s", "[ingest]\ntf_tolerance_s = 0.0"),
            (
                "ingest.max_pending_clouds",
                "[ingest]\nmax_pending_clouds = 0",
            ),
            (
                "ingest.lidar_max_range_m",
                "[ingest]\nlidar_max_range_m = nan",
            ),
            (
                "ingest.depth_max_range_m",
                "[ingest]\ndepth_max_range_m = -1.0",
            ),
            ("ingest.lidar_sigma_m", "[ingest]\nlidar_sigma_m = inf"),
            (
                "ingest.depth_sigma_per_m2",
                "[ingest]\ndepth_sigma_per_m2 = -0.1",
            ),
            (
                "ingest.sensors[0].topic",
                "[[ingest.sensors]]\ntopic = \"\"",
            ),
            (
                "ingest.sensors[0].max_range_m",
                "[[ingest.sensors]]\ntopic = \"/a\"\nmax_range_m = inf",
            ),
            (
                "ingest.sensors[0].min_range_m",
                "[[ingest.sensors]]\ntopic = \"/a\"\nmax_range_m = 2.0\nmin_range_m = 3.0",
            ),
            ("ground.max_tilt_deg", "[ground]\nmax_tilt_deg = 90.0"),
            (
                "ground.inlier_threshold_m",
                "[ground]\ninlier_threshold_m = 0.0",
            ),
            (
                "ground.ground_tolerance_m",
                "[ground]\nground_tolerance_m = -0.1",
            ),
            ("ground.prior_floor_z_m", "[ground]\nprior_floor_z_m = nan"),
            ("ground.base_height_m", "[ground]\nbase_height_m = -0.95"),
            (
                "ground.prior_tolerance_m",
                "[ground]\nprior_tolerance_m = 0.0",
            ),
            (
                "ground.min_drop_below_sensor_m",
                "[ground]\nmin_drop_below_sensor_m = -0.5",
            ),
            (
                "ground.no_tf_max_tilt_deg",
                "[ground]\nno_tf_max_tilt_deg = 0.0",
            ),
            ("ground.max_iterations", "[ground]\nmax_iterations = 0"),
            ("ground.confidence", "[ground]\nconfidence = 1.0"),
            ("ground.score_subsample", "[ground]\nscore_subsample = 1"),
            ("ground.min_inliers", "[ground]\nmin_inliers = 2"),
            ("grid.resolution_m", "[grid]\nresolution_m = 0.0"),
            ("grid.resolution_m", "[grid]\nresolution_m = -0.05"),
            ("grid.band_m", "[grid]\nband_m = [1.8, 0.05]"),
            ("grid.forget_voxel_m", "[grid]\nforget_voxel_m = 0.0"),
            ("ingest.depth_voxel_m", "[ingest]\ndepth_voxel_m = -0.05"),
            ("grid.live_extent_m", "[grid]\nlive_extent_m = 0"),
            ("ingest.depth_voxel_m", "[ingest]\ndepth_voxel_m = nan"),
            (
                "ingest.live_point_step_m",
                "[ingest]\nlive_point_step_m = 0.05",
            ),
            ("grid.band_m", "[grid]\nband_m = [0.05, nan]"),
            ("grid.clearing_height_m", "[grid]\nclearing_height_m = 0.0"),
            ("grid.min_hits", "[grid]\nmin_hits = 0"),
            ("grid.robot_radius_m", "[grid]\nrobot_radius_m = -0.25"),
            ("grid.extents", "[grid]\nextents = [[1.0, 0.0], [0.0, 1.0]]"),
            ("grid.max_cells", "[grid]\nmax_cells = 0"),
            ("barrier.degree", "[barrier]\ndegree = 9"),
            ("barrier.degree", "[barrier]\ndegree = 1"),
            ("barrier.lambda", "[barrier]\nlambda = -1.0"),
            ("barrier.margin_m", "[barrier]\nmargin_m = 0.0"),
            ("barrier.strip_m", "[barrier]\nstrip_m = -0.1"),
            ("barrier.strip_exempt_m", "[barrier]\nstrip_exempt_m = nan"),
            (
                "barrier.occupied_weight",
                "[barrier]\noccupied_weight = 0.0",
            ),
            ("barrier.min_window_m", "[barrier]\nmin_window_m = 0.0"),
            ("barrier.max_window_m", "[barrier]\nmax_window_m = 0.2"),
            (
                "barrier.max_false_unsafe",
                "[barrier]\nmax_false_unsafe = 1.5",
            ),
            ("barrier.offset_margin", "[barrier]\noffset_margin = -1e-3"),
            ("barrier.refit_factor", "[barrier]\nrefit_factor = 1.0"),
            (
                "barrier.refit_iterations",
                "[barrier]\nrefit_iterations = 0",
            ),
            ("plan.v_mps", "[plan]\nv_mps = 0.0"),
            ("plan.v_mps", "[plan]\nv_mps = 1.5"),
            ("plan.omega_max", "[robot]\nmax_turn_rps = 0.5"),
            ("robot.max_speed_mps", "[robot]\nmax_speed_mps = 0.0"),
            ("robot.max_turn_rps", "[robot]\nmax_turn_rps = nan"),
            (
                "robot.obstacle_threshold_m",
                "[robot]\nobstacle_threshold_m = -0.1",
            ),
            // 0.25 + 0.2 > 0.4: the robot's avoidance would stop the planner's walks.
            (
                "robot.obstacle_threshold_m",
                "[robot]\nobstacle_threshold_m = 0.2",
            ),
            ("ground.seed", "[ground]\nseed = -1"),
            ("plan.dt_s", "[plan]\ndt_s = -0.5"),
            ("plan.steps", "[plan]\nsteps = 0"),
            ("plan.omega_max", "[plan]\nomega_max = inf"),
            ("plan.u_ref", "[plan]\nu_ref = 2.0"),
            ("plan.k0", "[plan]\nk0 = 0.0"),
            ("plan.k1", "[plan]\nk1 = -4.0"),
            ("plan.goal_bias", "[plan]\ngoal_bias = 1.0"),
            ("plan.goal_tolerance_m", "[plan]\ngoal_tolerance_m = 0.0"),
            ("plan.max_iterations", "[plan]\nmax_iterations = 0"),
            ("plan.time_budget_ms", "[plan]\ntime_budget_ms = 0"),
            ("plan.max_near_radius_m", "[plan]\nmax_near_radius_m = 0.0"),
            ("plan.dedup_m", "[plan]\ndedup_m = -0.01"),
            ("plan.max_escape_m", "[plan]\nmax_escape_m = nan"),
            ("plan.guide_bias", "[plan]\nguide_bias = 0.99"),
            ("plan.unknown_cost", "[plan]\nunknown_cost = -1.0"),
            ("grid.age_obstacles_s", "[grid]\nage_obstacles_s = 0.0"),
            ("grid.age_movers_s", "[grid]\nage_movers_s = -3.0"),
            ("grid.age_free_s", "[grid]\nage_free_s = inf"),
            ("inflation_m", "inflation_m = -0.1"),
            ("inflation_m", "inflation_m = nan"),
            // Not a value rule: a wrong type and an unknown key are named too.
            ("grid.resolution_m", "[grid]\nresolution_m = \"fine\""),
            ("grid.resolutoin_m", "[grid]\nresolutoin_m = 0.05"),
        ];
        for (key, text) in cases {
            let e = Config::from_toml(text).expect_err(text);
            assert_eq!(&e.key, key, "{text}: {e}");
        }
        // Every rule has a case (the sensor rules need a [[ingest.sensors]] entry).
        let mut c = Config::default();
        c.ingest.sensors.push(Default::default());
        for r in rules(&c) {
            assert!(
                cases.iter().any(|(k, _)| *k == r.key),
                "no bad-value case for `{}`",
                r.key
            );
        }
    }

    #[test]
    fn the_commented_default_reads_back_as_the_default() {
        let text = Config::default().to_commented_toml();
        assert!(text.contains("# metres per cell"), "{text}");
        let back = Config::from_toml(&text).unwrap();
        assert_eq!(
            toml::to_string(&back).unwrap(),
            toml::to_string(&Config::default()).unwrap()
        );
    }

    /// The threshold's bound holds only while Digit's own avoidance is on.
    #[test]
    fn the_obstacle_threshold_is_bounded_by_the_inflation_only_with_avoidance_on() {
        let c = Config::from_toml("[robot]\navoid_obstacles = false\nobstacle_threshold_m = 0.2")
            .unwrap();
        assert!(!c.robot.avoid_obstacles);
        let c =
            Config::from_toml("inflation_m = 0.5\n[robot]\nobstacle_threshold_m = 0.25").unwrap();
        assert_eq!(c.obstacle_threshold_m(), 0.25);
        assert!(Config::default().robot.avoid_obstacles, "on by default");
        // Unset, it follows the room the inflation leaves, never past 0.1 m.
        assert_eq!(Config::default().obstacle_threshold_m(), 0.1);
        let c = Config::from_toml("inflation_m = 0.35").unwrap();
        assert!((c.obstacle_threshold_m() - 0.05).abs() < 1e-12);
        let c = Config::from_toml("inflation_m = 0.2").unwrap();
        assert_eq!(c.obstacle_threshold_m(), 0.0);
    }
}
