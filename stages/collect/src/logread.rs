//! Reading ropeline MCAP logs back, whole or after a crash: every message of every complete chunk,
//! the `ropeline` metadata, and whether the file was closed properly (summary and indexes).

use std::collections::BTreeMap;

use mcap::read::Options;
use ropeline_schemas::bus::{BusCodecError, JsonMessage, MCAP_METADATA_NAME, McapTopic};

#[derive(Debug, thiserror::Error)]
pub enum LogReadError {
    #[error("not an MCAP file (bad header): {0}")]
    NotMcap(mcap::McapError),
    #[error("MCAP summary is corrupt: {0}")]
    BadSummary(mcap::McapError),
    #[error("chunk index {index} points at a chunk that does not read back: {source}")]
    BadChunk { index: usize, source: mcap::McapError },
}

/// One message as logged.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoggedMessage {
    /// `None` for a topic this version of ropeline does not know.
    pub topic: Option<McapTopic>,
    pub topic_name: String,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// What a log file holds.
#[derive(Debug, Clone, Default)]
pub struct LogContents {
    /// Messages in file order.
    pub messages: Vec<LoggedMessage>,
    /// The `ropeline` metadata record, if it was read.
    pub metadata: Option<BTreeMap<String, String>>,
    /// Whether the file ends with a summary section (it was closed properly).
    pub has_summary: bool,
    /// Chunks listed in the summary's chunk index (0 without a summary).
    pub indexed_chunks: usize,
    /// Messages the summary's statistics count (0 without a summary).
    pub stats_message_count: u64,
    /// Why reading stopped before the end, for a file cut short (e.g. by SIGKILL).
    pub truncated: Option<String>,
}

impl LogContents {
    /// The messages on `topic`, in file order, decoded as `T` (see [`decode_topic`]).
    pub fn decoded<T: JsonMessage>(&self, topic: McapTopic) -> Result<Vec<T>, BusCodecError> {
        decode_topic(&self.messages, topic)
    }
}

/// The messages of `messages` on `topic`, in order, decoded as `T`; the first that does not
/// decode is the error.
pub fn decode_topic<T: JsonMessage>(messages: &[LoggedMessage], topic: McapTopic) -> Result<Vec<T>, BusCodecError> {
    messages
        .iter()
        .filter(|m| m.topic == Some(topic))
        .map(|m| T::from_json(&m.data))
        .collect()
}

/// Reads a closed file through its summary and chunk indexes, or an unclosed one linearly up to
/// its last complete chunk.
pub fn read_log(bytes: &[u8]) -> Result<LogContents, LogReadError> {
    let summary = mcap::read::Summary::read(bytes).ok().flatten();
    match summary {
        Some(summary) => read_indexed(bytes, &summary),
        None => read_linear(bytes),
    }
}

fn read_indexed(bytes: &[u8], summary: &mcap::read::Summary) -> Result<LogContents, LogReadError> {
    let mut contents = LogContents {
        has_summary: true,
        indexed_chunks: summary.chunk_indexes.len(),
        stats_message_count: summary.stats.as_ref().map_or(0, |s| s.message_count),
        ..Default::default()
    };
    for (index, chunk) in summary.chunk_indexes.iter().enumerate() {
        let stream = summary
            .stream_chunk(bytes, chunk)
            .map_err(|source| LogReadError::BadChunk { index, source })?;
        for message in stream {
            let message = message.map_err(|source| LogReadError::BadChunk { index, source })?;
            contents.messages.push(logged(&message));
        }
    }
    for index in &summary.metadata_indexes {
        if index.name == MCAP_METADATA_NAME {
            let m = mcap::read::metadata(bytes, index).map_err(LogReadError::BadSummary)?;
            contents.metadata = Some(m.metadata);
        }
    }
    Ok(contents)
}

fn read_linear(bytes: &[u8]) -> Result<LogContents, LogReadError> {
    let mut contents = LogContents::default();
    let options = Options::IgnoreEndMagic.into();
    let stream = mcap::read::MessageStream::new_with_options(bytes, options).map_err(LogReadError::NotMcap)?;
    for message in stream {
        match message {
            Ok(m) => contents.messages.push(logged(&m)),
            Err(e) => {
                contents.truncated = Some(e.to_string());
                break;
            }
        }
    }
    contents.metadata = linear_metadata(bytes);
    Ok(contents)
}

fn linear_metadata(bytes: &[u8]) -> Option<BTreeMap<String, String>> {
    let reader = mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into()).ok()?;
    reader.map_while(Result::ok).find_map(|record| match record {
        mcap::records::Record::Metadata(m) if m.name == MCAP_METADATA_NAME => Some(m.metadata),
        _ => None,
    })
}

fn logged(m: &mcap::Message<'_>) -> LoggedMessage {
    LoggedMessage {
        topic: McapTopic::from_name(&m.channel.topic),
        topic_name: m.channel.topic.clone(),
        sequence: m.sequence,
        log_time: m.log_time,
        publish_time: m.publish_time,
        data: m.data.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use ropeline_schemas::bus::ResetResult;

    use super::*;

    fn message(topic: McapTopic, data: &[u8]) -> LoggedMessage {
        LoggedMessage {
            topic: Some(topic),
            topic_name: String::new(),
            sequence: 0,
            log_time: 0,
            publish_time: 0,
            data: data.to_vec(),
        }
    }

    #[test]
    fn a_topic_decodes_in_order_and_a_bad_message_is_the_error() {
        let reset = |id: u64| ResetResult {
            reset_id: id,
            started_at_ns: 0,
            settled_at_ns: 1,
            frame_before: 0,
            frame_after: 1,
            physics_steps: 3,
        };
        let mut messages = vec![
            message(McapTopic::ResetResult, &reset(1).to_json()),
            message(McapTopic::ActionResult, b"not this topic"),
            message(McapTopic::ResetResult, &reset(2).to_json()),
        ];
        let decoded: Vec<ResetResult> = decode_topic(&messages, McapTopic::ResetResult).unwrap();
        assert_eq!(decoded, [reset(1), reset(2)]);
        messages.push(message(McapTopic::ResetResult, b"{"));
        let err = decode_topic::<ResetResult>(&messages, McapTopic::ResetResult).unwrap_err();
        assert!(err.to_string().contains("ResetResult"), "{err}");
    }
}
