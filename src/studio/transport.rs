//! The music transport: playback, its clock, the beat grid and the panel
//! that drives them (play, pause, seek, loop, output latency).

use std::sync::{mpsc, Arc};

use crate::choreo;
use crate::music::playback::{MusicClock as _, Pcm, Playback, PlaybackOptions, Transport};
use crate::music::tempo::{self, Analysis};

/// Where the beat grid comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Beats {
    /// The dance gives the tempo: beats from its offset at 60/BPM.
    Dance {
        /// Beats per minute.
        bpm: f64,
        /// The music time of the dance's time 0, s.
        offset_s: f64,
    },
    /// Found in the music by [`tempo::analyze`].
    Detected(Analysis),
    /// The analysis runs.
    Finding,
    /// No tempo: the dance has none and the music has no beat to find.
    Unknown,
}

impl Beats {
    /// The grid up to `duration_s`: each beat with its bar and count of
    /// eight. A dance's tempo has no bars of its own: every fourth beat
    /// from its offset starts one.
    pub fn marks(&self, duration_s: f64) -> Vec<tempo::Mark> {
        match self {
            Self::Detected(a) => tempo::marks(&a.beats, &a.downbeats),
            _ => {
                let beats = self.times(duration_s);
                let downbeats: Vec<f64> = match self {
                    Self::Dance { bpm, offset_s } if *bpm > 0.0 => {
                        let bar = 4.0 * 60.0 / bpm;
                        beats
                            .iter()
                            .copied()
                            .filter(|t| (((t - offset_s) / bar).round() * bar - (t - offset_s)).abs() < 1e-6)
                            .collect()
                    }
                    _ => Vec::new(),
                };
                tempo::marks(&beats, &downbeats)
            }
        }
    }

    /// Beat times in the music, s, up to `duration_s`.
    pub fn times(&self, duration_s: f64) -> Vec<f64> {
        match self {
            Self::Dance { bpm, offset_s } if *bpm > 0.0 => {
                let step = 60.0 / bpm;
                let first = offset_s - (offset_s / step).floor() * step;
                let n = ((duration_s - first) / step).floor().max(-1.0) as i64 + 1;
                (0..n.clamp(0, 100_000)).map(|k| first + k as f64 * step).collect()
            }
            Self::Detected(a) => a.beats.clone(),
            _ => Vec::new(),
        }
    }

    /// Words for the panel.
    pub fn describe(&self) -> String {
        match self {
            Self::Dance { bpm, .. } => format!("beats: {bpm:.1} BPM from the dance"),
            Self::Detected(a) => {
                let (lo, hi) = a.tempo.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p.bpm), hi.max(p.bpm))
                });
                if hi - lo > 0.04 * a.bpm {
                    format!(
                        "beats: {:.1} BPM ({lo:.0}–{hi:.0}) in {}/4, found in the music",
                        a.bpm, a.meter
                    )
                } else {
                    format!("beats: {:.1} BPM in {}/4, found in the music", a.bpm, a.meter)
                }
            }
            Self::Finding => "beats: finding the tempo…".into(),
            Self::Unknown => "beats: no tempo".into(),
        }
    }
}

/// The music of the studio.
pub struct Music {
    playback: Playback,
    /// What is playing, for the panel.
    pub label: String,
    beats: Beats,
    finding: Option<mpsc::Receiver<Option<Analysis>>>,
    /// The peak level of every [`WAVEFORM_STEP_S`] of the music.
    waveform: Vec<f32>,
}

/// The waveform's resolution, s.
const WAVEFORM_STEP_S: f64 = 0.01;

/// The peak of each [`WAVEFORM_STEP_S`] of `pcm`, all channels.
fn waveform(pcm: &Pcm) -> Vec<f32> {
    let frame = usize::from(pcm.channels()).max(1);
    let step = ((f64::from(pcm.rate()) * WAVEFORM_STEP_S) as usize).max(1) * frame;
    pcm.samples()
        .chunks(step)
        .map(|c| c.iter().fold(0.0f32, |m, v| m.max(v.abs())))
        .collect()
}

impl Music {
    /// Opens `pcm` for playback. The beat grid comes from the dance's tempo
    /// when it has one, else from the music (found on a thread of its own).
    pub fn open(pcm: Pcm, label: String, dance: Option<&choreo::Music>, options: &PlaybackOptions) -> Self {
        let (beats, finding) = match dance.and_then(|m| m.bpm.map(|bpm| (bpm, m.offset_s))) {
            Some((bpm, offset_s)) if bpm.is_finite() && bpm > 0.0 => (Beats::Dance { bpm, offset_s }, None),
            _ => {
                let (tx, rx) = mpsc::channel();
                let (mono, rate) = (pcm.to_mono(), pcm.rate());
                let spawned = std::thread::Builder::new().name("chorus-tempo".into()).spawn(move || {
                    let _ = tx.send(tempo::analyze(&mono, rate));
                });
                match spawned {
                    Ok(_) => (Beats::Finding, Some(rx)),
                    Err(e) => {
                        tracing::warn!("cannot start the tempo analysis: {e}");
                        (Beats::Unknown, None)
                    }
                }
            }
        };
        let waveform = waveform(&pcm);
        Self {
            playback: Playback::open(pcm, options),
            label,
            beats,
            finding,
            waveform,
        }
    }

    /// The transport.
    pub fn transport(&self) -> &Arc<Transport> {
        self.playback.transport()
    }

    /// The beat grid (after the analysis, when one ran).
    pub fn beats(&mut self) -> &Beats {
        if let Some(rx) = &self.finding {
            match rx.try_recv() {
                Ok(found) => {
                    self.beats = found.map_or(Beats::Unknown, Beats::Detected);
                    self.finding = None;
                }
                Err(mpsc::TryRecvError::Disconnected) => {
                    self.beats = Beats::Unknown;
                    self.finding = None;
                }
                Err(mpsc::TryRecvError::Empty) => {}
            }
        }
        &self.beats
    }

    /// The transport panel: returns a line for the status bar when the user
    /// did something.
    pub fn ui(&mut self, ui: &mut egui::Ui, period_s: f64) -> Option<String> {
        let transport = self.transport().clone();
        let reading = transport.reading();
        let duration = transport.duration_s();
        let mut status = None;
        ui.horizontal(|ui| {
            let play = if reading.playing { "Pause" } else { "Play" };
            if ui
                .button(play)
                .on_hover_text("Play or pause the music (the leader)")
                .clicked()
            {
                transport.toggle();
                status = Some(
                    if reading.playing {
                        "music paused"
                    } else {
                        "music playing"
                    }
                    .to_string(),
                );
            }
            let mut looping = transport.is_looping();
            if ui.checkbox(&mut looping, "Loop").changed() {
                transport.set_looping(looping);
            }
            ui.separator();
            let cycle = (reading.position_s / period_s).floor();
            let turn = reading.position_s / period_s - cycle;
            ui.monospace(format!(
                "{:6.2} / {duration:.2} s   cycle {cycle:.0}   φ {:.2} turn",
                reading.position_s, turn
            ));
            ui.separator();
            let mut latency_ms = transport.latency_s() * 1000.0;
            let drag = egui::DragValue::new(&mut latency_ms)
                .range(0.0..=500.0)
                .speed(1.0)
                .suffix(" ms");
            ui.label("output latency");
            if ui
                .add(drag)
                .on_hover_text("Time from a sample leaving the studio to the speaker")
                .changed()
            {
                transport.set_latency_s(latency_ms / 1000.0);
            }
            ui.separator();
            match self.playback.no_device_reason() {
                Some(why) => {
                    ui.colored_label(egui::Color32::from_rgb(230, 170, 60), "no audio device")
                        .on_hover_text(format!("{why}: the music keeps time on a silent clock"));
                }
                None => {
                    ui.label("sound device");
                }
            }
            ui.separator();
            ui.label(&self.label);
            ui.separator();
            let beats = self.beats().describe();
            ui.label(beats);
        });
        let marks = self.beats().marks(duration);
        if let Some(to) = strip(ui, &marks, &self.waveform, duration, period_s, reading.position_s) {
            transport.seek(to);
            status = Some(format!("seek to {to:.2} s"));
        }
        status
    }
}

/// The track as a strip over its waveform: beats, downbeats with their bar
/// numbers, counts of eight where there is room, cycle boundaries and the
/// playhead; a click or a drag seeks. Returns where to seek.
fn strip(
    ui: &mut egui::Ui,
    marks: &[tempo::Mark],
    waveform: &[f32],
    duration: f64,
    period_s: f64,
    position: f64,
) -> Option<f64> {
    let size = egui::vec2(ui.available_width().max(100.0), 46.0);
    let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, egui::Color32::from_gray(28));
    if !(duration > 0.0) {
        return None;
    }
    let x = |t: f64| rect.left() + (t / duration).clamp(0.0, 1.0) as f32 * rect.width();
    // The waveform: the peak of each pixel column, mirrored about the middle.
    if !waveform.is_empty() {
        let mid = rect.center().y;
        let columns = rect.width().max(1.0) as usize;
        for c in 0..columns {
            let (t0, t1) = (
                c as f64 / columns as f64 * duration,
                (c + 1) as f64 / columns as f64 * duration,
            );
            let (a, b) = (
                ((t0 / WAVEFORM_STEP_S) as usize).min(waveform.len() - 1),
                ((t1 / WAVEFORM_STEP_S) as usize).clamp(0, waveform.len()),
            );
            let peak = waveform[a..b.max(a + 1)].iter().fold(0.0f32, |m, v| m.max(*v)).min(1.0);
            let h = peak * (rect.height() * 0.45);
            let xx = rect.left() + c as f32 + 0.5;
            painter.line_segment(
                [egui::pos2(xx, mid - h), egui::pos2(xx, mid + h)],
                egui::Stroke::new(1.0, egui::Color32::from_rgb(52, 64, 58)),
            );
        }
    }
    let cycles = (duration / period_s).floor() as i64;
    if period_s > 0.0 && cycles < 2_000 {
        for k in 0..=cycles {
            let xx = x(k as f64 * period_s);
            painter.line_segment(
                [egui::pos2(xx, rect.top()), egui::pos2(xx, rect.bottom())],
                egui::Stroke::new(1.0, egui::Color32::from_rgb(70, 110, 150)),
            );
        }
    }
    if marks.len() < 20_000 {
        let spacing = if marks.len() > 1 {
            rect.width() / marks.len() as f32
        } else {
            rect.width()
        };
        // Labels where they fit: every bar's number, or every fourth, …
        let bar_every = (28.0 / (spacing * 4.0)).ceil().max(1.0) as u32;
        let font = egui::FontId::monospace(9.0);
        for m in marks {
            let xx = x(m.t);
            let top = if m.downbeat {
                rect.top() + 12.0
            } else {
                rect.top() + 26.0
            };
            painter.line_segment(
                [egui::pos2(xx, top), egui::pos2(xx, rect.bottom())],
                egui::Stroke::new(1.0, egui::Color32::from_gray(if m.downbeat { 190 } else { 100 })),
            );
            if m.downbeat && m.bar % bar_every == 1 % bar_every {
                painter.text(
                    egui::pos2(xx + 2.0, rect.top() + 1.0),
                    egui::Align2::LEFT_TOP,
                    m.bar.to_string(),
                    font.clone(),
                    egui::Color32::from_gray(200),
                );
            }
            if spacing >= 9.0 {
                painter.text(
                    egui::pos2(xx + 1.5, rect.bottom() - 1.0),
                    egui::Align2::LEFT_BOTTOM,
                    m.count.to_string(),
                    font.clone(),
                    egui::Color32::from_gray(if m.count == 1 { 220 } else { 130 }),
                );
            }
        }
    }
    let px = x(position);
    painter.line_segment(
        [egui::pos2(px, rect.top()), egui::pos2(px, rect.bottom())],
        egui::Stroke::new(2.0, egui::Color32::from_rgb(240, 80, 70)),
    );
    let response = response.on_hover_text(
        "Click or drag to seek; blue: oscillator cycles; grey: beats, bars numbered, counts of eight below",
    );
    if response.clicked() || response.dragged() {
        let p = response.interact_pointer_pos()?;
        return Some(((p.x - rect.left()) / rect.width()).clamp(0.0, 1.0) as f64 * duration);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dance_tempo_gives_beats_from_its_offset() {
        let b = Beats::Dance {
            bpm: 120.0,
            offset_s: 0.25,
        };
        let t = b.times(2.0);
        assert_eq!(t, vec![0.25, 0.75, 1.25, 1.75]);
        // An offset past the first beat still starts the grid at the track's start.
        let b = Beats::Dance {
            bpm: 60.0,
            offset_s: 2.5,
        };
        assert_eq!(b.times(3.0), vec![0.5, 1.5, 2.5]);
    }

    #[test]
    fn a_dance_tempo_starts_a_bar_every_fourth_beat_from_its_offset() {
        let b = Beats::Dance {
            bpm: 120.0,
            offset_s: 0.25,
        };
        let m = b.marks(4.0);
        let down: Vec<f64> = m.iter().filter(|m| m.downbeat).map(|m| m.t).collect();
        assert_eq!(down, vec![0.25, 2.25]);
        assert_eq!(m.last().map(|m| (m.bar, m.count)), Some((2, 8)));
    }
}
