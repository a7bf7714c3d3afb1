//! Finding files in the studio: the recent files and the chosen units
//! (kept in the user's state folder, written atomically) and an in-app folder browser for Open, Save
//! as and Import. In-app so that it works the same in a window, under Xvfb
//! and in a headless test; a native dialog would need a desktop portal.

use std::path::{Path, PathBuf};

use super::timeline::Units;

/// Recent files kept.
pub const RECENT_KEPT: usize = 10;

/// What the studio remembers between runs: the recently opened, saved and
/// imported files (newest first) and the units values are shown in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Remembered {
    kept: Kept,
    /// Where it is kept (None: only in memory, as in tests).
    file: Option<PathBuf>,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
struct Kept {
    #[serde(default)]
    recent: Vec<PathBuf>,
    #[serde(default)]
    units: Units,
}

impl Remembered {
    /// What `file` keeps (missing or unreadable: nothing, logged; paths
    /// that are not absolute are dropped).
    pub fn load(file: PathBuf) -> Self {
        let mut kept: Kept = match std::fs::read_to_string(&file) {
            Ok(text) => crate::fsutil::parse_ron(&text, &file.display().to_string()).unwrap_or_else(|e| {
                tracing::warn!("{e}: starting from nothing");
                Kept::default()
            }),
            Err(_) => Kept::default(),
        };
        kept.recent.retain(|p| p.is_absolute());
        kept.recent.truncate(RECENT_KEPT);
        Self { kept, file: Some(file) }
    }

    /// The user's: `$XDG_STATE_HOME/chorus/studio.ron`, else
    /// `~/.local/state/chorus/studio.ron`.
    pub fn user() -> Self {
        match crate::fsutil::state_dir() {
            Some(s) => Self::load(s.join("studio.ron")),
            None => Self::default(),
        }
    }

    /// The recent files, newest first.
    pub fn recent(&self) -> &[PathBuf] {
        &self.kept.recent
    }

    /// The units values are shown in.
    pub fn units(&self) -> Units {
        self.kept.units
    }

    /// `path` used now: first in the list (once).
    pub fn push(&mut self, path: &Path) {
        let path = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        self.kept.recent.retain(|p| *p != path);
        self.kept.recent.insert(0, path);
        self.kept.recent.truncate(RECENT_KEPT);
        self.write();
    }

    /// The units chosen now.
    pub fn set_units(&mut self, units: Units) {
        if self.kept.units != units {
            self.kept.units = units;
            self.write();
        }
    }

    /// Written atomically; a file that cannot be written is only logged:
    /// it never stops a save.
    fn write(&self) {
        let Some(file) = &self.file else {
            return;
        };
        let written = ron::ser::to_string_pretty(&self.kept, ron::ser::PrettyConfig::default())
            .map_err(std::io::Error::other)
            .and_then(|text| {
                file.parent()
                    .map_or(Ok(()), std::fs::create_dir_all)
                    .and_then(|()| crate::fsutil::write_atomic(file, text.as_bytes()))
            });
        if let Err(e) = written {
            tracing::warn!("not remembered in {}: {e}", file.display());
        }
    }
}

/// One entry of a folder, as the browser lists it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Entry {
    /// A folder (listed first).
    pub folder: bool,
    /// Its name.
    pub name: String,
}

/// The folders and the files with one of `extensions` (as `name` ends,
/// e.g. `.ron`, `.behavior.xar`) in `dir`, folders first, each by name;
/// hidden ones left out. An unreadable folder: the reason.
pub fn list_folder(dir: &Path, extensions: &[&str]) -> Result<Vec<Entry>, String> {
    let read = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out: Vec<Entry> = read
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                return None;
            }
            // Through a link to a folder too.
            let folder = std::fs::metadata(e.path()).is_ok_and(|m| m.is_dir());
            (folder || extensions.iter().any(|x| name.ends_with(x))).then_some(Entry { folder, name })
        })
        .collect();
    out.sort_by(|a, b| {
        b.folder
            .cmp(&a.folder)
            .then_with(|| super::phase::natural_cmp(&a.name, &b.name))
    });
    Ok(out)
}

/// The folder a typed path points into: itself when it is a folder, else
/// its parent (the current folder for a bare name).
pub fn folder_of(typed: &str) -> PathBuf {
    let p = PathBuf::from(typed.trim());
    if p.is_dir() {
        return p;
    }
    match p.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
        _ => std::env::current_dir().unwrap_or_else(|_| PathBuf::from(".")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("chorus-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// Newest first, each once, at most ten, and back from the file with
    /// the units; a broken file starts from nothing.
    #[test]
    fn recent_files_and_units_are_kept() {
        let dir = temp("recent");
        let file = dir.join("state").join("studio.ron");
        let mut r = Remembered::load(file.clone());
        assert!(r.recent().is_empty());
        assert_eq!(r.units(), Units::Degrees);
        for i in 0..12 {
            r.push(&dir.join(format!("d{i}.ron")));
        }
        r.push(&dir.join("d5.ron"));
        r.set_units(Units::Radians);
        assert_eq!(r.recent().len(), RECENT_KEPT);
        assert_eq!(r.recent()[0], dir.join("d5.ron"));
        assert_eq!(r.recent()[1], dir.join("d11.ron"));
        assert_eq!(r.recent().iter().filter(|p| p.ends_with("d5.ron")).count(), 1);
        let back = Remembered::load(file.clone());
        assert_eq!(back.recent(), r.recent());
        assert_eq!(back.units(), Units::Radians);
        std::fs::write(&file, "(recent: [\"relative.ron\", \"/abs/dance.ron\"])").expect("write");
        assert_eq!(
            Remembered::load(file.clone()).recent(),
            [PathBuf::from("/abs/dance.ron")]
        );
        std::fs::write(&file, "garbage(").expect("write");
        assert!(Remembered::load(file).recent().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Folders first, then the files that fit, by natural order; hidden
    /// files and other kinds left out.
    #[test]
    fn a_folder_lists_folders_then_the_files_that_fit() {
        let dir = temp("list");
        for f in ["b10.ron", "b2.ron", "notes.txt", ".hidden.ron", "x.behavior.xar"] {
            std::fs::write(dir.join(f), "").expect("write");
        }
        std::fs::create_dir_all(dir.join("shows")).expect("dir");
        let names: Vec<String> = list_folder(&dir, &[".ron", ".xar"])
            .expect("list")
            .into_iter()
            .map(|e| e.name)
            .collect();
        assert_eq!(names, ["shows", "b2.ron", "b10.ron", "x.behavior.xar"]);
        assert!(list_folder(&dir.join("nowhere"), &[".ron"]).is_err());
        assert_eq!(folder_of(&dir.join("b2.ron").display().to_string()), dir);
        assert_eq!(folder_of(&dir.display().to_string()), dir);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
