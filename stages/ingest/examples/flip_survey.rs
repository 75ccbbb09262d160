//! Survey of single-bit damage: writes a 20-action synthetic log, makes copies of it with one bit
//! flipped each, ingests every copy in a child process of its own (so an abort is seen, not
//! suffered) and counts the copies that abort, panic, or lose more than the damaged chunk.
//!
//! `cargo run -p ropeline-ingest --example flip_survey -- <dir> [copies] [log]`: `copies` flips at
//! seeded random places (200 by default), then every 7th bit of the record and chunk headers. With
//! `log` (a collector's log, say), that log is surveyed instead, at random places only.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use ropeline_ingest::synth::{LogLayout, SynthSpec, write_synthetic_log};
use ropeline_ingest::{IngestConfig, IngestOptions, Progress, ingest};
use ropeline_schemas::Table;
use ropeline_schemas::rows::TransitionRow;
use ropeline_schemas::seeded::SplitMix64;
use ropeline_store::{ScanOptions, Store};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--one") {
        return child(Path::new(&args[2]));
    }
    let dir = PathBuf::from(args.get(1).expect("usage: flip_survey <dir> [copies]"));
    let copies: u64 = args.get(2).and_then(|n| n.parse().ok()).unwrap_or(200);
    std::fs::create_dir_all(&dir).unwrap();
    let intact = dir.join("intact.mcap");
    let spec = SynthSpec {
        chunk_bytes: 64 << 10,
        ..Default::default()
    };
    let given = args.get(3).map(PathBuf::from);
    match &given {
        Some(log) => drop(std::fs::copy(log, &intact).unwrap()),
        None => drop(write_synthetic_log(&intact, &spec).unwrap()),
    }
    let layout = LogLayout::of(&intact).unwrap();
    let bytes = std::fs::read(&intact).unwrap();
    let all = match run_child(&intact) {
        Outcome::Done { ids, .. } => ids,
        other => panic!("the intact log does not ingest: {other:?}"),
    };
    println!(
        "intact: {} bytes, {} records, {} transitions",
        bytes.len(),
        layout.records.len(),
        all.len()
    );
    let mut rng = SplitMix64::new(18);
    let random: Vec<(u64, u8)> = (0..copies)
        .map(|_| (rng.next_u64() % bytes.len() as u64, (rng.next_u64() % 8) as u8))
        .collect();
    survey("random places", &random, &dir, &bytes, &layout, &all);
    if given.is_none() {
        survey("header bits", &header_bits(&layout), &dir, &bytes, &layout, &all);
    }
}

/// Every bit of the magic, of each record's opcode and length, and of each chunk's header fields.
fn header_bits(layout: &LogLayout) -> Vec<(u64, u8)> {
    let mut at: Vec<u64> = (0..8).collect();
    for &(o, op, len) in &layout.records {
        at.extend(o..o + 9);
        if op == mcap::records::op::CHUNK {
            // start, end, uncompressed size, CRC, compression string (4 + "lz4"), compressed size.
            at.extend(o + 9..(o + 9 + 8 * 3 + 4 + 4 + 3 + 8).min(o + 9 + len));
        }
    }
    // Every 7th bit: a bounded run that still meets every byte of a record header at every bit.
    at.into_iter()
        .flat_map(|a| (0..8).map(move |b| (a, b)))
        .step_by(7)
        .collect()
}

fn survey(name: &str, flips: &[(u64, u8)], dir: &Path, bytes: &[u8], layout: &LogLayout, all: &BTreeSet<u64>) {
    let (mut aborted, mut panicked, mut over_lost, mut metadata) = (0, 0, 0, 0);
    let copy = dir.join("flipped.mcap");
    for &(at, bit) in flips {
        let mut b = bytes.to_vec();
        b[at as usize] ^= 1 << bit;
        std::fs::write(&copy, &b).unwrap();
        let must_keep: BTreeSet<u64> = all.difference(&layout.may_lose(at)).copied().collect();
        match run_child(&copy) {
            Outcome::Aborted(why) => {
                aborted += 1;
                println!("  abort  at {at} bit {bit}: {why}");
            }
            Outcome::Panicked(why) => {
                panicked += 1;
                println!("  panic  at {at} bit {bit}: {why}");
            }
            Outcome::Done { ids, note } => {
                if note.contains("panicked") {
                    panicked += 1;
                    println!("  panic  at {at} bit {bit}: {note}");
                } else if !ids.is_superset(&must_keep) && in_metadata_body(layout, at) {
                    metadata += 1;
                    println!("  meta   at {at} bit {bit}: {} transitions kept ({note})", ids.len());
                } else if !ids.is_superset(&must_keep) {
                    over_lost += 1;
                    let lost = must_keep.difference(&ids).count();
                    println!("  lost   at {at} bit {bit}: {lost} transitions outside the damaged chunk");
                }
            }
        }
    }
    let n = flips.len();
    println!(
        "{name}: {n} copies: {aborted} abort, {panicked} panic, {over_lost} lose more than the damaged chunk, {metadata} lose more with the metadata record's contents damaged, {} lose at most the damaged chunk",
        n - aborted - panicked - over_lost - metadata
    );
}

/// Whether byte `at` lies in the contents of the metadata record (the one copy of the calibration).
fn in_metadata_body(layout: &LogLayout, at: u64) -> bool {
    layout
        .record_at(at)
        .is_some_and(|(o, op, _)| op == mcap::records::op::METADATA && at >= o + 9)
}

#[derive(Debug)]
enum Outcome {
    Aborted(String),
    Panicked(String),
    Done { ids: BTreeSet<u64>, note: String },
}

fn run_child(path: &Path) -> Outcome {
    let out = Command::new(std::env::current_exe().unwrap())
        .arg("--one")
        .arg(path)
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last_err = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string();
    match out.status.code() {
        None => Outcome::Aborted(last_err),
        Some(0) => {
            let mut lines = stdout.lines();
            let ids = lines
                .next()
                .unwrap_or("")
                .split(',')
                .filter_map(|s| s.parse().ok())
                .collect();
            Outcome::Done {
                ids,
                note: lines.next().unwrap_or("").to_string(),
            }
        }
        Some(_) => Outcome::Panicked(
            stderr
                .lines()
                .find(|l| l.contains("panicked"))
                .unwrap_or(&last_err)
                .to_string(),
        ),
    }
}

/// Ingests one file into a fresh store; prints the stored action ids, then the file's notes.
fn child(path: &Path) {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let opts = IngestOptions {
        config: IngestConfig {
            threads: 1,
            ..Default::default()
        },
        force: false,
        commit_retries: 0,
    };
    let report = ingest(&store, &[path.to_path_buf()], &opts, &Progress::default()).unwrap();
    let snap = store.latest_snapshot().unwrap();
    let ids: Vec<String> = snap
        .read_table(Table::Transitions, &ScanOptions::default())
        .unwrap()
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .map(|t| t.action_id.to_string())
        .collect();
    println!("{}", ids.join(","));
    let f = &report.files[0];
    println!("{:?} {}", f.status, f.note.clone().unwrap_or_default());
}
