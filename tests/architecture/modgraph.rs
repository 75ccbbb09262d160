//! The module graph of one crate, read from its sources, and the loops in it.
//!
//! Every module is a node: a file module (`foo.rs`, `foo/mod.rs`) and an inline one (`mod tests {
//! … }`) alike, so a parent and its children are separate nodes. An edge `a → b` means code in `a`
//! names an item that `b` defines, through any of:
//!
//! - a private `use` (always: the compiler rejects unused ones, and a trait import is never named);
//! - a `pub use` whose name the module's own code also uses (a pure re-export is no dependency);
//! - a private glob `use x::*` (an edge to `x`; a `pub use x::*` re-export is none);
//! - a path in code: `crate::…`, `self::…`, `super::…`, or one starting with a child module's or an
//!   imported name.
//!
//! Names are followed through re-exports to the module that defines them: `use crate::Card` where
//! `lib.rs` says `pub use card::Card` is an edge to `card`, not to the crate root. So the usual
//! false loop, a parent that re-exports its children while they use items it defines (`crate::Error`),
//! is not a loop: declaring `mod child;` and re-exporting are not dependencies. A parent whose own
//! code calls into a child that uses items the parent defines IS a loop (two files that import each
//! other); the fix is to move those items into a module below both (`error.rs`, `records.rs`).
//!
//! Not understood (so not edges): names brought in by macros, `pub(in path)` visibilities, `#[path]`
//! attributes (refused with an error instead of guessed). A local variable named like an imported
//! name or a child module counts as a use of it: an over-approximation, never a missed edge.

use std::collections::{BTreeMap, BTreeSet, HashSet, VecDeque};
use std::path::{Path, PathBuf};

use super::lexer::{Tok, Token, tokenize};

/// A module's path inside its crate; the root is empty.
pub type ModPath = Vec<String>;

/// A path as written in a module, before resolution.
#[derive(Debug, Clone, PartialEq)]
enum Written {
    /// From the crate root (`crate::`, or `self::`/`super::` already applied).
    Absolute(Vec<String>),
    /// Starts with a name the module must resolve: a child module, an imported name, or something
    /// outside the crate (which resolves to nothing).
    Relative(Vec<String>),
}

#[derive(Debug, Clone)]
struct Import {
    name: String,
    path: Written,
    public: bool,
    line: usize,
}

#[derive(Debug, Clone)]
struct Glob {
    path: Written,
    public: bool,
    line: usize,
}

#[derive(Debug, Clone)]
struct Mention {
    path: Written,
    line: usize,
}

/// One module: what it defines, imports and names.
#[derive(Debug, Clone)]
pub struct Module {
    pub file: PathBuf,
    /// Items defined at the module's top level, child modules included.
    defined: HashSet<String>,
    imports: Vec<Import>,
    globs: Vec<Glob>,
    mentions: Vec<Mention>,
}

/// A loop of module dependencies.
#[derive(Debug, Clone, PartialEq)]
pub struct Loop {
    /// The shortest closed walk through the group's first module: first = last.
    pub walk: Vec<ModPath>,
    /// Every module that reaches every other one through the loop's edges, sorted.
    pub group: Vec<ModPath>,
}

/// Where an edge comes from, to say so when it is part of a loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Evidence {
    pub file: PathBuf,
    pub line: usize,
    pub path: String,
}

/// A crate's modules and the dependencies between them.
#[derive(Debug)]
pub struct CrateGraph {
    pub name: String,
    pub modules: BTreeMap<ModPath, Module>,
    /// For each edge, the first place in the source that makes it.
    pub edges: BTreeMap<(ModPath, ModPath), Evidence>,
}

/// Reads the crate whose root file is `root`, following `mod` declarations; `read` returns a
/// file's text (none if it does not exist).
pub fn load_crate(name: &str, root: &Path, read: &dyn Fn(&Path) -> Option<String>) -> Result<CrateGraph, String> {
    let mut modules = BTreeMap::new();
    let root_dir = root.parent().unwrap_or(Path::new("")).to_path_buf();
    let mut pending = vec![(Vec::new(), vec![root.to_path_buf()], root_dir)];
    while let Some((path, candidates, child_dir)) = pending.pop() {
        let Some((file, source)) = candidates.iter().find_map(|f| read(f).map(|s| (f.clone(), s))) else {
            return Err(format!(
                "{name}: module `{}` is declared but none of {candidates:?} exists",
                path.join("::")
            ));
        };
        let declared = parse_file(&path, &file, &child_dir, &source, &mut modules)?;
        pending.extend(declared);
    }
    let mut graph = CrateGraph {
        name: name.to_string(),
        modules,
        edges: BTreeMap::new(),
    };
    graph.edges = graph.compute_edges();
    Ok(graph)
}

/// A file module to read next: its path, the files it may be in, and where its children live.
type Declared = (ModPath, Vec<PathBuf>, PathBuf);

struct Frame {
    path: ModPath,
    /// The brace depth of the module's top level.
    depth: usize,
    child_dir: PathBuf,
}

const ITEM_KEYWORDS: [&str; 8] = ["fn", "struct", "enum", "trait", "type", "const", "static", "union"];

fn ident(tokens: &[Token], i: usize) -> Option<&str> {
    match tokens.get(i).map(|t| &t.tok) {
        Some(Tok::Ident(s)) => Some(s),
        _ => None,
    }
}

fn is(tokens: &[Token], i: usize, tok: &Tok) -> bool {
    tokens.get(i).map(|t| &t.tok) == Some(tok)
}

fn new_module(file: &Path) -> Module {
    Module {
        file: file.to_path_buf(),
        defined: HashSet::new(),
        imports: Vec::new(),
        globs: Vec::new(),
        mentions: Vec::new(),
    }
}

/// Parses one file module (and the inline modules in it) into `modules`; returns the file modules
/// it declares.
fn parse_file(
    path: &ModPath,
    file: &Path,
    child_dir: &Path,
    source: &str,
    modules: &mut BTreeMap<ModPath, Module>,
) -> Result<Vec<Declared>, String> {
    let tokens = tokenize(source);
    let path_attribute = tokens.windows(4).find(|w| {
        w[0].tok == Tok::Punct('#')
            && w[1].tok == Tok::Punct('[')
            && w[2].tok == Tok::Ident("path".into())
            && w[3].tok == Tok::Punct('=')
    });
    if let Some(attr) = path_attribute {
        return Err(format!(
            "{}:{}: `#[path]` is not understood by the architecture test; extend tests/architecture/modgraph.rs",
            file.display(),
            attr[0].line
        ));
    }
    let mut frames = vec![Frame {
        path: path.clone(),
        depth: 0,
        child_dir: child_dir.to_path_buf(),
    }];
    modules.insert(path.clone(), new_module(file));
    let mut declared = Vec::new();
    let (mut depth, mut i) = (0usize, 0usize);
    while i < tokens.len() {
        let frame = frames.last().map_or(path.clone(), |f| f.path.clone());
        let top_level = frames.last().is_some_and(|f| f.depth == depth);
        let module = modules.get_mut(&frame).ok_or("module frame without a module")?;
        match &tokens[i].tok {
            Tok::Punct('{') => depth += 1,
            Tok::Punct('}') => {
                if frames.len() > 1 && frames.last().is_some_and(|f| f.depth == depth) {
                    frames.pop();
                }
                depth = depth.saturating_sub(1);
            }
            Tok::Ident(w) if w == "mod" && top_level => {
                if let Some(name) = ident(&tokens, i + 1).map(str::to_string) {
                    module.defined.insert(name.clone());
                    let dir = frames.last().map_or(PathBuf::new(), |f| f.child_dir.clone());
                    let mut child = frame.clone();
                    child.push(name.clone());
                    if is(&tokens, i + 2, &Tok::Punct(';')) {
                        let candidates = vec![dir.join(format!("{name}.rs")), dir.join(&name).join("mod.rs")];
                        declared.push((child, candidates, dir.join(&name)));
                    } else if is(&tokens, i + 2, &Tok::Punct('{')) {
                        modules.insert(child.clone(), new_module(file));
                        depth += 1;
                        frames.push(Frame {
                            path: child,
                            depth,
                            child_dir: dir.join(&name),
                        });
                        i += 3;
                        continue;
                    }
                    i += 2;
                    continue;
                }
            }
            Tok::Ident(w) if w == "use" && !is(&tokens, i + 1, &Tok::Punct('<')) => {
                let public = is_public(&tokens, i);
                let (items, next) = parse_use_tree(&tokens, i + 1, Vec::new());
                for item in items {
                    add_use(module, &frame, item, public);
                }
                i = next;
                continue;
            }
            Tok::Ident(w) if top_level && ITEM_KEYWORDS.contains(&w.as_str()) => {
                if let Some(name) = ident(&tokens, i + 1) {
                    module.defined.insert(name.to_string());
                }
            }
            Tok::Ident(w) if w == "macro_rules" => {
                if let Some(name) = ident(&tokens, i + 2) {
                    module.defined.insert(name.to_string());
                }
            }
            Tok::Ident(_) => {
                let after_path_or_field = i > 0 && matches!(tokens[i - 1].tok, Tok::PathSep | Tok::Punct('.'));
                if !after_path_or_field {
                    let (segments, next) = path_segments(&tokens, i);
                    if let Some(path) = written(&frame, &segments) {
                        let is_path = segments.len() > 1 || !matches!(path, Written::Absolute(_));
                        if is_path {
                            module.mentions.push(Mention {
                                path,
                                line: tokens[i].line,
                            });
                        }
                    }
                    i = next;
                    continue;
                }
            }
            _ => {}
        }
        i += 1;
    }
    Ok(declared)
}

/// `a::b::c` from `i`: the identifiers joined by `::` (a `crate`, `self` or `super` alone, not
/// followed by `::`, is a visibility or a receiver and yields one segment).
fn path_segments(tokens: &[Token], mut i: usize) -> (Vec<String>, usize) {
    let mut segments = Vec::new();
    while let Some(seg) = ident(tokens, i) {
        segments.push(seg.to_string());
        i += 1;
        if is(tokens, i, &Tok::PathSep) && ident(tokens, i + 1).is_some() {
            i += 1;
        } else {
            break;
        }
    }
    (segments, i)
}

/// Whether the `use` at `i` is preceded by `pub` or `pub(…)`.
fn is_public(tokens: &[Token], i: usize) -> bool {
    if i == 0 {
        return false;
    }
    if ident(tokens, i - 1) == Some("pub") {
        return true;
    }
    if !is(tokens, i - 1, &Tok::Punct(')')) {
        return false;
    }
    let open = (0..i - 1).rev().find(|&k| is(tokens, k, &Tok::Punct('(')));
    open.is_some_and(|k| k > 0 && ident(tokens, k - 1) == Some("pub"))
}

/// One leaf of a `use` tree.
#[derive(Debug, Clone, PartialEq)]
struct UseItem {
    segments: Vec<String>,
    alias: Option<String>,
    glob: bool,
    line: usize,
}

/// Parses a use tree from `i` (after `use`, or inside braces) with the segments before it.
fn parse_use_tree(tokens: &[Token], mut i: usize, mut prefix: Vec<String>) -> (Vec<UseItem>, usize) {
    let mut items = Vec::new();
    if is(tokens, i, &Tok::PathSep) {
        prefix.push("::".into());
        i += 1;
    }
    loop {
        let line = tokens.get(i).map_or(0, |t| t.line);
        match tokens.get(i).map(|t| &t.tok) {
            Some(Tok::Ident(seg)) => {
                prefix.push(seg.clone());
                i += 1;
                if is(tokens, i, &Tok::PathSep) {
                    i += 1;
                    continue;
                }
                let mut alias = None;
                if ident(tokens, i) == Some("as") {
                    alias = ident(tokens, i + 1).map(str::to_string);
                    i += 2;
                }
                items.push(UseItem {
                    segments: prefix,
                    alias,
                    glob: false,
                    line,
                });
            }
            Some(Tok::Punct('*')) => {
                items.push(UseItem {
                    segments: prefix,
                    alias: None,
                    glob: true,
                    line,
                });
                i += 1;
            }
            Some(Tok::Punct('{')) => {
                i += 1;
                while i < tokens.len() && !is(tokens, i, &Tok::Punct('}')) {
                    let (inner, next) = parse_use_tree(tokens, i, prefix.clone());
                    items.extend(inner);
                    i = next;
                    if is(tokens, i, &Tok::Punct(',')) {
                        i += 1;
                    }
                }
                i += 1;
            }
            _ => {}
        }
        break;
    }
    (items, i)
}

/// A use path or code path made absolute where its start says how; `None` when it leaves the crate.
fn written(frame: &ModPath, segments: &[String]) -> Option<Written> {
    let first = segments.first()?;
    match first.as_str() {
        "::" | "$crate" => None,
        "crate" => Some(Written::Absolute(segments[1..].to_vec())),
        "self" => Some(Written::Absolute([frame.as_slice(), &segments[1..]].concat())),
        "super" => {
            let ups = segments.iter().take_while(|s| *s == "super").count();
            let base = frame.get(..frame.len().checked_sub(ups)?)?;
            Some(Written::Absolute([base, &segments[ups..]].concat()))
        }
        _ => Some(Written::Relative(segments.to_vec())),
    }
}

fn add_use(module: &mut Module, frame: &ModPath, item: UseItem, public: bool) {
    let mut segments = item.segments;
    let self_import = segments.last().is_some_and(|s| s == "self") && !item.glob;
    if self_import {
        segments.pop();
    }
    let Some(path) = written(frame, &segments) else {
        return;
    };
    if item.glob {
        module.globs.push(Glob {
            path,
            public,
            line: item.line,
        });
        return;
    }
    let name = item.alias.or_else(|| segments.last().cloned());
    if let Some(name) = name {
        module.imports.push(Import {
            name,
            path,
            public,
            line: item.line,
        });
    }
}

/// Resolution gives up after this many re-exports in a row (a loop of `pub use`).
const MAX_HOPS: usize = 16;

impl CrateGraph {
    fn compute_edges(&self) -> BTreeMap<(ModPath, ModPath), Evidence> {
        let mut edges = BTreeMap::new();
        for (from, module) in &self.modules {
            let mut add = |path: &Written, line: usize| {
                let Some(target) = self.absolute(from, path, true, 0).and_then(|abs| self.locate(&abs, 0)) else {
                    return;
                };
                if &target != from {
                    let shown = match path {
                        Written::Absolute(p) => format!("crate::{}", p.join("::")),
                        Written::Relative(p) => p.join("::"),
                    };
                    edges.entry((from.clone(), target)).or_insert(Evidence {
                        file: module.file.clone(),
                        line,
                        path: shown,
                    });
                }
            };
            for import in &module.imports {
                if !import.public || mentions_name(module, &import.name) {
                    add(&import.path, import.line);
                }
            }
            for glob in module.globs.iter().filter(|g| !g.public) {
                add(&glob.path, glob.line);
            }
            for mention in &module.mentions {
                // A lone name is a type or a value, never a module: a field or variable named like
                // a child module is no use of it.
                let lone_child = matches!(&mention.path, Written::Relative(p)
                    if p.len() == 1
                        && self.modules.contains_key(&[from.as_slice(), p.as_slice()].concat())
                        && !module.imports.iter().any(|im| im.name == p[0]));
                if !lone_child {
                    add(&mention.path, mention.line);
                }
            }
        }
        edges
    }

    /// A written path from the crate root, resolving its first name in `module`: a child module,
    /// an explicit import, or (with `globs`) a name a glob import brings.
    fn absolute(&self, module: &ModPath, path: &Written, globs: bool, hops: usize) -> Option<Vec<String>> {
        let segments = match path {
            Written::Absolute(p) => return Some(p.clone()),
            Written::Relative(p) => p,
        };
        let first = segments.first()?;
        let as_child = [module.as_slice(), std::slice::from_ref(first)].concat();
        if self.modules.contains_key(&as_child) {
            return Some([module.as_slice(), segments].concat());
        }
        if hops > MAX_HOPS {
            return None;
        }
        let m = self.modules.get(module)?;
        if let Some(import) = m.imports.iter().find(|im| &im.name == first) {
            let target = self.absolute(module, &import.path, false, hops + 1)?;
            return Some([target.as_slice(), &segments[1..]].concat());
        }
        if !globs {
            return None;
        }
        m.globs.iter().find_map(|glob| {
            let source = self.absolute(module, &glob.path, false, hops + 1)?;
            self.knows(&source, first)
                .then(|| [source.as_slice(), segments].concat())
        })
    }

    /// Whether the module at `path` has `name` in its namespace (defined, imported or a child).
    fn knows(&self, path: &ModPath, name: &str) -> bool {
        self.modules
            .get(path)
            .is_some_and(|m| m.defined.contains(name) || m.imports.iter().any(|im| im.name == name))
    }

    /// The module that defines what the absolute path `abs` names (following re-exports); `None`
    /// when a re-export leads out of the crate.
    fn locate(&self, abs: &[String], hops: usize) -> Option<ModPath> {
        let depth = (0..=abs.len())
            .rev()
            .find(|&k| self.modules.contains_key(&abs[..k]))
            .unwrap_or(0);
        let (module, rest) = abs.split_at(depth);
        let module_path = module.to_vec();
        let (Some(name), Some(m)) = (rest.first(), self.modules.get(&module_path)) else {
            return Some(module_path);
        };
        if m.defined.contains(name) || hops > MAX_HOPS {
            return Some(module_path);
        }
        if let Some(import) = m.imports.iter().find(|im| &im.name == name) {
            let target = self.absolute(&module_path, &import.path, false, 0)?;
            return self.locate(&[target.as_slice(), &rest[1..]].concat(), hops + 1);
        }
        for glob in &m.globs {
            if let Some(source) = self.absolute(&module_path, &glob.path, false, 0)
                && self.knows(&source, name)
            {
                return self.locate(&[source.as_slice(), rest].concat(), hops + 1);
            }
        }
        Some(module_path)
    }

    /// A module as the report shows it: `crate::a::b (path/to/b.rs)`.
    pub fn show(&self, path: &ModPath) -> String {
        let file = self
            .modules
            .get(path)
            .map(|m| m.file.display().to_string())
            .unwrap_or_default();
        let name = std::iter::once(self.name.as_str())
            .chain(path.iter().map(String::as_str))
            .collect::<Vec<_>>()
            .join("::");
        format!("{name} ({file})")
    }

    /// Every loop: one closed walk (first = last) per group of modules that all reach each other,
    /// with the whole group.
    pub fn cycles(&self) -> Vec<Loop> {
        strongly_connected(self)
            .into_iter()
            .filter(|group| group.len() > 1)
            .filter_map(|mut group| {
                group.sort();
                let walk = shortest_cycle(self, &group)?;
                Some(Loop { walk, group })
            })
            .collect()
    }

    /// A loop with the evidence for each of its edges, for a failure message.
    pub fn describe(&self, found: &Loop) -> String {
        let mut out = found
            .walk
            .iter()
            .map(|m| self.show(m))
            .collect::<Vec<_>>()
            .join("\n    → ");
        for pair in found.walk.windows(2) {
            if let Some(e) = self.edges.get(&(pair[0].clone(), pair[1].clone())) {
                out.push_str(&format!("\n      {}:{} uses {}", e.file.display(), e.line, e.path));
            }
        }
        if found.group.len() + 1 > found.walk.len() {
            let others: Vec<String> = found
                .group
                .iter()
                .filter(|m| !found.walk.contains(m))
                .map(|m| self.show(m))
                .collect();
            out.push_str(&format!("\n      (also in this tangle: {})", others.join(", ")));
        }
        out
    }

    /// The modules `from` depends on.
    pub fn targets<'a>(&'a self, from: &'a ModPath) -> impl Iterator<Item = (&'a ModPath, &'a Evidence)> + 'a {
        self.edges
            .iter()
            .filter(move |((f, _), _)| f == from)
            .map(|((_, t), e)| (t, e))
    }
}

fn mentions_name(module: &Module, name: &str) -> bool {
    module
        .mentions
        .iter()
        .any(|m| matches!(&m.path, Written::Relative(p) if p.first().is_some_and(|f| f == name)))
}

/// Tarjan's strongly connected components, iteratively.
fn strongly_connected(graph: &CrateGraph) -> Vec<Vec<ModPath>> {
    let nodes: Vec<&ModPath> = graph.modules.keys().collect();
    let index_of: BTreeMap<&ModPath, usize> = nodes.iter().enumerate().map(|(i, n)| (*n, i)).collect();
    let mut succ = vec![Vec::new(); nodes.len()];
    for (from, to) in graph.edges.keys() {
        if let (Some(&f), Some(&t)) = (index_of.get(from), index_of.get(to)) {
            succ[f].push(t);
        }
    }
    let n = nodes.len();
    let (mut index, mut low, mut on_stack) = (vec![usize::MAX; n], vec![0; n], vec![false; n]);
    let (mut stack, mut groups, mut counter) = (Vec::new(), Vec::new(), 0);
    for start in 0..n {
        if index[start] != usize::MAX {
            continue;
        }
        let mut work = vec![(start, 0usize)];
        while let Some((v, child)) = work.pop() {
            if child == 0 {
                index[v] = counter;
                low[v] = counter;
                counter += 1;
                stack.push(v);
                on_stack[v] = true;
            }
            if let Some(&w) = succ[v].get(child) {
                work.push((v, child + 1));
                if index[w] == usize::MAX {
                    work.push((w, 0));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
                continue;
            }
            if low[v] == index[v] {
                let mut group = Vec::new();
                while let Some(w) = stack.pop() {
                    on_stack[w] = false;
                    group.push(nodes[w].clone());
                    if w == v {
                        break;
                    }
                }
                groups.push(group);
            }
            if let Some(&(parent, _)) = work.last() {
                low[parent] = low[parent].min(low[v]);
            }
        }
    }
    groups
}

/// The shortest loop through the group's first module, staying inside the group.
fn shortest_cycle(graph: &CrateGraph, group: &[ModPath]) -> Option<Vec<ModPath>> {
    let members: BTreeSet<&ModPath> = group.iter().collect();
    let start = group.iter().min()?;
    let mut came_from: BTreeMap<&ModPath, &ModPath> = BTreeMap::new();
    let mut seen = BTreeSet::from([start]);
    let mut queue = VecDeque::from([start]);
    while let Some(v) = queue.pop_front() {
        for (w, _) in graph.targets(v) {
            if w == start {
                let mut walk = vec![v.clone()];
                let mut at = v;
                while let Some(&prev) = came_from.get(at) {
                    walk.push(prev.clone());
                    at = prev;
                }
                walk.reverse();
                walk.push(start.clone());
                return Some(walk);
            }
            if members.contains(w) && seen.insert(w) {
                came_from.insert(w, v);
                queue.push_back(w);
            }
        }
    }
    None
}
