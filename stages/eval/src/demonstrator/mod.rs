//! The scripted demonstrator: it plays the human in the simulator, knowing the true rope state,
//! and gives each demonstration as images (what a person shows the robot) with the true states
//! and actions beside them (for evaluation only).
//!
//! - [`shapes`]: "L", "S" and "W" from a straight rope, a one-step lookahead over a candidate grid
//!   that chooses by outcome, so it shares no rule with any method;
//! - [`knot_planner`]: the knot task, an overhand knot tied with the robot's own actions (also
//!   the knot ceilings' planner);
//! - [`hand_knot`]: an extra, an overhand knot arranged by hand through keyframe states (images
//!   and states, no actions);
//! - [`demonstration`]: what they all make and are configured with, and [`perturb`]: the seeded
//!   start a person's reset leaves, which the evaluation's repeats start from too.
//!
//! [`demonstrate`] is the one entry point; it lives here, above the three demonstrators, so that
//! none of them needs another. Seeds above [`TUNING_SEEDS`] are held out. Reading and writing
//! demonstration folders is [`crate::folders`].

use ropeline_sim::RopeWorld;

pub mod demonstration;
pub mod hand_knot;
pub mod knot_planner;
pub mod perturb;
pub mod shapes;

pub use demonstration::{CandidateGrid, DemoConfig, DemoError, Demonstration, Shape, TUNING_SEEDS};
pub use perturb::perturb_state;

use hand_knot::demonstrate_knot;
use knot_planner::{KnotPlanConfig, tie_overhand_knot};
use shapes::demonstrate_shape;

/// The knot demonstration's start: the straight rope moved by at most this much (seeded), so that
/// two seeds give two different demonstrations.
pub const KNOT_START_PERTURBATION_M: f64 = 0.005;

/// Starts tried for one knot demonstration: the seed's own perturbation of the straight rope, then
/// perturbations drawn from seeds derived from it. A knot that holds when pulled is not reached
/// from every start within the planner's budget; a person showing the knot would lay the rope
/// again and retie it, and so does the demonstrator.
pub const KNOT_START_TRIES: u64 = 4;

/// The perturbation seed of the knot demonstration's `attempt`-th start (0: the seed itself).
fn knot_start_seed(seed: u64, attempt: u64) -> u64 {
    if attempt == 0 {
        seed
    } else {
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(attempt)
    }
}

/// Plays the human: a demonstration of `shape` from a straight (or, for the knot, gently
/// perturbed) rope, varied by `seed`.
pub fn demonstrate(shape: Shape, seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    match shape {
        Shape::OverhandKnot => demonstrate_overhand_knot(seed, cfg, &KnotPlanConfig::default()),
        Shape::HandArrangedKnot => demonstrate_knot(seed, cfg),
        _ => demonstrate_shape(shape, seed, cfg),
    }
}

/// The knot task's demonstration: the knot planner ties an overhand knot that holds when pulled
/// through the robot's execute path alone, from the straight rope perturbed by `seed` (or, where
/// no such knot is reached from there, from up to [`KNOT_START_TRIES`] − 1 other seeded
/// perturbations); one image per action.
pub fn demonstrate_overhand_knot(
    seed: u64,
    cfg: &DemoConfig,
    plan: &KnotPlanConfig,
) -> Result<Demonstration, DemoError> {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let straight = RopeWorld::new(sim, seed)?;
    let mut last_actions = 0;
    for attempt in 0..KNOT_START_TRIES {
        let mut world = straight.clone();
        let start = perturb_state(
            &world.rope_state(),
            knot_start_seed(seed, attempt),
            KNOT_START_PERTURBATION_M,
        );
        world.set_rope_state(&start)?;
        let camera = world.clone();
        let tied = tie_overhand_knot(&mut world, plan).map_err(|e| DemoError::KnotPlan(e.to_string()))?;
        if tied.tied {
            return photographed(seed, start, camera, tied.actions);
        }
        last_actions = tied.actions.len();
    }
    Err(DemoError::KnotNotTied {
        seed,
        actions: last_actions,
    })
}

/// The demonstration of a tied attempt: its actions run again on an exact copy of the start and
/// photographed after each.
fn photographed(
    seed: u64,
    start: ropeline_sim::RopeState,
    mut camera: RopeWorld,
    actions: Vec<ropeline_schemas::Action>,
) -> Result<Demonstration, DemoError> {
    let image_size = camera.image_size();
    // The planner does not render: run its actions again on an exact copy of the start (the
    // simulator is deterministic, so this passes through the same states) and photograph each.
    let mut images = vec![camera.render().rgb];
    // The state the start was set to: a robot reset to it starts where the demonstration did.
    let mut states = vec![start];
    for action in &actions {
        camera.execute(action)?;
        images.push(camera.render().rgb);
        states.push(camera.rope_state());
    }
    Ok(Demonstration {
        id: format!("sim-{}-{seed}", Shape::OverhandKnot.name()),
        shape: Shape::OverhandKnot,
        seed,
        image_size,
        images,
        states,
        actions,
        target: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use ropeline_sim::SimConfig;

    use super::*;
    use crate::demonstrator::shapes::target_shape;

    fn cfg() -> DemoConfig {
        DemoConfig::default()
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
}
