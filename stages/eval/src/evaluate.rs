//! The paper's evaluation protocol (Section V): every method imitates every demonstration a
//! number of times, each repeat from a slightly different start (as a person never resets a rope
//! twice the same way), and the runs are summarised as distance-versus-step curves (mean and
//! standard deviation, Fig. 4) and knot-tying success (Fig. 6).
//!
//! Runs go out to several robot nodes at once (one [`RobotClient`] per worker thread), because a
//! run is dominated by segmentation and TPS-RPM work on its own core; the order of the results
//! does not depend on which worker ran what. A failed run is kept as a failure with its message
//! and the rest of the evaluation goes on.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use ropeline_collect::RobotClient;
use ropeline_schemas::policy::Policy;
use ropeline_schemas::{Action, CameraCalibration, PixelPoint, TablePoint};
use serde::{Deserialize, Serialize};

use crate::demo::{Demonstration, Shape, perturb_state};
use crate::imitate::{GoalMode, ImitateConfig, ImitateError, ImitationRun, imitate};
use crate::knot::has_overhand_knot;
use crate::results::{
    DrawnAction, ExecutionStrip, KnotResult, MethodCurve, RunFailure, RunRecord, ShapeResult, StepStat,
};

/// One of the compared methods: a policy and what it is shown.
pub struct Method<'a> {
    /// The name in the report (`inverse_model`, `no_imitation`, …).
    pub name: String,
    pub policy: &'a (dyn Policy + Sync),
    pub goal: GoalMode,
}

/// How many runs and how each starts.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Repeats of each shape demonstration per method (the paper: 10).
    pub repeats: usize,
    /// Knot-tying trials per method, spread over the knot demonstrations (the paper: 50).
    pub knot_trials: usize,
    /// Largest displacement of the perturbed start state, metres (0: every repeat starts alike).
    pub start_perturbation_m: f64,
    pub imitate: ImitateConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            repeats: 10,
            knot_trials: 50,
            start_perturbation_m: 0.005,
            imitate: ImitateConfig::default(),
        }
    }
}

/// One run to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RunSpec {
    pub demo: usize,
    pub method: usize,
    pub repeat: usize,
}

/// A finished (or failed) run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub spec: RunSpec,
    pub result: Result<ImitationRun, String>,
}

impl RunOutcome {
    /// Whether the run ended with an overhand knot (only runs that asked for the true state).
    pub fn knotted(&self) -> Option<bool> {
        let run = self.result.as_ref().ok()?;
        run.final_state.as_ref().map(has_overhand_knot)
    }
}

/// The runs for `demos` × `methods`: `repeats` per shape demonstration, and the knot trials
/// spread evenly over the knot demonstrations (earlier demonstrations take the remainder).
pub fn plan_runs(demos: &[Demonstration], methods: usize, cfg: &EvalConfig) -> Vec<RunSpec> {
    let knot_demos = demos.iter().filter(|d| d.shape == Shape::OverhandKnot).count();
    let mut knot_seen = 0;
    let mut specs = Vec::new();
    for (demo, d) in demos.iter().enumerate() {
        let repeats = if d.shape == Shape::OverhandKnot {
            let share =
                cfg.knot_trials / knot_demos.max(1) + usize::from(knot_seen < cfg.knot_trials % knot_demos.max(1));
            knot_seen += 1;
            share
        } else {
            cfg.repeats
        };
        for method in 0..methods {
            specs.extend((0..repeats).map(|repeat| RunSpec { demo, method, repeat }));
        }
    }
    specs
}

/// The seed of a repeat's start perturbation: the same for every method, so the methods are
/// compared from the same starts.
pub fn start_seed(demo: &Demonstration, repeat: usize) -> u64 {
    demo.seed.wrapping_mul(1_000_003).wrapping_add(repeat as u64 + 1)
}

/// Runs `specs` on the robots, one worker per robot; `on_done(finished, total)` after each run.
/// Results come back in `specs` order.
pub fn run_all(
    robots: &mut [RobotClient],
    demos: &[Demonstration],
    methods: &[Method<'_>],
    specs: &[RunSpec],
    cfg: &EvalConfig,
    on_done: &(dyn Fn(usize, usize) + Sync),
) -> Vec<RunOutcome> {
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<RunOutcome>>> = Mutex::new(vec![None; specs.len()]);
    std::thread::scope(|scope| {
        for robot in robots.iter_mut() {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&spec) = specs.get(i) else { break };
                    let result = run_one(robot, demos, methods, spec, cfg).map_err(|e| e.to_string());
                    if let Ok(mut slots) = slots.lock() {
                        slots[i] = Some(RunOutcome { spec, result });
                    }
                    on_done(finished.fetch_add(1, Ordering::Relaxed) + 1, specs.len());
                }
            });
        }
    });
    let slots = slots.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner());
    slots
        .into_iter()
        .zip(specs)
        .map(|(slot, &spec)| {
            slot.unwrap_or(RunOutcome {
                spec,
                result: Err("the run was never started (no robot worker)".into()),
            })
        })
        .collect()
}

fn run_one(
    robot: &mut RobotClient,
    demos: &[Demonstration],
    methods: &[Method<'_>],
    spec: RunSpec,
    cfg: &EvalConfig,
) -> Result<ImitationRun, ImitateError> {
    let demo = &demos[spec.demo];
    let method = &methods[spec.method];
    let start = perturb_state(&demo.states[0], start_seed(demo, spec.repeat), cfg.start_perturbation_m);
    let start = serde_json::to_value(&start).map_err(|e| ImitateError::StartState(e.to_string()))?;
    let images: Vec<_> = demo.images.iter().map(|rgb| (demo.image_size, rgb.clone())).collect();
    let mut imitate_cfg = cfg.imitate.clone();
    imitate_cfg.goal = method.goal;
    imitate_cfg.final_true_state = demo.shape == Shape::OverhandKnot;
    imitate(robot, &images, Some(&start), method.policy, &imitate_cfg)
}

/// The per-shape curves, in the order shapes first appear in `demos`; knot demonstrations are
/// included (their distances are the imitation metric too).
pub fn summarise(demos: &[Demonstration], methods: &[Method<'_>], outcomes: &[RunOutcome]) -> Vec<ShapeResult> {
    let mut shapes: Vec<Shape> = Vec::new();
    for d in demos {
        if !shapes.contains(&d.shape) {
            shapes.push(d.shape);
        }
    }
    shapes
        .into_iter()
        .map(|shape| ShapeResult {
            shape: shape.name().to_owned(),
            demos: demos
                .iter()
                .filter(|d| d.shape == shape)
                .map(|d| d.id.clone())
                .collect(),
            curves: (0..methods.len())
                .map(|m| curve(demos, methods, outcomes, shape, m))
                .collect(),
        })
        .collect()
}

fn curve(
    demos: &[Demonstration],
    methods: &[Method<'_>],
    outcomes: &[RunOutcome],
    shape: Shape,
    m: usize,
) -> MethodCurve {
    let mine: Vec<&RunOutcome> = outcomes
        .iter()
        .filter(|o| o.spec.method == m && demos[o.spec.demo].shape == shape)
        .collect();
    let runs: Vec<RunRecord> = mine
        .iter()
        .filter_map(|o| {
            let run = o.result.as_ref().ok()?;
            Some(RunRecord {
                demo: demos[o.spec.demo].id.clone(),
                repeat: o.spec.repeat,
                distances_px: run.distances_px.clone(),
                snapped_steps: run.snapped.iter().filter(|&&s| s).count(),
                knotted: o.knotted(),
            })
        })
        .collect();
    let failed = mine
        .iter()
        .filter_map(|o| {
            let error = o.result.as_ref().err()?;
            Some(RunFailure {
                demo: demos[o.spec.demo].id.clone(),
                repeat: o.spec.repeat,
                error: error.clone(),
            })
        })
        .collect();
    MethodCurve {
        method: methods[m].name.clone(),
        steps: step_stats(&runs),
        runs,
        failed,
    }
}

/// Mean and population standard deviation of each step's distance over the runs reaching it;
/// non-finite distances are left out of that step.
pub fn step_stats(runs: &[RunRecord]) -> Vec<StepStat> {
    let longest = runs.iter().map(|r| r.distances_px.len()).max().unwrap_or(0);
    (0..longest)
        .filter_map(|t| {
            let xs: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.distances_px.get(t).copied())
                .filter(|d| d.is_finite())
                .collect();
            if xs.is_empty() {
                return None;
            }
            let n = xs.len() as f64;
            let mean = xs.iter().sum::<f64>() / n;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            Some(StepStat {
                step: t + 1,
                mean_px: mean,
                std_px: var.sqrt(),
                n: xs.len(),
            })
        })
        .collect()
}

/// Knot-tying success per method over the runs that checked for a knot.
pub fn knot_table(methods: &[Method<'_>], outcomes: &[RunOutcome], demos: &[Demonstration]) -> Vec<KnotResult> {
    (0..methods.len())
        .map(|m| {
            let trials: Vec<&RunOutcome> = outcomes
                .iter()
                .filter(|o| o.spec.method == m && demos[o.spec.demo].shape == Shape::OverhandKnot)
                .collect();
            KnotResult {
                method: methods[m].name.clone(),
                trials: trials.len(),
                successes: trials.iter().filter(|o| o.knotted() == Some(true)).count(),
            }
        })
        .filter(|k| k.trials > 0)
        .collect()
}

/// Fig. 5's strip for one finished run.
pub fn execution_strip(
    demo: &Demonstration,
    method: &str,
    run: &ImitationRun,
    calibration: &CameraCalibration,
) -> ExecutionStrip {
    ExecutionStrip {
        shape: demo.shape.name().to_owned(),
        method: method.to_owned(),
        image_size: demo.image_size,
        demo_images: demo.images.clone(),
        robot_images: run.images.clone(),
        actions: run.actions.iter().map(|a| drawn(a, calibration)).collect(),
    }
}

/// An action's pick and drop points in image pixels.
pub fn drawn(action: &Action, calibration: &CameraCalibration) -> DrawnAction {
    let pick = action.pick();
    let p = calibration.to_table(pick);
    let q = TablePoint {
        x: p.x + action.length_m() * action.theta().cos(),
        y: p.y + action.length_m() * action.theta().sin(),
    };
    let drop: PixelPoint = calibration.to_pixel(q);
    DrawnAction { pick, drop }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(d: &[f64]) -> RunRecord {
        RunRecord {
            demo: "d".into(),
            repeat: 0,
            distances_px: d.to_vec(),
            snapped_steps: 0,
            knotted: None,
        }
    }

    fn demo(shape: Shape, seed: u64) -> Demonstration {
        Demonstration {
            id: format!("{shape}-{seed}"),
            shape,
            seed,
            image_size: ropeline_schemas::ImageSize::new(2, 2),
            images: Vec::new(),
            states: Vec::new(),
            actions: Vec::new(),
            target: Vec::new(),
        }
    }

    #[test]
    fn knot_trials_are_spread_over_the_knot_demonstrations() {
        let demos = [
            demo(Shape::L, 1),
            demo(Shape::OverhandKnot, 1),
            demo(Shape::OverhandKnot, 2),
        ];
        let cfg = EvalConfig {
            repeats: 3,
            knot_trials: 5,
            ..EvalConfig::default()
        };
        let specs = plan_runs(&demos, 2, &cfg);
        let count = |d: usize, m: usize| specs.iter().filter(|s| s.demo == d && s.method == m).count();
        for m in 0..2 {
            assert_eq!(count(0, m), 3);
            assert_eq!(count(1, m) + count(2, m), 5, "every method gets all its knot trials");
            assert_eq!((count(1, m), count(2, m)), (3, 2));
        }
        let distinct: std::collections::HashSet<_> = specs.iter().collect();
        assert_eq!(distinct.len(), specs.len());
        // Methods share their starts: the seed depends on the demonstration and repeat only.
        assert_eq!(start_seed(&demos[0], 1), start_seed(&demos[0], 1));
        assert_ne!(start_seed(&demos[0], 1), start_seed(&demos[0], 2));
    }

    #[test]
    fn a_failed_run_is_reported_with_its_error_not_dropped() {
        let demos = [demo(Shape::L, 1)];
        let policy = crate::imitate::ReplayPolicy::new(Vec::new());
        let methods = [Method {
            name: "replay".into(),
            policy: &policy,
            goal: GoalMode::EachStep,
        }];
        let ok = ImitationRun {
            actions: Vec::new(),
            snapped: vec![false],
            images: Vec::new(),
            distances_px: vec![3.0],
            final_state: None,
        };
        let spec = |repeat| RunSpec {
            demo: 0,
            method: 0,
            repeat,
        };
        let outcomes = [
            RunOutcome {
                spec: spec(0),
                result: Ok(ok),
            },
            RunOutcome {
                spec: spec(1),
                result: Err("robot gone".into()),
            },
        ];
        let shapes = summarise(&demos, &methods, &outcomes);
        let curve = &shapes[0].curves[0];
        assert_eq!(curve.runs.len(), 1);
        assert_eq!(curve.steps[0].n, 1);
        assert_eq!(curve.failed.len(), 1);
        assert_eq!(
            (curve.failed[0].repeat, curve.failed[0].error.as_str()),
            (1, "robot gone")
        );
    }

    #[test]
    fn step_stats_average_the_runs_that_reach_each_step() {
        let stats = step_stats(&[record(&[2.0, 4.0]), record(&[4.0]), record(&[f64::NAN, 8.0])]);
        assert_eq!(stats.len(), 2);
        assert_eq!((stats[0].step, stats[0].n), (1, 2));
        assert!((stats[0].mean_px - 3.0).abs() < 1e-12 && (stats[0].std_px - 1.0).abs() < 1e-12);
        assert_eq!((stats[1].step, stats[1].n), (2, 2));
        assert!((stats[1].mean_px - 6.0).abs() < 1e-12 && (stats[1].std_px - 2.0).abs() < 1e-12);
        assert!(step_stats(&[]).is_empty());
    }
}
