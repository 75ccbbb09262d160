//! The soft-assign's inner loops over rows of f32 (dot products, `y += αx`, minima, the Gibbs
//! exponentials, a Sinkhorn iteration's row pass and column step), written plainly for any CPU;
//! `kernels_avx2` has them with AVX2 and FMA intrinsics.
//!
//! The plain versions rely on the compiler to vectorise them; measured in dev and release builds,
//! it did so unreliably (a change to a reduction turned 8-lane loops into 2-lane ones), so the
//! x86-64 path spells its vectors out. Which one runs is decided once per soft-assign by
//! `Avx2Fma::detect`; the two may round differently (fused multiply-adds), never by more than the
//! f32 arithmetic itself.

/// The row operations the soft-assign needs. An implementation is a token: holding one means its
/// instructions can run on this CPU.
pub(super) trait Kernels: Copy {
    /// `Σ a_i b_i` over the shorter of the two.
    fn dot(self, a: &[f32], b: &[f32]) -> f32;
    /// `Σ a_i b_i` accumulated in f64, over the shorter of the two (see [`dot64`]).
    fn dot64(self, a: &[f32], b: &[f32]) -> f64 {
        dot64(a, b)
    }
    /// `[g · a, g · b, g · c]` over the shortest of the four, in one pass over `g`.
    fn dot3(self, g: &[f32], a: &[f32], b: &[f32], c: &[f32]) -> [f32; 3] {
        [self.dot(g, a), self.dot(g, b), self.dot(g, c)]
    }
    /// `y_i += alpha · x_i`.
    fn axpy(self, alpha: f32, x: &[f32], y: &mut [f32]);
    /// The pair costs of one row, `(px − qx_j)² + (py − qy_j)²`, written into `out`; their minimum.
    fn costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32;
    /// `out_j = ½ (out_j + (px − qx_j)² + (py − qy_j)²)`, the bidirectional cost's second half;
    /// the new minimum.
    fn mean_costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32;
    /// `g_j = exp((shift − g_j) · scale)` in place, for costs `g_j ≥ shift`.
    fn gibbs(self, row: &mut [f32], shift: f32, scale: f32);
    /// `out_j = ln scales_j`, clamped to `±POTENTIAL_LIMIT` (a scale that is not positive, or
    /// NaN, gives the lower limit): Sinkhorn's column potentials, for Anderson's steps.
    fn potentials(self, scales: &[f32], out: &mut [f32]) {
        for (p, &s) in out.iter_mut().zip(scales) {
            *p = ln_positive(s);
        }
    }
    /// `out_j = exp(potentials_j)` for potentials within `±POTENTIAL_LIMIT` (others are
    /// clamped first): the scales back from their potentials.
    fn scales(self, potentials: &[f32], out: &mut [f32]) {
        for (s, &p) in out.iter_mut().zip(potentials) {
            *s = exp_within_limit(p.clamp(-POTENTIAL_LIMIT, POTENTIAL_LIMIT));
        }
    }
    /// `[g_i · a, g_i · b, g_i · c]` of every row `g_i` of `rows.gibbs` over its band, into `out`
    /// (one per row): the targets' sums. One call per pass, as for [`Kernels::sinkhorn_rows`].
    fn row_sums3(self, rows: BandedRows<'_>, [a, b, c]: [&[f32]; 3], out: &mut [[f32; 3]]) {
        for ((row, &(lo, hi)), out) in rows.gibbs.chunks_exact(rows.cols).zip(rows.bands).zip(out) {
            *out = self.dot3(&row[lo..hi], &a[lo..hi], &b[lo..hi], &c[lo..hi]);
        }
    }
    /// One Sinkhorn row pass over `rows.gibbs` (row-major, `rows.cols` wide), each row only over
    /// its band: `u_i = 1 / (Σ_j g_ij v_j + o_i)` (see [`reciprocal`]) and `col_sum_j += u_i g_ij`,
    /// `col_sum` zeroed by the caller. One call per pass, so the vectorised version keeps the
    /// whole pass in one function instead of two calls per row.
    fn sinkhorn_rows(self, rows: BandedRows<'_>, v: &[f32], u: &mut [f32], col_sum: &mut [f32]) {
        for (i, (row, &(lo, hi))) in rows.gibbs.chunks_exact(rows.cols).zip(rows.bands).enumerate() {
            let row = &row[lo..hi];
            let ui = reciprocal(self.dot(row, &v[lo..hi]) + rows.outliers[i]);
            u[i] = ui;
            self.axpy(ui, row, &mut col_sum[lo..hi]);
        }
    }
    /// The column half of a Sinkhorn iteration: `v_j = 1 / (col_sum_j + outlier)` (see
    /// [`reciprocal`]), `col_sum_j = 0` for the next pass; the largest `|v_new − v_old| / v_new`.
    fn column_scales(self, col_sum: &mut [f32], outlier: f32, v: &mut [f32]) -> f32 {
        let mut change = 0.0f32;
        for (v, s) in v.iter_mut().zip(col_sum.iter_mut()) {
            let new = reciprocal(*s + outlier);
            let step = (new - *v).abs() / new;
            change = if step > change { step } else { change };
            *v = new;
            *s = 0.0;
        }
        change
    }
}

/// A Gibbs matrix, row-major, with each row's band of possibly non-zero columns and its outlier
/// weight.
#[derive(Clone, Copy)]
pub(super) struct BandedRows<'a> {
    pub gibbs: &'a [f32],
    pub cols: usize,
    pub bands: &'a [(usize, usize)],
    pub outliers: &'a [f32],
}

/// `Σ a_i b_i` in f64, in four independent sums so they pipeline and vectorise.
pub(super) fn dot64(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    let (a4, b4) = (a[..n].chunks_exact(4), b[..n].chunks_exact(4));
    let tail: f64 = a4
        .remainder()
        .iter()
        .zip(b4.remainder())
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum();
    let mut acc = [0.0f64; 4];
    for (x, y) in a4.zip(b4) {
        for lane in 0..4 {
            acc[lane] += f64::from(x[lane]) * f64::from(y[lane]);
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Whether this CPU has AVX2 and FMA, detected once (always false off x86-64): the one check every
/// vectorised path of TPS-RPM takes.
pub(super) fn wide_vectors() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static WIDE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *WIDE.get_or_init(|| std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// `1 / s`, or 1 where `s` is not positive (a row or column with no mass stays as it is).
#[inline(always)]
pub(super) fn reciprocal(s: f32) -> f32 {
    if s > 0.0 { 1.0 / s } else { 1.0 }
}

/// The plain loops, for any CPU.
#[derive(Debug, Clone, Copy)]
pub(super) struct Portable;

impl Kernels for Portable {
    fn dot(self, a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    fn axpy(self, alpha: f32, x: &[f32], y: &mut [f32]) {
        for (y, &x) in y.iter_mut().zip(x) {
            *y += alpha * x;
        }
    }

    fn costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32 {
        let mut min = f32::INFINITY;
        for ((c, &x), &y) in out.iter_mut().zip(qx).zip(qy) {
            *c = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
            min = min.min(*c);
        }
        min
    }

    fn mean_costs(self, p: [f32; 2], qx: &[f32], qy: &[f32], out: &mut [f32]) -> f32 {
        let mut min = f32::INFINITY;
        for ((c, &x), &y) in out.iter_mut().zip(qx).zip(qy) {
            *c = 0.5 * (*c + (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y));
            min = min.min(*c);
        }
        min
    }

    fn gibbs(self, row: &mut [f32], shift: f32, scale: f32) {
        for g in row.iter_mut() {
            *g = exp_non_positive((shift - *g) * scale);
        }
    }
}

/// `exp(x)` for `x ≤ 0` to within 2 ulp (Cephes' `expf` polynomial), 0 below −87 where the result
/// would no longer be a normal f32.
pub(super) fn exp_non_positive(x: f32) -> f32 {
    if x < -87.0 || x.is_nan() {
        return 0.0;
    }
    exp_within_limit(x)
}

/// `exp(x)` for `|x| ≤ 87`, where `2^round(x / ln 2)` is a normal f32.
fn exp_within_limit(x: f32) -> f32 {
    let n = (x * std::f32::consts::LOG2_E).round();
    let r = x - n * LN2_HI - n * LN2_LO;
    let two_n = f32::from_bits(((n as i32).wrapping_add(127) << 23) as u32);
    polynomial(r) * two_n
}

/// Column potentials (`ln v`) are kept within this of 0, as the warm start keeps them.
pub(super) const POTENTIAL_LIMIT: f32 = 80.0;

/// `ln x` for positive normal `x` to within 2 ulp (Cephes' `logf` polynomial), clamped to
/// `±POTENTIAL_LIMIT`; 0, negative, subnormal and NaN inputs give `−POTENTIAL_LIMIT`.
pub(super) fn ln_positive(x: f32) -> f32 {
    if x.is_nan() || x < f32::MIN_POSITIVE {
        return -POTENTIAL_LIMIT;
    }
    let x = x.min(f32::MAX);
    let bits = x.to_bits();
    // x = m · 2^e with m in [0.5, 1), then m moved to [√½, √2) so m − 1 is small.
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    if m < std::f32::consts::FRAC_1_SQRT_2 {
        e -= 1;
        m = m + m - 1.0;
    } else {
        m -= 1.0;
    }
    let e = e as f32;
    let z = m * m;
    let p = LN_COEFFICIENTS.iter().fold(0.0, |p, &c| p * m + c);
    let y = p * m * z + e * LN2_LO - 0.5 * z;
    (m + y + e * LN2_HI).clamp(-POTENTIAL_LIMIT, POTENTIAL_LIMIT)
}

/// Cephes' `logf` polynomial, highest power first.
pub(super) const LN_COEFFICIENTS: [f32; 9] = [
    7.037_683_6e-2,
    -1.151_461e-1,
    1.167_699_9e-1,
    -1.242_014_1e-1,
    1.424_932_3e-1,
    -1.666_805_8e-1,
    2.000_071_4e-1,
    -2.499_999_4e-1,
    3.333_333e-1,
];

pub(super) const LN2_HI: f32 = 0.693_359_4;
pub(super) const LN2_LO: f32 = -2.121_944_4e-4;
pub(super) const EXP_COEFFICIENTS: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    0.5,
];

/// `e^r` for `|r| ≤ ln 2 / 2`.
fn polynomial(r: f32) -> f32 {
    let p = EXP_COEFFICIENTS.iter().fold(0.0, |p, &c| p * r + c);
    p * r * r + r + 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_std_to_a_few_ulp() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 0.0 {
            let got = f64::from(exp_non_positive(x));
            let want = f64::from(x).exp();
            worst = worst.max((got - want).abs() / want);
            x += 0.001_3;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(exp_non_positive(0.0), 1.0);
        assert_eq!(exp_non_positive(-90.0), 0.0);
        assert_eq!(exp_non_positive(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_non_positive(f32::NAN), 0.0);
    }

    #[test]
    fn potentials_and_scales_invert_each_other_to_a_few_ulp() {
        let mut scales = Vec::new();
        let mut x = 1e-34f32;
        while x < 5e34 {
            scales.push(x);
            x *= 1.000_7;
        }
        let mut potentials = vec![0.0; scales.len()];
        Portable.potentials(&scales, &mut potentials);
        for (&s, &p) in scales.iter().zip(&potentials) {
            let want = f64::from(s).ln();
            assert!(
                (f64::from(p) - want).abs() <= 2.5e-7 * want.abs().max(1.0),
                "ln {s}: {p} vs {want}"
            );
        }
        let mut back = vec![0.0; scales.len()];
        Portable.scales(&potentials, &mut back);
        for (&s, &b) in scales.iter().zip(&back) {
            assert!((b - s).abs() <= 1e-5 * s, "exp(ln {s}) = {b}");
        }
        let mut edge = [0.0; 6];
        Portable.potentials(&[0.0, -1.0, f32::NAN, 1e-40, f32::INFINITY, 1.0], &mut edge);
        assert_eq!(edge, [-80.0, -80.0, -80.0, -80.0, 80.0, 0.0]);
        let mut edge = [0.0; 3];
        Portable.scales(&[-100.0, 100.0, 0.0], &mut edge);
        for (got, want) in edge.iter().zip([-80.0f64, 80.0, 0.0]) {
            assert!((f64::from(*got) - want.exp()).abs() <= 3e-7 * want.exp(), "{edge:?}");
        }
    }
}
