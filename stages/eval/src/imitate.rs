//! The imitation loop (Section IV-D): the robot starts where the demonstration started and, for each
//! step `t`, the policy gets the current camera image `I_t` and the demonstration's next image
//! `I'_t+1`, its pick is snapped onto the rope ([`snap_pick`]), the action runs on the robot node
//! over Zenoh, and the robot's next image `I_t+1` is compared with `I'_t+1` by the TPS-RPM rope
//! distance (the paper's metric).
//!
//! The robot is driven through [`ropeline_collect::RobotClient`], the workspace's one client of
//! the robot bus: it resets, executes and captures over Zenoh and returns the frames the robot
//! published just after each reset or action (`frame_after`), as the collector records them.
//!
//! Starting "from the demonstration's first state" needs the simulator: the reset request then
//! carries the true [`ropeline_sim::RopeState`] as JSON, and a real robot refuses it (a person
//! arranges the rope there and the client resets without a state).

use ropeline_collect::{ClientError, RobotClient};
use ropeline_schemas::bus::CameraImage;
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_schemas::tables::Source;
use ropeline_schemas::{Action, ImageSize};
use ropeline_vision::tps_rpm::{TpsRpmConfig, points_from_flat, rope_distance};
use ropeline_vision::{DEFAULT_POINT_COUNT, SegmentConfig, sample_points, segment};

use ropeline_sim::RopeState;
use ropeline_vision::RopeMask;

use crate::demonstrator::Demonstration;
use crate::snap::{Snapped, snap_pick};

#[derive(Debug, thiserror::Error)]
pub enum ImitateError {
    #[error(transparent)]
    Robot(#[from] ClientError),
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
    #[error("the run's start state: {0}")]
    StartState(String),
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
    /// Ask the robot for its true rope state after the start and after every step (simulator only;
    /// for the true-state distance, knot detection and the ceilings that plan on it).
    pub true_states: bool,
}

impl Default for ImitateConfig {
    fn default() -> Self {
        Self {
            segment: None,
            points: DEFAULT_POINT_COUNT,
            tps_rpm: TpsRpmConfig::default(),
            steps: None,
            goal: GoalMode::EachStep,
            true_states: false,
        }
    }
}

/// One imitation run.
#[derive(Debug, Clone, PartialEq)]
pub struct ImitationRun {
    /// The actions executed (after snapping), one per step (fewer when a ceiling stopped early
    /// and held the rope still for the remaining steps).
    pub actions: Vec<Action>,
    /// Whether step `t`'s pick missed the rope and was moved onto it.
    pub snapped: Vec<bool>,
    /// `rgb8` images the robot saw: `images[0]` after the start reset, `images[t + 1]` after step `t`.
    pub images: Vec<Vec<u8>>,
    /// TPS-RPM rope distance, pixels, between `images[t + 1]` and demonstration image `t + 1`.
    pub distances_px: Vec<f64>,
    /// True rope states, `states[0]` after the start reset, `states[t + 1]` after step `t`, when
    /// [`ImitateConfig::true_states`] asked for them (empty otherwise).
    pub states: Vec<RopeState>,
}

impl ImitationRun {
    /// The true rope state at the end, when the true states were asked for.
    pub fn final_state(&self) -> Option<&RopeState> {
        self.states.last()
    }
}

/// What a ceiling sees at one step: more than a method, since it is allowed the true state.
pub struct StepView<'a> {
    /// 0-based step.
    pub step: usize,
    /// The robot's current camera image.
    pub current: Observation<'a>,
    /// The rope's mask in it (the segmentation the loop snaps picks with).
    pub mask: &'a RopeMask,
    /// The simulator's true rope state now, when the run asked for true states.
    pub state: Option<&'a RopeState>,
}

/// A ceiling: what a perfect model would do under the same rules (same starts, same steps, same
/// snapping and scoring), given what only the evaluation knows: the demonstration's own actions
/// or the true state. `Ok(None)` ends the run early (the oracle, once the knot is tied).
pub trait Ceiling {
    fn name(&self) -> &str;
    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError>;

    /// Steps the ceiling may take on `demo`: the demonstration's, unless it plans its own way to
    /// the goal (steps past the demonstration's last image aim at that last image).
    fn steps(&self, demo: &Demonstration) -> usize {
        demo.images.len().saturating_sub(1)
    }
}

/// Who chooses each step's action.
#[derive(Clone, Copy)]
pub enum Actor<'a> {
    /// A method: it sees the current image and a demonstration image, nothing else.
    Policy(&'a dyn Policy),
    /// A ceiling, for one demonstration.
    Ceiling(&'a dyn Ceiling, &'a Demonstration),
}

impl Actor<'_> {
    fn name(&self) -> &str {
        match self {
            Self::Policy(p) => p.name(),
            Self::Ceiling(c, _) => c.name(),
        }
    }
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
/// let `actor` choose an action toward `demo_images[t + 1]` from the current image, snap the pick
/// onto the rope, execute, observe, measure.
pub fn imitate(
    robot: &mut RobotClient,
    demo_images: &[(ImageSize, Vec<u8>)],
    start_state: Option<&serde_json::Value>,
    actor: Actor<'_>,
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
        policy: actor.name().to_owned(),
        step,
        source,
    };
    let (_, mut current) = robot.reset(start_state, "imitation_start")?;
    let mut run = ImitationRun {
        actions: Vec::with_capacity(steps),
        snapped: Vec::with_capacity(steps),
        images: vec![current.data.clone()],
        distances_px: Vec::with_capacity(steps),
        states: Vec::new(),
    };
    if cfg.true_states {
        run.states.push(robot.true_state::<RopeState>()?);
    }
    for t in 0..steps {
        let (goal_size, goal_rgb) = &demo_images[t + 1];
        let (shown_size, shown_rgb) = match cfg.goal {
            GoalMode::EachStep => &demo_images[t + 1],
            GoalMode::FinalOnly => &demo_images[demo_images.len() - 1],
        };
        let obs = Observation::new(current.size, &current.data).map_err(|e| policy_err(t, e))?;
        let mask =
            segment(&current.data, current.size, &segment_config).map_err(|e| ImitateError::Vision(e.to_string()))?;
        let proposed = match actor {
            Actor::Policy(policy) => {
                let goal = Observation::new(*shown_size, shown_rgb).map_err(|e| policy_err(t, e))?;
                policy.act(&obs, &goal).map_err(|e| policy_err(t, e))?
            }
            Actor::Ceiling(ceiling, demo) => {
                let view = StepView {
                    step: t,
                    current: obs,
                    mask: &mask,
                    state: run.states.last(),
                };
                match ceiling.act(demo, &view).map_err(|e| policy_err(t, e))? {
                    Some(action) => action,
                    None => {
                        hold_still(&mut run, &current, &demo_images[t + 1..steps + 1], &segment_config, cfg)?;
                        break;
                    }
                }
            }
        };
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
        if cfg.true_states {
            run.states.push(robot.true_state::<RopeState>()?);
        }
        current = after;
    }
    Ok(run)
}

/// A ceiling that is done (the knot tied, nothing left to gain) leaves the rope where it is: the
/// remaining steps are measured from the current image without an action, so every run has the
/// same number of distances.
fn hold_still(
    run: &mut ImitationRun,
    current: &CameraImage,
    goals: &[(ImageSize, Vec<u8>)],
    segment_config: &SegmentConfig,
    cfg: &ImitateConfig,
) -> Result<(), ImitateError> {
    for (goal_size, goal_rgb) in goals {
        let d = image_rope_distance(
            (current.size, &current.data),
            (*goal_size, goal_rgb),
            segment_config,
            cfg.points,
            &cfg.tps_rpm,
        )?;
        run.distances_px.push(d);
        run.images.push(current.data.clone());
        if let Some(last) = run.states.last().cloned() {
            run.states.push(last);
        }
    }
    Ok(())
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
