//! The jobs layer is the command line's engine, not a second one: a tiny active round and a tiny
//! nightly run, started once through `ropeline::jobs` in this process and once through the
//! `ropeline` binary on a copy of the same store, write the same files byte for byte — but for the
//! paths inside JSON records, which name each copy's own folder, the timings of training and jobs,
//! and the manifests' commit times.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ropeline::config::{Config, TrainKnobs};
use ropeline::jobs::active::{ActiveRoundJob, GoalsFrom, RoundOptions, Target, TrainMode, TrainOptions};
use ropeline::jobs::nightly::NightlyJob;
use ropeline::jobs::{self, RunOptions};

mod common;
use common::{BIN, ok};

/// One temporary folder: the two stores, the raw logs, the base model and the jobs folder.
struct Env {
    dir: tempfile::TempDir,
}

impl Env {
    fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    /// `ropeline --store <store> <args>` with this test's settings in the environment.
    fn cli(&self, store: &Path, args: &[&str]) -> String {
        let out = Command::new(BIN)
            .arg("--store")
            .arg(store)
            .args(args)
            .env_remove("ROPELINE_FAILPOINT")
            .env_remove("ROPELINE_CONFIG")
            .env("ROPELINE_JOBS_DIR", self.path("jobs"))
            .env("ROPELINE_TRAIN_CHECKPOINT_EVERY_STEPS", "1")
            .env("ROPELINE_INGEST_VAL_PER_MILLE", "300")
            .env("ROPELINE_TRAIN_MAX_EPOCHS", "1")
            .env("ROPELINE_TRAIN_BATCH_SIZE", "8")
            .output()
            .unwrap();
        ok(out)
    }

    /// The same settings as [`cli`](Self::cli), as the library's configuration.
    fn config(&self, store: &Path) -> Config {
        let mut config = Config::default();
        config.store.root = store.display().to_string();
        config.jobs.dir = self.path("jobs").display().to_string();
        config.train.checkpoint_every_steps = 1;
        config.ingest.val_per_mille = 300;
        config.train.max_epochs = 1;
        config.train.batch_size = 8;
        config
    }
}

/// Fields of the JSON records that measure the machine or the clock, not the work (training speed,
/// wall time, creation time).
const TIMINGS: [&str; 4] = ["seconds", "samples_per_s", "wall_s", "created_at"];

/// `value` without its timing fields, and with `side` (the copy's own folder) written `<side>`.
fn normalise(value: serde_json::Value, side: &str) -> serde_json::Value {
    use serde_json::Value;
    match value {
        Value::Object(map) => Value::Object(
            map.into_iter()
                .filter(|(k, _)| !TIMINGS.contains(&k.as_str()))
                .map(|(k, v)| (k, normalise(v, side)))
                .collect(),
        ),
        Value::Array(items) => Value::Array(items.into_iter().map(|v| normalise(v, side)).collect()),
        Value::String(text) => Value::String(text.replace(side, "<side>")),
        other => other,
    }
}

/// Every file under `dir` with its bytes; JSON records normalised (see [`normalise`]), where
/// `side` is the folder holding this copy's store and models.
fn tree(dir: &Path, side: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let side = side.display().to_string();
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            let mut bytes = std::fs::read(&p).unwrap();
            if p.extension().is_some_and(|x| x == "json") {
                let value: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                bytes = serde_json::to_vec_pretty(&normalise(value, &side)).unwrap();
            }
            out.insert(rel, bytes);
        }
    }
    out
}

/// The two trees hold the same files (at least `at_least` of them compared) with the same bytes,
/// except the snapshot manifests and the training checkpoints (see below), which must exist in both.
fn assert_same_files(a: &Path, b: &Path, at_least: usize) {
    let side = |p: &Path| p.parent().unwrap().to_path_buf();
    let (ta, tb) = (tree(a, &side(a)), tree(b, &side(b)));
    let names = |t: &BTreeMap<PathBuf, Vec<u8>>| t.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&ta), names(&tb), "the two runs wrote different files");
    let mut compared = 0;
    for (rel, bytes) in &ta {
        // Manifests carry their commit time; checkpoints carry burn's parameter ids, which are
        // drawn afresh in every process (the weights they hold are compared as model.safetensors).
        if rel.starts_with("_snapshots") || rel.components().any(|c| c.as_os_str() == "checkpoint") {
            continue;
        }
        if &tb[rel] != bytes {
            let (a, b) = (String::from_utf8_lossy(bytes), String::from_utf8_lossy(&tb[rel]));
            let first = a.lines().zip(b.lines()).find(|(x, y)| x != y);
            panic!(
                "{} differs between the library and the command: {first:?}",
                rel.display()
            );
        }
        compared += 1;
    }
    assert!(compared >= at_least, "only {compared} files compared");
}

fn copy_tree(from: &Path, to: &Path) {
    let mut stack = vec![from.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let dst = to.join(p.strip_prefix(from).unwrap());
            if p.is_dir() {
                stack.push(p);
            } else {
                std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
                std::fs::copy(&p, &dst).unwrap();
            }
        }
    }
}

/// 40 random actions at 64×64 into `raw`, ingested into `store`, and a two-epoch model.
fn round_zero(env: &Env, store: &Path, raw: &Path) {
    let collect = Command::new(BIN)
        .args(["collect", "--spawn-sim", "--actions", "40", "--reset-every", "10"])
        .args([
            "--width",
            "64",
            "--height",
            "64",
            "--seed",
            "5",
            "--no-progress",
            "--out",
        ])
        .arg(raw)
        .output()
        .unwrap();
    ok(collect);
    env.cli(store, &["ingest", "--no-progress", raw.to_str().unwrap()]);
    let base = env.path("base-model");
    let base = base.to_str().unwrap();
    env.cli(
        store,
        &[
            "train",
            "--model-dir",
            base,
            "--max-epochs",
            "1",
            "--batch-size",
            "8",
            "--no-baseline",
        ],
    );
}

#[test]
fn an_active_round_and_a_nightly_run_write_the_same_files_through_the_library_and_the_command() {
    // SAFETY: set before any thread of this test reads the environment; the library starts
    // `ropeline sim serve` through it, since this test binary is not `ropeline`.
    unsafe { std::env::set_var("ROPELINE_BIN", BIN) };
    let env = Env {
        dir: tempfile::tempdir().unwrap(),
    };
    let (by_cli, by_lib) = (env.path("cli/store"), env.path("lib/store"));
    round_zero(&env, &by_cli, &env.path("raw0"));
    copy_tree(&by_cli, &by_lib);

    // One active round: 12 actions toward 4 goals, one epoch, retrained from scratch.
    let base = env.path("base-model");
    env.cli(
        &by_cli,
        &[
            "active-round",
            "--model-dir",
            base.to_str().unwrap(),
            "--actions",
            "12",
            "--width",
            "64",
            "--height",
            "64",
            "--goal-count",
            "4",
            "--reset-every",
            "6",
            "--train-mode",
            "retrain",
            "--max-epochs",
            "1",
            "--batch-size",
            "8",
            "--no-baseline",
            "--no-progress",
        ],
    );
    let round = ActiveRoundJob {
        round: None,
        rounds_dir: None,
        base_model: base.clone(),
        options: RoundOptions {
            seed: 0,
            actions: 12,
            reset_every: 6,
            actions_per_goal: 1,
            robot: ropeline_schemas::bus::DEFAULT_ROBOT.to_owned(),
            target: Target::Simulator {
                rope: "red".into(),
                table: "green".into(),
                width: 64,
                height: 64,
            },
            goals: GoalsFrom::Simulator { count: 4, seed: 0 },
            train: TrainOptions {
                mode: TrainMode::Retrain,
                knobs: TrainKnobs {
                    max_epochs: Some(1),
                    batch_size: Some(8),
                    ..TrainKnobs::default()
                },
                no_baseline: true,
            },
        },
        progress: false,
    };
    let config = env.config(&by_lib);
    let run = jobs::run("active-round", &config, RunOptions::default(), |c| {
        jobs::active::run(&round, &config, c)
    })
    .unwrap();
    assert_eq!(run.report.round, 1);
    assert!(run.report.summary.is_some(), "the round ran");
    assert!(run.log.is_file(), "the job wrote its log");
    assert!(
        by_lib.join("_locks/active-round.lock").is_file(),
        "the job's lock is not beside its store"
    );
    assert!(
        !env.path("jobs/locks").exists(),
        "a local store's lock went to the jobs folder"
    );
    assert_same_files(&by_cli, &by_lib, 20);

    // A nightly run over new raw logs: ingest, index, shard, train, each a no-op where nothing is new.
    let raw1 = env.path("raw1");
    ok(Command::new(BIN)
        .args(["collect", "--spawn-sim", "--actions", "10", "--reset-every", "5"])
        .args([
            "--width",
            "64",
            "--height",
            "64",
            "--seed",
            "9",
            "--no-progress",
            "--out",
        ])
        .arg(&raw1)
        .output()
        .unwrap());
    let nightly_model = |store: &Path| store.parent().unwrap().join("nightly-model");
    env.cli(
        &by_cli,
        &[
            "nightly",
            raw1.to_str().unwrap(),
            "--model-dir",
            nightly_model(&by_cli).to_str().unwrap(),
        ],
    );
    let config = env.config(&by_lib);
    let nightly = NightlyJob {
        raw: vec![raw1.display().to_string()],
        model_dir: nightly_model(&by_lib),
        max_minutes: None,
        options: RunOptions::default(),
    };
    let report = jobs::run("nightly", &config, RunOptions::default(), |c| {
        jobs::nightly::run(&nightly, &config, c)
    })
    .unwrap()
    .report;
    assert!(!report.ingest_damage);
    assert!(
        report.index.transitions >= 52,
        "{} transitions indexed",
        report.index.transitions
    );
    assert_same_files(&by_cli, &by_lib, 20);
    assert_same_files(&nightly_model(&by_cli), &nightly_model(&by_lib), 2);
}
