//! A run's files (`map.*`, `barriers.json`, `path.json`, `plan.png`, `plan.mcap`,
//! `report.json`), its summary lines and its exit code, and the scene the live view shows.
//!
//! Files are written into a fresh folder beside `--out` and moved into place only once all of
//! them are written: a failing run leaves an earlier run's files whole (its `report.json`
//! names the run they are from), and a run without a path removes the earlier `path.json`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use pipeline::grid::Cell;
use pipeline::render::{Overlay, Scene, SceneInfo};
use pipeline::run::{InputInfo, Run, RunOutcome};
use sha2::Digest;

/// Every file a run may write, in the order they are moved into place (`report.json` last).
const FILES: [&str; 7] = [
    "map.yaml",
    "map.pgm",
    "barriers.json",
    "path.json",
    "plan.png",
    "plan.mcap",
    "report.json",
];

/// SHA-256 and size of the files that make an input (a recording; a map's YAML and image).
pub fn input_info(name: &str, kind: &'static str, files: &[PathBuf]) -> anyhow::Result<InputInfo> {
    let mut h = sha2::Sha256::new();
    let mut bytes = 0;
    for f in files {
        let mut r = std::fs::File::open(f).with_context(|| format!("opening {}", f.display()))?;
        bytes +=
            std::io::copy(&mut r, &mut h).with_context(|| format!("reading {}", f.display()))?;
    }
    let sha256 = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok(InputInfo {
        name: name.to_string(),
        kind,
        sha256,
        bytes,
    })
}

/// What `replay --view` and `plan --view` show: the scene and the robot where `/tf` places it.
pub fn show_run(scene: &Scene, run: &Run, stamp_ns: u64) {
    log_scene(scene, run, stamp_ns, None);
    if let Some((_, p)) = placed(run) {
        scene.log_pose(&run.frame, stamp_ns, p);
    }
}

/// The robot's frame and pose at the end of the recorded trajectory, else `start` at the start.
fn placed(run: &Run) -> Option<(&str, [f64; 3])> {
    if let Some(p) = &run.perception
        && let Some((_, t)) = p.summary.trajectory.last()
    {
        let yaw = t.rotation.euler_angles().2;
        let frame = p.summary.frames.base.as_deref().unwrap_or("base_link");
        return Some((frame, [t.translation.x, t.translation.y, yaw]));
    }
    run.start
        .map(|s| ("start", [s.x, s.y, s.theta.unwrap_or(0.0)]))
}

/// Logs the run's scene on `scene`'s channels (with `path`, in the planning frame, instead of
/// the run's own when given: a deploy's replanned path).
pub fn log_scene(scene: &Scene, run: &Run, stamp_ns: u64, path: Option<&[[f64; 2]]>) {
    let trail = run.trail();
    let path: Vec<[f64; 2]> = match path {
        Some(p) => p.to_vec(),
        None => run
            .plan()
            .map(|p| p.waypoints.iter().map(|w| w.p()).collect())
            .unwrap_or_default(),
    };
    let points = run
        .perception
        .as_ref()
        .map_or(&[][..], |p| p.obstacle_sample.as_slice());
    let info = SceneInfo {
        frame_id: &run.frame,
        stamp_ns,
        points,
        placed: placed(run),
    };
    scene.log_plan(&run.grid, &overlay(run, &trail, &path), &info);
}

fn overlay<'a>(run: &'a Run, trail: &'a [[f64; 2]], path: &'a [[f64; 2]]) -> Overlay<'a> {
    Overlay {
        inflated: Some(&run.inflated),
        barriers: Some(&run.barriers),
        start: run.start.map(|p| p.p()),
        goal: run.goal.map(|p| p.p()),
        trail,
        tree: run.tree(),
        path,
    }
}

/// A fresh folder beside `out` for this run's files.
fn staging(out: &Path) -> anyhow::Result<PathBuf> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let name = out
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let dir = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

fn write_json(path: &Path, v: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(v)? + "\n";
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn write_all(dir: &Path, run: &Run, report: &pipeline::run::Report) -> anyhow::Result<()> {
    pipeline::grid::write_map(&run.grid, &dir.join("map.yaml"))?;
    write_json(
        &dir.join("barriers.json"),
        &pipeline::files::BarriersFile::of(run),
    )?;
    if let Some(p) = pipeline::files::PathFile::of(run) {
        write_json(&dir.join("path.json"), &p)?;
    }
    let trail = run.trail();
    let path: Vec<[f64; 2]> = run
        .plan()
        .map(|p| p.waypoints.iter().map(|w| w.p()).collect())
        .unwrap_or_default();
    let title = pipeline::render::Title {
        input: &report.input.name,
        barriers: run.barrier_stats.barriers,
        path_length_m: run.plan().map(|p| p.stats.path_length_m),
        barriers_ms: run.timings.barriers,
        plan_ms: run.timings.plan,
    };
    let png = dir.join("plan.png");
    pipeline::render::annotated(&run.grid, &overlay(run, &trail, &path), &title, 4)
        .save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    let mcap = dir.join("plan.mcap");
    let file =
        std::fs::File::create(&mcap).with_context(|| format!("creating {}", mcap.display()))?;
    let ctx = foxglove::Context::new();
    let opts = foxglove::McapWriteOptions::new()
        .library(concat!("digit-planner ", env!("CARGO_PKG_VERSION")))
        .compression(Some(foxglove::McapCompression::Zstd));
    let writer = ctx
        .mcap_writer_with_options(opts)
        .create(std::io::BufWriter::new(file))
        .with_context(|| format!("writing {}", mcap.display()))?;
    log_scene(&Scene::new(&ctx), run, report.stamp_ns, None);
    writer
        .close()
        .with_context(|| format!("writing {}", mcap.display()))?
        .flush()
        .with_context(|| format!("writing {}", mcap.display()))?;
    write_json(&dir.join("report.json"), report)
}

/// Moves the staged files into `out`; an earlier `path.json` goes when this run has none.
fn commit(dir: &Path, out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if out.join("report.json").exists() {
        // The earlier run's report goes first: from here on, files not yet moved are the
        // earlier run's, and no report claims them.
        std::fs::remove_file(out.join("report.json"))
            .with_context(|| format!("removing {}", out.join("report.json").display()))?;
    }
    for f in FILES {
        let (from, to) = (dir.join(f), out.join(f));
        if from.exists() {
            std::fs::rename(&from, &to)
                .with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
        } else if to.exists() {
            std::fs::remove_file(&to).with_context(|| format!("removing {}", to.display()))?;
        }
    }
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}

/// Writes the run's files into `out` (atomically, as above), prints its summary and returns
/// its exit code: 0 solved (or no query), 2 no path.
pub fn finish(
    run: &Run,
    cfg: &pipeline::Config,
    input: InputInfo,
    seed: u64,
    stamp_ns: u64,
    out: &Path,
    live: Option<serde_json::Value>,
) -> anyhow::Result<ExitCode> {
    let mut report = run.report(input, cfg, seed, stamp_ns);
    report.live = live;
    let dir = staging(out)?;
    let written = write_all(&dir, run, &report).and_then(|()| commit(&dir, out));
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    written?;
    let b = &run.barrier_stats;
    println!(
        "{}: {} x {} grid, {} occupied cells; {} barriers in {} regions ({} false-safe, {} of {} free cells given up) in {:.1} ms; wrote {}",
        report.input.name,
        run.grid.width,
        run.grid.height,
        run.grid.count(Cell::Occupied),
        b.barriers,
        b.regions,
        b.false_safe_cells,
        b.false_unsafe_cells,
        b.free_cells_in_windows,
        run.timings.barriers,
        out.display()
    );
    for which in &run.margin {
        let e = match which {
            pipeline::plan::Which::Start => run.start,
            pipeline::plan::Which::Goal => run.goal,
        };
        if let Some(e) = e {
            eprintln!(
                "warning: the {which} ({:.3}, {:.3}) is {:.3} m from an obstacle or unknown space, inside the inflation of {:.2} m: it is joined to the path by one straight escape edge along which the clearance never decreases",
                e.x,
                e.y,
                run.grid.clearance_at(e.p(), run.inflated.radius_m),
                run.inflated.radius_m
            );
        }
    }
    match &run.outcome {
        RunOutcome::Solved(p) => {
            println!(
                "path: {} waypoints, {:.2} m, clearance {:.2} m; {} iterations, first solution in {:.1} ms, planning {:.1} ms",
                p.waypoints.len(),
                p.stats.path_length_m,
                p.stats.min_clearance_m,
                p.stats.iterations,
                p.stats.first_solution_ms,
                run.timings.plan
            );
            Ok(ExitCode::SUCCESS)
        }
        RunOutcome::NoPath { reason, .. } => {
            eprintln!("no path: {reason}");
            Ok(ExitCode::from(2))
        }
        RunOutcome::NotAsked => {
            let why = match (run.start, run.goal) {
                (Some(_), None) => "a start but no goal",
                (None, Some(_)) => "a goal but no start",
                _ => "no start and goal (none given, none in the recording's metadata)",
            };
            println!(
                "no path asked: {why}; stopped after stage two (the map and the barriers are written)"
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
