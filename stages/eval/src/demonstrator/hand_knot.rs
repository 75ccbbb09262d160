//! The hand-arranged knot: an EXTRA demonstration, never the knot task. A person ties an overhand
//! knot by hand and photographs it after each step. The knot task itself is tied with the robot's
//! own actions ([`super::knot_planner`]); this one is kept to show what a hand-made knot looks like,
//! and no sequence of the robot's actions is known to follow it (four steps needing about 0.74 m of
//! rope travel against the primitive's 15 cm). Each step is a keyframe rope state set with
//! [`RopeWorld::set_rope_state`] (which lets it settle under gravity, the robot clock standing
//! still) and rendered.
//!
//! The keyframes are built on one curve, the open trefoil of [`trefoil_rope`]: a person lays the
//! rope along the knot's path from the clamp on, the rest of the rope trailing off on top of what
//! is laid, turning back toward the clamp's direction (where the straight rope lay). In order: the
//! straight rope; the first part of the path (a curve, no crossing); the path up to past its first
//! crossing (a loop); the end passed over a second strand (two crossings of the path, the trailing
//! rope on top: still unknotted); the whole path, the end passed under the last strand (the
//! overhand knot, a loose trefoil). Five images, four after the start, like the paper's hand-tied
//! demonstrations. The seed mirrors the arrangement (the knot's handedness), turns it slightly
//! about the clamp and varies how far each step lays the rope, so two seeds give two different
//! demonstrations. The knot is not pulled tighter than the path: the whole rope goes into it.
//!
//! The demonstration has images and true states but NO robot actions
//! ([`Demonstration::actions`] is empty): a person arranged the rope, the robot did not move it.

use std::f64::consts::{PI, TAU};

use ropeline_schemas::TablePoint;
use ropeline_schemas::seeded::SplitMix64;
use ropeline_sim::{RopeState, RopeWorld, SegmentPose, SimConfig};

use super::demonstration::{DemoConfig, DemoError, Demonstration, Shape};
use crate::knot::has_overhand_knot;

/// Points of the dense trefoil curve before resampling: fine enough that chords are arcs.
const DENSE: usize = 20_000;

/// Heights stack strands up to this many rope radii above the table at the crossings.
const CROSSING_RADII: f64 = 6.0;

/// The trefoil (x = sin t + 2 sin 2t, y = cos t − 2 cos 2t, over/under from −sin 3t), opened at the
/// tip of an outer lobe (t = π/3, which no strand passes over or under), its heights brought down to
/// the table near the ends, as `n` points spaced `seg` apart along it, clamped end at the origin
/// heading along +x. Heights are relative to a rope lying on the table.
pub fn trefoil_rope(n: usize, seg: f64, radius: f64) -> Vec<[f64; 3]> {
    resample(&trefoil_curve(n, seg, radius), n, seg)
}

/// The open trefoil in unit coordinates, heights `z_amp` at most.
fn unit_trefoil(z_amp: f64) -> Vec<[f64; 3]> {
    let t0 = PI / 3.0;
    (0..=DENSE)
        .map(|k| {
            let t = t0 + TAU * k as f64 / DENSE as f64;
            // Bring the heights down over the last 0.6 of the parameter at either end, so the
            // ends lie on the table where they meet at the lobe's tip.
            let from_end = (t - t0).min(t0 + TAU - t);
            let bump = (from_end / 0.6).min(1.0).powi(2);
            let (x, y) = (t.sin() + 2.0 * (2.0 * t).sin(), t.cos() - 2.0 * (2.0 * t).cos());
            [x, y, z_amp * (1.0 - (3.0 * t).sin()) / 2.0 * bump]
        })
        .collect()
}

/// The dense open trefoil in metres, `n · seg` long, its first segment heading +x from the origin.
fn trefoil_curve(n: usize, seg: f64, radius: f64) -> Vec<[f64; 3]> {
    let length = seg * n as f64;
    // Scale so that n segments go once around; the heights are set in metres, so scale twice.
    let mut scale = length / arc_length(&unit_trefoil(0.0));
    let curve = unit_trefoil(CROSSING_RADII * radius / scale);
    scale = length / arc_length(&curve);
    let metres: Vec<[f64; 3]> = curve.iter().map(|p| p.map(|c| c * scale)).collect();
    align(&metres, seg)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
}

fn arc_length(curve: &[[f64; 3]]) -> f64 {
    curve.windows(2).map(|w| distance(w[0], w[1])).sum()
}

/// Moves the curve's start to the origin and turns its first chord of length `seg` onto +x (the
/// clamp's direction in the clamp's frame).
fn align(curve: &[[f64; 3]], seg: f64) -> Vec<[f64; 3]> {
    let (Some(&p0), Some(p1)) = (curve.first(), resample(curve, 2, seg).get(1).copied()) else {
        return curve.to_vec();
    };
    let heading = (p1[1] - p0[1]).atan2(p1[0] - p0[0]);
    let (s, c) = (-heading).sin_cos();
    curve
        .iter()
        .map(|p| {
            let (x, y) = (p[0] - p0[0], p[1] - p0[1]);
            [c * x - s * y, s * x + c * y, p[2]]
        })
        .collect()
}

/// At most `n` points spaced `step` apart along the polyline, from its start.
fn resample(curve: &[[f64; 3]], n: usize, step: f64) -> Vec<[f64; 3]> {
    let Some(&first) = curve.first() else { return Vec::new() };
    let mut points = Vec::with_capacity(n);
    if n == 0 {
        return points;
    }
    points.push(first);
    let mut to_next = step;
    for w in curve.windows(2) {
        let len = distance(w[0], w[1]);
        let mut along = 0.0;
        while len - along >= to_next && points.len() < n {
            along += to_next;
            let f = along / len;
            points.push([0, 1, 2].map(|i| w[0][i] + f * (w[1][i] - w[0][i])));
            to_next = step;
        }
        to_next -= len - along;
    }
    points
}

/// How far along the knot's path (fraction of the rope) each hand-arranged step lays the rope,
/// as `(low, high)` ranges the seed picks from. The path's crossings close at fractions 0.56,
/// 0.79 and 0.89 of the rope: 0.24–0.30 is a curve (laid further, the trailing rope turning back
/// would cross it), 0.60–0.66 a loop with one crossing, 0.81–0.86 the end passed over (two
/// crossings), 1 the whole knot.
const STEPS: [(f64, f64); 4] = [(0.24, 0.30), (0.60, 0.66), (0.81, 0.86), (1.0, 1.0)];

/// Radius the trailing rope turns with toward the clamp's direction, metres.
const TAIL_TURN_M: f64 = 0.04;

/// The trailing rope's height over the table, in rope radii: above every laid strand.
const TAIL_RADII: f64 = 8.0;

/// The hand-arranged keyframes after the straight start, in the clamp's frame (u along the
/// clamp's direction, v to its left, heights above a rope lying on the table), `n` points each.
fn keyframes(n: usize, seg: f64, radius: f64, fractions: &[f64]) -> Vec<Vec<[f64; 3]>> {
    let curve = trefoil_curve(n, seg, radius);
    let total = seg * n as f64;
    fractions
        .iter()
        .map(|&f| {
            if f >= 1.0 {
                return trefoil_rope(n, seg, radius);
            }
            resample(&laid_up_to(&curve, f * total, total, TAIL_RADII * radius), n, seg)
        })
        .collect()
}

/// The curve up to arc length `keep`, then the rest of the rope (`total` in all) trailing off on
/// top of it, turning toward +u as a rope pulled from a straight start would.
fn laid_up_to(curve: &[[f64; 3]], keep: f64, total: f64, tail_z: f64) -> Vec<[f64; 3]> {
    let Some(&first) = curve.first() else { return Vec::new() };
    let mut laid = vec![first];
    let mut walked = 0.0;
    for w in curve.windows(2) {
        if walked >= keep {
            break;
        }
        walked += distance(w[0], w[1]);
        laid.push(w[1]);
    }
    // The heading at the cut, from a chord of a few millimetres (the dense curve's steps are tiny).
    let end = laid[laid.len() - 1];
    let back = laid[laid.len().saturating_sub(40)];
    let heading = (end[1] - back[1]).atan2(end[0] - back[0]);
    // A little extra so the last segment centre never falls off the end.
    laid.extend(trailing_tail(end, heading, (total - walked).max(0.0) + 0.05, tail_z));
    laid
}

/// A tail from `from`, leaving along `heading` and turning toward +u with radius [`TAIL_TURN_M`],
/// `length` long in 1 mm steps, rising to `z` over its first 4 cm.
fn trailing_tail(from: [f64; 3], heading: f64, length: f64, z: f64) -> Vec<[f64; 3]> {
    const STEP: f64 = 0.001;
    let steps = (length / STEP).ceil().clamp(0.0, 1e6) as usize;
    let mut angle = heading;
    let mut p = from;
    let mut out = Vec::with_capacity(steps);
    for k in 1..=steps {
        // Turn the shorter way toward 0, no faster than the turning radius allows.
        let turn = (STEP / TAIL_TURN_M).min(angle.abs());
        angle -= turn * angle.signum();
        let rise = (k as f64 * STEP / 0.04).min(1.0);
        p = [
            p[0] + STEP * angle.cos(),
            p[1] + STEP * angle.sin(),
            from[2] + rise * (z - from[2]),
        ];
        out.push(p);
    }
    out
}

/// How the seed varies the arrangement: which hand the knot is tied with (a mirror image is the
/// other-handed trefoil), a small turn about the clamp, and how far each step lays the rope.
struct Variation {
    mirror: bool,
    turn_rad: f64,
    fractions: Vec<f64>,
}

impl Variation {
    fn of_seed(seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed ^ 0x0000_C0FF_EE0F_4A07);
        let mirror = rng.unit() < 0.5;
        let turn_rad = rng.range(-0.12, 0.12);
        let fractions = STEPS.iter().map(|&(lo, hi)| rng.range(lo, hi)).collect();
        Self {
            mirror,
            turn_rad,
            fractions,
        }
    }
}

/// A keyframe in the clamp's frame to a rope state on the table of `sim`: varied, turned onto the
/// clamp's direction and set at the clamped segment's centre, on the table.
fn to_state(points: &[[f64; 3]], sim: &SimConfig, var: &Variation) -> RopeState {
    let rope = &sim.rope;
    let clamp = &sim.table.clamp;
    let seg = rope.segment_length_m();
    let angle = clamp.direction_rad + var.turn_rad;
    let (s, c) = angle.sin_cos();
    // The clamped segment's centre: half a segment out of the clamp along its direction.
    let (sin_d, cos_d) = clamp.direction_rad.sin_cos();
    let origin = [clamp.x_m + 0.5 * seg * cos_d, clamp.y_m + 0.5 * seg * sin_d];
    let segments = points
        .iter()
        .map(|p| {
            let v = if var.mirror { -p[1] } else { p[1] };
            SegmentPose {
                x: origin[0] + c * p[0] - s * v,
                y: origin[1] + s * p[0] + c * v,
                z: rope.radius_m + p[2],
                orientation: None,
            }
        })
        .collect();
    RopeState {
        segments,
        radius_m: rope.radius_m,
        segment_length_m: seg,
    }
}

/// Plays the person tying an overhand knot by hand (see the [module documentation](self)): the
/// straight rope, then each hand-arranged keyframe settled and photographed, varied by `seed`.
/// `actions` is empty; `target` is the knotted rope's settled segment centres. Fails if the
/// simulator refuses a keyframe, or if the knot does not survive settling.
pub fn demonstrate_knot(seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let mut world = RopeWorld::new(sim.clone(), seed)?;
    let image_size = world.image_size();
    let mut images = vec![world.render().rgb];
    let mut states = vec![world.rope_state()];
    let var = Variation::of_seed(seed);
    let (n, seg, radius) = (sim.rope.segments, sim.rope.segment_length_m(), sim.rope.radius_m);
    for frame in keyframes(n, seg, radius, &var.fractions) {
        world.set_rope_state(&to_state(&frame, &sim, &var))?;
        images.push(world.render().rgb);
        states.push(world.rope_state());
    }
    let last = states.last().filter(|s| has_overhand_knot(s));
    let Some(last) = last else {
        return Err(DemoError::KnotUndone(seed));
    };
    let target: Vec<TablePoint> = last.segments.iter().map(SegmentPose::table_point).collect();
    Ok(Demonstration {
        id: format!("sim-{}-{seed}", Shape::HandArrangedKnot.name()),
        shape: Shape::HandArrangedKnot,
        seed,
        image_size,
        images,
        states,
        actions: Vec::new(),
        target,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knot::{Closure, analyse_polyline, verdict_polyline};

    #[test]
    fn the_trefoil_rope_leaves_the_origin_along_x_evenly_spaced() {
        let (n, seg, radius) = (30, 0.025, 0.0065);
        let points = trefoil_rope(n, seg, radius);
        assert_eq!(points.len(), n);
        assert_eq!(points[0], [0.0, 0.0, 0.0]);
        assert!(points[1][1].abs() < 1e-9 && points[1][0] > 0.0);
        for w in points.windows(2) {
            let d = distance(w[0], w[1]);
            assert!(d <= seg + 1e-9 && d > 0.9 * seg, "spacing {d}");
        }
        assert!(verdict_polyline(&points).is_tied());
        assert!(trefoil_rope(0, seg, radius).is_empty());
    }

    #[test]
    fn only_the_last_constructed_keyframe_is_knotted() {
        let (n, seg, radius) = (30, 0.025, 0.0065);
        for seed in 0..16 {
            let var = Variation::of_seed(seed);
            let frames = keyframes(n, seg, radius, &var.fractions);
            let crossings: Vec<usize> = frames
                .iter()
                .map(|f| analyse_polyline(f, Closure::Overhead).crossings)
                .collect();
            assert!(frames.iter().all(|f| f.len() == n), "seed {seed}");
            let (last, before) = frames.split_last().unwrap();
            assert!(verdict_polyline(last).is_tied(), "seed {seed}: {crossings:?}");
            assert!(
                before.iter().all(|f| !analyse_polyline(f, Closure::Clamp).is_knotted),
                "seed {seed}"
            );
            assert!(before.iter().all(|f| !verdict_polyline(f).is_tied()), "seed {seed}");
            eprintln!("seed {seed}: fractions {:?} crossings {crossings:?}", var.fractions);
            assert_eq!(crossings[0], 0, "the curve has no crossing");
            assert_eq!(crossings[1], 1, "the loop has one crossing");
        }
    }
}
