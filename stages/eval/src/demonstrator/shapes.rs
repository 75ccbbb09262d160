//! The shape demonstrations ("L", "S", "W"): the scripted demonstrator playing the human in the
//! simulator.
//!
//! The demonstrator knows the simulator's true rope state. It lays out the target shape ("L", "S"
//! or "W") as a polyline with the rope's length, leaving the clamp along the clamp's direction, and
//! samples it at the rope's segment centres: segment `i`'s target is the point at arc length
//! `(i + ½) · segment length` along it. From a straight rope it then repeats a one-step lookahead
//! ([`plan_shape_step`]): every action of a regular candidate grid (picks along the rope, twelve
//! directions, three lengths) is tried on an exact copy of the world, and the one whose outcome lies
//! closest to the target is executed. It stops after `max_steps` actions, when the mean segment
//! distance to the target is below `tolerance_m`, or when nothing gains. Every state is rendered; the
//! images are the demonstration, the true states and actions are kept for evaluation only.
//!
//! The demonstrator chooses by outcome, so it does not share the TPS-RPM baseline's rule (drag the
//! most deformed point to its match); the evaluation reports how often their picks still agree.
//!
//! The seed varies the target slightly (which side of the clamp's line the shape lies on, the
//! L's corner, the waves' amplitude), so two seeds give two different demonstrations of a shape.
//! Seeds above [`TUNING_SEEDS`](super::TUNING_SEEDS) are held out.
//!
//! The knots are not laid along a target: [`demonstrate`](super::demonstrate) ties the overhand
//! knot with the knot planner ([`super::knot_planner`]) and arranges the hand-arranged extra in
//! keyframes ([`super::hand_knot`]).

use std::f64::consts::TAU;

use ropeline_schemas::seeded::SplitMix64;
use ropeline_schemas::{Action, TablePoint};
use ropeline_sim::{RopeWorld, SimConfig};

use super::demonstration::{DemoConfig, DemoError, Demonstration, Shape, expressed, mean_distance};

/// The target's segment centres for `shape` on the world of `config`, varied by `seed`. Empty for
/// the knots, which are tied rather than laid along a target.
pub fn target_shape(shape: Shape, seed: u64, config: &SimConfig) -> Result<Vec<TablePoint>, DemoError> {
    let rope = &config.rope;
    let length = rope.length_m;
    let mut rng = SplitMix64::new(seed ^ 0x0000_005E_ED0F_DE30);
    let side = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
    // The shape in the clamp's frame: u along the clamp's direction, v to its left.
    let uv: Vec<(f64, f64)> = match shape {
        Shape::L => {
            let corner = length * rng.range(0.56, 0.64);
            vec![(0.0, 0.0), (corner, 0.0), (corner, length - corner)]
        }
        Shape::S => wave(length, 0.10, 1.0, rng.range(0.08, 0.10), false),
        Shape::W => wave(length, 0.05, 2.0, rng.range(0.05, 0.06), true),
        // Knots are tied by the knot planner or by hand, not dragged into a target shape.
        Shape::OverhandKnot | Shape::HandArrangedKnot => return Ok(Vec::new()),
    };
    let uv: Vec<(f64, f64)> = uv.into_iter().map(|(u, v)| (u, side * v)).collect();
    let clamp = &config.table.clamp;
    let (c, s) = (clamp.direction_rad.cos(), clamp.direction_rad.sin());
    let table: Vec<TablePoint> = uv
        .iter()
        .map(|&(u, v)| TablePoint::new(clamp.x_m + u * c - v * s, clamp.y_m + u * s + v * c))
        .collect();
    let seg = rope.segment_length_m();
    Ok((0..rope.segments)
        .map(|i| point_at_arc(&table, (i as f64 + 0.5) * seg))
        .collect())
}

/// A straight lead of `lead` metres, then `periods` periods of a wave of amplitude `amplitude`
/// stretched so the whole curve is `length` long: a sine (an S lying on its side) or, with
/// `cosine`, `A·(cos − 1)` (a W: it starts at a top with the clamp's heading).
fn wave(length: f64, lead: f64, periods: f64, amplitude: f64, cosine: bool) -> Vec<(f64, f64)> {
    const N: usize = 400;
    let curve = |extent: f64| -> Vec<(f64, f64)> {
        let mut pts = vec![(0.0, 0.0)];
        for k in 0..=N {
            let t = extent * k as f64 / N as f64;
            let phase = TAU * periods * t / extent.max(1e-9);
            let v = if cosine {
                amplitude * (phase.cos() - 1.0)
            } else {
                amplitude * phase.sin()
            };
            pts.push((lead + t, v));
        }
        pts
    };
    let arc = |pts: &[(f64, f64)]| -> f64 { pts.windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum() };
    // Arc length grows with the extent: bisect for the extent that uses the whole rope.
    let (mut lo, mut hi) = (0.0, length - lead);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if arc(&curve(mid)) < length {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut pts = curve(hi);
    // Extend past the end a little so the last centre never falls off the polyline.
    let (u, v) = pts[pts.len() - 1];
    pts.push((u + 0.05, v));
    pts
}

/// The point at arc length `s` along a polyline (extended straight past its last point).
fn point_at_arc(poly: &[TablePoint], s: f64) -> TablePoint {
    let mut left = s;
    for w in poly.windows(2) {
        let d = w[0].distance(w[1]);
        if left <= d && d > 0.0 {
            let f = left / d;
            return TablePoint::new(w[0].x + f * (w[1].x - w[0].x), w[0].y + f * (w[1].y - w[0].y));
        }
        left -= d;
    }
    match poly {
        [.., a, b] => {
            let d = a.distance(*b).max(1e-12);
            TablePoint::new(b.x + left * (b.x - a.x) / d, b.y + left * (b.y - a.y) / d)
        }
        [a] => *a,
        [] => TablePoint::default(),
    }
}

/// The demonstrator's next action toward `target` from the world's current state: every
/// candidate of `cfg.candidates` is tried on an exact copy of the world and the one whose outcome
/// lies closest to the target (mean segment distance) wins. `None` when the rope is within
/// tolerance or no candidate gains [`DemoConfig::min_gain_m`]. The closed-loop oracle ceiling
/// is this same rule from a trial's start.
pub fn plan_shape_step(
    world: &RopeWorld,
    target: &[TablePoint],
    cfg: &DemoConfig,
) -> Result<Option<Action>, DemoError> {
    plan_shape_step_within(world, target, cfg, &|a| Some(*a))
}

/// [`plan_shape_step`] over the candidates as an action space can express them: each candidate
/// goes through `express` (the nearest action of the space, `None` if it has none) before it is
/// tried, and a candidate met twice is tried once.
pub fn plan_shape_step_within(
    world: &RopeWorld,
    target: &[TablePoint],
    cfg: &DemoConfig,
    express: &dyn Fn(&Action) -> Option<Action>,
) -> Result<Option<Action>, DemoError> {
    let now = mean_distance(&world.rope_state(), target);
    if now < cfg.tolerance_m {
        return Ok(None);
    }
    let mut best: Option<(f64, Action)> = None;
    for action in expressed(&cfg.candidates.actions(world), express) {
        let mut copy = world.clone();
        // A candidate the simulator cannot run is simply not chosen.
        if copy.execute(&action).is_err() {
            continue;
        }
        let d = mean_distance(&copy.rope_state(), target);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, action));
        }
    }
    Ok(best.filter(|(d, _)| now - d >= cfg.min_gain_m).map(|(_, a)| a))
}

/// Plays the human for a drawn shape (L, S, W): a demonstration from a straight rope, varied by
/// `seed`. [`demonstrate`](super::demonstrate) chooses between this and the knot.
pub fn demonstrate_shape(shape: Shape, seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let target = target_shape(shape, seed, &sim)?;
    let mut world = RopeWorld::new(sim, seed)?;
    // Start the way a robot reset to `states[0]` starts (the rope set to that state and settled),
    // so that replaying the actions from `states[0]` on a robot node reproduces the demonstration.
    let start = world.rope_state();
    world.set_rope_state(&start)?;
    let image_size = world.image_size();
    let mut images = vec![world.render().rgb];
    let mut states = vec![start];
    let mut actions = Vec::new();
    while actions.len() < cfg.max_steps {
        let Some(action) = plan_shape_step(&world, &target, cfg)? else {
            break;
        };
        world.execute(&action)?;
        actions.push(action);
        images.push(world.render().rgb);
        states.push(world.rope_state());
    }
    Ok(Demonstration {
        id: format!("sim-{}-{seed}", shape.name()),
        shape,
        seed,
        image_size,
        images,
        states,
        actions,
        target,
    })
}

#[cfg(test)]
mod tests {
    use ropeline_schemas::{ImageSize, PixelPoint};

    use super::*;
    use crate::demonstrator::demonstrate;

    fn cfg() -> DemoConfig {
        DemoConfig::default()
    }

    #[test]
    fn targets_have_the_ropes_length_and_leave_the_clamp() {
        let sim = SimConfig::default();
        let seg = sim.rope.segment_length_m();
        for shape in [Shape::L, Shape::S, Shape::W] {
            for seed in [1, 2] {
                let t = target_shape(shape, seed, &sim).unwrap();
                assert_eq!(t.len(), sim.rope.segments);
                let clamp = TablePoint::new(sim.table.clamp.x_m, sim.table.clamp.y_m);
                assert!((t[0].distance(clamp) - seg / 2.0).abs() < 1e-6, "{shape}: {:?}", t[0]);
                for w in t.windows(2) {
                    let d = w[0].distance(w[1]);
                    assert!(d <= seg + 1e-9 && d > 0.6 * seg, "{shape} seed {seed}: spacing {d}");
                }
                let (lo, hi) = sim.calibration().table_bounds();
                assert!(t.iter().all(|p| p.x > lo.x && p.x < hi.x && p.y > lo.y && p.y < hi.y));
            }
            assert_ne!(
                target_shape(shape, 1, &sim).unwrap(),
                target_shape(shape, 2, &sim).unwrap()
            );
        }
    }

    /// The TPS-RPM baseline's rule on a demonstration's first state: the pick pixel of the segment
    /// farthest from its target.
    fn farthest_segment_pick(demo: &Demonstration, cfg: &DemoConfig) -> PixelPoint {
        let state = &demo.states[0];
        let distance = |i: usize| state.segments[i].table_point().distance(demo.target[i]);
        let farthest = (1..state.segments.len())
            .max_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .unwrap();
        cfg.sim.calibration().to_pixel(state.segments[farthest].table_point())
    }

    /// One test for every shape demonstration (each takes seconds of lookahead): they bring the
    /// rope to its shape, and they do not follow the TPS-RPM baseline's rule.
    #[test]
    fn demonstrations_bring_the_rope_to_its_shape_by_outcome_not_by_the_baselines_rule() {
        let cfg = cfg();
        let mut differs = 0;
        let cases = [(Shape::L, 1), (Shape::S, 1), (Shape::W, 1), (Shape::W, 2)];
        for (shape, seed) in cases {
            let demo = demonstrate(shape, seed, &cfg).unwrap();
            let d = demo.distances_m();
            eprintln!(
                "{shape} seed {seed}: {} steps, mean distance {:?}",
                demo.actions.len(),
                d
            );
            let (start, end) = (d[0], d[d.len() - 1]);
            assert!(end <= 0.6 * start, "{shape} seed {seed}: {start} → {end}");
            assert!(!demo.actions.is_empty() && demo.actions.len() <= cfg.max_steps);
            assert_eq!(demo.images.len(), demo.actions.len() + 1);
            assert_eq!(demo.states.len(), demo.images.len());
            let size = demo.image_size;
            assert_eq!(size, ImageSize::new(cfg.sim.camera.width_px, cfg.sim.camera.height_px));
            for img in &demo.images {
                assert_eq!(img.len(), size.pixel_count() as usize * 3);
            }
            for a in &demo.actions {
                assert_eq!(Action::new(size, a.pick(), a.theta(), a.length_m()).unwrap(), *a);
            }
            // More than one 12-px grid cell from where the baseline's rule would pick.
            differs += usize::from(demo.actions[0].pick().distance(farthest_segment_pick(&demo, &cfg)) > 12.0);
        }
        assert!(
            differs >= 2,
            "{differs} of 4 first picks differ from the farthest-segment rule"
        );
    }

    #[test]
    fn a_seed_gives_the_same_bytes_twice() {
        let cfg = DemoConfig { max_steps: 2, ..cfg() };
        let a = demonstrate(Shape::S, 7, &cfg).unwrap();
        let b = demonstrate(Shape::S, 7, &cfg).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.images, b.images);
    }
}
