//! The invariants of ARCHITECTURE.md that a test can check, stated as absences:
//!
//! - no module loop: no module depends on itself through others, in any crate (what counts as a
//!   dependency, and why a parent re-exporting its children is none, is in
//!   `architecture/modgraph.rs`);
//! - the command line is thin: no file in `pipeline/src/cmd/` is over 300 lines, and no command
//!   module names another command module;
//! - no stage depends on `ropeline-shard` for codecs: `eval` and `active` do not depend on it;
//! - dependencies point down: no crate under `stages/` depends on the `ropeline` binary crate, and
//!   `schemas` depends on no workspace crate;
//! - no second speaker of the robot protocol: only `stages/collect/src/client.rs` (and the robot
//!   node that serves it) sends or answers Zenoh queries;
//! - no query engine outside `stages/sql`: only `ropeline-sql` depends on `datafusion`, so no
//!   other crate pays its compile time or its API;
//! - no side folder laid out by its writer: `_indexes`, `_shards`, `_rounds`, `_goal_buffers`,
//!   `_evaluations` and `_locks` are named in `stages/store/src/layout.rs` only;
//! - no demonstrator uses another: the eval crate's shape demonstrator, knot planner and
//!   hand-arranged knot share only what sits below them, and `demonstrator::demonstrate` chooses;
//! - no second copy of the 95 % interval: the normal quantile and the Wilson interval are
//!   `stages/eval/src/results.rs`' alone.
//!
//! Each failure names the files and lines that break the rule.

#[path = "architecture/lexer.rs"]
mod lexer;
#[path = "architecture/modgraph.rs"]
mod modgraph;
#[path = "architecture/selftest.rs"]
mod selftest;

use std::path::{Path, PathBuf};

use modgraph::{CrateGraph, load_crate};

/// The longest a command file may be: a command parses, calls one job and prints its result.
const MAX_COMMAND_LINES: usize = 300;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the pipeline crate sits in the workspace root")
        .to_path_buf()
}

fn read_toml(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// A workspace member: its folder (relative to the root) and manifest.
struct Member {
    dir: PathBuf,
    manifest: toml::Table,
}

impl Member {
    fn package(&self) -> String {
        self.manifest["package"]["name"]
            .as_str()
            .expect("every member has a package name")
            .to_string()
    }

    /// The workspace packages this member depends on, per section (`dependencies`,
    /// `dev-dependencies`, `build-dependencies`, and the same under `target.*`).
    fn dependencies(&self) -> Vec<(String, String)> {
        let mut tables = vec![(String::new(), &self.manifest)];
        if let Some(targets) = self.manifest.get("target").and_then(|t| t.as_table()) {
            for (cfg, t) in targets {
                if let Some(t) = t.as_table() {
                    tables.push((format!("target.{cfg}."), t));
                }
            }
        }
        let mut out = Vec::new();
        for (prefix, table) in tables {
            for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
                let Some(deps) = table.get(section).and_then(|d| d.as_table()) else {
                    continue;
                };
                for (key, spec) in deps {
                    let package = spec.get("package").and_then(|p| p.as_str()).unwrap_or(key);
                    out.push((format!("{prefix}{section}"), package.to_string()));
                }
            }
        }
        out
    }

    /// The crate roots to read: the library and every binary.
    fn roots(&self, root: &Path) -> Vec<(String, PathBuf)> {
        let src = root.join(&self.dir).join("src");
        let mut roots = Vec::new();
        if src.join("lib.rs").is_file() {
            roots.push((self.package(), src.join("lib.rs")));
        }
        let bins = self
            .manifest
            .get("bin")
            .and_then(|b| b.as_array())
            .cloned()
            .unwrap_or_default();
        for bin in bins {
            if let (Some(name), Some(path)) = (
                bin.get("name").and_then(|n| n.as_str()),
                bin.get("path").and_then(|p| p.as_str()),
            ) {
                roots.push((
                    format!("{} (binary {name})", self.package()),
                    root.join(&self.dir).join(path),
                ));
            }
        }
        if roots.iter().all(|(_, p)| p != &src.join("main.rs")) && src.join("main.rs").is_file() {
            roots.push((format!("{} (binary)", self.package()), src.join("main.rs")));
        }
        if let Ok(entries) = std::fs::read_dir(src.join("bin")) {
            for entry in entries
                .flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "rs"))
            {
                roots.push((
                    format!("{} (binary {})", self.package(), entry.file_name().to_string_lossy()),
                    entry.path(),
                ));
            }
        }
        roots
    }
}

fn members() -> Vec<Member> {
    let root = workspace_root();
    let workspace = read_toml(&root.join("Cargo.toml"));
    let names = workspace["workspace"]["members"]
        .as_array()
        .expect("workspace.members is a list");
    names
        .iter()
        .map(|m| {
            let dir = PathBuf::from(m.as_str().expect("member paths are strings"));
            let manifest = read_toml(&root.join(&dir).join("Cargo.toml"));
            Member { dir, manifest }
        })
        .collect()
}

fn member(dir: &str) -> Member {
    members()
        .into_iter()
        .find(|m| m.dir == Path::new(dir))
        .unwrap_or_else(|| panic!("no workspace member {dir}"))
}

/// Every crate of the workspace (libraries and binaries), read from disk, paths relative to the root.
fn crate_graphs() -> Vec<CrateGraph> {
    let root = workspace_root();
    let read = |p: &Path| std::fs::read_to_string(root.join(p)).ok();
    members()
        .iter()
        .flat_map(|m| m.roots(&root))
        .map(|(name, file)| {
            let relative = file.strip_prefix(&root).unwrap_or(&file).to_path_buf();
            load_crate(&name, &relative, &read).unwrap_or_else(|e| panic!("{e}"))
        })
        .collect()
}

#[test]
fn no_module_depends_on_itself_through_others() {
    let mut loops = Vec::new();
    for graph in crate_graphs() {
        for cycle in graph.cycles() {
            loops.push(format!("  {}", graph.describe(&cycle)));
        }
    }
    assert!(
        loops.is_empty(),
        "{} module loop(s); move what both sides use into a module below them:\n{}",
        loops.len(),
        loops.join("\n")
    );
}

/// The files under `pipeline/src/cmd/`, relative to the workspace root.
fn command_files() -> Vec<PathBuf> {
    let root = workspace_root();
    let mut files = Vec::new();
    let mut dirs = vec![root.join("pipeline/src/cmd")];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).expect("pipeline/src/cmd exists").flatten() {
            let path = entry.path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|x| x == "rs") {
                files.push(path.strip_prefix(&root).unwrap_or(&path).to_path_buf());
            }
        }
    }
    files.sort();
    files
}

#[test]
fn command_files_stay_short() {
    let root = workspace_root();
    let files = command_files();
    assert!(!files.is_empty(), "found no command files under pipeline/src/cmd");
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let lines = std::fs::read_to_string(root.join(f)).ok()?.lines().count();
            (lines > MAX_COMMAND_LINES).then(|| format!("  {}: {lines} lines", f.display()))
        })
        .collect();
    assert!(
        long.is_empty(),
        "command files over {MAX_COMMAND_LINES} lines; move the work into a job function:\n{}",
        long.join("\n")
    );
}

/// The command a module belongs to: `cmd::train::x` → `train`; `cmd` itself (the dispatcher) → none.
fn command_of(path: &[String]) -> Option<&str> {
    match path {
        [cmd, command, ..] if cmd == "cmd" => Some(command),
        _ => None,
    }
}

#[test]
fn commands_do_not_use_each_other() {
    let graph = crate_graphs()
        .into_iter()
        .find(|g| g.name == "ropeline")
        .expect("the pipeline library crate `ropeline`");
    let mut crossings = Vec::new();
    for ((from, to), evidence) in &graph.edges {
        if let (Some(a), Some(b)) = (command_of(from), command_of(to))
            && a != b
        {
            crossings.push(format!(
                "  cmd::{a} uses cmd::{b}: {}:{} ({})",
                evidence.file.display(),
                evidence.line,
                evidence.path
            ));
        }
    }
    assert!(
        crossings.is_empty(),
        "command modules that use another command; call the job both need instead:\n{}",
        crossings.join("\n")
    );
}

#[test]
fn eval_and_active_do_not_depend_on_shard() {
    let mut found = Vec::new();
    for dir in ["stages/eval", "stages/active"] {
        for (section, package) in member(dir).dependencies() {
            // A test may build fixtures with any stage; what the library links is the invariant.
            if package == "ropeline-shard" && !section.ends_with("dev-dependencies") {
                found.push(format!("  {dir}/Cargo.toml [{section}] {package}"));
            }
        }
    }
    assert!(
        found.is_empty(),
        "only what reads shards may depend on ropeline-shard (image codecs live in ropeline-vision):\n{}",
        found.join("\n")
    );
}

#[test]
fn only_the_sql_crate_depends_on_datafusion() {
    let mut found = Vec::new();
    for m in members() {
        for (section, package) in m.dependencies() {
            if package.starts_with("datafusion") && m.dir != Path::new("stages/sql") {
                found.push(format!("  {}/Cargo.toml [{section}] {package}", m.dir.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "DataFusion is ropeline-sql's alone (others reach SQL through its API):\n{}",
        found.join("\n")
    );
}

#[test]
fn dependencies_point_down() {
    let all = members();
    let workspace_packages: Vec<String> = all.iter().map(Member::package).collect();
    let mut wrong = Vec::new();
    for m in &all {
        for (section, package) in m.dependencies() {
            let upward = m.dir.starts_with("stages") && package == "ropeline";
            let from_schemas = m.dir == Path::new("schemas") && workspace_packages.contains(&package);
            if upward || from_schemas {
                wrong.push(format!("  {}/Cargo.toml [{section}] {package}", m.dir.display()));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "dependencies that point up (stages never depend on the `ropeline` binary crate; schemas depends on no workspace crate):\n{}",
        wrong.join("\n")
    );
}

/// Every non-test source file of the workspace's crates (`src/` only), relative to the root, with
/// its lines outside comments (a line comment ends the line's code).
fn source_code_lines() -> Vec<(PathBuf, Vec<(usize, String)>)> {
    code_lines_under(&["src"])
}

/// [`source_code_lines`] for the files under each of `folders` of every crate.
fn code_lines_under(folders: &[&str]) -> Vec<(PathBuf, Vec<(usize, String)>)> {
    let root = workspace_root();
    let mut out = Vec::new();
    for m in members() {
        let mut stack: Vec<PathBuf> = folders.iter().map(|f| root.join(&m.dir).join(f)).collect();
        while let Some(dir) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else { continue };
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                } else if path.extension().is_some_and(|x| x == "rs") && !path.ends_with("tests.rs") {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    let lines = text
                        .lines()
                        .enumerate()
                        .map(|(i, l)| (i + 1, l.split("//").next().unwrap_or("").to_owned()))
                        .collect();
                    out.push((path.strip_prefix(&root).unwrap_or(&path).to_path_buf(), lines));
                }
            }
        }
    }
    out
}

/// Only the robot node (which serves the protocol) and `collect::client` (which speaks it) send
/// or answer Zenoh queries.
#[test]
fn only_the_robot_client_speaks_the_robot_protocol() {
    // `schemas/src/link.rs` only names Zenoh's message kinds in access-control rules it writes.
    let allowed = |p: &Path| {
        p.starts_with("stages/robot")
            || p == Path::new("stages/collect/src/client.rs")
            || p == Path::new("schemas/src/link.rs")
    };
    let mut offenders = Vec::new();
    for (path, lines) in source_code_lines() {
        if allowed(&path) {
            continue;
        }
        for (n, code) in &lines {
            if code.contains(".get(&key") || code.contains("declare_queryable") || code.contains("zenoh::query") {
                offenders.push(format!("{}:{n}: {}", path.display(), code.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "robot queries outside stages/collect/src/client.rs:\n{}",
        offenders.join("\n")
    );
}

/// The store's side folders are named in `store::layout` only; every other place asks it.
#[test]
fn side_folders_are_laid_out_by_the_store_only() {
    let names = [
        "\"_indexes",
        "\"_shards",
        "\"_rounds",
        "\"_goal_buffers",
        "\"_evaluations",
        "\"_locks",
    ];
    let mut offenders = Vec::new();
    for (path, lines) in source_code_lines() {
        if path == Path::new("stages/store/src/layout.rs") {
            continue;
        }
        for (n, code) in &lines {
            if names.iter().any(|name| code.contains(name)) {
                offenders.push(format!("{}:{n}: {}", path.display(), code.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "side folders named outside stages/store/src/layout.rs:\n{}",
        offenders.join("\n")
    );
}

/// The three demonstrators of the eval crate (the drawn shapes, the knot planner, the
/// hand-arranged knot) each read alone: what they share is in `demonstrator::demonstration` and
/// `demonstrator::perturb`, and only `demonstrator::demonstrate` chooses between them.
#[test]
fn the_demonstrators_do_not_use_each_other() {
    let graph = crate_graphs()
        .into_iter()
        .find(|g| g.name == "ropeline-eval")
        .expect("the eval library crate `ropeline-eval`");
    let demonstrators: Vec<Vec<String>> = ["shapes", "knot_planner", "hand_knot"]
        .iter()
        .map(|d| vec!["demonstrator".to_string(), d.to_string()])
        .collect();
    for d in &demonstrators {
        assert!(
            graph.modules.contains_key(d),
            "no module {} in ropeline-eval",
            d.join("::")
        );
    }
    let mut crossings = Vec::new();
    for ((from, to), evidence) in &graph.edges {
        if from != to && demonstrators.contains(from) && demonstrators.contains(to) {
            crossings.push(format!(
                "  {} uses {}: {}:{} ({})",
                from.join("::"),
                to.join("::"),
                evidence.file.display(),
                evidence.line,
                evidence.path
            ));
        }
    }
    assert!(
        crossings.is_empty(),
        "demonstrators that use another; move what both need into demonstrator::demonstration:\n{}",
        crossings.join("\n")
    );
}

/// The 95 % intervals are drawn with one normal quantile and one Wilson interval,
/// `ropeline_eval::results`' `Z95` and `wilson95`, in libraries, examples and benches alike.
#[test]
fn the_95_percent_interval_has_one_definition() {
    let home = Path::new("stages/eval/src/results.rs");
    let mut copies = Vec::new();
    for (path, lines) in code_lines_under(&["src", "examples", "benches"]) {
        if path == home {
            continue;
        }
        for (n, code) in &lines {
            if code.contains("1.96") || code.contains("1.959") || code.contains("fn wilson") {
                copies.push(format!("{}:{n}: {}", path.display(), code.trim()));
            }
        }
    }
    assert!(
        copies.is_empty(),
        "a second copy of the 95 % normal quantile or the Wilson interval; use ropeline_eval::results::{{Z95, wilson95}}:\n{}",
        copies.join("\n")
    );
}
