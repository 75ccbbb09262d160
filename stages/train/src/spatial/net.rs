//! The spatial network's forward pass, loss and backward pass, and its prediction.
//!
//! Shapes, for `B` pairs at scale `s` (side `S_s`, encoder width `e_s`, decoder width `d_s`):
//! the encoder runs on the `2B` images at once (the current images, then the goals: the weights
//! are shared); the fused map of scale `s` holds a pair's current and goal channels side by side
//! (`2 e_s` per pixel); the decoder's layer `s` takes the upsampled decoder map from below and the
//! fused map of its own scale (a skip connection) and gives `d_s` channels. The pick logits are a
//! linear function of the full-resolution decoder channels, one per pixel; the place head reads
//! the hypercolumn at the pick (every decoder scale's channels at the pick's position).

use super::dense::{argmax_rows, softmax_cross_entropy};
use super::maps::{add_at_pixel, concat, pixel, split, upsample2, upsample2_adjoint};
use super::params::{SpatialParams, layer_shapes};
use super::{SpatialConfig, SpatialError};
use crate::conv_stack::{ConvLayer, ConvLayerTape};

/// One training pair as the network takes it.
#[derive(Debug, Clone, Copy)]
pub struct PairInput<'a> {
    /// `rgb8`, `input_size²` pixels, row-major.
    pub current: &'a [u8],
    pub goal: &'a [u8],
    /// Which pixels of the current image may be picked (the rope), one flag per pixel; `None`
    /// allows every pixel.
    pub pick_mask: Option<&'a [bool]>,
}

/// What the pick and place heads are trained toward, in the input's pixels and the heads' bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpatialLabel {
    /// Column and row of the picked input pixel.
    pub pick: (u16, u16),
    pub theta_bin: u16,
    pub length_bin: u16,
}

/// What the network predicts for a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpatialPrediction {
    pub label: SpatialLabel,
    /// The pick's probability under the masked softmax.
    pub pick_probability: f32,
}

/// The three heads' mean losses.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialLosses {
    pub pick: f64,
    pub theta: f64,
    pub length: f64,
}

impl SpatialLosses {
    pub fn total(&self) -> f64 {
        self.pick + self.theta + self.length
    }
}

/// The network: its shape and its parameters.
#[derive(Debug, Clone)]
pub struct SpatialNet {
    pub config: SpatialConfig,
    pub params: SpatialParams,
}

/// The maps a forward pass made, and the tapes its backward pass needs.
struct Forward {
    pairs: usize,
    enc_tapes: Vec<Option<ConvLayerTape>>,
    dec_tapes: Vec<Option<ConvLayerTape>>,
    /// Each decoder scale's output, `[B][S_s²][d_s]`.
    dec_out: Vec<Vec<f32>>,
    /// `[B][S_0²]`.
    pick_logits: Vec<f32>,
}

/// The place head's intermediates for one batch of picks.
struct PlaceForward {
    hypercolumns: Vec<f32>,
    hidden_pre: Vec<f32>,
    hidden: Vec<f32>,
    length_in: Vec<f32>,
    theta_logits: Vec<f32>,
    length_logits: Vec<f32>,
}

impl SpatialNet {
    /// A network of this shape with weights drawn from `seed`.
    pub fn new(config: SpatialConfig, seed: u64) -> Result<Self, SpatialError> {
        if let Some(problem) = config.problem() {
            return Err(SpatialError::Config(problem));
        }
        let params = SpatialParams::init(&config, seed);
        Ok(Self { config, params })
    }

    fn pixels(&self) -> usize {
        self.config.side(0) * self.config.side(0)
    }

    /// The layers with the current weights, encoder then decoder.
    fn layers(&self) -> Result<(Vec<ConvLayer>, Vec<ConvLayer>), SpatialError> {
        let (enc, dec) = layer_shapes(&self.config);
        let build = |shapes: Vec<_>, params: &[crate::conv_stack::LayerParams]| {
            shapes
                .into_iter()
                .zip(params)
                .map(|(s, p)| ConvLayer::new(s, p))
                .collect::<Result<Vec<_>, _>>()
        };
        Ok((build(enc, &self.params.encoder)?, build(dec, &self.params.decoder)?))
    }

    /// `[2B][S²][3]` in [-0.5, 0.5]: the current images, then the goals (the input convention of
    /// [`crate::input`]).
    fn input(&self, pairs: &[PairInput<'_>]) -> Result<Vec<f32>, SpatialError> {
        let want = self.pixels() * 3;
        let images = pairs.iter().map(|p| p.current).chain(pairs.iter().map(|p| p.goal));
        let mut out = Vec::with_capacity(2 * pairs.len() * want);
        for (i, img) in images.enumerate() {
            if img.len() != want {
                return Err(SpatialError::Input(format!(
                    "image {i} holds {} bytes; a {}×{} rgb8 image has {want}",
                    img.len(),
                    self.config.input_size,
                    self.config.input_size
                )));
            }
            out.extend(img.iter().map(|&v| f32::from(v) / 255.0 - 0.5));
        }
        Ok(out)
    }

    fn forward(&self, pairs: &[PairInput<'_>], keep_tape: bool) -> Result<Forward, SpatialError> {
        let (enc_layers, dec_layers) = self.layers()?;
        let (b, n, cfg) = (pairs.len(), self.config.scales(), &self.config);
        let mut x = self.input(pairs)?;
        let mut enc_tapes = Vec::with_capacity(n);
        let mut fused = Vec::with_capacity(n);
        for (s, layer) in enc_layers.iter().enumerate() {
            let (out, tape) = layer.forward(2 * b, x, keep_tape)?;
            let per_image = cfg.side(s).pow(2) * cfg.encoder[s];
            let (cur, goal) = out.split_at(b * per_image);
            fused.push(concat(
                cur,
                cfg.encoder[s],
                goal,
                cfg.encoder[s],
                b * cfg.side(s).pow(2),
            ));
            enc_tapes.push(tape);
            x = out;
        }
        let mut dec_tapes: Vec<Option<ConvLayerTape>> = (0..n).map(|_| None).collect();
        let mut dec_out: Vec<Vec<f32>> = vec![Vec::new(); n];
        for s in (0..n).rev() {
            let input = if s + 1 < n {
                let up = upsample2(&dec_out[s + 1], b, cfg.side(s + 1), cfg.decoder[s + 1]);
                concat(
                    &up,
                    cfg.decoder[s + 1],
                    &fused[s],
                    2 * cfg.encoder[s],
                    b * cfg.side(s).pow(2),
                )
            } else {
                std::mem::take(&mut fused[s])
            };
            let (out, tape) = dec_layers[s].forward(b, input, keep_tape)?;
            dec_out[s] = out;
            dec_tapes[s] = tape;
        }
        let pick_logits = self.params.pick.forward(&dec_out[0], b * self.pixels());
        Ok(Forward {
            pairs: b,
            enc_tapes,
            dec_tapes,
            dec_out,
            pick_logits,
        })
    }

    /// The hypercolumn of each pair at its pick.
    fn hypercolumns(&self, dec_out: &[Vec<f32>], picks: &[(u16, u16)]) -> Vec<f32> {
        let cfg = &self.config;
        let mut out = Vec::with_capacity(picks.len() * cfg.hypercolumn_len());
        for (b, &(x, y)) in picks.iter().enumerate() {
            for (s, map) in dec_out.iter().enumerate() {
                let at = (usize::from(x) >> s, usize::from(y) >> s);
                out.extend_from_slice(pixel(map, b, cfg.side(s), cfg.decoder[s], at));
            }
        }
        out
    }

    /// The place head at the given picks; the length head conditioned on `theta` when given (the
    /// true direction, in training), else on the predicted one.
    fn place(&self, dec_out: &[Vec<f32>], picks: &[(u16, u16)], theta: Option<&[u16]>) -> PlaceForward {
        let (b, p) = (picks.len(), &self.params);
        let (h, t) = (self.config.hidden_dim, self.config.theta_bins as usize);
        let hypercolumns = self.hypercolumns(dec_out, picks);
        let hidden_pre = p.hidden.forward(&hypercolumns, b);
        let hidden: Vec<f32> = hidden_pre.iter().map(|&v| elu(v)).collect();
        let theta_logits = p.theta.forward(&hidden, b);
        let chosen: Vec<u32> = match theta {
            Some(bins) => bins.iter().map(|&v| u32::from(v)).collect(),
            None => argmax_rows(&theta_logits, t, None),
        };
        let one_hot: Vec<f32> = chosen
            .iter()
            .flat_map(|&c| (0..t).map(move |k| if k == c as usize { 1.0 } else { 0.0 }))
            .collect();
        let length_in = concat(&hidden, h, &one_hot, t, b);
        let length_logits = p.length.forward(&length_in, b);
        PlaceForward {
            hypercolumns,
            hidden_pre,
            hidden,
            length_in,
            theta_logits,
            length_logits,
        }
    }

    /// The mean losses of a batch and every parameter's gradient.
    pub fn loss_and_gradients(
        &self,
        pairs: &[PairInput<'_>],
        labels: &[SpatialLabel],
    ) -> Result<(SpatialLosses, SpatialParams), SpatialError> {
        if pairs.len() != labels.len() || pairs.is_empty() {
            return Err(SpatialError::Input(format!(
                "{} pairs and {} labels: a batch needs one label per pair, and at least one",
                pairs.len(),
                labels.len()
            )));
        }
        let (b, pixels, cfg) = (pairs.len(), self.pixels(), &self.config);
        let side = cfg.side(0);
        for l in labels {
            let (x, y) = (usize::from(l.pick.0), usize::from(l.pick.1));
            if x >= side
                || y >= side
                || u32::from(l.theta_bin) >= cfg.theta_bins
                || u32::from(l.length_bin) >= cfg.length_bins
            {
                return Err(SpatialError::Input(format!(
                    "label {l:?} lies outside the heads' classes"
                )));
            }
        }
        let mask = pick_mask(pairs, pixels);
        let fwd = self.forward(pairs, true)?;
        let pick_labels: Vec<u32> = labels
            .iter()
            .map(|l| u32::from(l.pick.1) * side as u32 + u32::from(l.pick.0))
            .collect();
        let (pick_loss, g_pick) = softmax_cross_entropy(&fwd.pick_logits, pixels, &pick_labels, mask.as_deref());

        let picks: Vec<(u16, u16)> = labels.iter().map(|l| l.pick).collect();
        let thetas: Vec<u16> = labels.iter().map(|l| l.theta_bin).collect();
        let place = self.place(&fwd.dec_out, &picks, Some(&thetas));
        let (t, h) = (cfg.theta_bins as usize, cfg.hidden_dim);
        let theta_labels: Vec<u32> = thetas.iter().map(|&v| u32::from(v)).collect();
        let length_labels: Vec<u32> = labels.iter().map(|l| u32::from(l.length_bin)).collect();
        let (theta_loss, g_theta) = softmax_cross_entropy(&place.theta_logits, t, &theta_labels, None);
        let (length_loss, g_length) =
            softmax_cross_entropy(&place.length_logits, cfg.length_bins as usize, &length_labels, None);
        let losses = SpatialLosses {
            pick: pick_loss,
            theta: theta_loss,
            length: length_loss,
        };

        let p = &self.params;
        let mut grads = p.zeros_like();
        let (gl, g_length_in) = p.length.backward(&place.length_in, &g_length, b, true);
        let (g_hidden_from_length, _) = split(&g_length_in.unwrap_or_default(), h, t);
        let (gt, g_hidden) = p.theta.backward(&place.hidden, &g_theta, b, true);
        let mut g_hidden = g_hidden.unwrap_or_default();
        for ((g, from_length), pre) in g_hidden.iter_mut().zip(&g_hidden_from_length).zip(&place.hidden_pre) {
            *g = (*g + from_length) * elu_derivative(*pre);
        }
        let (gh, g_columns) = p.hidden.backward(&place.hypercolumns, &g_hidden, b, true);
        let (gp, g_dec0) = p.pick.backward(&fwd.dec_out[0], &g_pick, b * pixels, true);
        (grads.length, grads.theta, grads.hidden, grads.pick) = (gl, gt, gh, gp);

        let mut g_dec: Vec<Vec<f32>> = fwd.dec_out.iter().map(|m| vec![0.0; m.len()]).collect();
        g_dec[0] = g_dec0.unwrap_or_default();
        let g_columns = g_columns.unwrap_or_default();
        for (bi, (&(x, y), column)) in picks
            .iter()
            .zip(g_columns.chunks_exact(cfg.hypercolumn_len()))
            .enumerate()
        {
            let mut from = 0;
            for (s, g) in g_dec.iter_mut().enumerate() {
                let at = (usize::from(x) >> s, usize::from(y) >> s);
                let c = cfg.decoder[s];
                add_at_pixel(g, bi, cfg.side(s), c, at, &column[from..from + c]);
                from += c;
            }
        }
        self.backward(fwd, g_dec, &mut grads)?;
        Ok((losses, grads))
    }

    /// The decoder's and encoder's backward passes, from the gradients of the decoder's outputs.
    fn backward(&self, fwd: Forward, mut g_dec: Vec<Vec<f32>>, grads: &mut SpatialParams) -> Result<(), SpatialError> {
        let (enc_layers, dec_layers) = self.layers()?;
        let (b, n, cfg) = (fwd.pairs, self.config.scales(), &self.config);
        let Forward {
            mut enc_tapes,
            mut dec_tapes,
            ..
        } = fwd;
        let mut g_fused: Vec<Vec<f32>> = vec![Vec::new(); n];
        for s in 0..n {
            let tape = dec_tapes[s].take().ok_or(SpatialError::MissingTape)?;
            let (g, g_in) = dec_layers[s].backward(b, tape, std::mem::take(&mut g_dec[s]), true)?;
            grads.decoder[s] = g;
            let g_in = g_in.unwrap_or_default();
            if s + 1 < n {
                let (g_up, g_skip) = split(&g_in, cfg.decoder[s + 1], 2 * cfg.encoder[s]);
                let g_below = upsample2_adjoint(&g_up, b, cfg.side(s + 1), cfg.decoder[s + 1]);
                for (a, v) in g_dec[s + 1].iter_mut().zip(g_below) {
                    *a += v;
                }
                g_fused[s] = g_skip;
            } else {
                g_fused[s] = g_in;
            }
        }
        let mut g_enc_out: Option<Vec<f32>> = None;
        for s in (0..n).rev() {
            let (cur, goal) = split(&g_fused[s], cfg.encoder[s], cfg.encoder[s]);
            let mut g = cur;
            g.extend_from_slice(&goal);
            if let Some(from_above) = g_enc_out.take() {
                for (a, v) in g.iter_mut().zip(from_above) {
                    *a += v;
                }
            }
            let tape = enc_tapes[s].take().ok_or(SpatialError::MissingTape)?;
            let (grad, g_in) = enc_layers[s].backward(2 * b, tape, g, s > 0)?;
            grads.encoder[s] = grad;
            g_enc_out = g_in;
        }
        Ok(())
    }

    /// The most likely action of each pair: the masked argmax pick, then the direction and the
    /// length read at that pick.
    pub fn predict(&self, pairs: &[PairInput<'_>]) -> Result<Vec<SpatialPrediction>, SpatialError> {
        if pairs.is_empty() {
            return Ok(Vec::new());
        }
        let (pixels, side) = (self.pixels(), self.config.side(0));
        let mask = pick_mask(pairs, pixels);
        let fwd = self.forward(pairs, false)?;
        let picks_flat = argmax_rows(&fwd.pick_logits, pixels, mask.as_deref());
        let picks: Vec<(u16, u16)> = picks_flat
            .iter()
            .map(|&i| ((i as usize % side) as u16, (i as usize / side) as u16))
            .collect();
        let place = self.place(&fwd.dec_out, &picks, None);
        let thetas = argmax_rows(&place.theta_logits, self.config.theta_bins as usize, None);
        let lengths = argmax_rows(&place.length_logits, self.config.length_bins as usize, None);
        Ok(picks
            .iter()
            .enumerate()
            .map(|(b, &pick)| SpatialPrediction {
                label: SpatialLabel {
                    pick,
                    theta_bin: thetas[b] as u16,
                    length_bin: lengths[b] as u16,
                },
                pick_probability: masked_probability(
                    &fwd.pick_logits[b * pixels..][..pixels],
                    mask.as_deref().map(|m| &m[b * pixels..][..pixels]),
                    picks_flat[b] as usize,
                ),
            })
            .collect())
    }
}

/// The batch's pick masks as one `[B][pixels]` array, or `None` when no pair has one. A pair
/// without a mask, or whose mask holds no pixel, allows every pixel.
fn pick_mask(pairs: &[PairInput<'_>], pixels: usize) -> Option<Vec<bool>> {
    if pairs.iter().all(|p| p.pick_mask.is_none()) {
        return None;
    }
    let mut out = Vec::with_capacity(pairs.len() * pixels);
    for p in pairs {
        match p.pick_mask {
            Some(m) if m.len() == pixels && m.iter().any(|&f| f) => out.extend_from_slice(m),
            _ => out.extend(std::iter::repeat_n(true, pixels)),
        }
    }
    Some(out)
}

fn masked_probability(logits: &[f32], mask: Option<&[bool]>, at: usize) -> f32 {
    let ok = |i: usize| mask.is_none_or(|m| m[i]);
    let max = (0..logits.len())
        .filter(|&i| ok(i))
        .map(|i| logits[i])
        .fold(f32::NEG_INFINITY, f32::max);
    let sum: f64 = (0..logits.len())
        .filter(|&i| ok(i))
        .map(|i| f64::from(logits[i] - max).exp())
        .sum();
    (f64::from(logits[at] - max).exp() / sum) as f32
}

fn elu(v: f32) -> f32 {
    if v > 0.0 { v } else { v.exp() - 1.0 }
}

fn elu_derivative(v: f32) -> f32 {
    if v > 0.0 { 1.0 } else { v.exp() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> SpatialConfig {
        SpatialConfig {
            input_size: 8,
            encoder: vec![3, 4],
            decoder: vec![2, 3],
            hidden_dim: 5,
            theta_bins: 4,
            length_bins: 3,
            pick_region: ropeline_schemas::PickRegion::WHOLE_IMAGE,
        }
    }

    fn image(seed: u32) -> Vec<u8> {
        (0..8 * 8 * 3u32).map(|i| ((i * 37 + seed * 101) % 251) as u8).collect()
    }

    /// Every tensor's gradient agrees with central finite differences of the loss, at a few
    /// entries of each: the hand-written backward pass is the forward pass's derivative.
    #[test]
    fn gradients_match_finite_differences() {
        let net = SpatialNet::new(tiny(), 7).unwrap();
        let (c0, g0, c1, g1) = (image(1), image(2), image(3), image(4));
        let mask: Vec<bool> = (0..64).map(|i| i % 3 != 0).collect();
        let pairs = [
            PairInput {
                current: &c0,
                goal: &g0,
                pick_mask: Some(&mask),
            },
            PairInput {
                current: &c1,
                goal: &g1,
                pick_mask: None,
            },
        ];
        let labels = [
            SpatialLabel {
                pick: (5, 2),
                theta_bin: 3,
                length_bin: 1,
            },
            SpatialLabel {
                pick: (1, 6),
                theta_bin: 0,
                length_bin: 2,
            },
        ];
        let (_, mut grads) = net.loss_and_gradients(&pairs, &labels).unwrap();
        let loss = |n: &SpatialNet| n.loss_and_gradients(&pairs, &labels).unwrap().0.total();
        let h = 1e-2f32;
        let names: Vec<String> = net.params.named().into_iter().map(|(n, _, _)| n).collect();
        let analytic: Vec<Vec<f32>> = grads.tensors_mut().into_iter().map(|t| t.clone()).collect();
        for (t, name) in names.iter().enumerate() {
            let len = analytic[t].len();
            for i in [0, len / 2, len - 1] {
                let mut up = net.clone();
                up.params.tensors_mut()[t][i] += h;
                let mut down = net.clone();
                down.params.tensors_mut()[t][i] -= h;
                let numeric = (loss(&up) - loss(&down)) / (2.0 * f64::from(h));
                let a = f64::from(analytic[t][i]);
                assert!(
                    (numeric - a).abs() <= 2e-3 + 0.05 * a.abs(),
                    "{name}[{i}]: analytic {a}, numeric {numeric}"
                );
            }
        }
    }

    #[test]
    fn a_prediction_picks_inside_the_mask() {
        let net = SpatialNet::new(tiny(), 3).unwrap();
        let (c, g) = (image(5), image(6));
        let mut mask = vec![false; 64];
        mask[8 * 3 + 4] = true;
        let p = net
            .predict(&[PairInput {
                current: &c,
                goal: &g,
                pick_mask: Some(&mask),
            }])
            .unwrap();
        assert_eq!(p[0].label.pick, (4, 3));
        assert!((p[0].pick_probability - 1.0).abs() < 1e-6);
    }

    #[test]
    fn images_of_the_wrong_size_are_an_input_error() {
        let net = SpatialNet::new(tiny(), 3).unwrap();
        let small = vec![0u8; 10];
        let err = net
            .predict(&[PairInput {
                current: &small,
                goal: &small,
                pick_mask: None,
            }])
            .unwrap_err();
        assert!(err.to_string().contains("8×8 rgb8"), "{err}");
    }
}
