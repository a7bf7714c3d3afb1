//! Editing a choreography (pure): the document, its selection, every edit
//! the studio's timeline makes, undo and redo, and the recovery file.
//!
//! Undo keeps whole snapshots of the dance: an edit is one step however many
//! keys it touches, and undo cannot drift from redo. A 1 721-key dance is
//! about 70 KB a snapshot; [`UNDO_LIMIT`] of them is a few MB.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use super::file::{self, FileError};
use super::model::{BeatGrid, Choreography, Key, Music, Tangent, Track};
use super::nao::{Joint, Part, Pose, ALL};
use super::validate::{validate, Finding};

/// Revisions are unique across documents, so a cache keyed by one (the
/// studio's sampler) is never fooled by a new document that starts afresh.
static NEXT_REVISION: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

fn next_revision() -> u64 {
    NEXT_REVISION.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// Undo steps kept.
pub const UNDO_LIMIT: usize = 200;

/// Two keys of one track are never closer than this (s): a key moved onto
/// another replaces it.
pub const MIN_KEY_GAP_S: f64 = 1e-4;

/// The shortest a Bézier handle reaches along time, s (a frame's tenth).
pub const MIN_HANDLE_S: f64 = 0.004;

/// The longest dance, s (an hour).
pub const MAX_DURATION_S: f64 = 3_600.0;

/// A dance's frame, as the dance dialog edits it: everything but its keys.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Its name.
    pub name: String,
    /// Its length, s.
    pub duration_s: f64,
    /// The oscillator cycles it spans.
    pub cycles: u32,
    /// Its tempo, when it gives one (else the music's beat map is used).
    pub bpm: Option<f64>,
    /// Its music file, relative to the dance's file (empty: none).
    pub music_file: String,
    /// Where the dance's time 0 is in the music, s.
    pub offset_s: f64,
}

impl Frame {
    /// The frame of `d`.
    pub fn of(d: &Choreography) -> Self {
        Self {
            name: d.name.clone(),
            duration_s: d.duration_s,
            cycles: d.cycles,
            bpm: d.music.as_ref().and_then(|m| m.bpm),
            music_file: d.music.as_ref().map(|m| m.file.clone()).unwrap_or_default(),
            offset_s: d.music.as_ref().map_or(0.0, |m| m.offset_s),
        }
    }

    /// The music section it gives (with `grid`, a corrected beat grid).
    pub fn music(&self, grid: Option<BeatGrid>) -> Option<Music> {
        (!self.music_file.trim().is_empty() || self.bpm.is_some() || self.offset_s != 0.0).then(|| Music {
            file: self.music_file.trim().to_string(),
            bpm: self.bpm,
            offset_s: self.offset_s,
            grid,
        })
    }

    /// A new, empty dance in this frame.
    pub fn new_dance(&self) -> Choreography {
        Choreography {
            format: 1,
            name: self.name.trim().to_string(),
            robot: super::model::NAO_H25.to_string(),
            duration_s: self.duration_s,
            cycles: self.cycles,
            music: self.music(None),
            tracks: Vec::new(),
        }
    }

    /// What is wrong with it, field by field (nothing: it can be set).
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.name.trim().is_empty() {
            out.push("name: empty".to_string());
        }
        if !(self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S) {
            out.push(format!(
                "length: {} s is not within 0 to {MAX_DURATION_S} s",
                self.duration_s
            ));
        }
        if self.cycles == 0 || self.cycles > 100_000 {
            out.push(format!("cycles: {} is not within 1 to 100000", self.cycles));
        } else if self.duration_s > 0.0 {
            let period = self.duration_s / f64::from(self.cycles);
            let (lo, hi) = (*crate::bounds::PERIOD_S.start(), *crate::bounds::PERIOD_S.end());
            if !crate::bounds::PERIOD_S.contains(&period) {
                out.push(format!(
                    "cycles: a cycle of {period:.3} s (keep it within {lo} to {hi} s)"
                ));
            }
        }
        if let Some(bpm) = self.bpm {
            if !(20.0..=400.0).contains(&bpm) {
                out.push(format!("tempo: {bpm} BPM is not within 20 to 400"));
            }
        }
        if !self.offset_s.is_finite() || self.offset_s.abs() > MAX_DURATION_S {
            out.push(format!("music offset: {} s", self.offset_s));
        }
        out
    }
}

/// A key: the track's index in the dance and the key's in the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct KeyRef {
    /// Track index.
    pub track: usize,
    /// Key index in the track.
    pub key: usize,
}

/// Keys copied: each with its joint and its time relative to the earliest.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Clipboard {
    keys: Vec<(Joint, Key)>,
}

impl Clipboard {
    /// Nothing copied.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// How many keys.
    pub fn len(&self) -> usize {
        self.keys.len()
    }
}

/// A choreography being edited.
#[derive(Debug, Clone)]
pub struct Document {
    dance: Choreography,
    path: Option<PathBuf>,
    undo: Vec<Choreography>,
    redo: Vec<Choreography>,
    /// Edits since the last save (0: clean).
    changes: u64,
    selection: BTreeSet<KeyRef>,
    findings: Vec<Finding>,
    revision: u64,
    /// Where an untitled document's unsaved work goes: a file of its own in
    /// the user's recovery folder, so that two studios never share one.
    untitled_recovery: PathBuf,
}

impl Document {
    /// A document for `dance`, saved at `path` (None: never saved).
    pub fn new(dance: Choreography, path: Option<PathBuf>) -> Self {
        let findings = validate(&dance);
        Self {
            dance,
            path,
            undo: Vec::new(),
            redo: Vec::new(),
            changes: 0,
            selection: BTreeSet::new(),
            findings,
            revision: next_revision(),
            untitled_recovery: fresh_untitled_recovery(&untitled_recovery_dir()),
        }
    }

    /// The same document, its untitled recovery file in `dir` (tests, or a
    /// folder of the user's choosing).
    pub fn with_recovery_dir(mut self, dir: &Path) -> Self {
        self.untitled_recovery = fresh_untitled_recovery(dir);
        self
    }

    /// Takes over `recovery` as this untitled document's recovery file (its
    /// work was recovered from it): later autosaves write there, and a save
    /// removes it.
    pub fn adopt_recovery(&mut self, recovery: &Path) {
        self.untitled_recovery = recovery.to_path_buf();
    }

    /// An empty dance: `duration_s` long, `cycles` cycles, no keys.
    pub fn empty(name: &str, duration_s: f64, cycles: u32) -> Self {
        Self::new(
            Choreography {
                format: 1,
                name: name.to_string(),
                robot: super::model::NAO_H25.to_string(),
                duration_s,
                cycles,
                music: None,
                tracks: Vec::new(),
            },
            None,
        )
    }

    /// Opens a file.
    pub fn open(path: &Path) -> Result<Self, FileError> {
        Ok(Self::new(file::load(path)?, Some(path.to_path_buf())))
    }

    /// The dance.
    pub fn dance(&self) -> &Choreography {
        &self.dance
    }

    /// Where it is saved.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Whether there are changes since the last save.
    pub fn is_dirty(&self) -> bool {
        self.changes > 0
    }

    /// Changes at every change of the dance (an edit, an undo, a redo), and
    /// no two documents share one: a view that caches something of the
    /// dance rebuilds it when this moves.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The validator's findings for the current dance.
    pub fn findings(&self) -> &[Finding] {
        &self.findings
    }

    /// The selected keys.
    pub fn selection(&self) -> &BTreeSet<KeyRef> {
        &self.selection
    }

    /// Whether there is something to undo / redo.
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    /// See [`Self::can_undo`].
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// The key at `r`.
    pub fn key(&self, r: KeyRef) -> Option<&Key> {
        self.dance.tracks.get(r.track)?.keys.get(r.key)
    }

    /// The track index of `joint`, if the dance has one.
    pub fn track_of(&self, joint: Joint) -> Option<usize> {
        self.dance.tracks.iter().position(|t| t.joint == joint.name())
    }

    // ----- selection -----

    /// Selects only `keys`.
    pub fn select(&mut self, keys: impl IntoIterator<Item = KeyRef>) {
        self.selection = keys.into_iter().filter(|r| self.key(*r).is_some()).collect();
    }

    /// Adds `keys` to the selection, or takes them out if all are in it
    /// (shift/ctrl-click).
    pub fn toggle(&mut self, keys: impl IntoIterator<Item = KeyRef>) {
        let keys: Vec<KeyRef> = keys.into_iter().filter(|r| self.key(*r).is_some()).collect();
        if keys.iter().all(|k| self.selection.contains(k)) {
            for k in keys {
                self.selection.remove(&k);
            }
        } else {
            self.selection.extend(keys);
        }
    }

    /// Every key of `tracks` between `t0` and `t1`.
    pub fn keys_in(&self, tracks: &[usize], t0: f64, t1: f64) -> Vec<KeyRef> {
        let (lo, hi) = (t0.min(t1), t0.max(t1));
        let mut out = Vec::new();
        for &ti in tracks {
            if let Some(tr) = self.dance.tracks.get(ti) {
                for (ki, k) in tr.keys.iter().enumerate() {
                    if k.t >= lo && k.t <= hi {
                        out.push(KeyRef { track: ti, key: ki });
                    }
                }
            }
        }
        out
    }

    // ----- edits -----

    /// Runs one edit as one undo step. `edit` returns what to select after
    /// it, as (track, time) pairs (keys are found again after sorting), and
    /// a line for the status bar; an edit that changes nothing leaves no
    /// step.
    fn apply(&mut self, edit: impl FnOnce(&mut Choreography) -> (Vec<(usize, f64)>, String)) -> String {
        let before = self.dance.clone();
        let (select, line) = edit(&mut self.dance);
        // Only the tracks the edit touched: the others stay as they were read.
        for (i, tr) in self.dance.tracks.iter_mut().enumerate() {
            if before.tracks.get(i) != Some(tr) {
                normalize(&mut tr.keys);
            }
        }
        if self.dance == before {
            return line;
        }
        self.undo.push(before);
        if self.undo.len() > UNDO_LIMIT {
            self.undo.remove(0);
        }
        self.redo.clear();
        self.changes += 1;
        self.revision = next_revision();
        self.findings = validate(&self.dance);
        let errors = self
            .findings
            .iter()
            .filter(|f| f.severity == super::validate::Severity::Error)
            .count();
        let line = match errors {
            0 => line,
            1 => format!("{line}; 1 error"),
            n => format!("{line}; {n} errors"),
        };
        self.selection = select
            .into_iter()
            .filter_map(|(track, t)| {
                let keys = &self.dance.tracks.get(track)?.keys;
                let key = keys.iter().position(|k| (k.t - t).abs() < MIN_KEY_GAP_S)?;
                Some(KeyRef { track, key })
            })
            .collect();
        line
    }

    /// Undoes the last edit; a line for the status bar.
    pub fn undo(&mut self) -> String {
        self.travel(true)
    }

    /// Redoes what was undone.
    pub fn redo(&mut self) -> String {
        self.travel(false)
    }

    /// One step back (undo) or forth (redo) in the history.
    fn travel(&mut self, back: bool) -> String {
        let (from, to) = if back {
            (&mut self.undo, &mut self.redo)
        } else {
            (&mut self.redo, &mut self.undo)
        };
        match from.pop() {
            Some(state) => {
                to.push(std::mem::replace(&mut self.dance, state));
                self.changes = self.changes.wrapping_add(1);
                self.after_history();
                if back { "undone" } else { "redone" }.into()
            }
            None => if back { "nothing to undo" } else { "nothing to redo" }.into(),
        }
    }

    fn after_history(&mut self) {
        self.revision = next_revision();
        self.selection.clear();
        self.findings = validate(&self.dance);
    }

    /// Adds (or replaces) a key of `joint` at `t`.
    pub fn add_key(&mut self, joint: Joint, t: f64, v: f64) -> String {
        let t = t.clamp(0.0, self.dance.duration_s);
        self.apply(|d| {
            let ti = track_index(d, joint);
            d.tracks[ti].keys.push(Key::auto(t, v));
            (vec![(ti, t)], format!("key added: {} at {t:.2} s", joint.name()))
        })
    }

    /// "Store joints in keyframe": a key at `t` for every joint of `part`
    /// (all joints when None) at its value in `pose`.
    pub fn store_pose(&mut self, t: f64, pose: &Pose, part: Option<Part>) -> String {
        let t = t.clamp(0.0, self.dance.duration_s);
        let joints: Vec<Joint> = ALL
            .iter()
            .copied()
            .filter(|j| part.is_none_or(|p| j.spec().part == p) && pose[j.index()].is_finite())
            .collect();
        // Every value within its joint's limits (HeadPitch within the range
        // its HeadYaw allows): a slider's rounding or a dragged pose never
        // stores a key the validator refuses.
        let within = pose_within_limits(pose);
        self.apply(|d| {
            let mut sel = Vec::new();
            for j in &joints {
                let ti = track_index(d, *j);
                d.tracks[ti].keys.push(Key::auto(t, within[j.index()]));
                sel.push((ti, t));
            }
            (sel, format!("{} keys stored at {t:.2} s", joints.len()))
        })
    }

    /// Moves the selected keys by `dt` seconds and `dv` in value (each kept
    /// in the dance and in its joint's range).
    pub fn move_selected(&mut self, dt: f64, dv: f64) -> String {
        let sel: Vec<KeyRef> = self.selection.iter().copied().collect();
        let n = sel.len();
        self.apply(|d| {
            let duration = d.duration_s;
            let mut out = Vec::new();
            for r in &sel {
                let tr = &mut d.tracks[r.track];
                let range = Joint::from_name(&tr.joint).map(|j| (j.spec().min, j.spec().max));
                let k = &mut tr.keys[r.key];
                k.t = (k.t + dt).clamp(0.0, duration);
                k.v += dv;
                if let Some((lo, hi)) = range {
                    k.v = k.v.clamp(lo, hi);
                }
                out.push((r.track, k.t));
            }
            (out, format!("{n} keys moved"))
        })
    }

    /// Deletes the selected keys.
    pub fn delete_selected(&mut self) -> String {
        let sel: Vec<KeyRef> = self.selection.iter().rev().copied().collect();
        let n = sel.len();
        self.apply(|d| {
            // Highest index first, so the others stay valid.
            for r in &sel {
                d.tracks[r.track].keys.remove(r.key);
            }
            d.tracks.retain(|t| !t.keys.is_empty());
            (Vec::new(), format!("{n} keys deleted"))
        })
    }

    /// Copies the selected keys.
    pub fn copy_selected(&self) -> Clipboard {
        let mut keys: Vec<(Joint, Key)> = self
            .selection
            .iter()
            .filter_map(|r| {
                let tr = self.dance.tracks.get(r.track)?;
                Some((Joint::from_name(&tr.joint)?, *tr.keys.get(r.key)?))
            })
            .collect();
        let t0 = keys.iter().map(|(_, k)| k.t).fold(f64::INFINITY, f64::min);
        for (_, k) in &mut keys {
            k.t -= t0;
        }
        Clipboard { keys }
    }

    /// Pastes `clip` with its earliest key at `t`.
    pub fn paste(&mut self, clip: &Clipboard, t: f64) -> String {
        let keys = clip.keys.clone();
        self.apply(|d| {
            let duration = d.duration_s;
            let mut sel = Vec::new();
            for (j, k) in keys {
                let ti = track_index(d, j);
                let mut k = k;
                k.t = (k.t + t).clamp(0.0, duration);
                d.tracks[ti].keys.push(k);
                sel.push((ti, k.t));
            }
            let n = sel.len();
            (sel, format!("{n} keys pasted at {t:.2} s"))
        })
    }

    /// Mirrors the selected keys left ↔ right: each goes to the other side's
    /// joint (rolls and yaws change sign), replacing a key there at the
    /// same time. Joints of the middle (the head) mirror onto themselves.
    pub fn mirror_selected(&mut self) -> String {
        let clip = self.copy_selected();
        let t0 = self
            .selection
            .iter()
            .filter_map(|r| self.key(*r).map(|k| k.t))
            .fold(f64::INFINITY, f64::min);
        if !t0.is_finite() {
            return "nothing selected to mirror".into();
        }
        self.apply(|d| {
            let duration = d.duration_s;
            let mut sel = Vec::new();
            for (j, k) in &clip.keys {
                let (other, sign) = j.mirror();
                let ti = track_index(d, other);
                let (lo, hi) = (other.spec().min, other.spec().max);
                let mirror_tangent = |tg: Tangent| match tg {
                    Tangent::Bezier(dt, dv) => Tangent::Bezier(dt, dv * sign),
                    other => other,
                };
                let m = Key {
                    t: (k.t + t0).clamp(0.0, duration),
                    v: (k.v * sign).clamp(lo, hi),
                    left: mirror_tangent(k.left),
                    right: mirror_tangent(k.right),
                };
                d.tracks[ti].keys.push(m);
                sel.push((ti, m.t));
            }
            let n = sel.len();
            (sel, format!("{n} keys mirrored"))
        })
    }

    /// Replaces the whole dance (a recovered file, an import into this
    /// document): one undo step.
    pub fn replace_dance(&mut self, dance: Choreography) -> String {
        self.apply(|d| {
            *d = dance;
            (Vec::new(), "dance replaced".into())
        })
    }

    /// Sets the music's corrected beat grid (`None`: back to the
    /// analysis's), saved with the dance; the selection stays.
    pub fn set_grid(&mut self, grid: Option<BeatGrid>, what: &str) -> String {
        let selection = self.selection.clone();
        let what = what.to_string();
        let line = self.apply(|d| {
            let m = d.music.get_or_insert_with(|| Music {
                file: String::new(),
                bpm: None,
                offset_s: 0.0,
                grid: None,
            });
            m.grid = grid;
            (Vec::new(), what)
        });
        self.selection = selection;
        line
    }

    /// Sets how the selected keys interpolate (both sides).
    pub fn set_interpolation(&mut self, tangent: Tangent) -> String {
        let sel: Vec<KeyRef> = self.selection.iter().copied().collect();
        let n = sel.len();
        self.apply(|d| {
            let mut out = Vec::new();
            for r in &sel {
                let k = &mut d.tracks[r.track].keys[r.key];
                k.left = tangent;
                k.right = tangent;
                out.push((r.track, k.t));
            }
            (out, format!("{n} keys set to {tangent:?}"))
        })
    }

    /// Sets one side's Bézier handle of key `r` (a drag in the curve view).
    /// A handle always reaches at least [`MIN_HANDLE_S`] along time, on its
    /// own side: never zero-length, never vertical.
    pub fn set_handle(&mut self, r: KeyRef, right: bool, dt: f64, dv: f64) -> String {
        if !(dt.is_finite() && dv.is_finite()) {
            return "handle not moved: not a number".into();
        }
        self.apply(|d| {
            let Some(k) = d.tracks.get_mut(r.track).and_then(|t| t.keys.get_mut(r.key)) else {
                return (Vec::new(), "no such key".into());
            };
            let h = if right {
                Tangent::Bezier(dt.max(MIN_HANDLE_S), dv)
            } else {
                Tangent::Bezier(dt.min(-MIN_HANDLE_S), dv)
            };
            if right {
                k.right = h;
            } else {
                k.left = h;
            }
            (vec![(r.track, k.t)], "handle moved".into())
        })
    }

    /// Sets key `r` exactly, as typed in the inspector: its time (kept in
    /// the dance), its value (kept in its joint's range) and how the curve
    /// reaches and leaves it, each when given. One undo step; the key stays
    /// selected where it went.
    pub fn set_key(
        &mut self,
        r: KeyRef,
        t: Option<f64>,
        v: Option<f64>,
        tangents: Option<(Tangent, Tangent)>,
    ) -> String {
        if t.is_some_and(|t| !t.is_finite()) || v.is_some_and(|v| !v.is_finite()) {
            return "key not changed: not a number".into();
        }
        let selection: Vec<KeyRef> = self.selection.iter().copied().filter(|s| *s != r).collect();
        let keep: Vec<(usize, f64)> = selection
            .iter()
            .filter_map(|s| self.key(*s).map(|k| (s.track, k.t)))
            .collect();
        let line = self.apply(|d| {
            let duration = d.duration_s;
            let Some(tr) = d.tracks.get_mut(r.track) else {
                return (Vec::new(), "no such key".into());
            };
            let range = Joint::from_name(&tr.joint).map(|j| (j.spec().min, j.spec().max));
            let name = tr.joint.clone();
            let Some(k) = tr.keys.get_mut(r.key) else {
                return (Vec::new(), "no such key".into());
            };
            if let Some(t) = t {
                k.t = t.clamp(0.0, duration);
            }
            if let Some(v) = v {
                k.v = match range {
                    Some((lo, hi)) => v.clamp(lo, hi),
                    None => v,
                };
            }
            if let Some((left, right)) = tangents {
                k.left = left;
                k.right = right;
            }
            // Onto another key's time the key typed is the one that stays:
            // the others within the gap go, and it is written last.
            let k = tr.keys.remove(r.key);
            tr.keys.retain(|o| (o.t - k.t).abs() >= MIN_KEY_GAP_S);
            tr.keys.push(k);
            let mut sel = keep.clone();
            sel.push((r.track, k.t));
            (sel, format!("{name} key set: {:.3} s, {:.4}", k.t, k.v))
        });
        line
    }

    /// Sets the dance's frame, as the dance dialog does: its name, length,
    /// cycles and music (file, tempo, offset). Keys past a shorter end are
    /// removed (an undo brings them back); a corrected beat grid stays
    /// while the music file does. One undo step.
    pub fn set_frame(&mut self, frame: &Frame) -> String {
        if let Some(problem) = frame.problems().into_iter().next() {
            return format!("dance not changed: {problem}");
        }
        let f = frame.clone();
        self.apply(move |d| {
            let dropped: usize = d
                .tracks
                .iter()
                .map(|t| t.keys.iter().filter(|k| k.t > f.duration_s + 1e-9).count())
                .sum();
            // Only the tracks the shorter end empties go (an empty track
            // the file had stays as it was).
            d.tracks.retain_mut(|t| {
                let had = !t.keys.is_empty();
                t.keys.retain(|k| k.t <= f.duration_s + 1e-9);
                !(had && t.keys.is_empty())
            });
            d.name = f.name.trim().to_string();
            d.duration_s = f.duration_s;
            d.cycles = f.cycles;
            let grid = d
                .music
                .as_ref()
                .filter(|m| m.file == f.music_file.trim())
                .and_then(|m| m.grid.clone());
            d.music = f.music(grid);
            let mut line = format!(
                "dance: {}, {:.2} s, {} cycles of {:.3} s",
                d.name,
                d.duration_s,
                d.cycles,
                d.period_s()
            );
            if dropped > 0 {
                let keys = if dropped == 1 { "key" } else { "keys" };
                line.push_str(&format!(
                    "; {dropped} {keys} past the end removed (undo brings them back)"
                ));
            }
            (Vec::new(), line)
        })
    }

    // ----- files -----

    /// Saves where it was opened or last saved (atomically).
    pub fn save(&mut self) -> Result<String, FileError> {
        match self.path.clone() {
            Some(p) => self.save_as(&p),
            None => Err(FileError::Io {
                path: PathBuf::from("(untitled)"),
                source: std::io::Error::other("never saved: use Save as"),
            }),
        }
    }

    /// Saves to `path` (atomically) and makes it the document's file; the
    /// recovery file goes.
    pub fn save_as(&mut self, path: &Path) -> Result<String, FileError> {
        file::save(&self.dance, path)?;
        if self.path.is_none() {
            // Saved at last: its untitled work is in the file now.
            let _ = std::fs::remove_file(&self.untitled_recovery);
        }
        self.path = Some(path.to_path_buf());
        self.changes = 0;
        let _ = std::fs::remove_file(recovery_path(path));
        Ok(format!("saved {}", path.display()))
    }

    /// Writes the recovery file (next to the document, or for an untitled
    /// one its own file in the user's recovery folder) when there are
    /// unsaved changes.
    pub fn autosave(&self) -> Result<Option<PathBuf>, FileError> {
        if !self.is_dirty() {
            return Ok(None);
        }
        let path = match &self.path {
            Some(p) => recovery_path(p),
            None => {
                if let Some(dir) = self.untitled_recovery.parent() {
                    std::fs::create_dir_all(dir).map_err(|source| FileError::Io {
                        path: dir.to_path_buf(),
                        source,
                    })?;
                }
                self.untitled_recovery.clone()
            }
        };
        file::save(&self.dance, &path)?;
        Ok(Some(path))
    }

    /// This untitled document's recovery file (written once it has
    /// unsaved changes).
    pub fn untitled_recovery(&self) -> &Path {
        &self.untitled_recovery
    }
}

/// `pose` with every finite value clamped into its joint's limits, and
/// HeadPitch into the range the (clamped) HeadYaw allows.
pub fn pose_within_limits(pose: &Pose) -> Pose {
    let mut out = *pose;
    for j in ALL {
        let v = &mut out[j.index()];
        if v.is_finite() {
            *v = v.clamp(j.spec().min, j.spec().max);
        }
    }
    let (yaw, pitch) = (Joint::HeadYaw.index(), Joint::HeadPitch.index());
    if out[pitch].is_finite() {
        let yaw = if out[yaw].is_finite() { out[yaw] } else { 0.0 };
        let (lo, hi) = super::nao::head_pitch_range(yaw);
        out[pitch] = out[pitch].clamp(lo, hi);
    }
    out
}

/// The user's folder for untitled documents' recovery files:
/// `$XDG_STATE_HOME/chorus/recovery`, else `~/.local/state/chorus/recovery`,
/// else `chorus-recovery` in the temporary folder.
pub fn untitled_recovery_dir() -> PathBuf {
    match crate::fsutil::state_dir() {
        Some(s) => s.join("recovery"),
        None => std::env::temp_dir().join("chorus-recovery"),
    }
}

/// A recovery file name no other document uses: this process's id, the
/// time, and a count.
fn fresh_untitled_recovery(dir: &Path) -> PathBuf {
    static MADE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let ms = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    dir.join(format!("untitled-{}-{ms}-{n}.recovery.ron", std::process::id()))
}

/// Untitled work left in `dir` by a studio that is no longer running (its
/// process gone), newest first: what a studio that starts untitled offers
/// to recover.
pub fn orphaned_untitled_recoveries(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<(SystemTime, PathBuf)> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let Some(rest) = name
                .strip_prefix("untitled-")
                .filter(|_| name.ends_with(".recovery.ron"))
            else {
                return false;
            };
            let pid: Option<u32> = rest.split('-').next().and_then(|p| p.parse().ok());
            // A running studio's own file is its, not an orphan.
            pid.is_some_and(|pid| !process_alive(pid))
        })
        .filter_map(|p| Some((std::fs::metadata(&p).and_then(|m| m.modified()).ok()?, p)))
        .collect();
    found.sort_by_key(|f| std::cmp::Reverse(f.0));
    found.into_iter().map(|(_, p)| p).collect()
}

/// Whether process `pid` runs (Linux: /proc; elsewhere every pid is taken
/// as gone, so work is offered rather than hidden).
fn process_alive(pid: u32) -> bool {
    pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
}

/// The recovery file of a document: `NAME.recovery.ron` beside it.
pub fn recovery_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.strip_suffix(".ron").unwrap_or(&name);
    path.with_file_name(format!("{stem}.recovery.ron"))
}

/// The recovery file of `path`, if it is newer than the file itself (work
/// that was not saved: offer it on open).
pub fn newer_recovery(path: &Path) -> Option<PathBuf> {
    let rec = recovery_path(path);
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let r = modified(&rec)?;
    let f = modified(path).unwrap_or(SystemTime::UNIX_EPOCH);
    (r > f).then_some(rec)
}

fn track_index(d: &mut Choreography, joint: Joint) -> usize {
    if let Some(i) = d.tracks.iter().position(|t| t.joint == joint.name()) {
        return i;
    }
    d.tracks.push(Track {
        joint: joint.name().to_string(),
        mute: false,
        keys: Vec::new(),
    });
    d.tracks.len() - 1
}

/// Keys in time order, one per instant: of keys closer than
/// [`MIN_KEY_GAP_S`], the last one written stays.
fn normalize(keys: &mut Vec<Key>) {
    // A stable sort keeps the order of writing among equal times.
    keys.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut out: Vec<Key> = Vec::with_capacity(keys.len());
    for k in keys.drain(..) {
        match out.last_mut() {
            Some(last) if (k.t - last.t).abs() < MIN_KEY_GAP_S => *last = k,
            _ => out.push(k),
        }
    }
    *keys = out;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_pose_is_within_every_limit_and_validates() {
        let mut doc = Document::empty("t", 8.0, 4);
        // What a two-decimal slider leaves: ElbowRoll at ∓0.03, past its
        // ∓0.0349 limit; a shoulder past its end; HeadPitch past what its
        // HeadYaw allows.
        let mut pose = [f64::NAN; crate::choreo::JOINT_COUNT];
        pose[Joint::LElbowRoll.index()] = -0.03;
        pose[Joint::RElbowRoll.index()] = 0.03;
        pose[Joint::LShoulderPitch.index()] = 9.0;
        pose[Joint::HeadYaw.index()] = 2.0;
        pose[Joint::HeadPitch.index()] = 0.5;
        doc.store_pose(0.0, &pose, None);
        doc.store_pose(4.0, &pose, None);
        let errors: Vec<String> = validate(doc.dance())
            .iter()
            .filter(|f| f.severity == crate::choreo::Severity::Error)
            .map(ToString::to_string)
            .collect();
        assert!(errors.is_empty(), "{errors:?}");
        let key = |j: Joint| doc.dance().tracks[doc.track_of(j).expect("track")].keys[0].v;
        assert_eq!(key(Joint::LElbowRoll), Joint::LElbowRoll.spec().max);
        assert_eq!(key(Joint::RElbowRoll), Joint::RElbowRoll.spec().min);
        assert_eq!(key(Joint::LShoulderPitch), Joint::LShoulderPitch.spec().max);
        assert_eq!(key(Joint::HeadPitch), crate::choreo::nao::head_pitch_range(2.0).1);
        assert!(
            doc.track_of(Joint::LKneePitch).is_none(),
            "a joint not in the pose is not stored"
        );
    }

    fn doc() -> Document {
        let mut d = Document::empty("test", 8.0, 4);
        d.add_key(Joint::LShoulderRoll, 1.0, 0.2);
        d.add_key(Joint::LShoulderRoll, 2.0, 0.5);
        d.add_key(Joint::HeadYaw, 1.0, 0.1);
        d
    }

    #[test]
    fn an_edit_is_one_undo_step_and_redo_gives_it_back() {
        let mut d = doc();
        assert!(d.is_dirty());
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        d.select([KeyRef { track: tr, key: 0 }, KeyRef { track: tr, key: 1 }]);
        d.move_selected(0.5, 0.1);
        let keys = &d.dance().tracks[tr].keys;
        assert_eq!((keys[0].t, keys[1].t), (1.5, 2.5));
        assert!((keys[0].v - 0.3).abs() < 1e-12);
        assert_eq!(d.selection().len(), 2, "the moved keys stay selected");
        d.undo();
        assert_eq!(d.dance().tracks[tr].keys[0].t, 1.0);
        d.redo();
        assert_eq!(d.dance().tracks[tr].keys[0].t, 1.5);
        // A new edit after an undo drops the redo.
        d.undo();
        d.add_key(Joint::HeadYaw, 3.0, 0.0);
        assert!(!d.can_redo());
    }

    #[test]
    fn a_key_moved_past_another_keeps_the_track_in_order_and_one_onto_it_replaces_it() {
        let mut d = doc();
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        d.select([KeyRef { track: tr, key: 0 }]);
        d.move_selected(1.5, 0.0);
        let ts: Vec<f64> = d.dance().tracks[tr].keys.iter().map(|k| k.t).collect();
        assert_eq!(ts, vec![2.0, 2.5]);
        assert_eq!(d.selection().iter().next().map(|r| r.key), Some(1));
        d.move_selected(-0.5, 0.0);
        assert_eq!(
            d.dance().tracks[tr].keys.len(),
            1,
            "moved onto the other key: it replaced it"
        );
    }

    /// The inspector's exact edit: a key typed past the other keeps the
    /// track in order, stays selected with the others, and is one undo.
    #[test]
    fn a_key_set_exactly_moves_in_order_stays_selected_and_undoes() {
        let mut d = doc();
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        let head = d.track_of(Joint::HeadYaw).expect("track");
        let first = KeyRef { track: tr, key: 0 };
        d.select([first, KeyRef { track: head, key: 0 }]);
        d.set_key(
            first,
            Some(3.25),
            Some(0.75),
            Some((Tangent::Linear, Tangent::Constant)),
        );
        let keys = &d.dance().tracks[tr].keys;
        assert_eq!(keys.iter().map(|k| k.t).collect::<Vec<_>>(), vec![2.0, 3.25]);
        assert_eq!(keys[1].v, 0.75);
        assert_eq!((keys[1].left, keys[1].right), (Tangent::Linear, Tangent::Constant));
        let sel: Vec<KeyRef> = d.selection().iter().copied().collect();
        assert_eq!(sel.len(), 2, "{sel:?}");
        assert!(
            sel.contains(&KeyRef { track: tr, key: 1 }),
            "the key where it went: {sel:?}"
        );
        // Past the limit and the end: kept in; a NaN changes nothing.
        d.set_key(KeyRef { track: tr, key: 1 }, Some(99.0), Some(9.0), None);
        let k = d.dance().tracks[tr].keys[1];
        assert_eq!((k.t, k.v), (8.0, Joint::LShoulderRoll.spec().max));
        // Onto the other key's time: the one typed stays.
        d.set_key(KeyRef { track: tr, key: 1 }, Some(2.0), Some(0.3), None);
        let keys = &d.dance().tracks[tr].keys;
        assert_eq!(keys.len(), 1);
        assert_eq!((keys[0].t, keys[0].v), (2.0, 0.3));
        d.undo();
        let before = d.dance().clone();
        d.set_key(KeyRef { track: tr, key: 1 }, Some(f64::NAN), None, None);
        assert_eq!(d.dance(), &before);
        d.undo();
        d.undo();
        assert_eq!(d.dance().tracks[tr].keys[0].t, 1.0);
    }

    /// The dance dialog's edit: a shorter dance loses the keys past its
    /// end (one undo brings them back), a bad frame changes nothing.
    #[test]
    fn a_frame_sets_length_cycles_and_music_in_one_step() {
        let mut d = doc();
        let mut f = Frame::of(d.dance());
        assert!(f.problems().is_empty());
        f.name = "shorter".into();
        f.duration_s = 1.5;
        f.cycles = 3;
        f.bpm = Some(96.0);
        f.music_file = "song.ogg".into();
        let line = d.set_frame(&f);
        assert!(line.contains("1 key past the end removed"), "{line}");
        let dance = d.dance();
        assert_eq!(
            (dance.name.as_str(), dance.duration_s, dance.cycles),
            ("shorter", 1.5, 3)
        );
        assert_eq!(dance.key_count(), 2);
        let m = dance.music.clone().expect("music");
        assert_eq!((m.file.as_str(), m.bpm), ("song.ogg", Some(96.0)));
        d.undo();
        assert_eq!((d.dance().duration_s, d.dance().key_count()), (8.0, 3));
        let before = d.dance().clone();
        for bad in [
            Frame {
                duration_s: 0.0,
                ..f.clone()
            },
            Frame { cycles: 0, ..f.clone() },
            Frame {
                cycles: 100,
                ..f.clone()
            },
            Frame {
                bpm: Some(1.0),
                ..f.clone()
            },
            Frame {
                name: " ".into(),
                ..f.clone()
            },
            Frame {
                duration_s: f64::NAN,
                ..f.clone()
            },
        ] {
            assert!(!bad.problems().is_empty(), "{bad:?}");
            assert!(d.set_frame(&bad).starts_with("dance not changed"));
            assert_eq!(d.dance(), &before);
        }
    }

    /// A handle dragged onto its key keeps a length along time.
    #[test]
    fn a_handle_is_never_zero_length() {
        let mut d = doc();
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        d.set_handle(KeyRef { track: tr, key: 0 }, true, 0.0, 0.0);
        d.set_handle(KeyRef { track: tr, key: 1 }, false, 0.3, 0.0);
        let keys = &d.dance().tracks[tr].keys;
        assert_eq!(keys[0].right, Tangent::Bezier(MIN_HANDLE_S, 0.0));
        assert_eq!(keys[1].left, Tangent::Bezier(-MIN_HANDLE_S, 0.0));
    }

    #[test]
    fn values_stay_in_the_joint_range_and_times_in_the_dance() {
        let mut d = doc();
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        d.select([KeyRef { track: tr, key: 1 }]);
        d.move_selected(100.0, 10.0);
        let k = d.dance().tracks[tr].keys.last().copied().expect("key");
        assert_eq!((k.t, k.v), (8.0, Joint::LShoulderRoll.spec().max));
    }

    #[test]
    fn copy_paste_mirror_delete_store() {
        let mut d = doc();
        let tr = d.track_of(Joint::LShoulderRoll).expect("track");
        d.select(d.keys_in(&[tr], 0.0, 8.0));
        let clip = d.copy_selected();
        assert_eq!(clip.len(), 2);
        d.paste(&clip, 5.0);
        let ts: Vec<f64> = d.dance().tracks[tr].keys.iter().map(|k| k.t).collect();
        assert_eq!(ts, vec![1.0, 2.0, 5.0, 6.0]);
        d.select(d.keys_in(&[tr], 0.0, 2.0));
        d.mirror_selected();
        let r = d.track_of(Joint::RShoulderRoll).expect("mirrored track");
        let rk = &d.dance().tracks[r].keys;
        assert_eq!(rk.len(), 2);
        assert!((rk[0].v + 0.2).abs() < 1e-12 && rk[0].t == 1.0, "roll changes sign");
        d.select(d.keys_in(&[r], 0.0, 8.0));
        d.delete_selected();
        assert!(d.track_of(Joint::RShoulderRoll).is_none(), "an emptied track goes");
        let pose = [0.05; crate::choreo::JOINT_COUNT];
        let line = d.store_pose(4.0, &pose, Some(Part::Head));
        assert_eq!(line, "2 keys stored at 4.00 s");
    }

    #[test]
    fn revisions_tell_documents_and_states_apart() {
        let (mut a, b) = (doc(), doc());
        assert_ne!(a.revision(), b.revision(), "two documents");
        let r = a.revision();
        a.undo();
        assert_ne!(a.revision(), r, "an undo");
        let r = a.revision();
        a.select([]);
        a.move_selected(1.0, 0.0);
        assert_eq!(a.revision(), r, "an edit that changes nothing");
    }

    #[test]
    fn the_status_line_counts_the_errors_an_edit_leaves() {
        let mut d = doc();
        // A key beyond the joint's limit is an error.
        let line = d.add_key(Joint::HeadYaw, 3.0, 5.0);
        assert!(line.ends_with("error") || line.ends_with("errors"), "{line}");
        assert!(!d.findings().is_empty());
    }

    #[test]
    fn save_is_clean_autosave_writes_a_newer_recovery_file() {
        let dir = std::env::temp_dir().join(format!("chorus-edit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("dance.ron");
        let mut d = doc();
        assert!(d.save().is_err(), "untitled: save as first");
        d.save_as(&path).expect("save");
        assert!(!d.is_dirty());
        assert_eq!(d.autosave().expect("autosave"), None, "nothing to recover");
        std::thread::sleep(std::time::Duration::from_millis(20));
        d.add_key(Joint::HeadPitch, 2.0, 0.1);
        let rec = d.autosave().expect("autosave").expect("written");
        assert_eq!(rec, dir.join("dance.recovery.ron"));
        assert_eq!(newer_recovery(&path), Some(rec.clone()));
        let recovered = Document::open(&rec).expect("recovery opens");
        assert_eq!(recovered.dance(), d.dance());
        d.save().expect("save");
        assert!(newer_recovery(&path).is_none(), "saving removes the recovery file");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Two untitled documents autosave to files of their own in the user's
    /// recovery folder; work left there by a studio that is gone is found
    /// again (newest first), a running one's is not; saving removes the
    /// untitled file.
    #[test]
    fn untitled_work_is_kept_apart_and_offered_back() {
        let dir = std::env::temp_dir().join(format!("chorus-untitled-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut a = doc().with_recovery_dir(&dir);
        a.add_key(Joint::HeadPitch, 2.0, 0.1);
        let mut b = doc().with_recovery_dir(&dir);
        b.add_key(Joint::HeadPitch, 2.0, -0.1);
        let (ra, rb) = (
            a.autosave().expect("a").expect("written"),
            b.autosave().expect("b").expect("written"),
        );
        assert_ne!(ra, rb, "two studios, one file");
        assert_eq!(Document::open(&ra).expect("a").dance(), a.dance());
        assert_eq!(Document::open(&rb).expect("b").dance(), b.dance());
        // This process runs: its files are not orphans.
        assert!(orphaned_untitled_recoveries(&dir).is_empty());
        // A studio that crashed (a pid no process has) left work behind.
        let left = dir.join("untitled-4000000000-1-0.recovery.ron");
        std::fs::copy(&ra, &left).expect("copy");
        assert_eq!(orphaned_untitled_recoveries(&dir), std::slice::from_ref(&left));
        let mut c = doc().with_recovery_dir(&dir);
        c.adopt_recovery(&left);
        c.add_key(Joint::HeadYaw, 1.0, 0.2);
        assert_eq!(c.autosave().expect("c").as_deref(), Some(left.as_path()));
        c.save_as(&dir.join("saved.ron")).expect("save");
        assert!(!left.exists(), "saved: the untitled recovery file goes");
        a.save_as(&dir.join("a.ron")).expect("save");
        assert!(!ra.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
