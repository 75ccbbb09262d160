//! The node: one Zenoh session, publishers for camera/state/events, queryables for
//! execute/reset/capture/info, and a loop that answers queries one at a time.

use std::cell::Cell;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, BUS_VERSION, BusEntity, BusError, CameraImage, CameraInfo, CaptureResult,
    DEFAULT_ROBOT, EventKind, FrameHeader, GID_LEN, JsonMessage, KeySpace, ResetRequest, ResetResult, RobotEvent,
    RobotInfo, RobotKeys, RobotState, gid_of,
};
use ropeline_schemas::link::{AccessControl, DEFAULT_ENDPOINT, LinkConfig, TlsFiles};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};

use crate::admission::{Admitted, Endpoint, Gate, Inbox, QUEUE_CAPACITY, Rejection, error as bus_error, reply_error};
use crate::reply::Replier;
use crate::schedule::{Instants, Tick, merge_ticks};
use crate::world::{SetStateError, World, WorldFrame};

/// How many completed actions the node remembers, so a client can retry a lost reply.
const RESULT_CACHE: usize = 256;

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("invalid robot node configuration: {0}")]
    Config(String),
    #[error("Zenoh failed ({0}); check the endpoints (e.g. tcp/127.0.0.1:7447) and that the port is free")]
    Zenoh(String),
    #[error("the robot node's serving thread panicked; its log above says where")]
    Panicked,
}

fn zenoh_err(e: impl std::fmt::Display) -> RobotError {
    RobotError::Zenoh(e.to_string())
}

/// Everything the node is configured with.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// Robot name, the `<robot>` chunk of every key.
    pub robot: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (e.g. a Zenoh router), usually none.
    pub connect: Vec<String>,
    /// Certificates for TLS links with client certificates; endpoints are then `tls/HOST:PORT`.
    pub tls: Option<TlsFiles>,
    /// Who may exchange messages with the node (by TLS certificate name, or Zenoh's own rules).
    pub access: AccessControl,
    /// Camera frames per second of robot time (0: only the frames before and after each action).
    pub frame_rate_hz: f64,
    /// Robot state messages per second of robot time.
    pub state_rate_hz: f64,
    /// Names reported by `info`.
    pub rope: String,
    pub table: String,
    pub seed: u64,
    /// The key space served: ropeline's, or a ROS 2 one (rmw_zenoh's or zenoh-bridge-ros2dds's).
    pub key_space: KeySpace,
}

/// The defaults of `ropeline sim serve`: robot `sim0` on `tcp/127.0.0.1:7447` (loopback only),
/// one camera frame and ten state messages per second of robot time, the red rope on the green
/// table, seed 0. Tests and embedded nodes override the name, rates and seed they care about.
impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            robot: DEFAULT_ROBOT.to_owned(),
            listen: vec![DEFAULT_ENDPOINT.to_owned()],
            connect: Vec::new(),
            tls: None,
            access: AccessControl::Open,
            frame_rate_hz: 1.0,
            state_rate_hz: 10.0,
            rope: "red".into(),
            table: "green".into(),
            seed: 0,
            key_space: KeySpace::Ropeline,
        }
    }
}

impl NodeConfig {
    fn validate(&self) -> Result<RobotKeys, RobotError> {
        for (name, rate) in [("frame rate", self.frame_rate_hz), ("state rate", self.state_rate_hz)] {
            if !(rate.is_finite() && (0.0..=1000.0).contains(&rate)) {
                return Err(RobotError::Config(format!(
                    "{name} {rate} Hz must be between 0 and 1000"
                )));
            }
        }
        RobotKeys::in_space(&self.robot, self.key_space).map_err(|e| RobotError::Config(e.to_string()))
    }

    /// The node's links, as its Zenoh session is configured.
    pub fn link(&self) -> LinkConfig {
        LinkConfig {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            tls: self.tls.clone(),
            access: self.access.clone(),
        }
    }
}

/// A rendered frame, cached until the world changes, and its CDR encodings.
struct Rendered {
    rgb: Encoded,
    depth: Encoded,
    /// The camera's intrinsics (fx = fy, cx, cy), pixels, for `camera_info`.
    intrinsics: (f64, f64, f64),
    /// The id and stamp it was last published with.
    published: Option<(u64, i64)>,
}

/// An encoded camera image split where its stamp ends: each publication copies only the few
/// bytes up to the stamp, restamped, and shares the pixels, where it used to copy the whole
/// 400 kB of RGB and depth for every frame it sent.
struct Encoded {
    head: Vec<u8>,
    tail: bytes::Bytes,
}

impl Encoded {
    fn new(cdr: Vec<u8>) -> Self {
        let split = CameraImage::CDR_STAMP_END.min(cdr.len());
        let head = cdr[..split].to_vec();
        let tail = bytes::Bytes::from(cdr).slice(split..);
        Self { head, tail }
    }

    /// The image stamped `t`, as one payload of two slices.
    fn stamped(&self, t: i64) -> ZBytes {
        let mut head = self.head.clone();
        CameraImage::restamp_cdr(&mut head, t);
        let mut payload = ZBytes::writer();
        payload.append(ZBytes::from(head));
        payload.append(ZBytes::from(self.tail.clone()));
        payload.finish()
    }
}

/// One publisher, with the GID and sequence numbers its samples carry in a ROS 2 key space.
struct Outlet {
    publisher: Publisher<'static>,
    gid: [u8; GID_LEN],
    next_sequence: Cell<i64>,
}

impl Outlet {
    /// The rmw_zenoh attachment of the next sample stamped `stamp_ns` (none in ropeline's space).
    fn next_attachment(&self, space: KeySpace, stamp_ns: i64) -> Option<Vec<u8>> {
        let seq = self.next_sequence.get();
        self.next_sequence.set(seq + 1);
        space.call_attachment(seq, stamp_ns, self.gid)
    }
}

struct Publishers {
    rgb: Outlet,
    depth: Outlet,
    /// `sensor_msgs/msg/CameraInfo` with every RGB image, in ROS 2 key spaces only.
    camera_info: Option<Outlet>,
    state: Outlet,
    events: Outlet,
}

/// A robot node serving one world.
pub struct RobotNode<W: World> {
    world: W,
    config: NodeConfig,
    image: ImageSize,
    session_id: u64,
    session: zenoh::Session,
    pubs: Publishers,
    inbox: Inbox,
    replier: Replier,
    _queryables: Vec<Queryable<()>>,
    /// rmw_zenoh's liveliness tokens of the node and its entities, held while it serves.
    _tokens: Vec<LivelinessToken>,
    frames: Instants,
    states: Instants,
    next_frame_id: u64,
    rendered: Option<Rendered>,
    results: VecDeque<(ActionRequest, ActionResult)>,
}

impl<W: World> RobotNode<W> {
    /// Opens the Zenoh session and declares every key. The node serves nothing until [`Self::serve`].
    pub fn open(world: W, config: NodeConfig) -> Result<Self, RobotError> {
        let keys = config.validate()?;
        let link = config.link();
        for endpoint in link.exposed_plain_endpoints() {
            tracing::warn!(
                "listening on {endpoint} without TLS: anyone who reaches it may drive the robot; \
                 use tls/HOST:PORT with --tls-ca, --tls-cert, --tls-key (and --allow-client)"
            );
        }
        let json = link.zenoh_json5().map_err(|e| RobotError::Config(e.to_string()))?;
        let zc = zenoh::Config::from_json5(&json).map_err(zenoh_err)?;
        let session = zenoh::open(zc).wait().map_err(zenoh_err)?;
        let space = config.key_space;
        let entities = Entities::new(&keys, &session.zid().to_string());
        let pubs = Publishers {
            rgb: entities.outlet(&session, keys.rgb(), BusEntity::Rgb)?,
            depth: entities.outlet(&session, keys.depth(), BusEntity::Depth)?,
            camera_info: match keys.camera_info() {
                Some(key) => Some(entities.outlet(&session, key, BusEntity::CameraInfo)?),
                None => None,
            },
            state: entities.outlet(&session, keys.state(), BusEntity::State)?,
            events: entities.outlet(&session, keys.events(), BusEntity::Events)?,
        };
        let replier = Replier {
            space,
            gid: entities.gid(&keys.execute(), BusEntity::Execute),
        };
        let (gate, inbox) = Gate::new(world.calibration().image, replier);
        let mut queryables = Vec::new();
        for (endpoint, key) in [
            (Endpoint::Execute, keys.execute()),
            (Endpoint::Reset, keys.reset()),
            (Endpoint::Capture, keys.capture()),
            (Endpoint::Info, keys.info()),
            (Endpoint::TrueState, keys.true_state()),
        ] {
            let gate = gate.clone();
            let q = session
                .declare_queryable(key)
                // rmw_zenoh's clients query complete queryables only.
                .complete(space.is_ros2())
                .callback(move |query| gate.admit(endpoint, query))
                .wait()
                .map_err(zenoh_err)?;
            queryables.push(q);
        }
        let mut tokens = Vec::new();
        for (_, token) in &entities.tokens {
            tokens.push(
                session
                    .liveliness()
                    .declare_token(token.clone())
                    .wait()
                    .map_err(zenoh_err)?,
            );
        }
        let image = world.calibration().image;
        Ok(Self {
            frames: Instants::new(config.frame_rate_hz),
            states: Instants::new(config.state_rate_hz),
            world,
            config,
            image,
            session_id: session_id(),
            session,
            pubs,
            inbox,
            replier,
            _queryables: queryables,
            _tokens: tokens,
            next_frame_id: 0,
            rendered: None,
            results: VecDeque::new(),
        })
    }

    /// Answers queries until `stop` is set.
    pub fn serve(mut self, stop: Arc<AtomicBool>) -> Result<(), RobotError> {
        let now = self.world.robot_time_ns();
        self.publish_event(now, EventKind::NodeStarted);
        tracing::info!(robot = %self.config.robot, listen = ?self.config.listen, "robot node serving");
        while !stop.load(Ordering::Relaxed) {
            self.publish_rejections();
            match self.inbox.requests.recv_timeout(Duration::from_millis(100)) {
                Ok((request, query)) => self.answer(request, &query),
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            }
        }
        tracing::info!("robot node stopping");
        self.session.close().wait().map_err(zenoh_err)
    }

    fn answer(&mut self, request: Admitted, query: &Query) {
        let reply = match request {
            Admitted::Execute(request, action) => Ok(self.on_execute(request, &action)),
            Admitted::Reset(request) => self.on_reset(&request),
            Admitted::Capture => Ok(self.on_capture().to_json()),
            Admitted::Info => Ok(self.info().to_json()),
            Admitted::TrueState => self.on_true_state(),
        };
        match reply {
            Ok(bytes) => self.replier.send(query, Ok(&bytes)),
            Err(err) => {
                self.reject(query.key_expr().to_string(), &err.message);
                reply_error(&self.replier, query, &err);
            }
        }
    }

    /// Publishes the rejections the gate refused since the last look, and says how many a flood
    /// left out.
    fn publish_rejections(&mut self) {
        while let Ok(Rejection { key, message }) = self.inbox.rejections.try_recv() {
            self.reject(key, &message);
        }
        let unreported = self.inbox.unreported.swap(0, Ordering::Relaxed);
        if unreported > 0 {
            tracing::warn!("{unreported} more requests were rejected than the node publishes events for (a flood?)");
        }
        let shed = self.inbox.shed.swap(0, Ordering::Relaxed);
        if shed > 0 {
            tracing::warn!("{shed} requests were answered busy: the queue of {QUEUE_CAPACITY} was full");
        }
    }

    fn reject(&mut self, key: String, message: &str) {
        tracing::warn!(%key, "rejected request: {message}");
        let now = self.world.robot_time_ns();
        self.publish_event(
            now,
            EventKind::RequestRejected {
                key,
                message: message.to_owned(),
            },
        );
    }

    fn on_execute(&mut self, request: ActionRequest, action: &ropeline_schemas::Action) -> Vec<u8> {
        if let Some((_, cached)) = self.results.iter().find(|(r, _)| *r == request) {
            return cached.to_json();
        }
        let result = self.run_action(&request, action);
        let reply = result.to_json();
        self.remember(request, result);
        reply
    }

    fn remember(&mut self, request: ActionRequest, result: ActionResult) {
        self.results.retain(|(r, _)| r.action_id != request.action_id);
        if self.results.len() == RESULT_CACHE {
            self.results.pop_front();
        }
        self.results.push_back((request, result));
    }

    fn run_action(&mut self, request: &ActionRequest, action: &ropeline_schemas::Action) -> ActionResult {
        let id = request.action_id;
        let busy = format!("action:{id}");
        let t0 = self.world.robot_time_ns();
        let frame_before = self.frame_of_now(t0);
        self.publish_event(t0, EventKind::ActionStarted { action_id: id });
        let outcome = self.world.execute(action);
        self.rendered = None;
        let t1 = self.world.robot_time_ns().max(t0);
        let mut result = ActionResult {
            action_id: id,
            ok: true,
            error: None,
            grasped: false,
            grasped_segment: None,
            settled: false,
            started_at_ns: t0,
            settled_at_ns: t1,
            frame_before,
            frame_after: frame_before,
            physics_steps: 0,
            slipped: false,
        };
        match outcome {
            Ok(done) => {
                result.grasped = done.grasped_segment.is_some();
                result.grasped_segment = done.grasped_segment;
                result.settled = done.settled;
                result.started_at_ns = done.started_at_ns;
                result.settled_at_ns = done.settled_at_ns;
                result.physics_steps = done.physics_steps;
                result.slipped = done.slipped;
            }
            Err(failure) => {
                tracing::warn!(action_id = id, "physics unstable: {}", failure.reason);
                result.ok = false;
                result.error = Some(format!(
                    "physics unstable: {} (recovered: {})",
                    failure.reason, failure.recovered
                ));
                self.publish_event(
                    t0,
                    EventKind::PhysicsUnstable {
                        reason: failure.reason,
                        recovered: failure.recovered,
                    },
                );
            }
        }
        self.publish_span(t0, t1, &busy);
        result.frame_after = self.publish_frame(t1);
        self.publish_state(t1, None);
        self.publish_event(
            t1,
            EventKind::ActionFinished {
                action_id: id,
                ok: result.ok,
            },
        );
        result
    }

    fn on_reset(&mut self, request: &ResetRequest) -> Result<Vec<u8>, BusError> {
        let id = request.reset_id;
        let t0 = self.world.robot_time_ns();
        let frame_before = self.frame_of_now(t0);
        let outcome = match &request.rope_state {
            None => {
                self.publish_event(t0, EventKind::ResetStarted { reset_id: id });
                self.world.reset()
            }
            Some(state) => match self.world.reset_to_state(state) {
                Ok(done) => {
                    self.publish_event(t0, EventKind::ResetStarted { reset_id: id });
                    Ok(done)
                }
                Err(SetStateError::Unsupported) => {
                    return Err(bus_error(
                        "unavailable",
                        "this robot cannot place the rope in a given state (rope_state is simulator-only); \
                         send the reset without rope_state",
                    ));
                }
                Err(SetStateError::Invalid(why)) => return Err(bus_error("invalid", why)),
                Err(SetStateError::Failed(failure)) => {
                    self.publish_event(t0, EventKind::ResetStarted { reset_id: id });
                    Err(failure)
                }
            },
        };
        self.rendered = None;
        let t1 = self.world.robot_time_ns().max(t0);
        let physics_steps = match outcome {
            Ok(done) => done.physics_steps,
            Err(failure) => {
                self.publish_event(
                    t0,
                    EventKind::PhysicsUnstable {
                        reason: failure.reason.clone(),
                        recovered: failure.recovered,
                    },
                );
                if !failure.recovered {
                    return Err(BusError {
                        kind: "unavailable".into(),
                        message: format!("reset failed: {}", failure.reason),
                    });
                }
                0
            }
        };
        self.publish_span(t0, t1, &format!("reset:{id}"));
        let frame_after = self.publish_frame(t1);
        self.publish_state(t1, None);
        self.publish_event(t1, EventKind::ResetFinished { reset_id: id });
        let result = ResetResult {
            reset_id: id,
            started_at_ns: t0,
            settled_at_ns: t1,
            frame_before,
            frame_after,
            physics_steps,
        };
        Ok(result.to_json())
    }

    fn on_capture(&mut self) -> CaptureResult {
        let now = self.world.robot_time_ns();
        CaptureResult {
            frame_id: self.publish_frame(now),
            stamp_ns: now,
        }
    }

    fn on_true_state(&self) -> Result<Vec<u8>, BusError> {
        let state = self.world.true_state().ok_or_else(|| BusError {
            kind: "unavailable".into(),
            message: "this robot has no true rope state (only the simulator has one)".into(),
        })?;
        serde_json::to_vec(&state).map_err(|e| bus_error("internal", e))
    }

    fn info(&self) -> RobotInfo {
        RobotInfo {
            bus_version: BUS_VERSION,
            robot: self.config.robot.clone(),
            session: self.session_id,
            calibration: self.world.calibration(),
            rope: self.config.rope.clone(),
            table: self.config.table.clone(),
            seed: self.config.seed,
            frame_rate_hz: self.config.frame_rate_hz,
            state_rate_hz: self.config.state_rate_hz,
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            robot_time_ns: self.world.robot_time_ns(),
        }
    }

    /// Publishes the periodic frames and states strictly between `t0` and `t1`, in time order.
    /// Frames show the world as it is now (the simulator has no mid-motion state to render).
    fn publish_span(&mut self, t0: i64, t1: i64, busy: &str) {
        let frames = self.frames.between(t0, t1);
        let states = self.states.between(t0, t1);
        for tick in merge_ticks(frames, states) {
            match tick {
                Tick::Frame(t) => {
                    self.publish_frame(t);
                }
                Tick::State(t) => self.publish_state(t, Some(busy.to_owned())),
            }
        }
    }

    /// The id of a frame showing the world at robot time `t`: the last one published, when the
    /// world has not changed since and it carries the stamp `t` (the previous action's or reset's
    /// after frame, when nothing happened in between), else a new one. Sending the same picture
    /// again as the next action's before frame would only double the frames on the bus and in the
    /// log; ingest and the client find a frame by id, however many transitions name it.
    fn frame_of_now(&mut self, t: i64) -> u64 {
        match self.rendered.as_ref().and_then(|r| r.published) {
            Some((id, stamp)) if stamp == t => id,
            _ => self.publish_frame(t),
        }
    }

    /// Publishes the RGB and depth image of the world now, stamped `t`; returns its frame id.
    fn publish_frame(&mut self, t: i64) -> u64 {
        let id = self.next_frame_id;
        self.next_frame_id += 1;
        let image = self.image;
        let metres_per_pixel = self.world.calibration().metres_per_pixel();
        let rendered = self
            .rendered
            .get_or_insert_with(|| encode(self.world.render(), image, metres_per_pixel));
        let header = FrameHeader {
            frame_id: id,
            stamp_ns: t,
        };
        let space = self.config.key_space;
        let mut sent = true;
        for (outlet, encoded) in [(&self.pubs.rgb, &rendered.rgb), (&self.pubs.depth, &rendered.depth)] {
            let attachment = space.frame_attachment(header, outlet.gid);
            if let Err(e) = outlet.publisher.put(encoded.stamped(t)).attachment(attachment).wait() {
                tracing::warn!("could not publish frame {id}: {e}");
                sent = false;
            }
        }
        if let Some(outlet) = &self.pubs.camera_info {
            let (f, cx, cy) = rendered.intrinsics;
            let info = CameraInfo::pinhole(t, image, f, f, cx, cy).to_cdr();
            let mut put = outlet.publisher.put(info);
            if let Some(a) = outlet.next_attachment(space, t) {
                put = put.attachment(a);
            }
            if let Err(e) = put.wait() {
                tracing::warn!("could not publish the camera info of frame {id}: {e}");
            }
        }
        // A frame that did not go out is not named again: the next action publishes its own.
        rendered.published = sent.then_some((id, t));
        id
    }

    fn publish_state(&self, t: i64, busy_with: Option<String>) {
        let state = RobotState {
            stamp_ns: t,
            gripper: self.world.gripper(),
            busy_with,
        };
        self.publish_json(&self.pubs.state, t, &state.to_json(), "state");
    }

    fn publish_event(&self, t: i64, event: EventKind) {
        let ev = RobotEvent { stamp_ns: t, event };
        self.publish_json(&self.pubs.events, t, &ev.to_json(), "an event");
    }

    /// Publishes a JSON message as the key space carries it.
    fn publish_json(&self, outlet: &Outlet, t: i64, json: &[u8], what: &str) {
        let space = self.config.key_space;
        let payload = match space.json_topic_payload(json) {
            Ok(p) => p,
            Err(e) => return tracing::warn!("could not encode {what}: {e}"),
        };
        let mut put = outlet.publisher.put(payload);
        if let Some(a) = outlet.next_attachment(space, t) {
            put = put.attachment(a);
        }
        if let Err(e) = put.wait() {
            tracing::warn!("could not publish {what}: {e}");
        }
    }
}

fn encode(frame: WorldFrame, image: ImageSize, metres_per_pixel: f64) -> Rendered {
    let size = if frame.size.pixel_count() as usize * 3 == frame.rgb.len() {
        frame.size
    } else {
        image
    };
    let intrinsics = intrinsics(&frame.depth_m, size, metres_per_pixel);
    Rendered {
        rgb: Encoded::new(CameraImage::rgb(0, size, frame.rgb).to_cdr()),
        depth: Encoded::new(CameraImage::depth(0, size, &frame.depth_m).to_cdr()),
        intrinsics,
        published: None,
    }
}

/// The pinhole intrinsics (f, cx, cy) of a camera looking down at the table: a pixel covering
/// `metres_per_pixel` of table at the depth seen at the image centre (1 m when none is seen)
/// subtends f = depth / metres_per_pixel pixels; the principal point is the image centre.
fn intrinsics(depth_m: &[f32], size: ImageSize, metres_per_pixel: f64) -> (f64, f64, f64) {
    let centre = (size.height / 2) as usize * size.width as usize + (size.width / 2) as usize;
    let depth = depth_m
        .get(centre)
        .map(|&d| f64::from(d))
        .filter(|d| d.is_finite() && *d > 0.0)
        .unwrap_or(1.0);
    let f = if metres_per_pixel > 0.0 {
        depth / metres_per_pixel
    } else {
        1.0
    };
    (f, f64::from(size.width) / 2.0, f64::from(size.height) / 2.0)
}

/// The node's entities in its key space: rmw_zenoh's liveliness tokens, and the GIDs samples carry.
struct Entities {
    tokens: Vec<(Option<BusEntity>, String)>,
}

impl Entities {
    fn new(keys: &RobotKeys, zid: &str) -> Self {
        let tokens = match keys.space() {
            KeySpace::Ros2(space) => space.liveliness_tokens(keys.robot(), zid),
            KeySpace::Ropeline => Vec::new(),
        };
        Self { tokens }
    }

    /// An entity's GID: from its liveliness token where it has one, else from its key.
    fn gid(&self, key: &str, entity: BusEntity) -> [u8; GID_LEN] {
        let token = self
            .tokens
            .iter()
            .find(|(e, _)| *e == Some(entity))
            .map(|(_, t)| t.as_str());
        gid_of(token.unwrap_or(key))
    }

    fn outlet(&self, session: &zenoh::Session, key: String, entity: BusEntity) -> Result<Outlet, RobotError> {
        let gid = self.gid(&key, entity);
        let publisher = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zenoh_err)?;
        Ok(Outlet {
            publisher,
            gid,
            next_sequence: Cell::new(0),
        })
    }
}

fn session_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    nanos ^ (u64::from(std::process::id()) << 40)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shared_encoding_restamped_is_the_image_encoded_with_that_stamp() {
        let size = ImageSize::new(3, 2);
        let rgb: Vec<u8> = (0..18).collect();
        let encoded = Encoded::new(CameraImage::rgb(0, size, rgb.clone()).to_cdr());
        for t in [0, 1_500_000_001, 86_400_000_000_123] {
            let want = CameraImage::rgb(t, size, rgb.clone()).to_cdr();
            assert_eq!(encoded.stamped(t).to_bytes().as_ref(), want.as_slice(), "stamp {t}");
        }
        let decoded = CameraImage::from_cdr(&encoded.stamped(42).to_bytes()).unwrap();
        assert_eq!((decoded.stamp_ns, decoded.data), (42, rgb));
    }
}
