//! A grasp that slips in the simulator reaches the action's result: through the `World` the node
//! drives, and over the bus in the `ActionResult` a collector logs.
#![cfg(feature = "sim")]

use std::f64::consts::FRAC_PI_2;
use std::time::Duration;

use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld, World};
use ropeline_schemas::bus::{ActionRequest, ActionResult, JsonMessage, RobotKeys};
use ropeline_schemas::link::zenoh_config_json5;
use ropeline_schemas::{Action, ImageSize, Source};
use ropeline_sim::{RopeWorld, SimConfig};
use zenoh::Wait;

fn world() -> RopeWorld {
    RopeWorld::new(SimConfig::default(), 6).unwrap()
}

/// A pick on segment `segment`'s centre, dragged `length_m` at `turn` radians from the rope's
/// direction there (0: along the rope, away from the clamp).
fn pick_on(world: &RopeWorld, segment: usize, turn: f64, length_m: f64) -> Action {
    let state = world.rope_state();
    let (here, next) = (
        state.segments[segment].table_point(),
        state.segments[segment + 1].table_point(),
    );
    let theta = Action::wrap_theta((next.y - here.y).atan2(next.x - here.x) + turn);
    Action::new(world.image_size(), world.calibration().to_pixel(here), theta, length_m).unwrap()
}

/// 8 cm across the rope in its middle: the rope follows, nothing pulls it taut.
fn sideways(world: &RopeWorld) -> Action {
    pick_on(world, 20, FRAC_PI_2, 0.08)
}

/// The segment next to the clamp, dragged 15 cm straight away from it: the clamp holds the rope,
/// which is pulled taut and slips out of the jaws (grip lag over `physics.grip_slip_m`, 2 cm).
fn taut(world: &RopeWorld) -> Action {
    pick_on(world, 1, 0.0, 0.15)
}

#[test]
fn the_simulators_slip_reaches_the_worlds_outcome() {
    let mut steady = world();
    let action = sideways(&steady);
    let done = World::execute(&mut steady, &action).unwrap();
    assert!(done.grasped_segment.is_some() && !done.slipped, "{done:?}");

    let mut pulled = world();
    let action = taut(&pulled);
    let direct = ropeline_sim::RopeWorld::execute(&mut world(), &action).unwrap();
    let done = World::execute(&mut pulled, &action).unwrap();
    assert!(direct.slipped, "the simulator itself reports the slip: {direct:?}");
    assert!(done.grasped_segment.is_some(), "the pick is on the rope: {done:?}");
    assert!(done.slipped, "the world passes the slip on: {done:?}");
}

fn client(endpoint: &str) -> zenoh::Session {
    let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], &[endpoint.to_owned()])).unwrap();
    zenoh::open(config).wait().unwrap()
}

/// Sends an execute request and returns the robot's result (retrying while the session connects).
fn execute(session: &zenoh::Session, keys: &RobotKeys, request: &ActionRequest) -> ActionResult {
    for _ in 0..100 {
        let replies = session
            .get(keys.execute())
            .payload(request.to_json())
            .timeout(Duration::from_secs(60))
            .wait()
            .unwrap();
        if let Ok(reply) = replies.recv() {
            let payload = reply
                .result()
                .expect("the robot accepts the action")
                .payload()
                .to_bytes();
            return ActionResult::from_json(&payload).unwrap();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("no reply on {}", keys.execute());
}

fn node_config() -> NodeConfig {
    NodeConfig {
        robot: "slip".into(),
        frame_rate_hz: 0.0,
        state_rate_hz: 1.0,
        ..NodeConfig::default()
    }
}

#[test]
fn a_slip_in_the_simulator_is_reported_in_the_action_result_on_the_bus() {
    let world = world();
    let action = taut(&world);
    let node = LocalNode::serve(world, node_config()).unwrap();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("slip").unwrap();
    let result = execute(&session, &keys, &ActionRequest::from_action(1, &action, Source::Random));
    assert!(result.ok && result.grasped, "{result:?}");
    assert!(result.slipped, "{result:?}");
    let json = String::from_utf8(result.to_json()).unwrap();
    assert!(json.contains("\"slipped\":true"), "{json}");
}

#[test]
fn the_scripted_world_slips_on_its_documented_pick_column() {
    let node = LocalNode::serve(
        ScriptedWorld::with_image(ImageSize::new(64, 48)).unwrap(),
        node_config(),
    )
    .unwrap();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("slip").unwrap();
    let at = |id: u64, x: f64| {
        let action = Action::new(
            ImageSize::new(64, 48),
            ropeline_schemas::PixelPoint::new(x, 10.0),
            1.0,
            0.05,
        )
        .unwrap();
        execute(
            &session,
            &keys,
            &ActionRequest::from_action(id, &action, Source::Random),
        )
    };
    let (held, slipped) = (at(1, 10.5), at(2, 52.5));
    assert!(held.ok && !held.slipped, "{held:?}");
    assert!(slipped.ok && slipped.grasped && slipped.slipped, "{slipped:?}");
}
