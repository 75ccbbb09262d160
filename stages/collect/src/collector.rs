//! The collection loop: observe, decide, execute, record; reset on schedule; survive the robot
//! going silent or restarting.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, CameraImageRef, CollectorEvent, EventKind, JsonMessage, KeySpace, LogMetadata,
    McapTopic, ResetRequest, RobotEvent, RobotInfo, RobotKeys, RobotState,
};
use ropeline_schemas::link::{LinkConfig, TlsFiles};
use ropeline_vision::{SegmentConfig, reset_threshold_pixels, segment};

use crate::client::{BusSample, ClientError, Pending, RobotClient, open_session, segment_config_for};
use crate::policy::{Controller, Decision, FrameView};
use crate::recorder::{RecordError, Recorder, RecorderConfig};

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Robot(#[from] ClientError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("robot {robot} did not answer for {waited:?}; start it (ropeline sim serve) or raise --robot-wait-s")]
    RobotGone { robot: String, waited: Duration },
    #[error("invalid collector configuration: {0}")]
    Config(String),
}

/// Everything the collector is configured with.
#[derive(Debug, Clone)]
pub struct CollectConfig {
    /// Zenoh endpoints of the robot, e.g. `tcp/127.0.0.1:7447` (`tls/HOST:PORT` with `tls`).
    pub connect: Vec<String>,
    /// This client's certificates, for a robot behind TLS.
    pub tls: Option<TlsFiles>,
    pub robot: String,
    /// Actions to complete (refused and dropped actions do not count).
    pub actions: u64,
    /// Seed of the policy (the robot has its own).
    pub seed: u64,
    /// Reset after this many actions (the paper: 50).
    pub reset_every: u64,
    /// Reset when fewer rope pixels are seen; `None`: the paper's 1000 px at 640×480, scaled.
    pub min_rope_pixels: Option<usize>,
    /// Segmentation; `None`: from the rope and table the robot reports.
    pub segment: Option<SegmentConfig>,
    pub recorder: RecorderConfig,
    /// How long one execute or reset may take before the robot counts as silent (wall time).
    pub reply_timeout: Duration,
    /// How long to wait for a silent robot to come back before giving up.
    pub robot_wait: Duration,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Collection round written into every log's metadata: 0 random collection, k active round k.
    pub round: u32,
    /// The robot's key space: ropeline's, or a ROS 2 robot's (rmw_zenoh or zenoh-bridge-ros2dds).
    /// The logs are the same whichever it is.
    pub key_space: KeySpace,
}

impl CollectConfig {
    pub fn new(connect: Vec<String>, robot: impl Into<String>, recorder: RecorderConfig) -> Self {
        Self {
            connect,
            tls: None,
            robot: robot.into(),
            actions: 100,
            seed: 0,
            reset_every: 50,
            min_rope_pixels: None,
            segment: None,
            recorder,
            reply_timeout: Duration::from_secs(60),
            robot_wait: Duration::from_secs(300),
            progress: false,
            round: 0,
            key_space: KeySpace::Ropeline,
        }
    }

    /// The collector's links to the robot: connecting only, with its certificates if any.
    /// The robot's keys in the configured key space.
    pub fn keys(&self) -> Result<RobotKeys, CollectError> {
        RobotKeys::in_space(&self.robot, self.key_space).map_err(|e| CollectError::Config(e.to_string()))
    }

    pub fn link(&self) -> LinkConfig {
        LinkConfig {
            tls: self.tls.clone(),
            ..LinkConfig::plain(&[], &self.connect)
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CollectSummary {
    pub actions: u64,
    pub resets: u64,
    /// Actions the robot ran but reported as failed (physics unstable).
    pub failed_actions: u64,
    /// Actions refused by the robot or lost to a robot restart (re-planned, not counted).
    pub dropped_actions: u64,
    /// Robot time the log covers, ns.
    pub robot_time_ns: u64,
    pub files: Vec<PathBuf>,
    /// Whether the run ended early on SIGINT/SIGTERM.
    pub stopped: bool,
}

/// Maps robot time to log time: monotonic across robot restarts (whose clocks start again at 0).
#[derive(Debug, Clone, Copy, Default)]
struct LogClock {
    offset: i64,
    first: Option<u64>,
    last: u64,
}

impl LogClock {
    fn stamp(&mut self, robot_ns: i64) -> u64 {
        let t = robot_ns.saturating_add(self.offset).max(0) as u64;
        self.last = self.last.max(t);
        self.first.get_or_insert(self.last);
        self.last
    }

    /// Log time covered so far, ns.
    fn span(&self) -> u64 {
        self.first.map_or(0, |f| self.last - f)
    }

    fn robot_restarted(&mut self, robot_now_ns: i64) {
        self.offset = (self.last as i64 + 1).saturating_sub(robot_now_ns);
    }
}

/// What the loop has seen on the bus.
#[derive(Debug, Default)]
struct Seen {
    rgb: Option<(u64, Vec<u8>)>,
    depth_id: Option<u64>,
    finished_action: Option<u64>,
    finished_reset: Option<u64>,
}

enum Executed {
    Done(ActionResult),
    Dropped,
}

/// The run's log: what is recorded, stamped on the log clock, and what was seen on the way. Kept
/// apart from the robot client so samples can be handed to it while the client waits.
#[derive(Default)]
struct Log {
    recorder: Option<Recorder>,
    recording: bool,
    clock: LogClock,
    seen: Seen,
}

struct Collector<'a> {
    config: CollectConfig,
    client: RobotClient,
    robot: Option<RobotInfo>,
    log: Log,
    summary: CollectSummary,
    stop: &'a AtomicBool,
}

/// Runs the collector until `config.actions` actions are done or `stop` is set (then it finishes
/// the current action and closes the file properly).
pub fn collect(
    config: CollectConfig,
    controller: &mut dyn Controller,
    stop: &AtomicBool,
) -> Result<CollectSummary, CollectError> {
    let client = RobotClient::open_streaming_keys(&config.link(), config.keys()?)?;
    let mut c = Collector {
        config,
        client,
        robot: None,
        log: Log::default(),
        summary: CollectSummary::default(),
        stop,
    };
    let result = c.run(controller);
    let files = match c.log.recorder.take() {
        Some(r) => r.finish()?,
        None => Vec::new(),
    };
    c.summary.files = files;
    c.summary.robot_time_ns = c.log.clock.span();
    let _ = c.client.close();
    result.map(|()| c.summary)
}

/// Subscribe a [`crate::ZenohPolicy`] on the collector's own session is not possible before it
/// opens, so [`collect_with`] hands the policy constructor the session.
pub fn collect_with<P: Controller>(
    config: CollectConfig,
    make_policy: impl FnOnce(&zenoh::Session, &RobotKeys) -> Result<P, CollectError>,
    stop: &AtomicBool,
) -> Result<CollectSummary, CollectError> {
    // A separate session for the policy keeps the robot client's incoming queue for robot data only.
    let keys = config.keys()?;
    let session = open_session(&config.link())?;
    let mut policy = make_policy(&session, &keys)?;
    let out = collect(config, &mut policy, stop);
    drop(policy);
    let _ = zenoh::Wait::wait(session.close());
    out
}

impl Collector<'_> {
    fn run(&mut self, controller: &mut dyn Controller) -> Result<(), CollectError> {
        let Some(info) = self.wait_for_robot()? else {
            self.summary.stopped = true;
            return Ok(());
        };
        self.start_recording(&info)?;
        let segment_config = self.segment_config(&info);
        let image = info.calibration.image;
        let threshold = self
            .config
            .min_rope_pixels
            .unwrap_or_else(|| reset_threshold_pixels(image));
        let progress = self.progress_bar();
        let started = Instant::now();
        let mut frame = self.capture()?;
        let mut since_reset = 0u64;
        let mut next_action_id = 0u64;
        let mut next_reset_id = 0u64;
        while self.summary.actions < self.config.actions {
            if self.stop.load(Ordering::Relaxed) {
                self.summary.stopped = true;
                break;
            }
            let mask =
                segment(frame.rgb(), frame.size, &segment_config).map_err(|e| CollectError::Config(e.to_string()))?;
            let few_pixels = mask.count() < threshold;
            if since_reset > 0 && (since_reset >= self.config.reset_every || few_pixels) {
                let reason = if few_pixels {
                    "few_rope_pixels"
                } else {
                    "every_n_actions"
                };
                frame = self.reset(ResetRequest {
                    reset_id: next_reset_id,
                    reason: reason.into(),
                    rope_state: None,
                })?;
                next_reset_id += 1;
                since_reset = 0;
                continue;
            }
            let view = FrameView {
                frame_id: frame.id,
                size: frame.size,
                rgb: frame.rgb(),
                mask: &mask,
                since_reset,
            };
            let (action, source) = match controller.decide(&view) {
                Decision::Act { action, source } => (action, source),
                Decision::Wait => {
                    self.drain_for(Duration::from_millis(1))?;
                    continue;
                }
                Decision::Stop => break,
            };
            let request = ActionRequest::from_action(next_action_id, &action, source);
            next_action_id += 1;
            let t = self.log.clock.last;
            self.log
                .record(McapTopic::ActionRequest, None, t, t, &request.to_json())?;
            match self.execute(&request)? {
                Some(Executed::Done(result)) => {
                    self.summary.actions += 1;
                    self.summary.failed_actions += u64::from(!result.ok);
                    since_reset += 1;
                    let id = result.action_id;
                    frame = self.frame_after(result.frame_after, move |s| s.finished_action == Some(id))?;
                }
                Some(Executed::Dropped) => {
                    self.summary.dropped_actions += 1;
                    frame = self.capture()?;
                }
                None => {
                    self.summary.stopped = true;
                    break;
                }
            }
            self.log.rotate_if_due()?;
            self.update_progress(&progress, started);
        }
        progress.finish_and_clear();
        Ok(())
    }

    fn segment_config(&self, info: &RobotInfo) -> SegmentConfig {
        self.config.segment.unwrap_or_else(|| segment_config_for(info))
    }

    fn start_recording(&mut self, info: &RobotInfo) -> Result<(), CollectError> {
        let metadata = LogMetadata {
            robot: info.robot.clone(),
            rope: info.rope.clone(),
            table: info.table.clone(),
            robot_seed: info.seed,
            collector_seed: self.config.seed,
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            bus_version: info.bus_version,
            calibration: info.calibration.clone(),
            round: self.config.round,
        };
        self.log.recorder = Some(Recorder::create(self.config.recorder.clone(), metadata)?);
        self.log.clock.stamp(info.robot_time_ns);
        self.log.recording = true;
        Ok(())
    }

    /// Polls `info` until the robot answers; `None` if stopped while waiting.
    fn wait_for_robot(&mut self) -> Result<Option<RobotInfo>, CollectError> {
        let started = Instant::now();
        let mut warned = false;
        let mut last_open = Instant::now();
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            match self.query(|c| c.send_info(Duration::from_secs(2)))? {
                Ok(info) => {
                    self.note_robot(&info)?;
                    return Ok(Some(info));
                }
                Err(e) if started.elapsed() < self.config.robot_wait => {
                    if !warned {
                        tracing::warn!("waiting for robot {}: {e}", self.config.robot);
                        warned = true;
                    }
                    self.drain_for(Duration::from_millis(250))?;
                    // Zenoh does not retry a connection that failed before it was ever up, so a
                    // robot that starts after the collector needs a fresh session.
                    if last_open.elapsed() > Duration::from_secs(2) {
                        self.reopen_client()?;
                        last_open = Instant::now();
                    }
                }
                Err(_) => {
                    return Err(CollectError::RobotGone {
                        robot: self.config.robot.clone(),
                        waited: started.elapsed(),
                    });
                }
            }
        }
    }

    /// Replaces the Zenoh session; samples still queued on the old one are recorded first.
    fn reopen_client(&mut self) -> Result<(), CollectError> {
        self.drain_for(Duration::from_millis(1))?;
        let fresh = RobotClient::open_streaming_keys(&self.config.link(), self.config.keys()?)?;
        let old = std::mem::replace(&mut self.client, fresh);
        let _ = old.close();
        Ok(())
    }

    /// Remembers the robot's session; a changed session means the robot restarted.
    fn note_robot(&mut self, info: &RobotInfo) -> Result<(), CollectError> {
        let restarted = self.robot.as_ref().is_some_and(|old| old.session != info.session);
        if restarted {
            self.log.clock.robot_restarted(info.robot_time_ns);
            self.collector_event(
                "robot_restarted",
                format!("robot {} restarted (new session)", info.robot),
            )?;
        }
        self.robot = Some(info.clone());
        Ok(())
    }

    fn capture(&mut self) -> Result<Frame, CollectError> {
        let timeout = self.config.reply_timeout;
        let result = self.query(|c| c.send_capture(timeout))??;
        self.frame_after(result.frame_id, |_| true)
    }

    /// Waits for frame `id` (RGB and depth) and the matching finished event, and returns its RGB
    /// image; captures a fresh frame if it never arrives.
    fn frame_after(&mut self, id: u64, finished: impl Fn(&Seen) -> bool) -> Result<Frame, CollectError> {
        let arrived = self.wait_until(Duration::from_secs(10), |s| {
            s.rgb.as_ref().is_some_and(|(f, _)| *f == id) && s.depth_id == Some(id) && finished(s)
        })?;
        let rgb = self
            .log
            .seen
            .rgb
            .take_if(|(f, _)| *f == id)
            .and_then(|(_, cdr)| Frame::decoded(id, cdr));
        match (arrived, rgb) {
            (true, Some(frame)) => Ok(frame),
            _ => {
                self.collector_event(
                    "frame_missing",
                    format!("frame {id} did not arrive whole; capturing a new one"),
                )?;
                self.capture()
            }
        }
    }

    fn execute(&mut self, request: &ActionRequest) -> Result<Option<Executed>, CollectError> {
        let timeout = self.config.reply_timeout;
        loop {
            match self.query(|c| c.send_execute(request, timeout))? {
                Ok(result) => {
                    let t = self.log.clock.stamp(result.settled_at_ns);
                    self.log
                        .record(McapTopic::ActionResult, None, t, t, &result.to_json())?;
                    return Ok(Some(Executed::Done(result)));
                }
                Err(ClientError::Refused { error, .. }) => {
                    let message = format!("robot refused action {}: {}", request.action_id, error.message);
                    self.action_event("action_dropped", Some(request.action_id), message)?;
                    return Ok(Some(Executed::Dropped));
                }
                Err(e @ ClientError::BadReply { .. }) => return Err(e.into()),
                Err(e) => {
                    self.collector_event("robot_silent", e.to_string())?;
                    let session = self.robot.as_ref().map(|r| r.session);
                    let Some(info) = self.wait_for_robot()? else {
                        return Ok(None);
                    };
                    self.collector_event("robot_back", format!("robot {} answers again", info.robot))?;
                    if Some(info.session) != session {
                        let message = format!("action {} lost to a robot restart; re-planning", request.action_id);
                        self.action_event("action_dropped", Some(request.action_id), message)?;
                        return Ok(Some(Executed::Dropped));
                    }
                    self.action_event(
                        "action_retried",
                        Some(request.action_id),
                        format!("retrying action {}", request.action_id),
                    )?;
                }
            }
        }
    }

    fn reset(&mut self, request: ResetRequest) -> Result<Frame, CollectError> {
        let timeout = self.config.reply_timeout;
        let t = self.log.clock.last;
        self.log
            .record(McapTopic::ResetRequest, None, t, t, &request.to_json())?;
        loop {
            match self.query(|c| c.send_reset(&request, timeout))? {
                Ok(result) => {
                    let t = self.log.clock.stamp(result.settled_at_ns);
                    self.log.record(McapTopic::ResetResult, None, t, t, &result.to_json())?;
                    self.summary.resets += 1;
                    let id = request.reset_id;
                    return self.frame_after(result.frame_after, move |s| s.finished_reset == Some(id));
                }
                Err(e @ (ClientError::BadReply { .. } | ClientError::Refused { .. })) => return Err(e.into()),
                Err(e) => {
                    self.collector_event("robot_silent", e.to_string())?;
                    if self.wait_for_robot()?.is_none() {
                        return self.capture();
                    }
                }
            }
        }
    }

    /// One query, sent by `send`; samples arriving meanwhile are recorded. The outer error is a
    /// failure to record (fatal), the inner one how the query failed (the robot may be silent).
    fn query<T: JsonMessage>(
        &mut self,
        send: impl FnOnce(&mut RobotClient) -> Result<Pending<T>, ClientError>,
    ) -> Result<Result<T, ClientError>, RecordError> {
        let pending = match send(&mut self.client) {
            Ok(p) => p,
            Err(e) => return Ok(Err(e)),
        };
        self.client.await_reply(pending, |s| self.log.on_sample(s))
    }

    fn drain_for(&mut self, d: Duration) -> Result<(), CollectError> {
        self.client
            .handle_samples_until(Instant::now() + d, |s| self.log.on_sample(s).map(|()| false))?;
        Ok(())
    }

    /// Handles samples until `cond` holds or `timeout` passes; whether it holds.
    fn wait_until(&mut self, timeout: Duration, cond: impl Fn(&Seen) -> bool) -> Result<bool, CollectError> {
        if cond(&self.log.seen) {
            return Ok(true);
        }
        let log = &mut self.log;
        let held = self.client.handle_samples_until(Instant::now() + timeout, |s| {
            log.on_sample(s)?;
            Ok::<bool, RecordError>(cond(&log.seen))
        })?;
        Ok(held)
    }

    fn collector_event(&mut self, kind: &str, message: String) -> Result<(), RecordError> {
        self.log.event(kind, None, message)
    }

    fn action_event(&mut self, kind: &str, action_id: Option<u64>, message: String) -> Result<(), RecordError> {
        self.log.event(kind, action_id, message)
    }

    fn progress_bar(&self) -> ProgressBar {
        if !self.config.progress {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(self.config.actions);
        if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} actions {msg} [{elapsed}]") {
            bar.set_style(style);
        }
        bar
    }

    fn update_progress(&self, bar: &ProgressBar, started: Instant) {
        bar.set_position(self.summary.actions);
        let hours = self.log.clock.span() as f64 / 3.6e12;
        let rate = self.summary.actions as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_message(format!(
            "| {} resets | {hours:.2} robot h | {rate:.1} actions/s",
            self.summary.resets
        ));
    }
}

impl Log {
    fn on_sample(&mut self, s: BusSample) -> Result<(), RecordError> {
        if !self.recording {
            return Ok(());
        }
        let (stamp, sequence) = match (s.topic, s.frame) {
            (McapTopic::Rgb | McapTopic::Depth, Some(h)) => (h.stamp_ns, Some(h.frame_id as u32)),
            (McapTopic::State, _) => (RobotState::from_json(&s.payload).map(|m| m.stamp_ns).unwrap_or(0), None),
            (McapTopic::Events, _) => {
                let stamp = match RobotEvent::from_json(&s.payload) {
                    Ok(ev) => {
                        self.note_event(&ev.event);
                        ev.stamp_ns
                    }
                    Err(_) => 0,
                };
                (stamp, None)
            }
            _ => (0, None),
        };
        let log_time = self.clock.stamp(stamp);
        self.record(s.topic, sequence, log_time, stamp.max(0) as u64, &s.payload)?;
        match (s.topic, s.frame) {
            (McapTopic::Rgb, Some(h)) => self.seen.rgb = Some((h.frame_id, s.payload)),
            (McapTopic::Depth, Some(h)) => self.seen.depth_id = Some(h.frame_id),
            _ => {}
        }
        Ok(())
    }

    fn note_event(&mut self, event: &EventKind) {
        match event {
            EventKind::ActionFinished { action_id, .. } => self.seen.finished_action = Some(*action_id),
            EventKind::ResetFinished { reset_id } => self.seen.finished_reset = Some(*reset_id),
            EventKind::PhysicsUnstable { reason, recovered } => {
                tracing::warn!(recovered, "robot reports unstable physics: {reason}")
            }
            _ => {}
        }
    }

    fn record(
        &mut self,
        topic: McapTopic,
        sequence: Option<u32>,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        match self.recorder.as_mut() {
            Some(r) => r.write(topic, sequence, log_time, publish_time, data),
            None => Ok(()),
        }
    }

    /// Records a collector event (and logs it as a warning).
    fn event(&mut self, kind: &str, action_id: Option<u64>, message: String) -> Result<(), RecordError> {
        tracing::warn!(kind, "{message}");
        let t = self.clock.last;
        let ev = CollectorEvent {
            stamp_ns: t as i64,
            kind: kind.to_owned(),
            action_id,
            message,
        };
        self.record(McapTopic::CollectorEvents, None, t, t, &ev.to_json())
    }

    fn rotate_if_due(&mut self) -> Result<(), RecordError> {
        if let Some(r) = self.recorder.as_mut() {
            r.rotate_if_due(self.clock.last)?;
        }
        Ok(())
    }
}

/// A camera frame the policy sees, as it arrived: its CDR encoding, checked to decode, and where
/// its pixels lie in it, so they are read in place rather than copied out.
struct Frame {
    id: u64,
    size: ImageSize,
    cdr: Vec<u8>,
    pixels: std::ops::Range<usize>,
}

impl Frame {
    /// `cdr` as a frame, if it decodes as an image (segmentation checks that it is `rgb8`).
    fn decoded(id: u64, cdr: Vec<u8>) -> Option<Self> {
        let image = CameraImageRef::from_cdr(&cdr).ok()?;
        let start = image.data.as_ptr() as usize - cdr.as_ptr() as usize;
        let pixels = start..start + image.data.len();
        let size = image.size;
        Some(Self { id, size, cdr, pixels })
    }

    fn rgb(&self) -> &[u8] {
        &self.cdr[self.pixels.clone()]
    }
}
