//! TPS-RPM registration time at 100, 200 and 400 points beside a plain numpy TPS-RPM
//! (`bench/tps_rpm_ref.py`: the usual 20 temperatures × 10 Sinkhorn iterations) run on the same
//! point sets in the same run, printed as a ratio and written to a JSON file.
//!
//! The point sets are the evaluation's kind: a simulated rope before and after one action,
//! segmented and sampled as `image_rope_distance` does, at each point count. The numpy side runs
//! in the venv that `bench/setup.sh` creates under `$HOME/.cache/ropeline/bench-venv` (numpy
//! pinned in `bench/requirements.txt`); where that fails the bench says why and prints ropeline's
//! figures alone. Ropeline is timed with its default configuration (the schedule chosen by the
//! schedule study, see `ropeline_vision::tps_rpm`) and, like for like, with numpy's schedule
//! (20 temperatures × 1 fit × 10 plain Sinkhorn iterations from cold, no early stop, no Anderson step).
//!
//! The JSON goes to `bench/results/tps_rpm.json` (see `ropeline_benchkit::results_path`).
//! With `ROPELINE_BENCH_KEEP_INPUT` set, the point sets handed to numpy are kept (their path is
//! printed) so other implementations can be timed on the same sets.

use std::hint::black_box;
use std::time::{Duration, Instant};

use ropeline_benchkit::{Results, shown};
use ropeline_schemas::{Action, PixelPoint};
use ropeline_sim::{RenderedFrame, RopeWorld, SimConfig};
use ropeline_vision::tps_rpm::{TpsRpmConfig, points_from_flat, register, simd_path};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, sample_points, segment};
use serde_json::{Value, json};

const POINT_COUNTS: [usize; 3] = [100, 200, 400];

/// Two frames of a simulated rope: its seeded initial shape, and after one drag across it.
fn rope_frames() -> (RenderedFrame, RenderedFrame) {
    let mut world = match RopeWorld::new(SimConfig::default(), 7) {
        Ok(w) => w,
        Err(e) => panic!("the default simulator config must build: {e}"),
    };
    let before = world.render();
    let rope: Vec<usize> = (0..before.rope_mask.len()).filter(|&i| before.rope_mask[i]).collect();
    let w = before.size.width as usize;
    let i = rope[rope.len() * 3 / 5];
    let pick = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
    if let Ok(action) = Action::new(before.size, pick, 1.2, 0.08) {
        let _ = world.execute(&action);
    }
    (before, world.render())
}

fn points(frame: &RenderedFrame, count: usize) -> Vec<PixelPoint> {
    let seg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
    match segment(&frame.rgb, frame.size, &seg) {
        Ok(mask) => points_from_flat(&sample_points(&mask, count)),
        Err(e) => panic!("segmenting a simulator frame: {e}"),
    }
}

/// Median milliseconds of `f` over at least 5 runs and 0.5 s.
fn median_ms(mut f: impl FnMut()) -> (f64, usize) {
    f();
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5 || start.elapsed() < Duration::from_millis(500) {
        let t = Instant::now();
        f();
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times.len())
}

struct RopelineRow {
    points: usize,
    ms: f64,
    numpy_schedule_ms: f64,
    runs: usize,
    mean_deformation: f64,
}

fn time_ropeline(pairs: &[(Vec<PixelPoint>, Vec<PixelPoint>)], cfg: &TpsRpmConfig) -> Vec<RopelineRow> {
    let numpy_schedule = TpsRpmConfig {
        sinkhorn_tolerance: 0.0,
        sinkhorn_warm_start: false,
        sinkhorn_anderson: 0,
        ..cfg.with_schedule(20, 1, 10)
    };
    pairs
        .iter()
        .map(|(a, b)| {
            let (ms, runs) = median_ms(|| {
                black_box(register(a, b, cfg).ok());
            });
            let (numpy_schedule_ms, _) = median_ms(|| {
                black_box(register(a, b, &numpy_schedule).ok());
            });
            let mean_deformation = register(a, b, cfg).map(|r| r.mean_deformation()).unwrap_or(f64::NAN);
            RopelineRow {
                points: a.len(),
                ms,
                numpy_schedule_ms,
                runs,
                mean_deformation,
            }
        })
        .collect()
}

/// Runs `bench/tps_rpm_ref.py` on the pairs in the reference venv; the script's JSON output.
fn run_numpy(pairs: &[(Vec<PixelPoint>, Vec<PixelPoint>)], cfg: &TpsRpmConfig) -> Result<Value, String> {
    let as_xy = |pts: &[PixelPoint]| pts.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
    let input = json!({
        "config": {
            "t_init": cfg.t_init,
            "t_final": cfg.t_final,
            "temperatures": 20,
            "sinkhorn_iters": 10,
            "bending": cfg.bending,
            "affine": cfg.affine,
            "min_regularisation": cfg.min_regularisation,
            "outlier_distance": cfg.outlier_distance,
        },
        "repeats": 5,
        "pairs": pairs.iter().map(|(a, b)| json!({"a": as_xy(a), "b": as_xy(b)})).collect::<Vec<_>>(),
    });
    let path = std::env::temp_dir().join(format!("ropeline-tps-bench-{}.json", std::process::id()));
    std::fs::write(&path, input.to_string()).map_err(|e| format!("writing {}: {e}", path.display()))?;
    let out = ropeline_benchkit::run_reference("tps_rpm_ref.py", &[&path]);
    if std::env::var_os("ROPELINE_BENCH_KEEP_INPUT").is_some() {
        println!("tps_rpm: point sets kept in {}", path.display());
    } else {
        let _ = std::fs::remove_file(&path);
    }
    out
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let cfg = TpsRpmConfig::default();
    let (before, after) = rope_frames();
    let pairs: Vec<(Vec<PixelPoint>, Vec<PixelPoint>)> = POINT_COUNTS
        .iter()
        .map(|&n| (points(&before, n), points(&after, n)))
        .collect();
    let ours = time_ropeline(&pairs, &cfg);
    let numpy = run_numpy(&pairs, &cfg);
    let steps = cfg.temperatures().len();
    println!(
        "tps_rpm: ropeline {steps} temperatures x {} fits x Sinkhorn to {} (warm start: {}, Anderson memory {}, at most {}), soft-assign {}; \
         numpy reference 20 temperatures x 1 fit x 10 Sinkhorn",
        cfg.iters_per_t,
        cfg.sinkhorn_tolerance,
        cfg.sinkhorn_warm_start,
        cfg.sinkhorn_anderson,
        cfg.sinkhorn_iters,
        simd_path()
    );
    let reference: Vec<Option<(f64, f64)>> = match &numpy {
        Ok(v) => (0..ours.len())
            .map(|i| {
                let r = &v["results"][i];
                Some((r["ms"].as_f64()?, r["mean_deformation"].as_f64()?))
            })
            .collect(),
        Err(e) => {
            println!("tps_rpm: numpy reference unavailable ({e}); ropeline's figures only");
            vec![None; ours.len()]
        }
    };
    let mut results = Results::new("tps_rpm");
    for (row, reference) in ours.iter().zip(&reference) {
        let (numpy_ms, numpy_def) = reference.unzip();
        let ratio = numpy_ms.map(|ms| ms / row.ms);
        let ratio_same = numpy_ms.map(|ms| ms / row.numpy_schedule_ms);
        println!(
            "tps_rpm: {:>3} points: ropeline {:>7.2} ms ({:>7.2} ms on numpy's schedule), numpy {:>8} -> {:>7} ({} like for like); \
             mean deformation {:.2} px (numpy {})",
            row.points,
            row.ms,
            row.numpy_schedule_ms,
            shown(numpy_ms, " ms"),
            shown(ratio, "x"),
            shown(ratio_same, "x"),
            row.mean_deformation,
            shown(numpy_def, " px"),
        );
        results.row(json!({
            "points": row.points,
            "ropeline_ms": row.ms,
            "ropeline_numpy_schedule_ms": row.numpy_schedule_ms,
            "ropeline_runs": row.runs,
            "ropeline_mean_deformation_px": row.mean_deformation,
            "numpy_ms": numpy_ms,
            "numpy_mean_deformation_px": numpy_def,
            "ratio": ratio,
            "ratio_numpy_schedule": ratio_same,
        }));
    }
    results
        .setting(
            "ropeline",
            json!({
                "temperatures": steps,
                "iters_per_t": cfg.iters_per_t,
                "sinkhorn_max_iters": cfg.sinkhorn_iters,
                "sinkhorn_tolerance": cfg.sinkhorn_tolerance,
                "sinkhorn_warm_start": cfg.sinkhorn_warm_start,
                "sinkhorn_anderson": cfg.sinkhorn_anderson,
                "soft_assign_simd": simd_path(),
            }),
        )
        .setting(
            "reference",
            json!({
                "what": "bench/tps_rpm_ref.py: plain numpy TPS-RPM, 20 temperatures x 1 fit x 10 Sinkhorn",
                "numpy": numpy.as_ref().ok().and_then(|v| v["numpy"].as_str().map(str::to_owned)),
                "error": numpy.as_ref().err(),
            }),
        );
    results.write();
}
