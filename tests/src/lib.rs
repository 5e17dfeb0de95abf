//! See `tests/`: integration tests that launch the process set.
