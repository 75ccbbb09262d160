//! The network's shapes and the conditioning of its heads.

mod common;

use burn::tensor::{Device, Distribution, Tensor};
use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, THETA_BINS};
use ropeline_train::input::to_rows;
use ropeline_train::model::{InverseNet, ModelConfig};

fn max_abs_diff(a: Tensor<2>, b: Tensor<2>) -> f32 {
    let (_, _, a) = to_rows(a);
    let (_, _, b) = to_rows(b);
    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn one_hot(classes: usize, hot: &[usize], device: &Device) -> Tensor<2> {
    let mut v = vec![0f32; hot.len() * classes];
    for (r, &h) in hot.iter().enumerate() {
        v[r * classes + h] = 1.0;
    }
    Tensor::from_data(burn::tensor::TensorData::new(v, [hot.len(), classes]), device)
}

#[test]
fn heads_have_the_papers_shapes() {
    let device = Device::flex();
    device.seed(1);
    let cfg = common::tiny_model();
    let net = InverseNet::new(&cfg, &device);
    let x = || Tensor::<4>::random([3, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    let logits = net.forward_chained(x(), x());
    assert_eq!(logits.pick.dims(), [3, PICK_CLASSES as usize]);
    assert_eq!(logits.theta.dims(), [3, THETA_BINS as usize]);
    assert_eq!(logits.length.dims(), [3, LENGTH_BINS as usize]);
    assert_eq!(net.image_features(x()).dims(), [3, cfg.feature_dim]);
}

#[test]
fn presets_fit_their_inputs() {
    for cfg in [ModelConfig::cpu(), ModelConfig::paper()] {
        assert!(cfg.final_map_side().is_some(), "{}", cfg.name);
        assert!(cfg.forward_macs_per_pair() > 1_000_000, "{}", cfg.name);
    }
    // AlexNet on 227×227: 55 → 27 → 27 → 13 → 13 → 13 → 6 → 6.
    assert_eq!(ModelConfig::paper().final_map_side(), Some(6));
    let too_small = ModelConfig {
        input_size: 4,
        ..ModelConfig::paper()
    };
    assert_eq!(too_small.final_map_side(), None);
}

#[test]
fn later_inputs_never_change_earlier_heads_and_the_pick_conditions_the_direction() {
    let device = Device::flex();
    device.seed(2);
    let net = InverseNet::new(&common::tiny_model(), &device);
    let before = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    let after = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    let joint = net.joint_features(before, after);
    let pick_logits = net.pick_logits(joint.clone());

    let (p1, p2) = (one_hot(400, &[3, 3], &device), one_hot(400, &[250, 250], &device));
    let (t1, t2) = (one_hot(36, &[0, 0], &device), one_hot(36, &[20, 20], &device));
    // The pick head sees only the joint feature: evaluating the later heads changes nothing.
    let _ = net.length_logits(joint.clone(), p2.clone(), t2.clone());
    assert_eq!(max_abs_diff(net.pick_logits(joint.clone()), pick_logits), 0.0);

    // The one-hot pick moves the direction logits; the direction does not depend on θ's one-hot.
    let theta_a = net.theta_logits(joint.clone(), p1.clone());
    let theta_b = net.theta_logits(joint.clone(), p2.clone());
    assert!(max_abs_diff(theta_a.clone(), theta_b) > 1e-4);
    assert_eq!(max_abs_diff(net.theta_logits(joint.clone(), p1.clone()), theta_a), 0.0);

    // The length head sees both the pick and the direction.
    let l = net.length_logits(joint.clone(), p1.clone(), t1.clone());
    assert!(max_abs_diff(l.clone(), net.length_logits(joint.clone(), p2, t1.clone())) > 1e-4);
    assert!(max_abs_diff(l, net.length_logits(joint, p1, t2)) > 1e-4);
}

#[test]
fn the_two_streams_share_their_weights() {
    let device = Device::flex();
    device.seed(3);
    let net = InverseNet::new(&common::tiny_model(), &device);
    let a = Tensor::<4>::random([1, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    let b = Tensor::<4>::random([1, 3, 32, 32], Distribution::Uniform(-0.5, 0.5), &device);
    // The feature of an image is the same whichever side of the pair it is on.
    let fa = net.image_features(a.clone());
    let both = net.image_features(Tensor::cat(vec![b, a], 0)).narrow(0, 1, 1);
    assert!(max_abs_diff(fa, both) < 1e-5);
}
