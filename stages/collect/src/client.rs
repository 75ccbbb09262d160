//! The one client of the robot bus (`ropeline_schemas::bus`): the only code that builds the
//! robot's keys, sends its queries, decodes its replies and waits with timeouts. The collector,
//! the imitation loop, the evaluation and active rounds all talk to a robot through
//! [`RobotClient`].
//!
//! The robot may speak ropeline's key space or a ROS 2 one ([`RobotClient::open_keys`],
//! [`RobotClient::open_streaming_keys`] with the robot's [`RobotKeys`]); either way the client
//! hands out the same JSON messages and frame headers, so nothing above it knows which.
//!
//! One Zenoh session connects only to the given endpoints (multicast scouting and gossip off, TLS
//! with a client certificate where configured; see [`LinkConfig`]). Samples the robot publishes and the replies to queries arrive on one
//! channel, in the order the session delivered them, so a recording of them keeps the robot's
//! order. The client is used in one of two ways:
//!
//! - **Request by request** ([`RobotClient::open`]): [`RobotClient::info`], [`RobotClient::reset`],
//!   [`RobotClient::execute`], [`RobotClient::capture`] and [`RobotClient::true_state`] block until
//!   the robot answers, waiting for a robot that is still connecting, and return the camera frame
//!   the robot published just after (`frame_after`). Only RGB frames are subscribed to, and the
//!   channel is unbounded, so an idle client never holds the robot up. [`RobotClient::record_to`]
//!   logs every request, result and frame to MCAP, as the collector would.
//! - **Streaming** ([`RobotClient::open_streaming`]): every key of the robot is subscribed to, the
//!   channel is bounded (when it is full the robot waits, so nothing is dropped), and the caller
//!   sends queries ([`RobotClient::send_execute`], …) and hands every sample arriving meanwhile to
//!   its own handler ([`RobotClient::await_reply`], [`RobotClient::handle_samples_until`]). The
//!   collector records this way.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::marker::PhantomData;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, BusEntity, BusError, CameraImage, CaptureResult, FrameHeader, GID_LEN, JsonMessage,
    KeySpace, LogMetadata, McapTopic, PixelEncoding, ResetRequest, ResetResult, RobotInfo, RobotKeys, gid_of,
};
use ropeline_schemas::link::{LinkConfig, LinkConfigError};
use ropeline_schemas::{Action, Source};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{ConsolidationMode, QueryTarget};

use crate::recorder::{RecordError, Recorder, RecorderConfig};

/// Samples and replies buffered between Zenoh and a streaming client. When full, Zenoh's receive
/// path waits, and with `CongestionControl::Block` the robot waits too: nothing is dropped.
const STREAMING_CAPACITY: usize = 256;
/// How long a request-by-request client waits for one request (and the frame after it).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(120);
/// The longest a request-by-request client waits for the frame after a request before it asks
/// for a fresh one (the world has not moved since).
const FRAME_WAIT: Duration = Duration::from_secs(10);
/// Pause between queries while no robot answers yet (the session is still connecting).
const RETRY_PAUSE: Duration = Duration::from_millis(50);
/// Extra time a query's reply may take to reach the channel after Zenoh's own timeout.
const DELIVERY_SLACK: Duration = Duration::from_secs(1);

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("Zenoh failed ({0}); check the --connect endpoint, e.g. tcp/127.0.0.1:7447")]
    Zenoh(String),
    #[error("{0}")]
    BadRobotName(String),
    #[error("bus configuration: {0}")]
    Link(#[from] LinkConfigError),
    #[error("robot did not answer {key} within {timeout:?}")]
    Timeout { key: String, timeout: Duration },
    #[error("no robot answers {key}; is the robot node running?")]
    NoRobot { key: String },
    #[error("robot refused {key} ({}): {}", .error.kind, .error.message)]
    Refused { key: String, error: BusError },
    #[error("could not encode the request to {key}: {message}")]
    BadRequest { key: String, message: String },
    #[error("robot sent an unreadable reply on {key}: {message}")]
    BadReply { key: String, message: String },
    #[error("frame {frame_id} did not arrive within {timeout:?}")]
    NoFrame { frame_id: u64, timeout: Duration },
    #[error("action {action_id} failed on the robot: {message}")]
    ActionFailed { action_id: u64, message: String },
    #[error("recording the run: {0}")]
    Record(#[from] RecordError),
}

fn zenoh_err(e: impl std::fmt::Display) -> ClientError {
    ClientError::Zenoh(e.to_string())
}

/// Opens a Zenoh session with `link`'s endpoints and security (connections retried in the
/// background) and ropeline's bus settings: no multicast or gossip scouting.
pub fn open_session(link: &LinkConfig) -> Result<zenoh::Session, ClientError> {
    let config = zenoh::Config::from_json5(&link.zenoh_json5()?).map_err(zenoh_err)?;
    zenoh::open(config).wait().map_err(zenoh_err)
}

/// The segmentation for the rope and table presets a robot reports; an unknown preset falls back
/// to the red rope on the green table, with a warning.
pub fn segment_config_for(info: &RobotInfo) -> SegmentConfig {
    let rope = info.rope.parse().unwrap_or_else(|e| {
        tracing::warn!("{e}; segmenting as a red rope");
        RopeColour::Red
    });
    let table = info.table.parse().unwrap_or_else(|e| {
        tracing::warn!("{e}; segmenting on a green table");
        TableColour::Green
    });
    SegmentConfig::for_presets(rope, table)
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
enum Incoming {
    Sample(BusSample),
    Reply {
        query_id: u64,
        reply: Result<Vec<u8>, Vec<u8>>,
    },
    /// The query ended (all replies in, or its timeout ran out).
    QueryDone {
        query_id: u64,
    },
    /// A sample on a key that is no robot topic, or a camera sample without a valid frame header.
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

/// A query in flight whose reply decodes to `T`; pass it to [`RobotClient::await_reply`].
#[derive(Debug)]
#[must_use = "a query's reply arrives only through RobotClient::await_reply"]
pub struct Pending<T> {
    query_id: u64,
    key: String,
    timeout: Duration,
    deadline: Instant,
    reply: PhantomData<fn() -> T>,
}

impl<T> Pending<T> {
    /// The key the query went to.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// How a query ended, before its reply is decoded.
enum Outcome {
    Reply(Result<Vec<u8>, Vec<u8>>),
    /// The query ended without a reply: nothing answers the key.
    NoReply,
    /// Nothing came back by the deadline.
    Timeout,
}

/// Which of the robot's keys the client subscribes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Listen {
    /// RGB frames only, on an unbounded channel.
    Frames,
    /// Every key, on a bounded channel (backpressure on the robot).
    Everything,
}

/// A received RGB frame, with its bus encoding for the run's log.
struct Frame {
    id: u64,
    image: CameraImage,
    cdr: Vec<u8>,
}

impl Frame {
    /// The RGB frame in `sample`, if it is one whose header and image decode.
    fn from_sample(sample: BusSample) -> Option<Self> {
        let header = sample.frame.filter(|_| sample.topic == McapTopic::Rgb)?;
        let image = CameraImage::from_cdr(&sample.payload).ok()?;
        Some(Self {
            id: header.frame_id,
            image,
            cdr: sample.payload,
        })
    }
}

/// Declares the exact keys the robot publishes on (of those `listen` subscribes to) to `session`.
/// A sample arriving on a key the session has no resource for has its route worked out anew
/// against every subscription (Zenoh caches routes per declared resource only); with the
/// subscription on `<robot>/**` that was a third of the receiving thread's time.
fn published_keys(
    session: &zenoh::Session,
    topics: &PublishedTopics,
    listen: Listen,
) -> Result<Vec<zenoh::key_expr::KeyExpr<'static>>, ClientError> {
    topics
        .heard(listen)
        .map(|key| session.declare_keyexpr(key.to_owned()).wait().map_err(zenoh_err))
        .collect()
}

/// In rmw_zenoh's key space, declares the liveliness tokens of this client as the ROS 2 node
/// `/<robot>/ropeline_collector` with a subscription to each topic `listen` hears and a client of
/// each service, as rmw_zenoh does for a node: ROS 2 tools (`ros2 node list`, `ros2 topic info`)
/// then see the collector; without them it is invisible to the ROS 2 graph. None in the other
/// key spaces.
fn announce(session: &zenoh::Session, keys: &RobotKeys, listen: Listen) -> Result<Vec<LivelinessToken>, ClientError> {
    let KeySpace::Ros2(space) = keys.space() else {
        return Ok(Vec::new());
    };
    let subscribed: &[BusEntity] = match listen {
        Listen::Frames => &[BusEntity::Rgb],
        Listen::Everything => &[BusEntity::Rgb, BusEntity::Depth, BusEntity::State, BusEntity::Events],
    };
    space
        .client_liveliness_tokens(keys.robot(), &session.zid().to_string(), subscribed)
        .into_iter()
        .map(|(_, token)| session.liveliness().declare_token(token).wait().map_err(zenoh_err))
        .collect()
}

/// A Zenoh client of one robot node.
pub struct RobotClient {
    session: zenoh::Session,
    keys: RobotKeys,
    tx: Sender<Incoming>,
    rx: Receiver<Incoming>,
    _subscriber: Subscriber<()>,
    /// The robot's published keys, declared to the collector's Zenoh session (see [`published_keys`]).
    _published: Vec<zenoh::key_expr::KeyExpr<'static>>,
    /// In rmw_zenoh's key space, the tokens that make this client a ROS 2 node (see [`announce`]).
    _tokens: Vec<LivelinessToken>,
    next_query_id: u64,
    /// How long one blocking request (and the frame after it) may take.
    pub timeout: Duration,
    info: Option<RobotInfo>,
    /// The GID this client's queries carry in a ROS 2 key space.
    gid: [u8; GID_LEN],
    next_action_id: u64,
    next_reset_id: u64,
    /// RGB frames that arrived while a blocking request waited for its reply, oldest first.
    held_frames: VecDeque<Frame>,
    recorder: Option<Recorder>,
}

impl RobotClient {
    /// A request-by-request client: connects to `connect` (e.g. `tcp/127.0.0.1:7447`) and
    /// subscribes to the RGB frames of `robot`. Nothing is asked of the robot until the first
    /// request.
    pub fn open(connect: &[String], robot: &str) -> Result<Self, ClientError> {
        Self::connect(
            &LinkConfig::plain(&[], connect),
            robot_keys(robot, KeySpace::Ropeline)?,
            Listen::Frames,
        )
    }

    /// [`Self::open`] over `link`'s endpoints and security (TLS with a client certificate).
    pub fn open_link(link: &LinkConfig, robot: &str) -> Result<Self, ClientError> {
        Self::connect(link, robot_keys(robot, KeySpace::Ropeline)?, Listen::Frames)
    }

    /// A streaming client: connects to `connect` (retrying in the background until the robot is
    /// up) and subscribes to every key of `robot`. The caller must keep handling samples
    /// ([`Self::await_reply`], [`Self::handle_samples_until`]): a full channel holds the robot up.
    pub fn open_streaming(link: &LinkConfig, robot: &str) -> Result<Self, ClientError> {
        Self::connect(link, robot_keys(robot, KeySpace::Ropeline)?, Listen::Everything)
    }

    /// [`Self::open_link`] for a robot in any key space (a ROS 2 robot's, say).
    pub fn open_keys(link: &LinkConfig, keys: RobotKeys) -> Result<Self, ClientError> {
        Self::connect(link, keys, Listen::Frames)
    }

    /// [`Self::open_streaming`] for a robot in any key space.
    pub fn open_streaming_keys(link: &LinkConfig, keys: RobotKeys) -> Result<Self, ClientError> {
        Self::connect(link, keys, Listen::Everything)
    }

    fn connect(link: &LinkConfig, keys: RobotKeys, listen: Listen) -> Result<Self, ClientError> {
        let session = open_session(link)?;
        let gid = gid_of(&format!("ropeline client {}", session.zid()));
        let (tx, rx) = match listen {
            Listen::Frames => crossbeam_channel::unbounded(),
            Listen::Everything => crossbeam_channel::bounded(STREAMING_CAPACITY),
        };
        let sample_tx = tx.clone();
        let topics = PublishedTopics::new(&keys);
        let space = keys.space();
        let published = published_keys(&session, &topics, listen)?;
        let key = match listen {
            Listen::Frames => keys.rgb(),
            Listen::Everything => keys.all(),
        };
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                let _ = sample_tx.send(classify(&topics, space, &sample));
            })
            .wait()
            .map_err(zenoh_err)?;
        let tokens = announce(&session, &keys, listen)?;
        Ok(Self {
            session,
            keys,
            tx,
            rx,
            _subscriber: subscriber,
            _published: published,
            _tokens: tokens,
            next_query_id: 0,
            timeout: DEFAULT_TIMEOUT,
            info: None,
            gid,
            next_action_id: 0,
            next_reset_id: 0,
            held_frames: VecDeque::new(),
            recorder: None,
        })
    }

    /// The robot's keys (e.g. for the collector's action proposals).
    pub fn keys(&self) -> &RobotKeys {
        &self.keys
    }

    pub fn close(self) -> Result<(), ClientError> {
        self.session.close().wait().map_err(zenoh_err)
    }

    // -----------------------------------------------------------------------------------------
    // Streaming: send a query, then hand every sample to the caller until its reply.
    // -----------------------------------------------------------------------------------------

    /// Asks for the robot's `info`.
    pub fn send_info(&mut self, timeout: Duration) -> Result<Pending<RobotInfo>, ClientError> {
        self.send_query(self.keys.info(), None, timeout)
    }

    /// Asks the robot to publish a camera frame now.
    pub fn send_capture(&mut self, timeout: Duration) -> Result<Pending<CaptureResult>, ClientError> {
        self.send_query(self.keys.capture(), None, timeout)
    }

    /// Asks the robot to reset the rope.
    pub fn send_reset(
        &mut self,
        request: &ResetRequest,
        timeout: Duration,
    ) -> Result<Pending<ResetResult>, ClientError> {
        self.send_query(self.keys.reset(), Some(request.to_json()), timeout)
    }

    /// Asks the robot to run one action.
    pub fn send_execute(
        &mut self,
        request: &ActionRequest,
        timeout: Duration,
    ) -> Result<Pending<ActionResult>, ClientError> {
        self.send_query(self.keys.execute(), Some(request.to_json()), timeout)
    }

    /// Hands every sample that arrives to `on_sample` until the reply to `pending`, and decodes
    /// it. The outer error is `on_sample`'s (it stops the wait); the inner one says how the
    /// query failed: [`ClientError::Refused`], [`ClientError::BadReply`], [`ClientError::NoRobot`]
    /// (the query ended unanswered) or [`ClientError::Timeout`].
    pub fn await_reply<T: JsonMessage, E>(
        &self,
        pending: Pending<T>,
        on_sample: impl FnMut(BusSample) -> Result<(), E>,
    ) -> Result<Result<T, ClientError>, E> {
        let outcome = wait_for_reply(&self.rx, pending.query_id, pending.deadline, on_sample)?;
        Ok(decode_outcome(&pending, outcome).and_then(|bytes| decode_json(&pending.key, &bytes)))
    }

    /// Hands every sample that arrives to `on_sample` until it returns `Ok(true)` or `deadline`
    /// passes; whether it returned `true`. Replies to earlier queries are dropped.
    pub fn handle_samples_until<E>(
        &self,
        deadline: Instant,
        on_sample: impl FnMut(BusSample) -> Result<bool, E>,
    ) -> Result<bool, E> {
        handle_samples_until(&self.rx, deadline, on_sample)
    }

    /// Sends a query; its replies and end arrive on the channel under the returned query's id.
    fn send_query<T>(
        &mut self,
        key: String,
        payload: Option<Vec<u8>>,
        timeout: Duration,
    ) -> Result<Pending<T>, ClientError> {
        let query_id = self.next_query_id;
        self.next_query_id += 1;
        let guard = DoneGuard {
            query_id,
            tx: self.tx.clone(),
        };
        let space = self.keys.space();
        let mut get = self
            .session
            .get(&key)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        // A ROS 2 service is a complete queryable, and rmw_zenoh's servers read the request's
        // sequence number and client GID from its attachment.
        if space.is_ros2() {
            get = get.target(QueryTarget::AllComplete);
        }
        if let Some(a) = space.call_attachment(query_id as i64, wall_clock_ns(), self.gid) {
            get = get.attachment(a);
        }
        // A ROS 2 request always carries a JsonCall (an empty JSON object where ropeline's
        // carries no payload).
        let payload = match (payload, space.is_ros2()) {
            (Some(p), _) => Some(p),
            (None, true) => Some(b"{}".to_vec()),
            (None, false) => None,
        };
        if let Some(p) = payload {
            let wire = space.request_payload(&p).map_err(|e| ClientError::BadRequest {
                key: key.clone(),
                message: e.to_string(),
            })?;
            get = get.payload(wire);
        }
        get.callback(move |reply| {
            let arrived = match reply.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(err) => Err(err.payload().to_bytes().into_owned()),
            };
            let reply = space.reply_json(arrived).unwrap_or_else(|e| {
                Err(BusError {
                    kind: "malformed_reply".into(),
                    message: format!("not a ropeline_interfaces/srv/JsonCall response: {e}"),
                }
                .to_json())
            });
            let _ = guard.tx.send(Incoming::Reply {
                query_id: guard.query_id,
                reply,
            });
        })
        .wait()
        .map_err(zenoh_err)?;
        Ok(Pending {
            query_id,
            key,
            timeout,
            deadline: Instant::now() + timeout + DELIVERY_SLACK,
            reply: PhantomData,
        })
    }

    // -----------------------------------------------------------------------------------------
    // Request by request.
    // -----------------------------------------------------------------------------------------

    /// Records every later reset, action and frame of this client into MCAP files made by
    /// `config` (the collector's format and topics), so each run can be replayed in Foxglove or
    /// re-read. `collector_seed` in the metadata carries `run_seed`.
    pub fn record_to(&mut self, config: RecorderConfig, run_seed: u64) -> Result<(), ClientError> {
        let info = self.info()?;
        let metadata = LogMetadata {
            robot: info.robot.clone(),
            rope: info.rope.clone(),
            table: info.table.clone(),
            robot_seed: info.seed,
            collector_seed: run_seed,
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            bus_version: info.bus_version,
            calibration: info.calibration.clone(),
            // Runs recorded this way are no collection round; ingest reads an absent round as 0.
            round: 0,
        };
        self.recorder = Some(Recorder::create(config, metadata)?);
        Ok(())
    }

    /// Closes the log started by [`Self::record_to`] and returns its files (none if not recording).
    pub fn finish_recording(&mut self) -> Result<Vec<PathBuf>, ClientError> {
        match self.recorder.take() {
            Some(r) => Ok(r.finish()?),
            None => Ok(Vec::new()),
        }
    }

    /// The robot's `info` (asked once, waiting up to [`Self::timeout`] for the robot to come up).
    pub fn info(&mut self) -> Result<RobotInfo, ClientError> {
        if let Some(info) = &self.info {
            return Ok(info.clone());
        }
        let bytes = self.request(self.keys.info(), None)?;
        let info: RobotInfo = decode_json(&self.keys.info(), &bytes)?;
        self.info = Some(info.clone());
        Ok(info)
    }

    /// The segmentation the robot's rope and table presets call for.
    pub fn segment_config(&mut self) -> Result<SegmentConfig, ClientError> {
        Ok(segment_config_for(&self.info()?))
    }

    /// Resets the rope (to `rope_state`, a simulator `RopeState` as JSON, when given; a real
    /// robot refuses that) and returns the reply and the RGB image just after.
    pub fn reset(
        &mut self,
        rope_state: Option<&serde_json::Value>,
        reason: &str,
    ) -> Result<(ResetResult, CameraImage), ClientError> {
        self.info()?;
        let request = ResetRequest {
            reset_id: self.next_reset_id,
            reason: reason.to_owned(),
            rope_state: rope_state.cloned(),
        };
        self.next_reset_id += 1;
        let key = self.keys.reset();
        let result: ResetResult = decode_json(&key, &self.request(key.clone(), Some(request.to_json()))?)?;
        // Logged in the order the robot produced them, as the collector logs: request, frames, result.
        self.record(McapTopic::ResetRequest, result.started_at_ns, &request.to_json())?;
        let image = self.frame(result.frame_after, Some(result.frame_before))?;
        self.record(McapTopic::ResetResult, result.settled_at_ns, &result.to_json())?;
        Ok((result, image))
    }

    /// Runs one action and returns the reply and the RGB image after the rope settled.
    pub fn execute(&mut self, action: &Action, source: Source) -> Result<(ActionResult, CameraImage), ClientError> {
        self.info()?;
        let request = ActionRequest::from_action(self.next_action_id, action, source);
        self.next_action_id += 1;
        let key = self.keys.execute();
        let result: ActionResult = decode_json(&key, &self.request(key.clone(), Some(request.to_json()))?)?;
        self.record(McapTopic::ActionRequest, result.started_at_ns, &request.to_json())?;
        if !result.ok {
            self.record(McapTopic::ActionResult, result.settled_at_ns, &result.to_json())?;
            return Err(ClientError::ActionFailed {
                action_id: result.action_id,
                message: result.error.unwrap_or_default(),
            });
        }
        let image = self.frame(result.frame_after, Some(result.frame_before))?;
        self.record(McapTopic::ActionResult, result.settled_at_ns, &result.to_json())?;
        Ok((result, image))
    }

    /// Asks the robot to publish a frame now and returns it.
    pub fn capture(&mut self) -> Result<CameraImage, ClientError> {
        let key = self.keys.capture();
        let c: CaptureResult = decode_json(&key, &self.request(key.clone(), None)?)?;
        self.wait_frame(c.frame_id, None)
    }

    /// The simulator's true rope state as `S` (e.g. `ropeline_sim::RopeState`; evaluation only:
    /// knot detection). A real robot refuses.
    pub fn true_state<S: serde::de::DeserializeOwned>(&mut self) -> Result<S, ClientError> {
        let key = self.keys.true_state();
        let bytes = self.request(key.clone(), None)?;
        serde_json::from_slice(&bytes).map_err(|e| ClientError::BadReply {
            key,
            message: format!("not a simulator rope state: {e}"),
        })
    }

    /// Sends a query and returns its first reply's bytes, retrying while nothing answers yet (the
    /// session is still connecting) or the node answers `busy` for up to [`Self::timeout`]. A repeated `execute` is safe: the
    /// node caches results by id. RGB frames arriving meanwhile are held for [`Self::wait_frame`].
    fn request(&mut self, key: String, payload: Option<Vec<u8>>) -> Result<Vec<u8>, ClientError> {
        let started = Instant::now();
        loop {
            let pending = self.send_query::<()>(key.clone(), payload.clone(), self.timeout)?;
            let held = &mut self.held_frames;
            let Ok(outcome) = wait_for_reply(&self.rx, pending.query_id, pending.deadline, |sample| {
                held.extend(Frame::from_sample(sample));
                Ok::<(), Infallible>(())
            });
            match decode_outcome(&pending, outcome) {
                Err(ClientError::NoRobot { .. }) if started.elapsed() <= self.timeout => {
                    std::thread::sleep(RETRY_PAUSE)
                }
                // The node's queue was full (another client floods it): it has not run the request.
                Err(ClientError::Refused { error, .. })
                    if error.kind == "busy" && started.elapsed() <= self.timeout =>
                {
                    std::thread::sleep(RETRY_PAUSE)
                }
                other => return other,
            }
        }
    }

    fn record(&mut self, topic: McapTopic, stamp_ns: i64, data: &[u8]) -> Result<(), ClientError> {
        self.record_seq(topic, None, stamp_ns, data)
    }

    /// Frames carry their frame id as the MCAP sequence, as the collector writes them.
    fn record_frame(&mut self, f: &Frame) -> Result<(), ClientError> {
        self.record_seq(McapTopic::Rgb, Some(f.id as u32), f.image.stamp_ns, &f.cdr)
    }

    fn record_seq(
        &mut self,
        topic: McapTopic,
        seq: Option<u32>,
        stamp_ns: i64,
        data: &[u8],
    ) -> Result<(), ClientError> {
        let Some(recorder) = self.recorder.as_mut() else {
            return Ok(());
        };
        let t = u64::try_from(stamp_ns).unwrap_or(0);
        Ok(recorder.write(topic, seq, t, t, data)?)
    }

    /// The frame `id`, or, if it was missed, a freshly captured one (the world has not moved).
    /// `before` (a reset's or action's frame before) is recorded on the way, so a log of the run
    /// holds each transition's two frames, as ingest needs.
    fn frame(&mut self, id: u64, before: Option<u64>) -> Result<CameraImage, ClientError> {
        match self.wait_frame(id, before) {
            Ok(image) => Ok(image),
            Err(ClientError::NoFrame { .. }) => self.capture(),
            Err(e) => Err(e),
        }
    }

    fn wait_frame(&mut self, id: u64, before: Option<u64>) -> Result<CameraImage, ClientError> {
        let deadline = Instant::now() + self.timeout.min(FRAME_WAIT);
        while let Some(f) = self.next_frame(deadline) {
            let rgb8 = f.image.encoding == PixelEncoding::Rgb8;
            if f.id == id && rgb8 {
                self.record_frame(&f)?;
                return Ok(f.image);
            }
            if Some(f.id) == before && rgb8 {
                self.record_frame(&f)?;
            } else if f.id > id {
                break;
            }
        }
        Err(ClientError::NoFrame {
            frame_id: id,
            timeout: self.timeout,
        })
    }

    /// The oldest held frame, else the next RGB frame to arrive before `deadline`.
    fn next_frame(&mut self, deadline: Instant) -> Option<Frame> {
        if let Some(f) = self.held_frames.pop_front() {
            return Some(f);
        }
        let mut next = None;
        let Ok(_) = handle_samples_until(&self.rx, deadline, |sample| {
            next = Frame::from_sample(sample);
            Ok::<bool, Infallible>(next.is_some())
        });
        next
    }
}

/// Hands samples to `on_sample` until the reply to `query_id`, its end, or `deadline`.
fn wait_for_reply<E>(
    rx: &Receiver<Incoming>,
    query_id: u64,
    deadline: Instant,
    mut on_sample: impl FnMut(BusSample) -> Result<(), E>,
) -> Result<Outcome, E> {
    loop {
        let Some(left) = deadline.checked_duration_since(Instant::now()) else {
            return Ok(Outcome::Timeout);
        };
        let Ok(incoming) = rx.recv_timeout(left) else {
            return Ok(Outcome::Timeout);
        };
        match incoming {
            Incoming::Sample(s) => on_sample(s)?,
            Incoming::Reply { query_id: id, reply } if id == query_id => return Ok(Outcome::Reply(reply)),
            Incoming::QueryDone { query_id: id } if id == query_id => return Ok(Outcome::NoReply),
            Incoming::Ignored { key, why } => tracing::debug!(%key, "ignored sample: {why}"),
            Incoming::Reply { .. } | Incoming::QueryDone { .. } => {}
        }
    }
}

fn handle_samples_until<E>(
    rx: &Receiver<Incoming>,
    deadline: Instant,
    mut on_sample: impl FnMut(BusSample) -> Result<bool, E>,
) -> Result<bool, E> {
    loop {
        let Some(left) = deadline.checked_duration_since(Instant::now()) else {
            return Ok(false);
        };
        match rx.recv_timeout(left) {
            Ok(Incoming::Sample(s)) => {
                if on_sample(s)? {
                    return Ok(true);
                }
            }
            Ok(Incoming::Ignored { key, why }) => tracing::debug!(%key, "ignored sample: {why}"),
            Ok(Incoming::Reply { .. } | Incoming::QueryDone { .. }) => {}
            Err(_) => return Ok(false),
        }
    }
}

/// The reply's bytes, or how the query failed.
fn decode_outcome<T>(pending: &Pending<T>, outcome: Outcome) -> Result<Vec<u8>, ClientError> {
    let key = pending.key.clone();
    match outcome {
        Outcome::Reply(Ok(bytes)) => Ok(bytes),
        Outcome::Reply(Err(bytes)) => {
            let error = BusError::from_json(&bytes).unwrap_or_else(|_| BusError {
                kind: "unknown".into(),
                message: String::from_utf8_lossy(&bytes).into_owned(),
            });
            Err(ClientError::Refused { key, error })
        }
        Outcome::NoReply => Err(ClientError::NoRobot { key }),
        Outcome::Timeout => Err(ClientError::Timeout {
            key,
            timeout: pending.timeout,
        }),
    }
}

fn decode_json<T: JsonMessage>(key: &str, bytes: &[u8]) -> Result<T, ClientError> {
    T::from_json(bytes).map_err(|e| ClientError::BadReply {
        key: key.to_owned(),
        message: e.to_string(),
    })
}

/// The keys the robot publishes on, and the topic each is recorded as, spelled out once: a robot
/// sends hundreds of samples per action (state at 10 Hz of robot time), each looked up here.
struct PublishedTopics([(String, McapTopic); 4]);

impl PublishedTopics {
    fn new(keys: &RobotKeys) -> Self {
        Self([
            (keys.rgb(), McapTopic::Rgb),
            (keys.depth(), McapTopic::Depth),
            (keys.state(), McapTopic::State),
            (keys.events(), McapTopic::Events),
        ])
    }

    fn topic(&self, key: &str) -> Option<McapTopic> {
        self.0.iter().find(|(k, _)| k == key).map(|&(_, topic)| topic)
    }

    /// The keys among them that `listen` subscribes to.
    fn heard(&self, listen: Listen) -> impl Iterator<Item = &str> {
        self.0
            .iter()
            .filter(move |(_, topic)| listen == Listen::Everything || *topic == McapTopic::Rgb)
            .map(|(key, _)| key.as_str())
    }
}

fn classify(topics: &PublishedTopics, space: KeySpace, sample: &zenoh::sample::Sample) -> Incoming {
    let key = sample.key_expr().as_str();
    let Some(topic) = topics.topic(key) else {
        return Incoming::Ignored {
            key: key.to_owned(),
            why: "not a robot topic",
        };
    };
    let payload = sample.payload().to_bytes();
    let attachment = sample.attachment().map(|a| a.to_bytes());
    if matches!(topic, McapTopic::Rgb | McapTopic::Depth) {
        let Ok(frame) = space.frame_header(attachment.as_deref(), &payload) else {
            return Incoming::Ignored {
                key: key.to_owned(),
                why: "camera sample without a frame header",
            };
        };
        return Incoming::Sample(BusSample {
            topic,
            payload: payload.into_owned(),
            frame: Some(frame),
        });
    }
    // State and events are JSON; a ROS 2 key space carries it in a std_msgs/msg/String.
    let Ok(json) = space.json_topic_json(&payload) else {
        return Incoming::Ignored {
            key: key.to_owned(),
            why: "not a std_msgs/msg/String in ROS 2 CDR",
        };
    };
    Incoming::Sample(BusSample {
        topic,
        payload: json,
        frame: None,
    })
}

/// The keys of `robot` in `space`, or why the name does not fit.
fn robot_keys(robot: &str, space: KeySpace) -> Result<RobotKeys, ClientError> {
    RobotKeys::in_space(robot, space).map_err(|e| ClientError::BadRobotName(e.to_string()))
}

/// Nanoseconds since the Unix epoch on the wall clock (the source timestamp of a ROS 2 request).
fn wall_clock_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}
