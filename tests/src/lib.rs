//! End-to-end tests of the swarm binaries live in `tests/`.
