//! `ropeline sql "SELECT …" [--snapshot N] [--format table|csv|json]`: one read-only query over a
//! pinned snapshot's tables (the work is `ropeline_sql::SqlSession`).

use std::io::Write;

use anyhow::Result;
use ropeline_sql::{Format, SqlError, SqlSession};
use ropeline_store::{SnapshotId, Store};

use crate::config::Config;
use crate::{Outcome, UsageError};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// One SQL statement (DataFusion's dialect) over the tables episodes, transitions and frames,
    /// e.g. "SELECT split, count(*) FROM transitions GROUP BY split". Read-only.
    pub query: String,
    /// The snapshot to query (default: the latest).
    #[arg(long)]
    pub snapshot: Option<u64>,
    /// How to write the answer: a text table, CSV with a header, or a JSON array of objects.
    #[arg(long, value_enum, default_value_t = OutputFormat::Table)]
    pub format: OutputFormat,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    Table,
    Csv,
    Json,
}

impl From<OutputFormat> for Format {
    fn from(f: OutputFormat) -> Self {
        match f {
            OutputFormat::Table => Format::Table,
            OutputFormat::Csv => Format::Csv,
            OutputFormat::Json => Format::Json,
        }
    }
}

/// Runs the query; a query at fault (it does not parse, names an unknown table or column, would
/// write) is a usage error (exit 2), anything else an error (exit 1).
pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    let store = Store::open(&config.store.root)?;
    let session = SqlSession::open(&store, args.snapshot.map(SnapshotId))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    match session.run(&args.query, args.format.into(), &mut out) {
        Ok(_) => {}
        Err(e) if e.is_bad_query() => return Err(UsageError(e.to_string()).into()),
        Err(e @ SqlError::Output { .. }) => return Err(e.into()),
        Err(e) => return Err(anyhow::Error::new(e).context(format!("snapshot {}", session.snapshot()))),
    }
    out.flush()?;
    Ok(Outcome::Success)
}
