//! Overhead camera frames (placeholder signature; implemented in its own change).
