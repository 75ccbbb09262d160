//! `ropeline reproduce`: flags into a [`ReproduceJob`] (`crate::jobs::reproduce`).

use std::path::PathBuf;

use crate::UsageError;
use crate::jobs::family::Family;
use crate::jobs::reproduce::{Plan, ReproduceJob};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Divide every size by this: 1 is the paper's 60K interactions (hours, ~20 GB), 200 runs every
    /// stage end to end in minutes.
    #[arg(long, default_value_t = 1)]
    pub scale: u32,
    /// Where the run lives (its store, models, evaluation and report); a rerun goes on there.
    #[arg(long, default_value = "data/generated/reproduce")]
    pub out: PathBuf,
    /// Seed of the collection, the subsets and the goals.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Robots collecting side by side (default: the machine's cores).
    #[arg(long)]
    pub robots: Option<usize>,
    /// Delete each chunk's raw logs once ingest has taken them without damage (saves ~14 GB at
    /// full scale; the store keeps every frame).
    #[arg(long)]
    pub remove_raw: bool,
    /// The model families trained on every subset and evaluated, comma-separated: `paper` (the
    /// paper's network, the reproduction itself, always among them) and `spatial` (the pick-map
    /// model).
    #[arg(long, value_delimiter = ',', default_values = ["paper", "spatial"])]
    pub families: Vec<Family>,
    /// Stop after this stage: collect-random, ingest-random, train, active-round or eval.
    #[arg(long)]
    pub until: Option<String>,
    /// Hide progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

impl Args {
    pub fn job(&self) -> Result<ReproduceJob, UsageError> {
        if !self.families.contains(&Family::Paper) {
            return Err(UsageError(
                "--families must include paper: the paper's model is the reproduction, and the active round starts \
                 from it; give --families paper or --families paper,spatial"
                    .into(),
            ));
        }
        Ok(ReproduceJob {
            // Absolute, so the folders the stages keep hold from any working directory.
            out: std::path::absolute(&self.out).unwrap_or_else(|_| self.out.clone()),
            plan: Plan::for_scale(self.scale, self.seed, self.families.contains(&Family::Spatial)),
            robots: self
                .robots
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
            remove_raw: self.remove_raw,
            until: self.until.clone(),
            progress: !self.no_progress,
        })
    }
}
