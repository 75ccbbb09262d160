//! End to end: an overhand knot placed in the real simulator stays an overhand knot, for the
//! detector, once the rope has settled under gravity on the table.

use ropeline_eval::demonstrator::hand_knot::trefoil_rope;
use ropeline_eval::knot::analyse;
use ropeline_sim::{RopeState, RopeWorld, SegmentPose, SimConfig};

#[test]
fn an_overhand_knot_placed_in_the_simulator_is_still_detected_after_settling() {
    let config = SimConfig::default();
    let rope = &config.rope;
    let (n, seg, radius) = (rope.segments, rope.segment_length_m(), rope.radius_m);
    let clamp = &config.table.clamp;
    assert_eq!(
        clamp.direction_rad, 0.0,
        "the construction assumes the rope leaves the clamp along +x"
    );
    let origin = [clamp.x_m + seg / 2.0, clamp.y_m, radius];
    let segments: Vec<SegmentPose> = trefoil_rope(n, seg, radius)
        .into_iter()
        .map(|p| SegmentPose {
            x: origin[0] + p[0],
            y: origin[1] + p[1],
            z: origin[2] + p[2],
            orientation: None,
        })
        .collect();
    let placed = RopeState {
        segments,
        radius_m: radius,
        segment_length_m: seg,
    };
    let before = analyse(&placed);
    assert!(before.is_overhand(), "as constructed: {before:?}");

    let mut world = RopeWorld::new(config, 0).unwrap();
    world.set_rope_state(&placed).unwrap();
    world.advance_idle(5_000_000_000);
    let settled = world.rope_state();
    let top = settled.segments.iter().map(|s| s.z).fold(f64::NEG_INFINITY, f64::max);
    let placed_top = placed.segments.iter().map(|s| s.z).fold(f64::NEG_INFINITY, f64::max);
    assert!(top < placed_top, "the rope should have sagged: {top} vs {placed_top}");
    let after = analyse(&settled);
    assert!(after.is_overhand(), "after settling: {after:?}");
    eprintln!("placed: {before:?}\nsettled: {after:?} (top {top:.4} m, was {placed_top:.4} m)");
}
