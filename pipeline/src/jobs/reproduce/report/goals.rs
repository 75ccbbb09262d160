//! The full run's goals (the time, the distances of the four methods, the knot), each decided
//! from the scores and the stages, with why a missed one was missed where a ceiling says.

use std::fmt::Write as _;

use super::records::{FinalDistance, GoalCheck, MethodScores, StageRecord};

/// The time goal: the whole run on a 2-core machine.
const GOAL_HOURS: f64 = 4.0;
/// The knot goal's share of the trials (20 of 50).
const GOAL_KNOT_SHARE: f64 = 0.4;
/// The four methods the distance goal compares (the learned model with imitation first).
const FOUR_METHODS: [&str; 4] = ["inverse_model", "no_imitation", "nearest_neighbour", "tps_rpm"];

/// The goals of the full run: the time, the distances of the four methods, the knot.
pub(super) fn goals(methods: &[MethodScores], stages: &[StageRecord]) -> Vec<GoalCheck> {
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
