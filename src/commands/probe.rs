//! `probe`: a first contact with a robot; the findings as a table and, with `--out`, JSON.

use std::process::ExitCode;

use anyhow::Context;

use crate::cli::ProbeArgs;

pub fn run(a: &ProbeArgs) -> anyhow::Result<ExitCode> {
    if let Some(out) = &a.out {
        super::check_output_file(out)?;
    }
    let found = super::runtime()?.block_on(digit_planner::probe::probe(&a.robot, a.seconds));
    let found = match found {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    print!("{}", found.table());
    if let Some(out) = &a.out {
        std::fs::write(out, serde_json::to_string_pretty(&found)? + "\n")
            .with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(if found.walk_could_start {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
