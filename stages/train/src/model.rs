//! The paper's Siamese inverse model (Section IV-B): two convolutional streams with tied weights
//! map the image before and the image after an action to a 200-d feature each; the joint feature
//! goes through F200-F200 and three heads predict the pick cell (400 classes), the direction (36
//! bins, conditioned on the one-hot pick) and the length (10 bins, conditioned on the one-hot pick
//! and direction). ELU after every layer but the outputs.
//!
//! Training conditions the later heads on the *true* earlier bins ([`InverseNet::forward_teacher`]);
//! inference chains the argmaxes ([`InverseNet::forward_chained`]).
//!
//! With [`ModelConfig::bin_offsets`] (not in the paper) the network also regresses where inside
//! the chosen bins the action lies ([`ropeline_schemas::BinOffsets`]): per head, a linear layer
//! fed the joint feature, the earlier one-hot classes and the head's own chosen class
//! ([`OffsetHeads`]). The classes stay the paper's; the offsets recover what the 12-px cells and
//! 10° bins lose where the images show it.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig2d};
use burn::optim::GradientsParams;
use burn::tensor::activation::elu;
use burn::tensor::{Device, Int, Tensor, TensorData};
use ropeline_schemas::PickRegion;
use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, THETA_BINS};
use serde::{Deserialize, Serialize};

use crate::conv_stack::{ConvStack, LayerParams, LayerShape, Tape};

/// ELU's α, as in the paper's reference implementation.
const ELU_ALPHA: f64 = 1.0;

/// One convolution of a stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvSpec {
    pub channels: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    /// A 3×3, stride-2 max-pool after the activation (AlexNet's pools).
    #[serde(default)]
    pub max_pool: bool,
}

impl ConvSpec {
    /// A convolution with no pool after it.
    pub const fn new(channels: usize, kernel: usize, stride: usize, padding: usize) -> Self {
        Self {
            channels,
            kernel,
            stride,
            padding,
            max_pool: false,
        }
    }

    /// The same convolution followed by AlexNet's 3×3, stride-2 max-pool.
    pub const fn pooled(self) -> Self {
        Self { max_pool: true, ..self }
    }
}

/// The shape of the network: input side, the stream's convolutions and the feature sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// `cpu` or `paper` (names a preset; the fields below are what counts).
    pub name: String,
    /// Images are resized to `input_size × input_size` RGB before the stream.
    pub input_size: u32,
    pub convs: Vec<ConvSpec>,
    /// Each stream's output feature (the paper's 200).
    pub feature_dim: usize,
    /// Width of the joint F-F layers and of the heads' hidden layers (the paper's 200).
    pub hidden_dim: usize,
    /// Also regress each action's offsets inside its bins (see the module's doc). Off in both
    /// presets; absent from the configuration of a model trained without them.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bin_offsets: bool,
    /// What the pick classes are cells of: the training shards' region, set by the trainer.
    /// Absent (the whole image, the paper's grid) in models trained before regions existed.
    #[serde(default, skip_serializing_if = "PickRegion::is_whole_image")]
    pub pick_region: PickRegion,
}

impl ModelConfig {
    /// The default sized for a 2-core CPU: 64×64 input and four strided convolutions.
    pub fn cpu() -> Self {
        let c = ConvSpec::new;
        Self {
            name: "cpu".into(),
            input_size: 64,
            convs: vec![c(32, 5, 2, 2), c(64, 3, 2, 1), c(64, 3, 2, 1), c(128, 3, 2, 1)],
            feature_dim: 200,
            hidden_dim: 200,
            bin_offsets: false,
            pick_region: PickRegion::WHOLE_IMAGE,
        }
    }

    /// The paper's AlexNet-like stream, C96-C256-C384-C384-C256-C200, on 227×227 images.
    pub fn paper() -> Self {
        let c = ConvSpec::new;
        Self {
            name: "paper".into(),
            input_size: 227,
            convs: vec![
                c(96, 11, 4, 0).pooled(),
                c(256, 5, 1, 2).pooled(),
                c(384, 3, 1, 1),
                c(384, 3, 1, 1),
                c(256, 3, 1, 1).pooled(),
                c(200, 3, 1, 1),
            ],
            feature_dim: 200,
            hidden_dim: 200,
            bin_offsets: false,
            pick_region: PickRegion::WHOLE_IMAGE,
        }
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cpu" => Some(Self::cpu()),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// Side of the last convolution's output map, or `None` when the input is too small.
    pub fn final_map_side(&self) -> Option<usize> {
        let mut side = self.input_size as usize;
        for c in &self.convs {
            let padded = side + 2 * c.padding;
            if padded < c.kernel || c.stride == 0 {
                return None;
            }
            side = (padded - c.kernel) / c.stride + 1;
            if c.max_pool {
                side = side.checked_sub(3)? / 2 + 1;
            }
        }
        (side > 0).then_some(side)
    }

    /// Multiply-accumulates of one forward pass of one pair, for the benchmark's GFLOP/s.
    pub fn forward_macs_per_pair(&self) -> u64 {
        let mut side = self.input_size as u64;
        let mut cin = 3u64;
        let mut stream = 0u64;
        for c in &self.convs {
            side = (side + 2 * c.padding as u64 - c.kernel as u64) / c.stride as u64 + 1;
            stream += side * side * c.channels as u64 * (c.kernel * c.kernel) as u64 * cin;
            if c.max_pool {
                side = (side - 3) / 2 + 1;
            }
            cin = c.channels as u64;
        }
        stream += side * side * cin * self.feature_dim as u64;
        let (f, h) = (self.feature_dim as u64, self.hidden_dim as u64);
        let (p, t, l) = (PICK_CLASSES as u64, THETA_BINS as u64, LENGTH_BINS as u64);
        let joint = 2 * f * h + h * h;
        let heads = h * p + (h + p) * h + h * t + (h + p + t) * h + h * l;
        let offsets = if self.bin_offsets {
            (h + p) * 2 + (h + p + t) + (h + p + t + l)
        } else {
            0
        };
        2 * stream + joint + heads + offsets
    }
}

/// One image → its feature.
#[derive(Module, Debug)]
pub struct Stream {
    convs: Vec<Conv2d>,
    pools: Vec<Option<MaxPool2d>>,
    fc: Linear,
}

impl Stream {
    fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let mut cin = 3;
        let mut convs = Vec::new();
        let mut pools = Vec::new();
        for c in &cfg.convs {
            let p = c.padding;
            convs.push(
                Conv2dConfig::new([cin, c.channels], [c.kernel, c.kernel])
                    .with_stride([c.stride, c.stride])
                    .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                    .init(device),
            );
            pools.push(
                c.max_pool
                    .then(|| MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).init()),
            );
            cin = c.channels;
        }
        let side = cfg.final_map_side().unwrap_or(1);
        let fc = LinearConfig::new(side * side * cin, cfg.feature_dim).init(device);
        Self { convs, pools, fc }
    }

    /// `[batch, 3, side, side]` → `[batch, feature_dim]`, without a tape (inference).
    fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        self.forward_taped(x, false).0
    }

    /// The features, and the convolutions' tape when `train` and the stream is trainable.
    ///
    /// The convolutions run in [`ConvStack`]; an input the stack cannot take (another side than
    /// the model was built for) goes through burn's `Conv2d` instead, autodiff and all.
    fn forward_taped(&self, x: Tensor<4>, train: bool) -> (Tensor<2>, Option<ConvTape>) {
        let [images, _, side, _] = x.dims();
        let Some(stack) = self.conv_stack(side) else {
            return (self.forward_reference(x), None);
        };
        let keep_tape = train && self.convs.iter().all(|c| c.weight.is_require_grad());
        let device = x.device();
        let input = to_f32_vec(x.into_data());
        let Ok((maps, tape)) = stack.forward(images, &input, keep_tape) else {
            let x = Tensor::<4>::from_data(TensorData::new(input, [images, 3, side, side]), &device);
            return (self.forward_reference(x), None);
        };
        let width = stack.output_len();
        let maps = Tensor::<2>::from_data(TensorData::new(maps, [images, width]), &device);
        let maps = if keep_tape { maps.require_grad() } else { maps };
        let features = elu(self.fc.forward(maps.clone()), ELU_ALPHA);
        let tape = tape.map(|tape| ConvTape { stack, tape, maps });
        (features, tape)
    }

    /// The same function through burn's `Conv2d` and `MaxPool2d` modules: the reference the
    /// [`ConvStack`] is tested against, and the path for inputs it does not take.
    pub fn forward_reference(&self, mut x: Tensor<4>) -> Tensor<2> {
        for (conv, pool) in self.convs.iter().zip(&self.pools) {
            x = elu(conv.forward(x), ELU_ALPHA);
            if let Some(pool) = pool {
                x = pool.forward(x);
            }
        }
        elu(self.fc.forward(x.flatten(1, 3)), ELU_ALPHA)
    }

    /// The convolutions as a [`ConvStack`] for `side × side` inputs with the current weights, or
    /// `None` where a layer is not one the stack runs (asymmetric padding, dilation, groups).
    fn conv_stack(&self, side: usize) -> Option<ConvStack> {
        let mut shapes = Vec::with_capacity(self.convs.len());
        let mut params = Vec::with_capacity(self.convs.len());
        let mut side_in = side;
        for (conv, pool) in self.convs.iter().zip(&self.pools) {
            let [cout, cin, ky, kx] = conv.weight.dims();
            let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding else {
                return None;
            };
            let symmetric = [left, bottom, right].iter().all(|&p| p == top);
            let plain = conv.stride[0] == conv.stride[1] && conv.dilation == [1, 1] && conv.groups == 1;
            let pool_ok = pool.as_ref().is_none_or(is_alexnet_pool);
            if ky != kx || !symmetric || !plain || !pool_ok {
                return None;
            }
            let shape = LayerShape {
                cin,
                cout,
                kernel: ky,
                stride: conv.stride[0],
                padding: top,
                side_in,
                max_pool: pool.is_some(),
            };
            if side_in + 2 * top < ky || (shape.max_pool && shape.side_conv() < 3) {
                return None;
            }
            side_in = shape.side_out();
            shapes.push(shape);
            params.push(LayerParams {
                weight: to_f32_vec(conv.weight.val().into_data()),
                bias: conv
                    .bias
                    .as_ref()
                    .map_or_else(|| vec![0.0; cout], |b| to_f32_vec(b.val().into_data())),
            });
        }
        ConvStack::new(&shapes, &params).ok()
    }
}

/// Each row's argmax over `classes` logits as a one-hot row.
fn argmax_one_hot(logits: &Tensor<2>, classes: u32) -> Tensor<2> {
    logits
        .clone()
        .argmax(1)
        .squeeze_dim::<1>(1)
        .one_hot::<2>(classes as usize)
        .float()
}

/// burn's pool as the stack runs it: 3×3, stride 2, no padding, floor.
fn is_alexnet_pool(pool: &MaxPool2d) -> bool {
    pool.kernel_size == [3, 3]
        && pool.stride == [2, 2]
        && pool.dilation == [1, 1]
        && !pool.ceil_mode
        && matches!(
            pool.padding,
            PaddingConfig2d::Valid | PaddingConfig2d::Explicit(0, 0, 0, 0)
        )
}

fn to_f32_vec(data: TensorData) -> Vec<f32> {
    data.convert::<f32>().try_into_vec::<f32>().unwrap_or_default()
}

/// The stream convolutions' part of a training step's backward pass: their output entered
/// burn's graph as a leaf (`maps`), so burn stops there and [`ConvStack::backward`] goes on.
#[derive(Debug)]
struct ConvTape {
    stack: ConvStack,
    tape: Tape,
    maps: Tensor<2>,
}

/// What a training forward pass leaves for [`StreamTape::gradients`].
#[derive(Debug)]
pub struct StreamTape {
    conv: Option<ConvTape>,
}

impl StreamTape {
    /// Every trainable parameter's gradient of `loss`: burn's autodiff down to the stream's
    /// convolutions, then the convolutions' own backward pass.
    pub fn gradients(
        self,
        loss: Tensor<1>,
        net: &InverseNet,
    ) -> Result<GradientsParams, crate::conv_stack::StackError> {
        let mut grads = loss.backward();
        let mut params = GradientsParams::from_module(&mut grads, net);
        let Some(ConvTape { stack, tape, maps }) = self.conv else {
            return Ok(params);
        };
        let Some(grad_maps) = maps.grad(&grads) else {
            return Ok(params);
        };
        let device = grad_maps.device();
        let layer_grads = stack.backward(tape, &to_f32_vec(grad_maps.into_data()))?;
        for (conv, g) in net.stream.convs.iter().zip(layer_grads) {
            params.register(
                conv.weight.id,
                Tensor::<4>::from_data(TensorData::new(g.weight, conv.weight.dims()), &device),
            );
            if let Some(bias) = &conv.bias {
                params.register(
                    bias.id,
                    Tensor::<1>::from_data(TensorData::new(g.bias, bias.dims()), &device),
                );
            }
        }
        Ok(params)
    }
}

/// A head with one hidden layer.
#[derive(Module, Debug)]
pub struct Head {
    hidden: Linear,
    out: Linear,
}

impl Head {
    fn new(input: usize, hidden: usize, classes: usize, device: &Device) -> Self {
        Self {
            hidden: LinearConfig::new(input, hidden).init(device),
            out: LinearConfig::new(hidden, classes).init(device),
        }
    }

    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.out.forward(elu(self.hidden.forward(x), ELU_ALPHA))
    }
}

/// The three heads' logits for a batch, and the chosen classes' offsets where the model has them.
#[derive(Debug, Clone)]
pub struct Logits {
    /// `[batch, 400]`
    pub pick: Tensor<2>,
    /// `[batch, 36]`
    pub theta: Tensor<2>,
    /// `[batch, 10]`
    pub length: Tensor<2>,
    /// `[batch, 4]`: pick x, pick y (cells), θ and length (bins) inside the classes the offsets
    /// were given (the true ones in training, the argmaxes in inference).
    pub offsets: Option<Tensor<2>>,
}

/// The offset regressions: one linear layer per head, fed what that head's classifier is fed and
/// the one-hot class whose offset it gives. Every weight starts at zero, so an untrained model
/// decodes at the bins' centres as a model without offsets does, and moves off them only as far
/// as training finds it pays. (A first design, an output per class with 800 pick outputs, did
/// worse than the centres on validation from the first epoch at 3K pairs; docs/training.md.)
#[derive(Module, Debug)]
pub struct OffsetHeads {
    pick: Linear,
    theta: Linear,
    length: Linear,
}

impl OffsetHeads {
    fn new(h: usize, device: &Device) -> Self {
        let (p, t, l) = (PICK_CLASSES as usize, THETA_BINS as usize, LENGTH_BINS as usize);
        let zero = |input, output| {
            LinearConfig::new(input, output)
                .with_initializer(Initializer::Zeros)
                .init(device)
        };
        Self {
            pick: zero(h + p, 2),
            theta: zero(h + p + t, 1),
            length: zero(h + p + t + l, 1),
        }
    }
}

/// The true classes a training pass conditions on, `[batch]` each.
#[derive(Debug, Clone)]
pub struct TeacherLabels {
    pub pick: Tensor<1, Int>,
    pub theta: Tensor<1, Int>,
    /// Used by the offset heads only.
    pub length: Tensor<1, Int>,
}

/// The Siamese inverse model.
#[derive(Module, Debug)]
pub struct InverseNet {
    /// Shared by both images: the tied weights.
    stream: Stream,
    joint1: Linear,
    joint2: Linear,
    pick: Linear,
    theta: Head,
    length: Head,
    /// Present when [`ModelConfig::bin_offsets`].
    offsets: Option<OffsetHeads>,
}

impl InverseNet {
    /// A freshly initialised network; seed the device first for reproducible weights.
    pub fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let (f, h) = (cfg.feature_dim, cfg.hidden_dim);
        let (p, t, l) = (PICK_CLASSES as usize, THETA_BINS as usize, LENGTH_BINS as usize);
        Self {
            stream: Stream::new(cfg, device),
            joint1: LinearConfig::new(2 * f, h).init(device),
            joint2: LinearConfig::new(h, h).init(device),
            pick: LinearConfig::new(h, p).init(device),
            theta: Head::new(h + p, h, t, device),
            length: Head::new(h + p + t, h, l, device),
            offsets: cfg.bin_offsets.then(|| OffsetHeads::new(h, device)),
        }
    }

    /// Whether the network regresses bin offsets.
    pub fn has_offsets(&self) -> bool {
        self.offsets.is_some()
    }

    /// The offsets (`[batch, 4]`) inside the classes the one-hot rows give, from the joint
    /// feature; `None` without offset heads.
    pub fn class_offsets(
        &self,
        joint: Tensor<2>,
        pick_one_hot: Tensor<2>,
        theta_one_hot: Tensor<2>,
        length_one_hot: Tensor<2>,
    ) -> Option<Tensor<2>> {
        let heads = self.offsets.as_ref()?;
        let with_pick = Tensor::cat(vec![joint, pick_one_hot], 1);
        let with_theta = Tensor::cat(vec![with_pick.clone(), theta_one_hot], 1);
        let with_length = Tensor::cat(vec![with_theta.clone(), length_one_hot], 1);
        Some(Tensor::cat(
            vec![
                heads.pick.forward(with_pick),
                heads.theta.forward(with_theta),
                heads.length.forward(with_length),
            ],
            1,
        ))
    }

    /// The joint feature of a batch of (before, after) pairs, each `[batch, 3, side, side]`.
    pub fn joint_features(&self, before: Tensor<4>, after: Tensor<4>) -> Tensor<2> {
        self.joint_features_taped(before, after, false).0
    }

    fn joint_features_taped(&self, before: Tensor<4>, after: Tensor<4>, train: bool) -> (Tensor<2>, StreamTape) {
        let batch = before.dims()[0];
        // One pass of the stream over both images keeps the weights tied by construction.
        let (both, conv) = self.stream.forward_taped(Tensor::cat(vec![before, after], 0), train);
        let a = both.clone().narrow(0, 0, batch);
        let b = both.narrow(0, batch, batch);
        (self.joint_only(a, b), StreamTape { conv })
    }

    /// The joint feature through burn's own convolution modules ([`Stream::forward_reference`]).
    pub fn joint_features_reference(&self, before: Tensor<4>, after: Tensor<4>) -> Tensor<2> {
        let batch = before.dims()[0];
        let both = self.stream.forward_reference(Tensor::cat(vec![before, after], 0));
        let a = both.clone().narrow(0, 0, batch);
        let b = both.narrow(0, batch, batch);
        self.joint_only(a, b)
    }

    /// Each image's 200-d stream feature, `[batch, feature_dim]` (the report's t-SNE embeds these).
    pub fn image_features(&self, images: Tensor<4>) -> Tensor<2> {
        self.stream.forward(images)
    }

    fn joint_only(&self, a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
        let x = elu(self.joint1.forward(Tensor::cat(vec![a, b], 1)), ELU_ALPHA);
        elu(self.joint2.forward(x), ELU_ALPHA)
    }

    /// Pick logits from the joint feature.
    pub fn pick_logits(&self, joint: Tensor<2>) -> Tensor<2> {
        self.pick.forward(joint)
    }

    /// Direction logits given the joint feature and a one-hot pick `[batch, 400]`.
    pub fn theta_logits(&self, joint: Tensor<2>, pick_one_hot: Tensor<2>) -> Tensor<2> {
        self.theta.forward(Tensor::cat(vec![joint, pick_one_hot], 1))
    }

    /// Length logits given the joint feature, a one-hot pick and a one-hot direction.
    pub fn length_logits(&self, joint: Tensor<2>, pick_one_hot: Tensor<2>, theta_one_hot: Tensor<2>) -> Tensor<2> {
        self.length
            .forward(Tensor::cat(vec![joint, pick_one_hot, theta_one_hot], 1))
    }

    /// Training: the later heads see the true earlier bins. The gradients of a loss of these
    /// logits come from [`StreamTape::gradients`], not from `loss.backward()` alone, which would
    /// miss the stream's convolutions.
    pub fn forward_teacher(&self, before: Tensor<4>, after: Tensor<4>, labels: TeacherLabels) -> (Logits, StreamTape) {
        let (joint, tape) = self.joint_features_taped(before, after, true);
        (self.teacher_heads(joint, labels), tape)
    }

    /// [`Self::forward_teacher`] through burn's own convolution modules: `loss.backward()` alone
    /// gives every gradient. The reference the fast path is tested against.
    pub fn forward_teacher_reference(&self, before: Tensor<4>, after: Tensor<4>, labels: TeacherLabels) -> Logits {
        let joint = self.joint_features_reference(before, after);
        self.teacher_heads(joint, labels)
    }

    fn teacher_heads(&self, joint: Tensor<2>, labels: TeacherLabels) -> Logits {
        let pick_oh = labels.pick.one_hot::<2>(PICK_CLASSES as usize).float();
        let theta_oh = labels.theta.one_hot::<2>(THETA_BINS as usize).float();
        let length_oh = labels.length.one_hot::<2>(LENGTH_BINS as usize).float();
        Logits {
            pick: self.pick_logits(joint.clone()),
            theta: self.theta_logits(joint.clone(), pick_oh.clone()),
            length: self.length_logits(joint.clone(), pick_oh.clone(), theta_oh.clone()),
            offsets: self.class_offsets(joint, pick_oh, theta_oh, length_oh),
        }
    }

    /// Inference: each later head sees the argmax of the earlier ones.
    pub fn forward_chained(&self, before: Tensor<4>, after: Tensor<4>) -> Logits {
        let joint = self.joint_features(before, after);
        let pick = self.pick_logits(joint.clone());
        let pick_oh = argmax_one_hot(&pick, PICK_CLASSES);
        let theta = self.theta_logits(joint.clone(), pick_oh.clone());
        let theta_oh = argmax_one_hot(&theta, THETA_BINS);
        let length = self.length_logits(joint.clone(), pick_oh.clone(), theta_oh.clone());
        let offsets = if self.has_offsets() {
            let length_oh = argmax_one_hot(&length, LENGTH_BINS);
            self.class_offsets(joint, pick_oh, theta_oh, length_oh)
        } else {
            None
        };
        Logits {
            pick,
            theta,
            length,
            offsets,
        }
    }

    /// Freezes (or thaws) the streams, for the first steps after starting from supplied weights.
    pub fn set_stream_trainable(mut self, trainable: bool) -> Self {
        self.stream = self.stream.set_require_grad(trainable);
        self
    }
}

#[cfg(test)]
mod conv_stack_tests {
    //! The fast path ([`ConvStack`]) against burn's own modules: the same features, and the same
    //! gradient for every parameter, on the `cpu` preset and on a pooled stream like the paper's.
    use burn::nn::loss::CrossEntropyLossConfig;
    use burn::tensor::Distribution;

    use super::*;

    fn pooled() -> ModelConfig {
        let c = ConvSpec::new;
        ModelConfig {
            name: "pooled".into(),
            input_size: 27,
            convs: vec![c(6, 5, 2, 1).pooled(), c(8, 3, 1, 1)],
            feature_dim: 16,
            hidden_dim: 24,
            bin_offsets: false,
            pick_region: PickRegion::WHOLE_IMAGE,
        }
    }

    fn values(t: Tensor<2>) -> Vec<f32> {
        to_f32_vec(t.into_data())
    }

    fn assert_close(what: &str, fast: &[f32], reference: &[f32]) {
        assert_eq!(fast.len(), reference.len(), "{what}: lengths differ");
        let scale = reference.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = fast
            .iter()
            .zip(reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            worst <= 1e-4 * scale,
            "{what}: fast and reference differ by {worst} (largest value {scale})"
        );
        assert!(scale > 1e-6, "{what}: all zero, the comparison says nothing");
    }

    fn images(cfg: &ModelConfig, batch: usize, device: &Device) -> Tensor<4> {
        let side = cfg.input_size as usize;
        Tensor::<4>::random([batch, 3, side, side], Distribution::Uniform(-0.5, 0.5), device)
    }

    #[test]
    fn the_stack_gives_burns_features() {
        let device = Device::flex();
        for cfg in [ModelConfig::cpu(), pooled()] {
            device.seed(3);
            let net = InverseNet::new(&cfg, &device);
            assert!(
                net.stream.conv_stack(cfg.input_size as usize).is_some(),
                "{}: not on the fast path",
                cfg.name
            );
            let x = images(&cfg, 5, &device);
            let fast = values(net.image_features(x.clone()));
            let reference = values(net.stream.forward_reference(x));
            assert_close(&cfg.name, &fast, &reference);
        }
    }

    #[test]
    fn the_stack_gives_burns_gradients_for_every_parameter() {
        let device = Device::flex().autodiff();
        for cfg in [ModelConfig::cpu(), pooled()] {
            device.seed(5);
            let net = InverseNet::new(&cfg, &device);
            let batch = 4;
            let (b, a) = (images(&cfg, batch, &device), images(&cfg, batch, &device));
            let ints = |k: i64| {
                Tensor::<1, Int>::from_data(
                    TensorData::new((0..batch as i64).map(|i| (i * 7) % k).collect(), [batch]),
                    &device,
                )
            };
            let (pick, theta, length) = (ints(400), ints(36), ints(10));
            let loss_fn = CrossEntropyLossConfig::new().init(&device);
            let loss_of = |l: Logits| {
                loss_fn.forward(l.pick, pick.clone())
                    + loss_fn.forward(l.theta, theta.clone())
                    + loss_fn.forward(l.length, length.clone())
            };

            let labels = TeacherLabels {
                pick: pick.clone(),
                theta: theta.clone(),
                length: length.clone(),
            };
            let (logits, tape) = net.forward_teacher(b.clone(), a.clone(), labels.clone());
            assert!(tape.conv.is_some(), "{}: training did not take the fast path", cfg.name);
            let fast = tape.gradients(loss_of(logits), &net).unwrap();
            let logits = net.forward_teacher_reference(b, a, labels);
            let reference = GradientsParams::from_grads(loss_of(logits).backward(), &net);

            for (i, conv) in net.stream.convs.iter().enumerate() {
                let (f, r) = (
                    fast.get::<4>(conv.weight.id).unwrap(),
                    reference.get::<4>(conv.weight.id).unwrap(),
                );
                assert_close(
                    &format!("{} conv {i} weight", cfg.name),
                    &to_f32_vec(f.into_data()),
                    &to_f32_vec(r.into_data()),
                );
                let bias = conv.bias.as_ref().unwrap();
                let (f, r) = (fast.get::<1>(bias.id).unwrap(), reference.get::<1>(bias.id).unwrap());
                assert_close(
                    &format!("{} conv {i} bias", cfg.name),
                    &to_f32_vec(f.into_data()),
                    &to_f32_vec(r.into_data()),
                );
            }
            for (name, linear) in [
                ("stream fc", &net.stream.fc),
                ("joint1", &net.joint1),
                ("pick", &net.pick),
            ] {
                let (f, r) = (
                    fast.get::<2>(linear.weight.id).unwrap(),
                    reference.get::<2>(linear.weight.id).unwrap(),
                );
                assert_close(&format!("{} {name}", cfg.name), &values(f), &values(r));
            }
            assert_eq!(
                fast.len(),
                reference.len(),
                "{}: not every parameter has a gradient",
                cfg.name
            );
        }
    }

    #[test]
    fn a_frozen_stream_gets_no_convolution_gradients() {
        let device = Device::flex().autodiff();
        let cfg = ModelConfig::cpu();
        device.seed(1);
        let net = InverseNet::new(&cfg, &device).set_stream_trainable(false);
        let (b, a) = (images(&cfg, 2, &device), images(&cfg, 2, &device));
        let zeros = Tensor::<1, Int>::zeros([2], &device);
        let labels = TeacherLabels {
            pick: zeros.clone(),
            theta: zeros.clone(),
            length: zeros.clone(),
        };
        let (logits, tape) = net.forward_teacher(b, a, labels);
        assert!(tape.conv.is_none());
        let loss = CrossEntropyLossConfig::new().init(&device).forward(logits.pick, zeros);
        let grads = tape.gradients(loss, &net).unwrap();
        assert!(grads.get::<4>(net.stream.convs[0].weight.id).is_none());
        assert!(grads.get::<2>(net.pick.weight.id).is_some());
    }
}
