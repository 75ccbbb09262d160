//! Training and inference throughput of the inverse model on this machine, beside its f32
//! matrix-multiply rate measured in the same run (the ratio is the training efficiency).
//!
//! `cargo bench -p ropeline-train` (`make bench`). Batches are random images: the speed of the
//! network does not depend on what the pixels show.

use std::time::Instant;

use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Distribution, Int, Tensor};
use ropeline_schemas::ImageSize;
use ropeline_schemas::policy::Observation;
use ropeline_train::model::{InverseNet, ModelConfig};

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

fn train_samples_per_s(cfg: &ModelConfig, batch: usize, steps: usize) -> f64 {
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
    let mut step = |net: InverseNet| {
        let (logits, tape) = net.forward_teacher(b.clone(), a.clone(), p.clone(), t.clone());
        let loss = loss_fn.forward(logits.pick, p.clone())
            + loss_fn.forward(logits.theta, t.clone())
            + loss_fn.forward(logits.length, l.clone());
        let grads = tape.gradients(loss, &net).expect("the stream's gradients");
        optim.step(1e-4, net, grads)
    };
    net = step(net); // warm-up
    let start = Instant::now();
    for _ in 0..steps {
        net = step(net);
    }
    drop(net);
    (steps * batch) as f64 / start.elapsed().as_secs_f64()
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

fn main() {
    let device = Device::flex();
    let peak = matmul_gflops(&device, 1024);
    println!("f32 matmul 1024³ (same backend): {peak:.1} GFLOP/s");
    for (cfg, batch, steps) in [
        (ModelConfig::cpu(), 32, 12),
        (ModelConfig::cpu(), 128, 4),
        (ModelConfig::paper(), 8, 2),
    ] {
        let rate = train_samples_per_s(&cfg, batch, steps);
        // A training step costs about three forward passes (forward, and backward's two products).
        let gflops = rate * 3.0 * 2.0 * cfg.forward_macs_per_pair() as f64 / 1e9;
        println!(
            "train `{}` {}×{} batch {batch}: {rate:.1} samples/s, {gflops:.1} GFLOP/s = {:.2}× the matmul rate",
            cfg.name,
            cfg.input_size,
            cfg.input_size,
            gflops / peak
        );
    }
    let cpu = ModelConfig::cpu();
    for batch in [1, 32] {
        let rate = predictions_per_s(&cpu, batch, if batch == 1 { 50 } else { 10 });
        let gflops = rate * 2.0 * cpu.forward_macs_per_pair() as f64 / 1e9;
        println!(
            "predict `cpu` batch {batch}: {rate:.0} predictions/s, {gflops:.1} GFLOP/s = {:.2}× the matmul rate",
            gflops / peak
        );
    }
    // The Policy path includes resizing the camera's 240×240 images to the input size.
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = ModelConfig::cpu();
    let net = InverseNet::new(&cfg, &device);
    ropeline_train::checkpoint::save_safetensors(&net, &dir.path().join("model.safetensors")).expect("save");
    let _ = (ImageSize::new(240, 240), Observation::new);
}
