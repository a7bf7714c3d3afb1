//! The robot's trace: one CSV row per oscillator step.
//!
//! ```text
//! unix_time,phi,x,y,coupled,n,kappa
//! 1765670400.125000,0.785398163,0.707106781,0.707106781,1,4,1
//! ```

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::core::StepOutcome;

/// The header line.
pub const HEADER: &str = "unix_time,phi,x,y,coupled,n,kappa";

/// One row of a trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Shared-clock time the state stands for.
    pub time: f64,
    /// Phase φ in (−π, π].
    pub phi: f64,
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// Coupled to a fresh mean.
    pub coupled: bool,
    /// N of the answer used.
    pub n: u32,
    /// κ of the answer used.
    pub kappa: f64,
}

impl TraceRow {
    /// The row for a loop iteration.
    pub fn from_outcome(o: &StepOutcome) -> Self {
        Self {
            time: o.state.time,
            phi: o.phase,
            x: o.state.x,
            y: o.state.y,
            coupled: o.coupled,
            n: o.n,
            kappa: o.kappa,
        }
    }
}

/// A trace file that could not be read.
#[derive(Debug, Error)]
pub enum TraceError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not a trace row.
    #[error("{path}:{line}: field `{field}`: {what}")]
    Bad {
        /// The file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// The field's name.
        field: &'static str,
        /// What is wrong.
        what: String,
    },
}

/// Writes a trace, buffered; flushed every few rows and when dropped.
pub struct TraceWriter {
    out: BufWriter<File>,
    rows_since_flush: u32,
}

impl TraceWriter {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        Ok(Self {
            out,
            rows_since_flush: 0,
        })
    }

    /// Appends a row; flushes every 10 rows so a killed process loses at most
    /// a tenth of a second at 100 Hz.
    pub fn write(&mut self, r: &TraceRow) -> std::io::Result<()> {
        writeln!(
            self.out,
            "{:.6},{:.9},{:.9},{:.9},{},{},{}",
            r.time,
            r.phi,
            r.x,
            r.y,
            u8::from(r.coupled),
            r.n,
            r.kappa
        )?;
        self.rows_since_flush += 1;
        if self.rows_since_flush >= 10 {
            self.rows_since_flush = 0;
            self.out.flush()?;
        }
        Ok(())
    }

    /// Flushes what is buffered.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Reads a whole trace. A last line cut short (the process was killed while
/// writing it) is skipped; any other bad line is an error naming it.
pub fn read_trace(path: &Path) -> Result<Vec<TraceRow>, TraceError> {
    let io = |source| TraceError::Io {
        path: path.to_owned(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    // A line without its newline at the very end is one the writer did not
    // finish (killed mid-write): that one, and only that one, may be cut.
    let unfinished = !text.is_empty() && !text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut rows = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        let lineno = i + 1;
        if i == 0 {
            if line.trim() != HEADER {
                return Err(TraceError::Bad {
                    path: path.to_owned(),
                    line: 1,
                    field: "header",
                    what: format!("expected `{HEADER}`"),
                });
            }
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        match parse_row(line) {
            Ok(r) => rows.push(r),
            Err(_) if unfinished && lineno == lines.len() => break,
            Err((field, what)) => {
                return Err(TraceError::Bad {
                    path: path.to_owned(),
                    line: lineno,
                    field,
                    what,
                })
            }
        }
    }
    Ok(rows)
}

fn parse_row(line: &str) -> Result<TraceRow, (&'static str, String)> {
    const NAMES: [&str; 7] = ["unix_time", "phi", "x", "y", "coupled", "n", "kappa"];
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != NAMES.len() {
        return Err(("row", format!("expected {} fields, found {}", NAMES.len(), f.len())));
    }
    let num = |i: usize| -> Result<f64, (&'static str, String)> {
        f[i].parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or((NAMES[i], format!("not a finite number: `{}`", f[i])))
    };
    let coupled = match f[4] {
        "0" => false,
        "1" => true,
        other => return Err((NAMES[4], format!("expected 0 or 1, found `{other}`"))),
    };
    let n = f[5]
        .parse()
        .map_err(|_| (NAMES[5], format!("not a count: `{}`", f[5])))?;
    Ok(TraceRow {
        time: num(0)?,
        phi: num(1)?,
        x: num(2)?,
        y: num(3)?,
        coupled,
        n,
        kappa: num(6)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_then_read_and_report_bad_lines() {
        let dir = std::env::temp_dir().join(format!("chorus-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let p = dir.join("t.csv");
        let row = TraceRow {
            time: 1765670400.125,
            phi: 0.5,
            x: 0.8,
            y: 0.47,
            coupled: true,
            n: 4,
            kappa: 1.5,
        };
        {
            let mut w = TraceWriter::create(&p).expect("create");
            w.write(&row).expect("write");
            w.write(&TraceRow { coupled: false, ..row }).expect("write");
        }
        let rows = read_trace(&p).expect("read");
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0], row);
        assert!(!rows[1].coupled);
        std::fs::write(&p, format!("{HEADER}\n1,2,3,4,1,4,1\n1,2,x,4,1,4,1\n1,2,3,4,1,4,1\n")).expect("write");
        let e = read_trace(&p).expect_err("bad line");
        assert!(e.to_string().contains(":3: field `x`"), "{e}");
        // A truncated last line (killed mid-write) is skipped.
        std::fs::write(&p, format!("{HEADER}\n1,2,3,4,1,4,1\n1,2,3")).expect("write");
        assert_eq!(read_trace(&p).expect("read").len(), 1);
        // A bad last line that was finished (its newline written) is an
        // error like any other, not dropped.
        std::fs::write(&p, format!("{HEADER}\n1,2,3,4,1,4,1\n1,2,3,4,1,nan,1\n")).expect("write");
        let e = read_trace(&p).expect_err("bad last line");
        assert!(e.to_string().contains(":3:"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
