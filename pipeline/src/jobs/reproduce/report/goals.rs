//! The full run's goals (the time, the distances of the four methods, the knot), each decided
//! from the scores and the stages, with why a missed one was missed where a ceiling says.

use std::fmt::Write as _;

use super::records::{FinalDistance, GoalCheck, MethodScores, StageRecord};

/// The time goal: the whole run on a 2-core machine.
const GOAL_HOURS: f64 = 4.0;
/// The knot goal's share of the trials (20 of 50).
const GOAL_KNOT_SHARE: f64 = 0.4;
/// Each family's learned model with imitation, the same model without, and the ceiling that says
/// what a perfect model of its action space reaches in closed loop (the paper family's classes
/// first). The spatial family's ceiling is named by its action space, so it is passed in.
pub(super) struct Learned<'a> {
    pub with_imitation: &'a str,
    pub without: &'a str,
    pub ceiling: &'a str,
}

/// The paper family's learned methods and its classes' closed-loop ceiling.
pub(super) const PAPER: Learned<'static> = Learned {
    with_imitation: "inverse_model",
    without: "no_imitation",
    ceiling: "discretised_oracle",
};

/// The baselines every learned model is compared with on the distance goal.
const BASELINES: [&str; 2] = ["nearest_neighbour", "tps_rpm"];

/// The goals of the full run: the time, the distances of the four methods, the knot; the
/// distance and knot goals are met when one family's learned model meets them.
pub(super) fn goals(methods: &[MethodScores], stages: &[StageRecord], families: &[Learned]) -> Vec<GoalCheck> {
    vec![
        time_goal(stages),
        distance_goal(methods, families),
        knot_goal(methods, families),
    ]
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

fn distance_goal(methods: &[MethodScores], families: &[Learned]) -> GoalCheck {
    let goal = "a learned model with imitation closer to the demonstrations than the same model without \
                imitation, the nearest neighbour and TPS-RPM on L, S and W, in px and in mm"
        .to_owned();
    let judged: Vec<(bool, String)> = families.iter().filter_map(|f| distances_of_one(methods, f)).collect();
    if judged.is_empty() {
        return GoalCheck {
            goal,
            met: None,
            sentence: "the evaluation has no learned model with imitation on L, S or W".into(),
        };
    }
    let met = judged.iter().any(|(met, _)| *met);
    GoalCheck {
        goal,
        met: Some(met),
        sentence: judged.into_iter().map(|(_, s)| s).collect::<Vec<_>>().join("; "),
    }
}

/// Whether one family's model meets the distance goal, and a sentence; `None` when the
/// evaluation has neither the model nor any of the shapes.
fn distances_of_one(methods: &[MethodScores], family: &Learned) -> Option<(bool, String)> {
    let find = |m: &str| methods.iter().find(|s| s.method == m);
    let model = find(family.with_imitation)?;
    let rivals: Vec<&str> = std::iter::once(family.without).chain(BASELINES).collect();
    let mut checked = 0;
    let mut misses = Vec::new();
    for shape in ["L", "S", "W"] {
        let at = |m: &MethodScores| m.shapes.iter().find(|d| d.shape == shape).cloned();
        let Some(own) = at(model) else { continue };
        for unit in ["px", "mm"] {
            let of = |d: &FinalDistance| if unit == "px" { d.mean_px } else { d.mean_mm };
            checked += 1;
            let best_other = rivals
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
    if checked == 0 {
        return None;
    }
    let met = misses.is_empty();
    let name = family.with_imitation;
    Some(if met {
        (met, format!("{name}: met on all {checked} shape-and-measure pairs"))
    } else {
        (
            met,
            format!(
                "{name}: missed on {} of {checked} shape-and-measure pairs ({})",
                misses.len(),
                misses.join("; ")
            ),
        )
    })
}

fn knot_goal(methods: &[MethodScores], families: &[Learned]) -> GoalCheck {
    let goal = "a learned model with imitation ties the knot in at least 20 of 50 trials, more often than the same \
                model without imitation"
        .to_owned();
    let judged: Vec<(bool, String)> = families.iter().filter_map(|f| knots_of_one(methods, f)).collect();
    if judged.is_empty() {
        return GoalCheck {
            goal,
            met: None,
            sentence: "the evaluation ran no knot trials for a learned model with and without imitation".into(),
        };
    }
    GoalCheck {
        goal,
        met: Some(judged.iter().any(|(met, _)| *met)),
        sentence: judged.into_iter().map(|(_, s)| s).collect::<Vec<_>>().join("; "),
    }
}

/// Whether one family's model meets the knot goal, with its closed-loop ceiling (or, where that
/// was not measured, the open-loop discretised replay) and whether the goal lies above it.
fn knots_of_one(methods: &[MethodScores], family: &Learned) -> Option<(bool, String)> {
    let knot = |m: &str| methods.iter().find(|s| s.method == m).and_then(|s| s.knot.clone());
    let (with, without) = (knot(family.with_imitation)?, knot(family.without)?);
    let needed = (GOAL_KNOT_SHARE * with.trials as f64).ceil() as usize;
    let met = with.successes >= needed && with.successes > without.successes;
    let mut sentence = format!(
        "{}: {} ({}/{} with imitation, {}/{} without; {needed} needed)",
        family.with_imitation,
        if met { "met" } else { "missed" },
        with.successes,
        with.trials,
        without.successes,
        without.trials
    );
    let ceiling = knot(family.ceiling)
        .map(|k| (family.ceiling, k))
        .or_else(|| knot("discretised_replay").map(|k| ("discretised_replay", k)));
    if let Some((name, ceiling)) = ceiling {
        let _ = write!(
            sentence,
            "; a perfect model of its action space ({name}) ties {}/{} (95 % CI {:.0}–{:.0} %)",
            ceiling.successes,
            ceiling.trials,
            100.0 * ceiling.interval95[0],
            100.0 * ceiling.interval95[1]
        );
        if !met && (ceiling.interval95[1] * ceiling.trials as f64) < needed as f64 {
            sentence.push_str(", so the goal is above what this action space allows, whatever the data");
        }
    }
    Some((met, sentence))
}
