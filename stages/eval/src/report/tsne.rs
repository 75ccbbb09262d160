//! Exact t-SNE (van der Maaten & Hinton 2008), for Fig. 2's few hundred feature vectors.
//!
//! O(n²) per iteration, which is fine up to a few thousand points; the paper's figure shows a few
//! hundred. The steps follow the reference implementation: Gaussian affinities with a per-point
//! binary search for the perplexity, symmetrised; a small random start; early exaggeration; gradient
//! descent with momentum and per-coordinate gains under the Student-t kernel.

use ropeline_schemas::seeded::SplitMix64;

/// Iterations (at most) with exaggerated affinities, which lets clusters form before they settle.
const EXAGGERATION_ITERATIONS: usize = 250;
const EXAGGERATION: f64 = 12.0;
/// Binary-search steps and tolerance on the entropy for each point's Gaussian width.
const SEARCH_STEPS: usize = 64;
const ENTROPY_TOLERANCE: f64 = 1e-5;
/// Affinities below this are clamped, so log-ratios and divisions stay finite.
const MIN_P: f64 = 1e-12;

/// Embeds `points` in 2-D with exact t-SNE; the same `seed` gives the same result.
///
/// The perplexity is lowered to a third of the neighbours when there are few points (as with too
/// high a perplexity every point is everyone's neighbour). Vectors of unequal length are compared
/// as if padded with zeros and non-finite components count as zero, so odd input embeds instead of
/// failing. Fewer than two points map to the origin.
pub fn tsne(points: &[Vec<f32>], perplexity: f64, iterations: usize, seed: u64) -> Vec<[f64; 2]> {
    let n = points.len();
    if n < 2 {
        return vec![[0.0, 0.0]; n];
    }
    let max_perplexity = (n - 1) as f64 / 3.0;
    let perplexity = if perplexity.is_finite() {
        perplexity.min(max_perplexity).max(1.0)
    } else {
        max_perplexity
    };
    let p = joint_affinities(&squared_distances(points), n, perplexity);
    let mut y = initial_embedding(n, seed);
    descend(&p, &mut y, iterations);
    y.into_iter()
        .map(|[a, b]| [finite_or_zero(a), finite_or_zero(b)])
        .collect()
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

/// Row-major n×n squared Euclidean distances.
fn squared_distances(points: &[Vec<f32>]) -> Vec<f64> {
    let n = points.len();
    let mut d = vec![0.0; n * n];
    for i in 0..n {
        for j in (i + 1)..n {
            let v = squared_distance(&points[i], &points[j]);
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    d
}

fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    let len = a.len().max(b.len());
    (0..len)
        .map(|k| {
            let x = component(a, k) - component(b, k);
            x * x
        })
        .sum()
}

fn component(v: &[f32], k: usize) -> f64 {
    v.get(k).map(|&x| f64::from(x)).filter(|x| x.is_finite()).unwrap_or(0.0)
}

/// Symmetrised joint affinities `p_ij = (p_j|i + p_i|j) / 2n`, row-major.
fn joint_affinities(d: &[f64], n: usize, perplexity: f64) -> Vec<f64> {
    let mut cond = vec![0.0; n * n];
    for i in 0..n {
        let row = conditional_row(&d[i * n..(i + 1) * n], i, perplexity.ln());
        cond[i * n..(i + 1) * n].copy_from_slice(&row);
    }
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            if i != j {
                p[i * n + j] = ((cond[i * n + j] + cond[j * n + i]) / (2.0 * n as f64)).max(MIN_P);
            }
        }
    }
    p
}

/// `p_j|i` for one point: the Gaussian width found by binary search so the row's entropy (nats)
/// matches `target_entropy = ln(perplexity)`.
fn conditional_row(dist: &[f64], i: usize, target_entropy: f64) -> Vec<f64> {
    // Distances are shifted by the nearest neighbour's, which leaves the normalised row unchanged
    // but keeps exp() from underflowing to all zeros for far-apart data.
    let nearest = dist
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, &v)| v)
        .fold(f64::INFINITY, f64::min);
    let shifted: Vec<f64> = dist.iter().map(|&v| (v - nearest).max(0.0)).collect();
    let (mut beta, mut lo, mut hi) = (1.0, 0.0, f64::INFINITY);
    let mut row = gaussian_row(&shifted, i, beta);
    for _ in 0..SEARCH_STEPS {
        let h = entropy(&row);
        if (h - target_entropy).abs() < ENTROPY_TOLERANCE {
            break;
        }
        // Too much entropy means too wide a Gaussian: raise the precision beta, and vice versa.
        if h > target_entropy {
            lo = beta;
            beta = if hi.is_finite() { (beta + hi) / 2.0 } else { beta * 2.0 };
        } else {
            hi = beta;
            beta = (beta + lo) / 2.0;
        }
        row = gaussian_row(&shifted, i, beta);
    }
    row
}

/// The normalised row `exp(-beta d_ij)` with `p_i|i = 0`; the nearest neighbour has weight 1
/// before normalising, so the sum is never zero.
fn gaussian_row(shifted: &[f64], i: usize, beta: f64) -> Vec<f64> {
    let mut row: Vec<f64> = shifted
        .iter()
        .enumerate()
        .map(|(j, &d)| if j == i { 0.0 } else { (-beta * d).exp() })
        .collect();
    let sum: f64 = row.iter().sum();
    if sum > 0.0 {
        row.iter_mut().for_each(|v| *v /= sum);
    }
    row
}

/// Shannon entropy (nats) of a normalised row.
fn entropy(row: &[f64]) -> f64 {
    -row.iter().filter(|&&p| p > 0.0).map(|&p| p * p.ln()).sum::<f64>()
}

/// A small Gaussian cloud (σ = 1e-4 as in the paper's reference code), from the seed.
fn initial_embedding(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = SplitMix64::new(seed);
    (0..n).map(|_| [1e-4 * rng.gaussian(), 1e-4 * rng.gaussian()]).collect()
}

/// Gradient descent with momentum and adaptive gains (Jacobs 1988), as in the reference code.
fn descend(p: &[f64], y: &mut [[f64; 2]], iterations: usize) {
    let n = y.len();
    // The "auto" learning rate of openTSNE / scikit-learn: scales with n, so small sets do not
    // overshoot and large ones do not crawl.
    let learning_rate = (n as f64 / EXAGGERATION / 4.0).max(50.0);
    let mut velocity = vec![[0.0; 2]; n];
    let mut gains = vec![[1.0_f64; 2]; n];
    let exaggerated = EXAGGERATION_ITERATIONS.min(iterations / 4);
    for it in 0..iterations {
        let (exaggeration, momentum) = if it < exaggerated {
            (EXAGGERATION, 0.5)
        } else {
            (1.0, 0.8)
        };
        let grad = gradient(p, y, exaggeration);
        for i in 0..n {
            for k in 0..2 {
                let g = grad[i][k];
                // Grow the step where the gradient keeps its direction, shrink it where it flips.
                gains[i][k] = if (g > 0.0) != (velocity[i][k] > 0.0) {
                    gains[i][k] + 0.2
                } else {
                    (gains[i][k] * 0.8).max(0.01)
                };
                velocity[i][k] = momentum * velocity[i][k] - learning_rate * gains[i][k] * g;
                y[i][k] += velocity[i][k];
            }
        }
        center(y);
    }
}

/// dC/dy_i = 4 Σ_j (exaggeration·p_ij − q_ij) (1 + |y_i − y_j|²)⁻¹ (y_i − y_j).
fn gradient(p: &[f64], y: &[[f64; 2]], exaggeration: f64) -> Vec<[f64; 2]> {
    let n = y.len();
    let mut kernel = vec![0.0; n * n];
    let mut z = 0.0;
    for i in 0..n {
        for j in (i + 1)..n {
            let (dx, dy) = (y[i][0] - y[j][0], y[i][1] - y[j][1]);
            let k = 1.0 / (1.0 + dx * dx + dy * dy);
            kernel[i * n + j] = k;
            kernel[j * n + i] = k;
            z += 2.0 * k;
        }
    }
    let z = z.max(f64::MIN_POSITIVE);
    let mut grad = vec![[0.0; 2]; n];
    for i in 0..n {
        for j in 0..n {
            let k = kernel[i * n + j];
            let force = 4.0 * (exaggeration * p[i * n + j] - k / z) * k;
            grad[i][0] += force * (y[i][0] - y[j][0]);
            grad[i][1] += force * (y[i][1] - y[j][1]);
        }
    }
    grad
}

/// Keeps the embedding centred on the origin (the cost is translation-invariant, drift is noise).
fn center(y: &mut [[f64; 2]]) {
    let n = y.len() as f64;
    let mean = y.iter().fold([0.0, 0.0], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    y.iter_mut().for_each(|p| {
        p[0] -= mean[0];
        p[1] -= mean[1];
    });
}
