//! The regularised TPS fit of TPS-RPM, in f64, with everything that depends only on the control
//! points computed once per registration.
//!
//! Chui's formulation: with the QR decomposition `P = [1 x] = [Q₁ Q₂] [R; 0]`, the non-affine
//! coefficients are `c = Q₂ γ` with `(Q₂ᵀ K Q₂ + λ₁ I) γ = Q₂ᵀ y` (a symmetric positive definite
//! system: the TPS kernel is conditionally positive definite on the null space of `Pᵀ`), and the
//! affine part solves the 3×3 ridge system `(RᵀR + λ₂ I)(d − I) = Rᵀ Q₁ᵀ (y − K c) − RᵀR`. The
//! kernel matrix `K`, `Q₁`, `Q₂`, `R`, `K Q₂` and `Q₂ᵀ K Q₂` are built once per registration;
//! the Cholesky factor of `Q₂ᵀ K Q₂ + λ₁ I` (through `faer`, in place) once per temperature, since
//! `λ₁` changes only with the temperature; each fit is then `Q₂ᵀ y`, two triangular solves and
//! `K c = (K Q₂) γ`, into buffers allocated up front. `c = Q₂ γ` itself is formed only when the
//! warp is read out.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use nalgebra::{DMatrix, Matrix3};

/// The TPS kernel `U(r) = r² log r`, written with `r²` (`U = ½ r² log r²`), 0 at `r = 0`.
pub fn tps_kernel(r2: f64) -> f64 {
    if r2 > 1e-300 { 0.5 * r2 * r2.ln() } else { 0.0 }
}

/// The TPS fit to one set of control points (normalised units).
pub(super) struct TpsFit {
    controls: Vec<[f64; 2]>,
    /// `K Q₂`, n×r column-major: the warp's non-affine part at the control points is `K Q₂ γ`.
    kernel_q2: Vec<f64>,
    /// `Q₁`, n×3 column-major (fewer columns when n < 3).
    q1: Vec<f64>,
    /// `Q₂`, n×r column-major, r = n − 3 (0 when n ≤ 3).
    q2: Vec<f64>,
    rank: usize,
    r: Matrix3<f64>,
    /// `Q₂ᵀ K Q₂`, r×r column-major.
    inner: Vec<f64>,
    /// The Cholesky factor of `Q₂ᵀ K Q₂ + λ₁ I` (lower triangle), r×r column-major.
    factor: Vec<f64>,
    /// Whether `factor` holds a valid factorisation; if not, the fit is affine only.
    factor_ok: bool,
    workspace: MemBuffer,
    /// `Q₂ᵀ y`, then `γ`, r×2 column-major (0 while the fit is affine only).
    gamma: Vec<f64>,
    /// The targets `y`, n×2 column-major (x then y).
    pub(super) targets: Vec<f64>,
    /// `K c`, n×2 column-major.
    kc: Vec<f64>,
    /// The affine part: rows 1, x, y; columns x, y.
    d: [[f64; 2]; 3],
    /// The warp at the control points, `P d + K c`.
    warped: Vec<[f64; 2]>,
}

impl TpsFit {
    /// Precomputes everything that depends only on `controls`; the warp starts as the identity.
    pub(super) fn new(controls: Vec<[f64; 2]>) -> Self {
        let n = controls.len();
        let mut kernel = vec![0.0; n * n];
        for (i, p) in controls.iter().enumerate() {
            for (j, q) in controls.iter().enumerate() {
                kernel[i * n + j] = tps_kernel((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
            }
        }
        let (q1, q2, r) = null_space(&controls);
        let rank = n.saturating_sub(3);
        let (kernel_q2, inner) = projected_kernel(&kernel, &q2, n, rank);
        let scratch = llt::factor::cholesky_in_place_scratch::<f64>(rank, Par::Seq, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(rank, 2, Par::Seq));
        Self {
            warped: controls.clone(),
            controls,
            kernel_q2,
            q1,
            q2,
            rank,
            r,
            inner,
            factor: vec![0.0; rank * rank],
            factor_ok: false,
            workspace: MemBuffer::new(scratch),
            gamma: vec![0.0; rank * 2],
            targets: vec![0.0; n * 2],
            kc: vec![0.0; n * 2],
            d: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.controls.len()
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
        let (n, r) = (self.len(), self.rank);
        let mut c = vec![0.0; n * 2];
        if r > 0 {
            let q2 = MatRef::from_column_major_slice(&self.q2, n, r);
            let gamma = MatRef::from_column_major_slice(&self.gamma, r, 2);
            let out = MatMut::from_column_major_slice_mut(&mut c, n, 2);
            matmul(out, Accum::Replace, q2, gamma, 1.0, Par::Seq);
        }
        (0..n).map(|i| [c[i], c[n + i]]).collect()
    }

    pub(super) fn affine(&self) -> [[f64; 2]; 3] {
        self.d
    }

    /// Sets the targets `y` (one per control point).
    pub(super) fn set_targets(&mut self, targets: &[[f64; 2]]) {
        let n = self.len();
        for (i, t) in targets.iter().enumerate() {
            self.targets[i] = t[0];
            self.targets[n + i] = t[1];
        }
    }

    /// Factors `Q₂ᵀ K Q₂ + λ₁ I` for the bending weight `l1` of the coming fits.
    pub(super) fn set_bending(&mut self, l1: f64) {
        let r = self.rank;
        if r == 0 {
            return;
        }
        self.factor.copy_from_slice(&self.inner);
        for k in 0..r {
            self.factor[k * r + k] += l1;
        }
        let stack = MemStack::new(&mut self.workspace);
        let factor = MatMut::from_column_major_slice_mut(&mut self.factor, r, r);
        self.factor_ok =
            llt::factor::cholesky_in_place(factor, Default::default(), Par::Seq, stack, Default::default()).is_ok();
    }

    /// Refits the TPS to the targets with the factored bending weight and affine weight `l2`.
    pub(super) fn fit(&mut self, l2: f64) {
        self.fit_bending();
        self.fit_affine(l2);
        let n = self.len();
        for (i, (w, p)) in self.warped.iter_mut().zip(&self.controls).enumerate() {
            let d = &self.d;
            w[0] = d[0][0] + p[0] * d[1][0] + p[1] * d[2][0] + self.kc[i];
            w[1] = d[0][1] + p[0] * d[1][1] + p[1] * d[2][1] + self.kc[n + i];
        }
    }

    /// `γ = (Q₂ᵀ K Q₂ + λ₁ I)⁻¹ Q₂ᵀ y` and `K c = (K Q₂) γ`.
    fn fit_bending(&mut self) {
        let (n, r) = (self.len(), self.rank);
        if r == 0 || !self.factor_ok {
            self.gamma.fill(0.0);
            self.kc.fill(0.0);
            return;
        }
        let q2 = MatRef::from_column_major_slice(&self.q2, n, r);
        let y = MatRef::from_column_major_slice(&self.targets, n, 2);
        let mut gamma = MatMut::from_column_major_slice_mut(&mut self.gamma, r, 2);
        matmul(gamma.as_mut(), Accum::Replace, q2.transpose(), y, 1.0, Par::Seq);
        let stack = MemStack::new(&mut self.workspace);
        let factor = MatRef::from_column_major_slice(&self.factor, r, r);
        llt::solve::solve_in_place(factor, gamma.as_mut(), Par::Seq, stack);
        let kernel_q2 = MatRef::from_column_major_slice(&self.kernel_q2, n, r);
        let kc = MatMut::from_column_major_slice_mut(&mut self.kc, n, 2);
        matmul(kc, Accum::Replace, kernel_q2, gamma.as_ref(), 1.0, Par::Seq);
    }

    /// `d` from `(RᵀR + λ₂ I)(d − I) = Rᵀ Q₁ᵀ (ŷ − K c) − RᵀR`, `ŷ = [1 y]`.
    fn fit_affine(&mut self, l2: f64) {
        let n = self.len();
        let cols = self.q1.len() / n.max(1);
        let mut q1r = Matrix3::zeros();
        for k in 0..cols {
            let q = &self.q1[k * n..(k + 1) * n];
            for (i, &qi) in q.iter().enumerate() {
                q1r[(k, 0)] += qi;
                q1r[(k, 1)] += qi * (self.targets[i] - self.kc[i]);
                q1r[(k, 2)] += qi * (self.targets[n + i] - self.kc[n + i]);
            }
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

/// `Q₁` (n×min(n,3)), `Q₂` (n×(n−3)), both column-major, and `R` (3×3, zero-padded) of
/// `P = [1 x]`. The Householder QR gives an orthonormal `Q` even when the points are collinear
/// (then `R` is singular and `Q₂` one column short of the whole null space).
fn null_space(controls: &[[f64; 2]]) -> (Vec<f64>, Vec<f64>, Matrix3<f64>) {
    let n = controls.len();
    let p = DMatrix::from_fn(n, 3, |i, j| if j == 0 { 1.0 } else { controls[i][j - 1] });
    let qr = p.qr();
    let mut qt = DMatrix::<f64>::identity(n, n);
    qr.q_tr_mul(&mut qt);
    // Row k of Qᵀ is column k of Q.
    let qt = &qt;
    let column = |k: usize| (0..n).map(move |i| qt[(k, i)]);
    let cols = n.min(3);
    let q1 = (0..cols).flat_map(column).collect();
    let q2 = (cols..n).flat_map(column).collect();
    let r_thin = qr.r();
    let r = Matrix3::from_fn(|i, j| {
        if i < r_thin.nrows() && j < r_thin.ncols() {
            r_thin[(i, j)]
        } else {
            0.0
        }
    });
    (q1, q2, r)
}

/// `K Q₂` (n×r column-major) and `Q₂ᵀ K Q₂` (r×r column-major, symmetrised).
fn projected_kernel(kernel: &[f64], q2: &[f64], n: usize, r: usize) -> (Vec<f64>, Vec<f64>) {
    let mut inner = vec![0.0; r * r];
    if r == 0 {
        return (Vec::new(), inner);
    }
    let q2 = MatRef::from_column_major_slice(q2, n, r);
    let kernel = MatRef::from_column_major_slice(kernel, n, n);
    let mut kq2 = vec![0.0; n * r];
    let mut kq2_mat = MatMut::from_column_major_slice_mut(&mut kq2, n, r);
    matmul(kq2_mat.as_mut(), Accum::Replace, kernel, q2, 1.0, Par::Seq);
    let out = MatMut::from_column_major_slice_mut(&mut inner, r, r);
    matmul(out, Accum::Replace, q2.transpose(), kq2_mat.as_ref(), 1.0, Par::Seq);
    for i in 0..r {
        for j in 0..i {
            let mean = 0.5 * (inner[j * r + i] + inner[i * r + j]);
            inner[j * r + i] = mean;
            inner[i * r + j] = mean;
        }
    }
    (kq2, inner)
}
