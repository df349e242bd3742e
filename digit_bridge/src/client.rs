//! A client of Digit's JSON API over tokio-tungstenite.
//!
//! Subprotocol `json-v1-agility`; refnums unique per connection (from 1); replies and action
//! statuses routed by refnum to whoever sent the message (a `warning` never ends a request);
//! keepalive pings every second; connection with retries and capped backoff (0.04 s x 1.5, at
//! most 1 s, as Agility's SDK); request timeouts. Every frame sent and received can be logged
//! as JSON lines.

use std::collections::HashMap;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

use crate::protocol::{Event, Frame, Request, SUBPROTOCOL};

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("cannot connect to {url} after {attempts} attempts: {last}")]
    Connect {
        url: String,
        attempts: usize,
        last: String,
    },
    #[error("the connection to the robot is lost")]
    Lost,
    #[error("no reply to `{kind}` within {secs:.1} s")]
    Timeout { kind: String, secs: f64 },
    #[error("the robot answered `{kind}` with an error: {info}")]
    Robot { kind: String, info: String },
    #[error("log file: {0}")]
    Log(String),
}

/// The route of a reply that came without a refnum: the one request waiting for its kind (a
/// warning, once per connection); none when there are none or several.
fn unnumbered(
    routes: &Routes,
    f: &Frame,
    warned: &std::sync::atomic::AtomicBool,
) -> Option<mpsc::UnboundedSender<Frame>> {
    let (_, asked) = UNNUMBERED_REPLIES
        .iter()
        .find(|(reply, _)| *reply == f.kind)?;
    let m = routes.lock().ok()?;
    let mut waiting = m.iter().filter(|(_, (kind, _))| kind == asked);
    let (r, (_, tx)) = waiting.next()?;
    if waiting.next().is_some() {
        tracing::warn!(
            "{} without a refnum while several {asked} wait: dropped",
            f.kind
        );
        return None;
    }
    if !warned.swap(true, Ordering::Relaxed) {
        tracing::warn!(
            "the robot sent {} without a refnum; taken as the answer to {asked} {r}",
            f.kind
        );
    }
    Some(tx.clone())
}

/// Where each refnum's messages go, with the kind of message that was sent under it.
type Routes = Arc<Mutex<HashMap<u64, (String, mpsc::UnboundedSender<Frame>)>>>;

/// Replies the robot may send without the request's refnum (Agility's own example sends
/// `perception-stream-start` with none and reads the next message), with the request they
/// answer: taken when exactly one such request is waiting.
const UNNUMBERED_REPLIES: [(&str, &str); 1] =
    [("perception-stream-response", "perception-stream-start")];

/// A frame log shared by the reader and the writer.
#[derive(Debug, Clone, Default)]
pub struct FrameLog(Option<Arc<Mutex<std::fs::File>>>);

impl FrameLog {
    pub fn create(path: &std::path::Path) -> Result<Self, ClientError> {
        let f = std::fs::File::create(path)
            .map_err(|e| ClientError::Log(format!("{}: {e}", path.display())))?;
        Ok(FrameLog(Some(Arc::new(Mutex::new(f)))))
    }
    /// A record of the client's own (a control tick, say) beside the frames.
    pub fn note(&self, v: &Value) {
        if let Some(f) = &self.0
            && let Ok(mut f) = f.lock()
        {
            let t = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            let _ = writeln!(
                f,
                "{}",
                serde_json::json!({"t": t, "dir": "note", "note": v})
            );
        }
    }

    fn write(&self, dir: &str, text: &str) {
        if let Some(f) = &self.0
            && let Ok(mut f) = f.lock()
        {
            let t = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            let frame: Value =
                serde_json::from_str(text).unwrap_or(Value::String(text.to_string()));
            let _ = writeln!(
                f,
                "{}",
                serde_json::json!({"t": t, "dir": dir, "frame": frame})
            );
        }
    }
}

/// Connection settings.
#[derive(Debug, Clone)]
pub struct ConnectOptions {
    pub attempts: usize,
    pub request_timeout: Duration,
    /// Time allowed for connecting, every attempt and backoff included.
    pub connect_timeout: Duration,
    /// No frame (not even a pong to the 1 s pings) for this long: the link is lost. The SDK's
    /// figure is 3 s.
    pub liveness_timeout: Duration,
    pub log: FrameLog,
}

impl Default for ConnectOptions {
    fn default() -> Self {
        ConnectOptions {
            attempts: 50,
            request_timeout: Duration::from_secs(3),
            connect_timeout: Duration::from_secs(5),
            liveness_timeout: Duration::from_secs(3),
            log: FrameLog::default(),
        }
    }
}

/// A live connection.
#[derive(Debug)]
pub struct Client {
    out: mpsc::UnboundedSender<Message>,
    routes: Routes,
    next: AtomicU64,
    lost: Arc<std::sync::atomic::AtomicBool>,
    log: FrameLog,
    pub request_timeout: Duration,
}

impl Client {
    /// Connects, retrying a refused connection with capped backoff.
    pub async fn connect(url: &str, opts: ConnectOptions) -> Result<Client, ClientError> {
        let started = tokio::time::Instant::now();
        let deadline = started + opts.connect_timeout;
        let mut delay = Duration::from_millis(40);
        let mut last = String::new();
        let mut attempts = 0;
        let fail = |attempts: usize, last: String| ClientError::Connect {
            url: url.into(),
            attempts,
            last,
        };
        while attempts < opts.attempts.max(1) {
            attempts += 1;
            let mut req = url
                .into_client_request()
                .map_err(|e| fail(attempts, e.to_string()))?;
            req.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                HeaderValue::from_static(SUBPROTOCOL),
            );
            match tokio::time::timeout_at(deadline, tokio_tungstenite::connect_async(req)).await {
                Ok(Ok((ws, _))) => return Ok(Self::start(ws, opts)),
                Ok(Err(e)) => {
                    // Errors a retry cannot heal end the attempts at once: a 4xx answer, a bad
                    // URL, a broken handshake (a busy 5xx or a refused connection may pass).
                    use tokio_tungstenite::tungstenite::Error as E;
                    let permanent = match &e {
                        E::Url(_) | E::HttpFormat(_) | E::Protocol(_) => true,
                        E::Http(r) => r.status().is_client_error(),
                        _ => false,
                    };
                    last = e.to_string();
                    if permanent {
                        return Err(fail(attempts, last));
                    }
                }
                Err(_) => {
                    last = format!(
                        "no connection within the connect timeout ({:.1} s)",
                        opts.connect_timeout.as_secs_f64()
                    );
                    break;
                }
            }
            // Back off (0.04 s x 1.5, at most 1 s, as the SDK), within the connect timeout.
            let wake = (tokio::time::Instant::now() + delay).min(deadline);
            if wake >= deadline {
                break;
            }
            tokio::time::sleep_until(wake).await;
            delay = (delay.mul_f64(1.5)).min(Duration::from_secs(1));
        }
        Err(fail(
            attempts,
            format!(
                "{last} (tried for {:.1} s)",
                started.elapsed().as_secs_f64()
            ),
        ))
    }

    /// A client over an already open byte stream (the websocket handshake is done here):
    /// for tests over `tokio::io::duplex`, where tokio's paused clock is exact.
    pub async fn over<S>(stream: S, opts: ConnectOptions) -> Result<Client, ClientError>
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let bad = |e: String| ClientError::Connect {
            url: "(stream)".into(),
            attempts: 1,
            last: e,
        };
        let mut req = "ws://robot/"
            .into_client_request()
            .map_err(|e| bad(e.to_string()))?;
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        let (ws, _) = tokio_tungstenite::client_async(req, stream)
            .await
            .map_err(|e| bad(e.to_string()))?;
        Ok(Self::start(ws, opts))
    }

    fn start<S>(ws: tokio_tungstenite::WebSocketStream<S>, opts: ConnectOptions) -> Client
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let (mut sink, mut source) = ws.split();
        let (out, mut rx) = mpsc::unbounded_channel::<Message>();
        let routes: Routes = Arc::new(Mutex::new(HashMap::new()));
        let log = opts.log.clone();
        let wlog = log.clone();
        // When the last frame arrived: a pong deadline and a read timeout in one.
        let heard = Arc::new(Mutex::new(tokio::time::Instant::now()));
        let heard_w = heard.clone();
        let liveness = opts.liveness_timeout;
        let lost = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (dead_tx, mut dead_rx) = tokio::sync::oneshot::channel::<()>();
        tokio::spawn(async move {
            let mut ping = tokio::time::interval(Duration::from_secs(1));
            let mut dead_tx = Some(dead_tx);
            loop {
                tokio::select! {
                    m = rx.recv() => {
                        let Some(m) = m else { break };
                        if let Message::Text(t) = &m {
                            wlog.write("sent", t.as_str());
                        }
                        if sink.send(m).await.is_err() { break }
                    }
                    _ = ping.tick() => {
                        let silent = heard_w.lock().map_or(Duration::ZERO, |h| h.elapsed());
                        if silent > liveness {
                            tracing::warn!("no frame from the robot for {:.1} s: the link is lost", silent.as_secs_f64());
                            if let Some(tx) = dead_tx.take() {
                                let _ = tx.send(());
                            }
                            break;
                        }
                        if sink.send(Message::Ping(Vec::new().into())).await.is_err() { break }
                    }
                }
            }
            let _ = sink.close().await;
        });
        let r2 = routes.clone();
        let lost2 = lost.clone();
        let warned = std::sync::atomic::AtomicBool::new(false);
        tokio::spawn(async move {
            loop {
                let m = tokio::select! {
                    m = source.next() => m,
                    _ = &mut dead_rx => None,
                };
                let Some(Ok(m)) = m else { break };
                if let Ok(mut h) = heard.lock() {
                    *h = tokio::time::Instant::now();
                }
                let Message::Text(t) = m else { continue };
                log.write("received", t.as_str());
                match Frame::parse(t.as_str()) {
                    Ok(f) => {
                        if let Event::Warning { info } = Event::read(&f) {
                            tracing::warn!("robot warning (refnum {:?}): {info}", f.refnum);
                            continue;
                        }
                        let route = match f.refnum {
                            Some(r) => r2.lock().ok().and_then(|m| m.get(&r).map(|x| x.1.clone())),
                            None => unnumbered(&r2, &f, &warned),
                        };
                        match route {
                            Some(tx) => {
                                let _ = tx.send(f);
                            }
                            None => {
                                tracing::debug!("unsolicited {} {:?}", f.kind, f.refnum);
                            }
                        }
                    }
                    Err(e) => tracing::warn!("robot sent a frame we cannot read ({e}): {t}"),
                }
            }
            // Lost: every waiting request sees its channel close, and no new one is taken.
            if let Ok(mut m) = r2.lock() {
                lost2.store(true, Ordering::SeqCst);
                m.clear();
            }
        });
        Client {
            out,
            routes,
            next: AtomicU64::new(1),
            lost,
            log: opts.log,
            request_timeout: opts.request_timeout,
        }
    }

    /// Writes a record of the client's own to the frame log (if any).
    pub fn note(&self, v: &Value) {
        self.log.note(v);
    }

    /// Sends a request with a fresh refnum; every later message with that refnum (replies,
    /// statuses, periodic results) arrives on the returned channel.
    pub fn send(&self, r: &Request) -> Result<(u64, mpsc::UnboundedReceiver<Frame>), ClientError> {
        self.send_raw(r.kind(), r.fields())
    }

    /// Sends and waits for the reply (warnings do not count); an `error` reply is an error.
    pub async fn request(&self, r: &Request) -> Result<Frame, ClientError> {
        self.request_raw(r.kind(), r.fields()).await
    }

    /// Sends a frame built by hand (for a message this crate does not type, or a malformed one
    /// in a test) with a fresh refnum.
    pub fn send_raw(
        &self,
        kind: &str,
        fields: Value,
    ) -> Result<(u64, mpsc::UnboundedReceiver<Frame>), ClientError> {
        let refnum = self.next.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = mpsc::unbounded_channel();
        {
            let mut routes = self.routes.lock().map_err(|_| ClientError::Lost)?;
            if self.lost.load(Ordering::SeqCst) {
                return Err(ClientError::Lost);
            }
            routes.insert(refnum, (kind.to_string(), tx));
        }
        let f = Frame::new(kind, fields, Some(refnum));
        self.out
            .send(Message::text(f.to_text()))
            .map_err(|_| ClientError::Lost)?;
        Ok((refnum, rx))
    }

    /// Sends without waiting for anything (no refnum).
    pub fn notify(&self, r: &Request) -> Result<(), ClientError> {
        self.out
            .send(Message::text(r.frame(None).to_text()))
            .map_err(|_| ClientError::Lost)
    }

    /// [`Client::request`] for a frame built by hand.
    pub async fn request_raw(&self, kind: &str, fields: Value) -> Result<Frame, ClientError> {
        let (refnum, mut rx) = self.send_raw(kind, fields)?;
        let secs = self.request_timeout.as_secs_f64();
        let r = tokio::time::timeout(self.request_timeout, rx.recv()).await;
        self.forget(refnum);
        match r {
            Err(_) => Err(ClientError::Timeout {
                kind: kind.into(),
                secs,
            }),
            Ok(None) => Err(ClientError::Lost),
            Ok(Some(f)) if f.kind == "error" => Err(ClientError::Robot {
                kind: kind.into(),
                info: f.str("info").unwrap_or("").into(),
            }),
            Ok(Some(f)) => Ok(f),
        }
    }

    /// Stops routing a refnum.
    pub fn forget(&self, refnum: u64) {
        if let Ok(mut m) = self.routes.lock() {
            m.remove(&refnum);
        }
    }

    /// Closes the connection (after what was queued has been sent).
    pub async fn close(self) {
        let _ = self.out.send(Message::Close(None));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    pub fn is_open(&self) -> bool {
        !self.out.is_closed() && !self.lost.load(Ordering::SeqCst)
    }
}
