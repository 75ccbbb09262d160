//! What can go wrong, and what to do about it.

use datafusion::error::DataFusionError;

pub type Result<T, E = SqlError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum SqlError {
    /// The query text: it does not parse, names an unknown column or function, mistypes, or
    /// asks to change something.
    #[error("bad query: {reason}")]
    BadQuery { reason: String },
    #[error("no table `{name}` in the store: query episodes, transitions or frames")]
    UnknownTable { name: String },
    /// The store could not be opened, pinned or listed.
    #[error(transparent)]
    Store(#[from] ropeline_store::StoreError),
    /// The query was sound, but running it failed (a file could not be read, ...).
    #[error("running the query: {0}")]
    Execution(DataFusionError),
    #[error("writing the result as {format}: {reason}")]
    Output { format: &'static str, reason: String },
    #[error("starting the query engine's runtime: {0}")]
    Runtime(std::io::Error),
}

impl SqlError {
    /// Whether the query itself is at fault (the user fixes the query, not the store).
    pub fn is_bad_query(&self) -> bool {
        matches!(self, SqlError::BadQuery { .. } | SqlError::UnknownTable { .. })
    }

    /// Classifies an error of planning or running: errors of the query's text or meaning are the
    /// query's; the rest (I/O, a damaged file, resources) are execution errors.
    pub(crate) fn from_datafusion(e: DataFusionError) -> Self {
        let query_fault = matches!(
            e.find_root(),
            DataFusionError::SQL(..)
                | DataFusionError::Plan(..)
                | DataFusionError::SchemaError(..)
                | DataFusionError::NotImplemented(..)
        );
        if query_fault {
            SqlError::BadQuery {
                reason: one_line(&e.find_root().to_string()),
            }
        } else {
            SqlError::Execution(e)
        }
    }
}

/// DataFusion's messages may hold line breaks (hints, backtraces); the CLI prints one line.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
