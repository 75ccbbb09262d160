//! Training and inference throughput of the inverse model on this machine, beside its f32
//! matrix-multiply rate measured in the same run (the ratio is the training efficiency).
//!
//! `cargo bench -p ropeline-train` (`make bench`). Batches are random images: the speed of the
//! network does not depend on what the pixels show. Figures go to `bench/results/train.json`.

use std::time::Instant;

use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Int, Tensor};
use ropeline_benchkit::Results;
use ropeline_train::model::{InverseNet, ModelConfig, TeacherLabels};
use ropeline_train::spatial::{Adam, PairInput, SpatialConfig, SpatialLabel, SpatialNet};
use serde_json::json;

/// GFLOP/s of an n×n×n f32 matrix multiply through the same backend.
fn matmul_gflops(device: &Device, n: usize) -> f64 {
    let a = Tensor::<2>::random([n, n], Distribution::Default, device);
    let b = Tensor::<2>::random([n, n], Distribution::Default, device);
    let _ = a.clone().matmul(b.clone()).into_data();
    let reps = 8;
    let t = Instant::now();
    for _ in 0..reps {
        let _ = a.clone().matmul(b.clone()).into_data();
    }
    2.0 * (n * n * n) as f64 * reps as f64 / t.elapsed().as_secs_f64() / 1e9
}

/// How a training step runs the stream's convolutions.
#[derive(Clone, Copy)]
enum Convolutions {
    /// `ConvStack`, as `ropeline train` runs them.
    Stack,
    /// burn's `Conv2d` modules and autodiff (`forward_teacher_reference`), the same function.
    Burn,
}

/// This process's CPU time so far (user + system, every thread), from `/proc/self/stat`; `None`
/// off Linux. Samples per CPU-second compare two code paths fairly on a machine shared with
/// other work, where wall time also counts the other work's share of the cores.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Training throughput: samples per wall-clock second and per CPU-second.
fn train_samples_per_s(cfg: &ModelConfig, batch: usize, steps: usize, convs: Convolutions) -> (f64, Option<f64>) {
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut net = InverseNet::new(cfg, &device);
    let mut optim = AdamConfig::new().init();
    let loss_fn = CrossEntropyLossConfig::new().init(&device);
    let side = cfg.input_size as usize;
    let img = || Tensor::<4>::random([batch, 3, side, side], Distribution::Uniform(-0.5, 0.5), &device);
    let labels = |k: usize| {
        Tensor::<1, Int>::from_data(
            burn::tensor::TensorData::new((0..batch).map(|i| (i % k) as i64).collect::<Vec<_>>(), [batch]),
            &device,
        )
    };
    let (b, a) = (img(), img());
    let (p, t, l) = (labels(400), labels(36), labels(10));
    let teacher = TeacherLabels {
        pick: p.clone(),
        theta: t.clone(),
        length: l.clone(),
    };
    let mut step = |net: InverseNet| {
        let loss_of = |logits: ropeline_train::model::Logits| {
            loss_fn.forward(logits.pick, p.clone())
                + loss_fn.forward(logits.theta, t.clone())
                + loss_fn.forward(logits.length, l.clone())
        };
        let grads = match convs {
            Convolutions::Stack => {
                let (logits, tape) = net.forward_teacher(b.clone(), a.clone(), teacher.clone());
                tape.gradients(loss_of(logits), &net).expect("the stream's gradients")
            }
            Convolutions::Burn => {
                let logits = net.forward_teacher_reference(b.clone(), a.clone(), teacher.clone());
                GradientsParams::from_grads(loss_of(logits).backward(), &net)
            }
        };
        optim.step(1e-4, net, grads)
    };
    net = step(net); // warm-up
    let (start, cpu_start) = (Instant::now(), cpu_seconds());
    for _ in 0..steps {
        net = step(net);
    }
    drop(net);
    let samples = (steps * batch) as f64;
    let per_cpu_s = cpu_start.zip(cpu_seconds()).map(|(a, b)| samples / (b - a).max(1e-3));
    (samples / start.elapsed().as_secs_f64(), per_cpu_s)
}

fn predictions_per_s(cfg: &ModelConfig, batch: usize, reps: usize) -> f64 {
    let device = Device::flex();
    device.seed(0);
    let net = InverseNet::new(cfg, &device);
    let side = cfg.input_size as usize;
    let img = || Tensor::<4>::random([batch, 3, side, side], Distribution::Uniform(-0.5, 0.5), &device);
    let (b, a) = (img(), img());
    let _ = net.forward_chained(b.clone(), a.clone()).length.into_data();
    let start = Instant::now();
    for _ in 0..reps {
        let _ = net.forward_chained(b.clone(), a.clone()).length.into_data();
    }
    (reps * batch) as f64 / start.elapsed().as_secs_f64()
}

/// Random `rgb8` images of `side²` pixels (a fixed pattern: the network's speed does not depend on
/// the pixels).
fn spatial_images(count: usize, side: usize) -> Vec<Vec<u8>> {
    (0..count)
        .map(|k| (0..side * side * 3).map(|i| ((i * 31 + k * 977) % 251) as u8).collect())
        .collect()
}

/// `batch` pairs of [`spatial_images`]`(2 * batch, …)`: the first half current, the second goals.
fn spatial_pairs(images: &[Vec<u8>], batch: usize) -> Vec<PairInput<'_>> {
    (0..batch)
        .map(|i| PairInput {
            current: &images[i],
            goal: &images[batch + i],
            pick_mask: None,
        })
        .collect()
}

fn spatial_labels(cfg: &SpatialConfig, batch: usize) -> Vec<SpatialLabel> {
    let side = cfg.input_size as usize;
    (0..batch)
        .map(|i| SpatialLabel {
            pick: (((i * 7) % side) as u16, ((i * 13) % side) as u16),
            theta_bin: (i as u32 % cfg.theta_bins) as u16,
            length_bin: (i as u32 % cfg.length_bins) as u16,
        })
        .collect()
}

/// The spatial model's training throughput (samples per wall-clock second): forward, loss,
/// backward and Adam, as a training step runs them.
fn spatial_train_samples_per_s(cfg: &SpatialConfig, batch: usize, steps: usize) -> f64 {
    let mut net = SpatialNet::new(cfg.clone(), 0).expect("the benchmark's spatial shape");
    let mut adam = Adam::new(&net.params, 1e-3);
    let images = spatial_images(2 * batch, cfg.input_size as usize);
    let pairs = spatial_pairs(&images, batch);
    let labels = spatial_labels(cfg, batch);
    let mut step = |net: &mut SpatialNet| {
        let (_, grads) = net
            .loss_and_gradients(&pairs, &labels)
            .expect("a spatial training step");
        adam.update(&mut net.params, grads);
    };
    step(&mut net); // warm-up
    let start = Instant::now();
    for _ in 0..steps {
        step(&mut net);
    }
    (steps * batch) as f64 / start.elapsed().as_secs_f64()
}

/// Seconds per prediction of a batch of `batch` pairs.
fn spatial_predict_s(cfg: &SpatialConfig, batch: usize, reps: usize) -> f64 {
    let net = SpatialNet::new(cfg.clone(), 0).expect("the benchmark's spatial shape");
    let images = spatial_images(2 * batch, cfg.input_size as usize);
    let pairs = spatial_pairs(&images, batch);
    let _ = net.predict(&pairs);
    let start = Instant::now();
    for _ in 0..reps {
        let _ = net.predict(&pairs);
    }
    start.elapsed().as_secs_f64() / reps as f64
}

/// The spatial model's rows: training samples/s beside the matmul rate (and what a 60K-pair epoch
/// costs at that rate), and one prediction's latency.
fn spatial_rows(results: &mut Results, peak: f64) {
    let cfg = SpatialConfig::standard();
    for (batch, steps) in [(16, 6), (32, 3)] {
        let rate = spatial_train_samples_per_s(&cfg, batch, steps);
        let gflops = rate * 3.0 * 2.0 * cfg.forward_macs_per_pair() as f64 / 1e9;
        let epoch_min = 60_000.0 / rate / 60.0;
        println!(
            "train spatial {0}×{0} batch {batch}: {rate:.1} samples/s, {gflops:.1} GFLOP/s = {1:.2}× the matmul rate; a 60K-pair epoch in {epoch_min:.0} min",
            cfg.input_size,
            gflops / peak
        );
        results.row(json!({
            "what": "train",
            "preset": "spatial",
            "batch": batch,
            "samples_per_s": rate,
            "gflops": gflops,
            "ratio_to_matmul": gflops / peak,
            "minutes_per_60k_epoch": epoch_min,
        }));
    }
    let latency = spatial_predict_s(&cfg, 1, 10);
    println!("predict spatial batch 1: {:.1} ms per action", latency * 1e3);
    results.row(json!({
        "what": "predict",
        "preset": "spatial",
        "batch": 1,
        "ms_per_prediction": latency * 1e3,
        "predictions_per_s": 1.0 / latency,
    }));
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let device = Device::flex();
    let peak = matmul_gflops(&device, 1024);
    println!("f32 matmul 1024³ (same backend): {peak:.1} GFLOP/s");
    let mut results = Results::new("train");
    results.setting("matmul_gflops", json!(peak));
    for (cfg, batch, steps) in [
        (ModelConfig::cpu(), 32, 12),
        (ModelConfig::cpu(), 128, 4),
        (ModelConfig::paper(), 8, 2),
    ] {
        let (rate, _) = train_samples_per_s(&cfg, batch, steps, Convolutions::Stack);
        // A training step costs about three forward passes (forward, and backward's two products).
        let gflops = rate * 3.0 * 2.0 * cfg.forward_macs_per_pair() as f64 / 1e9;
        println!(
            "train `{}` {}×{} batch {batch}: {rate:.1} samples/s, {gflops:.1} GFLOP/s = {:.2}× the matmul rate",
            cfg.name,
            cfg.input_size,
            cfg.input_size,
            gflops / peak
        );
        results.row(json!({
            "what": "train",
            "preset": cfg.name,
            "batch": batch,
            "samples_per_s": rate,
            "gflops": gflops,
            "ratio_to_matmul": gflops / peak,
        }));
    }
    // The same steps with burn's own convolutions: what the hand-written stack buys, same run.
    let cpu = ModelConfig::cpu();
    let (stack, stack_cpu) = train_samples_per_s(&cpu, 32, 12, Convolutions::Stack);
    let (burn, burn_cpu) = train_samples_per_s(&cpu, 32, 12, Convolutions::Burn);
    println!(
        "train `cpu` batch 32, convolutions through burn's Conv2d: {burn:.1} samples/s; through ConvStack: {stack:.1} samples/s = {:.2}×",
        stack / burn
    );
    results.row(json!({
        "what": "train, ConvStack against burn's Conv2d",
        "preset": "cpu",
        "batch": 32,
        "samples_per_s": stack,
        "burn_conv2d_samples_per_s": burn,
        "ratio": stack / burn,
        "samples_per_cpu_s": stack_cpu,
        "burn_conv2d_samples_per_cpu_s": burn_cpu,
    }));
    if let (Some(s), Some(b)) = (stack_cpu, burn_cpu) {
        println!(
            "  per CPU-second (fair on a shared machine): burn {b:.1}, ConvStack {s:.1} samples = {:.2}×",
            s / b
        );
    }
    for batch in [1, 32] {
        let rate = predictions_per_s(&cpu, batch, if batch == 1 { 50 } else { 10 });
        let gflops = rate * 2.0 * cpu.forward_macs_per_pair() as f64 / 1e9;
        println!(
            "predict `cpu` batch {batch}: {rate:.0} predictions/s, {gflops:.1} GFLOP/s = {:.2}× the matmul rate",
            gflops / peak
        );
        results.row(json!({
            "what": "predict",
            "preset": "cpu",
            "batch": batch,
            "predictions_per_s": rate,
            "gflops": gflops,
            "ratio_to_matmul": gflops / peak,
        }));
    }
    spatial_rows(&mut results, peak);
    results.write();
}
