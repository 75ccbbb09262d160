//! The soft-assign's row loops (see `kernels`) with AVX2 and FMA intrinsics, 8 lanes of f32, for
//! x86-64 CPUs that have both (checked at run time by [`Avx2Fma::detect`], through
//! `kernels::wide_vectors`).

use super::kernels::{BandedRows, Kernels};

pub(super) use avx2::sum as sum_lanes;

/// AVX2 and FMA, 8 lanes of f32.
#[derive(Debug, Clone, Copy)]
pub(super) struct Avx2Fma(());

impl Avx2Fma {
    /// The token, where this CPU has AVX2 and FMA.
    pub(super) fn detect() -> Option<Self> {
        super::kernels::wide_vectors().then_some(Self(()))
    }
}

impl Kernels for Avx2Fma {
    fn dot(self, a: &[f32], b: &[f32]) -> f32 {
        // SAFETY: the token exists only where the CPU has AVX2 and FMA.
        unsafe { avx2::dot(a, b) }
    }

    fn dot64(self, a: &[f32], b: &[f32]) -> f64 {
        // SAFETY: as in `dot`.
        unsafe { avx2::dot64(a, b) }
    }

    fn dot3(self, g: &[f32], a: &[f32], b: &[f32], c: &[f32]) -> [f32; 3] {
        // SAFETY: as in `dot`.
        unsafe { avx2::dot3(g, a, b, c) }
    }

    fn axpy(self, alpha: f32, x: &[f32], y: &mut [f32]) {
        // SAFETY: as in `dot`.
        unsafe { avx2::axpy(alpha, x, y) }
    }

    fn costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32 {
        // SAFETY: as in `dot`.
        unsafe { avx2::costs::<false>(p, qx, qy, out) }
    }

    fn mean_costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32 {
        // SAFETY: as in `dot`.
        unsafe { avx2::costs::<true>(p, qx, qy, out) }
    }

    fn gibbs(self, row: &mut [f32], shift: f32, scale: f32) {
        // SAFETY: as in `dot`.
        unsafe { avx2::gibbs(row, shift, scale) }
    }

    fn potentials(self, scales: &[f32], out: &mut [f32]) {
        // SAFETY: as in `dot`.
        unsafe { avx2::potentials(scales, out) }
    }

    fn scales(self, potentials: &[f32], out: &mut [f32]) {
        // SAFETY: as in `dot`.
        unsafe { avx2::scales(potentials, out) }
    }

    fn row_sums3(self, rows: BandedRows<'_>, columns: [&[f32]; 3], out: &mut [[f32; 3]]) {
        // SAFETY: as in `dot`.
        unsafe { avx2::row_sums3(rows, columns, out) }
    }

    fn sinkhorn_rows(self, rows: BandedRows<'_>, v: &[f32], u: &mut [f32], col_sum: &mut [f32]) {
        // SAFETY: as in `dot`.
        unsafe { avx2::sinkhorn_rows(rows, v, u, col_sum) }
    }

    fn column_scales(self, col_sum: &mut [f32], outlier: f32, v: &mut [f32]) -> f32 {
        // SAFETY: as in `dot`.
        unsafe { avx2::column_scales(col_sum, outlier, v) }
    }
}

mod avx2 {
    use std::arch::x86_64::*;

    use crate::tps_rpm::kernels::{
        BandedRows, EXP_COEFFICIENTS, Kernels, LN_COEFFICIENTS, LN2_HI, LN2_LO, POTENTIAL_LIMIT, Portable, reciprocal,
    };

    const W: usize = 8;

    /// The eight lanes of `v` added up (also the tridiagonal reduction's, as `sum_lanes`).
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn sum(v: __m256) -> f32 {
        let half = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let quarter = _mm_add_ps(half, _mm_movehl_ps(half, half));
        _mm_cvtss_f32(_mm_add_ss(quarter, _mm_movehdup_ps(quarter)))
    }

    #[target_feature(enable = "avx2,fma")]
    fn min(v: __m256) -> f32 {
        let half = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let quarter = _mm_min_ps(half, _mm_movehl_ps(half, half));
        _mm_cvtss_f32(_mm_min_ss(quarter, _mm_movehdup_ps(quarter)))
    }

    /// `Kernels::column_scales`, with the same IEEE operations lane by lane (so the same result).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn column_scales(col_sum: &mut [f32], outlier: f32, v: &mut [f32]) -> f32 {
        let n = col_sum.len().min(v.len());
        let (ps, pv) = (col_sum.as_mut_ptr(), v.as_mut_ptr());
        let (o, zero, one) = (_mm256_set1_ps(outlier), _mm256_setzero_ps(), _mm256_set1_ps(1.0));
        let sign = _mm256_set1_ps(-0.0);
        let mut change = zero;
        let mut j = 0;
        // SAFETY: every access covers lanes j..j+W with j + W <= n, inside both slices.
        unsafe {
            while j + W <= n {
                let total = _mm256_add_ps(_mm256_loadu_ps(ps.add(j)), o);
                let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(total, zero);
                let new = _mm256_blendv_ps(one, _mm256_div_ps(one, total), positive);
                let step = _mm256_div_ps(
                    _mm256_andnot_ps(sign, _mm256_sub_ps(new, _mm256_loadu_ps(pv.add(j)))),
                    new,
                );
                change = _mm256_blendv_ps(change, step, _mm256_cmp_ps::<_CMP_GT_OQ>(step, change));
                _mm256_storeu_ps(pv.add(j), new);
                _mm256_storeu_ps(ps.add(j), zero);
                j += W;
            }
        }
        let lanes = max(change);
        let tail = Portable.column_scales(&mut col_sum[j..n], outlier, &mut v[j..n]);
        if tail > lanes { tail } else { lanes }
    }

    #[target_feature(enable = "avx2,fma")]
    fn max(v: __m256) -> f32 {
        let half = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let quarter = _mm_max_ps(half, _mm_movehl_ps(half, half));
        _mm_cvtss_f32(_mm_max_ss(quarter, _mm_movehdup_ps(quarter)))
    }

    /// Rows of `Kernels::sinkhorn_rows` taken together: their dot products share the loads of
    /// `v`, their updates share the loads and stores of the column sums, and their dependency
    /// chains (dot product, reciprocal, update) overlap.
    const BLOCK: usize = 4;

    /// The row pass of `Kernels::sinkhorn_rows`, [`BLOCK`] rows at a time over the union of their
    /// bands (each row is 0 outside its own band, so the union adds nothing but zeros); the rows
    /// come sorted along the columns' axis, so neighbouring rows' bands mostly overlap.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn sinkhorn_rows(rows: BandedRows<'_>, v: &[f32], u: &mut [f32], col_sum: &mut [f32]) {
        let (cols, count) = (rows.cols, rows.bands.len());
        let mut first = 0;
        while first + BLOCK <= count {
            let (lo, hi, g) = block_rows(&rows, first);
            let sums = block_dots(g, &v[lo..hi]);
            let scales = reciprocals(sums, &rows.outliers[first..first + BLOCK]);
            u[first..first + BLOCK].copy_from_slice(&scales);
            block_axpy(scales, g, &mut col_sum[lo..hi]);
            first += BLOCK;
        }
        for (i, ui) in u.iter_mut().enumerate().take(count).skip(first) {
            let (lo, hi) = rows.bands[i];
            let row = &rows.gibbs[i * cols + lo..i * cols + hi];
            // SAFETY: this function has the features `dot` and `axpy` need.
            unsafe {
                *ui = reciprocal(dot(row, &v[lo..hi]) + rows.outliers[i]);
                axpy(*ui, row, &mut col_sum[lo..hi]);
            }
        }
    }

    /// The union `lo..hi` of the bands of rows `first..first + BLOCK`, and those rows over it
    /// (always inlined: left out of line, the call was 2–3 % of a registration).
    #[inline(always)]
    fn block_rows<'a>(rows: &BandedRows<'a>, first: usize) -> (usize, usize, [&'a [f32]; BLOCK]) {
        let bands = &rows.bands[first..first + BLOCK];
        let lo = bands.iter().map(|b| b.0).min().unwrap_or(0);
        let hi = bands.iter().map(|b| b.1).max().unwrap_or(0).max(lo);
        let (gibbs, cols) = (rows.gibbs, rows.cols);
        let row = |r: usize| &gibbs[(first + r) * cols + lo..(first + r) * cols + hi];
        (lo, hi, [row(0), row(1), row(2), row(3)])
    }

    /// `Kernels::row_sums3`, [`BLOCK`] rows at a time over the union of their bands (as in
    /// [`sinkhorn_rows`]): the three columns' loads are shared by the block's rows.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn row_sums3(rows: BandedRows<'_>, columns: [&[f32]; 3], out: &mut [[f32; 3]]) {
        let (cols, count) = (rows.cols, rows.bands.len().min(out.len()));
        let mut first = 0;
        while first + BLOCK <= count {
            let (lo, hi, g) = block_rows(&rows, first);
            let sums = block_dots3(g, [&columns[0][lo..hi], &columns[1][lo..hi], &columns[2][lo..hi]]);
            out[first..first + BLOCK].copy_from_slice(&sums);
            first += BLOCK;
        }
        for (i, out) in out.iter_mut().enumerate().take(count).skip(first) {
            let (lo, hi) = rows.bands[i];
            let row = &rows.gibbs[i * cols + lo..i * cols + hi];
            // SAFETY: this function has the features `dot3` needs.
            *out = unsafe { dot3(row, &columns[0][lo..hi], &columns[1][lo..hi], &columns[2][lo..hi]) };
        }
    }

    /// `[g_r · a, g_r · b, g_r · c]` for each of the block's rows, all of `a`'s length.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn block_dots3(g: [&[f32]; BLOCK], [a, b, c]: [&[f32]; 3]) -> [[f32; 3]; BLOCK] {
        let n = a.len();
        assert!(g.iter().all(|row| row.len() == n) && b.len() == n && c.len() == n);
        let (pa, pb, pc) = (a.as_ptr(), b.as_ptr(), c.as_ptr());
        let pg = [g[0].as_ptr(), g[1].as_ptr(), g[2].as_ptr(), g[3].as_ptr()];
        let mut acc = [[_mm256_setzero_ps(); 3]; BLOCK];
        let mut j = 0;
        // SAFETY: every load reads lanes j..j+W with j + W <= n, inside every slice.
        unsafe {
            while j + W <= n {
                let (va, vb, vc) = (
                    _mm256_loadu_ps(pa.add(j)),
                    _mm256_loadu_ps(pb.add(j)),
                    _mm256_loadu_ps(pc.add(j)),
                );
                for (acc, p) in acc.iter_mut().zip(pg) {
                    let gv = _mm256_loadu_ps(p.add(j));
                    acc[0] = _mm256_fmadd_ps(gv, va, acc[0]);
                    acc[1] = _mm256_fmadd_ps(gv, vb, acc[1]);
                    acc[2] = _mm256_fmadd_ps(gv, vc, acc[2]);
                }
                j += W;
            }
        }
        let mut out = [[0.0f32; 3]; BLOCK];
        for ((out, acc), row) in out.iter_mut().zip(&acc).zip(g) {
            let tail = Portable.dot3(&row[j..], &a[j..], &b[j..], &c[j..]);
            for ((o, &acc), t) in out.iter_mut().zip(acc).zip(tail) {
                *o = sum(acc) + t;
            }
        }
        out
    }

    /// `Σ_j g_r[j] v[j]` for each of the block's rows, all of `v`'s length.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn block_dots(g: [&[f32]; BLOCK], v: &[f32]) -> [f32; BLOCK] {
        let n = v.len();
        assert!(g.iter().all(|row| row.len() == n));
        let pv = v.as_ptr();
        let pg = [g[0].as_ptr(), g[1].as_ptr(), g[2].as_ptr(), g[3].as_ptr()];
        let mut acc = [[_mm256_setzero_ps(); 2]; BLOCK];
        let mut j = 0;
        // SAFETY: every load reads lanes j..j+W with j + W <= n, inside `v` and every row.
        unsafe {
            while j + 2 * W <= n {
                let (v0, v1) = (_mm256_loadu_ps(pv.add(j)), _mm256_loadu_ps(pv.add(j + W)));
                for (acc, p) in acc.iter_mut().zip(pg) {
                    acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(j)), v0, acc[0]);
                    acc[1] = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(j + W)), v1, acc[1]);
                }
                j += 2 * W;
            }
            if j + W <= n {
                let v0 = _mm256_loadu_ps(pv.add(j));
                for (acc, p) in acc.iter_mut().zip(pg) {
                    acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(j)), v0, acc[0]);
                }
                j += W;
            }
        }
        // The four rows' sums side by side: fold each to four lanes, then two horizontal adds.
        let fold = |a: [__m256; 2]| {
            let both = _mm256_add_ps(a[0], a[1]);
            _mm_add_ps(_mm256_castps256_ps128(both), _mm256_extractf128_ps::<1>(both))
        };
        let sums = _mm_hadd_ps(
            _mm_hadd_ps(fold(acc[0]), fold(acc[1])),
            _mm_hadd_ps(fold(acc[2]), fold(acc[3])),
        );
        let mut out = [0.0f32; BLOCK];
        // SAFETY: `out` holds four f32.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), sums) };
        if j < n {
            for (o, row) in out.iter_mut().zip(g) {
                *o += Portable.dot(&row[j..], &v[j..]);
            }
        }
        out
    }

    /// `reciprocal(sum_r + outlier_r)` for the block's four rows at once.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn reciprocals(sums: [f32; BLOCK], outliers: &[f32]) -> [f32; BLOCK] {
        assert!(outliers.len() >= BLOCK);
        let mut out = [0.0f32; BLOCK];
        // SAFETY: `sums`, `outliers` and `out` hold at least four f32 each.
        unsafe {
            let total = _mm_add_ps(_mm_loadu_ps(sums.as_ptr()), _mm_loadu_ps(outliers.as_ptr()));
            let positive = _mm_cmpgt_ps(total, _mm_setzero_ps());
            let one = _mm_set1_ps(1.0);
            _mm_storeu_ps(out.as_mut_ptr(), _mm_blendv_ps(one, _mm_div_ps(one, total), positive));
        }
        out
    }

    /// `y[j] += Σ_r alpha_r g_r[j]`, all of `y`'s length.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn block_axpy(alpha: [f32; BLOCK], g: [&[f32]; BLOCK], y: &mut [f32]) {
        let n = y.len();
        assert!(g.iter().all(|row| row.len() == n));
        let py = y.as_mut_ptr();
        let pg = [g[0].as_ptr(), g[1].as_ptr(), g[2].as_ptr(), g[3].as_ptr()];
        let a = [
            _mm256_set1_ps(alpha[0]),
            _mm256_set1_ps(alpha[1]),
            _mm256_set1_ps(alpha[2]),
            _mm256_set1_ps(alpha[3]),
        ];
        let mut j = 0;
        // SAFETY: every access covers lanes j..j+W with j + W <= n, inside `y` and every row.
        unsafe {
            while j + W <= n {
                let mut sum = _mm256_loadu_ps(py.add(j));
                for (a, p) in a.iter().zip(pg) {
                    sum = _mm256_fmadd_ps(*a, _mm256_loadu_ps(p.add(j)), sum);
                }
                _mm256_storeu_ps(py.add(j), sum);
                j += W;
            }
        }
        if j < n {
            for (r, row) in g.iter().enumerate() {
                Portable.axpy(alpha[r], &row[j..], &mut y[j..]);
            }
        }
    }

    /// Four independent accumulators, to hide the fused multiply-adds' latency.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot(a: &[f32], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut i = 0;
        // SAFETY: every load reads lanes i..i+W with i + W <= n, inside both slices.
        unsafe {
            while i + 4 * W <= n {
                for (k, acc) in acc.iter_mut().enumerate() {
                    let j = i + k * W;
                    *acc = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(j)), _mm256_loadu_ps(pb.add(j)), *acc);
                }
                i += 4 * W;
            }
            while i + W <= n {
                acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc[0]);
                i += W;
            }
        }
        let total = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
        sum(total) + Portable.dot(&a[i..n], &b[i..n])
    }

    /// `Kernels::dot64`: four f32 at a time widened to f64, two accumulators.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot64(a: &[f32], b: &[f32]) -> f64 {
        const HALF: usize = W / 2;
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc = [_mm256_setzero_pd(); 2];
        let mut i = 0;
        // SAFETY: every load reads lanes i..i+8 (two halves of four) with i + 8 <= n, inside both.
        unsafe {
            while i + W <= n {
                for (k, acc) in acc.iter_mut().enumerate() {
                    let j = i + k * HALF;
                    let x = _mm256_cvtps_pd(_mm_loadu_ps(pa.add(j)));
                    let y = _mm256_cvtps_pd(_mm_loadu_ps(pb.add(j)));
                    *acc = _mm256_fmadd_pd(x, y, *acc);
                }
                i += W;
            }
        }
        let total = _mm256_add_pd(acc[0], acc[1]);
        let half = _mm_add_pd(_mm256_castpd256_pd128(total), _mm256_extractf128_pd::<1>(total));
        let lanes = _mm_cvtsd_f64(_mm_add_sd(half, _mm_unpackhi_pd(half, half)));
        lanes + super::super::kernels::dot64(&a[i..n], &b[i..n])
    }

    /// Three dot products sharing the loads of `g`, two accumulators each.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot3(g: &[f32], a: &[f32], b: &[f32], c: &[f32]) -> [f32; 3] {
        let n = g.len().min(a.len()).min(b.len()).min(c.len());
        let (pg, pa, pb, pc) = (g.as_ptr(), a.as_ptr(), b.as_ptr(), c.as_ptr());
        let mut acc = [[_mm256_setzero_ps(); 3]; 2];
        let mut i = 0;
        // SAFETY: every load reads lanes i..i+W with i + W <= n, inside all four slices.
        unsafe {
            while i + 2 * W <= n {
                for (k, acc) in acc.iter_mut().enumerate() {
                    let j = i + k * W;
                    let gv = _mm256_loadu_ps(pg.add(j));
                    acc[0] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pa.add(j)), acc[0]);
                    acc[1] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pb.add(j)), acc[1]);
                    acc[2] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pc.add(j)), acc[2]);
                }
                i += 2 * W;
            }
            while i + W <= n {
                let gv = _mm256_loadu_ps(pg.add(i));
                acc[0][0] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pa.add(i)), acc[0][0]);
                acc[0][1] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pb.add(i)), acc[0][1]);
                acc[0][2] = _mm256_fmadd_ps(gv, _mm256_loadu_ps(pc.add(i)), acc[0][2]);
                i += W;
            }
        }
        let tail = Portable.dot3(&g[i..n], &a[i..n], &b[i..n], &c[i..n]);
        let mut out = tail;
        for (k, out) in out.iter_mut().enumerate() {
            *out += sum(_mm256_add_ps(acc[0][k], acc[1][k]));
        }
        out
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
        let n = x.len().min(y.len());
        let (px, py) = (x.as_ptr(), y.as_mut_ptr());
        let a = _mm256_set1_ps(alpha);
        let mut i = 0;
        // SAFETY: every access covers lanes i..i+W with i + W <= n, inside both slices.
        unsafe {
            while i + W <= n {
                let sum = _mm256_fmadd_ps(a, _mm256_loadu_ps(px.add(i)), _mm256_loadu_ps(py.add(i)));
                _mm256_storeu_ps(py.add(i), sum);
                i += W;
            }
        }
        Portable.axpy(alpha, &x[i..n], &mut y[i..n]);
    }

    /// The pair costs of one row (with `MEAN`, averaged with what `out` already holds); their minimum.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn costs<const MEAN: bool>(p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32 {
        let n = out.len().min(qx.len()).min(qy.len());
        let (px, py) = (_mm256_set1_ps(p[0]), _mm256_set1_ps(p[1]));
        let half = _mm256_set1_ps(0.5);
        let mut lowest = _mm256_set1_ps(f32::INFINITY);
        let (qxp, qyp, outp) = (qx.as_ptr(), qy.as_ptr(), out.as_mut_ptr());
        let mut i = 0;
        // SAFETY: every access covers lanes i..i+W with i + W <= n, inside all three slices.
        unsafe {
            while i + W <= n {
                let dx = _mm256_sub_ps(px, _mm256_loadu_ps(qxp.add(i)));
                let dy = _mm256_sub_ps(py, _mm256_loadu_ps(qyp.add(i)));
                let mut c = _mm256_fmadd_ps(dy, dy, _mm256_mul_ps(dx, dx));
                if MEAN {
                    c = _mm256_mul_ps(half, _mm256_add_ps(c, _mm256_loadu_ps(outp.add(i))));
                }
                _mm256_storeu_ps(outp.add(i), c);
                lowest = _mm256_min_ps(lowest, c);
                i += W;
            }
        }
        let tail = if MEAN {
            Portable.mean_costs(p, &qx[i..n], &qy[i..n], &mut out[i..n])
        } else {
            Portable.costs(p, &qx[i..n], &qy[i..n], &mut out[i..n])
        };
        min(lowest).min(tail)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gibbs(row: &mut [f32], shift: f32, scale: f32) {
        let n = row.len();
        let p = row.as_mut_ptr();
        let (shift_v, scale_v) = (_mm256_set1_ps(shift), _mm256_set1_ps(scale));
        let mut i = 0;
        // SAFETY: every access covers lanes i..i+W with i + W <= n, inside `row`.
        unsafe {
            while i + W <= n {
                let x = _mm256_mul_ps(_mm256_sub_ps(shift_v, _mm256_loadu_ps(p.add(i))), scale_v);
                _mm256_storeu_ps(p.add(i), exp_non_positive(x));
                i += W;
            }
        }
        if i < n {
            // The padding lanes hold the shift: exponent 0.
            let x = _mm256_mul_ps(_mm256_sub_ps(shift_v, load_partial(&row[i..], shift)), scale_v);
            store_partial(exp_non_positive(x), &mut row[i..]);
        }
    }

    /// The last `values.len() < 8` values in a vector's low lanes, `fill` in the rest: a tail
    /// through the vector code costs one vector, not one scalar polynomial per value.
    #[target_feature(enable = "avx2,fma")]
    fn load_partial(values: &[f32], fill: f32) -> __m256 {
        let mut lanes = [fill; W];
        lanes[..values.len()].copy_from_slice(values);
        // SAFETY: `lanes` holds eight f32.
        unsafe { _mm256_loadu_ps(lanes.as_ptr()) }
    }

    /// The low `out.len() < 8` lanes of `v` into `out`.
    #[target_feature(enable = "avx2,fma")]
    fn store_partial(v: __m256, out: &mut [f32]) {
        let mut lanes = [0.0f32; W];
        // SAFETY: `lanes` holds eight f32.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
        out.copy_from_slice(&lanes[..out.len()]);
    }

    /// The portable `exp_non_positive`, 8 lanes at a time.
    #[target_feature(enable = "avx2,fma")]
    fn exp_non_positive(x: __m256) -> __m256 {
        let floor = _mm256_set1_ps(-87.0);
        // Ordered compare: NaN lanes are "below" and become 0, like the portable version.
        let keep = _mm256_cmp_ps::<_CMP_GE_OQ>(x, floor);
        _mm256_and_ps(exp_within_limit(_mm256_max_ps(x, floor)), keep)
    }

    /// The portable `exp_within_limit` (`|x| ≤ 87`), 8 lanes at a time.
    #[target_feature(enable = "avx2,fma")]
    fn exp_within_limit(x: __m256) -> __m256 {
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_ps(
            x,
            _mm256_set1_ps(std::f32::consts::LOG2_E),
        ));
        let r = _mm256_fnmadd_ps(
            n,
            _mm256_set1_ps(LN2_LO),
            _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_HI), x),
        );
        let mut poly = _mm256_setzero_ps();
        for c in EXP_COEFFICIENTS {
            poly = _mm256_fmadd_ps(poly, r, _mm256_set1_ps(c));
        }
        let e_r = _mm256_add_ps(_mm256_fmadd_ps(_mm256_mul_ps(poly, r), r, r), _mm256_set1_ps(1.0));
        let exponent = _mm256_slli_epi32::<23>(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)));
        _mm256_mul_ps(e_r, _mm256_castsi256_ps(exponent))
    }

    /// The portable `ln_positive`, 8 lanes at a time.
    #[target_feature(enable = "avx2,fma")]
    fn ln_positive(x: __m256) -> __m256 {
        let limit = _mm256_set1_ps(POTENTIAL_LIMIT);
        let lowest = _mm256_set1_ps(f32::MIN_POSITIVE);
        // Ordered compare: NaN lanes are invalid, like zero, negative and subnormal ones.
        let valid = _mm256_cmp_ps::<_CMP_GE_OQ>(x, lowest);
        let x = _mm256_min_ps(_mm256_max_ps(x, lowest), _mm256_set1_ps(f32::MAX));
        let bits = _mm256_castps_si256(x);
        let e = _mm256_sub_epi32(
            _mm256_and_si256(_mm256_srli_epi32::<23>(bits), _mm256_set1_epi32(0xff)),
            _mm256_set1_epi32(126),
        );
        let m = _mm256_castsi256_ps(_mm256_or_si256(
            _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
            _mm256_set1_epi32(0x3f00_0000),
        ));
        let small = _mm256_cmp_ps::<_CMP_LT_OQ>(m, _mm256_set1_ps(std::f32::consts::FRAC_1_SQRT_2));
        // The mask is −1 in the lanes below √½: e − 1 and 2m − 1 there, m − 1 elsewhere.
        let e = _mm256_cvtepi32_ps(_mm256_add_epi32(e, _mm256_castps_si256(small)));
        let m = _mm256_add_ps(_mm256_sub_ps(m, _mm256_set1_ps(1.0)), _mm256_and_ps(small, m));
        let z = _mm256_mul_ps(m, m);
        let mut p = _mm256_setzero_ps();
        for c in LN_COEFFICIENTS {
            p = _mm256_fmadd_ps(p, m, _mm256_set1_ps(c));
        }
        let y = _mm256_fmadd_ps(
            _mm256_set1_ps(-0.5),
            z,
            _mm256_fmadd_ps(e, _mm256_set1_ps(LN2_LO), _mm256_mul_ps(_mm256_mul_ps(p, m), z)),
        );
        let ln = _mm256_fmadd_ps(e, _mm256_set1_ps(LN2_HI), _mm256_add_ps(m, y));
        let clamped = _mm256_min_ps(_mm256_max_ps(ln, _mm256_sub_ps(_mm256_setzero_ps(), limit)), limit);
        _mm256_blendv_ps(_mm256_sub_ps(_mm256_setzero_ps(), limit), clamped, valid)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn potentials(scales: &[f32], out: &mut [f32]) {
        let n = scales.len().min(out.len());
        let (ps, po) = (scales.as_ptr(), out.as_mut_ptr());
        let mut i = 0;
        // SAFETY: every access covers lanes i..i+W with i + W <= n, inside both slices.
        unsafe {
            while i + W <= n {
                _mm256_storeu_ps(po.add(i), ln_positive(_mm256_loadu_ps(ps.add(i))));
                i += W;
            }
        }
        if i < n {
            store_partial(ln_positive(load_partial(&scales[i..n], 1.0)), &mut out[i..n]);
        }
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn scales(potentials: &[f32], out: &mut [f32]) {
        let n = potentials.len().min(out.len());
        let (pp, po) = (potentials.as_ptr(), out.as_mut_ptr());
        let limit = _mm256_set1_ps(POTENTIAL_LIMIT);
        let low = _mm256_sub_ps(_mm256_setzero_ps(), limit);
        let mut i = 0;
        // SAFETY: every access covers lanes i..i+W with i + W <= n, inside both slices.
        unsafe {
            while i + W <= n {
                let p = _mm256_min_ps(_mm256_max_ps(_mm256_loadu_ps(pp.add(i)), low), limit);
                _mm256_storeu_ps(po.add(i), exp_within_limit(p));
                i += W;
            }
        }
        if i < n {
            let p = _mm256_min_ps(_mm256_max_ps(load_partial(&potentials[i..n], 0.0), low), limit);
            store_partial(exp_within_limit(p), &mut out[i..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tps_rpm::kernels::{BandedRows, Portable};

    fn rows(seed: u32) -> (Vec<f32>, Vec<f32>) {
        // Lengths that leave every kind of tail.
        let n = 61 + seed as usize;
        let a = (0..n).map(|i| ((i as f32 + 0.3) * 0.7).sin()).collect();
        let b = (0..n).map(|i| ((i as f32) * 1.3 + 0.1).cos()).collect();
        (a, b)
    }

    #[test]
    fn avx2_kernels_agree_with_the_portable_ones() {
        let Some(simd) = Avx2Fma::detect() else {
            eprintln!("this CPU has no AVX2+FMA; only the portable kernels run here");
            return;
        };
        for seed in 0..40 {
            let (a, b) = rows(seed);
            let (want, got) = (Portable.dot(&a, &b), simd.dot(&a, &b));
            assert!((want - got).abs() < 1e-4, "dot {want} vs {got} at length {}", a.len());
            let (want, got) = (Portable.dot64(&a, &b), simd.dot64(&a, &b));
            assert!(
                (want - got).abs() < 1e-12 * a.len() as f64,
                "dot64 {want} vs {got} at length {}",
                a.len()
            );
            let c: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x - 0.5 * y).collect();
            let (want, got) = (Portable.dot3(&a, &b, &c, &a), simd.dot3(&a, &b, &c, &a));
            for (w, g) in want.iter().zip(got) {
                assert!((w - g).abs() < 1e-4, "dot3 {want:?} vs {got:?} at length {}", a.len());
            }
            assert_eq!(want[0], Portable.dot(&a, &b));

            let (mut y_plain, mut y_simd) = (b.clone(), b.clone());
            Portable.axpy(0.37, &a, &mut y_plain);
            simd.axpy(0.37, &a, &mut y_simd);
            for (p, s) in y_plain.iter().zip(&y_simd) {
                assert!((p - s).abs() < 1e-6);
            }

            let (mut c_plain, mut c_simd) = (vec![0.0; a.len()], vec![0.0; a.len()]);
            let m_plain = Portable.costs([0.2, -0.1], &a, &b, &mut c_plain);
            let m_simd = simd.costs([0.2, -0.1], &a, &b, &mut c_simd);
            assert!((m_plain - m_simd).abs() < 1e-6);
            let m_plain = Portable.mean_costs([-0.4, 0.3], &b, &a, &mut c_plain);
            let m_simd = simd.mean_costs([-0.4, 0.3], &b, &a, &mut c_simd);
            assert!((m_plain - m_simd).abs() < 1e-6);
            for (p, s) in c_plain.iter().zip(&c_simd) {
                assert!((p - s).abs() < 1e-6);
            }

            // The same costs into both exponentials: only the exponentials are compared here.
            c_simd.copy_from_slice(&c_plain);
            let shift = m_plain;
            Portable.gibbs(&mut c_plain, shift, 3.0 + seed as f32 * 2.0);
            simd.gibbs(&mut c_simd, shift, 3.0 + seed as f32 * 2.0);
            for (p, s) in c_plain.iter().zip(&c_simd) {
                assert!((p - s).abs() <= 4e-7 * p.abs().max(f32::MIN_POSITIVE), "exp {p} vs {s}");
            }
        }
        for rows in [1, 4, 7, 13] {
            let cols = 37;
            let gibbs: Vec<f32> = (0..rows * cols).map(|e| ((e as f32) * 0.37).sin().abs()).collect();
            // Bands of every shape: whole rows, empty ones, ones ending at the last column.
            let bands: Vec<(usize, usize)> = (0..rows)
                .map(|i| [(0, cols), (8, 24), (16, 16), (24, cols)][i % 4])
                .collect();
            let mut banded = gibbs.clone();
            for (row, &(lo, hi)) in banded.chunks_exact_mut(cols).zip(&bands) {
                row[..lo].fill(0.0);
                row[hi..].fill(0.0);
            }
            let outliers: Vec<f32> = (0..rows).map(|i| 0.01 * i as f32).collect();
            let v: Vec<f32> = (0..cols).map(|j| 0.5 + ((j as f32) * 0.11).cos().abs()).collect();
            let banded_rows = BandedRows {
                gibbs: &banded,
                cols,
                bands: &bands,
                outliers: &outliers,
            };
            let (mut u_plain, mut u_simd) = (vec![0.0; rows], vec![0.0; rows]);
            let (mut s_plain, mut s_simd) = (vec![0.5; cols], vec![0.5; cols]);
            Portable.sinkhorn_rows(banded_rows, &v, &mut u_plain, &mut s_plain);
            simd.sinkhorn_rows(banded_rows, &v, &mut u_simd, &mut s_simd);
            for (p, s) in u_plain.iter().zip(&u_simd).chain(s_plain.iter().zip(&s_simd)) {
                assert!((p - s).abs() <= 1e-5 * p.abs().max(1.0), "{rows} rows: {p} vs {s}");
            }
            // The targets' sums: each row's three dot products over the whole row.
            let (vx, vy): (Vec<f32>, Vec<f32>) = v.iter().enumerate().map(|(j, &v)| (v * j as f32, -v)).unzip();
            let (mut t_plain, mut t_simd) = (vec![[0.0; 3]; rows], vec![[0.0; 3]; rows]);
            Portable.row_sums3(banded_rows, [&v, &vx, &vy], &mut t_plain);
            simd.row_sums3(banded_rows, [&v, &vx, &vy], &mut t_simd);
            for (i, (p, s)) in t_plain.iter().zip(&t_simd).enumerate() {
                let row = &banded[i * cols..(i + 1) * cols];
                let want = [&v, &vx, &vy].map(|c| row.iter().zip(c).map(|(g, c)| g * c).sum::<f32>());
                for ((p, s), w) in p.iter().zip(s).zip(want) {
                    assert!(
                        (p - w).abs() <= 1e-4 * w.abs().max(1.0),
                        "{rows} rows, row {i}: {p} vs {w}"
                    );
                    assert!(
                        (s - w).abs() <= 1e-4 * w.abs().max(1.0),
                        "{rows} rows, row {i}: {s} vs {w}"
                    );
                }
            }
            // The pass itself: u is the reciprocal row mass, the sums add u-weighted rows.
            for i in 0..rows {
                let row = &banded[i * cols..(i + 1) * cols];
                let mass: f32 = row.iter().zip(&v).map(|(g, v)| g * v).sum::<f32>() + outliers[i];
                let expected = if mass > 0.0 { 1.0 / mass } else { 1.0 };
                assert!((u_plain[i] - expected).abs() <= 1e-5 * expected, "row {i} of {rows}");
            }
        }
        for cols in [3, 8, 21, 64] {
            let sums: Vec<f32> = (0..cols)
                .map(|j| [0.7, 0.0, -0.2, 1e-3][j % 4] + j as f32 * 0.01)
                .collect();
            let v: Vec<f32> = (0..cols).map(|j| 0.3 + j as f32 * 0.05).collect();
            let (mut s_plain, mut s_simd, mut v_plain, mut v_simd) = (sums.clone(), sums, v.clone(), v);
            let want = Portable.column_scales(&mut s_plain, 0.05, &mut v_plain);
            let got = simd.column_scales(&mut s_simd, 0.05, &mut v_simd);
            assert_eq!(want, got, "{cols} columns");
            assert_eq!(v_plain, v_simd);
            assert!(s_simd.iter().all(|&s| s == 0.0));
        }
        let scales: Vec<f32> = (0..1000)
            .map(|i| 10f32.powf(-34.0 + 0.068 * i as f32))
            .chain([0.0, -1.0, f32::NAN, 1e-40, f32::INFINITY, 1.0])
            // Either side of the mantissa's switch at √½.
            .chain([
                std::f32::consts::FRAC_1_SQRT_2,
                std::f32::consts::FRAC_1_SQRT_2 * 1.000_001,
            ])
            .collect();
        // Whole vectors, and tails that hold the edge values (from index 1000 on).
        for scales in [&scales[..], &scales[..1005], &scales[998..1004]] {
            let (mut p_plain, mut p_simd) = (vec![0.0; scales.len()], vec![0.0; scales.len()]);
            Portable.potentials(scales, &mut p_plain);
            simd.potentials(scales, &mut p_simd);
            for ((s, p), q) in scales.iter().zip(&p_plain).zip(&p_simd) {
                assert!((p - q).abs() <= 2e-7 * p.abs().max(1.0), "ln {s}: {p} vs {q}");
            }
            let (mut s_plain, mut s_simd) = (vec![0.0; scales.len()], vec![0.0; scales.len()]);
            Portable.scales(&p_plain, &mut s_plain);
            simd.scales(&p_plain, &mut s_simd);
            for ((p, a), b) in p_plain.iter().zip(&s_plain).zip(&s_simd) {
                assert!((a - b).abs() <= 4e-7 * a, "exp {p}: {a} vs {b}");
            }
        }
        let mut edge = vec![0.0, 1.0, 87.5, 200.0, f32::INFINITY, f32::NAN, 3.0, 0.5, 2.0];
        simd.gibbs(&mut edge, 0.0, 1.0);
        assert_eq!(edge[0], 1.0);
        assert!((edge[1] - (-1.0f32).exp()).abs() < 1e-7);
        assert_eq!(edge[2..6], [0.0; 4]);
    }
}
