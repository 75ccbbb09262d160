//! What can go wrong in the simulator, with messages that say what to do about it.

/// An error from the rope world.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of its physical range.
    #[error("invalid simulator config: {0}; fix that value in the simulator config (or start from a preset)")]
    InvalidConfig(String),
    /// The physics went wrong during an action (NaN, explosion, tunnelling, a broken rope).
    #[error("the rope simulation became unstable: {reason}; {}", recovery_advice(.recovered))]
    Unstable {
        /// What the stability check saw.
        reason: String,
        /// Whether the world reset itself to a straight rope and can be used again.
        recovered: bool,
    },
    /// A rope state handed to [`crate::RopeWorld::set_rope_state`] cannot be placed.
    #[error("invalid rope state: {0}; pass a state taken from `rope_state()` of a world with the same rope config")]
    InvalidState(String),
}

fn recovery_advice(recovered: &bool) -> &'static str {
    if *recovered {
        "the world was reset to a straight rope and can be used again (drop this transition)"
    } else {
        "the world could not recover; create a new RopeWorld"
    }
}
