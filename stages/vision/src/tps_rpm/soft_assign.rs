//! The soft-assign step of TPS-RPM in f32: the Gibbs matrix of the pair costs, Sinkhorn's
//! alternating normalisations kept as row and column scaling vectors, and each side's targets.
//!
//! The match matrix is `m_ij = u_i g_ij v_j` for the N×K inner block, `u_i o_i` in the outlier
//! column and `o v_j` in the outlier row (the corner is 0, and neither the outlier row nor the
//! outlier column is normalised itself). A row normalisation sets `u_i = 1 / (Σ_j g_ij v_j + o_i)`
//! and a column normalisation `v_j = 1 / (Σ_i u_i g_ij + o)`, exactly what rescaling the rows and
//! columns of the matrix does, at two passes over `g` per Sinkhorn iteration fused into one and
//! without ever writing `m`.
//!
//! Each row of `g` is shifted by `s_i = min(min_j cost_ij, δ²)`: `g_ij = exp(-(cost_ij − s_i)/2T)`
//! and `o_i = exp(-(δ² − s_i)/2T)`, so the largest weight of every row is 1 and a row far from
//! everything keeps its mass in f32 at the lowest temperatures (the row scale `u_i` absorbs the
//! shift, so the matrix is unchanged). The outlier row's `o = exp(-δ²/2T)` is floored at the
//! smallest normal f32; it only matters for a column far from every point.
//!
//! At the lowest temperatures most of the Gibbs matrix is exactly 0: an entry whose exponent is
//! under −87 underflows (see `kernels::exp_non_positive`), and there that is every pair more than
//! a few tenths of the rope's radius apart. When the columns come sorted along one axis (the
//! registration sorts them), each row keeps the band of columns whose distance along that axis
//! could still give a non-zero weight, a contiguous range found by walking from the previous
//! row's band (neighbouring rows have neighbouring bands); the rest of the row is written as 0
//! once per soft-assign and skipped by every Sinkhorn iteration. The skipped zeros would have
//! added nothing, so the band saves time and changes no result (rounding differs
//! at most by where the vector lanes split the sums).
//!
//! Every row of `g` (and every per-column buffer) is padded to a whole number of 8-lane vectors
//! with columns at infinity, whose weights are exactly 0 and whose scales are kept at 0, so no row
//! loop ends in a scalar tail: at 100 points (rows of 100) the tails had been a quarter of the
//! exponentials' time, and the padding took about 9% off a registration.
//!
//! The loops over rows are [`Kernels`]: AVX2 and FMA intrinsics when the CPU has them (detected at
//! run time, never required at build time), plain loops otherwise.

use super::anderson::Anderson;
use super::kernels::{BandedRows, Kernels, Portable};

/// Points in normalised units.
pub(super) type Points<'a> = &'a [[f64; 2]];

/// The points on both sides of one soft-assign, in normalised units.
pub(super) struct Sides<'a> {
    /// The warped source points `f(a_i)`, one per row.
    pub warped_a: &'a [[f64; 2]],
    /// The target points `b_j`, one per column.
    pub b: &'a [[f64; 2]],
    /// Bidirectional only: the source points `a_i` and the inverse-warped targets `g(b_j)`.
    pub inverse: Option<(Points<'a>, Points<'a>)>,
}

/// How each soft-assign runs Sinkhorn.
#[derive(Debug, Clone, Copy)]
pub(super) struct SinkhornPlan {
    /// At most this many iterations.
    pub max_iters: usize,
    /// Stop once no column scale changes by more than this fraction in an iteration (0: never).
    pub tolerance: f32,
    /// Start from the previous soft-assign's column scales (carried to the new temperature as
    /// potentials, `v^(T_old/T_new)`) instead of from 1.
    pub warm_start: bool,
}

/// The shape of one registration's soft-assign problem.
#[derive(Debug, Clone, Copy)]
pub(super) struct Shape {
    pub rows: usize,
    pub cols: usize,
    pub bidirectional: bool,
    /// Anderson acceleration's memory (0: plain Sinkhorn).
    pub anderson: usize,
}

/// Buffers of the soft-assign of an N×K problem, allocated once per registration.
pub(super) struct SoftAssign {
    isa: Isa,
    rows: usize,
    cols: usize,
    /// `cols` rounded up to whole vectors: the row length of `gibbs` and of every per-column
    /// buffer. The padding columns sit at infinity, so their weights are 0 and their scales stay
    /// 0, and every row loop runs whole vectors with no scalar tail.
    stride: usize,
    /// `g_ij`, rows × stride, row-major.
    gibbs: Vec<f32>,
    /// Each row's columns that may be non-zero, `lo..hi` (within `stride`); 0 elsewhere in the row.
    bands: Vec<(usize, usize)>,
    /// The outlier column's weight `o_i` of each row (in that row's shifted scale).
    row_outlier: Vec<f32>,
    /// The outlier row's weight `o`.
    col_outlier: f32,
    u: Vec<f32>,
    v: Vec<f32>,
    /// The temperature `v` was computed at (None before the first soft-assign).
    v_temperature: Option<f64>,
    /// Sinkhorn iterations run so far.
    iterations: usize,
    anderson: Anderson,
    /// Column sums, then the targets' weighted coordinates.
    col_acc: [Vec<f32>; 3],
    /// Each row's `[Σ_j g_ij v_j, Σ_j g_ij v_j x_j, Σ_j g_ij v_j y_j]`, for its target.
    row_sums: Vec<[f32; 3]>,
    /// `f(a_i)` (or `a_i`) per row and `b_j` (or `g(b_j)`) per column, x and y apart.
    row_x: Vec<f32>,
    row_y: Vec<f32>,
    col_x: Vec<f32>,
    col_y: Vec<f32>,
    /// Bidirectional only: `a_i` per row and `g(b_j)` per column.
    row2_x: Vec<f32>,
    row2_y: Vec<f32>,
    col2_x: Vec<f32>,
    col2_y: Vec<f32>,
}

impl SoftAssign {
    pub(super) fn new(shape: Shape) -> Self {
        let Shape { rows, cols, .. } = shape;
        let stride = cols.div_ceil(LANES) * LANES;
        let extra = |n: usize| if shape.bidirectional { vec![0.0; n] } else { Vec::new() };
        let far = || vec![f32::INFINITY; stride];
        let mut v = vec![1.0; stride];
        v[cols..].fill(0.0);
        Self {
            isa: Isa::detect(),
            rows,
            cols,
            stride,
            gibbs: vec![0.0; rows * stride],
            bands: vec![(0, stride); rows],
            row_outlier: vec![0.0; rows],
            col_outlier: 0.0,
            u: vec![1.0; rows],
            v,
            v_temperature: None,
            iterations: 0,
            anderson: Anderson::new(shape.anderson, cols),
            col_acc: [vec![0.0; stride], vec![0.0; stride], vec![0.0; stride]],
            row_sums: vec![[0.0; 3]; rows],
            row_x: vec![0.0; rows],
            row_y: vec![0.0; rows],
            col_x: far(),
            col_y: far(),
            row2_x: extra(rows),
            row2_y: extra(rows),
            col2_x: if shape.bidirectional { far() } else { Vec::new() },
            col2_y: if shape.bidirectional { far() } else { Vec::new() },
        }
    }

    /// Builds the Gibbs matrix of the pair costs at temperature `t` (outlier distance² `delta2`)
    /// and runs Sinkhorn iterations (rows, then columns) as `plan` says.
    pub(super) fn assign(&mut self, sides: &Sides<'_>, t: f64, delta2: f64, plan: &SinkhornPlan) {
        self.load(sides);
        self.col_outlier = ((-delta2 / (2.0 * t)).exp() as f32).max(f32::MIN_POSITIVE);
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(k) => self.assign_with(k, t, delta2, plan),
            Isa::Portable => self.assign_with(Portable, t, delta2, plan),
        }
    }

    /// Sinkhorn iterations run so far by this soft-assign's calls.
    pub(super) fn iterations(&self) -> usize {
        self.iterations
    }

    /// The column scales to start from: 1, or the last ones carried to temperature `t`.
    fn start_scales<K: Kernels>(&mut self, k: K, t: f64, warm_start: bool) {
        match self.v_temperature {
            Some(previous) if warm_start => {
                if previous != t {
                    let power = (previous / t) as f32;
                    // The targets' sums are free until the targets are taken.
                    let potentials = &mut self.col_acc[1][..self.cols];
                    let v = &mut self.v[..self.cols];
                    k.potentials(v, potentials);
                    potentials.iter_mut().for_each(|p| *p *= power);
                    k.scales(potentials, v);
                }
            }
            _ => self.v[..self.cols].fill(1.0),
        }
        self.v_temperature = Some(t);
    }

    fn load(&mut self, sides: &Sides<'_>) {
        split(sides.warped_a, &mut self.row_x, &mut self.row_y);
        split(sides.b, &mut self.col_x, &mut self.col_y);
        if let Some((a, gb)) = sides.inverse {
            split(a, &mut self.row2_x, &mut self.row2_y);
            split(gb, &mut self.col2_x, &mut self.col2_y);
        }
    }

    fn assign_with<K: Kernels>(&mut self, k: K, t: f64, delta2: f64, plan: &SinkhornPlan) {
        self.start_scales(k, t, plan.warm_start);
        let inv2t = 1.0 / (2.0 * t);
        let scale = inv2t as f32;
        // Where every column is within reach of every row, every band is the whole row.
        let axis = self.sorted_axis().filter(|&axis| !self.all_within_reach(axis, scale));
        // Neighbouring rows have neighbouring bands: each search starts where the last one ended.
        let mut hint = (0, 0);
        for i in 0..self.rows {
            let shift = self.fill_costs(k, i).min(delta2 as f32);
            let (lo, hi) = match axis {
                Some(axis) => {
                    hint = self.band(i, axis, shift, scale, hint);
                    whole_vectors(hint, self.stride)
                }
                None => (0, self.stride),
            };
            let row = &mut self.gibbs[i * self.stride..(i + 1) * self.stride];
            row[..lo].fill(0.0);
            k.gibbs(&mut row[lo..hi], shift, scale);
            row[hi..].fill(0.0);
            self.bands[i] = (lo, hi);
            self.row_outlier[i] = ((f64::from(shift) - delta2) * inv2t).exp() as f32;
        }
        // The column sums start at 0; each iteration's column step leaves them at 0 again.
        self.col_acc[0].fill(0.0);
        self.anderson.restart(k, &self.v[..self.cols]);
        for done in 1..=plan.max_iters {
            self.iterations += 1;
            // The last iteration is a plain one, so the scales end column-normalised.
            if self.sinkhorn_iteration(k) <= plan.tolerance || done == plan.max_iters {
                break;
            }
            self.anderson.step(k, &mut self.v[..self.cols]);
        }
    }

    /// The axis (0: x, 1: y) the columns are sorted along, if any; never for the bidirectional
    /// cost, whose second half the columns' own order does not bound.
    fn sorted_axis(&self) -> Option<usize> {
        if !self.row2_x.is_empty() {
            return None;
        }
        [&self.col_x[..self.cols], &self.col_y[..self.cols]]
            .iter()
            .position(|c| c.windows(2).all(|w| w[0] <= w[1]))
    }

    /// Whether no row and column are so far apart along `axis` that their weight could underflow
    /// (the smallest reach `band` allows is `√(90 / scale)`; this asks for `√(80 / scale)`), so
    /// the band of every row would be the whole row: at the higher temperatures, where the search
    /// per row would find just that.
    fn all_within_reach(&self, axis: usize, scale: f32) -> bool {
        let (rows, columns) = match axis {
            0 => (&self.row_x, &self.col_x[..self.cols]),
            _ => (&self.row_y, &self.col_y[..self.cols]),
        };
        let (Some(&first), Some(&last)) = (columns.first(), columns.last()) else {
            return true;
        };
        let (low, high) = rows.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &r| {
            (lo.min(r), hi.max(r))
        });
        let span = (last - low).max(high - first);
        span * span * scale <= 80.0
    }

    /// Row `i`'s columns outside which every weight is exactly 0: those closer than `reach` along
    /// `axis`, where `reach² = shift + 90 / scale` puts the exponent of every column beyond it
    /// under −90 (the exponential is 0 under −87; the margin covers f32 rounding of the costs).
    /// Found by walking from `hint`, the previous row's band.
    fn band(&self, i: usize, axis: usize, shift: f32, scale: f32, hint: (usize, usize)) -> (usize, usize) {
        let (centre, columns) = match axis {
            0 => (self.row_x[i], &self.col_x[..self.cols]),
            _ => (self.row_y[i], &self.col_y[..self.cols]),
        };
        let reach = (shift.max(0.0) + 90.0 / scale).sqrt();
        if !(centre.is_finite() && reach.is_finite()) {
            return (0, self.stride);
        }
        let lo = partition_from(columns, hint.0, |c| c < centre - reach);
        let hi = partition_from(columns, hint.1.max(lo), |c| c <= centre + reach);
        (lo, hi)
    }

    /// Writes row `i`'s pair costs into its row of `gibbs` (infinite in the padding); returns
    /// their minimum.
    fn fill_costs<K: Kernels>(&mut self, k: K, i: usize) -> f32 {
        let row = &mut self.gibbs[i * self.stride..(i + 1) * self.stride];
        let lowest = k.costs([self.row_x[i], self.row_y[i]], &self.col_x, &self.col_y, row);
        if self.row2_x.is_empty() {
            return lowest;
        }
        k.mean_costs([self.row2_x[i], self.row2_y[i]], &self.col2_x, &self.col2_y, row)
    }

    /// One row normalisation of every row, then one column normalisation of every column, in a
    /// single pass over `gibbs`; returns the largest relative change of a column scale.
    fn sinkhorn_iteration<K: Kernels>(&mut self, k: K) -> f32 {
        let [col_sum, _, _] = &mut self.col_acc;
        let rows = BandedRows {
            gibbs: &self.gibbs,
            cols: self.stride,
            bands: &self.bands,
            outliers: &self.row_outlier,
        };
        k.sinkhorn_rows(rows, &self.v, &mut self.u, col_sum);
        // The padding's sums stay 0 and its scales 0.
        k.column_scales(&mut col_sum[..self.cols], self.col_outlier, &mut self.v[..self.cols])
    }

    /// The target of each row: `(Σ_j m_ij b_j + m_i,out f(a_i)) / (Σ_j m_ij + m_i,out)`, the mass a
    /// point sends to the outlier column voting for "stay where you are".
    pub(super) fn row_targets(&mut self, warped_a: &[[f64; 2]], out: &mut [[f64; 2]]) {
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(k) => self.row_targets_with(k, warped_a, out),
            Isa::Portable => self.row_targets_with(Portable, warped_a, out),
        }
    }

    fn row_targets_with<K: Kernels>(&mut self, k: K, warped_a: &[[f64; 2]], out: &mut [[f64; 2]]) {
        let [vx, vy, _] = &mut self.col_acc;
        // The padding's weighted coordinates stay 0 (its scales are 0, its coordinates infinite).
        for (((wx, wy), &v), (&x, &y)) in vx
            .iter_mut()
            .zip(vy.iter_mut())
            .zip(&self.v[..self.cols])
            .zip(self.col_x.iter().zip(&self.col_y))
        {
            *wx = v * x;
            *wy = v * y;
        }
        let rows = BandedRows {
            gibbs: &self.gibbs,
            cols: self.stride,
            bands: &self.bands,
            outliers: &self.row_outlier,
        };
        k.row_sums3(rows, [&self.v, vx, vy], &mut self.row_sums);
        for (i, (sums, out)) in self.row_sums.iter().zip(out.iter_mut()).enumerate() {
            let o = f64::from(self.row_outlier[i]);
            let [mass, sx, sy] = [f64::from(sums[0]), f64::from(sums[1]), f64::from(sums[2])];
            let mass = mass + o;
            let sx = sx + o * warped_a[i][0];
            let sy = sy + o * warped_a[i][1];
            *out = if mass > 1e-30 {
                [sx / mass, sy / mass]
            } else {
                warped_a[i]
            };
        }
    }

    /// Bidirectional only: the target of each column, from the transposed matrix, the outlier
    /// row's mass voting for the column's current inverse-warped position `g(b_j)`.
    pub(super) fn col_targets(&mut self, a: &[[f64; 2]], warped_b: &[[f64; 2]], out: &mut [[f64; 2]]) {
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(k) => self.col_targets_with(k, a, warped_b, out),
            Isa::Portable => self.col_targets_with(Portable, a, warped_b, out),
        }
    }

    fn col_targets_with<K: Kernels>(&mut self, k: K, a: &[[f64; 2]], warped_b: &[[f64; 2]], out: &mut [[f64; 2]]) {
        let [mass, sx, sy] = &mut self.col_acc;
        mass.fill(0.0);
        sx.fill(0.0);
        sy.fill(0.0);
        for (i, row) in self.gibbs.chunks_exact(self.stride).enumerate() {
            let u = self.u[i];
            k.axpy(u, row, mass);
            k.axpy(u * a[i][0] as f32, row, sx);
            k.axpy(u * a[i][1] as f32, row, sy);
        }
        let o = f64::from(self.col_outlier);
        for (j, target) in out.iter_mut().enumerate() {
            let total = f64::from(mass[j]) + o;
            let x = f64::from(sx[j]) + o * warped_b[j][0];
            let y = f64::from(sy[j]) + o * warped_b[j][1];
            *target = if total > 1e-30 {
                [x / total, y / total]
            } else {
                warped_b[j]
            };
        }
    }

    /// The inner block of the match matrix as it stands, its buffers moved, not copied.
    pub(super) fn into_matrix(self) -> SoftMatrix {
        SoftMatrix {
            rows: self.rows,
            cols: self.cols,
            stride: self.stride,
            gibbs: self.gibbs,
            u: self.u,
            v: self.v,
        }
    }
}

/// A registration's final soft correspondence (the inner block of the match matrix, outlier row
/// and column dropped), kept as Sinkhorn left it, `m_ij = u_i g_ij v_j`: the rope distance never
/// reads it, and writing out the dense matrix (1.3 MB of f64 at 400 points) was a few per cent of
/// a registration.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftMatrix {
    rows: usize,
    cols: usize,
    stride: usize,
    gibbs: Vec<f32>,
    u: Vec<f32>,
    v: Vec<f32>,
}

impl SoftMatrix {
    /// Rows: one per point of `a` the annealing worked on.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns: one per point of `b` the annealing worked on.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `m_ij`, or `None` outside the matrix.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        if i >= self.rows || j >= self.cols {
            return None;
        }
        Some(f64::from(self.u[i] * self.gibbs[i * self.stride + j] * self.v[j]))
    }

    /// The whole matrix, rows × cols, row-major.
    pub fn to_dense(&self) -> Vec<f64> {
        self.gibbs
            .chunks_exact(self.stride)
            .zip(&self.u)
            .flat_map(|(row, &u)| {
                row[..self.cols]
                    .iter()
                    .zip(&self.v)
                    .map(move |(&g, &v)| f64::from(u * g * v))
            })
            .collect()
    }
}

/// The instruction set of the soft-assign's row loops, chosen once per registration.
#[derive(Debug, Clone, Copy)]
enum Isa {
    #[cfg(target_arch = "x86_64")]
    Avx2Fma(super::kernels_avx2::Avx2Fma),
    Portable,
}

impl Isa {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(k) = super::kernels_avx2::Avx2Fma::detect() {
            return Self::Avx2Fma(k);
        }
        Self::Portable
    }
}

/// `out_j = ln x_j` for positive normal `x_j` (within 2 ulp, clamped to ±80; 0 and subnormals give
/// −80), on the CPU's fastest path: the TPS kernel's logarithms.
pub(super) fn ln_clamped(x: &[f32], out: &mut [f32]) {
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma(k) => k.potentials(x, out),
        Isa::Portable => Portable.potentials(x, out),
    }
}

/// `e^x` of every value in place, for values at most 0 (the soft-assign's exponential, below 2·10⁻⁷
/// relative error; values under −87 and NaN give 0), on the CPU's fastest path.
pub(super) fn exp_non_positive_in_place(values: &mut [f32]) {
    // The Gibbs kernel computes e^((shift − v)·scale): shift 0 and scale −1 give e^v exactly.
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma(k) => k.gibbs(values, 0.0, -1.0),
        Isa::Portable => Portable.gibbs(values, 0.0, -1.0),
    }
}

/// The instruction set the soft-assign runs with on this CPU: "avx2+fma" or "portable".
pub(super) fn simd_path() -> &'static str {
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma(_) => "avx2+fma",
        Isa::Portable => "portable",
    }
}

/// `sorted.partition_point(below)` for a predicate true on a prefix of `sorted`, found by walking
/// from `start`: a step or two when the answer is near it, never more than the slice's length.
fn partition_from(sorted: &[f32], start: usize, below: impl Fn(f32) -> bool) -> usize {
    let mut at = start.min(sorted.len());
    while at > 0 && !below(sorted[at - 1]) {
        at -= 1;
    }
    while at < sorted.len() && below(sorted[at]) {
        at += 1;
    }
    at
}

/// The widest vectors' lanes of f32 (AVX2): the unit rows are padded and bands rounded to.
const LANES: usize = 8;

/// The band `lo..hi` rounded out to whole vectors, within `stride`.
fn whole_vectors((lo, hi): (usize, usize), stride: usize) -> (usize, usize) {
    (lo / LANES * LANES, (hi.div_ceil(LANES) * LANES).min(stride))
}

fn split(points: &[[f64; 2]], x: &mut [f32], y: &mut [f32]) {
    for ((p, x), y) in points.iter().zip(x.iter_mut()).zip(y.iter_mut()) {
        *x = p[0] as f32;
        *y = p[1] as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinkhorn_normalises_rows_and_columns() {
        let a: Vec<[f64; 2]> = (0..37)
            .map(|i| [f64::from(i) * 0.05, (f64::from(i) * 0.3).sin()])
            .collect();
        let b: Vec<[f64; 2]> = (0..29)
            .map(|j| [f64::from(j) * 0.06 + 0.01, (f64::from(j) * 0.35).sin()])
            .collect();
        let mut soft = SoftAssign::new(Shape {
            rows: a.len(),
            cols: b.len(),
            bidirectional: false,
            anderson: 0,
        });
        let sides = Sides {
            warped_a: &a,
            b: &b,
            inverse: None,
        };
        let plan = SinkhornPlan {
            max_iters: 200,
            tolerance: 0.0,
            warm_start: false,
        };
        soft.assign(&sides, 0.05, 0.09, &plan);
        let (col_outlier, row_outlier) = (soft.col_outlier, soft.row_outlier.clone());
        let soft = soft.into_matrix();
        let m = soft.to_dense();
        assert_eq!(m.len(), a.len() * b.len());
        assert_eq!(soft.get(3, 5), Some(m[3 * b.len() + 5]));
        assert_eq!((soft.get(a.len(), 0), soft.get(0, b.len())), (None, None));
        // After the last column step every column (with its outlier-row entry) sums to 1, and
        // after enough iterations every row (with its outlier-column entry) does too.
        for j in 0..b.len() {
            let col: f64 = (0..a.len()).map(|i| m[i * b.len() + j]).sum::<f64>() + f64::from(col_outlier * soft.v[j]);
            assert!((col - 1.0).abs() < 1e-4, "column {j} sums to {col}");
        }
        for i in 0..a.len() {
            let row: f64 =
                m[i * b.len()..(i + 1) * b.len()].iter().sum::<f64>() + f64::from(soft.u[i] * row_outlier[i]);
            assert!((row - 1.0).abs() < 1e-3, "row {i} sums to {row}");
        }
    }
}
