//! Collection end to end, as `make collect ROBOTS=n` runs it: `ropeline collect --spawn-sim
//! --robots n` (robot nodes and collectors as separate processes over loopback Zenoh, the camera
//! stream recorded into lz4 MCAP), for one robot and for one per core, with the camera at one
//! frame per robot second (the default) and at 0 (`--frame-rate-hz 0`: only the frames before and
//! after each action, what the paper's dataset holds and ingest uses). The baseline, measured in
//! the same run: the same random policy driving the bare simulator in this process (render,
//! segment, decide, execute; a reset every 50 actions) with no bus, no camera stream and no log,
//! on one thread, times the robots: what the cores could do if collecting cost nothing but the
//! simulation. The machine's speed drifts by tens of percent within minutes, so every collection
//! is run [`REPEATS`] times, each right after its own baseline, and the medians of the rates and
//! of the per-pair ratios are reported. Figures go to `bench/results/collect.json`.

use std::process::{Command, Stdio};
use std::time::Instant;

use ropeline_benchkit::Results;
use ropeline_collect::{Controller, Decision, FrameView, RandomPolicy};
use ropeline_sim::{RopeWorld, SimConfig};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};
use serde_json::json;

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");
const ACTIONS: u64 = 600;
const RESET_EVERY: u64 = 50;
const REPEATS: usize = 3;

/// Actions per second of the random policy on the bare simulator, one thread.
fn bare_actions_per_s(actions: u64) -> f64 {
    let mut world = RopeWorld::new(SimConfig::default(), 0).unwrap_or_else(|e| panic!("default world: {e}"));
    let mut policy = RandomPolicy::new(0);
    let seg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
    let start = Instant::now();
    let mut done = 0;
    while done < actions {
        let since_reset = done % RESET_EVERY;
        if since_reset == 0 && done > 0 {
            let _ = world.reset();
        }
        let frame = world.render();
        let mask = segment(&frame.rgb, frame.size, &seg).unwrap_or_else(|e| panic!("segmenting: {e}"));
        let view = FrameView {
            frame_id: done,
            size: frame.size,
            rgb: &frame.rgb,
            mask: &mask,
            since_reset,
        };
        if let Decision::Act { action, .. } = policy.decide(&view) {
            let _ = world.execute(&action);
            done += 1;
        }
    }
    actions as f64 / start.elapsed().as_secs_f64()
}

/// Actions per second of `ropeline collect --spawn-sim --robots <robots> --frame-rate-hz <hz>`,
/// and the log bytes.
fn collect_actions_per_s(robots: usize, frame_rate_hz: f64, actions: u64) -> (f64, u64) {
    let out = tempfile::tempdir().unwrap_or_else(|e| panic!("temp dir: {e}"));
    let start = Instant::now();
    let status = Command::new(BIN)
        .args([
            "collect",
            "--spawn-sim",
            "--no-progress",
            "--robots",
            &robots.to_string(),
        ])
        .args([
            "--actions",
            &actions.to_string(),
            "--reset-every",
            &RESET_EVERY.to_string(),
            "--frame-rate-hz",
            &frame_rate_hz.to_string(),
        ])
        .arg("--out")
        .arg(out.path())
        .stdout(Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("running {BIN}: {e}"));
    let secs = start.elapsed().as_secs_f64();
    assert!(status.success(), "ropeline collect failed: {status}");
    let bytes = std::fs::read_dir(out.path())
        .map(|d| d.flatten().filter_map(|e| e.metadata().ok()).map(|m| m.len()).sum())
        .unwrap_or(0);
    (actions as f64 / secs, bytes)
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// One configuration, [`REPEATS`] times, each run after its own bare-simulator baseline (times
/// the robots the cores can run at once): the medians of the rate, of the baseline and of the
/// ratios, and the log bytes.
struct Measured {
    rate: f64,
    limit: f64,
    ratio: f64,
    bytes: u64,
}

fn measure(robots: usize, cores: usize, frame_rate_hz: f64) -> Measured {
    let (mut rates, mut limits, mut ratios, mut bytes) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for _ in 0..REPEATS {
        let limit = bare_actions_per_s(ACTIONS / 2) * robots.min(cores) as f64;
        let (rate, b) = collect_actions_per_s(robots, frame_rate_hz, ACTIONS);
        rates.push(rate);
        limits.push(limit);
        ratios.push(rate / limit);
        bytes = b;
    }
    Measured {
        rate: median(rates),
        limit: median(limits),
        ratio: median(ratios),
        bytes,
    }
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut results = Results::new("collect");
    results
        .setting("actions", json!(ACTIONS))
        .setting("reset_every", json!(RESET_EVERY))
        .setting("repeats", json!(REPEATS));
    for frame_rate_hz in [1.0, 0.0] {
        let mut one_robot = None;
        for robots in [1, cores.max(2)] {
            let Measured {
                rate,
                limit,
                ratio,
                bytes,
            } = measure(robots, cores, frame_rate_hz);
            let scaling = one_robot.map(|one: f64| rate / one);
            one_robot.get_or_insert(rate);
            println!(
                "collect: {robots} robot(s), camera {frame_rate_hz} Hz: {rate:.1} actions/s end to end ({:.0} kB of MCAP \
                 per action); bare simulator × {}: {limit:.1} actions/s; {ratio:.2} of it (medians of {REPEATS}){}",
                bytes as f64 / ACTIONS as f64 / 1e3,
                robots.min(cores),
                scaling.map_or(String::new(), |s| format!("; {s:.2}× one robot"))
            );
            results.row(json!({
                "robots": robots,
                "frame_rate_hz": frame_rate_hz,
                "actions_per_s": rate,
                "mcap_bytes_per_action": bytes as f64 / ACTIONS as f64,
                "bare_limit_actions_per_s": limit,
                "ratio_to_bare": ratio,
                "scaling_over_one_robot": scaling,
            }));
        }
    }
    results.write();
}
