//! A client for the Foxglove WebSocket protocol, as `foxglove_bridge` and the Foxglove SDK's
//! server speak it: ROS 2 topics without ROS.
//!
//! [`Session`] is sans-IO: it takes the server's text and binary frames and says what to send
//! back (subscriptions) and what arrived (messages with their channel). [`connect`] runs it over
//! a websocket. The subprotocols offered are `foxglove.sdk.v1` (current `foxglove_bridge`
//! releases are built on the SDK) and `foxglove.websocket.v1` (older ones); `foxglove.sdk.v1.1`
//! is not offered, so schemas come inline in each advertisement.
//!
//! Only channels whose schema is wanted (by default `sensor_msgs/msg/PointCloud2` and
//! `tf2_msgs/msg/TFMessage`) in the `cdr` encoding are subscribed, optionally only some topics;
//! channels advertised or unadvertised later are followed. A frame that cannot be read is
//! counted and named, never fatal.

use std::collections::BTreeMap;

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// The subprotocols offered, preferred first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// The schemas read by default.
pub const POINT_CLOUD: &str = "sensor_msgs/msg/PointCloud2";
pub const TF: &str = "tf2_msgs/msg/TFMessage";

/// A channel the server advertised.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
}

/// One message of a subscribed channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Received {
    pub channel: Channel,
    /// The server's log time (nanoseconds).
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

/// What the session counted.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub messages: u64,
    /// Channels advertised but not subscribed (another schema, encoding or topic).
    pub not_subscribed: u64,
    pub unadvertised: u64,
    /// Frames that could not be read (bad JSON, short binary frames, unknown subscriptions).
    pub bad_frames: u64,
    /// The last such frame, named.
    pub last_bad: Option<String>,
    /// Messages of other kinds (status, time, ...), let go.
    pub ignored: u64,
}

impl Counts {
    /// Adds another connection's counts (its last bad frame, if any, is the last).
    pub fn absorb(&mut self, o: &Counts) {
        self.messages += o.messages;
        self.not_subscribed += o.not_subscribed;
        self.unadvertised += o.unadvertised;
        self.bad_frames += o.bad_frames;
        self.ignored += o.ignored;
        if o.last_bad.is_some() {
            self.last_bad.clone_from(&o.last_bad);
        }
    }
}

/// Which channels to subscribe.
#[derive(Debug, Clone)]
pub struct Wanted {
    pub schemas: Vec<String>,
    /// Topics to read; empty: every topic of a wanted schema.
    pub topics: Vec<String>,
}

impl Default for Wanted {
    fn default() -> Self {
        Wanted {
            schemas: vec![POINT_CLOUD.into(), TF.into()],
            topics: Vec::new(),
        }
    }
}

/// The protocol's state on the client side, without I/O.
#[derive(Debug)]
pub struct Session {
    wanted: Wanted,
    pub server_name: Option<String>,
    /// Subscription id -> channel.
    subscribed: BTreeMap<u32, Channel>,
    next_id: u32,
    pub counts: Counts,
}

impl Session {
    pub fn new(wanted: Wanted) -> Self {
        Session {
            wanted,
            server_name: None,
            subscribed: BTreeMap::new(),
            next_id: 1,
            counts: Counts::default(),
        }
    }

    /// The channels subscribed now.
    pub fn channels(&self) -> impl Iterator<Item = &Channel> {
        self.subscribed.values()
    }

    fn bad(&mut self, why: String) {
        self.counts.bad_frames += 1;
        tracing::debug!("foxglove: {why}");
        self.counts.last_bad = Some(why);
    }

    /// A text frame from the server; returns the text frames to send back.
    pub fn on_text(&mut self, text: &str) -> Vec<String> {
        let v: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => {
                self.bad(format!("a text frame that is not JSON: {e}"));
                return vec![];
            }
        };
        match v["op"].as_str() {
            Some("serverInfo") => {
                self.server_name = v["name"].as_str().map(str::to_string);
                vec![]
            }
            Some("advertise") => self.on_advertise(&v),
            Some("unadvertise") => {
                let ids: Vec<u64> = v["channelIds"]
                    .as_array()
                    .map(|a| a.iter().filter_map(serde_json::Value::as_u64).collect())
                    .unwrap_or_default();
                let gone: Vec<u32> = self
                    .subscribed
                    .iter()
                    .filter(|(_, c)| ids.contains(&c.id))
                    .map(|(s, _)| *s)
                    .collect();
                for s in gone {
                    if let Some(c) = self.subscribed.remove(&s) {
                        tracing::info!("foxglove: {} unadvertised", c.topic);
                        self.counts.unadvertised += 1;
                    }
                }
                vec![]
            }
            Some(_) => {
                self.counts.ignored += 1;
                vec![]
            }
            None => {
                self.bad("a text frame without an op".into());
                vec![]
            }
        }
    }

    fn on_advertise(&mut self, v: &serde_json::Value) -> Vec<String> {
        let Some(list) = v["channels"].as_array() else {
            self.bad("an advertisement without channels".into());
            return vec![];
        };
        let mut subs = vec![];
        for c in list {
            let (Some(id), Some(topic), Some(encoding), Some(schema_name)) = (
                c["id"].as_u64(),
                c["topic"].as_str(),
                c["encoding"].as_str(),
                c["schemaName"].as_str(),
            ) else {
                self.bad(format!(
                    "a channel without id, topic, encoding or schemaName: {c}"
                ));
                continue;
            };
            let ch = Channel {
                id,
                topic: topic.into(),
                encoding: encoding.into(),
                schema_name: schema_name.into(),
            };
            let wanted = ch.encoding == "cdr"
                && self.wanted.schemas.contains(&ch.schema_name)
                && (self.wanted.topics.is_empty() || self.wanted.topics.contains(&ch.topic));
            if !wanted {
                tracing::debug!(
                    "foxglove: not reading {} ({}, {})",
                    ch.topic,
                    ch.schema_name,
                    ch.encoding
                );
                self.counts.not_subscribed += 1;
                continue;
            }
            // A channel advertised again (same id) replaces its subscription.
            self.subscribed.retain(|_, old| old.id != id);
            let sub = self.next_id;
            self.next_id += 1;
            subs.push(serde_json::json!({"id": sub, "channelId": id}));
            tracing::info!("foxglove: reading {} ({})", ch.topic, ch.schema_name);
            self.subscribed.insert(sub, ch);
        }
        if subs.is_empty() {
            return vec![];
        }
        vec![serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string()]
    }

    /// A binary frame from the server: a message of a subscribed channel, or nothing (other
    /// opcodes are let go; bad frames counted).
    pub fn on_binary(&mut self, b: &[u8]) -> Option<Received> {
        match b.first() {
            Some(1) if b.len() >= 13 => {}
            Some(1) => {
                self.bad(format!(
                    "a message frame of {} bytes (13 at least)",
                    b.len()
                ));
                return None;
            }
            Some(_) => {
                self.counts.ignored += 1;
                return None;
            }
            None => {
                self.bad("an empty binary frame".into());
                return None;
            }
        }
        let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
        let mut t = [0u8; 8];
        t.copy_from_slice(&b[5..13]);
        let Some(channel) = self.subscribed.get(&sub).cloned() else {
            self.bad(format!(
                "a message for subscription {sub}, which is not ours"
            ));
            return None;
        };
        self.counts.messages += 1;
        Some(Received {
            channel,
            log_time_ns: u64::from_le_bytes(t),
            payload: b[13..].to_vec(),
        })
    }
}

/// Why a connection ended or could not start.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    #[error("{url}: not a ws:// URL")]
    Url { url: String },
    #[error("{url}: cannot connect: {source}")]
    Connect {
        url: String,
        source: tokio_tungstenite::tungstenite::Error,
    },
    #[error("{url}: the server chose no Foxglove subprotocol (offered {offered})")]
    Subprotocol { url: String, offered: String },
    #[error("{url}: the connection ended: {why}")]
    Closed { url: String, why: String },
}

/// Connects to a Foxglove WebSocket server and hands every message of a wanted channel to
/// `on_message` until `stop` resolves (then `Ok`) or the server goes away (an error naming
/// why). The session's counts are returned either way through `session`.
pub async fn run(
    url: &str,
    session: &mut Session,
    mut on_message: impl FnMut(Received),
    stop: impl std::future::Future<Output = ()>,
) -> Result<(), FoxgloveError> {
    if !url.starts_with("ws://") {
        return Err(FoxgloveError::Url { url: url.into() });
    }
    let mut req = url
        .into_client_request()
        .map_err(|source| FoxgloveError::Connect {
            url: url.into(),
            source,
        })?;
    let offered = SUBPROTOCOLS.join(", ");
    if let Ok(v) = offered.parse() {
        req.headers_mut().insert("Sec-WebSocket-Protocol", v);
    }
    use tokio_tungstenite::tungstenite::error::{Error, ProtocolError};
    let (ws, response) =
        tokio_tungstenite::connect_async(req)
            .await
            .map_err(|source| match source {
                Error::Protocol(ProtocolError::SecWebSocketSubProtocolError(_)) => {
                    FoxgloveError::Subprotocol {
                        url: url.into(),
                        offered: offered.clone(),
                    }
                }
                source => FoxgloveError::Connect {
                    url: url.into(),
                    source,
                },
            })?;
    let chosen = response
        .headers()
        .get("sec-websocket-protocol")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !SUBPROTOCOLS.contains(&chosen) {
        return Err(FoxgloveError::Subprotocol {
            url: url.into(),
            offered,
        });
    }
    let (mut tx, mut rx) = ws.split();
    tokio::pin!(stop);
    let closed = |why: String| FoxgloveError::Closed {
        url: url.into(),
        why,
    };
    loop {
        let frame = tokio::select! {
            () = &mut stop => {
                let _ = tx.send(Message::Close(None)).await;
                return Ok(());
            }
            f = rx.next() => f,
        };
        match frame {
            None => return Err(closed("the server closed it".into())),
            Some(Err(e)) => return Err(closed(e.to_string())),
            Some(Ok(Message::Text(t))) => {
                for out in session.on_text(&t) {
                    tx.send(Message::Text(out.into()))
                        .await
                        .map_err(|e| closed(e.to_string()))?;
                }
            }
            Some(Ok(Message::Binary(b))) => {
                if let Some(m) = session.on_binary(&b) {
                    on_message(m);
                }
            }
            Some(Ok(Message::Close(c))) => {
                return Err(closed(c.map_or("closed".into(), |c| {
                    format!("closed ({}): {}", c.code, c.reason)
                })));
            }
            Some(Ok(_)) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn advertise(channels: serde_json::Value) -> String {
        serde_json::json!({"op": "advertise", "channels": channels}).to_string()
    }

    #[test]
    fn subscribes_to_wanted_channels_only_and_follows_them() {
        let mut s = Session::new(Wanted::default());
        assert!(
            s.on_text(r#"{"op":"serverInfo","name":"bridge","capabilities":[]}"#)
                .is_empty()
        );
        assert_eq!(s.server_name.as_deref(), Some("bridge"));
        let out = s.on_text(&advertise(serde_json::json!([
            {"id": 7, "topic": "/points", "encoding": "cdr", "schemaName": POINT_CLOUD, "schema": ""},
            {"id": 8, "topic": "/tf", "encoding": "cdr", "schemaName": TF, "schema": ""},
            {"id": 9, "topic": "/img", "encoding": "cdr", "schemaName": "sensor_msgs/msg/Image", "schema": ""},
            {"id": 10, "topic": "/json", "encoding": "json", "schemaName": POINT_CLOUD, "schema": ""},
        ])));
        assert_eq!(out.len(), 1);
        let sub: serde_json::Value = serde_json::from_str(&out[0]).unwrap();
        assert_eq!(sub["op"], "subscribe");
        assert_eq!(
            sub["subscriptions"],
            serde_json::json!([{"id": 1, "channelId": 7}, {"id": 2, "channelId": 8}])
        );
        assert_eq!(s.counts.not_subscribed, 2);
        // A message on subscription 1.
        let mut frame = vec![1u8];
        frame.extend(1u32.to_le_bytes());
        frame.extend(42u64.to_le_bytes());
        frame.extend(b"abc");
        let m = s.on_binary(&frame).unwrap();
        assert_eq!(
            (m.channel.topic.as_str(), m.log_time_ns, &m.payload[..]),
            ("/points", 42, &b"abc"[..])
        );
        // Unadvertised: its messages are no longer ours.
        s.on_text(r#"{"op":"unadvertise","channelIds":[7]}"#);
        assert_eq!(s.counts.unadvertised, 1);
        assert!(s.on_binary(&frame).is_none());
        assert_eq!(s.counts.bad_frames, 1);
        assert!(
            s.counts
                .last_bad
                .as_deref()
                .unwrap()
                .contains("subscription 1")
        );
    }

    #[test]
    fn bad_frames_are_counted_and_named_never_fatal() {
        let mut s = Session::new(Wanted {
            topics: vec!["/points".into()],
            ..Wanted::default()
        });
        s.on_text("not json");
        s.on_text(r#"{"no":"op"}"#);
        s.on_text(r#"{"op":"advertise"}"#);
        s.on_text(&advertise(serde_json::json!([{"id": "x"}])));
        assert!(s.on_binary(&[]).is_none());
        assert!(s.on_binary(&[1, 0, 0]).is_none());
        assert_eq!(s.counts.bad_frames, 6, "{:?}", s.counts);
        // Another opcode, another op: let go, not bad.
        assert!(s.on_binary(&[2, 0, 0, 0, 0]).is_none());
        s.on_text(r#"{"op":"status","level":0,"message":"hi"}"#);
        assert_eq!(s.counts.ignored, 2);
        // The topic filter.
        s.on_text(&advertise(serde_json::json!([
            {"id": 1, "topic": "/other", "encoding": "cdr", "schemaName": POINT_CLOUD, "schema": ""},
        ])));
        assert_eq!(s.channels().count(), 0);
    }
}
