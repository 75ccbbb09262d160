//! The demonstrator's one entry point: the drawn shapes from `demo`, the overhand knot tied with
//! the robot's own actions by `knot_plan`, and the hand-arranged knot (an extra) from `knot_demo`
//! (kept apart so that none of those modules needs another).

use ropeline_sim::RopeWorld;

use crate::demo::{DemoConfig, DemoError, Demonstration, Shape, demonstrate_shape, perturb_state};
use crate::knot_demo::demonstrate_knot;
use crate::knot_plan::{KnotPlanConfig, tie_overhand_knot};

/// The knot demonstration's start: the straight rope moved by at most this much (seeded), so that
/// two seeds give two different demonstrations.
pub const KNOT_START_PERTURBATION_M: f64 = 0.005;

/// Plays the human: a demonstration of `shape` from a straight (or, for the knot, gently
/// perturbed) rope, varied by `seed`.
pub fn demonstrate(shape: Shape, seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    match shape {
        Shape::OverhandKnot => demonstrate_overhand_knot(seed, cfg, &KnotPlanConfig::default()),
        Shape::HandArrangedKnot => demonstrate_knot(seed, cfg),
        _ => demonstrate_shape(shape, seed, cfg),
    }
}

/// The knot task's demonstration: the knot planner ties an overhand knot through the robot's
/// execute path alone, from the straight rope perturbed by `seed`; one image per action.
pub fn demonstrate_overhand_knot(
    seed: u64,
    cfg: &DemoConfig,
    plan: &KnotPlanConfig,
) -> Result<Demonstration, DemoError> {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let mut world = RopeWorld::new(sim, seed)?;
    let start = perturb_state(&world.rope_state(), seed, KNOT_START_PERTURBATION_M);
    world.set_rope_state(&start)?;
    let image_size = world.image_size();
    let mut camera = world.clone();
    let attempt = tie_overhand_knot(&mut world, plan).map_err(|e| DemoError::KnotPlan(e.to_string()))?;
    if !attempt.tied {
        return Err(DemoError::KnotNotTied {
            seed,
            actions: attempt.actions.len(),
        });
    }
    // The planner does not render: run its actions again on an exact copy of the start (the
    // simulator is deterministic, so this passes through the same states) and photograph each.
    let mut images = vec![camera.render().rgb];
    // The state the start was set to: a robot reset to it starts where the demonstration did.
    let mut states = vec![start];
    for action in &attempt.actions {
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
        actions: attempt.actions,
        target: Vec::new(),
    })
}
