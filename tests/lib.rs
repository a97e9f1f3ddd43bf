//! Helpers for gprl's end-to-end tests, which live in `tests/tests/` and start the real `gprl` and
//! `gprl-worker` binaries.
