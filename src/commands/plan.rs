//! `plan`: stages two and three on a ROS map_server map.

use std::process::ExitCode;

use anyhow::Context;
use pipeline::run::Source;

use super::outputs;
pub use crate::cli::PlanArgs as Args;

/// The image a map_server YAML names, beside it (for the input's hash).
fn image_of(yaml: &std::path::Path) -> Option<std::path::PathBuf> {
    let text = std::fs::read_to_string(yaml).ok()?;
    let line = text.lines().find_map(|l| l.trim().strip_prefix("image:"))?;
    let name = line.trim().trim_matches(|c| c == '"' || c == '\'');
    Some(
        yaml.parent()
            .unwrap_or(std::path::Path::new("."))
            .join(name),
    )
}

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let cfg = super::config(&a.planning, |_| {})?;
    let view = super::view::bind_blocking(a.view.view.as_deref())?;
    let grid = pipeline::grid::read_map(&a.map)?;
    let stamp_ns = match a.stamp {
        Some(ns) => ns,
        None => std::fs::metadata(&a.map)
            .and_then(|m| m.modified())
            .with_context(|| format!("reading the modification time of {}", a.map.display()))?
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64),
    };
    let name = a.map.display().to_string();
    let mut files = vec![a.map.clone()];
    files.extend(image_of(&a.map));
    let input = outputs::input_info(&name, "map", &files)?;
    let source = Source::<std::io::Empty>::Map {
        grid,
        frame: "map".into(),
    };
    let run = pipeline::run::run(
        &name,
        source,
        &cfg,
        Some(a.start),
        Some(a.goal),
        a.planning.seed,
    )?;
    let code = outputs::finish(&run, &cfg, input, a.planning.seed, stamp_ns, &a.out, None)?;
    if let Some((rt, view)) = view {
        rt.block_on(view.serve_until_ctrl_c(|s, _| outputs::show_run(s, &run, stamp_ns)))?;
    }
    Ok(code)
}
