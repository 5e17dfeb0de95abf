//! The runtime's errors: what failed, said in words (the service, the file, the process), with
//! the library's own error after it in words, never as a raw type name
//! (`ServiceOpenError::DoesNotExist` reads `does not exist`).

use std::fmt;

/// The runtime's error: a message that says what failed and where (see [`Context`]).
pub type Error = Box<dyn std::error::Error>;

/// A result of the runtime (and of the processes built on it).
pub type Res<T> = Result<T, Error>;

/// Says where an error happened: `result.context("opening service igc/r1/state")?`.
pub trait Context<T> {
    /// The error, after `what` (the operation and the thing it failed on).
    fn context(self, what: impl fmt::Display) -> Result<T, Error>;
}

impl<T, E: fmt::Debug> Context<T> for Result<T, E> {
    fn context(self, what: impl fmt::Display) -> Result<T, Error> {
        self.map_err(|e| format!("{what}: {}", plain(&format!("{e:?}"))).into())
    }
}

/// A library error's debug name in words: `ServiceOpenError::DoesNotExist` becomes
/// `does not exist`, `Self::InterruptSignal` becomes `interrupt signal`.
fn plain(name: &str) -> String {
    let last = name.rsplit("::").next().unwrap_or(name);
    let mut out = String::new();
    for (i, c) in last.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push(' ');
        }
        out.extend(c.to_lowercase());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_library_error_name_becomes_words_with_where_it_happened() {
        #[derive(Debug)]
        #[allow(dead_code)]
        enum OpenError {
            DoesNotExist,
        }
        let r: Result<(), OpenError> = Err(OpenError::DoesNotExist);
        let e = r.context("opening service igc/r1/state").unwrap_err();
        assert_eq!(
            e.to_string(),
            "opening service igc/r1/state: does not exist"
        );
    }
}
