//! Ingest throughput beside its floor measured in the same run: reading and decompressing the
//! same MCAP files (framing, decompression, CRC checks) and doing nothing else, as a ratio; and
//! that floor beside the plain library doing the same reading (the mcap crate's `MessageStream`).
//!
//! The logs are synthetic but shaped like the collector's: 240×240 RGB + depth at 1 frame per
//! second of robot time, ~30 s of robot time per action, lz4 chunks of 8 MiB. Prints MB/s of MCAP,
//! transitions/s, peak memory (VmHWM, reset between phases through /proc/self/clear_refs) and the
//! projected time to ingest 500 hours of such logs at the measured rate. Figures go to
//! `bench/results/ingest.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use ropeline_benchkit::Results;
use ropeline_ingest::reader::{LogEvent, ReadLimits, read_log};
use ropeline_ingest::synth::{SynthSpec, write_synthetic_log};
use ropeline_ingest::{IngestConfig, IngestOptions, Progress, ingest};
use ropeline_schemas::ImageSize;
use ropeline_store::Store;
use serde_json::json;

const FILES: u64 = 4;
const ACTIONS_PER_FILE: u64 = 30;
const FRAMES_DURING_ACTION: u32 = 28;

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let dir = tempfile::tempdir().expect("temp dir");
    let (files, robot_s) = generate(dir.path());
    let bytes: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();
    let mb = bytes as f64 / 1e6;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "ingest benchmark: {FILES} files, {mb:.1} MB of MCAP, {:.2} robot hours, {} actions, {cores} cores",
        robot_s / 3600.0,
        FILES * ACTIONS_PER_FILE
    );

    reset_peak();
    let t = Instant::now();
    let (floor_messages, raw_bytes) = floor(&files);
    let floor_s = t.elapsed().as_secs_f64();
    let floor_peak = peak_mb();

    let t = Instant::now();
    let (plain_messages, plain_bytes) = plain_mcap(&files);
    let plain_s = t.elapsed().as_secs_f64();
    assert_eq!(
        (plain_messages, plain_bytes),
        (floor_messages, raw_bytes),
        "the mcap crate and ingest's reader read different messages"
    );

    reset_peak();
    let store = Store::init(dir.path().join("store").to_str().expect("utf-8 path")).expect("store");
    let opts = IngestOptions {
        config: IngestConfig::default(),
        force: false,
        commit_retries: 0,
    };
    let t = Instant::now();
    let report = ingest(&store, &files, &opts, &Progress::default()).expect("ingest");
    let ingest_s = t.elapsed().as_secs_f64();
    let ingest_peak = peak_mb();
    let transitions = report.totals.transitions;
    assert_eq!(transitions, FILES * ACTIONS_PER_FILE, "{}", report.human_summary());

    let raw_mb = raw_bytes as f64 / 1e6;
    println!(
        "message bytes after decompression: {raw_mb:.1} MB (compression {:.0}x)",
        raw_mb / mb
    );
    println!(
        "floor (read + decompress): {:>8.1} MB/s of MCAP ({:.0} MB/s decompressed)  {floor_messages} messages  {floor_s:.2} s  peak {floor_peak:.0} MB",
        mb / floor_s,
        raw_mb / floor_s
    );
    println!(
        "plain mcap MessageStream:  {:>8.1} MB/s of MCAP  {plain_s:.2} s  (floor {:.2}x the plain library)",
        mb / plain_s,
        plain_s / floor_s
    );
    println!(
        "ingest:                    {:>8.1} MB/s of MCAP ({:.0} MB/s decompressed)  {:.1} transitions/s  {ingest_s:.2} s  peak {ingest_peak:.0} MB",
        mb / ingest_s,
        raw_mb / ingest_s,
        transitions as f64 / ingest_s
    );
    println!(
        "ingest / floor:            {:>8.2} (of the floor's throughput)",
        floor_s / ingest_s
    );
    let hours_per_s = robot_s / 3600.0 / ingest_s;
    let projected_h = 500.0 / hours_per_s / 3600.0;
    println!(
        "projection: 500 robot hours ({:.0} GB of such logs, {:.0} actions) ingest in {projected_h:.1} h on this machine",
        500.0 * 3600.0 / robot_s * bytes as f64 / 1e9,
        500.0 * 3600.0 / robot_s * transitions as f64
    );
    let mut results = Results::new("ingest");
    results
        .setting("files", json!(FILES))
        .setting("mcap_mb", json!(mb))
        .setting("robot_hours", json!(robot_s / 3600.0));
    results.row(json!({
        "ingest_mcap_mb_s": mb / ingest_s,
        "ingest_decompressed_mb_s": raw_mb / ingest_s,
        "transitions_per_s": transitions as f64 / ingest_s,
        "ingest_peak_mb": ingest_peak,
        "floor_mcap_mb_s": mb / floor_s,
        "floor_decompressed_mb_s": raw_mb / floor_s,
        "floor_peak_mb": floor_peak,
        "plain_mcap_mb_s": mb / plain_s,
        "floor_over_plain_mcap": plain_s / floor_s,
        "ratio": floor_s / ingest_s,
        "projected_hours_for_500_robot_hours": projected_h,
    }));
    results.write();
}

fn generate(dir: &Path) -> (Vec<PathBuf>, f64) {
    let spec = SynthSpec {
        size: ImageSize::new(240, 240),
        actions: ACTIONS_PER_FILE,
        reset_every: 50,
        frames_during_action: FRAMES_DURING_ACTION,
        depth: true,
        chunk_bytes: 8 << 20,
        compression: Some(mcap::Compression::Lz4),
        faults: Vec::new(),
        seed: 0,
    };
    let files: Vec<PathBuf> = (0..FILES).map(|i| dir.join(format!("bench-{i}.mcap"))).collect();
    files.par_iter().enumerate().for_each(|(i, f)| {
        write_synthetic_log(
            f,
            &SynthSpec {
                seed: i as u64,
                ..spec.clone()
            },
        )
        .expect("writing a synthetic log");
    });
    // One frame per robot second, plus the before frame and the result's settle second.
    let robot_s = (FILES * ACTIONS_PER_FILE * (u64::from(FRAMES_DURING_ACTION) + 2)) as f64;
    (files, robot_s)
}

/// Reads and decompresses every file, in parallel over files like ingest; counts messages and bytes.
fn floor(files: &[PathBuf]) -> (u64, u64) {
    let limits = ReadLimits {
        max_record_bytes: 256 << 20,
    };
    files
        .par_iter()
        .map(|f| {
            let (mut n, mut b) = (0u64, 0u64);
            let mut count = |e: LogEvent| {
                if let LogEvent::Message { data, .. } = e {
                    n += 1;
                    b += data.len() as u64;
                }
            };
            read_log(f, limits, &mut count).expect("reading");
            (n, b)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

/// The same reading through the mcap crate alone (its lz4 decoder verifies each frame's checksum,
/// and it copies every chunk), in parallel over files like ingest.
fn plain_mcap(files: &[PathBuf]) -> (u64, u64) {
    files
        .par_iter()
        .map(|f| {
            let bytes = std::fs::read(f).expect("reading");
            let (mut n, mut b) = (0u64, 0u64);
            for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
                n += 1;
                b += message.expect("a message").data.len() as u64;
            }
            (n, b)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn peak_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}
