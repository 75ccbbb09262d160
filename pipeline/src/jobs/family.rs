//! The inverse model's families: the paper's Siamese network (`[train]`, `jobs::train`) and the
//! fully convolutional spatial model (`[train.spatial]`, `jobs::train_spatial`). A family names
//! which train job a command or a reproduce run uses.

use serde::{Deserialize, Serialize};

/// Which model family is trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// The paper's network: 20×20 pick cells, 36 directions, 10 lengths, from pooled features.
    Paper,
    /// A pick logit per input pixel, 72 directions and 10 lengths at the pick.
    Spatial,
}

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::Paper => "paper",
            Family::Spatial => "spatial",
        }
    }
}
