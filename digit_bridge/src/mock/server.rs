//! The mock's websocket server: the subprotocol check at the handshake, one task per
//! connection (its writer, the half-open and delay faults), and the accept loop.

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{
    ErrorResponse, Request as HttpRequest, Response,
};
use tokio_tungstenite::tungstenite::http;

use super::handlers::handle;
use super::robot::{Conn, Robot};
use super::{Mock, MockConfig};
use crate::protocol::SUBPROTOCOL;

/// Runs the server on a bound listener until `shutdown` completes (the mini-redis way: tests
/// bind `127.0.0.1:0` and run it in-process).
pub async fn run(listener: TcpListener, cfg: MockConfig, shutdown: impl Future<Output = ()>) {
    let mut cfg = cfg;
    if let Ok(a) = listener.local_addr() {
        cfg.stream_host = a.ip();
    }
    serve_on(&Mock::start(cfg), listener, shutdown).await;
}

/// Serves every connection to `listener` with `mock` (a mock the caller keeps, to read its
/// true state) until `shutdown` completes. Its streams bind on the mock's `stream_host`.
pub async fn serve_on(mock: &Mock, listener: TcpListener, shutdown: impl Future<Output = ()>) {
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            acc = listener.accept() => {
                if let Ok((stream, _)) = acc {
                    mock.serve(stream);
                }
            }
        }
    }
}

fn check_subprotocol(
    refuse: bool,
) -> impl FnOnce(&HttpRequest, Response) -> Result<Response, ErrorResponse> {
    move |req: &HttpRequest, mut resp: Response| {
        let reject = |code: u16, msg: &str| {
            let mut e = ErrorResponse::new(Some(msg.to_string()));
            *e.status_mut() =
                http::StatusCode::from_u16(code).unwrap_or(http::StatusCode::BAD_REQUEST);
            e
        };
        if refuse {
            return Err(reject(503, "refusing connections (injected fault)"));
        }
        let offered = req
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if !offered.split(',').any(|p| p.trim() == SUBPROTOCOL) {
            return Err(reject(400, "subprotocol json-v1-agility required"));
        }
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            http::HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    }
}

pub(super) async fn serve<S>(stream: S, id: u64, robot: Arc<Mutex<Robot>>)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let refuse = robot.lock().map(|r| r.cfg.faults.refuse).unwrap_or(true);
    let Ok(ws) = tokio_tungstenite::accept_hdr_async(stream, check_subprotocol(refuse)).await
    else {
        return;
    };
    let (mut sink, mut source) = ws.split();
    let (tx, mut rx) = mpsc::unbounded_channel::<Message>();
    let frozen = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let delay = match robot.lock() {
        Ok(mut r) => {
            r.conns.insert(
                id,
                Conn {
                    tx: tx.clone(),
                    frozen: frozen.clone(),
                },
            );
            r.cfg.faults.delay_ms
        }
        Err(_) => return,
    };
    let is_frozen = {
        let f = frozen.clone();
        move || f.load(std::sync::atomic::Ordering::SeqCst)
    };
    let wfrozen = is_frozen.clone();
    let writer = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            if wfrozen() {
                // Half-open: nothing more goes out, and the socket stays open.
                std::future::pending::<()>().await;
            }
            let close = matches!(m, Message::Close(_));
            if sink.send(m).await.is_err() || close {
                break;
            }
        }
        let _ = sink.close().await;
    });
    loop {
        // Half-open: stop reading (so not even pings are answered), keep the socket open
        // until the server shuts down.
        let next = tokio::select! {
            m = source.next() => m,
            _ = async {
                while !is_frozen() {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            } => {
                std::future::pending::<()>().await;
                None
            }
        };
        let Some(Ok(msg)) = next else { break };
        let text = match msg {
            Message::Text(t) => t.to_string(),
            Message::Close(_) => break,
            _ => continue,
        };
        if delay > 0 {
            tokio::time::sleep(Duration::from_millis(delay)).await;
        }
        let starts = {
            let Ok(mut r) = robot.lock() else { break };
            if !r.conns.contains_key(&id) {
                break; // dropped by a fault
            }
            handle(&mut r, id, &text);
            std::mem::take(&mut r.stream_starts)
        };
        for s in starts {
            start_stream(&robot, s).await;
        }
    }
    if let Ok(mut r) = robot.lock() {
        r.conns.remove(&id);
        r.queries.retain(|q| q.conn != id);
        if r.holder.is_some_and(|h| h.conn == id) {
            r.holder = None;
        }
        // A transient session's actions are discarded when its websocket closes and the
        // robot idles (the manual); `disconnect=keep` models a robot that walks on.
        if !r.cfg.faults.keep_walking_on_disconnect
            && r.action.as_ref().is_some_and(|a| a.conn == id)
        {
            r.action = None;
        }
    }
    drop(tx);
    writer.abort();
}

/// Binds a port for a started stream, serves it, and answers the start with the port.
async fn start_stream(robot: &Arc<Mutex<Robot>>, s: super::sensors::PendingStart) {
    let (host, sensors, style) = match robot.lock() {
        Ok(r) => (
            r.cfg.stream_host,
            r.cfg.sensors.clone(),
            super::streams::FrameStyle {
                layout: r.cfg.stream_layout,
                sensor_key: r.cfg.sensor_transform_key,
            },
        ),
        Err(_) => return,
    };
    let Some(sensors) = sensors else { return };
    let reply = match TcpListener::bind((host, 0)).await {
        Ok(l) => {
            let port = l.local_addr().map_or(0, |a| a.port());
            let (conn, refnum) = (s.conn, s.refnum);
            tokio::spawn(super::streams::serve_stream(
                l,
                robot.clone(),
                sensors,
                s,
                style,
            ));
            (
                conn,
                refnum,
                crate::protocol::Event::PerceptionStreamResponse { port },
            )
        }
        Err(e) => (
            s.conn,
            s.refnum,
            crate::protocol::Event::Error {
                info: format!("no port for the stream: {e}"),
            },
        ),
    };
    if let Ok(r) = robot.lock() {
        r.send(reply.0, &reply.2, reply.1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(protocols: Option<&str>) -> HttpRequest {
        let mut b = HttpRequest::builder().uri("ws://127.0.0.1/");
        if let Some(p) = protocols {
            b = b.header("Sec-WebSocket-Protocol", p);
        }
        b.body(()).unwrap()
    }

    #[test]
    fn the_handshake_needs_the_subprotocol_and_answers_with_it() {
        let ok =
            check_subprotocol(false)(&offer(Some("other, json-v1-agility")), Response::new(()))
                .unwrap();
        assert_eq!(
            ok.headers().get("Sec-WebSocket-Protocol").unwrap(),
            SUBPROTOCOL
        );
        let no = check_subprotocol(false)(&offer(None), Response::new(())).unwrap_err();
        assert_eq!(no.status(), 400);
        let refused =
            check_subprotocol(true)(&offer(Some(SUBPROTOCOL)), Response::new(())).unwrap_err();
        assert_eq!(refused.status(), 503);
    }
}
