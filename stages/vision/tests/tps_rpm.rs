//! TPS-RPM: recovery of a known warp, the rope distance's properties, robustness, determinism, and
//! agreement with a slow, plain implementation written here from the paper's equations.

// The reference implementation indexes like the equations it transcribes.
#![allow(clippy::needless_range_loop)]

use ropeline_schemas::PixelPoint;
use ropeline_vision::tps_rpm::{TpsRpmConfig, TpsRpmError, register, rope_distance, tps_kernel};

/// A rope-like curve: `n` points along a gentle S in a 640×480 image.
fn rope(n: usize) -> Vec<PixelPoint> {
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            PixelPoint::new(150.0 + 300.0 * s, 240.0 + 60.0 * (std::f64::consts::PI * 2.0 * s).sin())
        })
        .collect()
}

/// A small rotation, scale and shift plus a smooth bend.
fn deform(p: PixelPoint) -> PixelPoint {
    let (c, s) = (0.15f64.cos(), 0.15f64.sin());
    let (x, y) = (p.x - 300.0, p.y - 240.0);
    let ax = 1.05 * (c * x - s * y) + 320.0;
    let ay = 1.05 * (s * x + c * y) + 250.0;
    PixelPoint::new(ax, ay + 15.0 * (x / 150.0).powi(2))
}

/// The largest distance between the points of `a` and `b` taken pairwise, in px.
fn worst_distance(a: &[PixelPoint], b: &[PixelPoint]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p.distance(*q)).fold(0.0, f64::max)
}

fn shifted(pts: &[PixelPoint], dx: f64) -> Vec<PixelPoint> {
    pts.iter().map(|p| PixelPoint::new(p.x + dx, p.y + 0.5 * dx)).collect()
}

#[test]
fn recovers_affine_plus_bend() {
    let a = rope(60);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let reg = register(&a, &b, &TpsRpmConfig::default()).unwrap();
    // Tolerance: the warped points lie within 2 px of the true deformed points (rope spans ~330 px,
    // neighbouring points are ~6 px apart), and the matching is exact for at least 95% of points.
    let worst = worst_distance(&reg.warped, &b);
    assert!(worst < 2.0, "worst warp error {worst} px");
    let exact = reg.matches.iter().enumerate().filter(|(i, j)| i == *j).count();
    assert!(exact >= 57, "{exact}/60 exact matches");
    // The warp also maps points between the samples close to the truth.
    let mid = PixelPoint::new(300.0, 240.0 + 60.0 * (std::f64::consts::PI).sin());
    assert!(reg.forward.apply(mid).distance(deform(mid)) < 3.0);
}

#[test]
fn distance_to_itself_is_zero_and_symmetric() {
    let a = rope(50);
    let cfg = TpsRpmConfig::default();
    assert!(rope_distance(&a, &a, &cfg).unwrap() < 1e-9);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let ab = rope_distance(&a, &b, &cfg).unwrap();
    let ba = rope_distance(&b, &a, &cfg).unwrap();
    assert!((ab - ba).abs() < 1e-9 * ab.max(1.0), "{ab} vs {ba}");
}

#[test]
fn distance_grows_with_displacement() {
    let a = rope(50);
    let cfg = TpsRpmConfig::default();
    let mut last = -1.0;
    for step in 1..=8 {
        let dx = 5.0 * step as f64;
        let d = rope_distance(&a, &shifted(&a, dx), &cfg).unwrap();
        assert!(d > last, "not monotone at dx={dx}: {d} <= {last}");
        // A pure shift is matched point to point: the distance is the shift's length.
        let truth = dx * (1.25f64).sqrt();
        assert!((d - truth).abs() < 0.05 * truth + 0.5, "dx={dx}: {d} vs {truth}");
        last = d;
    }
}

#[test]
fn tolerates_outliers_and_different_sizes() {
    let a = rope(60);
    let mut b: Vec<PixelPoint> = rope(54).iter().map(|&p| deform(p)).collect();
    // 10% outliers, far from the rope, at fixed places.
    for i in 0..6 {
        b.push(PixelPoint::new(40.0 + 90.0 * i as f64, 60.0 + (i % 2) as f64 * 350.0));
    }
    let reg = register(&a, &b, &TpsRpmConfig::default()).unwrap();
    let truth: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let worst = worst_distance(&reg.warped, &truth);
    assert!(worst < 5.0, "worst warp error {worst} px with outliers");
    assert!(reg.matches.iter().all(|&j| j < 54), "a point was matched to an outlier");
}

#[test]
fn deterministic_and_bidirectional_agrees() {
    let a = rope(40);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let cfg = TpsRpmConfig::default();
    assert_eq!(register(&a, &b, &cfg).unwrap(), register(&a, &b, &cfg).unwrap());
    let bi = TpsRpmConfig {
        bidirectional: true,
        ..TpsRpmConfig::default()
    };
    let reg = register(&a, &b, &bi).unwrap();
    let inv = reg.inverse.as_ref().unwrap();
    let worst = b
        .iter()
        .zip(&a)
        .map(|(q, p)| inv.apply(*q).distance(*p))
        .fold(0.0, f64::max);
    assert!(worst < 3.0, "inverse warp error {worst}");
    let one = rope_distance(&a, &b, &cfg).unwrap();
    let two = rope_distance(&a, &b, &bi).unwrap();
    assert!((one - two).abs() < 1.0, "{one} vs {two}");
}

#[test]
fn bad_input_is_an_error() {
    let cfg = TpsRpmConfig::default();
    let a = rope(10);
    assert!(matches!(
        register(&[], &a, &cfg),
        Err(TpsRpmError::Empty { which: "a" })
    ));
    assert!(matches!(
        register(&a, &[], &cfg),
        Err(TpsRpmError::Empty { which: "b" })
    ));
    let mut bad = a.clone();
    bad[3].y = f64::NAN;
    assert!(matches!(
        register(&a, &bad, &cfg),
        Err(TpsRpmError::NotFinite { index: 3, .. })
    ));
    let same = vec![PixelPoint::new(5.0, 5.0); 4];
    assert_eq!(register(&same, &same, &cfg), Err(TpsRpmError::Degenerate));
    let rate = TpsRpmConfig {
        anneal_rate: 1.0,
        ..cfg.clone()
    };
    assert!(matches!(register(&a, &a, &rate), Err(TpsRpmError::BadConfig(_))));
    // Tiny sets (fewer than 4 points, repeated points) still register.
    let tiny = vec![
        PixelPoint::new(1.0, 2.0),
        PixelPoint::new(9.0, 2.0),
        PixelPoint::new(9.0, 2.0),
    ];
    assert!(rope_distance(&tiny, &a, &cfg).unwrap().is_finite());
}

// ---- The plain reference: Chui & Rangarajan's equations, written with Vec<Vec<f64>> and Gaussian
// elimination on the bordered TPS system [K + λ₁I, P; Pᵀ, 0] (no QR, no eigen-decomposition).

fn solve(mut m: Vec<Vec<f64>>, mut rhs: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let n = m.len();
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))
            .unwrap();
        m.swap(col, piv);
        rhs.swap(col, piv);
        for row in col + 1..n {
            let f = m[row][col] / m[col][col];
            for c in col..n {
                m[row][c] -= f * m[col][c];
            }
            for c in 0..rhs[0].len() {
                rhs[row][c] -= f * rhs[col][c];
            }
        }
    }
    let mut x = vec![vec![0.0; rhs[0].len()]; n];
    for row in (0..n).rev() {
        for c in 0..rhs[0].len() {
            let s: f64 = (row + 1..n).map(|k| m[row][k] * x[k][c]).sum();
            x[row][c] = (rhs[row][c] - s) / m[row][row];
        }
    }
    x
}

struct PlainTps {
    x: Vec<[f64; 2]>,
    c: Vec<Vec<f64>>,
    d: Vec<Vec<f64>>,
}

impl PlainTps {
    fn eval(&self, p: [f64; 2]) -> [f64; 2] {
        let mut out = [0.0; 2];
        for (dim, o) in out.iter_mut().enumerate() {
            *o = self.d[0][dim + 1] + p[0] * self.d[1][dim + 1] + p[1] * self.d[2][dim + 1];
            for (xi, ci) in self.x.iter().zip(&self.c) {
                *o += tps_kernel((p[0] - xi[0]).powi(2) + (p[1] - xi[1]).powi(2)) * ci[dim + 1];
            }
        }
        out
    }

    fn fit(x: &[[f64; 2]], y: &[[f64; 2]], l1: f64, l2: f64) -> Self {
        let n = x.len();
        let ph = |p: [f64; 2]| vec![1.0, p[0], p[1]];
        let mut big = vec![vec![0.0; n + 3]; n + 3];
        let mut rhs = vec![vec![0.0; 3]; n + 3];
        for i in 0..n {
            for j in 0..n {
                big[i][j] = tps_kernel((x[i][0] - x[j][0]).powi(2) + (x[i][1] - x[j][1]).powi(2));
            }
            big[i][i] += l1;
            for (k, v) in ph(x[i]).into_iter().enumerate() {
                big[i][n + k] = v;
                big[n + k][i] = v;
            }
            rhs[i] = ph(y[i]);
        }
        let sol = solve(big, rhs);
        let c: Vec<Vec<f64>> = sol[..n].to_vec();
        // d = argmin |Y − Kc − P d|² + λ₂ |d − I|²  ⇒  (PᵀP + λ₂I) d = Pᵀ(Y − Kc) + λ₂ I.
        let mut ptp = vec![vec![0.0; 3]; 3];
        let mut rhs = vec![vec![0.0; 3]; 3];
        for i in 0..n {
            let p = ph(x[i]);
            let mut r = ph(y[i]);
            for (j, cj) in c.iter().enumerate() {
                let u = tps_kernel((x[i][0] - x[j][0]).powi(2) + (x[i][1] - x[j][1]).powi(2));
                for dim in 0..3 {
                    r[dim] -= u * cj[dim];
                }
            }
            for a in 0..3 {
                for b in 0..3 {
                    ptp[a][b] += p[a] * p[b];
                    rhs[a][b] += p[a] * r[b];
                }
            }
        }
        for a in 0..3 {
            ptp[a][a] += l2;
            rhs[a][a] += l2;
        }
        Self {
            x: x.to_vec(),
            c,
            d: solve(ptp, rhs),
        }
    }
}

/// The slow TPS-RPM loop: the same equations as the module docs, in the plainest form.
fn plain_register(a: &[PixelPoint], b: &[PixelPoint], cfg: &TpsRpmConfig) -> (Vec<PixelPoint>, Vec<usize>) {
    let all: Vec<&PixelPoint> = a.iter().chain(b).collect();
    let cnt = all.len() as f64;
    let cx = all.iter().map(|p| p.x).sum::<f64>() / cnt;
    let cy = all.iter().map(|p| p.y).sum::<f64>() / cnt;
    let s = (all.iter().map(|p| (p.x - cx).powi(2) + (p.y - cy).powi(2)).sum::<f64>() / cnt).sqrt();
    let xa: Vec<[f64; 2]> = a.iter().map(|p| [(p.x - cx) / s, (p.y - cy) / s]).collect();
    let xb: Vec<[f64; 2]> = b.iter().map(|p| [(p.x - cx) / s, (p.y - cy) / s]).collect();
    let (n, k) = (xa.len(), xb.len());
    let mut f = PlainTps::fit(&xa, &xa, 1.0, 1.0);
    // Sinkhorn's column scales, kept across soft-assigns for the warm start.
    let mut scales = vec![1.0; k];
    let mut scales_t: Option<f64> = None;
    let mut t = cfg.t_init;
    while t >= cfg.t_final * (1.0 - 1e-9) {
        let l1 = (cfg.bending * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        let l2 = (cfg.affine * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        for _ in 0..cfg.iters_per_t {
            let fx: Vec<[f64; 2]> = xa.iter().map(|&p| f.eval(p)).collect();
            match scales_t {
                Some(old) if cfg.sinkhorn_warm_start => scales.iter_mut().for_each(|v: &mut f64| *v = v.powf(old / t)),
                _ => scales.iter_mut().for_each(|v| *v = 1.0),
            }
            scales_t = Some(t);
            let out = (-cfg.outlier_distance.powi(2) / (2.0 * t)).exp();
            let gibbs: Vec<Vec<f64>> = fx
                .iter()
                .map(|p| {
                    xb.iter()
                        .map(|q| (-((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)) / (2.0 * t)).exp())
                        .collect()
                })
                .collect();
            let mut m = vec![vec![0.0; k + 1]; n + 1];
            let mut anderson = PlainAnderson::new(cfg.sinkhorn_anderson, &scales);
            for done in 1..=cfg.sinkhorn_iters {
                // The matrix from the Gibbs kernel and the column scales: the row normalisation
                // below removes any row factor, so this is the matrix the previous iteration left
                // (or, after an Anderson step, the one its new scales make).
                for i in 0..n {
                    for j in 0..k {
                        m[i][j] = gibbs[i][j] * scales[j];
                    }
                    m[i][k] = out;
                }
                for j in 0..k {
                    m[n][j] = out * scales[j];
                }
                for row in m.iter_mut().take(n) {
                    let sum: f64 = row.iter().sum();
                    row.iter_mut().for_each(|v| *v /= sum);
                }
                let mut change: f64 = 0.0;
                for j in 0..k {
                    let sum: f64 = (0..=n).map(|i| m[i][j]).sum();
                    (0..=n).for_each(|i| m[i][j] /= sum);
                    scales[j] /= sum;
                    change = change.max((1.0 - sum).abs());
                }
                if change <= cfg.sinkhorn_tolerance || done == cfg.sinkhorn_iters {
                    break;
                }
                anderson.step(&mut scales);
            }
            let y: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let mass: f64 = m[i].iter().sum();
                    let mut p = [m[i][k] * fx[i][0], m[i][k] * fx[i][1]];
                    for j in 0..k {
                        p[0] += m[i][j] * xb[j][0];
                        p[1] += m[i][j] * xb[j][1];
                    }
                    [p[0] / mass, p[1] / mass]
                })
                .collect();
            f = PlainTps::fit(&xa, &y, l1, l2);
        }
        t *= cfg.anneal_rate;
    }
    let fx: Vec<[f64; 2]> = xa.iter().map(|&p| f.eval(p)).collect();
    let matches = fx
        .iter()
        .map(|p| {
            let d = |j: usize| (p[0] - xb[j][0]).powi(2) + (p[1] - xb[j][1]).powi(2);
            (0..k).min_by(|&i, &j| d(i).total_cmp(&d(j))).unwrap()
        })
        .collect();
    (
        fx.iter()
            .map(|p| PixelPoint::new(p[0] * s + cx, p[1] * s + cy))
            .collect(),
        matches,
    )
}

/// Anderson acceleration of the column potentials `ln v` in its plainest form (the fast path's
/// `tps_rpm::anderson`): from the last `memory` steps, `x ← g_k − ΔG γ` with `γ` minimising
/// `|f_k − ΔF γ|`, where `g_k` is the plain step's result and `f_k = g_k − x_k`.
struct PlainAnderson {
    memory: usize,
    x: Vec<f64>,
    steps: Vec<(Vec<f64>, Vec<f64>)>,
}

impl PlainAnderson {
    fn new(memory: usize, scales: &[f64]) -> Self {
        Self {
            memory,
            x: scales.iter().map(|v| v.ln().clamp(-80.0, 80.0)).collect(),
            steps: Vec::new(),
        }
    }

    fn step(&mut self, scales: &mut [f64]) {
        if self.memory == 0 {
            return;
        }
        let g: Vec<f64> = scales.iter().map(|v| v.ln().clamp(-80.0, 80.0)).collect();
        let f: Vec<f64> = g.iter().zip(&self.x).map(|(g, x)| g - x).collect();
        if f.iter().all(|f| f.abs() < 1e-4) {
            // The fast path's `PLAIN_BELOW`: plain steps near convergence, the history forgotten.
            self.x = g;
            self.steps.clear();
            return;
        }
        self.steps.push((g.clone(), f.clone()));
        if self.steps.len() > self.memory + 1 {
            self.steps.remove(0);
        }
        let diffs: Vec<(Vec<f64>, Vec<f64>)> = self
            .steps
            .windows(2)
            .map(|w| {
                let sub = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a - b).collect::<Vec<f64>>();
                (sub(&w[1].0, &w[0].0), sub(&w[1].1, &w[0].1))
            })
            .collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
        let mut x = g.clone();
        if !diffs.is_empty() {
            let mut normal: Vec<Vec<f64>> = diffs
                .iter()
                .map(|(_, dfi)| diffs.iter().map(|(_, dfj)| dot(dfi, dfj)).collect())
                .collect();
            let trace: f64 = (0..diffs.len()).map(|i| normal[i][i]).sum();
            for (i, row) in normal.iter_mut().enumerate() {
                row[i] += 1e-10 * trace;
            }
            let rhs: Vec<Vec<f64>> = diffs.iter().map(|(_, df)| vec![dot(df, &f)]).collect();
            if trace > 0.0 {
                let gamma = solve(normal, rhs);
                for ((dg, _), w) in diffs.iter().zip(&gamma) {
                    x.iter_mut().zip(dg).for_each(|(x, d)| *x -= w[0] * d);
                }
            }
        }
        if !x.iter().all(|x| x.is_finite()) {
            x = g;
        }
        self.x = x.iter().map(|x| x.clamp(-80.0, 80.0)).collect();
        scales.iter_mut().zip(&self.x).for_each(|(v, x)| *v = x.exp());
    }
}

/// The plain rope distance: [`plain_register`] both ways, the mean deformations averaged.
fn plain_rope_distance(a: &[PixelPoint], b: &[PixelPoint], cfg: &TpsRpmConfig) -> f64 {
    let one_way = |x: &[PixelPoint], y: &[PixelPoint]| {
        let (_, matches) = plain_register(x, y, cfg);
        matches
            .iter()
            .enumerate()
            .map(|(i, &j)| x[i].distance(y[j]))
            .sum::<f64>()
            / x.len() as f64
    };
    0.5 * (one_way(a, b) + one_way(b, a))
}

/// Fixed pairs: a bent and rotated copy, the reverse, a mirrored shorter rope, and a bent copy of a
/// rope whose point count is not a whole number of 8-lane vectors (the soft-assign pads its
/// columns).
fn fixed_pairs() -> Vec<(Vec<PixelPoint>, Vec<PixelPoint>)> {
    let a = rope(24);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let c: Vec<PixelPoint> = rope(20)
        .iter()
        .map(|p| PixelPoint::new(p.x + 25.0, 500.0 - p.y))
        .collect();
    let d: Vec<PixelPoint> = rope(64).iter().map(|&p| deform(deform(p))).collect();
    let e: Vec<PixelPoint> = rope(37).iter().map(|&p| deform(p)).collect();
    vec![
        (a.clone(), b.clone()),
        (b, a.clone()),
        (a.clone(), c),
        (rope(64), d),
        (rope(37), e),
    ]
}

#[test]
fn agrees_with_plain_implementation() {
    // The fast path (f32 soft-assign, f32 tridiagonal reduction, QR null space) against the plain f64
    // equations. From a cold start with fixed Sinkhorn counts the warps agree to well under a
    // pixel and every match is the same.
    let cold = TpsRpmConfig {
        sinkhorn_tolerance: 0.0,
        sinkhorn_warm_start: false,
        sinkhorn_anderson: 0,
        ..TpsRpmConfig::default().with_schedule(20, 2, 30)
    };
    // The same with Anderson steps between the fixed Sinkhorn iterations: the f32 least squares
    // follows the f64 one. Not on the mirrored rope (the third pair), whose matching is ambiguous
    // (it fits flipped either way): there the two take different flips at a fixed count, and only
    // its rope distance is compared, below.
    let accelerated = TpsRpmConfig {
        sinkhorn_anderson: 3,
        ..cold.clone()
    };
    for (cfg, skip) in [(&cold, None), (&accelerated, Some(2))] {
        for (_, (x, y)) in fixed_pairs().into_iter().enumerate().filter(|(i, _)| Some(*i) != skip) {
            let fast = register(&x, &y, cfg).unwrap();
            let (warped, matches) = plain_register(&x, &y, cfg);
            assert_eq!(fast.matches, matches);
            let worst = worst_distance(&fast.warped, &warped);
            assert!(worst < 0.05, "fast and plain warps differ by {worst} px");
        }
    }
    // Warm starts carry the column scales as f32 (potentials clamped to e^±80) and the default
    // stops Sinkhorn at a tolerance, where f32 and f64 may stop an iteration apart, and
    // accelerates it (Anderson's least squares in f32 data): the rope distances still agree
    // within 1%.
    let warm = TpsRpmConfig {
        sinkhorn_warm_start: true,
        ..cold
    };
    for cfg in [warm, TpsRpmConfig::default()] {
        for (x, y) in fixed_pairs() {
            let fast = rope_distance(&x, &y, &cfg).unwrap();
            let plain = plain_rope_distance(&x, &y, &cfg);
            assert!(
                (fast - plain).abs() <= 0.01 * plain,
                "rope distance {fast} vs plain {plain}"
            );
        }
    }
}

#[test]
fn subsampling_is_opt_in_and_still_matches_every_point() {
    // By default every point is registered; with `max_points` the annealing works on a
    // farthest-point subsample of each set and the matching still covers every point.
    let a = rope(200);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let whole = register(&a, &b, &TpsRpmConfig::default()).unwrap();
    assert_eq!((whole.soft_rows.len(), whole.soft_cols.len()), (200, 200));
    let mut rows = whole.soft_rows.clone();
    rows.sort_unstable();
    assert_eq!(rows, (0..200).collect::<Vec<_>>());
    let cfg = TpsRpmConfig {
        max_points: 64,
        ..TpsRpmConfig::default()
    };
    let reg = register(&a, &b, &cfg).unwrap();
    assert_eq!((reg.soft_rows.len(), reg.soft_cols.len()), (64, 64));
    assert_eq!(
        (reg.soft.rows(), reg.soft.cols(), reg.soft.to_dense().len()),
        (64, 64, 64 * 64)
    );
    assert_eq!((reg.matches.len(), reg.deformation.len()), (200, 200));
    assert!(reg.matches.iter().all(|&j| j < 200));
    // The subsample's points are warped the same way as the rest: through the warp itself.
    for &i in &reg.soft_rows {
        assert!(reg.forward.apply(a[i]).distance(reg.warped[i]) < 1e-9);
    }
    assert!(rope_distance(&a, &b, &cfg).unwrap().is_finite());
}

// ---- The evaluation's own rope pairs: simulator images, segmented and sampled as
// `ropeline_eval::imitate::image_rope_distance` does.

mod sim_pairs {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use ropeline_schemas::{Action, PixelPoint};
    use ropeline_sim::{RenderedFrame, RopePreset, RopeState, RopeWorld, SegmentPose, SimConfig, TablePreset};
    use ropeline_vision::tps_rpm::points_from_flat;
    use ropeline_vision::{DEFAULT_POINT_COUNT, RopeColour, SegmentConfig, TableColour, sample_points, segment};

    /// A named pair of point sets.
    pub struct Pair {
        pub name: String,
        pub a: Vec<PixelPoint>,
        pub b: Vec<PixelPoint>,
    }

    fn points(frame: &RenderedFrame, seg: &SegmentConfig, count: usize) -> Vec<PixelPoint> {
        let mask = segment(&frame.rgb, frame.size, seg).unwrap();
        points_from_flat(&sample_points(&mask, count))
    }

    fn random_on_rope_action(frame: &RenderedFrame, rng: &mut ChaCha8Rng) -> Option<Action> {
        let rope: Vec<usize> = (0..frame.rope_mask.len()).filter(|&i| frame.rope_mask[i]).collect();
        if rope.is_empty() {
            return None;
        }
        let i = rope[rng.random_range(0..rope.len())];
        let w = frame.size.width as usize;
        let pick = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let theta = rng.random_range(0.0..std::f64::consts::TAU);
        Action::new(frame.size, pick, theta, rng.random_range(0.02..0.15)).ok()
    }

    /// Consecutive frames of a walk of random on-rope actions (the collector's data).
    fn walk(
        preset: (RopePreset, TablePreset, RopeColour, TableColour),
        seed: u64,
        steps: usize,
        count: usize,
    ) -> Vec<Pair> {
        let (rp, tp, rc, tc) = preset;
        let seg = SegmentConfig::for_presets(rc, tc);
        let mut world = RopeWorld::new(SimConfig::preset(rp, tp), seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let mut before = world.render();
        let mut out = Vec::new();
        for step in 0..steps {
            let Some(action) = random_on_rope_action(&before, &mut rng) else {
                break;
            };
            if world.execute(&action).is_err() {
                before = world.render();
                continue;
            }
            let after = world.render();
            out.push(Pair {
                name: format!("walk {rc:?}/{tc:?} seed {seed} step {step}"),
                a: points(&before, &seg, count),
                b: points(&after, &seg, count),
            });
            before = after;
        }
        out
    }

    /// The rope laid out with one heading per segment from the clamp (radians, clamp frame).
    fn state_of(config: &SimConfig, headings: &[f64]) -> RopeState {
        let seg = config.rope.segment_length_m();
        let clamp = &config.table.clamp;
        let (mut x, mut y) = (clamp.x_m, clamp.y_m);
        let segments = headings
            .iter()
            .map(|h| {
                let (c, s) = ((clamp.direction_rad + h).cos(), (clamp.direction_rad + h).sin());
                let centre = SegmentPose {
                    x: x + 0.5 * seg * c,
                    y: y + 0.5 * seg * s,
                    z: config.rope.radius_m,
                    orientation: None,
                };
                x += seg * c;
                y += seg * s;
                centre
            })
            .collect();
        RopeState {
            segments,
            radius_m: config.rope.radius_m,
            segment_length_m: seg,
        }
    }

    /// Headings of an L (a right angle at `corner` of the length), an S (one period of a
    /// heading wave) or a W (two periods), bent to `side` (±1) and scaled by `amount`.
    fn shape_headings(shape: char, n: usize, side: f64, amount: f64) -> Vec<f64> {
        (0..n)
            .map(|i| {
                let s = i as f64 / n as f64;
                let h = match shape {
                    'L' => {
                        if s < 0.6 {
                            0.0
                        } else {
                            std::f64::consts::FRAC_PI_2
                        }
                    }
                    'S' => 0.9 * (std::f64::consts::TAU * s).sin(),
                    _ => 0.8 * (2.0 * std::f64::consts::TAU * s).sin(),
                };
                if i == 0 { 0.0 } else { side * amount * h }
            })
            .collect()
    }

    /// L, S and W shapes like the demonstrations': each against itself after one random action
    /// (an imitation step), against the straight rope (no imitation), and against a slightly
    /// less bent copy (a near miss).
    fn shapes(count: usize) -> Vec<Pair> {
        let config = SimConfig::preset(RopePreset::Red, TablePreset::Green);
        let seg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        let n = config.rope.segments;
        let mut out = Vec::new();
        for (k, shape) in ['L', 'S', 'W'].into_iter().enumerate() {
            for side in [1.0, -1.0] {
                let seed = 40 + k as u64 * 2 + u64::from(side > 0.0);
                let mut world = RopeWorld::new(config.clone(), seed).unwrap();
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let render = |world: &mut RopeWorld, headings: &[f64]| {
                    world.set_rope_state(&state_of(&config, headings)).ok()?;
                    Some(world.render())
                };
                let Some(goal) = render(&mut world, &shape_headings(shape, n, side, 1.0)) else {
                    continue;
                };
                let goal_pts = points(&goal, &seg, count);
                let name = |what: &str| format!("{shape} side {side} {what}");
                if let Some(near) = render(&mut world, &shape_headings(shape, n, side, 0.93)) {
                    out.push(Pair {
                        name: name("near miss"),
                        a: points(&near, &seg, count),
                        b: goal_pts.clone(),
                    });
                }
                if let Some(straight) = render(&mut world, &vec![0.0; n]) {
                    out.push(Pair {
                        name: name("vs straight"),
                        a: points(&straight, &seg, count),
                        b: goal_pts.clone(),
                    });
                }
                if render(&mut world, &shape_headings(shape, n, side, 1.0)).is_some()
                    && let Some(action) = random_on_rope_action(&goal, &mut rng)
                    && world.execute(&action).is_ok()
                {
                    out.push(Pair {
                        name: name("one step"),
                        a: goal_pts.clone(),
                        b: points(&world.render(), &seg, count),
                    });
                }
            }
        }
        out
    }

    /// The study's pairs with `count` points per rope: random walks on three presets, and shapes.
    pub fn evaluation_pairs(walk_steps: usize, count: usize) -> Vec<Pair> {
        let presets = [
            (RopePreset::Red, TablePreset::Green, RopeColour::Red, TableColour::Green),
            (
                RopePreset::WhiteJute,
                TablePreset::White,
                RopeColour::WhiteJute,
                TableColour::White,
            ),
            (
                RopePreset::BlackCotton,
                TablePreset::Green,
                RopeColour::BlackCotton,
                TableColour::Green,
            ),
        ];
        let mut out: Vec<Pair> = presets
            .into_iter()
            .enumerate()
            .flat_map(|(k, p)| walk(p, 3 + k as u64, walk_steps, count))
            .collect();
        out.extend(shapes(count));
        out.retain(|p| !p.a.is_empty() && !p.b.is_empty());
        out
    }

    /// The evaluation's point count.
    pub const POINTS: usize = DEFAULT_POINT_COUNT;
}

use sim_pairs::{POINTS, Pair, evaluation_pairs};

/// Rope distances of `pairs` under `cfg` (the fast path), in two threads.
fn fast_distances(pairs: &[Pair], cfg: &TpsRpmConfig) -> Vec<f64> {
    parallel_map(pairs, |p| rope_distance(&p.a, &p.b, cfg).unwrap())
}

fn parallel_map(pairs: &[Pair], f: impl Fn(&Pair) -> f64 + Sync) -> Vec<f64> {
    let half = pairs.len().div_ceil(2);
    std::thread::scope(|scope| {
        let (first, second) = pairs.split_at(half.min(pairs.len()));
        let other = scope.spawn(|| second.iter().map(&f).collect::<Vec<_>>());
        let mut out: Vec<f64> = first.iter().map(&f).collect();
        out.extend(other.join().unwrap());
        out
    })
}

/// Max and mean of `|d − reference| / reference` over the pairs whose reference is above 0.5 px
/// (identical ropes have distance 0).
fn disagreement(distances: &[f64], reference: &[f64]) -> (f64, f64) {
    let rel: Vec<f64> = distances
        .iter()
        .zip(reference)
        .filter(|(_, r)| **r > 0.5)
        .map(|(d, r)| (d - r).abs() / r)
        .collect();
    let max = rel.iter().copied().fold(0.0, f64::max);
    (max, rel.iter().sum::<f64>() / rel.len().max(1) as f64)
}

/// The very long schedule the study measures every other against: 400 temperatures over the
/// same range, 5 fits per temperature, Sinkhorn run to a 1e-5 tolerance (at most 1000).
fn very_long() -> TpsRpmConfig {
    TpsRpmConfig {
        sinkhorn_tolerance: 1e-5,
        sinkhorn_warm_start: false,
        sinkhorn_anderson: 0,
        ..TpsRpmConfig::default().with_schedule(400, 5, 1000)
    }
}

/// A long schedule that agrees with [`very_long`] to 0.13% on average (max 2.3%) at a tenth of its
/// cost: the reference of the test that runs every time.
fn long() -> TpsRpmConfig {
    TpsRpmConfig {
        sinkhorn_tolerance: 1e-4,
        sinkhorn_anderson: 0,
        ..TpsRpmConfig::default().with_schedule(100, 5, 1000)
    }
}

/// Per-pair relative disagreement: max, 90th percentile, mean; and the bias of the mean distance.
fn agreement(distances: &[f64], reference: &[f64]) -> (f64, f64, f64, f64) {
    let (max, mean) = disagreement(distances, reference);
    let mut rel: Vec<f64> = distances
        .iter()
        .zip(reference)
        .filter(|(_, r)| **r > 0.5)
        .map(|(d, r)| (d - r).abs() / r)
        .collect();
    rel.sort_by(f64::total_cmp);
    let p90 = rel.get(rel.len() * 9 / 10).copied().unwrap_or(0.0);
    let bias = distances.iter().sum::<f64>() / reference.iter().sum::<f64>() - 1.0;
    (max, p90, mean, bias)
}

#[test]
fn default_schedule_agrees_with_a_long_one_on_simulated_ropes() {
    let pairs = evaluation_pairs(4, POINTS);
    assert!(pairs.len() >= 20, "only {} pairs", pairs.len());
    let reference = fast_distances(&pairs, &long());
    let distances = fast_distances(&pairs, &TpsRpmConfig::default());
    for ((p, d), r) in pairs.iter().zip(&distances).zip(&reference) {
        println!("{:<40} {d:>8.3} px  long {r:>8.3} px", p.name);
    }
    let (max, p90, mean, bias) = agreement(&distances, &reference);
    println!(
        "default vs long: max {:.2}%, p90 {:.2}%, mean {:.3}%, bias {:+.3}%",
        100.0 * max,
        100.0 * p90,
        100.0 * mean,
        100.0 * bias
    );
    // The schedule study's criterion (module docs of `tps_rpm`): the mean relative disagreement
    // and the bias of the mean distance within 1%; single pairs measured up to ~5% apart.
    assert!(mean <= 0.01, "mean disagreement {:.3}%", 100.0 * mean);
    assert!(bias.abs() <= 0.01, "bias {:.3}%", 100.0 * bias);
    assert!(max <= 0.10, "max disagreement {:.2}%", 100.0 * max);
}

/// The schedule study behind the defaults (the table in the docs of `ropeline_vision::tps_rpm`):
/// candidate schedules' rope distances on the evaluation's pairs against the very long one, with
/// the Sinkhorn iterations and the time (one thread) per registration.
#[test]
#[ignore = "the schedule study takes minutes; run with --ignored --nocapture"]
fn schedule_study() {
    let pairs = evaluation_pairs(12, POINTS);
    println!("{} pairs of {POINTS} points", pairs.len());
    let reference = fast_distances(&pairs, &very_long());
    let plain = parallel_map(&pairs[..6.min(pairs.len())], |p| {
        plain_rope_distance(&p.a, &p.b, &long())
    });
    let (max, mean) = disagreement(&fast_distances(&pairs[..plain.len()], &long()), &plain);
    println!(
        "long schedule, fast path vs plain f64 ({} pairs): max {:.3}%, mean {:.4}%",
        plain.len(),
        100.0 * max,
        100.0 * mean
    );
    println!(
        "| temperatures × fits × Sinkhorn (tolerance, warm start) | max | p90 | mean | bias | Sinkhorn its/registration | ms/registration |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let plan = |t: usize, f: usize, s: usize, tol: f64, warm: bool| TpsRpmConfig {
        sinkhorn_tolerance: tol,
        sinkhorn_warm_start: warm,
        sinkhorn_anderson: 0,
        ..TpsRpmConfig::default().with_schedule(t, f, s)
    };
    let anderson = |memory: usize, cfg: TpsRpmConfig| TpsRpmConfig {
        sinkhorn_anderson: memory,
        ..cfg
    };
    let schedules = [
        plan(66, 3, 20, 0.0, false),
        plan(20, 1, 10, 0.0, false),
        plan(20, 2, 20, 0.0, false),
        plan(100, 5, 50, 0.0, false),
        plan(200, 5, 1000, 1e-5, false),
        plan(100, 5, 1000, 1e-4, true),
        plan(50, 3, 1000, 1e-4, true),
        plan(20, 2, 1000, 1e-3, true),
        plan(20, 1, 1000, 1e-2, true),
        plan(30, 1, 1000, 1e-2, true),
        plan(10, 2, 1000, 1e-2, true),
        plan(12, 3, 1000, 1e-2, true),
        plan(15, 2, 1000, 1e-2, true),
        plan(20, 2, 50, 1e-2, true),
        plan(20, 2, 1000, 3e-2, true),
        anderson(2, plan(15, 2, 1000, 1e-2, true)),
        anderson(3, plan(15, 2, 1000, 1e-2, true)),
        anderson(5, plan(15, 2, 1000, 1e-2, true)),
        anderson(3, plan(15, 2, 200, 1e-2, true)),
        anderson(3, plan(15, 2, 50, 1e-2, true)),
        anderson(3, plan(15, 2, 1000, 3e-2, true)),
        anderson(3, plan(15, 2, 1000, 3e-3, true)),
        anderson(3, plan(12, 2, 1000, 1e-2, true)),
        anderson(3, plan(12, 3, 1000, 1e-2, true)),
        anderson(3, plan(20, 1, 1000, 1e-2, true)),
        anderson(3, plan(30, 1, 1000, 1e-2, true)),
        anderson(3, plan(10, 2, 1000, 1e-2, true)),
        TpsRpmConfig::default(),
    ];
    for cfg in schedules {
        let start = std::time::Instant::now();
        let regs: Vec<_> = pairs
            .iter()
            .flat_map(|p| [register(&p.a, &p.b, &cfg).unwrap(), register(&p.b, &p.a, &cfg).unwrap()])
            .collect();
        let ms = start.elapsed().as_secs_f64() * 1e3 / regs.len() as f64;
        let distances: Vec<f64> = regs
            .chunks(2)
            .map(|r| 0.5 * (r[0].mean_deformation() + r[1].mean_deformation()))
            .collect();
        let iterations = regs.iter().map(|r| r.sinkhorn_iterations).sum::<usize>() / regs.len();
        let (max, p90, mean, bias) = agreement(&distances, &reference);
        let default = if cfg == TpsRpmConfig::default() {
            " (default)"
        } else {
            ""
        };
        println!(
            "| {} × {} × {} ({}, {}{}){default} | {:.2}% | {:.2}% | {:.3}% | {:+.2}% | {iterations} | {ms:.2} |",
            cfg.temperatures().len(),
            cfg.iters_per_t,
            cfg.sinkhorn_iters,
            cfg.sinkhorn_tolerance,
            if cfg.sinkhorn_warm_start { "warm" } else { "cold" },
            match cfg.sinkhorn_anderson {
                0 => String::new(),
                m => format!(", Anderson {m}"),
            },
            100.0 * max,
            100.0 * p90,
            100.0 * mean,
            100.0 * bias
        );
    }
}

/// The subsampling study behind [`ropeline_vision::tps_rpm::MAX_POINTS`]: at the bench's point
/// counts, registering 64 (or 100) points of each set against registering every point, on the
/// default schedule.
#[test]
#[ignore = "the subsampling study takes minutes; run with --ignored --nocapture"]
fn subsampling_study() {
    for count in [100, 200, 400] {
        let pairs = evaluation_pairs(4, count);
        let whole = TpsRpmConfig {
            max_points: usize::MAX,
            ..TpsRpmConfig::default()
        };
        let reference = fast_distances(&pairs, &whole);
        for max_points in [64, 100, 200] {
            let cfg = TpsRpmConfig {
                max_points,
                ..TpsRpmConfig::default()
            };
            let (max, p90, mean, bias) = agreement(&fast_distances(&pairs, &cfg), &reference);
            println!(
                "{count} points, {} pairs, max_points {max_points}: max {:.2}%, p90 {:.2}%, mean {:.3}%, bias {:+.2}% against every point",
                pairs.len(),
                100.0 * max,
                100.0 * p90,
                100.0 * mean,
                100.0 * bias
            );
        }
    }
}

/// Exploration aid: `SCHEDULES="temps,fits,sinkhorn[,tolerance[,warm]];..."` against
/// `REFERENCE` (same syntax).
#[test]
#[ignore = "exploration; run with --ignored --nocapture and SCHEDULES/REFERENCE set"]
fn schedule_probe() {
    let parse = |s: &str| -> TpsRpmConfig {
        let v: Vec<&str> = s.split(',').map(str::trim).collect();
        let num = |k: usize| v[k].parse::<usize>().unwrap();
        TpsRpmConfig {
            sinkhorn_tolerance: v.get(3).map_or(0.0, |x| x.parse().unwrap()),
            sinkhorn_warm_start: v.get(4).is_some_and(|x| *x == "warm"),
            sinkhorn_anderson: v.get(5).map_or(0, |x| x.parse().unwrap()),
            ..TpsRpmConfig::default().with_schedule(num(0), num(1), num(2))
        }
    };
    let steps: usize = std::env::var("WALK").ok().and_then(|s| s.parse().ok()).unwrap_or(12);
    let count: usize = std::env::var("POINTS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(POINTS);
    let pairs = evaluation_pairs(steps, count);
    let reference_name = std::env::var("REFERENCE").unwrap_or("100,5,1000,1e-4,warm".into());
    let reference = fast_distances(&pairs, &parse(&reference_name));
    println!("{} pairs of {count} points; reference {reference_name}", pairs.len());
    for name in std::env::var("SCHEDULES")
        .unwrap_or_default()
        .split(';')
        .filter(|s| !s.is_empty())
    {
        let cfg = parse(name);
        let start = std::time::Instant::now();
        let d = fast_distances(&pairs, &cfg);
        let ms = start.elapsed().as_secs_f64() * 1e3 / pairs.len() as f64;
        let iters: usize = pairs
            .iter()
            .map(|p| register(&p.a, &p.b, &cfg).unwrap().sinkhorn_iterations)
            .sum();
        let (max, mean) = disagreement(&d, &reference);
        let mut rel: Vec<f64> = d
            .iter()
            .zip(&reference)
            .filter(|(_, r)| **r > 0.5)
            .map(|(d, r)| (d - r).abs() / r)
            .collect();
        rel.sort_by(f64::total_cmp);
        let p90 = rel[(rel.len() * 9) / 10];
        let bias = d.iter().sum::<f64>() / reference.iter().sum::<f64>() - 1.0;
        println!(
            "{name}: max {:.2}% p90 {:.2}% mean {:.3}% bias {:+.2}%  {ms:.2} ms per distance (2 threads), {} Sinkhorn iterations per registration",
            100.0 * max,
            100.0 * p90,
            100.0 * mean,
            100.0 * bias,
            iters / pairs.len()
        );
        if std::env::var("DETAIL").is_ok() {
            for ((p, d), r) in pairs.iter().zip(&d).zip(&reference) {
                if (d - r).abs() > 0.02 * r {
                    println!("    {:<36} {d:>8.3} vs {r:>8.3} px", p.name);
                }
            }
        }
    }
}
