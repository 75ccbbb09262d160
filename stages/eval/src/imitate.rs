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

use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use ropeline_schemas::bus::{
    ActionRequest, ActionResult, BusError, CameraImage, CaptureResult, FrameHeader, JsonMessage, PixelEncoding,
    ResetRequest, ResetResult, RobotInfo, RobotKeys, zenoh_config_json5,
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
}

fn zenoh_err(e: impl std::fmt::Display) -> ImitateError {
    ImitateError::Zenoh(e.to_string())
}

/// A received RGB frame.
struct Frame {
    id: u64,
    image: CameraImage,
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
                if let Ok(image) = CameraImage::from_cdr(&sample.payload().to_bytes()) {
                    let _ = tx.send(Frame {
                        id: header.frame_id,
                        image,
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
        })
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
        let image = self.frame(result.frame_after)?;
        Ok((result, image))
    }

    /// Runs one action and returns the reply and the RGB image after the rope settled.
    pub fn execute(&mut self, action: &Action, source: Source) -> Result<(ActionResult, CameraImage), ImitateError> {
        self.info()?;
        let request = ActionRequest::from_action(self.next_action_id, action, source);
        self.next_action_id += 1;
        let result: ActionResult = self.query(&self.keys.execute(), Some(request.to_json()))?;
        if !result.ok {
            return Err(ImitateError::ActionFailed {
                action_id: result.action_id,
                message: result.error.unwrap_or_default(),
            });
        }
        let image = self.frame(result.frame_after)?;
        Ok((result, image))
    }

    /// Asks the robot to publish a frame now and returns it.
    pub fn capture(&mut self) -> Result<CameraImage, ImitateError> {
        let c: CaptureResult = self.query(&self.keys.capture(), None)?;
        self.wait_frame(c.frame_id)
    }

    pub fn close(self) -> Result<(), ImitateError> {
        self.session.close().wait().map_err(zenoh_err)
    }

    /// The frame `id`, or, if it was missed, a freshly captured one (the world has not moved).
    fn frame(&mut self, id: u64) -> Result<CameraImage, ImitateError> {
        match self.wait_frame(id) {
            Ok(image) => Ok(image),
            Err(ImitateError::NoFrame { .. }) => self.capture(),
            Err(e) => Err(e),
        }
    }

    fn wait_frame(&mut self, id: u64) -> Result<CameraImage, ImitateError> {
        let deadline = Instant::now() + self.timeout.min(Duration::from_secs(10));
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.frames.recv_timeout(left) {
                Ok(f) if f.id == id && f.image.encoding == PixelEncoding::Rgb8 => return Ok(f.image),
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
        let started = Instant::now();
        loop {
            let mut get = self.session.get(key).timeout(self.timeout);
            if let Some(p) = &payload {
                get = get.payload(p.clone());
            }
            let replies = get.wait().map_err(zenoh_err)?;
            if let Ok(reply) = replies.recv() {
                return match reply.result() {
                    Ok(sample) => T::from_json(&sample.payload().to_bytes()).map_err(|e| ImitateError::BadReply {
                        key: key.to_owned(),
                        message: e.to_string(),
                    }),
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
}

impl Default for ImitateConfig {
    fn default() -> Self {
        Self {
            segment: None,
            points: DEFAULT_POINT_COUNT,
            tps_rpm: TpsRpmConfig::default(),
            steps: None,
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
    };
    for t in 0..steps {
        let (goal_size, goal_rgb) = &demo_images[t + 1];
        let obs = Observation::new(current.size, &current.data).map_err(|e| policy_err(t, e))?;
        let goal = Observation::new(*goal_size, goal_rgb).map_err(|e| policy_err(t, e))?;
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
