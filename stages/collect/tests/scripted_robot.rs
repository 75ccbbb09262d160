//! The collector against a robot node serving a scripted world, in one process over loopback
//! Zenoh: actions, resets, frames around every action, and a valid MCAP file.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use ropeline_collect::{CollectConfig, RandomPolicy, RecorderConfig, collect, decode_topic, read_log};
use ropeline_robot::{LocalNode, NodeConfig, ScriptedWorld};
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{ActionRequest, ActionResult, JsonMessage, McapTopic, ResetResult};

fn serve() -> LocalNode {
    let world = ScriptedWorld::with_image(ImageSize::new(40, 40)).unwrap();
    let config = NodeConfig {
        robot: "scripted".into(),
        state_rate_hz: 5.0,
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn run(
    actions: u64,
    seed: u64,
) -> (
    ropeline_collect::CollectSummary,
    Vec<ropeline_collect::LogContents>,
    tempfile::TempDir,
) {
    let node = serve();
    let endpoint = node.endpoint.clone();
    let out = tempfile::tempdir().unwrap();
    let mut recorder = RecorderConfig::new(out.path(), "scripted");
    recorder.rotate_bytes = Some(2 << 20);
    let mut config = CollectConfig::new(vec![endpoint], "scripted", recorder);
    config.actions = actions;
    config.seed = seed;
    config.reply_timeout = Duration::from_secs(10);
    config.robot_wait = Duration::from_secs(20);
    let stop = AtomicBool::new(false);
    let summary = collect(config, &mut RandomPolicy::new(seed), &stop).unwrap();
    node.stop().unwrap();
    let logs = summary
        .files
        .iter()
        .map(|f| read_log(&std::fs::read(f).unwrap()).unwrap())
        .collect();
    (summary, logs, out)
}

#[test]
fn collects_actions_and_resets_into_closed_indexed_files() {
    let (summary, logs, _out) = run(120, 1);
    assert_eq!(summary.actions, 120);
    assert!(summary.resets >= 2, "reset every 50 actions: {}", summary.resets);
    // The scripted world's pick at x in [50, 51) never happens in a 40 px image: no failures.
    assert_eq!(summary.failed_actions, 0);
    assert!(logs.len() >= 2, "2 MiB rotation gives several files");
    let mut messages = Vec::new();
    for log in &logs {
        assert!(log.has_summary && log.indexed_chunks > 0);
        assert_eq!(log.stats_message_count, log.messages.len() as u64);
        let meta = log.metadata.as_ref().unwrap();
        assert_eq!(meta["robot"], "scripted");
        assert_eq!(meta["collector_seed"], "1");
        messages.extend(log.messages.iter().cloned());
    }
    let frames: BTreeSet<u32> = messages
        .iter()
        .filter(|m| m.topic == Some(McapTopic::Rgb))
        .map(|m| m.sequence)
        .collect();
    let depth: BTreeSet<u32> = messages
        .iter()
        .filter(|m| m.topic == Some(McapTopic::Depth))
        .map(|m| m.sequence)
        .collect();
    assert_eq!(frames, depth);
    let requests: Vec<ActionRequest> = decode_topic(&messages, McapTopic::ActionRequest).unwrap();
    let results: BTreeMap<u64, ActionResult> = decode_topic::<ActionResult>(&messages, McapTopic::ActionResult)
        .unwrap()
        .into_iter()
        .map(|r| (r.action_id, r))
        .collect();
    assert_eq!(requests.len(), 120);
    for r in &requests {
        let res = &results[&r.action_id];
        assert!(frames.contains(&(res.frame_before as u32)) && frames.contains(&(res.frame_after as u32)));
        assert_eq!(
            res.frame_after - res.frame_before,
            30,
            "29 periodic frames in 30 s of robot time"
        );
    }
    let resets = messages
        .iter()
        .filter(|m| m.topic == Some(McapTopic::ResetResult))
        .count();
    assert_eq!(resets as u64, summary.resets);
    let _ = ResetResult::from_json(
        &messages
            .iter()
            .find(|m| m.topic == Some(McapTopic::ResetResult))
            .unwrap()
            .data,
    )
    .unwrap();
    for log in &logs {
        for w in log.messages.windows(2) {
            assert!(w[1].log_time >= w[0].log_time);
        }
        // Each file stands alone: every result's frames are in the file that holds the result.
        let in_file: BTreeSet<u32> = log
            .messages
            .iter()
            .filter(|m| m.topic == Some(McapTopic::Rgb))
            .map(|m| m.sequence)
            .collect();
        for r in log.decoded::<ActionResult>(McapTopic::ActionResult).unwrap() {
            assert!(
                in_file.contains(&(r.frame_before as u32)) && in_file.contains(&(r.frame_after as u32)),
                "action {}: a frame is in another file",
                r.action_id
            );
        }
    }
    assert!(summary.robot_time_ns >= 120 * 30_000_000_000);
}

#[test]
fn the_same_seed_gives_the_same_payloads() {
    let payloads = |logs: &[ropeline_collect::LogContents]| -> Vec<(String, Vec<u8>)> {
        logs.iter()
            .flat_map(|l| l.messages.iter().map(|m| (m.topic_name.clone(), m.data.clone())))
            .collect()
    };
    let (_, a, _ka) = run(55, 4);
    let (_, b, _kb) = run(55, 4);
    let (_, c, _kc) = run(55, 5);
    assert!(payloads(&a) == payloads(&b), "same seed, same messages");
    assert!(payloads(&a) != payloads(&c), "another seed, other actions");
}
