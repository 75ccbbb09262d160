//! `ropeline store init|info|check|snapshots|gc|synth`.

use anyhow::Result;
use ropeline_schemas::{ImageSize, Table};
use ropeline_store::{SnapshotId, Store};

mod check;
mod files;
mod units;

use crate::Outcome;
use crate::config::Config;
use crate::synth::{self, SynthSpec};
use units::human_bytes;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: StoreCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum StoreCommand {
    /// Create an empty store (snapshot 0) at the store root.
    Init,
    /// Tables, rows, bytes and files of a snapshot (the latest by default).
    Info {
        #[arg(long)]
        snapshot: Option<u64>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Verify every file's hash, size, schema and row count against the manifest, and list the
    /// committed files whose move into their table folder is still pending.
    Check {
        #[arg(long)]
        snapshot: Option<u64>,
        #[arg(long)]
        json: bool,
        /// First finish the latest snapshot's pending moves, as the next writer would (this
        /// writes to the store; without it the check only reads).
        #[arg(long)]
        finish_moves: bool,
    },
    /// List every committed snapshot.
    Snapshots {
        #[arg(long)]
        json: bool,
    },
    /// The live Parquet files of a snapshot (the latest by default), one location per line, for
    /// engines that read the store without ropeline: DuckDB, Polars, Spark, Trino.
    Files {
        /// Only this table: episodes, transitions or frames.
        #[arg(long)]
        table: Option<String>,
        #[arg(long)]
        snapshot: Option<u64>,
        /// Print JSON (table, location, rows, bytes per file) instead of locations.
        #[arg(long)]
        json: bool,
    },
    /// Forget all but the newest KEEP snapshots and delete the table files none of them names.
    /// Safe while other jobs write; readers pinned to a forgotten snapshot lose it.
    Vacuum {
        #[arg(long)]
        keep: usize,
        /// Report what would be deleted, delete nothing.
        #[arg(long)]
        dry_run: bool,
        #[arg(long)]
        json: bool,
    },
    /// Delete what killed writers left in the staging area.
    Gc {
        /// Keep staged files younger than this, in case their writer is still running.
        #[arg(long, default_value_t = 3600)]
        min_age_secs: u64,
    },
    /// Write synthetic episodes (all three tables) as one snapshot, to try the store.
    Synth {
        #[arg(long, default_value_t = 4)]
        episodes: u32,
        #[arg(long, default_value_t = 50)]
        steps: u32,
        #[arg(long, default_value_t = 240)]
        width: u32,
        #[arg(long, default_value_t = 240)]
        height: u32,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 0)]
        round: u32,
    },
}

pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    let root = config.store.root.as_str();
    match args.command {
        StoreCommand::Init => {
            let store = Store::init(root)?;
            println!(
                "initialised an empty store at {} (snapshot {})",
                store.root(),
                store.latest()?
            );
            Ok(Outcome::Success)
        }
        StoreCommand::Info { snapshot, json } => info(&open(config)?, snapshot, json),
        StoreCommand::Check {
            snapshot,
            json,
            finish_moves,
        } => {
            let store = open(config)?;
            check::check(&store, pick(&store, snapshot)?, json, finish_moves)
        }
        StoreCommand::Snapshots { json } => snapshots(&open(config)?, json),
        StoreCommand::Files { table, snapshot, json } => files::files(&open(config)?, table.as_deref(), snapshot, json),
        StoreCommand::Vacuum { keep, dry_run, json } => files::vacuum(&open(config)?, keep, dry_run, json),
        StoreCommand::Gc { min_age_secs } => {
            let removed = open(config)?.gc_staging(std::time::Duration::from_secs(min_age_secs))?;
            println!("removed {removed} staged file(s) left by writers that never committed");
            Ok(Outcome::Success)
        }
        StoreCommand::Synth {
            episodes,
            steps,
            width,
            height,
            seed,
            round,
        } => {
            let store = Store::open_or_init(root)?.with_write_options(config.store.write_options());
            let spec = SynthSpec {
                seed,
                episodes,
                steps,
                image: ImageSize::new(width, height),
                round,
            };
            let rows = synth::generate(spec);
            let id = synth::write_rows(&store, round, &rows, "synth", config.store.commit_retries)?;
            println!(
                "snapshot {id}: {} episodes, {} transitions, {} frames written to {}",
                rows.episodes.len(),
                rows.transitions.len(),
                rows.frames.len(),
                store.root()
            );
            Ok(Outcome::Success)
        }
    }
}

pub fn open(config: &Config) -> Result<Store> {
    Ok(Store::open(&config.store.root)?.with_write_options(config.store.write_options()))
}

pub(super) fn pick(store: &Store, snapshot: Option<u64>) -> Result<SnapshotId> {
    Ok(match snapshot {
        Some(s) => SnapshotId(s),
        None => store.latest()?,
    })
}

#[derive(serde::Serialize)]
struct TableInfo {
    table: &'static str,
    schema_version: u32,
    files: usize,
    rows: u64,
    bytes: u64,
}

fn table_infos(m: &ropeline_store::Manifest) -> Vec<TableInfo> {
    Table::ALL
        .iter()
        .map(|&t| TableInfo {
            table: t.name(),
            schema_version: m.schema_versions.get(&t).copied().unwrap_or(t.version()),
            files: m.files_of(t).count(),
            rows: m.rows_of(t),
            bytes: m.bytes_of(t),
        })
        .collect()
}

fn info(store: &Store, snapshot: Option<u64>, json: bool) -> Result<Outcome> {
    let m = store.manifest(pick(store, snapshot)?)?;
    let tables = table_infos(&m);
    if json {
        let v = serde_json::json!({
            "store": store.root(), "snapshot": m.id, "parent": m.parent,
            "committed_at": m.committed_at, "operation": m.operation, "tables": tables,
            "quality": ropeline_ingest::quality_summary(&store.snapshot(m.id)?)?,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(Outcome::Success);
    }
    println!("store     {}", store.root());
    let parent = m.parent.map(|p| p.to_string()).unwrap_or_else(|| "none".into());
    println!(
        "snapshot  {} (parent {parent}), {} at {}",
        m.id, m.operation, m.committed_at
    );
    println!(
        "{:<12} {:>7} {:>6} {:>12} {:>14}",
        "table", "schema", "files", "rows", "bytes"
    );
    for t in &tables {
        println!(
            "{:<12} {:>7} {:>6} {:>12} {:>14}",
            t.table,
            format!("v{}", t.schema_version),
            t.files,
            t.rows,
            human_bytes(t.bytes)
        );
    }
    let q = ropeline_ingest::quality_summary(&store.snapshot(m.id)?)?;
    println!("quality   {} of {} transitions flagged", q.flagged, q.transitions);
    for (flag, n) in &q.by_flag {
        println!("  {flag:<20} {n:>10}");
    }
    Ok(Outcome::Success)
}

fn snapshots(store: &Store, json: bool) -> Result<Outcome> {
    let ids = store.snapshots()?;
    let mut rows = Vec::new();
    for id in ids {
        let m = store.manifest(id)?;
        rows.push(serde_json::json!({
            "snapshot": m.id, "parent": m.parent, "committed_at": m.committed_at, "operation": m.operation,
            "files": m.files.len(), "tables": table_infos(&m),
        }));
        if !json {
            let counts: Vec<String> = Table::ALL
                .iter()
                .map(|&t| format!("{} {}", t.name(), m.rows_of(t)))
                .collect();
            println!(
                "{:>6}  {}  {:<10} {}",
                m.id,
                m.committed_at,
                m.operation,
                counts.join(", ")
            );
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(Outcome::Success)
}
