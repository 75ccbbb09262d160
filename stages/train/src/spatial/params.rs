//! The spatial model's parameters (and, in the same shape, their gradients and Adam's moments),
//! seeded initialisation and Adam.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::SpatialConfig;
use super::dense::Dense;
use crate::conv_stack::{LayerParams, LayerShape};

/// Every trainable value of a [`SpatialNet`](super::SpatialNet). Convolution weights are in
/// burn's `[cout][cin][ky][kx]` layout.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialParams {
    pub encoder: Vec<LayerParams>,
    pub decoder: Vec<LayerParams>,
    /// Full-resolution decoder channels → the pick logit of the pixel.
    pub pick: Dense,
    /// The hypercolumn at the pick → the place head's hidden layer.
    pub hidden: Dense,
    /// Hidden → direction logits.
    pub theta: Dense,
    /// Hidden and the one-hot direction → length logits.
    pub length: Dense,
}

/// The convolution shapes of a configuration: the encoder's, then the decoder's, per scale.
pub fn layer_shapes(cfg: &SpatialConfig) -> (Vec<LayerShape>, Vec<LayerShape>) {
    let n = cfg.scales();
    let conv = |cin, cout, stride, side_in| LayerShape {
        cin,
        cout,
        kernel: 3,
        stride,
        padding: 1,
        side_in,
        max_pool: false,
    };
    let encoder = (0..n)
        .map(|s| match s {
            0 => conv(3, cfg.encoder[0], 1, cfg.side(0)),
            _ => conv(cfg.encoder[s - 1], cfg.encoder[s], 2, cfg.side(s - 1)),
        })
        .collect();
    let decoder = (0..n)
        .map(|s| {
            let from_below = if s + 1 < n { cfg.decoder[s + 1] } else { 0 };
            conv(from_below + 2 * cfg.encoder[s], cfg.decoder[s], 1, cfg.side(s))
        })
        .collect();
    (encoder, decoder)
}

impl SpatialParams {
    /// Weights drawn uniformly with variance 1/fan-in from `seed`, biases zero.
    pub fn init(cfg: &SpatialConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = |n: usize, fan_in: usize| -> Vec<f32> {
            let a = (3.0 / fan_in.max(1) as f64).sqrt() as f32;
            (0..n).map(|_| rng.random_range(-a..a)).collect()
        };
        let (enc, dec) = layer_shapes(cfg);
        let mut conv = |s: &LayerShape| LayerParams {
            weight: uniform(s.cout * s.cin * 9, s.cin * 9),
            bias: vec![0.0; s.cout],
        };
        let encoder = enc.iter().map(&mut conv).collect();
        let decoder = dec.iter().map(&mut conv).collect();
        let (h, t, l) = (cfg.hidden_dim, cfg.theta_bins as usize, cfg.length_bins as usize);
        let mut dense = |inputs: usize, outputs: usize| Dense {
            inputs,
            outputs,
            weight: uniform(inputs * outputs, inputs),
            bias: vec![0.0; outputs],
        };
        Self {
            encoder,
            decoder,
            pick: dense(cfg.decoder[0], 1),
            hidden: dense(cfg.hypercolumn_len(), h),
            theta: dense(h, t),
            length: dense(h + t, l),
        }
    }

    /// No tensors at all (a placeholder that is replaced before use).
    fn zeros_like_empty() -> Self {
        let empty = Dense::zeros(0, 0);
        Self {
            encoder: Vec::new(),
            decoder: Vec::new(),
            pick: empty.clone(),
            hidden: empty.clone(),
            theta: empty.clone(),
            length: empty,
        }
    }

    /// The same shapes, every value zero.
    pub fn zeros_like(&self) -> Self {
        let mut z = self.clone();
        for t in z.tensors_mut() {
            t.fill(0.0);
        }
        z
    }

    /// Every tensor, in a fixed order (the order of the weights file and of Adam's state).
    pub fn tensors_mut(&mut self) -> Vec<&mut Vec<f32>> {
        let mut out = Vec::new();
        for p in self.encoder.iter_mut().chain(self.decoder.iter_mut()) {
            out.push(&mut p.weight);
            out.push(&mut p.bias);
        }
        for d in [&mut self.pick, &mut self.hidden, &mut self.theta, &mut self.length] {
            out.push(&mut d.weight);
            out.push(&mut d.bias);
        }
        out
    }

    /// Every tensor with its name and shape, in the order of [`Self::tensors_mut`]: a convolution's
    /// weight is `[cout, cin, 3, 3]`, a dense layer's `[inputs, outputs]`.
    pub fn named(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        for (part, layers) in [("encoder", &self.encoder), ("decoder", &self.decoder)] {
            for (i, p) in layers.iter().enumerate() {
                let cout = p.bias.len();
                let cin = p.weight.len() / (cout * 9).max(1);
                out.push((format!("{part}.{i}.weight"), vec![cout, cin, 3, 3], p.weight.as_slice()));
                out.push((format!("{part}.{i}.bias"), vec![cout], p.bias.as_slice()));
            }
        }
        for (name, d) in [
            ("pick", &self.pick),
            ("hidden", &self.hidden),
            ("theta", &self.theta),
            ("length", &self.length),
        ] {
            out.push((format!("{name}.weight"), vec![d.inputs, d.outputs], d.weight.as_slice()));
            out.push((format!("{name}.bias"), vec![d.outputs], d.bias.as_slice()));
        }
        out
    }

    /// Number of trainable values.
    pub fn count(&self) -> usize {
        self.named().iter().map(|(_, _, t)| t.len()).sum()
    }
}

/// Adam (Kingma & Ba 2015) over [`SpatialParams`], with bias correction.
#[derive(Debug, Clone)]
pub struct Adam {
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    pub step: u64,
    first: SpatialParams,
    second: SpatialParams,
}

impl Adam {
    pub fn new(params: &SpatialParams, learning_rate: f64) -> Self {
        Self {
            learning_rate,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            step: 0,
            first: params.zeros_like(),
            second: params.zeros_like(),
        }
    }

    /// Adam resumed from a checkpoint: its step count and its first and second moments.
    pub fn resume(learning_rate: f64, step: u64, first: SpatialParams, second: SpatialParams) -> Self {
        Self {
            step,
            first,
            second,
            ..Self::new(&SpatialParams::zeros_like_empty(), learning_rate)
        }
    }

    /// The first and second moments, for a checkpoint.
    pub fn moments(&self) -> (&SpatialParams, &SpatialParams) {
        (&self.first, &self.second)
    }

    /// One update of `params` along `grads`.
    pub fn update(&mut self, params: &mut SpatialParams, mut grads: SpatialParams) {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let lr = self.learning_rate * (1.0 - b2.powi(t)).sqrt() / (1.0 - b1.powi(t));
        let (b1, b2, lr, eps) = (b1 as f32, b2 as f32, lr as f32, self.epsilon as f32);
        let tensors = params
            .tensors_mut()
            .into_iter()
            .zip(grads.tensors_mut())
            .zip(self.first.tensors_mut())
            .zip(self.second.tensors_mut());
        for (((p, g), m), v) in tensors {
            for (((p, g), m), v) in p.iter_mut().zip(g.iter()).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= lr * *m / (v.sqrt() + eps);
            }
        }
    }
}
