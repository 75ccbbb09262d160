//! Every link in the documentation resolves, without the network: each relative link in
//! README.md, ARCHITECTURE.md, CHANGELOG.md and docs/**/*.md names a file or folder of the
//! repository, each `#anchor` into a Markdown file names one of its headings (GitHub's slugs), and
//! each web link is at least a well-formed `http(s)://host/...` URL. Links inside code blocks and
//! code spans are text, not links.

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

const REPO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// A link target as written, and the line it is on.
#[derive(Debug, PartialEq)]
struct Link {
    line: usize,
    target: String,
}

/// The documents whose links are checked, in a stable order.
fn documents(root: &Path) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = ["README.md", "ARCHITECTURE.md", "CHANGELOG.md"]
        .iter()
        .map(|name| root.join(name))
        .filter(|path| path.is_file())
        .collect();
    let mut folders = vec![root.join("docs")];
    while let Some(folder) = folders.pop() {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                folders.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

/// Whether a line opens or closes a fenced code block.
fn is_fence(line: &str) -> bool {
    let trimmed = line.trim_start();
    line.len() - trimmed.len() <= 3 && (trimmed.starts_with("```") || trimmed.starts_with("~~~"))
}

/// The lines outside fenced code blocks, numbered from 1.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut in_fence = false;
    let mut prose = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if is_fence(line) {
            in_fence = !in_fence;
        } else if !in_fence {
            prose.push((i + 1, line));
        }
    }
    prose
}

/// A line with its code spans removed (a run of backticks up to the next run of the same length).
fn without_code_spans(line: &str) -> String {
    let mut out = String::new();
    let mut rest = line;
    while let Some(start) = rest.find('`') {
        out.push_str(&rest[..start]);
        let ticks = rest[start..].len() - rest[start..].trim_start_matches('`').len();
        let after = &rest[start + ticks..];
        let fence = &rest[start..start + ticks];
        match after.find(fence) {
            Some(end) => rest = &after[end + ticks..],
            None => {
                // An unmatched backtick is literal text.
                out.push_str(fence);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// The targets of inline links and images (`[text](target "title")`) and of reference
/// definitions (`[name]: target`).
fn links(text: &str) -> Vec<Link> {
    let mut found = Vec::new();
    for (line, raw) in prose_lines(text) {
        let prose = without_code_spans(raw);
        let mut rest = prose.as_str();
        while let Some(at) = rest.find("](") {
            let inner = &rest[at + 2..];
            let end = inner.find(')').unwrap_or(inner.len());
            let target = inner[..end].split_whitespace().next().unwrap_or("");
            let target = target.trim_start_matches('<').trim_end_matches('>');
            found.push(Link {
                line,
                target: target.to_owned(),
            });
            rest = &inner[end.min(inner.len())..];
        }
        let trimmed = prose.trim_start();
        if let Some(definition) = trimmed.strip_prefix('[')
            && let Some((_, target)) = definition.split_once("]: ")
        {
            found.push(Link {
                line,
                target: target.split_whitespace().next().unwrap_or("").to_owned(),
            });
        }
    }
    found
}

/// GitHub's anchor for a heading: its text as rendered (code marks, emphasis and link targets
/// dropped), lower-cased, without punctuation, spaces as hyphens.
fn slug(heading: &str) -> String {
    let mut text = String::new();
    let mut rest = heading;
    // `[text](target)` renders as `text`.
    while let Some(open) = rest.find('[') {
        text.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        match after
            .find("](")
            .and_then(|close| Some((close, after[close..].find(')')? + close)))
        {
            Some((close, end)) => {
                text.push_str(&after[..close]);
                rest = &after[end + 1..];
            }
            None => {
                text.push('[');
                rest = after;
            }
        }
    }
    text.push_str(rest);
    text.trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | ' '))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown text's headings; a repeated heading gets `-1`, `-2` … as on GitHub.
fn anchors(text: &str) -> HashSet<String> {
    let mut seen = HashSet::new();
    for (_, line) in prose_lines(text) {
        let hashes = line.len() - line.trim_start_matches('#').len();
        let Some(title) = line[hashes..].strip_prefix(' ') else {
            continue;
        };
        if !(1..=6).contains(&hashes) {
            continue;
        }
        let base = slug(title.trim_end_matches('#'));
        let mut anchor = base.clone();
        let mut n = 1;
        while seen.contains(&anchor) {
            anchor = format!("{base}-{n}");
            n += 1;
        }
        seen.insert(anchor);
    }
    seen
}

/// Whether a web link is a well-formed URL: a scheme, a host of letters, digits, dots and hyphens
/// (with an optional port), and no spaces.
fn well_formed_url(url: &str) -> bool {
    let Some(rest) = url.strip_prefix("https://").or_else(|| url.strip_prefix("http://")) else {
        return false;
    };
    let host_port = rest.split(['/', '?', '#']).next().unwrap_or("");
    let host = host_port.split(':').next().unwrap_or("");
    let port_ok = host_port
        .split_once(':')
        .is_none_or(|(_, port)| !port.is_empty() && port.chars().all(|c| c.is_ascii_digit()));
    !host.is_empty()
        && host.contains('.')
        && host.chars().all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '-')
        && port_ok
        && !url.contains(char::is_whitespace)
}

/// `path` without `.` and `..` parts, or `None` where it climbs above its start.
fn normalised(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            other => out.push(other),
        }
    }
    Some(out)
}

/// What is wrong with one link of `document` (a path relative to `root`), if anything.
fn problem(root: &Path, document: &Path, target: &str) -> Option<String> {
    if target.is_empty() {
        return Some("an empty link target".to_owned());
    }
    if target.starts_with("http://") || target.starts_with("https://") {
        return (!well_formed_url(target)).then(|| format!("{target} is not a well-formed URL"));
    }
    if let Some(address) = target.strip_prefix("mailto:") {
        return (!address.contains('@')).then(|| format!("{target} names no address"));
    }
    if target.contains("://") {
        return Some(format!("{target}: only http(s) links are allowed"));
    }
    let (path, anchor) = target.split_once('#').unwrap_or((target, ""));
    let file = if path.is_empty() {
        document.to_path_buf()
    } else {
        let Some(file) = normalised(&document.parent().unwrap_or(Path::new("")).join(path)) else {
            return Some(format!("{target} points outside the repository"));
        };
        if !root.join(&file).exists() {
            return Some(format!("{target}: no such file or folder ({})", file.display()));
        }
        file
    };
    let markdown = file.extension().is_some_and(|e| e == "md");
    if anchor.is_empty() || !markdown {
        return None;
    }
    let text = std::fs::read_to_string(root.join(&file)).ok()?;
    (!anchors(&text).contains(anchor)).then(|| format!("{target}: {} has no heading #{anchor}", file.display()))
}

/// Every broken link of the documents under `root`, as `file:line: what is wrong`.
fn problems(root: &Path) -> Vec<String> {
    let mut found = Vec::new();
    for path in documents(root) {
        let document = path.strip_prefix(root).unwrap_or(&path).to_path_buf();
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) => {
                found.push(format!("{}: cannot read: {e}", document.display()));
                continue;
            }
        };
        for link in links(&text) {
            if let Some(what) = problem(root, &document, &link.target) {
                found.push(format!("{}:{}: {what}", document.display(), link.line));
            }
        }
    }
    found
}

#[test]
fn every_link_in_the_docs_resolves() {
    let root = Path::new(REPO);
    let documents = documents(root);
    assert!(
        documents.len() >= 10 && documents.iter().any(|d| d.ends_with("README.md")),
        "the documents were not found under {REPO}: {documents:?}"
    );
    let checked: usize = documents
        .iter()
        .map(|d| links(&std::fs::read_to_string(d).unwrap()).len())
        .sum();
    assert!(
        checked >= 50,
        "only {checked} links found: is the parser reading the docs?"
    );
    let broken = problems(root);
    assert!(
        broken.is_empty(),
        "{} broken link(s); fix the link or the heading it names:\n{}",
        broken.len(),
        broken.join("\n")
    );
}

#[test]
fn missing_files_headings_and_bad_urls_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("docs")).unwrap();
    std::fs::write(
        dir.path().join("README.md"),
        "# Top\n\nSee [a](docs/a.md#the-part), [gone](docs/gone.md), [bad](docs/a.md#no-such),\n\
         [web](https://example.org/x), [broken web](https://bad_host/x), [up](../outside.md),\n\
         [here](#top), `[code](nowhere.md)`\n\n```\n[fenced](nowhere.md)\n```\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("docs/a.md"),
        "# A\n\n## The part\n\n[back](../README.md#top)\n",
    )
    .unwrap();
    let found = problems(dir.path());
    let expected = [
        "README.md:3: docs/gone.md: no such file or folder (docs/gone.md)",
        "README.md:3: docs/a.md#no-such: docs/a.md has no heading #no-such",
        "README.md:4: https://bad_host/x is not a well-formed URL",
        "README.md:4: ../outside.md points outside the repository",
    ];
    assert_eq!(found, expected, "{found:#?}");
}

#[test]
fn slugs_follow_githubs_rules() {
    assert_eq!(
        slug("Ingest across machines (`--partition i/n`)"),
        "ingest-across-machines---partition-in"
    );
    assert_eq!(
        slug("The demo's model (`make demo`, then `make train`)"),
        "the-demos-model-make-demo-then-make-train"
    );
    assert_eq!(slug("TPS-RPM registration"), "tps-rpm-registration");
    assert_eq!(slug("See [the store](store.md) now"), "see-the-store-now");
    let repeated = anchors("# Notes\n\n## Notes\n\n```\n# not a heading\n```\n#nospace\n");
    assert_eq!(repeated, HashSet::from(["notes".to_owned(), "notes-1".to_owned()]));
}

#[test]
fn code_is_not_scanned_for_links() {
    let text = "a [x](one.md) `[y](two.md)` ``[z](`three`.md)``\n```sh\n[w](four.md)\n```\n[v](five.md \"title\")\n[ref]: six.md\n";
    let targets: Vec<String> = links(text).into_iter().map(|l| l.target).collect();
    assert_eq!(targets, ["one.md", "five.md", "six.md"]);
    assert_eq!(without_code_spans("a `b` c ` d"), "a  c ` d");
}
