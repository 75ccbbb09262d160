//! The node over real loopback Zenoh, with a scripted world: bad requests get error replies that
//! say what is wrong, and the node then serves good ones with frames before and after.

use std::time::Duration;

use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld};
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{
    ActionResult, BusError, CameraImage, EventKind, FrameHeader, JsonMessage, ResetRequest, ResetResult, RobotEvent,
    RobotInfo, RobotKeys,
};
use ropeline_schemas::link::zenoh_config_json5;
use zenoh::Wait;

const SECOND: i64 = 1_000_000_000;

fn start_node() -> LocalNode {
    let world = ScriptedWorld::with_image(ImageSize::new(64, 48)).unwrap();
    let config = NodeConfig {
        robot: "test".into(),
        state_rate_hz: 2.0,
        seed: 1,
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn client(endpoint: &str) -> zenoh::Session {
    let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], &[endpoint.to_owned()])).unwrap();
    zenoh::open(config).wait().unwrap()
}

/// Sends a query and returns its single reply (Ok payload or error payload).
fn ask(session: &zenoh::Session, key: &str, payload: Option<&[u8]>) -> Result<Vec<u8>, Vec<u8>> {
    for _ in 0..100 {
        let mut get = session.get(key).timeout(Duration::from_secs(10));
        if let Some(p) = payload {
            get = get.payload(p.to_vec());
        }
        let replies = get.wait().unwrap();
        if let Ok(reply) = replies.recv() {
            return match reply.result() {
                Ok(s) => Ok(s.payload().to_bytes().into_owned()),
                Err(e) => Err(e.payload().to_bytes().into_owned()),
            };
        }
        // The session is still connecting: no queryable matched yet.
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("no reply on {key}");
}

fn request(pick_x: f64, pick_y: f64, theta: f64, length: f64) -> Vec<u8> {
    format!(r#"{{"action_id":1,"pick":{{"x":{pick_x},"y":{pick_y}}},"theta_rad":{theta},"length_m":{length},"source":"random"}}"#)
        .into_bytes()
}

#[test]
fn bad_requests_get_error_replies_and_the_node_keeps_serving() {
    let node = start_node();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("test").unwrap();
    let info = RobotInfo::from_json(&ask(&session, &keys.info(), None).unwrap()).unwrap();
    assert_eq!(info.calibration.image, ImageSize::new(64, 48));

    let cases: Vec<(&str, Vec<u8>, &str, &str)> = vec![
        (
            "pick outside image",
            request(64.0, 10.0, 1.0, 0.05),
            "invalid",
            "not a finite point inside the 64x48 image",
        ),
        ("negative pick", request(-1.0, 10.0, 1.0, 0.05), "invalid", "pick point"),
        (
            "NaN pick",
            br#"{"action_id":1,"pick":{"x":NaN,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#.to_vec(),
            "malformed",
            "ActionRequest",
        ),
        (
            "NaN as null",
            br#"{"action_id":1,"pick":{"x":null,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#.to_vec(),
            "malformed",
            "ActionRequest",
        ),
        (
            "length too long",
            request(10.0, 10.0, 1.0, 0.16),
            "invalid",
            "length 0.16 m is outside",
        ),
        ("length too short", request(10.0, 10.0, 1.0, 0.009), "invalid", "length"),
        ("theta too big", request(10.0, 10.0, 6.3, 0.05), "invalid", "θ = 6.3"),
        ("theta negative", request(10.0, 10.0, -0.5, 0.05), "invalid", "θ"),
        (
            "malformed payload",
            b"pick it up".to_vec(),
            "malformed",
            "ActionRequest",
        ),
        (
            "missing field",
            br#"{"action_id":1}"#.to_vec(),
            "malformed",
            "missing field",
        ),
        ("empty payload", Vec::new(), "malformed", "ActionRequest"),
    ];
    for (name, payload, kind, needle) in cases {
        let err = ask(&session, &keys.execute(), Some(&payload)).expect_err(name);
        let err = BusError::from_json(&err).unwrap();
        assert_eq!(err.kind, kind, "{name}: {err:?}");
        assert!(
            err.message.contains(needle),
            "{name}: {:?} should mention {needle:?}",
            err.message
        );
    }
    let reset_err = BusError::from_json(&ask(&session, &keys.reset(), Some(b"{}")).unwrap_err()).unwrap();
    assert_eq!(reset_err.kind, "malformed");

    // And a good request is served, with frame ids and timing.
    let ok = ActionResult::from_json(&ask(&session, &keys.execute(), Some(&request(10.0, 10.0, 1.0, 0.05))).unwrap())
        .unwrap();
    assert!(ok.ok && ok.grasped && ok.settled);
    assert_eq!((ok.started_at_ns, ok.settled_at_ns), (0, 30 * SECOND));
    // Frame before (0), 29 frames at 1..29 s, frame after (30).
    assert_eq!((ok.frame_before, ok.frame_after), (0, 30));
    // Repeating the same request returns the cached result without moving the robot.
    let again =
        ActionResult::from_json(&ask(&session, &keys.execute(), Some(&request(10.0, 10.0, 1.0, 0.05))).unwrap())
            .unwrap();
    assert_eq!(again, ok);
}

#[test]
fn a_reset_to_a_given_rope_state_is_refused_by_a_world_that_cannot_do_it() {
    let node = start_node();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("test").unwrap();
    let to_state = ResetRequest {
        reset_id: 1,
        reason: "demonstration_start".into(),
        rope_state: Some(serde_json::json!({"segments": [], "radius_m": 0.0065, "segment_length_m": 0.025})),
    };
    let err = BusError::from_json(&ask(&session, &keys.reset(), Some(&to_state.to_json())).unwrap_err()).unwrap();
    assert_eq!(err.kind, "unavailable", "{err:?}");
    assert!(err.message.contains("rope_state"), "{err:?}");
    // The same reset without a state is served.
    let plain = ResetRequest {
        rope_state: None,
        ..to_state
    };
    let done = ResetResult::from_json(&ask(&session, &keys.reset(), Some(&plain.to_json())).unwrap()).unwrap();
    assert_eq!(done.reset_id, 1);
}

#[test]
fn frames_states_and_events_are_published_around_an_action() {
    let node = start_node();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("test").unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let _sub = session
        .declare_subscriber(keys.all())
        .callback(move |s| {
            let header = s.attachment().map(|a| FrameHeader::decode(&a.to_bytes()).unwrap());
            tx.send((s.key_expr().to_string(), s.payload().to_bytes().into_owned(), header))
                .unwrap();
        })
        .wait()
        .unwrap();
    ask(&session, &keys.info(), None).unwrap();
    std::thread::sleep(Duration::from_millis(300)); // let the subscription propagate
    let unstable = br#"{"action_id":9,"pick":{"x":50.5,"y":10},"theta_rad":1,"length_m":0.05,"source":"active"}"#;
    let failed = ActionResult::from_json(&ask(&session, &keys.execute(), Some(unstable)).unwrap()).unwrap();
    assert!(!failed.ok);
    assert!(failed.error.as_deref().unwrap().contains("rope exploded"));
    std::thread::sleep(Duration::from_millis(300));
    let samples: Vec<_> = rx.try_iter().collect();
    let rgb: Vec<_> = samples.iter().filter(|s| s.0 == keys.rgb()).collect();
    let depth: Vec<_> = samples.iter().filter(|s| s.0 == keys.depth()).collect();
    assert_eq!(rgb.len(), 31, "frame before, 29 in between, frame after");
    assert_eq!(depth.len(), 31);
    let ids: Vec<u64> = rgb.iter().map(|s| s.2.unwrap().frame_id).collect();
    assert_eq!(ids, (0..31).collect::<Vec<_>>());
    for s in &rgb {
        let img = CameraImage::from_cdr(&s.1).unwrap();
        assert_eq!(img.stamp_ns, s.2.unwrap().stamp_ns);
        assert_eq!(img.size, ImageSize::new(64, 48));
    }
    let states = samples.iter().filter(|s| s.0 == keys.state()).count();
    assert_eq!(states, 59 + 1, "2 Hz strictly inside 30 s, plus the final state");
    let events: Vec<EventKind> = samples
        .iter()
        .filter(|s| s.0 == keys.events())
        .map(|s| RobotEvent::from_json(&s.1).unwrap().event)
        .collect();
    assert!(events.contains(&EventKind::ActionStarted { action_id: 9 }));
    assert!(events.contains(&EventKind::PhysicsUnstable {
        reason: "rope exploded".into(),
        recovered: true
    }));
    assert_eq!(
        events.last(),
        Some(&EventKind::ActionFinished {
            action_id: 9,
            ok: false
        })
    );
}

#[test]
fn an_unchanged_world_is_not_sent_twice_the_next_action_names_the_last_frame() {
    let node = start_node();
    let session = client(&node.endpoint);
    let keys = RobotKeys::new("test").unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let _sub = session
        .declare_subscriber(keys.rgb())
        .callback(move |s| {
            tx.send(s.attachment().map(|a| FrameHeader::decode(&a.to_bytes()).unwrap()))
                .unwrap()
        })
        .wait()
        .unwrap();
    ask(&session, &keys.info(), None).unwrap();
    std::thread::sleep(Duration::from_millis(300)); // let the subscription propagate
    let act = |id: u64| {
        let payload =
            format!(r#"{{"action_id":{id},"pick":{{"x":10,"y":10}},"theta_rad":1,"length_m":0.05,"source":"random"}}"#);
        ActionResult::from_json(&ask(&session, &keys.execute(), Some(payload.as_bytes())).unwrap()).unwrap()
    };
    let first = act(1);
    let second = act(2);
    let reset = ResetRequest {
        reset_id: 1,
        reason: "test".into(),
        rope_state: None,
    };
    let reset = ResetResult::from_json(&ask(&session, &keys.reset(), Some(&reset.to_json())).unwrap()).unwrap();
    let third = act(3);
    assert_eq!(
        second.frame_before, first.frame_after,
        "back-to-back actions share a frame"
    );
    assert_eq!(reset.frame_before, second.frame_after);
    assert_eq!(
        third.frame_before, reset.frame_after,
        "the reset's after frame is the next before"
    );
    assert!(third.frame_after > third.frame_before);
    std::thread::sleep(Duration::from_millis(300));
    let ids: Vec<u64> = rx.try_iter().map(|h| h.unwrap().frame_id).collect();
    assert_eq!(
        ids,
        (0..=third.frame_after).collect::<Vec<_>>(),
        "every frame id published once, in order"
    );
}
