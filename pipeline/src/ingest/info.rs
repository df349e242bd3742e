//! `digit-planner info`: a recording's topics, types, counts, time range and TF tree.

use std::collections::BTreeMap;
use std::io::Read;

use super::records::{Damage, Item};
use super::{IngestError, TfTree, add_tf, decode, is_static_topic, read_all, read_until};

/// A topic's line in [`Info`].
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: usize,
    pub first_ns: u64,
    pub last_ns: u64,
}

/// What `digit-planner info` prints.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Info {
    pub topics: Vec<TopicInfo>,
    pub start_ns: u64,
    pub end_ns: u64,
    /// `(parent, child, static)` for every edge of the TF tree.
    pub tf_edges: Vec<(String, String, bool)>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Where the file was damaged (empty: read whole).
    pub damage: Vec<Damage>,
}

/// Summarises a recording: topics, types, counts, time range and the TF tree.
pub fn info<R: Read>(r: R, path: &str) -> Result<Info, IngestError> {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut tree = TfTree::new(0);
    let mut metadata = BTreeMap::new();
    let out = read_all(r, path, false, |item| match item {
        Item::Message {
            channel,
            log_time,
            data,
        } => {
            let t = topics
                .entry(channel.topic.clone())
                .or_insert_with(|| TopicInfo {
                    topic: channel.topic.clone(),
                    schema: channel.schema.clone(),
                    encoding: channel.encoding.clone(),
                    first_ns: u64::MAX,
                    ..Default::default()
                });
            t.messages += 1;
            t.first_ns = t.first_ns.min(log_time);
            t.last_ns = t.last_ns.max(log_time);
            if channel.kind.is_tf()
                && let Ok(m) = decode::tf(channel.kind, data)
            {
                add_tf(&mut tree, &m, is_static_topic(&channel.topic));
            }
        }
        Item::Metadata { name, metadata: m } => {
            metadata.insert(name, m);
        }
    })?;
    let topics: Vec<TopicInfo> = topics.into_values().collect();
    Ok(Info {
        start_ns: topics.iter().map(|t| t.first_ns).min().unwrap_or(0),
        end_ns: topics.iter().map(|t| t.last_ns).max().unwrap_or(0),
        topics,
        tf_edges: tree.edges(),
        metadata,
        damage: out.damage,
    })
}

/// The metadata record `name` if the file has one before its first message, where a session
/// recording (`map --record`) writes its own; the rest of the file is not read. A file that is
/// no MCAP, or cannot be read, is an error.
pub fn leading_metadata<R: Read>(
    r: R,
    path: &str,
    name: &str,
) -> Result<Option<BTreeMap<String, String>>, IngestError> {
    let mut found = None;
    read_until(r, path, |item| match item {
        Item::Metadata { name: n, metadata } if n == name => {
            found = Some(metadata);
            std::ops::ControlFlow::Break(())
        }
        Item::Metadata { .. } => std::ops::ControlFlow::Continue(()),
        Item::Message { .. } => std::ops::ControlFlow::Break(()),
    })?;
    Ok(found)
}
