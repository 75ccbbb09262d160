//! The report for a person: the lines `ropeline reproduce` prints, the HTML page, and the
//! learning curve figure's points.

use std::fmt::Write as _;

use super::records::{DecodedErrorRow, FIGURE_FILE, KnotScore, MethodScores, ReproduceReport, Results};

pub(super) fn figure_points(results: &Results) -> Vec<ropeline_eval::report::LearningPoint> {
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

fn fmt_error(row: &DecodedErrorRow) -> String {
    match &row.error {
        Some(e) => format!(
            "pick {:.1} px (median {:.1}), direction {:.1}°, length {:.1} mm (n={})",
            e.pick_mean_px, e.pick_median_px, e.theta_mean_deg, e.length_mean_mm, e.samples
        ),
        None => "not measured".into(),
    }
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
    for m in &r.spatial_curve {
        out.push(format!(
            "  {:<28} {:>6} train pairs ({} unmoved dropped), {} epochs",
            m.name, m.train_pairs, m.train_unmoved, m.epochs
        ));
    }
    if !r.decoded_error.is_empty() {
        out.push("decoded error on the validation pairs (camera px, degrees, mm):".into());
        for row in &r.decoded_error {
            out.push(format!("  {:<8} {:<28} {}", row.family, row.model, fmt_error(row)));
        }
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

pub(super) fn html(report: &ReproduceReport) -> String {
    let r = &report.results;
    let mut h = String::from(
        "<!doctype html><meta charset=utf-8><title>ropeline reproduce</title>\
         <style>body{font-family:sans-serif;max-width:70em;margin:2em auto}td,th{border:1px solid #ccc;padding:.3em .6em}\
         table{border-collapse:collapse;margin:1em 0;display:block;max-width:100%;overflow-x:auto}\
         img{max-width:100%;height:auto}</style>",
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
    if !r.spatial_curve.is_empty() {
        h.push_str(
            "</table><h2>The spatial family</h2><table><tr><th>model<th>train pairs<th>unmoved, dropped<th>val pairs<th>epochs (best)</tr>",
        );
        for m in &r.spatial_curve {
            let _ = write!(
                h,
                "<tr><td>{}<td>{}<td>{}<td>{}<td>{} ({})</tr>",
                m.name,
                m.train_pairs,
                m.train_unmoved,
                m.val_pairs,
                m.epochs,
                m.best_epoch.map_or("—".into(), |b| (b + 1).to_string())
            );
        }
    }
    if !r.decoded_error.is_empty() {
        h.push_str(
            "</table><h2>Decoded error on the validation pairs</h2><table><tr><th>family<th>model<th>pick px (mean / median)<th>direction °<th>length mm<th>pairs</tr>",
        );
        for row in &r.decoded_error {
            match &row.error {
                Some(e) => {
                    let _ = write!(
                        h,
                        "<tr><td>{}<td>{}<td>{:.1} / {:.1}<td>{:.1}<td>{:.1}<td>{}</tr>",
                        row.family,
                        row.model,
                        e.pick_mean_px,
                        e.pick_median_px,
                        e.theta_mean_deg,
                        e.length_mean_mm,
                        e.samples
                    );
                }
                None => {
                    let _ = write!(
                        h,
                        "<tr><td>{}<td>{}<td colspan=4>not measured</tr>",
                        row.family, row.model
                    );
                }
            }
        }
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
