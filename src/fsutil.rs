//! File writes that never leave half a file, and RON text read with
//! errors that say where.

use std::io::Write;
use std::path::Path;

/// The user's state folder for Chorus: `$XDG_STATE_HOME/chorus`, else
/// `~/.local/state/chorus`; None without either.
pub fn state_dir() -> Option<std::path::PathBuf> {
    std::env::var_os("XDG_STATE_HOME")
        .map(std::path::PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::PathBuf::from(h).join(".local/state")))
        .map(|s| s.join("chorus"))
}

/// Writes `bytes` to `path` atomically: into a temporary file beside it,
/// flushed to disk, then renamed over the target. A crash leaves either the
/// old file or the new one, never a mix; the temporary file is removed on
/// failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"))?;
    // Unique per write, not only per process: two threads (or two
    // documents) saving at once must not share a temporary file.
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.{}.{n}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        // The rename is in the directory: sync it too, or a crash can
        // bring back the old name.
        sync_dir(dir)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> std::io::Result<()> {
    Ok(())
}

/// A RON text that is not what was expected, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}:{line}:{column}: {message}")]
pub struct RonSyntaxError {
    /// The file (or another name for the text).
    pub origin: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// What was wrong or expected.
    pub message: String,
}

/// How deep a RON file may nest (ron's own default, stated).
pub const RON_RECURSION_LIMIT: usize = 128;

/// Parses RON text into `T`; `origin` names it in errors.
pub fn parse_ron<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, RonSyntaxError> {
    // The input decides how deep RON nests; a choreography is four deep.
    ron::Options::default()
        .with_recursion_limit(RON_RECURSION_LIMIT)
        .from_str::<T>(text)
        .map_err(|e| RonSyntaxError {
            origin: origin.to_string(),
            line: e.span.start.line,
            column: e.span.start.col,
            message: e.code.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eight threads saving the same file at once: every save succeeds and
    /// the file is one of them whole (a temporary name per process let one
    /// thread rename another's half-written file away).
    #[test]
    fn saves_from_many_threads_at_once_never_mix() {
        let dir = std::env::temp_dir().join(format!("chorus-fsutil-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("dance.ron");
        let writers: Vec<_> = (0..8u8)
            .map(|i| {
                let path = path.clone();
                std::thread::spawn(move || {
                    let body = vec![b'a' + i; 64 * 1024];
                    (0..40)
                        .map(|_| write_atomic(&path, &body))
                        .collect::<Result<Vec<()>, _>>()
                })
            })
            .collect();
        for w in writers {
            w.join().expect("thread").expect("every save succeeds");
        }
        let got = std::fs::read(&path).expect("read");
        assert_eq!(got.len(), 64 * 1024);
        assert!(got.iter().all(|&b| b == got[0]), "two saves mixed");
        let left: Vec<_> = std::fs::read_dir(&dir).expect("dir").collect();
        assert_eq!(left.len(), 1, "temporary files left behind");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replaces_whole_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("chorus-fsutil-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let f = dir.join("a.txt");
        write_atomic(&f, b"first").expect("write");
        write_atomic(&f, b"second, longer").expect("rewrite");
        assert_eq!(std::fs::read(&f).expect("read"), b"second, longer");
        let left: Vec<_> = std::fs::read_dir(&dir).expect("list").flatten().collect();
        assert_eq!(left.len(), 1, "temporary files left: {left:?}");
        // A directory that does not exist fails cleanly.
        assert!(write_atomic(&dir.join("missing/b.txt"), b"x").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
