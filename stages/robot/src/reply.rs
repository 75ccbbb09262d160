//! Answering a query in the node's key space: ropeline's sends results as replies and errors as
//! Zenoh error replies; a ROS 2 one sends both as `JsonCall` responses, with rmw_zenoh's attachment
//! (the request's sequence number and client GID, the reply's own timestamp).

use ropeline_schemas::bus::{GID_LEN, KeySpace, Ros2Attachment};
use zenoh::Wait;
use zenoh::query::Query;

/// How the node's replies go out.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Replier {
    pub space: KeySpace,
    /// The GID the node's replies carry when a query came without one.
    pub gid: [u8; GID_LEN],
}

impl Replier {
    /// Sends `reply` (`Ok` a result's JSON, `Err` a `ropeline.BusError`'s) to `query`.
    pub(crate) fn send(&self, query: &Query, reply: Result<&[u8], &[u8]>) {
        let wire = match self.space.reply_payload(reply) {
            Ok(wire) => wire,
            Err(e) => {
                tracing::warn!("could not encode a reply: {e}");
                return;
            }
        };
        let sent = if wire.is_error {
            query.reply_err(wire.payload).wait()
        } else {
            let mut builder = query.reply(query.key_expr().clone(), wire.payload);
            if let Some(attachment) = self.attachment(query) {
                builder = builder.attachment(attachment);
            }
            builder.wait()
        };
        if let Err(e) = sent {
            tracing::warn!("could not send a reply: {e}");
        }
    }

    /// rmw_zenoh's reply attachment: the request's sequence number and client GID, now.
    fn attachment(&self, query: &Query) -> Option<Vec<u8>> {
        let request = query
            .attachment()
            .and_then(|a| Ros2Attachment::decode(&a.to_bytes()).ok());
        let (sequence_number, gid) = request.map_or((0, self.gid), |a| (a.sequence_number, a.gid));
        self.space.call_attachment(sequence_number, wall_clock_ns(), gid)
    }
}

/// Nanoseconds since the Unix epoch on the wall clock (rmw_zenoh's source timestamps).
pub(crate) fn wall_clock_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}
