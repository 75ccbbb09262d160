//! One module per subcommand: argument parsing into a job's configuration, nothing more. The work
//! is in `crate::jobs`; no command module uses another.

pub mod active;
pub mod collect;
pub mod eval;
pub mod export;
pub mod index;
pub mod ingest;
pub mod nightly;
pub mod reproduce;
pub mod shard;
pub mod sim;
pub mod sql;
pub mod store;
pub mod train;

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use ropeline_schemas::ImageSize;

/// Decodes a PNG file a person gave on the command line to `rgb8`.
pub fn read_png_rgb(path: &Path) -> Result<(ImageSize, Vec<u8>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    ropeline_vision::decode_png(&bytes).map_err(|e| anyhow!("decoding PNG {}: {e}", path.display()))
}
