//! What the node lets into its work queue. Every query is checked where it arrives, on Zenoh's
//! thread, before it can cost the node anything: a payload larger than [`MAX_REQUEST_BYTES`] or
//! one that does not decode (or, for `execute`, does not validate) gets its error reply there and
//! then, so a flood of bad requests never occupies the queue that good ones wait in. Requests that
//! pass wait in a queue of [`QUEUE_CAPACITY`]; when it is full the query is answered `busy` at
//! once (clients retry). Rejections are handed to the serving loop for its `RequestRejected`
//! events through a queue as small, and those that do not fit are counted, not queued, so neither
//! memory nor the event log grows with a flood.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use ropeline_schemas::bus::{ActionRequest, BusError, JsonMessage, KeySpace, ResetRequest};
use ropeline_schemas::{Action, ImageSize};
use zenoh::query::Query;

use crate::reply::Replier;

/// The largest request payload the node reads: far above any real request (a reset to a given rope
/// state is a few KiB), far below what would matter to memory.
pub const MAX_REQUEST_BYTES: usize = 256 * 1024;

/// Requests that passed the checks and wait for the serving loop.
pub const QUEUE_CAPACITY: usize = 32;

/// Rejections waiting to become `RequestRejected` events.
const REJECTION_EVENTS: usize = 64;

/// Which queryable a query arrived on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Endpoint {
    Execute,
    Reset,
    Capture,
    Info,
    TrueState,
}

/// A request that passed the checks, decoded.
#[derive(Debug)]
pub(crate) enum Admitted {
    Execute(ActionRequest, Action),
    Reset(ResetRequest),
    Capture,
    Info,
    TrueState,
}

/// A refused request, for the serving loop's event.
#[derive(Debug)]
pub(crate) struct Rejection {
    pub key: String,
    pub message: String,
}

/// The serving loop's side of the gate.
pub(crate) struct Inbox {
    pub requests: Receiver<(Admitted, Query)>,
    pub rejections: Receiver<Rejection>,
    /// Rejections that did not fit in the event queue since the loop last looked.
    pub unreported: Arc<AtomicU64>,
    /// Requests answered `busy` since the loop last looked.
    pub shed: Arc<AtomicU64>,
}

/// The checks, run by every queryable's callback.
#[derive(Clone)]
pub(crate) struct Gate {
    image: ImageSize,
    replier: Replier,
    requests: Sender<(Admitted, Query)>,
    rejections: Sender<Rejection>,
    unreported: Arc<AtomicU64>,
    shed: Arc<AtomicU64>,
}

impl Gate {
    /// A gate for a robot whose camera images are `image`, answering through `replier`, and the
    /// loop's side of it.
    pub(crate) fn new(image: ImageSize, replier: Replier) -> (Self, Inbox) {
        let (requests, requests_rx) = crossbeam_channel::bounded(QUEUE_CAPACITY);
        let (rejections, rejections_rx) = crossbeam_channel::bounded(REJECTION_EVENTS);
        let (unreported, shed) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let inbox = Inbox {
            requests: requests_rx,
            rejections: rejections_rx,
            unreported: Arc::clone(&unreported),
            shed: Arc::clone(&shed),
        };
        (
            Self {
                image,
                replier,
                requests,
                rejections,
                unreported,
                shed,
            },
            inbox,
        )
    }

    /// Queues `query`, or answers it with why not.
    pub(crate) fn admit(&self, endpoint: Endpoint, query: Query) {
        let admitted = match self.check(endpoint, &query) {
            Ok(admitted) => admitted,
            Err(error) => {
                self.note_rejection(&query, &error);
                reply_error(&self.replier, &query, &error);
                return;
            }
        };
        match self.requests.try_send((admitted, query)) {
            Ok(()) => {}
            Err(TrySendError::Full((_, query))) => {
                self.shed.fetch_add(1, Ordering::Relaxed);
                reply_error(
                    &self.replier,
                    &query,
                    &BusError {
                        kind: "busy".into(),
                        message: format!(
                            "the robot node already has {QUEUE_CAPACITY} requests waiting; retry in a moment"
                        ),
                    },
                );
            }
            // The node is stopping; the querier times out.
            Err(TrySendError::Disconnected(_)) => {}
        }
    }

    fn check(&self, endpoint: Endpoint, query: &Query) -> Result<Admitted, BusError> {
        let size = query.payload().map_or(0, |p| p.len());
        if size > MAX_REQUEST_BYTES {
            return Err(BusError {
                kind: "too_large".into(),
                message: format!("a {size}-byte request is over the node's limit of {MAX_REQUEST_BYTES} bytes"),
            });
        }
        let payload = || request_json(self.replier.space, query);
        match endpoint {
            Endpoint::Execute => {
                let request = ActionRequest::from_json(&payload()?).map_err(|e| error("malformed", e))?;
                let action = request.validate(self.image).map_err(|e| error("invalid", e))?;
                Ok(Admitted::Execute(request, action))
            }
            Endpoint::Reset => {
                let request = ResetRequest::from_json(&payload()?).map_err(|e| error("malformed", e))?;
                Ok(Admitted::Reset(request))
            }
            Endpoint::Capture => Ok(Admitted::Capture),
            Endpoint::Info => Ok(Admitted::Info),
            Endpoint::TrueState => Ok(Admitted::TrueState),
        }
    }

    fn note_rejection(&self, query: &Query, error: &BusError) {
        let rejection = Rejection {
            key: query.key_expr().to_string(),
            message: error.message.clone(),
        };
        if self.rejections.try_send(rejection).is_err() {
            self.unreported.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A request's JSON, unwrapped from its key space's encoding.
fn request_json(space: KeySpace, query: &Query) -> Result<Vec<u8>, BusError> {
    let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    space.request_json(&payload).map_err(|e| {
        error(
            "malformed",
            format!("not a ropeline_interfaces/srv/JsonCall request in ROS 2 CDR: {e}"),
        )
    })
}

pub(crate) fn error(kind: &str, e: impl std::fmt::Display) -> BusError {
    BusError {
        kind: kind.to_owned(),
        message: e.to_string(),
    }
}

/// Replies go out with the querier's own congestion control (Zenoh's rule), on the thread that
/// received the query from that querier's link.
pub(crate) fn reply_error(replier: &Replier, query: &Query, error: &BusError) {
    replier.send(query, Err(&error.to_json()));
}
