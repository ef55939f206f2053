//! Helpers for the end-to-end tests in `tests/tests/`: build the workspace
//! binaries once and run them.
