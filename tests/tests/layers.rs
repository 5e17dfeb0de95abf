//! The layers of every crate of the workspace: no import circle between a crate's top-level
//! modules.
//!
//! For each crate root (`src/lib.rs`, `src/main.rs`, `src/bin/*.rs`) the test follows the `mod`
//! declarations to the crate's files, and reads the paths each top-level module names:
//! `use crate::x::...` (grouped trees too), `crate::x::...` in code, `super::` chains, and in the
//! crate root the bare `x::` of a module it declares. A submodule counts as the top-level module
//! it lives in; code at the crate root that is not in a module is the node `(root)`; a module
//! written inline in the crate root (`pub mod testing { .. }`) is a node of its own. Comments,
//! strings and `#[cfg(test)]` items are left out (a test may reach up the layers), and so is
//! `crate::name!`: an exported macro lives at the crate root whichever module defines it.
//! The test fails naming each circle, with the file and line of every import on it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates' source folders, relative to the workspace root.
const CRATE_SOURCES: &[&str] = &[
    "core/src",
    "runtime/src",
    "mavlink/src",
    "tools/igc/src",
    "processes/plant/src",
    "processes/estimator/src",
    "processes/guidance/src",
    "processes/outer/src",
    "processes/inner/src",
    "processes/recorder/src",
    "processes/hil/src",
    "processes/gcs/src",
    "processes/zenoh/src",
    "tests/src",
    // The Python package's extension module (igc._igc).
    "python/src",
    // Its crate roots sit at the package root (lib.rs, and one file per example).
    "examples",
];

const ROOT: &str = "(root)";

/// One import: from a top-level module to another, where it is written.
#[derive(Clone, Debug)]
struct Edge {
    to: String,
    file: PathBuf,
    line: usize,
}

/// A crate's module graph: top-level module -> the imports it makes.
type Graph = BTreeMap<String, Vec<Edge>>;

/// `text` with comments, string and char literals replaced by spaces (newlines kept, so byte
/// offsets and line numbers stay those of the file).
fn strip(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = b.to_vec();
    let blank = |out: &mut Vec<u8>, from: usize, to: usize| {
        for c in &mut out[from..to.min(b.len())] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
    };
    let mut i = 0;
    while i < b.len() {
        let ident_before = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if b[i..].starts_with(b"//") {
            let end = b[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(b.len(), |p| i + p);
            blank(&mut out, i, end);
            i = end;
        } else if b[i..].starts_with(b"/*") {
            let (mut depth, mut j) = (1, i + 2);
            while j < b.len() && depth > 0 {
                if b[j..].starts_with(b"/*") {
                    depth += 1;
                    j += 2;
                } else if b[j..].starts_with(b"*/") {
                    depth -= 1;
                    j += 2;
                } else {
                    j += 1;
                }
            }
            blank(&mut out, i, j);
            i = j;
        } else if !ident_before && raw_string_start(&b[i..]).is_some() {
            let (hashes, open) = raw_string_start(&b[i..]).unwrap();
            let close: Vec<u8> = std::iter::once(b'"')
                .chain(std::iter::repeat_n(b'#', hashes))
                .collect();
            let body = i + open;
            let end = find(&b[body..], &close).map_or(b.len(), |p| body + p + close.len());
            blank(&mut out, i, end);
            i = end;
        } else if b[i] == b'"' {
            let mut j = i + 1;
            while j < b.len() && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            blank(&mut out, i, j + 1);
            i = j + 1;
        } else if b[i] == b'\'' {
            // A char literal ('x', '\n', '\u{..}') or a lifetime ('a): only the first is blanked.
            let end = if b.get(i + 1) == Some(&b'\\') {
                b[i + 2..]
                    .iter()
                    .position(|&c| c == b'\'')
                    .map(|p| i + 2 + p + 1)
            } else {
                let ch_len = text[i + 1..].chars().next().map_or(1, char::len_utf8);
                (b.get(i + 1 + ch_len) == Some(&b'\'')).then_some(i + 2 + ch_len)
            };
            match end {
                Some(end) => {
                    blank(&mut out, i, end);
                    i = end;
                }
                None => i += 1,
            }
        } else {
            i += 1;
        }
    }
    String::from_utf8(out).expect("only ASCII bytes were replaced")
}

/// If `b` starts a raw string (`r"`, `r#"`, `br#"`...), its number of `#` and the length of the
/// opening.
fn raw_string_start(b: &[u8]) -> Option<(usize, usize)> {
    let start = if b.starts_with(b"br") {
        2
    } else if b.starts_with(b"r") {
        1
    } else {
        return None;
    };
    let hashes = b[start..].iter().take_while(|&&c| c == b'#').count();
    (b.get(start + hashes) == Some(&b'"')).then_some((hashes, start + hashes + 1))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

fn is_ident(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// The end (exclusive) of the block whose `{` is at `open`.
fn block_end(b: &[u8], open: usize) -> usize {
    let mut depth = 0;
    for (j, &c) in b.iter().enumerate().skip(open) {
        match c {
            b'{' => depth += 1,
            b'}' => {
                depth -= 1;
                if depth == 0 {
                    return j + 1;
                }
            }
            _ => {}
        }
    }
    b.len()
}

/// `stripped` with every `#[cfg(test)]` item blanked (up to its `;` or its block's end), and the
/// names of the `mod x;` declared under `#[cfg(test)]` (their files are test code too).
fn drop_test_items(stripped: &str) -> (String, BTreeSet<String>) {
    let b = stripped.as_bytes();
    let mut out = b.to_vec();
    let mut test_mods = BTreeSet::new();
    let mut from = 0;
    while let Some(p) = find(&b[from..], b"#[cfg(test)]") {
        let start = from + p;
        let item = start + "#[cfg(test)]".len();
        let stop = b[item..]
            .iter()
            .position(|&c| c == b';' || c == b'{')
            .map_or(b.len(), |q| item + q);
        let end = if b.get(stop) == Some(&b'{') {
            block_end(b, stop)
        } else {
            stop + 1
        };
        let words: Vec<&str> = stripped[item..stop].split_whitespace().collect();
        if b.get(stop) == Some(&b';') {
            if let Some(i) = words.iter().position(|&w| w == "mod") {
                if let Some(name) = words.get(i + 1) {
                    test_mods.insert(name.to_string());
                }
            }
        }
        for c in &mut out[start..end.min(b.len())] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
        from = end.min(b.len());
    }
    (String::from_utf8(out).unwrap(), test_mods)
}

/// The `mod name;` declarations (file modules) and `mod name { .. }` blocks (inline modules, with
/// their byte range) of a stripped file.
fn mod_items(code: &str) -> (Vec<String>, Vec<(String, usize, usize)>) {
    let b = code.as_bytes();
    let (mut files, mut inline) = (Vec::new(), Vec::new());
    let mut from = 0;
    while let Some(p) = find(&b[from..], b"mod ") {
        let at = from + p;
        from = at + 4;
        if at > 0 && is_ident(b[at - 1]) {
            continue;
        }
        let name_start = at
            + 4
            + b[at + 4..]
                .iter()
                .take_while(|c| c.is_ascii_whitespace())
                .count();
        let name_len = b[name_start..].iter().take_while(|&&c| is_ident(c)).count();
        if name_len == 0 {
            continue;
        }
        let name = code[name_start..name_start + name_len].to_string();
        let after = name_start + name_len;
        let next = after
            + b[after..]
                .iter()
                .take_while(|c| c.is_ascii_whitespace())
                .count();
        match b.get(next) {
            Some(b';') => files.push(name),
            Some(b'{') => inline.push((name, next, block_end(b, next))),
            _ => {}
        }
    }
    (files, inline)
}

/// The paths a `use` tree names, each as its segments (`a::{b, c::d}` -> `a::b`, `a::c::d`).
fn expand_use(tree: &str) -> Vec<Vec<String>> {
    // One space between words (`Y as Z`), none around the punctuation of the tree.
    let mut tree = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    for (spaced, tight) in [
        (" ::", "::"),
        (":: ", "::"),
        (" {", "{"),
        ("{ ", "{"),
        (" }", "}"),
        ("} ", "}"),
        (" ,", ","),
        (", ", ","),
    ] {
        tree = tree.replace(spaced, tight);
    }
    let mut paths = Vec::new();
    expand_into(&tree, &mut Vec::new(), &mut paths);
    paths
}

fn expand_into(tree: &str, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    let Some(open) = tree.find('{') else {
        let mut path = prefix.clone();
        path.extend(
            tree.split("::")
                .filter(|s| !s.is_empty())
                .map(|s| s.split(' ').next().unwrap().to_string()),
        );
        out.push(path);
        return;
    };
    let depth = prefix.len();
    prefix.extend(
        tree[..open]
            .split("::")
            .filter(|s| !s.is_empty())
            .map(str::to_string),
    );
    let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
    let (mut level, mut start) = (0, 0);
    for (i, c) in inner
        .char_indices()
        .chain(std::iter::once((inner.len(), ',')))
    {
        match c {
            '{' => level += 1,
            '}' => level -= 1,
            ',' if level == 0 => {
                let part = &inner[start..i];
                if !part.is_empty() {
                    expand_into(part, prefix, out);
                }
                start = i + 1;
            }
            _ => {}
        }
    }
    prefix.truncate(depth);
}

/// A crate's top-level module of the path `segments`, written in module `here` (its full module
/// path, empty at the root): `None` for an external or same-module path.
fn resolve(here: &[String], segments: &[String], top_mods: &BTreeSet<String>) -> Option<String> {
    let mut at: Vec<String> = here.to_vec();
    let mut rest = segments;
    match rest.first().map(String::as_str) {
        Some("crate") => {
            at.clear();
            rest = &rest[1..];
        }
        Some("super") | Some("self") => {
            while let Some(s) = rest.first() {
                match s.as_str() {
                    "super" => {
                        at.pop();
                    }
                    "self" => {}
                    _ => break,
                }
                rest = &rest[1..];
            }
        }
        // A bare path names a module only at the root (elsewhere: a child module or a crate).
        Some(first) if here.is_empty() && top_mods.contains(first) => {}
        _ => return None,
    }
    if let Some(top) = at.first() {
        return Some(top.clone());
    }
    match rest.first() {
        Some(name) if top_mods.contains(name) => Some(name.clone()),
        Some(name) if name.ends_with('!') || name == "*" => None,
        Some(_) => Some(ROOT.to_string()),
        None => None,
    }
}

/// One file of a crate: its module path and where it lies.
struct SourceFile {
    module: Vec<String>,
    path: PathBuf,
}

/// The files of the crate whose root is `root`, following its `mod x;` declarations (test
/// modules left out).
fn crate_files(root: &Path) -> Vec<SourceFile> {
    let mut files = Vec::new();
    let mut todo = vec![SourceFile {
        module: Vec::new(),
        path: root.to_path_buf(),
    }];
    while let Some(file) = todo.pop() {
        let text = std::fs::read_to_string(&file.path)
            .unwrap_or_else(|e| panic!("{}: {e}", file.path.display()));
        let (code, test_mods) = drop_test_items(&strip(&text));
        let (children, _) = mod_items(&code);
        // The folder of a file's child modules: beside a crate root or `mod.rs`, else `x/`.
        let stem = file.path.file_stem().unwrap().to_string_lossy().to_string();
        let dir = file.path.parent().unwrap();
        let child_dir = if file.module.is_empty() || stem == "mod" {
            dir.to_path_buf()
        } else {
            dir.join(&stem)
        };
        for child in children.into_iter().filter(|c| !test_mods.contains(c)) {
            let flat = child_dir.join(format!("{child}.rs"));
            let path = if flat.exists() {
                flat
            } else {
                child_dir.join(&child).join("mod.rs")
            };
            assert!(
                path.exists(),
                "{}: `mod {child};` has no file",
                file.path.display()
            );
            let mut module = file.module.clone();
            module.push(child);
            todo.push(SourceFile { module, path });
        }
        files.push(file);
    }
    files
}

/// The module graph of the crate whose root file is `root`.
fn crate_graph(root: &Path) -> Graph {
    let files = crate_files(root);
    let top_mods = top_modules(root);
    let mut graph = Graph::new();
    for file in &files {
        let text = std::fs::read_to_string(&file.path).unwrap();
        let code = drop_test_items(&strip(&text)).0;
        let (_, inline) = mod_items(&code);
        // The full module path at byte `at`: the file's, then the inline modules around `at`.
        let module_at = |at: usize| {
            let mut m = file.module.clone();
            m.extend(
                inline
                    .iter()
                    .filter(|(_, s, e)| *s <= at && at < *e)
                    .map(|(n, _, _)| n.clone()),
            );
            m
        };
        let line_of = |at: usize| text[..at].matches('\n').count() + 1;
        for (at, segments) in paths_named(&code, &top_mods) {
            let here = module_at(at);
            let from = here.first().cloned().unwrap_or_else(|| ROOT.to_string());
            if let Some(to) = resolve(&here, &segments, &top_mods).filter(|to| *to != from) {
                graph.entry(from).or_default().push(Edge {
                    to,
                    file: file.path.clone(),
                    line: line_of(at),
                });
            }
        }
    }
    graph
}

/// The paths that stripped `code` names, with their byte offset: each path of a `use` tree,
/// then `crate::`/`super::`/`self::` paths and bare `module::` paths in code.
fn paths_named(code: &str, top_mods: &BTreeSet<String>) -> Vec<(usize, Vec<String>)> {
    let b = code.as_bytes();
    let mut found = Vec::new();
    let mut rest = b.to_vec();
    let mut from = 0;
    while let Some(p) = find(&b[from..], b"use ") {
        let at = from + p;
        from = at + 4;
        if at > 0 && (is_ident(b[at - 1]) || b[at - 1] == b'$') {
            continue;
        }
        let end = b[at..]
            .iter()
            .position(|&c| c == b';')
            .map_or(b.len(), |q| at + q);
        for path in expand_use(&code[at + 4..end]) {
            found.push((at, path));
        }
        rest[at..end].fill(b' ');
        from = end;
    }
    let rest = String::from_utf8(rest).unwrap();
    let rb = rest.as_bytes();
    for (i, _) in rest.match_indices("::") {
        // The path's start: back over `ident::` pairs to its first segment.
        let mut start = i;
        loop {
            let word = rb[..start]
                .iter()
                .rev()
                .take_while(|&&c| is_ident(c))
                .count();
            if word == 0 {
                break;
            }
            start -= word;
            if start >= 2 && &rb[start - 2..start] == b"::" {
                start -= 2;
            } else {
                break;
            }
        }
        if start >= 2 && &rb[start - 2..start] == b"::"
            || start == i
            || (start > 0 && rb[start - 1] == b'$')
        {
            continue;
        }
        // Only the first `::` of a path starts it (the loop meets each of its `::`).
        let first_end = start + rb[start..].iter().take_while(|&&c| is_ident(c)).count();
        if first_end != i {
            continue;
        }
        let first = &rest[start..i];
        if !matches!(first, "crate" | "super" | "self") && !top_mods.contains(first) {
            continue;
        }
        let mut segments = vec![first.to_string()];
        let mut j = i;
        while rb[j..].starts_with(b"::") {
            let len = rb[j + 2..].iter().take_while(|&&c| is_ident(c)).count();
            let mut seg = rest[j + 2..j + 2 + len].to_string();
            if rb.get(j + 2 + len) == Some(&b'!') {
                seg.push('!');
            }
            segments.push(seg);
            j += 2 + len;
            if len == 0 {
                break;
            }
        }
        found.push((start, segments));
    }
    found
}

/// A circle of each strongly connected part of `graph` with more than one module: the modules
/// along it (first repeated at the end), and all the modules of the part.
fn circles(graph: &Graph) -> Vec<(Vec<String>, BTreeSet<String>)> {
    let nodes: BTreeSet<&String> = graph
        .keys()
        .chain(graph.values().flatten().map(|e| &e.to))
        .collect();
    let reach = |from: &String| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(n) = todo.pop() {
            for e in graph.get(&n).into_iter().flatten() {
                if seen.insert(e.to.clone()) {
                    todo.push(e.to.clone());
                }
            }
        }
        seen
    };
    let reached: BTreeMap<&String, BTreeSet<String>> =
        nodes.iter().map(|&n| (n, reach(n))).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for &n in &nodes {
        if done.contains(n) || !reached[n].contains(n) {
            continue;
        }
        let part: BTreeSet<String> = reached[n]
            .iter()
            .filter(|m| reached[m].contains(n))
            .cloned()
            .collect();
        done.extend(part.iter().cloned());
        let circle = shortest_circle(graph, n, &part);
        out.push((circle, part));
    }
    out
}

/// The shortest circle through `start` within `part` (breadth first).
fn shortest_circle(graph: &Graph, start: &String, part: &BTreeSet<String>) -> Vec<String> {
    let mut came_from: BTreeMap<String, String> = BTreeMap::new();
    let mut queue = std::collections::VecDeque::from([start.clone()]);
    while let Some(n) = queue.pop_front() {
        for e in graph
            .get(&n)
            .into_iter()
            .flatten()
            .filter(|e| part.contains(&e.to))
        {
            if e.to == *start {
                // Back from `n` to `start`, then turned around and closed.
                let mut path = vec![n.clone()];
                while path.last() != Some(start) {
                    path.push(came_from[path.last().unwrap()].clone());
                }
                path.reverse();
                path.push(start.clone());
                return path;
            }
            if !came_from.contains_key(&e.to) && e.to != *start {
                came_from.insert(e.to.clone(), n.clone());
                queue.push_back(e.to.clone());
            }
        }
    }
    unreachable!("{start} is on a circle of its part")
}

/// A circle as text: each import on it with where it is written.
fn describe(graph: &Graph, circle: &[String], workspace: &Path) -> String {
    let mut text = circle.join(" -> ");
    for hop in circle.windows(2) {
        let edges: Vec<String> = graph[&hop[0]]
            .iter()
            .filter(|e| e.to == hop[1])
            .map(|e| {
                format!(
                    "{}:{}",
                    e.file.strip_prefix(workspace).unwrap_or(&e.file).display(),
                    e.line
                )
            })
            .collect();
        text += &format!("\n    {} -> {}: {}", hop[0], hop[1], edges.join(", "));
    }
    text
}

/// The crate roots in a crate's source folder.
fn crate_roots(src: &Path) -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = ["lib.rs", "main.rs"]
        .iter()
        .map(|f| src.join(f))
        .filter(|p| p.exists())
        .collect();
    if let Ok(bins) = std::fs::read_dir(src.join("bin")) {
        for entry in bins.flatten() {
            let p = entry.path();
            let main = p.join("main.rs");
            if p.extension().is_some_and(|e| e == "rs") {
                roots.push(p);
            } else if main.exists() {
                roots.push(main);
            }
        }
    }
    roots.sort();
    roots
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The circles of every crate rooted in `src` (a workspace-relative folder), as text.
fn circles_in(src: &str) -> Vec<String> {
    let workspace = workspace_root();
    let mut found = Vec::new();
    for root in crate_roots(&workspace.join(src)) {
        let graph = crate_graph(&root);
        for (circle, part) in circles(&graph) {
            let name = root.strip_prefix(&workspace).unwrap().display().to_string();
            let members: Vec<&str> = part.iter().map(String::as_str).collect();
            found.push(format!(
                "{name}: {}
    (modules importing each other: {})",
                describe(&graph, &circle, &workspace),
                members.join(", ")
            ));
        }
    }
    found
}

fn assert_no_circle(src: &str) {
    let found = circles_in(src);
    assert!(
        found.is_empty(),
        "import circles between top-level modules:\n{}",
        found.join("\n")
    );
}

/// The core's floors, bottom first: a module imports only from its own floor or one below, so
/// the layers the book describes stay the code's (e.g. `tuning` speaks plain changes, and only
/// `msg`, a floor up, knows the wire samples they become).
const CORE_FLOORS: &[(&str, &[&str])] = &[
    (
        "leaves",
        &["fault", "quat", "spec", "rotors", "vehicle", "param"],
    ),
    (
        "laws",
        &[
            "curve",
            "obstacle",
            "wind",
            "plant",
            "field",
            "control",
            "failsafe",
            "flight",
            "sensors",
            "estimator",
        ],
    ),
    ("scenario", &["scenario", "schedule", "scene", "testing"]),
    ("tuning", &["tuning"]),
    ("wire samples", &["msg"]),
    ("nodes and runs", &["node", "sim", "log", "metrics", ROOT]),
];

/// The top-level modules the crate root `root` declares (files and inline ones).
fn top_modules(root: &Path) -> BTreeSet<String> {
    let root_text = drop_test_items(&strip(&std::fs::read_to_string(root).unwrap())).0;
    let (files, inline) = mod_items(&root_text);
    files
        .into_iter()
        .chain(inline.into_iter().map(|m| m.0))
        .collect()
}

/// What breaks `floors` in the crate rooted at `root`: each module on no floor, and each import
/// that reaches up a floor, with where it is written.
fn floor_violations(root: &Path, floors: &[(&str, &[&str])]) -> Vec<String> {
    let floor_of = |m: &str| floors.iter().position(|(_, ms)| ms.contains(&m));
    // Workspace-relative paths (a scratch crate's relative to its root).
    let (workspace, scratch) = (workspace_root(), root.parent().unwrap());
    let shown = |f: &Path| {
        let relative = f
            .strip_prefix(&workspace)
            .or_else(|_| f.strip_prefix(scratch));
        relative.unwrap_or(f).display().to_string()
    };
    let mut found: Vec<String> = top_modules(root)
        .into_iter()
        .filter(|m| floor_of(m).is_none())
        .map(|m| format!("module `{m}` is on no floor: add it to one"))
        .collect();
    for (from, edges) in &crate_graph(root) {
        let Some(here) = floor_of(from) else { continue };
        for e in edges {
            match floor_of(&e.to) {
                Some(there) if there > here => found.push(format!(
                    "{from} ({}) imports {} ({}, a floor up) at {}:{}",
                    floors[here].0,
                    e.to,
                    floors[there].0,
                    shown(&e.file),
                    e.line
                )),
                _ => {}
            }
        }
    }
    found
}

#[test]
fn core_modules_import_only_their_floor_and_below() {
    let root = workspace_root().join("core/src/lib.rs");
    let found = floor_violations(&root, CORE_FLOORS);
    assert!(
        found.is_empty(),
        "core/src/lib.rs breaks CORE_FLOORS (tests/tests/layers.rs):\n{}",
        found.join("\n")
    );
}

#[test]
fn an_import_up_a_floor_and_a_module_on_none_are_named() {
    let root = scratch_crate(
        "floors",
        &[
            (
                "lib.rs",
                "pub mod low;
pub mod high;
pub mod stray;
",
            ),
            (
                "low.rs",
                "pub fn f() {}
fn g() { crate::high::h() }
",
            ),
            (
                "high.rs",
                "use crate::low::f;
pub fn h() {}
",
            ),
            ("stray.rs", ""),
        ],
    );
    let floors: &[(&str, &[&str])] = &[("bottom", &["low"]), ("top", &["high"])];
    let found = floor_violations(&root, floors);
    assert_eq!(
        found,
        [
            "module `stray` is on no floor: add it to one",
            "low (bottom) imports high (top, a floor up) at low.rs:2",
        ],
        "{found:?}"
    );
    std::fs::remove_dir_all(root.parent().unwrap()).unwrap();
}

#[test]
fn core_has_no_import_circle() {
    assert_no_circle("core/src");
}

#[test]
fn runtime_has_no_import_circle() {
    assert_no_circle("runtime/src");
}

#[test]
fn mavlink_has_no_import_circle() {
    assert_no_circle("mavlink/src");
}

#[test]
fn the_igc_tool_has_no_import_circle() {
    assert_no_circle("tools/igc/src");
}

#[test]
fn processes_and_tests_have_no_import_circle() {
    for src in CRATE_SOURCES.iter().filter(|s| {
        s.starts_with("processes/")
            || s.starts_with("tests/")
            || s.starts_with("examples")
            || s.starts_with("python/")
    }) {
        assert_no_circle(src);
    }
}

#[test]
fn every_workspace_crate_is_read() {
    // A crate added to the workspace but not to CRATE_SOURCES would go unchecked.
    let manifest = std::fs::read_to_string(workspace_root().join("Cargo.toml")).unwrap();
    let members = manifest
        .split("members = [")
        .nth(1)
        .unwrap()
        .split(']')
        .next()
        .unwrap();
    for member in members
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .filter(|m| !m.is_empty())
    {
        let src = format!("{member}/src");
        assert!(
            CRATE_SOURCES.contains(&src.as_str()) || CRATE_SOURCES.contains(&member),
            "workspace member {member} is not in CRATE_SOURCES"
        );
    }
}

/// Writes the files of a made-up crate under a fresh folder and returns its root file.
fn scratch_crate(name: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("igc-layers-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for (path, text) in files {
        let p = dir.join(path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    dir.join("lib.rs")
}

#[test]
fn a_circle_through_grouped_uses_super_and_inline_paths_is_found() {
    let root = scratch_crate(
        "circle",
        &[
            ("lib.rs", "pub mod a;\npub mod b;\nmod c;\n"),
            ("a.rs", "use crate::{quat, b::{X, Y as Z}};\n"),
            ("b/mod.rs", "mod inner;\n"),
            ("b/inner.rs", "fn f() { let _ = super::super::c::g(); }\n"),
            ("c.rs", "pub fn g() -> u8 { crate::a::K }\n"),
        ],
    );
    let graph = crate_graph(&root);
    let found = circles(&graph);
    let circle: Vec<String> = ["a", "b", "c", "a"].into_iter().map(String::from).collect();
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].0, circle);
    let text = describe(&graph, &found[0].0, root.parent().unwrap());
    assert!(text.contains("b -> c: b/inner.rs:1"), "{text}");
    std::fs::remove_dir_all(root.parent().unwrap()).unwrap();
}

#[test]
fn comments_strings_tests_and_macros_make_no_import() {
    let root = scratch_crate(
        "quiet",
        &[
            ("lib.rs", "pub mod a;\npub mod b;\n#[macro_export]\nmacro_rules! say { () => { $crate::b::f() } }\n"),
            ("a.rs", "pub fn f() {}\n"),
            (
                "b.rs",
                "use crate::a::f; // crate::b\n/* use crate::a; */\nconst S: &str = \"crate::a::x\";\n\
                 const R: &str = r#\"use crate::a;\"#;\nfn g<'a>(x: &'a u8) -> char { crate::say!(); 'x' }\n\
                 #[cfg(test)]\nmod tests { use crate::a::f; }\n",
            ),
        ],
    );
    let graph = crate_graph(&root);
    let imports: Vec<(&String, &String)> = graph
        .iter()
        .flat_map(|(from, es)| es.iter().map(move |e| (from, &e.to)))
        .collect();
    assert_eq!(imports.len(), 1, "{imports:?}");
    assert_eq!((imports[0].0.as_str(), imports[0].1.as_str()), ("b", "a"));
    assert!(circles(&graph).is_empty());
    std::fs::remove_dir_all(root.parent().unwrap()).unwrap();
}
