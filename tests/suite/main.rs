//! Chorus's integration tests, as modules of one test binary: one link of
//! the whole stack instead of one per file, which is most of what a fresh
//! `cargo test` used to spend. Each module is one area; `cargo test NAME`
//! still picks a module (`cargo test music::`) or a test.

mod choreo;
mod clocks;
mod live;
mod loopback;
mod music;
mod nao;
mod procs;
mod protocol_doc;
mod scratch;
#[cfg(feature = "studio")]
mod shaders;
mod show;
#[cfg(feature = "studio")]
mod studio;
mod swarm;
mod sync_theory;
mod tempo;
