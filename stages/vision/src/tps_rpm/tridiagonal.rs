//! Householder tridiagonalisation of the TPS fit's symmetric system, `A = V T Vᵀ`, in f32 over
//! packed lower storage, written for the one shape TPS-RPM needs (one matrix of a few hundred rows
//! per registration, sequential).
//!
//! Why not `faer`'s: at 397 rows its f64 reduction took 5.4–6.3 ms, 29% of a 400-point
//! registration, and its f32 one was no faster. Each step of the reduction is one pass
//! over the trailing matrix, and at this size the pass is bound by moving the matrix through the
//! cache, not by arithmetic. Here:
//! - The matrix is the lower triangle only, column by column (half the bytes of a full matrix),
//!   in f32 (half again): 315 KB at 397 rows, which stays in a core's L2.
//! - Each step's rank-2 update `A ← A − v wᵀ − w vᵀ` and the next step's product `A v'` are one
//!   pass, two columns at a time, not two (the next reflector `v'` needs only the first column of
//!   the updated matrix, which is updated first).
//! - Every column ends in 7 zeros, so the pass runs whole 8-lane vectors into them instead of a
//!   masked last vector (masked stores are slow on AMD; `perf` share of the reduction at 400
//!   points 21.8 → 20.1%).
//! - The reflectors are built in f64 and stored rounded to f32 with `τ = 2 / vᵀv` recomputed from
//!   the stored `v`, so applied in f64 each is exactly orthogonal; only `T` carries the f32
//!   rounding, a backward error of a few f32 ulps of `‖A‖`. On the bench's 400-point rope that
//!   moves the fit's non-affine part `K c` by 6·10⁻⁵ of its size at the smallest bending weight
//!   (the soft-assign's targets are f32 already).
//!
//! Measured no faster (in-process alternation on the bench's pairs, `docs/tps-rpm.md`): LAPACK's
//! blocked form (`sytrd`/`latrd`, panels of 16: each step's product reads the matrix without
//! writing it, and the panel's rank-2 updates are applied together) took 0.97–1.02× this one's
//! time at 100–400 points. Its read-only product runs at the same L2 bandwidth as the fused pass,
//! and the corrections for the panel's own reflectors took back what the halved traffic gave.
//!
//! The pass runs on AVX2 and FMA when the CPU has them (detected at run time), on plain loops
//! otherwise. This module does not solve systems or apply `V`; see `tps_fit`.

use super::kernels::wide_vectors;

/// A symmetric n×n matrix by its lower triangle, column-major: column j holds rows j..n, then
/// [`PAD`] zeros, so a pass may run whole vectors past the last row.
pub(super) struct PackedLower {
    n: usize,
    data: Vec<f32>,
}

impl PackedLower {
    /// The matrix with `a(i, j)` for `i >= j`.
    #[cfg(test)]
    pub(super) fn from_fn(n: usize, mut a: impl FnMut(usize, usize) -> f64) -> Self {
        Self::from_columns(n, |j, column| {
            for (offset, e) in column.iter_mut().enumerate() {
                *e = a(j + offset, j) as f32;
            }
        })
    }

    /// The matrix whose column j (rows j..n) `fill(j, column)` writes.
    pub(super) fn from_columns(n: usize, mut fill: impl FnMut(usize, &mut [f32])) -> Self {
        let mut data = vec![0.0; n * (n + 1) / 2 + n * PAD];
        let mut start = 0;
        for j in 0..n {
            fill(j, &mut data[start..start + n - j]);
            start += n - j + PAD;
        }
        Self { n, data }
    }

    /// Where column j (row j, its diagonal, first) starts in `data`.
    fn column(&self, j: usize) -> usize {
        j * (self.n + PAD) - j * j.saturating_sub(1) / 2
    }

    /// `a(i, j)`, `i >= j`.
    #[cfg(test)]
    pub(super) fn get(&self, i: usize, j: usize) -> f32 {
        self.data[self.at(i, j)]
    }

    fn at(&self, i: usize, j: usize) -> usize {
        self.column(j) + (i - j)
    }
}

/// `H = I − τ v vᵀ` with `v` 0 above row `k + 1`, 1 there.
pub(super) struct Reflector {
    pub tau: f64,
    /// `v` from row `k + 1` on (the first entry is 1).
    pub tail: Vec<f32>,
}

/// `A = V T Vᵀ`, `V = H₀ H₁ ⋯ H_{n−2}`.
pub(super) struct Reduction {
    pub diagonal: Vec<f64>,
    pub off_diagonal: Vec<f64>,
    pub reflectors: Vec<Reflector>,
}

/// Reduces `a` to tridiagonal form (LAPACK's `sytd2` on the lower triangle, with the update and
/// the next product fused).
pub(super) fn tridiagonalise(mut a: PackedLower) -> Reduction {
    let n = a.n;
    let mut out = Reduction {
        diagonal: vec![0.0; n],
        off_diagonal: vec![0.0; n.saturating_sub(1)],
        reflectors: Vec::with_capacity(n.saturating_sub(1)),
    };
    if n == 0 {
        return out;
    }
    let wide = wide_vectors();
    // v: this step's reflector; next: the next step's; w: this step's update vector; y: A next.
    // Padded like the columns; the padding stays 0 (its v, w and x are 0, so updates add 0).
    let [mut v, mut next, mut w, mut y] = std::array::from_fn(|_| vec![0.0f32; n + PAD]);
    let mut tau = 0.0;
    if n >= 2 {
        let beta;
        (tau, beta) = reflector(&a, 0, &mut v);
        out.off_diagonal[0] = beta;
        // The first product, with nothing to update yet (w = 0).
        pass(&mut a, 1, Update { v: &w, w: &w }, &v, &mut y, wide);
    }
    out.diagonal[0] = f64::from(a.data[0]);
    for k in 0..n - 1 {
        update_vector(tau, &v[k + 1..n], &y[k + 1..n], &mut w[k + 1..n]);
        let c = k + 1;
        // Column c first: the next reflector is made from it.
        let (vc, wc) = (v[c], w[c]);
        let start = a.at(c, c);
        for (e, (vi, wi)) in a.data[start..start + n - c].iter_mut().zip(v[c..].iter().zip(&w[c..])) {
            *e -= vi * wc + wi * vc;
        }
        out.diagonal[c] = f64::from(a.data[start]);
        let mut next_tau = 0.0;
        if c + 1 < n {
            let beta;
            (next_tau, beta) = reflector(&a, c, &mut next);
            out.off_diagonal[c] = beta;
            y[c + 1..].fill(0.0);
            pass(&mut a, c + 1, Update { v: &v, w: &w }, &next, &mut y, wide);
        }
        out.reflectors.push(Reflector {
            tau,
            tail: v[k + 1..n].to_vec(),
        });
        std::mem::swap(&mut v, &mut next);
        tau = next_tau;
    }
    out
}

/// The reflector that zeroes column k below row k + 1, into `v` (rows k + 1.. written): its τ
/// (for the stored, rounded `v`) and `β`, the column's new entry at row k + 1.
fn reflector(a: &PackedLower, k: usize, v: &mut [f32]) -> (f64, f64) {
    let start = a.at(k + 1, k);
    let column = &a.data[start..start + a.n - k - 1];
    let alpha = f64::from(column[0]);
    let rest: f64 = column[1..].iter().map(|&x| f64::from(x).powi(2)).sum();
    v[k + 1] = 1.0;
    if rest == 0.0 {
        v[k + 2..].fill(0.0);
        return (0.0, alpha);
    }
    let beta = -alpha.signum() * (alpha * alpha + rest).sqrt();
    let scale = 1.0 / (alpha - beta);
    for (vi, &x) in v[k + 2..].iter_mut().zip(&column[1..]) {
        *vi = (f64::from(x) * scale) as f32;
    }
    let norm2: f64 = v[k + 1..].iter().map(|&x| f64::from(x).powi(2)).sum();
    (2.0 / norm2, beta)
}

/// `w = p − ½ τ (pᵀv) v` with `p = τ y`, `y = A v` (all from row k + 1 on), so the step's
/// two-sided reflection is `A ← A − v wᵀ − w vᵀ`.
fn update_vector(tau: f64, v: &[f32], y: &[f32], w: &mut [f32]) {
    let yv: f64 = y.iter().zip(v).map(|(&y, &v)| f64::from(y) * f64::from(v)).sum();
    let half = 0.5 * tau * tau * yv;
    for ((wi, &yi), &vi) in w.iter_mut().zip(y).zip(v) {
        *wi = (tau * f64::from(yi) - half * f64::from(vi)) as f32;
    }
}

/// The lanes of the pass's vectors.
const LANES: usize = 8;

/// Zeros after each column (and each vector) of the reduction: a pass over rows `below..n` runs
/// to the next multiple of [`LANES`] instead of finishing with a partial vector.
const PAD: usize = LANES - 1;

/// The rank-2 update `A ← A − v wᵀ − w vᵀ` a pass applies.
#[derive(Clone, Copy)]
struct Update<'a> {
    v: &'a [f32],
    w: &'a [f32],
}

/// Over the trailing matrix (rows and columns `s..n`): applies `update` and adds `A x` (the
/// updated `A`) to `y`, two columns at a time.
fn pass(a: &mut PackedLower, s: usize, update: Update<'_>, x: &[f32], y: &mut [f32], wide: bool) {
    let n = a.n;
    let Update { v, w } = update;
    let mut j = s;
    while j < n {
        let pair = n - j >= 2;
        let width = if pair { 2 } else { 1 };
        // The rows both columns share below their own diagonal block.
        let below = j + width;
        let mut sums = [0.0f32; 2];
        if pair && below < n {
            // Whole vectors: the padding past row n is 0 in the columns and in v, w, x and y.
            let len = (n - below).next_multiple_of(LANES);
            let (first, second) = (a.at(below, j), a.at(below, j + 1));
            let (head, tail) = a.data.split_at_mut(second);
            let columns = [&mut head[first..first + len], &mut tail[..len]];
            // Written out: the `map` closure was compiled out of line, a call per pair.
            let scalars = [[v[j], w[j], x[j]], [v[j + 1], w[j + 1], x[j + 1]]];
            let rows = Rows {
                v: &v[below..below + len],
                w: &w[below..below + len],
                x: &x[below..below + len],
            };
            sums = column_pair(columns, rows, &mut y[below..below + len], scalars, wide);
        }
        // The diagonal block, and a last single column in full.
        let end = if pair { below } else { n };
        for (r, &partial) in sums.iter().enumerate().take(width) {
            let c = j + r;
            let start = a.at(c, c);
            let column = &mut a.data[start..start + end - c];
            let (vc, wc, xc) = (v[c], w[c], x[c]);
            let diagonal = column[0] - 2.0 * vc * wc;
            column[0] = diagonal;
            let mut sum = partial + diagonal * xc;
            for (offset, e) in column.iter_mut().enumerate().skip(1) {
                let i = c + offset;
                let updated = *e - (v[i] * wc + w[i] * vc);
                *e = updated;
                sum += updated * x[i];
                y[i] += updated * xc;
            }
            y[c] += sum;
        }
        j += width;
    }
}

/// The per-row vectors of a column pair's shared rows.
struct Rows<'a> {
    v: &'a [f32],
    w: &'a [f32],
    x: &'a [f32],
}

/// For two columns (their rows below both diagonals; `[v_c, w_c, x_c]` of each column in
/// `scalars`): `a ← a − (v w_c + w v_c)`, `y += a x_c`; returns each column's `Σ a x`.
fn column_pair(
    columns: [&mut [f32]; 2],
    rows: Rows<'_>,
    y: &mut [f32],
    scalars: [[f32; 3]; 2],
    wide: bool,
) -> [f32; 2] {
    let len = y.len();
    assert!(columns.iter().all(|c| c.len() == len) && [rows.v, rows.w, rows.x].iter().all(|r| r.len() >= len));
    // The pass hands over whole vectors (the columns' padding); anything else runs plainly.
    #[cfg(target_arch = "x86_64")]
    if wide && len.is_multiple_of(LANES) {
        // SAFETY: `wide` comes from `wide_vectors`, which says this CPU has AVX2 and FMA; the
        // lengths are checked above and are whole vectors.
        return unsafe { avx2::column_pair(columns, [rows.v, rows.w, rows.x], y, scalars) };
    }
    let _ = wide;
    column_pair_portable(columns, rows, y, scalars)
}

fn column_pair_portable(columns: [&mut [f32]; 2], rows: Rows<'_>, y: &mut [f32], scalars: [[f32; 3]; 2]) -> [f32; 2] {
    let mut sums = [0.0f32; 2];
    for (column, (sum, [vc, wc, xc])) in columns.into_iter().zip(sums.iter_mut().zip(scalars)) {
        for (((e, yi), (vi, wi)), xi) in column
            .iter_mut()
            .zip(y.iter_mut())
            .zip(rows.v.iter().zip(rows.w))
            .zip(rows.x)
        {
            let updated = *e - (vi * wc + wi * vc);
            *e = updated;
            *sum += updated * xi;
            *yi += updated * xc;
        }
    }
    sums
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use crate::tps_rpm::kernels_avx2::sum_lanes;

    const W: usize = 8;

    /// [`super::column_pair_portable`] on 8-lane vectors, whole vectors only.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; every slice must hold at least `y.len()` values, a multiple
    /// of 8.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn column_pair(
        columns: [&mut [f32]; 2],
        [v, w, x]: [&[f32]; 3],
        y: &mut [f32],
        scalars: [[f32; 3]; 2],
    ) -> [f32; 2] {
        let len = y.len();
        debug_assert!(len.is_multiple_of(W), "whole vectors only");
        let [c0, c1] = columns;
        let a = [c0.as_mut_ptr(), c1.as_mut_ptr()];
        let (pv, pw, px, py) = (v.as_ptr(), w.as_ptr(), x.as_ptr(), y.as_mut_ptr());
        // Plain constructors, not `map` closures: those were at times left out of line, off AVX2.
        let [s0, s1] = scalars;
        let vc = [_mm256_set1_ps(s0[0]), _mm256_set1_ps(s1[0])];
        let wc = [_mm256_set1_ps(s0[1]), _mm256_set1_ps(s1[1])];
        let xc = [_mm256_set1_ps(s0[2]), _mm256_set1_ps(s1[2])];
        let mut acc = [_mm256_setzero_ps(); 2];
        let mut j = 0;
        // SAFETY: lanes j..j + W are inside every slice (the caller's lengths).
        unsafe {
            while j + W <= len {
                let (v, w, x) = (
                    _mm256_loadu_ps(pv.add(j)),
                    _mm256_loadu_ps(pw.add(j)),
                    _mm256_loadu_ps(px.add(j)),
                );
                let mut yy = _mm256_loadu_ps(py.add(j));
                for c in 0..2 {
                    let e = _mm256_fnmadd_ps(wc[c], v, _mm256_fnmadd_ps(vc[c], w, _mm256_loadu_ps(a[c].add(j))));
                    _mm256_storeu_ps(a[c].add(j), e);
                    acc[c] = _mm256_fmadd_ps(e, x, acc[c]);
                    yy = _mm256_fmadd_ps(e, xc[c], yy);
                }
                _mm256_storeu_ps(py.add(j), yy);
                j += W;
            }
        }
        [sum_lanes(acc[0]), sum_lanes(acc[1])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A TPS-like symmetric matrix: a smooth kernel of points on a curve, some exact zeros.
    fn matrix(n: usize) -> DMatrix<f64> {
        let p: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let t = i as f64 / n.max(1) as f64;
                [2.0 * t - 1.0 + 0.05 * (7.0 * t).sin(), (5.0 * t).sin() * 0.6]
            })
            .collect();
        DMatrix::from_fn(n, n, |i, j| {
            let r2 = (p[i][0] - p[j][0]).powi(2) + (p[i][1] - p[j][1]).powi(2);
            let u = if r2 > 0.0 { 0.5 * r2 * r2.ln() } else { 0.0 };
            u + if i == j { 0.5 } else { 0.0 }
        })
    }

    fn reduce(a: &DMatrix<f64>) -> Reduction {
        tridiagonalise(PackedLower::from_fn(a.nrows(), |i, j| a[(i, j)]))
    }

    /// `V T Vᵀ` from the reduction, in f64.
    fn reassemble(r: &Reduction) -> DMatrix<f64> {
        let n = r.diagonal.len();
        let mut m = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => r.diagonal[i],
            1 => r.off_diagonal[i.min(j)],
            _ => 0.0,
        });
        // M ← H_k M H_k from the last reflector to the first.
        for (k, h) in r.reflectors.iter().enumerate().rev() {
            let mut v = vec![0.0; n];
            for (vi, &t) in v[k + 1..].iter_mut().zip(&h.tail) {
                *vi = f64::from(t);
            }
            let v = nalgebra::DVector::from_vec(v);
            let h = DMatrix::identity(n, n) - &v * v.transpose() * h.tau;
            m = &h * m * &h;
        }
        m
    }

    #[test]
    fn the_reduction_reassembles_the_matrix_to_f32_precision() {
        for n in [0, 1, 2, 3, 4, 5, 8, 9, 17, 40, 61] {
            let a = matrix(n);
            let r = reduce(&a);
            assert_eq!((r.diagonal.len(), r.reflectors.len()), (n, n.saturating_sub(1)));
            let back = reassemble(&r);
            let scale = a.norm().max(1.0);
            let error = (&back - &a).norm() / scale;
            assert!(error < 2e-6, "n={n}: ‖V T Vᵀ − A‖ / ‖A‖ = {error:e}");
            // Exactly orthogonal in f64: each stored v has τ = 2 / vᵀv.
            for h in &r.reflectors {
                let vv: f64 = h.tail.iter().map(|&x| f64::from(x).powi(2)).sum();
                assert!(
                    h.tau == 0.0 || (h.tau * vv - 2.0).abs() < 1e-14,
                    "n={n}: τ vᵀv = {}",
                    h.tau * vv
                );
                assert_eq!(h.tail.first().copied(), Some(1.0));
            }
        }
    }

    #[test]
    fn a_column_already_reduced_gets_no_reflection() {
        // Tridiagonal already: every reflector is the identity and T is the matrix itself.
        let n = 6;
        let a = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => 2.0 + i as f64,
            1 => -0.5,
            _ => 0.0,
        });
        let r = reduce(&a);
        assert!(r.reflectors.iter().all(|h| h.tau == 0.0));
        assert_eq!(r.diagonal, (0..n).map(|i| 2.0 + i as f64).collect::<Vec<_>>());
        assert_eq!(r.off_diagonal, vec![-0.5; n - 1]);
    }

    #[test]
    fn the_eigenvalues_are_kept() {
        let a = matrix(50);
        let r = reduce(&a);
        let t = DMatrix::from_fn(50, 50, |i, j| match i.abs_diff(j) {
            0 => r.diagonal[i],
            1 => r.off_diagonal[i.min(j)],
            _ => 0.0,
        });
        let mut want: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
        let mut got: Vec<f64> = t.symmetric_eigenvalues().iter().copied().collect();
        want.sort_by(f64::total_cmp);
        got.sort_by(f64::total_cmp);
        let scale = want.iter().map(|e| e.abs()).fold(0.0, f64::max);
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() < 2e-6 * scale, "eigenvalue {w} became {g}");
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_pass_agrees_with_the_portable_one() {
        if !wide_vectors() {
            return;
        }
        for len in [8, 16, 24, 64] {
            let f = |s: f32| (0..len).map(|i| ((i as f32 + s) * 0.37).sin()).collect::<Vec<f32>>();
            let (v, w, x) = (f(0.1), f(1.7), f(2.9));
            let scalars = [[0.3, -0.2, 0.9], [1.1, 0.4, -0.6]];
            let run = |wide: bool| {
                let (mut c0, mut c1, mut y) = (f(3.3), f(4.1), f(5.0));
                let rows = Rows { v: &v, w: &w, x: &x };
                let sums = column_pair([&mut c0, &mut c1], rows, &mut y, scalars, wide);
                (c0, c1, y, sums)
            };
            let (wide, plain) = (run(true), run(false));
            let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-5);
            assert!(
                close(&wide.0, &plain.0) && close(&wide.1, &plain.1),
                "len={len}: columns"
            );
            assert!(close(&wide.2, &plain.2), "len={len}: y");
            assert!(
                close(&wide.3, &plain.3),
                "len={len}: sums {:?} vs {:?}",
                wide.3,
                plain.3
            );
        }
    }
}
