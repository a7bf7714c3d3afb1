//! The studio's authoring mode: the document, its files (new, open, save,
//! save as, import, autosave and recovery), the toolbar and shortcuts, the
//! joint sliders, the validation panel, and the preview by time or by phase.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::files::{self, Remembered};
use super::timeline::{self, Backdrop, TimelineState, Units};
use crate::choreo::edit::{
    newer_recovery, orphaned_untitled_recoveries, untitled_recovery_dir, Clipboard, Document, Frame, KeyRef,
};
use crate::choreo::model::resolved_handles;
use crate::choreo::nao::{head_pitch_range, Joint, Part, Pose, ALL};
use crate::choreo::{Sampler, Severity, Tangent};
use crate::music::tempo::Mark;
use crate::music::wave::Outline;

/// Unsaved work goes to the recovery file this often.
pub const AUTOSAVE_EVERY: Duration = Duration::from_secs(5);

/// A frame, for the arrow keys: Choregraphe's 25 per second.
pub const FRAME_S: f64 = 1.0 / 25.0;

/// How the preview moves the playhead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preview {
    /// By time: the playhead runs at 1×, looping the dance.
    Time,
    /// By phase: the playhead is where the music's leader puts the dance,
    /// (k mod cycles + φ/2π)·T, as the robots will dance it.
    Phase,
}

/// The music, as the preview by time plays it.
#[derive(Clone, Copy)]
pub struct MusicLink<'a> {
    /// Its transport.
    pub transport: &'a crate::music::playback::Transport,
    /// The music time of the dance's time 0, s.
    pub offset_s: f64,
}

/// What drives the by-time preview's playhead.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PreviewClock {
    /// The music, playing from the playhead; its position last read, s.
    Music { last: f64 },
    /// The studio's clock: the playhead was `from` at `at`.
    Wall { at: f64, from: f64 },
}

/// A question the user must answer.
#[derive(Debug, Clone, PartialEq)]
enum Dialog {
    /// A path to open, save as, or import.
    Path { purpose: PathPurpose, text: String },
    /// Unsaved changes would be lost by `then`.
    Unsaved { then: Pending },
    /// A recovery file newer than the document.
    Recover { recovery: PathBuf },
    /// The dance's frame: for a new dance, or the one open.
    Dance { new: bool, frame: Frame },
    /// Another file is there: write over it?
    Overwrite { to: PathBuf },
    /// The dance has errors: save it all the same (to `to`, or its own
    /// file)? The robot agent refuses such a dance.
    Broken { errors: usize, to: Option<PathBuf> },
}

/// What a path is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathPurpose {
    /// A dance to open.
    Open,
    /// Where to save the dance.
    SaveAs,
    /// A Choregraphe file to import.
    Import,
}

/// What waits on the unsaved-changes question.
#[derive(Debug, Clone, PartialEq)]
enum Pending {
    /// A new dance in this frame.
    New(Frame),
    Open(PathBuf),
    /// A Choregraphe file, and the timeline wanted (`#N`; None: the one
    /// with the most keys).
    Import(PathBuf, Option<String>),
    Close,
}

/// The authoring state.
pub struct Author {
    /// The document.
    pub doc: Document,
    /// The dope sheet's and curve view's state.
    pub timeline: TimelineState,
    /// The playhead, dance time, s.
    pub playhead: f64,
    /// The preview mode.
    pub preview: Preview,
    /// Playing by time.
    pub playing: bool,
    /// The sliders' pose, while the user poses the robot by hand.
    pub pose_override: Option<Pose>,
    /// Preview one robot instead of the whole formation.
    pub solo: bool,
    clipboard: Clipboard,
    sampler: Sampler,
    revision: u64,
    last_autosave: Instant,
    dialog: Option<Dialog>,
    /// The inspector's field being dragged or typed: the key and its time
    /// and value so far (one edit when it is let go).
    /// (And the document's revision then: an edit meanwhile drops it.)
    inspecting: Option<(KeyRef, f64, f64, u64)>,
    /// The document's revision the last frame saw.
    seen_revision: u64,
    /// The by-time preview's clock, while it plays.
    preview_clock: Option<PreviewClock>,
    /// The recent files and the units, kept between runs.
    remembered: Remembered,
    /// What waits on a save the Unsaved question asked for (New, Open,
    /// Import, Close), once it is saved.
    after_save: Option<Pending>,
    /// Where untitled dances made here keep their recovery files (None:
    /// the user's folder).
    pub recovery_dir: Option<PathBuf>,
    /// The path dialog's folder listing, and the folder it lists.
    listing: Option<(PathBuf, Result<Vec<files::Entry>, String>)>,
    /// The timelines of the file to import, the file, and the one picked.
    import_timelines: Option<(
        PathBuf,
        Result<Vec<crate::choreo::choregraphe::TimelineSummary>, String>,
    )>,
    import_pick: Option<usize>,
    /// The playhead as that clock last set it.
    clock_playhead: f64,
    /// By phase, the music plays (the playhead moves).
    phase_moving: bool,
    /// The window may close (asked and answered).
    pub close_confirmed: bool,
}

impl Author {
    /// Authoring `doc`; offers recovery when its recovery file is newer.
    pub fn new(doc: Document) -> Self {
        let sampler = Sampler::new(doc.dance());
        // A named dance offers its own recovery file when newer (an untitled
        // one: see `offer_untitled_recovery`).
        let dialog = doc
            .path()
            .and_then(newer_recovery)
            .map(|recovery| Dialog::Recover { recovery });
        Self {
            revision: doc.revision(),
            doc,
            timeline: TimelineState::default(),
            playhead: 0.0,
            preview: Preview::Time,
            playing: false,
            pose_override: None,
            solo: false,
            clipboard: Clipboard::default(),
            sampler,
            last_autosave: Instant::now(),
            dialog,
            inspecting: None,
            seen_revision: 0,
            preview_clock: None,
            remembered: Remembered::default(),
            after_save: None,
            recovery_dir: None,
            listing: None,
            import_timelines: None,
            import_pick: None,
            clock_playhead: 0.0,
            phase_moving: false,
            close_confirmed: false,
        }
    }

    /// For an untitled dance, offers the newest untitled work that a
    /// studio that is gone left in the user's recovery folder. The studio
    /// the user starts asks this; tests do not, so that what a crashed run
    /// left never changes what they draw.
    pub fn offer_untitled_recovery(&mut self) {
        if self.doc.path().is_some() || self.dialog.is_some() {
            return;
        }
        if let Some(recovery) = orphaned_untitled_recoveries(&untitled_recovery_dir())
            .into_iter()
            .next()
        {
            self.dialog = Some(Dialog::Recover { recovery });
        }
    }

    /// The sampler of the current dance.
    pub fn sampler(&mut self) -> &Sampler {
        if self.doc.revision() != self.revision {
            self.sampler = Sampler::new(self.doc.dance());
            self.revision = self.doc.revision();
        }
        &self.sampler
    }

    /// The pose shown: the sliders' while posing, else the dance's at the playhead.
    pub fn pose(&mut self) -> Pose {
        if let Some(p) = self.pose_override {
            return p;
        }
        let t = self.playhead;
        let mut p = self.sampler().pose(t);
        for (i, v) in p.iter_mut().enumerate() {
            if !v.is_finite() {
                *v = ALL[i].spec().min.max(0.0).min(ALL[i].spec().max);
            }
        }
        p
    }

    /// Remembers the recent files and the units in `remembered` (the
    /// user's, for the studio one starts; tests keep theirs in memory).
    pub fn remember_in(&mut self, remembered: Remembered) {
        self.timeline.units = remembered.units();
        self.remembered = remembered;
    }

    /// The recent files, newest first.
    pub fn recent(&self) -> &[PathBuf] {
        self.remembered.recent()
    }

    /// Asks for a path for `purpose`, the field filled with `text` (as
    /// the buttons do with the dance's folder or file).
    pub fn ask_path(&mut self, purpose: PathPurpose, text: &str) {
        self.dialog = Some(Dialog::Path {
            purpose,
            text: text.to_string(),
        });
    }

    fn path_dialog(&mut self, purpose: PathPurpose) {
        let text = match (purpose, self.doc.path()) {
            (PathPurpose::SaveAs, Some(p)) => p.display().to_string(),
            (_, Some(p)) => p.parent().map(|d| format!("{}/", d.display())).unwrap_or_default(),
            (PathPurpose::SaveAs, None) => std::env::current_dir()
                .map(|d| d.join("dance.ron").display().to_string())
                .unwrap_or_else(|_| "dance.ron".into()),
            (_, None) => std::env::current_dir()
                .map(|d| format!("{}/", d.display()))
                .unwrap_or_default(),
        };
        self.dialog = Some(Dialog::Path { purpose, text });
    }

    /// The dance's file name ("untitled" before it has one), with " •"
    /// while it has unsaved changes.
    pub fn title(&self) -> String {
        let name = match self.doc.path() {
            Some(p) => p.file_name().map_or("?".into(), |n| n.to_string_lossy().into_owned()),
            None => "untitled".into(),
        };
        if self.doc.is_dirty() {
            format!("{name} •")
        } else {
            name
        }
    }

    /// Whether the window may close now; asks first when there are unsaved changes.
    pub fn may_close(&mut self) -> bool {
        if self.close_confirmed || !self.doc.is_dirty() {
            return true;
        }
        self.dialog = Some(Dialog::Unsaved { then: Pending::Close });
        false
    }

    /// Moves the playhead by the preview, once a frame. `now` is the
    /// studio's clock (s): by time, the playhead is where that clock (or
    /// the music's, when the music covers the playhead) says, however long
    /// a frame took; a slow renderer skips frames, it never slows the
    /// dance. By time, the music plays along from the playhead; by phase,
    /// the playhead is where the music's leader puts the dance.
    pub fn advance(&mut self, now: f64, music: Option<MusicLink<'_>>) {
        // An edit of the dance shows the dance again, not the sliders' pose.
        if self.doc.revision() != self.seen_revision {
            self.seen_revision = self.doc.revision();
            self.pose_override = None;
        }
        let d = self.doc.dance();
        let (duration, period, cycles) = (d.duration_s, d.period_s(), d.cycles.max(1));
        match self.preview {
            Preview::Time if self.playing && duration > 0.0 => {
                // The playhead moved by hand (a click, Home, an arrow): the
                // clock starts again from there.
                if self.preview_clock.is_some() && self.playhead != self.clock_playhead {
                    self.stop_preview_clock(music.as_ref());
                }
                self.advance_by_time(now, music.as_ref(), duration);
                self.clock_playhead = self.playhead;
            }
            Preview::Phase => {
                self.stop_preview_clock(music.as_ref());
                self.phase_moving = false;
                if let Some(m) = &music {
                    use crate::music::playback::MusicClock as _;
                    let r = m.transport.reading();
                    self.phase_moving = r.playing;
                    let pos = r.position_s;
                    let turns = pos / period;
                    let k = turns.floor().rem_euclid(f64::from(cycles));
                    self.playhead = (k + turns.fract()) * period;
                }
            }
            Preview::Time => self.stop_preview_clock(music.as_ref()),
        }
    }

    /// One frame of the by-time preview: the music drives the playhead
    /// where it covers it, else the studio's clock.
    fn advance_by_time(&mut self, now: f64, music: Option<&MusicLink<'_>>, duration: f64) {
        use crate::music::playback::MusicClock as _;
        // The music covers dance time p (with a margin before its end).
        let covers = |p: f64, m: &MusicLink<'_>| {
            let t = p + m.offset_s;
            t >= 0.0 && t < m.transport.duration_s() - 0.05
        };
        // Where the clock that drives the playhead puts it now.
        let mut p = match (self.preview_clock, music) {
            (None, _) | (Some(PreviewClock::Music { .. }), None) => self.playhead,
            (Some(PreviewClock::Wall { at, from }), _) => from + (now - at).max(0.0),
            (Some(PreviewClock::Music { last }), Some(m)) => {
                let r = m.transport.reading();
                if !r.playing {
                    // Paused from the transport: the preview stops there.
                    self.playing = false;
                    self.preview_clock = None;
                    return;
                }
                if last - r.position_s > 0.5 * m.transport.duration_s() {
                    // The music went round (it loops): it ended, and the
                    // dance goes on from the music's end on the studio's clock.
                    m.transport.duration_s() - m.offset_s
                } else {
                    // (A reading steps back by an output buffer's lateness
                    // now and then: the playhead never does.)
                    r.position_s.max(last) - m.offset_s
                }
            }
        };
        if p >= duration {
            // A new lap, from the top.
            p = p.rem_euclid(duration);
            self.stop_preview_clock(music);
        }
        self.playhead = p.max(0.0);
        // Which clock drives it from here: the music where it covers the
        // playhead, else the studio's.
        match music.filter(|m| covers(p, m)) {
            Some(m) => {
                if !matches!(self.preview_clock, Some(PreviewClock::Music { .. })) {
                    m.transport.seek(p + m.offset_s);
                    m.transport.play();
                }
                self.preview_clock = Some(PreviewClock::Music { last: p + m.offset_s });
            }
            None => {
                if !matches!(self.preview_clock, Some(PreviewClock::Wall { .. })) {
                    self.stop_preview_clock(music);
                    self.preview_clock = Some(PreviewClock::Wall { at: now, from: p });
                }
            }
        }
    }

    /// Stops the preview by time (leaving the editor): the music it played
    /// stops with it.
    pub fn stop_preview(&mut self, music: Option<MusicLink<'_>>) {
        self.playing = false;
        self.stop_preview_clock(music.as_ref());
    }

    /// The by-time preview stopped: the music it played stops with it.
    fn stop_preview_clock(&mut self, music: Option<&MusicLink<'_>>) {
        if let Some(clock) = self.preview_clock.take() {
            if let (PreviewClock::Music { .. }, Some(m)) = (clock, music) {
                m.transport.pause();
            }
        }
    }

    /// Writes the recovery file when it is due.
    pub fn autosave_if_due(&mut self) -> Option<String> {
        if self.last_autosave.elapsed() < AUTOSAVE_EVERY {
            return None;
        }
        self.last_autosave = Instant::now();
        match self.doc.autosave() {
            Ok(Some(p)) => {
                tracing::debug!("autosaved to {}", p.display());
                None
            }
            Ok(None) => None,
            Err(e) => Some(format!("autosave failed: {e}")),
        }
    }

    fn save(&mut self) -> String {
        if self.doc.path().is_none() {
            self.path_dialog(PathPurpose::SaveAs);
            return "save as…".into();
        }
        self.save_checked(None)
    }

    /// The validator's errors now.
    fn errors(&self) -> usize {
        self.doc
            .findings()
            .iter()
            .filter(|f| f.severity == Severity::Error)
            .count()
    }

    /// Saves (to `to`, else the dance's own file), asking first when the
    /// dance has errors: a choreographer never writes a dance the robots
    /// will refuse without a word.
    fn save_checked(&mut self, to: Option<PathBuf>) -> String {
        let errors = self.errors();
        if errors > 0 {
            self.dialog = Some(Dialog::Broken { errors, to });
            return format!("{errors} errors: save anyway?");
        }
        self.write(to)
    }

    fn write(&mut self, to: Option<PathBuf>) -> String {
        let saved = match &to {
            Some(p) => self.doc.save_as(p),
            None => self.doc.save(),
        };
        match saved {
            Ok(s) => {
                if let Some(p) = self.doc.path().map(Path::to_path_buf) {
                    self.remembered.push(&p);
                }
                match self.after_save.take() {
                    Some(then) if !self.doc.is_dirty() => format!("{s}; {}", self.run(then)),
                    _ => s,
                }
            }
            Err(e) => {
                self.after_save = None;
                format!("not saved: {e}")
            }
        }
    }

    fn run(&mut self, p: Pending) -> String {
        match p {
            Pending::New(frame) => {
                self.doc = self.untitled(frame.new_dance());
                self.playhead = 0.0;
                format!("new dance: {}", frame.name.trim())
            }
            Pending::Open(path) => self.open(&path),
            Pending::Import(path, timeline) => {
                match crate::choreo::choregraphe::import_file(&path, timeline.as_deref()) {
                    Ok(imp) => {
                        let keys: usize = imp.choreography.tracks.iter().map(|t| t.keys.len()).sum();
                        let name = imp.choreography.name.clone();
                        self.doc = self.untitled(imp.choreography);
                        self.playhead = 0.0;
                        self.remembered.push(&path);
                        format!("imported {name} from {} ({keys} keys)", path.display())
                    }
                    Err(e) => format!("not imported: {e}"),
                }
            }
            Pending::Close => {
                self.close_confirmed = true;
                "closing".into()
            }
        }
    }

    /// Opens `path` (and offers its recovery file when newer).
    pub fn open(&mut self, path: &Path) -> String {
        match Document::open(path) {
            Ok(doc) => {
                let remembered = std::mem::take(&mut self.remembered);
                let recovery_dir = self.recovery_dir.take();
                *self = Self::new(doc);
                self.remember_in(remembered);
                self.recovery_dir = recovery_dir;
                self.remembered.push(path);
                format!("opened {}", path.display())
            }
            Err(e) => format!("not opened: {e}"),
        }
    }

    fn guarded(&mut self, p: Pending) -> Option<String> {
        if self.doc.is_dirty() {
            self.dialog = Some(Dialog::Unsaved { then: p });
            None
        } else {
            Some(self.run(p))
        }
    }

    /// The keyboard shortcuts. `text_focus`: a text field has the keys.
    pub fn shortcuts(&mut self, ctx: &egui::Context, music_toggle: &mut dyn FnMut()) -> Option<String> {
        if ctx.egui_wants_keyboard_input() {
            return None;
        }
        use egui::{Key, KeyboardShortcut, Modifiers};
        let redo = KeyboardShortcut::new(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
        let undo = KeyboardShortcut::new(Modifiers::COMMAND, Key::Z);
        let save = KeyboardShortcut::new(Modifiers::COMMAND, Key::S);
        let copy = KeyboardShortcut::new(Modifiers::COMMAND, Key::C);
        let paste = KeyboardShortcut::new(Modifiers::COMMAND, Key::V);
        let (r, u, s, c, v) = ctx.input_mut(|i| {
            (
                i.consume_shortcut(&redo),
                i.consume_shortcut(&undo),
                i.consume_shortcut(&save),
                i.consume_shortcut(&copy),
                i.consume_shortcut(&paste),
            )
        });
        let (space, del, left, right, home, end) = ctx.input(|i| {
            (
                i.key_pressed(Key::Space),
                i.key_pressed(Key::Delete) || i.key_pressed(Key::Backspace),
                i.key_pressed(Key::ArrowLeft),
                i.key_pressed(Key::ArrowRight),
                i.key_pressed(Key::Home),
                i.key_pressed(Key::End),
            )
        });
        // The time line's zoom: + and - about the playhead, Z the whole
        // dance, Shift+Z the selection (Ctrl with + or - zooms the whole
        // window, as everywhere in egui).
        let (zoom_in, zoom_out, fit, frame) = ctx.input(|i| {
            let plain = !i.modifiers.command && !i.modifiers.alt;
            let z = plain && i.key_pressed(Key::Z);
            (
                plain && (i.key_pressed(Key::Plus) || i.key_pressed(Key::Equals)),
                plain && i.key_pressed(Key::Minus),
                z && !i.modifiers.shift,
                z && i.modifiers.shift,
            )
        });
        if zoom_in || zoom_out {
            self.timeline.zoom_by(if zoom_in { 1.5 } else { 1.0 / 1.5 });
            return None;
        }
        if fit {
            self.timeline.fit();
            return Some("the whole dance".into());
        }
        if frame {
            self.timeline.frame_selection();
            return Some(format!("{} keys framed", self.doc.selection().len()));
        }
        let duration = self.doc.dance().duration_s;
        if r {
            return Some(self.doc.redo());
        }
        if u {
            return Some(self.doc.undo());
        }
        if s {
            return Some(self.save());
        }
        if c {
            self.clipboard = self.doc.copy_selected();
            return Some(format!("{} keys copied", self.clipboard.len()));
        }
        if v {
            let clip = self.clipboard.clone();
            return Some(self.doc.paste(&clip, self.playhead));
        }
        if space {
            match self.preview {
                Preview::Time => self.playing = !self.playing,
                Preview::Phase => music_toggle(),
            }
            return None;
        }
        if del && !self.doc.selection().is_empty() {
            return Some(self.doc.delete_selected());
        }
        if home || end {
            self.playhead = if home { 0.0 } else { duration };
            self.pose_override = None;
            return None;
        }
        if left || right {
            let step = if left { -FRAME_S } else { FRAME_S };
            self.playhead = ((self.playhead / FRAME_S).round() * FRAME_S + step).clamp(0.0, duration);
            self.pose_override = None;
        }
        None
    }

    /// The toolbar: files, edits, interpolation, storing poses, preview.
    pub fn toolbar(&mut self, ui: &mut egui::Ui) -> Option<String> {
        let mut status = None;
        ui.horizontal_wrapped(|ui| {
            ui.strong(self.title()).on_hover_text(match self.doc.path() {
                Some(p) => format!("{} (• : unsaved changes)", p.display()),
                None => "not saved yet (• : unsaved changes)".into(),
            });
            ui.separator();
            if ui
                .button("New…")
                .on_hover_text("A new, empty dance: its name, length, cycles and music")
                .clicked()
            {
                let mut frame = Frame::of(self.doc.dance());
                frame.name = "untitled".into();
                // The new dance has no folder yet: its music by a path
                // that does not depend on one.
                frame.music_file = self.music_path_for_untitled(&frame.music_file);
                self.dialog = Some(Dialog::Dance { new: true, frame });
            }
            if ui
                .button("Dance…")
                .on_hover_text("This dance's name, length, cycles and music")
                .clicked()
            {
                self.dialog = Some(Dialog::Dance {
                    new: false,
                    frame: Frame::of(self.doc.dance()),
                });
            }
            if ui.button("Open…").clicked() {
                self.path_dialog(PathPurpose::Open);
            }
            if ui.button("Save").on_hover_text("Ctrl+S").clicked() {
                status = Some(self.save());
            }
            if ui.button("Save as…").clicked() {
                self.path_dialog(PathPurpose::SaveAs);
            }
            if ui
                .button("Import…")
                .on_hover_text("A Choregraphe file: behavior.xar, .crg or a Python export")
                .clicked()
            {
                self.path_dialog(PathPurpose::Import);
            }
            ui.separator();
            if ui
                .add_enabled(self.doc.can_undo(), egui::Button::new("Undo"))
                .on_hover_text("Ctrl+Z")
                .clicked()
            {
                status = Some(self.doc.undo());
            }
            if ui
                .add_enabled(self.doc.can_redo(), egui::Button::new("Redo"))
                .on_hover_text("Ctrl+Shift+Z")
                .clicked()
            {
                status = Some(self.doc.redo());
            }
            let any = !self.doc.selection().is_empty();
            if ui
                .add_enabled(any, egui::Button::new("Delete"))
                .on_hover_text("Delete")
                .clicked()
            {
                status = Some(self.doc.delete_selected());
            }
            if ui
                .add_enabled(any, egui::Button::new("Mirror L-R"))
                .on_hover_text("The selected keys onto the other side's joints")
                .clicked()
            {
                status = Some(self.doc.mirror_selected());
            }
            // The selected keys' interpolation shows as the pressed button
            // (none when they differ).
            let current = self.selected_interpolation();
            for (label, tangent) in [
                ("Auto", Tangent::Auto),
                ("Linear", Tangent::Linear),
                ("Constant", Tangent::Constant),
            ] {
                let on = current == Some(tangent);
                if ui
                    .add_enabled(any, egui::Button::selectable(on, label))
                    .on_hover_text(format!("Interpolation of the selected keys. {}", timeline::KEY_MARKS))
                    .clicked()
                {
                    status = Some(self.doc.set_interpolation(tangent));
                }
            }
            ui.separator();
            let pose = self.pose();
            if ui
                .button("Store all")
                .on_hover_text("Store joints in keyframe: every joint's value at the playhead")
                .clicked()
            {
                status = Some(self.doc.store_pose(self.playhead, &pose, None));
                self.pose_override = None;
            }
            for (part, label) in [
                (Part::Head, "Head"),
                (Part::LArm, "LArm"),
                (Part::RArm, "RArm"),
                (Part::LLeg, "LLeg"),
                (Part::RLeg, "RLeg"),
            ] {
                if ui
                    .small_button(label)
                    .on_hover_text(format!("Store the {label} joints"))
                    .clicked()
                {
                    status = Some(self.doc.store_pose(self.playhead, &pose, Some(part)));
                    self.pose_override = None;
                }
            }
            ui.separator();
            if ui
                .button("Fit")
                .on_hover_text("The whole dance in the time line (Z)")
                .clicked()
            {
                self.timeline.fit();
            }
            if ui
                .add_enabled(any, egui::Button::new("Frame keys"))
                .on_hover_text("The selected keys across the time line (Shift+Z)")
                .clicked()
            {
                self.timeline.frame_selection();
            }
            ui.checkbox(&mut self.timeline.follow, "Follow")
                .on_hover_text("Keep the playhead in view while the preview runs. Zoom: Ctrl+wheel, + and -");
            ui.checkbox(&mut self.timeline.snap, "Snap")
                .on_hover_text("Dragged keys snap to beats (hold Alt not to)");
            ui.checkbox(&mut self.solo, "One robot")
                .on_hover_text("Preview one robot, not the formation");
            ui.radio_value(&mut self.preview, Preview::Time, "By time");
            ui.radio_value(&mut self.preview, Preview::Phase, "By phase")
                .on_hover_text("The playhead follows the music's leader, as the robots will");
            if self.preview == Preview::Time {
                let label = if self.playing { "Stop" } else { "Preview" };
                if ui.button(label).on_hover_text("Space").clicked() {
                    self.playing = !self.playing;
                }
            }
        });
        status
    }

    /// The selected keys' interpolation, when they all share one (both sides).
    fn selected_interpolation(&self) -> Option<Tangent> {
        let mut modes = self
            .doc
            .selection()
            .iter()
            .filter_map(|r| self.doc.key(*r))
            .map(|k| (kind(k.left), kind(k.right)));
        let (l, r) = modes.next()?;
        (l == r && modes.all(|m| m == (l, r))).then_some(l)
    }

    /// The inspector: each selected key's joint, time and value, typed or
    /// dragged exactly (values in degrees or radians, the user's choice),
    /// and its interpolation. A drag or a typed value is one edit.
    pub fn inspector(&mut self, ui: &mut egui::Ui) -> Option<String> {
        let mut status = None;
        ui.horizontal(|ui| {
            ui.label("Values in");
            ui.radio_value(&mut self.timeline.units, Units::Degrees, "degrees");
            ui.radio_value(&mut self.timeline.units, Units::Radians, "radians");
        });
        self.remembered.set_units(self.timeline.units);
        let selection: Vec<KeyRef> = self.doc.selection().iter().copied().collect();
        // A field left mid-edit on a key no longer selected is forgotten.
        if self.inspecting.is_some_and(|(k, ..)| !selection.contains(&k)) {
            self.inspecting = None;
        }
        if selection.is_empty() {
            ui.weak("no key selected: click or box-select keys in the time line");
            return None;
        }
        let units = self.timeline.units;
        let duration = self.doc.dance().duration_s;
        const SHOWN: usize = 8;
        let mut commit: Option<(KeyRef, f64, f64)> = None;
        let mut interpolation: Option<(KeyRef, (Tangent, Tangent))> = None;
        egui::Grid::new("inspector")
            .num_columns(4)
            .striped(true)
            .show(ui, |ui| {
                ui.strong("joint");
                let time_head = ui.strong("time").id;
                let value_head = ui.strong("value").id;
                let interp_head = ui.strong("interpolation").id;
                ui.end_row();
                for &r in selection.iter().take(SHOWN) {
                    let Some(key) = self.doc.key(r).copied() else {
                        continue;
                    };
                    let track = &self.doc.dance().tracks[r.track];
                    let Some(joint) = Joint::from_name(&track.joint) else {
                        continue;
                    };
                    ui.label(joint.name());
                    let (mut t, mut v) = match self.inspecting {
                        Some((k, t, v, rev)) if k == r && rev == self.doc.revision() => (t, v),
                        _ => (key.t, key.v),
                    };
                    let tr = ui
                        .add(
                            egui::DragValue::new(&mut t)
                                .speed(FRAME_S)
                                .range(0.0..=duration)
                                // A typed value lands on Enter (or leaving the
                                // field), not at every keystroke; a key drawn
                                // past the range is shown as it is, not edited.
                                .update_while_editing(false)
                                .clamp_existing_to_range(false)
                                .max_decimals(3)
                                .suffix(" s"),
                        )
                        .labelled_by(time_head)
                        .on_hover_text("The key's time, s: drag, or click and type");
                    let (lo, hi) = (joint.spec().min, joint.spec().max);
                    let mut shown = units.shown(joint, v);
                    let (slo, shi) = (units.shown(joint, lo), units.shown(joint, hi));
                    let vr = ui
                        .add(
                            egui::DragValue::new(&mut shown)
                                .speed((shi - slo) / 400.0)
                                .range(slo..=shi)
                                .update_while_editing(false)
                                .clamp_existing_to_range(false)
                                .max_decimals(if units == Units::Degrees { 2 } else { 4 })
                                .suffix(units.suffix(joint)),
                        )
                        .labelled_by(value_head)
                        .on_hover_text(format!(
                            "The key's value, within the joint's limits {slo:.2} to {shi:.2}{}",
                            units.suffix(joint)
                        ));
                    if vr.changed() {
                        v = units.stored(joint, shown).clamp(lo, hi);
                    }
                    for resp in [&tr, &vr] {
                        if resp.changed() {
                            self.inspecting = Some((r, t, v, self.doc.revision()));
                        }
                        // A typed value lands when typed, a drag when let go.
                        if (resp.changed() && !resp.dragged()) || resp.drag_stopped() {
                            let revision = self.doc.revision();
                            commit = self
                                .inspecting
                                .take()
                                .filter(|(k, _, _, rev)| *k == r && *rev == revision)
                                .map(|(k, t, v, _)| (k, t, v))
                                .or(Some((r, t, v)));
                        }
                    }
                    let current = (kind(key.left), kind(key.right));
                    let text = if current.0 == current.1 {
                        tangent_name(current.0).to_string()
                    } else {
                        format!("{} in, {} out", tangent_name(current.0), tangent_name(current.1))
                    };
                    let combo = egui::ComboBox::from_id_salt(("interpolation", r.track, r.key))
                        .selected_text(text)
                        .show_ui(ui, |ui| {
                            for choice in [
                                Tangent::Auto,
                                Tangent::Linear,
                                Tangent::Constant,
                                Tangent::Bezier(0.0, 0.0),
                            ] {
                                let on = current == (choice, choice) || (current.0 == choice && current.1 == choice);
                                if ui.selectable_label(on, tangent_name(choice)).clicked() {
                                    interpolation = Some((r, self.tangents_for(r, choice)));
                                }
                            }
                        });
                    combo.response.labelled_by(interp_head);
                    ui.end_row();
                }
            });
        if selection.len() > SHOWN {
            ui.weak(format!("and {} more keys", selection.len() - SHOWN));
        }
        if let Some((r, t, v)) = commit {
            let key = self.doc.key(r).copied();
            let changed_t = key.is_some_and(|k| (k.t - t).abs() > 1e-12);
            let changed_v = key.is_some_and(|k| (k.v - v).abs() > 1e-12);
            if changed_t || changed_v {
                status = Some(
                    self.doc
                        .set_key(r, changed_t.then_some(t), changed_v.then_some(v), None),
                );
                self.pose_override = None;
            }
        }
        if let Some((r, tangents)) = interpolation {
            status = Some(self.doc.set_key(r, None, None, Some(tangents)));
        }
        status
    }

    /// The import dialog's choice among a XAR's (or a .crg's) timelines:
    /// the importer's own list (`chorus import --list`), with the one it
    /// takes by default named.
    fn timeline_picker(&mut self, ui: &mut egui::Ui, text: &str) {
        let path = PathBuf::from(text.trim());
        let name = path.to_string_lossy();
        if !(path.is_file() && (name.ends_with(".xar") || name.ends_with(".crg"))) {
            return;
        }
        if self.import_timelines.as_ref().is_none_or(|(p, _)| *p != path) {
            let list = crate::choreo::choregraphe::list_file(&path).map_err(|e| e.to_string());
            self.import_timelines = Some((path.clone(), list));
            self.import_pick = None;
        }
        let Some((_, list)) = &self.import_timelines else {
            return;
        };
        match list {
            Ok(list) => {
                let with_keys: Vec<_> = list.iter().filter(|t| t.keys > 0).collect();
                if with_keys.len() < 2 {
                    return;
                }
                let describe = |t: &crate::choreo::choregraphe::TimelineSummary| {
                    format!("#{} {} ({:.1} s, {} keys)", t.index, t.path, t.duration_s, t.keys)
                };
                let selected = match self.import_pick.and_then(|i| list.iter().find(|t| t.index == i)) {
                    Some(t) => describe(t),
                    None => "the one with the most keys".into(),
                };
                let mut pick = self.import_pick;
                ui.horizontal(|ui| {
                    let label = ui.label("Timeline:");
                    egui::ComboBox::from_id_salt("import-timeline")
                        .selected_text(selected)
                        .width(380.0)
                        .show_ui(ui, |ui| {
                            ui.selectable_value(&mut pick, None, "the one with the most keys");
                            for t in &with_keys {
                                ui.selectable_value(&mut pick, Some(t.index), describe(t));
                            }
                        })
                        .response
                        .labelled_by(label.id);
                });
                self.import_pick = pick;
            }
            Err(e) => {
                ui.colored_label(egui::Color32::from_rgb(230, 80, 70), e);
            }
        }
    }

    /// An untitled document of `dance`, its recovery file where this
    /// editor keeps them.
    fn untitled(&self, dance: crate::choreo::Choreography) -> Document {
        let doc = Document::new(dance, None);
        match &self.recovery_dir {
            Some(dir) => doc.with_recovery_dir(dir),
            None => doc,
        }
    }

    /// This dance's music file, for a new (untitled) dance made from it: by
    /// its whole path when this dance's folder resolves it (an untitled
    /// dance has no folder for it to be relative to); else as it is.
    fn music_path_for_untitled(&self, file: &str) -> String {
        let f = Path::new(file.trim());
        match self.doc.path().and_then(Path::parent) {
            Some(dir) if !file.trim().is_empty() && f.is_relative() => {
                let base = dir.join(f);
                std::path::absolute(&base).unwrap_or(base).display().to_string()
            }
            _ => file.trim().to_string(),
        }
    }

    /// Both sides of key `r` set to `choice`; a Bézier choice starts from
    /// the handles the curve has now, so the curve does not jump.
    fn tangents_for(&self, r: KeyRef, choice: Tangent) -> (Tangent, Tangent) {
        if !matches!(choice, Tangent::Bezier(..)) {
            return (choice, choice);
        }
        let keys = &self.doc.dance().tracks[r.track].keys;
        let key = keys.get(r.key);
        let handles = resolved_handles(keys);
        let explicit = |t: Option<Tangent>, h: Option<(f64, f64)>, right: bool| match t {
            Some(Tangent::Bezier(a, b)) => Tangent::Bezier(a, b),
            _ => {
                let (dt, dv) = h.unwrap_or((0.0, 0.0));
                let min = crate::choreo::edit::MIN_HANDLE_S;
                let dt = if right { dt.max(min) } else { dt.min(-min) };
                Tangent::Bezier(dt, dv)
            }
        };
        let h = handles.get(r.key);
        (
            explicit(key.map(|k| k.left), h.map(|h| h.0), false),
            explicit(key.map(|k| k.right), h.map(|h| h.1), true),
        )
    }

    /// The sliders, grouped by body part (each part folds): one per joint
    /// within its limits (HeadPitch within the range at the current
    /// HeadYaw); moving one poses the robot by hand.
    pub fn sliders(&mut self, ui: &mut egui::Ui) {
        let mut pose = self.pose();
        let mut changed = false;
        let units = self.timeline.units;
        // The legs start folded: a dance moves them least (the robot
        // stands on them).
        for (part, label, open) in [
            (Part::Head, "Head", true),
            (Part::LArm, "Left arm", true),
            (Part::RArm, "Right arm", true),
            (Part::LLeg, "Left leg", false),
            (Part::RLeg, "Right leg", false),
        ] {
            egui::CollapsingHeader::new(label)
                .id_salt(("pose-part", label))
                .default_open(open)
                .show(ui, |ui| {
                    for j in ALL.iter().copied().filter(|j| j.spec().part == part) {
                        let (mut lo, mut hi) = (j.spec().min, j.spec().max);
                        if j == Joint::HeadPitch {
                            (lo, hi) = head_pitch_range(pose[Joint::HeadYaw.index()]);
                        }
                        let v = &mut pose[j.index()];
                        let mut shown = units.shown(j, v.clamp(lo, hi));
                        let (slo, shi) = (units.shown(j, lo), units.shown(j, hi));
                        let decimals = if units == Units::Degrees && j != Joint::LHand && j != Joint::RHand {
                            1
                        } else {
                            3
                        };
                        if ui
                            .add(
                                egui::Slider::new(&mut shown, slo..=shi)
                                    .text(j.name())
                                    .fixed_decimals(decimals)
                                    .suffix(units.suffix(j)),
                            )
                            .changed()
                        {
                            // The slider's rounding never crosses a limit.
                            *v = units.stored(j, shown).clamp(lo, hi);
                            changed = true;
                        }
                    }
                });
        }
        if changed {
            self.pose_override = Some(pose);
        }
        if self.pose_override.is_some() && ui.button("Back to the dance's pose").clicked() {
            self.pose_override = None;
        }
    }

    /// The validator's findings; a click jumps to the place.
    pub fn findings(&mut self, ui: &mut egui::Ui) {
        let findings = self.doc.findings().to_vec();
        let (errors, warnings) = findings.iter().fold((0, 0), |(e, w), f| match f.severity {
            Severity::Error => (e + 1, w),
            Severity::Warning => (e, w + 1),
        });
        ui.label(format!("{errors} errors, {warnings} warnings"));
        egui::ScrollArea::vertical().id_salt("findings").show(ui, |ui| {
            for f in findings.iter().take(500) {
                let color = match f.severity {
                    Severity::Error => egui::Color32::from_rgb(230, 80, 70),
                    Severity::Warning => egui::Color32::from_rgb(235, 170, 40),
                };
                let text = egui::RichText::new(f.to_string()).color(color).size(11.0);
                // Wrapped to the panel, whole: never cut off.
                let label = egui::Label::new(text).wrap().sense(egui::Sense::click());
                if ui.add(label).on_hover_text(f.to_string()).clicked() {
                    if let Some(t) = f.time_s {
                        self.playhead = t;
                        let zoom = f64::from(self.timeline.zoom);
                        self.timeline.scroll_s = (t - 200.0 / zoom).max(0.0);
                    }
                    if let Some(track) = Joint::from_name(&f.track).and_then(|j| self.doc.track_of(j)) {
                        let keys =
                            self.doc
                                .keys_in(&[track], f.time_s.unwrap_or(0.0) - 1e-6, f.time_s.unwrap_or(0.0) + 1e-6);
                        self.doc.select(keys);
                    }
                }
            }
        });
    }

    /// The timeline and curve view, with the music's beats (`marks`) and
    /// outline (and the music time of the dance's 0) in dance time.
    pub fn timelines(&mut self, ui: &mut egui::Ui, marks: &[Mark], music: Option<(&Outline, f64)>) -> Option<String> {
        let backdrop = Backdrop {
            marks,
            period_s: self.doc.dance().period_s(),
            music,
        };
        // Follow only while the preview moves the playhead: a paused music
        // leaves the view where the user puts it.
        self.timeline.running = match self.preview {
            Preview::Time => self.playing,
            Preview::Phase => self.phase_moving,
        };
        let mut status = None;
        egui::ScrollArea::vertical()
            .id_salt("dope-sheet")
            .scroll_source(egui::scroll_area::ScrollSource::SCROLL_BAR)
            .max_height(ui.available_height() * 0.62)
            .show(ui, |ui| {
                let before = self.playhead;
                status = timeline::dope_sheet(ui, &mut self.doc, &mut self.timeline, &mut self.playhead, &backdrop);
                if self.playhead != before {
                    self.pose_override = None;
                }
            });
        ui.separator();
        let _ = self.sampler();
        let h = ui.available_height().max(80.0);
        let playhead = self.playhead;
        if let Some(s) = timeline::curve_view(ui, &mut self.doc, &mut self.timeline, &self.sampler, playhead, h) {
            status = Some(s);
        }
        status
    }

    /// The open dialog, if any.
    pub fn dialogs(&mut self, ctx: &egui::Context) -> Option<String> {
        let dialog = self.dialog.take()?;
        let mut status = None;
        let mut close = false;
        let mut keep = dialog.clone();
        match dialog {
            Dialog::Path { purpose, mut text } => {
                let title = match purpose {
                    PathPurpose::Open => "Open a dance",
                    PathPurpose::SaveAs => "Save as",
                    PathPurpose::Import => "Import a Choregraphe file",
                };
                let extensions: &[&str] = match purpose {
                    PathPurpose::Open | PathPurpose::SaveAs => &[".ron"],
                    PathPurpose::Import => &[".xar", ".crg", ".py"],
                };
                let mut accept = false;
                egui::Window::new(title)
                    .collapsible(false)
                    .default_width(520.0)
                    .show(ctx, |ui| {
                        ui.horizontal(|ui| {
                            let label = ui.label("Path:");
                            let edit = ui
                                .add(egui::TextEdit::singleline(&mut text).desired_width(440.0))
                                .labelled_by(label.id);
                            accept |= edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
                        });
                        // The folder the path is in: its folders and the files that fit.
                        let folder = files::folder_of(&text);
                        if self.listing.as_ref().is_none_or(|(f, _)| *f != folder) {
                            self.listing = Some((folder.clone(), files::list_folder(&folder, extensions)));
                        }
                        ui.horizontal(|ui| {
                            if ui.small_button("Up").on_hover_text("The folder above").clicked() {
                                if let Some(up) = folder.parent() {
                                    text = format!("{}/", up.display());
                                }
                            }
                            ui.monospace(folder.display().to_string());
                        });
                        egui::ScrollArea::vertical()
                            .id_salt("path-browser")
                            .max_height(170.0)
                            .show(ui, |ui| match self.listing.as_ref().map(|(_, l)| l) {
                                Some(Ok(entries)) if entries.is_empty() => {
                                    ui.weak("nothing here that fits");
                                }
                                Some(Ok(entries)) => {
                                    for e in entries {
                                        let path = folder.join(&e.name);
                                        let label = if e.folder {
                                            format!("{}/", e.name)
                                        } else {
                                            e.name.clone()
                                        };
                                        let on = path == std::path::Path::new(text.trim());
                                        let r = ui.selectable_label(on, label);
                                        if r.clicked() {
                                            text = if e.folder {
                                                format!("{}/", path.display())
                                            } else {
                                                path.display().to_string()
                                            };
                                        }
                                        if r.double_clicked() && !e.folder {
                                            accept = true;
                                        }
                                    }
                                }
                                Some(Err(e)) => {
                                    ui.colored_label(egui::Color32::from_rgb(230, 80, 70), e);
                                }
                                None => {}
                            });
                        let recent: Vec<PathBuf> = self
                            .remembered
                            .recent()
                            .iter()
                            .filter(|p| {
                                let n = p.to_string_lossy();
                                extensions.iter().any(|x| n.ends_with(x))
                            })
                            .cloned()
                            .collect();
                        if !recent.is_empty() {
                            ui.separator();
                            ui.label("Recent:");
                            for p in recent {
                                if ui.selectable_label(false, p.display().to_string()).clicked() {
                                    text = p.display().to_string();
                                }
                            }
                        }
                        if purpose == PathPurpose::Import {
                            self.timeline_picker(ui, &text);
                        }
                        ui.horizontal(|ui| {
                            if ui.button("OK").clicked() {
                                accept = true;
                            }
                            if ui.button("Cancel").clicked() {
                                self.after_save = None;
                                close = true;
                            }
                        });
                    });
                if accept {
                    let path = PathBuf::from(text.trim());
                    status = match purpose {
                        PathPurpose::Open => self.guarded(Pending::Open(path)),
                        PathPurpose::Import => {
                            let timeline = self.import_pick.map(|i| format!("#{i}"));
                            self.guarded(Pending::Import(path, timeline))
                        }
                        PathPurpose::SaveAs => {
                            let other = path.exists() && self.doc.path() != Some(path.as_path());
                            if other {
                                self.dialog = Some(Dialog::Overwrite { to: path });
                                Some("that file exists: write over it?".into())
                            } else {
                                Some(self.save_checked(Some(path)))
                            }
                        }
                    };
                    close = true;
                }
                if close {
                    self.listing = None;
                    self.import_timelines = None;
                    self.import_pick = None;
                }
                keep = Dialog::Path { purpose, text };
            }
            Dialog::Dance { new, mut frame } => {
                let mut accept = false;
                egui::Window::new(if new { "New dance" } else { "Dance" })
                    .collapsible(false)
                    .show(ctx, |ui| {
                        egui::Grid::new("dance-frame").num_columns(2).show(ui, |ui| {
                            let l = ui.label("Name");
                            ui.text_edit_singleline(&mut frame.name).labelled_by(l.id);
                            ui.end_row();
                            let l = ui.label("Length");
                            ui.add(
                                egui::DragValue::new(&mut frame.duration_s)
                                    .clamp_existing_to_range(false)
                                    .speed(FRAME_S)
                                    .range(FRAME_S..=crate::choreo::edit::MAX_DURATION_S)
                                    .max_decimals(2)
                                    .suffix(" s"),
                            )
                            .labelled_by(l.id);
                            ui.end_row();
                            let l = ui.label("Cycles");
                            ui.horizontal(|ui| {
                                ui.add(
                                    egui::DragValue::new(&mut frame.cycles)
                                        .clamp_existing_to_range(false)
                                        .range(1..=100_000),
                                )
                                .labelled_by(l.id);
                                ui.weak(format!(
                                    "a cycle of {:.3} s",
                                    frame.duration_s / f64::from(frame.cycles.max(1))
                                ));
                            });
                            ui.end_row();
                            let l = ui.label("Tempo");
                            ui.horizontal(|ui| {
                                let mut own = frame.bpm.is_some();
                                ui.checkbox(&mut own, "the dance's own")
                                    .on_hover_text("Off: the beat map found in the music (or corrected by hand)");
                                if own {
                                    let mut bpm = frame.bpm.unwrap_or(120.0);
                                    ui.add(
                                        egui::DragValue::new(&mut bpm)
                                            .clamp_existing_to_range(false)
                                            .range(20.0..=400.0)
                                            .max_decimals(2)
                                            .suffix(" BPM"),
                                    )
                                    .labelled_by(l.id);
                                    frame.bpm = Some(bpm);
                                } else {
                                    frame.bpm = None;
                                    ui.weak("from the music's beat map");
                                }
                            });
                            ui.end_row();
                            let l = ui.label("Music file");
                            ui.text_edit_singleline(&mut frame.music_file)
                                .labelled_by(l.id)
                                .on_hover_text("WAV, OGG, MP3 or FLAC, relative to the dance's file (empty: none)");
                            ui.end_row();
                            let l = ui.label("Music offset");
                            ui.add(
                                egui::DragValue::new(&mut frame.offset_s)
                                    .speed(0.01)
                                    .max_decimals(3)
                                    .suffix(" s"),
                            )
                            .labelled_by(l.id)
                            .on_hover_text("Where the dance's time 0 is in the music");
                            ui.end_row();
                        });
                        let problems = frame.problems();
                        for p in &problems {
                            ui.colored_label(egui::Color32::from_rgb(230, 80, 70), p);
                        }
                        if !new {
                            let past: usize = self
                                .doc
                                .dance()
                                .tracks
                                .iter()
                                .map(|t| t.keys.iter().filter(|k| k.t > frame.duration_s + 1e-9).count())
                                .sum();
                            if past > 0 {
                                ui.colored_label(
                                    egui::Color32::from_rgb(235, 170, 40),
                                    if past == 1 {
                                        "1 key lies past the new end: it goes (undo brings it back)".to_string()
                                    } else {
                                        format!("{past} keys lie past the new end: they go (undo brings them back)")
                                    },
                                );
                            }
                        }
                        ui.horizontal(|ui| {
                            if ui.add_enabled(problems.is_empty(), egui::Button::new("OK")).clicked() {
                                accept = true;
                            }
                            if ui.button("Cancel").clicked() {
                                close = true;
                            }
                        });
                    });
                if accept {
                    // A music file typed for an untitled dance: by its whole
                    // path, since the dance has no folder yet (one it
                    // already had stays as it was).
                    let current = Frame::of(self.doc.dance()).music_file;
                    if self.doc.path().is_none() && frame.music_file.trim() != current.trim() {
                        let f = std::path::PathBuf::from(frame.music_file.trim());
                        if !frame.music_file.trim().is_empty() && f.is_relative() {
                            frame.music_file = std::path::absolute(&f).unwrap_or(f).display().to_string();
                        }
                    }
                    status = if new {
                        self.guarded(Pending::New(frame.clone()))
                    } else {
                        Some(self.doc.set_frame(&frame))
                    };
                    close = true;
                }
                keep = Dialog::Dance { new, frame };
            }
            Dialog::Overwrite { to } => {
                egui::Window::new("Write over the file?")
                    .collapsible(false)
                    .show(ctx, |ui| {
                        ui.label(format!(
                            "{} exists. Its dance is lost if it is written over.",
                            to.display()
                        ));
                        ui.horizontal(|ui| {
                            if ui.button("Write over it").clicked() {
                                status = Some(self.save_checked(Some(to.clone())));
                                close = true;
                            }
                            if ui.button("Cancel").clicked() {
                                status = Some("not saved".into());
                                self.after_save = None;
                                close = true;
                            }
                        });
                    });
            }
            Dialog::Unsaved { then } => {
                egui::Window::new("Unsaved changes").collapsible(false).show(ctx, |ui| {
                    ui.label("The dance has changes that are not saved.");
                    ui.horizontal(|ui| {
                        if ui.button("Save").clicked() {
                            let s = self.save();
                            if !self.doc.is_dirty() {
                                status = Some(self.run(then.clone()));
                            } else {
                                // Save asked for a path (or about errors):
                                // what waited goes on once it is saved.
                                self.after_save = Some(then.clone());
                                status = Some(s);
                            }
                            close = true;
                        }
                        if ui.button("Discard").clicked() {
                            status = Some(self.run(then.clone()));
                            close = true;
                        }
                        if ui.button("Cancel").clicked() {
                            close = true;
                        }
                    });
                });
            }
            Dialog::Broken { errors, to } => {
                egui::Window::new("The dance has errors")
                    .collapsible(false)
                    .show(ctx, |ui| {
                        ui.label(format!(
                        "{errors} errors (see Validation): the robot agent refuses this dance until they are fixed."
                    ));
                        ui.horizontal(|ui| {
                            if ui.button("Save anyway").clicked() {
                                status = Some(self.write(to.clone()));
                                close = true;
                            }
                            if ui.button("Cancel").clicked() {
                                status = Some("not saved".into());
                                self.after_save = None;
                                close = true;
                            }
                        });
                    });
            }
            Dialog::Recover { recovery } => {
                egui::Window::new("Recover unsaved work?")
                    .collapsible(false)
                    .show(ctx, |ui| {
                        let untitled = self.doc.path().is_none();
                        ui.label(if untitled {
                            format!(
                                "Unsaved untitled work from a studio that closed: {}",
                                recovery.display()
                            )
                        } else {
                            format!("{} is newer than the dance.", recovery.display())
                        });
                        ui.horizontal(|ui| {
                            if ui.button("Recover").clicked() {
                                let path = self.doc.path().map(Path::to_path_buf);
                                match Document::open(&recovery) {
                                    Ok(rec) => {
                                        // The recovered dance, as unsaved changes to the original file.
                                        let mut doc = Document::new(self.doc.dance().clone(), path);
                                        doc.replace_dance(rec.dance().clone());
                                        if untitled {
                                            // Its file carries on as this one's.
                                            doc.adopt_recovery(&recovery);
                                        }
                                        self.doc = doc;
                                        status = Some("recovered the unsaved work".into());
                                    }
                                    Err(e) => status = Some(format!("not recovered: {e}")),
                                }
                                close = true;
                            }
                            if ui.button("Ignore").clicked() {
                                close = true;
                            }
                            if ui.button("Discard").clicked() {
                                status = Some(match std::fs::remove_file(&recovery) {
                                    Ok(()) => format!("discarded {}", recovery.display()),
                                    Err(e) => format!("not discarded: {}: {e}", recovery.display()),
                                });
                                close = true;
                            }
                        });
                    });
            }
        }
        // Open until answered; an answer may open the next one (Save as).
        if !close && self.dialog.is_none() {
            self.dialog = Some(keep);
        }
        status
    }
}

/// A tangent's kind (a Bézier's handle forgotten), to compare modes.
fn kind(t: Tangent) -> Tangent {
    match t {
        Tangent::Bezier(..) => Tangent::Bezier(0.0, 0.0),
        other => other,
    }
}

fn tangent_name(t: Tangent) -> &'static str {
    match t {
        Tangent::Auto => "Auto",
        Tangent::Linear => "Linear",
        Tangent::Constant => "Constant",
        Tangent::Bezier(..) => "Bézier",
    }
}
