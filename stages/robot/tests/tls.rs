//! The node behind TLS and access control, with certificates made at run time: a client with a
//! certificate of the node's CA is served; a client with another CA's certificate, or none, cannot
//! connect; and with an allow-list of certificate names, a client of the right CA but another name
//! gets no answer while the allowed one keeps working.

use std::time::Duration;

use ropeline_robot::test_ca::TestCa;
use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld};
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{JsonMessage, RobotInfo, RobotKeys};
use ropeline_schemas::link::{AccessControl, LinkConfig, TlsFiles};
use zenoh::Wait;

/// Removed when the test ends, whether it passes or panics.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("ropeline-tls-{name}-"))
        .tempdir()
        .unwrap()
}

fn start_node(tls: TlsFiles, access: AccessControl) -> LocalNode {
    let world = ScriptedWorld::with_image(ImageSize::new(32, 24)).unwrap();
    let config = NodeConfig {
        robot: "secure".into(),
        tls: Some(tls),
        access,
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn client(endpoint: &str, tls: Option<TlsFiles>) -> zenoh::Session {
    let link = LinkConfig {
        tls,
        ..LinkConfig::plain(&[], &[endpoint.to_owned()])
    };
    let json = match link.zenoh_json5() {
        Ok(json) => json,
        // A plain client of a TLS node: allowed to try, with its endpoint written as TCP.
        Err(_) => ropeline_schemas::link::zenoh_config_json5(&[], &[endpoint.replace("tls/", "tcp/")]),
    };
    zenoh::open(zenoh::Config::from_json5(&json).unwrap()).wait().unwrap()
}

/// The robot's info, or `None` if no reply came within `patience`.
fn info(session: &zenoh::Session, patience: Duration) -> Option<RobotInfo> {
    let key = RobotKeys::new("secure").unwrap().info();
    let deadline = std::time::Instant::now() + patience;
    while std::time::Instant::now() < deadline {
        let replies = session.get(&key).timeout(Duration::from_millis(500)).wait().unwrap();
        if let Ok(reply) = replies.recv() {
            let sample = reply.result().expect("info never fails");
            return Some(RobotInfo::from_json(&sample.payload().to_bytes()).unwrap());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

const CONNECTING: Duration = Duration::from_secs(15);
const REFUSED: Duration = Duration::from_secs(4);

#[test]
fn only_clients_with_a_certificate_of_the_nodes_ca_are_served() {
    let tmp = temp_dir("ca");
    let dir = tmp.path();
    let lab = TestCa::new(dir, "lab").unwrap();
    let rogue = TestCa::new(dir, "rogue").unwrap();
    let node = start_node(lab.issue("robot", None).unwrap(), AccessControl::Open);
    assert!(node.endpoint.starts_with("tls/127.0.0.1:"), "{}", node.endpoint);

    let good = client(&node.endpoint, Some(lab.issue("collector", None).unwrap()));
    let served = info(&good, CONNECTING).expect("a client with the lab's certificate is served");
    assert_eq!(served.calibration.image, ImageSize::new(32, 24));

    // Knows the lab's CA (so it trusts the node) but holds a certificate of another CA.
    let impostor = client(&node.endpoint, Some(rogue.issue("collector", Some(&lab)).unwrap()));
    assert!(
        info(&impostor, REFUSED).is_none(),
        "a certificate of another CA must be refused"
    );
    let plain = client(&node.endpoint, None);
    assert!(
        info(&plain, REFUSED).is_none(),
        "a plain TCP client must not reach a TLS node"
    );

    assert!(info(&good, REFUSED).is_some(), "the good client still works");
    drop((good, impostor, plain));
    node.stop().unwrap();
}

#[test]
fn access_control_serves_only_the_allowed_certificate_names() {
    let tmp = temp_dir("acl");
    let dir = tmp.path();
    let lab = TestCa::new(dir, "lab").unwrap();
    let node = start_node(
        lab.issue("robot", None).unwrap(),
        AccessControl::AllowClients(vec!["collector".into()]),
    );

    let collector = client(&node.endpoint, Some(lab.issue("collector", None).unwrap()));
    assert!(info(&collector, CONNECTING).is_some(), "the allowed client is served");
    let intruder = client(&node.endpoint, Some(lab.issue("intruder", None).unwrap()));
    assert!(
        info(&intruder, REFUSED).is_none(),
        "a certificate name outside the ACL gets no answer"
    );
    // The intruder's frames subscription gets nothing either, while the collector still works.
    let keys = RobotKeys::new("secure").unwrap();
    let frames = intruder.declare_subscriber(keys.rgb()).wait().unwrap();
    assert!(
        info(&collector, REFUSED).is_some(),
        "the allowed client keeps working beside the intruder"
    );
    let capture = collector
        .get(keys.capture())
        .timeout(Duration::from_secs(5))
        .wait()
        .unwrap();
    assert!(capture.recv().is_ok(), "the collector's capture is answered");
    assert!(
        frames.recv_timeout(Duration::from_secs(1)).unwrap().is_none(),
        "no frame reaches the intruder"
    );
    drop((frames, collector, intruder));
    node.stop().unwrap();
}

#[test]
fn zenoh_rules_from_a_file_apply() {
    let tmp = temp_dir("rules");
    let dir = tmp.path();
    let lab = TestCa::new(dir, "lab").unwrap();
    // Anyone of the lab may read `info`; nobody may reach `execute`.
    let rules = dir.join("acl.json5");
    std::fs::write(
        &rules,
        r#"{
  enabled: true,
  default_permission: "allow",
  rules: [{ id: "no_execute", key_exprs: ["ropeline/v1/secure/execute"], messages: ["query", "declare_queryable"],
            flows: ["ingress", "egress"], permission: "deny" }],
  subjects: [{ id: "everyone", link_protocols: ["tls"] }],
  policies: [{ rules: ["no_execute"], subjects: ["everyone"] }],
}"#,
    )
    .unwrap();
    let access = AccessControl::zenoh_rules(std::fs::read_to_string(&rules).unwrap()).unwrap();
    let node = start_node(lab.issue("robot", None).unwrap(), access);
    let session = client(&node.endpoint, Some(lab.issue("anyone", None).unwrap()));
    assert!(info(&session, CONNECTING).is_some(), "info is allowed");
    let keys = RobotKeys::new("secure").unwrap();
    let request = br#"{"action_id":1,"pick":{"x":5,"y":5},"theta_rad":1,"length_m":0.05,"source":"random"}"#;
    let replies = session
        .get(keys.execute())
        .payload(request.to_vec())
        .timeout(Duration::from_secs(3))
        .wait()
        .unwrap();
    assert!(replies.recv().is_err(), "execute is denied by the file's rule");
    drop(session);
    node.stop().unwrap();
}
