//! End to end over a ROS 2 key space: `ropeline sim serve --ros2` (the simulator as a ROS 2 robot
//! on rmw_zenoh) and `ropeline collect --key-space rmw_zenoh` as separate processes over loopback
//! Zenoh, then `ropeline ingest` of the logs; and the same through zenoh-bridge-ros2dds's keys.
//! The logs are ropeline's whichever key space the robot speaks, so ingest takes them alike.

mod common;

use common::{Proc, free_port};

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use ropeline_collect::{LoggedMessage, decode_topic, read_log};
use ropeline_schemas::bus::{ActionRequest, ActionResult, CameraImage, McapTopic, ResetResult};

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");
const SIZE: &str = "120";

fn sim_serve(endpoint: &str, key_space: &[&str]) -> Proc {
    let child = Command::new(BIN)
        .args([
            "sim", "serve", "--listen", endpoint, "--seed", "11", "--width", SIZE, "--height", SIZE,
        ])
        .args(key_space)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    Proc(child)
}

fn collect(out: &Path, endpoint: &str, key_space: &[&str], actions: u64) {
    let output = Command::new(BIN)
        .args([
            "collect",
            "--actions",
            &actions.to_string(),
            "--seed",
            "5",
            "--no-progress",
        ])
        .args(["--reset-every", "5", "--reply-timeout-s", "10", "--robot-wait-s", "60"])
        .args(["--connect", endpoint])
        .args(key_space)
        .arg("--out")
        .arg(out)
        .env("ROPELINE_JOBS_DIR", out.join("jobs"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "collect exited with {}: {stderr}",
        output.status
    );
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

fn messages(dir: &Path) -> Vec<LoggedMessage> {
    mcap_files(dir)
        .iter()
        .flat_map(|f| {
            let log = read_log(&std::fs::read(f).unwrap()).unwrap();
            assert!(log.has_summary, "{} is closed", f.display());
            log.messages
        })
        .collect()
}

/// `ropeline ingest` of `raw` into a new store: the transitions it reports (it must exit 0 with
/// nothing damaged).
fn ingest_transitions(raw: &Path) -> u64 {
    let work = tempfile::tempdir().unwrap();
    let report = work.path().join("report.json");
    let out = Command::new(BIN)
        .arg("--store")
        .arg(work.path().join("store"))
        .args(["ingest", "--no-progress"])
        .arg(raw)
        .arg("--report")
        .arg(&report)
        .env("ROPELINE_JOBS_DIR", work.path().join("jobs"))
        .env_remove("ROPELINE_FAILPOINT")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ingest exited with {}: {stderr}", out.status);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(report["totals"]["damaged"], 0, "{stderr}");
    assert_eq!(report["totals"]["damage"], 0, "{stderr}");
    report["totals"]["transitions"].as_u64().unwrap()
}

/// Collects `actions` from a simulator serving `serve_flags`, with a collector given
/// `collect_flags`, and checks the logs and their ingest.
fn collect_and_ingest(serve_flags: &[&str], collect_flags: &[&str], actions: u64) {
    let out = tempfile::tempdir().unwrap();
    let raw = out.path().join("raw");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _sim = sim_serve(&endpoint, serve_flags);
    collect(&raw, &endpoint, collect_flags, actions);

    let messages = messages(&raw);
    let requests: Vec<ActionRequest> = decode_topic(&messages, McapTopic::ActionRequest).unwrap();
    let results: BTreeMap<u64, ActionResult> = decode_topic::<ActionResult>(&messages, McapTopic::ActionResult)
        .unwrap()
        .into_iter()
        .map(|r| (r.action_id, r))
        .collect();
    let resets: Vec<ResetResult> = decode_topic(&messages, McapTopic::ResetResult).unwrap();
    assert_eq!(results.len() as u64, actions, "every action has its result");
    assert_eq!(requests.len() as u64, actions);
    assert!(resets.len() >= 2, "a reset every 5 actions, got {}", resets.len());
    let frames = |topic| -> BTreeSet<u64> {
        messages
            .iter()
            .filter(|m| m.topic == Some(topic))
            .map(|m| {
                CameraImage::from_cdr(&m.data).unwrap();
                u64::from(m.sequence)
            })
            .collect()
    };
    let (rgb, depth) = (frames(McapTopic::Rgb), frames(McapTopic::Depth));
    for r in results.values() {
        for id in [r.frame_before, r.frame_after] {
            assert!(
                rgb.contains(&id) && depth.contains(&id),
                "action {}: frame {id} missing",
                r.action_id
            );
        }
    }
    // State and events arrived as std_msgs/msg/String and are logged as ropeline's JSON.
    assert!(messages.iter().any(|m| m.topic == Some(McapTopic::State)));
    assert!(messages.iter().any(|m| m.topic == Some(McapTopic::Events)));
    let ok = results.values().filter(|r| r.ok).count() as u64;
    assert!(ok > 0);
    assert_eq!(ingest_transitions(&raw), ok, "one transition per completed action");
}

#[test]
fn collect_then_ingest_over_rmw_zenohs_key_space() {
    collect_and_ingest(&["--ros2"], &["--key-space", "rmw_zenoh"], 12);
}

#[test]
fn collect_over_zenoh_bridge_ros2dds_keys_in_another_domain_setting() {
    // The bridge's keys carry no domain; the collector's domain id is then ignored.
    collect_and_ingest(
        &["--key-space", "ros2dds"],
        &["--key-space", "ros2dds", "--domain-id", "4"],
        12,
    );
}

#[test]
fn a_collector_in_the_wrong_key_space_finds_no_robot_and_says_so() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _sim = sim_serve(&endpoint, &["--ros2", "--domain-id", "1"]);
    let output = Command::new(BIN)
        .args(["collect", "--actions", "1", "--no-progress", "--key-space", "rmw_zenoh"])
        .args(["--reply-timeout-s", "2", "--robot-wait-s", "3", "--connect", &endpoint])
        .arg("--out")
        .arg(out.path().join("raw"))
        .env("ROPELINE_JOBS_DIR", out.path().join("jobs"))
        .output()
        .unwrap();
    assert!(
        !output.status.success(),
        "domain 0 has no robot; the robot serves domain 1"
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("0/sim0/info/ropeline_interfaces::srv::dds_::JsonCall_"),
        "{stderr}"
    );
    let bad = Command::new(BIN)
        .args([
            "collect",
            "--actions",
            "1",
            "--key-space",
            "ros1",
            "--connect",
            &endpoint,
        ])
        .arg("--out")
        .arg(out.path().join("raw"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(stderr.contains("\"ros1\"") && stderr.contains("rmw_zenoh"), "{stderr}");
}
