//! Rope arrangements a person might make by hand, as true simulator states.
//!
//! Each shape is a heading per segment (the clamped segment keeps the clamp's direction), walked
//! from the clamped segment's centre one segment length at a time. A loop's later strand is lifted
//! where it passes over the earlier one, so the simulator settles it into a real crossing instead of
//! two strands inside each other. A shape that leaves the camera's view (with a margin) or touches
//! itself where it should not is rejected, and the caller draws new parameters.

use std::f64::consts::PI;
use std::fmt;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use ropeline_sim::{RopeState, SegmentPose, SimConfig};
use serde::{Deserialize, Serialize};

/// The families of goal shapes, used in turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// A gentle arc, turning 36° to 63°.
    Curve,
    /// A straight lead, then a tight half turn back: a C.
    CShape,
    /// A wave to one side and back past the middle: an S lying on its side.
    SShape,
    /// A full loop whose end crosses over its start.
    Loop,
}

impl ShapeKind {
    pub const ALL: [ShapeKind; 4] = [ShapeKind::Curve, ShapeKind::CShape, ShapeKind::SShape, ShapeKind::Loop];

    pub fn name(self) -> &'static str {
        match self {
            ShapeKind::Curve => "curve",
            ShapeKind::CShape => "c_shape",
            ShapeKind::SShape => "s_shape",
            ShapeKind::Loop => "loop",
        }
    }
}

impl fmt::Display for ShapeKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Margin between the rope and the image border, metres.
const VIEW_MARGIN_M: f64 = 0.03;

/// A state of `kind` with parameters drawn from `rng`, starting at `straight`'s clamped segment;
/// `None` when this draw does not fit (the caller draws again).
pub fn arrange(kind: ShapeKind, config: &SimConfig, straight: &RopeState, rng: &mut ChaCha8Rng) -> Option<RopeState> {
    let n = straight.segments.len();
    let first = *straight.segments.first()?;
    let headings = headings(kind, n, config.table.clamp.direction_rad, rng);
    let radius = straight.radius_m;
    let seg = straight.segment_length_m;
    let flat = vec![first.z; n];
    let planar = walk(first, &headings, &flat, seg);
    let crossings = crossings(&planar, radius);
    // Only a loop may cross itself, and a loop must.
    let crosses = !crossings.is_empty();
    if crosses != (kind == ShapeKind::Loop) {
        return None;
    }
    let heights = lifted_heights(n, first.z, radius, &crossings);
    let segments = walk(first, &headings, &heights, seg);
    let state = RopeState {
        segments,
        ..straight.clone()
    };
    (in_view(&state, config) && strands_clear(&state)).then_some(state)
}

/// One heading per segment, radians in the table frame.
fn headings(kind: ShapeKind, n: usize, direction: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let side = if rng.random_range(0.0..1.0) < 0.5 { 1.0 } else { -1.0 };
    let last = (n.max(2) - 1) as f64;
    let profile: Box<dyn Fn(f64) -> f64> = match kind {
        ShapeKind::Curve => {
            let (turn, power) = (rng.random_range(0.2 * PI..0.35 * PI), rng.random_range(0.7..1.5));
            Box::new(move |s: f64| turn * s.powf(power))
        }
        ShapeKind::CShape => {
            let (turn, lead) = (rng.random_range(0.85 * PI..1.1 * PI), rng.random_range(0.3..0.5));
            Box::new(move |s: f64| turn * ((s - lead) / (1.0 - lead)).clamp(0.0, 1.0))
        }
        ShapeKind::SShape => {
            let (amplitude, periods) = (rng.random_range(0.6..1.0), rng.random_range(1.3..1.7));
            Box::new(move |s: f64| amplitude * (2.0 * PI * periods * s).sin())
        }
        ShapeKind::Loop => {
            let lead = rng.random_range(0.15..0.3);
            let span = rng.random_range(0.4..0.5);
            let turn = 2.0 * PI + rng.random_range(0.4..0.8);
            Box::new(move |s: f64| turn * smoothstep(((s - lead) / span).clamp(0.0, 1.0)))
        }
    };
    (0..n).map(|i| direction + side * profile(i as f64 / last)).collect()
}

fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Centres from the first one: each step is one segment long in 3D, along the mean of the two
/// segments' headings, climbing or descending to the given height.
fn walk(first: SegmentPose, headings: &[f64], heights: &[f64], seg: f64) -> Vec<SegmentPose> {
    let mut out = vec![first];
    for i in 1..headings.len() {
        let prev = out[i - 1];
        let dz = heights[i] - prev.z;
        let step = (seg * seg - dz * dz).max(0.0).sqrt();
        let h = 0.5 * (headings[i - 1] + headings[i]);
        out.push(SegmentPose {
            x: prev.x + step * h.cos(),
            y: prev.y + step * h.sin(),
            z: heights[i],
            orientation: None,
        });
    }
    out[0].orientation = first.orientation;
    out
}

/// Later segments that come within touching distance of an earlier, non-neighbouring one.
fn crossings(segments: &[SegmentPose], radius: f64) -> Vec<usize> {
    let touch = 2.0 * radius + 0.003;
    (0..segments.len())
        .filter(|&j| (0..j.saturating_sub(3)).any(|i| planar(&segments[i], &segments[j]) < touch))
        .collect()
}

fn planar(a: &SegmentPose, b: &SegmentPose) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Heights: lying on the table, except around each crossing segment, lifted over the other strand.
fn lifted_heights(n: usize, rest: f64, radius: f64, crossings: &[usize]) -> Vec<f64> {
    let lift = 2.0 * radius + 0.001;
    (0..n)
        .map(|k| {
            let w = crossings
                .iter()
                .map(|&j| match k.abs_diff(j) {
                    0 | 1 => 1.0,
                    2 => 0.5,
                    _ => 0.0,
                })
                .fold(0.0, f64::max);
            rest + w * lift
        })
        .collect()
}

/// Whether every segment is inside the camera's view of the table, with a margin.
fn in_view(state: &RopeState, config: &SimConfig) -> bool {
    let Ok(calibration) = config.try_calibration() else {
        return false;
    };
    let (lo, hi) = calibration.table_bounds();
    let m = VIEW_MARGIN_M;
    state
        .segments
        .iter()
        .all(|s| s.x > lo.x + m && s.x < hi.x - m && s.y > lo.y + m && s.y < hi.y - m)
}

/// Whether strands that meet in the plane are apart in height (one lies over the other).
fn strands_clear(state: &RopeState) -> bool {
    let s = &state.segments;
    let touch = 2.0 * state.radius_m;
    (0..s.len()).all(|j| (0..j.saturating_sub(3)).all(|i| s[i].distance(&s[j]) >= touch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use ropeline_sim::RopeWorld;

    fn straight() -> (SimConfig, RopeState) {
        let mut config = SimConfig::default();
        config.rope.initial_bend_std_rad = 0.0;
        let world = RopeWorld::new(config.clone(), 0).unwrap();
        (config, world.rope_state())
    }

    #[test]
    fn most_draws_fit_in_view() {
        let (config, base) = straight();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for kind in ShapeKind::ALL {
            let fits = (0..100)
                .filter(|_| arrange(kind, &config, &base, &mut rng).is_some())
                .count();
            assert!(fits >= 30, "{kind}: only {fits} of 100 draws fit");
        }
    }

    #[test]
    fn every_kind_can_be_arranged_and_loops_cross() {
        let (config, base) = straight();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kind in ShapeKind::ALL {
            let state = (0..50)
                .find_map(|_| arrange(kind, &config, &base, &mut rng))
                .unwrap_or_else(|| panic!("{kind} never fit"));
            assert_eq!(state.segments.len(), base.segments.len());
            assert_eq!(state.segments[0], base.segments[0]);
            let lifted = state.segments.iter().any(|s| s.z > base.segments[0].z + 1e-6);
            assert_eq!(lifted, kind == ShapeKind::Loop, "{kind}");
        }
    }
}
