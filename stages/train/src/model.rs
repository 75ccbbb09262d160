//! The paper's Siamese inverse model (Section IV-B): two convolutional streams with tied weights
//! map the image before and the image after an action to a 200-d feature each; the joint feature
//! goes through F200-F200 and three heads predict the pick cell (400 classes), the direction (36
//! bins, conditioned on the one-hot pick) and the length (10 bins, conditioned on the one-hot pick
//! and direction). ELU after every layer but the outputs.
//!
//! Training conditions the later heads on the *true* earlier bins ([`InverseNet::forward_teacher`]);
//! inference chains the argmaxes ([`InverseNet::forward_chained`]).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::elu;
use burn::tensor::{Device, Int, Tensor};
use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, THETA_BINS};
use serde::{Deserialize, Serialize};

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
        2 * stream + joint + heads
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

    /// `[batch, 3, side, side]` → `[batch, feature_dim]`.
    fn forward(&self, mut x: Tensor<4>) -> Tensor<2> {
        for (conv, pool) in self.convs.iter().zip(&self.pools) {
            x = elu(conv.forward(x), ELU_ALPHA);
            if let Some(pool) = pool {
                x = pool.forward(x);
            }
        }
        elu(self.fc.forward(x.flatten(1, 3)), ELU_ALPHA)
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

/// The three heads' logits for a batch.
#[derive(Debug, Clone)]
pub struct Logits {
    /// `[batch, 400]`
    pub pick: Tensor<2>,
    /// `[batch, 36]`
    pub theta: Tensor<2>,
    /// `[batch, 10]`
    pub length: Tensor<2>,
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
        }
    }

    /// The joint feature of a batch of (before, after) pairs, each `[batch, 3, side, side]`.
    pub fn joint_features(&self, before: Tensor<4>, after: Tensor<4>) -> Tensor<2> {
        let batch = before.dims()[0];
        // One pass of the stream over both images keeps the weights tied by construction.
        let both = self.stream.forward(Tensor::cat(vec![before, after], 0));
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

    /// Training: the later heads see the true earlier bins.
    pub fn forward_teacher(
        &self,
        before: Tensor<4>,
        after: Tensor<4>,
        pick: Tensor<1, Int>,
        theta: Tensor<1, Int>,
    ) -> Logits {
        let joint = self.joint_features(before, after);
        let pick_oh = pick.one_hot::<2>(PICK_CLASSES as usize).float();
        let theta_oh = theta.one_hot::<2>(THETA_BINS as usize).float();
        Logits {
            pick: self.pick_logits(joint.clone()),
            theta: self.theta_logits(joint.clone(), pick_oh.clone()),
            length: self.length_logits(joint, pick_oh, theta_oh),
        }
    }

    /// Inference: each later head sees the argmax of the earlier ones.
    pub fn forward_chained(&self, before: Tensor<4>, after: Tensor<4>) -> Logits {
        let joint = self.joint_features(before, after);
        let pick = self.pick_logits(joint.clone());
        let pick_oh = pick
            .clone()
            .argmax(1)
            .squeeze_dim::<1>(1)
            .one_hot::<2>(PICK_CLASSES as usize)
            .float();
        let theta = self.theta_logits(joint.clone(), pick_oh.clone());
        let theta_oh = theta
            .clone()
            .argmax(1)
            .squeeze_dim::<1>(1)
            .one_hot::<2>(THETA_BINS as usize)
            .float();
        let length = self.length_logits(joint, pick_oh, theta_oh);
        Logits { pick, theta, length }
    }

    /// Freezes (or thaws) the streams, for the first steps after starting from supplied weights.
    pub fn set_stream_trainable(mut self, trainable: bool) -> Self {
        self.stream = self.stream.set_require_grad(trainable);
        self
    }
}
