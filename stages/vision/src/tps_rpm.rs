//! TPS-RPM point-set registration (Chui & Rangarajan 2000) and the paper's rope distance.
//!
//! Given two 2-D point sets `a` (N points) and `b` (K points), TPS-RPM finds a thin-plate-spline
//! warp `f` and a soft correspondence `M` (an (N+1)×(K+1) matrix with an outlier row and column)
//! that minimise the matching energy, by deterministic annealing:
//!
//! 1. Both sets are normalised by a common centroid and scale (the RMS radius of their union), so
//!    every parameter below is in units of the rope's own size and does not depend on the image.
//! 2. At temperature `T` (from `t_init` down to `t_final`, multiplied by `anneal_rate` each step),
//!    `iters_per_t` times: `m_ij = exp(-|b_j − f(a_i)|² / 2T)`, the outlier column and row hold
//!    `exp(-δ² / 2T)` with `δ = outlier_distance`; `sinkhorn_iters` alternating row and column
//!    normalisations (the outlier row and column are not normalised themselves); then each `a_i`
//!    gets the target `y_i = (Σ_j m_ij b_j + m_i,out · f(a_i)) / (Σ_j m_ij + m_i,out)`: the mass a
//!    point sends to the outlier column votes for "stay where you are".
//! 3. The TPS `f(x) = [1 x] d + Σ_i c_i U(|x − a_i|)`, `U(r) = r² log r`, is refit to the targets
//!    with bending weight `λ₁ = bending · N · T / t_init` and affine weight
//!    `λ₂ = affine · N · T / t_init` (both floored, see [`TpsRpmConfig`]), through the QR
//!    decomposition of `P = [1 a]` and the null space `Q₂` of `Pᵀ` (Chui's formulation): the
//!    symmetric matrix `Q₂ᵀ K Q₂` is eigen-decomposed once per registration, so each solve is
//!    `γ = V (Λ + λ₁)⁻¹ Vᵀ Q₂ᵀ y`, `c = Q₂ γ`, and `d` solves the 3×3 ridge system
//!    `(RᵀR + λ₂ I)(d − I) = Rᵀ Q₁ᵀ (y − K c) − RᵀR`. No raw inverse of the bordered TPS system.
//!
//! The bidirectional variant ([`TpsRpmConfig::bidirectional`]) also fits the inverse warp `g`
//! (from `b` to `a`) and uses the mean of `|b_j − f(a_i)|²` and `|a_i − g(b_j)|²` in the
//! soft-assign, so the correspondence is consistent both ways.
//!
//! The rope distance ([`rope_distance`], DESIGN.md "Registration") is the mean distance between each
//! point and the point it is matched to in the other rope, both in the ORIGINAL image coordinates:
//! the warp only decides the matching (`a_i` is matched to the `b_j` nearest to `f(a_i)`). The
//! matching is done in both directions and the two means averaged, so the distance is symmetric.
//!
//! This module does not segment images or sample point sets (see [`crate::segment`] and
//! [`crate::points`]) and has no randomness: the same inputs give the same result.

use nalgebra::{DMatrix, Matrix3, SymmetricEigen};
use ropeline_schemas::PixelPoint;

/// Errors of registration; all are about the input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TpsRpmError {
    #[error("point set {which} is empty; segment a rope with pixels before registering")]
    Empty { which: &'static str },
    #[error("point {index} of set {which} is not finite ({x}, {y}); drop NaN/inf points first")]
    NotFinite {
        which: &'static str,
        index: usize,
        x: f64,
        y: f64,
    },
    #[error("all points of both sets coincide; there is no shape to register")]
    Degenerate,
    #[error("bad TPS-RPM parameter: {0}")]
    BadConfig(&'static str),
}

pub type Result<T> = std::result::Result<T, TpsRpmError>;

/// TPS-RPM parameters, all in normalised units (the union of both point sets centred on its
/// centroid and scaled to RMS radius 1), so they do not depend on the image size.
#[derive(Debug, Clone, PartialEq)]
pub struct TpsRpmConfig {
    /// Initial temperature (a variance, normalised units²). Default 0.5: every point sees every other.
    pub t_init: f64,
    /// Final temperature. Default 0.0005 (σ ≈ 2% of the rope's radius).
    pub t_final: f64,
    /// Geometric annealing factor per step, in (0, 1). Default 0.9 (66 steps).
    pub anneal_rate: f64,
    /// Soft-assign / TPS-fit alternations per temperature. Default 3.
    pub iters_per_t: usize,
    /// Sinkhorn row/column normalisations per soft-assign. Default 20.
    pub sinkhorn_iters: usize,
    /// Bending weight per point at `t_init`; annealed linearly with `T`. Default 1.0.
    pub bending: f64,
    /// Affine weight per point at `t_init` (pulls `d` toward the identity); annealed with `T`. Default 0.01.
    pub affine: f64,
    /// Floor of both regularisation weights per point (keeps repeated points solvable). Default 1e-6.
    pub min_regularisation: f64,
    /// Distance δ (normalised) beyond which a point prefers the outlier row/column; the outlier
    /// weight is `exp(-δ²/2T)`. Default 0.3.
    pub outlier_distance: f64,
    /// Fit the forward and inverse warps together. Default false.
    pub bidirectional: bool,
}

impl Default for TpsRpmConfig {
    fn default() -> Self {
        Self {
            t_init: 0.5,
            t_final: 0.0005,
            anneal_rate: 0.9,
            iters_per_t: 3,
            sinkhorn_iters: 20,
            bending: 1.0,
            affine: 0.01,
            min_regularisation: 1e-6,
            outlier_distance: 0.3,
            bidirectional: false,
        }
    }
}

impl TpsRpmConfig {
    fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(self.t_init) && pos(self.t_final) && self.t_final <= self.t_init) {
            return Err(TpsRpmError::BadConfig("need 0 < t_final <= t_init, both finite"));
        }
        if !(self.anneal_rate > 0.0 && self.anneal_rate < 1.0) {
            return Err(TpsRpmError::BadConfig("anneal_rate must be in (0, 1)"));
        }
        if self.iters_per_t == 0 || self.sinkhorn_iters == 0 {
            return Err(TpsRpmError::BadConfig("iters_per_t and sinkhorn_iters must be >= 1"));
        }
        if !(self.bending >= 0.0 && self.affine >= 0.0 && pos(self.min_regularisation) && pos(self.outlier_distance)) {
            return Err(TpsRpmError::BadConfig(
                "regularisation >= 0, min_regularisation and outlier_distance > 0",
            ));
        }
        Ok(())
    }

    /// The temperatures of the schedule, from `t_init` down to (and including the last above) `t_final`.
    pub fn temperatures(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut t = self.t_init;
        while t >= self.t_final * (1.0 - 1e-12) {
            out.push(t);
            t *= self.anneal_rate;
        }
        out
    }
}

/// The common centroid and scale that map pixels to normalised units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    pub centre: PixelPoint,
    pub scale: f64,
}

impl Normalisation {
    fn of(a: &[PixelPoint], b: &[PixelPoint]) -> Result<Self> {
        let n = (a.len() + b.len()) as f64;
        let (sx, sy) = a.iter().chain(b).fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
        let centre = PixelPoint::new(sx / n, sy / n);
        let ms = a
            .iter()
            .chain(b)
            .map(|p| (p.x - centre.x).powi(2) + (p.y - centre.y).powi(2))
            .sum::<f64>()
            / n;
        let scale = ms.sqrt();
        if !(scale.is_finite() && scale > 1e-12) {
            return Err(TpsRpmError::Degenerate);
        }
        Ok(Self { centre, scale })
    }

    fn forward(&self, p: PixelPoint) -> [f64; 2] {
        [(p.x - self.centre.x) / self.scale, (p.y - self.centre.y) / self.scale]
    }

    fn back(&self, p: [f64; 2]) -> PixelPoint {
        PixelPoint::new(p[0] * self.scale + self.centre.x, p[1] * self.scale + self.centre.y)
    }
}

/// The TPS kernel `U(r) = r² log r`, written with `r²` (`U = ½ r² log r²`), 0 at `r = 0`.
pub fn tps_kernel(r2: f64) -> f64 {
    if r2 > 1e-300 { 0.5 * r2 * r2.ln() } else { 0.0 }
}

/// A thin-plate-spline warp from pixels to pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Warp {
    norm: Normalisation,
    controls: Vec<[f64; 2]>,
    /// Non-affine coefficients, one row per control point (x, y).
    c: Vec<[f64; 2]>,
    /// Affine part: rows for 1, x, y; columns x, y.
    d: [[f64; 2]; 3],
}

impl Warp {
    fn eval_norm(&self, p: [f64; 2]) -> [f64; 2] {
        let mut out = [
            self.d[0][0] + p[0] * self.d[1][0] + p[1] * self.d[2][0],
            self.d[0][1] + p[0] * self.d[1][1] + p[1] * self.d[2][1],
        ];
        for (x, c) in self.controls.iter().zip(&self.c) {
            let u = tps_kernel((p[0] - x[0]).powi(2) + (p[1] - x[1]).powi(2));
            out[0] += u * c[0];
            out[1] += u * c[1];
        }
        out
    }

    /// Applies the warp to a pixel.
    pub fn apply(&self, p: PixelPoint) -> PixelPoint {
        self.norm.back(self.eval_norm(self.norm.forward(p)))
    }

    /// The affine part in normalised units (rows 1, x, y; columns x, y).
    pub fn affine(&self) -> [[f64; 2]; 3] {
        self.d
    }

    /// The bending energy `trace(cᵀ K c)` in normalised units (0 for an affine warp).
    pub fn bending_energy(&self) -> f64 {
        let mut e = 0.0;
        for (xi, ci) in self.controls.iter().zip(&self.c) {
            for (xj, cj) in self.controls.iter().zip(&self.c) {
                let u = tps_kernel((xi[0] - xj[0]).powi(2) + (xi[1] - xj[1]).powi(2));
                e += u * (ci[0] * cj[0] + ci[1] * cj[1]);
            }
        }
        e
    }
}

/// The result of registering `a` onto `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// The warp from `a` toward `b`.
    pub forward: Warp,
    /// The inverse warp from `b` toward `a` (bidirectional variant only).
    pub inverse: Option<Warp>,
    /// Final soft correspondence, N rows × K columns (row-major), outlier row/column dropped.
    pub soft: Vec<f64>,
    /// For each `a_i`, the index of the `b_j` nearest to `f(a_i)`.
    pub matches: Vec<usize>,
    /// For each `b_j`, the index of the `a_i` nearest to `g(b_j)` (bidirectional variant only).
    pub inverse_matches: Option<Vec<usize>>,
    /// `f(a_i)` in pixels.
    pub warped: Vec<PixelPoint>,
    /// `|a_i − b_matches[i]|` in ORIGINAL pixels: the deformation of each point of `a`.
    pub deformation: Vec<f64>,
}

impl Registration {
    /// Mean of [`Registration::deformation`]: the one-way rope distance from `a` to `b`, pixels.
    pub fn mean_deformation(&self) -> f64 {
        self.deformation.iter().sum::<f64>() / self.deformation.len() as f64
    }
}

fn check(which: &'static str, pts: &[PixelPoint]) -> Result<()> {
    if pts.is_empty() {
        return Err(TpsRpmError::Empty { which });
    }
    match pts.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(TpsRpmError::NotFinite {
            which,
            index,
            x: pts[index].x,
            y: pts[index].y,
        }),
        None => Ok(()),
    }
}

/// The precomputed, per-point-set part of a TPS fit: QR of `P = [1 x]` and the eigen-decomposition
/// of `Q₂ᵀ K Q₂`.
struct TpsSolver {
    controls: Vec<[f64; 2]>,
    k: DMatrix<f64>,
    q1: DMatrix<f64>,
    q2: DMatrix<f64>,
    r: Matrix3<f64>,
    eig_vecs: DMatrix<f64>,
    eig_vals: Vec<f64>,
}

impl TpsSolver {
    fn new(controls: Vec<[f64; 2]>) -> Self {
        let n = controls.len();
        let k = DMatrix::from_fn(n, n, |i, j| {
            tps_kernel((controls[i][0] - controls[j][0]).powi(2) + (controls[i][1] - controls[j][1]).powi(2))
        });
        let p = DMatrix::from_fn(n, 3, |i, j| if j == 0 { 1.0 } else { controls[i][j - 1] });
        let qr = p.qr();
        let mut qt = DMatrix::<f64>::identity(n, n);
        qr.q_tr_mul(&mut qt);
        let q = qt.transpose();
        let cols = n.min(3);
        let q1 = q.columns(0, cols).into_owned();
        let q2 = q.columns(cols, n - cols).into_owned();
        let r_thin = qr.r();
        let r = Matrix3::from_fn(|i, j| {
            if i < r_thin.nrows() && j < r_thin.ncols() {
                r_thin[(i, j)]
            } else {
                0.0
            }
        });
        let inner = q2.transpose() * &k * &q2;
        let inner = (&inner + inner.transpose()) * 0.5;
        let (eig_vals, eig_vecs) = if inner.nrows() == 0 {
            (Vec::new(), DMatrix::zeros(0, 0))
        } else {
            let eig = SymmetricEigen::new(inner);
            (eig.eigenvalues.iter().copied().collect(), eig.eigenvectors)
        };
        Self {
            controls,
            k,
            q1,
            q2,
            r,
            eig_vals,
            eig_vecs,
        }
    }

    /// Fits the TPS to targets `y` (N×2) with bending weight `l1` and affine weight `l2`.
    fn fit(&self, y: &[[f64; 2]], l1: f64, l2: f64, norm: Normalisation) -> Warp {
        let n = self.controls.len();
        let yh = DMatrix::from_fn(n, 3, |i, j| if j == 0 { 1.0 } else { y[i][j - 1] });
        let c = if self.q2.ncols() > 0 {
            let proj = self.eig_vecs.tr_mul(&self.q2.tr_mul(&yh));
            let scaled = DMatrix::from_fn(proj.nrows(), 3, |i, j| {
                let den = self.eig_vals[i] + l1;
                if den > 1e-14 { proj[(i, j)] / den } else { 0.0 }
            });
            &self.q2 * (&self.eig_vecs * scaled)
        } else {
            DMatrix::zeros(n, 3)
        };
        let resid = &yh - &self.k * &c;
        let q1r = self.q1.transpose() * resid;
        let rhs_full = DMatrix::from_fn(3, 3, |i, j| if i < q1r.nrows() { q1r[(i, j)] } else { 0.0 });
        let rhs = Matrix3::from_fn(|i, j| rhs_full[(i, j)]);
        let rtr = self.r.transpose() * self.r;
        let lhs = rtr + Matrix3::identity() * l2;
        let a = lhs
            .cholesky()
            .map(|ch| ch.solve(&(self.r.transpose() * rhs - rtr)))
            .unwrap_or_else(Matrix3::zeros);
        let d = a + Matrix3::identity();
        Warp {
            norm,
            controls: self.controls.clone(),
            c: (0..n).map(|i| [c[(i, 1)], c[(i, 2)]]).collect(),
            d: [[d[(0, 1)], d[(0, 2)]], [d[(1, 1)], d[(1, 2)]], [d[(2, 1)], d[(2, 2)]]],
        }
    }

    /// The warp at its own control points, `P d + K c`, through the precomputed kernel matrix.
    fn warp_controls(&self, w: &Warp) -> Vec<[f64; 2]> {
        let n = self.controls.len();
        (0..n)
            .map(|i| {
                let p = self.controls[i];
                let mut out = [
                    w.d[0][0] + p[0] * w.d[1][0] + p[1] * w.d[2][0],
                    w.d[0][1] + p[0] * w.d[1][1] + p[1] * w.d[2][1],
                ];
                for (j, c) in w.c.iter().enumerate() {
                    // K is symmetric and column-major: walk column i.
                    let u = self.k[(j, i)];
                    out[0] += u * c[0];
                    out[1] += u * c[1];
                }
                out
            })
            .collect()
    }

    fn identity(&self, norm: Normalisation) -> Warp {
        Warp {
            norm,
            controls: self.controls.clone(),
            c: vec![[0.0; 2]; self.controls.len()],
            d: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        }
    }
}

fn sq(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
}

/// The soft-assign matrix, (N+1)×(K+1) row-major, after Sinkhorn normalisation.
fn soft_assign(cost: &[f64], n: usize, k: usize, t: f64, cfg: &TpsRpmConfig) -> Vec<f64> {
    let w = k + 1;
    let outlier = (-cfg.outlier_distance.powi(2) / (2.0 * t)).exp();
    let mut m = vec![0.0; (n + 1) * w];
    for i in 0..n {
        for j in 0..k {
            m[i * w + j] = (-cost[i * k + j] / (2.0 * t)).exp();
        }
        m[i * w + k] = outlier;
    }
    for j in 0..k {
        m[n * w + j] = outlier;
    }
    sinkhorn(&mut m, n, k, cfg.sinkhorn_iters);
    m
}

fn sinkhorn(m: &mut [f64], n: usize, k: usize, iters: usize) {
    let w = k + 1;
    let mut col = vec![0.0; k];
    let inv = |s: f64| if s > 0.0 { 1.0 / s } else { 1.0 };
    for _ in 0..iters {
        for row in m.chunks_exact_mut(w).take(n) {
            let r = inv(row.iter().sum());
            row.iter_mut().for_each(|v| *v *= r);
        }
        col.iter_mut().for_each(|c| *c = 0.0);
        for row in m.chunks_exact(w) {
            for (c, v) in col.iter_mut().zip(row) {
                *c += v;
            }
        }
        col.iter_mut().for_each(|c| *c = inv(*c));
        for row in m.chunks_exact_mut(w) {
            for (v, c) in row.iter_mut().zip(&col) {
                *v *= c;
            }
        }
    }
}

/// Targets for each source point: the soft-assigned mean of the other set, with the outlier mass
/// voting for the point's current warped position.
fn targets(m: &[f64], n: usize, k: usize, other: &[[f64; 2]], warped: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let w = k + 1;
    (0..n)
        .map(|i| {
            let row = &m[i * w..(i + 1) * w];
            let mut acc = [row[k] * warped[i][0], row[k] * warped[i][1]];
            let mut mass = row[k];
            for (mj, y) in row[..k].iter().zip(other) {
                acc[0] += mj * y[0];
                acc[1] += mj * y[1];
                mass += mj;
            }
            if mass > 1e-300 {
                [acc[0] / mass, acc[1] / mass]
            } else {
                warped[i]
            }
        })
        .collect()
}

fn nearest(p: [f64; 2], set: &[[f64; 2]]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (j, q) in set.iter().enumerate() {
        let d = sq(p, *q);
        if d < best.1 {
            best = (j, d);
        }
    }
    best.0
}

/// Registers `a` onto `b` with TPS-RPM. See the module docs for the algorithm.
pub fn register(a: &[PixelPoint], b: &[PixelPoint], cfg: &TpsRpmConfig) -> Result<Registration> {
    check("a", a)?;
    check("b", b)?;
    cfg.validate()?;
    let norm = Normalisation::of(a, b)?;
    let xa: Vec<[f64; 2]> = a.iter().map(|&p| norm.forward(p)).collect();
    let xb: Vec<[f64; 2]> = b.iter().map(|&p| norm.forward(p)).collect();
    let (n, k) = (xa.len(), xb.len());
    let fwd_solver = TpsSolver::new(xa.clone());
    let inv_solver = cfg.bidirectional.then(|| TpsSolver::new(xb.clone()));
    let mut fwd = fwd_solver.identity(norm);
    let mut inv = inv_solver.as_ref().map(|s| s.identity(norm));
    let mut m = Vec::new();
    for t in cfg.temperatures() {
        let l1 = (cfg.bending * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        let l2 = (cfg.affine * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        for _ in 0..cfg.iters_per_t {
            let fa = fwd_solver.warp_controls(&fwd);
            let gb = inv_solver.as_ref().zip(inv.as_ref()).map(|(s, g)| s.warp_controls(g));
            let cost = pair_costs(&xa, &xb, &fa, gb.as_deref());
            m = soft_assign(&cost, n, k, t, cfg);
            fwd = fwd_solver.fit(&targets(&m, n, k, &xb, &fa), l1, l2, norm);
            if let (Some(solver), Some(gb)) = (&inv_solver, &gb) {
                let mt = transpose_soft(&m, n, k);
                let lk1 = l1 / n as f64 * k as f64;
                let lk2 = l2 / n as f64 * k as f64;
                inv = Some(solver.fit(&targets(&mt, k, n, &xa, gb), lk1, lk2, norm));
            }
        }
    }
    Ok(finish(a, b, &xa, &xb, fwd, inv, &m))
}

/// `|b_j − f(a_i)|²`, or its mean with `|a_i − g(b_j)|²` when the inverse warp is fitted.
fn pair_costs(xa: &[[f64; 2]], xb: &[[f64; 2]], fa: &[[f64; 2]], gb: Option<&[[f64; 2]]>) -> Vec<f64> {
    let mut cost = Vec::with_capacity(xa.len() * xb.len());
    for (i, &f) in fa.iter().enumerate() {
        for (j, &y) in xb.iter().enumerate() {
            cost.push(match gb {
                Some(g) => 0.5 * (sq(f, y) + sq(xa[i], g[j])),
                None => sq(f, y),
            });
        }
    }
    cost
}

/// The (K+1)×(N+1) transpose of an (N+1)×(K+1) soft-assign matrix.
fn transpose_soft(m: &[f64], n: usize, k: usize) -> Vec<f64> {
    let (w, wt) = (k + 1, n + 1);
    let mut out = vec![0.0; (k + 1) * wt];
    for i in 0..=n {
        for j in 0..=k {
            out[j * wt + i] = m[i * w + j];
        }
    }
    out
}

fn finish(
    a: &[PixelPoint],
    b: &[PixelPoint],
    xa: &[[f64; 2]],
    xb: &[[f64; 2]],
    fwd: Warp,
    inv: Option<Warp>,
    m: &[f64],
) -> Registration {
    let (n, k) = (xa.len(), xb.len());
    let fa: Vec<[f64; 2]> = xa.iter().map(|&p| fwd.eval_norm(p)).collect();
    let matches: Vec<usize> = fa.iter().map(|&p| nearest(p, xb)).collect();
    let inverse_matches = inv
        .as_ref()
        .map(|g| xb.iter().map(|&p| nearest(g.eval_norm(p), xa)).collect());
    let soft = (0..n)
        .flat_map(|i| m[i * (k + 1)..i * (k + 1) + k].iter().copied())
        .collect();
    Registration {
        warped: fa.iter().map(|&p| fwd.norm.back(p)).collect(),
        deformation: matches.iter().enumerate().map(|(i, &j)| a[i].distance(b[j])).collect(),
        forward: fwd,
        inverse: inv,
        soft,
        matches,
        inverse_matches,
    }
}

/// The paper's rope distance in pixels (DESIGN.md "Registration"): the mean distance between each
/// point and the point it is matched to in the other rope, in original image coordinates, matched
/// both ways and averaged. With `cfg.bidirectional` one joint registration gives both matchings;
/// otherwise `a` is registered onto `b` and `b` onto `a`.
pub fn rope_distance(a: &[PixelPoint], b: &[PixelPoint], cfg: &TpsRpmConfig) -> Result<f64> {
    let ab = register(a, b, cfg)?;
    let back = match &ab.inverse_matches {
        Some(inv) => inv.iter().enumerate().map(|(j, &i)| b[j].distance(a[i])).sum::<f64>() / b.len() as f64,
        None => register(b, a, cfg)?.mean_deformation(),
    };
    Ok(0.5 * (ab.mean_deformation() + back))
}

/// Converts a flat `[x0, y0, x1, y1, ...]` point list (the frames table's `points_px`) to points.
pub fn points_from_flat(flat: &[f32]) -> Vec<PixelPoint> {
    flat.chunks_exact(2)
        .map(|p| PixelPoint::new(f64::from(p[0]), f64::from(p[1])))
        .collect()
}
