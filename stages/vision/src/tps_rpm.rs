//! TPS-RPM point-set registration (Chui & Rangarajan 2000) and the paper's rope distance.
//!
//! Given two 2-D point sets `a` (N points) and `b` (K points), TPS-RPM finds a thin-plate-spline
//! warp `f` and a soft correspondence `M` (an (N+1)×(K+1) matrix with an outlier row and column)
//! that minimise the matching energy, by deterministic annealing:
//!
//! 1. Both sets are normalised by a common centroid and scale (the RMS radius of their union), so
//!    every parameter below is in units of the rope's own size and does not depend on the image.
//!    Sets larger than [`TpsRpmConfig::max_points`] are registered through a farthest-point
//!    subsample of each (see [`crate::points::farthest_point_order`]); the final matching and the
//!    deformations are still computed for every point.
//! 2. At temperature `T` (from `t_init` down to `t_final`, multiplied by `anneal_rate` each step),
//!    `iters_per_t` times: `m_ij = exp(-|b_j − f(a_i)|² / 2T)`, the outlier column and row hold
//!    `exp(-δ² / 2T)` with `δ = outlier_distance`; alternating row and column normalisations
//!    (Sinkhorn; the outlier row and column are not normalised themselves) until the column scales
//!    change by less than `sinkhorn_tolerance` (at most `sinkhorn_iters`), starting from the
//!    previous soft-assign's scales (`sinkhorn_warm_start`), the column potentials moved by
//!    Anderson acceleration between iterations (`sinkhorn_anderson`, see `anderson`); then each
//!    `a_i` gets the target `y_i = (Σ_j m_ij b_j + m_i,out · f(a_i)) / (Σ_j m_ij + m_i,out)`: the mass a
//!    point sends to the outlier column votes for "stay where you are". This step runs in f32,
//!    vectorised (see `soft_assign`).
//! 3. The TPS `f(x) = [1 x] d + Σ_i c_i U(|x − a_i|)`, `U(r) = r² log r`, is refit to the targets
//!    with bending weight `λ₁ = bending · N · T / t_init` and affine weight
//!    `λ₂ = affine · N · T / t_init` (both floored, see [`TpsRpmConfig`]), in f64, through the QR
//!    decomposition of `P = [1 a]` and the null space `Q₂` of `Pᵀ` (Chui's formulation): `Q₂ᵀ K Q₂`
//!    is built and tridiagonalised (in f32, see `tridiagonal`) once per registration, so a temperature's
//!    system is a tridiagonal solve between two Householder sequences (see `tps_fit`). No raw
//!    inverse of the bordered TPS system, and no allocation inside the annealing loop.
//!
//! Both point sets are worked on in order along the axis they spread most on, which lets the
//! soft-assign skip the columns of each row that are too far to weigh anything (see
//! `soft_assign`); the outputs are in the callers' order ([`Registration::soft_rows`] and
//! [`Registration::soft_cols`] say which point each row and column of the soft matrix is).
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
//! [`crate::points`]) and has no randomness: the same inputs give the same result on the same
//! machine (the vectorised paths are chosen by the CPU, and may round differently on another).

mod anderson;
mod kernels;
#[cfg(target_arch = "x86_64")]
mod kernels_avx2;
mod soft_assign;
mod tps_fit;
mod tridiagonal;

pub use tps_fit::tps_kernel;

/// `e^x` of every value in place, for values at most 0 (relative error below 2·10⁻⁷; values under
/// −87 and NaN give 0), vectorised where the CPU allows (chosen at run time). The soft-assign's
/// exponential, shared with the inverse model's ELUs.
pub fn exp_non_positive_in_place(values: &mut [f32]) {
    soft_assign::exp_non_positive_in_place(values);
}

use ropeline_schemas::PixelPoint;

use crate::points::farthest_point_order;
pub use soft_assign::SoftMatrix;
use soft_assign::{Shape, Sides, SinkhornPlan, SoftAssign};
use tps_fit::TpsFit;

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

/// The default schedule's first temperature (normalised units²): every point sees every other.
pub const T_INIT: f64 = 0.5;
/// The default schedule's last temperature: σ ≈ 2% of the rope's radius.
pub const T_FINAL: f64 = 0.0005;
/// Temperatures of the default schedule, geometric from [`T_INIT`] to [`T_FINAL`].
///
/// The default schedule ([`TEMPERATURES`], [`ITERS_PER_T`], [`SINKHORN_ITERS`],
/// [`SINKHORN_TOLERANCE`], [`SINKHORN_WARM_START`], [`SINKHORN_ANDERSON`]) is 15 temperatures × 2
/// fits, Sinkhorn warm-started, stopped at a tolerance of 1e-2 or after 100 iterations, with
/// Anderson acceleration over 3 steps.
///
/// The criterion it meets: on 54 rope pairs as the evaluation sees them, against a very long
/// schedule (400 × 5, Sinkhorn to 1e-5), the mean relative disagreement of the rope distance per
/// pair and the bias of the mean distance are within 1 % and the 90th percentile is under 1.5 %
/// (the default: 0.415 % mean, −0.09 % bias, 1.26 % p90, 5.02 % worst, 222 Sinkhorn iterations per
/// registration). Sinkhorn converging is what buys agreement: every fixed-count schedule, numpy's
/// usual 20 × 1 × 10 included, is 3–10 % off on average. Of the schedules that pass, 15 × 2 keeps a
/// margin that the cheaper 20 × 1 and 12 × 2 lack (twice as far from the reference, single pairs
/// 15 % off).
///
/// The study is the `schedule_study` test in `tests/tps_rpm.rs`; its table and findings are in
/// `docs/tps-rpm.md`.
pub const TEMPERATURES: usize = 15;
/// Soft-assign / TPS-fit alternations per temperature of the default schedule.
pub const ITERS_PER_T: usize = 2;
/// Most Sinkhorn iterations per soft-assign of the default schedule (a cap: the tolerance stops
/// them after about 9 on average; on the study's pairs only 6 of 3,240 soft-assigns reach it, at
/// the last temperature, where they would otherwise run to 1,000 without meeting the tolerance).
pub const SINKHORN_ITERS: usize = 100;
/// Sinkhorn's early-stopping tolerance of the default schedule.
pub const SINKHORN_TOLERANCE: f64 = 1e-2;
/// Whether the default schedule warm-starts Sinkhorn.
pub const SINKHORN_WARM_START: bool = true;
/// Anderson acceleration's memory in the default schedule's Sinkhorn (0: plain Sinkhorn).
pub const SINKHORN_ANDERSON: usize = 3;
/// Points of each set the registration works on by default: all of them. Subsampling larger sets
/// (see [`TpsRpmConfig::max_points`]) was measured not to keep the rope distance: on the
/// evaluation's pairs sampled at 100 and 200 points, registering a 64-point farthest-point
/// subsample of each moved the distance by 34-37% on average (the `subsampling_study` test), far
/// outside the 1% the schedule study allows, so it is off unless asked for.
pub const MAX_POINTS: usize = usize::MAX;

/// The largest Anderson memory a configuration may ask for: each remembered step costs two
/// vectors per column and a row of the least-squares system.
const MAX_ANDERSON_MEMORY: usize = 16;

/// TPS-RPM parameters, all in normalised units (the union of both point sets centred on its
/// centroid and scaled to RMS radius 1), so they do not depend on the image size.
#[derive(Debug, Clone, PartialEq)]
pub struct TpsRpmConfig {
    /// Initial temperature (a variance, normalised units²). Default [`T_INIT`].
    pub t_init: f64,
    /// Final temperature. Default [`T_FINAL`].
    pub t_final: f64,
    /// Geometric annealing factor per step, in (0, 1). Default: [`TEMPERATURES`] steps from
    /// `t_init` to `t_final` (see [`TpsRpmConfig::anneal_rate_for`]).
    pub anneal_rate: f64,
    /// Soft-assign / TPS-fit alternations per temperature. Default [`ITERS_PER_T`].
    pub iters_per_t: usize,
    /// Most Sinkhorn row/column normalisations per soft-assign. Default [`SINKHORN_ITERS`].
    pub sinkhorn_iters: usize,
    /// A soft-assign's Sinkhorn stops early once no column scale changes by more than this
    /// fraction in an iteration; 0 always runs `sinkhorn_iters`. Default [`SINKHORN_TOLERANCE`].
    pub sinkhorn_tolerance: f64,
    /// Each soft-assign's Sinkhorn starts from the previous one's column scales, carried to the
    /// new temperature as dual potentials (`v^(T_old / T_new)`), instead of from 1. Default
    /// [`SINKHORN_WARM_START`].
    pub sinkhorn_warm_start: bool,
    /// Sinkhorn's column potentials are moved by Anderson acceleration over this many previous
    /// iterations (0: plain Sinkhorn); the tolerance is still tested on each plain step. Default
    /// [`SINKHORN_ANDERSON`].
    pub sinkhorn_anderson: usize,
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
    /// Largest number of points of each set the annealing works on (a farthest-point subsample
    /// of a larger set; the final matching still covers every point). Default [`MAX_POINTS`].
    pub max_points: usize,
}

impl Default for TpsRpmConfig {
    fn default() -> Self {
        Self {
            t_init: T_INIT,
            t_final: T_FINAL,
            anneal_rate: Self::anneal_rate_for(T_INIT, T_FINAL, TEMPERATURES),
            iters_per_t: ITERS_PER_T,
            sinkhorn_iters: SINKHORN_ITERS,
            sinkhorn_tolerance: SINKHORN_TOLERANCE,
            sinkhorn_warm_start: SINKHORN_WARM_START,
            sinkhorn_anderson: SINKHORN_ANDERSON,
            bending: 1.0,
            affine: 0.01,
            min_regularisation: 1e-6,
            outlier_distance: 0.3,
            bidirectional: false,
            max_points: MAX_POINTS,
        }
    }
}

impl TpsRpmConfig {
    /// The annealing factor that takes `steps` temperatures from `t_init` down to `t_final`
    /// (both included, up to rounding: [`TpsRpmConfig::temperatures`] allows for it).
    pub fn anneal_rate_for(t_init: f64, t_final: f64, steps: usize) -> f64 {
        if steps < 2 {
            return 0.5;
        }
        (t_final / t_init).powf(1.0 / (steps - 1) as f64)
    }

    /// This configuration with `temperatures` steps from `t_init` to `t_final`, `iters_per_t`
    /// fits per temperature and `sinkhorn_iters` Sinkhorn iterations.
    pub fn with_schedule(&self, temperatures: usize, iters_per_t: usize, sinkhorn_iters: usize) -> Self {
        Self {
            anneal_rate: Self::anneal_rate_for(self.t_init, self.t_final, temperatures),
            iters_per_t,
            sinkhorn_iters,
            ..self.clone()
        }
    }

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
        if !(self.sinkhorn_tolerance >= 0.0 && self.sinkhorn_tolerance.is_finite()) {
            return Err(TpsRpmError::BadConfig("sinkhorn_tolerance must be finite and >= 0"));
        }
        if self.sinkhorn_anderson > MAX_ANDERSON_MEMORY {
            return Err(TpsRpmError::BadConfig("sinkhorn_anderson must be at most 16"));
        }
        if self.max_points == 0 {
            return Err(TpsRpmError::BadConfig("max_points must be >= 1"));
        }
        Ok(())
    }

    /// The temperatures of the schedule, from `t_init` down to (and including the last above) `t_final`.
    pub fn temperatures(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut t = self.t_init;
        while t >= self.t_final * (1.0 - 1e-9) {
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
    fn of(fit: &TpsFit, norm: Normalisation) -> Self {
        Self {
            norm,
            controls: fit.controls().to_vec(),
            c: fit.coefficients(),
            d: fit.affine(),
        }
    }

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
    /// Final soft correspondence between the points the annealing worked on (rows: the points of
    /// `a` listed in `soft_rows`, columns: those of `b` in `soft_cols`; every point when the sets
    /// are at most [`TpsRpmConfig::max_points`]), outlier row/column dropped.
    pub soft: SoftMatrix,
    /// Indices into `a` of the rows of `soft`.
    pub soft_rows: Vec<usize>,
    /// Indices into `b` of the columns of `soft`.
    pub soft_cols: Vec<usize>,
    /// For each `a_i`, the index of the `b_j` nearest to `f(a_i)`.
    pub matches: Vec<usize>,
    /// For each `b_j`, the index of the `a_i` nearest to `g(b_j)` (bidirectional variant only).
    pub inverse_matches: Option<Vec<usize>>,
    /// `f(a_i)` in pixels.
    pub warped: Vec<PixelPoint>,
    /// `|a_i − b_matches[i]|` in ORIGINAL pixels: the deformation of each point of `a`.
    pub deformation: Vec<f64>,
    /// Sinkhorn iterations run over the whole schedule (fewer than the most the schedule allows
    /// when [`TpsRpmConfig::sinkhorn_tolerance`] stopped some early).
    pub sinkhorn_iterations: usize,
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

fn sq(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
}

/// A point set in order along x, for nearest-point queries that look only at the points whose x
/// is within the best distance found so far, and still answer exactly what a scan in index order
/// does (the first of equally near points): the scan over every pair was a few per cent of a
/// registration at 400 points.
struct NearestIndex<'a> {
    points: &'a [[f64; 2]],
    /// Indices into `points`, by x (then index).
    by_x: Vec<usize>,
}

impl<'a> NearestIndex<'a> {
    fn new(points: &'a [[f64; 2]]) -> Self {
        let mut by_x: Vec<usize> = (0..points.len()).collect();
        by_x.sort_by(|&i, &j| points[i][0].total_cmp(&points[j][0]).then(i.cmp(&j)));
        Self { points, by_x }
    }

    /// The index of the point nearest to `p` (the lowest index among equally near ones).
    fn nearest(&self, p: [f64; 2]) -> usize {
        let mut best = (usize::MAX, f64::INFINITY);
        let mut consider = |j: usize| {
            let d = sq(p, self.points[j]);
            if d < best.1 || (d == best.1 && j < best.0) {
                best = (j, d);
            }
            best.1
        };
        // A point further along x than the best distance is further in all (the rounded sum of
        // squares is at least its x term); one exactly as far may tie, so the walk goes on.
        let beyond = |j: usize, best: f64| (self.points[j][0] - p[0]).powi(2) > best;
        let start = self.by_x.partition_point(|&j| self.points[j][0] < p[0]);
        let mut reach = f64::INFINITY;
        for &j in &self.by_x[start..] {
            if beyond(j, reach) {
                break;
            }
            reach = consider(j);
        }
        for &j in self.by_x[..start].iter().rev() {
            if beyond(j, reach) {
                break;
            }
            reach = consider(j);
        }
        best.0
    }
}

/// One side of a registration: every point (normalised) and the subsample the annealing uses.
struct Side {
    all: Vec<[f64; 2]>,
    /// Indices into `all` of the annealing's points; `0..all.len()` when nothing was dropped.
    used: Vec<usize>,
}

impl Side {
    fn new(points: &[PixelPoint], norm: Normalisation, max_points: usize) -> Self {
        let all: Vec<[f64; 2]> = points.iter().map(|&p| norm.forward(p)).collect();
        let used = if all.len() <= max_points {
            (0..all.len()).collect()
        } else {
            farthest_point_order(&all, max_points)
        };
        Self { all, used }
    }

    /// The extent of the annealing's points along `axis` (0: x, 1: y).
    fn spread(&self, axis: usize) -> f64 {
        let (lo, hi) = self
            .used
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &i| {
                (lo.min(self.all[i][axis]), hi.max(self.all[i][axis]))
            });
        hi - lo
    }

    /// Puts the annealing's points in order along `axis`.
    fn sort_along(&mut self, axis: usize) {
        let all = &self.all;
        self.used
            .sort_by(|&i, &j| all[i][axis].total_cmp(&all[j][axis]).then(i.cmp(&j)));
    }

    fn used_points(&self) -> Vec<[f64; 2]> {
        self.used.iter().map(|&i| self.all[i]).collect()
    }

    fn is_whole(&self) -> bool {
        self.used.len() == self.all.len()
    }
}

/// The annealing's state: one TPS fit per warped side, the soft-assign buffers, the targets.
struct Annealing {
    forward: TpsFit,
    inverse: Option<TpsFit>,
    soft: SoftAssign,
    b: Vec<[f64; 2]>,
    targets_a: Vec<[f64; 2]>,
    targets_b: Vec<[f64; 2]>,
}

impl Annealing {
    fn new(a: &Side, b: &Side, cfg: &TpsRpmConfig) -> Self {
        let (n, k) = (a.used.len(), b.used.len());
        let bidirectional = cfg.bidirectional;
        Self {
            forward: TpsFit::new(a.used_points()),
            inverse: bidirectional.then(|| TpsFit::new(b.used_points())),
            soft: SoftAssign::new(Shape {
                rows: n,
                cols: k,
                bidirectional,
                anderson: cfg.sinkhorn_anderson,
            }),
            b: b.used_points(),
            targets_a: vec![[0.0; 2]; n],
            targets_b: if bidirectional { vec![[0.0; 2]; k] } else { Vec::new() },
        }
    }

    /// Runs the whole schedule.
    fn run(&mut self, cfg: &TpsRpmConfig) {
        let (n, k) = (self.forward.len() as f64, self.b.len() as f64);
        let delta2 = cfg.outlier_distance * cfg.outlier_distance;
        let plan = SinkhornPlan {
            max_iters: cfg.sinkhorn_iters,
            tolerance: cfg.sinkhorn_tolerance as f32,
            warm_start: cfg.sinkhorn_warm_start,
        };
        for t in cfg.temperatures() {
            let l1 = (cfg.bending * t / cfg.t_init).max(cfg.min_regularisation) * n;
            let l2 = (cfg.affine * t / cfg.t_init).max(cfg.min_regularisation) * n;
            self.forward.set_bending(l1);
            if let Some(inv) = &mut self.inverse {
                inv.set_bending(l1 / n * k);
            }
            for _ in 0..cfg.iters_per_t {
                self.step(t, delta2, &plan);
                self.forward.set_targets(&self.targets_a);
                self.forward.fit(l2);
                if let Some(inv) = &mut self.inverse {
                    inv.set_targets(&self.targets_b);
                    inv.fit(l2 / n * k);
                }
            }
        }
    }

    /// One soft-assign at temperature `t` and the targets it gives each side.
    fn step(&mut self, t: f64, delta2: f64, plan: &SinkhornPlan) {
        let sides = Sides {
            warped_a: self.forward.warped(),
            b: &self.b,
            inverse: self.inverse.as_ref().map(|g| (self.forward.controls(), g.warped())),
        };
        self.soft.assign(&sides, t, delta2, plan);
        self.soft.row_targets(self.forward.warped(), &mut self.targets_a);
        if let Some(g) = &self.inverse {
            self.soft
                .col_targets(self.forward.controls(), g.warped(), &mut self.targets_b);
        }
    }
}

/// Registers `a` onto `b` with TPS-RPM. See the module docs for the algorithm.
pub fn register(a: &[PixelPoint], b: &[PixelPoint], cfg: &TpsRpmConfig) -> Result<Registration> {
    check("a", a)?;
    check("b", b)?;
    cfg.validate()?;
    let norm = Normalisation::of(a, b)?;
    let mut side_a = Side::new(a, norm, cfg.max_points);
    let mut side_b = Side::new(b, norm, cfg.max_points);
    // Both sides in order along the axis the ropes spread most on: the soft-assign then skips,
    // row by row, the columns too far along it to weigh anything, and takes neighbouring rows
    // together (see `soft_assign`).
    let widest = |axis: usize| side_a.spread(axis).max(side_b.spread(axis));
    let axis = if widest(0) >= widest(1) { 0 } else { 1 };
    side_a.sort_along(axis);
    side_b.sort_along(axis);
    let mut annealing = Annealing::new(&side_a, &side_b, cfg);
    annealing.run(cfg);
    Ok(finish(a, b, &side_a, &side_b, annealing, norm))
}

/// The warp at every point of `side`: from the fit's own values at its control points (in the
/// side's annealing order) when the side was not subsampled, else by evaluating the warp.
fn warp_all(side: &Side, fit: &TpsFit, warp: &Warp) -> Vec<[f64; 2]> {
    if side.is_whole() {
        let mut out = vec![[0.0; 2]; side.all.len()];
        for (&i, &w) in side.used.iter().zip(fit.warped()) {
            out[i] = w;
        }
        out
    } else {
        side.all.iter().map(|&p| warp.eval_norm(p)).collect()
    }
}

fn finish(
    a: &[PixelPoint],
    b: &[PixelPoint],
    side_a: &Side,
    side_b: &Side,
    annealing: Annealing,
    norm: Normalisation,
) -> Registration {
    let forward = Warp::of(&annealing.forward, norm);
    let fa = warp_all(side_a, &annealing.forward, &forward);
    let index_b = NearestIndex::new(&side_b.all);
    let matches: Vec<usize> = fa.iter().map(|&p| index_b.nearest(p)).collect();
    let inverse = annealing.inverse.as_ref().map(|g| Warp::of(g, norm));
    let inverse_matches = annealing.inverse.as_ref().zip(inverse.as_ref()).map(|(fit, warp)| {
        let index_a = NearestIndex::new(&side_a.all);
        warp_all(side_b, fit, warp)
            .into_iter()
            .map(|p| index_a.nearest(p))
            .collect()
    });
    Registration {
        warped: fa.iter().map(|&p| norm.back(p)).collect(),
        deformation: matches.iter().enumerate().map(|(i, &j)| a[i].distance(b[j])).collect(),
        forward,
        inverse,
        sinkhorn_iterations: annealing.soft.iterations(),
        soft: annealing.soft.into_matrix(),
        soft_rows: side_a.used.clone(),
        soft_cols: side_b.used.clone(),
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

/// The instruction set the soft-assign step runs with on this CPU ("avx2+fma" or "portable"), chosen at run time; for benches and reports.
pub fn simd_path() -> &'static str {
    soft_assign::simd_path()
}

/// Converts a flat `[x0, y0, x1, y1, ...]` point list (the frames table's `points_px`) to points.
pub fn points_from_flat(flat: &[f32]) -> Vec<PixelPoint> {
    flat.chunks_exact(2)
        .map(|p| PixelPoint::new(f64::from(p[0]), f64::from(p[1])))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scan in index order the index must reproduce.
    fn scan(p: [f64; 2], set: &[[f64; 2]]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (j, q) in set.iter().enumerate() {
            let d = sq(p, *q);
            if d < best.1 {
                best = (j, d);
            }
        }
        best.0
    }

    #[test]
    fn the_nearest_index_answers_what_a_scan_does_ties_included() {
        // A rope-like set on a coarse grid, so many points are equally near and some coincide.
        let set: Vec<[f64; 2]> = (0..300)
            .map(|i| {
                let t = f64::from(i) * 0.05;
                [
                    (t.cos() * 4.0).round() * 0.5,
                    (t * 0.7).sin().mul_add(3.0, 0.0).round() * 0.5,
                ]
            })
            .collect();
        let index = NearestIndex::new(&set);
        let mut queries: Vec<[f64; 2]> = set.clone();
        queries.extend((0..400).map(|i| {
            let t = f64::from(i) * 0.031;
            [t.sin() * 2.5 + 0.25, (t * 1.3).cos() * 2.0]
        }));
        queries.extend([[0.25, 0.25], [100.0, -100.0], [-3.0, 0.0]]);
        for p in queries {
            assert_eq!(index.nearest(p), scan(p, &set), "query {p:?}");
        }
    }
}
