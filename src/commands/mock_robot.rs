//! `mock-robot`: the mock Digit JSON API server, with a scene's sensors if given.

use std::process::ExitCode;

use anyhow::{Context, bail};
use digit_bridge::protocol::Pose2;

use crate::cli::{Firmware, MockRobotArgs};

pub fn run(a: &MockRobotArgs) -> anyhow::Result<ExitCode> {
    let faults = digit_bridge::mock::Faults::parse(&a.faults)
        .map_err(|e| anyhow::anyhow!("--faults: {e}"))?;
    if !(a.time_scale > 0.0 && a.time_scale.is_finite()) {
        bail!("--time-scale must be positive");
    }
    let cfg = digit_bridge::mock::MockConfig {
        pose: Pose2 {
            x: a.pose.x,
            y: a.pose.y,
            yaw: a.pose.theta.unwrap_or(0.0),
        },
        faults,
        time_scale: a.time_scale,
        realism: a.realism.then(digit_bridge::mock::Realism::default),
        sensors: match &a.scene {
            Some(p) => Some(std::sync::Arc::new(scene_sensors(p)?)),
            None => None,
        },
        stream_layout: a.stream_layout.layout(),
        sensor_transform_key: match a.firmware {
            Firmware::Current => "T-base-to-stream",
            Firmware::V2022 => "T-device-to-stream",
        },
        ..Default::default()
    };
    super::runtime()?.block_on(async {
        let listener = tokio::net::TcpListener::bind(&a.listen)
            .await
            .with_context(|| format!("binding {}", a.listen))?;
        println!("listening on {}", listener.local_addr()?);
        use std::io::Write;
        std::io::stdout().flush()?;
        digit_bridge::mock::run(listener, cfg, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await;
        Ok(ExitCode::SUCCESS)
    })
}

/// The scene at `path`, as the mock robot's sensors.
fn scene_sensors(
    path: &std::path::Path,
) -> anyhow::Result<digit_planner::sim_sensors::SceneSensors> {
    let scene =
        pipeline::sim::Scene::read(path).with_context(|| format!("scene {}", path.display()))?;
    Ok(digit_planner::sim_sensors::SceneSensors::new(scene)?)
}
