//! The filter adapter: every command through the CBF filter on the latest version's filter
//! world, whose number the command records; nothing moves before the first version.

use super::*;

/// The CBF filter on the latest version's filter world (the map as seen, at the inflation).
pub(super) struct LiveFilter {
    pub(super) shared: Arc<Mutex<Shared>>,
    pub(super) cfg: pipeline::plan::filter::FilterConfig,
}

impl LiveFilter {
    /// The filter at the walk's speed.
    pub(super) fn new(shared: Arc<Mutex<Shared>>, speed_mps: f64) -> Self {
        LiveFilter {
            shared,
            cfg: pipeline::plan::filter::FilterConfig {
                v_max: speed_mps.max(0.05),
                ..Default::default()
            },
        }
    }
}

impl SafetyFilter for LiveFilter {
    fn filter(
        &self,
        pose: Pose2,
        current: Option<digit_bridge::protocol::Velocity2>,
        v: f64,
        omega: f64,
    ) -> Command {
        let version = self
            .shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .version
            .clone();
        let Some(version) = version else {
            // No map yet: nothing moves.
            return Command {
                v: 0.0,
                omega: 0.0,
                active: 0,
                min_h: None,
                map_version: 0,
            };
        };
        let world = version.filter.world();
        // The live map is in `world` itself.
        let cbf = super::super::CbfFilter {
            filter: pipeline::plan::filter::SafetyFilter::new(&world, self.cfg.clone()),
            world_from_map: super::super::WorldFromMap::default(),
        };
        let command = Command {
            map_version: version.number,
            ..cbf.filter(pose, current, v, omega)
        };
        let mut sh = self
            .shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if v > HELD_ASKED_MPS && command.v.abs() < HELD_ASKED_MPS / 5.0 {
            let now = std::time::Instant::now();
            sh.held
                .get_or_insert(FilterHeld {
                    since: now,
                    last: now,
                    said: false,
                })
                .last = now;
        } else {
            sh.held = None;
        }
        command
    }
}
