//! One function per subcommand; each wires pipeline stages and adapters, nothing more.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;

use crate::cli::{Cli, Command, DEFAULT_SCENE};

pub fn run(args: Cli) -> anyhow::Result<ExitCode> {
    match args.command {
        None => {
            std::fs::create_dir_all("out").context("creating out/")?;
            println!(
                "no subcommand: rendering the default scene {DEFAULT_SCENE} into out/ (replay comes with stage one)"
            );
            simulate(Path::new(DEFAULT_SCENE), Path::new("out/lab_room.mcap"))
        }
        Some(Command::Simulate { scene, out }) => simulate(&scene, &out),
    }
}

fn simulate(scene_path: &Path, out: &Path) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(scene_path)
        .with_context(|| format!("reading {}", scene_path.display()))?;
    let scene = pipeline::sim::Scene::from_toml(&text)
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
