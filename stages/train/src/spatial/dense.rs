//! A fully connected layer with its backward pass, and softmax cross-entropy over rows of logits
//! (optionally over only the classes a row allows): the spatial model's heads and losses.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `y = x · W + b` for rows of `inputs` values; `weight` is `[inputs][outputs]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Dense {
    /// Zero weights and bias of the right sizes (the shape of a gradient).
    pub fn zeros(inputs: usize, outputs: usize) -> Self {
        Self {
            inputs,
            outputs,
            weight: vec![0.0; inputs * outputs],
            bias: vec![0.0; outputs],
        }
    }

    /// `rows` rows of `x` through the layer.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = vec![0.0f32; rows * self.outputs];
        product(&mut y, rows, self.outputs, x, self.inputs, false, &self.weight, false);
        for row in y.chunks_exact_mut(self.outputs) {
            for (v, b) in row.iter_mut().zip(&self.bias) {
                *v += b;
            }
        }
        y
    }

    /// The gradients of the weights and bias and, when asked, of the input, given the input `x`
    /// and the gradient with respect to the output.
    pub fn backward(&self, x: &[f32], grad: &[f32], rows: usize, want_input: bool) -> (Dense, Option<Vec<f32>>) {
        let mut g = Dense::zeros(self.inputs, self.outputs);
        product(&mut g.weight, self.inputs, self.outputs, x, rows, true, grad, false);
        for row in grad.chunks_exact(self.outputs) {
            for (b, v) in g.bias.iter_mut().zip(row) {
                *b += v;
            }
        }
        let input = want_input.then(|| {
            let mut gx = vec![0.0f32; rows * self.inputs];
            product(
                &mut gx,
                rows,
                self.inputs,
                grad,
                self.outputs,
                false,
                &self.weight,
                true,
            );
            gx
        });
        (g, input)
    }
}

/// `out (m × n) = op(a) · op(b)`, where `a` is stored row-major with `a_cols` columns (`m × a_cols`,
/// or `a_cols × m` when `a_t`), and `b` likewise (`k × n`, or `n × k` when `b_t`).
#[allow(clippy::too_many_arguments)]
fn product(out: &mut [f32], m: usize, n: usize, a: &[f32], a_cols: usize, a_t: bool, b: &[f32], b_t: bool) {
    let k = if a_t { a.len() / m.max(1) } else { a_cols };
    let lhs = if a_t {
        MatRef::from_row_major_slice(a, a_cols, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, a_cols)
    };
    let rhs = if b_t {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    matmul(
        MatMut::from_row_major_slice_mut(out, m, n),
        Accum::Replace,
        lhs,
        rhs,
        1.0,
        Par::Seq,
    );
}

/// The mean softmax cross-entropy of `rows` rows of `classes` logits against `labels`, and its
/// gradient with respect to the logits. With `allowed`, a row's softmax runs over only the
/// classes it allows (the label's class must be one of them); the others get no probability and
/// no gradient.
pub fn softmax_cross_entropy(
    logits: &[f32],
    classes: usize,
    labels: &[u32],
    allowed: Option<&[bool]>,
) -> (f64, Vec<f32>) {
    let rows = labels.len();
    let mut grad = vec![0.0f32; logits.len()];
    let mut total = 0.0f64;
    for (r, &label) in labels.iter().enumerate() {
        let row = &logits[r * classes..][..classes];
        let ok = |c: usize| allowed.is_none_or(|a| a[r * classes + c] || c == label as usize);
        let max = (0..classes)
            .filter(|&c| ok(c))
            .map(|c| row[c])
            .fold(f32::NEG_INFINITY, f32::max);
        let g = &mut grad[r * classes..][..classes];
        let mut sum = 0.0f64;
        for c in (0..classes).filter(|&c| ok(c)) {
            let e = f64::from(row[c] - max).exp();
            g[c] = e as f32;
            sum += e;
        }
        total += sum.ln() - f64::from(row[label as usize] - max);
        let scale = 1.0 / (sum * rows as f64);
        for v in g.iter_mut() {
            *v = (f64::from(*v) * scale) as f32;
        }
        g[label as usize] -= 1.0 / rows as f32;
    }
    (total / rows.max(1) as f64, grad)
}

/// The index of each row's largest value among the classes it allows (the first of equals).
pub fn argmax_rows(logits: &[f32], classes: usize, allowed: Option<&[bool]>) -> Vec<u32> {
    logits
        .chunks_exact(classes)
        .enumerate()
        .map(|(r, row)| {
            let ok = |c: usize| allowed.is_none_or(|a| a[r * classes + c]);
            let best = (0..classes)
                .filter(|&c| ok(c))
                .fold(None, |best: Option<usize>, c| match best {
                    Some(b) if row[b] >= row[c] => Some(b),
                    _ => Some(c),
                });
            best.unwrap_or(0) as u32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer() -> Dense {
        Dense {
            inputs: 3,
            outputs: 2,
            weight: vec![0.5, -1.0, 0.25, 2.0, -0.75, 0.1],
            bias: vec![0.2, -0.3],
        }
    }

    #[test]
    fn forward_is_x_times_w_plus_b() {
        let y = layer().forward(&[1.0, 2.0, 3.0, 0.0, -1.0, 0.5], 2);
        let want = [
            0.5 + 0.5 - 2.25 + 0.2,
            -1.0 + 4.0 + 0.3 - 0.3,
            -0.25 - 0.375 + 0.2,
            -2.0 + 0.05 - 0.3,
        ];
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{y:?} vs {want:?}");
        }
    }

    /// The loss of the layer's output against fixed labels, for finite differences.
    fn loss(l: &Dense, x: &[f32]) -> f64 {
        softmax_cross_entropy(&l.forward(x, 2), 2, &[1, 0], None).0
    }

    #[test]
    fn backward_matches_finite_differences() {
        let l = layer();
        let x = vec![1.0, 2.0, 3.0, 0.0, -1.0, 0.5];
        let (_, g_out) = softmax_cross_entropy(&l.forward(&x, 2), 2, &[1, 0], None);
        let (g, gx) = l.backward(&x, &g_out, 2, true);
        let gx = gx.unwrap();
        let h = 1e-3f32;
        for i in 0..l.weight.len() {
            let (mut up, mut down) = (l.clone(), l.clone());
            up.weight[i] += h;
            down.weight[i] -= h;
            let numeric = (loss(&up, &x) - loss(&down, &x)) / (2.0 * f64::from(h));
            assert!(
                (numeric - f64::from(g.weight[i])).abs() < 1e-3,
                "w{i}: {numeric} vs {}",
                g.weight[i]
            );
        }
        for i in 0..x.len() {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss(&l, &up) - loss(&l, &down)) / (2.0 * f64::from(h));
            assert!(
                (numeric - f64::from(gx[i])).abs() < 1e-3,
                "x{i}: {numeric} vs {}",
                gx[i]
            );
        }
    }

    #[test]
    fn masked_classes_get_no_probability_and_no_gradient() {
        let logits = [5.0, 0.0, 0.0, 9.0];
        let allowed = [false, true, true, false];
        let (loss, grad) = softmax_cross_entropy(&logits, 4, &[2], Some(&allowed));
        assert!((loss - 2f64.ln()).abs() < 1e-6, "{loss}");
        assert_eq!((grad[0], grad[3]), (0.0, 0.0));
        assert!((grad[1] - 0.5).abs() < 1e-6 && (grad[2] + 0.5).abs() < 1e-6, "{grad:?}");
        assert_eq!(argmax_rows(&logits, 4, Some(&allowed)), vec![1]);
        assert_eq!(argmax_rows(&logits, 4, None), vec![3]);
    }
}
