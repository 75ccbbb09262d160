//! End to end as a user runs it: a tiny model trained on a synthetic store, then `ropeline eval`
//! at the smallest sizes (every method, one shape, a few knot trials), which starts its own robot
//! nodes and writes the report; `ropeline demo` and `ropeline imitate` on a saved demonstration.

use std::path::Path;

mod common;
use common::{json, ok, ropeline, synthetic_store};

fn tiny_model(dir: &Path) -> (String, String) {
    let store = dir.join("store");
    let s = store.to_str().unwrap().to_owned();
    synthetic_store(&store);
    let model = dir.join("model");
    let m = model.to_str().unwrap().to_owned();
    let train = [
        "--store",
        &s,
        "train",
        "--model-dir",
        &m,
        "--max-epochs",
        "1",
        "--batch-size",
        "8",
    ];
    ok(ropeline(&train).output().unwrap());
    (s, m)
}

/// Transitions with source `demo` in the store's latest snapshot.
fn demo_transitions(store: &Path) -> usize {
    use ropeline_schemas::Table;
    use ropeline_schemas::rows::TransitionRow;
    use ropeline_store::{ScanOptions, Store};
    let store = Store::open(store.to_str().unwrap()).unwrap();
    let snap = store.latest_snapshot().unwrap();
    let mut n = 0;
    for b in snap.read_table(Table::Transitions, &ScanOptions::default()).unwrap() {
        n += TransitionRow::from_batch(&b)
            .unwrap()
            .iter()
            .filter(|t| t.source == "demo")
            .count();
    }
    n
}

#[test]
fn eval_runs_every_method_and_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let (store, model) = tiny_model(dir.path());
    let out = dir.path().join("eval");
    let args = [
        "--store",
        &store,
        "eval",
        "--model-dir",
        &model,
        "--out",
        out.to_str().unwrap(),
        "--shapes",
        "L",
        "--repeats",
        "2",
        "--demos-per-shape",
        "1",
        "--knot-trials",
        "2",
        "--generalisation-repeats",
        "0",
        "--workers",
        "2",
        "--tsne-images",
        "12",
        "--ceilings",
        "oracle,replay,discretised_replay,discretised_pick",
        "--no-progress",
    ];
    let text = ok(ropeline(&args).output().unwrap());
    assert!(text.contains("final distance to the demonstration"), "{text}");

    let report = json(&out.join("report.json"));
    let results = &report["results"];
    let methods: Vec<&str> = results["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    assert_eq!(
        methods,
        [
            "inverse_model",
            "no_imitation",
            "nearest_neighbour",
            "tps_rpm",
            "oracle",
            "replay",
            "discretised_replay",
            "discretised_pick"
        ]
    );
    let shapes: Vec<&str> = results["shapes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["shape"].as_str().unwrap())
        .collect();
    assert_eq!(shapes, ["L", "overhand_knot"]);
    for curve in results["shapes"][0]["curves"].as_array().unwrap() {
        let runs = curve["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 2, "two repeats of the one L demonstration: {curve}");
        let steps = curve["steps"].as_array().unwrap();
        assert!(!steps.is_empty());
        // The true-state distance, in mm, is measured beside the image distance at every step.
        for r in runs {
            let (px, mm) = (
                r["distances_px"].as_array().unwrap(),
                r["distances_mm"].as_array().unwrap(),
            );
            assert_eq!(px.len(), mm.len(), "{curve}");
            assert!(mm.iter().all(|d| d.as_f64().is_some_and(|d| d.is_finite() && d >= 0.0)));
        }
        let is_ceiling = curve["method"] == "oracle"
            || curve["method"].as_str().unwrap().contains("replay")
            || curve["method"] == "discretised_pick";
        assert_eq!(curve["ceiling"].as_bool(), Some(is_ceiling), "{}", curve["method"]);
        // Each step's mean is the mean of the runs' distances at that step.
        let d0: Vec<f64> = runs.iter().map(|r| r["distances_px"][0].as_f64().unwrap()).collect();
        let mean = d0.iter().sum::<f64>() / d0.len() as f64;
        assert!((steps[0]["mean_px"].as_f64().unwrap() - mean).abs() < 1e-9);
    }
    let knot = results["knot"].as_array().unwrap();
    assert_eq!(knot.len(), 8);
    assert!(knot.iter().all(|k| k["trials"] == 2));
    // The oracle is the knot planner closed loop: it ties the knot from a 5 mm perturbed start.
    let oracle = knot.iter().find(|k| k["method"] == "oracle").unwrap();
    assert_eq!(oracle["ceiling"], true);
    let interval = oracle["interval95"].as_array().unwrap();
    let (lo, hi) = (interval[0].as_f64().unwrap(), interval[1].as_f64().unwrap());
    assert!(
        lo <= hi && (0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi),
        "{oracle}"
    );
    assert!(oracle["successes"].as_u64().unwrap() >= 1, "{oracle}");
    assert_eq!(
        oracle["pull_checked"], oracle["successes"],
        "every tied trial is pulled: {oracle}"
    );
    assert!(text.contains("knot: *oracle"), "{text}");
    // Every knot trial's verdict is kept for anyone to check: 2 trials of each of 8 methods.
    let trials_dir = out.join("knot_trials");
    let files: Vec<_> = std::fs::read_dir(&trials_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let records = json(&files[0]);
    let records = records.as_array().unwrap();
    assert_eq!(records.len(), 16);
    for r in records {
        assert_eq!(r["final_state"].as_array().unwrap().len(), 30, "{r}");
        assert_eq!(r["verdict"]["stochastic"]["closures"], 101, "{r}");
        assert_eq!(
            r["pull"].is_object(),
            r["tied"] == true,
            "a tied trial, and only one, is pulled: {r}"
        );
    }
    let oracle_held = records
        .iter()
        .filter(|r| r["method"] == "oracle" && r["pull"]["held"] == true)
        .count();
    assert_eq!(oracle["pull_held"].as_u64(), Some(oracle_held as u64));
    let coupling = &results["coupling"];
    assert!(coupling["steps"].as_u64().unwrap() >= 2, "{coupling}");

    for name in [
        "report.html",
        "fig4_distance_vs_step.png",
        "fig5_L.png",
        "fig6_knot_table.png",
        "fig2_tsne.png",
    ] {
        let len = std::fs::metadata(out.join(name)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{name} is missing or tiny ({len} bytes)");
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("data:image/png;base64,"));
    // Every run was recorded: one MCAP log per robot node.
    let logs = std::fs::read_dir(out.join("runs/red-green")).unwrap().count();
    assert_eq!(logs, 2);
    // `ropeline report` redraws the same report from what the evaluation saved.
    let again = dir.path().join("again");
    ok(
        ropeline(&["report", out.to_str().unwrap(), "--out", again.to_str().unwrap()])
            .output()
            .unwrap(),
    );
    assert_eq!(json(&again.join("report.json")), report);
    assert!(again.join("fig5_L.png").is_file() && again.join("fig2_tsne.png").is_file());
    // A rerun into the same folder with the same models and settings goes on from the journal:
    // every run is kept there, so none runs again and nothing new is recorded.
    let text = ok(ropeline(&args).output().unwrap());
    let runs = 8 * (2 + 2);
    assert!(
        text.contains("red-green: resuming from") && text.contains(&format!("({runs} runs kept)")),
        "{text}"
    );
    assert_eq!(std::fs::read_dir(out.join("runs/red-green")).unwrap().count(), 2);
    let resumed = json(&out.join("report.json"));
    assert_eq!(resumed["results"]["shapes"], report["results"]["shapes"]);
    assert_eq!(resumed["results"]["knot"], report["results"]["knot"]);
    // `--fresh` runs everything again, replacing the runs' logs, and measures the same numbers
    // (the starts are seeded, the physics and the policies deterministic).
    let mut fresh = args.to_vec();
    fresh.push("--fresh");
    let text = ok(ropeline(&fresh).output().unwrap());
    assert!(
        text.contains("--fresh: dropped the runs") && !text.contains("resuming"),
        "{text}"
    );
    assert_eq!(std::fs::read_dir(out.join("runs/red-green")).unwrap().count(), 2);
    let rerun = json(&out.join("report.json"));
    assert_eq!(rerun["results"]["shapes"], report["results"]["shapes"]);
    assert_eq!(rerun["results"]["knot"], report["results"]["knot"]);
    // And each evaluation is kept beside the store's data.
    let kept = std::fs::read_dir(Path::new(&store).join("_evaluations"))
        .unwrap()
        .count();
    assert_eq!(kept, 3);
    // Without a store to keep the record in, the evaluation stops before it runs anything.
    let missing = dir.path().join("no-store");
    let elsewhere = dir.path().join("eval-no-store");
    let mut no_store = args.to_vec();
    let (missing, elsewhere) = (missing.to_str().unwrap(), elsewhere.to_str().unwrap());
    no_store[1] = missing;
    no_store[6] = elsewhere;
    let failed = ropeline(&no_store).output().unwrap();
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success() && stderr.contains("pass --store"), "{stderr}");
    assert!(!Path::new(elsewhere).join("report.json").exists());
    assert!(
        !Path::new(elsewhere).join("runs").exists(),
        "it ran before checking the store"
    );
}

#[test]
fn imitate_follows_a_saved_demonstration_and_records_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (store, model) = tiny_model(dir.path());
    let demos = dir.path().join("demos");
    let text = ok(ropeline(&[
        "demo",
        "--shapes",
        "L",
        "--count",
        "1",
        "--mcap",
        "--out",
        demos.to_str().unwrap(),
    ])
    .output()
    .unwrap());
    assert!(text.contains("sim-L-1: recorded"), "{text}");
    let demo = demos.join("sim-L-1");
    let out = dir.path().join("imitate");
    let args = [
        "--store",
        &store,
        "imitate",
        "--demo",
        demo.to_str().unwrap(),
        "--policy",
        "tps_rpm",
        "--model-dir",
        &model,
        "--out",
        out.to_str().unwrap(),
    ];
    let text = ok(ropeline(&args).output().unwrap());
    assert!(text.contains("step 1: distance"), "{text}");
    let run = json(&out.join("sim-L-1-tps_rpm/run.json"));
    let steps = std::fs::read_dir(&demo)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(run["distances_px"].as_array().unwrap().len(), steps - 1);
    assert_eq!(run["mcap"].as_array().unwrap().len(), 1);

    // The same demonstration as MCAP: imitated from its recorded start, and ingested as source `demo`.
    let mcap = demos.join("sim-L-1.mcap");
    let mut args = args;
    args[4] = mcap.to_str().unwrap();
    ok(ropeline(&args).output().unwrap());
    let from_mcap = json(&out.join("sim-L-1-tps_rpm/run.json"));
    assert_eq!(from_mcap["distances_px"].as_array().unwrap().len(), steps - 1);
    let before = demo_transitions(Path::new(&store));
    ok(
        ropeline(&["--store", &store, "ingest", "--no-progress", mcap.to_str().unwrap()])
            .output()
            .unwrap(),
    );
    let added = demo_transitions(Path::new(&store)) - before;
    assert_eq!(added, steps - 1, "one demo transition per demonstrated action");

    let bad = ropeline(&["--store", &store, "imitate", "--demo", "sim-Q-1", "--model-dir", &model])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("unknown shape"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}
