//! End-to-end tests of the `digit-planner` binary, one module per subcommand.

#![allow(clippy::unwrap_used)]

mod deploy;
mod deploy_loop;
mod follow;
mod foxglove;
mod foxglove_source;
mod live_deploy;
mod map;
mod outputs;
mod probe;
mod readme;
mod replay;
mod ros_bridge;
mod simulate;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root (where `recordings/` lives).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs the binary with `args` in `dir`.
pub fn run(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the binary runs")
}

pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
