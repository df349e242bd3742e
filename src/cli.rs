//! The command line (clap).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// The default recording, relative to the working directory.
pub const DEFAULT_RECORDING: &str = "recordings/lab_room.mcap";

#[derive(Debug, Parser)]
#[command(
    name = "digit-planner",
    version,
    about = "Perception-to-plan for Digit: MCAP point clouds to a safe CBF-RRT* path"
)]
#[command(
    long_about = "Perception-to-plan for Digit.\n\nWithout a subcommand: replays the default recording (recordings/lab_room.mcap) into out/."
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
    /// Run the stages offline on a recording: map (map.yaml, map.pgm) and report.json in --out.
    Replay(ReplayArgs),
    /// What a recording holds: topics, types, counts, time range, TF tree, metadata.
    Info {
        recording: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording (MCAP).
    pub recording: PathBuf,
    /// Point-cloud topics to use (default: all).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// A TOML config overriding defaults ([ingest], [ground], [grid], inflation_m).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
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
