//! `--view`: the live Foxglove view. It binds before any work is done (a port in use fails at
//! once). Foxglove keeps no messages for clients that connect later, so whenever a client
//! subscribes the scene is logged again (and every second besides): a late client gets the
//! whole scene at once. Only channels that something is logged on are advertised.

use std::future::Future;
use std::io::Write;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use pipeline::render::Scene;
use tokio::sync::Notify;

/// The scene is logged again this often besides.
const REFRESH: Duration = Duration::from_secs(1);

/// How long a burst of subscriptions (a client subscribes channel by channel) is let finish
/// before the scene is logged again, once for all of them.
const SETTLE: Duration = Duration::from_millis(50);

/// A bound Foxglove WebSocket server and the scene it serves.
#[derive(Debug)]
pub struct View {
    scene: Scene,
    server: foxglove::WebSocketServerHandle,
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
    /// Binds `addr` (`HOST:PORT`) and prints the address clients connect to.
    pub async fn bind(addr: &str, name: &str) -> anyhow::Result<View> {
        let (host, port) = split_addr(addr)?;
        let ctx = foxglove::Context::new();
        let scene = Scene::new(&ctx);
        let subscribed = Arc::new(Notify::new());
        let server = ctx
            .websocket_server()
            .name(name)
            .listener(Arc::new(OnSubscribe(subscribed.clone())))
            .bind(host.clone(), port)
            .start()
            .await
            .with_context(|| format!("starting the live view on {addr}"))?;
        println!(
            "live view: ws://{host}:{} (Foxglove: Open connection, Foxglove WebSocket)",
            server.port()
        );
        std::io::stdout().flush()?;
        Ok(View {
            scene,
            server,
            subscribed,
        })
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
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
    pub async fn serve_until_ctrl_c(self, show: impl Fn(&Scene, bool)) {
        self.serve_until(show, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await;
    }

    /// Keeps showing `show` until `stop` (a signal) resolves, then closes the server.
    pub async fn serve_until(self, show: impl Fn(&Scene, bool), stop: impl Future) {
        println!("live view: still serving; Ctrl-C to stop");
        let _ = std::io::stdout().flush();
        self.showing(show, stop, true).await;
        let _ = self.server.stop();
    }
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
