//! `report.html`: one self-contained page (inline CSS, figures as base64 data URIs, no scripts and
//! no links), so it opens from disk or an e-mail attachment on a machine with no network.

use std::fmt::Write;

use base64::Engine;
use base64::engine::general_purpose::STANDARD;

use super::plots::success_rate;
use super::records::{Rendered, ReportJson};
use crate::results::{EvalSettings, KnotResult, MethodCurve, ShapeResult};

const STYLE: &str = "body{font-family:sans-serif;margin:2em auto;max-width:1200px;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:4px 10px;text-align:left}\
th{background:#eee}td.num{text-align:right;font-variant-numeric:tabular-nums}\
figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{color:#555}\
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
    page.push_str("<h2>Final-step TPS-RPM distance (pixels, mean &plusmn; std)</h2>\n");
    page.push_str(&distance_table(&results.shapes, &results.methods));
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

/// Shapes down, methods across: each method's last step as `mean ± std (step k, n runs)`.
fn distance_table(shapes: &[ShapeResult], methods: &[String]) -> String {
    if shapes.is_empty() {
        return "<p class=\"note\">No shapes were evaluated.</p>\n".into();
    }
    let mut out = String::from("<table class=\"distance\">\n<tr><th>shape</th>");
    for m in methods {
        let _ = write!(out, "<th>{}</th>", esc(m));
    }
    out.push_str("</tr>\n");
    for shape in shapes {
        let _ = write!(out, "<tr><td>{}</td>", esc(&shape.shape));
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
    match curve.steps.last() {
        None => "no steps".into(),
        Some(s) if !s.mean_px.is_finite() => format!("n/a (step {})", s.step),
        Some(s) => format!(
            "{:.1} &plusmn; {:.1} (step {}, n = {})",
            s.mean_px, s.std_px, s.step, s.n
        ),
    }
}

fn knot_table(knot: &[KnotResult]) -> String {
    if knot.is_empty() {
        return "<p class=\"note\">No knot trials ran.</p>\n".into();
    }
    let mut out =
        String::from("<table class=\"knot\">\n<tr><th>method</th><th>successes / trials</th><th>rate</th></tr>\n");
    for k in knot {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"num\">{} / {}</td><td class=\"num\">{}</td></tr>",
            esc(&k.method),
            k.successes,
            k.trials,
            success_rate(k)
        );
    }
    out.push_str("</table>\n");
    out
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
