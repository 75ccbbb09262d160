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
    let worst = reg
        .warped
        .iter()
        .zip(&b)
        .map(|(w, t)| w.distance(*t))
        .fold(0.0, f64::max);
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
    let worst = reg
        .warped
        .iter()
        .zip(&truth)
        .map(|(w, t)| w.distance(*t))
        .fold(0.0, f64::max);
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
    let mut t = cfg.t_init;
    while t >= cfg.t_final * (1.0 - 1e-12) {
        let l1 = (cfg.bending * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        let l2 = (cfg.affine * t / cfg.t_init).max(cfg.min_regularisation) * n as f64;
        for _ in 0..cfg.iters_per_t {
            let fx: Vec<[f64; 2]> = xa.iter().map(|&p| f.eval(p)).collect();
            let out = (-cfg.outlier_distance.powi(2) / (2.0 * t)).exp();
            let mut m = vec![vec![0.0; k + 1]; n + 1];
            for i in 0..n {
                for j in 0..k {
                    let d2 = (fx[i][0] - xb[j][0]).powi(2) + (fx[i][1] - xb[j][1]).powi(2);
                    m[i][j] = (-d2 / (2.0 * t)).exp();
                }
                m[i][k] = out;
            }
            for j in 0..k {
                m[n][j] = out;
            }
            for _ in 0..cfg.sinkhorn_iters {
                for row in m.iter_mut().take(n) {
                    let sum: f64 = row.iter().sum();
                    row.iter_mut().for_each(|v| *v /= sum);
                }
                for j in 0..k {
                    let sum: f64 = (0..=n).map(|i| m[i][j]).sum();
                    (0..=n).for_each(|i| m[i][j] /= sum);
                }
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

#[test]
fn agrees_with_plain_implementation() {
    let cfg = TpsRpmConfig {
        anneal_rate: 0.8,
        ..TpsRpmConfig::default()
    };
    let a = rope(24);
    let b: Vec<PixelPoint> = a.iter().map(|&p| deform(p)).collect();
    let c: Vec<PixelPoint> = rope(20)
        .iter()
        .map(|p| PixelPoint::new(p.x + 25.0, 500.0 - p.y))
        .collect();
    for (x, y) in [(&a, &b), (&b, &a), (&a, &c)] {
        let fast = register(x, y, &cfg).unwrap();
        let (warped, matches) = plain_register(x, y, &cfg);
        assert_eq!(fast.matches, matches);
        let worst = fast
            .warped
            .iter()
            .zip(&warped)
            .map(|(p, q)| p.distance(*q))
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "fast and plain warps differ by {worst} px");
    }
}
