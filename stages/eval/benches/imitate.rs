//! The imitation loop's speed: steps/s of `imitate` (policy, pick snapping, execute and frame over
//! loopback Zenoh on an in-process robot node, TPS-RPM distance to the demonstration) replaying an
//! "L" demonstration, beside the same actions executed and rendered on a bare `RopeWorld` in the
//! same run, the floor no evaluation can go below.
//!
//! `cargo bench -p ropeline-eval --bench imitate` (`REPEATS=` sets how often the demo is replayed);
//! figures go to `bench/results/imitate.json`.

use std::time::Instant;

use ropeline_benchkit::Results;
use ropeline_collect::RobotClient;
use ropeline_eval::demonstrate;
use ropeline_eval::demonstrator::{DemoConfig, Shape};
use ropeline_eval::imitate::{Actor, ImitateConfig, ReplayPolicy, imitate};
use ropeline_robot::{LocalNode, NodeConfig};
use ropeline_sim::RopeWorld;
use serde_json::json;

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let repeats: usize = std::env::var("REPEATS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let cfg = DemoConfig::default();
    let demo = demonstrate(Shape::L, 1, &cfg).expect("the L demonstration");
    let images: Vec<_> = demo.images.iter().map(|i| (demo.image_size, i.clone())).collect();
    let start = serde_json::to_value(&demo.states[0]).expect("a rope state as JSON");
    let steps = demo.actions.len() * repeats;

    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let mut world = RopeWorld::new(sim.clone(), 1).expect("a world");
    let t0 = Instant::now();
    for _ in 0..repeats {
        world.set_rope_state(&demo.states[0]).expect("the start state");
        for a in &demo.actions {
            world.execute(a).expect("an action");
            world.render();
        }
    }
    let bare = steps as f64 / t0.elapsed().as_secs_f64();

    let config = NodeConfig {
        robot: "bench".into(),
        frame_rate_hz: 0.0,
        state_rate_hz: 0.0,
        seed: 1,
        ..NodeConfig::default()
    };
    let node = LocalNode::serve(RopeWorld::new(sim, 1).expect("a world"), config).expect("a local node");
    let mut robot = RobotClient::open(std::slice::from_ref(&node.endpoint), "bench").expect("a client");
    robot.info().expect("the robot answers");
    let t1 = Instant::now();
    for _ in 0..repeats {
        let policy = ReplayPolicy::new(demo.actions.clone());
        imitate(
            &mut robot,
            &images,
            Some(&start),
            Actor::Policy(&policy),
            &ImitateConfig::default(),
        )
        .expect("a run");
    }
    let looped = steps as f64 / t1.elapsed().as_secs_f64();
    println!(
        "imitation loop ({} steps of a 240x240 \"L\" demonstration): {looped:.1} steps/s; \
         bare simulator execute + render of the same actions: {bare:.1} steps/s; ratio {:.2}",
        steps,
        looped / bare
    );
    let mut results = Results::new("imitate");
    results.setting("steps", json!(steps)).setting("shape", json!("L"));
    results.row(json!({
        "loop_steps_per_s": looped,
        "bare_steps_per_s": bare,
        "ratio": looped / bare,
    }));
    results.write();
}
