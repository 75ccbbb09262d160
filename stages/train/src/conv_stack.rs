//! The stream's convolutions, ELUs and max-pools as image-to-columns copies and one matrix product
//! per layer over the whole batch, with the backward pass written out by hand.
//!
//! Why not burn's `Conv2d`: burn-flex runs the `cpu` preset's small strided convolutions in small
//! tiles, and their gradients as dilated and transposed convolutions, at about a tenth of the
//! machine's matrix-multiply rate (`docs/benchmarks.md`). Here every layer is one copy into columns and one
//! `faer` product forward, and two products and one scatter backward.
//!
//! Activations are channels-last (`[image, y, x, channel]`), so that a pixel's channels are
//! contiguous in the columns. Results do not depend on the number of threads: work is split into
//! fixed blocks of rows, and the one reduction across blocks (the weight gradient) sums the
//! blocks' partial products in block order.
//!
//! Not here: the fully connected layers, the losses and the optimiser, which stay in burn's
//! autodiff; [`crate::model`] joins the two.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;
use ropeline_vision::tps_rpm::exp_non_positive_in_place;

/// Rows (output pixels) per block of work: a few hundred keeps a block's columns in cache.
const ROW_BLOCK: usize = 256;

/// One convolution (square kernel, equal padding on every side), optionally followed by a 3×3,
/// stride-2 max-pool without padding; ELU with α = 1 after the convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerShape {
    pub cin: usize,
    pub cout: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    /// Side of the (square) input map.
    pub side_in: usize,
    pub max_pool: bool,
}

impl LayerShape {
    /// Side of the convolution's output map.
    pub fn side_conv(&self) -> usize {
        (self.side_in + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Side of the layer's output map (after the pool, if any).
    pub fn side_out(&self) -> usize {
        let s = self.side_conv();
        if self.max_pool { (s - 3) / 2 + 1 } else { s }
    }

    /// Length of one row of columns: the kernel's taps times the input channels.
    fn taps(&self) -> usize {
        self.kernel * self.kernel * self.cin
    }

    fn rows_per_image(&self) -> usize {
        self.side_conv() * self.side_conv()
    }

    fn is_valid(&self) -> bool {
        let conv_ok = self.stride > 0
            && self.kernel > 0
            && self.cin > 0
            && self.cout > 0
            && self.side_in + 2 * self.padding >= self.kernel;
        conv_ok && (!self.max_pool || self.side_conv() >= 3)
    }
}

/// A layer's parameters in burn's layout: weight `[cout][cin][ky][kx]`, bias `[cout]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerParams {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// A shape and parameters that do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StackError {
    #[error("convolution layer {layer}: {problem}")]
    Layer { layer: usize, problem: String },
    #[error("the stack's input holds {got} values, but {images} images of {side}×{side}×{channels} need {want}")]
    Input {
        got: usize,
        want: usize,
        images: usize,
        side: usize,
        channels: usize,
    },
    #[error("the gradient holds {got} values, but the stack's output for {images} images has {want}")]
    Gradient { got: usize, want: usize, images: usize },
}

/// One layer, ready to run: the weight as a `[taps][cout]` matrix whose rows follow the columns'
/// (ky, kx, channel) order.
#[derive(Debug, Clone)]
struct Layer {
    shape: LayerShape,
    weight_matrix: Vec<f32>,
    bias: Vec<f32>,
}

/// The convolutional part of a stream.
#[derive(Debug, Clone)]
pub struct ConvStack {
    layers: Vec<Layer>,
}

/// What the backward pass needs from the forward pass.
#[derive(Debug)]
pub struct Tape {
    images: usize,
    layers: Vec<LayerTape>,
}

#[derive(Debug)]
struct LayerTape {
    /// The layer's input, channels-last; the backward pass rebuilds the columns from it, which
    /// costs less than keeping them (a 3×3, stride-2 layer has 2.25 times as many).
    input: Vec<f32>,
    /// The activation after ELU, before the pool.
    activation: Vec<f32>,
    /// For each pooled value, the index of its maximum in `activation`.
    pool_argmax: Option<Vec<u32>>,
}

/// The parameter gradients of one layer, in burn's layout (as [`LayerParams`]).
pub type LayerGrads = LayerParams;

impl ConvStack {
    /// Checks that each layer's parameters and input side fit its shape and the layer before.
    pub fn new(shapes: &[LayerShape], params: &[LayerParams]) -> Result<Self, StackError> {
        let fail = |layer: usize, problem: String| StackError::Layer { layer, problem };
        if shapes.len() != params.len() {
            return Err(fail(
                0,
                format!("{} shapes but {} parameter sets", shapes.len(), params.len()),
            ));
        }
        let mut layers = Vec::with_capacity(shapes.len());
        for (i, (s, p)) in shapes.iter().zip(params).enumerate() {
            if !s.is_valid() {
                return Err(fail(i, format!("{s:?} does not describe a convolution")));
            }
            if i > 0 && (shapes[i - 1].cout != s.cin || shapes[i - 1].side_out() != s.side_in) {
                let prev = shapes[i - 1];
                return Err(fail(
                    i,
                    format!("its input {}×{} does not follow {prev:?}", s.side_in, s.cin),
                ));
            }
            if p.weight.len() != s.cout * s.taps() || p.bias.len() != s.cout {
                return Err(fail(
                    i,
                    format!(
                        "{} weights and {} biases, want {} and {}",
                        p.weight.len(),
                        p.bias.len(),
                        s.cout * s.taps(),
                        s.cout
                    ),
                ));
            }
            layers.push(Layer {
                shape: *s,
                weight_matrix: to_weight_matrix(s, &p.weight),
                bias: p.bias.clone(),
            });
        }
        Ok(Self { layers })
    }

    /// Values per image of the output, `cout · side_out²` of the last layer.
    pub fn output_len(&self) -> usize {
        self.layers
            .last()
            .map_or(0, |l| l.shape.cout * l.shape.side_out() * l.shape.side_out())
    }

    fn input_len(&self) -> usize {
        self.layers
            .first()
            .map_or(0, |l| l.shape.cin * l.shape.side_in * l.shape.side_in)
    }

    /// Runs `images` channels-first images (`[image][channel][y][x]`, burn's layout) through
    /// the stack. The output is each image's last map flattened channels-first, as burn's
    /// `flatten(1, 3)` of a `[image, channel, y, x]` map; the tape is kept when asked for.
    pub fn forward(
        &self,
        images: usize,
        input: &[f32],
        keep_tape: bool,
    ) -> Result<(Vec<f32>, Option<Tape>), StackError> {
        let first = self.layers.first().map(|l| l.shape);
        let want = images * self.input_len();
        if input.len() != want {
            let (side, channels) = first.map_or((0, 0), |s| (s.side_in, s.cin));
            return Err(StackError::Input {
                got: input.len(),
                want,
                images,
                side,
                channels,
            });
        }
        let Some(first) = first else {
            return Ok((
                input.to_vec(),
                keep_tape.then(|| Tape {
                    images,
                    layers: Vec::new(),
                }),
            ));
        };
        let mut x = channels_first_to_last(input, images, first.cin, first.side_in);
        let mut tapes = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            let (out, tape) = layer.forward(images, x, keep_tape);
            x = out;
            tapes.extend(tape);
        }
        let last = self.layers[self.layers.len() - 1].shape;
        let out = channels_last_to_first(&x, images, last.cout, last.side_out());
        Ok((out, keep_tape.then_some(Tape { images, layers: tapes })))
    }

    /// Each layer's parameter gradients, given the gradient of the loss with respect to the
    /// forward pass's output (same layout as that output).
    pub fn backward(&self, tape: Tape, grad_output: &[f32]) -> Result<Vec<LayerGrads>, StackError> {
        let images = tape.images;
        let want = images * self.output_len();
        if grad_output.len() != want || tape.layers.len() != self.layers.len() {
            return Err(StackError::Gradient {
                got: grad_output.len(),
                want,
                images,
            });
        }
        let Some(last) = self.layers.last().map(|l| l.shape) else {
            return Ok(Vec::new());
        };
        let mut grad = channels_first_to_last(grad_output, images, last.cout, last.side_out());
        let mut grads = Vec::with_capacity(self.layers.len());
        for (i, (layer, lt)) in self.layers.iter().zip(tape.layers).enumerate().rev() {
            let (g, grad_input) = layer.backward(images, lt, grad, i > 0);
            grads.push(g);
            grad = grad_input.unwrap_or_default();
        }
        grads.reverse();
        Ok(grads)
    }
}

/// One convolution layer run on its own (channels-last in and out), for networks that are not one
/// chain of layers: the spatial model's encoder–decoder joins, splits and upsamples maps between
/// layers, and calls each layer's forward and backward pass itself.
#[derive(Debug, Clone)]
pub struct ConvLayer {
    layer: Layer,
}

/// What a [`ConvLayer`]'s backward pass needs from its forward pass.
#[derive(Debug)]
pub struct ConvLayerTape(LayerTape);

impl ConvLayer {
    /// Checks that the parameters fit the shape.
    pub fn new(shape: LayerShape, params: &LayerParams) -> Result<Self, StackError> {
        let stack = ConvStack::new(&[shape], std::slice::from_ref(params))?;
        let layer = stack.layers.into_iter().next().ok_or_else(|| StackError::Layer {
            layer: 0,
            problem: "no layer was built".into(),
        })?;
        Ok(Self { layer })
    }

    pub fn shape(&self) -> LayerShape {
        self.layer.shape
    }

    /// Values per image of the input (`side_in² · cin`) and of the output (`side_out² · cout`).
    pub fn input_len(&self) -> usize {
        let s = self.layer.shape;
        s.side_in * s.side_in * s.cin
    }

    pub fn output_len(&self) -> usize {
        let s = self.layer.shape;
        s.side_out() * s.side_out() * s.cout
    }

    /// Convolution, bias and ELU (and the pool, if the shape has one) of `images` channels-last
    /// images; the tape is kept when asked for.
    pub fn forward(
        &self,
        images: usize,
        input: Vec<f32>,
        keep_tape: bool,
    ) -> Result<(Vec<f32>, Option<ConvLayerTape>), StackError> {
        let s = self.layer.shape;
        if input.len() != images * self.input_len() {
            return Err(StackError::Input {
                got: input.len(),
                want: images * self.input_len(),
                images,
                side: s.side_in,
                channels: s.cin,
            });
        }
        let (out, tape) = self.layer.forward(images, input, keep_tape);
        Ok((out, tape.map(ConvLayerTape)))
    }

    /// The parameter gradients and, when `want_input`, the gradient with respect to the input,
    /// given the gradient with respect to the output (channels-last, as the output).
    pub fn backward(
        &self,
        images: usize,
        tape: ConvLayerTape,
        grad_output: Vec<f32>,
        want_input: bool,
    ) -> Result<(LayerGrads, Option<Vec<f32>>), StackError> {
        let want = images * self.output_len();
        if grad_output.len() != want || tape.0.input.len() != images * self.input_len() {
            return Err(StackError::Gradient {
                got: grad_output.len(),
                want,
                images,
            });
        }
        Ok(self.layer.backward(images, tape.0, grad_output, want_input))
    }
}

impl Layer {
    /// Images per block of work: about [`ROW_BLOCK`] output pixels, at least one image.
    fn images_per_block(&self) -> usize {
        (ROW_BLOCK / self.shape.rows_per_image()).max(1)
    }

    /// One parallel pass over blocks of images: columns, product, bias and ELU, block by block,
    /// so that a block's columns are still in cache for its product.
    fn forward(&self, images: usize, input: Vec<f32>, keep_tape: bool) -> (Vec<f32>, Option<LayerTape>) {
        let s = self.shape;
        let per_block = self.images_per_block();
        let in_image = s.side_in * s.side_in * s.cin;
        let out_image = s.rows_per_image() * s.cout;
        let mut activation = vec![0.0f32; images * out_image];
        activation
            .par_chunks_mut(per_block * out_image)
            .zip(input.par_chunks(per_block * in_image))
            .for_each(|(out, block)| {
                let columns = self.columns(block);
                let rows = out.len() / s.cout;
                let lhs = MatRef::from_row_major_slice(&columns, rows, s.taps());
                let rhs = MatRef::from_row_major_slice(&self.weight_matrix, s.taps(), s.cout);
                matmul(
                    MatMut::from_row_major_slice_mut(out, rows, s.cout),
                    Accum::Replace,
                    lhs,
                    rhs,
                    1.0,
                    Par::Seq,
                );
                bias_and_elu(out, &self.bias);
            });
        let (output, pool_argmax) = match (s.max_pool, keep_tape) {
            (true, _) => {
                let (pooled, argmax) = max_pool_forward(&s, images, &activation);
                (pooled, Some(argmax))
            }
            (false, true) => (activation.clone(), None),
            (false, false) => return (activation, None),
        };
        let tape = keep_tape.then_some(LayerTape {
            input,
            activation,
            pool_argmax,
        });
        (output, tape)
    }

    /// The columns of a block of images (one row of taps per output pixel).
    fn columns(&self, block: &[f32]) -> Vec<f32> {
        let s = &self.shape;
        let in_image = s.side_in * s.side_in * s.cin;
        let row_len = s.rows_per_image() * s.taps();
        let mut columns = vec![0.0f32; block.len() / in_image * row_len];
        for (cols, image) in columns.chunks_exact_mut(row_len).zip(block.chunks_exact(in_image)) {
            image_to_columns(s, image, cols);
        }
        columns
    }

    /// This layer's gradients and, when asked, the gradient with respect to its input: one
    /// parallel pass over the forward pass's blocks; the blocks' weight gradients are summed in
    /// block order.
    fn backward(
        &self,
        images: usize,
        tape: LayerTape,
        grad_out: Vec<f32>,
        want_input: bool,
    ) -> (LayerGrads, Option<Vec<f32>>) {
        let s = self.shape;
        let taps = s.taps();
        let per_block = self.images_per_block();
        let in_image = s.side_in * s.side_in * s.cin;
        let out_image = s.rows_per_image() * s.cout;
        let LayerTape {
            input,
            activation,
            pool_argmax,
        } = tape;
        let mut grad_z = match pool_argmax {
            Some(argmax) => max_pool_backward(&s, images, &argmax, &grad_out),
            None => grad_out,
        };
        let mut grad_in = vec![0.0f32; if want_input { images * in_image } else { 0 }];
        let grad_in_blocks: Vec<&mut [f32]> = if want_input {
            grad_in.chunks_mut(per_block * in_image).collect()
        } else {
            Vec::new()
        };
        let mut grad_in_blocks: Vec<Option<&mut [f32]>> = grad_in_blocks.into_iter().map(Some).collect();
        grad_in_blocks.resize_with(images.div_ceil(per_block), || None);

        let partials: Vec<(Vec<f32>, Vec<f32>)> = grad_z
            .par_chunks_mut(per_block * out_image)
            .zip(activation.par_chunks(per_block * out_image))
            .zip(input.par_chunks(per_block * in_image))
            .zip(grad_in_blocks.into_par_iter())
            .map(|(((gz, act), block), grad_in_block)| {
                // ELU′(z) is 1 for z > 0 and e^z = ELU(z) + 1 otherwise.
                for (g, a) in gz.iter_mut().zip(act) {
                    if *a <= 0.0 {
                        *g *= a + 1.0;
                    }
                }
                let rows = gz.len() / s.cout;
                let mut columns = self.columns(block);
                let mut gw = vec![0.0f32; taps * s.cout];
                let lhs = MatRef::from_row_major_slice(&columns, rows, taps).transpose();
                let grad = MatRef::from_row_major_slice(gz, rows, s.cout);
                matmul(
                    MatMut::from_row_major_slice_mut(&mut gw, taps, s.cout),
                    Accum::Replace,
                    lhs,
                    grad,
                    1.0,
                    Par::Seq,
                );
                let mut gb = vec![0.0f32; s.cout];
                for row in gz.chunks_exact(s.cout) {
                    add_into(&mut gb, row);
                }
                if let Some(gi) = grad_in_block {
                    // The block's columns are spent: their buffer takes the columns' gradient.
                    let rhs = MatRef::from_row_major_slice(&self.weight_matrix, taps, s.cout).transpose();
                    matmul(
                        MatMut::from_row_major_slice_mut(&mut columns, rows, taps),
                        Accum::Replace,
                        grad,
                        rhs,
                        1.0,
                        Par::Seq,
                    );
                    let row_len = s.rows_per_image() * taps;
                    for (image, cols) in gi.chunks_exact_mut(in_image).zip(columns.chunks_exact(row_len)) {
                        columns_to_image(&s, cols, image);
                    }
                }
                (gw, gb)
            })
            .collect();
        let mut grad_matrix = vec![0.0f32; taps * s.cout];
        let mut grad_bias = vec![0.0f32; s.cout];
        for (gw, gb) in &partials {
            add_into(&mut grad_matrix, gw);
            add_into(&mut grad_bias, gb);
        }
        let grads = LayerGrads {
            weight: from_weight_matrix(&s, &grad_matrix),
            bias: grad_bias,
        };
        (grads, want_input.then_some(grad_in))
    }
}

/// Adds the bias to every row of `out` (`bias.len()` channels per row) and applies ELU (α = 1) in
/// place: burn's formula, `e^z − 1` for z ≤ 0. The exponentials are vectorised
/// ([`exp_non_positive_in_place`], within 2·10⁻⁷ of libm's `expf`): with libm's scalar `expf` they
/// were most of a training step (`docs/benchmarks.md`).
fn bias_and_elu(out: &mut [f32], bias: &[f32]) {
    for row in out.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
    // `min` maps NaN to 0 here; the select below leaves NaN (not ≤ 0) as it is.
    let mut exps: Vec<f32> = out.iter().map(|v| v.min(0.0)).collect();
    exp_non_positive_in_place(&mut exps);
    for (v, e) in out.iter_mut().zip(exps) {
        if *v <= 0.0 {
            *v = e - 1.0;
        }
    }
}

fn add_into(acc: &mut [f32], x: &[f32]) {
    for (a, x) in acc.iter_mut().zip(x) {
        *a += x;
    }
}

/// The input pixel a tap reads, or `None` in the padding.
fn tap_source(s: &LayerShape, out: usize, k: usize) -> Option<usize> {
    (out * s.stride + k).checked_sub(s.padding).filter(|&i| i < s.side_in)
}

/// One image's columns: a row per output pixel, holding the (ky, kx, channel) taps.
fn image_to_columns(s: &LayerShape, image: &[f32], columns: &mut [f32]) {
    let (side, cin, k) = (s.side_in, s.cin, s.kernel);
    let mut rows = columns.chunks_exact_mut(s.taps());
    for oy in 0..s.side_conv() {
        for ox in 0..s.side_conv() {
            let Some(row) = rows.next() else { return };
            for ky in 0..k {
                for kx in 0..k {
                    let dst = &mut row[(ky * k + kx) * cin..][..cin];
                    match (tap_source(s, oy, ky), tap_source(s, ox, kx)) {
                        (Some(iy), Some(ix)) => dst.copy_from_slice(&image[(iy * side + ix) * cin..][..cin]),
                        _ => dst.fill(0.0),
                    }
                }
            }
        }
    }
}

/// The adjoint of [`image_to_columns`]: each tap's gradient added to the pixel it read.
fn columns_to_image(s: &LayerShape, columns: &[f32], image: &mut [f32]) {
    let (side, cin, k) = (s.side_in, s.cin, s.kernel);
    let mut rows = columns.chunks_exact(s.taps());
    for oy in 0..s.side_conv() {
        for ox in 0..s.side_conv() {
            let Some(row) = rows.next() else { return };
            for ky in 0..k {
                let Some(iy) = tap_source(s, oy, ky) else { continue };
                for kx in 0..k {
                    let Some(ix) = tap_source(s, ox, kx) else { continue };
                    add_into(
                        &mut image[(iy * side + ix) * cin..][..cin],
                        &row[(ky * k + kx) * cin..][..cin],
                    );
                }
            }
        }
    }
}

/// Every weight's index in burn's `[cout][cin][ky][kx]` layout and in the `[(ky, kx, cin)][cout]`
/// matrix the products use, in that order.
fn weight_indices(s: &LayerShape) -> impl Iterator<Item = (usize, usize)> + '_ {
    let (k, cin, cout) = (s.kernel, s.cin, s.cout);
    (0..cout).flat_map(move |co| {
        (0..cin).flat_map(move |ci| {
            (0..k * k).map(move |tap| ((co * cin + ci) * k * k + tap, (tap * cin + ci) * cout + co))
        })
    })
}

/// burn's `[cout][cin][ky][kx]` → `[(ky, kx, cin)][cout]`.
fn to_weight_matrix(s: &LayerShape, weight: &[f32]) -> Vec<f32> {
    let mut m = vec![0.0f32; s.taps() * s.cout];
    for (burn, matrix) in weight_indices(s) {
        m[matrix] = weight[burn];
    }
    m
}

/// The inverse of [`to_weight_matrix`].
fn from_weight_matrix(s: &LayerShape, m: &[f32]) -> Vec<f32> {
    let mut w = vec![0.0f32; s.taps() * s.cout];
    for (burn, matrix) in weight_indices(s) {
        w[burn] = m[matrix];
    }
    w
}

fn channels_first_to_last(x: &[f32], images: usize, channels: usize, side: usize) -> Vec<f32> {
    let plane = side * side;
    let mut out = vec![0.0f32; images * channels * plane];
    out.par_chunks_mut(channels * plane)
        .zip(x.par_chunks(channels * plane))
        .for_each(|(dst, src)| {
            for c in 0..channels {
                for p in 0..plane {
                    dst[p * channels + c] = src[c * plane + p];
                }
            }
        });
    debug_assert_eq!(out.len(), images * channels * plane);
    out
}

fn channels_last_to_first(x: &[f32], images: usize, channels: usize, side: usize) -> Vec<f32> {
    let plane = side * side;
    let mut out = vec![0.0f32; images * channels * plane];
    out.par_chunks_mut(channels * plane)
        .zip(x.par_chunks(channels * plane))
        .for_each(|(dst, src)| {
            for p in 0..plane {
                for c in 0..channels {
                    dst[c * plane + p] = src[p * channels + c];
                }
            }
        });
    out
}

/// 3×3, stride 2, no padding, channels-last; returns the pooled map and each maximum's index.
/// Ties go to the first tap in (y, x) order.
fn max_pool_forward(s: &LayerShape, images: usize, act: &[f32]) -> (Vec<f32>, Vec<u32>) {
    let (side, c, out_side) = (s.side_conv(), s.cout, s.side_out());
    let in_image = side * side * c;
    let out_image = out_side * out_side * c;
    let mut pooled = vec![0.0f32; images * out_image];
    let mut argmax = vec![0u32; images * out_image];
    pooled
        .par_chunks_mut(out_image)
        .zip(argmax.par_chunks_mut(out_image))
        .enumerate()
        .for_each(|(img, (p, am))| {
            let base = img * in_image;
            for py in 0..out_side {
                for px in 0..out_side {
                    for ch in 0..c {
                        let mut best = f32::NEG_INFINITY;
                        let mut best_at = 0usize;
                        for dy in 0..3 {
                            for dx in 0..3 {
                                let at = ((py * 2 + dy) * side + px * 2 + dx) * c + ch;
                                if act[base + at] > best || dy + dx == 0 {
                                    best = act[base + at];
                                    best_at = base + at;
                                }
                            }
                        }
                        let o = (py * out_side + px) * c + ch;
                        p[o] = best;
                        am[o] = best_at as u32;
                    }
                }
            }
        });
    (pooled, argmax)
}

fn max_pool_backward(s: &LayerShape, images: usize, argmax: &[u32], grad_out: &[f32]) -> Vec<f32> {
    let in_image = s.side_conv() * s.side_conv() * s.cout;
    let out_image = s.side_out() * s.side_out() * s.cout;
    let mut grad = vec![0.0f32; images * in_image];
    grad.par_chunks_mut(in_image)
        .zip(argmax.par_chunks(out_image).zip(grad_out.par_chunks(out_image)))
        .enumerate()
        .for_each(|(img, (g, (am, go)))| {
            for (&at, &v) in am.iter().zip(go) {
                g[at as usize - img * in_image] += v;
            }
        });
    grad
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(cin: usize, cout: usize, kernel: usize, stride: usize, padding: usize, side_in: usize) -> LayerShape {
        LayerShape {
            cin,
            cout,
            kernel,
            stride,
            padding,
            side_in,
            max_pool: false,
        }
    }

    #[test]
    fn bias_and_elu_is_libms_elu_within_its_rounding() {
        let bias = [0.5f32, -0.25, 0.0];
        // 3,001 rows of 3 channels from −100 to 100 (the tail past the vector width included).
        let mut values: Vec<f32> = (0..9003).map(|i| (i as f32 - 4501.0) * 0.0222).collect();
        values.extend([f32::NAN, f32::NEG_INFINITY, f32::INFINITY]);
        let want: Vec<f32> = values
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let z = v + bias[i % 3];
                if z > 0.0 { z } else { z.exp() - 1.0 }
            })
            .collect();
        let mut got = values.clone();
        bias_and_elu(&mut got, &bias);
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            if w.is_nan() {
                assert!(g.is_nan(), "value {i}: {g} for NaN");
            } else {
                assert!(
                    g == w || (g - w).abs() <= 3e-7 * w.abs().max(1.0),
                    "value {i} ({}): {g} vs {w}",
                    values[i]
                );
            }
        }
        assert_eq!(got[9004], -1.0);
        assert_eq!(got[9005], f32::INFINITY);
    }

    #[test]
    fn weight_matrix_round_trips() {
        let s = shape(3, 4, 3, 2, 1, 8);
        let w: Vec<f32> = (0..s.cout * s.taps()).map(|i| i as f32).collect();
        assert_eq!(from_weight_matrix(&s, &to_weight_matrix(&s, &w)), w);
    }

    #[test]
    fn columns_to_image_is_the_adjoint_of_image_to_columns() {
        // <im2col(x), c> = <x, col2im(c)> for any x, c.
        let s = shape(2, 1, 3, 2, 1, 7);
        let x: Vec<f32> = (0..s.side_in * s.side_in * s.cin)
            .map(|i| ((i * 7) % 11) as f32 - 5.0)
            .collect();
        let c: Vec<f32> = (0..s.rows_per_image() * s.taps())
            .map(|i| ((i * 5) % 13) as f32 - 6.0)
            .collect();
        let mut cols = vec![0.0; c.len()];
        image_to_columns(&s, &x, &mut cols);
        let mut back = vec![0.0; x.len()];
        columns_to_image(&s, &c, &mut back);
        let lhs: f32 = cols.iter().zip(&c).map(|(a, b)| a * b).sum();
        let rhs: f32 = x.iter().zip(&back).map(|(a, b)| a * b).sum();
        assert_eq!(lhs, rhs);
    }

    #[test]
    fn mismatched_parameters_and_inputs_are_errors() {
        let s = shape(3, 4, 3, 2, 1, 8);
        let ok = LayerParams {
            weight: vec![0.0; 4 * 27],
            bias: vec![0.0; 4],
        };
        let short = LayerParams {
            weight: vec![0.0; 5],
            bias: vec![0.0; 4],
        };
        assert!(ConvStack::new(&[s], &[short]).is_err());
        let next = shape(5, 4, 3, 2, 1, 4);
        assert!(ConvStack::new(&[s, next], &[ok.clone(), ok.clone()]).is_err());
        let stack = ConvStack::new(&[s], std::slice::from_ref(&ok)).unwrap();
        assert!(matches!(
            stack.forward(2, &[0.0; 10], false),
            Err(StackError::Input { .. })
        ));
        let (_, tape) = stack.forward(1, &[0.0; 192], true).unwrap();
        assert!(matches!(
            stack.backward(tape.unwrap(), &[0.0; 3]),
            Err(StackError::Gradient { .. })
        ));
    }
}
