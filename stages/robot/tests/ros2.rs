//! The node in rmw_zenoh's key space, seen over loopback Zenoh the way a ROS 2 node on rmw_zenoh
//! sees it: liveliness tokens that announce the node, its publishers and its services; images,
//! camera info and JSON strings on the data keys of their ROS 2 types, each with rmw_zenoh's
//! attachment; and services that take and answer `ropeline_interfaces/srv/JsonCall` in CDR.

use std::time::{Duration, Instant};

use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld};
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{
    ActionResult, CameraImage, CameraInfo, JsonMessage, KeySpace, ResetRequest, RobotInfo, Ros2Attachment,
    json_call_request_to_cdr, json_call_response_from_cdr, string_from_cdr,
};
use ropeline_schemas::link::zenoh_config_json5;
use zenoh::Wait;

/// ROS 2 Jazzy's `sensor_msgs/msg/Image` type hash (share/sensor_msgs/msg/Image.json).
const IMAGE: &str =
    "sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";
/// `std_msgs/msg/String`, as in ros2/rmw_zenoh docs/design.md's `chatter` example.
const STRING: &str =
    "std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";

fn start_node(domain_id: u32) -> LocalNode {
    let world = ScriptedWorld::with_image(ImageSize::new(64, 48)).unwrap();
    let config = NodeConfig {
        robot: "arm1".into(),
        state_rate_hz: 2.0,
        key_space: KeySpace::from_name("rmw_zenoh", domain_id).unwrap(),
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn session(endpoint: &str) -> zenoh::Session {
    let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], &[endpoint.to_owned()])).unwrap();
    zenoh::open(config).wait().unwrap()
}

/// Calls a service as rmw_zenoh's clients do: a JsonCall request with an attachment, to the
/// complete queryable; returns the response and the reply's attachment.
fn call(s: &zenoh::Session, key: &str, json: &[u8], seq: i64) -> (Result<String, String>, Ros2Attachment) {
    let request = Ros2Attachment {
        sequence_number: seq,
        source_timestamp_ns: 1,
        gid: [7; 16],
    };
    let started = Instant::now();
    loop {
        let replies = s
            .get(key)
            .target(zenoh::query::QueryTarget::AllComplete)
            .payload(json_call_request_to_cdr(json).unwrap())
            .attachment(request.encode().to_vec())
            .timeout(Duration::from_secs(10))
            .wait()
            .unwrap();
        if let Ok(reply) = replies.recv() {
            let sample = reply.result().expect("a ROS 2 service answers with an ordinary reply");
            let response = json_call_response_from_cdr(&sample.payload().to_bytes()).unwrap();
            let attachment = Ros2Attachment::decode(&sample.attachment().unwrap().to_bytes()).unwrap();
            return (response, attachment);
        }
        assert!(started.elapsed() < Duration::from_secs(20), "no answer on {key}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn tokens(s: &zenoh::Session, domain_id: u32) -> Vec<String> {
    let started = Instant::now();
    loop {
        let replies = s
            .liveliness()
            .get(format!("@ros2_lv/{domain_id}/**"))
            .timeout(Duration::from_secs(5))
            .wait()
            .unwrap();
        let mut keys: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
            .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
            .collect();
        if !keys.is_empty() || started.elapsed() > Duration::from_secs(20) {
            keys.sort();
            return keys;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_ros_2_node_on_rmw_zenoh_sees_the_robot_as_a_ros_2_node() {
    let node = start_node(3);
    let s = session(&node.endpoint);

    // The graph: the node /arm1/ropeline_robot, its publishers (MP) and services (SS).
    let tokens = tokens(&s, 3);
    let zid = tokens[0].split('/').nth(2).unwrap().to_owned();
    assert!(
        tokens.contains(&format!("@ros2_lv/3/{zid}/0/0/NN/%/%arm1/ropeline_robot")),
        "{tokens:#?}"
    );
    assert!(
        tokens.contains(&format!(
            "@ros2_lv/3/{zid}/0/1/MP/%/%arm1/ropeline_robot/%arm1%camera%color%image_raw/{IMAGE}/::2,:,:,:,,"
        )),
        "{tokens:#?}"
    );
    for service in ["info", "capture", "execute", "reset"] {
        assert!(
            tokens.iter().any(|t| t.contains(&format!(
                "/SS/%/%arm1/ropeline_robot/%arm1%{service}/ropeline_interfaces::srv::dds_::JsonCall_/RIHS01_"
            ))),
            "no service {service}: {tokens:#?}"
        );
    }

    let rgb_key = format!("3/arm1/camera/color/image_raw/{IMAGE}");
    let (tx, rx) = crossbeam_channel::unbounded();
    let _sub = s
        .declare_subscriber("3/arm1/**")
        .callback(move |sample| {
            let attachment = sample.attachment().map(|a| a.to_bytes().into_owned());
            let _ = tx.send((
                sample.key_expr().to_string(),
                sample.payload().to_bytes().into_owned(),
                attachment,
            ));
        })
        .wait()
        .unwrap();

    // Services: info, then a reset, a refused request and an action, each answer echoing the
    // request's sequence number and client GID.
    let info_key = "3/arm1/info/ropeline_interfaces::srv::dds_::JsonCall_/";
    let info_key = format!("{info_key}{}", ropeline_schemas::bus::RosType::JsonCall.hash());
    let (info, attachment) = call(&s, &info_key, b"{}", 41);
    let info = RobotInfo::from_json(info.unwrap().as_bytes()).unwrap();
    assert_eq!(
        (info.robot.as_str(), attachment.sequence_number, attachment.gid),
        ("arm1", 41, [7; 16])
    );

    let service = |name: &str| {
        format!(
            "3/arm1/{name}/ropeline_interfaces::srv::dds_::JsonCall_/{}",
            ropeline_schemas::bus::RosType::JsonCall.hash()
        )
    };
    let reset = ResetRequest {
        reset_id: 1,
        reason: "test".into(),
        rope_state: None,
    };
    let (reset_reply, _) = call(&s, &service("reset"), &reset.to_json(), 42);
    assert!(reset_reply.is_ok(), "{reset_reply:?}");
    let (refused, attachment) = call(&s, &service("execute"), b"{\"action_id\":1}", 43);
    let refused = refused.expect_err("a malformed request is answered ok = false");
    assert!(refused.contains("\"kind\":\"malformed\""), "{refused}");
    assert_eq!(attachment.sequence_number, 43);
    let action = br#"{"action_id":2,"pick":{"x":30,"y":20},"theta_rad":1.0,"length_m":0.05,"source":"random"}"#;
    let (result, _) = call(&s, &service("execute"), action, 44);
    let result = ActionResult::from_json(result.unwrap().as_bytes()).unwrap();
    assert!(result.ok);

    // Topics: the frames the action named, on the Image key with rmw_zenoh's attachment (the
    // sequence number is the frame id, the timestamp the image's stamp); camera info beside them;
    // state as a JSON string.
    let mut frames = Vec::new();
    let mut camera_info = None;
    let mut state = None;
    let deadline = Instant::now() + Duration::from_secs(20);
    while (!frames.contains(&result.frame_after) || camera_info.is_none() || state.is_none())
        && Instant::now() < deadline
    {
        let Ok((key, payload, attachment)) = rx.recv_timeout(Duration::from_secs(1)) else {
            continue;
        };
        if key == rgb_key {
            let a = Ros2Attachment::decode(&attachment.expect("every sample carries the attachment")).unwrap();
            let image = CameraImage::from_cdr(&payload).unwrap();
            assert_eq!(a.source_timestamp_ns, image.stamp_ns);
            frames.push(a.sequence_number as u64);
        } else if key.starts_with("3/arm1/camera/color/camera_info/sensor_msgs::msg::dds_::CameraInfo_/RIHS01_") {
            let info = CameraInfo::from_cdr(&payload).unwrap();
            assert_eq!(info.size, ImageSize::new(64, 48));
            assert_eq!(
                (info.k[2], info.k[5], info.k[8]),
                (32.0, 24.0, 1.0),
                "principal point at the centre"
            );
            camera_info = Some(info);
        } else if key == format!("3/arm1/robot/state/{STRING}") {
            let json = string_from_cdr(&payload).unwrap();
            assert!(json.contains("\"gripper\""), "{json}");
            state = Some(json);
        }
    }
    assert!(
        frames.contains(&result.frame_after),
        "frames {frames:?}, after {}",
        result.frame_after
    );
    assert!(camera_info.is_some() && state.is_some());
    drop(s);
    node.stop().unwrap();
}
