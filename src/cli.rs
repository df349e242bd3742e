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
    /// Run the stages offline on a recording: map, barriers, figure and report in --out.
    #[command(allow_negative_numbers = true)]
    Replay(ReplayArgs),
    /// Run stage two on a ROS map_server map (map.yaml beside its image).
    #[command(allow_negative_numbers = true)]
    Plan(PlanArgs),
    /// Run the mock Digit JSON API server (prints `listening on ADDR` once bound).
    #[command(allow_negative_numbers = true)]
    MockRobot(MockRobotArgs),
    /// First contact with a robot, changing nothing: its status, the pose's rate and round
    /// trip, every stream offered measured (rate, size, layout, stamps), what `map` and
    /// `deploy --live` would use and what would stop them. Exit 0 when a walk could start.
    Probe(ProbeArgs),
    /// Map live from the robot's perception streams (it never takes the privilege nor moves
    /// the robot); at --seconds or Ctrl-C, write replay's outputs of the map (frame `world`).
    #[command(allow_negative_numbers = true)]
    Map(MapArgs),
    /// Plan from the robot's current pose and walk it to the goal through its JSON API.
    #[command(allow_negative_numbers = true)]
    Deploy(DeployArgs),
    /// Print the full config (defaults, or the preset's) as commented TOML.
    Config {
        /// `default` or `paper`.
        #[arg(long, default_value = "default")]
        preset: String,
    },
    /// What a recording holds: topics, types, counts, time range, TF tree, metadata.
    Info {
        recording: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct MockRobotArgs {
    /// Address to bind (port 0 picks a free one).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// The robot's initial pose X,Y,THETA in its world frame.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose, default_value = "0,0,0")]
    pub pose: Pose,
    /// Faults: refuse, drop=S, fail-goto=S, steal=S, warn, delay=MS, disconnect=keep|stand,
    /// half-open=S, stall=S, block=S:D, mode=NAME; the streams': stream-stall=S:D,
    /// stream-cut=S, stream-torn=N, stream-skew=N, stream-garbage=N.
    #[arg(long, default_value = "")]
    pub faults: String,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// As hard as a robot: pose noise (1 cm, 0.3 deg), 50 ms pose latency, +-2 cm gait
    /// sway, speed and acceleration limits, goto success only after standing still.
    #[arg(long)]
    pub realism: bool,
    /// A simulator scene (as `simulate` takes) the robot stands in: its sensors are served
    /// as Digit's perception streams, rendered from the robot's true pose, and its obstacles
    /// (`unseen` ones too) are what the robot's own avoidance keeps clear of.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// How the streams write their 4x4 matrices: `row` vectors (as Agility's example
    /// applies them) or `column` vectors.
    #[arg(long, value_enum, default_value = "row")]
    pub stream_layout: LayoutArg,
    /// The firmware the streams' headers look like: `current`, or `2022` (SDK 1.1.1, which
    /// names the sensor transform `T-device-to-stream`).
    #[arg(long, value_enum, default_value = "current")]
    pub firmware: Firmware,
}

/// The firmware a mock's stream headers look like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Firmware {
    Current,
    #[value(name = "2022")]
    V2022,
}

#[derive(Debug, clap::Args)]
pub struct ProbeArgs {
    /// The robot: ws://HOST:PORT (Digit: ws://10.10.1.1:8080).
    #[arg(long)]
    pub robot: String,
    /// How long each stream and the pose are measured (s).
    #[arg(long, default_value_t = 3.0, value_parser = parse_seconds)]
    pub seconds: f64,
    /// Write the findings as JSON too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording (MCAP).
    pub recording: PathBuf,
    /// Start X,Y[,THETA] in the planning frame (default: the recording's scene metadata).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub start: Option<Pose>,
    /// Goal X,Y[,THETA] (default: the recording's scene metadata).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub goal: Option<Pose>,
    /// Point-cloud topics to use (default: all).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    #[command(flatten)]
    pub reading: ReadingArgs,
    #[command(flatten)]
    pub view: ViewArgs,
    #[command(flatten)]
    pub planning: PlanningArgs,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

/// The live Foxglove view.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ViewArgs {
    /// Serve the scene live to Foxglove (Foxglove WebSocket protocol) on ADDR, loopback by
    /// default; another interface only when given. Bound before any work; a client that
    /// connects late gets the whole scene. Stays up until Ctrl-C (deploy: after the walk too,
    /// unless a signal ended the walk).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub view: Option<String>,
}

/// How a recording is read (`replay` and `deploy --recording`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ReadingArgs {
    /// The planning frame (default: `map` if the TF tree has it, else `odom`, else the root of
    /// the tree holding the clouds' frames; the cloud's own frame with no TF at all).
    #[arg(long)]
    pub frame: Option<String>,
    /// Refuse a damaged recording (cut short, corrupt chunk) instead of replaying what it holds.
    #[arg(long)]
    pub strict: bool,
}

impl ReadingArgs {
    /// Puts these flags over the config's `[ingest]`.
    pub fn apply(&self, cfg: &mut pipeline::Config) {
        if let Some(f) = &self.frame {
            cfg.ingest.planning_frame = Some(f.clone());
        }
        cfg.ingest.strict |= self.strict;
    }
}

/// A progress line on a terminal (indicatif); `None` when stderr is not one.
pub fn progress_bar() -> Option<indicatif::ProgressBar> {
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return None;
    }
    let pb = indicatif::ProgressBar::new_spinner();
    pb.enable_steady_tick(std::time::Duration::from_millis(200));
    Some(pb)
}

pub fn init_logging(verbose: u8) {
    let default = match verbose {
        // kiddo logs an internal invariant note on some rebuilds ("leaf array should be
        // contiguous"), at every level; it handles the case, and a test checks its answers
        // stay exact. RUST_LOG=kiddo=warn shows it.
        0 => "warn,kiddo=error",
        1 => "info,kiddo=error",
        _ => "debug,kiddo=error",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // Colour only on a terminal, and never with NO_COLOR set (https://no-color.org).
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr())
        && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .init();
}

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Stamp of the outputs, seconds since the epoch (default: the map file's modification time).
    #[arg(long, value_parser = parse_stamp)]
    pub stamp: Option<u64>,
    #[command(flatten)]
    pub view: ViewArgs,
    /// The map (ROS map_server YAML).
    #[arg(long)]
    pub map: PathBuf,
    /// Start X,Y[,THETA].
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub start: Pose,
    /// Goal X,Y[,THETA].
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub goal: Pose,
    #[command(flatten)]
    pub planning: PlanningArgs,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

/// A planar pose; THETA (radians, counter-clockwise from +x) is optional.
pub type Pose = pipeline::run::Endpoint;

/// Parses SECONDS[.FRACTION] since the epoch into nanoseconds, exactly.
/// A whole number >= 0, said so when it is not.
pub fn parse_count(s: &str) -> Result<u64, String> {
    s.trim()
        .parse::<u64>()
        .map_err(|_| format!("`{s}` must be a whole number >= 0"))
}

pub fn parse_stamp(s: &str) -> Result<u64, String> {
    let bad = || format!("`{s}`: expected seconds since the epoch, e.g. 1700000000.25");
    let (secs, frac) = s.split_once('.').unwrap_or((s, ""));
    if secs.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let nanos: u64 = if frac.is_empty() {
        0
    } else {
        format!("{frac:0<9}").parse().map_err(|_| bad())?
    };
    secs.checked_mul(1_000_000_000)
        .and_then(|n| n.checked_add(nanos))
        .ok_or_else(bad)
}

/// Parses `X,Y` or `X,Y,THETA` (negative values welcome: `-5.1,-5.7`).
pub fn parse_pose(s: &str) -> Result<Pose, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{t}` is not a number (expected X,Y[,THETA])"))
        })
        .collect::<Result<_, _>>()?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err("coordinates must be finite".into());
    }
    match v.as_slice() {
        [x, y] => Ok(Pose {
            x: *x,
            y: *y,
            theta: None,
        }),
        [x, y, t] => Ok(Pose {
            x: *x,
            y: *y,
            theta: Some(pipeline::geom::wrap_angle(*t)),
        }),
        _ => Err(format!("expected X,Y or X,Y,THETA, got {} values", v.len())),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum QpArg {
    ClosedForm,
    Clarabel,
}

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").args(["recording", "map"])))]
pub struct DeployArgs {
    /// The robot, ws://HOST:PORT (e.g. ws://10.10.1.1:8080); not needed with --dry-run --pose.
    #[arg(long, value_parser = parse_robot_url, required_unless_present = "pose")]
    pub robot: Option<String>,
    /// With --dry-run: plan from this pose X,Y,THETA (world frame) instead of the robot's.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose, requires = "dry_run")]
    pub pose: Option<Pose>,
    /// `velocity` (streamed action-move under the CBF filter, then one settling goto) or
    /// `goto` (one action-goto per waypoint).
    #[arg(long, value_enum, default_value = "velocity")]
    pub follow: FollowMode,
    /// Control rate of velocity following (Hz, 5 to 50).
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Build the map from this recording...
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// ...or use this map_server map.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Goal X,Y[,THETA] in the planning frame.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub goal: Pose,
    /// p_world = R(THETA) p_map + (X, Y); identity by default (same boot as the recording).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose, default_value = "0,0,0")]
    pub map_to_world: Pose,
    /// Log every frame sent and received (JSON lines), with the follower's ticks and steps.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Write the deploy report (JSON: mode, outcome, final pose, every recovery step) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print the waypoints that would be sent, send nothing.
    #[arg(long)]
    pub dry_run: bool,
    #[command(flatten)]
    pub planning: PlanningArgs,
    #[command(flatten)]
    pub reading: ReadingArgs,
    #[command(flatten)]
    pub view: ViewArgs,
    /// Walking speed: the velocity follower's forward speed; in goto mode it sizes each leg's
    /// action-timeout.
    #[arg(long, default_value_t = 0.3)]
    pub speed_mps: f64,
    /// Paths to follow are planned this much further from obstacles than the inflation, so
    /// that pose noise, gait sway and tracking error have room before the filter brakes (m).
    #[arg(long, default_value_t = 0.1)]
    pub follow_margin_m: f64,
    /// Priority of the change-action-command privilege (also when reconnecting).
    #[arg(long, default_value_t = 0)]
    pub priority: i64,
    /// Plan and walk on the map the robot's perception streams make while it walks, replanning
    /// as it changes (velocity following; the goal is in Digit's `world`). Needs a near-field
    /// depth stream or a prior: --recording or --map, placed by --map-to-world, then the goal
    /// is in the prior's frame. What the sensors see replaces the prior, cell by cell.
    #[arg(long, requires = "robot", conflicts_with_all = ["dry_run", "follow"])]
    pub live: bool,
    /// With --live: the perception streams to map (default: every point stream offered).
    #[arg(long, value_delimiter = ',', requires = "live")]
    pub streams: Vec<String>,
    /// With --live: record the session (every frame the map took, as `map --record` does).
    #[arg(long, requires = "live")]
    pub record: Option<PathBuf>,
    /// With --live: the clouds from a Foxglove WebSocket server (foxglove_bridge),
    /// ws://HOST:PORT, instead of Digit's perception streams; the pose and the motion stay with
    /// --robot. --map-to-world places the clouds' planning frame (--frame, or chosen from the TF
    /// tree as replay chooses it) in Digit's `world`, and the goal is in that frame.
    #[arg(long, value_parser = parse_foxglove_url, requires = "live", conflicts_with = "streams")]
    pub foxglove: Option<String>,
    /// With --foxglove: the cloud topics to map (default: every PointCloud2 topic).
    #[arg(long, value_delimiter = ',', requires = "foxglove")]
    pub topics: Vec<String>,
    /// With --live: plan only through cells seen free (or free in the prior), for use with a
    /// prior: without one the goal must already be seen free when the walk starts. By default
    /// the planner may plan through unknown cells inside the map's area (the robot still walks
    /// only where it has seen free floor, and the path is checked again as it sees ahead).
    #[arg(long, requires = "live")]
    pub known_only: bool,
}

/// How `deploy` walks the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FollowMode {
    Velocity,
    Goto,
}

/// `ws://HOST:PORT` only: anything else is refused at once, with the right form.
/// A Foxglove WebSocket server's URL: ws://HOST:PORT, as a robot's.
fn parse_foxglove_url(s: &str) -> Result<String, String> {
    parse_robot_url(s).map_err(|_| {
        format!(
            "`{s}`: the Foxglove server is ws://HOST:PORT, e.g. ws://10.10.1.2:8765 (no TLS, no path)"
        )
    })
}

pub fn parse_robot_url(s: &str) -> Result<String, String> {
    let bad = || {
        format!("`{s}`: the robot is ws://HOST:PORT, e.g. ws://10.10.1.1:8080 (no TLS, no path)")
    };
    let rest = s.strip_prefix("ws://").ok_or_else(bad)?;
    let hostport = rest.trim_end_matches('/');
    let (host, port) = hostport.rsplit_once(':').ok_or_else(bad)?;
    if host.is_empty() || hostport.contains('/') || port.parse::<u16>().is_err() {
        return Err(bad());
    }
    Ok(s.trim_end_matches('/').to_string())
}

#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// The robot, ws://HOST:PORT (e.g. ws://10.10.1.1:8080): its perception streams.
    #[arg(long, value_parser = parse_robot_url, required_unless_present = "foxglove", conflicts_with = "foxglove")]
    pub robot: Option<String>,
    /// A Foxglove WebSocket server (foxglove_bridge), ws://HOST:PORT: its PointCloud2 topics and
    /// /tf, /tf_static, with no robot.
    #[arg(long, value_parser = parse_foxglove_url)]
    pub foxglove: Option<String>,
    /// With --foxglove: the cloud topics to map (default: every PointCloud2 topic).
    #[arg(long, value_delimiter = ',', conflicts_with = "robot")]
    pub topics: Vec<String>,
    /// With --foxglove: the planning frame (default: chosen from the TF tree as replay does).
    #[arg(long, conflicts_with = "robot")]
    pub frame: Option<String>,
    /// The perception streams to map (default: every point stream the robot offers).
    #[arg(long, value_delimiter = ',', conflicts_with = "foxglove")]
    pub streams: Vec<String>,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long, value_parser = parse_seconds)]
    pub seconds: Option<f64>,
    /// Record the session: every frame the map took, as a ROS 2 MCAP that `replay` reads back
    /// into the same map.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// The streams' matrix layout (default `row`: the manual's, each inner JSON array a column,
    /// as Agility's example reads it); a frame whose `T-base-to-stream` reads as the other
    /// layout, or whose matrices are not rigid in it, is refused and counted.
    #[arg(long, value_enum, conflicts_with = "foxglove")]
    pub stream_layout: Option<LayoutArg>,
    #[command(flatten)]
    pub view: ViewArgs,
    #[command(flatten)]
    pub planning: PlanningArgs,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("`{s}`: must be a positive number of seconds")),
    }
}

/// A perception stream's matrix layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LayoutArg {
    Row,
    Column,
}

impl LayoutArg {
    pub fn layout(self) -> digit_bridge::perception::Layout {
        match self {
            LayoutArg::Row => digit_bridge::perception::Layout::RowVector,
            LayoutArg::Column => digit_bridge::perception::Layout::ColumnVector,
        }
    }
}

/// The options every planning command takes.
#[derive(Debug, Clone, clap::Args)]
pub struct PlanningArgs {
    /// A TOML config overriding defaults ([ingest], [ground], [grid], [barrier], [plan], inflation_m).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1, value_parser = parse_count)]
    pub seed: u64,
    /// Parameter preset: `default`, or `paper` (the paper's CBF gains k0 = 4, k1 = 2, no grid
    /// guide); a config file may name its own (`preset = "paper"`). Layers, key by key:
    /// defaults, the preset, the file's keys, then the flags.
    #[arg(long)]
    pub preset: Option<String>,
    /// CBF-QP solver.
    #[arg(long, value_enum)]
    pub qp: Option<QpArg>,
    /// Wall-clock cap on planning (the iteration budget alone is deterministic).
    #[arg(long, value_parser = parse_count)]
    pub time_budget_ms: Option<u64>,
}

impl Default for PlanningArgs {
    fn default() -> Self {
        PlanningArgs {
            config: None,
            seed: 1,
            preset: None,
            qp: None,
            time_budget_ms: None,
        }
    }
}
