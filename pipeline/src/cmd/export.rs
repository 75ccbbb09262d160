//! `ropeline export lerobot --out DIR [--snapshot N] [--data-file-size-mb N] [--chunks-size N]`:
//! flags into [`ExportOptions`]; the work is `ropeline_export::export_lerobot`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ropeline_export::{ExportOptions, export_lerobot};
use ropeline_store::{SnapshotId, Store};

use crate::Outcome;
use crate::config::Config;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: ExportCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum ExportCommand {
    /// A LeRobot v3.0 dataset of a snapshot (one row per transition, one episode per collection
    /// run), readable by lerobot's `LeRobotDataset` and Hugging Face `datasets`.
    Lerobot {
        /// The new dataset folder (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Snapshot to export (default: the latest).
        #[arg(long)]
        snapshot: Option<u64>,
        /// Start a new data file before an episode that would take the current one past this
        /// many MB (LeRobot's `data_files_size_in_mb`).
        #[arg(long, default_value_t = ExportOptions::default().data_file_size_mb)]
        data_file_size_mb: f64,
        /// Data files per `data/chunk-NNN/` folder (LeRobot's `chunks_size`).
        #[arg(long, default_value_t = ExportOptions::default().chunks_size)]
        chunks_size: u32,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    match args.command {
        ExportCommand::Lerobot {
            out,
            snapshot,
            data_file_size_mb,
            chunks_size,
            json,
        } => {
            let store = Store::open(&config.store.root)?;
            let id = match snapshot {
                Some(s) => SnapshotId(s),
                None => store.latest()?,
            };
            let snap = store.snapshot(id)?;
            let opts = ExportOptions {
                data_file_size_mb,
                chunks_size,
            };
            let summary = export_lerobot(&snap, &out, &opts)
                .with_context(|| format!("exporting snapshot {id} of {} as LeRobot", store.root()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                println!(
                    "exported snapshot {} to {}: {} episodes, {} frames, {} task(s) ({}), {} data file(s), {:.1} MB",
                    summary.snapshot,
                    summary.out.display(),
                    summary.episodes,
                    summary.frames,
                    summary.tasks.len(),
                    summary.tasks.join(", "),
                    summary.data_files.len(),
                    summary.data_bytes as f64 / 1e6,
                );
                if summary.skipped_empty_episodes > 0 {
                    println!(
                        "skipped {} episode(s) without transitions (LeRobot episodes hold at least one frame)",
                        summary.skipped_empty_episodes
                    );
                }
            }
            Ok(Outcome::Success)
        }
    }
}
