//! The planning frame: when a cloud's transform can no longer improve, and which frame to
//! plan in, chosen once at the first cloud (see the module's `# Frames`).

use super::{Frames, State, TfTree};

/// How long past a cloud's stamp the transforms must run before the planning frame is chosen
/// without `map` in sight.
const FRAME_WAIT_NS: u64 = 1_000_000_000;

impl State<'_> {
    /// Whether the transform for `frame` at `stamp` can no longer improve (and, before the
    /// planning frame is chosen, whether it can be chosen now).
    pub(super) fn ready(&self, frame: &str, stamp: u64) -> bool {
        let Some(chosen) = &self.frame else {
            if !self.tree.has_frame(frame) {
                return false;
            }
            let reaches_map = self.tree.root_of(frame).as_deref() == Some("map");
            let waited = self
                .tree
                .newest_ns()
                .is_some_and(|t| t >= stamp.saturating_add(FRAME_WAIT_NS));
            return (reaches_map && self.chain_ready(frame, stamp)) || waited;
        };
        self.chain_ready(frame, stamp)
            && (self.tree.latest_ns(frame).is_some()
                || self.tree.lookup(&chosen.planning, frame, stamp).is_ok())
    }

    fn chain_ready(&self, frame: &str, stamp: u64) -> bool {
        // Only static links (or none yet): nothing later can change the transform.
        self.tree
            .latest_ns(frame)
            .is_none_or(|latest| latest >= stamp)
    }

    /// Chooses the planning frame at the first cloud (in frame `cloud_frame`).
    pub(super) fn choose_frame(&mut self, cloud_frame: &str) {
        if self.frame.is_some() {
            return;
        }
        let (planning, why) =
            choose_planning_frame(self.cfg.planning_frame.as_deref(), &self.tree, cloud_frame);
        tracing::info!("planning frame `{planning}`: {why}");
        self.frame = Some(Frames {
            planning,
            planning_why: why,
            ..Default::default()
        });
    }
}

/// The planning frame for clouds in `cloud_frame`, and why: the configured one (`--frame`,
/// `[ingest] planning_frame`), else `map`, else `odom`, else the TF root above the cloud's
/// frame, else the cloud's own frame. The one rule for recordings and live ROS input.
pub fn choose_planning_frame(
    configured: Option<&str>,
    tree: &TfTree,
    cloud_frame: &str,
) -> (String, String) {
    if let Some(f) = configured {
        (
            f.to_string(),
            "set by --frame or [ingest] planning_frame".to_string(),
        )
    } else if tree.is_empty() {
        (
            cloud_frame.to_string(),
            "the recording has no transforms: the cloud's own frame".to_string(),
        )
    } else if tree.has_frame("map") {
        ("map".to_string(), "`map` is in the TF tree".to_string())
    } else if tree.has_frame("odom") {
        (
            "odom".to_string(),
            "no `map` in the TF tree; `odom` is".to_string(),
        )
    } else {
        match tree.root_of(cloud_frame) {
            Some(root) if tree.has_frame(cloud_frame) => (
                root.clone(),
                format!(
                    "no `map` or `odom` in the TF tree; `{root}` is the root above `{cloud_frame}`"
                ),
            ),
            _ => (
                cloud_frame.to_string(),
                format!(
                    "no `map` or `odom` in the TF tree, which does not hold `{cloud_frame}`: the cloud's own frame"
                ),
            ),
        }
    }
}

/// `a, b, c` for an error message.
pub(super) fn frames_list(tree: &TfTree) -> String {
    let f = tree.frames();
    if f.is_empty() {
        "the recording has no transforms".into()
    } else {
        format!("frames in the recording: {}", f.join(", "))
    }
}
