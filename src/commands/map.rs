//! `map`: a map live from the robot's own sensors while someone else drives it or it stands.

use std::process::ExitCode;

use std::io::Write;

use anyhow::Context;
use digit_bridge::client::{Client, ConnectOptions};
use digit_planner::mapping;
use pipeline::render::Scene;
use pipeline::run::{InputInfo, Source};
use sha2::Digest;

use super::outputs;
pub use crate::cli::MapArgs as Args;

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let cfg = super::config(&a.planning, |_| {})?;
    let host = a
        .robot
        .trim_start_matches("ws://")
        .rsplit_once(':')
        .map_or("127.0.0.1", |(h, _)| h)
        .trim_matches(|c| c == '[' || c == ']')
        .to_string();
    let rt = super::runtime()?;
    // Bound before any work: a port in use fails at once.
    let mut view = match &a.view.view {
        Some(addr) => Some(rt.block_on(super::view::View::bind(addr, "digit-planner"))?),
        None => None,
    };
    // The file is made now (a bad path fails before any work); the recording starts once the
    // streams, whose kinds its metadata names, are known.
    let mut record_file = match &a.record {
        None => None,
        Some(p) => {
            Some(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
    };
    let mut record = None;
    let session = rt.block_on(async {
        let client = Client::connect(&a.robot, ConnectOptions::default()).await?;
        let mut streams = mapping::streams_to_map(&client, &a.streams, &cfg).await?;
        for s in &mut streams {
            s.layout = a.stream_layout.map(crate::cli::LayoutArg::layout);
        }
        if streams.is_empty() {
            anyhow::bail!("{} offers no point streams to map", a.robot);
        }
        if let (Some(f), Some(p)) = (record_file.take(), &a.record) {
            let kinds: Vec<String> = streams
                .iter()
                .map(|s| {
                    let kind = format!("{:?}", mapping::kind_of(&s.name)).to_lowercase();
                    format!("{}={kind}", s.name)
                })
                .collect();
            let meta = std::collections::BTreeMap::from([
                ("robot".to_string(), a.robot.clone()),
                ("seed".to_string(), a.planning.seed.to_string()),
                ("config".to_string(), cfg.to_commented_toml_for(None)),
                ("streams".to_string(), kinds.join(",")),
                ("prior".to_string(), "none".to_string()),
            ]);
            record = Some(
                pipeline::live::SessionRecorder::new(std::io::BufWriter::new(f), meta)
                    .with_context(|| format!("writing {}", p.display()))?,
            );
        }
        let names: Vec<&str> = streams.iter().map(|s| s.name.as_str()).collect();
        println!(
            "mapping from {}: {}{}",
            a.robot,
            names.join(", "),
            a.seconds
                .map_or("; Ctrl-C to stop".to_string(), |s| format!(" for {s} s"))
        );
        if let Some(v) = view.as_mut() {
            v.open(Scene::declare_live).await?;
        }
        let shown = view.as_ref().map(super::view::View::scene);
        let session = mapping::map_live(
            &client,
            &host,
            &streams,
            &cfg,
            mapping::for_seconds_or_ctrl_c(a.seconds),
            record.as_mut(),
            |map| {
                if let Some(scene) = shown {
                    show_live(scene, map);
                }
            },
        )
        .await;
        client.close().await;
        Ok(session)
    })?;
    for s in &session.streams {
        println!(
            "  {}: {} frames mapped{}{}",
            s.stream,
            s.mapped,
            s.latency_ms_median.map_or(String::new(), |m| format!(
                ", {m:.1} ms from receipt to map (median)"
            )),
            s.error
                .as_ref()
                .map_or(String::new(), |e| format!("; ended: {e}"))
        );
    }
    if let (Some(r), Some(p)) = (record, &a.record) {
        let frames = r.frames;
        r.finish()
            .with_context(|| format!("writing {}", p.display()))?
            .flush()
            .with_context(|| format!("writing {}", p.display()))?;
        match &session.record_error {
            Some(e) => eprintln!("warning: {}: recording stopped: {e}", p.display()),
            None => println!("recorded {frames} frames to {}", p.display()),
        }
    }
    if session.map.stats.frames == 0 {
        let tried: Vec<String> = session
            .streams
            .iter()
            .map(|s| {
                format!(
                    "{} ({})",
                    s.stream,
                    s.error.clone().unwrap_or_else(|| "no frame came".into())
                )
            })
            .collect();
        anyhow::bail!("no frame was mapped: tried {}", tried.join(", "));
    }
    let grid = session.map.grid().context("the live map")?;
    let name = format!("{} (live)", a.robot);
    let mut h = sha2::Sha256::new();
    for r in 0..grid.height {
        for c in 0..grid.width {
            h.update([grid.get(c, r) as u8]);
        }
    }
    let input = InputInfo {
        name: name.clone(),
        kind: "robot",
        sha256: h.finalize().iter().map(|b| format!("{b:02x}")).collect(),
        bytes: 0,
    };
    let source = Source::<std::io::Empty>::Map {
        grid,
        frame: "world".into(),
    };
    let run = pipeline::run::run(&name, source, &cfg, None, None, a.planning.seed)?;
    let stamp_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let live = serde_json::json!({
        "robot": a.robot,
        "frame": "world",
        "map": session.map.stats,
        "streams": session.streams,
    });
    let code = outputs::finish(
        &run,
        &cfg,
        input,
        a.planning.seed,
        stamp_ns,
        &a.out,
        Some(live),
    )?;
    // The view stays up with the final map and its barriers until Ctrl-C (a Ctrl-C that ended
    // the session ended only the session).
    if let Some(view) = view {
        rt.block_on(view.serve_until_ctrl_c(|s, _| outputs::show_run(s, &run, stamp_ns)))?;
    }
    Ok(code)
}

/// The live map as it is now, on the view: the grid, the obstacle points and the robot.
fn show_live(scene: &Scene, map: &pipeline::live::LiveMap) {
    let Ok(grid) = map.grid() else { return };
    let stamp_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let overlay = pipeline::render::Overlay {
        inflated: None,
        barriers: None,
        start: None,
        goal: None,
        trail: &[],
        tree: &[],
        path: &[],
    };
    let info = pipeline::render::SceneInfo {
        frame_id: "world",
        stamp_ns,
        points: map.obstacle_sample(),
        placed: map.last_base.map(|p| ("base_link", p)),
    };
    scene.log_plan(&grid, &overlay, &info);
    if let Some(p) = map.last_base {
        scene.log_pose("world", stamp_ns, p);
    }
}
