//! Ctrl-C and SIGTERM: the launcher takes them itself (iceoryx2 must not), stops the set and
//! exits with 128 + the signal.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A stop request from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    Int,
    Term,
}

impl Signal {
    pub fn name(self) -> &'static str {
        match self {
            Signal::Int => "SIGINT",
            Signal::Term => "SIGTERM",
        }
    }

    /// The shell's convention: 128 + the signal number (130, 143).
    pub fn exit_code(self) -> i32 {
        128 + match self {
            Signal::Int => libc::SIGINT,
            Signal::Term => libc::SIGTERM,
        }
    }
}

/// Flags set by the signal handlers.
pub struct Interrupt {
    int: Arc<AtomicBool>,
    term: Arc<AtomicBool>,
}

impl Interrupt {
    pub fn install() -> std::io::Result<Interrupt> {
        let int = Arc::new(AtomicBool::new(false));
        let term = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGINT, int.clone())?;
        signal_hook::flag::register(signal_hook::consts::SIGTERM, term.clone())?;
        Ok(Interrupt { int, term })
    }

    /// The signal received so far, if any (SIGINT when both came).
    ///
    /// Asked after reaping: a Ctrl-C reaches the whole process group at once, and the launcher's
    /// handler has run before `wait4` returns a child that the same Ctrl-C ended, so that child
    /// is seen as interrupted, not as a death.
    pub fn received(&self) -> Option<Signal> {
        if self.int.load(Ordering::Relaxed) {
            Some(Signal::Int)
        } else if self.term.load(Ordering::Relaxed) {
            Some(Signal::Term)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_follow_the_shell() {
        assert_eq!(Signal::Int.exit_code(), 130);
        assert_eq!(Signal::Term.exit_code(), 143);
    }
}
