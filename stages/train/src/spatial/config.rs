//! The spatial model's shape: input side, the encoder's and decoder's widths per scale, the head's
//! width and the place head's classes.

use ropeline_schemas::PickRegion;
use serde::{Deserialize, Serialize};

/// The shape of a [`SpatialNet`](super::SpatialNet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialConfig {
    /// Images are resized to `input_size × input_size` RGB; the pick map has one logit per input
    /// pixel. Must be a multiple of `2^(scales − 1)`.
    pub input_size: u32,
    /// Channels of the shared encoder at each scale, full resolution first; every scale after the
    /// first halves the side (a 3×3, stride-2 convolution).
    pub encoder: Vec<usize>,
    /// Channels of the decoder at each scale, full resolution first (as many as the encoder's).
    pub decoder: Vec<usize>,
    /// Width of the place head's hidden layer.
    pub hidden_dim: usize,
    /// Direction bins over a full turn.
    pub theta_bins: u32,
    /// Length bins over the action's range (`MIN_LENGTH_M..MAX_LENGTH_M`).
    pub length_bins: u32,
    /// What the input images show: the training shards' image (the whole camera image).
    #[serde(default, skip_serializing_if = "PickRegion::is_whole_image")]
    pub pick_region: PickRegion,
}

impl SpatialConfig {
    /// The default: 96×96 input (2.5 camera pixels per input pixel on a 240-pixel camera), four
    /// scales, 72 directions (5°) and the paper's 10 lengths.
    pub fn standard() -> Self {
        Self {
            input_size: 96,
            encoder: vec![16, 32, 64, 64],
            decoder: vec![16, 16, 32, 64],
            hidden_dim: 128,
            theta_bins: 72,
            length_bins: 10,
            pick_region: PickRegion::WHOLE_IMAGE,
        }
    }

    /// Number of scales.
    pub fn scales(&self) -> usize {
        self.encoder.len()
    }

    /// Side of the maps at scale `s` (0 is full resolution).
    pub fn side(&self, scale: usize) -> usize {
        self.input_size as usize >> scale
    }

    /// Length of the hypercolumn the place head reads at the pick: every decoder scale's channels.
    pub fn hypercolumn_len(&self) -> usize {
        self.decoder.iter().sum()
    }

    /// Why the configuration cannot be built, if it cannot.
    pub fn problem(&self) -> Option<String> {
        let n = self.scales();
        if n == 0 || self.decoder.len() != n {
            return Some(format!(
                "the encoder has {} scales and the decoder {}: both need the same number, at least one",
                n,
                self.decoder.len()
            ));
        }
        if self.encoder.iter().chain(&self.decoder).any(|&c| c == 0) || self.hidden_dim == 0 {
            return Some("every width must be at least 1".into());
        }
        let step = 1u32 << (n - 1);
        if self.input_size < step * 2 || !self.input_size.is_multiple_of(step) {
            return Some(format!(
                "input_size {} must be a multiple of {step} (2^(scales − 1)) and at least {}",
                self.input_size,
                step * 2
            ));
        }
        if self.theta_bins < 2 || self.length_bins < 1 || self.theta_bins > 4096 || self.length_bins > 4096 {
            return Some(format!(
                "{} direction bins and {} length bins: want 2..=4096 and 1..=4096",
                self.theta_bins, self.length_bins
            ));
        }
        None
    }

    /// Multiply-accumulates of one forward pass of one pair, for the benchmark's GFLOP/s.
    pub fn forward_macs_per_pair(&self) -> u64 {
        let n = self.scales();
        let conv = |side: usize, taps_cin: usize, cout: usize| (side * side * 9 * taps_cin * cout) as u64;
        let mut macs = 0u64;
        let mut cin = 3;
        for s in 0..n {
            macs += 2 * conv(self.side(s), cin, self.encoder[s]);
            cin = self.encoder[s];
        }
        for s in (0..n).rev() {
            let from_below = if s + 1 < n { self.decoder[s + 1] } else { 0 };
            macs += conv(self.side(s), from_below + 2 * self.encoder[s], self.decoder[s]);
        }
        let pixels = (self.input_size as u64).pow(2);
        let (h, t, l) = (
            self.hidden_dim as u64,
            u64::from(self.theta_bins),
            u64::from(self.length_bins),
        );
        macs + pixels * self.decoder[0] as u64 + self.hypercolumn_len() as u64 * h + h * t + (h + t) * l
    }
}

impl Default for SpatialConfig {
    fn default() -> Self {
        Self::standard()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_standard_shape_is_valid_and_bad_ones_say_why() {
        assert_eq!(SpatialConfig::standard().problem(), None);
        let odd = SpatialConfig {
            input_size: 90,
            ..SpatialConfig::standard()
        };
        assert!(odd.problem().unwrap().contains("multiple of 8"), "{:?}", odd.problem());
        let uneven = SpatialConfig {
            decoder: vec![16, 16],
            ..SpatialConfig::standard()
        };
        assert!(uneven.problem().unwrap().contains("same number"));
    }
}
