use std::f64::consts::{PI, TAU};

use proptest::prelude::*;
use ropeline_sim::{RopeState, SegmentPose};

use super::*;
use crate::knot::has_overhand_knot;

const RADIUS: f64 = 0.0065;
const SEGMENT: f64 = 0.025;

fn rope(points: &[[f64; 3]]) -> RopeState {
    RopeState {
        segments: points
            .iter()
            .map(|&[x, y, z]| SegmentPose {
                x,
                y,
                z,
                orientation: None,
            })
            .collect(),
        radius_m: RADIUS,
        segment_length_m: SEGMENT,
    }
}

/// Points at equal 3D arc-length steps of `spacing` along a densely sampled path, from its start.
fn resample(dense: &[[f64; 3]], spacing: f64) -> Vec<[f64; 3]> {
    let mut out = vec![dense[0]];
    let mut to_next = spacing;
    for w in dense.windows(2) {
        let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let mut along = 0.0;
        while len - along >= to_next {
            along += to_next;
            let f = along / len;
            out.push([w[0][0] + f * d[0], w[0][1] + f * d[1], w[0][2] + f * d[2]]);
            to_next = spacing;
        }
        to_next -= len - along;
    }
    out
}

/// A path through corner points, each straight piece cut into many short steps.
fn densify(corners: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for w in corners.windows(2) {
        for k in 0..200 {
            let f = k as f64 / 200.0;
            out.push([0, 1, 2].map(|i| w[0][i] + f * (w[1][i] - w[0][i])));
        }
    }
    out.push(*corners.last().unwrap());
    out
}

fn sample(f: impl Fn(f64) -> [f64; 3], t0: f64, t1: f64) -> Vec<[f64; 3]> {
    (0..=20_000).map(|k| f(t0 + (t1 - t0) * k as f64 / 20_000.0)).collect()
}

fn trefoil(t: f64) -> [f64; 3] {
    [
        t.sin() + 2.0 * (2.0 * t).sin(),
        t.cos() - 2.0 * (2.0 * t).cos(),
        -(3.0 * t).sin(),
    ]
}

/// The trefoil opened at `t0` into an open rope of `n` segments of the simulator's length, spaced
/// evenly around the closed curve (the missing piece between the ends is one segment long), lying
/// on the table.
fn open_trefoil(n: usize, t0: f64) -> Vec<[f64; 3]> {
    let dense = sample(trefoil, t0, t0 + TAU);
    let length: f64 = dense.windows(2).map(|w| dist(w[0], w[1])).sum();
    let mut points = resample(&dense, length / n as f64);
    points.truncate(n);
    let scale = SEGMENT / (length / n as f64);
    let z_min = points.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
    points
        .iter()
        .map(|p| [scale * p[0], scale * p[1], scale * (p[2] - z_min) + RADIUS])
        .collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn top(points: &[[f64; 3]]) -> f64 {
    points.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max)
}

/// The report, after checking the diagram is well formed and that the reduction kept the knot.
/// The rope's own diagram is read through the overhead closure, which adds no crossing.
fn checked(points: &[[f64; 3]]) -> KnotReport {
    let report = overhead(points);
    let diagram = Diagram::of_open_polyline(points, Closure::Overhead).unwrap();
    well_formed(&diagram);
    let reduced = diagram.reduced();
    well_formed(&reduced);
    assert_eq!(
        reduced.determinant(),
        diagram.determinant(),
        "reduction changed the knot"
    );
    report
}

fn overhead(points: &[[f64; 3]]) -> KnotReport {
    analyse_polyline(points, Closure::Overhead)
}

fn well_formed(d: &Diagram) {
    assert_eq!(d.code.len(), 2 * d.signs.len());
    for c in 0..d.signs.len() {
        let visits: Vec<_> = d.code.iter().filter(|v| v.crossing == c).collect();
        assert_eq!(visits.len(), 2);
        assert_ne!(visits[0].over, visits[1].over);
    }
}

fn assert_unknotted(r: &KnotReport) {
    assert_eq!(r.determinant, Some(1), "{r:?}");
    assert!(!r.is_knotted && !r.is_overhand(), "{r:?}");
}

fn assert_overhand(r: &KnotReport) {
    assert_eq!(r.determinant, Some(3), "{r:?}");
    assert!(r.is_knotted && r.is_overhand(), "{r:?}");
}

#[test]
fn straight_rope_is_unknotted() {
    let points: Vec<_> = (0..30).map(|i| [-0.37 + SEGMENT * i as f64, 0.0, RADIUS]).collect();
    let r = checked(&points);
    assert_eq!(r.crossings, 0);
    assert_unknotted(&r);
    assert!(!has_overhand_knot(&rope(&points)));
}

#[test]
fn a_kink_is_one_crossing_and_unknotted() {
    // A prolate cycloid over one period: one loop, crossing itself once.
    for rising in [true, false] {
        let dense = sample(
            |t| {
                let h = if rising { t + PI } else { PI - t };
                [0.05 * t - 0.08 * t.sin(), -0.08 * t.cos(), RADIUS + 0.005 * h]
            },
            -PI,
            PI,
        );
        let points = resample(&dense, SEGMENT);
        assert!((20..40).contains(&points.len()), "{}", points.len());
        let r = checked(&points);
        assert_eq!(r.crossings, 1, "{r:?}");
        assert_eq!(r.reduced_crossings, 0);
        assert_unknotted(&r);
    }
}

/// Along y = 0 to the right, back along y = 0.08, then a finger down across the first strand and up
/// across it again, ending at `end_y`; `finger_z` is the finger's height at its first and second
/// crossing (the second also where it crosses the return strand, if it reaches it).
fn finger(finger_z: [f64; 2], end_y: f64) -> Vec<[f64; 3]> {
    let low = RADIUS;
    let corners = [
        [0.0, 0.0, low],
        [0.35, 0.0, low],
        [0.35, 0.08, low],
        [0.1, 0.08, finger_z[0]],
        [0.1, -0.08, finger_z[0]],
        [0.2, -0.08, finger_z[1]],
        [0.2, end_y, finger_z[1]],
    ];
    resample(&densify(&corners), SEGMENT)
}

#[test]
fn a_strand_lying_across_another_is_removed_by_reidemeister_two() {
    let points = finger([3.0 * RADIUS, 3.0 * RADIUS], 0.04);
    let r = checked(&points);
    assert!(r.crossings >= 2, "{r:?}");
    assert_eq!(r.reduced_crossings, 0, "{r:?}");
    assert_unknotted(&r);
}

#[test]
fn an_overhand_knot_tied_by_hand_is_detected() {
    // The end goes over the loop's first strand, back under it, and ends inside the loop: lifting the
    // ends takes it over the loop's return strand. Over, under, over: the overhand knot.
    let points = finger([3.0 * RADIUS, -3.0 * RADIUS], 0.04);
    let r = checked(&points);
    assert_eq!(r.reduced_crossings, 3, "{r:?}");
    assert_overhand(&r);
}

#[test]
fn a_strand_woven_over_then_under_twice_is_unknotted() {
    // As above, but the end carries on under the return strand and out of the loop: over, under,
    // under. Not a bigon the reduction can see at once, and no knot.
    let points = finger([3.0 * RADIUS, -3.0 * RADIUS], 0.16);
    let r = checked(&points);
    assert!(r.crossings >= 3, "{r:?}");
    assert_unknotted(&r);
}

#[test]
fn a_coil_lying_on_itself_is_unknotted() {
    // Three turns of a circle drifting sideways, so each turn crosses the others; every later turn
    // lies on top of the earlier ones (or, reversed, beneath them).
    for rising in [true, false] {
        let dense = sample(
            |t| {
                let h = if rising { t } else { 3.0 * TAU - t };
                [0.05 * t.cos() + 0.006 * t, 0.05 * t.sin(), RADIUS + 0.002 * h]
            },
            0.0,
            3.0 * TAU,
        );
        let points = resample(&dense, SEGMENT);
        assert!(points.len() <= 45, "{}", points.len());
        let r = checked(&points);
        assert!(r.crossings >= 6, "{r:?}");
        assert_unknotted(&r);
    }
}

#[test]
fn the_trefoils_shadow_with_ascending_heights_is_unknotted() {
    // The trefoil's projection, but the rope only ever rises along its length.
    let mut points = open_trefoil(30, PI / 2.0);
    for (i, p) in points.iter_mut().enumerate() {
        p[2] = RADIUS + 0.002 * i as f64;
    }
    let r = checked(&points);
    assert!(r.crossings >= 3, "{r:?}");
    assert_unknotted(&r);
}

#[test]
fn an_overhand_knot_is_detected_at_the_simulators_segment_counts() {
    for n in 30..=40 {
        let points = open_trefoil(n, PI / 2.0);
        let r = checked(&points);
        assert_eq!(r.crossings, 3, "n = {n}: {r:?}");
        assert_eq!(r.reduced_crossings, 3, "n = {n}: {r:?}");
        assert_eq!(r.reduced_writhe.abs(), 3, "n = {n}: {r:?}");
        assert_overhand(&r);
        assert!(has_overhand_knot(&rope(&points)));
    }
}

#[test]
fn an_overhand_knot_is_detected_wherever_the_rope_is_opened_on_top() {
    // Opened at each of the three highest points: the missing piece is on top, so the closure above
    // restores the same knot.
    for k in 0..3 {
        let points = open_trefoil(32, PI / 2.0 + k as f64 * TAU / 3.0);
        assert_overhand(&checked(&points));
    }
}

#[test]
fn the_mirror_overhand_knot_is_detected_with_the_opposite_handedness() {
    let points = open_trefoil(30, PI / 2.0);
    let mirrored: Vec<_> = points.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    let (r, m) = (checked(&points), checked(&mirrored));
    assert_overhand(&m);
    assert_eq!(m.reduced_writhe, -r.reduced_writhe);
    // Turned upside down is the mirror image too.
    let flipped: Vec<_> = points.iter().map(|p| [p[0], p[1], -p[2]]).collect();
    let f = checked(&flipped);
    assert_overhand(&f);
    assert_eq!(f.reduced_writhe, -r.reduced_writhe);
}

#[test]
fn an_overhand_knot_with_a_kink_in_its_tail_is_detected() {
    let knot = open_trefoil(30, PI / 2.0);
    let end = *knot.last().unwrap();
    let high = top(&knot) + 2.0 * RADIUS;
    // The free end rises above the knot and runs on with a loop in it (a prolate cycloid).
    let tail = sample(
        |t| {
            [
                end[0] + 0.02 * t - 0.05 * t.sin(),
                end[1] + 0.05 * (1.0 - t.cos()),
                high + 0.002 * t,
            ]
        },
        0.0,
        TAU,
    );
    let mut points = knot.clone();
    points.extend(resample(&tail, SEGMENT).into_iter().skip(1));
    let r = checked(&points);
    assert!(r.crossings > 3, "{r:?}");
    assert_eq!(r.reduced_crossings, 3, "{r:?}");
    assert_overhand(&r);
}

#[test]
fn an_opened_overhand_knot_with_its_ends_pulled_far_apart_is_detected() {
    let knot = open_trefoil(30, PI / 2.0);
    let (first, last) = (knot[0], *knot.last().unwrap());
    let high = top(&knot) + 2.0 * RADIUS;
    // Each end leaves the knot above it, then drops to the table outside the knot and runs 1 m out,
    // the two ends in opposite directions (the straight line between them crosses the knot).
    let tail = |from: [f64; 3], dir: f64| {
        densify(&[
            from,
            [from[0], from[1], high],
            [from[0] + dir * 0.15, from[1], high],
            [from[0] + dir * 0.2, from[1], RADIUS],
            [from[0] + dir * 1.2, from[1], RADIUS],
        ])
    };
    let mut start = resample(&tail(first, -1.0), SEGMENT);
    start.reverse();
    let mut points = start;
    points.extend(knot.iter().skip(1));
    points.extend(resample(&tail(last, 1.0), SEGMENT).into_iter().skip(1));
    assert!(dist(points[0], *points.last().unwrap()) > 2.0);
    let r = checked(&points);
    assert_eq!(r.reduced_crossings, 3, "{r:?}");
    assert_overhand(&r);
}

#[test]
fn degenerate_ropes_are_unknotted_without_panicking() {
    let cases: Vec<Vec<[f64; 3]>> = vec![
        vec![],
        vec![[0.0, 0.0, 0.0]],
        vec![[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        vec![[0.1, 0.2, 0.0]; 30],
        (0..30).map(|i| [0.0, 0.0, i as f64 * 0.01]).collect(),
        vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 1.0],
        ],
    ];
    for points in &cases {
        let r = overhead(points);
        assert!(!r.is_knotted && !r.is_overhand(), "{points:?}: {r:?}");
    }
    let mut knot = open_trefoil(30, PI / 2.0);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        knot[7][1] = bad;
        let r = overhead(&knot);
        assert_eq!(r.determinant, None);
        assert!(!r.is_knotted);
        assert!(!has_overhand_knot(&rope(&knot)));
    }
}

#[test]
fn the_determinant_of_known_gauss_codes() {
    let code = |visits: &[(usize, bool)], signs: &[i8]| Diagram {
        code: visits
            .iter()
            .map(|&(crossing, over)| Visit { crossing, over })
            .collect(),
        signs: signs.to_vec(),
    };
    // Trefoil: O1 U2 O3 U1 O2 U3.
    let t = code(
        &[(0, true), (1, false), (2, true), (0, false), (1, true), (2, false)],
        &[1, 1, 1],
    );
    assert_eq!(t.determinant().exact, Some(3));
    assert_eq!(t.reduced(), t);
    // Figure-eight: O1 U2 O3 U4 O2 U1 O4 U3.
    let e = code(
        &[
            (0, true),
            (1, false),
            (2, true),
            (3, false),
            (1, true),
            (0, false),
            (3, true),
            (2, false),
        ],
        &[1, 1, -1, -1],
    );
    assert_eq!(e.determinant().exact, Some(5));
    assert!(e.determinant().knotted);
    // A kink and a bigon reduce away.
    let k = code(&[(0, true), (0, false)], &[1]);
    assert_eq!(k.reduced().crossing_count(), 0);
    let b = code(&[(0, true), (1, true), (1, false), (0, false)], &[1, -1]);
    assert_eq!(b.reduced().crossing_count(), 0);
    // Same pattern with equal signs is not a Reidemeister II bigon and is kept.
    let same = code(&[(0, true), (1, true), (0, false), (1, false)], &[1, 1]);
    assert_eq!(same.reduced().crossing_count(), 2);
}

fn polyline(max_len: usize) -> impl Strategy<Value = Vec<[f64; 3]>> {
    prop::collection::vec(prop::array::uniform3(-0.2f64..0.2), 0..max_len)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn random_ropes_never_panic(mut points in polyline(50), bad in prop::option::of((0usize..50, 0usize..3))) {
        if let Some((i, k)) = bad.filter(|(i, _)| *i < points.len()) {
            points[i][k] = f64::NAN;
        }
        let r = overhead(&points);
        prop_assert!(r.reduced_crossings <= r.crossings);
        if bad.is_some_and(|(i, _)| i < points.len()) {
            prop_assert!(!r.is_knotted);
        }
    }

    /// On generic random curves: the determinant is odd (as every knot's is), unchanged by the
    /// reduction, by mirroring, by turning and moving the rope in the plane, and by reversing it.
    #[test]
    fn the_determinant_is_an_invariant(points in polyline(16), angle in 0.0..TAU, shift in prop::array::uniform2(-1.0f64..1.0)) {
        let diagram = Diagram::of_open_polyline(&points, Closure::Overhead).unwrap();
        let det = diagram.determinant();
        prop_assert_eq!(det.exact.unwrap() % 2, 1);
        prop_assert_eq!(diagram.reduced().determinant(), det);
        let (s, c) = angle.sin_cos();
        let moved: Vec<_> =
            points.iter().map(|p| [c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1], p[2]]).collect();
        let mirrored: Vec<_> = points.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        for closure in [Closure::Overhead, Closure::Clamp] {
            let det = |p: &[[f64; 3]]| analyse_polyline(p, closure).determinant;
            prop_assert_eq!(det(&moved), det(&points));
            prop_assert_eq!(det(&mirrored), det(&points));
        }
        let reversed: Vec<_> = points.iter().rev().copied().collect();
        prop_assert_eq!(overhead(&reversed).determinant, overhead(&points).determinant);
    }
}
