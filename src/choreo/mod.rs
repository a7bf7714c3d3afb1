//! Choreographies: the NAO model, keyframed tracks, files, validation,
//! Choregraphe import and export.
//!
//! * [`nao`]: joints, limits, speeds, forward kinematics (pure).
//! * [`model`]: the choreography and its sampler (pure).
//! * [`file`]: RON load and atomic save.
//! * [`validate`]: errors and warnings, each naming the track and time.
//! * [`choregraphe`]: import of XAR, CRG and Python exports; Python export.
//! * [`demo`]: the demo dance.

pub mod choregraphe;
pub mod demo;
pub mod edit;
pub mod file;
pub mod model;
pub mod nao;
pub mod show;
pub mod validate;

pub use file::{load, parse, save, to_ron, FileError};
pub use model::{BeatGrid, Choreography, Key, Music, Sampler, Tangent, Track, NAO_H25};
pub use nao::{forward_kinematics, Figure, Joint, Pose, JOINT_COUNT};
pub use validate::{validate, Finding, Severity};
