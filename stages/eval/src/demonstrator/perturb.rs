//! The seeded start perturbation: a rope moved the way a person resetting it by hand would leave
//! it. The knot demonstration starts from one, and so does every repeat of the evaluation.

use std::f64::consts::{PI, TAU};

use ropeline_schemas::seeded::SplitMix64;
use ropeline_sim::{RopeState, SegmentPose};

/// Sinusoids per table axis in [`perturb_state`]'s noise: few, so it bends the rope gently.
const PERTURB_WAVES: usize = 3;

/// A start state as a person resetting the rope by hand would leave it: `state` with each segment
/// displaced in the table plane by smooth seeded noise (a few low-frequency sinusoids along the
/// rope, zero at the clamped segment 0), at most `amplitude_m` from where it was (the largest
/// displacement is tuned to within 1 % under it where the rope can move that far), heights kept.
/// Consecutive segments keep their distances, so the simulator accepts the result whenever it
/// accepts `state`. Deterministic for a seed; `state` itself for an amplitude of 0 (or one that is
/// negative or not finite).
pub fn perturb_state(state: &RopeState, seed: u64, amplitude_m: f64) -> RopeState {
    let n = state.segments.len();
    if !(amplitude_m > 0.0 && amplitude_m.is_finite()) || n < 2 {
        return state.clone();
    }
    let noise = smooth_noise(n, seed);
    let peak = noise.iter().map(|d| d[0].hypot(d[1])).fold(0.0, f64::max);
    if peak <= 0.0 {
        return state.clone();
    }
    // Re-spacing cannot stretch the rope, so it drops most of the noise along the rope and shifts
    // the rest: tune the gain until the largest displacement is just within the amplitude. The
    // cap keeps a rope that cannot move sideways from being folded up by a huge gain.
    let first_gain = amplitude_m / peak;
    let mut gain = first_gain;
    let (mut best, mut best_worst) = (state.clone(), 0.0);
    for _ in 0..30 {
        let out = respaced(state, &noise, gain);
        let worst = max_displacement(state, &out);
        if worst <= amplitude_m && worst > best_worst {
            (best, best_worst) = (out, worst);
        }
        if worst.is_nan() || worst <= 0.0 || (amplitude_m - worst).abs() <= 0.01 * amplitude_m {
            break;
        }
        gain = (gain * 0.995 * amplitude_m / worst).min(4.0 * first_gain);
    }
    best
}

/// Per segment, the raw table-plane noise: for each axis, sinusoids `a · (sin(ω s + φ) − sin φ)`
/// of the rope's fraction `s`, which vanish at the clamp and have at most 1.5 periods along the rope.
fn smooth_noise(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = SplitMix64::new(seed ^ 0x9E12_7B0B_5EED_0001);
    let waves: Vec<[(f64, f64, f64); 2]> = (0..PERTURB_WAVES)
        .map(|_| [0, 1].map(|_| (rng.range(-1.0, 1.0), rng.range(0.5 * PI, 3.0 * PI), rng.range(0.0, TAU))))
        .collect();
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            [0, 1].map(|axis| {
                waves
                    .iter()
                    .map(|w| {
                        let (a, omega, phi) = w[axis];
                        a * ((omega * s + phi).sin() - phi.sin())
                    })
                    .sum()
            })
        })
        .collect()
}

/// `state` displaced by `gain · noise`, then walked from the clamp so each segment keeps its
/// original distance (and height difference) to the one before it: the simulator rejects ropes
/// whose joints are pulled apart. Orientations are dropped for the simulator to re-derive.
fn respaced(state: &RopeState, noise: &[[f64; 2]], gain: f64) -> RopeState {
    let orig = &state.segments;
    let mut segments: Vec<SegmentPose> = Vec::with_capacity(orig.len());
    segments.push(orig[0]);
    for i in 1..orig.len() {
        let prev = &segments[i - 1];
        let want = [orig[i].x + gain * noise[i][0], orig[i].y + gain * noise[i][1]];
        let dz = orig[i].z - orig[i - 1].z;
        let reach = (orig[i].distance(&orig[i - 1]).powi(2) - dz * dz).max(0.0).sqrt();
        let (mut dx, mut dy) = (want[0] - prev.x, want[1] - prev.y);
        let len = dx.hypot(dy);
        if len.is_nan() || len <= 1e-12 {
            // Nowhere to aim: keep the original direction.
            (dx, dy) = (orig[i].x - orig[i - 1].x, orig[i].y - orig[i - 1].y);
        }
        let len = dx.hypot(dy).max(1e-12);
        segments.push(SegmentPose {
            x: prev.x + reach * dx / len,
            y: prev.y + reach * dy / len,
            z: prev.z + dz,
            orientation: None,
        });
    }
    RopeState {
        segments,
        ..state.clone()
    }
}

/// The largest table-plane distance between a segment of `a` and the same segment of `b`.
fn max_displacement(a: &RopeState, b: &RopeState) -> f64 {
    a.segments
        .iter()
        .zip(&b.segments)
        .map(|(p, q)| p.table_point().distance(q.table_point()))
        .fold(0.0, f64::max)
}
