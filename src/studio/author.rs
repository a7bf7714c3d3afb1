//! The studio's authoring mode: the document, its files (new, open, save,
//! save as, import, autosave and recovery), the toolbar and shortcuts, the
//! joint sliders, the validation panel, and the preview by time or by phase.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::timeline::{self, TimelineState};
use crate::choreo::edit::{newer_recovery, orphaned_untitled_recoveries, untitled_recovery_dir, Clipboard, Document};
use crate::choreo::nao::{head_pitch_range, Joint, Part, Pose, ALL};
use crate::choreo::{Sampler, Severity, Tangent};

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

/// A question the user must answer.
#[derive(Debug, Clone, PartialEq)]
enum Dialog {
    /// A path to open, save as, or import.
    Path { purpose: PathPurpose, text: String },
    /// Unsaved changes would be lost by `then`.
    Unsaved { then: Pending },
    /// A recovery file newer than the document.
    Recover { recovery: PathBuf },
    /// The dance has errors: save it all the same (to `to`, or its own
    /// file)? The robot agent refuses such a dance.
    Broken { errors: usize, to: Option<PathBuf> },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PathPurpose {
    Open,
    SaveAs,
    Import,
}

/// What waits on the unsaved-changes question.
#[derive(Debug, Clone, PartialEq)]
enum Pending {
    New,
    Open(PathBuf),
    Import(PathBuf),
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

    /// Whether the window may close now; asks first when there are unsaved changes.
    pub fn may_close(&mut self) -> bool {
        if self.close_confirmed || !self.doc.is_dirty() {
            return true;
        }
        self.dialog = Some(Dialog::Unsaved { then: Pending::Close });
        false
    }

    /// Moves the playhead by the preview, once a frame; `music` is the
    /// music's (position, playing) for the phase preview.
    pub fn advance(&mut self, dt: f64, music: Option<(f64, bool)>) {
        let d = self.doc.dance();
        let (duration, period, cycles) = (d.duration_s, d.period_s(), d.cycles.max(1));
        match self.preview {
            Preview::Time if self.playing && duration > 0.0 => {
                self.playhead = (self.playhead + dt).rem_euclid(duration);
            }
            Preview::Phase => {
                if let Some((pos, _)) = music {
                    let turns = pos / period;
                    let k = turns.floor().rem_euclid(f64::from(cycles));
                    self.playhead = (k + turns.fract()) * period;
                }
            }
            Preview::Time => {}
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
            self.dialog = Some(Dialog::Path {
                purpose: PathPurpose::SaveAs,
                text: "dance.ron".into(),
            });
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
            Ok(s) => s,
            Err(e) => format!("not saved: {e}"),
        }
    }

    fn run(&mut self, p: Pending) -> String {
        match p {
            Pending::New => {
                let d = self.doc.dance();
                self.doc = Document::empty("untitled", d.duration_s, d.cycles);
                self.playhead = 0.0;
                "new dance".into()
            }
            Pending::Open(path) => self.open(&path),
            Pending::Import(path) => match crate::choreo::choregraphe::import_file(&path, None) {
                Ok(imp) => {
                    let keys: usize = imp.choreography.tracks.iter().map(|t| t.keys.len()).sum();
                    self.doc = Document::new(imp.choreography, None);
                    format!("imported {} ({keys} keys)", path.display())
                }
                Err(e) => format!("not imported: {e}"),
            },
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
                *self = Self::new(doc);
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
            let title = match self.doc.path() {
                Some(p) => p.file_name().map_or("?".into(), |n| n.to_string_lossy().into_owned()),
                None => "untitled".into(),
            };
            ui.strong(if self.doc.is_dirty() {
                format!("{title} •")
            } else {
                title
            })
            .on_hover_text("• : unsaved changes");
            ui.separator();
            if ui.button("New").on_hover_text("A new, empty dance").clicked() {
                status = self.guarded(Pending::New);
            }
            if ui.button("Open…").clicked() {
                self.dialog = Some(Dialog::Path {
                    purpose: PathPurpose::Open,
                    text: String::new(),
                });
            }
            if ui.button("Save").on_hover_text("Ctrl+S").clicked() {
                status = Some(self.save());
            }
            if ui.button("Save as…").clicked() {
                self.dialog = Some(Dialog::Path {
                    purpose: PathPurpose::SaveAs,
                    text: self.doc.path().map(|p| p.display().to_string()).unwrap_or_default(),
                });
            }
            if ui
                .button("Import…")
                .on_hover_text("A Choregraphe file: behavior.xar, .crg or a Python export")
                .clicked()
            {
                self.dialog = Some(Dialog::Path {
                    purpose: PathPurpose::Import,
                    text: String::new(),
                });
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
            for (label, tangent) in [
                ("Auto", Tangent::Auto),
                ("Linear", Tangent::Linear),
                ("Constant", Tangent::Constant),
            ] {
                if ui
                    .add_enabled(any, egui::Button::new(label))
                    .on_hover_text("Interpolation of the selected keys")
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

    /// The sliders: one per joint within its limits (HeadPitch within the
    /// range at the current HeadYaw); moving one poses the robot by hand.
    pub fn sliders(&mut self, ui: &mut egui::Ui) {
        let mut pose = self.pose();
        let mut changed = false;
        egui::ScrollArea::vertical()
            .id_salt("joint-sliders")
            .max_height(ui.available_height() * 0.6)
            .show(ui, |ui| {
                for j in ALL {
                    let (mut lo, mut hi) = (j.spec().min, j.spec().max);
                    if j == Joint::HeadPitch {
                        (lo, hi) = head_pitch_range(pose[Joint::HeadYaw.index()]);
                    }
                    let v = &mut pose[j.index()];
                    *v = v.clamp(lo, hi);
                    if ui
                        .add(egui::Slider::new(v, lo..=hi).text(j.name()).fixed_decimals(3))
                        .changed()
                    {
                        changed = true;
                    }
                    // The slider's rounding never crosses a limit.
                    *v = v.clamp(lo, hi);
                }
            });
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

    /// The timeline and curve view, with the beats in dance time.
    pub fn timelines(&mut self, ui: &mut egui::Ui, beats: &[f64]) -> Option<String> {
        let period = self.doc.dance().period_s();
        let mut status = None;
        egui::ScrollArea::vertical()
            .id_salt("dope-sheet")
            .scroll_source(egui::scroll_area::ScrollSource::SCROLL_BAR)
            .max_height(ui.available_height() * 0.62)
            .show(ui, |ui| {
                let before = self.playhead;
                status = timeline::dope_sheet(ui, &mut self.doc, &mut self.timeline, &mut self.playhead, beats, period);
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
                egui::Window::new(title).collapsible(false).show(ctx, |ui| {
                    ui.label("Path:");
                    let edit = ui.text_edit_singleline(&mut text);
                    let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
                    ui.horizontal(|ui| {
                        if ui.button("OK").clicked() || enter {
                            let path = PathBuf::from(text.trim());
                            status = match purpose {
                                PathPurpose::Open => self.guarded(Pending::Open(path)),
                                PathPurpose::Import => self.guarded(Pending::Import(path)),
                                PathPurpose::SaveAs => Some(self.save_checked(Some(path))),
                            };
                            close = true;
                        }
                        if ui.button("Cancel").clicked() {
                            close = true;
                        }
                    });
                });
                keep = Dialog::Path { purpose, text };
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
