//! `replay`: the stages offline on a recording.

use std::path::PathBuf;

use anyhow::Context;
use std::process::ExitCode;

use pipeline::run::Source;

use super::outputs;
use crate::cli::DEFAULT_RECORDING;
pub use crate::cli::ReplayArgs as Args;

/// The bundled recording, found from any folder: `recordings/lab_room.mcap` in the current
/// folder or the nearest folder above it that has one (a subfolder of the checkout), else in
/// the checkout the binary was built from; an error naming every place looked otherwise.
pub fn default_recording() -> anyhow::Result<PathBuf> {
    let cwd = std::env::current_dir().context("the current folder")?;
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_RECORDING);
    let mut looked: Vec<PathBuf> = cwd.ancestors().map(|d| d.join(DEFAULT_RECORDING)).collect();
    looked.push(built);
    match looked.iter().find(|p| p.is_file()) {
        Some(p) => Ok(p.clone()),
        None => anyhow::bail!(
            "no default recording: {DEFAULT_RECORDING} is not in {} nor any folder above it, nor in the checkout the binary was built from ({}); give one: digit-planner replay REC.mcap",
            cwd.display(),
            looked
                .last()
                .map_or(String::new(), |p| p.display().to_string())
        ),
    }
}

impl Args {
    pub fn default_run(recording: PathBuf) -> Self {
        Args {
            recording,
            start: None,
            goal: None,
            topics: vec![],
            reading: Default::default(),
            view: Default::default(),
            planning: Default::default(),
            out: PathBuf::from("out"),
        }
    }
}

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let session = session_config(a)?;
    if let Some((name, _)) = &session {
        println!(
            "config: {} (--config or --preset overrides)",
            name.display()
        );
    }
    let cfg = super::config_or(&a.planning, session, |cfg| {
        if !a.topics.is_empty() {
            cfg.ingest.topics = a.topics.clone();
        }
        a.reading.apply(cfg);
    })?;
    let view = super::view::bind_blocking(a.view.view.as_deref())?;
    let name = a.recording.display().to_string();
    let input = outputs::input_info(&name, "recording", std::slice::from_ref(&a.recording))?;
    let source = Source::Recording(super::open(&a.recording)?);
    let run = pipeline::run::run(&name, source, &cfg, a.start, a.goal, a.planning.seed)?;
    let stamp_ns = run.perception.as_ref().map_or(0, |p| p.last_cloud_ns);
    let code = outputs::finish(&run, &cfg, input, a.planning.seed, stamp_ns, &a.out, None)?;
    if let Some((rt, view)) = view {
        rt.block_on(view.serve_until_ctrl_c(|s, _| outputs::show_run(s, &run, stamp_ns)))?;
    }
    Ok(code)
}

/// A session recording's config (its `digit-planner/session` metadata), when neither
/// `--config` nor `--preset` is given: the config its live map used, so that `replay` of the
/// session gives that map without being told how it was made.
fn session_config(a: &Args) -> anyhow::Result<Option<(PathBuf, String)>> {
    if a.planning.config.is_some() || a.planning.preset.is_some() {
        return Ok(None);
    }
    let name = a.recording.display().to_string();
    // Only the records before the first message are read. A file that cannot be read is left
    // for the replay itself to name.
    let session = pipeline::ingest::leading_metadata(
        super::open(&a.recording)?,
        &name,
        pipeline::live::SESSION_METADATA,
    );
    let Ok(session) = session else {
        return Ok(None);
    };
    Ok(session.as_ref().and_then(|m| m.get("config")).map(|text| {
        (
            PathBuf::from(format!("{name}'s session metadata")),
            text.clone(),
        )
    }))
}
