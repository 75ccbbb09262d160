//! Measures the knot ceilings on the simulator: (a) the knot planner closed loop on the
//! true state and (b) open-loop replay of one demonstration's actions, each from seeded
//! perturbations of the straight start.
//!
//! ```text
//! cargo run -p ropeline-eval --example knot_rates -- [TRIALS] [ROBUST_SAMPLES] [--no-oracle]
//! ```
//!
//! `DEMO_SEED=<seed>` plans the demonstration from `perturb_state(straight, seed, amplitude)` and
//! perturbs the trials' starts from that. `TRACE=1` prints, for each replay, the knot progress after every action against the
//! demonstration's and the mean segment distance to the demonstration's state.
//! TRIALS defaults to 50, ROBUST_SAMPLES (perturbed copies of the start each candidate is also
//! scored on while planning the demonstration) to the default config's. The oracle plans with
//! `KnotPlanConfig::closed_loop()` (no copies) unless `ORACLE_ROBUST` sets its copies. Other
//! overrides, for experiments: `ROBUST_SCORE` (mean|worst), `SHORTLIST`, `ROBUST_M`,
//! `SPREAD_PENALTY` (per metre), `AXIAL_DEG` (half angle of the forbidden push, degrees). Start perturbations are `perturb_state(straight, 1000 + trial, 5 mm)`, the
//! evaluation's default amplitude (`AMPLITUDE_M` overrides it); the demonstration is planned from the unperturbed straight rope.

use std::time::Instant;

use ropeline_eval::demonstrator::knot_planner::{
    KnotPlanConfig, RobustScore, knot_progress, replay_actions, tie_overhand_knot,
};
use ropeline_eval::demonstrator::perturb_state;
use ropeline_eval::knot::{analyse, has_overhand_knot};
use ropeline_eval::results::wilson95;
use ropeline_sim::{RopeState, RopeWorld, SimConfig};

/// Largest start displacement, metres (the evaluation's `start_perturbation_m`).
const PERTURBATION_M: f64 = 0.005;

fn straight_world() -> Result<RopeWorld, Box<dyn std::error::Error>> {
    let mut sim = SimConfig::default();
    sim.rope.initial_bend_std_rad = 0.0;
    Ok(RopeWorld::new(sim, 0)?)
}

fn world_at(start: &RopeState) -> Result<RopeWorld, Box<dyn std::error::Error>> {
    let mut world = straight_world()?;
    world.set_rope_state(start)?;
    Ok(world)
}

/// The environment variable `name` parsed, or `default` when unset or unparsable.
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let trials: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(50);
    let defaults = KnotPlanConfig::default();
    let robust: usize = args
        .get(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(defaults.robust_samples);
    let oracle = !args.iter().any(|a| a == "--no-oracle");
    let amplitude = env_or("AMPLITUDE_M", PERTURBATION_M);
    let cfg = KnotPlanConfig {
        robust_samples: robust,
        robust_score: match std::env::var("ROBUST_SCORE").as_deref() {
            Ok("worst") => RobustScore::Worst,
            Ok("mean") => RobustScore::Mean,
            _ => defaults.robust_score,
        },
        robust_shortlist: env_or("SHORTLIST", defaults.robust_shortlist),
        robust_perturbation_m: env_or("ROBUST_M", defaults.robust_perturbation_m),
        axial_push_half_angle_rad: env_or::<f64>("AXIAL_DEG", defaults.axial_push_half_angle_rad.to_degrees())
            .to_radians(),
        robust_spread_penalty_per_m: env_or("SPREAD_PENALTY", defaults.robust_spread_penalty_per_m),
        ..defaults
    };
    // The oracle plans closed loop from each trial's start (no copies: `closed_loop`);
    // ORACLE_ROBUST gives it copies too.
    let oracle_cfg = KnotPlanConfig {
        robust_samples: env_or("ORACLE_ROBUST", KnotPlanConfig::closed_loop().robust_samples),
        ..cfg.clone()
    };
    println!(
        "demonstrator {cfg:?}\noracle robust_samples {}",
        oracle_cfg.robust_samples
    );

    let started = Instant::now();
    // The demonstration starts from the straight state placed the way every trial's start is
    // (set_rope_state), so that amplitude 0 replays it exactly.
    // DEMO_SEED plans the demonstration from a perturbed start instead (as the evaluation's knot
    // demonstrations are), and the trials start from perturbations of that start.
    let straight = straight_world()?.rope_state();
    let straight = match std::env::var("DEMO_SEED").ok().and_then(|v| v.parse().ok()) {
        Some(seed) => perturb_state(&straight, seed, amplitude),
        None => straight,
    };
    let mut demo_world = world_at(&straight)?;
    let demo = tie_overhand_knot(&mut demo_world, &cfg)?;
    println!(
        "demonstration: tied {} in {} actions ({:.1} s); final {:?}",
        demo.tied,
        demo.actions.len(),
        started.elapsed().as_secs_f64(),
        analyse(demo.states.last().unwrap_or(&straight))
    );
    for a in &demo.actions {
        println!(
            "  pick ({:.1}, {:.1}) px, θ {:.3} rad, l {:.3} m",
            a.pick().x,
            a.pick().y,
            a.theta(),
            a.length_m()
        );
    }

    let (mut replayed, mut closed, mut closed_actions, mut oracle_s) = (0, 0, 0, 0.0);
    for trial in 0..trials {
        let start = perturb_state(&straight, 1000 + trial as u64, amplitude);
        let replay_ok = if std::env::var("TRACE").is_ok() {
            let mut w = world_at(&start)?;
            let mut line = Vec::new();
            for (a, want) in demo.actions.iter().zip(&demo.states[1..]) {
                let _ = w.execute(a);
                let s = w.rope_state();
                let err = s
                    .segments
                    .iter()
                    .zip(&want.segments)
                    .map(|(p, q)| p.distance(q))
                    .sum::<f64>()
                    / s.segments.len() as f64;
                line.push(format!(
                    "{:.0}/{:.0} ({:.1} mm)",
                    knot_progress(&s),
                    knot_progress(want),
                    err * 1000.0
                ));
            }
            println!("  trace: {}", line.join(", "));
            has_overhand_knot(&w.rope_state())
        } else {
            replay_actions(&mut world_at(&start)?, &demo.actions)
        };
        replayed += usize::from(replay_ok);
        let oracle_result = if oracle {
            let planning = Instant::now();
            let attempt = tie_overhand_knot(&mut world_at(&start)?, &oracle_cfg)?;
            oracle_s += planning.elapsed().as_secs_f64();
            closed += usize::from(attempt.tied);
            closed_actions += attempt.actions.len();
            format!("oracle {} in {}", attempt.tied, attempt.actions.len())
        } else {
            String::new()
        };
        println!(
            "trial {trial}: replay {replay_ok} {oracle_result} ({:.0} s)",
            started.elapsed().as_secs_f64()
        );
    }
    let (lo, hi) = wilson95(replayed, trials);
    println!("replay: {replayed}/{trials} (95% {lo:.2}–{hi:.2})");
    if oracle {
        let (lo, hi) = wilson95(closed, trials);
        println!(
            "oracle: {closed}/{trials} (95% {lo:.2}–{hi:.2}), mean {:.1} actions, {:.1} s per trial",
            closed_actions as f64 / trials.max(1) as f64,
            oracle_s / trials.max(1) as f64
        );
    }
    Ok(())
}
