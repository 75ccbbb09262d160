//! The node under abuse, over real loopback Zenoh: a client sends well over a thousand malformed
//! requests and then floods the node, without waiting for replies, while a well-behaved client
//! goes on working. Every bad request gets an error reply saying what is wrong, the flood is shed
//! with `busy` replies instead of queued, the node's memory stays bounded, a message over the bus
//! limit never reaches it, and the good client's requests are all answered.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use ropeline_robot::{
    ActionDone, LocalNode, MAX_REQUEST_BYTES, NodeConfig, ResetDone, ScriptedWorld, World, WorldFailure, WorldFrame,
};
use ropeline_schemas::bus::{ActionResult, BusError, CaptureResult, GripperPose, JsonMessage, RobotInfo, RobotKeys};
use ropeline_schemas::link::{MAX_BUS_MESSAGE_BYTES, zenoh_config_json5};
use ropeline_schemas::{Action, CameraCalibration, ImageSize};
use zenoh::Wait;
use zenoh::handlers::CallbackDrop;

/// The scripted world, taking 5 ms of wall time per action, as a robot (much slower) would take
/// some: so a flood arrives faster than it can be served.
struct SlowWorld(ScriptedWorld);

impl World for SlowWorld {
    fn calibration(&self) -> CameraCalibration {
        self.0.calibration()
    }
    fn robot_time_ns(&self) -> i64 {
        self.0.robot_time_ns()
    }
    fn execute(&mut self, action: &Action) -> Result<ActionDone, WorldFailure> {
        thread::sleep(Duration::from_millis(5));
        self.0.execute(action)
    }
    fn reset(&mut self) -> Result<ResetDone, WorldFailure> {
        self.0.reset()
    }
    fn render(&mut self) -> WorldFrame {
        self.0.render()
    }
    fn gripper(&self) -> GripperPose {
        self.0.gripper()
    }
}

fn start_node() -> LocalNode {
    let world = SlowWorld(ScriptedWorld::with_image(ImageSize::new(64, 48)).unwrap());
    let config = NodeConfig {
        robot: "abuse".into(),
        // Frames only before and after actions: the flood, not the camera, is what is measured.
        frame_rate_hz: 0.0,
        state_rate_hz: 0.0,
        ..NodeConfig::default()
    };
    LocalNode::serve(world, config).unwrap()
}

fn client(endpoint: &str) -> zenoh::Session {
    let config = zenoh::Config::from_json5(&zenoh_config_json5(&[], &[endpoint.to_owned()])).unwrap();
    zenoh::open(config).wait().unwrap()
}

fn action(id: u64, x: f64) -> String {
    format!(r#"{{"action_id":{id},"pick":{{"x":{x},"y":20.5}},"theta_rad":1.0,"length_m":0.05,"source":"random"}}"#)
}

/// Over a thousand malformed requests, each with the error kind it must get.
fn malformed_requests() -> Vec<(&'static str, Vec<u8>, &'static [&'static str])> {
    const MALFORMED: &[&str] = &["malformed"];
    const INVALID: &[&str] = &["invalid"];
    let mut cases: Vec<(&'static str, Vec<u8>, &'static [&'static str])> = Vec::new();
    let good = action(7, 10.5).into_bytes();
    // Every truncation of a good request.
    for cut in 0..good.len() {
        cases.push(("execute", good[..cut].to_vec(), MALFORMED));
    }
    // Every single-byte replacement by characters that break JSON or the schema.
    for at in 0..good.len() {
        for junk in [b'"', b'{', b'}', b'x', b',', 0xff] {
            let mut bytes = good.clone();
            if bytes[at] == junk {
                continue;
            }
            bytes[at] = junk;
            // Some replacements still decode (a digit in a number): those need not be errors.
            if ropeline_schemas::bus::ActionRequest::from_json(&bytes).is_err() {
                cases.push(("execute", bytes, MALFORMED));
            }
        }
    }
    let wrong_types = [
        r#"{"action_id":"one","pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"{"action_id":-1,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"{"action_id":1.5,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"{"action_id":18446744073709551616,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"{"action_id":1,"pick":{"x":"NaN","y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"{"action_id":1,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"robot"}"#,
        r#"{"action_id":1,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":0.05,"source":"random","extra":1}"#,
        r#"{"action_id":1,"pick":{"x":1e999,"y":1},"theta_rad":1,"length_m":0.05,"source":"random"}"#,
        r#"[1,2,3]"#,
        r#"null"#,
        "\u{feff}{}",
    ];
    for text in wrong_types {
        cases.push(("execute", text.as_bytes().to_vec(), MALFORMED));
    }
    let huge_values = [
        action(1, 1e308),
        action(1, -1e308),
        r#"{"action_id":1,"pick":{"x":1,"y":1e308},"theta_rad":1,"length_m":0.05,"source":"random"}"#.into(),
        r#"{"action_id":1,"pick":{"x":1,"y":1},"theta_rad":1e300,"length_m":0.05,"source":"random"}"#.into(),
        r#"{"action_id":1,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":1e300,"source":"random"}"#.into(),
        r#"{"action_id":1,"pick":{"x":1,"y":1},"theta_rad":1,"length_m":-0.05,"source":"random"}"#.into(),
    ];
    for text in huge_values {
        cases.push(("execute", text.into_bytes(), INVALID));
    }
    // Nesting deeper than the decoder's recursion limit, and pure noise.
    cases.push(("execute", "[".repeat(100_000).into_bytes(), MALFORMED));
    for seed in 0..200u64 {
        let noise: Vec<u8> = (0..200u64)
            .map(|i| {
                (seed
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(i.wrapping_mul(1_442_695_040_888_963_407))
                    >> 33) as u8
            })
            .collect();
        cases.push(("execute", noise.clone(), MALFORMED));
        cases.push(("reset", noise, MALFORMED));
    }
    for text in [r#"{"reset_id":"x"}"#, r#"{"reset_id":1,"rope_state":7}"#, "{}", ""] {
        cases.push(("reset", text.as_bytes().to_vec(), MALFORMED));
    }
    // Larger than the node reads at all.
    for _ in 0..20 {
        cases.push(("execute", vec![b' '; MAX_REQUEST_BYTES + 1], &["too_large"]));
    }
    cases
}

/// Replies to fire-and-forget queries, by outcome.
#[derive(Default)]
struct Tally {
    ok: Mutex<Vec<usize>>,
    errors: Mutex<Vec<(usize, String)>>,
    finished: AtomicUsize,
}

/// Sends `payload` to `key` without waiting; the reply lands in `tally` under `index`.
fn fire(session: &zenoh::Session, key: &str, payload: Vec<u8>, index: usize, tally: &Arc<Tally>) {
    let on_reply = Arc::clone(tally);
    let on_done = Arc::clone(tally);
    let sent = session
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(60))
        .with(CallbackDrop {
            callback: move |reply: zenoh::query::Reply| match reply.result() {
                Ok(_) => on_reply.ok.lock().unwrap().push(index),
                Err(e) => {
                    let bytes = e.payload().to_bytes().into_owned();
                    let kind = BusError::from_json(&bytes).map_or_else(|_| "unreadable".to_owned(), |b| b.kind);
                    on_reply.errors.lock().unwrap().push((index, kind));
                }
            },
            // Zenoh drops the handler after the last reply or at the timeout.
            drop: move || {
                on_done.finished.fetch_add(1, Ordering::Relaxed);
            },
        })
        .wait();
    sent.unwrap();
}

fn wait_finished(tally: &Tally, count: usize, within: Duration) {
    let deadline = Instant::now() + within;
    while tally.finished.load(Ordering::Relaxed) < count {
        assert!(
            Instant::now() < deadline,
            "only {} of {count} queries finished",
            tally.finished.load(Ordering::Relaxed)
        );
        thread::sleep(Duration::from_millis(20));
    }
}

/// Asks `key` until it is answered, retrying on `busy` (what a well-behaved client does).
fn ask(session: &zenoh::Session, key: &str, payload: Option<Vec<u8>>) -> Vec<u8> {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(Instant::now() < deadline, "{key} was never answered");
        let mut get = session.get(key).timeout(Duration::from_secs(10));
        if let Some(p) = &payload {
            get = get.payload(p.clone());
        }
        match get.wait().unwrap().recv().map(|r| r.into_result()) {
            Ok(Ok(sample)) => return sample.payload().to_bytes().into_owned(),
            Ok(Err(e)) => {
                let error = BusError::from_json(&e.payload().to_bytes()).unwrap();
                assert_eq!(error.kind, "busy", "{key}: {error:?}");
            }
            // Not connected yet, or the reply was lost: ask again.
            Err(_) => {}
        }
        thread::sleep(Duration::from_millis(20));
    }
}

/// One query's error reply, if it gets one within `timeout`.
fn ask_once(session: &zenoh::Session, key: &str, payload: Vec<u8>, timeout: Duration) -> Option<BusError> {
    let replies = session.get(key).payload(payload).timeout(timeout).wait().unwrap();
    let reply = replies.recv().ok()?;
    reply
        .result()
        .err()
        .and_then(|e| BusError::from_json(&e.payload().to_bytes()).ok())
}

fn resident_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[test]
fn malformed_requests_and_a_flood_leave_the_node_serving_a_good_client() {
    let node = start_node();
    let keys = RobotKeys::new("abuse").unwrap();
    let good = client(&node.endpoint);
    let bad = client(&node.endpoint);
    let info = RobotInfo::from_json(&ask(&good, &keys.info(), None)).unwrap();
    assert_eq!(info.calibration.image, ImageSize::new(64, 48));
    let _ = ask(&bad, &keys.info(), None);

    // The good client works through everything that follows.
    let worker = {
        let (session, keys) = (good.clone(), keys.clone());
        thread::spawn(move || {
            let mut answered = 0;
            for id in 0..12u64 {
                let result = ActionResult::from_json(&ask(
                    &session,
                    &keys.execute(),
                    Some(action(1000 + id, 10.5).into_bytes()),
                ))
                .unwrap();
                assert!(result.ok && result.action_id == 1000 + id, "{result:?}");
                CaptureResult::from_json(&ask(&session, &keys.capture(), None)).unwrap();
                answered += 2;
            }
            answered
        })
    };

    let rss_before = resident_bytes();
    let cases = malformed_requests();
    assert!(cases.len() >= 1000, "only {} malformed requests", cases.len());
    let tally = Arc::new(Tally::default());
    for (index, (endpoint, payload, _)) in cases.iter().enumerate() {
        let key = if *endpoint == "reset" {
            keys.reset()
        } else {
            keys.execute()
        };
        fire(&bad, &key, payload.clone(), index, &tally);
    }
    wait_finished(&tally, cases.len(), Duration::from_secs(120));
    if let Some(&index) = tally.ok.lock().unwrap().first() {
        let (endpoint, payload, _) = &cases[index];
        panic!(
            "a malformed request was served: {endpoint} {:?}",
            String::from_utf8_lossy(payload)
        );
    }
    let errors = tally.errors.lock().unwrap().clone();
    assert_eq!(errors.len(), cases.len(), "every malformed request gets an error reply");
    for (index, kind) in &errors {
        let (endpoint, payload, kinds) = &cases[*index];
        let shown = String::from_utf8_lossy(&payload[..payload.len().min(80)]);
        assert!(
            kinds.contains(&kind.as_str()),
            "{endpoint} {shown:?} got {kind}, expected {kinds:?}"
        );
    }

    // A flood of valid requests padded to just under the size limit, none waited for: the queue
    // takes what it can hold and the rest is answered `busy` at once, so the node never holds more
    // than its queue of them (an unbounded queue would hold the whole flood, ~100 MB).
    let flood = 400;
    let padding = " ".repeat(MAX_REQUEST_BYTES - 200);
    let flood_tally = Arc::new(Tally::default());
    for i in 0..flood {
        let payload = format!("{}{padding}", action(5000 + i as u64, 10.5)).into_bytes();
        fire(&bad, &keys.execute(), payload, i, &flood_tally);
    }
    wait_finished(&flood_tally, flood, Duration::from_secs(300));
    let busy = flood_tally
        .errors
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, k)| k == "busy")
        .count();
    let other: Vec<String> = flood_tally
        .errors
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, k)| k != "busy")
        .map(|(_, k)| k.clone())
        .collect();
    assert!(other.is_empty(), "flood replies other than busy: {other:?}");
    assert_eq!(flood_tally.ok.lock().unwrap().len() + busy, flood);
    assert!(busy > 0, "a flood of {flood} requests never filled the queue");
    let grown = resident_bytes().saturating_sub(rss_before);
    assert!(
        grown < 64 << 20,
        "the process grew by {} MB during the flood",
        grown >> 20
    );

    // A message over the bus limit is dropped by Zenoh before it is reassembled: no reply at all.
    let started = Instant::now();
    let over = ask_once(
        &bad,
        &keys.execute(),
        vec![b' '; MAX_BUS_MESSAGE_BYTES + 1],
        Duration::from_secs(3),
    );
    assert!(
        over.is_none(),
        "a message over the bus limit reached the node: {over:?}"
    );
    assert!(
        started.elapsed() >= Duration::from_secs(2),
        "the query ended without waiting for a reply"
    );
    // Just under it, the node's own check answers.
    let under = ask_once(
        &bad,
        &keys.execute(),
        vec![b' '; MAX_BUS_MESSAGE_BYTES - 4096],
        Duration::from_secs(20),
    );
    assert_eq!(under.map(|e| e.kind), Some("too_large".to_owned()));

    assert_eq!(
        worker.join().unwrap(),
        24,
        "the good client's requests were all answered"
    );
    let after = RobotInfo::from_json(&ask(&good, &keys.info(), None)).unwrap();
    assert_eq!(after.robot, "abuse");
    node.stop().unwrap();
}
