//! The evaluation report as a person sees it: the `report.html` of a small `ropeline eval`, opened
//! in headless Chromium at a desktop's 1280 px and a phone's 390 px. Every figure loads (natural
//! width above 0), the page logs and raises no error, every link inside it resolves, nothing is
//! wider than the window, and a screenshot of each width is saved; the committed reproduce report
//! (`docs/reproduce/report.html`) holds at both widths too. The browser is Debian's
//! `chromium`, which `tests/browser/setup.sh` installs where it is missing; where it cannot, the
//! tests say why and skip.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{ok, ropeline, synthetic_store};

const BROWSER_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/browser");
/// The widths the layout must hold at: a desktop window and a phone.
const WIDTHS: [u32; 2] = [1280, 390];
/// Headless Chromium's windows are never narrower than this; narrower widths go through a frame.
const NARROWEST_WINDOW: u32 = 500;

/// The browser, or why there is none.
fn browser() -> Result<PathBuf, String> {
    let out = Command::new("bash")
        .arg(Path::new(BROWSER_DIR).join("setup.sh"))
        .output()
        .map_err(|e| format!("cannot run tests/browser/setup.sh: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).trim().to_owned());
    }
    Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// The browser, or `None` after saying on stderr why the test is skipped.
fn browser_or_skip(test: &str) -> Option<PathBuf> {
    match browser() {
        Ok(path) => Some(path),
        Err(why) => {
            eprintln!("SKIPPED {test}: no headless browser: {why}");
            None
        }
    }
}

/// Chromium in headless mode with a profile of its own under `work`, killed after two minutes.
fn chromium(browser: &Path, work: &Path, window_width: u32, height: u32) -> Command {
    let mut cmd = Command::new("timeout");
    cmd.arg("120").arg(browser).args([
        "--headless",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--hide-scrollbars",
        "--allow-file-access-from-files",
        "--virtual-time-budget=10000",
    ]);
    cmd.arg(format!("--user-data-dir={}", work.join("profile").display()));
    cmd.arg(format!("--window-size={window_width},{height}"));
    // Chromium's sandbox refuses to start as root.
    // SAFETY: geteuid has no preconditions and touches no memory of ours.
    if unsafe { libc::geteuid() } == 0 {
        cmd.arg("--no-sandbox");
    }
    cmd
}

/// A page of `dir` framed at `width` px: `frame-<width>-<page>` beside it.
fn framed(dir: &Path, page: &str, width: u32) -> PathBuf {
    let frame = std::fs::read_to_string(Path::new(BROWSER_DIR).join("frame.html")).unwrap();
    let path = dir.join(format!("frame-{width}-{page}"));
    let framed = frame.replace("CHECKED", page).replace("WIDTH", &width.to_string());
    std::fs::write(&path, framed).unwrap();
    path
}

fn file_url(path: &Path) -> String {
    format!("file://{}", path.display())
}

/// `&amp;`, `&lt;`, `&gt;`, `&quot;` and `&#39;` of a dumped DOM's text back to characters.
fn unescape(text: &str) -> String {
    text.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&amp;", "&")
}

/// What `tests/browser/check.js` measured of `page` (a file in `dir`) at `width` px.
fn measure(browser: &Path, dir: &Path, page: &str, width: u32) -> serde_json::Value {
    let html = std::fs::read_to_string(dir.join(page)).unwrap();
    let script = std::fs::read_to_string(Path::new(BROWSER_DIR).join("check.js")).unwrap();
    let head = html.find("<head>").map_or(0, |at| at + "<head>".len());
    let checked = format!("checked-{page}");
    let injected = format!("{}<script>{script}</script>{}", &html[..head], &html[head..]);
    std::fs::write(dir.join(&checked), injected).unwrap();
    let frame = framed(dir, &checked, width);
    let out = chromium(browser, dir, width.max(NARROWEST_WINDOW), 900)
        .arg("--dump-dom")
        .arg(file_url(&frame))
        .output()
        .expect("run chromium");
    let dom = String::from_utf8_lossy(&out.stdout);
    let start = dom.find("ROPELINE-CHECK ").unwrap_or_else(|| {
        panic!(
            "the page at {width} px reported nothing (chromium exited {}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let body = &dom[start + "ROPELINE-CHECK ".len()..];
    let end = body.find(" ROPELINE-END").expect("the check's end marker");
    serde_json::from_str(&unescape(&body[..end])).expect("the check's JSON")
}

/// Every problem a person would see in `page` of `dir` at `width` px.
fn problems(browser: &Path, dir: &Path, page: &str, width: u32) -> Vec<String> {
    let check = measure(browser, dir, page, width);
    let mut found = Vec::new();
    let viewport = check["viewport_width"].as_u64().unwrap();
    if viewport > u64::from(width) || viewport + 40 < u64::from(width) {
        found.push(format!("the frame is {viewport} px wide, not {width}"));
    }
    let page_width = check["page_width"].as_u64().unwrap();
    if page_width > viewport {
        found.push(format!("the page is {page_width} px wide in a {viewport} px window"));
    }
    let images = check["images"].as_array().unwrap();
    for image in images {
        let src = image["src"].as_str().unwrap();
        if image["natural_width"].as_u64() == Some(0) {
            found.push(format!("a figure does not load: {src}"));
        }
        if image["right"].as_u64().unwrap() > viewport {
            found.push(format!("a figure reaches past the window: {src}"));
        }
    }
    for error in check["errors"].as_array().unwrap() {
        found.push(format!("the page logged {error}"));
    }
    for anchor in check["dead_anchors"].as_array().unwrap() {
        found.push(format!("the link {anchor} names no element"));
    }
    for href in check["hrefs"].as_array().unwrap().iter().filter_map(|h| h.as_str()) {
        let target = href.split(['#', '?']).next().unwrap_or("");
        let relative = !target.is_empty() && !target.contains(':');
        if relative && !dir.join(target).exists() {
            found.push(format!("the link {href} leads nowhere"));
        }
    }
    found
}

/// Saves a screenshot of `page` of `dir` at `width` px as `shots/report-<width>.png`.
fn screenshot(browser: &Path, dir: &Path, page: &str, width: u32, shots: &Path) -> PathBuf {
    let frame = framed(dir, page, width);
    let shot = shots.join(format!("report-{width}.png"));
    let out = chromium(browser, dir, width.max(NARROWEST_WINDOW), 900)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(file_url(&frame))
        .output()
        .expect("run chromium");
    let png = std::fs::read(&shot).unwrap_or_default();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 5_000,
        "no screenshot at {width} px ({} bytes; chromium exited {}):\n{}",
        png.len(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    shot
}

/// A small evaluation's output folder: a one-epoch model on a synthetic store, evaluated on one
/// shape with two knot trials.
fn small_evaluation(dir: &Path) -> PathBuf {
    let store = dir.join("store");
    synthetic_store(&store);
    let (store, model, out) = (store.display().to_string(), dir.join("model"), dir.join("eval"));
    let (model, out_arg) = (model.display().to_string(), out.display().to_string());
    let train = [
        "--store",
        &store,
        "train",
        "--model-dir",
        &model,
        "--max-epochs",
        "1",
        "--batch-size",
        "8",
    ];
    ok(ropeline(&train).output().unwrap());
    let eval = [
        "--store",
        &store,
        "eval",
        "--model-dir",
        &model,
        "--out",
        &out_arg,
        "--shapes",
        "L",
        "--repeats",
        "1",
        "--demos-per-shape",
        "1",
        "--knot-trials",
        "2",
        "--generalisation-repeats",
        "0",
        "--workers",
        "2",
        "--tsne-images",
        "12",
        "--ceilings",
        "replay,discretised_replay",
        "--no-progress",
    ];
    ok(ropeline(&eval).output().unwrap());
    out
}

#[test]
fn the_evaluation_report_reads_well_at_desktop_and_phone_widths() {
    let Some(browser) = browser_or_skip("the_evaluation_report_reads_well_at_desktop_and_phone_widths") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = small_evaluation(dir.path());
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report_browser");
    std::fs::create_dir_all(&shots).unwrap();
    for width in WIDTHS {
        let check = measure(&browser, &out, "report.html", width);
        let figures = check["images"].as_array().map_or(0, Vec::len);
        assert!(
            figures >= 3,
            "the report shows {figures} figures at {width} px: {check}"
        );
        let found = problems(&browser, &out, "report.html", width);
        assert!(found.is_empty(), "report.html at {width} px:\n{}", found.join("\n"));
        let shot = screenshot(&browser, &out, "report.html", width, &shots);
        eprintln!(
            "report.html at {width} px: {figures} figures load, no errors; screenshot {}",
            shot.display()
        );
    }
}

/// The committed report of the full reproduce run (`docs/reproduce/`), whose tables and learning
/// curve are wider than a phone: they scroll or shrink inside the page rather than widen it.
#[test]
fn the_committed_reproduce_report_reads_well_at_desktop_and_phone_widths() {
    let Some(browser) = browser_or_skip("the_committed_reproduce_report_reads_well_at_desktop_and_phone_widths") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/reproduce");
    for file in ["report.html", "learning_curve.png"] {
        std::fs::copy(docs.join(file), dir.path().join(file)).unwrap();
    }
    for width in WIDTHS {
        let found = problems(&browser, dir.path(), "report.html", width);
        assert!(
            found.is_empty(),
            "docs/reproduce/report.html at {width} px:\n{}",
            found.join("\n")
        );
    }
}

#[test]
fn the_check_sees_what_a_person_would() {
    let Some(browser) = browser_or_skip("the_check_sees_what_a_person_would") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let page = "<!DOCTYPE html>\n<html lang=\"en\">\n<head><meta charset=\"utf-8\"></head>\n<body>\
                <img src=\"missing.png\" alt=\"gone\"><div style=\"width:2000px\">wide</div>\
                <a href=\"#nowhere\">in page</a><a href=\"absent.html\">beside</a>\
                <script>console.error(\"broken\")</script></body>\n</html>\n";
    std::fs::write(dir.path().join("bad.html"), page).unwrap();
    let found = problems(&browser, dir.path(), "bad.html", 390).join("\n");
    for expected in [
        "the page is",
        "a figure does not load: missing.png",
        "the page logged \"console.error: broken\"",
        "the link \"#nowhere\" names no element",
        "the link absent.html leads nowhere",
    ] {
        assert!(
            found.contains(expected),
            "the check missed {expected:?}; it found:\n{found}"
        );
    }
}
