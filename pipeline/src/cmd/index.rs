//! `ropeline index build [--incremental]` (flags into an [`IndexBuildJob`], `crate::jobs::index`)
//! and `ropeline index query --current A.png --goal B.png`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_index::{Filter, load_for};
use ropeline_schemas::{Source, Split};
use ropeline_store::Store;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::index::IndexBuildJob;
use crate::jobs::open_store;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where index files live (default: `<store root>/_indexes` for a local store).
    #[arg(long, global = true)]
    pub index_dir: Option<PathBuf>,
    #[command(subcommand)]
    pub command: IndexCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum IndexCommand {
    /// Build the kNN index of the latest snapshot's transitions.
    Build {
        /// Start from the newest existing index and copy only the transitions it lacks.
        #[arg(long)]
        incremental: bool,
    },
    /// The transitions nearest to a (current, goal) pair of images, with their recorded actions.
    Query {
        #[arg(long)]
        current: PathBuf,
        #[arg(long)]
        goal: PathBuf,
        #[arg(long, default_value_t = 1)]
        k: usize,
        /// Only this split (train or val).
        #[arg(long)]
        split: Option<String>,
        #[arg(long)]
        round: Option<u32>,
        /// Only this source (random, active or demo).
        #[arg(long)]
        source: Option<String>,
    },
}

/// `index query` (the build is the job `crate::jobs::index`).
pub fn query(args: &Args, config: &Config) -> Result<Outcome> {
    let IndexCommand::Query {
        current,
        goal,
        k,
        split,
        round,
        source,
    } = &args.command
    else {
        bail!("`index query` was asked for without its arguments (a bug)");
    };
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let dir = args.build_job(false).dir(root)?;
    let filter = Filter {
        split: split
            .as_deref()
            .map(|s| Split::parse(s).context("--split must be train or val"))
            .transpose()?,
        round: *round,
        source: source
            .as_deref()
            .map(|s| Source::parse(s).context("--source must be random, active or demo"))
            .transpose()?,
    };
    query_cmd(&store, &dir, current, goal, *k, &filter)
}

impl Args {
    /// The index-build job at this command's `--index-dir`.
    pub fn build_job(&self, incremental: bool) -> IndexBuildJob {
        IndexBuildJob {
            index_dir: self.index_dir.clone(),
            incremental,
        }
    }
}

fn query_cmd(store: &Store, dir: &Path, current: &Path, goal: &Path, k: usize, filter: &Filter) -> Result<Outcome> {
    let snap = store.latest_snapshot()?;
    let index = load_for(dir, snap.id().0)?;
    let cur = thumbnail_of(current)?;
    let goal = thumbnail_of(goal)?;
    for n in index.query(&cur, &goal, k, filter) {
        let e = &index.entries()[n.index];
        println!(
            "{:.1}\t{}\tpick=({:.1},{:.1}) px\ttheta={:.3} rad\tlength={:.3} m\t{} round {} {}",
            n.distance,
            e.transition_id,
            e.pick_px_x,
            e.pick_px_y,
            e.theta_rad,
            e.length_m,
            e.split.as_str(),
            e.round,
            e.source.as_str()
        );
    }
    Ok(Outcome::Success)
}

/// Decodes a PNG to rgb8 and returns its 32×32 thumbnail.
fn thumbnail_of(path: &Path) -> Result<Vec<u8>> {
    let (size, rgb) = super::read_png_rgb(path)?;
    Ok(ropeline_vision::thumbnail(&rgb, size)?)
}
