//! Demonstrations: a scripted demonstrator that plays the human in the simulator, and reading the
//! images of a demonstration as a user gives them (a folder of PNG or JPEG files).
//!
//! The demonstrator knows the simulator's true rope state. It lays out the target shape ("L", "S"
//! or "W") as a polyline with the rope's length, leaving the clamp along the clamp's direction, and
//! samples it at the rope's segment centres: segment `i`'s target is the point at arc length
//! `(i + ½) · segment length` along it. From a straight rope it then repeats a one-step lookahead
//! ([`plan_shape_step`]): every action of a regular candidate grid (picks along the rope, twelve
//! directions, three lengths) is tried on an exact copy of the world, and the one whose outcome lies
//! closest to the target is executed. It stops after `max_steps` actions, when the mean segment
//! distance to the target is below `tolerance_m`, or when nothing gains. Every state is rendered; the
//! images are the demonstration, the true states and actions are kept for evaluation only.
//!
//! The demonstrator chooses by outcome, so it does not share the TPS-RPM baseline's rule (drag the
//! most deformed point to its match); the evaluation reports how often their picks still agree.
//!
//! The seed varies the target slightly (which side of the clamp's line the shape lies on, the
//! L's corner, the waves' amplitude), so two seeds give two different demonstrations of a shape.
//! Seeds above [`TUNING_SEEDS`] are held out.
//!
//! The knots are not laid along a target: [`demonstrate`](crate::demonstrate) ties the overhand
//! knot with the knot planner ([`crate::knot_plan`]) and arranges the hand-arranged extra in
//! keyframes ([`crate::knot_demo`]).

use std::f64::consts::{PI, TAU};
use std::fmt;
use std::path::{Path, PathBuf};

use ropeline_schemas::seeded::SplitMix64;
use ropeline_schemas::{Action, ActionError, ImageSize, PixelPoint, TablePoint};
use ropeline_sim::{RopeState, RopeWorld, SegmentPose, SimConfig, SimError};
use ropeline_vision::{ImageFileError, encode_png};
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

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DemoError + '_ {
    move |source| DemoError::Io {
        path: path.to_owned(),
        source,
    }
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
    /// [`crate::knot_demo`]): it has images and states only.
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

/// Sinusoids per table axis in [`perturb_state`]'s noise: few, so it bends the rope gently.
const PERTURB_WAVES: usize = 3;

/// A start state as a person resetting the rope by hand would leave it: `state` with each segment
/// displaced in the table plane by smooth seeded noise (a few low-frequency sinusoids along the
/// rope, zero at the clamped segment 0), at most `amplitude_m` from where it was (the largest
/// displacement is tuned to within 1 % under it where the rope can move that far), heights kept.
/// Consecutive segments keep their distances, so the simulator accepts the result whenever it
/// accepts `state`. Deterministic for a seed; `state` itself for an amplitude of 0 (or one that is
/// negative or not finite).
pub fn perturb_state(state: &RopeState, seed: u64, amplitude_m: f64) -> RopeState {
    let n = state.segments.len();
    if !(amplitude_m > 0.0 && amplitude_m.is_finite()) || n < 2 {
        return state.clone();
    }
    let noise = smooth_noise(n, seed);
    let peak = noise.iter().map(|d| d[0].hypot(d[1])).fold(0.0, f64::max);
    if peak <= 0.0 {
        return state.clone();
    }
    // Re-spacing cannot stretch the rope, so it drops most of the noise along the rope and shifts
    // the rest: tune the gain until the largest displacement is just within the amplitude. The
    // cap keeps a rope that cannot move sideways from being folded up by a huge gain.
    let first_gain = amplitude_m / peak;
    let mut gain = first_gain;
    let (mut best, mut best_worst) = (state.clone(), 0.0);
    for _ in 0..30 {
        let out = respaced(state, &noise, gain);
        let worst = max_displacement(state, &out);
        if worst <= amplitude_m && worst > best_worst {
            (best, best_worst) = (out, worst);
        }
        if worst.is_nan() || worst <= 0.0 || (amplitude_m - worst).abs() <= 0.01 * amplitude_m {
            break;
        }
        gain = (gain * 0.995 * amplitude_m / worst).min(4.0 * first_gain);
    }
    best
}

/// Per segment, the raw table-plane noise: for each axis, sinusoids `a · (sin(ω s + φ) − sin φ)`
/// of the rope's fraction `s`, which vanish at the clamp and have at most 1.5 periods along the rope.
fn smooth_noise(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = SplitMix64::new(seed ^ 0x9E12_7B0B_5EED_0001);
    let waves: Vec<[(f64, f64, f64); 2]> = (0..PERTURB_WAVES)
        .map(|_| [0, 1].map(|_| (rng.range(-1.0, 1.0), rng.range(0.5 * PI, 3.0 * PI), rng.range(0.0, TAU))))
        .collect();
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            [0, 1].map(|axis| {
                waves
                    .iter()
                    .map(|w| {
                        let (a, omega, phi) = w[axis];
                        a * ((omega * s + phi).sin() - phi.sin())
                    })
                    .sum()
            })
        })
        .collect()
}

/// `state` displaced by `gain · noise`, then walked from the clamp so each segment keeps its
/// original distance (and height difference) to the one before it: the simulator rejects ropes
/// whose joints are pulled apart. Orientations are dropped for the simulator to re-derive.
fn respaced(state: &RopeState, noise: &[[f64; 2]], gain: f64) -> RopeState {
    let orig = &state.segments;
    let mut segments: Vec<SegmentPose> = Vec::with_capacity(orig.len());
    segments.push(orig[0]);
    for i in 1..orig.len() {
        let prev = &segments[i - 1];
        let want = [orig[i].x + gain * noise[i][0], orig[i].y + gain * noise[i][1]];
        let dz = orig[i].z - orig[i - 1].z;
        let reach = (orig[i].distance(&orig[i - 1]).powi(2) - dz * dz).max(0.0).sqrt();
        let (mut dx, mut dy) = (want[0] - prev.x, want[1] - prev.y);
        let len = dx.hypot(dy);
        if len.is_nan() || len <= 1e-12 {
            // Nowhere to aim: keep the original direction.
            (dx, dy) = (orig[i].x - orig[i - 1].x, orig[i].y - orig[i - 1].y);
        }
        let len = dx.hypot(dy).max(1e-12);
        segments.push(SegmentPose {
            x: prev.x + reach * dx / len,
            y: prev.y + reach * dy / len,
            z: prev.z + dz,
            orientation: None,
        });
    }
    RopeState {
        segments,
        ..state.clone()
    }
}

/// The largest table-plane distance between a segment of `a` and the same segment of `b`.
fn max_displacement(a: &RopeState, b: &RopeState) -> f64 {
    a.segments
        .iter()
        .zip(&b.segments)
        .map(|(p, q)| p.table_point().distance(q.table_point()))
        .fold(0.0, f64::max)
}

/// The target's segment centres for `shape` on the world of `config`, varied by `seed`. Empty for
/// the knots, which are tied rather than laid along a target.
pub fn target_shape(shape: Shape, seed: u64, config: &SimConfig) -> Result<Vec<TablePoint>, DemoError> {
    let rope = &config.rope;
    let length = rope.length_m;
    let mut rng = SplitMix64::new(seed ^ 0x0000_005E_ED0F_DE30);
    let side = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
    // The shape in the clamp's frame: u along the clamp's direction, v to its left.
    let uv: Vec<(f64, f64)> = match shape {
        Shape::L => {
            let corner = length * rng.range(0.56, 0.64);
            vec![(0.0, 0.0), (corner, 0.0), (corner, length - corner)]
        }
        Shape::S => wave(length, 0.10, 1.0, rng.range(0.08, 0.10), false),
        Shape::W => wave(length, 0.05, 2.0, rng.range(0.05, 0.06), true),
        // Knots are tied by the knot planner or by hand, not dragged into a target shape.
        Shape::OverhandKnot | Shape::HandArrangedKnot => return Ok(Vec::new()),
    };
    let uv: Vec<(f64, f64)> = uv.into_iter().map(|(u, v)| (u, side * v)).collect();
    let clamp = &config.table.clamp;
    let (c, s) = (clamp.direction_rad.cos(), clamp.direction_rad.sin());
    let table: Vec<TablePoint> = uv
        .iter()
        .map(|&(u, v)| TablePoint::new(clamp.x_m + u * c - v * s, clamp.y_m + u * s + v * c))
        .collect();
    let seg = rope.segment_length_m();
    Ok((0..rope.segments)
        .map(|i| point_at_arc(&table, (i as f64 + 0.5) * seg))
        .collect())
}

/// A straight lead of `lead` metres, then `periods` periods of a wave of amplitude `amplitude`
/// stretched so the whole curve is `length` long: a sine (an S lying on its side) or, with
/// `cosine`, `A·(cos − 1)` (a W: it starts at a top with the clamp's heading).
fn wave(length: f64, lead: f64, periods: f64, amplitude: f64, cosine: bool) -> Vec<(f64, f64)> {
    const N: usize = 400;
    let curve = |extent: f64| -> Vec<(f64, f64)> {
        let mut pts = vec![(0.0, 0.0)];
        for k in 0..=N {
            let t = extent * k as f64 / N as f64;
            let phase = TAU * periods * t / extent.max(1e-9);
            let v = if cosine {
                amplitude * (phase.cos() - 1.0)
            } else {
                amplitude * phase.sin()
            };
            pts.push((lead + t, v));
        }
        pts
    };
    let arc = |pts: &[(f64, f64)]| -> f64 { pts.windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum() };
    // Arc length grows with the extent: bisect for the extent that uses the whole rope.
    let (mut lo, mut hi) = (0.0, length - lead);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if arc(&curve(mid)) < length {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut pts = curve(hi);
    // Extend past the end a little so the last centre never falls off the polyline.
    let (u, v) = pts[pts.len() - 1];
    pts.push((u + 0.05, v));
    pts
}

/// The point at arc length `s` along a polyline (extended straight past its last point).
fn point_at_arc(poly: &[TablePoint], s: f64) -> TablePoint {
    let mut left = s;
    for w in poly.windows(2) {
        let d = w[0].distance(w[1]);
        if left <= d && d > 0.0 {
            let f = left / d;
            return TablePoint::new(w[0].x + f * (w[1].x - w[0].x), w[0].y + f * (w[1].y - w[0].y));
        }
        left -= d;
    }
    match poly {
        [.., a, b] => {
            let d = a.distance(*b).max(1e-12);
            TablePoint::new(b.x + left * (b.x - a.x) / d, b.y + left * (b.y - a.y) / d)
        }
        [a] => *a,
        [] => TablePoint::default(),
    }
}

/// The demonstrator's next action toward `target` from the world's current state: every
/// candidate of `cfg.candidates` is tried on an exact copy of the world and the one whose outcome
/// lies closest to the target (mean segment distance) wins. `None` when the rope is within
/// tolerance or no candidate gains [`DemoConfig::min_gain_m`]. The closed-loop oracle ceiling
/// is this same rule from a trial's start.
pub fn plan_shape_step(
    world: &RopeWorld,
    target: &[TablePoint],
    cfg: &DemoConfig,
) -> Result<Option<Action>, DemoError> {
    plan_shape_step_within(world, target, cfg, &|a| Some(*a))
}

/// [`plan_shape_step`] over the candidates as an action space can express them: each candidate
/// goes through `express` (the nearest action of the space, `None` if it has none) before it is
/// tried, and a candidate met twice is tried once.
pub fn plan_shape_step_within(
    world: &RopeWorld,
    target: &[TablePoint],
    cfg: &DemoConfig,
    express: &dyn Fn(&Action) -> Option<Action>,
) -> Result<Option<Action>, DemoError> {
    let now = mean_distance(&world.rope_state(), target);
    if now < cfg.tolerance_m {
        return Ok(None);
    }
    let mut best: Option<(f64, Action)> = None;
    for action in expressed(&cfg.candidates.actions(world), express) {
        let mut copy = world.clone();
        // A candidate the simulator cannot run is simply not chosen.
        if copy.execute(&action).is_err() {
            continue;
        }
        let d = mean_distance(&copy.rope_state(), target);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, action));
        }
    }
    Ok(best.filter(|(d, _)| now - d >= cfg.min_gain_m).map(|(_, a)| a))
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

/// Plays the human for a drawn shape (L, S, W): a demonstration from a straight rope, varied by
/// `seed`. [`crate::demonstrate`] chooses between this and the knot.
pub fn demonstrate_shape(shape: Shape, seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let target = target_shape(shape, seed, &sim)?;
    let mut world = RopeWorld::new(sim, seed)?;
    // Start the way a robot reset to `states[0]` starts (the rope set to that state and settled),
    // so that replaying the actions from `states[0]` on a robot node reproduces the demonstration.
    let start = world.rope_state();
    world.set_rope_state(&start)?;
    let image_size = world.image_size();
    let mut images = vec![world.render().rgb];
    let mut states = vec![start];
    let mut actions = Vec::new();
    while actions.len() < cfg.max_steps {
        let Some(action) = plan_shape_step(&world, &target, cfg)? else {
            break;
        };
        world.execute(&action)?;
        actions.push(action);
        images.push(world.render().rgb);
        states.push(world.rope_state());
    }
    Ok(Demonstration {
        id: format!("sim-{}-{seed}", shape.name()),
        shape,
        seed,
        image_size,
        images,
        states,
        actions,
        target,
    })
}

/// What `demo.json` holds beside the images.
#[derive(Debug, Serialize, Deserialize)]
pub struct DemoRecord {
    pub id: String,
    pub shape: Shape,
    pub seed: u64,
    pub image_size: ImageSize,
    /// The image files, in order.
    pub images: Vec<String>,
    pub actions: Vec<Action>,
    pub states: Vec<RopeState>,
    pub target: Vec<TablePoint>,
}

/// Writes `step-000.png`, `step-001.png`, … and `demo.json` (shape, seed, true actions and states)
/// into `dir`, creating it. A user's demonstration folder is the same without `demo.json`.
pub fn save_demo_folder(demo: &Demonstration, dir: &Path) -> Result<(), DemoError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut names = Vec::new();
    for (t, rgb) in demo.images.iter().enumerate() {
        let name = format!("step-{t:03}.png");
        let path = dir.join(&name);
        let bytes = encode_png(demo.image_size, rgb).map_err(|e| DemoError::Image {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        std::fs::write(&path, bytes).map_err(io_err(&path))?;
        names.push(name);
    }
    let record = DemoRecord {
        id: demo.id.clone(),
        shape: demo.shape,
        seed: demo.seed,
        image_size: demo.image_size,
        images: names,
        actions: demo.actions.clone(),
        states: demo.states.clone(),
        target: demo.target.clone(),
    };
    let path = dir.join("demo.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&record)?).map_err(io_err(&path))?;
    Ok(())
}

/// Reads a user's demonstration: every `.png`, `.jpg` or `.jpeg` file of `dir` (not its
/// subfolders), in file-name order, decoded to `rgb8`. Other files (like `demo.json`) are ignored.
pub fn load_image_folder(dir: &Path) -> Result<Vec<(ImageSize, Vec<u8>)>, DemoError> {
    let images = ropeline_vision::read_image_folder(dir).map_err(|e| match e {
        ImageFileError::Io { path, source } => DemoError::Io { path, source },
        ImageFileError::Decode { path, source } => DemoError::Image {
            path,
            reason: source.to_string(),
        },
    })?;
    Ok(images.into_iter().map(|image| (image.size, image.rgb)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrate::demonstrate;

    fn cfg() -> DemoConfig {
        DemoConfig::default()
    }

    #[test]
    fn targets_have_the_ropes_length_and_leave_the_clamp() {
        let sim = SimConfig::default();
        let seg = sim.rope.segment_length_m();
        for shape in [Shape::L, Shape::S, Shape::W] {
            for seed in [1, 2] {
                let t = target_shape(shape, seed, &sim).unwrap();
                assert_eq!(t.len(), sim.rope.segments);
                let clamp = TablePoint::new(sim.table.clamp.x_m, sim.table.clamp.y_m);
                assert!((t[0].distance(clamp) - seg / 2.0).abs() < 1e-6, "{shape}: {:?}", t[0]);
                for w in t.windows(2) {
                    let d = w[0].distance(w[1]);
                    assert!(d <= seg + 1e-9 && d > 0.6 * seg, "{shape} seed {seed}: spacing {d}");
                }
                let (lo, hi) = sim.calibration().table_bounds();
                assert!(t.iter().all(|p| p.x > lo.x && p.x < hi.x && p.y > lo.y && p.y < hi.y));
            }
            assert_ne!(
                target_shape(shape, 1, &sim).unwrap(),
                target_shape(shape, 2, &sim).unwrap()
            );
        }
    }

    #[test]
    fn the_hand_arranged_knot_has_no_actions() {
        let demo = demonstrate(Shape::HandArrangedKnot, 1, &cfg()).unwrap();
        assert_eq!(demo.id, "sim-hand_arranged_knot-1");
        assert!(demo.actions.is_empty());
        assert_eq!(demo.states.len(), demo.images.len());
        assert!(
            target_shape(Shape::OverhandKnot, 1, &SimConfig::default())
                .unwrap()
                .is_empty()
        );
    }

    /// The TPS-RPM baseline's rule on a demonstration's first state: the pick pixel of the segment
    /// farthest from its target.
    fn farthest_segment_pick(demo: &Demonstration, cfg: &DemoConfig) -> PixelPoint {
        let state = &demo.states[0];
        let distance = |i: usize| state.segments[i].table_point().distance(demo.target[i]);
        let farthest = (1..state.segments.len())
            .max_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .unwrap();
        cfg.sim.calibration().to_pixel(state.segments[farthest].table_point())
    }

    /// One test for every shape demonstration (each takes seconds of lookahead): they bring the
    /// rope to its shape, and they do not follow the TPS-RPM baseline's rule.
    #[test]
    fn demonstrations_bring_the_rope_to_its_shape_by_outcome_not_by_the_baselines_rule() {
        let cfg = cfg();
        let mut differs = 0;
        let cases = [(Shape::L, 1), (Shape::S, 1), (Shape::W, 1), (Shape::W, 2)];
        for (shape, seed) in cases {
            let demo = demonstrate(shape, seed, &cfg).unwrap();
            let d = demo.distances_m();
            eprintln!(
                "{shape} seed {seed}: {} steps, mean distance {:?}",
                demo.actions.len(),
                d
            );
            let (start, end) = (d[0], d[d.len() - 1]);
            assert!(end <= 0.6 * start, "{shape} seed {seed}: {start} → {end}");
            assert!(!demo.actions.is_empty() && demo.actions.len() <= cfg.max_steps);
            assert_eq!(demo.images.len(), demo.actions.len() + 1);
            assert_eq!(demo.states.len(), demo.images.len());
            let size = demo.image_size;
            assert_eq!(size, ImageSize::new(cfg.sim.camera.width_px, cfg.sim.camera.height_px));
            for img in &demo.images {
                assert_eq!(img.len(), size.pixel_count() as usize * 3);
            }
            for a in &demo.actions {
                assert_eq!(Action::new(size, a.pick(), a.theta(), a.length_m()).unwrap(), *a);
            }
            // More than one 12-px grid cell from where the baseline's rule would pick.
            differs += usize::from(demo.actions[0].pick().distance(farthest_segment_pick(&demo, &cfg)) > 12.0);
        }
        assert!(
            differs >= 2,
            "{differs} of 4 first picks differ from the farthest-segment rule"
        );
    }

    #[test]
    fn a_seed_gives_the_same_bytes_twice() {
        let cfg = DemoConfig { max_steps: 2, ..cfg() };
        let a = demonstrate(Shape::S, 7, &cfg).unwrap();
        let b = demonstrate(Shape::S, 7, &cfg).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.images, b.images);
    }

    #[test]
    fn a_saved_folder_reads_back_as_the_same_images() {
        let cfg = DemoConfig { max_steps: 2, ..cfg() };
        let demo = demonstrate(Shape::L, 3, &cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        save_demo_folder(&demo, dir.path()).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
        let names: Vec<String> = {
            let mut v: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        assert_eq!(
            names,
            ["demo.json", "notes.txt", "step-000.png", "step-001.png", "step-002.png"]
        );
        let loaded = load_image_folder(dir.path()).unwrap();
        assert_eq!(loaded.len(), demo.images.len());
        for ((size, rgb), want) in loaded.iter().zip(&demo.images) {
            assert_eq!(*size, demo.image_size);
            assert_eq!(rgb, want);
        }
        let record: DemoRecord = serde_json::from_slice(&std::fs::read(dir.path().join("demo.json")).unwrap()).unwrap();
        assert_eq!(
            (record.shape, record.seed, record.id.as_str()),
            (Shape::L, 3, "sim-L-3")
        );
        // JSON keeps floats to within an ulp or so.
        assert_eq!(record.actions.len(), demo.actions.len());
        for (r, a) in record.actions.iter().zip(&demo.actions) {
            assert!(r.pick().distance(a.pick()) < 1e-9 && (r.theta() - a.theta()).abs() < 1e-12);
            assert!((r.length_m() - a.length_m()).abs() < 1e-12);
        }
        assert_eq!(record.states.len(), demo.states.len());
        assert_eq!(record.images, ["step-000.png", "step-001.png", "step-002.png"]);
    }

    #[test]
    fn a_user_folder_is_read_in_name_order_and_bad_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let size = ImageSize::new(3, 2);
        for (name, shade) in [("b.png", 20u8), ("a.PNG", 10), ("c.png", 30)] {
            let rgb = vec![shade; 18];
            std::fs::write(dir.path().join(name), encode_png(size, &rgb).unwrap()).unwrap();
        }
        let loaded = load_image_folder(dir.path()).unwrap();
        let shades: Vec<u8> = loaded.iter().map(|(_, rgb)| rgb[0]).collect();
        assert_eq!(shades, [10, 20, 30]);
        std::fs::write(dir.path().join("d.jpg"), b"not a jpeg").unwrap();
        assert!(matches!(load_image_folder(dir.path()), Err(DemoError::Image { .. })));
        assert!(matches!(
            load_image_folder(&dir.path().join("missing")),
            Err(DemoError::Io { .. })
        ));
    }
}
