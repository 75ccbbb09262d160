//! The run's report: the learning curve (validation accuracy and imitation distances against data
//! size), the paper's Fig. 6 beside ours, random against active collection at equal size, and each
//! stage's wall time and data volume. `results` depends only on what the stages computed, so an
//! interrupted and resumed run reports the same results as an uninterrupted one; `stages` holds the
//! wall times.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use ropeline_eval::results::{EvalResults, FinalStat, wilson95};
use serde::{Deserialize, Serialize};

use super::models::{TrainedModel, active_name};
use super::plan::Plan;
use super::stage::{Marker, Stages};

pub const REPORT_FILE: &str = "report.json";
const HTML_FILE: &str = "report.html";
const FIGURE_FILE: &str = "learning_curve.png";

/// 1.96: the two-sided 95 % normal quantile.
const Z95: f64 = 1.959_963_984_540_054;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceReport {
    pub results: Results,
    pub stages: Vec<StageRecord>,
    /// The full run's goals, each decided from the results and stages, with why a missed
    /// one was missed where a ceiling says.
    pub goals: Vec<GoalCheck>,
}

/// One goal of the run and whether it was met.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalCheck {
    pub goal: String,
    /// `None` where the run holds nothing to decide it with.
    pub met: Option<bool>,
    pub sentence: String,
}

/// The time goal: the whole run on a 2-core machine.
const GOAL_HOURS: f64 = 4.0;
/// The knot goal's share of the trials (20 of 50).
const GOAL_KNOT_SHARE: f64 = 0.4;
/// The four methods the distance goal compares (the learned model with imitation first).
const FOUR_METHODS: [&str; 4] = ["inverse_model", "no_imitation", "nearest_neighbour", "tps_rpm"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    pub plan: Plan,
    /// Every model, by training data, with its validation accuracy and imitation scores.
    pub learning_curve: Vec<CurvePoint>,
    /// Every method and ceiling of the evaluation.
    pub methods: Vec<MethodScores>,
    pub paper_fig6: Vec<PaperRow>,
    pub random_vs_active: Comparison,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub model: TrainedModel,
    pub scores: MethodScores,
}

/// One method's final distances per shape and its knot result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodScores {
    pub method: String,
    pub ceiling: bool,
    pub shapes: Vec<FinalDistance>,
    pub knot: Option<KnotScore>,
}

/// Each run's distance after its own last step, over every demonstration of the shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalDistance {
    pub shape: String,
    pub runs: usize,
    pub mean_px: f64,
    pub std_px: f64,
    pub mean_mm: f64,
    pub std_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnotScore {
    pub successes: usize,
    pub trials: usize,
    pub interval95: [f64; 2],
    /// Of the successes, how many were pulled and how many of those held (the knot verdict's
    /// physical check; 0 in reports that predate it).
    #[serde(default)]
    pub pull_checked: usize,
    #[serde(default)]
    pub pull_held: usize,
}

/// A row of the paper's Fig. 6 and ours under the same condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperRow {
    pub condition: String,
    /// The paper's knot successes of 50, where it reported one.
    pub paper: Option<String>,
    pub method: String,
    pub ours: Option<KnotScore>,
}

/// The paper's open question: all-random against random plus active data at equal size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub random: String,
    pub active: String,
    /// Per shape and measure, active minus random (negative: active is closer), with a 95 % interval.
    pub differences: Vec<Difference>,
    pub sentence: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    pub measure: String,
    pub difference: f64,
    pub interval95: [f64; 2],
    /// The interval excludes zero.
    pub beyond_noise: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: String,
    pub wall_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since_first_start_s: Option<f64>,
    pub bytes: u64,
}

/// Builds and writes the report from the stages' results and the evaluation's `report.json`.
pub fn write(
    out: &Path,
    plan: &Plan,
    active: &TrainedModel,
    random_models: &[TrainedModel],
    eval_dir: &Path,
    stages: &Stages,
) -> Result<ReproduceReport> {
    let eval = read_eval(&eval_dir.join("report.json"))?;
    let methods: Vec<MethodScores> = eval.methods.iter().map(|m| scores(&eval, m)).collect();
    let by_name = |name: &str| methods.iter().find(|m| m.method == name).cloned();
    // Folders relative to `out`, so the report reads the same wherever the run lives.
    let relative = |m: &TrainedModel| TrainedModel {
        dir: Path::new(&m.dir)
            .strip_prefix(out)
            .map_or_else(|_| m.dir.clone(), |p| p.display().to_string()),
        ..m.clone()
    };
    let mut learning_curve: Vec<CurvePoint> = random_models
        .iter()
        .map(|m| CurvePoint {
            model: relative(m),
            scores: by_name(&m.name).unwrap_or_else(|| empty_scores(&m.name)),
        })
        .collect();
    learning_curve.push(CurvePoint {
        model: relative(active),
        scores: by_name("inverse_model").unwrap_or_else(|| empty_scores("inverse_model")),
    });
    let largest = random_models.last().map(|m| m.name.clone()).unwrap_or_default();
    let results = Results {
        plan: plan.clone(),
        paper_fig6: paper_fig6(plan, &methods, &largest),
        random_vs_active: compare(&methods, &largest, "inverse_model", &active_name(plan)),
        learning_curve,
        methods,
    };
    let stages = stage_records(stages)?;
    let report = ReproduceReport {
        goals: goals(&results.methods, &stages),
        results,
        stages,
    };
    ropeline_store::fsutil::write_atomic(&out.join(REPORT_FILE), &serde_json::to_vec_pretty(&report)?)?;
    ropeline_store::fsutil::write_atomic(&out.join(HTML_FILE), html(&report).as_bytes())?;
    ropeline_eval::report::learning_curve_figure(&out.join(FIGURE_FILE), &figure_points(&report.results))
        .with_context(|| format!("drawing {}", out.join(FIGURE_FILE).display()))?;
    Ok(report)
}

/// The goals of the full run: the time, the distances of the four methods, the knot.
fn goals(methods: &[MethodScores], stages: &[StageRecord]) -> Vec<GoalCheck> {
    vec![time_goal(stages), distance_goal(methods), knot_goal(methods)]
}

fn time_goal(stages: &[StageRecord]) -> GoalCheck {
    let hours = stages.iter().map(|s| s.wall_s).sum::<f64>() / 3600.0;
    let spanned = stages.iter().filter_map(|s| s.since_first_start_s).sum::<f64>() / 3600.0;
    let met = hours <= GOAL_HOURS;
    GoalCheck {
        goal: format!("the whole run in at most {GOAL_HOURS} hours on 2 cores"),
        met: Some(met),
        sentence: format!(
            "the stages' wall times sum to {hours:.1} h ({}; {spanned:.1} h from each stage's first start to its end, \
             across interruptions)",
            if met { "met" } else { "missed" }
        ),
    }
}

fn distance_goal(methods: &[MethodScores]) -> GoalCheck {
    let goal = "the learned model with imitation closest to the demonstrations of the four methods on L, S and W, \
                in px and in mm"
        .to_owned();
    let find = |m: &str| methods.iter().find(|s| s.method == m);
    let Some(model) = find(FOUR_METHODS[0]) else {
        return GoalCheck {
            goal,
            met: None,
            sentence: "the evaluation has no inverse_model".into(),
        };
    };
    let mut checked = 0;
    let mut misses = Vec::new();
    for shape in ["L", "S", "W"] {
        let at = |m: &MethodScores| m.shapes.iter().find(|d| d.shape == shape).cloned();
        let Some(own) = at(model) else { continue };
        for unit in ["px", "mm"] {
            let of = |d: &FinalDistance| if unit == "px" { d.mean_px } else { d.mean_mm };
            checked += 1;
            let best_other = FOUR_METHODS[1..]
                .iter()
                .filter_map(|m| find(m).and_then(at).map(|d| (*m, of(&d))))
                .filter(|(_, v)| v.is_finite())
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let mine = of(&own);
            if let Some((other, v)) = best_other
                && (mine.is_nan() || mine >= v)
            {
                misses.push(format!("{shape} {unit}: {other} {v:.1} against {mine:.1}"));
            }
        }
    }
    let met = checked > 0 && misses.is_empty();
    let sentence = if checked == 0 {
        "the evaluation has no L, S or W".to_owned()
    } else if met {
        format!("met on all {checked} shape-and-measure pairs")
    } else {
        format!(
            "missed on {} of {checked} shape-and-measure pairs ({})",
            misses.len(),
            misses.join("; ")
        )
    };
    GoalCheck {
        goal,
        met: (checked > 0).then_some(met),
        sentence,
    }
}

fn knot_goal(methods: &[MethodScores]) -> GoalCheck {
    let goal = "the learned model with imitation ties the knot in at least 20 of 50 trials, more often than without \
                imitation"
        .to_owned();
    let knot = |m: &str| methods.iter().find(|s| s.method == m).and_then(|s| s.knot.clone());
    let (Some(with), Some(without)) = (knot("inverse_model"), knot("no_imitation")) else {
        return GoalCheck {
            goal,
            met: None,
            sentence: "the evaluation ran no knot trials for inverse_model and no_imitation".into(),
        };
    };
    let needed = (GOAL_KNOT_SHARE * with.trials as f64).ceil() as usize;
    let met = with.successes >= needed && with.successes > without.successes;
    let mut sentence = format!(
        "{} ({}/{} with imitation, {}/{} without; {needed} needed)",
        if met { "met" } else { "missed" },
        with.successes,
        with.trials,
        without.successes,
        without.trials
    );
    // What a model whose classes were always right does says whether the goal was reachable.
    if let Some(ceiling) = knot("discretised_replay") {
        let _ = write!(
            sentence,
            "; a model whose classes are always right (the discretised-replay ceiling) ties {}/{} (95 % CI {:.0}–{:.0} %)",
            ceiling.successes,
            ceiling.trials,
            100.0 * ceiling.interval95[0],
            100.0 * ceiling.interval95[1]
        );
        if !met && (ceiling.interval95[1] * ceiling.trials as f64) < needed as f64 {
            sentence.push_str(
                ", so the goal is above what these action classes allow, whatever the data (finer picks and directions \
                 first: docs/evaluation.md, the class study)",
            );
        }
    }
    GoalCheck {
        goal,
        met: Some(met),
        sentence,
    }
}

fn read_eval(path: &Path) -> Result<EvalResults> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    serde_json::from_value(v["results"].clone())
        .with_context(|| format!("{} holds no evaluation results", path.display()))
}

fn empty_scores(method: &str) -> MethodScores {
    MethodScores {
        method: method.to_owned(),
        ceiling: false,
        shapes: Vec::new(),
        knot: None,
    }
}

/// The method's final distances, pooling a shape's tuning and held-out demonstrations.
fn final_distances(eval: &EvalResults, method: &str) -> Vec<FinalDistance> {
    let mut names: Vec<&str> = Vec::new();
    for s in &eval.shapes {
        if !names.contains(&s.shape.as_str()) {
            names.push(&s.shape);
        }
    }
    names
        .into_iter()
        .map(|shape| {
            let runs = eval
                .shapes
                .iter()
                .filter(|s| s.shape == shape)
                .flat_map(|s| s.curves.iter().filter(|c| c.method == method))
                .flat_map(|c| c.runs.iter());
            let stat = FinalStat::of_runs(runs).unwrap_or(FinalStat {
                mean_px: f64::NAN,
                std_px: f64::NAN,
                mean_mm: f64::NAN,
                std_mm: f64::NAN,
                n: 0,
            });
            FinalDistance {
                shape: shape.to_owned(),
                runs: stat.n,
                mean_px: stat.mean_px,
                std_px: stat.std_px,
                mean_mm: stat.mean_mm,
                std_mm: stat.std_mm,
            }
        })
        .collect()
}

fn scores(eval: &EvalResults, method: &str) -> MethodScores {
    let knot = eval.knot.iter().find(|k| k.method == method);
    MethodScores {
        method: method.to_owned(),
        ceiling: eval
            .shapes
            .iter()
            .flat_map(|s| &s.curves)
            .any(|c| c.method == method && c.ceiling)
            || knot.is_some_and(|k| k.ceiling),
        shapes: final_distances(eval, method),
        knot: knot.map(|k| {
            let (lo, hi) = wilson95(k.successes, k.trials);
            KnotScore {
                successes: k.successes,
                trials: k.trials,
                interval95: [lo, hi],
                pull_checked: k.pull_checked,
                pull_held: k.pull_held,
            }
        }),
    }
}

fn paper_fig6(plan: &Plan, methods: &[MethodScores], largest_random: &str) -> Vec<PaperRow> {
    let knot = |m: &str| methods.iter().find(|s| s.method == m).and_then(|s| s.knot.clone());
    let parent = format!("random_{}", plan.active_parent);
    let (p, a) = (plan.active_parent, plan.active_actions);
    vec![
        PaperRow {
            condition: format!("{p} random, with imitation"),
            paper: Some("6/50 (30K random)".into()),
            ours: knot(&parent),
            method: parent,
        },
        PaperRow {
            condition: format!("{p} random + {a} active, with imitation"),
            paper: Some("19/50 (30K + 30K active)".into()),
            method: "inverse_model".into(),
            ours: knot("inverse_model"),
        },
        PaperRow {
            condition: format!("{p} random + {a} active, without imitation"),
            paper: Some("11/50 (30K + 30K active)".into()),
            method: "no_imitation".into(),
            ours: knot("no_imitation"),
        },
        PaperRow {
            condition: format!("{} random, with imitation", plan.random_actions),
            paper: None,
            method: largest_random.to_owned(),
            ours: knot(largest_random),
        },
    ]
}

/// Active minus random for every shape (px and mm) and the knot, each with a 95 % interval:
/// Welch's normal interval for distances, Newcombe's hybrid score interval for knot rates.
fn compare(methods: &[MethodScores], random: &str, active: &str, active_label: &str) -> Comparison {
    let find = |m: &str| methods.iter().find(|s| s.method == m);
    let mut differences = Vec::new();
    let mut too_few = 0;
    if let (Some(r), Some(a)) = (find(random), find(active)) {
        for (rs, as_) in r.shapes.iter().zip(&a.shapes) {
            for (unit, (rm, rsd), (am, asd)) in [
                ("px", (rs.mean_px, rs.std_px), (as_.mean_px, as_.std_px)),
                ("mm", (rs.mean_mm, rs.std_mm), (as_.mean_mm, as_.std_mm)),
            ] {
                match mean_difference((rm, rsd, rs.runs), (am, asd, as_.runs)) {
                    Some(d) => differences.push(Difference {
                        measure: format!("{} final distance ({unit})", rs.shape),
                        ..d
                    }),
                    None => too_few += 1,
                }
            }
        }
        if let (Some(rk), Some(ak)) = (&r.knot, &a.knot) {
            differences.push(rate_difference(rk, ak));
        }
    }
    let mut sentence = verdict(&differences, random, active_label);
    if too_few > 0 && !differences.is_empty() {
        sentence.push_str(&format!(
            " {too_few} other measures had fewer than two runs a side, too few for an interval."
        ));
    }
    Comparison {
        random: random.to_owned(),
        active: active_label.to_owned(),
        differences,
        sentence,
    }
}

fn mean_difference((rm, rs, rn): (f64, f64, usize), (am, as_, an): (f64, f64, usize)) -> Option<Difference> {
    if rn < 2 || an < 2 || !(rm.is_finite() && am.is_finite()) {
        return None;
    }
    // Sample variances from the population ones the scores hold.
    let var = |s: f64, n: usize| s * s * n as f64 / (n as f64 - 1.0);
    let half = Z95 * (var(rs, rn) / rn as f64 + var(as_, an) / an as f64).sqrt();
    let d = am - rm;
    Some(Difference {
        measure: String::new(),
        difference: d,
        interval95: [d - half, d + half],
        beyond_noise: d - half > 0.0 || d + half < 0.0,
    })
}

fn rate_difference(random: &KnotScore, active: &KnotScore) -> Difference {
    let rate = |k: &KnotScore| k.successes as f64 / k.trials.max(1) as f64;
    let (p1, p2) = (rate(active), rate(random));
    let ([l1, u1], [l2, u2]) = (active.interval95, random.interval95);
    let d = p1 - p2;
    let lo = d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let hi = d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    Difference {
        measure: "knot success rate".into(),
        difference: d,
        interval95: [lo, hi],
        beyond_noise: lo > 0.0 || hi < 0.0,
    }
}

fn verdict(differences: &[Difference], random: &str, active: &str) -> String {
    if differences.is_empty() {
        return format!("{active} and {random} could not be compared: too few runs for an interval.");
    }
    let beyond: Vec<&Difference> = differences.iter().filter(|d| d.beyond_noise).collect();
    if beyond.is_empty() {
        return format!(
            "At equal size, no difference between {active} and {random} is larger than the noise: every \
             95 % interval of the {} differences contains zero.",
            differences.len()
        );
    }
    let described: Vec<String> = beyond
        .iter()
        .map(|d| {
            let better = if d.measure.starts_with("knot") {
                if d.difference > 0.0 { active } else { random }
            } else if d.difference < 0.0 {
                active
            } else {
                random
            };
            format!("{} ({better} better by {:.2})", d.measure, d.difference.abs())
        })
        .collect();
    format!(
        "At equal size, {} of {} differences between {active} and {random} are larger than the noise: {}.",
        beyond.len(),
        differences.len(),
        described.join("; ")
    )
}

fn stage_records(stages: &Stages) -> Result<Vec<StageRecord>> {
    let mut out = Vec::new();
    for name in stages.names() {
        if let Some(m) = stages.finished::<serde_json::Value>(name)? {
            let Marker {
                stage,
                wall_s,
                since_first_start_s,
                bytes,
                ..
            } = m;
            out.push(StageRecord {
                stage,
                wall_s,
                since_first_start_s,
                bytes,
            });
        }
    }
    Ok(out)
}

fn figure_points(results: &Results) -> Vec<ropeline_eval::report::LearningPoint> {
    results
        .learning_curve
        .iter()
        .map(|p| ropeline_eval::report::LearningPoint {
            label: p.model.name.clone(),
            interactions: p.model.random_interactions + p.model.active_interactions,
            active: p.model.active_interactions > 0,
            pick_within_one: p.model.val_accuracy.as_ref().map(|a| a.pick_within_one),
            final_px: p
                .scores
                .shapes
                .iter()
                .map(|s| (s.shape.clone(), s.mean_px, s.std_px))
                .collect(),
        })
        .collect()
}

fn fmt_knot(k: &Option<KnotScore>) -> String {
    match k {
        Some(k) => format!(
            "{}/{} [{:.2}, {:.2}] (held when pulled {}/{})",
            k.successes, k.trials, k.interval95[0], k.interval95[1], k.pull_held, k.pull_checked
        ),
        None => "—".into(),
    }
}

fn fmt_shapes(s: &MethodScores) -> String {
    s.shapes
        .iter()
        .map(|d| {
            format!(
                "{} {:.1}±{:.1} px / {:.0}±{:.0} mm (n={})",
                d.shape, d.mean_px, d.std_px, d.mean_mm, d.std_mm, d.runs
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The report's lines for a person.
pub fn lines(report: &ReproduceReport) -> Vec<String> {
    let r = &report.results;
    let mut out = vec![format!("reproduce at scale {} (1 = the paper's 60K):", r.plan.scale)];
    for p in &r.learning_curve {
        let acc = p
            .model
            .val_accuracy
            .as_ref()
            .map_or("—".into(), |a| format!("{:.1} %", 100.0 * a.pick_within_one));
        out.push(format!(
            "  {:<28} {:>6} train pairs  val pick ±1 {acc:>7}  knot {}  {}",
            p.model.name,
            p.model.train_pairs,
            fmt_knot(&p.scores.knot),
            fmt_shapes(&p.scores)
        ));
    }
    // The active model is `inverse_model` in the evaluation, already on the curve.
    let on_curve = |m: &str| m == "inverse_model" || r.learning_curve.iter().any(|p| p.model.name == m);
    for m in r.methods.iter().filter(|m| !on_curve(&m.method)) {
        out.push(format!(
            "  {:<28} knot {}  {}",
            m.method,
            fmt_knot(&m.knot),
            fmt_shapes(m)
        ));
    }
    out.push(format!("  {}", r.random_vs_active.sentence));
    out.push("goals:".into());
    for g in &report.goals {
        out.push(format!("  {}: {}", g.goal, g.sentence));
    }
    out
}

fn html(report: &ReproduceReport) -> String {
    let r = &report.results;
    let mut h = String::from(
        "<!doctype html><meta charset=utf-8><title>ropeline reproduce</title>\
         <style>body{font-family:sans-serif;max-width:70em;margin:2em auto}td,th{border:1px solid #ccc;padding:.3em .6em}\
         table{border-collapse:collapse;margin:1em 0}</style>",
    );
    let _ = write!(
        h,
        "<h1>The paper at scale 1/{}: {} random + {} active actions</h1>\
         <p>Evaluation: eval/report.html. Learning curve:</p><img src={FIGURE_FILE} alt='learning curve'>",
        r.plan.scale, r.plan.random_actions, r.plan.active_actions
    );
    h.push_str("<h2>Learning curve</h2><table><tr><th>model<th>train pairs<th>val pairs<th>val pick exact / ±1<th>knot<th>final distances</tr>");
    for p in &r.learning_curve {
        let acc = p.model.val_accuracy.as_ref().map_or("—".into(), |a| {
            format!("{:.1} % / {:.1} %", 100.0 * a.pick_exact, 100.0 * a.pick_within_one)
        });
        let _ = write!(
            h,
            "<tr><td>{}<td>{}<td>{}<td>{acc}<td>{}<td>{}</tr>",
            p.model.name,
            p.model.train_pairs,
            p.model.val_pairs,
            fmt_knot(&p.scores.knot),
            fmt_shapes(&p.scores)
        );
    }
    h.push_str(
        "</table><h2>Every method and ceiling</h2><table><tr><th>method<th>ceiling<th>knot<th>final distances</tr>",
    );
    for m in &r.methods {
        let _ = write!(
            h,
            "<tr><td>{}<td>{}<td>{}<td>{}</tr>",
            m.method,
            if m.ceiling { "yes" } else { "" },
            fmt_knot(&m.knot),
            fmt_shapes(m)
        );
    }
    h.push_str("</table><h2>Fig. 6: knot tying</h2><table><tr><th>condition<th>paper<th>ours</tr>");
    for row in &r.paper_fig6 {
        let _ = write!(
            h,
            "<tr><td>{}<td>{}<td>{}</tr>",
            row.condition,
            row.paper.as_deref().unwrap_or("not run"),
            fmt_knot(&row.ours)
        );
    }
    let _ = write!(
        h,
        "</table><h2>Random against active at equal size</h2><p>{}</p><table><tr><th>measure<th>active − random<th>95 % interval</tr>",
        r.random_vs_active.sentence
    );
    for d in &r.random_vs_active.differences {
        let _ = write!(
            h,
            "<tr><td>{}<td>{:.3}<td>[{:.3}, {:.3}]</tr>",
            d.measure, d.difference, d.interval95[0], d.interval95[1]
        );
    }
    h.push_str(
        "</table><h2>Stages</h2><table><tr><th>stage<th>wall time (finishing run)<th>first start to end<th>on disk</tr>",
    );
    for s in &report.stages {
        let since = s.since_first_start_s.map_or("—".into(), |t| format!("{t:.0} s"));
        let _ = write!(
            h,
            "<tr><td>{}<td>{:.0} s<td>{since}<td>{:.1} MB</tr>",
            s.stage,
            s.wall_s,
            s.bytes as f64 / 1e6
        );
    }
    h.push_str("</table><h2>Goals</h2><table><tr><th>goal<th>met<th>what the run shows</tr>");
    for g in &report.goals {
        let met = match g.met {
            Some(true) => "yes",
            Some(false) => "no",
            None => "—",
        };
        let _ = write!(h, "<tr><td>{}<td>{met}<td>{}</tr>", g.goal, g.sentence);
    }
    h.push_str("</table>");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knot(successes: usize, trials: usize) -> KnotScore {
        let (lo, hi) = wilson95(successes, trials);
        KnotScore {
            successes,
            trials,
            interval95: [lo, hi],
            pull_checked: successes,
            pull_held: successes,
        }
    }

    #[test]
    fn differences_beyond_the_noise_are_named_and_the_rest_are_not() {
        // Active 5 ± 1 px against random 10 ± 1 px over 10 runs each: far outside the noise.
        let d = mean_difference((10.0, 1.0, 10), (5.0, 1.0, 10)).unwrap();
        assert!((d.difference + 5.0).abs() < 1e-12);
        assert!(d.beyond_noise && d.interval95[1] < 0.0, "{d:?}");
        // One run a side gives no interval.
        assert!(mean_difference((10.0, 0.0, 1), (5.0, 0.0, 1)).is_none());
        // The paper's 19/50 with active data against 6/50 without is beyond the noise; 11/50
        // against 6/50 is not.
        assert!(rate_difference(&knot(6, 50), &knot(19, 50)).beyond_noise);
        let close = rate_difference(&knot(6, 50), &knot(11, 50));
        assert!(!close.beyond_noise && close.interval95[0] < 0.0 && close.interval95[1] > 0.0);

        let named = Difference {
            measure: "L final distance (px)".into(),
            ..d
        };
        let sentence = verdict(&[named, close], "random_60000", "random_30000_active_30000");
        assert!(
            sentence.contains("1 of 2") && sentence.contains("random_30000_active_30000 better by 5.00"),
            "{sentence}"
        );
        let none = verdict(&[rate_difference(&knot(6, 50), &knot(11, 50))], "r", "a");
        assert!(none.contains("no difference"), "{none}");
    }

    fn method(name: &str, l_px: f64, l_mm: f64, knot_of_50: Option<usize>) -> MethodScores {
        MethodScores {
            method: name.into(),
            ceiling: name.contains("replay"),
            shapes: vec![FinalDistance {
                shape: "L".into(),
                runs: 10,
                mean_px: l_px,
                std_px: 1.0,
                mean_mm: l_mm,
                std_mm: 1.0,
            }],
            knot: knot_of_50.map(|k| knot(k, 50)),
        }
    }

    #[test]
    fn goals_are_decided_from_the_scores_and_a_ceiling_below_the_knot_goal_says_so() {
        let stage = |wall_s| StageRecord {
            stage: "s".into(),
            wall_s,
            since_first_start_s: Some(2.0 * wall_s),
            bytes: 0,
        };
        let mut methods = vec![
            method("inverse_model", 8.0, 30.0, Some(21)),
            method("no_imitation", 9.0, 31.0, Some(11)),
            method("nearest_neighbour", 12.0, 40.0, None),
            method("tps_rpm", 10.0, 29.0, Some(1)),
            method("discretised_replay", 5.0, 10.0, Some(8)),
        ];
        let goals = goals(&methods, &[stage(3600.0), stage(7200.0)]);
        assert_eq!(goals[0].met, Some(true), "{}", goals[0].sentence);
        assert!(goals[0].sentence.contains("3.0 h") && goals[0].sentence.contains("6.0 h"));
        // Closest in px, not in mm (TPS-RPM 29 against 30); the ceiling is not one of the four.
        assert_eq!(goals[1].met, Some(false));
        assert!(goals[1].sentence.contains("1 of 2") && goals[1].sentence.contains("L mm: tps_rpm 29.0 against 30.0"));
        // 21/50 with imitation, 11/50 without: met, and the ceiling's 8/50 is named.
        assert_eq!(goals[2].met, Some(true), "{}", goals[2].sentence);
        assert!(goals[2].sentence.contains("ties 8/50"), "{}", goals[2].sentence);
        assert!(!goals[2].sentence.contains("above what"), "{}", goals[2].sentence);

        methods[0] = method("inverse_model", 8.0, 28.0, Some(3));
        let goals = super::goals(&methods, &[stage(20_000.0)]);
        assert_eq!(goals[0].met, Some(false));
        assert_eq!(goals[1].met, Some(true), "{}", goals[1].sentence);
        assert_eq!(goals[2].met, Some(false));
        // 8/50's interval tops out under 20/50: the goal is out of these classes' reach.
        assert!(
            goals[2].sentence.contains("above what these action classes allow"),
            "{}",
            goals[2].sentence
        );
        // Without the knot trials, nothing decides the knot goal.
        let none = super::goals(&methods[2..4], &[]);
        assert_eq!((none[1].met, none[2].met), (None, None));
    }
}
