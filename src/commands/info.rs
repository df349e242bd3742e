//! `info`: what a recording holds.

use std::path::Path;
use std::process::ExitCode;

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

pub fn run(path: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let info = pipeline::ingest::info(super::open(path)?, &path.display().to_string())?;
    if json {
        println!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{}", path.display());
    println!(
        "time: {:.3} .. {:.3} s ({:.3} s)",
        secs(info.start_ns),
        secs(info.end_ns),
        secs(info.end_ns.saturating_sub(info.start_ns))
    );
    println!("topics:");
    for t in &info.topics {
        println!(
            "  {:<36} {:<32} {:<5} {:>7} msgs  {:.3} .. {:.3} s",
            t.topic,
            t.schema,
            t.encoding,
            t.messages,
            secs(t.first_ns),
            secs(t.last_ns)
        );
    }
    println!("tf tree:");
    if info.tf_edges.is_empty() {
        println!("  (no transforms)");
    }
    for (parent, child, is_static) in &info.tf_edges {
        println!(
            "  {parent} -> {child}{}",
            if *is_static { " (static)" } else { "" }
        );
    }
    for d in &info.damage {
        println!("damaged at {d} (replay uses what can be read; --strict refuses the file)");
    }
    for (name, m) in &info.metadata {
        println!("metadata {name}:");
        for (k, v) in m {
            println!("  {k}: {v}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
