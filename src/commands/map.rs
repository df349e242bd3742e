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
    let mut cfg = super::config(&a.planning, |_| {})?;
    if a.frame.is_some() {
        cfg.ingest.planning_frame = a.frame.clone();
    }
    if a.robot.is_some() {
        cfg = mapping::for_digit_streams(&cfg);
    }
    // The output folder before any work: a file in its place would fail only after mapping.
    if a.out.exists() && !a.out.is_dir() {
        anyhow::bail!(
            "--out {}: is a file, not a folder (nothing was mapped)",
            a.out.display()
        );
    }
    let rt = super::runtime()?;
    // Bound before any work: a port in use fails at once.
    let mut view = match &a.view.view {
        Some(addr) => Some(rt.block_on(super::view::View::bind(addr, "digit-planner"))?),
        None => None,
    };
    // The file is made now (a bad path fails before any work); the recording starts once the
    // sources, whose kinds its metadata names, are known.
    let record_file = super::create_file(a.record.as_deref())?;
    let recorder = |kinds: Vec<String>, source: &str| -> anyhow::Result<_> {
        let (Some(f), Some(p)) = (record_file.as_ref(), &a.record) else {
            return Ok(None);
        };
        let meta = mapping::session_metadata(source, a.planning.seed, &cfg, &kinds, "none");
        let f = f
            .try_clone()
            .with_context(|| format!("writing {}", p.display()))?;
        Ok(Some(
            pipeline::live::SessionRecorder::new(std::io::BufWriter::new(f), meta)
                .with_context(|| format!("writing {}", p.display()))?,
        ))
    };
    let mut record = None;
    let sink = Sink {
        a,
        cfg: &cfg,
        rt: &rt,
        view: &mut view,
        record: &mut record,
        recorder: &recorder,
    };
    let mapped = match (&a.robot, &a.foxglove) {
        (Some(robot), None) => robot_mapped(sink, robot),
        (None, Some(url)) => foxglove_mapped(sink, url),
        _ => Err(anyhow::anyhow!(
            "map: give --robot ws://HOST:PORT or --foxglove ws://HOST:PORT"
        )),
    };
    // The recording is closed on every way out, a session that mapped nothing included; what
    // ended the session is said before a recording that failed to close.
    let closed = finish_record(record, a);
    let mapped = mapped?;
    closed?;
    write_outputs(a, &cfg, &rt, view, mapped)
}

/// A session's settings, and where its map goes while it maps: the view, the recording and
/// how the recording starts once the sources' kinds are known.
struct Sink<'s> {
    a: &'s Args,
    cfg: &'s pipeline::Config,
    rt: &'s tokio::runtime::Runtime,
    view: &'s mut Option<super::view::View>,
    record: &'s mut Option<Recorder>,
    recorder: &'s StartRecording<'s>,
}

/// Starts the session recording (if asked for) given the sources' kinds and the source.
type StartRecording<'s> = dyn Fn(Vec<String>, &str) -> anyhow::Result<Option<Recorder>> + 's;

/// What a session mapped: its source, the map, the report's `live` and the map's frame.
struct Mapped {
    source: String,
    map: pipeline::live::LiveMap,
    live: serde_json::Value,
    frame: String,
}

/// Maps from the robot's streams, saying what each stream mapped; an error naming each when
/// no frame was mapped.
fn robot_mapped(s: Sink<'_>, robot: &str) -> anyhow::Result<Mapped> {
    let rt = s.rt;
    let session = rt.block_on(from_robot(s, robot))?;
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
    if let Some(e) = &session.record_error {
        eprintln!("warning: the recording stopped: {e}");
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
    let live = serde_json::json!({
        "robot": robot,
        "frame": "world",
        "map": session.map.stats,
        "streams": session.streams,
    });
    Ok(Mapped {
        source: robot.to_string(),
        map: session.map,
        live,
        frame: "world".to_string(),
    })
}

/// Maps from a Foxglove server's clouds; an error naming why when no cloud was mapped.
fn foxglove_mapped(s: Sink<'_>, url: &str) -> anyhow::Result<Mapped> {
    let Sink {
        a,
        cfg,
        rt,
        view,
        record,
        recorder,
    } = s;
    *record = recorder(vec![], url)?;
    if let Some(v) = view.as_mut() {
        rt.block_on(v.open(Scene::declare_live))?;
    }
    let shown = view.as_ref().map(super::view::View::scene);
    println!(
        "mapping from {url} (Foxglove WebSocket){}",
        a.seconds
            .map_or("; Ctrl-C to stop".to_string(), |s| format!(" for {s} s"))
    );
    let session = rt.block_on(digit_planner::ros_live::map_foxglove(
        url,
        &a.topics,
        cfg,
        mapping::for_seconds_or_ctrl_c(a.seconds),
        record.as_mut(),
        each_second(shown),
    ));
    let f = &session.figures;
    for (topic, (n, kind)) in &f.topics {
        println!("  {topic}: {n} clouds mapped ({kind:?})");
    }
    if let Some(e) = &f.record_error {
        eprintln!("warning: the recording stopped: {e}");
    }
    if session.map.stats.frames == 0 {
        anyhow::bail!(
            "no cloud was mapped from {url}: {}",
            f.error.clone().unwrap_or_else(|| format!(
                "{} message(s), {} cloud(s) without a transform to the planning frame, {} undecodable",
                f.protocol.messages, f.no_tf, f.undecodable
            ))
        );
    }
    if let Some(e) = &f.error {
        eprintln!("warning: {e}");
    }
    let frame = f.frame.clone().map_or("world".to_string(), |(f, _)| f);
    let live = serde_json::json!({
        "foxglove": f,
        "frame": frame,
        "map": session.map.stats,
    });
    Ok(Mapped {
        source: url.to_string(),
        map: session.map,
        live,
        frame,
    })
}

/// Replay's outputs of the map into `--out` (the report's `live` beside them); the view, if
/// any, stays up with them until Ctrl-C.
fn write_outputs(
    a: &Args,
    cfg: &pipeline::Config,
    rt: &tokio::runtime::Runtime,
    view: Option<super::view::View>,
    m: Mapped,
) -> anyhow::Result<ExitCode> {
    let Mapped {
        source,
        map,
        mut live,
        frame,
    } = m;
    let (grid, aged) = map.grid_aged().context("the live map")?;
    live["cells_aged"] = serde_json::json!(aged);
    let name = format!("{source} (live)");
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
    let run = pipeline::run::run(
        &name,
        Source::<std::io::Empty>::Map { grid, frame },
        cfg,
        None,
        None,
        a.planning.seed,
    )?;
    let stamp_ns = super::view::now_ns();
    let code = outputs::finish(
        &run,
        cfg,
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

type Recorder = pipeline::live::SessionRecorder<std::io::BufWriter<std::fs::File>>;

/// Ends the session recording, if there is one.
fn finish_record(record: Option<Recorder>, a: &Args) -> anyhow::Result<()> {
    if let (Some(r), Some(p)) = (record, &a.record) {
        let frames = r.frames;
        r.finish()
            .with_context(|| format!("writing {}", p.display()))?
            .flush()
            .with_context(|| format!("writing {}", p.display()))?;
        println!("recorded {frames} frames to {}", p.display());
    }
    Ok(())
}

/// A session from the robot's perception streams.
async fn from_robot(s: Sink<'_>, robot: &str) -> anyhow::Result<mapping::Session> {
    let Sink {
        a,
        cfg,
        view,
        record,
        recorder,
        ..
    } = s;
    let host = mapping::stream_host(robot);
    let client = Client::connect(robot, ConnectOptions::default()).await?;
    let mut streams = mapping::streams_to_map(&client, &a.streams, cfg).await?;
    if let Some(l) = a.stream_layout {
        for s in &mut streams {
            s.layout = l.layout();
        }
    }
    if streams.is_empty() {
        anyhow::bail!("{robot} offers no point streams to map");
    }
    *record = recorder(mapping::stream_kinds(&streams), robot)?;
    let names: Vec<&str> = streams.iter().map(|s| s.name.as_str()).collect();
    println!(
        "mapping from {robot}: {}{}",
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
        cfg,
        mapping::for_seconds_or_ctrl_c(a.seconds),
        record.as_mut(),
        each_second(shown),
    )
    .await;
    client.close().await;
    Ok(session)
}

/// What a session does with its map once a second: shows it on the view, if there is one.
fn each_second(shown: Option<&Scene>) -> impl FnMut(&pipeline::live::LiveMap) + '_ {
    move |map| {
        if let Some(scene) = shown {
            show_live(scene, map, "world");
        }
    }
}

/// The live map as it is now, on the view: the grid, the obstacle points and the robot.
fn show_live(scene: &Scene, map: &pipeline::live::LiveMap, frame: &str) {
    let Ok(grid) = map.grid() else { return };
    let stamp_ns = super::view::now_ns();
    let overlay = pipeline::render::Overlay {
        inflated: None,
        barriers: None,
        start: None,
        goal: None,
        trail: &[],
        tree: &[],
        path: &[],
    };
    let points = map.obstacle_sample();
    let info = pipeline::render::SceneInfo {
        frame_id: frame,
        stamp_ns,
        points: &points,
        placed: map.last_base.map(|p| ("base_link", p)),
    };
    scene.log_plan(&grid, &overlay, &info);
    if let Some(p) = map.last_base {
        scene.log_pose(frame, stamp_ns, p);
    }
}
