//! A scripted knot planner: ties an overhand knot with nothing but the robot's own pick–lift–place
//! primitive ([`RopeWorld::execute`]), from a straight or gently perturbed rope, in at most ten
//! actions.
//!
//! How. The planner works on the simulator's true state and looks ahead: for each step it tries
//! every candidate action (picks along the free half of the rope, twelve directions, three
//! lengths) on an exact copy of the world ([`RopeWorld`] clones bit for bit) and keeps the one whose
//! outcome scores highest on [`knot_progress`]. The score follows the way a person ties an
//! overhand knot with one hand on a table, the clamp holding the other end: first a loop whose
//! later strand lies over the earlier one (end over), then a strand lifted over the end (the end
//! passing under it), then the end over the loop — the three alternating crossings of a trefoil.
//! Lifting a strand over the end is the same crossing as the end passing under it, so no move
//! needs to thread the end under anything. Between those stages the score rewards what leads to
//! the next one (the rope near the end turning round, a loop of useful size, a tail long enough to
//! tuck), so a greedy choice of one action at a time reaches the knot.
//!
//! The goal is a knot that holds ([`holds_a_knot`]): tied by the [verdict](crate::knot::verdict)
//! (a trefoil under the clamp closure and in most stochastic closures) and still a knot once its
//! free end is pulled away from the clamp ([`crate::knot::pull`], tried on a copy of the world). A
//! state that passes the verdict but comes undone when pulled scores [`LOOSE`], between the
//! untied stages and the goal, so the planner goes on from it toward a knot that jams.
//!
//! Open-loop replay. A demonstration is replayed open loop from starts a few millimetres off, so
//! the planner hedges (by default; [`KnotPlanConfig::closed_loop`] does not): it carries
//! [`KnotPlanConfig::robust_samples`] copies of the start, moved by up to
//! [`KnotPlanConfig::robust_perturbation_m`] ([`perturb_state`]), through every executed action,
//! and scores the best candidates also on those copies — their mean progress, less a penalty for
//! how far the copies end up from the nominal rope (a copy far from it meets later actions that do
//! not fit it). It also never pushes the rope along itself toward the clamp
//! ([`KnotPlanConfig::axial_push_half_angle_rad`]): such a push buckles a straight rope one way or
//! the other on millimetres, and with it the demonstration's replay tied 0 of 20 perturbed starts.
//!
//! This module does NOT set rope states: every move goes through `execute`, one image per action
//! as on the robot. It needs the true state (only the simulator has it), so it is a demonstrator
//! and an oracle, not a method. It does not tie other knots than the overhand knot.

use std::f64::consts::{PI, TAU};

use ropeline_schemas::{Action, ActionError, TablePoint};
use ropeline_sim::{RopeState, RopeWorld, SimError};

use super::demonstration::expressed;
use super::perturb::perturb_state;
use crate::knot::{PullConfig, has_overhand_knot, pull_check};

/// Why the planner could not act.
#[derive(Debug, thiserror::Error)]
pub enum KnotPlanError {
    #[error("the simulator failed while executing a planned action: {0}")]
    Sim(#[from] SimError),
    #[error("a planned action is invalid ({0}); check the planner's pick range and lengths")]
    Action(#[from] ActionError),
    #[error("no candidate action could be tried (all picks fell outside the image?); widen the candidate set")]
    NoCandidate,
}

/// What the planner tries at each step.
#[derive(Debug, Clone, PartialEq)]
pub struct KnotPlanConfig {
    /// Most actions before giving up (the issue: at most 10).
    pub max_actions: usize,
    /// First segment (from the clamp) the planner may pick; the knot is tied in the rope beyond.
    pub first_pick_segment: usize,
    /// Every how many segments a pick is tried (the free end is always tried).
    pub pick_stride: usize,
    /// Directions tried, evenly over [0, 2π).
    pub directions: usize,
    /// Drag lengths tried, metres (each within the primitive's 1–15 cm).
    pub lengths_m: Vec<f64>,
    /// Perturbed copies of the start carried along and each shortlisted candidate is also scored
    /// on (0: the nominal world only, as a closed-loop oracle needs).
    pub robust_samples: usize,
    /// Largest displacement of those copies, metres.
    pub robust_perturbation_m: f64,
    /// How a candidate's scores on the copies are combined.
    pub robust_score: RobustScore,
    /// How many of the best candidates on the nominal world are scored on the copies (0: all).
    pub robust_shortlist: usize,
    /// Score taken off per metre of mean distance between the copies' outcomes and the nominal
    /// outcome (knot progress is in the hundreds; a buckled push spreads the copies by ~40 mm).
    pub robust_spread_penalty_per_m: f64,
    /// Moves within this angle of the rope's own direction toward the clamp at the pick are not
    /// tried (radians; 0 tries them): they compress the rope until it buckles, which way hangs on
    /// millimetres.
    pub axial_push_half_angle_rad: f64,
}

impl Default for KnotPlanConfig {
    fn default() -> Self {
        Self {
            max_actions: 10,
            first_pick_segment: 12,
            pick_stride: 2,
            directions: 12,
            lengths_m: vec![0.05, 0.10, 0.15],
            robust_samples: 6,
            robust_perturbation_m: 0.005,
            robust_score: RobustScore::Mean,
            robust_shortlist: 40,
            robust_spread_penalty_per_m: 2000.0,
            axial_push_half_angle_rad: 15f64.to_radians(),
        }
    }
}

impl KnotPlanConfig {
    /// The default without perturbed copies: for the oracle, which plans closed loop on each
    /// trial's own start and so has nothing to hedge against; about six times faster to plan.
    pub fn closed_loop() -> Self {
        Self {
            robust_samples: 0,
            ..Self::default()
        }
    }
}

/// A knot-tying attempt: the actions executed and the states after each (start first).
#[derive(Debug, Clone)]
pub struct KnotAttempt {
    pub actions: Vec<Action>,
    pub states: Vec<RopeState>,
    /// Whether the last state holds an overhand knot that jams when pulled ([`holds_a_knot`]).
    pub tied: bool,
}

/// Progress toward an overhand knot, higher is better: [`TIED`] for a knot; 200-odd for a loop
/// with the end passed under one of its strands; 100-odd for a loop whose later strand lies over
/// the earlier; below that, how far the rope's free part turns round (toward a loop). Rope states
/// with other crossings score below zero.
pub fn knot_progress(state: &RopeState) -> f64 {
    if has_overhand_knot(state) {
        return TIED;
    }
    let n = state.segments.len() as f64;
    let mut c = crossings(state);
    c.sort_by(|a, b| a.earlier.total_cmp(&b.earlier));
    match c.as_slice() {
        [] => turning_rad(state, FREE_PART_FROM).abs() * 10.0,
        [loop_] if !loop_.earlier_over => {
            let loop_len = loop_.later - loop_.earlier;
            let tail = n - 1.0 - loop_.later;
            LOOP - (loop_len - LOOP_SEGMENTS).abs() - 2.0 * (tail - LOOP_TAIL_SEGMENTS).abs()
        }
        [loop_, tuck]
            if !loop_.earlier_over
                && tuck.earlier_over
                && loop_.earlier < tuck.earlier
                && tuck.earlier < loop_.later
                && loop_.later < tuck.later =>
        {
            let tail = n - 1.0 - tuck.later;
            TUCKED - 2.0 * (tail - TUCK_TAIL_SEGMENTS).abs()
        }
        _ => -10.0 * c.len() as f64,
    }
}

/// The score of a tied knot.
pub const TIED: f64 = 1000.0;
/// The planner's score of a state the verdict calls tied but whose knot slides apart when the free
/// end is pulled ([`holds_a_knot`]): above every untied stage, below a knot that holds.
pub const LOOSE: f64 = 500.0;
/// Base score of a loop, the later strand over (end over).
const LOOP: f64 = 100.0;
/// Base score of the loop with the end passed under one of its strands (strand over end).
const TUCKED: f64 = 200.0;
/// The loop's best length along the rope, segments: big enough to tuck the end through.
const LOOP_SEGMENTS: f64 = 10.0;
/// Rope left beyond the loop's crossing, segments: enough to reach into the loop and out.
const LOOP_TAIL_SEGMENTS: f64 = 7.0;
/// Rope left beyond the tuck, segments: enough to lift over the loop.
const TUCK_TAIL_SEGMENTS: f64 = 4.0;
/// Segment from which the rope's turning is measured before any crossing.
const FREE_PART_FROM: usize = 12;

/// One crossing of the rope with itself in the table projection, positions along the rope in
/// segments (edge index plus fraction), `earlier < later`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Crossing {
    earlier: f64,
    later: f64,
    /// Whether the strand nearer the clamp is on top.
    earlier_over: bool,
}

/// The rope's self-crossings (segment centres joined by straight edges; the detector's closure
/// over the top is left out).
fn crossings(state: &RopeState) -> Vec<Crossing> {
    let p: Vec<[f64; 3]> = state.segments.iter().map(|q| [q.x, q.y, q.z]).collect();
    let mut out = Vec::new();
    for i in 0..p.len().saturating_sub(1) {
        for j in i + 2..p.len() - 1 {
            if let Some((t, u)) = intersect(p[i], p[i + 1], p[j], p[j + 1]) {
                let zi = p[i][2] + t * (p[i + 1][2] - p[i][2]);
                let zj = p[j][2] + u * (p[j + 1][2] - p[j][2]);
                out.push(Crossing {
                    earlier: i as f64 + t,
                    later: j as f64 + u,
                    earlier_over: zi > zj,
                });
            }
        }
    }
    out
}

/// Parameters along `a`–`b` and `c`–`d` where their table projections cross, if they do.
fn intersect(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> Option<(f64, f64)> {
    let r = [b[0] - a[0], b[1] - a[1]];
    let s = [d[0] - c[0], d[1] - c[1]];
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < 1e-12 || !den.is_finite() {
        return None;
    }
    let w = [c[0] - a[0], c[1] - a[1]];
    let t = (w[0] * s[1] - w[1] * s[0]) / den;
    let u = (w[0] * r[1] - w[1] * r[0]) / den;
    ((0.0..1.0).contains(&t) && (0.0..1.0).contains(&u)).then_some((t, u))
}

/// Total signed change of heading along the rope from segment `from` to the free end, radians.
fn turning_rad(state: &RopeState, from: usize) -> f64 {
    let headings: Vec<f64> = state
        .segments
        .get(from..)
        .unwrap_or_default()
        .windows(2)
        .map(|w| (w[1].y - w[0].y).atan2(w[1].x - w[0].x))
        .collect();
    headings
        .windows(2)
        .map(|h| (h[1] - h[0] + PI).rem_euclid(TAU) - PI)
        .sum()
}

/// Heading from segment `seg` back along the rope toward the clamp (over up to three segments, so
/// that a kink at the pick does not decide it), radians; `None` for the clamped segment.
fn heading_toward_clamp(state: &RopeState, seg: usize) -> Option<f64> {
    let back = seg.checked_sub(3.min(seg)).filter(|&b| b < seg)?;
    let (a, b) = (state.segments[seg], state.segments[back]);
    Some((b.y - a.y).atan2(b.x - a.x))
}

/// Whether moving at `theta` pushes the rope along itself toward the clamp (within `half_angle`
/// of `toward_clamp`): such a push buckles the rope one way or the other on millimetres, so its
/// outcome cannot be replayed open loop. A half angle of zero or less allows every direction.
fn is_axial_push(theta: f64, toward_clamp: Option<f64>, half_angle: f64) -> bool {
    let Some(axis) = toward_clamp else {
        return false;
    };
    half_angle > 0.0 && ((theta - axis + PI).rem_euclid(TAU) - PI).abs() <= half_angle + 1e-9
}

/// Every candidate action of one step: picks on segment centres of the rope's free part.
fn candidates(world: &RopeWorld, cfg: &KnotPlanConfig) -> Vec<Action> {
    let state = world.rope_state();
    let n = state.segments.len();
    let stride = cfg.pick_stride.max(1);
    let mut picks: Vec<usize> = (cfg.first_pick_segment.min(n)..n).step_by(stride).collect();
    if n > 0 && picks.last() != Some(&(n - 1)) {
        picks.push(n - 1);
    }
    let mut out = Vec::new();
    for &seg in &picks {
        let p = state.segments[seg];
        let pixel = world.calibration().to_pixel(TablePoint::new(p.x, p.y));
        let toward_clamp = heading_toward_clamp(&state, seg);
        for k in 0..cfg.directions.max(1) {
            let theta = Action::wrap_theta(k as f64 * TAU / cfg.directions.max(1) as f64);
            if is_axial_push(theta, toward_clamp, cfg.axial_push_half_angle_rad) {
                continue;
            }
            for &length in &cfg.lengths_m {
                if let Ok(a) = Action::new(world.image_size(), pixel, theta, length) {
                    out.push(a);
                }
            }
        }
    }
    out
}

/// How the scores of one candidate on the nominal world and its perturbed copies are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustScore {
    /// The mean: the share of copies that reach each stage counts, so an action that ties the
    /// knot in most copies beats one that ties it in the nominal world alone.
    Mean,
    /// The worst copy: cautious, but one unlucky copy can veto every good action.
    Worst,
}

/// Score of a copy the simulator reported unstable: below every rope state, but finite so that
/// a mean still ranks candidates by their other copies.
const FAILED: f64 = -100.0;

/// Seeds of the planner's perturbed copies, far from the evaluation's trial seeds (1000 + trial)
/// so that the demonstration is not tuned on the starts it is scored on.
const ROBUST_SEED_BASE: u64 = 0x6b6e_6f74_0000;

/// The world after executing `action` on a clone of `world`, `None` if the simulator reports it
/// unstable.
fn outcome(world: &RopeWorld, action: &Action) -> Option<RopeWorld> {
    let mut copy = world.clone();
    copy.execute(action).ok().map(|_| copy)
}

/// The planner's score of an outcome ([`FAILED`] for none): [`knot_progress`], except that a knot
/// that comes undone when pulled scores [`LOOSE`], so that the planner goes on to a knot that jams.
fn outcome_score(world: Option<&RopeWorld>) -> f64 {
    let Some(world) = world else { return FAILED };
    match knot_progress(&world.rope_state()) {
        p if p >= TIED && !pulled_knot_holds(world) => LOOSE,
        p => p,
    }
}

/// Whether the knot in `world` jams when its free end is pulled ([`pull_check`] on a copy; a pull
/// the simulator reports unstable does not hold).
fn pulled_knot_holds(world: &RopeWorld) -> bool {
    pull_check(world, &PullConfig::default()).is_ok_and(|c| c.held)
}

/// The planner's goal: the verdict calls the rope tied and the knot jams when pulled.
pub fn holds_a_knot(world: &RopeWorld) -> bool {
    has_overhand_knot(&world.rope_state()) && pulled_knot_holds(world)
}

/// Mean distance between corresponding segment centres of two rope states, metres.
fn mean_distance_m(a: &RopeState, b: &RopeState) -> f64 {
    let n = a.segments.len().min(b.segments.len()).max(1);
    a.segments
        .iter()
        .zip(&b.segments)
        .map(|(p, q)| p.distance(q))
        .sum::<f64>()
        / n as f64
}

/// Perturbed copies of `world` ([`KnotPlanConfig::robust_samples`] of them), the starts the
/// planner hedges against. A copy the simulator cannot be set to is left out.
fn perturbed_copies(world: &RopeWorld, cfg: &KnotPlanConfig) -> Vec<RopeWorld> {
    let state = world.rope_state();
    (0..cfg.robust_samples as u64)
        .filter_map(|k| {
            let mut copy = world.clone();
            let moved = perturb_state(&state, ROBUST_SEED_BASE + k, cfg.robust_perturbation_m);
            copy.set_rope_state(&moved).ok().map(|()| copy)
        })
        .collect()
}

/// Combines the nominal score with the copies' scores as the config asks.
fn combined_score(nominal: f64, copies: &[f64], how: RobustScore) -> f64 {
    match how {
        RobustScore::Mean => (nominal + copies.iter().sum::<f64>()) / (1 + copies.len()) as f64,
        RobustScore::Worst => copies.iter().copied().fold(nominal, f64::min),
    }
}

/// The best next action for the nominal `world` when the rope may instead be in any of the
/// `copies` (perturbed starts carried along by the same actions): every candidate is scored on
/// the nominal world, and the [`KnotPlanConfig::robust_shortlist`] best are scored again on the
/// copies, so that the chosen action's outcome does not hang on millimetres (pushing a straight
/// rope along itself, for one, buckles it one way or the other).
fn plan_robust(world: &RopeWorld, copies: &[RopeWorld], cfg: &KnotPlanConfig) -> Result<Action, KnotPlanError> {
    plan_over(world, copies, cfg, candidates(world, cfg))
}

/// [`plan_robust`] over the given candidates.
fn plan_over(
    world: &RopeWorld,
    copies: &[RopeWorld],
    cfg: &KnotPlanConfig,
    candidates: Vec<Action>,
) -> Result<Action, KnotPlanError> {
    let mut scored: Vec<(f64, Action, Option<RopeState>)> = Vec::new();
    for action in candidates {
        let after = outcome(world, &action);
        let score = outcome_score(after.as_ref());
        let state = after.map(|w| w.rope_state());
        if copies.is_empty() && score >= TIED {
            // Nothing scores higher: stop looking.
            return Ok(action);
        }
        scored.push((score, action, state));
    }
    if copies.is_empty() {
        // The first of the best candidates wins.
        return scored
            .into_iter()
            .reduce(|best, c| if c.0 > best.0 { c } else { best })
            .map(|(_, a, _)| a)
            .ok_or(KnotPlanError::NoCandidate);
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let shortlist = match cfg.robust_shortlist {
        0 => scored.len(),
        n => n.min(scored.len()),
    };
    let mut best: Option<(f64, Action)> = None;
    for (nominal, action, state) in scored.into_iter().take(shortlist) {
        let score = robust_score(nominal, state.as_ref(), copies, &action, cfg);
        if best.as_ref().is_none_or(|(b, _)| score > *b) {
            best = Some((score, action));
        }
        if score >= TIED {
            break;
        }
    }
    best.map(|(_, a)| a).ok_or(KnotPlanError::NoCandidate)
}

/// One shortlisted candidate's score over the copies: their progress combined as the config asks,
/// less [`KnotPlanConfig::robust_spread_penalty_per_m`] times how far (mean segment distance) the
/// copies end up from the nominal outcome. The spread is what open-loop replay suffers from: the
/// next actions are planned on the nominal rope, so a copy far from it meets actions that do not
/// fit it, even when its own progress looks as good.
fn robust_score(
    nominal: f64,
    nominal_state: Option<&RopeState>,
    copies: &[RopeWorld],
    action: &Action,
    cfg: &KnotPlanConfig,
) -> f64 {
    let worlds: Vec<Option<RopeWorld>> = copies.iter().map(|c| outcome(c, action)).collect();
    let progress: Vec<f64> = worlds.iter().map(|w| outcome_score(w.as_ref())).collect();
    let outcomes: Vec<Option<RopeState>> = worlds.iter().map(|w| w.as_ref().map(RopeWorld::rope_state)).collect();
    let combined = combined_score(nominal, &progress, cfg.robust_score);
    let Some(nominal_state) = nominal_state else {
        return combined;
    };
    let spread = outcomes
        .iter()
        .map(|o| {
            o.as_ref()
                .map_or(SPREAD_OF_FAILED_M, |s| mean_distance_m(s, nominal_state))
        })
        .sum::<f64>()
        / outcomes.len().max(1) as f64;
    combined - cfg.robust_spread_penalty_per_m * spread
}

/// The spread counted for a copy the simulator reported unstable, metres (a rope's length off).
const SPREAD_OF_FAILED_M: f64 = 0.5;

/// The best next action from the world's current state (see the [module documentation](self)),
/// or `None` when the rope already holds the knot. With [`KnotPlanConfig::robust_samples`] the
/// copies are perturbed from the current state; [`tie_overhand_knot`] instead carries copies of
/// the start along, which is what open-loop replay meets.
pub fn plan_next_action(world: &RopeWorld, cfg: &KnotPlanConfig) -> Result<Option<Action>, KnotPlanError> {
    if holds_a_knot(world) {
        return Ok(None);
    }
    plan_robust(world, &perturbed_copies(world, cfg), cfg).map(Some)
}

/// [`plan_next_action`] over the candidates as an action space can express them: each goes
/// through `express` (the space's nearest action, `None` if it has none) before it is tried, and
/// a candidate met twice is tried once. The closed-loop ceiling of an action space.
pub fn plan_next_action_within(
    world: &RopeWorld,
    cfg: &KnotPlanConfig,
    express: &dyn Fn(&Action) -> Option<Action>,
) -> Result<Option<Action>, KnotPlanError> {
    if holds_a_knot(world) {
        return Ok(None);
    }
    let within = expressed(&candidates(world, cfg), express);
    plan_over(world, &perturbed_copies(world, cfg), cfg, within).map(Some)
}

/// Ties the knot closed loop: plan on the true state, execute, repeat, until the knot is tied or
/// [`KnotPlanConfig::max_actions`] actions are spent. Perturbed copies of the start (if the
/// config asks for them) get every executed action too, so each choice hedges against where the
/// rope would be by now had it started a few millimetres off: the actions then tie the knot open
/// loop from starts near this one, not only from this one. Hedging can also keep the planner from
/// the knot (from 2 of 7 perturbed starts measured); then it starts again from the same start
/// without copies, so that a knot is still tied, only with no promise about replay.
pub fn tie_overhand_knot(world: &mut RopeWorld, cfg: &KnotPlanConfig) -> Result<KnotAttempt, KnotPlanError> {
    if cfg.robust_samples == 0 {
        return tie_hedged(world, cfg);
    }
    let start = world.clone();
    let hedged = tie_hedged(world, cfg)?;
    if hedged.tied {
        return Ok(hedged);
    }
    *world = start;
    let unhedged = KnotPlanConfig {
        robust_samples: 0,
        ..cfg.clone()
    };
    tie_hedged(world, &unhedged)
}

/// [`tie_overhand_knot`] without the fallback.
fn tie_hedged(world: &mut RopeWorld, cfg: &KnotPlanConfig) -> Result<KnotAttempt, KnotPlanError> {
    let mut attempt = KnotAttempt {
        actions: Vec::new(),
        states: vec![world.rope_state()],
        tied: holds_a_knot(world),
    };
    let mut copies = perturbed_copies(world, cfg);
    while !attempt.tied && attempt.actions.len() < cfg.max_actions {
        let action = plan_robust(world, &copies, cfg)?;
        world.execute(&action)?;
        // A copy the simulator reports unstable has failed for good: stop hedging against it.
        copies.retain_mut(|c| c.execute(&action).is_ok());
        attempt.tied = holds_a_knot(world);
        attempt.actions.push(action);
        attempt.states.push(world.rope_state());
    }
    Ok(attempt)
}

/// Executes `actions` open loop (no looking at the rope) and says whether the knot is tied at the
/// end. An action the simulator reports unstable counts as a failed attempt, not an error.
pub fn replay_actions(world: &mut RopeWorld, actions: &[Action]) -> bool {
    for action in actions {
        if world.execute(action).is_err() {
            return false;
        }
    }
    has_overhand_knot(&world.rope_state())
}

#[cfg(test)]
mod tests {
    use ropeline_sim::SegmentPose;

    use super::*;
    use crate::demonstrator::hand_knot::trefoil_rope;

    fn state_of(points: &[[f64; 3]]) -> RopeState {
        RopeState {
            segments: points
                .iter()
                .map(|p| SegmentPose {
                    x: p[0],
                    y: p[1],
                    z: 0.0065 + p[2],
                    orientation: None,
                })
                .collect(),
            radius_m: 0.0065,
            segment_length_m: 0.025,
        }
    }

    /// A rope along +x for `straight` segments, then a circle of `around` segments ending on top
    /// of where it started (one crossing, the later strand over), then a tail along +x.
    fn looped(straight: usize, around: usize, tail: usize) -> Vec<[f64; 3]> {
        let seg = 0.025;
        let mut points: Vec<[f64; 3]> = (0..straight).map(|i| [i as f64 * seg, 0.0, 0.0]).collect();
        let radius = around as f64 * seg / TAU;
        let centre = [(straight as f64 - 0.5) * seg, radius];
        for k in 1..=around {
            let a = -PI / 2.0 + TAU * k as f64 / around as f64;
            let z = if k == around { 0.013 } else { 0.0 };
            // Drift sideways a little so the loop's end crosses the rope instead of meeting it.
            points.push([
                centre[0] + radius * a.cos() - 0.3 * seg,
                centre[1] + radius * a.sin(),
                z,
            ]);
        }
        let last = points[points.len() - 1];
        points.extend((1..=tail).map(|i| {
            [
                last[0] + 0.3 * seg,
                last[1] - i as f64 * seg,
                if i == 1 { 0.013 } else { 0.0 },
            ]
        }));
        points
    }

    #[test]
    fn progress_ranks_straight_below_a_loop_below_a_knot() {
        let straight = state_of(&(0..30).map(|i| [i as f64 * 0.025, 0.0, 0.0]).collect::<Vec<_>>());
        assert_eq!(knot_progress(&straight), 0.0);
        let loop_state = state_of(&looped(13, 10, 7));
        let c = crossings(&loop_state);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(!c[0].earlier_over, "the later strand is on top");
        let loop_score = knot_progress(&loop_state);
        assert!(loop_score > 50.0 && loop_score < TUCKED, "{loop_score}");
        let knot = state_of(&trefoil_rope(30, 0.025, 0.0065));
        assert_eq!(knot_progress(&knot), TIED);
    }

    #[test]
    fn only_pushes_along_the_rope_toward_the_clamp_count_as_axial() {
        let straight = state_of(&(0..30).map(|i| [i as f64 * 0.025, 0.0, 0.0]).collect::<Vec<_>>());
        let toward = heading_toward_clamp(&straight, 29);
        assert!(toward.is_some_and(|h| (h.abs() - PI).abs() < 1e-9), "{toward:?}");
        let half = 15f64.to_radians();
        assert!(is_axial_push(PI, toward, half));
        assert!(
            !is_axial_push(PI - PI / 6.0, toward, half),
            "30° off the axis is allowed"
        );
        assert!(
            !is_axial_push(0.0, toward, half),
            "pulling away from the clamp is allowed"
        );
        assert!(!is_axial_push(PI, toward, 0.0), "a zero half angle allows everything");
        assert!(!is_axial_push(PI, heading_toward_clamp(&straight, 0), half));
    }

    #[test]
    fn mean_counts_every_copy_and_worst_the_unluckiest() {
        let copies = [TIED, FAILED, TIED];
        assert_eq!(
            combined_score(TIED, &copies, RobustScore::Mean),
            (3.0 * TIED + FAILED) / 4.0
        );
        assert_eq!(combined_score(TIED, &copies, RobustScore::Worst), FAILED);
        assert_eq!(combined_score(50.0, &[], RobustScore::Mean), 50.0);
    }

    #[test]
    fn turning_counts_signed_heading_change() {
        let quarter: Vec<[f64; 3]> = (0..20)
            .map(|i| {
                let a = PI / 2.0 * i as f64 / 19.0;
                [a.sin(), 1.0 - a.cos(), 0.0]
            })
            .collect();
        let t = turning_rad(&state_of(&quarter), 0);
        assert!((t - PI / 2.0).abs() < 0.1, "{t}");
    }
}
