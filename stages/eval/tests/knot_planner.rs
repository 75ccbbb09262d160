//! The knot planner ties an overhand knot in the real simulator with the robot's own primitive:
//! every move of the rope goes through `RopeWorld::execute`, no state is set after the start.

use ropeline_eval::demonstrator::knot_planner::{
    KnotPlanConfig, holds_a_knot, knot_progress, replay_actions, tie_overhand_knot,
};
use ropeline_eval::demonstrator::perturb_state;
use ropeline_eval::knot::{analyse, has_overhand_knot};
use ropeline_schemas::action::{MAX_LENGTH_M, MIN_LENGTH_M};
use ropeline_sim::{RopeWorld, SimConfig};

fn straight_world() -> RopeWorld {
    let mut sim = SimConfig::default();
    sim.rope.initial_bend_std_rad = 0.0;
    RopeWorld::new(sim, 0).unwrap()
}

#[test]
fn the_planner_ties_an_overhand_knot_from_the_straight_rope_through_execute_only() {
    let cfg = KnotPlanConfig::default();
    let mut world = straight_world();
    assert!(!has_overhand_knot(&world.rope_state()), "the start is not knotted");
    let attempt = tie_overhand_knot(&mut world, &cfg).unwrap();
    let reports: Vec<_> = attempt.states.iter().map(analyse).collect();
    for (t, (r, s)) in reports.iter().zip(&attempt.states).enumerate() {
        eprintln!("step {t}: progress {:.1} {r:?}", knot_progress(s));
    }
    assert!(
        attempt.tied,
        "not tied after {} actions: {reports:?}",
        attempt.actions.len()
    );
    assert!(attempt.actions.len() <= 10, "{} actions", attempt.actions.len());
    assert_eq!(attempt.states.len(), attempt.actions.len() + 1);
    for a in &attempt.actions {
        assert!(
            world.image_size().contains(a.pick()),
            "pick {:?} outside the image",
            a.pick()
        );
        assert!((MIN_LENGTH_M..=MAX_LENGTH_M).contains(&a.length_m()));
    }
    assert!(has_overhand_knot(&world.rope_state()));
    assert!(holds_a_knot(&world), "the planner's knot jams when pulled");

    // The same actions on a fresh world, through execute alone, tie the same knot: nothing but
    // the primitive moved the rope.
    let mut fresh = straight_world();
    for a in &attempt.actions {
        fresh.execute(a).unwrap();
    }
    assert_eq!(fresh.rope_state(), world.rope_state());
    assert!(has_overhand_knot(&fresh.rope_state()));
}

#[test]
fn the_planner_closed_loop_ties_the_knot_from_a_perturbed_start() {
    let cfg = KnotPlanConfig::closed_loop();
    let straight = straight_world().rope_state();
    let start = perturb_state(&straight, 1001, 0.005);
    let mut world = straight_world();
    world.set_rope_state(&start).unwrap();
    let attempt = tie_overhand_knot(&mut world, &cfg).unwrap();
    assert!(attempt.tied, "not tied: {:?}", attempt.states.last().map(analyse));
    assert!(attempt.actions.len() <= 10);
    // Replaying those actions open loop from the same start reproduces it exactly.
    let mut again = straight_world();
    again.set_rope_state(&start).unwrap();
    assert!(replay_actions(&mut again, &attempt.actions));
}
