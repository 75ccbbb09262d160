//! The paper's evaluation protocol (Section V): every method imitates every demonstration a
//! number of times, each repeat from a slightly different start (as a person never resets a rope
//! twice the same way), and the runs are summarised as distance-versus-step curves (mean and
//! standard deviation, Fig. 4) and knot-tying success (Fig. 6).
//!
//! Runs go out to several robot nodes at once (one [`RobotClient`] per worker thread), because a
//! run is dominated by segmentation and TPS-RPM work on its own core; the order of the results
//! does not depend on which worker ran what. A failed run is kept as a failure with its message
//! and the rest of the evaluation goes on.

use std::sync::atomic::{AtomicUsize, Ordering};

use ropeline_collect::RobotClient;
use ropeline_schemas::policy::Policy;
use ropeline_schemas::{Action, CameraCalibration, PixelPoint, TablePoint};
use serde::{Deserialize, Serialize};

use ropeline_sim::RopeState;

use crate::demonstrator::{Demonstration, Shape, perturb_state};
use crate::imitate::{Actor, Ceiling, GoalMode, ImitateConfig, ImitateError, ImitationRun, imitate};
use crate::knot::has_overhand_knot;
use crate::results::{
    DrawnAction, ExecutionStrip, MethodCurve, RunFailure, RunRecord, ShapeResult, StepStat, StepStatMm, mean_std,
};

/// One of the compared methods, or a ceiling, and what it is shown.
pub struct Method<'a> {
    /// The name in the report (`inverse_model`, `no_imitation`, `oracle`, …).
    pub name: String,
    pub actor: MethodActor<'a>,
    pub goal: GoalMode,
}

/// What chooses a run's actions.
#[derive(Clone, Copy)]
pub enum MethodActor<'a> {
    /// A method: sees images only.
    Policy(&'a (dyn Policy + Sync)),
    /// A ceiling: may use the demonstration's actions or the true state.
    Ceiling(&'a (dyn Ceiling + Sync)),
}

impl<'a> Method<'a> {
    /// A method imitating step by step.
    pub fn policy(name: &str, policy: &'a (dyn Policy + Sync), goal: GoalMode) -> Self {
        Self {
            name: name.to_owned(),
            actor: MethodActor::Policy(policy),
            goal,
        }
    }

    /// A ceiling, under its own name.
    pub fn ceiling(ceiling: &'a (dyn Ceiling + Sync)) -> Self {
        Self {
            name: ceiling.name().to_owned(),
            actor: MethodActor::Ceiling(ceiling),
            goal: GoalMode::EachStep,
        }
    }

    pub fn is_ceiling(&self) -> bool {
        matches!(self.actor, MethodActor::Ceiling(_))
    }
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
    /// Whether the run ended with an overhand knot by the verdict (only runs that asked for the true
    /// state; the pull check is in the knot trials' records).
    pub fn knotted(&self) -> Option<bool> {
        let run = self.result.as_ref().ok()?;
        run.final_state().map(has_overhand_knot)
    }
}

/// The runs for `demos` × `methods`: `repeats` per shape demonstration, and the knot trials
/// spread evenly over the knot demonstrations (earlier demonstrations take the remainder).
pub fn plan_runs(demos: &[Demonstration], methods: usize, cfg: &EvalConfig) -> Vec<RunSpec> {
    let knot_demos = demos.iter().filter(|d| d.shape.is_knot()).count();
    let mut knot_seen = 0;
    let mut specs = Vec::new();
    for (demo, d) in demos.iter().enumerate() {
        let repeats = if d.shape.is_knot() {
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

/// Runs `specs` on the robots, one worker per robot, handing each finished (or failed) run to
/// `on_done(outcome, finished, total)` on the worker that ran it, in whatever order they end:
/// the caller keeps them (the evaluation's journal) and reads them back in plan order.
pub fn run_all(
    robots: &mut [RobotClient],
    demos: &[Demonstration],
    methods: &[Method<'_>],
    specs: &[RunSpec],
    cfg: &EvalConfig,
    on_done: &(dyn Fn(RunOutcome, usize, usize) + Sync),
) {
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for robot in robots.iter_mut() {
            scope.spawn(|| {
                while let Some(&spec) = specs.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let result = run_one(robot, demos, methods, spec, cfg).map_err(|e| e.to_string());
                    on_done(
                        RunOutcome { spec, result },
                        finished.fetch_add(1, Ordering::Relaxed) + 1,
                        specs.len(),
                    );
                }
            });
        }
    });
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
    let mut images: Vec<_> = demo.images.iter().map(|rgb| (demo.image_size, rgb.clone())).collect();
    let mut imitate_cfg = cfg.imitate.clone();
    if let MethodActor::Ceiling(ceiling) = method.actor {
        // A ceiling with more steps than the demonstration aims at its last image beyond it.
        let steps = ceiling.steps(demo);
        if let Some(last) = images.last().cloned() {
            images.resize(steps + 1, last);
        }
        imitate_cfg.steps = Some(steps);
    }
    imitate_cfg.goal = method.goal;
    // Every demonstration here is simulated: the true states give the millimetre distances, the
    // knot check and the oracle's plans.
    imitate_cfg.true_states = true;
    let actor = match method.actor {
        MethodActor::Policy(policy) => Actor::Policy(policy),
        MethodActor::Ceiling(ceiling) => Actor::Ceiling(ceiling, demo),
    };
    imitate(robot, &images, Some(&start), actor, &imitate_cfg)
}

/// Mean distance between the segment centres of two rope states, millimetres (segments are
/// counted from the clamp, so they correspond); NaN when either state has no segments.
pub fn segment_distance_mm(a: &RopeState, b: &RopeState) -> f64 {
    let n = a.segments.len().min(b.segments.len());
    if n == 0 {
        return f64::NAN;
    }
    let sum: f64 = a.segments.iter().zip(&b.segments).map(|(p, q)| p.distance(q)).sum();
    1000.0 * sum / n as f64
}

/// The true-state distance after each step of `run` to the demonstration's state at that step.
/// Steps past the demonstration's last state (a ceiling's longer budget) compare with that state.
fn distances_mm(run: &ImitationRun, demo: &Demonstration) -> Vec<f64> {
    let Some(last) = demo.states.len().checked_sub(1) else {
        return Vec::new();
    };
    run.states
        .iter()
        .enumerate()
        .skip(1)
        .map(|(t, got)| segment_distance_mm(got, &demo.states[t.min(last)]))
        .collect()
}

/// The per-shape curves, in the order shapes first appear in `demos`, the tuning demonstrations of
/// a shape first and its held-out ones in an entry of their own; knot demonstrations are included
/// (their distances are the imitation metric too).
pub fn summarise(demos: &[Demonstration], methods: &[Method<'_>], outcomes: &[RunOutcome]) -> Vec<ShapeResult> {
    let mut groups: Vec<(Shape, bool)> = Vec::new();
    for d in demos {
        if !groups.contains(&(d.shape, false)) {
            groups.push((d.shape, false));
        }
    }
    for d in demos.iter().filter(|d| d.held_out()) {
        let at = groups
            .iter()
            .position(|g| *g == (d.shape, false))
            .map_or(groups.len(), |i| i + 1);
        if !groups.contains(&(d.shape, true)) {
            groups.insert(at, (d.shape, true));
        }
    }
    groups
        .into_iter()
        .map(|group| {
            let (shape, held_out) = group;
            let ids: Vec<String> = demos
                .iter()
                .filter(|d| d.shape == shape && d.held_out() == held_out)
                .map(|d| d.id.clone())
                .collect();
            ShapeResult {
                shape: shape.name().to_owned(),
                curves: (0..methods.len())
                    .map(|m| curve(demos, methods, outcomes, group, m))
                    .collect(),
                demos: ids,
                held_out,
            }
        })
        .filter(|r| !r.demos.is_empty())
        .collect()
}

fn curve(
    demos: &[Demonstration],
    methods: &[Method<'_>],
    outcomes: &[RunOutcome],
    (shape, held_out): (Shape, bool),
    m: usize,
) -> MethodCurve {
    let in_group = |o: &&RunOutcome| {
        let d = &demos[o.spec.demo];
        o.spec.method == m && d.shape == shape && d.held_out() == held_out
    };
    let mine: Vec<&RunOutcome> = outcomes.iter().filter(in_group).collect();
    let runs: Vec<RunRecord> = mine
        .iter()
        .filter_map(|o| {
            let run = o.result.as_ref().ok()?;
            let demo = &demos[o.spec.demo];
            Some(RunRecord {
                demo: demo.id.clone(),
                repeat: o.spec.repeat,
                distances_px: run.distances_px.clone(),
                distances_mm: distances_mm(run, demo),
                snapped_steps: run.snapped.iter().filter(|&&s| s).count(),
                knotted: if shape.is_knot() { o.knotted() } else { None },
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
        steps_mm: step_stats_mm(&runs),
        runs,
        failed,
        ceiling: methods[m].is_ceiling(),
    }
}

/// [`mean_std`] of the finite values, `None` when there is none.
fn finite_mean_std(xs: &[f64]) -> Option<(f64, f64, usize)> {
    let (mean, std, n) = mean_std(xs.iter().copied());
    (n > 0).then_some((mean, std, n))
}

/// [`step_stats`] of the true-state distances.
pub fn step_stats_mm(runs: &[RunRecord]) -> Vec<StepStatMm> {
    let longest = runs.iter().map(|r| r.distances_mm.len()).max().unwrap_or(0);
    (0..longest)
        .filter_map(|t| {
            let xs: Vec<f64> = runs.iter().filter_map(|r| r.distances_mm.get(t).copied()).collect();
            let (mean, std, n) = finite_mean_std(&xs)?;
            Some(StepStatMm {
                step: t + 1,
                mean_mm: mean,
                std_mm: std,
                n,
            })
        })
        .collect()
}

/// Mean and population standard deviation of each step's distance over the runs reaching it;
/// non-finite distances are left out of that step.
pub fn step_stats(runs: &[RunRecord]) -> Vec<StepStat> {
    let longest = runs.iter().map(|r| r.distances_px.len()).max().unwrap_or(0);
    (0..longest)
        .filter_map(|t| {
            let xs: Vec<f64> = runs.iter().filter_map(|r| r.distances_px.get(t).copied()).collect();
            let (mean, std, n) = finite_mean_std(&xs)?;
            Some(StepStat {
                step: t + 1,
                mean_px: mean,
                std_px: std,
                n,
            })
        })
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
            distances_mm: Vec::new(),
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
        let methods = [Method::policy("replay", &policy, GoalMode::EachStep)];
        let ok = ImitationRun {
            actions: Vec::new(),
            snapped: vec![false],
            images: Vec::new(),
            distances_px: vec![3.0],
            states: Vec::new(),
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

    fn finished(demo: usize, method: usize, d: f64) -> RunOutcome {
        RunOutcome {
            spec: RunSpec {
                demo,
                method,
                repeat: 0,
            },
            result: Ok(ImitationRun {
                actions: Vec::new(),
                snapped: vec![false],
                images: Vec::new(),
                distances_px: vec![d],
                states: Vec::new(),
            }),
        }
    }

    #[test]
    fn held_out_demonstrations_are_summarised_apart_and_ceilings_marked() {
        let demos = [
            demo(Shape::L, 1),
            demo(Shape::L, 2),
            demo(Shape::L, 3),
            demo(Shape::OverhandKnot, 4),
        ];
        let policy = crate::imitate::ReplayPolicy::new(Vec::new());
        let methods = [
            Method::policy("m", &policy, GoalMode::EachStep),
            Method::ceiling(&crate::ceilings::Replay),
        ];
        let outcomes: Vec<RunOutcome> = (0..demos.len())
            .flat_map(|d| (0..2).map(move |m| finished(d, m, (10 * d + m) as f64)))
            .collect();
        let shapes = summarise(&demos, &methods, &outcomes);
        let groups: Vec<(&str, bool, usize)> = shapes
            .iter()
            .map(|s| (s.shape.as_str(), s.held_out, s.demos.len()))
            .collect();
        assert_eq!(groups, [("L", false, 2), ("L", true, 1), ("overhand_knot", true, 1)]);
        // The tuning L's method curve averages demos 0 and 1 (distances 0 and 10).
        assert_eq!(shapes[0].curves[0].steps[0].mean_px, 5.0);
        assert_eq!(shapes[1].curves[1].steps[0].mean_px, 21.0);
        assert!(!shapes[0].curves[0].ceiling && shapes[0].curves[1].ceiling);
        let records = crate::knot_trials::judge_knot_trials(
            &methods,
            &outcomes,
            &demos,
            &ropeline_sim::SimConfig::default(),
            &crate::knot::PullConfig::default(),
        );
        assert_eq!(records.len(), 2, "one knot trial per method");
        assert!(
            records.iter().all(|r| r.error.is_some() && !r.tied),
            "no true state: {records:?}"
        );
        let knot = crate::knot_trials::knot_table(&methods, &records);
        assert_eq!(knot.len(), 2);
        assert_eq!((knot[1].trials, knot[1].held_out_trials, knot[1].ceiling), (1, 1, true));
        assert_eq!(
            knot[1].interval95,
            Some(crate::results::wilson95(0, 1).into()),
            "the interval goes into report.json"
        );
    }

    #[test]
    fn segment_distances_are_millimetres_over_corresponding_segments() {
        let rope = |dx: f64| RopeState {
            segments: (0..4)
                .map(|i| ropeline_sim::SegmentPose {
                    x: 0.025 * i as f64 + if i > 0 { dx } else { 0.0 },
                    y: 0.0,
                    z: 0.0065,
                    orientation: None,
                })
                .collect(),
            radius_m: 0.0065,
            segment_length_m: 0.025,
        };
        // Three of four segments 4 mm off: 3 mm on average.
        assert!((segment_distance_mm(&rope(0.0), &rope(0.004)) - 3.0).abs() < 1e-9);
        assert!(
            segment_distance_mm(
                &rope(0.0),
                &RopeState {
                    segments: Vec::new(),
                    ..rope(0.0)
                }
            )
            .is_nan()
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
