//! The one interface every policy implements: given the current camera image and a goal image,
//! choose an action. The nearest-neighbour and hand-engineered baselines (`ropeline-index`) and the
//! learned inverse model implement it, so the evaluation can run any of them interchangeably.
//!
//! Plain types only: an image is an `rgb8` buffer with its size; nothing here decodes or segments.

use crate::action::Action;
use crate::geometry::ImageSize;

/// A borrowed `rgb8` camera image, row-major, `size.width * size.height * 3` bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation<'a> {
    pub size: ImageSize,
    pub rgb: &'a [u8],
}

impl<'a> Observation<'a> {
    /// Checks the buffer length against the size.
    pub fn new(size: ImageSize, rgb: &'a [u8]) -> Result<Self, PolicyError> {
        let want = size.pixel_count() as usize * 3;
        if rgb.len() != want || want == 0 {
            return Err(PolicyError::BadImage(format!(
                "{size} rgb8 image needs {want} bytes, got {}",
                rgb.len()
            )));
        }
        Ok(Self { size, rgb })
    }
}

/// Why a policy could not act.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    #[error("bad input image: {0}")]
    BadImage(String),
    #[error("the policy cannot act on these images: {0}")]
    NoAction(String),
}

/// Current image and goal image → the action to take now.
pub trait Policy {
    /// A short name for reports ("nearest_neighbour", "tps_rpm", "inverse_model").
    fn name(&self) -> &str;

    /// The action that should bring the rope in `current` toward `goal`.
    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Action, PolicyError>;
}
