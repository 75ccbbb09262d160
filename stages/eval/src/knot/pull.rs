//! The physical check of a tied knot: pull the free end away from the clamp in the simulator and
//! see whether the knot jams.
//!
//! A closure-independent trefoil can still be a loose arrangement that a pull slides apart (a strand
//! merely laid across the end). A knot does not: pulled, it tightens and holds, the rope stays
//! short of its length, and it is still a trefoil under nearly every closure. The pull is
//! [`RopeWorld::pull_free_end`]: the gripper takes the free end itself and drags it, at its own
//! height (not lifted: a lift would thread an end resting inside a loop through it),
//! [`PullConfig::distance_m`] straight away from the clamp at the gripper's speed (0.3 m/s by
//! default: two physics steps per millimetre), then lets go and the rope settles.

use ropeline_sim::{RopeState, RopeWorld, SimConfig, SimError};
use serde::{Deserialize, Serialize};

use super::verdict::{ClosureShare, KnotVerdict, verdict};

/// How the pull check pulls and what counts as holding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PullConfig {
    /// How far the free end is drawn away from the clamp, metres (the primitive's longest move).
    pub distance_m: f64,
    /// The knot holds only if the ends are then closer than this share of the rope's length.
    pub max_end_to_end_fraction: f64,
    /// The knot holds only if the pulled rope is a trefoil in at least this share of the
    /// stochastic closures.
    pub min_trefoil_share: f64,
}

impl Default for PullConfig {
    fn default() -> Self {
        Self {
            distance_m: 0.15,
            max_end_to_end_fraction: 0.9,
            min_trefoil_share: 0.9,
        }
    }
}

/// What one pull did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PullCheck {
    pub distance_m: f64,
    /// The rope's length (segments times segment length), metres.
    pub rope_length_m: f64,
    /// Distance between the first and last segment centres before and after the pull, metres.
    pub end_to_end_before_m: f64,
    pub end_to_end_after_m: f64,
    /// The verdict on the pulled rope.
    pub after: KnotVerdict,
    /// Whether the free end slipped out of the gripper during the pull (the knot resisted hard).
    pub slipped: bool,
    /// The knot held: the ends stayed short of the rope's length and the pulled rope is a trefoil
    /// in enough closures (see [`PullConfig`]).
    pub held: bool,
    /// The rope after the pull, clamped end first.
    pub state_after: RopeState,
}

impl PullCheck {
    fn judge(before: &RopeState, outcome_slipped: bool, after_state: RopeState, cfg: &PullConfig) -> Self {
        let rope_length_m = before.segments.len() as f64 * before.segment_length_m;
        let after = verdict(&after_state);
        let end_to_end_after_m = after_state.end_to_end_m();
        let held = end_to_end_after_m < cfg.max_end_to_end_fraction * rope_length_m
            && after.stochastic.fraction() >= cfg.min_trefoil_share;
        Self {
            distance_m: cfg.distance_m,
            rope_length_m,
            end_to_end_before_m: before.end_to_end_m(),
            end_to_end_after_m,
            after,
            slipped: outcome_slipped,
            held,
            state_after: after_state,
        }
    }

    /// The stochastic closures' share after the pull.
    pub fn share_after(&self) -> ClosureShare {
        self.after.stochastic
    }
}

/// Pulls the free end of a copy of `world` (the world itself is not moved).
pub fn pull_check(world: &RopeWorld, cfg: &PullConfig) -> Result<PullCheck, SimError> {
    let before = world.rope_state();
    let mut copy = world.clone();
    let outcome = copy.pull_free_end(cfg.distance_m)?;
    Ok(PullCheck::judge(&before, outcome.slipped, copy.rope_state(), cfg))
}

/// Sets a fresh simulator of `sim` to `state` (which lets it settle, as a rope at rest already is)
/// and pulls its free end: the check for a rope state that came from elsewhere (a robot node).
pub fn pull_check_state(sim: &SimConfig, state: &RopeState, cfg: &PullConfig) -> Result<PullCheck, SimError> {
    let mut world = RopeWorld::new(sim.clone(), 0)?;
    world.set_rope_state(state)?;
    pull_check(&world, cfg)
}
