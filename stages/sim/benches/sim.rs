//! Throughput of the rope world: actions per second with rendering, physics steps per second, and
//! render time per frame, against a bare rapier world of as many free capsules (no joints, no
//! gripper) stepped in the same run. `cargo bench -p ropeline-sim`; figures go to
//! `bench/results/sim.json`.

use std::f64::consts::TAU;
use std::hint::black_box;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use ropeline_benchkit::Results;
use ropeline_schemas::{Action, PixelPoint};
use ropeline_sim::{RopeWorld, SimConfig};
use serde_json::json;

fn random_action(world: &RopeWorld, rng: &mut ChaCha8Rng) -> Action {
    let size = world.image_size();
    let state = world.rope_state();
    let segment = state.segments[rng.random_range(1..state.segments.len())];
    let p = world.calibration().to_pixel(segment.table_point());
    let pick = PixelPoint::new(
        p.x.clamp(0.0, f64::from(size.width) - 1e-3),
        p.y.clamp(0.0, f64::from(size.height) - 1e-3),
    );
    let theta = rng.random_range(0.0..TAU);
    let length = rng.random_range(0.01..=0.15);
    Action::new(size, pick, theta, length).unwrap_or_else(|e| panic!("bench action out of range: {e}"))
}

/// Runs `n` actions; returns (seconds, physics steps), rendering a frame after each if asked.
fn run_actions(world: &mut RopeWorld, n: usize, render: bool) -> (f64, u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let steps_before = world.physics_steps();
    let start = Instant::now();
    for k in 0..n {
        if k % 50 == 49 {
            let _ = world.reset();
        }
        let action = random_action(world, &mut rng);
        let _ = world.execute(&action);
        if render {
            black_box(world.render());
        }
    }
    (start.elapsed().as_secs_f64(), world.physics_steps() - steps_before)
}

/// Steps per second of a bare rapier world: the same table, solver settings and number of capsules,
/// lying side by side without joints.
fn bare_rapier_steps_per_s(config: &SimConfig, steps: u32) -> f64 {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = config.physics.timestep_s as f32;
    world.integration_parameters.num_solver_iterations = config.physics.solver_iterations;
    world.integration_parameters.num_internal_pgs_iterations = config.physics.internal_pgs_iterations;
    world.integration_parameters.length_unit = config.physics.length_unit_m as f32;
    world.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)),
        ColliderBuilder::cuboid(1.5, 1.5, 0.05),
    );
    let rope = &config.rope;
    let (h, r) = ((rope.segment_length_m() / 2.0) as f32, rope.radius_m as f32);
    for i in 0..rope.segments {
        let y = -0.3 + 0.02 * i as f32;
        world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, y, r))
                .can_sleep(false),
            ColliderBuilder::capsule_x(h, r).friction(rope.friction as f32),
        );
    }
    let start = Instant::now();
    for _ in 0..steps {
        world.step();
    }
    f64::from(steps) / start.elapsed().as_secs_f64()
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let config = SimConfig::default();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mut world = RopeWorld::new(config.clone(), 1).unwrap_or_else(|e| panic!("default world: {e}"));

    let n = 1000;
    let (physics_s, steps) = run_actions(&mut world, n, false);
    let (with_render_s, _) = run_actions(&mut world, n, true);

    let frames = 2000;
    let start = Instant::now();
    for _ in 0..frames {
        black_box(world.render());
    }
    let render_ms = start.elapsed().as_secs_f64() * 1e3 / f64::from(frames);

    let rope_steps_per_s = steps as f64 / physics_s;
    let bare = bare_rapier_steps_per_s(&config, 20_000);
    println!("cores available:            {cores}");
    println!(
        "rope: {} capsules, {} m, dt {:.4} s, {}x{} PGS",
        config.rope.segments,
        config.rope.length_m,
        config.physics.timestep_s,
        config.physics.solver_iterations,
        config.physics.internal_pgs_iterations
    );
    println!(
        "actions/s (physics only):   {:.1}  ({:.0} steps/action)",
        n as f64 / physics_s,
        steps as f64 / n as f64
    );
    println!("actions/s (with rendering): {:.1}", n as f64 / with_render_s);
    println!("physics steps/s (rope):     {rope_steps_per_s:.0}");
    println!(
        "render ms/frame ({}x{}):   {render_ms:.3}",
        config.camera.width_px, config.camera.height_px
    );
    println!(
        "baseline: bare rapier, {} free capsules, no joints: {bare:.0} steps/s; rope world runs at {:.2}x of it",
        config.rope.segments,
        rope_steps_per_s / bare
    );
    let mut results = Results::new("sim");
    results
        .setting("capsules", json!(config.rope.segments))
        .setting("image", json!([config.camera.width_px, config.camera.height_px]));
    results.row(json!({
        "actions_per_s_physics_only": n as f64 / physics_s,
        "actions_per_s_with_render": n as f64 / with_render_s,
        "physics_steps_per_action": steps as f64 / n as f64,
        "rope_steps_per_s": rope_steps_per_s,
        "render_ms_per_frame": render_ms,
        "bare_rapier_steps_per_s": bare,
        "ratio": rope_steps_per_s / bare,
    }));
    results.write();
}
