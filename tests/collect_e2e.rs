//! End to end: the robot node (`ropeline sim serve`) and the collector (`ropeline collect`) as
//! separate processes over loopback Zenoh, and the MCAP logs they leave behind.

mod common;

use common::{Proc, free_port};

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ropeline_collect::{LoggedMessage, decode_topic, read_log};
use ropeline_robot::test_ca::TestCa;
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, CameraImage, CollectorEvent, JsonMessage, McapTopic, ResetResult,
};
use ropeline_schemas::link::TlsFiles;

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");
/// Small images keep the test quick; the protocol is the same at any size.
const SIZE: &str = "120";

fn sim_serve(endpoint: &str, seed: u64) -> Proc {
    let child = Command::new(BIN)
        .args([
            "sim",
            "serve",
            "--listen",
            endpoint,
            "--seed",
            &seed.to_string(),
            "--width",
            SIZE,
            "--height",
            SIZE,
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    Proc(child)
}

fn collect_cmd(out: &Path, actions: u64, seed: u64) -> Command {
    collect_waiting(out, actions, seed, "60")
}

/// A collector that gives up on a silent robot after `robot_wait_s` seconds.
fn collect_waiting(out: &Path, actions: u64, seed: u64, robot_wait_s: &str) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.args([
        "collect",
        "--actions",
        &actions.to_string(),
        "--seed",
        &seed.to_string(),
        "--no-progress",
    ])
    .arg("--out")
    .arg(out)
    .args([
        "--width",
        SIZE,
        "--height",
        SIZE,
        "--reply-timeout-s",
        "5",
        "--robot-wait-s",
        robot_wait_s,
    ]);
    cmd
}

fn signal(child: &Child, sig: &str) {
    let status = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(started.elapsed() < limit, "process did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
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

fn total_size(dir: &Path) -> u64 {
    mcap_files(dir)
        .iter()
        .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
        .sum()
}

fn wait_for_size(dir: &Path, bytes: u64, child: &mut Child) {
    let started = Instant::now();
    while total_size(dir) < bytes {
        assert!(child.try_wait().unwrap().is_none(), "collector exited early");
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "log did not grow to {bytes} B"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every message of every file, in order, checking each closed file's summary and indexes.
fn read_all(dir: &Path, expect_closed: bool) -> Vec<LoggedMessage> {
    read_files(dir, expect_closed).concat()
}

/// The messages of each file, in file order, checking each closed file's summary and indexes.
fn read_files(dir: &Path, expect_closed: bool) -> Vec<Vec<LoggedMessage>> {
    let mut all = Vec::new();
    for file in mcap_files(dir) {
        let bytes = std::fs::read(&file).unwrap();
        let log = read_log(&bytes).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        if expect_closed {
            assert!(log.has_summary, "{} has no summary", file.display());
            assert!(log.indexed_chunks > 0);
            assert_eq!(
                log.stats_message_count,
                log.messages.len() as u64,
                "statistics match the chunks"
            );
            let meta = log.metadata.as_ref().expect("ropeline metadata record");
            for key in [
                "robot",
                "rope",
                "table",
                "robot_seed",
                "collector_seed",
                "software_version",
                "calibration",
            ] {
                assert!(meta.contains_key(key), "metadata lacks {key}");
            }
            assert_eq!(meta["rope"], "red");
        }
        all.push(log.messages);
    }
    all
}

/// Each file holds every frame its actions name (a file stands alone, as ingest reads it); the
/// actions and resets of all files.
fn check_each_file_complete(dir: &Path) -> (usize, usize) {
    read_files(dir, true)
        .iter()
        .map(|messages| check_complete(messages))
        .fold((0, 0), |(a, r), (fa, fr)| (a + fa, r + fr))
}

/// `ropeline ingest` of the logs in `raw` into a new store: the transitions it reports (the run
/// must exit 0, every file ingested whole).
fn ingest_transitions(raw: &Path) -> u64 {
    let work = tempfile::tempdir().unwrap();
    let store = work.path().join("store");
    let report = work.path().join("report.json");
    let out = Command::new(BIN)
        .arg("--store")
        .arg(&store)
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
    let totals = &report["totals"];
    assert_eq!(totals["damaged"], 0, "{stderr}");
    assert_eq!(totals["damage"], 0, "{stderr}");
    assert!(totals.get("lost_at_rotation").is_none(), "{stderr}");
    totals["transitions"].as_u64().unwrap()
}

/// Actions that completed without a physics failure: each is one transition in the store.
fn ok_results(dir: &Path) -> u64 {
    of::<ActionResult>(&read_all(dir, true), McapTopic::ActionResult)
        .iter()
        .filter(|r| r.ok)
        .count() as u64
}

fn of<T: JsonMessage>(messages: &[LoggedMessage], topic: McapTopic) -> Vec<T> {
    decode_topic(messages, topic).unwrap()
}

fn frame_ids(messages: &[LoggedMessage], topic: McapTopic) -> BTreeSet<u64> {
    messages
        .iter()
        .filter(|m| m.topic == Some(topic))
        .map(|m| {
            CameraImage::from_cdr(&m.data).unwrap();
            u64::from(m.sequence)
        })
        .collect()
}

/// Every request has its result and both surrounding frames; log time never goes back.
fn check_complete(messages: &[LoggedMessage]) -> (usize, usize) {
    let requests: Vec<ActionRequest> = of(messages, McapTopic::ActionRequest);
    let results: BTreeMap<u64, ActionResult> = of::<ActionResult>(messages, McapTopic::ActionResult)
        .into_iter()
        .map(|r| (r.action_id, r))
        .collect();
    let dropped: BTreeSet<u64> = of::<CollectorEvent>(messages, McapTopic::CollectorEvents)
        .into_iter()
        .filter(|e| e.kind == "action_dropped")
        .filter_map(|e| e.action_id)
        .collect();
    let rgb = frame_ids(messages, McapTopic::Rgb);
    let depth = frame_ids(messages, McapTopic::Depth);
    for req in &requests {
        if dropped.contains(&req.action_id) {
            continue;
        }
        let res = results
            .get(&req.action_id)
            .unwrap_or_else(|| panic!("action {} has no result", req.action_id));
        for id in [res.frame_before, res.frame_after] {
            assert!(
                rgb.contains(&id) && depth.contains(&id),
                "action {}: frame {id} missing",
                req.action_id
            );
        }
        assert!(res.settled_at_ns > res.started_at_ns);
        assert!(res.frame_after > res.frame_before);
    }
    for w in messages.windows(2) {
        assert!(
            w[1].log_time >= w[0].log_time,
            "log time went back: {} then {}",
            w[0].log_time,
            w[1].log_time
        );
    }
    let resets: Vec<ResetResult> = of(messages, McapTopic::ResetResult);
    (results.len(), resets.len())
}

#[test]
fn collects_hundreds_of_actions_with_resets_into_valid_mcap() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _sim = sim_serve(&endpoint, 11);
    let status = collect_cmd(out.path(), 200, 5)
        .args(["--connect", &endpoint, "--rotate-mb", "16"])
        .status()
        .unwrap();
    assert!(status.success());
    let files = mcap_files(out.path());
    assert!(
        files.len() >= 2,
        "16 MiB rotation should give several files, got {files:?}"
    );
    assert!(files.len() >= 11, "at least ten rotations, got {} files", files.len());
    let (actions, resets) = check_each_file_complete(out.path());
    assert_eq!(actions, 200);
    assert!(resets >= 3, "a reset every 50 actions, got {resets}");
    assert_eq!(ingest_transitions(out.path()), ok_results(out.path()));
    let messages = read_all(out.path(), true);
    // ~30 frames per action at 1 Hz of robot time.
    assert!(frame_ids(&messages, McapTopic::Rgb).len() > 200 * 20);
    assert!(messages.iter().any(|m| m.topic == Some(McapTopic::State)));
    assert!(messages.iter().any(|m| m.topic == Some(McapTopic::Events)));
}

fn payloads(dir: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut by_topic: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in read_all(dir, true) {
        by_topic.entry(m.topic_name).or_default().push(m.data);
    }
    by_topic
}

#[test]
fn the_same_seed_gives_the_same_messages() {
    let run = || {
        let out = tempfile::tempdir().unwrap();
        let status = collect_cmd(out.path(), 60, 3)
            .args(["--spawn-sim", "--sim-seed", "4"])
            .status()
            .unwrap();
        assert!(status.success());
        (payloads(out.path()), out)
    };
    let (a, _keep_a) = run();
    let (b, _keep_b) = run();
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (topic, messages) in &a {
        assert_eq!(messages.len(), b[topic].len(), "{topic}: message counts differ");
        assert!(messages == &b[topic], "{topic}: payloads differ");
    }
    assert_eq!(a["/collector/action_result"].len(), 60);
}

/// Moves the logs of the robot with policy seed `seed` (`*-s<seed>-*.mcap`) into their own folder.
fn logs_of_seed(dir: &Path, seed: u64) -> tempfile::TempDir {
    let own = tempfile::tempdir().unwrap();
    let tag = format!("-s{seed}-");
    let mut moved = 0;
    for f in mcap_files(dir) {
        if f.file_name().unwrap().to_string_lossy().contains(&tag) {
            std::fs::rename(&f, own.path().join(f.file_name().unwrap())).unwrap();
            moved += 1;
        }
    }
    assert!(moved > 0, "no logs of seed {seed} in {}", dir.display());
    own
}

#[test]
fn side_by_side_robots_each_log_what_one_robot_with_their_seed_logs() {
    let both = tempfile::tempdir().unwrap();
    let status = collect_cmd(both.path(), 21, 3)
        .args(["--spawn-sim", "--robots", "2"])
        .status()
        .unwrap();
    assert!(status.success());
    // 21 actions shared out: 11 for seed 3, 10 for seed 4.
    for (seed, actions) in [(3, 11), (4, 10)] {
        let own = logs_of_seed(both.path(), seed);
        let alone = tempfile::tempdir().unwrap();
        let status = collect_cmd(alone.path(), actions, seed)
            .arg("--spawn-sim")
            .status()
            .unwrap();
        assert!(status.success());
        let (a, b) = (payloads(own.path()), payloads(alone.path()));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (topic, messages) in &a {
            assert!(messages == &b[topic], "seed {seed}, {topic}: payloads differ");
        }
        assert_eq!(a["/collector/action_result"].len(), actions as usize);
    }
    assert!(
        mcap_files(both.path()).is_empty(),
        "every log belongs to one of the two robots"
    );
}

#[test]
fn side_by_side_robots_need_the_simulator() {
    let out = tempfile::tempdir().unwrap();
    let port = free_port();
    let got = collect_cmd(out.path(), 4, 0)
        .args(["--robots", "2", "--connect", &format!("tcp/127.0.0.1:{port}")])
        .output()
        .unwrap();
    assert!(!got.status.success());
    let stderr = String::from_utf8_lossy(&got.stderr);
    assert!(stderr.contains("--robots 2 needs --spawn-sim"), "{stderr}");
    assert!(mcap_files(out.path()).is_empty());
}

#[test]
fn sigterm_finishes_the_action_and_closes_the_file() {
    let out = tempfile::tempdir().unwrap();
    let mut collector = collect_cmd(out.path(), 1_000_000, 2)
        .args(["--spawn-sim", "--chunk-mb", "1"])
        .spawn()
        .unwrap();
    wait_for_size(out.path(), 3 << 20, &mut collector);
    signal(&collector, "-TERM");
    let status = wait_exit(&mut collector, Duration::from_secs(60));
    assert!(status.success(), "collector exited with {status}");
    let messages = read_all(out.path(), true);
    let (actions, _) = check_complete(&messages);
    assert!(actions > 0);
}

#[test]
fn after_sigkill_every_complete_chunk_reads_back() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _sim = sim_serve(&endpoint, 1);
    let mut collector = collect_cmd(out.path(), 1_000_000, 1)
        .args(["--connect", &endpoint, "--chunk-mb", "1"])
        .spawn()
        .unwrap();
    wait_for_size(out.path(), 4 << 20, &mut collector);
    signal(&collector, "-KILL");
    wait_exit(&mut collector, Duration::from_secs(10));
    let files = mcap_files(out.path());
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    let log = read_log(&bytes).unwrap();
    assert!(!log.has_summary, "a killed collector cannot have written the summary");
    assert!(log.metadata.is_some(), "metadata is written before the first chunk");
    // At least the 3 complete 1 MiB chunks before the 4 MiB mark, and every message decodes.
    let frames: usize = log.messages.iter().filter(|m| m.topic == Some(McapTopic::Rgb)).count();
    assert!(frames >= 20, "only {frames} frames read back");
    for m in &log.messages {
        match m.topic {
            Some(McapTopic::Rgb | McapTopic::Depth) => {
                CameraImage::from_cdr(&m.data).unwrap();
            }
            Some(_) => {
                serde_json::from_slice::<serde_json::Value>(&m.data).unwrap();
            }
            None => panic!("unknown topic {}", m.topic_name),
        }
    }
}

#[test]
fn a_robot_restart_mid_run_is_survived_without_losing_actions() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let sim = sim_serve(&endpoint, 8);
    let mut collector = collect_cmd(out.path(), 120, 8)
        .args(["--connect", &endpoint, "--rotate-mb", "32"])
        .spawn()
        .unwrap();
    wait_for_size(out.path(), 2 << 20, &mut collector);
    drop(sim); // SIGKILL: the robot vanishes mid-run.
    std::thread::sleep(Duration::from_secs(2));
    let _sim = sim_serve(&endpoint, 8);
    let status = wait_exit(&mut collector, Duration::from_secs(180));
    assert!(status.success(), "collector exited with {status}");
    assert!(mcap_files(out.path()).len() >= 3, "the run rotates across the restart");
    let (actions, _) = check_each_file_complete(out.path());
    assert_eq!(actions, 120);
    assert_eq!(
        ingest_transitions(out.path()),
        ok_results(out.path()),
        "only the action in flight is lost"
    );
    let messages = read_all(out.path(), true);
    let events: Vec<CollectorEvent> = of(&messages, McapTopic::CollectorEvents);
    assert!(events.iter().any(|e| e.kind == "robot_silent"), "{events:?}");
    assert!(events.iter().any(|e| e.kind == "robot_restarted"), "{events:?}");
}

/// Pids of the direct children of `pid`.
fn children_of(pid: u32) -> Vec<u32> {
    let path = format!("/proc/{pid}/task/{pid}/children");
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// Whether a process is still running (neither gone nor a zombie).
fn is_running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat.rsplit(')').next().unwrap_or("").trim_start().starts_with('Z'),
        Err(_) => false,
    }
}

#[test]
fn a_spawned_robot_node_stops_when_its_collector_is_killed() {
    let out = tempfile::tempdir().unwrap();
    let mut collector = collect_cmd(out.path(), 1_000_000, 5)
        .args(["--spawn-sim"])
        .spawn()
        .unwrap();
    wait_for_size(out.path(), 1 << 20, &mut collector);
    let robots = children_of(collector.id());
    assert!(!robots.is_empty(), "the collector should have spawned its robot node");
    signal(&collector, "-KILL");
    wait_exit(&mut collector, Duration::from_secs(10));
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while robots.iter().any(|&p| is_running(p)) {
        assert!(
            std::time::Instant::now() < deadline,
            "the robot node outlived its collector"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn tls_flags(files: &TlsFiles) -> Vec<std::ffi::OsString> {
    vec![
        "--tls-ca".into(),
        files.ca.clone().into(),
        "--tls-cert".into(),
        files.certificate.clone().into(),
        "--tls-key".into(),
        files.private_key.clone().into(),
    ]
}

#[test]
fn a_tls_robot_with_an_allow_list_serves_only_the_allowed_collector() {
    let certs = tempfile::tempdir().unwrap();
    let lab = TestCa::new(certs.path(), "lab").unwrap();
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let robot = lab.issue("robot", None).unwrap();
    let child = Command::new(BIN)
        .args(["sim", "serve", "--listen", &endpoint, "--width", SIZE, "--height", SIZE])
        .args(tls_flags(&robot))
        .args(["--allow-client", "collector"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let _sim = Proc(child);

    let out = tempfile::tempdir().unwrap();
    let status = collect_cmd(out.path(), 3, 1)
        .args(["--connect", &endpoint])
        .args(tls_flags(&lab.issue("collector", None).unwrap()))
        .status()
        .unwrap();
    assert!(status.success(), "the allowed collector collects");
    let (actions, _) = check_complete(&read_all(out.path(), true));
    assert_eq!(actions, 3);

    // Same CA, another name: the robot never answers it.
    let refused = tempfile::tempdir().unwrap();
    let intruder = collect_waiting(refused.path(), 1, 2, "3")
        .args(["--connect", &endpoint])
        .args(tls_flags(&lab.issue("intruder", None).unwrap()))
        .output()
        .unwrap();
    assert!(
        !intruder.status.success(),
        "a certificate name outside --allow-client is refused"
    );
    let said = String::from_utf8_lossy(&intruder.stderr);
    assert!(
        said.contains("no robot answers"),
        "refused by silence, not by a setup error: {said}"
    );
    // Plain TCP to the TLS port: no link at all.
    let plain = collect_waiting(refused.path(), 1, 3, "3")
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .output()
        .unwrap();
    assert!(!plain.status.success(), "a plain client cannot reach a TLS robot");
    let said = String::from_utf8_lossy(&plain.stderr);
    assert!(
        said.contains("no robot answers"),
        "refused by silence, not by a setup error: {said}"
    );

    // Half a TLS configuration is a usage error, before anything connects.
    let half = Command::new(BIN)
        .args(["collect", "--connect", &endpoint, "--tls-ca"])
        .arg(lab.ca_file())
        .output()
        .unwrap();
    assert_eq!(half.status.code(), Some(2), "{}", String::from_utf8_lossy(&half.stderr));
    assert!(String::from_utf8_lossy(&half.stderr).contains("--tls-cert"));
}
