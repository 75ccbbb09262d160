//! Random against active collection at equal size: active minus random for every shape (px and
//! mm) and the knot, each with a 95 % interval, and the sentence that says which differences are
//! beyond the noise.

use ropeline_eval::results::Z95;

use super::records::{Comparison, Difference, KnotScore, MethodScores};

/// Active minus random for every shape (px and mm) and the knot, each with a 95 % interval:
/// Welch's normal interval for distances, Newcombe's hybrid score interval for knot rates.
pub(super) fn compare(methods: &[MethodScores], random: &str, active: &str, active_label: &str) -> Comparison {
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

pub(super) fn mean_difference((rm, rs, rn): (f64, f64, usize), (am, as_, an): (f64, f64, usize)) -> Option<Difference> {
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

pub(super) fn rate_difference(random: &KnotScore, active: &KnotScore) -> Difference {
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

pub(super) fn verdict(differences: &[Difference], random: &str, active: &str) -> String {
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
