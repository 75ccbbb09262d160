//! The knot verdict holds whichever way the rope is closed, and a pull tells a knot from a tangle.
//!
//! `data/lift_overhead_knots.json` holds the final states of the knot task's demonstrations
//! (seeds 1–3) as a planner tied them when its goal was a trefoil under the lift-overhead closure
//! alone: a strand draped over the clamp (seeds 1 and 2) and the free end resting inside the loop
//! (seed 3). They are the states a single-closure verdict is gamed by.

use ropeline_eval::demonstrator::DemoConfig;
use ropeline_eval::demonstrator::hand_knot::demonstrate_knot;
use ropeline_eval::knot::closure::{UP, random_directions};
use ropeline_eval::knot::verdict::{CLOSURE_SEED, STOCHASTIC_CLOSURES, trefoil_share};
use ropeline_eval::knot::{Closure, PullConfig, analyse_polyline, polyline, pull_check_state, verdict};
use ropeline_sim::{RopeState, SimConfig};

#[derive(serde::Deserialize)]
struct Fixture {
    seed: u64,
    final_state: RopeState,
}

fn lift_overhead_knots() -> Vec<Fixture> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lift_overhead_knots.json");
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn knots_that_pass_only_the_lift_overhead_closure_are_not_tied() {
    let fixtures = lift_overhead_knots();
    assert_eq!(fixtures.len(), 3);
    for f in &fixtures {
        let points = polyline(&f.final_state);
        // What the fixture claims: lifting both ends overhead makes it a trefoil.
        assert!(
            analyse_polyline(&points, Closure::FarPoint(UP)).is_overhand(),
            "seed {}: the fixture is not a lift-overhead trefoil",
            f.seed
        );
        let v = verdict(&f.final_state);
        eprintln!(
            "seed {}: clamp {:?}, stochastic {}/{}",
            f.seed, v.clamp.determinant, v.stochastic.trefoils, v.stochastic.closures
        );
        assert!(!v.is_tied(), "seed {}: {v:?}", f.seed);
    }
}

#[test]
fn knots_that_pass_only_the_lift_overhead_closure_come_undone_when_pulled() {
    let sim = SimConfig::default();
    for f in &lift_overhead_knots() {
        let check = pull_check_state(&sim, &f.final_state, &PullConfig::default()).unwrap();
        eprintln!(
            "seed {}: end to end {:.3} → {:.3} m of {:.3}, share after {}/{}",
            f.seed,
            check.end_to_end_before_m,
            check.end_to_end_after_m,
            check.rope_length_m,
            check.after.stochastic.trefoils,
            check.after.stochastic.closures
        );
        assert!(!check.held, "seed {}: {check:?}", f.seed);
    }
}

#[test]
fn hand_arranged_knots_are_trefoils_by_every_closure_and_hold_when_pulled() {
    let cfg = DemoConfig::default();
    for seed in 1..=3 {
        let demo = demonstrate_knot(seed, &cfg).unwrap();
        let knot = demo.states.last().unwrap();
        let v = verdict(knot);
        assert!(v.is_tied(), "seed {seed}: {v:?}");
        assert!(v.stochastic.fraction() >= 0.9, "seed {seed}: {v:?}");

        // The control: the simulated rope holds a knot under the pull, so the pull can tell.
        let pulled = pull_check_state(&cfg.sim, knot, &PullConfig::default()).unwrap();
        eprintln!(
            "seed {seed}: share {}/{} → {}/{}, end to end {:.3} → {:.3} m",
            v.stochastic.trefoils,
            v.stochastic.closures,
            pulled.after.stochastic.trefoils,
            pulled.after.stochastic.closures,
            pulled.end_to_end_before_m,
            pulled.end_to_end_after_m
        );
        assert!(pulled.held, "seed {seed}: {pulled:?}");
        // A tightened overhand knot is a trefoil, by both closures.
        assert!(pulled.after.is_tied(), "seed {seed}: {:?}", pulled.after);
        assert!(
            pulled.end_to_end_after_m > pulled.end_to_end_before_m,
            "the pull drew the end out"
        );
    }
}

#[test]
fn a_share_of_random_closures_is_reproducible_for_a_seed() {
    let cfg = DemoConfig::default();
    let knot = polyline(demonstrate_knot(1, &cfg).unwrap().states.last().unwrap());
    let a = trefoil_share(&knot, STOCHASTIC_CLOSURES, CLOSURE_SEED);
    assert_eq!(a, trefoil_share(&knot, STOCHASTIC_CLOSURES, CLOSURE_SEED));
    assert_eq!(a.closures, STOCHASTIC_CLOSURES);
    assert_eq!(random_directions(5, 7), random_directions(5, 7));
    assert_ne!(random_directions(5, 7), random_directions(5, 8));
    // A straight rope is the unknot under every closure.
    let straight: Vec<[f64; 3]> = (0..30).map(|i| [0.025 * f64::from(i), 0.0, 0.0065]).collect();
    assert_eq!(trefoil_share(&straight, STOCHASTIC_CLOSURES, CLOSURE_SEED).trefoils, 0);
    assert!(!analyse_polyline(&straight, Closure::Clamp).is_knotted);
}
