//! An action as the spatial heads' classes (the picked input pixel, a direction bin, a length
//! bin) and back, and a shard sample's recorded action recovered from its classes and offsets.

use std::f64::consts::TAU;

use ropeline_schemas::action::{MAX_LENGTH_M, MIN_LENGTH_M};
use ropeline_schemas::{
    Action, ActionError, ActionGrid, BinOffsets, DiscreteAction, ImageSize, PickRegion, PixelPoint,
};

use super::{SpatialConfig, SpatialLabel};

/// The classes of `action`, an action in an image of `image` pixels, for a model of `cfg`.
pub fn label_of_action(action: &Action, image: ImageSize, cfg: &SpatialConfig) -> SpatialLabel {
    let side = cfg.input_size;
    let to_input = |v: f64, extent: u32| -> u16 {
        let px = (v * f64::from(side) / f64::from(extent.max(1))).floor();
        px.clamp(0.0, f64::from(side - 1)) as u16
    };
    let p = action.pick();
    SpatialLabel {
        pick: (to_input(p.x, image.width), to_input(p.y, image.height)),
        theta_bin: bin(Action::wrap_theta(action.theta()), 0.0, TAU, cfg.theta_bins),
        length_bin: bin(action.length_m(), MIN_LENGTH_M, MAX_LENGTH_M, cfg.length_bins),
    }
}

/// The action the classes stand for in an image of `image` pixels: the pick at the picked input
/// pixel's centre, the bins' centres.
pub fn action_of_label(label: &SpatialLabel, image: ImageSize, cfg: &SpatialConfig) -> Result<Action, ActionError> {
    let side = f64::from(cfg.input_size);
    let (x, y) = (f64::from(label.pick.0) + 0.5, f64::from(label.pick.1) + 0.5);
    let pick = PixelPoint::new(x * f64::from(image.width) / side, y * f64::from(image.height) / side);
    let centre = |k: u16, lo: f64, hi: f64, bins: u32| lo + (f64::from(k) + 0.5) * (hi - lo) / f64::from(bins);
    Action::new(
        image,
        pick,
        centre(label.theta_bin, 0.0, TAU, cfg.theta_bins),
        centre(label.length_bin, MIN_LENGTH_M, MAX_LENGTH_M, cfg.length_bins),
    )
}

/// The recorded action of a shard sample, in the sample's `input_size²` image: its classes on the
/// set's pick grid over `region`, moved by its offsets inside those classes.
pub fn action_of_sample(label: &DiscreteAction, offsets: &BinOffsets, region: PickRegion, input_size: u32) -> Action {
    ActionGrid::new(ImageSize::new(input_size, input_size))
        .with_region(region)
        .decode_with_offsets(label, offsets)
}

fn bin(v: f64, lo: f64, hi: f64, bins: u32) -> u16 {
    let k = ((v - lo) / (hi - lo) * f64::from(bins)).floor();
    k.clamp(0.0, f64::from(bins - 1)) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_label_decodes_to_an_action_in_its_own_classes() {
        let cfg = SpatialConfig::standard();
        let image = ImageSize::new(240, 240);
        let action = Action::new(image, PixelPoint::new(101.3, 57.9), 1.0, 0.071).unwrap();
        let label = label_of_action(&action, image, &cfg);
        assert_eq!(label.pick, (40, 23));
        assert_eq!(label.theta_bin, (1.0 / (TAU / 72.0)) as u16);
        let back = action_of_label(&label, image, &cfg).unwrap();
        assert!((back.pick().x - 101.25).abs() < 1e-9 && (back.pick().y - 58.75).abs() < 1e-9);
        assert!((back.theta() - 1.0).abs() <= TAU / 72.0 / 2.0 + 1e-9);
        assert!((back.length_m() - 0.071).abs() <= 0.014 / 2.0 + 1e-9);
        assert_eq!(label_of_action(&back, image, &cfg), label);
    }
}
