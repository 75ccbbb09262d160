//! One module per subcommand: argument parsing and wiring only; the work is in the stages.

pub mod collect;
pub mod index;
pub mod ingest;
pub mod sim;
pub mod store;
