//! The imitation loop against the simulator's robot node over loopback Zenoh: replaying the
//! demonstrator's own actions from the demonstration's first state reproduces the demonstration,
//! and a pick off the rope is snapped onto it.

use ropeline_collect::{ClientError, RobotClient};
use ropeline_eval::demonstrate;
use ropeline_eval::demonstrator::{DemoConfig, Demonstration, Shape};
use ropeline_eval::imitate::{Actor, ImitateConfig, ReplayPolicy, image_rope_distance, imitate};
use ropeline_robot::{LocalNode, NodeConfig};
use ropeline_schemas::bus::{ActionResult, McapTopic};
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_schemas::{Action, ImageSize, PixelPoint};
use ropeline_sim::RopeWorld;
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

/// A robot node serving a simulator like the demonstrator's (another seed: the start state comes
/// over the bus, not from the seed).
fn start_sim_node(cfg: &DemoConfig) -> LocalNode {
    let mut sim = cfg.sim.clone();
    sim.rope.initial_bend_std_rad = 0.0;
    let world = RopeWorld::new(sim, 99).unwrap();
    let config = NodeConfig {
        robot: "imitate".into(),
        frame_rate_hz: 0.0,
        state_rate_hz: 0.0,
        seed: 99,
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn demo_images(demo: &Demonstration) -> Vec<(ImageSize, Vec<u8>)> {
    demo.images.iter().map(|i| (demo.image_size, i.clone())).collect()
}

fn seg() -> SegmentConfig {
    SegmentConfig::for_presets(RopeColour::Red, TableColour::Green)
}

#[test]
fn replaying_the_demonstrators_actions_reproduces_the_demonstration() {
    let cfg = DemoConfig::default();
    let demo = demonstrate(Shape::L, 1, &cfg).unwrap();
    assert!(demo.actions.len() >= 2, "{} actions", demo.actions.len());
    let node = start_sim_node(&cfg);
    let mut robot = RobotClient::open(std::slice::from_ref(&node.endpoint), "imitate").unwrap();
    let logs = tempfile::tempdir().unwrap();
    robot
        .record_to(ropeline_collect::RecorderConfig::new(logs.path(), "replay"), 7)
        .unwrap();
    let start = serde_json::to_value(&demo.states[0]).unwrap();
    let policy = ReplayPolicy::new(demo.actions.clone());
    let cfg = ImitateConfig {
        true_states: true,
        ..ImitateConfig::default()
    };
    let run = imitate(
        &mut robot,
        &demo_images(&demo),
        Some(&start),
        Actor::Policy(&policy),
        &cfg,
    )
    .unwrap();
    let files = robot.finish_recording().unwrap();
    robot.close().unwrap();

    // The robot's true final state is the demonstration's (the same physics from the same start).
    let last = run.final_state().expect("the simulator reports its true state");
    let worst = last
        .segments
        .iter()
        .zip(&demo.states[demo.actions.len()].segments)
        .map(|(a, b)| a.table_point().distance(b.table_point()))
        .fold(0.0, f64::max);
    assert!(worst < 0.002, "true states differ by {worst} m");
    // The run is in its MCAP log: the start reset, every action, and the frame after each.
    assert_eq!(files.len(), 1);
    let log = ropeline_collect::read_log(&std::fs::read(&files[0]).unwrap()).unwrap();
    let count = |t: McapTopic| log.messages.iter().filter(|m| m.topic == Some(t)).count();
    assert_eq!(count(McapTopic::ResetRequest), 1);
    assert_eq!(count(McapTopic::ActionRequest), demo.actions.len());
    assert_eq!(count(McapTopic::ActionResult), demo.actions.len());
    // The frames before and after the reset and each action, as ingest needs them: each action's
    // before frame is the one after the step before it, sent once.
    assert_eq!(count(McapTopic::Rgb), demo.actions.len() + 2);
    let results: Vec<ActionResult> = log.decoded(McapTopic::ActionResult).unwrap();
    assert!(results.windows(2).all(|w| w[1].frame_before == w[0].frame_after));
    assert_eq!(log.metadata.unwrap()["collector_seed"], "7");

    let steps = demo.actions.len();
    assert_eq!(run.actions.len(), steps);
    assert_eq!(run.images.len(), steps + 1);
    assert_eq!(run.distances_px.len(), steps);
    eprintln!("replay distances (px): {:?}", run.distances_px);
    eprintln!("snapped: {:?}", run.snapped);
    // The start reset placed the rope as the demonstration started.
    let iou0 = segment(&run.images[0], demo.image_size, &seg())
        .unwrap()
        .iou(segment(&demo.images[0], demo.image_size, &seg()).unwrap().flags());
    // The metric tells ropes apart: one demonstration step moves the rope by far more than the
    // replay misses it by, and identical images are at distance 0.
    let c = ImitateConfig::default();
    let d = |a: &[u8], b: &[u8]| {
        image_rope_distance((demo.image_size, a), (demo.image_size, b), &seg(), c.points, &c.tps_rpm).unwrap()
    };
    assert!(d(&demo.images[0], &demo.images[0]) < 1e-6);
    let demo_steps: Vec<f64> = (0..steps).map(|t| d(&demo.images[t], &demo.images[t + 1])).collect();
    eprintln!("demonstration step distances (px): {demo_steps:?}");
    // Every step lands close to where the demonstration's did (measured: 0.5-4 px, mean 1.4 px,
    // against 8-18 px per demonstration step; the true states stay within a millimetre, the
    // rest is the registration of sampled mask points).
    for (t, dist) in run.distances_px.iter().enumerate() {
        assert!(*dist < 5.0, "step {t}: TPS-RPM distance {dist} px");
        assert!(
            *dist < 0.5 * demo_steps[t],
            "step {t}: {dist} px against {} px",
            demo_steps[t]
        );
    }
    let mean = run.distances_px.iter().sum::<f64>() / steps as f64;
    assert!(mean < 2.5, "mean TPS-RPM distance {mean} px");
    let last = segment(&run.images[steps], demo.image_size, &seg()).unwrap();
    let iou = last.iou(segment(&demo.images[steps], demo.image_size, &seg()).unwrap().flags());
    eprintln!("start IoU {iou0:.3}, final IoU {iou:.3}");
    assert!(iou0 > 0.9, "start IoU {iou0}");
    assert!(iou > 0.8, "final IoU {iou}");
}

/// Always picks the image's top-left corner (off the rope) and drags a little.
struct OffRope;

impl Policy for OffRope {
    fn name(&self) -> &str {
        "off_rope"
    }

    fn act(&self, current: &Observation<'_>, _goal: &Observation<'_>) -> Result<Action, PolicyError> {
        Action::new(current.size, PixelPoint::new(0.5, 0.5), 1.0, 0.03)
            .map_err(|e| PolicyError::NoAction(e.to_string()))
    }
}

#[test]
fn a_pick_off_the_rope_is_snapped_onto_it() {
    let cfg = DemoConfig {
        max_steps: 1,
        ..DemoConfig::default()
    };
    let demo = demonstrate(Shape::L, 2, &cfg).unwrap();
    let node = start_sim_node(&cfg);
    let mut robot = RobotClient::open(std::slice::from_ref(&node.endpoint), "imitate").unwrap();
    let start = serde_json::to_value(&demo.states[0]).unwrap();
    let run = imitate(
        &mut robot,
        &demo_images(&demo),
        Some(&start),
        Actor::Policy(&OffRope),
        &ImitateConfig::default(),
    )
    .unwrap();
    robot.close().unwrap();
    assert_eq!(run.snapped, vec![true]);
    let pick = run.actions[0].pick();
    let mask = segment(&run.images[0], demo.image_size, &seg()).unwrap();
    let w = demo.image_size.width as usize;
    assert!(
        mask.flags()[pick.y as usize * w + pick.x as usize],
        "snapped pick {pick:?} is not on the rope"
    );
    assert_eq!(run.distances_px.len(), 1);
    assert!(run.distances_px[0].is_finite());
}

#[test]
fn the_simulator_refuses_a_rope_state_it_cannot_read() {
    let cfg = DemoConfig::default();
    let node = start_sim_node(&cfg);
    let mut robot = RobotClient::open(std::slice::from_ref(&node.endpoint), "imitate").unwrap();
    let err = robot
        .reset(Some(&serde_json::json!({"segments": "none"})), "test")
        .unwrap_err();
    match err {
        ClientError::Refused { error, .. } => {
            assert_eq!(error.kind, "invalid", "{error:?}");
            assert!(error.message.contains("RopeState"), "{error:?}");
        }
        other => panic!("expected a refusal, got {other}"),
    }
    // The node keeps serving: an ordinary reset works.
    let (_, image) = robot.reset(None, "test").unwrap();
    assert_eq!(image.size, RopeWorld::new(cfg.sim.clone(), 1).unwrap().image_size());
    robot.close().unwrap();
}
