//! Replays every input kept under `fuzz/corpus/<target>/` through its target: seeds written by
//! `write_seeds` and every input a fuzz run ever found to crash a decoder (kept there by
//! `make fuzz`). A panic in any of them fails `make test`.

use std::path::{Path, PathBuf};

use ropeline_fuzz_targets::TARGETS;

/// The crate's folder as `cargo test` gives it when it runs the test, else as it was when built:
/// a test binary built in another checkout sharing the target folder (CI on the same machine) and
/// found fresh would otherwise look in that checkout.
fn corpus_dir(target: &str) -> PathBuf {
    let manifest =
        std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    Path::new(&manifest).join("../corpus").join(target)
}

#[test]
fn every_kept_input_runs_through_its_target_without_a_panic() {
    for (name, target) in TARGETS {
        let dir = corpus_dir(name);
        let mut inputs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}; run `make fuzz-seeds`", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        inputs.sort();
        assert!(
            !inputs.is_empty(),
            "{}: no inputs; run `make fuzz-seeds`",
            dir.display()
        );
        for input in inputs {
            let data = std::fs::read(&input).unwrap();
            let outcome = std::panic::catch_unwind(|| target(&data));
            assert!(outcome.is_ok(), "{name} panicked on {}", input.display());
        }
    }
}

/// Valid inputs of each target, for the fuzzer to start from: `make fuzz-seeds` runs this.
#[test]
#[ignore = "writes the seed corpus; run by `make fuzz-seeds`"]
fn write_seeds() {
    let write = |target: &str, name: &str, data: &[u8]| {
        let dir = corpus_dir(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("seed-{name}")), data).unwrap();
    };
    let tmp = tempfile::tempdir().unwrap();
    for (name, compression) in [
        ("lz4", Some(mcap::Compression::Lz4)),
        ("zstd", Some(mcap::Compression::Zstd)),
        ("raw", None),
    ] {
        let path = tmp.path().join("log.mcap");
        let spec = ropeline_ingest::synth::SynthSpec {
            size: ropeline_schemas::ImageSize::new(16, 12),
            actions: 3,
            reset_every: 2,
            frames_during_action: 1,
            chunk_bytes: 2 << 10,
            compression,
            ..Default::default()
        };
        ropeline_ingest::synth::write_synthetic_log(&path, &spec).unwrap();
        let limits = ropeline_ingest::reader::ReadLimits {
            max_record_bytes: 64 << 20,
        };
        let mut events = 0;
        ropeline_ingest::reader::read_log(&path, limits, &mut |_| events += 1).unwrap();
        assert!(events > 10, "the {name} log seed reads: {events} events");
        write("mcap_log", name, &std::fs::read(&path).unwrap());
    }
    write(
        "bus_message",
        "action",
        br#"{"action_id":1,"pick":{"x":10.5,"y":20.5},"theta_rad":1.0,"length_m":0.05,"source":"random"}"#,
    );
    write("bus_message", "reset", br#"{"reset_id":3}"#);
    let image = ropeline_schemas::bus::CameraImage::rgb(5, ropeline_schemas::ImageSize::new(4, 3), vec![7; 36]);
    write("bus_message", "image-cdr", &image.to_cdr());
    let header = ropeline_schemas::bus::FrameHeader {
        frame_id: 9,
        stamp_ns: 1_000,
    };
    write("bus_message", "frame-header", &header.encode());

    ropeline_store::Store::init(tmp.path().join("store").to_str().unwrap()).unwrap();
    let manifest = std::fs::read_dir(tmp.path().join("store/_snapshots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .next()
        .unwrap();
    let bytes = std::fs::read(manifest).unwrap();
    ropeline_store::Manifest::from_json("_snapshots/00000000000000000000.json", &bytes).unwrap();
    write("store_manifest", "empty", &bytes);

    let header = ropeline_shard::ShardHeader {
        format_version: ropeline_shard::FORMAT_VERSION,
        set_id: "0123456789abcdef".into(),
        split: ropeline_schemas::Split::Train,
        index: 0,
        input_size: 16,
        transition_ids: vec!["t0".into()],
    };
    let json = serde_json::to_vec(&header).unwrap();
    let mut shard = ropeline_shard::MAGIC.to_vec();
    shard.extend_from_slice(&(json.len() as u64).to_le_bytes());
    shard.extend_from_slice(&json);
    shard.extend(std::iter::repeat_n(1u8, ropeline_shard::record_bytes(16)));
    let samples = ropeline_shard::parse_shard_bytes(Path::new("seed.bin"), &shard, 16).unwrap();
    assert_eq!(samples.len(), 1, "the shard seed is a valid file");
    write("shard_file", "one-sample", &shard);

    let png = ropeline_vision::encode_png(ropeline_schemas::ImageSize::new(48, 40), &vec![128; 48 * 40 * 3]).unwrap();
    ropeline_vision::decode_image(&png).unwrap();
    write("image", "png", &png);
}
