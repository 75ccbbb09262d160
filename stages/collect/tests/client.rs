//! The robot client asked request by request, against a robot node serving a scripted world over
//! loopback Zenoh: each request returns the frame the robot published after it, a recorded run
//! reads back as a collector log, and refusals and a silent endpoint are clear errors.

use std::time::{Duration, Instant};

use ropeline_collect::{ClientError, RecorderConfig, RobotClient, read_log};
use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld, free_loopback_port};
use ropeline_schemas::bus::{ActionResult, McapTopic};
use ropeline_schemas::{Action, ImageSize, PixelPoint, Source};

const SIZE: ImageSize = ImageSize::new(40, 40);

/// One periodic frame per second of robot time: an action (30 s) publishes 29 frames between its
/// before and after frames, which the client must skip.
fn serve() -> LocalNode {
    let world = ScriptedWorld::with_image(SIZE).unwrap();
    let config = NodeConfig {
        robot: "scripted".into(),
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

/// The row of the scripted world's red rope in an `rgb8` image.
fn rope_row(rgb: &[u8]) -> Option<usize> {
    rgb.chunks(3)
        .position(|p| p[0] > 150 && p[1] < 100)
        .map(|i| i / SIZE.width as usize)
}

#[test]
fn requests_return_the_frame_after_and_the_run_is_recorded() {
    let node = serve();
    let mut client = RobotClient::open(std::slice::from_ref(&node.endpoint), "scripted").unwrap();
    let info = client.info().unwrap();
    assert_eq!(info.robot, "scripted");
    assert_eq!(info.calibration.image, SIZE);
    let logs = tempfile::tempdir().unwrap();
    client.record_to(RecorderConfig::new(logs.path(), "client"), 5).unwrap();

    let (reset, after_reset) = client.reset(None, "test").unwrap();
    assert_eq!(after_reset.size, SIZE);
    let action = Action::new(SIZE, PixelPoint::new(10.5, 20.5), 1.0, 0.05).unwrap();
    let (result, after_action) = client.execute(&action, Source::Random).unwrap();
    assert!(result.ok, "{result:?}");
    assert_eq!(
        result.frame_after - result.frame_before,
        30,
        "29 periodic frames in between"
    );
    // The scripted rope moves down by 1 + 5 rows per 5 cm action.
    let (row0, row1) = (
        rope_row(&after_reset.data).unwrap(),
        rope_row(&after_action.data).unwrap(),
    );
    assert_eq!(row1, (row0 + 6) % SIZE.height as usize);
    // The world has not moved since: a captured frame shows the same rope.
    let captured = client.capture().unwrap();
    assert_eq!(captured.data, after_action.data);

    let files = client.finish_recording().unwrap();
    client.close().unwrap();
    assert_eq!(files.len(), 1);
    let log = read_log(&std::fs::read(&files[0]).unwrap()).unwrap();
    let count = |t: McapTopic| log.messages.iter().filter(|m| m.topic == Some(t)).count();
    assert_eq!(count(McapTopic::ResetRequest), 1);
    assert_eq!(count(McapTopic::ResetResult), 1);
    assert_eq!(count(McapTopic::ActionRequest), 1);
    // The frames before and after the reset and after the action, and the captured one; no
    // periodic ones.
    let frames: Vec<u64> = log
        .messages
        .iter()
        .filter(|m| m.topic == Some(McapTopic::Rgb))
        .map(|m| u64::from(m.sequence))
        .collect();
    let logged: Vec<ActionResult> = log.decoded(McapTopic::ActionResult).unwrap();
    assert_eq!(logged, std::slice::from_ref(&result));
    // The action starts from the world the reset left: its before frame is the reset's after.
    assert_eq!(result.frame_before, reset.frame_after);
    assert_eq!(frames.len(), 4, "{frames:?}");
    for id in [
        reset.frame_before,
        reset.frame_after,
        result.frame_before,
        result.frame_after,
    ] {
        assert!(frames.contains(&id), "frame {id} not in {frames:?}");
    }
    assert_eq!(log.metadata.unwrap()["collector_seed"], "5");
}

#[test]
fn a_slipped_action_is_logged_with_its_slip() {
    // The scripted world slips picks at x in [52, 53): it needs an image wider than 53 px.
    let size = ImageSize::new(64, 48);
    let world = ScriptedWorld::with_image(size).unwrap();
    let config = NodeConfig {
        robot: "scripted".into(),
        frame_rate_hz: 0.0,
        ..NodeConfig::default()
    };
    let node = LocalNode::serve(world, config).unwrap();
    let mut client = RobotClient::open(std::slice::from_ref(&node.endpoint), "scripted").unwrap();
    let logs = tempfile::tempdir().unwrap();
    client.record_to(RecorderConfig::new(logs.path(), "slip"), 1).unwrap();
    let mut results = Vec::new();
    for x in [10.5, 52.5] {
        let action = Action::new(size, PixelPoint::new(x, 20.5), 1.0, 0.05).unwrap();
        results.push(client.execute(&action, Source::Random).unwrap().0);
    }
    assert_eq!(results.iter().map(|r| r.slipped).collect::<Vec<_>>(), [false, true]);
    let files = client.finish_recording().unwrap();
    client.close().unwrap();
    let log = read_log(&std::fs::read(&files[0]).unwrap()).unwrap();
    let logged: Vec<ActionResult> = log.decoded(McapTopic::ActionResult).unwrap();
    assert_eq!(logged, results, "the log holds the robot's results unchanged");
    let raw = log
        .messages
        .iter()
        .filter(|m| m.topic == Some(McapTopic::ActionResult))
        .map(|m| String::from_utf8(m.data.clone()).unwrap())
        .collect::<Vec<_>>();
    assert!(raw[1].contains("\"slipped\":true"), "{}", raw[1]);
}

#[test]
fn refusals_and_a_silent_endpoint_are_clear_errors() {
    let node = serve();
    let mut client = RobotClient::open(std::slice::from_ref(&node.endpoint), "scripted").unwrap();
    // The scripted world cannot be placed in a state, nor report one.
    match client.reset(Some(&serde_json::json!({"segments": []})), "test") {
        Err(ClientError::Refused { key, error }) => {
            assert!(key.ends_with("/reset"), "{key}");
            assert_eq!(error.kind, "unavailable", "{error:?}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    match client.true_state::<serde_json::Value>() {
        Err(ClientError::Refused { error, .. }) => assert_eq!(error.kind, "unavailable"),
        other => panic!("expected a refusal, got {other:?}"),
    }
    // The node keeps serving after refusing.
    assert_eq!(client.reset(None, "test").unwrap().1.size, SIZE);
    client.close().unwrap();

    let nobody = format!("tcp/127.0.0.1:{}", free_loopback_port().unwrap());
    let mut lonely = RobotClient::open(&[nobody], "scripted").unwrap();
    lonely.timeout = Duration::from_millis(300);
    let started = Instant::now();
    let err = lonely.info().unwrap_err();
    assert!(
        matches!(err, ClientError::NoRobot { .. } | ClientError::Timeout { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("scripted/info"), "{err}");
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "gave up after {:?}",
        started.elapsed()
    );
    assert!(matches!(
        RobotClient::open(&[], "not a key chunk"),
        Err(ClientError::BadRobotName(_))
    ));
}

/// The liveliness tokens under `prefix` that a session sees, once some of `node` are there.
fn tokens_of(s: &zenoh::Session, prefix: &str, node: &str) -> Vec<String> {
    use zenoh::Wait;
    let started = Instant::now();
    loop {
        let replies = s
            .liveliness()
            .get(format!("{prefix}/**"))
            .timeout(Duration::from_secs(5))
            .wait()
            .unwrap();
        let mut keys: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
            .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
            .filter(|k| k.contains(node))
            .collect();
        if !keys.is_empty() || started.elapsed() > Duration::from_secs(20) {
            keys.sort();
            return keys;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn on_rmw_zenoh_the_client_is_a_ros_2_node_with_its_subscription_and_service_clients() {
    use ropeline_schemas::bus::{KeySpace, RobotKeys};
    let space = KeySpace::from_name("rmw_zenoh", 4).unwrap();
    let config = NodeConfig {
        robot: "arm1".into(),
        key_space: space,
        ..NodeConfig::default()
    };
    let node = LocalNode::serve(ScriptedWorld::with_image(SIZE).unwrap(), config).unwrap();
    // Zenoh peers do not route between other peers: the graph's session connects to the robot and
    // listens, and the client connects to it as well as to the robot.
    let graph_endpoint = {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        format!("tcp/127.0.0.1:{port}")
    };
    let graph_link = ropeline_schemas::link::LinkConfig::plain(
        std::slice::from_ref(&graph_endpoint),
        std::slice::from_ref(&node.endpoint),
    );
    let graph = ropeline_collect::open_session(&graph_link).unwrap();
    let link = ropeline_schemas::link::LinkConfig::plain(&[], &[node.endpoint.clone(), graph_endpoint]);
    let mut client = RobotClient::open_keys(&link, RobotKeys::in_space("arm1", space).unwrap()).unwrap();
    assert_eq!(client.info().unwrap().robot, "arm1");
    let tokens = tokens_of(&graph, "@ros2_lv/4", "/ropeline_collector");
    let zid = tokens[0].split('/').nth(2).unwrap().to_owned();
    let node_token = format!("@ros2_lv/4/{zid}/0/0/NN/%/%arm1/ropeline_collector");
    assert!(tokens.contains(&node_token), "{tokens:#?}");
    let kinds: Vec<(&str, &str)> = tokens
        .iter()
        .filter_map(|t| {
            let c: Vec<&str> = t.split('/').collect();
            Some((*c.get(5)?, *c.get(9)?))
        })
        .collect();
    assert!(kinds.contains(&("MS", "%arm1%camera%color%image_raw")), "{tokens:#?}");
    for service in ["info", "capture", "execute", "reset", "sim%true_state"] {
        assert!(
            kinds.contains(&("SC", format!("%arm1%{service}").as_str())),
            "{service}: {tokens:#?}"
        );
    }
    assert_eq!(tokens.len(), 1 + 1 + 5, "{tokens:#?}");
    // The robot's own node is a different one.
    assert!(!tokens_of(&graph, "@ros2_lv/4", "/ropeline_robot").is_empty());
    client.close().unwrap();
}
