//! The spatial model trained from shards the way `ropeline train --family spatial` does: it learns
//! the synthetic task (a red square moved on a green table), its card records every epoch, and a
//! killed run resumes to the same weights as an uninterrupted one.

mod common;

use ropeline_train::RunLimits;
use ropeline_train::StopReason;
use ropeline_train::spatial::train::{CARD_FILE, WEIGHTS_FILE, load_card};
use ropeline_train::spatial::weights::load_weights;
use ropeline_train::spatial::{SpatialConfig, SpatialTrainConfig, train_spatial};

fn config() -> SpatialTrainConfig {
    SpatialTrainConfig {
        model: SpatialConfig {
            input_size: 32,
            encoder: vec![8, 16, 16],
            decoder: vec![8, 8, 16],
            hidden_dim: 32,
            ..SpatialConfig::standard()
        },
        batch_size: 16,
        max_epochs: 3,
        checkpoint_every_steps: 4,
        learning_rate: 3e-3,
        ..SpatialTrainConfig::default()
    }
}

#[test]
fn the_spatial_model_learns_from_shards_and_records_its_epochs() {
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 400, 3);
    let model = dir.path().join("model");
    let out = train_spatial(&set, &config(), &model, RunLimits::default(), &mut |_| {}).unwrap();
    assert_eq!(out.stop, StopReason::MaxEpochs);
    assert!(model.join(WEIGHTS_FILE).exists() && model.join(CARD_FILE).exists());
    let card = load_card(&model).unwrap();
    assert_eq!(card.history.len(), 3);
    let (first, last) = (&card.history[0], &card.history[2]);
    assert!(
        last.val_loss.total() < first.val_loss.total(),
        "validation loss {} then {}",
        first.val_loss.total(),
        last.val_loss.total()
    );
    let err = card.best.as_ref().unwrap().val_error;
    eprintln!("best epoch's decoded error: {err:?}; pairs {:?}", card.train_pairs);
    assert!(err.samples > 0 && err.pick_mean_px < 4.0, "{err:?}");
    assert_eq!(
        card.train_pairs.kept + card.train_pairs.unmoved,
        set.samples(ropeline_schemas::Split::Train)
    );
    assert!(card.train_pairs.shifted > 0);
    let net = load_weights(&model.join(WEIGHTS_FILE)).unwrap();
    assert_eq!(net.config, config().model);
    // A finished run is not trained again.
    let again = train_spatial(&set, &config(), &model, RunLimits::default(), &mut |_| {}).unwrap();
    assert_eq!(again.stop, StopReason::AlreadyFinished);
}

#[test]
fn a_killed_spatial_run_resumes_to_the_same_weights_as_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 200, 4);
    let cfg = SpatialTrainConfig {
        max_epochs: 2,
        ..config()
    };
    let whole = dir.path().join("whole");
    train_spatial(&set, &cfg, &whole, RunLimits::default(), &mut |_| {}).unwrap();
    let killed = dir.path().join("killed");
    for abort in [6, 7] {
        let limits = RunLimits {
            abort_after_steps: Some(abort),
            ..RunLimits::default()
        };
        assert_eq!(
            train_spatial(&set, &cfg, &killed, limits, &mut |_| {}).unwrap().stop,
            StopReason::Aborted
        );
    }
    let done = train_spatial(&set, &cfg, &killed, RunLimits::default(), &mut |_| {}).unwrap();
    assert!(done.resumed);
    let (a, b) = (
        load_weights(&whole.join(WEIGHTS_FILE)).unwrap(),
        load_weights(&killed.join(WEIGHTS_FILE)).unwrap(),
    );
    assert_eq!(a.params, b.params);
    assert_eq!(
        load_card(&whole).unwrap().history,
        load_card(&killed)
            .unwrap()
            .history
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.seconds = load_card(&whole).unwrap().history[e.epoch as usize].seconds;
                e.samples_per_s = load_card(&whole).unwrap().history[e.epoch as usize].samples_per_s;
                e
            })
            .collect::<Vec<_>>()
    );
}

#[test]
fn shards_of_another_input_size_are_refused_with_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let set = common::synthetic_shards(dir.path(), 50, 5);
    let cfg = SpatialTrainConfig {
        model: SpatialConfig::standard(),
        ..config()
    };
    let err = train_spatial(&set, &cfg, &dir.path().join("m"), RunLimits::default(), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("input_size 96"), "{err}");
}
