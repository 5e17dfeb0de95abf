//! The README and the book hold together: every relative link in `README.md` and
//! `docs/src/**/*.md` names a file that exists (a chapter's links stay inside the book, which is
//! all the rendered book has), every `#anchor` names a heading of its page (by mdBook's slug
//! rule, which GitHub's matches for these pages), every chapter is in `SUMMARY.md`, and the README
//! stays a front door (at most about 250 lines).

use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::{Component, Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("the workspace root")
}

/// The parser options mdBook 0.5 uses with its default `[output.html]` settings
/// (`mdbook-markdown`: smart punctuation and definition lists on).
fn options() -> Options {
    Options::ENABLE_TABLES
        | Options::ENABLE_FOOTNOTES
        | Options::ENABLE_STRIKETHROUGH
        | Options::ENABLE_TASKLISTS
        | Options::ENABLE_HEADING_ATTRIBUTES
        | Options::ENABLE_SMART_PUNCTUATION
        | Options::ENABLE_DEFINITION_LIST
}

/// mdBook's id of a heading's text (`mdbook-html`, `id_from_content`).
fn slug(text: &str) -> String {
    text.trim()
        .to_lowercase()
        .chars()
        .filter_map(|ch| {
            if ch.is_alphanumeric() || ch == '_' || ch == '-' {
                Some(ch)
            } else if ch.is_whitespace() {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

/// One link of a page: where it points and the line it is on.
struct Link {
    line: usize,
    dest: String,
}

/// What the link check needs of a page: its heading ids and its links.
struct Page {
    anchors: HashSet<String>,
    links: Vec<Link>,
}

fn read_page(path: &Path) -> Page {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let line_of = |offset: usize| text[..offset].matches('\n').count() + 1;
    let mut anchors = HashSet::new();
    let mut links = Vec::new();
    // The text of the heading being read, and its explicit `{#id}` if it has one.
    let mut heading: Option<(String, Option<String>)> = None;
    for (event, range) in Parser::new_ext(&text, options()).into_offset_iter() {
        match event {
            Event::Start(Tag::Heading { id, .. }) => {
                heading = Some((String::new(), id.map(|id| id.to_string())))
            }
            Event::Text(t) | Event::Code(t) => {
                if let Some((heading_text, _)) = heading.as_mut() {
                    heading_text.push_str(&t);
                }
            }
            Event::End(TagEnd::Heading(_)) => {
                let (heading_text, explicit) = heading.take().expect("a heading ends once");
                let id = explicit.unwrap_or_else(|| slug(&heading_text));
                anchors.insert(unique(&id, &anchors));
            }
            Event::Start(Tag::Link { dest_url, .. })
            | Event::Start(Tag::Image { dest_url, .. }) => links.push(Link {
                line: line_of(range.start),
                dest: dest_url.to_string(),
            }),
            _ => {}
        }
    }
    Page { anchors, links }
}

/// mdBook's suffix for a repeated heading: `id`, `id-1`, `id-2`, ...
fn unique(id: &str, used: &HashSet<String>) -> String {
    if !used.contains(id) {
        return id.to_string();
    }
    (1..)
        .map(|n| format!("{id}-{n}"))
        .find(|candidate| !used.contains(candidate))
        .expect("some suffix is free")
}

/// `a/b/../c` as `a/c`, without touching the file system.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

fn is_external(dest: &str) -> bool {
    dest.contains("://") || dest.starts_with("mailto:")
}

fn markdown_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let entries =
        std::fs::read_dir(dir).unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()));
    for entry in entries {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            markdown_files(&path, out);
        } else if path.extension().is_some_and(|ext| ext == "md") {
            out.push(path);
        }
    }
}

/// The pages checked: the README and every chapter file.
fn pages(root: &Path) -> BTreeMap<PathBuf, Page> {
    let mut files = vec![root.join("README.md")];
    markdown_files(&root.join("docs/src"), &mut files);
    files
        .into_iter()
        .map(|f| (f.clone(), read_page(&f)))
        .collect()
}

/// Every problem with one link, or none.
fn check_link(
    root: &Path,
    pages: &BTreeMap<PathBuf, Page>,
    from: &Path,
    link: &Link,
) -> Option<String> {
    let book = root.join("docs/src");
    let (path_part, anchor) = match link.dest.split_once('#') {
        Some((path, anchor)) => (path, Some(anchor)),
        None => (link.dest.as_str(), None),
    };
    let target = if path_part.is_empty() {
        from.to_path_buf()
    } else {
        normalize(
            &from
                .parent()
                .expect("a page is in a directory")
                .join(path_part),
        )
    };
    if from.starts_with(&book) && !target.starts_with(&book) {
        return Some(format!(
            "points outside the book (`docs/src`), which the rendered book lacks: {}",
            link.dest
        ));
    }
    if !target.exists() {
        return Some(format!("no such file: {}", link.dest));
    }
    let anchor = anchor?;
    let Some(page) = pages.get(&target) else {
        return Some(format!(
            "an anchor into a file that is not a checked page: {}",
            link.dest
        ));
    };
    if page.anchors.contains(anchor) {
        None
    } else {
        let mut known: Vec<&String> = page.anchors.iter().collect();
        known.sort();
        Some(format!(
            "no heading `#{anchor}` in {} (its headings: {})",
            target.strip_prefix(root).unwrap_or(&target).display(),
            known
                .iter()
                .map(|a| a.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    }
}

#[test]
fn every_relative_link_and_anchor_of_the_readme_and_the_book_resolves() {
    let root = root();
    let pages = pages(&root);
    assert!(pages.len() > 10, "only {} pages found", pages.len());
    let mut broken = Vec::new();
    let mut checked = 0;
    for (file, page) in &pages {
        for link in page.links.iter().filter(|l| !is_external(&l.dest)) {
            // An empty destination is a draft chapter in SUMMARY.md (`[Performance]()`).
            if link.dest.is_empty() && file.ends_with("docs/src/SUMMARY.md") {
                continue;
            }
            checked += 1;
            if let Some(problem) = check_link(&root, &pages, file, link) {
                let name = file.strip_prefix(&root).unwrap_or(file);
                broken.push(format!("{}:{}: {problem}", name.display(), link.line));
            }
        }
    }
    assert!(checked > 50, "only {checked} relative links found");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn every_chapter_file_is_in_the_summary() {
    let root = root();
    let book = root.join("docs/src");
    let summary = read_page(&book.join("SUMMARY.md"));
    let listed: BTreeSet<PathBuf> = summary
        .links
        .iter()
        .filter(|l| !l.dest.is_empty())
        .map(|l| normalize(&book.join(&l.dest)))
        .collect();
    let mut files = Vec::new();
    markdown_files(&book, &mut files);
    let missing: Vec<String> = files
        .iter()
        .filter(|f| !f.ends_with("SUMMARY.md") && !listed.contains(*f))
        .map(|f| f.strip_prefix(&root).unwrap_or(f).display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "chapter files mdBook would not render (not in docs/src/SUMMARY.md): {}",
        missing.join(", ")
    );
}

#[test]
fn the_readme_is_a_front_door() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let lines = readme.lines().count();
    assert!(
        lines <= 260,
        "README.md has {lines} lines: reference material belongs in the book (docs/src), the README at most about 250"
    );
    assert!(
        readme.contains("<!-- test-command -->") && readme.contains("<!-- /test-command -->"),
        "README.md lacks the test-command markers that .ci/run reads"
    );
}

#[test]
fn the_slug_rule_is_mdbooks() {
    // mdBook's own cases (`mdbook-html`, `it_normalizes_ids`), and headings of this book.
    assert_eq!(
        slug("`--passes`: add more rustdoc passes"),
        "--passes-add-more-rustdoc-passes"
    );
    assert_eq!(slug("Über"), "über");
    assert_eq!(slug("`log.csv`"), "logcsv");
    assert_eq!(
        slug("`tools/bench`: the set against the machine\u{2019}s floor"),
        "toolsbench-the-set-against-the-machines-floor"
    );
    let mut used = HashSet::new();
    for expected in ["figures", "figures-1", "figures-2"] {
        let id = unique("figures", &used);
        assert_eq!(id, expected);
        used.insert(id);
    }
}
