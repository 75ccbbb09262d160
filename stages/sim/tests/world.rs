//! Behaviour of the rope world through its public API.

use std::f64::consts::{FRAC_PI_2, TAU};
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::{Action, PixelPoint, TablePoint};
use ropeline_sim::{RopeState, RopeWorld, SimConfig, SimError};

fn world(seed: u64) -> RopeWorld {
    RopeWorld::new(SimConfig::default(), seed).expect("default config is valid")
}

/// A pick on the rope (a random movable segment's centre) most of the time, anywhere otherwise;
/// θ and length uniform over the paper's ranges.
fn random_action(world: &RopeWorld, rng: &mut ChaCha8Rng) -> Action {
    let size = world.image_size();
    let pick = if rng.random::<f64>() < 0.9 {
        let state = world.rope_state();
        let segment = state.segments[rng.random_range(1..state.segments.len())];
        let p = world.calibration().to_pixel(segment.table_point());
        PixelPoint::new(
            p.x.clamp(0.0, f64::from(size.width) - 1e-3),
            p.y.clamp(0.0, f64::from(size.height) - 1e-3),
        )
    } else {
        PixelPoint::new(
            rng.random_range(0.0..f64::from(size.width)),
            rng.random_range(0.0..f64::from(size.height)),
        )
    };
    Action::new(size, pick, rng.random_range(0.0..TAU), rng.random_range(0.01..=0.15)).expect("in range")
}

fn action_at(world: &RopeWorld, at: TablePoint, theta: f64, length: f64) -> Action {
    Action::new(world.image_size(), world.calibration().to_pixel(at), theta, length).expect("in range")
}

fn assert_physical(state: &RopeState, context: &str) {
    assert!(
        state.segments.iter().all(|s| s.is_finite()),
        "{context}: non-finite rope state"
    );
    let gap = state.max_neighbour_distance_m();
    assert!(
        gap <= state.segment_length_m * 1.2,
        "{context}: neighbours {gap} m apart (segment {})",
        state.segment_length_m
    );
    let low = state.min_surface_height_m();
    assert!(low >= -0.003, "{context}: rope {low} m below the table top");
}

#[test]
fn a_thousand_random_actions_keep_the_rope_physical() {
    let mut world = world(11);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let started = Instant::now();
    let (mut unstable, mut slipped, mut unsettled) = (0, 0, 0);
    for k in 0..1000 {
        // The paper resets every 50 actions.
        if k % 50 == 49 {
            match world.reset() {
                Ok(_) => {}
                Err(SimError::Unstable { recovered: true, .. }) => unstable += 1,
                Err(e) => panic!("reset {k}: {e}"),
            }
        }
        let action = random_action(&world, &mut rng);
        match world.execute(&action) {
            Ok(outcome) => {
                slipped += usize::from(outcome.slipped);
                unsettled += usize::from(!outcome.settled);
            }
            Err(SimError::Unstable { recovered: true, .. }) => unstable += 1,
            Err(e) => panic!("action {k}: {e}"),
        }
        assert_physical(&world.rope_state(), &format!("after action {k}"));
    }
    eprintln!(
        "1000 actions in {:.1} s: {unstable} unstable (recovered), {slipped} slipped, {unsettled} not settled, {} physics steps",
        started.elapsed().as_secs_f64(),
        world.physics_steps()
    );
    assert!(unstable <= 10, "{unstable} unstable events in 1000 actions");
    assert!(unsettled <= 50, "{unsettled} actions did not settle");
}

#[test]
fn same_seed_and_actions_give_identical_frames() {
    let (mut a, mut b) = (world(3), world(3));
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..15 {
        let action = random_action(&a, &mut rng);
        let (ra, rb) = (a.execute(&action), b.execute(&action));
        assert_eq!(ra, rb);
    }
    let (fa, fb) = (a.render(), b.render());
    assert_eq!(fa.rgb, fb.rgb);
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&fa.depth_m), bits(&fb.depth_m));
    assert_eq!(a.rope_state(), b.rope_state());
    assert_eq!(a.robot_time_ns(), b.robot_time_ns());
    assert_ne!(
        world(3).render().rgb,
        world(4).render().rgb,
        "different seeds should start differently"
    );
}

#[test]
fn a_clone_is_an_exact_copy_that_acts_alone() {
    let mut original = world(5);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..5 {
        let action = random_action(&original, &mut rng);
        original.execute(&action).unwrap();
    }
    let mut copy = original.clone();
    let before = original.rope_state();
    for _ in 0..10 {
        let action = random_action(&original, &mut rng);
        let (ra, rb) = (original.execute(&action), copy.execute(&action));
        assert_eq!(ra, rb);
        assert_eq!(original.rope_state(), copy.rope_state(), "the copy diverged");
    }
    assert_eq!(original.render().rgb, copy.render().rgb);
    // Acting on a copy leaves the original where it was.
    let mut scratch = copy.clone();
    let state = copy.rope_state();
    scratch.execute(&random_action(&scratch, &mut rng)).unwrap();
    assert_eq!(copy.rope_state(), state);
    assert_ne!(before, original.rope_state());
}

/// A table point at least `clearance` from every segment centre, inside the image.
fn empty_spot(world: &RopeWorld, clearance: f64) -> TablePoint {
    let state = world.rope_state();
    let (lo, hi) = world.calibration().table_bounds();
    (0..20)
        .flat_map(|i| (0..20).map(move |j| (i, j)))
        .map(|(i, j)| {
            TablePoint::new(
                lo.x + (hi.x - lo.x) * (f64::from(i) + 0.5) / 20.0,
                lo.y + (hi.y - lo.y) * (f64::from(j) + 0.5) / 20.0,
            )
        })
        .find(|p| state.segments.iter().all(|s| s.table_point().distance(*p) > clearance))
        .expect("the rope leaves room somewhere")
}

#[test]
fn a_pick_that_misses_lifts_nothing_but_costs_robot_time() {
    let mut world = world(5);
    let before = world.rope_state();
    let t0 = world.robot_time_ns();
    let spot = empty_spot(&world, 0.08);
    let outcome = world.execute(&action_at(&world, spot, 1.0, 0.1)).unwrap();
    assert_eq!(outcome.grasped_segment, None);
    let after = world.rope_state();
    let moved = before
        .segments
        .iter()
        .zip(&after.segments)
        .map(|(a, b)| a.distance(b))
        .fold(0.0, f64::max);
    assert!(moved < 0.002, "the rope moved {moved} m");
    assert!(
        world.robot_time_ns() - t0 > 10_000_000_000,
        "a miss costs robot time too"
    );
}

#[test]
fn a_pick_on_the_rope_carries_the_grasped_segment_to_the_drop_point() {
    let mut world = world(6);
    let state = world.rope_state();
    let i = 20;
    let (here, next) = (state.segments[i].table_point(), state.segments[i + 1].table_point());
    // Drag sideways: perpendicular to the rope, 8 cm, which never pulls the rope taut.
    let along = (next.y - here.y).atan2(next.x - here.x);
    let theta = Action::wrap_theta(along + FRAC_PI_2);
    let outcome = world.execute(&action_at(&world, here, theta, 0.08)).unwrap();
    let grasped = outcome.grasped_segment.expect("the pick is on the rope");
    assert!(grasped.abs_diff(i) <= 1, "grasped {grasped}, picked on {i}");
    assert!(!outcome.slipped && outcome.settled);
    let drop = here.displaced(theta, 0.08);
    let landed = world.rope_state().segments[grasped].table_point();
    // The grasped segment lands within 2 cm of the drop point (it falls 5 cm and the rope pulls it).
    assert!(
        landed.distance(drop) < 0.02,
        "landed {} m from the drop point",
        landed.distance(drop)
    );
    assert!(landed.distance(here) > 0.05);
    let gripper = world.gripper();
    assert!(!gripper.closed && gripper.grasped_segment.is_none());
}

#[test]
fn reset_pulls_the_rope_straight_and_the_clamp_stays_put() {
    let mut world = world(7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let clamped = world.rope_state().segments[0];
    for _ in 0..30 {
        let action = random_action(&world, &mut rng);
        let _ = world.execute(&action);
    }
    let crumpled = world.rope_state();
    world.reset().unwrap();
    let state = world.rope_state();
    let straight = state.segment_length_m * (state.segments.len() - 1) as f64;
    assert!(
        state.end_to_end_m() > 0.9 * straight,
        "end to end {} of {straight}",
        state.end_to_end_m()
    );
    assert!(state.end_to_end_m() > crumpled.end_to_end_m() || crumpled.end_to_end_m() > 0.9 * straight);
    assert_eq!(state.segments[0], clamped, "the clamped segment never moves");
    assert_physical(&state, "after reset");
}

#[test]
fn the_frame_shows_a_red_rope_closer_than_the_green_table() {
    let world = world(9);
    let frame = world.render();
    let size = frame.size;
    assert_eq!(frame.rgb.len(), 3 * 240 * 240);
    assert_eq!(frame.depth_m.len(), 240 * 240);
    let (mut rope, mut table) = ([0.0f64; 4], [0.0f64; 4]);
    for idx in 0..size.pixel_count() as usize {
        let px = &frame.rgb[3 * idx..3 * idx + 3];
        let sums = if frame.rope_mask[idx] { &mut rope } else { &mut table };
        for c in 0..3 {
            sums[c] += f64::from(px[c]);
        }
        sums[3] += 1.0;
    }
    let mean = |s: [f64; 4]| [s[0] / s[3], s[1] / s[3], s[2] / s[3]];
    let (rope_rgb, table_rgb) = (mean(rope), mean(table));
    assert!(
        rope_rgb[0] > rope_rgb[1] + 60.0 && rope_rgb[0] > rope_rgb[2] + 60.0,
        "rope {rope_rgb:?}"
    );
    assert!(
        table_rgb[1] > table_rgb[0] + 40.0 && table_rgb[1] > table_rgb[2] + 30.0,
        "table {table_rgb:?}"
    );
    assert!(
        frame.rope_pixel_count() > 400,
        "{} rope pixels",
        frame.rope_pixel_count()
    );

    // The mask is where the rope is: on every segment centre (outside the clamp), never far away.
    let state = world.rope_state();
    let cal = world.calibration();
    for s in &state.segments[2..] {
        let p = cal.to_pixel(s.table_point());
        if size.contains(p) {
            assert!(frame.is_rope(p.x as u32, p.y as u32), "segment at {p:?} not in mask");
            let rope_depth = frame.depth(p.x as u32, p.y as u32).unwrap();
            assert!(f64::from(rope_depth) < world.config().camera.height_m - 0.005);
        }
    }
    let far = state.radius_m * 2.0 + 2.0 * cal.metres_per_pixel() + state.segment_length_m;
    for j in 0..size.height {
        for i in 0..size.width {
            if frame.is_rope(i, j) {
                let t = cal.to_table(PixelPoint::new(f64::from(i) + 0.5, f64::from(j) + 0.5));
                let nearest = state
                    .segments
                    .iter()
                    .map(|s| s.table_point().distance(t))
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest < far, "mask pixel ({i}, {j}) is {nearest} m from the rope");
            } else {
                let depth = frame.depth(i, j).unwrap();
                assert!(depth >= 1.0 - 0.031, "non-rope pixel closer than the clamp top");
            }
        }
    }
}

#[test]
fn an_action_takes_about_thirty_seconds_of_robot_time() {
    let mut world = world(10);
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let start = world.robot_time_ns();
    assert_eq!(start, SimConfig::default().timing.start_unix_ns);
    let n = 20;
    for _ in 0..n {
        let action = random_action(&world, &mut rng);
        let outcome = world.execute(&action).unwrap();
        assert!(outcome.settled_at_ns > outcome.started_at_ns);
        assert_eq!(outcome.settled_at_ns, world.robot_time_ns());
    }
    let mean_s = (world.robot_time_ns() - start) as f64 / 1e9 / f64::from(n);
    assert!((20.0..40.0).contains(&mean_s), "{mean_s} s per action");
    let t = world.robot_time_ns();
    world.advance_idle(5_000_000_000);
    world.advance_idle(-1);
    assert_eq!(world.robot_time_ns(), t + 5_000_000_000);
}

#[test]
fn an_unstable_world_reports_it_and_recovers_straight() {
    let mut config = SimConfig::default();
    // Nothing is ever slow enough for this limit, so every action trips the check.
    config.physics.max_speed_m_s = 1e-12;
    let mut world = RopeWorld::new(config, 1).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let action = random_action(&world, &mut rng);
    match world.execute(&action) {
        Err(SimError::Unstable { reason, recovered }) => {
            assert!(reason.contains("m/s"), "{reason}");
            // Still too strict to pass, but the world is rebuilt and usable.
            let _ = recovered;
        }
        other => panic!("expected Unstable, got {other:?}"),
    }
    let state = world.rope_state();
    assert!(state.end_to_end_m() > 0.99 * state.segment_length_m * (state.segments.len() - 1) as f64);
    assert!(world.render().rope_pixel_count() > 0);
    let _ = world.execute(&action);
}

#[test]
fn a_rope_state_can_be_placed_in_another_world() {
    let mut source = world(13);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for _ in 0..10 {
        let action = random_action(&source, &mut rng);
        let _ = source.execute(&action);
    }
    let state = source.rope_state();
    let mut target = world(14);
    target.set_rope_state(&state).unwrap();
    let placed = target.rope_state();
    let moved = state
        .segments
        .iter()
        .zip(&placed.segments)
        .map(|(a, b)| a.distance(b))
        .fold(0.0, f64::max);
    assert!(moved < 0.005, "placed rope is {moved} m off");
    let (a, b) = (source.render(), target.render());
    let both = a.rope_mask.iter().zip(&b.rope_mask).filter(|(x, y)| **x && **y).count();
    let either = a.rope_mask.iter().zip(&b.rope_mask).filter(|(x, y)| **x || **y).count();
    assert!(
        both as f64 / either as f64 > 0.8,
        "mask IoU {}",
        both as f64 / either as f64
    );

    // Without orientations, they are derived from the neighbours.
    let mut bare = state.clone();
    bare.segments.iter_mut().for_each(|s| s.orientation = None);
    target.set_rope_state(&bare).unwrap();

    let mut short = state.clone();
    short.segments.pop();
    assert!(matches!(target.set_rope_state(&short), Err(SimError::InvalidState(_))));
    let mut moved_clamp = state;
    moved_clamp.segments[0].x += 0.05;
    assert!(matches!(
        target.set_rope_state(&moved_clamp),
        Err(SimError::InvalidState(_))
    ));
}

#[test]
fn invalid_configs_are_refused_with_the_field_named() {
    let mut config = SimConfig::default();
    config.rope.segments = 1;
    match RopeWorld::new(config, 0) {
        Err(SimError::InvalidConfig(msg)) => assert!(msg.contains("rope.segments"), "{msg}"),
        other => panic!("expected InvalidConfig, got {:?}", other.err()),
    }
}

#[test]
fn the_gripper_waits_at_home_between_actions() {
    let mut world = world(15);
    let home = world.config().timing.home_m;
    let g = world.gripper();
    assert_eq!(
        [g.x_m, g.y_m, g.z_m].map(|v| (v * 1e6).round()),
        home.map(|v| (v * 1e6).round())
    );
    assert!(!g.closed);
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let action = random_action(&world, &mut rng);
    world.execute(&action).unwrap();
    let g = world.gripper();
    assert!((g.z_m - home[2]).abs() < 1e-5 && !g.closed);
}
