//! The module-graph checker on small crates held in memory: it must find the loops it claims to
//! find and stay quiet about the patterns it documents as no dependency.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::modgraph::{CrateGraph, ModPath, load_crate};

fn graph(files: &[(&str, &str)]) -> CrateGraph {
    let sources: HashMap<PathBuf, String> = files.iter().map(|(p, s)| (PathBuf::from(p), s.to_string())).collect();
    let read = move |p: &Path| sources.get(p).cloned();
    load_crate("demo", Path::new("src/lib.rs"), &read).unwrap_or_else(|e| panic!("{e}"))
}

fn module(path: &str) -> ModPath {
    path.split("::").filter(|s| !s.is_empty()).map(str::to_string).collect()
}

fn has_edge(g: &CrateGraph, from: &str, to: &str) -> bool {
    g.edges.contains_key(&(module(from), module(to)))
}

/// The loops as `a -> b -> a` strings.
fn loops(g: &CrateGraph) -> Vec<String> {
    g.cycles()
        .iter()
        .map(|c| {
            c.walk
                .iter()
                .map(|m| if m.is_empty() { "crate".into() } else { m.join("::") })
                .collect::<Vec<_>>()
                .join(" -> ")
        })
        .collect()
}

#[test]
fn two_siblings_importing_each_other_are_a_loop() {
    let g = graph(&[
        ("src/lib.rs", "pub mod a;\npub mod b;\n"),
        ("src/a.rs", "use crate::b::B;\npub struct A(B);\n"),
        ("src/b.rs", "pub struct B;\npub fn f(_: &crate::a::A) {}\n"),
    ]);
    assert_eq!(loops(&g), ["a -> b -> a"]);
    let text = g.describe(&g.cycles()[0]);
    assert!(text.contains("src/a.rs:1 uses crate::b::B"), "{text}");
    assert!(text.contains("src/b.rs:2 uses crate::a::A"), "{text}");
}

#[test]
fn a_longer_loop_is_found_whole() {
    let g = graph(&[
        ("src/lib.rs", "mod a; mod b; mod c;"),
        ("src/a.rs", "use super::b::f;"),
        ("src/b.rs", "pub fn f() { crate::c::g() }"),
        ("src/c.rs", "pub fn g() {} fn h() { self::g(); super::a::x(); }"),
    ]);
    assert_eq!(loops(&g), ["a -> b -> c -> a"]);
}

#[test]
fn a_parent_re_exporting_its_children_is_no_loop() {
    let g = graph(&[
        (
            "src/lib.rs",
            "pub mod card;\npub mod train;\npub use card::Card;\npub use train::{train, Config};\n\
             pub enum Error { Io }\npub type Result<T> = std::result::Result<T, Error>;\n",
        ),
        ("src/card.rs", "use crate::{Error, Result};\npub struct Card;\n"),
        (
            "src/train.rs",
            "use crate::Card;\nuse crate::Result;\npub struct Config;\npub fn train() {}\n",
        ),
    ]);
    assert!(loops(&g).is_empty(), "{:?}", loops(&g));
    // Re-exported names resolve to the module that defines them.
    assert!(has_edge(&g, "train", "card"));
    assert!(has_edge(&g, "card", ""));
    assert!(!has_edge(&g, "", "card"));
}

#[test]
fn a_parent_calling_a_child_that_uses_its_items_is_a_loop() {
    let g = graph(&[
        (
            "src/lib.rs",
            "mod figures;\npub struct Report;\npub fn write(r: &Report) { figures::draw(r) }\n",
        ),
        ("src/figures.rs", "use super::Report;\npub fn draw(_: &Report) {}\n"),
    ]);
    assert_eq!(loops(&g), ["crate -> figures -> crate"]);
}

#[test]
fn a_test_module_using_its_parent_is_no_loop() {
    let g = graph(&[
        ("src/lib.rs", "pub mod a;\n"),
        (
            "src/a.rs",
            "pub fn f() {}\n#[cfg(test)]\nmod tests;\n#[cfg(test)]\nmod inline {\n    use super::*;\n}\n",
        ),
        ("src/a/tests.rs", "use super::*;\n#[test]\nfn t() { f() }\n"),
    ]);
    assert!(loops(&g).is_empty(), "{:?}", loops(&g));
    assert!(has_edge(&g, "a::tests", "a"));
    assert!(has_edge(&g, "a::inline", "a"));
}

#[test]
fn comments_strings_and_outside_crates_are_no_dependency() {
    let g = graph(&[
        ("src/lib.rs", "mod a;\nmod b;\n"),
        (
            "src/a.rs",
            "//! see [`crate::b::B`]\nuse serde::Serialize;\nuse ::b::Thing;\nfn f() { let _ = \"crate::b::B\"; }\n",
        ),
        ("src/b.rs", "use crate::a;\n"),
    ]);
    assert!(!has_edge(&g, "a", "b"));
    assert!(has_edge(&g, "b", "a"));
}

#[test]
fn a_module_named_through_an_import_or_glob_is_followed() {
    let g = graph(&[
        ("src/lib.rs", "mod report;\n"),
        ("src/report/mod.rs", "mod canvas;\nmod plots;\npub use canvas::Area;\n"),
        ("src/report/canvas.rs", "pub struct Area;\n"),
        ("src/report/plots.rs", "use super::*;\nfn draw(_: Area) {}\n"),
    ]);
    // The glob brings the parent's re-export, which leads to canvas.
    assert!(has_edge(&g, "report::plots", "report::canvas"));
    assert!(has_edge(&g, "report::plots", "report"));
    assert!(loops(&g).is_empty(), "{:?}", loops(&g));
}

#[test]
fn a_missing_module_file_is_an_error() {
    let sources = HashMap::from([(PathBuf::from("src/lib.rs"), "mod gone;".to_string())]);
    let read = move |p: &Path| sources.get(p).cloned();
    let err = load_crate("demo", Path::new("src/lib.rs"), &read).unwrap_err();
    assert!(err.contains("gone"), "{err}");
}

#[test]
fn a_field_named_like_a_child_module_is_no_use_of_it() {
    let g = graph(&[
        (
            "src/lib.rs",
            "mod figures;\npub struct Files { pub figures: Vec<u8> }\n",
        ),
        ("src/figures.rs", "use crate::Files;\npub fn f(_: Files) {}\n"),
    ]);
    assert!(loops(&g).is_empty(), "{:?}", loops(&g));
    let g = graph(&[
        (
            "src/lib.rs",
            "mod figures;\npub struct Files;\nfn g() { figures::f(Files) }\n",
        ),
        ("src/figures.rs", "use crate::Files;\npub fn f(_: Files) {}\n"),
    ]);
    assert_eq!(loops(&g), ["crate -> figures -> crate"]);
}

#[test]
fn a_tangle_names_every_module_in_it() {
    let g = graph(&[
        ("src/lib.rs", "mod a; mod b; mod c;"),
        ("src/a.rs", "use crate::b::B; pub struct A;"),
        ("src/b.rs", "use crate::a::A; use crate::c::C; pub struct B;"),
        ("src/c.rs", "use crate::b::B; pub struct C;"),
    ]);
    let found = g.cycles();
    assert_eq!(found.len(), 1, "one tangle");
    assert_eq!(found[0].group.len(), 3);
    let text = g.describe(&found[0]);
    assert!(text.contains("also in this tangle: demo::c (src/c.rs)"), "{text}");
}
