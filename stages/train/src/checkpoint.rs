//! A model directory on disk:
//!
//! ```text
//! <model dir>/model.safetensors      best weights so far (lowest validation loss): what `predict` loads
//! <model dir>/card.json              the training card
//! <model dir>/checkpoint/state.json  where training is; names the step directory below
//! <model dir>/checkpoint/step-<n>/   model.bpk (weights with burn's parameter ids) + optim.bpk (Adam)
//! ```
//!
//! A checkpoint is written into a fresh step directory first; renaming `state.json` over the old
//! one is the commit, so a kill at any moment leaves either the old or the new checkpoint whole.
//! Adam's state is keyed by burn's parameter ids, which safetensors does not carry; burnpack does,
//! hence the two formats.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use ropeline_store::fsutil;
use serde::{Deserialize, Serialize};

use crate::card::{CARD_VERSION, Card, EpochRecord, LossMeans, ShardLineage, WEIGHTS_FILE, code_version};
use crate::config::{StopReason, TrainConfig};
use crate::model::InverseNet;
use crate::{Result, TrainError};

/// Everything a resumed run needs besides the tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub config: TrainConfig,
    pub shards: ShardLineage,
    /// The epoch in progress (0-based).
    pub epoch: u32,
    /// Batches of that epoch already trained on.
    pub step_in_epoch: u64,
    pub global_step: u64,
    pub epoch_losses: LossMeans,
    pub history: Vec<EpochRecord>,
    pub best: Option<EpochRecord>,
    pub epochs_since_best: u32,
    /// Set once training has ended for good (early stopping or the epoch limit).
    pub finished: Option<StopReason>,
    /// The step directory holding this state's tensors.
    #[serde(default)]
    pub step_dir: String,
}

impl TrainState {
    pub fn new(config: TrainConfig, shards: ShardLineage) -> Self {
        Self {
            config,
            shards,
            epoch: 0,
            step_in_epoch: 0,
            global_step: 0,
            epoch_losses: LossMeans::default(),
            history: Vec::new(),
            best: None,
            epochs_since_best: 0,
            finished: None,
            step_dir: String::new(),
        }
    }
}

/// The card of a training state. It is written here, beside [`TrainState`], so that the card
/// module stays below the checkpoint: the checkpoint reads and writes cards, never the reverse.
impl Card {
    pub fn from_state(state: &TrainState) -> Self {
        Self {
            card_version: CARD_VERSION,
            code_version: code_version(),
            model: state.config.model.clone(),
            train: state.config.clone(),
            shards: state.shards.clone(),
            parent_model: None,
            epochs: state.history.clone(),
            best: state.best.clone(),
            global_step: state.global_step,
            stop: state.finished,
            baselines: BTreeMap::new(),
            weights_file: WEIGHTS_FILE.into(),
        }
    }
}

pub struct ModelDir {
    path: PathBuf,
}

fn io(path: &Path, source: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn bad(path: &Path, reason: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

impl ModelDir {
    pub fn create(path: &Path) -> Result<Self> {
        fs::create_dir_all(path.join("checkpoint")).map_err(|e| io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
        })
    }

    /// An existing model directory (for inference).
    pub fn open(path: &Path) -> Result<Self> {
        if !path.join(WEIGHTS_FILE).is_file() {
            return Err(bad(
                path,
                format!(
                    "no {WEIGHTS_FILE}; train a model there first (`ropeline train --model-dir {}`)",
                    path.display()
                ),
            ));
        }
        Ok(Self {
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn weights_path(&self) -> PathBuf {
        self.path.join(WEIGHTS_FILE)
    }

    fn state_path(&self) -> PathBuf {
        self.path.join("checkpoint/state.json")
    }

    pub fn load_state(&self) -> Result<Option<TrainState>> {
        let p = self.state_path();
        match fs::read(&p) {
            Ok(b) => serde_json::from_slice(&b)
                .map(Some)
                .map_err(|e| bad(&p, format!("{e}; delete the checkpoint directory to start over"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io(&p, e)),
        }
    }

    /// The weights and optimiser state of the last checkpoint.
    pub fn load_training(&self, cfg: &TrainConfig, device: &Device) -> Result<(InverseNet, ModuleOptimizer)> {
        let state = self.load_state()?.ok_or_else(|| bad(&self.state_path(), "missing"))?;
        let step = self.path.join("checkpoint").join(&state.step_dir);
        let mut net = InverseNet::new(&cfg.model, device);
        let model_path = step.join("model.bpk");
        let mut store = BurnpackStore::from_file(&model_path).auto_extension(false);
        let applied = net.load_from(&mut store).map_err(|e| bad(&model_path, e))?;
        if !applied.is_success() || !applied.missing.is_empty() {
            return Err(bad(
                &model_path,
                format!("does not fit the configured model: {applied:?}"),
            ));
        }
        let optim_path = step.join("optim.bpk");
        let optim = AdamConfig::new()
            .init()
            .load(&optim_path)
            .map_err(|e| bad(&optim_path, e))?;
        Ok((net, optim))
    }

    /// Writes a checkpoint of `state` and commits it by replacing `state.json`.
    pub fn save_training(&self, net: &InverseNet, optim: &ModuleOptimizer, state: &TrainState) -> Result<()> {
        let name = format!("step-{:010}", state.global_step);
        let step = self.path.join("checkpoint").join(&name);
        if step.exists() {
            fs::remove_dir_all(&step).map_err(|e| io(&step, e))?;
        }
        fs::create_dir_all(&step).map_err(|e| io(&step, e))?;
        let model_path = step.join("model.bpk");
        let mut store = BurnpackStore::from_file(&model_path)
            .auto_extension(false)
            .overwrite(true);
        net.save_into(&mut store).map_err(|e| bad(&model_path, e))?;
        let optim_path = step.join("optim.bpk");
        optim.save(&optim_path).map_err(|e| bad(&optim_path, e))?;

        let previous = self.load_state().ok().flatten().map(|s| s.step_dir);
        let mut state = state.clone();
        state.step_dir = name.clone();
        let json = serde_json::to_vec_pretty(&state).map_err(|e| bad(&self.state_path(), e))?;
        fsutil::write_atomic(&self.state_path(), &json)?;
        if let Some(prev) = previous.filter(|p| !p.is_empty() && *p != name) {
            // The old step is no longer referenced; failing to delete it only wastes space.
            let _ = fs::remove_dir_all(self.path.join("checkpoint").join(prev));
        }
        Ok(())
    }

    /// Saves the weights as the directory's published model.
    pub fn save_best(&self, net: &InverseNet) -> Result<()> {
        save_safetensors(net, &self.weights_path())
    }

    pub fn load_card(&self) -> Result<Card> {
        let p = self.path.join("card.json");
        let b = fs::read(&p).map_err(|e| io(&p, e))?;
        serde_json::from_slice(&b).map_err(|e| bad(&p, e))
    }

    /// Rewrites the card from the training state, keeping what others added (baselines, parent).
    pub fn write_card(&self, state: &TrainState) -> Result<Card> {
        let mut card = Card::from_state(state);
        if let Ok(old) = self.load_card() {
            card.baselines = old.baselines;
            card.parent_model = old.parent_model;
        }
        self.save_card(&card)?;
        Ok(card)
    }

    pub fn save_card(&self, card: &Card) -> Result<()> {
        let p = self.path.join("card.json");
        let json = serde_json::to_vec_pretty(card).map_err(|e| bad(&p, e))?;
        Ok(fsutil::write_atomic(&p, &json)?)
    }
}

pub fn save_safetensors(net: &InverseNet, path: &Path) -> Result<()> {
    let tmp = fsutil::temp_path(path);
    // One metadata key only: burn's defaults live in a HashMap whose order changes from run to run,
    // and the same weights should make the same bytes.
    let mut store = SafetensorsStore::from_file(&tmp)
        .overwrite(true)
        .clear_metadata()
        .metadata("producer", code_version());
    if let Err(e) = net.save_into(&mut store) {
        let _ = fs::remove_file(&tmp);
        return Err(bad(&tmp, e));
    }
    Ok(fsutil::publish(&tmp, path)?)
}

/// Loads a whole model from safetensors; every tensor must be present and fit.
pub fn load_safetensors(mut net: InverseNet, path: &Path) -> Result<InverseNet> {
    let mut store = SafetensorsStore::from_file(path);
    let applied = net.load_from(&mut store).map_err(|e| bad(path, e))?;
    if !applied.is_success() || !applied.missing.is_empty() {
        return Err(bad(path, format!("does not fit the configured model: {applied:?}")));
    }
    Ok(net)
}

/// Starts from user-supplied weights: whatever tensors of ours the file names (typically the
/// streams' `stream.*`) are loaded; the rest keep their initialisation. Names must match ours.
pub fn load_init_weights(mut net: InverseNet, path: &Path) -> Result<InverseNet> {
    let mut store = SafetensorsStore::from_file(path).allow_partial(true);
    let applied = net.load_from(&mut store).map_err(|e| bad(path, e))?;
    if !applied.errors.is_empty() {
        return Err(bad(path, format!("tensors that do not fit: {:?}", applied.errors)));
    }
    if applied.applied.is_empty() {
        return Err(bad(
            path,
            "names none of the model's tensors (expected names like `stream.convs.0.weight`)",
        ));
    }
    Ok(net)
}
