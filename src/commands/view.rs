//! `--view`: the live Foxglove view. It binds before any work is done (a port in use fails at
//! once). Foxglove keeps no messages for clients that connect later, so whenever a client
//! subscribes the scene is logged again (and every second besides): a late client gets the
//! whole scene at once. Only channels that something is logged on are advertised.

use std::future::Future;
use std::io::Write;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use digit_planner::deploy::live::Snapshot;
use pipeline::render::Scene;
use tokio::sync::Notify;

/// The scene is logged again this often besides.
const REFRESH: Duration = Duration::from_secs(1);

/// How long a burst of subscriptions (a client subscribes channel by channel) is let finish
/// before the scene is logged again, once for all of them.
const SETTLE: Duration = Duration::from_millis(50);

/// A Foxglove WebSocket view: its port held from the start, its server started once the
/// scene exists (see [`View::open`]), and the scene it serves.
#[derive(Debug)]
pub struct View {
    scene: Arc<Scene>,
    ctx: Arc<foxglove::Context>,
    name: String,
    addr: String,
    host: String,
    port: u16,
    /// The port, held until the server takes it.
    reserved: Option<std::net::TcpListener>,
    server: Option<foxglove::WebSocketServerHandle>,
    subscribed: Arc<Notify>,
}

/// Wakes the view when a client subscribes to a channel.
struct OnSubscribe(Arc<Notify>);

impl foxglove::websocket::ServerListener for OnSubscribe {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        self.0.notify_one();
    }
}

impl View {
    /// Takes the port of `addr` (`HOST:PORT`) and prints the address clients connect to.
    /// Clients are served once [`View::open`] has made the scene's channels: the Foxglove SDK
    /// advertises a channel made while a client is connected before it can take the client's
    /// subscription (one fast enough is refused, "Unknown channel ID", and never gets that
    /// channel), while channels that exist when a client connects are safe. Foxglove retries a
    /// refused connection by itself.
    pub async fn bind(addr: &str, name: &str) -> anyhow::Result<View> {
        let (host, port) = split_addr(addr)?;
        let reserved = std::net::TcpListener::bind((host.as_str(), port))
            .with_context(|| format!("starting the live view on {addr}"))?;
        let port = reserved.local_addr()?.port();
        println!("live view: ws://{host}:{port} (Foxglove: Open connection, Foxglove WebSocket)");
        std::io::stdout().flush()?;
        let ctx = foxglove::Context::new();
        Ok(View {
            scene: Arc::new(Scene::new(&ctx)),
            ctx,
            name: name.to_string(),
            addr: addr.to_string(),
            host,
            port,
            reserved: Some(reserved),
            server: None,
            subscribed: Arc::new(Notify::new()),
        })
    }

    /// Makes the scene's channels with `first` (logging it once, to nobody), then serves them.
    pub async fn open(&mut self, first: impl Fn(&Scene)) -> anyhow::Result<()> {
        if self.server.is_some() {
            return Ok(());
        }
        first(&self.scene);
        drop(self.reserved.take());
        let server = self
            .ctx
            .websocket_server()
            .name(self.name.clone())
            .listener(Arc::new(OnSubscribe(self.subscribed.clone())))
            .bind(self.host.clone(), self.port)
            .start()
            .await
            .with_context(|| format!("starting the live view on {}", self.addr))?;
        self.server = Some(server);
        Ok(())
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The scene, for a thread that draws on it.
    pub fn shared_scene(&self) -> Arc<Scene> {
        self.scene.clone()
    }

    /// Runs `until` while logging `show` now and again whenever a client subscribes (`show`'s
    /// second argument true); with `refresh`, every second besides (false), so that a client
    /// whose subscription crossed a logging gets the scene within a second whatever happens.
    /// (A walk's view does without: logging the scene takes the control loop's time.)
    /// `until`'s output.
    pub async fn showing<T>(
        &self,
        show: impl Fn(&Scene, bool),
        until: impl Future<Output = T>,
        refresh: bool,
    ) -> T {
        tokio::pin!(until);
        let mut subscribed = true;
        loop {
            show(&self.scene, subscribed);
            subscribed = tokio::select! {
                r = &mut until => return r,
                () = async {
                    self.subscribed.notified().await;
                    tokio::time::sleep(SETTLE).await;
                } => true,
                () = tokio::time::sleep(REFRESH), if refresh => false,
            };
        }
    }

    /// Keeps showing `show` until Ctrl-C, then closes the server.
    pub async fn serve_until_ctrl_c(self, show: impl Fn(&Scene, bool)) -> anyhow::Result<()> {
        self.serve_until(show, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
    }

    /// Keeps showing `show` until `stop` (a signal) resolves, then closes the server.
    pub async fn serve_until(
        mut self,
        show: impl Fn(&Scene, bool),
        stop: impl Future,
    ) -> anyhow::Result<()> {
        self.open(|s| show(s, false)).await?;
        println!("live view: still serving; Ctrl-C to stop");
        let _ = std::io::stdout().flush();
        self.showing(show, stop, true).await;
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
        Ok(())
    }
}

/// A live walk's view: what the world thread's snapshots show, drawn on a thread of its own
/// (the drive loop never waits for a viewer), and the last one kept for a client that
/// subscribes later.
#[derive(Debug, Default, Clone)]
pub struct LiveShown {
    last: Arc<std::sync::Mutex<Option<Arc<Snapshot>>>>,
    /// How the walk ended, once it has (in place of the last snapshot's state).
    ended: Arc<std::sync::Mutex<Option<(String, bool)>>>,
}

impl LiveShown {
    /// Draws every snapshot `rx` gives on `scene` until its sender is gone (the walk's world
    /// thread ended); a slow draw skips to the latest.
    pub fn draw(
        &self,
        scene: Arc<Scene>,
        mut rx: tokio::sync::watch::Receiver<Option<Arc<Snapshot>>>,
        rt: tokio::runtime::Handle,
    ) -> std::thread::JoinHandle<()> {
        let last = self.last.clone();
        std::thread::spawn(move || {
            let mut state: Option<String> = None;
            while rt.block_on(rx.changed()).is_ok() {
                let Some(s) = rx.borrow_and_update().clone() else {
                    continue;
                };
                let new_state = state.as_deref() != Some(s.state.as_str());
                show_snapshot(&scene, &s, new_state);
                state = Some(s.state.clone());
                *last
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(s);
            }
        })
    }

    /// The last snapshot again, and the state (a client just subscribed).
    pub fn show(&self, scene: &Scene) {
        let last = self
            .last
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        let ended = self
            .ended
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        if let Some(s) = last {
            show_snapshot(scene, &s, ended.is_none());
        }
        if let Some((text, warning)) = ended {
            scene.log_state(now_ns(), &text, warning);
        }
    }

    /// The walk's end, shown now and to every client that subscribes later.
    pub fn end(&self, scene: &Scene, text: String, warning: bool) {
        scene.log_state(now_ns(), &text, warning);
        *self
            .ended
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some((text, warning));
    }
}

/// The live map in force (the filter's grid and barriers: what guards the robot), the path,
/// the goal, the obstacle points and the robot's frame, in `world`; the state with `state`.
fn show_snapshot(scene: &Scene, s: &Snapshot, state: bool) {
    let stamp_ns = now_ns();
    let side = &s.version.filter;
    let path: Vec<[f64; 2]> = s.path.iter().map(|p| [p.x, p.y]).collect();
    let overlay = pipeline::render::Overlay {
        inflated: Some(&side.inflated),
        barriers: Some(&side.barriers.set),
        start: None,
        goal: Some(s.goal),
        trail: &[],
        tree: &[],
        path: &path,
    };
    let info = pipeline::render::SceneInfo {
        frame_id: "world",
        stamp_ns,
        points: &s.points,
        placed: s.base.map(|p| ("base_link", p)),
    };
    scene.log_plan(&side.grid, &overlay, &info);
    if state {
        scene.log_state(stamp_ns, &s.state, s.warning);
    }
}

/// Now, in nanoseconds since the Unix epoch (the views' stamps).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `--view ADDR` bound on a runtime of its own (for the commands that have none): the runtime
/// and the view, or neither when no view was asked for.
pub fn bind_blocking(
    addr: Option<&str>,
) -> anyhow::Result<Option<(tokio::runtime::Runtime, View)>> {
    let Some(addr) = addr else {
        return Ok(None);
    };
    let rt = super::runtime()?;
    let view = rt.block_on(View::bind(addr, "digit-planner"))?;
    Ok(Some((rt, view)))
}

/// `HOST:PORT` (IPv6 in brackets) into its parts.
pub fn split_addr(addr: &str) -> anyhow::Result<(String, u16)> {
    let sock: std::net::SocketAddr = addr
        .parse()
        .with_context(|| format!("--view {addr}: expected HOST:PORT, e.g. 127.0.0.1:8765"))?;
    Ok((sock.ip().to_string(), sock.port()))
}
