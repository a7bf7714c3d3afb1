//! Where joint commands go: a trace file, or a real NAO through NAOqi.
//!
//! The oscillator loop hands every command to a sink and never waits on it:
//! the NAOqi sink keeps only the newest command for its bridge, so a slow or
//! absent robot gets the current pose, never a queue of stale ones.

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use super::motion::JointCommand;

/// A sink failed (a fatal error: the agent stops, after the safe rest).
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The trace file could not be written.
    #[error("{}: {source}", path.display())]
    Trace {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The NAOqi bridge could not be started or fed.
    #[error("NAOqi bridge: {0}")]
    Bridge(String),
}

/// Receives the joint commands of one dance.
pub trait CommandSink: Send {
    /// Before the first loop: take the robot to `first` slowly.
    fn start(&mut self, first: &JointCommand) -> Result<(), SinkError>;
    /// One loop's command.
    fn command(&mut self, c: &JointCommand) -> Result<(), SinkError>;
    /// At the end (also after Ctrl-C or a fatal error): a safe rest.
    fn finish(&mut self) -> Result<(), SinkError>;
    /// What the robot last said of its body (a real robot's; `None` for a
    /// sink with no body).
    fn telemetry(&self) -> Option<crate::protocol::Telemetry> {
        None
    }
    /// The operator asked this robot to show itself (a NAO blinks its
    /// eyes); a sink with no body has nothing to show.
    fn identify(&mut self) {}
}

/// Writes every command as CSV rows: `time,joint,angle,duration` (one row
/// per joint).
pub struct TraceSink {
    path: PathBuf,
    out: BufWriter<File>,
}

/// The trace's header line.
pub const TRACE_HEADER: &str = "time,joint,angle,duration";

impl TraceSink {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path) -> Result<Self, SinkError> {
        let err = |source| SinkError::Trace {
            path: path.to_path_buf(),
            source,
        };
        let mut out = BufWriter::new(File::create(path).map_err(err)?);
        writeln!(out, "{TRACE_HEADER}").map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
        })
    }

    fn write(&mut self, c: &JointCommand) -> Result<(), SinkError> {
        for (j, a) in c.joints.iter().zip(&c.angles) {
            writeln!(self.out, "{:.6},{},{:.6},{:.3}", c.time, j.name(), a, c.duration_s).map_err(|source| {
                SinkError::Trace {
                    path: self.path.clone(),
                    source,
                }
            })?;
        }
        Ok(())
    }
}

impl CommandSink for TraceSink {
    fn start(&mut self, first: &JointCommand) -> Result<(), SinkError> {
        self.write(first)
    }

    fn command(&mut self, c: &JointCommand) -> Result<(), SinkError> {
        self.write(c)
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        self.out.flush().map_err(|source| SinkError::Trace {
            path: self.path.clone(),
            source,
        })
    }
}
