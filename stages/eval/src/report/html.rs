//! `report.html`: one self-contained page (inline CSS, figures as base64 data URIs, no scripts and
//! no links), so it opens from disk or an e-mail attachment on a machine with no network.

use std::fmt::Write;

use base64::Engine;
use base64::engine::general_purpose::STANDARD;

use super::plots::success_rate;
use super::records::{Rendered, ReportJson};
use crate::results::{EvalSettings, KnotResult, MethodCurve, ShapeResult};

const STYLE: &str = "body{font-family:sans-serif;margin:2em auto;max-width:1200px;color:#222}\
table{border-collapse:collapse;margin:1em 0;display:block;max-width:100%;overflow-x:auto}th,td{border:1px solid #bbb;padding:4px 10px;text-align:left}\
th{background:#eee}td.num{text-align:right;font-variant-numeric:tabular-nums}\
figure{margin:1.5em 0}figure img{max-width:100%;box-sizing:border-box;border:1px solid #ddd}figcaption{color:#555}\
p.note{color:#855;font-style:italic}";

/// The whole page.
pub(crate) fn render(report: &ReportJson, rendered: &Rendered) -> String {
    let results = &report.results;
    let mut page = String::new();
    page.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    let _ = writeln!(
        page,
        "<title>ropeline evaluation report</title>\n<style>{STYLE}</style>\n</head>\n<body>"
    );
    page.push_str("<h1>Rope imitation: evaluation report</h1>\n");
    page.push_str(&settings_table(&results.settings, &results.methods));
    page.push_str("<h2>Final distance to the demonstration</h2>\n");
    page.push_str(
        "<p>Each cell: after each run's last step, the TPS-RPM image distance in pixels, then the \
         true-state distance in mm (mean segment-centre distance to the demonstration's rope), mean \
         &plusmn; std over n runs, and \
         the share of steps whose pick was snapped onto the rope. Columns marked * are ceilings: \
         what a perfect model would score under the same rules (oracle: the demonstrator's planner \
         closed loop; replay: the demonstration's actions open loop; discretised replay: those \
         actions through the model's classes and decoding). Held-out demonstrations were never \
         looked at while tuning and are reported in rows of their own.</p>\n",
    );
    page.push_str(&distance_table(&results.shapes, &results.methods));
    if let Some(c) = results.coupling {
        let _ = writeln!(
            page,
            "<p>The TPS-RPM baseline, shown the demonstrations' own image pairs, picks within one grid \
             cell of the demonstrator on {} of {} steps ({}).</p>",
            c.within_one_cell,
            c.steps,
            percent(c.within_one_cell, c.steps)
        );
    }
    page.push_str("<h2>Knot-tying success</h2>\n");
    page.push_str(&knot_table(&results.knot));
    page.push_str("<h2>Generalisation to other ropes and tables</h2>\n");
    if results.generalisation.is_empty() {
        page.push_str("<p class=\"note\">No other rope or table was evaluated.</p>\n");
    }
    for g in &results.generalisation {
        let _ = writeln!(
            page,
            "<h3>{} (rope {}, table {})</h3>",
            esc(&g.condition),
            esc(&g.rope),
            esc(&g.table)
        );
        page.push_str(&distance_table(&g.shapes, &results.methods));
    }
    page.push_str("<h2>Figures</h2>\n");
    for note in &rendered.skipped {
        let _ = writeln!(page, "<p class=\"note\">{}</p>", esc(note));
    }
    for fig in &rendered.figures {
        let _ = writeln!(
            page,
            "<figure id=\"{file}\"><img alt=\"{title}\" src=\"data:image/png;base64,{data}\">\
             <figcaption>{title} ({file})</figcaption></figure>",
            file = esc(&fig.file),
            title = esc(&fig.title),
            data = STANDARD.encode(&fig.png),
        );
    }
    page.push_str("</body>\n</html>\n");
    page
}

fn settings_table(s: &EvalSettings, methods: &[String]) -> String {
    let snapshot = s.snapshot.map_or_else(|| "none".to_string(), |v| v.to_string());
    let rows = [
        ("model", s.model.clone()),
        ("store snapshot", snapshot),
        ("rope", s.rope.clone()),
        ("table", s.table.clone()),
        ("repeats per demonstration", s.repeats.to_string()),
        ("demonstrations per shape", s.demos_per_shape.to_string()),
        ("points per rope mask", s.points.to_string()),
        ("code version", s.code_version.clone()),
        ("wall time", format!("{:.1} s", s.wall_s)),
        ("methods", methods.join(", ")),
    ];
    let mut out = String::from("<table class=\"settings\">\n");
    for (key, value) in rows {
        let _ = writeln!(out, "<tr><th>{}</th><td>{}</td></tr>", esc(key), esc(&value));
    }
    out.push_str("</table>\n");
    out
}

/// Shapes down (held-out demonstrations in rows of their own), methods and ceilings across.
fn distance_table(shapes: &[ShapeResult], methods: &[String]) -> String {
    if shapes.is_empty() {
        return "<p class=\"note\">No shapes were evaluated.</p>\n".into();
    }
    let ceiling = |m: &String| {
        shapes
            .iter()
            .flat_map(|s| &s.curves)
            .any(|c| &c.method == m && c.ceiling)
    };
    let mut out = String::from("<table class=\"distance\">\n<tr><th>shape</th>");
    for m in methods {
        let star = if ceiling(m) { " *" } else { "" };
        let _ = write!(out, "<th>{}{star}</th>", esc(m));
    }
    out.push_str("</tr>\n");
    for shape in shapes {
        let held = if shape.held_out { " (held out)" } else { "" };
        let _ = write!(out, "<tr><td>{}{held}</td>", esc(&shape.shape));
        for m in methods {
            let cell = shape
                .curves
                .iter()
                .find(|c| &c.method == m)
                .map_or_else(|| "&ndash;".to_string(), final_step);
            let _ = write!(out, "<td class=\"num\">{cell}</td>");
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
    out
}

fn final_step(curve: &MethodCurve) -> String {
    let Some(f) = curve.final_stat() else {
        return "no steps".into();
    };
    let mm = if f.mean_mm.is_finite() {
        format!("<br>{:.1} &plusmn; {:.1} mm", f.mean_mm, f.std_mm)
    } else {
        String::new()
    };
    let (snapped, steps) = curve.snap_count();
    format!(
        "{:.1} &plusmn; {:.1} px{mm}<br>n = {}, snapped {}",
        f.mean_px,
        f.std_px,
        f.n,
        percent(snapped, steps)
    )
}

fn knot_table(knot: &[KnotResult]) -> String {
    if knot.is_empty() {
        return "<p class=\"note\">No knot trials ran.</p>\n".into();
    }
    let mut out = String::from(
        "<table class=\"knot\">\n<tr><th>method</th><th>successes / trials</th><th>rate (95 % CI)</th>\
         <th>held out</th><th>held when pulled</th></tr>\n",
    );
    for k in knot {
        let star = if k.ceiling { " * (ceiling)" } else { "" };
        let _ = writeln!(
            out,
            "<tr><td>{}{star}</td><td class=\"num\">{} / {}</td><td class=\"num\">{}</td>\
             <td class=\"num\">{} / {}</td><td class=\"num\">{} / {}</td></tr>",
            esc(&k.method),
            k.successes,
            k.trials,
            success_rate(k),
            k.held_out_successes,
            k.held_out_trials,
            k.pull_held,
            k.pull_checked
        );
    }
    out.push_str("</table>\n");
    out
}

/// `"12 %"` of a count, or "n/a" of nothing.
fn percent(part: usize, whole: usize) -> String {
    if whole == 0 {
        "n/a".into()
    } else {
        format!("{:.0} %", 100.0 * part as f64 / whole as f64)
    }
}

/// Escapes text for HTML element content and quoted attributes.
fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}
