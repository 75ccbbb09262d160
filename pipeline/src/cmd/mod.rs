//! One module per subcommand: argument parsing and wiring only; the work is in the stages.

pub mod store;
