//! Ingest of synthetic logs: counts, idempotence, --force, and every kind of damage.

use std::path::{Path, PathBuf};

use ropeline_ingest::synth::{Fault, SynthSpec, records, write_synthetic_log};
use ropeline_ingest::{DamageKind, FileStatus, IngestConfig, IngestOptions, Progress, RunReport, ingest};
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_store::{ScanOptions, Store};

fn opts() -> IngestOptions {
    IngestOptions {
        config: IngestConfig {
            threads: 2,
            ..Default::default()
        },
        force: false,
        commit_retries: 0,
    }
}

fn run(store: &Store, inputs: &[PathBuf], o: &IngestOptions) -> RunReport {
    ingest(store, inputs, o, &Progress::default()).unwrap()
}

fn rows(store: &Store) -> (Vec<EpisodeRow>, Vec<TransitionRow>, Vec<FrameRow>) {
    let snap = store.latest_snapshot().unwrap();
    let read = |t| snap.read_table(t, &ScanOptions::default()).unwrap();
    let eps = read(Table::Episodes)
        .iter()
        .flat_map(|b| EpisodeRow::from_batch(b).unwrap())
        .collect();
    let ts = read(Table::Transitions)
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .collect();
    let fs = read(Table::Frames)
        .iter()
        .flat_map(|b| FrameRow::from_batch(b).unwrap())
        .collect();
    (eps, ts, fs)
}

fn log(dir: &Path, name: &str, spec: &SynthSpec) -> PathBuf {
    let p = dir.join(name);
    write_synthetic_log(&p, spec).unwrap();
    p
}

#[test]
fn a_clean_log_becomes_episodes_transitions_and_frames_once() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 20,
        reset_every: 8,
        ..Default::default()
    };
    let path = log(dir.path(), "a.mcap", &spec);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, std::slice::from_ref(&path), &opts());
    assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
    let (eps, ts, fs) = rows(&store);
    assert_eq!(ts.len(), 20);
    assert_eq!(eps.len(), 3, "2 resets + 1");
    assert_eq!(eps.iter().map(|e| e.transition_count).sum::<u32>(), 20);
    assert!(eps[..2].iter().all(|e| e.ended_by == "reset"));
    assert_eq!(eps[2].ended_by, "end_of_log");
    let frame_ids: std::collections::HashSet<_> = fs.iter().map(|f| f.frame_id.clone()).collect();
    for t in &ts {
        assert!(frame_ids.contains(&t.before_frame_id) && frame_ids.contains(&t.after_frame_id));
        assert!(!t.pick_missed_rope, "{t:?}");
        assert!(!t.frozen_frame);
    }
    let not_copied: u64 = eps.iter().map(|e| e.frames_not_copied).sum();
    assert_eq!(
        not_copied + fs.len() as u64,
        1 + 20 * 3 + 2,
        "every frame is copied or counted"
    );
    assert!(
        fs.iter()
            .all(|f| f.thumbnail.len() == 3072 && f.points_px.len() == 128 && f.rope_pixel_count > 0)
    );
    // Idempotent: a second run changes nothing.
    let before = store.latest().unwrap();
    let again = run(&store, std::slice::from_ref(&path), &opts());
    assert_eq!(again.files[0].status, FileStatus::Skipped);
    assert_eq!(store.latest().unwrap(), before);
    // --force replaces the rows, never duplicates them.
    let forced = run(&store, &[path], &IngestOptions { force: true, ..opts() });
    assert_eq!(forced.files[0].status, FileStatus::Ingested);
    let (eps2, ts2, fs2) = rows(&store);
    assert_eq!((eps2.len(), ts2.len(), fs2.len()), (eps.len(), ts.len(), fs.len()));
}

#[test]
fn a_file_rotated_by_an_older_collector_loses_only_its_first_transition_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 10,
        reset_every: 100,
        faults: vec![Fault::RotatedWithoutSharedFrame],
        ..Default::default()
    };
    let path = log(dir.path(), "rotated.mcap", &spec);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &[path], &opts());
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Ingested, "{}", report.to_json());
    assert_eq!((f.counts.transitions, f.counts.lost_at_rotation), (9, 1));
    assert_eq!(f.damage_total(), 0);
    let note = f.note.as_deref().unwrap_or_default();
    assert!(
        note.contains("action result 0") && note.contains("previous file") && note.contains("rotated"),
        "{note}"
    );
    assert!(!report.any_damage());
    assert_eq!(report.totals.lost_at_rotation, 1);
    assert!(
        report.human_summary().contains("1 lost at rotation"),
        "{}",
        report.human_summary()
    );
    assert_eq!(rows(&store).1.len(), 9);
}

#[test]
fn a_missing_before_frame_later_in_a_file_is_still_damage() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 10,
        reset_every: 100,
        faults: vec![Fault::ResultWithoutFrames(0), Fault::ResultWithoutFrames(5)],
        ..Default::default()
    };
    let path = log(dir.path(), "missing.mcap", &spec);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &[path], &opts());
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged, "{}", report.to_json());
    assert_eq!(
        f.counts.lost_at_rotation, 0,
        "frames that never existed are not a rotation"
    );
    assert_eq!(f.damage_counts.get(&DamageKind::MissingFrame), Some(&2));
}

#[test]
fn faults_are_reported_and_the_rest_is_ingested() {
    let dir = tempfile::tempdir().unwrap();
    let faults = vec![
        Fault::ForeignTopic,
        Fault::NanAction(2),
        Fault::WrongSizeFrame(4),
        Fault::ResultWithoutFrames(6),
        Fault::OutOfOrder(9),
        Fault::UnknownSchema,
    ];
    let spec = SynthSpec {
        actions: 12,
        reset_every: 100,
        faults,
        depth: true,
        ..Default::default()
    };
    let path = log(dir.path(), "faulty.mcap", &spec);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &[path], &opts());
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged);
    for kind in [
        DamageKind::BadMessage,
        DamageKind::WrongImageSize,
        DamageKind::MissingFrame,
        DamageKind::OutOfOrder,
        DamageKind::UnknownSchema,
    ] {
        assert!(
            f.damage_counts.contains_key(&kind),
            "{kind:?} missing: {}",
            report.to_json()
        );
    }
    assert_eq!(f.foreign_topics.get("/foreign/lidar"), Some(&12));
    // Lost: action 2 (NaN), 4 (its after frame is unusable), 6 (no frames). Action 5's before frame is 4's after frame.
    let (_, ts, fs) = rows(&store);
    let ids: Vec<u64> = ts.iter().map(|t| t.action_id).collect();
    assert_eq!(ids, vec![0, 1, 3, 7, 8, 9, 10, 11], "{}", report.to_json());
    assert!(
        fs.iter()
            .all(|f| f.depth.as_ref().is_some_and(|d| d.len() == 64 * 64 * 4))
    );
}

fn truncated_copy(src: &Path, dir: &Path, len: usize) -> PathBuf {
    let bytes = std::fs::read(src).unwrap();
    let p = dir.join(format!("cut-{len}.mcap"));
    std::fs::write(&p, &bytes[..len.min(bytes.len())]).unwrap();
    p
}

#[test]
fn truncated_files_yield_every_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 30,
        reset_every: 10,
        chunk_bytes: 64 << 10,
        ..Default::default()
    };
    let full = log(dir.path(), "full.mcap", &spec);
    let len = std::fs::metadata(&full).unwrap().len() as usize;
    let mut last = 0;
    for cut in [
        0,
        4,
        8,
        20,
        200,
        len / 4,
        len / 3,
        len / 2,
        2 * len / 3,
        len - 600,
        len - 100,
        len - 10,
        len - 1,
    ] {
        let path = truncated_copy(&full, dir.path(), cut);
        let store = Store::open_or_init(dir.path().join(format!("store-{cut}")).to_str().unwrap()).unwrap();
        let report = run(&store, &[path], &opts());
        let f = &report.files[0];
        assert_eq!(f.status, FileStatus::Damaged, "cut at {cut}");
        assert!(
            f.damage_counts.contains_key(&DamageKind::Truncated),
            "cut at {cut}: {}",
            report.to_json()
        );
        assert!(f.damage.iter().all(|d| d.offset <= cut as u64));
        let n = f.counts.transitions;
        assert!(
            n >= last,
            "a longer prefix never yields fewer transitions ({cut}: {n} < {last})"
        );
        last = n;
    }
    assert!(last >= 29, "a file cut in its summary keeps all its data: {last}");
}

#[test]
fn a_flipped_byte_loses_one_chunk_only() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 30,
        reset_every: 100,
        chunk_bytes: 64 << 10,
        compression: None,
        ..Default::default()
    };
    let full = log(dir.path(), "full.mcap", &spec);
    let mut bytes = std::fs::read(&full).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x5a;
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &[bad], &opts());
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged);
    assert_eq!(f.counts.chunks_skipped, 1, "{}", report.to_json());
    assert!(
        f.counts.transitions >= 20 && f.counts.transitions < 30,
        "{}",
        f.counts.transitions
    );
}

#[test]
fn garbage_and_empty_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mut inputs = Vec::new();
    for (i, bytes) in [
        vec![],
        b"hello".to_vec(),
        (0..5000u32).map(|i| (i * 31 % 256) as u8).collect::<Vec<u8>>(),
    ]
    .into_iter()
    .enumerate()
    {
        let p = dir.path().join(format!("g{i}.mcap"));
        std::fs::write(&p, bytes).unwrap();
        inputs.push(p);
    }
    let mut header_only = mcap::MAGIC.to_vec();
    header_only.extend_from_slice(&[0xff; 40]);
    let p = dir.path().join("g9.mcap");
    std::fs::write(&p, header_only).unwrap();
    inputs.push(p);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &inputs, &opts());
    assert!(
        report.files.iter().all(|f| f.status == FileStatus::Damaged),
        "{}",
        report.to_json()
    );
}

#[test]
fn a_log_without_the_topics_ingest_needs_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("only-foreign.mcap");
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()))
        .unwrap();
    let cal = ropeline_schemas::CameraCalibration::top_down(ropeline_schemas::ImageSize::new(8, 8), 1.0).unwrap();
    let meta = ropeline_schemas::bus::LogMetadata {
        robot: "x".into(),
        rope: "red".into(),
        table: "green".into(),
        robot_seed: 0,
        collector_seed: 0,
        software_version: "t".into(),
        bus_version: 1,
        calibration: cal,
        round: 0,
    };
    w.write_metadata(&mcap::records::Metadata {
        name: "ropeline".into(),
        metadata: meta.to_map(),
    })
    .unwrap();
    let sid = w.add_schema("x.Y", "jsonschema", b"{}").unwrap();
    let cid = w.add_channel(sid, "/other", "json", &Default::default()).unwrap();
    let header = mcap::records::MessageHeader {
        channel_id: cid,
        sequence: 0,
        log_time: 5,
        publish_time: 5,
    };
    w.write_to_known_channel(&header, b"{}").unwrap();
    w.finish().unwrap();
    drop(w);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, &[path], &opts());
    let f = &report.files[0];
    assert_eq!(
        f.damage_counts.get(&DamageKind::MissingTopic),
        Some(&3),
        "{}",
        report.to_json()
    );
    assert_eq!(f.foreign_topics.get("/other"), Some(&1));
}

#[test]
fn a_robot_restart_inside_a_file_keeps_every_frame_id_unique() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 20,
        reset_every: 50,
        faults: vec![Fault::CameraRestart(10)],
        ..Default::default()
    };
    let path = log(dir.path(), "restart.mcap", &spec);
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();
    let report = run(&store, std::slice::from_ref(&path), &opts());
    assert_eq!(report.files[0].counts.transitions, 20, "{:?}", report.files[0]);
    let (_, transitions, frames) = rows(&store);
    assert_eq!(transitions.len(), 20);
    let mut ids: Vec<&str> = frames.iter().map(|f| f.frame_id.as_str()).collect();
    ids.sort();
    let total = ids.len();
    ids.dedup();
    assert_eq!(ids.len(), total, "two frames share a frame_id");
    for t in &transitions {
        for id in [&t.before_frame_id, &t.after_frame_id] {
            let f = frames.iter().find(|f| &f.frame_id == id).unwrap();
            assert!(
                f.captured_at_ns <= t.settled_at_ns + 1_000_000_000,
                "{id} is not this transition's frame"
            );
        }
    }
    assert!(
        frames.iter().any(|f| f.frame_id.contains("-g1-f")),
        "frames after the restart carry the generation"
    );
}

/// A multi-chunk log and its chunks' offsets.
fn chunked(dir: &Path) -> (SynthSpec, PathBuf, Vec<(u64, u64)>) {
    let spec = SynthSpec {
        actions: 30,
        reset_every: 100,
        chunk_bytes: 64 << 10,
        ..Default::default()
    };
    let clean = log(dir, "clean.mcap", &spec);
    let chunks: Vec<(u64, u64)> = records(&clean)
        .unwrap()
        .into_iter()
        .filter(|r| r.1 == mcap::records::op::CHUNK)
        .map(|r| (r.0, r.2))
        .collect();
    assert!(chunks.len() >= 5, "{} chunks", chunks.len());
    (spec, clean, chunks)
}

fn with_faults(dir: &Path, name: &str, spec: &SynthSpec, faults: Vec<Fault>) -> PathBuf {
    log(dir, name, &SynthSpec { faults, ..spec.clone() })
}

fn ingest_one(dir: &Path, path: &Path) -> (RunReport, usize) {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let store = Store::open_or_init(dir.join(format!("store-{name}")).to_str().unwrap()).unwrap();
    let report = run(&store, &[path.to_path_buf()], &opts());
    let stored = rows(&store).1.len();
    (report, stored)
}

#[test]
fn a_corrupt_chunk_length_resyncs_at_the_next_indexed_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let (spec, clean, chunks) = chunked(dir.path());
    let k = chunks.len() / 2;
    let (at, real) = chunks[k];
    // What stopping at the corrupt chunk would keep: the file cut there.
    let stop = truncated_copy(&clean, dir.path(), at as usize);
    let (stopped, _) = ingest_one(dir.path(), &stop);
    // What losing exactly that chunk keeps: the same chunk failing its CRC.
    let crc = with_faults(dir.path(), "crc.mcap", &spec, vec![Fault::ChunkCrc(k)]);
    let (lost_one, _) = ingest_one(dir.path(), &crc);
    assert_eq!(lost_one.files[0].counts.chunks_skipped, 1, "{}", lost_one.to_json());
    let expected = lost_one.files[0].counts.transitions;
    assert!(
        expected > stopped.files[0].counts.transitions && expected < 30,
        "{expected} vs a stop's {}",
        stopped.files[0].counts.transitions
    );
    // Absurd, past the end, and plausible-but-wrong lengths all cost that one chunk only.
    for (i, len) in [1u64 << 40, u64::MAX, real + 100, real - 7, 3].into_iter().enumerate() {
        let bad = with_faults(
            dir.path(),
            &format!("len{i}.mcap"),
            &spec,
            vec![Fault::ChunkLength(k, len)],
        );
        let (report, stored) = ingest_one(dir.path(), &bad);
        let f = &report.files[0];
        assert_eq!(f.status, FileStatus::Damaged, "length {len}");
        assert_eq!(f.counts.transitions, expected, "length {len}: {}", report.to_json());
        assert_eq!(
            stored as u64, expected,
            "length {len}: every reported transition is stored"
        );
        assert_eq!(f.counts.chunks_skipped, 1, "length {len}: {}", report.to_json());
        assert_eq!(f.counts.chunks, chunks.len() as u64, "length {len}");
        let d = f
            .damage
            .iter()
            .find(|d| d.kind == DamageKind::CorruptRecord)
            .unwrap_or_else(|| panic!("length {len}: no corrupt_record damage: {}", report.to_json()));
        assert_eq!(d.offset, at, "length {len}: {}", d.message);
        let next = chunks[k + 1].0;
        assert!(
            d.message.contains(&format!("skipped bytes {at}..{next}")) && d.message.contains("1 indexed chunk lost"),
            "length {len}: {}",
            d.message
        );
        assert!(
            !f.damage_counts.contains_key(&DamageKind::Truncated),
            "length {len}: a closed file is not truncated: {}",
            report.to_json()
        );
    }
}

#[test]
fn a_corrupt_length_between_chunks_loses_no_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let (spec, _, chunks) = chunked(dir.path());
    let k = chunks.len() / 2;
    for (i, len) in [1u64 << 40, 200_000].into_iter().enumerate() {
        let bad = with_faults(
            dir.path(),
            &format!("idx{i}.mcap"),
            &spec,
            vec![Fault::AfterChunkLength(k, len)],
        );
        let (report, stored) = ingest_one(dir.path(), &bad);
        let f = &report.files[0];
        assert_eq!(f.status, FileStatus::Damaged, "length {len}");
        assert_eq!(f.counts.transitions, 30, "length {len}: {}", report.to_json());
        assert_eq!(stored, 30);
        assert_eq!(f.counts.chunks_skipped, 0, "length {len}");
        let d = f.damage.iter().find(|d| d.kind == DamageKind::CorruptRecord).unwrap();
        assert!(d.offset > chunks[k].0 && d.offset < chunks[k + 1].0, "{d:?}");
        assert!(d.message.contains("0 indexed chunks lost"), "{}", d.message);
    }
}

#[test]
fn without_a_summary_a_corrupt_length_still_stops_the_read() {
    let dir = tempfile::tempdir().unwrap();
    let (spec, clean, chunks) = chunked(dir.path());
    let k = chunks.len() / 2;
    let len = std::fs::metadata(&clean).unwrap().len() as usize;
    let (stopped, _) = ingest_one(dir.path(), &truncated_copy(&clean, dir.path(), chunks[k].0 as usize));
    let bad = with_faults(dir.path(), "bad.mcap", &spec, vec![Fault::ChunkLength(k, 1 << 40)]);
    // Cut inside the summary: no footer, so no index to resume from.
    let cut = truncated_copy(&bad, dir.path(), len - 100);
    let (report, _) = ingest_one(dir.path(), &cut);
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged);
    assert_eq!(
        f.counts.transitions,
        stopped.files[0].counts.transitions,
        "{}",
        report.to_json()
    );
    assert!(f.damage.iter().any(|d| d.offset == chunks[k].0), "{}", report.to_json());
}

#[test]
fn corrupt_lengths_anywhere_never_panic_and_keep_everything_before_them() {
    use ropeline_ingest::reader::{LogEvent, ReadLimits, read_log};
    let dir = tempfile::tempdir().unwrap();
    let (_, clean, _) = chunked(dir.path());
    let bytes = std::fs::read(&clean).unwrap();
    let limits = ReadLimits {
        max_record_bytes: 16 << 20,
    };
    let messages = |path: &Path| {
        let mut offsets = Vec::new();
        let summary = read_log(path, limits, &mut |e| {
            if let LogEvent::Message { offset, .. } = e {
                offsets.push(offset);
            }
        })
        .unwrap();
        (offsets, summary)
    };
    let (all, summary) = messages(&clean);
    assert!(summary.complete);
    let bad = dir.path().join("bad.mcap");
    for (at, _, real) in records(&clean).unwrap() {
        for len in [0, 1, real.saturating_sub(1), real + 1, real + 5000, 1 << 40, u64::MAX] {
            let mut b = bytes.clone();
            b[at as usize + 1..at as usize + 9].copy_from_slice(&len.to_le_bytes());
            std::fs::write(&bad, &b).unwrap();
            let (got, _) = messages(&bad);
            let before = all.iter().filter(|&&o| o < at).count();
            assert!(
                got.iter().filter(|&&o| o < at).count() >= before,
                "record at {at} with length {len}: messages before it lost"
            );
        }
    }
}

#[test]
fn a_lost_first_chunk_costs_only_its_own_messages_the_summary_declares_the_channels() {
    use ropeline_ingest::synth::LogLayout;
    let dir = tempfile::tempdir().unwrap();
    let (spec, clean, chunks) = chunked(dir.path());
    let layout = LogLayout::of(&clean).unwrap();
    let lost = with_faults(dir.path(), "first.mcap", &spec, vec![Fault::ChunkCrc(0)]);
    let (report, _) = ingest_one(dir.path(), &lost);
    let f = &report.files[0];
    assert_eq!(f.counts.chunks_skipped, 1, "{}", report.to_json());
    let store = Store::open(dir.path().join("store-first").to_str().unwrap()).unwrap();
    let kept: std::collections::BTreeSet<u64> = rows(&store).1.iter().map(|t| t.action_id).collect();
    let may_lose = layout.may_lose(chunks[0].0);
    let must_keep: std::collections::BTreeSet<u64> = (0..30).filter(|id| !may_lose.contains(id)).collect();
    assert!(must_keep.len() >= 25, "the first chunk holds few actions: {may_lose:?}");
    assert!(kept.is_superset(&must_keep), "kept {kept:?}, must keep {must_keep:?}");
}

#[test]
fn the_reader_hands_out_the_messages_the_mcap_crate_reads() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 6,
        frames_during_action: 5,
        depth: true,
        chunk_bytes: 1 << 20,
        compression: Some(mcap::Compression::Lz4),
        ..SynthSpec::default()
    };
    let path = log(dir.path(), "plain.mcap", &spec);
    let bytes = std::fs::read(&path).unwrap();
    let plain: Vec<(u16, u32, Vec<u8>)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.id, m.sequence, m.data.into_owned())
        })
        .collect();
    let mut ours = Vec::new();
    let limits = ropeline_ingest::reader::ReadLimits {
        max_record_bytes: 256 << 20,
    };
    ropeline_ingest::reader::read_log(&path, limits, &mut |e| {
        if let ropeline_ingest::reader::LogEvent::Message { header, data, .. } = e {
            ours.push((header.channel_id, header.sequence, data.to_vec()));
        }
    })
    .unwrap();
    assert!(plain.len() > 50, "{} messages", plain.len());
    assert!(
        ours == plain,
        "{} messages against the mcap crate's {}",
        ours.len(),
        plain.len()
    );
}
