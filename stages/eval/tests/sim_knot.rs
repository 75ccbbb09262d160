//! End to end: an overhand knot placed in the real simulator stays an overhand knot, for the
//! detector, once the rope has settled under gravity on the table.

use std::f64::consts::{PI, TAU};

use ropeline_eval::knot::analyse;
use ropeline_sim::{RopeState, RopeWorld, SegmentPose, SimConfig};

/// The trefoil (x = sin t + 2 sin 2t, y = cos t − 2 cos 2t, over/under from −sin 3t), opened at the
/// tip of an outer lobe (t = π/3, which no strand passes over or under), its heights brought down to
/// the table near the ends, as `n` points spaced `seg` apart along it, clamped end at the origin
/// heading along +x.
fn trefoil_rope(n: usize, seg: f64, radius: f64) -> Vec<[f64; 3]> {
    let t0 = PI / 3.0;
    let xy = |t: f64| [t.sin() + 2.0 * (2.0 * t).sin(), t.cos() - 2.0 * (2.0 * t).cos()];
    let dense = |z_amp: f64| -> Vec<[f64; 3]> {
        (0..=20_000)
            .map(|k| {
                let t = t0 + TAU * k as f64 / 20_000.0;
                let from_end = (t - t0).min(t0 + TAU - t);
                let bump = (from_end / 0.6).min(1.0).powi(2);
                let [x, y] = xy(t);
                [x, y, z_amp * (1.0 - (3.0 * t).sin()) / 2.0 * bump]
            })
            .collect()
    };
    let length = |d: &[[f64; 3]]| -> f64 {
        d.windows(2)
            .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt())
            .sum()
    };
    // Scale so that n segments of `seg` go once around; strands stacked up to 6 radii high.
    let mut scale = seg * n as f64 / length(&dense(0.0));
    let curve = dense(6.0 * radius / scale);
    scale = seg * n as f64 / length(&curve);
    let step = length(&curve) / n as f64;
    let mut points = vec![curve[0]];
    let mut to_next = step;
    for w in curve.windows(2) {
        let d = [0, 1, 2].map(|i| w[1][i] - w[0][i]);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let mut along = 0.0;
        while len - along >= to_next && points.len() < n {
            along += to_next;
            let f = along / len;
            points.push([0, 1, 2].map(|i| w[0][i] + f * d[i]));
            to_next = step;
        }
        to_next -= len - along;
    }
    // Turn the first segment's direction onto +x, the first point to the origin.
    let (p0, p1) = (points[0], points[1]);
    let heading = (p1[1] - p0[1]).atan2(p1[0] - p0[0]);
    let (s, c) = (-heading).sin_cos();
    points
        .iter()
        .map(|p| {
            let (x, y) = (p[0] - p0[0], p[1] - p0[1]);
            [scale * (c * x - s * y), scale * (s * x + c * y), scale * p[2]]
        })
        .collect()
}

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
