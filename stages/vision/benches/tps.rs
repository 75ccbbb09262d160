//! TPS-RPM milliseconds per registration at 100, 200 and 400 points (default parameters).

use std::hint::black_box;
use std::time::Instant;

use ropeline_schemas::PixelPoint;
use ropeline_vision::tps_rpm::{TpsRpmConfig, register};

fn rope(n: usize) -> Vec<PixelPoint> {
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            PixelPoint::new(150.0 + 300.0 * s, 240.0 + 60.0 * (std::f64::consts::TAU * s).sin())
        })
        .collect()
}

fn main() {
    let cfg = TpsRpmConfig::default();
    for n in [100usize, 200, 400] {
        let a = rope(n);
        let b: Vec<PixelPoint> = a
            .iter()
            .map(|p| PixelPoint::new(p.x * 1.05 + 10.0, p.y + 0.0004 * (p.x - 300.0).powi(2)))
            .collect();
        let reps = match n {
            100 => 10,
            200 => 5,
            _ => 3,
        };
        let start = Instant::now();
        for _ in 0..reps {
            black_box(register(&a, &b, &cfg).ok());
        }
        let ms = start.elapsed().as_secs_f64() * 1e3 / f64::from(reps);
        let steps = cfg.temperatures().len();
        println!(
            "tps_rpm: {n:>3} points: {ms:>8.1} ms per registration ({steps} temperatures x {} iterations)",
            cfg.iters_per_t
        );
    }
}
