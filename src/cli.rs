//! The command line (clap).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// The default recording and its scene, relative to the working directory.
pub const DEFAULT_SCENE: &str = "recordings/scenes/lab_room.toml";

#[derive(Debug, Parser)]
#[command(
    name = "digit-planner",
    version,
    about = "Perception-to-plan for Digit: MCAP point clouds to a safe CBF-RRT* path"
)]
#[command(
    long_about = "Perception-to-plan for Digit.\n\nWithout a subcommand: renders the default scene (recordings/scenes/lab_room.toml) into out/lab_room.mcap."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// More log output (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Render a recording (MCAP, ROS 2) of a scene, and its ground-truth map beside it.
    Simulate {
        /// The scene file (TOML; see recordings/scenes/).
        scene: PathBuf,
        /// The recording to write; the ground truth goes to REC_gt.yaml / REC_gt.pgm.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}
