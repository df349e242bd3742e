//! One module per subcommand; each wires pipeline stages and adapters, nothing more.

mod deploy;
mod info;
mod plan;
mod replay;
mod simulate;
mod stages;

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;

use crate::cli::{Cli, Command, DEFAULT_RECORDING};

pub fn run(args: Cli) -> anyhow::Result<ExitCode> {
    match args.command {
        None => {
            println!(
                "no subcommand: replaying the default recording {DEFAULT_RECORDING} into out/"
            );
            replay::run(&replay::Args::default_run())
        }
        Some(Command::Simulate { scene, out }) => simulate::simulate(&scene, &out),
        Some(Command::Replay(a)) => replay::run(&a),
        Some(Command::Plan(a)) => plan::run(&a),
        Some(Command::MockRobot {
            listen,
            pose,
            faults,
            time_scale,
        }) => deploy::mock_robot(&listen, pose, &faults, time_scale),
        Some(Command::Deploy(a)) => deploy::run(&a),
        Some(Command::Info { recording, json }) => info::run(&recording, json),
    }
}

/// Loads the config file, if any, over the defaults.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<pipeline::Config> {
    match path {
        None => Ok(pipeline::Config::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading config {}", p.display()))?;
            pipeline::Config::from_toml(&text)
                .map_err(|e| anyhow::anyhow!("config {}: {e}", p.display()))
        }
    }
}

/// The config with the planning options of the command line applied.
pub fn planning_config(a: &crate::cli::PlanningArgs) -> anyhow::Result<pipeline::Config> {
    let (preset, qp, budget_ms) = (a.preset.as_str(), a.qp, a.time_budget_ms);
    let mut cfg = load_config(a.config.as_deref())?;
    match preset {
        "default" => {}
        "paper" => {
            let p = pipeline::plan::PlanConfig::paper();
            (cfg.plan.k0, cfg.plan.k1) = (p.k0, p.k1);
        }
        other => anyhow::bail!("unknown preset `{other}` (presets: default, paper)"),
    }
    if let Some(q) = qp {
        cfg.plan.qp = match q {
            crate::cli::QpArg::ClosedForm => pipeline::plan::QpKind::ClosedForm,
            crate::cli::QpArg::Clarabel => pipeline::plan::QpKind::Clarabel,
        };
    }
    if budget_ms.is_some() {
        cfg.plan.time_budget_ms = budget_ms;
    }
    Ok(cfg)
}

pub fn open(path: &Path) -> anyhow::Result<std::io::BufReader<std::fs::File>> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    Ok(std::io::BufReader::with_capacity(1 << 20, f))
}

pub fn create_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}
