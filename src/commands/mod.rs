//! One module per subcommand; each wires pipeline stages and adapters, nothing more.

mod deploy;
mod info;
mod map;
mod mock_robot;
mod outputs;
mod plan;
mod probe;
mod replay;
mod simulate;
mod view;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use crate::cli::{Cli, Command};

pub fn run(args: Cli) -> anyhow::Result<ExitCode> {
    match args.command {
        None => {
            let recording = replay::default_recording()?;
            println!(
                "no subcommand: replaying the default recording {} into out/",
                recording.display()
            );
            replay::run(&replay::Args::default_run(recording))
        }
        Some(Command::Simulate { scene, out }) => simulate::simulate(&scene, &out),
        Some(Command::Replay(a)) => replay::run(&a),
        Some(Command::Plan(a)) => plan::run(&a),
        Some(Command::MockRobot(a)) => mock_robot::run(&a),
        Some(Command::Probe(a)) => probe::run(&a),
        Some(Command::Map(a)) => map::run(&a),
        Some(Command::Deploy(a)) => deploy::run(&a),
        Some(Command::Info { recording, json }) => info::run(&recording, json),
        Some(Command::Config { preset }) => {
            let cfg = pipeline::Config::preset(&preset).map_err(|e| anyhow::anyhow!("{e}"))?;
            print!("{}", cfg.to_commented_toml_for(Some(&preset)));
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The config: the preset, the file (if any) over it, then the command line's options
/// (`also` puts the command's own); every value checked once, before any work.
pub fn config(
    a: &crate::cli::PlanningArgs,
    also: impl FnOnce(&mut pipeline::Config),
) -> anyhow::Result<pipeline::Config> {
    config_or(a, None, also)
}

/// `config`, with `default_file` (a name and its TOML) in place of the file when no
/// `--config` is given.
pub fn config_or(
    a: &crate::cli::PlanningArgs,
    default_file: Option<(PathBuf, String)>,
    also: impl FnOnce(&mut pipeline::Config),
) -> anyhow::Result<pipeline::Config> {
    let file = match a.config.as_deref() {
        None => default_file,
        Some(p) => Some((
            p.to_path_buf(),
            std::fs::read_to_string(p)
                .with_context(|| format!("reading config {}", p.display()))?,
        )),
    };
    let named = match &file {
        Some((p, text)) => pipeline::Config::file_preset(text)
            .map_err(|e| anyhow::anyhow!("config {}: {e}", p.display()))?,
        None => None,
    };
    let preset = match (&a.preset, &named) {
        (Some(flag), Some(f)) if flag != f => anyhow::bail!(
            "--preset {flag}, but config {} names preset = \"{f}\": give one",
            file.as_ref()
                .map_or(String::new(), |(p, _)| p.display().to_string())
        ),
        (Some(flag), _) => flag.as_str(),
        (None, Some(f)) => f.as_str(),
        (None, None) => "default",
    };
    let base = pipeline::Config::preset(preset).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut cfg = match &file {
        None => base,
        Some((p, text)) => pipeline::Config::from_toml_over(&base, text)
            .map_err(|e| anyhow::anyhow!("config {}: {e}", p.display()))?,
    };
    if let Some(q) = a.qp {
        cfg.plan.qp = match q {
            crate::cli::QpArg::ClosedForm => pipeline::plan::QpKind::ClosedForm,
            crate::cli::QpArg::Clarabel => pipeline::plan::QpKind::Clarabel,
        };
    }
    if a.time_budget_ms.is_some() {
        cfg.plan.time_budget_ms = a.time_budget_ms;
    }
    also(&mut cfg);
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("config (after the command line): {e}"))?;
    Ok(cfg)
}

/// The async runtime of `deploy`, `mock-robot` and the live view: two workers.
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

pub fn open(path: &Path) -> anyhow::Result<std::io::BufReader<std::fs::File>> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    Ok(std::io::BufReader::with_capacity(1 << 20, f))
}

/// The file at `path`, if one is asked for, made now so that a bad path fails before any work.
pub fn create_file(path: Option<&Path>) -> anyhow::Result<Option<std::fs::File>> {
    path.map(|p| std::fs::File::create(p).with_context(|| format!("creating {}", p.display())))
        .transpose()
}

/// An output file that can be written once the work is done: its folder exists and it is not
/// a folder itself. Checked before any work starts (and before anything is sent to a robot).
pub fn check_output_file(path: &Path) -> anyhow::Result<()> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        anyhow::bail!(
            "{}: the folder {} does not exist (nothing was done)",
            path.display(),
            parent.display()
        );
    }
    if path.is_dir() {
        anyhow::bail!(
            "{}: is a folder, not a file (nothing was done)",
            path.display()
        );
    }
    Ok(())
}
