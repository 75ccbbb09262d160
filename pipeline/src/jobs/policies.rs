//! The evaluation's policies, loaded once: the inverse model (with and without imitation, its picks
//! decoded onto the rope or at cell centres), the nearest-neighbour baseline over the model's own
//! training pairs, extra models, TPS-RPM, and the ceilings (oracle, replay, discretised replay).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_eval::demonstrator::knot_planner::KnotPlanConfig;
use ropeline_eval::evaluate::Method;
use ropeline_eval::imitate::GoalMode;
use ropeline_eval::{CEILINGS, DemoConfig, Discretised, DiscretisedOracle, DiscretisedReplay, Oracle, Replay};
use ropeline_index::baselines::{NearestNeighbourPolicy, TpsRpmPolicy};
use ropeline_index::{Filter, KnnIndex};
use ropeline_schemas::policy::Policy;
use ropeline_schemas::{CameraCalibration, Split};
use ropeline_sim::SimConfig;
use ropeline_store::SnapshotId;
use ropeline_train::spatial::SpatialPolicy;
use ropeline_train::{DecodedModel, InverseModel};
use ropeline_vision::{PickDecoding, SegmentConfig};

use crate::config::Config;
use crate::jobs::open_store;

/// The four methods of the paper's comparison, in report order.
pub const METHODS: [&str; 4] = ["inverse_model", "no_imitation", "nearest_neighbour", "tps_rpm"];

/// The spatial model family's methods, with imitation and without (the final goal only).
pub const SPATIAL_METHODS: [&str; 2] = ["spatial_model", "spatial_no_imitation"];

/// The learned policies and the nearest-neighbour index, loaded once for every world evaluated.
pub struct Learned {
    pub model: InverseModel,
    /// Built only when a requested method needs it (it reads the whole snapshot's thumbnails).
    nearest: Option<NearestNeighbourPolicy>,
    extra: Vec<(String, InverseModel)>,
    /// Loaded only when a spatial method is asked for.
    spatial: Option<SpatialPolicy>,
}

impl Learned {
    /// The models the `methods` need: the paper family's from `model_dir` (always: its card
    /// names the snapshot), the spatial family's from `spatial_dir` (default
    /// `[train.spatial] model_dir`) when a spatial method is among them.
    pub fn load(
        config: &Config,
        model_dir: &Path,
        extra: &[(String, PathBuf)],
        methods: &[String],
        spatial_dir: Option<&Path>,
    ) -> Result<Self> {
        let load = |what: &str, dir: &Path| {
            InverseModel::load(dir).with_context(|| format!("loading {what} in {}", dir.display()))
        };
        let model = load("the model", model_dir)?;
        let nearest = if methods.iter().any(|m| m == "nearest_neighbour") {
            Some(NearestNeighbourPolicy {
                index: nearest_index(config, model.card().shards.snapshot)?,
                filter: Filter {
                    split: Some(Split::Train),
                    ..Filter::default()
                },
            })
        } else {
            None
        };
        let extra = extra
            .iter()
            .map(|(name, dir)| Ok((name.clone(), load(&format!("the model {name}"), dir)?)))
            .collect::<Result<_>>()?;
        let spatial = if methods.iter().any(|m| SPATIAL_METHODS.contains(&m.as_str())) {
            let section = &config.train.spatial;
            let dir = spatial_dir.map_or_else(|| PathBuf::from(&section.model_dir), Path::to_path_buf);
            let segment = SegmentConfig::for_presets(section.rope, section.table);
            Some(
                SpatialPolicy::load(&dir, segment)
                    .with_context(|| format!("loading the spatial model in {}", dir.display()))?,
            )
        } else {
            None
        };
        Ok(Self {
            model,
            nearest,
            extra,
            spatial,
        })
    }

    /// What identifies the loaded models (their training lineage and step, and which baselines
    /// were loaded): the evaluation's run journal resumes only runs made with the same ones.
    pub fn identity(&self) -> serde_json::Value {
        let card = |m: &InverseModel| {
            let c = m.card();
            serde_json::json!({ "shards": c.shards.set_id, "snapshot": c.shards.snapshot, "step": c.global_step })
        };
        let extra: Vec<serde_json::Value> = self
            .extra
            .iter()
            .map(|(name, m)| serde_json::json!({ "name": name, "model": card(m) }))
            .collect();
        let spatial = self.spatial.as_ref().map(|s| {
            let card = s.card();
            serde_json::json!({
                "shards": card.map(|c| c.shards.set_id.clone()),
                "step": card.map(|c| c.global_step),
            })
        });
        serde_json::json!({
            "model": card(&self.model),
            "extra": extra,
            "nearest_neighbour": self.nearest.is_some(),
            "spatial": spatial,
        })
    }

    /// The policies of one world (its segmentation and calibration), with picks decoded by
    /// `decoding`, and the ceilings planned in `sim` (the robot's world).
    pub fn in_world(
        &self,
        segment: SegmentConfig,
        calibration: CameraCalibration,
        sim: &SimConfig,
        decoding: PickDecoding,
    ) -> WorldPolicies<'_> {
        let oracle = Oracle {
            demo: DemoConfig {
                sim: sim.clone(),
                ..DemoConfig::default()
            },
            // Closed loop: no hedging against perturbed copies (that is for open-loop replay).
            knot: KnotPlanConfig::closed_loop(),
        };
        let region = self.model.card().model.pick_region;
        WorldPolicies {
            nearest: self.nearest.as_ref(),
            tps: TpsRpmPolicy::new(segment, calibration),
            model: DecodedModel::new(&self.model, segment, decoding),
            extra: self
                .extra
                .iter()
                .map(|(name, model)| (name.clone(), DecodedModel::new(model, segment, decoding)))
                .collect(),
            spatial: self.spatial.as_ref().map(|s| s.with_segment(segment)),
            discretised_oracles: vec![DiscretisedOracle::model(oracle.clone(), decoding, region)],
            oracle,
            discretised: Discretised::ALL.map(|parts| DiscretisedReplay::model(decoding, parts, region)),
            other_classes: Vec::new(),
            decoding,
        }
    }
}

/// Every method and ceiling of one world, ready to hand to the evaluation.
pub struct WorldPolicies<'a> {
    nearest: Option<&'a NearestNeighbourPolicy>,
    tps: TpsRpmPolicy,
    model: DecodedModel<'a>,
    extra: Vec<(String, DecodedModel<'a>)>,
    /// The spatial model with this world's pick mask, when it was loaded.
    spatial: Option<SpatialPolicy>,
    oracle: Oracle,
    /// The discretised replay, whole and its parts apart, in [`Discretised::ALL`] order.
    discretised: [DiscretisedReplay; 4],
    /// Discretised replays through other classes (`NAME@C/T/L`), made by [`Self::with_ceilings`].
    other_classes: Vec<DiscretisedReplay>,
    /// The oracle through the model's classes, then through other classes asked for by name.
    discretised_oracles: Vec<DiscretisedOracle>,
    decoding: PickDecoding,
}

impl WorldPolicies<'_> {
    /// Makes the discretised replays through other classes among `names` (`NAME@C/T/L`), so that
    /// [`Self::method`] finds them.
    pub fn with_ceilings(mut self, names: &[String]) -> Self {
        for name in names.iter().filter(|n| n.contains('@')) {
            if let Some(replay) = DiscretisedReplay::parse(name, self.decoding) {
                self.other_classes.push(replay);
            } else if let Some(oracle) = DiscretisedOracle::parse(name, &self.oracle, self.decoding) {
                self.discretised_oracles.push(oracle);
            }
        }
        self
    }

    /// Method or ceiling `name`.
    pub fn method(&self, name: &str) -> Result<Method<'_>> {
        if let Some(replay) = self
            .discretised
            .iter()
            .chain(&self.other_classes)
            .find(|d| d.name == name)
        {
            return Ok(Method::ceiling(replay));
        }
        if let Some(oracle) = self.discretised_oracles.iter().find(|d| d.name == name) {
            return Ok(Method::ceiling(oracle));
        }
        let (policy, goal): (&(dyn Policy + Sync), GoalMode) = match name {
            "inverse_model" => (&self.model, GoalMode::EachStep),
            "no_imitation" => (&self.model, GoalMode::FinalOnly),
            "nearest_neighbour" => match self.nearest {
                Some(nearest) => (nearest, GoalMode::EachStep),
                None => bail!("the nearest-neighbour index was not loaded (a bug: it is loaded when asked for)"),
            },
            "tps_rpm" => (&self.tps, GoalMode::EachStep),
            "spatial_model" | "spatial_no_imitation" => match &self.spatial {
                Some(spatial) if name == "spatial_model" => (spatial, GoalMode::EachStep),
                Some(spatial) => (spatial, GoalMode::FinalOnly),
                None => bail!("the spatial model was not loaded (a bug: it is loaded when asked for)"),
            },
            "oracle" => return Ok(Method::ceiling(&self.oracle)),
            "replay" => return Ok(Method::ceiling(&Replay)),
            other => match self.extra.iter().find(|(n, _)| n == other) {
                Some((_, model)) => (model, GoalMode::EachStep),
                None => bail!(
                    "unknown method {other:?}; use one of {}, {} (or a ceiling: {})",
                    METHODS.join(", "),
                    SPATIAL_METHODS.join(", "),
                    CEILINGS.join(", ")
                ),
            },
        };
        Ok(Method::policy(name, policy, goal))
    }

    /// The TPS-RPM baseline of this world.
    pub fn tps_rpm(&self) -> &TpsRpmPolicy {
        &self.tps
    }
}

/// The nearest-neighbour baseline searches the training pairs of the model's own snapshot.
fn nearest_index(config: &Config, snapshot: u64) -> Result<KnnIndex> {
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let snap = store
        .snapshot(SnapshotId(snapshot))
        .with_context(|| format!("pinning snapshot {snapshot}, the model's training data"))?;
    ropeline_index::build(&snap).context("building the nearest-neighbour baseline's index")
}
