//! `igc-zenoh`, the gateway that carries chosen topics of a run between its local iceoryx2
//! services and Zenoh key expressions `igc/<run>/<topic>`, so that the process set can be split
//! across hosts. The only crate of the workspace that links `zenoh`: the single-host path pays
//! nothing for it.
//!
//! - [`wire`]: the documented, versioned encoding of each sample type;
//! - [`topics`]: which topics exist, their keys, and which a part exports and imports;
//! - [`link`]: the liveliness of the two parts, their readiness, and the end of the run;
//! - [`session`]: the Zenoh session's settings;
//! - [`tls`]: the link's mutual TLS, from certificate files;
//! - [`export`]: the export side, on its own thread, woken by the local producers;
//! - [`import`]: the import side, published from Zenoh's callbacks;
//! - [`counts`]: the per-topic counters of `zenoh.json`;

#![warn(missing_docs)]

pub mod counts;
pub mod export;
pub mod import;
pub mod link;
pub mod session;
pub mod tls;
pub mod topics;
pub mod wire;

/// A Zenoh error as a sentence: its message without the source location Zenoh appends
/// (`... at /path/to/zenoh/src/file.rs:86.`).
pub fn in_words(e: &dyn std::fmt::Display) -> String {
    let text = e.to_string();
    let text = match text.find(" at /") {
        Some(i) => &text[..i],
        None => &text,
    };
    text.trim_end_matches('.')
        .replace("Str(\"", "")
        .replace("\")", "")
}
