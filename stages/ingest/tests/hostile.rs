//! Hostile input: single flipped bits and truncations of a real small log never abort
//! or panic ingest, always end as "ok" or "damage", leave a consistent store, and cost no more
//! than the chunk the damage is in.
//!
//! What "the damaged chunk" is comes from the intact log (`LogLayout`): the chunk record holding
//! the flipped byte. A flip anywhere else (headers, indexes, summary, footer) may cost nothing.
//!
//! Two tiers keep this within about a minute: every flip of every header goes through the reader
//! as ingest runs it (messages compared one by one), and a deterministic share of those flips,
//! sampled payload bytes and the truncations go through the whole of `ingest` into stores
//! (`store check` run; the transitions kept compared with the intact log's by action id, and
//! each kept one field by field, so damage can neither lose one silently nor change one).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use mcap::records::op;
use ropeline_ingest::reader::{LogEvent, ReadLimits, read_log};
use ropeline_ingest::synth::{LogLayout, SynthSpec, write_synthetic_log};
use ropeline_ingest::{FileStatus, IngestConfig, IngestOptions, Progress, ingest};
use ropeline_schemas::Table;
use ropeline_schemas::rows::TransitionRow;
use ropeline_schemas::seeded::SplitMix64;
use ropeline_store::{ScanOptions, Store};

/// A message as the reader hands it out: topic, sequence, log time.
type Key = (String, u32, u64);

/// Every header flip whose copy also goes through the whole of ingest, one in this many.
const INGEST_EVERY: usize = 23;
/// Payload bytes (inside chunks' compressed data) flipped, at seeded places.
const PAYLOAD_FLIPS: usize = 120;
/// Copies ingested per store (one run and one `store check` each).
const COPIES_PER_STORE: usize = 150;

struct Intact {
    bytes: Vec<u8>,
    layout: LogLayout,
    /// Each message and the offset of the chunk holding it.
    messages: BTreeMap<Key, u64>,
    transitions: BTreeSet<u64>,
}

fn limits() -> ReadLimits {
    ReadLimits {
        max_record_bytes: 256 << 20,
    }
}

/// The messages of a copy, read the way ingest reads it; a panic is caught and returned.
fn read_messages(path: &Path) -> Result<BTreeMap<Key, u64>, String> {
    let read = std::panic::catch_unwind(|| {
        let mut topics = BTreeMap::new();
        let mut messages = BTreeMap::new();
        let result = read_log(path, limits(), &mut |e| match e {
            LogEvent::Channel { channel, .. } => {
                topics.insert(channel.id, channel.topic);
            }
            LogEvent::Message { offset, header, .. } => {
                let topic = topics.get(&header.channel_id).cloned().unwrap_or_default();
                messages.insert((topic, header.sequence, header.log_time), offset);
            }
            _ => {}
        });
        result.map(|_| messages).map_err(|e| format!("I/O error: {e}"))
    });
    read.unwrap_or_else(|_| Err("the reader panicked".into()))
}

fn intact(dir: &Path, compression: Option<mcap::Compression>) -> Intact {
    let path = dir.join("intact.mcap");
    let spec = SynthSpec {
        chunk_bytes: 64 << 10,
        compression,
        ..Default::default()
    };
    write_synthetic_log(&path, &spec).unwrap();
    let layout = LogLayout::of(&path).unwrap();
    let messages = read_messages(&path).unwrap();
    let chunks = layout.records.iter().filter(|r| r.1 == op::CHUNK).count();
    assert!(chunks >= 8, "the log should have many chunks, has {chunks}");
    assert_eq!(layout.action_chunks.len(), 20);
    Intact {
        bytes: std::fs::read(&path).unwrap(),
        transitions: layout.action_chunks.keys().copied().collect(),
        layout,
        messages,
    }
}

/// Every bit of the magic, of each record's opcode and length, of each chunk's header fields
/// (times, sizes, CRC, compression) and of the footer and closing magic.
fn header_bits(intact: &Intact) -> Vec<(u64, u8)> {
    let mut at: Vec<u64> = (0..8).collect();
    for &(o, opcode, len) in &intact.layout.records {
        at.extend(o..o + 9);
        match opcode {
            op::CHUNK => at.extend(o + 9..(o + 9 + chunk_header_len(&intact.bytes, o)).min(o + 9 + len)),
            op::FOOTER => at.extend(o + 9..intact.bytes.len() as u64),
            _ => {}
        }
    }
    at.into_iter().flat_map(|a| (0..8).map(move |b| (a, b))).collect()
}

/// A chunk's header up to its records: three u64, the CRC, the compression string, a u64.
fn chunk_header_len(bytes: &[u8], chunk: u64) -> u64 {
    let at = (chunk + 9 + 28) as usize;
    let compression = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    28 + 4 + u64::from(compression) + 8
}

/// Seeded bytes inside chunks' compressed records, each with one bit.
fn payload_bits(intact: &Intact) -> Vec<(u64, u8)> {
    let data: Vec<(u64, u64)> = intact
        .layout
        .records
        .iter()
        .filter(|r| r.1 == op::CHUNK)
        .map(|&(o, _, len)| (o + 9 + chunk_header_len(&intact.bytes, o), o + 9 + len))
        .collect();
    let mut rng = SplitMix64::new(18);
    (0..PAYLOAD_FLIPS)
        .map(|i| {
            let (from, to) = data[i % data.len()];
            (from + rng.next_u64() % (to - from), (rng.next_u64() % 8) as u8)
        })
        .collect()
}

fn flipped(intact: &Intact, (at, bit): (u64, u8)) -> Vec<u8> {
    let mut b = intact.bytes.clone();
    b[at as usize] ^= 1 << bit;
    b
}

/// The chunk (offset) holding byte `at`, if any.
fn damaged_chunk(intact: &Intact, at: u64) -> Option<u64> {
    intact.layout.record_at(at).filter(|r| r.1 == op::CHUNK).map(|r| r.0)
}

#[test]
fn no_flipped_header_bit_panics_the_reader_or_loses_more_than_its_chunk() {
    let mut failures = Vec::new();
    for compression in [Some(mcap::Compression::Lz4), Some(mcap::Compression::Zstd), None] {
        let dir = tempfile::tempdir().unwrap();
        let intact = intact(dir.path(), compression);
        let flips = header_bits(&intact);
        assert!(flips.len() > 5_000, "{} flips", flips.len());
        let found = read_flipped_copies(dir.path(), &intact, &flips);
        failures.extend(found.iter().map(|f| format!("{compression:?}: {f}")));
    }
    assert!(
        failures.is_empty(),
        "{} flips:\n{}",
        failures.len(),
        failures[..failures.len().min(30)].join("\n")
    );
}

/// Reads a copy of the log per flip; returns what went wrong with each that did.
fn read_flipped_copies(dir: &Path, intact: &Intact, flips: &[(u64, u8)]) -> Vec<String> {
    let copy = dir.join("copy.mcap");
    std::fs::write(&copy, &intact.bytes).unwrap();
    let file = std::fs::OpenOptions::new().write(true).open(&copy).unwrap();
    // One byte patched in place and put back: rewriting the whole copy per flip costs more than
    // reading it.
    let patch = |at: u64, byte: u8| std::os::unix::fs::FileExt::write_all_at(&file, &[byte], at).unwrap();
    let mut failures = Vec::new();
    for &(at, bit) in flips {
        let original = intact.bytes[at as usize];
        patch(at, original ^ (1 << bit));
        let read = read_messages(&copy);
        patch(at, original);
        let got = match read {
            Ok(got) => got,
            Err(e) => {
                failures.push(format!("byte {at} bit {bit}: {e}"));
                continue;
            }
        };
        let damaged = damaged_chunk(intact, at);
        let lost = intact
            .messages
            .iter()
            .filter(|(k, chunk)| Some(**chunk) != damaged && !got.contains_key(*k))
            .count();
        let invented = got.keys().filter(|k| !intact.messages.contains_key(*k)).count();
        if lost + invented > 0 {
            failures.push(format!(
                "byte {at} bit {bit} (damaged chunk {damaged:?}): {lost} messages lost outside it, {invented} invented"
            ));
        }
    }
    failures
}

/// One damaged copy to ingest, and the transitions it must keep.
struct Copy {
    name: String,
    bytes: Vec<u8>,
    must_keep: BTreeSet<u64>,
}

fn flip_copies(intact: &Intact) -> Vec<Copy> {
    let headers = header_bits(intact).into_iter().step_by(INGEST_EVERY);
    headers
        .chain(payload_bits(intact))
        .map(|(at, bit)| Copy {
            name: format!("flip-{at}-{bit}.mcap"),
            bytes: flipped(intact, (at, bit)),
            must_keep: intact
                .transitions
                .difference(&intact.layout.may_lose(at))
                .copied()
                .collect(),
        })
        .collect()
}

/// Cuts at every record boundary and one byte either side of it, and at seeded places.
fn truncated_copies(intact: &Intact) -> Vec<Copy> {
    let len = intact.bytes.len() as u64;
    let mut cuts: BTreeSet<u64> = intact
        .layout
        .records
        .iter()
        .flat_map(|r| [r.0.saturating_sub(1), r.0, r.0 + 1])
        .collect();
    let mut rng = SplitMix64::new(7);
    cuts.extend((0..40).map(|_| rng.next_u64() % len));
    cuts.extend([0, 4, 8, len - 8, len - 1]);
    cuts.into_iter()
        .filter(|&c| c < len)
        .map(|cut| Copy {
            name: format!("cut-{cut}.mcap"),
            bytes: intact.bytes[..cut as usize].to_vec(),
            must_keep: intact.layout.kept_by_prefix(cut),
        })
        .collect()
}

/// What a transition says that does not depend on the file's hash (ids, split) or on the
/// episodes around it (a lost reset merges two): the action, its frames, times and flags.
fn content(t: &TransitionRow) -> String {
    let frame = |id: &str| id.split_once('-').map_or(id.to_string(), |(_, seq)| seq.to_string());
    format!(
        "{} {} {} {} {} {} {} {} {} {} {} {} {} {} {} {}",
        t.action_id,
        frame(&t.before_frame_id),
        frame(&t.after_frame_id),
        t.pick_px_x,
        t.pick_px_y,
        t.drop_px_x,
        t.drop_px_y,
        t.theta_rad,
        t.length_m,
        t.pick_class,
        t.started_at_ns,
        t.settled_at_ns,
        t.rope_displacement_px,
        t.pick_missed_rope,
        t.barely_moved,
        t.slipped
    )
}

/// The intact log's transitions by action id, ingested as the copies are.
fn intact_transitions(dir: &Path, intact: &Intact) -> BTreeMap<u64, String> {
    let copy = Copy {
        name: "intact-copy.mcap".into(),
        bytes: intact.bytes.clone(),
        must_keep: intact.transitions.clone(),
    };
    let (problems, rows) = ingest_copies(dir, "intact-store", std::slice::from_ref(&copy), &BTreeMap::new());
    assert!(problems.is_empty(), "{problems:?}");
    assert_eq!(rows.len(), 20);
    rows
}

/// Ingests `copies` into a fresh store in one run; returns the problems found and, for the last
/// copy, its transitions' content by action id. A stored transition must equal `expected`'s.
fn ingest_copies(
    dir: &Path,
    store_name: &str,
    copies: &[Copy],
    expected: &BTreeMap<u64, String>,
) -> (Vec<String>, BTreeMap<u64, String>) {
    let inputs: Vec<PathBuf> = copies
        .iter()
        .map(|c| {
            let p = dir.join(&c.name);
            std::fs::write(&p, &c.bytes).unwrap();
            p
        })
        .collect();
    let store = Store::open_or_init(dir.join(store_name).to_str().unwrap()).unwrap();
    let opts = IngestOptions {
        config: IngestConfig {
            threads: 2,
            ..Default::default()
        },
        force: false,
        commit_retries: 0,
    };
    // An Err here is a run that did not end with "ok" or "damage" (exit 0 or 3).
    let report = ingest(&store, &inputs, &opts, &Progress::default()).unwrap();
    let snapshot = store.latest_snapshot().unwrap();
    let check = store.check(snapshot.id()).unwrap();
    let mut problems: Vec<String> = check.problems.iter().map(|p| format!("store check: {p}")).collect();
    let mut kept: BTreeMap<String, BTreeMap<u64, String>> = BTreeMap::new();
    for batch in snapshot
        .read_table(Table::Transitions, &ScanOptions::default())
        .unwrap()
    {
        for t in TransitionRow::from_batch(&batch).unwrap() {
            kept.entry(t.source_file_hash.clone())
                .or_default()
                .insert(t.action_id, content(&t));
        }
    }
    let mut last = BTreeMap::new();
    let by_path: BTreeMap<&str, &ropeline_ingest::FileReport> =
        report.files.iter().map(|f| (f.path.as_str(), f)).collect();
    for (copy, path) in copies.iter().zip(&inputs) {
        let file = by_path[path.display().to_string().as_str()];
        if !matches!(file.status, FileStatus::Ingested | FileStatus::Damaged) {
            problems.push(format!("{}: status {:?}: {:?}", copy.name, file.status, file.note));
            continue;
        }
        let rows = kept.remove(&file.hash).unwrap_or_default();
        let got: BTreeSet<u64> = rows.keys().copied().collect();
        let lost: Vec<&u64> = copy.must_keep.difference(&got).collect();
        let changed: Vec<&u64> = rows
            .iter()
            .filter(|(id, row)| expected.get(id).is_some_and(|e| e != *row))
            .map(|(id, _)| id)
            .collect();
        if !changed.is_empty() {
            problems.push(format!(
                "{}: transitions {changed:?} differ from the intact log's",
                copy.name
            ));
        }
        if !lost.is_empty() {
            problems.push(format!(
                "{}: lost transitions {lost:?} ({})",
                copy.name,
                file.status_line()
            ));
        }
        if got.len() < 20 && file.status == FileStatus::Ingested {
            problems.push(format!(
                "{}: {} transitions but no damage reported",
                copy.name,
                got.len()
            ));
        }
        last = rows;
    }
    (problems, last)
}

trait StatusLine {
    fn status_line(&self) -> String;
}

impl StatusLine for ropeline_ingest::FileReport {
    fn status_line(&self) -> String {
        let first = self
            .damage
            .first()
            .map(|d| d.message.as_str())
            .unwrap_or("no damage listed");
        format!("{:?}, {} damage: {first}", self.status, self.damage_total())
    }
}

#[test]
fn flipped_and_truncated_copies_ingest_as_ok_or_damage_into_a_consistent_store() {
    let dir = tempfile::tempdir().unwrap();
    let intact = intact(dir.path(), Some(mcap::Compression::Lz4));
    let mut copies = flip_copies(&intact);
    copies.extend(truncated_copies(&intact));
    assert!(copies.len() > 500, "{} copies", copies.len());
    let expected = intact_transitions(dir.path(), &intact);
    let mut problems = Vec::new();
    for (i, group) in copies.chunks(COPIES_PER_STORE).enumerate() {
        let sub = dir.path().join(format!("g{i}"));
        std::fs::create_dir(&sub).unwrap();
        problems.extend(ingest_copies(&sub, "store", group, &expected).0);
    }
    assert!(
        problems.is_empty(),
        "{} problems in {} copies:\n{}",
        problems.len(),
        copies.len(),
        problems[..problems.len().min(30)].join("\n")
    );
}

#[test]
fn every_flip_of_the_magic_or_the_metadata_header_keeps_every_transition() {
    let dir = tempfile::tempdir().unwrap();
    let intact = intact(dir.path(), Some(mcap::Compression::Lz4));
    let (metadata, _, _) = *intact.layout.records.iter().find(|r| r.1 == op::METADATA).unwrap();
    // The magic, and the header of the file's one copy of the calibration: losing either would
    // lose every transition, so these are read through (a magic a bit or two off; the metadata
    // index's length).
    let copies: Vec<Copy> = (0..8)
        .chain(metadata..metadata + 9)
        .flat_map(|at| (0..8).map(move |bit| (at, bit)))
        .map(|(at, bit)| Copy {
            name: format!("flip-{at}-{bit}.mcap"),
            bytes: flipped(&intact, (at, bit)),
            must_keep: intact.transitions.clone(),
        })
        .collect();
    let expected = intact_transitions(dir.path(), &intact);
    let (problems, _) = ingest_copies(dir.path(), "store", &copies, &expected);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
