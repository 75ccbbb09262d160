//! What a demonstration is and how the demonstrator is set up: the shapes, the demonstration
//! record (images for the robot, true states and actions for evaluation only), the
//! demonstrator's configuration and candidate actions, and its errors. Below every part of the
//! demonstrator, the evaluation and the folders on disk, so that none of them needs another.

use std::f64::consts::TAU;
use std::fmt;
use std::path::PathBuf;

use ropeline_schemas::{Action, ActionError, ImageSize, PixelPoint, TablePoint};
use ropeline_sim::{RopeState, RopeWorld, SimConfig, SimError};
use serde::{Deserialize, Serialize};

/// The shapes of the paper's demonstrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Shape {
    L,
    S,
    W,
    /// The knot task: an overhand knot tied with the robot's own actions.
    OverhandKnot,
    /// An extra, never the knot task: an overhand knot arranged by hand in keyframe states, which
    /// no sequence of the robot's actions is known to reach (images and states, no actions).
    HandArrangedKnot,
}

impl Shape {
    pub const ALL: [Shape; 5] = [
        Shape::L,
        Shape::S,
        Shape::W,
        Shape::OverhandKnot,
        Shape::HandArrangedKnot,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::L => "L",
            Self::S => "S",
            Self::W => "W",
            Self::OverhandKnot => "overhand_knot",
            Self::HandArrangedKnot => "hand_arranged_knot",
        }
    }

    /// Whether success is a knot in the final true state (rather than only a distance).
    pub fn is_knot(self) -> bool {
        matches!(self, Self::OverhandKnot | Self::HandArrangedKnot)
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("the overhand knot of seed {0} came undone when the rope settled")]
    KnotUndone(u64),
    #[error(
        "the knot planner tied no overhand knot that holds when pulled from any of seed {seed}'s starts (the last attempt took {actions} actions); try another seed or raise the planner's max_actions"
    )]
    KnotNotTied { seed: u64, actions: usize },
    #[error("the knot planner: {0}")]
    KnotPlan(String),
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error("demonstrator built an invalid action: {0}")]
    Action(#[from] ActionError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("demo.json: {0}")]
    Json(#[from] serde_json::Error),
}

/// How the demonstrator works.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    /// The world; its rope always starts straight (`initial_bend_std_rad` is overridden to 0).
    pub sim: SimConfig,
    /// Most actions in a demonstration (the paper's demonstrations are a handful of steps).
    pub max_steps: usize,
    /// Stop once the mean segment distance to the target is below this, metres.
    pub tolerance_m: f64,
    /// The candidate actions tried on a copy of the world at each step.
    pub candidates: CandidateGrid,
    /// Stop when no candidate brings the rope at least this much closer, metres.
    pub min_gain_m: f64,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            sim: SimConfig::default(),
            max_steps: 8,
            tolerance_m: 0.01,
            candidates: CandidateGrid::default(),
            min_gain_m: 0.0005,
        }
    }
}

/// A regular set of actions over the rope: picks on segment centres, directions evenly over the
/// circle, a few lengths. Chosen by outcome, not by where a point should go, so the demonstrator
/// shares no rule with the TPS-RPM baseline (which drags its most deformed point to its match).
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateGrid {
    /// First segment (from the clamp) picked.
    pub first_segment: usize,
    /// Every how many segments a pick is tried (the free end always is).
    pub pick_stride: usize,
    /// Directions, evenly over [0, 2π).
    pub directions: usize,
    /// Drag lengths, metres, each within the primitive's 1–15 cm.
    pub lengths_m: Vec<f64>,
}

impl Default for CandidateGrid {
    fn default() -> Self {
        Self {
            first_segment: 1,
            pick_stride: 3,
            directions: 12,
            lengths_m: vec![0.03, 0.07, 0.12],
        }
    }
}

impl CandidateGrid {
    /// Every candidate action from the world's current state (picks off the image are left out).
    pub fn actions(&self, world: &RopeWorld) -> Vec<Action> {
        let state = world.rope_state();
        let n = state.segments.len();
        let mut picks: Vec<usize> = (self.first_segment.min(n)..n)
            .step_by(self.pick_stride.max(1))
            .collect();
        if n > 0 && picks.last() != Some(&(n - 1)) {
            picks.push(n - 1);
        }
        let directions = self.directions.max(1);
        let mut out = Vec::with_capacity(picks.len() * directions * self.lengths_m.len());
        for &seg in &picks {
            let pixel: PixelPoint = world.calibration().to_pixel(state.segments[seg].table_point());
            for k in 0..directions {
                let theta = Action::wrap_theta(k as f64 * TAU / directions as f64);
                for &length in &self.lengths_m {
                    if let Ok(a) = Action::new(world.image_size(), pixel, theta, length) {
                        out.push(a);
                    }
                }
            }
        }
        out
    }
}

/// A demonstration: what a person shows the robot (the images), plus what only the simulator
/// knows (the true states and actions, for evaluation only — never hand them to a policy).
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    pub id: String,
    pub shape: Shape,
    pub seed: u64,
    pub image_size: ImageSize,
    /// `rgb8` images; `images[0]` is the start, `images[t + 1]` is after action `t`.
    pub images: Vec<Vec<u8>>,
    /// True rope states, `states[t]` shown in `images[t]` (evaluation only). `states[0]` is the
    /// state the start was set to (a robot reset to it starts where the demonstration did).
    pub states: Vec<RopeState>,
    /// The demonstrator's actions (evaluation only). Empty for the hand-arranged knot (see
    /// [`super::hand_knot`]): it has images and states only.
    pub actions: Vec<Action>,
    /// Segment centres the demonstrator aimed at, table frame, clamped end first.
    pub target: Vec<TablePoint>,
}

/// Seeds `1..=TUNING_SEEDS` of each shape are the ones looked at while tuning the demonstrator,
/// the planner and the evaluation; later seeds are held out and reported apart.
pub const TUNING_SEEDS: u64 = 2;

impl Demonstration {
    /// Whether this demonstration is held out (a seed above [`TUNING_SEEDS`]).
    pub fn held_out(&self) -> bool {
        self.seed > TUNING_SEEDS
    }

    /// Mean table-plane distance of each state's segments to the target, metres, per image.
    pub fn distances_m(&self) -> Vec<f64> {
        self.states.iter().map(|s| mean_distance(s, &self.target)).collect()
    }
}

/// Mean table-plane distance between segment centres and their targets, metres.
pub fn mean_distance(state: &RopeState, target: &[TablePoint]) -> f64 {
    let n = state.segments.len().min(target.len());
    if n == 0 {
        return 0.0;
    }
    let sum: f64 = state
        .segments
        .iter()
        .zip(target)
        .map(|(s, t)| s.table_point().distance(*t))
        .sum();
    sum / n as f64
}

/// The candidates through `express`, each distinct action once, in first-seen order.
pub fn expressed(candidates: &[Action], express: &dyn Fn(&Action) -> Option<Action>) -> Vec<Action> {
    let mut out: Vec<Action> = Vec::with_capacity(candidates.len());
    for a in candidates.iter().filter_map(express) {
        if !out.contains(&a) {
            out.push(a);
        }
    }
    out
}
