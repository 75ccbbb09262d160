//! Training end to end on a synthetic task, checkpoints, and resumption after a kill.

mod common;

use burn::tensor::{Device, Distribution, Tensor};
use ropeline_schemas::Split;
use ropeline_schemas::policy::Observation;
use ropeline_shard::ReadOptions;
use ropeline_train::checkpoint::{load_safetensors, save_safetensors};
use ropeline_train::input::to_rows;
use ropeline_train::model::InverseNet;
use ropeline_train::{InverseModel, RunLimits, StopReason, TrainConfig, train};

/// burn's Flex device has one RNG for the whole process: tests that seed it and draw weights must
/// not interleave, or a run's initial weights depend on what ran beside it (a resumed run then
/// differs from the uninterrupted one it is compared with).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    RNG.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn config() -> TrainConfig {
    TrainConfig {
        model: common::tiny_model(),
        learning_rate: 2e-3,
        batch_size: 32,
        max_epochs: 12,
        patience: 12,
        seed: 5,
        checkpoint_every_steps: 4,
        ..TrainConfig::default()
    }
}

#[test]
fn loss_falls_and_accuracy_climbs_far_above_chance_on_a_displacement_task() {
    let _rng = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 800, 11);
    assert!(set.samples(Split::Val) >= 60, "{}", set.samples(Split::Val));
    let out = train(
        &set,
        &config(),
        &dir.path().join("model"),
        RunLimits::default(),
        &mut |_| {},
    )
    .unwrap();
    let card = out.card;
    let first = card.epochs.first().unwrap();
    let best = card.best.clone().unwrap();
    eprintln!("first {first:?}\nbest {best:?}");
    assert!(best.val_loss.total() < 0.5 * first.train_loss.total());
    // Chance is 1/400 for the pick and 1/36 for the direction (1/25 and 1/4 even knowing which
    // cells and directions the task uses).
    let acc = best.val_accuracy;
    assert!(acc.pick_within_one > 0.5, "{acc:?}");
    assert!(acc.pick_exact > 0.2, "{acc:?}");
    assert!(acc.theta_exact > 0.5, "{acc:?}");
    assert!(acc.length_exact > 0.7, "{acc:?}");
    // The actions lie at their cells' centres here: over half the picks within one cell put the
    // median error at most a diagonal cell away.
    let decoded = best.val_decoded.expect("measured every epoch");
    assert_eq!(decoded.samples, acc.samples);
    assert!(decoded.pick_median_cells <= 2f64.sqrt() + 1e-9, "{decoded:?}");

    // The saved model predicts through the Policy API what validation measured.
    let model = InverseModel::load(&dir.path().join("model")).unwrap();
    let mut hits = 0;
    let val: Vec<_> = set
        .reader(Split::Val, &ReadOptions::default())
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let size = ropeline_schemas::ImageSize::new(32, 32);
    for s in &val {
        let p = model
            .predict(
                &Observation::new(size, &s.before).unwrap(),
                &Observation::new(size, &s.after).unwrap(),
            )
            .unwrap();
        assert_eq!(p.pick_probs.len(), 400);
        assert!((p.pick_probs.iter().sum::<f32>() - 1.0).abs() < 1e-3);
        hits += usize::from(p.discrete.theta == s.label.theta);
    }
    let theta_acc = hits as f64 / val.len() as f64;
    assert!(
        (theta_acc - acc.theta_exact).abs() < 1e-9,
        "{theta_acc} vs {}",
        acc.theta_exact
    );

    // A masked argmax keeps the pick among the allowed cells; allowing all changes nothing.
    let (current, goal) = (
        Observation::new(size, &val[0].before).unwrap(),
        Observation::new(size, &val[0].after).unwrap(),
    );
    let plain = model.predict(&current, &goal).unwrap();
    assert_eq!(plain.offsets, None, "a model without offset heads predicts none");
    let card_json = serde_json::to_string(model.card()).unwrap();
    assert!(
        !card_json.contains("offsets"),
        "a card without offsets reads as before them"
    );
    assert_eq!(model.predict_masked(&current, &goal, &[true; 400]).unwrap(), plain);
    let other = (plain.discrete.pick.index() as usize + 37) % 400;
    let mut allowed = [false; 400];
    allowed[other] = true;
    let masked = model.predict_masked(&current, &goal, &allowed).unwrap();
    assert_eq!(masked.discrete.pick.index() as usize, other);
    assert_eq!(
        masked.pick_probs, plain.pick_probs,
        "the reported distribution is the model's own"
    );
}

#[test]
fn bin_offsets_are_learned_and_decoded_inside_the_chosen_bins() {
    let _rng = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards_with(dir.path(), 800, 11, true);
    let val: Vec<_> = set
        .reader(Split::Val, &ReadOptions::default())
        .unwrap()
        .map(Result::unwrap)
        .collect();
    // The shards carry each action's offsets as the class rule put them.
    for s in &val {
        let (p, t, l) = (s.label.pick, s.label.theta.index(), s.label.length.index());
        let rule = common::class_rule_offsets(p.row(), p.col(), t, l);
        for (got, want) in s.offsets.to_array().iter().zip(rule) {
            assert!(
                (f64::from(*got) - want).abs() < 1e-4,
                "{:?} against {rule:?}",
                s.offsets
            );
        }
    }
    let mut cfg = config();
    cfg.model.bin_offsets = true;
    let out = train(&set, &cfg, &dir.path().join("model"), RunLimits::default(), &mut |_| {}).unwrap();
    let best = out.card.best.clone().unwrap();
    let at_centres = best.val_offsets_at_centres.expect("measured for an offsets model");
    let expected: f64 = val
        .iter()
        .map(|s| s.offsets.to_array().iter().map(|&o| f64::from(o).powi(2)).sum::<f64>())
        .sum::<f64>()
        / val.len() as f64;
    assert!((at_centres - expected).abs() < 1e-4, "{at_centres} vs {expected}");
    eprintln!("best {best:?}");
    assert!(
        best.val_loss.offsets < 0.5 * at_centres,
        "offsets not learned: {} against {at_centres} at the centres",
        best.val_loss.offsets
    );
    assert!(out.card.epochs[0].train_loss.offsets > 0.0);
    // Every pick cell is right here, so decoding at the cells' centres would miss by
    // hypot(0.35, 0.35) = 0.49 cells; the learned offsets land closer.
    let decoded = best.val_decoded.expect("measured every epoch");
    assert_eq!(best.val_accuracy.pick_exact, 1.0, "{:?}", best.val_accuracy);
    assert!(decoded.pick_median_cells < 0.4, "{decoded:?}");

    // Decoded where the offsets say, inside the chosen bins, and on the side the rule says for
    // most pairs whose bins were right.
    let model = InverseModel::load(&dir.path().join("model")).unwrap();
    let size = ropeline_schemas::ImageSize::new(32, 32);
    let grid = ropeline_schemas::ActionGrid::new(size);
    let (mut right_cell, mut right_side) = (0, 0);
    for s in &val {
        let p = model
            .predict(
                &Observation::new(size, &s.before).unwrap(),
                &Observation::new(size, &s.after).unwrap(),
            )
            .unwrap();
        let offsets = p.offsets.expect("an offsets model predicts them");
        assert_eq!(p.action, grid.decode_with_offsets(&p.discrete, &offsets));
        if p.discrete.pick == s.label.pick {
            right_cell += 1;
            right_side += usize::from(offsets.pick_dx.signum() == s.offsets.pick_dx.signum());
        }
    }
    assert!(right_cell >= 10, "only {right_cell} cells right");
    assert!(
        right_side as f64 >= 0.8 * right_cell as f64,
        "{right_side} of {right_cell} right cells on the rule's side"
    );
}

#[test]
fn a_model_trained_on_a_workspace_grid_records_and_decodes_with_its_region() {
    let _rng = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards_on(dir.path(), 400, 3, false, ropeline_shard::PickGrid::Workspace);
    let region = set.manifest().pick_region;
    // The synthetic picks use cells 4 to 16 of the image's grid: the workspace is well inside.
    let [x0, y0, x1, y1] = region.to_array();
    assert!(x0 > 0.15 && y0 > 0.15 && x1 < 0.9 && y1 < 0.9, "{region:?}");
    let mut cfg = config();
    cfg.max_epochs = 1;
    assert!(cfg.model.pick_region.is_whole_image());
    let out = train(&set, &cfg, &dir.path().join("model"), RunLimits::default(), &mut |_| {}).unwrap();
    assert_eq!(
        out.card.model.pick_region, region,
        "the card records the shards' region"
    );

    let model = InverseModel::load(&dir.path().join("model")).unwrap();
    let size = ropeline_schemas::ImageSize::new(32, 32);
    let grid = model.grid(size);
    assert_eq!(grid.region(), region);
    let s = set
        .reader(Split::Val, &ReadOptions::default())
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let p = model
        .predict(
            &Observation::new(size, &s.before).unwrap(),
            &Observation::new(size, &s.after).unwrap(),
        )
        .unwrap();
    assert_eq!(p.action, grid.decode(&p.discrete));
    let [rx0, ry0, rx1, ry1] = region.to_array();
    let pick = p.action.pick();
    assert!((rx0 * 32.0..rx1 * 32.0).contains(&pick.x) && (ry0 * 32.0..ry1 * 32.0).contains(&pick.y));
}

#[test]
fn saved_and_loaded_weights_predict_identically() {
    let _rng = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    device.seed(9);
    let cfg = common::tiny_model();
    let net = InverseNet::new(&cfg, &device);
    let path = dir.path().join("w.safetensors");
    save_safetensors(&net, &path).unwrap();
    device.seed(10);
    let other = InverseNet::new(&cfg, &device);
    let loaded = load_safetensors(other, &path).unwrap();
    let x = || Tensor::<4>::random([4, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    let (a, b) = (x(), x());
    let l1 = net.forward_chained(a.clone(), b.clone());
    let l2 = loaded.forward_chained(a, b);
    for (p, q) in [(l1.pick, l2.pick), (l1.theta, l2.theta), (l1.length, l2.length)] {
        assert_eq!(to_rows(p).2, to_rows(q).2);
    }
    // A file for another shape of network is refused, not half-loaded.
    let mut wider = cfg.clone();
    wider.hidden_dim = 32;
    assert!(load_safetensors(InverseNet::new(&wider, &device), &path).is_err());
}

#[test]
fn a_killed_run_resumes_to_the_same_weights_as_an_uninterrupted_one() {
    let _rng = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 300, 3);
    let cfg = TrainConfig {
        max_epochs: 2,
        ..config()
    };
    let whole = dir.path().join("whole");
    let out = train(&set, &cfg, &whole, RunLimits::default(), &mut |_| {}).unwrap();
    assert_eq!(out.stop, StopReason::MaxEpochs);

    // Killed at step 6 of epoch 0: the checkpoint of step 4 is the last one written.
    let killed = dir.path().join("killed");
    let abort = RunLimits {
        abort_after_steps: Some(6),
        ..RunLimits::default()
    };
    assert_eq!(
        train(&set, &cfg, &killed, abort, &mut |_| {}).unwrap().stop,
        StopReason::Aborted
    );
    // Then killed again, in epoch 1, after the resumed run passed an epoch end.
    let abort = RunLimits {
        abort_after_steps: Some(9),
        ..RunLimits::default()
    };
    let again = train(&set, &cfg, &killed, abort, &mut |_| {}).unwrap();
    assert!(again.resumed);
    let done = train(&set, &cfg, &killed, RunLimits::default(), &mut |_| {}).unwrap();
    assert!(done.resumed);
    assert_eq!(done.stop, StopReason::MaxEpochs);

    let (a, b) = (out.card, done.card);
    assert_eq!(a.global_step, b.global_step);
    assert_eq!(a.epochs.len(), b.epochs.len());
    for (x, y) in a.epochs.iter().zip(&b.epochs) {
        assert_eq!(x.val_loss, y.val_loss);
        assert_eq!(x.train_loss, y.train_loss);
    }
    let weights = |d: &std::path::Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert!(
        weights(&whole) == weights(&killed),
        "resumed weights differ from the uninterrupted run"
    );

    // A finished run is not trained again.
    let rerun = train(&set, &cfg, &killed, RunLimits::default(), &mut |_| {}).unwrap();
    assert_eq!(rerun.stop, StopReason::AlreadyFinished);
    assert_eq!(weights(&killed), weights(&whole));
    // A different configuration in the same directory is refused rather than mixed in.
    let other = TrainConfig {
        learning_rate: 1e-5,
        ..cfg.clone()
    };
    assert!(train(&set, &other, &killed, RunLimits::default(), &mut |_| {}).is_err());
}

#[test]
fn supplied_stream_weights_stay_frozen_for_the_configured_steps() {
    let _rng = one_at_a_time();
    use ropeline_train::checkpoint::ModelDir;
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 200, 4);
    let device = Device::flex();
    device.seed(77);
    let init = dir.path().join("init.safetensors");
    save_safetensors(&InverseNet::new(&common::tiny_model(), &device), &init).unwrap();
    let stream_and_heads = |net: &InverseNet| {
        let x = Tensor::<4>::ones([1, 3, 32, 32], &device);
        let logits = net.forward_chained(x.clone(), x.clone());
        (to_rows(net.image_features(x)).2, to_rows(logits.pick).2)
    };
    let (init_stream, init_pick) =
        stream_and_heads(&load_safetensors(InverseNet::new(&common::tiny_model(), &device), &init).unwrap());

    let cfg = TrainConfig {
        init_weights: Some(init.clone()),
        freeze_stream_steps: 3,
        checkpoint_every_steps: 1,
        ..config()
    };
    // Runs until `steps` more steps are done, then stops as if killed; returns the last checkpoint.
    let at = |steps: u64, model: &std::path::Path| {
        let limits = RunLimits {
            abort_after_steps: Some(steps),
            ..RunLimits::default()
        };
        train(&set, &cfg, model, limits, &mut |_| {}).unwrap();
        let (net, _) = ModelDir::create(model)
            .unwrap()
            .load_training(&cfg, &Device::flex())
            .unwrap();
        stream_and_heads(&net)
    };
    let (stream, pick) = at(3, &dir.path().join("a"));
    assert_eq!(stream, init_stream, "the streams moved while frozen");
    assert_ne!(pick, init_pick, "the heads did not train");
    let (stream, _) = at(5, &dir.path().join("b"));
    assert_ne!(
        stream, init_stream,
        "the streams stayed frozen after the schedule (one run)"
    );
    // Killed after step 3, the last checkpoint is step 2's: the resumed run trains step 3 frozen,
    // then thaws, so its checkpoint of step 4 has moved streams.
    let (stream, _) = at(3, &dir.path().join("a"));
    assert_ne!(
        stream, init_stream,
        "the streams stayed frozen after the schedule (resumed)"
    );
}
