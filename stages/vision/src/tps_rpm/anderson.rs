//! Anderson acceleration of Sinkhorn's column potentials (Walker & Ni 2011, "type II").
//!
//! One Sinkhorn iteration (a row pass, then a column normalisation) is a fixed-point map
//! `x ↦ F(x)` on the column potentials `x = ln v`. At low temperatures, where the Gibbs matrix is
//! nearly a permutation, that map contracts slowly and plain Sinkhorn needs hundreds of
//! iterations to meet its tolerance. Anderson's step takes the last `memory` residuals
//! `f_k = F(x_k) − x_k` and moves to the combination of the recent `F(x_k)` whose residuals
//! cancel best (a least-squares problem of `memory` unknowns), which on the evaluation's rope
//! pairs cuts the iterations about fourfold for the same tolerance.
//!
//! The tolerance is still tested on the plain map's step (`F(x_k)` against `x_k`), so an
//! accelerated soft-assign stops on the same criterion as a plain one, and it ends on a plain
//! column normalisation (the caller stops before accelerating). A step that is not finite falls
//! back to `F(x_k)`, and so does every step once the residual is within [`PLAIN_BELOW`] of
//! convergence, where f32 rounding is all the least squares would see (a tolerance of 0 runs
//! Sinkhorn that far). This module does not run Sinkhorn itself (see `soft_assign`).

use super::kernels::{Kernels, POTENTIAL_LIMIT};

/// Anderson's state over one soft-assign: the current potentials and the last `memory`
/// differences of residuals and of map values, allocated once per registration.
pub(super) struct Anderson {
    memory: usize,
    cols: usize,
    /// The iterate the last Sinkhorn iteration started from, `ln v`.
    x: Vec<f32>,
    /// `F(x)` and its residual of the latest step (until `differences` runs, the step before).
    g_last: Vec<f32>,
    f_last: Vec<f32>,
    /// Whether a step of this soft-assign came before the latest one, so the differences
    /// `differences` wrote into the ring's next slot are real.
    have_prev: bool,
    /// `memory` rows of `cols`: `Δf` and `Δg` of the last steps, a ring.
    df: Vec<f32>,
    dg: Vec<f32>,
    /// `Δfᵢ · Δfⱼ` of the ring's rows, `memory × memory`.
    gram: Vec<f64>,
    /// Rows of the ring in use, and the row the next step writes.
    len: usize,
    next: usize,
    /// Scratch: this step's `F(x)`, the least-squares system.
    g: Vec<f32>,
    system: Vec<f64>,
    rhs: Vec<f64>,
}

impl Anderson {
    pub(super) fn new(memory: usize, cols: usize) -> Self {
        Self {
            memory,
            cols,
            x: vec![0.0; cols],
            g_last: vec![0.0; cols],
            f_last: vec![0.0; cols],
            have_prev: false,
            df: vec![0.0; memory * cols],
            dg: vec![0.0; memory * cols],
            gram: vec![0.0; memory * memory],
            len: 0,
            next: 0,
            g: vec![0.0; cols],
            system: vec![0.0; memory * memory],
            rhs: vec![0.0; memory],
        }
    }

    /// Starts a soft-assign from the column scales `v`, forgetting the previous map's history.
    pub(super) fn restart<K: Kernels>(&mut self, k: K, v: &[f32]) {
        if self.memory == 0 {
            return;
        }
        k.potentials(v, &mut self.x);
        self.have_prev = false;
        self.len = 0;
        self.next = 0;
    }

    /// `v` holds `F(x)` of the iterate the last Sinkhorn iteration started from; replaces it with
    /// the accelerated next iterate.
    pub(super) fn step<K: Kernels>(&mut self, k: K, v: &mut [f32]) {
        if self.memory == 0 {
            return;
        }
        k.potentials(v, &mut self.g);
        let largest = self.differences();
        if largest < PLAIN_BELOW {
            // Near f32's rounding the residuals are noise the least squares would extrapolate:
            // plain steps from here, the history forgotten.
            self.x.copy_from_slice(&self.g);
            self.have_prev = false;
            self.len = 0;
            self.next = 0;
            return;
        }
        if self.have_prev {
            self.remember(k);
        }
        self.have_prev = true;
        let solved = self.solve(k);
        self.combine(solved);
        k.scales(&self.x, v);
    }

    /// One pass over the columns: this step's residual `f = g − x` (into `f_last`, and `g` into
    /// `g_last`), its largest entry (returned), and `Δf`, `Δg` from the previous step
    /// into the ring's next slot (taken into the ring by `remember` only when there was a previous
    /// step of this soft-assign; otherwise the slot is outside the ring and unread).
    fn differences(&mut self) -> f32 {
        let (cols, slot) = (self.cols, self.next);
        let df = &mut self.df[slot * cols..(slot + 1) * cols];
        let dg = &mut self.dg[slot * cols..(slot + 1) * cols];
        let mut largest = 0.0f32;
        for ((((df, dg), (fp, gp)), &g), &x) in df
            .iter_mut()
            .zip(dg.iter_mut())
            .zip(self.f_last.iter_mut().zip(self.g_last.iter_mut()))
            .zip(&self.g)
            .zip(&self.x)
        {
            let f = g - x;
            largest = largest.max(f.abs());
            *df = f - *fp;
            *dg = g - *gp;
            *fp = f;
            *gp = g;
        }
        largest
    }

    /// Takes the slot `differences` wrote into the ring and updates the Gram matrix's row and
    /// column of it.
    fn remember<K: Kernels>(&mut self, k: K) {
        let (cols, slot) = (self.cols, self.next);
        self.len = (self.len + 1).min(self.memory);
        self.next = (self.next + 1) % self.memory;
        let m = self.memory;
        let new = &self.df[slot * cols..(slot + 1) * cols];
        for other in 0..self.len {
            let dot = k.dot64(new, &self.df[other * cols..(other + 1) * cols]);
            self.gram[slot * m + other] = dot;
            self.gram[other * m + slot] = dot;
        }
    }

    /// `x = g − Σ γ_k Δg_k` (just `g` when the least squares failed or the step is not finite),
    /// within the potentials' limits, in one pass.
    fn combine(&mut self, solved: bool) {
        let cols = self.cols;
        let x = &mut self.x;
        x.copy_from_slice(&self.g);
        if solved {
            for (dg, &w) in self.dg.chunks_exact(cols).zip(&self.rhs[..self.len]) {
                let w = w as f32;
                for (x, &d) in x.iter_mut().zip(dg) {
                    *x -= w * d;
                }
            }
        }
        let mut finite = true;
        for x in x.iter_mut() {
            finite &= x.is_finite();
            *x = x.clamp(-POTENTIAL_LIMIT, POTENTIAL_LIMIT);
        }
        if !finite {
            for (x, &g) in x.iter_mut().zip(&self.g) {
                *x = g.clamp(-POTENTIAL_LIMIT, POTENTIAL_LIMIT);
            }
        }
    }

    /// The weights `γ` minimising `|f − Δf γ|²` over the ring's rows, by the normal equations
    /// with a small ridge (the rows are nearly dependent once Sinkhorn has almost converged),
    /// left in `rhs[..len]`; false when there is no history yet or the system is singular.
    fn solve<K: Kernels>(&mut self, k: K) -> bool {
        let (m, n) = (self.memory, self.len);
        if n == 0 {
            return false;
        }
        let trace: f64 = (0..n).map(|i| self.gram[i * m + i]).sum();
        if !(trace > 0.0 && trace.is_finite()) {
            return false;
        }
        for i in 0..n {
            for j in 0..n {
                self.system[i * n + j] = self.gram[i * m + j];
            }
            self.system[i * n + i] += RIDGE * trace;
            self.rhs[i] = k.dot64(&self.df[i * self.cols..(i + 1) * self.cols], &self.f_last);
        }
        solve_in_place(&mut self.system[..n * n], &mut self.rhs[..n])
    }
}

/// Steps whose largest residual is under this (in potential units, a relative change of the
/// scales) are left plain.
pub(super) const PLAIN_BELOW: f32 = 1e-4;

/// The ridge of the least-squares system, relative to its trace.
const RIDGE: f64 = 1e-10;

/// Solves the `n × n` system `a x = b` (row-major) by Gaussian elimination with partial pivoting,
/// leaving `x` in `b`; false when a pivot vanishes or the solution is not finite.
fn solve_in_place(a: &mut [f64], b: &mut [f64]) -> bool {
    let n = b.len();
    for c in 0..n {
        let pivot = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .unwrap_or(c);
        if a[pivot * n + c].abs() < f64::MIN_POSITIVE {
            return false;
        }
        for k in 0..n {
            a.swap(c * n + k, pivot * n + k);
        }
        b.swap(c, pivot);
        for r in c + 1..n {
            let factor = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= factor * a[c * n + k];
            }
            b[r] -= factor * b[c];
        }
    }
    for c in (0..n).rev() {
        let tail: f64 = (c + 1..n).map(|k| a[c * n + k] * b[k]).sum();
        b[c] = (b[c] - tail) / a[c * n + c];
    }
    b.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tps_rpm::kernels::Portable;

    /// A linear contraction `F(x) = A x + c` with slow modes, written as scales `v = e^x`.
    fn linear_map(x: &[f32]) -> Vec<f32> {
        let rates = [0.99f32, 0.95, 0.9, 0.5];
        x.iter()
            .enumerate()
            .map(|(i, &x)| rates[i % 4] * x + 0.01 * (i as f32 + 1.0))
            .collect()
    }

    /// Steps until the plain map moves the potentials by under 1e-5, and where they end.
    fn converge(memory: usize) -> (usize, Vec<f32>) {
        let cols = 12;
        let mut anderson = Anderson::new(memory, cols);
        let mut v = vec![1.0f32; cols];
        anderson.restart(Portable, &v);
        for k in 1..=5000 {
            let x: Vec<f32> = v.iter().map(|v| v.ln()).collect();
            let fx = linear_map(&x);
            let step = fx.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            v = fx.iter().map(|x| x.exp()).collect();
            if step < 1e-5 {
                return (k, fx);
            }
            anderson.step(Portable, &mut v);
        }
        (usize::MAX, Vec::new())
    }

    #[test]
    fn anderson_converges_to_the_same_fixed_point_in_far_fewer_steps() {
        let (plain, _) = converge(0);
        let (accelerated, x) = converge(4);
        assert!(plain > 500, "plain fixed-point iteration took {plain}");
        assert!(accelerated < 30, "Anderson took {accelerated} (plain {plain})");
        // The fixed point of x = r x + c is c / (1 − r).
        let rates = [0.99f32, 0.95, 0.9, 0.5];
        for (i, x) in x.iter().enumerate() {
            let want = 0.01 * (i as f32 + 1.0) / (1.0 - rates[i % 4]);
            assert!((x - want).abs() < 1e-3 * want.max(1.0), "potential {i}: {x} vs {want}");
        }
    }

    #[test]
    fn small_systems_solve_exactly_and_singular_ones_are_refused() {
        let mut a = vec![4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        let mut b = vec![5.0, 5.0, 3.0];
        assert!(solve_in_place(&mut a, &mut b));
        for (x, want) in b.iter().zip([1.0, 1.0, 1.0]) {
            assert!((x - want).abs() < 1e-12, "{b:?}");
        }
        let mut singular = vec![1.0, 2.0, 2.0, 4.0];
        assert!(!solve_in_place(&mut singular, &mut [1.0, 2.0]));
    }
}
