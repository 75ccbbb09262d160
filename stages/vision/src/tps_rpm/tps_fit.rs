//! The regularised TPS fit of TPS-RPM, in f64 except for the kernel's logarithms, the system's
//! tridiagonal reduction (see `tridiagonal`) and the sweeps that apply its reflectors (see
//! [`Tridiagonal`]), which are f32, with everything that depends only on the control points
//! computed once per registration.
//!
//! Chui's formulation: with the QR decomposition `P = [1 x] = [Q₁ Q₂] [R; 0]`, the non-affine
//! coefficients are `c = Q₂ γ` with `(A + λ₁ I) γ = Q₂ᵀ y`, `A = Q₂ᵀ K Q₂` (symmetric positive
//! definite: the TPS kernel is conditionally positive definite on the null space of `Pᵀ`), and the
//! affine part solves the 3×3 ridge system `(RᵀR + λ₂ I)(d − I) = Rᵀ Q₁ᵀ (y − K c) − RᵀR`.
//!
//! Where the time goes and why it is laid out this way (measurements: `docs/tps-rpm.md`):
//! - `Q` is kept as its three Householder reflectors, so `Qᵀ y` and `Q z` are O(n), and `Qᵀ K Q`
//!   is one symmetric rank-6 update of `K`'s lower triangle (compact WY, see [`projected_kernel`];
//!   forming `K Q₂` and `Q₂ᵀ K Q₂` as products was O(n³)).
//! - `A` is tridiagonalised once per registration, `A = V T Vᵀ` (Householder, see
//!   `tridiagonal`), so the system of every temperature is `V (T + λ₁ I) Vᵀ γ = Q₂ᵀ y`: two
//!   applications of `V` and a tridiagonal solve (O(r)), with no factorisation per temperature.
//!   One tridiagonalisation (4/3 r³) costs less than half of the fifteen Cholesky factorisations
//!   (r³/3 each) it replaces.
//! - `K c` never needs `K`: `Qᵀ K c = Qᵀ K Q₂ γ` is `[B γ; A γ]` with `B = Q₁ᵀ K Q₂` (3×r, kept)
//!   and `A γ = Q₂ᵀ y − λ₁ γ` from the system itself.
//!
//! Every buffer is allocated up front; a fit allocates nothing.

use nalgebra::Matrix3;

use super::kernels::dot64;
#[cfg(target_arch = "x86_64")]
use super::kernels::wide_vectors;
use super::soft_assign::ln_clamped;
use super::tridiagonal::{PackedLower, Reduction, Reflector, tridiagonalise};

/// The TPS kernel `U(r) = r² log r`, written with `r²` (`U = ½ r² log r²`), 0 at `r = 0`.
pub fn tps_kernel(r2: f64) -> f64 {
    if r2 > 1e-300 { 0.5 * r2 * r2.ln() } else { 0.0 }
}

/// The columns of `P = [1 x y]`.
const AFFINE: usize = 3;

/// `Q` of `P = QR` as Householder reflectors `H_k = I − τ_k v_k v_kᵀ`, `Q = H₀ H₁ H₂`.
struct Reflectors {
    /// `v_k`, n entries each (zero above entry k).
    vectors: Vec<Vec<f64>>,
    taus: Vec<f64>,
}

impl Reflectors {
    /// Householder QR of `P` (n×3 at most; fewer columns when n < 3): the reflectors and `R`
    /// (3×3, zero-padded). When the points are collinear a column has nothing left to reflect
    /// (τ = 0) and `R` is singular; the affine ridge system copes with that.
    fn of(controls: &[[f64; 2]]) -> (Self, Matrix3<f64>) {
        let n = controls.len();
        let mut p: Vec<Vec<f64>> = (0..AFFINE)
            .map(|j| controls.iter().map(|c| if j == 0 { 1.0 } else { c[j - 1] }).collect())
            .collect();
        let mut reflectors = Self {
            vectors: Vec::new(),
            taus: Vec::new(),
        };
        for k in 0..n.min(AFFINE) {
            let x = &p[k];
            let norm = x[k..].iter().map(|v| v * v).sum::<f64>().sqrt();
            let alpha = if x[k] > 0.0 { -norm } else { norm };
            let mut v = vec![0.0; n];
            v[k..].copy_from_slice(&x[k..]);
            v[k] -= alpha;
            let vv = v.iter().map(|e| e * e).sum::<f64>();
            let tau = if vv > 1e-300 { 2.0 / vv } else { 0.0 };
            reflectors.vectors.push(v);
            reflectors.taus.push(tau);
            for column in p.iter_mut().skip(k) {
                reflectors.reflect(k, column);
            }
        }
        let r = Matrix3::from_fn(|i, j| if i <= j && i < n { p[j][i] } else { 0.0 });
        (reflectors, r)
    }

    fn reflect(&self, k: usize, x: &mut [f64]) {
        let v = &self.vectors[k];
        let s = self.taus[k] * dot(&v[k..], &x[k..]);
        for (xi, vi) in x[k..].iter_mut().zip(&v[k..]) {
            *xi -= s * vi;
        }
    }

    /// `H_k` on two columns at once: both projections, then one pass for both updates (the two
    /// columns are the fit's x and y, always reflected together).
    fn reflect_both(&self, k: usize, [x, y]: [&mut [f64]; 2]) {
        let v = &self.vectors[k][k..];
        let (x, y) = (&mut x[k..], &mut y[k..]);
        let (sx, sy) = (dot(v, x), dot(v, y));
        let (sx, sy) = (self.taus[k] * sx, self.taus[k] * sy);
        for ((xi, yi), vi) in x.iter_mut().zip(y.iter_mut()).zip(v) {
            *xi -= sx * vi;
            *yi -= sy * vi;
        }
    }

    /// `[x, y] ← Qᵀ [x, y]`.
    fn apply_transpose_both(&self, [x, y]: [&mut [f64]; 2]) {
        for k in 0..self.taus.len() {
            self.reflect_both(k, [&mut *x, &mut *y]);
        }
    }

    /// `[x, y] ← Q [x, y]`.
    fn apply_both(&self, [x, y]: [&mut [f64]; 2]) {
        for k in (0..self.taus.len()).rev() {
            self.reflect_both(k, [&mut *x, &mut *y]);
        }
    }

    /// `x ← Qᵀ x`.
    fn apply_transpose(&self, x: &mut [f64]) {
        for k in 0..self.taus.len() {
            self.reflect(k, x);
        }
    }

    /// `x ← Q x`.
    fn apply(&self, x: &mut [f64]) {
        for k in (0..self.taus.len()).rev() {
            self.reflect(k, x);
        }
    }
}

/// `A = V T Vᵀ` for the r×r system matrix: `T`'s diagonal and off-diagonal, and `V` as the
/// Householder reflectors of the reduction (`V = H₀ H₁ ⋯ H_{r−2}`, `H_k = I − τ_k v_k v_kᵀ`,
/// `v_k` 0 above entry k + 1 and 1 there, stored in f32), regrouped so each fit
/// applies them [`BLOCK`] at a time: `H_k ⋯ H_{k+b−1} = I − W S Wᵀ` (compact WY, `S` upper
/// triangular). For the two right-hand sides a block is one pass over `W` for the `2b`
/// projections, two `b × b` products and one pass for both updates. Applied one by one, each
/// reflector's projection had to finish before its update could start and the next reflector's
/// projection could begin, and that chain, not the arithmetic, set the pace; `faer`'s blocked
/// application (used before the reduction was our own) spent most of its time packing the two
/// columns. The sweeps run in f32 on 8-lane vectors (spelled out: the compiler's f32 version was
/// slower than its f64 one), half the multiply-adds of f64: the targets they carry come from the
/// soft-assign's f32 sums and `V` is f32 already, so f64 arithmetic kept no digit the input had.
/// On the schedule study's pairs the default row's mean disagreement moved by 0.002 points.
struct Tridiagonal {
    diagonal: Vec<f64>,
    off_diagonal: Vec<f64>,
    blocks: Vec<ReflectorBlock>,
}

/// Reflectors per block of [`Tridiagonal`].
const BLOCK: usize = 4;

// The AVX2 block loops are written for blocks of this size.
#[cfg(target_arch = "x86_64")]
const _: () = assert!(BLOCK == avx2::BLOCK);

/// Up to [`BLOCK`] consecutive reflectors `H_k ⋯ H_{k+b−1} = I − W S Wᵀ`.
struct ReflectorBlock {
    /// The first row `W` covers, `k + 1`: every row above is 0 in every column.
    start: usize,
    /// `W` column by column, `rank − start` rows each (the leading zeros and 1 written out);
    /// the columns past the block's own reflectors are 0. In f32, as the reduction stores them.
    columns: [Vec<f32>; BLOCK],
    /// `S`, upper triangular, row-major.
    s: [[f64; BLOCK]; BLOCK],
}

impl ReflectorBlock {
    /// The block of `reflectors`, the first of them `H_first` (r rows in all).
    fn of(reflectors: &[Reflector], first: usize, r: usize) -> Self {
        let start = first + 1;
        let len = r - start;
        let columns: [Vec<f32>; BLOCK] = std::array::from_fn(|j| {
            let mut column = vec![0.0; len];
            if let Some(h) = reflectors.get(j) {
                column[j..].copy_from_slice(&h.tail);
            }
            column
        });
        // The forward recurrence: S_jj = τ_j, S[..j, j] = −S_jj S[..j, ..j] Wᵀ[..j] w_j.
        let mut s = [[0.0; BLOCK]; BLOCK];
        for (j, h) in reflectors.iter().enumerate() {
            let t = h.tau;
            s[j][j] = t;
            let g: [f64; BLOCK] = std::array::from_fn(|i| if i < j { dot64(&columns[i], &columns[j]) } else { 0.0 });
            for row in s.iter_mut().take(j) {
                let sum: f64 = row.iter().zip(&g).take(j).map(|(s, g)| s * g).sum();
                row[j] = -t * sum;
            }
        }
        Self { start, columns, s }
    }

    /// `x ← (I − W S Wᵀ) x` (`transpose`: `x ← (I − W Sᵀ Wᵀ) x`) for both columns.
    fn apply(&self, x: &mut [Vec<f32>; 2], transpose: bool) {
        let [x0, x1] = x;
        let (x0, x1) = (&mut x0[self.start..], &mut x1[self.start..]);
        let projections = self.project(x0, x1);
        let mut mixed = [[0.0f32; BLOCK]; 2];
        for (mixed, p) in mixed.iter_mut().zip(&projections) {
            for (i, m) in mixed.iter_mut().enumerate() {
                let mut sum = 0.0;
                for (j, &pj) in p.iter().enumerate() {
                    sum += if transpose { self.s[j][i] } else { self.s[i][j] } * f64::from(pj);
                }
                *m = sum as f32;
            }
        }
        self.update([x0, x1], &mixed);
    }

    /// `[Wᵀ x0, Wᵀ x1]`.
    fn project(&self, x0: &[f32], x1: &[f32]) -> [[f32; BLOCK]; 2] {
        #[cfg(target_arch = "x86_64")]
        if wide_vectors() {
            // SAFETY: `wide_vectors` says this CPU has AVX2 and FMA.
            return unsafe { project_avx2(&self.columns, x0, x1) };
        }
        project(&self.columns, x0, x1)
    }

    /// `x_k ← x_k − W u_k` for both columns.
    fn update(&self, x: [&mut [f32]; 2], u: &[[f32; BLOCK]; 2]) {
        #[cfg(target_arch = "x86_64")]
        if wide_vectors() {
            // SAFETY: as in `project`.
            return unsafe { update_avx2(&self.columns, x, u) };
        }
        update(self.columns.each_ref().map(|c| &c[..]), x, u)
    }
}

/// `[Wᵀ x0, Wᵀ x1]` for the columns of `W` in one pass over them, plainly (any CPU).
fn project(columns: &[Vec<f32>; BLOCK], x0: &[f32], x1: &[f32]) -> [[f32; BLOCK]; 2] {
    let mut out = [[0.0f32; BLOCK]; 2];
    for (out, x) in out.iter_mut().zip([x0, x1]) {
        for (sum, column) in out.iter_mut().zip(columns) {
            *sum = column.iter().zip(x).map(|(w, x)| w * x).sum();
        }
    }
    out
}

/// `x_k ← x_k − W u_k` for both columns in one pass over `W`, plainly (any CPU).
fn update(columns: [&[f32]; BLOCK], x: [&mut [f32]; 2], u: &[[f32; BLOCK]; 2]) {
    let [w0, w1, w2, w3] = columns;
    let [x0, x1] = x;
    let [u0, u1] = u;
    for (((((e0, e1), a), b), c), d) in x0.iter_mut().zip(x1.iter_mut()).zip(w0).zip(w1).zip(w2).zip(w3) {
        *e0 -= (a * u0[0] + b * u0[1]) + (c * u0[2] + d * u0[3]);
        *e1 -= (a * u1[0] + b * u1[1]) + (c * u1[2] + d * u1[3]);
    }
}

#[cfg(target_arch = "x86_64")]
use avx2::{project_avx2, update_avx2};

/// The sweeps' block loops on 8-lane f32 vectors: the projection masks its last partial vector (a
/// load), the update finishes plainly (masked stores are slow on AMD).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    const W: usize = 8;

    /// Reflectors per block; the parent's `BLOCK`, checked equal there.
    pub(super) const BLOCK: usize = 4;

    /// Lanes `0..len` of eight set (all where `len >= 8`).
    #[target_feature(enable = "avx2,fma")]
    fn mask(len: usize) -> __m256i {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        _mm256_cmpgt_epi32(_mm256_set1_epi32(len.min(W) as i32), lanes)
    }

    /// [`super::project`]: the eight sums kept in eight accumulators, so they pipeline.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn project_avx2(columns: &[Vec<f32>; BLOCK], x0: &[f32], x1: &[f32]) -> [[f32; BLOCK]; 2] {
        let n = x0
            .len()
            .min(x1.len())
            .min(columns.iter().map(Vec::len).min().unwrap_or(0));
        let pw = columns.each_ref().map(|c| c.as_ptr());
        let (p0, p1) = (x0.as_ptr(), x1.as_ptr());
        let mut acc = [[_mm256_setzero_ps(); BLOCK]; 2];
        let mut j = 0;
        // SAFETY: full loads cover lanes j..j + W with j + W <= n, inside every slice; the last,
        // partial one is masked to lanes below n.
        unsafe {
            while j < n {
                let m = mask(n - j);
                let (a, b) = (_mm256_maskload_ps(p0.add(j), m), _mm256_maskload_ps(p1.add(j), m));
                for (c, &p) in pw.iter().enumerate() {
                    let w = _mm256_maskload_ps(p.add(j), m);
                    acc[0][c] = _mm256_fmadd_ps(w, a, acc[0][c]);
                    acc[1][c] = _mm256_fmadd_ps(w, b, acc[1][c]);
                }
                j += W;
            }
        }
        // Eight sums side by side: pairwise horizontal adds, then the two 128-bit halves.
        let [a, b] = acc;
        let low = _mm256_hadd_ps(_mm256_hadd_ps(a[0], a[1]), _mm256_hadd_ps(a[2], a[3]));
        let high = _mm256_hadd_ps(_mm256_hadd_ps(b[0], b[1]), _mm256_hadd_ps(b[2], b[3]));
        let sums = _mm256_add_ps(
            _mm256_permute2f128_ps::<0x20>(low, high),
            _mm256_permute2f128_ps::<0x31>(low, high),
        );
        let mut out = [0.0f32; 2 * BLOCK];
        // SAFETY: `out` holds eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sums) };
        [[out[0], out[1], out[2], out[3]], [out[4], out[5], out[6], out[7]]]
    }

    /// [`super::update`] on 8-lane vectors.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn update_avx2(columns: &[Vec<f32>; BLOCK], x: [&mut [f32]; 2], u: &[[f32; BLOCK]; 2]) {
        let [x0, x1] = x;
        let n = x0
            .len()
            .min(x1.len())
            .min(columns.iter().map(Vec::len).min().unwrap_or(0));
        let pw = columns.each_ref().map(|c| c.as_ptr());
        let (p0, p1) = (x0.as_mut_ptr(), x1.as_mut_ptr());
        // Plain loops, not `map` closures: those were at times left out of line, off AVX2.
        let mut uv = [[_mm256_setzero_ps(); BLOCK]; 2];
        for (uv, u) in uv.iter_mut().zip(u) {
            for (v, &e) in uv.iter_mut().zip(u) {
                *v = _mm256_set1_ps(e);
            }
        }
        let mut j = 0;
        // SAFETY: every access covers lanes j..j + W with j + W <= n, inside every slice.
        // (Masked stores are slow on some CPUs, so the tail is plain.)
        unsafe {
            while j + W <= n {
                let (mut a, mut b) = (_mm256_loadu_ps(p0.add(j)), _mm256_loadu_ps(p1.add(j)));
                for (c, &p) in pw.iter().enumerate() {
                    let w = _mm256_loadu_ps(p.add(j));
                    a = _mm256_fnmadd_ps(w, uv[0][c], a);
                    b = _mm256_fnmadd_ps(w, uv[1][c], b);
                }
                _mm256_storeu_ps(p0.add(j), a);
                _mm256_storeu_ps(p1.add(j), b);
                j += W;
            }
        }
        for i in j..n {
            let w = columns.each_ref().map(|c| c[i]);
            for (x, u) in [&mut x0[i], &mut x1[i]].into_iter().zip(u) {
                *x -= (w[0] * u[0] + w[1] * u[1]) + (w[2] * u[2] + w[3] * u[3]);
            }
        }
    }
}

impl Tridiagonal {
    fn of(a: PackedLower) -> Self {
        let Reduction {
            diagonal,
            off_diagonal,
            reflectors,
        } = tridiagonalise(a);
        let r = diagonal.len();
        let blocks = (0..reflectors.len())
            .step_by(BLOCK)
            .map(|first| ReflectorBlock::of(&reflectors[first..(first + BLOCK).min(reflectors.len())], first, r))
            .collect();
        Self {
            diagonal,
            off_diagonal,
            blocks,
        }
    }

    fn rank(&self) -> usize {
        self.diagonal.len()
    }

    /// `x ← Vᵀ x`, both columns of length r: the blocks first to last, each transposed.
    fn apply_transpose(&self, x: &mut [Vec<f32>; 2]) {
        self.blocks.iter().for_each(|b| b.apply(x, true));
    }

    /// `x ← V x`, both columns of length r: the blocks last to first.
    fn apply(&self, x: &mut [Vec<f32>; 2]) {
        self.blocks.iter().rev().for_each(|b| b.apply(x, false));
    }
}

/// `Σ a_i b_i` in four independent sums, so the additions pipeline (and vectorise) instead of
/// waiting on each other.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a4, b4) = (a[..n].chunks_exact(4), b[..n].chunks_exact(4));
    let tail: f64 = a4.remainder().iter().zip(b4.remainder()).map(|(x, y)| x * y).sum();
    let mut acc = [0.0; 4];
    for (x, y) in a4.zip(b4) {
        for lane in 0..4 {
            acc[lane] += x[lane] * y[lane];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// The LDLᵀ factorisation of the symmetric tridiagonal `T + λ I`: pivots and multipliers.
struct TridiagonalFactor {
    pivots: Vec<f64>,
    multipliers: Vec<f64>,
    bending: f64,
    ok: bool,
}

impl TridiagonalFactor {
    fn new(r: usize) -> Self {
        Self {
            pivots: vec![0.0; r],
            multipliers: vec![0.0; r.saturating_sub(1)],
            bending: 0.0,
            ok: false,
        }
    }

    /// Factors `T + λ I`; false where a pivot is not positive (the fit is then affine only).
    fn factor(&mut self, t: &Tridiagonal, lambda: f64) {
        self.bending = lambda;
        self.ok = !self.pivots.is_empty();
        let mut previous = 0.0;
        for i in 0..self.pivots.len() {
            let mut pivot = t.diagonal[i] + lambda;
            if i > 0 {
                let m = t.off_diagonal[i - 1] / previous;
                self.multipliers[i - 1] = m;
                pivot -= m * t.off_diagonal[i - 1];
            }
            if !(pivot > 0.0 && pivot.is_finite()) {
                self.ok = false;
                return;
            }
            self.pivots[i] = pivot;
            previous = pivot;
        }
    }

    /// `x ← (T + λ I)⁻¹ x` for two columns at once: the substitutions are chains of dependent
    /// multiply-adds, and two independent chains in one loop take the time of one.
    fn solve_both(&self, x: &mut [f64], y: &mut [f64]) {
        let n = x.len().min(y.len()).min(self.pivots.len());
        if n == 0 {
            return;
        }
        let (x, y) = (&mut x[..n], &mut y[..n]);
        // The running values stay in registers: read back from memory, each step of the chain
        // also waited on a store-to-load forward.
        let (mut px, mut py) = (x[0], y[0]);
        for ((xi, yi), &m) in x[1..].iter_mut().zip(y[1..].iter_mut()).zip(&self.multipliers) {
            px = *xi - m * px;
            py = *yi - m * py;
            (*xi, *yi) = (px, py);
        }
        for ((xi, yi), p) in x.iter_mut().zip(y.iter_mut()).zip(&self.pivots) {
            *xi /= p;
            *yi /= p;
        }
        let (mut nx, mut ny) = (x[n - 1], y[n - 1]);
        for ((xi, yi), &m) in x[..n - 1]
            .iter_mut()
            .zip(y[..n - 1].iter_mut())
            .zip(&self.multipliers[..n - 1])
            .rev()
        {
            nx = *xi - m * nx;
            ny = *yi - m * ny;
            (*xi, *yi) = (nx, ny);
        }
    }
}

/// The TPS fit to one set of control points (normalised units).
pub(super) struct TpsFit {
    controls: Vec<[f64; 2]>,
    reflectors: Reflectors,
    r: Matrix3<f64>,
    /// `Q₁ᵀ 1`, the affine system's first column.
    q1t_one: [f64; AFFINE],
    /// `B = Q₁ᵀ K Q₂`, 3×r row-major.
    cross: Vec<f64>,
    tridiagonal: Tridiagonal,
    factor: TridiagonalFactor,
    /// `γ`: r per coordinate (0 while the fit is affine only).
    gamma: [Vec<f64>; 2],
    /// `γ` in f32 while the sweeps apply `V`.
    sweep: [Vec<f32>; 2],
    /// The targets `y`, then `Qᵀ y`: n per coordinate.
    targets: [Vec<f64>; 2],
    /// `K c`: n per coordinate.
    kc: [Vec<f64>; 2],
    /// The affine part: rows 1, x, y; columns x, y.
    d: [[f64; 2]; 3],
    /// The warp at the control points, `P d + K c`.
    warped: Vec<[f64; 2]>,
}

impl TpsFit {
    /// Precomputes everything that depends only on `controls`; the warp starts as the identity.
    pub(super) fn new(controls: Vec<[f64; 2]>) -> Self {
        let n = controls.len();
        let (reflectors, r) = Reflectors::of(&controls);
        let cols = n.min(AFFINE);
        let rank = n - cols;
        let (system, cross) = projected_kernel(&controls, &reflectors);
        let tridiagonal = Tridiagonal::of(system);
        let mut one = vec![1.0; n];
        reflectors.apply_transpose(&mut one);
        let mut q1t_one = [0.0; AFFINE];
        q1t_one[..cols].copy_from_slice(&one[..cols]);
        Self {
            warped: controls.clone(),
            controls,
            reflectors,
            r,
            q1t_one,
            cross,
            tridiagonal,
            factor: TridiagonalFactor::new(rank),
            gamma: [vec![0.0; rank], vec![0.0; rank]],
            sweep: [vec![0.0; rank], vec![0.0; rank]],
            targets: [vec![0.0; n], vec![0.0; n]],
            kc: [vec![0.0; n], vec![0.0; n]],
            d: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.controls.len()
    }

    fn affine_columns(&self) -> usize {
        self.len().min(AFFINE)
    }

    pub(super) fn controls(&self) -> &[[f64; 2]] {
        &self.controls
    }

    /// The current warp at the control points.
    pub(super) fn warped(&self) -> &[[f64; 2]] {
        &self.warped
    }

    /// The current non-affine coefficients `c = Q₂ γ`, one `[x, y]` per control point.
    pub(super) fn coefficients(&self) -> Vec<[f64; 2]> {
        let (n, cols) = (self.len(), self.affine_columns());
        let column = |k: usize| {
            let mut c = vec![0.0; n];
            c[cols..].copy_from_slice(&self.gamma[k]);
            self.reflectors.apply(&mut c);
            c
        };
        let (x, y) = (column(0), column(1));
        x.into_iter().zip(y).map(|(x, y)| [x, y]).collect()
    }

    pub(super) fn affine(&self) -> [[f64; 2]; 3] {
        self.d
    }

    /// Sets the targets `y` (one per control point).
    pub(super) fn set_targets(&mut self, targets: &[[f64; 2]]) {
        for (k, column) in self.targets.iter_mut().enumerate() {
            for (e, t) in column.iter_mut().zip(targets) {
                *e = t[k];
            }
        }
    }

    /// Sets the bending weight `l1` of the coming fits.
    pub(super) fn set_bending(&mut self, l1: f64) {
        self.factor.factor(&self.tridiagonal, l1);
    }

    /// Refits the TPS to the targets with the set bending weight and affine weight `l2`.
    pub(super) fn fit(&mut self, l2: f64) {
        let [tx, ty] = &mut self.targets;
        self.reflectors.apply_transpose_both([tx, ty]);
        self.fit_bending();
        self.fit_affine(l2);
        let [kx, ky] = &mut self.kc;
        self.reflectors.apply_both([kx, ky]);
        for (i, (w, p)) in self.warped.iter_mut().zip(&self.controls).enumerate() {
            let d = &self.d;
            w[0] = d[0][0] + p[0] * d[1][0] + p[1] * d[2][0] + self.kc[0][i];
            w[1] = d[0][1] + p[0] * d[1][1] + p[1] * d[2][1] + self.kc[1][i];
        }
    }

    /// `γ = (A + λ₁ I)⁻¹ Q₂ᵀ y` and `Qᵀ K c = [B γ; Q₂ᵀ y − λ₁ γ]` (in `kc`), from `Qᵀ y` in
    /// `targets`.
    fn fit_bending(&mut self) {
        let cols = self.affine_columns();
        let rank = self.tridiagonal.rank();
        if rank == 0 || !self.factor.ok {
            for column in self.gamma.iter_mut().chain(&mut self.kc) {
                column.fill(0.0);
            }
            return;
        }
        // The sweeps run in f32: `V` is f32 already, and the targets come from f32 sums.
        for (sweep, targets) in self.sweep.iter_mut().zip(&self.targets) {
            sweep.iter_mut().zip(&targets[cols..]).for_each(|(s, &t)| *s = t as f32);
        }
        self.tridiagonal.apply_transpose(&mut self.sweep);
        for (sweep, gamma) in self.sweep.iter().zip(&mut self.gamma) {
            gamma.iter_mut().zip(sweep).for_each(|(g, &s)| *g = f64::from(s));
        }
        let [g0, g1] = &mut self.gamma;
        self.factor.solve_both(g0, g1);
        for (sweep, gamma) in self.sweep.iter_mut().zip(&self.gamma) {
            sweep.iter_mut().zip(gamma).for_each(|(s, &g)| *s = g as f32);
        }
        self.tridiagonal.apply(&mut self.sweep);
        for (sweep, gamma) in self.sweep.iter().zip(&mut self.gamma) {
            gamma.iter_mut().zip(sweep).for_each(|(g, &s)| *g = f64::from(s));
        }
        let lambda = self.factor.bending;
        for k in 0..2 {
            let (kc, gamma, projected) = (&mut self.kc[k], &self.gamma[k], &self.targets[k][cols..]);
            for (row, e) in kc[..cols].iter_mut().enumerate() {
                let b = &self.cross[row * rank..(row + 1) * rank];
                *e = dot(b, gamma);
            }
            for ((e, p), g) in kc[cols..].iter_mut().zip(projected).zip(gamma) {
                *e = p - lambda * g;
            }
        }
    }

    /// `d` from `(RᵀR + λ₂ I)(d − I) = Rᵀ Q₁ᵀ (ŷ − K c) − RᵀR`, `ŷ = [1 y]`, with `Qᵀ y` in
    /// `targets` and `Qᵀ K c` in `kc`.
    fn fit_affine(&mut self, l2: f64) {
        let mut q1r = Matrix3::zeros();
        for k in 0..self.affine_columns() {
            q1r[(k, 0)] = self.q1t_one[k];
            q1r[(k, 1)] = self.targets[0][k] - self.kc[0][k];
            q1r[(k, 2)] = self.targets[1][k] - self.kc[1][k];
        }
        let rtr = self.r.transpose() * self.r;
        let lhs = rtr + Matrix3::identity() * l2;
        let a = lhs
            .cholesky()
            .map(|ch| ch.solve(&(self.r.transpose() * q1r - rtr)))
            .unwrap_or_else(Matrix3::zeros);
        let d = a + Matrix3::identity();
        self.d = [[d[(0, 1)], d[(0, 2)]], [d[(1, 1)], d[(1, 2)]], [d[(2, 1)], d[(2, 2)]]];
    }
}

/// `K`'s lower triangle column by column (column j holds rows j..n), `K_ij = U(|x_i − x_j|)`, with
/// the logarithms vectorised in f32: the system `A` is reduced in f32 anyway, and scalar f64 `ln`
/// was 2–3 % of a registration.
fn kernel_lower(controls: &[[f64; 2]]) -> Vec<f64> {
    let n = controls.len();
    let mut kernel = Vec::with_capacity(n * (n + 1) / 2);
    let (mut r2, mut logs) = (vec![0.0f32; n], vec![0.0f32; n]);
    for (j, q) in controls.iter().enumerate() {
        let rows = n - j;
        let start = kernel.len();
        kernel.extend(
            controls[j..]
                .iter()
                .map(|p| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)),
        );
        for (r, &d) in r2.iter_mut().zip(&kernel[start..]) {
            *r = d as f32;
        }
        ln_clamped(&r2[..rows], &mut logs[..rows]);
        // U = ½ r² ln r², 0 at r = 0 (where the clamped logarithm is finite).
        for (u, &l) in kernel[start..].iter_mut().zip(&logs[..rows]) {
            *u = if *u > 0.0 { 0.5 * *u * f64::from(l) } else { 0.0 };
        }
    }
    kernel
}

/// `Qᵀ K Q` in the two pieces the fit keeps: the system `A = Q₂ᵀ K Q₂` (its lower triangle, in
/// f32, for the reduction) and `B = Q₁ᵀ K Q₂` (cols × r, row-major).
///
/// With `P`'s reflectors in compact WY form, `Q = I − Y T Yᵀ` (Y n × 3, T upper triangular),
/// `Qᵀ K Q = K − W Yᵀ − Y Wᵀ` for `Z = K Y` and `W = Z T − ½ Y (Tᵀ Yᵀ Z T)`: one pass over `K`'s
/// lower triangle for `Z` and one for the rank-6 update, where applying the reflectors to the
/// full matrix one by one took six passes over twice the bytes.
fn projected_kernel(controls: &[[f64; 2]], reflectors: &Reflectors) -> (PackedLower, Vec<f64>) {
    let n = controls.len();
    let cols = reflectors.taus.len();
    let kernel = kernel_lower(controls);
    let zero = vec![0.0; n];
    let y: [&[f64]; AFFINE] = std::array::from_fn(|k| reflectors.vectors.get(k).map_or(&zero[..], |v| &v[..]));
    let t = wy_triangle(y, &reflectors.taus);
    let z = kernel_times(&kernel, y);
    let w = low_rank_factor(&z, y, &t);
    let w: [&[f64]; AFFINE] = std::array::from_fn(|k| &w[k][..]);
    let projected =
        |i: usize, j: usize, kij: f64| kij - (0..AFFINE).map(|k| w[k][i] * y[k][j] + y[k][i] * w[k][j]).sum::<f64>();
    let cross = (0..cols)
        .flat_map(|a| (cols..n).map(move |j| (a, j)))
        .map(|(a, j)| projected(a, j, kernel[lower_start(n, a) + j - a]))
        .collect();
    let system = PackedLower::from_columns(n - cols, |c, out| {
        let j = c + cols;
        let column = &kernel[lower_start(n, j)..lower_start(n, j + 1)];
        let update = ColumnUpdate {
            w: w.map(|w| &w[j..]),
            y: y.map(|y| &y[j..]),
            wj: w.map(|w| w[j]),
            yj: y.map(|y| y[j]),
        };
        low_rank_column(column, update, out);
    });
    (system, cross)
}

/// Where column j starts in an unpadded lower triangle of n rows stored column by column
/// ([`kernel_lower`]'s layout).
fn lower_start(n: usize, j: usize) -> usize {
    j * n - j * j.saturating_sub(1) / 2
}

/// `T` of the compact WY form `H₀ H₁ H₂ = I − Y T Yᵀ` (upper triangular), by the forward
/// recurrence `T_kk = τ_k`, `T[..k, k] = −τ_k T[..k, ..k] Yᵀ[..k] y_k`.
fn wy_triangle(y: [&[f64]; AFFINE], taus: &[f64]) -> [[f64; AFFINE]; AFFINE] {
    let mut t = [[0.0; AFFINE]; AFFINE];
    for (k, &tau) in taus.iter().enumerate().take(AFFINE) {
        t[k][k] = tau;
        let g: [f64; AFFINE] = std::array::from_fn(|i| if i < k { dot(y[i], y[k]) } else { 0.0 });
        for row in t.iter_mut().take(k) {
            row[k] = -tau * row.iter().zip(&g).take(k).map(|(t, g)| t * g).sum::<f64>();
        }
    }
    t
}

/// `Z = K Y` from `K`'s lower triangle ([`kernel_lower`]), in one pass over it.
fn kernel_times(kernel: &[f64], y: [&[f64]; AFFINE]) -> [Vec<f64>; AFFINE] {
    let n = y[0].len();
    let mut z: [Vec<f64>; AFFINE] = std::array::from_fn(|_| vec![0.0; n]);
    for j in 0..n {
        let column = &kernel[lower_start(n, j)..lower_start(n, j + 1)];
        let yj = y.map(|y| y[j]);
        let [z0, z1, z2] = &mut z;
        let (z0, z1, z2) = (&mut z0[j..], &mut z1[j..], &mut z2[j..]);
        let below = symmetric_column(
            &column[1..],
            y.map(|y| &y[j + 1..]),
            yj,
            [&mut z0[1..], &mut z1[1..], &mut z2[1..]],
        );
        for (k, zk) in [z0, z1, z2].into_iter().enumerate() {
            zk[0] += below[k] + column[0] * yj[k];
        }
    }
    z
}

/// `W = Z T − ½ Y M` with `M = Tᵀ (Yᵀ Z) T` (symmetric: `Yᵀ Z = Yᵀ K Y`), so that
/// `Qᵀ K Q = K − W Yᵀ − Y Wᵀ`.
fn low_rank_factor(z: &[Vec<f64>; AFFINE], y: [&[f64]; AFFINE], t: &[[f64; AFFINE]; AFFINE]) -> [Vec<f64>; AFFINE] {
    let n = y[0].len();
    let yz: [[f64; AFFINE]; AFFINE] = std::array::from_fn(|a| std::array::from_fn(|b| dot(y[a], &z[b])));
    let gram: [[f64; AFFINE]; AFFINE] = std::array::from_fn(|a| std::array::from_fn(|b| 0.5 * (yz[a][b] + yz[b][a])));
    let gt: [[f64; AFFINE]; AFFINE] =
        std::array::from_fn(|a| std::array::from_fn(|b| (0..AFFINE).map(|l| gram[a][l] * t[l][b]).sum()));
    let m: [[f64; AFFINE]; AFFINE] =
        std::array::from_fn(|a| std::array::from_fn(|b| (0..AFFINE).map(|l| t[l][a] * gt[l][b]).sum()));
    std::array::from_fn(|k| {
        (0..n)
            .map(|i| (0..AFFINE).map(|l| z[l][i] * t[l][k] - 0.5 * y[l][i] * m[l][k]).sum())
            .collect()
    })
}

/// For one column of `K` below its diagonal (`column`, rows below `j`; `y` the same rows of `Y`,
/// `yj` row `j`): adds `column · yj_k` to each `z_k` and returns `column · y_k`.
fn symmetric_column(column: &[f64], y: [&[f64]; AFFINE], yj: [f64; AFFINE], z: [&mut [f64]; AFFINE]) -> [f64; AFFINE] {
    #[cfg(target_arch = "x86_64")]
    if wide_vectors() {
        // SAFETY: `wide_vectors` says this CPU has AVX2 and FMA.
        return unsafe { symmetric_column_avx2(column, y, yj, z) };
    }
    symmetric_column_plain(column, y, yj, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn symmetric_column_avx2(
    column: &[f64],
    y: [&[f64]; AFFINE],
    yj: [f64; AFFINE],
    z: [&mut [f64]; AFFINE],
) -> [f64; AFFINE] {
    symmetric_column_plain(column, y, yj, z)
}

#[inline(always)]
fn symmetric_column_plain(
    column: &[f64],
    y: [&[f64]; AFFINE],
    yj: [f64; AFFINE],
    z: [&mut [f64]; AFFINE],
) -> [f64; AFFINE] {
    let n = column.len();
    let [y0, y1, y2] = y.map(|y| &y[..n]);
    let [z0, z1, z2] = z;
    let (z0, z1, z2) = (&mut z0[..n], &mut z1[..n], &mut z2[..n]);
    let mut acc = [[0.0f64; 4]; AFFINE];
    let quads = n / 4 * 4;
    for (((((k4, a), b), c), (p, q)), r) in column[..quads]
        .chunks_exact(4)
        .zip(y0.chunks_exact(4))
        .zip(y1.chunks_exact(4))
        .zip(y2.chunks_exact(4))
        .zip(z0.chunks_exact_mut(4).zip(z1.chunks_exact_mut(4)))
        .zip(z2.chunks_exact_mut(4))
    {
        for lane in 0..4 {
            let kij = k4[lane];
            p[lane] += kij * yj[0];
            q[lane] += kij * yj[1];
            r[lane] += kij * yj[2];
            acc[0][lane] += kij * a[lane];
            acc[1][lane] += kij * b[lane];
            acc[2][lane] += kij * c[lane];
        }
    }
    let mut sums = acc.map(|a| (a[0] + a[1]) + (a[2] + a[3]));
    for i in quads..n {
        let kij = column[i];
        z0[i] += kij * yj[0];
        z1[i] += kij * yj[1];
        z2[i] += kij * yj[2];
        sums[0] += kij * y0[i];
        sums[1] += kij * y1[i];
        sums[2] += kij * y2[i];
    }
    sums
}

/// The rank-6 update of one column `j` of `K`, from row `j` down: `w` and `y` those rows of `W`
/// and `Y`, `wj` and `yj` row `j`.
#[derive(Clone, Copy)]
struct ColumnUpdate<'a> {
    w: [&'a [f64]; AFFINE],
    y: [&'a [f64]; AFFINE],
    wj: [f64; AFFINE],
    yj: [f64; AFFINE],
}

/// One column of `K − W Yᵀ − Y Wᵀ`, rounded to f32 into `out`.
fn low_rank_column(column: &[f64], update: ColumnUpdate<'_>, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if wide_vectors() {
        // SAFETY: `wide_vectors` says this CPU has AVX2 and FMA.
        return unsafe { low_rank_column_avx2(column, update, out) };
    }
    low_rank_column_plain(column, update, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn low_rank_column_avx2(column: &[f64], update: ColumnUpdate<'_>, out: &mut [f32]) {
    low_rank_column_plain(column, update, out)
}

#[inline(always)]
fn low_rank_column_plain(column: &[f64], update: ColumnUpdate<'_>, out: &mut [f32]) {
    let ColumnUpdate { w, y, wj, yj } = update;
    let n = out.len();
    let (column, [w0, w1, w2], [y0, y1, y2]) = (&column[..n], w.map(|w| &w[..n]), y.map(|y| &y[..n]));
    for i in 0..n {
        let update =
            (w0[i] * yj[0] + y0[i] * wj[0]) + (w1[i] * yj[1] + y1[i] * wj[1]) + (w2[i] * yj[2] + y2[i] * wj[2]);
        out[i] = (column[i] - update) as f32;
    }
}

/// `K`, n×n row-major (symmetric): the plain matrix the tests check the fit against.
#[cfg(test)]
fn kernel_matrix(controls: &[[f64; 2]]) -> Vec<f64> {
    let n = controls.len();
    let mut kernel = vec![0.0; n * n];
    for (i, p) in controls.iter().enumerate() {
        for (j, q) in controls.iter().enumerate() {
            kernel[i * n + j] = tps_kernel((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
        }
    }
    kernel
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn points(n: usize) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                [2.0 * t - 1.0 + 0.05 * (7.0 * t).sin(), (5.0 * t).sin() * 0.6]
            })
            .collect()
    }

    /// The fit against the bordered TPS system `[K + λ₁ I, P; Pᵀ, 0]` solved densely, in the
    /// affine-free limit (λ₂ → 0 leaves d as the exact bordered solution).
    #[test]
    fn fit_matches_the_dense_bordered_solution() {
        for n in [4, 5, 17, 60] {
            let controls = points(n);
            let targets: Vec<[f64; 2]> = controls
                .iter()
                .map(|p| [p[0] + 0.1 * (3.0 * p[1]).cos(), p[1] - 0.2 * p[0] * p[0]])
                .collect();
            let l1 = 0.3;
            let mut fit = TpsFit::new(controls.clone());
            fit.set_targets(&targets);
            fit.set_bending(l1);
            fit.fit(1e-12);
            let k = kernel_matrix(&controls);
            let mut m = DMatrix::<f64>::zeros(n + 3, n + 3);
            for i in 0..n {
                for j in 0..n {
                    m[(i, j)] = k[i * n + j] + if i == j { l1 } else { 0.0 };
                }
                let p = [1.0, controls[i][0], controls[i][1]];
                for (a, pa) in p.iter().enumerate() {
                    m[(i, n + a)] = *pa;
                    m[(n + a, i)] = *pa;
                }
            }
            let rhs = DMatrix::from_fn(n + 3, 2, |i, c| if i < n { targets[i][c] } else { 0.0 });
            let solution = m.lu().solve(&rhs).expect("the bordered system is regular");
            let c = fit.coefficients();
            // The system is tridiagonalised in f32 (see `tridiagonal`): the non-affine
            // coefficients agree to f32 precision of their own size.
            let largest = (0..n)
                .map(|i| solution[(i, 0)].abs().max(solution[(i, 1)].abs()))
                .fold(0.0, f64::max);
            for i in 0..n {
                for col in 0..2 {
                    assert!(
                        (c[i][col] - solution[(i, col)]).abs() < 1e-5 * largest,
                        "n={n} c[{i}][{col}] {} vs {}",
                        c[i][col],
                        solution[(i, col)]
                    );
                }
            }
            for (row, d) in fit.affine().iter().enumerate() {
                for col in 0..2 {
                    assert!(
                        (d[col] - solution[(n + row, col)]).abs() < 1e-7,
                        "n={n} d[{row}][{col}]"
                    );
                }
            }
            // The warp at the control points is P d + K c, from the same coefficients.
            for (i, w) in fit.warped().iter().enumerate() {
                for col in 0..2 {
                    let p = [1.0, controls[i][0], controls[i][1]];
                    let expected = (0..3).map(|a| p[a] * solution[(n + a, col)]).sum::<f64>()
                        + (0..n).map(|j| k[i * n + j] * solution[(j, col)]).sum::<f64>();
                    assert!((w[col] - expected).abs() < 1e-7, "n={n} warped[{i}][{col}]");
                }
            }
        }
    }

    /// The kernel's vectorised f32 logarithms against `tps_kernel` in f64, coincident points
    /// included.
    #[test]
    fn the_kernel_matches_the_plain_one_to_f32_precision() {
        let mut controls = points(37);
        controls.push(controls[5]);
        let n = controls.len();
        let lower = kernel_lower(&controls);
        for j in 0..n {
            let offset = lower_start(n, j);
            for i in j..n {
                let (p, q) = (controls[i], controls[j]);
                let r2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                let want = tps_kernel(r2);
                let got = lower[offset + i - j];
                // f32 rounding of r² and of its logarithm, scaled by ½ r².
                assert!(
                    (got - want).abs() <= 1e-6 * want.abs() + 1e-7 * r2,
                    "K[{i}][{j}]: {got} vs {want}"
                );
            }
        }
        assert_eq!(lower[lower_start(n, 5) + (n - 1 - 5)], 0.0, "coincident points");
    }

    /// `A = Q₂ᵀ K Q₂` and `B = Q₁ᵀ K Q₂` from the compact WY update against `Qᵀ K Q` formed
    /// with `Q` written out, including the sets too small for three reflectors.
    #[test]
    fn the_projected_kernel_matches_the_explicit_congruence() {
        for n in [1, 2, 3, 4, 7, 33] {
            let controls = points(n);
            let (reflectors, _) = Reflectors::of(&controls);
            let q = DMatrix::from_fn(n, n, |_, _| 0.0).map_with_location(|i, j, _| {
                let mut e = vec![0.0; n];
                e[j] = 1.0;
                reflectors.apply(&mut e);
                e[i]
            });
            // The kernel as `kernel_lower` computes it (f32 logarithms, checked on its own below).
            let lower = kernel_lower(&controls);
            let k = DMatrix::from_fn(n, n, |i, j| lower[lower_start(n, i.min(j)) + i.abs_diff(j)]);
            let want = q.transpose() * k * &q;
            let (system, cross) = projected_kernel(&controls, &reflectors);
            let cols = n.min(AFFINE);
            let scale = want.abs().max().max(1.0);
            for j in cols..n {
                for i in j..n {
                    let got = f64::from(system.get(i - cols, j - cols));
                    assert!(
                        (got - want[(i, j)]).abs() < 1e-6 * scale,
                        "n={n} A[{i}][{j}]: {got} vs {}",
                        want[(i, j)]
                    );
                }
            }
            for a in 0..cols {
                for j in cols..n {
                    let got = cross[a * (n - cols) + j - cols];
                    assert!(
                        (got - want[(a, j)]).abs() < 1e-12 * scale,
                        "n={n} B[{a}][{j}]: {got} vs {}",
                        want[(a, j)]
                    );
                }
            }
        }
    }

    /// The blocked sweeps against the reflectors applied one at a time, `H_k = I − τ_k v_k v_kᵀ`,
    /// with every kind of last block.
    #[test]
    fn blocked_sweeps_match_the_reflectors_one_by_one() {
        for r in [1, 2, 3, 5, 6, 9, 23, 42] {
            let a = |i: usize, j: usize| 1.0 / (1.0 + i.abs_diff(j) as f64) + if i == j { r as f64 } else { 0.3 };
            let reduction = tridiagonalise(PackedLower::from_fn(r, a));
            let reflect = |k: usize, x: &mut Vec<f64>| {
                let h = &reduction.reflectors[k];
                let mut v = vec![0.0; r];
                v[k + 1..].iter_mut().zip(&h.tail).for_each(|(v, &t)| *v = f64::from(t));
                let s = h.tau * v.iter().zip(x.iter()).map(|(v, x)| v * x).sum::<f64>();
                x.iter_mut().zip(&v).for_each(|(x, v)| *x -= s * v);
            };
            let start: [Vec<f32>; 2] = [
                (0..r).map(|i| (i as f32 * 0.7).sin()).collect(),
                (0..r).map(|i| 1.0 + (i as f32 * 1.3).cos()).collect(),
            ];
            let tri = Tridiagonal::of(PackedLower::from_fn(r, a));
            for transpose in [true, false] {
                let mut blocked = start.clone();
                let mut one_by_one = start
                    .clone()
                    .map(|x| x.into_iter().map(f64::from).collect::<Vec<f64>>());
                if transpose {
                    tri.apply_transpose(&mut blocked);
                    for x in &mut one_by_one {
                        (0..r.saturating_sub(1)).for_each(|k| reflect(k, x));
                    }
                } else {
                    tri.apply(&mut blocked);
                    for x in &mut one_by_one {
                        (0..r.saturating_sub(1)).rev().for_each(|k| reflect(k, x));
                    }
                }
                // The sweeps run in f32 (entries are O(1)).
                for (b, o) in blocked.iter().flatten().zip(one_by_one.iter().flatten()) {
                    assert!(
                        (f64::from(*b) - o).abs() < 2e-5,
                        "r={r} transpose={transpose}: {b} vs {o}"
                    );
                }
            }
            // The baseline build of the block loops agrees with the AVX2 one the sweeps above ran.
            #[cfg(target_arch = "x86_64")]
            if wide_vectors() {
                let close = |a: f32, b: f32| (a - b).abs() < 1e-5 * (1.0 + a.abs());
                for block in &tri.blocks {
                    let (x0, x1) = (&start[0][block.start..], &start[1][block.start..]);
                    // SAFETY: `wide_vectors` says this CPU has AVX2 and FMA.
                    let wide = unsafe { project_avx2(&block.columns, x0, x1) };
                    let plain = project(&block.columns, x0, x1);
                    for (a, b) in plain.iter().flatten().zip(wide.iter().flatten()) {
                        assert!(close(*a, *b), "r={r}: projection {a} vs {b}");
                    }
                    let (mut p0, mut p1, mut v0, mut v1) = (x0.to_vec(), x1.to_vec(), x0.to_vec(), x1.to_vec());
                    let u = [[0.3, -1.1, 0.7, 2.0], [-0.4, 0.2, 1.5, -0.9]];
                    update(block.columns.each_ref().map(|c| &c[..]), [&mut p0, &mut p1], &u);
                    // SAFETY: as above.
                    unsafe { update_avx2(&block.columns, [&mut v0, &mut v1], &u) };
                    for (a, b) in p0.iter().chain(&p1).zip(v0.iter().chain(&v1)) {
                        assert!(close(*a, *b), "r={r}: update {a} vs {b}");
                    }
                }
            }
        }
    }

    #[test]
    fn three_or_fewer_points_fit_an_affine_map() {
        let controls = vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        let targets = vec![[1.0, 2.0], [3.0, 2.0], [1.0, 5.0]];
        let mut fit = TpsFit::new(controls);
        fit.set_targets(&targets);
        fit.set_bending(0.1);
        fit.fit(1e-12);
        for (w, t) in fit.warped().iter().zip(&targets) {
            assert!(
                (w[0] - t[0]).abs() < 1e-9 && (w[1] - t[1]).abs() < 1e-9,
                "{w:?} vs {t:?}"
            );
        }
    }
}
