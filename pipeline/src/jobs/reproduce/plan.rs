//! What a reproduce run computes at a given scale: every size, seed and evaluation setting,
//! pinned in `<out>/plan.json` so that a rerun with other settings is refused instead of mixing two
//! runs' outputs.

use ropeline_train::spatial::SpatialConfig;
use serde::{Deserialize, Serialize};

use crate::jobs::family::Family;

/// The paper's sizes (Nair et al. 2017, Section VI and Fig. 6), divided by the scale.
const PAPER_RANDOM: u64 = 60_000;
const PAPER_SUBSETS: [u64; 4] = [3_000, 10_000, 30_000, 60_000];
const PAPER_ACTIVE: u64 = 30_000;
/// The random subset the active round starts from (its model picks the active actions).
const PAPER_ACTIVE_PARENT: u64 = 30_000;
const PAPER_GOALS: usize = 50;
/// The smallest run: enough episodes for both splits.
const MIN_RANDOM: u64 = 60;
/// ~2.5K validation pairs of ~62.5K: 40 per mille.
const PAPER_VAL_PER_MILLE: u32 = 40;

/// Every setting of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub scale: u32,
    pub seed: u64,
    /// Random actions collected in all.
    pub random_actions: u64,
    /// Actions per collection chunk: each chunk is one robot's seeded collection, written aside and
    /// renamed when complete, the unit a killed run redoes.
    pub chunk_actions: u64,
    /// Reset the rope after this many actions (the paper: 50).
    pub reset_every: u64,
    /// Episodes in validation, per mille: the paper's ~2.5K of ~62.5K at full scale, more at small
    /// scales so that the validation set is not empty.
    pub val_per_mille: u32,
    /// The nested random subsets a model is trained on, ascending; the last is all of them.
    pub subsets: Vec<u64>,
    /// The subset whose model chooses the active actions, and which the active model adds to.
    pub active_parent: u64,
    pub active_actions: u64,
    pub goal_count: usize,
    /// Training recipe shared by every model.
    pub train_preset: String,
    pub max_epochs: Option<u32>,
    /// The spatial family's recipe, when the run trains it beside the paper's (the paper family,
    /// the reproduction itself, is always trained; plans written before the spatial family have
    /// none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spatial: Option<SpatialPlan>,
    pub eval: EvalPlan,
}

/// The spatial family's sizes in a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialPlan {
    /// Side of its input and pick map, pixels.
    pub input_size: u32,
    pub theta_bins: u32,
    pub length_bins: u32,
    /// Epochs at most (early stopping may end a model sooner): at full scale, the 60K model's
    /// training fits in the two hours the family is sized for on a 2-core machine.
    pub max_epochs: u32,
}

impl SpatialPlan {
    fn for_scale(scale: u32) -> SpatialPlan {
        let standard = SpatialConfig::standard();
        SpatialPlan {
            input_size: standard.input_size,
            theta_bins: standard.theta_bins,
            length_bins: standard.length_bins,
            max_epochs: if scale >= 100 { 2 } else { 5 },
        }
    }

    /// The discretised-oracle ceiling of this action space: what a perfect spatial model reaches.
    pub fn ceiling(&self) -> String {
        format!(
            "discretised_oracle@{}/{}/{}",
            self.input_size, self.theta_bins, self.length_bins
        )
    }
}

/// The evaluation's size at this scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalPlan {
    pub shapes: Vec<String>,
    pub repeats: usize,
    pub demos_per_shape: usize,
    pub knot_trials: usize,
    pub generalisation_repeats: usize,
    pub ceilings: Vec<String>,
}

impl Plan {
    /// The run at `scale` (1 is the paper's size; 200 runs end to end in minutes), with the
    /// spatial family beside the paper's when `with_spatial`.
    pub fn for_scale(scale: u32, seed: u64, with_spatial: bool) -> Plan {
        let spatial = with_spatial.then(|| SpatialPlan::for_scale(scale));
        let s = u64::from(scale.max(1));
        let random_actions = (PAPER_RANDOM / s).max(MIN_RANDOM);
        let share = |n: u64| (n * random_actions / PAPER_RANDOM).clamp(10, random_actions);
        let subsets: Vec<u64> = {
            let mut v: Vec<u64> = PAPER_SUBSETS.iter().map(|&n| share(n)).collect();
            v.dedup();
            v
        };
        Plan {
            scale: scale.max(1),
            seed,
            random_actions,
            chunk_actions: (random_actions / 6).div_ceil(50).clamp(1, 20) * 50,
            // Below a twentieth of the paper's size, 50-action episodes are too few for an
            // episode-wise validation split: shorter ones keep both splits populated.
            reset_every: if scale <= 20 { 50 } else { 10 },
            val_per_mille: (PAPER_VAL_PER_MILLE * scale.max(1)).min(250),
            active_parent: share(PAPER_ACTIVE_PARENT),
            active_actions: share(PAPER_ACTIVE),
            subsets,
            goal_count: (PAPER_GOALS / s as usize).max(4),
            train_preset: "cpu".into(),
            max_epochs: (scale >= 100).then_some(4),
            eval: EvalPlan::for_scale(scale, spatial.as_ref()),
            spatial,
        }
    }

    /// The families the run trains: the paper's, and the spatial one when planned.
    pub fn families(&self) -> Vec<Family> {
        std::iter::once(Family::Paper)
            .chain(self.spatial.as_ref().map(|_| Family::Spatial))
            .collect()
    }

    /// Collection chunks: (index, actions).
    pub fn chunks(&self) -> Vec<(u32, u64)> {
        let n = self.random_actions.div_ceil(self.chunk_actions);
        (0..n)
            .map(|i| {
                let done = i * self.chunk_actions;
                (i as u32, self.chunk_actions.min(self.random_actions - done))
            })
            .collect()
    }

    /// The seed of chunk `i`'s policy and world.
    pub fn chunk_seed(&self, i: u32) -> u64 {
        self.seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(1_000_000 + u64::from(i))
    }
}

impl EvalPlan {
    /// The evaluation at `scale`; with the spatial family, its action space's discretised oracle
    /// beside the paper classes' wherever that one is measured.
    fn for_scale(scale: u32, spatial: Option<&SpatialPlan>) -> EvalPlan {
        let mut plan = EvalPlan::paper_at_scale(scale);
        if let Some(spatial) = spatial
            && plan.ceilings.iter().any(|c| c == "discretised_oracle")
        {
            plan.ceilings.push(spatial.ceiling());
        }
        plan
    }

    fn paper_at_scale(scale: u32) -> EvalPlan {
        let all_shapes = || vec!["L".into(), "S".into(), "W".into()];
        let all_ceilings = || {
            ["oracle", "replay", "discretised_replay", "discretised_oracle"]
                .map(String::from)
                .to_vec()
        };
        match scale {
            0..=1 => EvalPlan {
                shapes: all_shapes(),
                repeats: 10,
                demos_per_shape: 4,
                knot_trials: 50,
                generalisation_repeats: 2,
                ceilings: all_ceilings(),
            },
            2..=20 => EvalPlan {
                shapes: all_shapes(),
                repeats: 3,
                demos_per_shape: 3,
                knot_trials: 10,
                generalisation_repeats: 0,
                ceilings: all_ceilings(),
            },
            21..=500 => EvalPlan {
                shapes: all_shapes(),
                repeats: 1,
                demos_per_shape: 1,
                knot_trials: 2,
                generalisation_repeats: 0,
                ceilings: vec!["replay".into(), "discretised_replay".into()],
            },
            _ => EvalPlan {
                shapes: vec!["L".into()],
                repeats: 1,
                demos_per_shape: 1,
                knot_trials: 0,
                generalisation_repeats: 0,
                ceilings: vec!["replay".into()],
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_scale_is_the_papers_and_small_scales_keep_every_stage() {
        let full = Plan::for_scale(1, 0, false);
        assert_eq!(full.random_actions, 60_000);
        assert_eq!(full.subsets, vec![3_000, 10_000, 30_000, 60_000]);
        assert_eq!(
            (full.active_parent, full.active_actions, full.goal_count),
            (30_000, 30_000, 50)
        );
        assert_eq!(full.val_per_mille, 40);
        assert_eq!(full.chunks().len(), 60);
        assert_eq!(full.eval.knot_trials, 50);
        let small = Plan::for_scale(200, 0, false);
        assert_eq!(small.random_actions, 300);
        assert_eq!(small.subsets, vec![15, 50, 150, 300]);
        let chunks = small.chunks();
        assert_eq!(chunks.iter().map(|c| c.1).sum::<u64>(), 300);
        assert!(chunks.len() >= 2, "two robots must have work");
        let tiny = Plan::for_scale(2000, 0, false);
        assert_eq!((tiny.random_actions, tiny.active_parent), (60, 30));
        assert_eq!(tiny.chunks().iter().map(|c| c.1).sum::<u64>(), tiny.random_actions);
        assert!(tiny.subsets.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(*tiny.subsets.last().unwrap(), tiny.random_actions);
        assert_ne!(full.chunk_seed(0), full.chunk_seed(1));
        assert_eq!((full.families(), &full.spatial), (vec![Family::Paper], &None));
    }

    #[test]
    fn the_spatial_family_adds_its_recipe_and_its_action_spaces_ceiling() {
        let both = Plan::for_scale(1, 0, true);
        assert_eq!(both.families(), vec![Family::Paper, Family::Spatial]);
        let spatial = both.spatial.as_ref().unwrap();
        assert_eq!(
            (spatial.input_size, spatial.theta_bins, spatial.length_bins),
            (96, 72, 10)
        );
        assert!(both.eval.ceilings.contains(&"discretised_oracle".to_string()));
        assert!(both.eval.ceilings.contains(&"discretised_oracle@96/72/10".to_string()));
        // Only where the paper classes' discretised oracle is measured.
        let small = Plan::for_scale(200, 0, true);
        assert!(small.spatial.is_some() && !small.eval.ceilings.iter().any(|c| c.starts_with("discretised_oracle")));
        // The data and the paper family's settings do not depend on the families.
        let paper = Plan::for_scale(1, 0, false);
        assert_eq!(
            (paper.random_actions, &paper.subsets),
            (both.random_actions, &both.subsets)
        );
    }

    #[test]
    fn a_plan_written_before_the_spatial_family_reads_as_the_papers_alone() {
        let read: Plan = serde_json::from_value(serde_json::to_value(Plan::for_scale(1, 0, false)).unwrap()).unwrap();
        assert_eq!(read, Plan::for_scale(1, 0, false));
        // A plan that also lists its families reads as the same run, so a run pinned that way
        // goes on.
        let mut json = serde_json::to_value(Plan::for_scale(1, 0, true)).unwrap();
        json["families"] = serde_json::json!(["paper", "spatial"]);
        assert_eq!(
            serde_json::from_value::<Plan>(json).unwrap(),
            Plan::for_scale(1, 0, true)
        );
        let committed: Plan = serde_json::from_str(include_str!("../../../../docs/reproduce/plan.json")).unwrap();
        assert_eq!(committed.families(), vec![Family::Paper]);
    }
}
