//! The evaluation's policies, loaded once: the inverse model (with and without imitation), the
//! nearest-neighbour baseline over the model's own training pairs, extra models, and TPS-RPM.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_eval::evaluate::Method;
use ropeline_eval::imitate::GoalMode;
use ropeline_index::baselines::{NearestNeighbourPolicy, TpsRpmPolicy};
use ropeline_index::{Filter, KnnIndex};
use ropeline_schemas::Split;
use ropeline_schemas::policy::Policy;
use ropeline_store::SnapshotId;
use ropeline_train::InverseModel;

use crate::config::Config;
use crate::jobs::open_store;

/// The four methods of the paper's comparison, in report order.
pub const METHODS: [&str; 4] = ["inverse_model", "no_imitation", "nearest_neighbour", "tps_rpm"];

/// The learned policies and the nearest-neighbour index, loaded once for every world evaluated.
pub struct Learned {
    pub model: InverseModel,
    /// Built only when a requested method needs it (it reads the whole snapshot's thumbnails).
    nearest: Option<NearestNeighbourPolicy>,
    extra: Vec<(String, InverseModel)>,
}

impl Learned {
    pub fn load(config: &Config, model_dir: &Path, extra: &[(String, PathBuf)], methods: &[String]) -> Result<Self> {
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
        Ok(Self { model, nearest, extra })
    }

    /// Method `name`; `tps` is the world's TPS-RPM baseline (its segmentation depends on the world).
    pub fn method<'a>(&'a self, name: &str, tps: &'a TpsRpmPolicy) -> Result<Method<'a>> {
        let (policy, goal): (&(dyn Policy + Sync), GoalMode) = match name {
            "inverse_model" => (&self.model, GoalMode::EachStep),
            "no_imitation" => (&self.model, GoalMode::FinalOnly),
            "nearest_neighbour" => match &self.nearest {
                Some(nearest) => (nearest, GoalMode::EachStep),
                None => bail!("the nearest-neighbour index was not loaded (a bug: it is loaded when asked for)"),
            },
            "tps_rpm" => (tps, GoalMode::EachStep),
            other => match self.extra.iter().find(|(n, _)| n == other) {
                Some((_, model)) => (model, GoalMode::EachStep),
                None => bail!("unknown method {other:?}; use one of {}", METHODS.join(", ")),
            },
        };
        Ok(Method {
            name: name.to_owned(),
            policy,
            goal,
        })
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
