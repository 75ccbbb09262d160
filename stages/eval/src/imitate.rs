//! The imitation loop (Section IV-D): the robot starts where the demonstration started and, for each
//! step `t`, the policy gets the current camera image `I_t` and the demonstration's next image
//! `I'_t+1`, its pick is snapped onto the rope ([`snap_pick`]), the action runs on the robot node
//! over Zenoh, and the robot's next image `I_t+1` is compared with `I'_t+1` by the TPS-RPM rope
//! distance (the paper's metric).
//!
//! [`RobotClient`] is a small client of the robot bus (`ropeline_schemas::bus`): one Zenoh session
//! that connects only to the given endpoints (multicast scouting and gossip off, see
//! [`zenoh_config_json5`]), a subscription to the robot's RGB frames, and `info`, `reset`,
//! `execute` and `capture` queries. The images it returns are the frames the robot published just
//! after each reset or action (`frame_after`), as the collector records them.
//!
//! Starting "from the demonstration's first state" needs the simulator: the reset request then
//! carries the true [`ropeline_sim::RopeState`] as JSON, and a real robot refuses it (a person
//! arranges the rope there and the client resets without a state).

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use ropeline_collect::{Recorder, RecorderConfig};
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, BusError, CameraImage, CaptureResult, FrameHeader, JsonMessage, LogMetadata,
    McapTopic, PixelEncoding, ResetRequest, ResetResult, RobotInfo, RobotKeys, zenoh_config_json5,
};
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_schemas::tables::Source;
use ropeline_schemas::{Action, ImageSize};
use ropeline_vision::tps_rpm::{TpsRpmConfig, points_from_flat, rope_distance};
use ropeline_vision::{DEFAULT_POINT_COUNT, RopeColour, SegmentConfig, TableColour, sample_points, segment};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::snap::{Snapped, snap_pick};

#[derive(Debug, thiserror::Error)]
pub enum ImitateError {
    #[error("Zenoh failed ({0}); check the endpoint, e.g. tcp/127.0.0.1:7447")]
    Zenoh(String),
    #[error("no robot answered {key} within {timeout:?}; is the robot node running?")]
    NoRobot { key: String, timeout: Duration },
    #[error("robot refused {key} ({}): {}", .error.kind, .error.message)]
    Refused { key: String, error: BusError },
    #[error("robot sent an unreadable reply on {key}: {message}")]
    BadReply { key: String, message: String },
    #[error("frame {frame_id} did not arrive within {timeout:?}")]
    NoFrame { frame_id: u64, timeout: Duration },
    #[error("action {action_id} failed on the robot: {message}")]
    ActionFailed { action_id: u64, message: String },
    #[error("the demonstration needs at least two images (a start and a goal), got {0}")]
    ShortDemo(usize),
    #[error("demonstration image {index} is {got}, the robot's camera is {want}")]
    ImageSize {
        index: usize,
        got: ImageSize,
        want: ImageSize,
    },
    #[error("policy {policy} at step {step}: {source}")]
    Policy {
        policy: String,
        step: usize,
        source: PolicyError,
    },
    #[error("vision: {0}")]
    Vision(String),
    #[error("recording the run: {0}")]
    Record(String),
}

fn record_err(e: impl std::fmt::Display) -> ImitateError {
    ImitateError::Record(e.to_string())
}

fn zenoh_err(e: impl std::fmt::Display) -> ImitateError {
    ImitateError::Zenoh(e.to_string())
}

/// A received RGB frame, with its bus encoding for the run's log.
struct Frame {
    id: u64,
    image: CameraImage,
    cdr: Vec<u8>,
}

/// A Zenoh client of one robot node.
pub struct RobotClient {
    session: zenoh::Session,
    keys: RobotKeys,
    frames: Receiver<Frame>,
    _subscriber: Subscriber<()>,
    /// How long one query (and the frame after it) may take.
    pub timeout: Duration,
    info: Option<RobotInfo>,
    next_action_id: u64,
    next_reset_id: u64,
    recorder: Option<Recorder>,
}

impl RobotClient {
    /// Opens a session that connects to `connect` (e.g. `tcp/127.0.0.1:7447`) and subscribes to the
    /// RGB frames of `robot`. Nothing is asked of the robot until the first query.
    pub fn open(connect: &[String], robot: &str) -> Result<Self, ImitateError> {
        let keys = RobotKeys::new(robot).map_err(|e| ImitateError::Zenoh(e.to_string()))?;
        let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], connect)).map_err(zenoh_err)?;
        let session = zenoh::open(config).wait().map_err(zenoh_err)?;
        let (tx, frames) = std::sync::mpsc::channel();
        let subscriber = session
            .declare_subscriber(keys.rgb())
            .callback(move |sample| {
                let Some(header) = sample
                    .attachment()
                    .and_then(|a| FrameHeader::decode(&a.to_bytes()).ok())
                else {
                    return;
                };
                let cdr = sample.payload().to_bytes().into_owned();
                if let Ok(image) = CameraImage::from_cdr(&cdr) {
                    let _ = tx.send(Frame {
                        id: header.frame_id,
                        image,
                        cdr,
                    });
                }
            })
            .wait()
            .map_err(zenoh_err)?;
        Ok(Self {
            session,
            keys,
            frames,
            _subscriber: subscriber,
            timeout: Duration::from_secs(120),
            info: None,
            next_action_id: 0,
            next_reset_id: 0,
            recorder: None,
        })
    }

    /// Records every later reset, action and frame of this client into MCAP files made by
    /// `config` (the collector's format and topics), so each evaluation run can be replayed in
    /// Foxglove or re-read. `collector_seed` in the metadata carries `run_seed`.
    pub fn record_to(&mut self, config: RecorderConfig, run_seed: u64) -> Result<(), ImitateError> {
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
            // Evaluation runs are no collection round; ingest reads an absent round as 0.
            round: 0,
        };
        self.recorder = Some(Recorder::create(config, metadata).map_err(record_err)?);
        Ok(())
    }

    /// Closes the log started by [`Self::record_to`] and returns its files (none if not recording).
    pub fn finish_recording(&mut self) -> Result<Vec<PathBuf>, ImitateError> {
        match self.recorder.take() {
            Some(r) => r.finish().map_err(record_err),
            None => Ok(Vec::new()),
        }
    }

    fn record(&mut self, topic: McapTopic, stamp_ns: i64, data: &[u8]) -> Result<(), ImitateError> {
        self.record_seq(topic, None, stamp_ns, data)
    }

    /// Frames carry their frame id as the MCAP sequence, as the collector writes them.
    fn record_frame(&mut self, f: &Frame) -> Result<(), ImitateError> {
        self.record_seq(McapTopic::Rgb, Some(f.id as u32), f.image.stamp_ns, &f.cdr)
    }

    fn record_seq(
        &mut self,
        topic: McapTopic,
        seq: Option<u32>,
        stamp_ns: i64,
        data: &[u8],
    ) -> Result<(), ImitateError> {
        let Some(recorder) = self.recorder.as_mut() else {
            return Ok(());
        };
        let t = u64::try_from(stamp_ns).unwrap_or(0);
        recorder.write(topic, seq, t, t, data).map_err(record_err)
    }

    /// The robot's `info` (asked once, waiting for the robot to come up).
    pub fn info(&mut self) -> Result<RobotInfo, ImitateError> {
        if let Some(info) = &self.info {
            return Ok(info.clone());
        }
        let info: RobotInfo = self.query(&self.keys.info(), None)?;
        self.info = Some(info.clone());
        Ok(info)
    }

    /// The segmentation the robot's rope and table presets call for.
    pub fn segment_config(&mut self) -> Result<SegmentConfig, ImitateError> {
        let info = self.info()?;
        let rope: RopeColour = info.rope.parse().unwrap_or(RopeColour::Red);
        let table: TableColour = info.table.parse().unwrap_or(TableColour::Green);
        Ok(SegmentConfig::for_presets(rope, table))
    }

    /// Resets the rope (to `rope_state`, a simulator `RopeState` as JSON, when given) and returns
    /// the reply and the RGB image just after.
    pub fn reset(
        &mut self,
        rope_state: Option<&serde_json::Value>,
        reason: &str,
    ) -> Result<(ResetResult, CameraImage), ImitateError> {
        self.info()?;
        let request = ResetRequest {
            reset_id: self.next_reset_id,
            reason: reason.to_owned(),
            rope_state: rope_state.cloned(),
        };
        self.next_reset_id += 1;
        let result: ResetResult = self.query(&self.keys.reset(), Some(request.to_json()))?;
        // Logged in the order the robot produced them, as the collector logs: request, frames, result.
        self.record(McapTopic::ResetRequest, result.started_at_ns, &request.to_json())?;
        let image = self.frame(result.frame_after, Some(result.frame_before))?;
        self.record(McapTopic::ResetResult, result.settled_at_ns, &result.to_json())?;
        Ok((result, image))
    }

    /// Runs one action and returns the reply and the RGB image after the rope settled.
    pub fn execute(&mut self, action: &Action, source: Source) -> Result<(ActionResult, CameraImage), ImitateError> {
        self.info()?;
        let request = ActionRequest::from_action(self.next_action_id, action, source);
        self.next_action_id += 1;
        let result: ActionResult = self.query(&self.keys.execute(), Some(request.to_json()))?;
        self.record(McapTopic::ActionRequest, result.started_at_ns, &request.to_json())?;
        if !result.ok {
            self.record(McapTopic::ActionResult, result.settled_at_ns, &result.to_json())?;
            return Err(ImitateError::ActionFailed {
                action_id: result.action_id,
                message: result.error.unwrap_or_default(),
            });
        }
        let image = self.frame(result.frame_after, Some(result.frame_before))?;
        self.record(McapTopic::ActionResult, result.settled_at_ns, &result.to_json())?;
        Ok((result, image))
    }

    /// Asks the robot to publish a frame now and returns it.
    pub fn capture(&mut self) -> Result<CameraImage, ImitateError> {
        let c: CaptureResult = self.query(&self.keys.capture(), None)?;
        self.wait_frame(c.frame_id, None)
    }

    /// The simulator's true rope state (evaluation only: knot detection). A real robot refuses.
    pub fn true_state(&mut self) -> Result<ropeline_sim::RopeState, ImitateError> {
        let key = self.keys.true_state();
        let bytes = self.query_bytes(&key, None)?;
        serde_json::from_slice(&bytes).map_err(|e| ImitateError::BadReply {
            key,
            message: format!("not a simulator rope state: {e}"),
        })
    }

    pub fn close(self) -> Result<(), ImitateError> {
        self.session.close().wait().map_err(zenoh_err)
    }

    /// The frame `id`, or, if it was missed, a freshly captured one (the world has not moved).
    /// `before` (a reset's or action's frame before) is recorded on the way, so a log of the run
    /// holds each transition's two frames, as ingest needs.
    fn frame(&mut self, id: u64, before: Option<u64>) -> Result<CameraImage, ImitateError> {
        match self.wait_frame(id, before) {
            Ok(image) => Ok(image),
            Err(ImitateError::NoFrame { .. }) => self.capture(),
            Err(e) => Err(e),
        }
    }

    fn wait_frame(&mut self, id: u64, before: Option<u64>) -> Result<CameraImage, ImitateError> {
        let deadline = Instant::now() + self.timeout.min(Duration::from_secs(10));
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.frames.recv_timeout(left) {
                Ok(f) if f.id == id && f.image.encoding == PixelEncoding::Rgb8 => {
                    self.record_frame(&f)?;
                    return Ok(f.image);
                }
                Ok(f) if Some(f.id) == before && f.image.encoding == PixelEncoding::Rgb8 => self.record_frame(&f)?,
                Ok(f) if f.id > id => break,
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
            }
        }
        Err(ImitateError::NoFrame {
            frame_id: id,
            timeout: self.timeout,
        })
    }

    /// Sends a query and decodes its first reply, retrying while no queryable answers yet (the
    /// session is still connecting). A repeated `execute` is safe: the node caches results by id.
    fn query<T: JsonMessage>(&self, key: &str, payload: Option<Vec<u8>>) -> Result<T, ImitateError> {
        let bytes = self.query_bytes(key, payload)?;
        T::from_json(&bytes).map_err(|e| ImitateError::BadReply {
            key: key.to_owned(),
            message: e.to_string(),
        })
    }

    fn query_bytes(&self, key: &str, payload: Option<Vec<u8>>) -> Result<Vec<u8>, ImitateError> {
        let started = Instant::now();
        loop {
            let mut get = self.session.get(key).timeout(self.timeout);
            if let Some(p) = &payload {
                get = get.payload(p.clone());
            }
            let replies = get.wait().map_err(zenoh_err)?;
            if let Ok(reply) = replies.recv() {
                return match reply.result() {
                    Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                    Err(err) => {
                        let bytes = err.payload().to_bytes();
                        let error = BusError::from_json(&bytes).unwrap_or_else(|_| BusError {
                            kind: "unknown".into(),
                            message: String::from_utf8_lossy(&bytes).into_owned(),
                        });
                        Err(ImitateError::Refused {
                            key: key.to_owned(),
                            error,
                        })
                    }
                };
            }
            if started.elapsed() > self.timeout {
                return Err(ImitateError::NoRobot {
                    key: key.to_owned(),
                    timeout: self.timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Which demonstration image the policy is shown at each step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalMode {
    /// Imitation: step `t` aims at the demonstration's next image `I'_t+1` (the paper's method).
    #[default]
    EachStep,
    /// No imitation: every step aims at the demonstration's last image, for the same number of
    /// steps (the paper's "without imitation" comparison). Distances are still measured against
    /// each step's demonstration image.
    FinalOnly,
}

/// How the loop runs and measures.
#[derive(Debug, Clone, PartialEq)]
pub struct ImitateConfig {
    /// Segmentation of robot and demonstration images (default: the robot's presets from `info`).
    pub segment: Option<SegmentConfig>,
    /// Points sampled from each rope mask for the TPS-RPM distance.
    pub points: usize,
    pub tps_rpm: TpsRpmConfig,
    /// Steps to run (default: one per demonstration image after the first).
    pub steps: Option<usize>,
    pub goal: GoalMode,
    /// Ask the robot for its true rope state at the end (simulator only; for knot detection).
    pub final_true_state: bool,
}

impl Default for ImitateConfig {
    fn default() -> Self {
        Self {
            segment: None,
            points: DEFAULT_POINT_COUNT,
            tps_rpm: TpsRpmConfig::default(),
            steps: None,
            goal: GoalMode::EachStep,
            final_true_state: false,
        }
    }
}

/// One imitation run.
#[derive(Debug, Clone, PartialEq)]
pub struct ImitationRun {
    /// The actions executed (after snapping), one per step.
    pub actions: Vec<Action>,
    /// Whether step `t`'s pick missed the rope and was moved onto it.
    pub snapped: Vec<bool>,
    /// `rgb8` images the robot saw: `images[0]` after the start reset, `images[t + 1]` after step `t`.
    pub images: Vec<Vec<u8>>,
    /// TPS-RPM rope distance, pixels, between `images[t + 1]` and demonstration image `t + 1`.
    pub distances_px: Vec<f64>,
    /// The true rope state at the end, when [`ImitateConfig::final_true_state`] asked for it.
    pub final_state: Option<ropeline_sim::RopeState>,
}

/// The TPS-RPM rope distance (pixels) between the ropes of two `rgb8` images.
pub fn image_rope_distance(
    a: (ImageSize, &[u8]),
    b: (ImageSize, &[u8]),
    segment_config: &SegmentConfig,
    points: usize,
    tps: &TpsRpmConfig,
) -> Result<f64, ImitateError> {
    let pts = |(size, rgb): (ImageSize, &[u8])| -> Result<_, ImitateError> {
        let mask = segment(rgb, size, segment_config).map_err(|e| ImitateError::Vision(e.to_string()))?;
        Ok(points_from_flat(&sample_points(&mask, points)))
    };
    rope_distance(&pts(a)?, &pts(b)?, tps).map_err(|e| ImitateError::Vision(e.to_string()))
}

/// Runs the imitation loop on `robot`: reset (to `start_state` when given), then for each step `t`
/// act toward `demo_images[t + 1]` from the current image, snap the pick onto the rope, execute,
/// observe, measure.
pub fn imitate(
    robot: &mut RobotClient,
    demo_images: &[(ImageSize, Vec<u8>)],
    start_state: Option<&serde_json::Value>,
    policy: &dyn Policy,
    cfg: &ImitateConfig,
) -> Result<ImitationRun, ImitateError> {
    if demo_images.len() < 2 {
        return Err(ImitateError::ShortDemo(demo_images.len()));
    }
    let camera = robot.info()?.calibration.image;
    for (index, (size, _)) in demo_images.iter().enumerate() {
        if *size != camera {
            return Err(ImitateError::ImageSize {
                index,
                got: *size,
                want: camera,
            });
        }
    }
    let segment_config = match cfg.segment {
        Some(s) => s,
        None => robot.segment_config()?,
    };
    let steps = cfg.steps.unwrap_or(demo_images.len() - 1).min(demo_images.len() - 1);
    let policy_err = |step, source| ImitateError::Policy {
        policy: policy.name().to_owned(),
        step,
        source,
    };
    let (_, mut current) = robot.reset(start_state, "imitation_start")?;
    let mut run = ImitationRun {
        actions: Vec::with_capacity(steps),
        snapped: Vec::with_capacity(steps),
        images: vec![current.data.clone()],
        distances_px: Vec::with_capacity(steps),
        final_state: None,
    };
    for t in 0..steps {
        let (goal_size, goal_rgb) = &demo_images[t + 1];
        let (shown_size, shown_rgb) = match cfg.goal {
            GoalMode::EachStep => &demo_images[t + 1],
            GoalMode::FinalOnly => &demo_images[demo_images.len() - 1],
        };
        let obs = Observation::new(current.size, &current.data).map_err(|e| policy_err(t, e))?;
        let goal = Observation::new(*shown_size, shown_rgb).map_err(|e| policy_err(t, e))?;
        let proposed = policy.act(&obs, &goal).map_err(|e| policy_err(t, e))?;
        let mask =
            segment(&current.data, current.size, &segment_config).map_err(|e| ImitateError::Vision(e.to_string()))?;
        let snapped = snap_pick(&proposed, &mask);
        let action = snapped.action();
        // The bus has no imitation source; these actions follow a demonstration.
        let (_, after) = robot.execute(&action, Source::Demo)?;
        let d = image_rope_distance(
            (after.size, &after.data),
            (*goal_size, goal_rgb),
            &segment_config,
            cfg.points,
            &cfg.tps_rpm,
        )?;
        run.actions.push(action);
        run.snapped.push(matches!(snapped, Snapped::Moved { .. }));
        run.distances_px.push(d);
        run.images.push(after.data.clone());
        current = after;
    }
    if cfg.final_true_state {
        run.final_state = Some(robot.true_state()?);
    }
    Ok(run)
}

/// A test stub: returns the demonstrator's recorded actions in order, ignoring the images. With
/// the robot started from the demonstration's first state it should reproduce the demonstration.
#[derive(Debug)]
pub struct ReplayPolicy {
    actions: Vec<Action>,
    next: std::sync::atomic::AtomicUsize,
}

impl ReplayPolicy {
    pub fn new(actions: Vec<Action>) -> Self {
        Self {
            actions,
            next: std::sync::atomic::AtomicUsize::new(0),
        }
    }
}

impl Policy for ReplayPolicy {
    fn name(&self) -> &str {
        "replay"
    }

    fn act(&self, _current: &Observation<'_>, _goal: &Observation<'_>) -> Result<Action, PolicyError> {
        let i = self.next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.actions
            .get(i)
            .copied()
            .ok_or_else(|| PolicyError::NoAction(format!("replay has only {} actions", self.actions.len())))
    }
}
