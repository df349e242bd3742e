//! `simulate`: render a scene's recording and its ground truth.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;

pub fn simulate(scene_path: &Path, out: &Path) -> anyhow::Result<ExitCode> {
    let scene = pipeline::sim::Scene::read(scene_path)
        .with_context(|| format!("scene {}", scene_path.display()))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let w = pipeline::sim::write_files(&scene, out)?;
    println!(
        "wrote {} ({} clouds, {} points, {} TF messages, {:.2} MB) and {}",
        w.mcap.display(),
        w.clouds,
        w.points,
        w.tf_messages,
        w.bytes as f64 / 1e6,
        w.gt_yaml.display()
    );
    Ok(ExitCode::SUCCESS)
}
