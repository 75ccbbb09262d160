//! One module per subcommand: argument parsing and wiring only; the work is in the stages.

pub mod collect;
pub mod sim;
pub mod store;
