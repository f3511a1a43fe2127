//! tsph-io's integration tests that run scenes, one test binary (each
//! integration-test file is its own binary otherwise, each instantiating and
//! optimising the run loop and the scheme again): each file below is a
//! module (run one with a filter on its name, e.g. `cargo nextest run -p
//! tsph-io -E 'test(/^resume::/)'`). `fuzz.rs` and `frame_memory.rs` stay
//! binaries of their own: each installs its own global allocator.

mod jitter;
mod pieces;
mod points;
mod resume;
