//! End to end as a user runs it: `ropeline train` on a synthetic store (shards built on the way),
//! the card, a rerun that does nothing, a SIGKILLed run that resumes to the same weights, and
//! `ropeline predict` on two PNG files.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{SmallDisk, folder_bytes, ok, synthetic_store};

/// A checkpoint every step, so a kill always has one to resume from.
fn ropeline(args: &[&str]) -> Command {
    let mut c = common::ropeline(args);
    c.env("ROPELINE_TRAIN_CHECKPOINT_EVERY_STEPS", "1");
    c
}

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(rgb).unwrap();
}

#[test]
fn train_writes_a_card_resumes_after_sigkill_and_predicts() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let s = store.to_str().unwrap();
    synthetic_store(&store);

    let train = |model: &Path| {
        ropeline(&[
            "--store",
            s,
            "train",
            "--model-dir",
            model.to_str().unwrap(),
            "--max-epochs",
            "2",
            "--batch-size",
            "8",
            "--learning-rate",
            "0.001",
        ])
    };
    let whole = dir.path().join("whole");
    let text = ok(train(&whole).output().unwrap());
    assert!(text.contains("nearest_neighbour"), "{text}");
    let card: serde_json::Value = serde_json::from_slice(&std::fs::read(whole.join("card.json")).unwrap()).unwrap();
    assert_eq!(card["epochs"].as_array().unwrap().len(), 2, "{card}");
    assert_eq!(card["stop"], "max_epochs");
    assert!(card["shards"]["snapshot"].as_u64().is_some(), "{card}");
    assert!(card["shards"]["val_samples"].as_u64().unwrap() > 0, "{card}");
    for b in ["nearest_neighbour", "uniform_chance", "majority_class"] {
        assert!(card["baselines"][b]["pick_exact"].is_number(), "{b}: {card}");
    }
    assert!(card["code_version"].as_str().unwrap().starts_with("ropeline "));

    let again = ok(train(&whole).output().unwrap());
    assert!(again.contains("already trained"), "{again}");

    // Killed as soon as its first checkpoint exists, then run again to the end.
    let killed = dir.path().join("killed");
    let mut child = train(&killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !killed.join("checkpoint/state.json").exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !killed.join("card.json").exists(),
        "the run finished before it could be killed"
    );
    let resumed = ok(train(&killed).output().unwrap());
    assert!(resumed.contains("epoch   2"), "{resumed}");
    let weights = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert!(weights(&whole) == weights(&killed), "the resumed run's weights differ");

    // predict: two images of the size the store holds.
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    write_png(&a, 48, 40, &vec![90; 48 * 40 * 3]);
    write_png(&b, 48, 40, &vec![160; 48 * 40 * 3]);
    let p = ok(ropeline(&[
        "predict",
        "--model",
        whole.to_str().unwrap(),
        "--current",
        a.to_str().unwrap(),
        "--goal",
        b.to_str().unwrap(),
    ])
    .output()
    .unwrap());
    assert!(p.starts_with("pick ("), "{p}");
    let missing = ropeline(&[
        "predict",
        "--model",
        dir.path().join("none").to_str().unwrap(),
        "--current",
        "x",
        "--goal",
        "y",
    ])
    .output()
    .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("train a model there first"));
}

/// `--input-size` trains the `cpu` preset at 96 px instead of its 64: the card records the side,
/// the shards are a separate set built at that side, and `predict` resizes to it.
#[test]
fn train_at_another_input_size_builds_its_own_shards_and_predicts() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let s = store.to_str().unwrap();
    synthetic_store(&store);
    let model = dir.path().join("model96");
    let m = model.to_str().unwrap();
    let train = |side: &str| {
        ropeline(&[
            "--store",
            s,
            "train",
            "--model-dir",
            m,
            "--input-size",
            side,
            "--max-epochs",
            "1",
            "--batch-size",
            "16",
            "--no-baseline",
        ])
        .output()
        .unwrap()
    };
    ok(train("96"));
    let card = common::json(&model.join("card.json"));
    assert_eq!(card["model"]["name"], "cpu", "{card}");
    assert_eq!(card["model"]["input_size"], 96, "{card}");
    assert_eq!(card["train"]["model"]["input_size"], 96, "{card}");
    assert_eq!(card["shards"]["shard_config"]["input_size"], 96, "{card}");
    let set_96 = card["shards"]["set_id"].as_str().unwrap().to_string();
    let set = ropeline_shard::ShardSet::open(std::path::Path::new(card["shards"]["dir"].as_str().unwrap())).unwrap();
    assert_eq!(set.input_size(), 96);
    assert_eq!(set.id(), set_96);

    // The preset's own size gives another set.
    let preset = ok(ropeline(&["--store", s, "shard"]).output().unwrap());
    assert!(preset.contains("(64x64 px)"), "{preset}");
    assert!(!preset.contains(&set_96), "{preset}");

    // A side the preset's convolutions cannot take is refused before any work, saying why.
    for bad in ["8", "1000"] {
        let out = train(bad);
        assert!(!out.status.success(), "--input-size {bad} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("16..=512"), "{err}");
    }

    let loaded = ropeline_train::InverseModel::load(&model).unwrap();
    assert_eq!(loaded.input_size(), 96);
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    write_png(&a, 48, 40, &vec![90; 48 * 40 * 3]);
    write_png(&b, 48, 40, &vec![160; 48 * 40 * 3]);
    let p = ok(ropeline(&[
        "predict",
        "--model",
        m,
        "--current",
        a.to_str().unwrap(),
        "--goal",
        b.to_str().unwrap(),
    ])
    .output()
    .unwrap());
    assert!(p.starts_with("pick ("), "{p}");
}

#[test]
fn a_full_disk_mid_training_fails_clearly_and_the_rerun_after_freeing_space_completes() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let s = store.to_str().unwrap();
    synthetic_store(&store);
    let train = |model: &Path| {
        ropeline(&[
            "--store",
            s,
            "train",
            "--model-dir",
            model.to_str().unwrap(),
            "--max-epochs",
            "2",
            "--batch-size",
            "8",
        ])
        .output()
        .unwrap()
    };
    let roomy = dir.path().join("roomy");
    ok(train(&roomy));
    let needed = folder_bytes(&roomy);

    // Room for about half of what training writes (checkpoints, weights, card).
    let disk = SmallDisk::mount(&dir.path().join("disk"), needed / 2);
    let model = disk.at.join("model");
    let full = train(&model);
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_ne!(
        full.status.code(),
        Some(0),
        "training onto a full disk cannot succeed: {stderr}"
    );
    assert!(
        stderr.contains("No space left on device"),
        "the error says the disk is full: {stderr}"
    );
    assert!(
        stderr.contains(&disk.at.display().to_string()),
        "the error names what it could not write: {stderr}"
    );
    assert!(
        !model.join("card.json").exists(),
        "no card for a model that did not finish"
    );

    disk.resize(needed * 4);
    ok(train(&model));
    let card: serde_json::Value = serde_json::from_slice(&std::fs::read(model.join("card.json")).unwrap()).unwrap();
    assert_eq!(card["epochs"].as_array().unwrap().len(), 2, "{card}");
    let weights = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert!(
        weights(&roomy) == weights(&model),
        "the rerun trains the same model as a run with room"
    );
}
