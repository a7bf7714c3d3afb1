//! The show's event log: joins, losses, alarms, the operator's commands,
//! imports and saves, kept while the studio runs and appended to a file
//! beside the show, a line an event, as they happen.

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// What kind of event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A robot or the leader came.
    Joined,
    /// An alarm was raised.
    Alarm,
    /// An alarm no longer holds.
    Cleared,
    /// The operator did something (κ, emergency stop, release).
    Operator,
    /// The studio did something (a save, an import, a robot added).
    Studio,
}

impl Kind {
    /// The word in the file.
    pub fn word(self) -> &'static str {
        match self {
            Self::Joined => "joined",
            Self::Alarm => "ALARM",
            Self::Cleared => "cleared",
            Self::Operator => "operator",
            Self::Studio => "studio",
        }
    }
}

/// One event.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Unix time, s.
    pub at: f64,
    /// Its kind.
    pub kind: Kind,
    /// What happened.
    pub text: String,
}

impl Entry {
    /// The file's line (without the newline): UTC time, kind, text, by tabs.
    pub fn line(&self) -> String {
        format!("{}\t{}\t{}", utc(self.at), self.kind.word(), self.text)
    }
}

/// Kept in memory, at most: the file has them all.
pub const KEPT: usize = 2000;

/// The log: the latest [`KEPT`] events, and the file they all go to.
#[derive(Debug, Default)]
pub struct EventLog {
    entries: VecDeque<Entry>,
    path: Option<PathBuf>,
    file: Option<File>,
    /// Why the file cannot be written, said once (and kept for the panel).
    pub file_error: Option<String>,
}

impl EventLog {
    /// A log that writes to `path` (appending; the folder is made). `None`:
    /// in memory only.
    pub fn to_file(path: Option<PathBuf>) -> Self {
        Self {
            path,
            ..Self::default()
        }
    }

    /// The file it writes, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Writes to `path` from now on (a show opened or saved under a new
    /// name); what came before stays in the old file.
    pub fn move_to(&mut self, path: PathBuf) {
        if self.path.as_deref() != Some(path.as_path()) {
            self.path = Some(path);
            self.file = None;
            self.file_error = None;
        }
    }

    /// Records an event at unix time `at`, and appends it to the file.
    pub fn push(&mut self, at: f64, kind: Kind, text: impl Into<String>) {
        let entry = Entry {
            at,
            kind,
            text: text.into(),
        };
        match kind {
            Kind::Alarm => tracing::warn!("{}", entry.text),
            _ => tracing::info!("{}", entry.text),
        }
        self.append(&entry);
        self.entries.push_back(entry);
        while self.entries.len() > KEPT {
            self.entries.pop_front();
        }
    }

    /// The events kept, oldest first.
    pub fn entries(&self) -> impl DoubleEndedIterator<Item = &Entry> + ExactSizeIterator {
        self.entries.iter()
    }

    fn append(&mut self, entry: &Entry) {
        let Some(path) = &self.path else { return };
        if self.file.is_none() && self.file_error.is_none() {
            let opened = path
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map_or(Ok(()), std::fs::create_dir_all)
                .and_then(|()| OpenOptions::new().create(true).append(true).open(path));
            match opened {
                Ok(f) => self.file = Some(f),
                Err(e) => {
                    let why = format!("the event log {} cannot be written: {e}", path.display());
                    tracing::error!("{why}");
                    self.file_error = Some(why);
                }
            }
        }
        if let Some(f) = &mut self.file {
            // One write a line: a crash loses at most the line being written.
            if let Err(e) = f.write_all(format!("{}\n", entry.line()).as_bytes()) {
                let why = format!("the event log {} cannot be written: {e}", path.display());
                tracing::error!("{why}");
                self.file_error = Some(why);
                self.file = None;
            }
        }
    }
}

/// The log beside a show or dance file: `NAME.events.log` in its folder.
pub fn beside(show: &Path) -> PathBuf {
    let stem = show
        .file_stem()
        .map_or("show".into(), |s| s.to_string_lossy().into_owned());
    show.with_file_name(format!("{stem}.events.log"))
}

/// Unix time `t` as UTC `YYYY-MM-DDTHH:MM:SS.mmmZ`.
pub fn utc(t: f64) -> String {
    let ms_total = (t * 1000.0).round() as i64;
    let (secs, ms) = (ms_total.div_euclid(1000), ms_total.rem_euclid(1000));
    let (days, day_s) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // The civil date of a day count from 1970-01-01 (proleptic Gregorian),
    // by 400-year eras of 146 097 days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        day_s / 3600,
        day_s / 60 % 60,
        day_s % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_times_read_as_calendars_do() {
        assert_eq!(utc(0.0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century year divisible by 400).
        assert_eq!(utc(951_782_400.25), "2000-02-29T00:00:00.250Z");
        assert_eq!(utc(1_765_670_400.5), "2025-12-14T00:00:00.500Z");
        assert_eq!(utc(1_798_761_599.999), "2026-12-31T23:59:59.999Z");
        assert_eq!(utc(-1.0), "1969-12-31T23:59:59.000Z");
    }

    #[test]
    fn every_event_is_appended_to_the_file_and_the_memory_is_bounded() {
        let dir = std::env::temp_dir().join(format!("chorus-events-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = beside(&dir.join("spring.show.ron"));
        assert_eq!(
            path.file_name().and_then(|n| n.to_str()),
            Some("spring.show.events.log")
        );
        let mut log = EventLog::to_file(Some(path.clone()));
        log.push(1_765_670_400.0, Kind::Joined, "nao1 joined");
        log.push(1_765_670_401.0, Kind::Alarm, "nao1 lost");
        // A second log on the same file (the studio started again) appends.
        let mut again = EventLog::to_file(Some(path.clone()));
        again.push(1_765_670_402.0, Kind::Operator, "κ = 2 sent");
        let text = std::fs::read_to_string(&path).expect("the log file");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            vec![
                "2025-12-14T00:00:00.000Z\tjoined\tnao1 joined",
                "2025-12-14T00:00:01.000Z\tALARM\tnao1 lost",
                "2025-12-14T00:00:02.000Z\toperator\tκ = 2 sent",
            ]
        );
        for i in 0..KEPT + 5 {
            log.push(i as f64, Kind::Studio, format!("{i}"));
        }
        assert_eq!(log.entries().len(), KEPT);
        assert_eq!(log.entries().last().map(|e| e.text.as_str()), Some("2004"));
        assert_eq!(std::fs::read_to_string(&path).expect("file").lines().count(), KEPT + 8);
        // A folder that cannot be made: said, and the memory still keeps it.
        let blocked = dir.join("spring.show.events.log").join("inside.log");
        let mut bad = EventLog::to_file(Some(blocked));
        bad.push(0.0, Kind::Studio, "kept anyway");
        assert!(bad.file_error.is_some());
        assert_eq!(bad.entries().len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
