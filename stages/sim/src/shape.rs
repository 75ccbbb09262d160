//! Rope layouts: the straight rope of a reset, the seeded random initial shape, and the poses of a
//! [`RopeState`] handed in by a caller.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Pose, Rotation, Vector};

use crate::config::SimConfig;
use crate::error::SimError;
use crate::state::RopeState;

/// Segment poses of a rope leaving the clamp with the given heading for each segment, lying flat.
pub(crate) fn poses_from_headings(config: &SimConfig, headings: &[f64]) -> Vec<Pose> {
    let seg = config.rope.segment_length_m();
    let z = config.rope.radius_m;
    let clamp = &config.table.clamp;
    let (mut x, mut y) = (clamp.x_m, clamp.y_m);
    headings
        .iter()
        .map(|&heading| {
            let (c, s) = (heading.cos(), heading.sin());
            let centre = Vector::new((x + c * seg / 2.0) as f32, (y + s * seg / 2.0) as f32, z as f32);
            x += c * seg;
            y += s * seg;
            Pose::from_parts(centre, Rotation::from_rotation_z(heading as f32))
        })
        .collect()
}

/// The rope pulled straight out of the clamp along its direction.
pub(crate) fn straight_poses(config: &SimConfig) -> Vec<Pose> {
    poses_from_headings(config, &vec![config.table.clamp.direction_rad; config.rope.segments])
}

/// A smooth random curve from the seed: the heading wanders from segment to segment, steering
/// away from the image's edges and from the rope itself so that no two segments overlap.
pub(crate) fn random_poses(config: &SimConfig, rng: &mut ChaCha8Rng) -> Vec<Pose> {
    if config.rope.initial_bend_std_rad <= 0.0 {
        return straight_poses(config);
    }
    for _attempt in 0..20 {
        if let Some(headings) = random_headings(config, rng) {
            return poses_from_headings(config, &headings);
        }
    }
    straight_poses(config)
}

fn random_headings(config: &SimConfig, rng: &mut ChaCha8Rng) -> Option<Vec<f64>> {
    let rope = &config.rope;
    let seg = rope.segment_length_m();
    let clearance = 2.0 * rope.radius_m + 0.002;
    let (lo, hi) = config.calibration().table_bounds();
    let margin = 0.03;
    let inside = |x: f64, y: f64| x > lo.x + margin && x < hi.x - margin && y > lo.y + margin && y < hi.y - margin;
    let clamp = &config.table.clamp;
    let mut headings = vec![clamp.direction_rad];
    // Joint positions so far: the rope's axis is the polyline through them.
    let mut joints = vec![
        (clamp.x_m, clamp.y_m),
        (
            clamp.x_m + seg * clamp.direction_rad.cos(),
            clamp.y_m + seg * clamp.direction_rad.sin(),
        ),
    ];
    while headings.len() < rope.segments {
        let previous = headings[headings.len() - 1];
        let start = joints[joints.len() - 1];
        let mut chosen = None;
        for widen in 1..=8 {
            let heading = previous + standard_normal(rng) * rope.initial_bend_std_rad * f64::from(widen);
            let end = (start.0 + seg * heading.cos(), start.1 + seg * heading.sin());
            let (earlier, _) = joints.split_at(joints.len().saturating_sub(2));
            if inside(end.0, end.1) && clear_of(start, end, earlier, clearance) {
                chosen = Some((heading, end));
                break;
            }
        }
        let (heading, end) = chosen?;
        headings.push(heading);
        joints.push(end);
    }
    Some(headings)
}

/// Whether the new piece `a`–`b` stays `clearance` away from the polyline through `joints`.
fn clear_of(a: (f64, f64), b: (f64, f64), joints: &[(f64, f64)], clearance: f64) -> bool {
    let samples = [0.0, 0.25, 0.5, 0.75, 1.0].map(|t| (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
    joints.windows(2).all(|w| {
        samples
            .iter()
            .all(|&p| point_segment_distance(p, w[0], w[1]) >= clearance)
    })
}

fn point_segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (bx, by) = (b.0 - a.0, b.1 - a.1);
    let len2 = bx * bx + by * by;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * bx + (p.1 - a.1) * by) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p.0 - a.0 - t * bx).hypot(p.1 - a.1 - t * by)
}

/// Box–Muller: a standard normal deviate from two uniform ones.
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The segment poses of a caller's rope state, checked against this world's rope. The clamped
/// segment keeps the clamp's pose.
pub(crate) fn poses_from_state(config: &SimConfig, state: &RopeState) -> Result<Vec<Pose>, SimError> {
    let rope = &config.rope;
    let n = state.segments.len();
    if n != rope.segments {
        return Err(SimError::InvalidState(format!(
            "it has {n} segments, this rope has {}",
            rope.segments
        )));
    }
    if let Some(i) = state.segments.iter().position(|s| !s.is_finite()) {
        return Err(SimError::InvalidState(format!("segment {i} has a non-finite pose")));
    }
    let seg = rope.segment_length_m();
    let max_step = seg * (1.0 + config.physics.max_joint_gap_fraction);
    if let Some(i) = (1..n).find(|&i| state.segments[i - 1].distance(&state.segments[i]) > max_step) {
        return Err(SimError::InvalidState(format!(
            "segments {} and {i} are further apart than one segment",
            i - 1
        )));
    }
    let clamped = straight_poses(config)[0];
    let first = &state.segments[0];
    let offset = Vector::new(first.x as f32, first.y as f32, first.z as f32).distance(clamped.translation);
    if offset > 0.005 {
        return Err(SimError::InvalidState(format!(
            "its first segment is {:.1} mm from the clamp; the clamped end cannot move",
            offset * 1000.0
        )));
    }
    let centres: Vec<Vector> = state
        .segments
        .iter()
        .map(|s| Vector::new(s.x as f32, s.y as f32, s.z as f32))
        .collect();
    let mut poses = vec![clamped];
    for i in 1..n {
        let rotation = match state.segments[i].orientation {
            Some([x, y, z, w]) => Rotation::from_xyzw(x as f32, y as f32, z as f32, w as f32).normalize(),
            None => rotation_from_neighbours(&centres, i),
        };
        poses.push(Pose::from_parts(centres[i], rotation));
    }
    Ok(poses)
}

/// The rotation taking +x to the rope's direction at segment `i`, estimated from its neighbours.
fn rotation_from_neighbours(centres: &[Vector], i: usize) -> Rotation {
    let before = centres[i.saturating_sub(1)];
    let after = centres[(i + 1).min(centres.len() - 1)];
    let direction = (after - before).normalize_or_zero();
    if direction == Vector::ZERO {
        return Rotation::IDENTITY;
    }
    Rotation::from_rotation_arc(Vector::X, direction)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn centres(poses: &[Pose]) -> Vec<(f64, f64)> {
        poses
            .iter()
            .map(|p| (f64::from(p.translation.x), f64::from(p.translation.y)))
            .collect()
    }

    #[test]
    fn random_shapes_are_seeded_in_view_and_never_overlap() {
        let config = SimConfig::default();
        let (lo, hi) = config.calibration().table_bounds();
        for seed in 0..50 {
            let a = random_poses(&config, &mut ChaCha8Rng::seed_from_u64(seed));
            let b = random_poses(&config, &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!(a, b);
            assert_eq!(a.len(), config.rope.segments);
            let c = centres(&a);
            for (i, p) in c.iter().enumerate() {
                assert!(
                    p.0 > lo.x && p.0 < hi.x && p.1 > lo.y && p.1 < hi.y,
                    "seed {seed}: segment {i} out of view"
                );
                for q in c.iter().skip(i + 2) {
                    let d = (p.0 - q.0).hypot(p.1 - q.1);
                    assert!(d > 2.0 * config.rope.radius_m, "seed {seed}: segments overlap");
                }
            }
        }
        let first = random_poses(&config, &mut ChaCha8Rng::seed_from_u64(1));
        assert_ne!(first, random_poses(&config, &mut ChaCha8Rng::seed_from_u64(2)));
    }

    #[test]
    fn the_straight_rope_leaves_the_clamp_along_its_direction() {
        let config = SimConfig::default();
        let c = centres(&straight_poses(&config));
        let seg = config.rope.segment_length_m();
        let k = &config.table.clamp;
        assert!((c[0].0 - (k.x_m + seg / 2.0)).abs() < 1e-6 && (c[0].1 - k.y_m).abs() < 1e-6);
        let last = c[c.len() - 1];
        assert!((last.0 - (k.x_m + config.rope.length_m - seg / 2.0)).abs() < 1e-5);
        // The default straight rope is whole in the camera's view.
        let (_, hi) = config.calibration().table_bounds();
        assert!(last.0 + seg / 2.0 < hi.x);
    }
}
