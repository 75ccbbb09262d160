//! The collector's side of the robot bus: one Zenoh session, one subscription to everything the
//! robot publishes, and queries whose replies arrive on the same channel as the samples, in the
//! order the link delivered them.

use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use ropeline_schemas::bus::{BusError, FrameHeader, JsonMessage, McapTopic, RobotKeys, zenoh_config_json5};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;
use zenoh::query::ConsolidationMode;

/// Samples and replies buffered between Zenoh and the collector loop. When full, Zenoh's receive
/// path waits, and with `CongestionControl::Block` the robot waits too: nothing is dropped.
const INCOMING_CAPACITY: usize = 256;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("Zenoh failed ({0}); check the --connect endpoint, e.g. tcp/127.0.0.1:7447")]
    Zenoh(String),
    #[error("robot did not answer {key} within {timeout:?}")]
    Timeout { key: String, timeout: Duration },
    #[error("no robot answers {key}; is the robot node running?")]
    NoRobot { key: String },
    #[error("robot refused {key} ({}): {}", .error.kind, .error.message)]
    Refused { key: String, error: BusError },
    #[error("robot sent an unreadable reply on {key}: {message}")]
    BadReply { key: String, message: String },
}

fn zenoh_err(e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// A sample the robot published.
#[derive(Debug, Clone)]
pub struct BusSample {
    pub topic: McapTopic,
    pub payload: Vec<u8>,
    /// The frame header, for camera samples that carried a valid one.
    pub frame: Option<FrameHeader>,
}

/// What arrives from the bus.
#[derive(Debug)]
pub enum Incoming {
    Sample(BusSample),
    Reply {
        query_id: u64,
        reply: Result<Vec<u8>, Vec<u8>>,
    },
    /// The query ended (all replies in, or its timeout ran out).
    QueryDone {
        query_id: u64,
    },
    /// A sample on a key the collector does not record, or without a valid frame header.
    Ignored {
        key: String,
        why: &'static str,
    },
}

/// Sends [`Incoming::QueryDone`] when Zenoh drops the query's callback.
struct DoneGuard {
    query_id: u64,
    tx: Sender<Incoming>,
}

impl Drop for DoneGuard {
    fn drop(&mut self) {
        let _ = self.tx.send(Incoming::QueryDone {
            query_id: self.query_id,
        });
    }
}

/// A Zenoh connection to one robot.
pub struct RobotLink {
    session: zenoh::Session,
    keys: RobotKeys,
    tx: Sender<Incoming>,
    rx: Receiver<Incoming>,
    _subscriber: Subscriber<()>,
    next_query_id: u64,
}

impl RobotLink {
    /// Opens a session that connects to `connect` (retrying in the background until the robot is
    /// up) and subscribes to every key of the robot.
    pub fn open(connect: &[String], keys: RobotKeys) -> Result<Self, LinkError> {
        let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], connect)).map_err(zenoh_err)?;
        let session = zenoh::open(config).wait().map_err(zenoh_err)?;
        let (tx, rx) = crossbeam_channel::bounded(INCOMING_CAPACITY);
        let sample_tx = tx.clone();
        let subscriber_keys = keys.clone();
        let subscriber = session
            .declare_subscriber(keys.all())
            .callback(move |sample| {
                let _ = sample_tx.send(classify(&subscriber_keys, &sample));
            })
            .wait()
            .map_err(zenoh_err)?;
        Ok(Self {
            session,
            keys,
            tx,
            rx,
            _subscriber: subscriber,
            next_query_id: 0,
        })
    }

    pub fn keys(&self) -> &RobotKeys {
        &self.keys
    }

    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The channel samples and replies arrive on.
    pub fn incoming(&self) -> &Receiver<Incoming> {
        &self.rx
    }

    /// Sends a query; its replies and end arrive on [`Self::incoming`] under the returned id.
    pub fn send_query(&mut self, key: &str, payload: Option<Vec<u8>>, timeout: Duration) -> Result<u64, LinkError> {
        let query_id = self.next_query_id;
        self.next_query_id += 1;
        let guard = DoneGuard {
            query_id,
            tx: self.tx.clone(),
        };
        let mut get = self
            .session
            .get(key)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        get.callback(move |reply| {
            let reply = match reply.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(err) => Err(err.payload().to_bytes().into_owned()),
            };
            let _ = guard.tx.send(Incoming::Reply {
                query_id: guard.query_id,
                reply,
            });
        })
        .wait()
        .map_err(zenoh_err)?;
        Ok(query_id)
    }

    pub fn close(self) -> Result<(), LinkError> {
        self.session.close().wait().map_err(zenoh_err)
    }
}

/// Decodes one reply of a query on `key`.
pub fn decode_reply<T: JsonMessage>(key: &str, reply: Result<Vec<u8>, Vec<u8>>) -> Result<T, LinkError> {
    match reply {
        Ok(bytes) => T::from_json(&bytes).map_err(|e| LinkError::BadReply {
            key: key.to_owned(),
            message: e.to_string(),
        }),
        Err(bytes) => {
            let error = BusError::from_json(&bytes).unwrap_or_else(|_| BusError {
                kind: "unknown".into(),
                message: String::from_utf8_lossy(&bytes).into_owned(),
            });
            Err(LinkError::Refused {
                key: key.to_owned(),
                error,
            })
        }
    }
}

fn classify(keys: &RobotKeys, sample: &zenoh::sample::Sample) -> Incoming {
    let key = sample.key_expr().as_str();
    let topic = if key == keys.rgb() {
        McapTopic::Rgb
    } else if key == keys.depth() {
        McapTopic::Depth
    } else if key == keys.state() {
        McapTopic::State
    } else if key == keys.events() {
        McapTopic::Events
    } else {
        return Incoming::Ignored {
            key: key.to_owned(),
            why: "not a robot topic",
        };
    };
    let frame = sample
        .attachment()
        .and_then(|a| FrameHeader::decode(&a.to_bytes()).ok());
    if matches!(topic, McapTopic::Rgb | McapTopic::Depth) && frame.is_none() {
        return Incoming::Ignored {
            key: key.to_owned(),
            why: "camera sample without a frame header",
        };
    }
    Incoming::Sample(BusSample {
        topic,
        payload: sample.payload().to_bytes().into_owned(),
        frame,
    })
}
