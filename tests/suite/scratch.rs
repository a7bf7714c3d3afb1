//! A test's scratch directory: its own under the system's temporary
//! directory, removed when the test passes and kept when it fails (the
//! failure's output names it), so that a run leaves nothing behind but
//! the files of what broke.

use std::path::{Path, PathBuf};

/// A directory for one test's files, removed on drop unless the test is
/// failing.
pub struct Scratch(PathBuf);

impl Scratch {
    /// `chorus-NAME-PID`, emptied of what an earlier run of this process
    /// id left there.
    pub fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("chorus-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("scratch directory {}: {e}", dir.display()));
        Scratch(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    /// A file in the directory.
    pub fn join(&self, file: impl AsRef<Path>) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("the failing test's files are kept in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

#[test]
fn a_scratch_directory_is_removed_when_the_test_passes_and_kept_when_it_fails() {
    let passed = Scratch::new("scratch-passed");
    let path = passed.path().to_path_buf();
    std::fs::write(passed.join("a.txt"), "a").expect("write");
    drop(passed);
    assert!(!path.exists(), "removed after a pass");

    let kept = std::thread::spawn(|| {
        let failing = Scratch::new("scratch-failed");
        std::fs::write(failing.join("b.txt"), "b").expect("write");
        let path = failing.path().to_path_buf();
        std::panic::panic_any(path);
    })
    .join()
    .expect_err("the thread failed");
    let kept = kept.downcast::<PathBuf>().expect("the path");
    assert!(kept.join("b.txt").exists(), "kept after a failure");
    let _ = std::fs::remove_dir_all(*kept);
}
