//! Playback on a clock exact to the sample.
//!
//! The track is decoded once into memory ([`Pcm`]). A [`Transport`] holds
//! where playback is: the next frame the output will pull, whether it plays,
//! whether it loops. The output — rodio's mixer on a sound device, or a
//! [`silent`](Output::Silent) thread that pulls frames in real time where
//! there is none — pulls blocks of frames from it. Every frame pulled is
//! counted, so the position is exact to the sample at each pull; between
//! pulls a reading extrapolates by the time since the last one, and an
//! output-latency offset takes away the time a pulled sample waits in the
//! device before it is heard.
//!
//! Pause, seek and loop are the transport's, not rodio's `Player`'s: the
//! player applies its controls every few milliseconds of audio, and the
//! leader needs the frame where they took effect.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A reading is never extrapolated further than this past the last pull: an
/// output that stalls freezes the clock rather than letting it run on.
pub const MAX_EXTRAPOLATION_S: f64 = 0.25;

/// Frames a device output pulls per block from the transport.
#[cfg(feature = "audio")]
const DEVICE_BLOCK_FRAMES: usize = 64;

/// What can go wrong opening music.
#[derive(Debug, thiserror::Error)]
pub enum MusicError {
    /// The file cannot be read.
    #[error("{}: {source}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The decoder does not know the format, or the data is broken.
    #[error("{}: cannot decode it as WAV, OGG Vorbis, MP3 or FLAC ({reason})", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's words.
        reason: String,
    },
    /// It decodes to nothing.
    #[error("{}: the file holds no audio", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The format changes in the middle of the file.
    #[error("{}: the sample rate or channel count changes at {at_s:.3} s; convert the file to one format", path.display())]
    FormatChange {
        /// The file.
        path: PathBuf,
        /// Where, seconds.
        at_s: f64,
    },
}

/// Decoded audio: interleaved samples in [−1, 1].
#[derive(Debug, Clone)]
pub struct Pcm {
    rate: u32,
    channels: u16,
    samples: Arc<[f32]>,
}

impl Pcm {
    /// Audio from interleaved samples. `None` when the rate or the channel
    /// count is zero, or the samples are not whole frames.
    pub fn new(rate: u32, channels: u16, samples: Vec<f32>) -> Option<Self> {
        (rate > 0 && channels > 0 && samples.len() % usize::from(channels) == 0).then(|| Self {
            rate,
            channels,
            samples: samples.into(),
        })
    }

    /// Silence of `duration_s` (1 s to an hour), mono at 8 kHz: a clock
    /// for a dance without music.
    pub fn silence(duration_s: f64) -> Self {
        const RATE: u32 = 8_000;
        let frames = (duration_s.clamp(1.0, 3_600.0) * f64::from(RATE)) as usize;
        Self {
            rate: RATE,
            channels: 1,
            samples: vec![0.0; frames].into(),
        }
    }

    /// Mono audio.
    pub fn mono(rate: u32, samples: Vec<f32>) -> Option<Self> {
        Self::new(rate, 1, samples)
    }

    /// Frames per second.
    pub fn rate(&self) -> u32 {
        self.rate
    }

    /// Channels per frame.
    pub fn channels(&self) -> u16 {
        self.channels
    }

    /// Number of frames.
    pub fn frames(&self) -> u64 {
        (self.samples.len() / usize::from(self.channels)) as u64
    }

    /// Length, seconds.
    pub fn duration_s(&self) -> f64 {
        self.frames() as f64 / f64::from(self.rate)
    }

    /// The interleaved samples.
    pub fn samples(&self) -> &[f32] {
        &self.samples
    }

    /// The first channel.
    pub fn first_channel(&self) -> Vec<f32> {
        self.samples
            .iter()
            .step_by(usize::from(self.channels))
            .copied()
            .collect()
    }

    /// The channels mixed down to one, for analysis.
    pub fn to_mono(&self) -> Vec<f32> {
        let ch = usize::from(self.channels);
        self.samples
            .chunks_exact(ch)
            .map(|f| f.iter().sum::<f32>() / ch as f32)
            .collect()
    }
}

/// Decodes a whole music file (WAV, OGG Vorbis, MP3 or FLAC) into memory.
pub fn decode_file(path: &Path) -> Result<Pcm, MusicError> {
    use rodio::Source as _;
    let file = std::fs::File::open(path).map_err(|source| MusicError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let len = file.metadata().map(|m| m.len()).ok();
    let mut builder = rodio::Decoder::builder()
        .with_data(std::io::BufReader::new(file))
        .with_seekable(true);
    if let Some(len) = len {
        builder = builder.with_byte_len(len);
    }
    if let Some(ext) = path.extension().and_then(|e| e.to_str()) {
        builder = builder.with_hint(ext);
    }
    let mut decoder = builder.build().map_err(|e| MusicError::Decode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let rate = decoder.sample_rate().get();
    let channels = decoder.channels().get();
    let mut samples = Vec::new();
    while let Some(s) = decoder.next() {
        samples.push(s);
        if samples.len() % usize::from(channels) == 0
            && (decoder.sample_rate().get() != rate || decoder.channels().get() != channels)
        {
            return Err(MusicError::FormatChange {
                path: path.to_path_buf(),
                at_s: (samples.len() / usize::from(channels)) as f64 / f64::from(rate),
            });
        }
    }
    // A last partial frame (a truncated file) is dropped, not played askew.
    samples.truncate(samples.len() - samples.len() % usize::from(channels));
    if samples.is_empty() {
        return Err(MusicError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(Pcm {
        rate,
        channels,
        samples: samples.into(),
    })
}

/// Where the music is, as a clock reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockReading {
    /// The position being heard, seconds into the track (within the track
    /// when looping; it may be slightly negative at the very start, while
    /// the first samples are still on their way to the speaker).
    pub position_s: f64,
    /// Whether the music moves.
    pub playing: bool,
}

/// Anything that says where the music is: the leader follows it.
pub trait MusicClock: Send + Sync {
    /// Where the music is now.
    fn reading(&self) -> ClockReading;
}

#[derive(Debug, Clone, Copy)]
struct State {
    playing: bool,
    looping: bool,
    /// The next frame the output pulls, counted from the track's start
    /// without wrapping (a loop goes on counting).
    frame: u64,
    /// The frame the output had reached at `stamp`.
    stamp_frame: u64,
    /// When the output last pulled.
    stamp: Instant,
    /// The frame where this run of playback began (a play or a seek): the
    /// heard position does not go back before it.
    anchor: u64,
    /// When playback last paused.
    paused_at: Instant,
    /// Output latency, seconds.
    latency_s: f64,
    /// Frames pulled since the transport was made, silence included.
    pulled: u64,
}

/// The transport: where playback is, shared by the output (which pulls) and
/// the studio or the leader (which control and read). Every access is one
/// short lock; the output holds it while it copies one block.
#[derive(Debug)]
pub struct Transport {
    pcm: Pcm,
    state: Mutex<State>,
    closed: AtomicBool,
}

impl Transport {
    /// A stopped transport at the start of `pcm`.
    pub fn new(pcm: Pcm, looping: bool, latency_s: f64) -> Self {
        let now = Instant::now();
        Self {
            pcm,
            state: Mutex::new(State {
                playing: false,
                looping,
                frame: 0,
                stamp_frame: 0,
                stamp: now,
                anchor: 0,
                paused_at: now,
                latency_s: if latency_s.is_finite() { latency_s.max(0.0) } else { 0.0 },
                pulled: 0,
            }),
            closed: AtomicBool::new(false),
        }
    }

    fn state(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The music.
    pub fn pcm(&self) -> &Pcm {
        &self.pcm
    }

    /// Length of the track, seconds.
    pub fn duration_s(&self) -> f64 {
        self.pcm.duration_s()
    }

    /// Starts or resumes.
    pub fn play(&self) {
        let now = Instant::now();
        let mut s = self.state();
        if s.playing {
            return;
        }
        if !s.looping && s.frame >= self.pcm.frames() {
            s.frame = 0;
        }
        s.playing = true;
        s.anchor = s.frame;
        s.stamp_frame = s.frame;
        s.stamp = now;
    }

    /// Pauses where the output is.
    pub fn pause(&self) {
        let mut s = self.state();
        if s.playing {
            s.playing = false;
            s.paused_at = Instant::now();
        }
    }

    /// Plays when paused, pauses when playing.
    pub fn toggle(&self) {
        if self.is_playing() {
            self.pause();
        } else {
            self.play();
        }
    }

    /// Whether it plays.
    pub fn is_playing(&self) -> bool {
        self.state().playing
    }

    /// Whether it loops.
    pub fn is_looping(&self) -> bool {
        self.state().looping
    }

    /// Loops at the end of the track, or stops there.
    pub fn set_looping(&self, looping: bool) {
        self.state().looping = looping;
    }

    /// The output latency, seconds.
    pub fn latency_s(&self) -> f64 {
        self.state().latency_s
    }

    /// Sets the output latency (the time from a pull to the speaker), seconds.
    pub fn set_latency_s(&self, latency_s: f64) {
        if latency_s.is_finite() && latency_s >= 0.0 {
            self.state().latency_s = latency_s;
        }
    }

    /// Goes to `position_s` (clamped to the track) at once; playing or not
    /// stays as it was.
    pub fn seek(&self, position_s: f64) {
        let frames = self.pcm.frames();
        let target = if position_s.is_finite() {
            ((position_s * f64::from(self.pcm.rate)).round().max(0.0) as u64).min(frames.saturating_sub(1))
        } else {
            0
        };
        let now = Instant::now();
        let mut s = self.state();
        s.frame = target;
        s.stamp_frame = target;
        s.anchor = target;
        s.stamp = now;
        s.paused_at = now.checked_sub(Duration::from_secs_f64(s.latency_s)).unwrap_or(now);
    }

    /// Frames the output has pulled since the transport was made (silence
    /// included): the output's sample counter.
    pub fn frames_pulled(&self) -> u64 {
        self.state().pulled
    }

    /// The next frame of the track the output pulls (within the track).
    pub fn track_frame(&self) -> u64 {
        let s = self.state();
        self.wrap(s.frame, s.looping)
    }

    fn wrap(&self, frame: u64, looping: bool) -> u64 {
        let n = self.pcm.frames();
        if looping {
            frame % n
        } else {
            frame.min(n)
        }
    }

    /// Where the music is at `now`.
    pub fn reading_at(&self, now: Instant) -> ClockReading {
        let s = *self.state();
        let rate = f64::from(self.pcm.rate);
        let duration = self.pcm.duration_s();
        let anchor = s.anchor as f64 / rate;
        let position = if s.playing {
            let since = now
                .saturating_duration_since(s.stamp)
                .as_secs_f64()
                .min(MAX_EXTRAPOLATION_S);
            (s.stamp_frame as f64 / rate + since - s.latency_s).max(anchor)
        } else {
            // The last pulled samples are still being heard for the latency.
            let draining = (s.latency_s - now.saturating_duration_since(s.paused_at).as_secs_f64()).max(0.0);
            (s.frame as f64 / rate - draining).max(anchor.min(s.frame as f64 / rate))
        };
        let position_s = if s.looping {
            position.rem_euclid(duration)
        } else {
            position.min(duration)
        };
        ClockReading {
            position_s,
            playing: s.playing,
        }
    }

    /// The output's side: pulls `frames` frames of interleaved samples into
    /// `out` (replacing its content) at time `now`. Paused, or past the end
    /// of a track that does not loop, it gives silence and the position
    /// stands.
    pub fn pull(&self, out: &mut Vec<f32>, frames: usize, now: Instant) {
        let ch = usize::from(self.pcm.channels);
        let total = self.pcm.frames();
        out.clear();
        let mut s = self.state();
        s.stamp_frame = s.frame;
        s.stamp = now;
        s.pulled += frames as u64;
        let mut left = frames;
        while left > 0 && s.playing {
            let at = if s.looping { s.frame % total } else { s.frame };
            if at >= total {
                s.playing = false;
                s.paused_at = now;
                break;
            }
            let run = (left as u64).min(total - at) as usize;
            let start = at as usize * ch;
            out.extend_from_slice(&self.pcm.samples[start..start + run * ch]);
            s.frame += run as u64;
            left -= run;
        }
        drop(s);
        out.resize(frames * ch, 0.0);
    }

    /// Ends the output's source (rodio then drops it).
    fn close(&self) {
        self.closed.store(true, Ordering::Relaxed);
    }
}

impl MusicClock for Transport {
    fn reading(&self) -> ClockReading {
        self.reading_at(Instant::now())
    }
}

/// The alarm's sample rate.
pub const ALARM_RATE: u32 = 48_000;

/// The operator's alarm, mono at `rate`: 880 Hz then 660 Hz, 150 ms each
/// with 10 ms fades (no click), at a quarter of full scale.
pub fn alarm_tone(rate: u32) -> Vec<f32> {
    let tone = |freq: f64| {
        let n = (0.15 * f64::from(rate)) as usize;
        let fade = (0.01 * f64::from(rate)) as usize;
        (0..n).map(move |i| {
            let envelope = (i.min(n - 1 - i) as f64 / fade as f64).min(1.0);
            (0.25 * envelope * (std::f64::consts::TAU * freq * i as f64 / f64::from(rate)).sin()) as f32
        })
    };
    tone(880.0).chain(tone(660.0)).collect()
}

/// The transport as a rodio source: the mixer of a sound device pulls it.
#[cfg(feature = "audio")]
struct TransportSource {
    transport: Arc<Transport>,
    block: Vec<f32>,
    at: usize,
}

#[cfg(feature = "audio")]
impl Iterator for TransportSource {
    type Item = f32;

    fn next(&mut self) -> Option<f32> {
        if self.at >= self.block.len() {
            if self.transport.closed.load(Ordering::Relaxed) {
                return None;
            }
            self.transport
                .pull(&mut self.block, DEVICE_BLOCK_FRAMES, Instant::now());
            self.at = 0;
        }
        let v = self.block.get(self.at).copied();
        self.at += 1;
        v
    }
}

#[cfg(feature = "audio")]
impl rodio::Source for TransportSource {
    fn current_span_len(&self) -> Option<usize> {
        None
    }

    fn channels(&self) -> rodio::ChannelCount {
        std::num::NonZero::new(self.transport.pcm.channels).unwrap_or(std::num::NonZero::<u16>::MIN)
    }

    fn sample_rate(&self) -> rodio::SampleRate {
        std::num::NonZero::new(self.transport.pcm.rate).unwrap_or(std::num::NonZero::<u32>::MIN)
    }

    fn total_duration(&self) -> Option<Duration> {
        None
    }
}

/// Where the sound goes.
pub enum Output {
    /// A sound device, through rodio's mixer.
    #[cfg(feature = "audio")]
    Device(rodio::MixerDeviceSink),
    /// No device: a thread pulls the frames in real time and drops them, so
    /// the clock and the leader keep exact time.
    Silent {
        /// Why there is no device.
        reason: String,
        /// Tells the thread to stop.
        stop: Arc<AtomicBool>,
        /// The thread.
        thread: Option<JoinHandle<()>>,
    },
}

/// How to open playback.
#[derive(Debug, Clone)]
pub struct PlaybackOptions {
    /// Output latency to take away from the position, seconds.
    pub latency_s: f64,
    /// Loop at the end.
    pub looping: bool,
    /// Never open a sound device (also with `CHORUS_AUDIO=silent`).
    pub silent: bool,
}

impl Default for PlaybackOptions {
    fn default() -> Self {
        Self {
            latency_s: 0.0,
            looping: true,
            silent: false,
        }
    }
}

/// Music playing somewhere: the transport and its output. Dropping it stops
/// the sound and the silent thread.
pub struct Playback {
    transport: Arc<Transport>,
    output: Output,
}

impl Playback {
    /// Opens the default sound device, or a silent output when there is
    /// none (or `options.silent`). Stopped at the start; call
    /// [`Transport::play`].
    pub fn open(pcm: Pcm, options: &PlaybackOptions) -> Self {
        let transport = Arc::new(Transport::new(pcm, options.looping, options.latency_s));
        let forced = options.silent || std::env::var("CHORUS_AUDIO").is_ok_and(|v| v == "silent");
        let output = if forced {
            silent_output(&transport, "silent output asked for".into())
        } else {
            device_output(&transport)
        };
        let playback = Self { transport, output };
        if let Some(reason) = playback.no_device_reason() {
            tracing::info!("no audio device ({reason}): the music plays on a silent clock");
        }
        playback
    }

    /// The transport: play, pause, seek, loop, read the clock.
    pub fn transport(&self) -> &Arc<Transport> {
        &self.transport
    }

    /// Sounds the operator's alarm over the music (two short tones, at a
    /// level under the music's): true where there is a sound device, false
    /// on a silent output (nothing to hear).
    pub fn chime(&self) -> bool {
        match &self.output {
            #[cfg(feature = "audio")]
            Output::Device(sink) => {
                let rate = ALARM_RATE;
                let tone = alarm_tone(rate);
                let (one, r) = (std::num::NonZero::<u16>::MIN, std::num::NonZero::new(rate));
                if let Some(r) = r {
                    sink.mixer().add(rodio::buffer::SamplesBuffer::new(one, r, tone));
                }
                true
            }
            Output::Silent { .. } => false,
        }
    }

    /// `None` with a sound device; else why there is none.
    pub fn no_device_reason(&self) -> Option<&str> {
        match &self.output {
            #[cfg(feature = "audio")]
            Output::Device(_) => None,
            Output::Silent { reason, .. } => Some(reason),
        }
    }
}

impl Drop for Playback {
    fn drop(&mut self) {
        self.transport.close();
        match &mut self.output {
            #[cfg(feature = "audio")]
            Output::Device(_) => {}
            Output::Silent { stop, thread, .. } => {
                stop.store(true, Ordering::Relaxed);
                if let Some(t) = thread.take() {
                    let _ = t.join();
                }
            }
        }
    }
}

#[cfg(feature = "audio")]
fn device_output(transport: &Arc<Transport>) -> Output {
    if let Some(reason) = no_sound_card() {
        return silent_output(transport, reason);
    }
    match rodio::DeviceSinkBuilder::open_default_sink() {
        Ok(mut sink) => {
            sink.log_on_drop(false);
            sink.mixer().add(TransportSource {
                transport: transport.clone(),
                block: Vec::new(),
                at: 0,
            });
            Output::Device(sink)
        }
        Err(e) => silent_output(transport, e.to_string()),
    }
}

/// Why there is certainly no sound device, where that can be known without
/// opening one: Linux lists no sound card, and no ALSA configuration could
/// route the default device elsewhere (a sound server's plugin). Opening
/// ALSA's default device then fails anyway, after libasound has printed a
/// page of errors to stderr that no one can act on.
#[cfg(feature = "audio")]
fn no_sound_card() -> Option<String> {
    if !cfg!(target_os = "linux") {
        return None;
    }
    let reason = match std::fs::read_to_string("/proc/asound/cards") {
        Err(_) => "the kernel has no sound driver (no /proc/asound)",
        Ok(cards) if cards.contains("no soundcards") => "/proc/asound/cards lists no sound card",
        Ok(_) => return None,
    };
    let home_config = std::env::var_os("HOME").map(|h| Path::new(&h).join(".asoundrc"));
    let configured = Path::new("/etc/asound.conf").exists() || home_config.is_some_and(|p| p.exists());
    (!configured).then(|| reason.to_string())
}

#[cfg(not(feature = "audio"))]
fn device_output(transport: &Arc<Transport>) -> Output {
    silent_output(transport, "built without the audio feature".into())
}

/// A thread that pulls one millisecond of frames at a time, in step with the
/// monotonic clock, so the count of frames is the elapsed time to the sample.
fn silent_output(transport: &Arc<Transport>, reason: String) -> Output {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let t = transport.clone();
    let thread = std::thread::Builder::new()
        .name("chorus-silent-audio".into())
        .spawn(move || {
            let start = Instant::now();
            let mut pulled: u64 = 0;
            let mut block = Vec::new();
            while !flag.load(Ordering::Relaxed) {
                pulled = pull_due(&t, &mut block, start, pulled, Instant::now());
                std::thread::sleep(Duration::from_millis(1));
            }
        });
    match thread {
        Ok(thread) => Output::Silent {
            reason,
            stop,
            thread: Some(thread),
        },
        Err(e) => {
            tracing::error!("cannot start the silent audio thread: {e}; the music clock stands still");
            Output::Silent {
                reason: format!("{reason}; no silent clock either: {e}"),
                stop,
                thread: None,
            }
        }
    }
}

/// The silent output's step at `now`: pulls from `t` every frame due
/// since `start` at the track's rate that is not pulled yet (`pulled` so
/// far) and gives the new count. The frames consumed follow the wall time
/// however late the thread wakes: a late step pulls all it missed.
fn pull_due(t: &Transport, block: &mut Vec<f32>, start: Instant, pulled: u64, now: Instant) -> u64 {
    let due = (now.saturating_duration_since(start).as_secs_f64() * f64::from(t.pcm.rate)) as u64;
    if due > pulled {
        t.pull(block, (due - pulled) as usize, now);
        due
    } else {
        pulled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_alarm_is_two_short_tones_under_full_scale_and_silent_without_a_device() {
        let t = alarm_tone(48_000);
        assert_eq!(t.len(), 2 * 7_200, "300 ms");
        let peak = t.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!((0.2..=0.25).contains(&peak), "peak {peak}");
        // Faded in and out: no click at the ends or between the tones.
        assert!(t[0].abs() < 1e-6 && t[t.len() - 1].abs() < 0.01 && t[7_199].abs() < 0.01);
        // The first tone crosses zero about 2 × 880 times a second.
        let crossings = t[..7_200].windows(2).filter(|w| w[0] <= 0.0 && w[1] > 0.0).count();
        assert!(
            (130..=134).contains(&crossings),
            "{crossings} rising crossings in 150 ms"
        );
        let silent = Playback::open(
            Pcm::silence(1.0),
            &PlaybackOptions {
                silent: true,
                ..PlaybackOptions::default()
            },
        );
        assert!(!silent.chime(), "a silent output has nothing to sound");
    }

    fn ramp(frames: usize, rate: u32) -> Pcm {
        // Stereo: the left channel is the frame index, the right its negative.
        let mut s = Vec::with_capacity(frames * 2);
        for i in 0..frames {
            s.push(i as f32);
            s.push(-(i as f32));
        }
        Pcm::new(rate, 2, s).expect("whole frames")
    }

    #[test]
    fn the_output_gets_the_frames_in_order_and_the_clock_counts_them() {
        let t = Transport::new(ramp(1000, 1000), false, 0.0);
        let t0 = Instant::now();
        let mut out = Vec::new();
        t.pull(&mut out, 10, t0);
        assert!(out.iter().all(|&v| v == 0.0), "stopped: silence");
        t.play();
        t.pull(&mut out, 300, t0);
        assert_eq!(out.len(), 600);
        assert_eq!((out[0], out[1], out[598], out[599]), (0.0, -0.0, 299.0, -299.0));
        t.pull(&mut out, 200, t0 + Duration::from_millis(300));
        assert_eq!(out[0], 300.0);
        assert_eq!(t.track_frame(), 500);
        // At the pull that began at frame 300, 0.3 s; 50 ms later, 0.35 s.
        let r = t.reading_at(t0 + Duration::from_millis(350));
        assert!((r.position_s - 0.35).abs() < 1e-9, "{r:?}");
        assert!(r.playing);
        assert_eq!(t.frames_pulled(), 510);
    }

    #[test]
    fn pause_holds_the_position_and_gives_silence_seek_jumps_loop_wraps() {
        let t = Transport::new(ramp(1000, 1000), true, 0.0);
        let t0 = Instant::now();
        let mut out = Vec::new();
        t.play();
        t.pull(&mut out, 400, t0);
        t.pause();
        t.pull(&mut out, 100, t0 + Duration::from_millis(400));
        assert!(out.iter().all(|&v| v == 0.0));
        let r = t.reading_at(t0 + Duration::from_secs(5));
        assert!((r.position_s - 0.4).abs() < 1e-9 && !r.playing, "{r:?}");

        t.seek(0.9);
        t.play();
        t.pull(&mut out, 200, Instant::now());
        // 100 frames to the end, then the start again.
        assert_eq!((out[0], out[198], out[200], out[398]), (900.0, 999.0, 0.0, 99.0));
        assert_eq!(t.track_frame(), 100);
    }

    #[test]
    fn a_track_that_does_not_loop_stops_at_its_end() {
        let t = Transport::new(ramp(100, 1000), false, 0.0);
        let t0 = Instant::now();
        let mut out = Vec::new();
        t.play();
        t.pull(&mut out, 150, t0);
        assert_eq!(out[198], 99.0);
        assert!(out[200..].iter().all(|&v| v == 0.0));
        assert!(!t.is_playing());
        let r = t.reading_at(t0 + Duration::from_secs(1));
        assert!((r.position_s - 0.1).abs() < 1e-9, "{r:?}");
        // Play again from the start.
        t.play();
        assert_eq!(t.track_frame(), 0);
    }

    #[test]
    fn the_latency_offset_delays_what_is_heard() {
        let t = Transport::new(ramp(10_000, 1000), false, 0.05);
        let t0 = Instant::now();
        let mut out = Vec::new();
        t.play();
        t.pull(&mut out, 100, t0);
        // Pulled from frame 0 at t0: 0.1 s later, 0.1 s is pulled, 0.05 s heard.
        let r = t.reading_at(t0 + Duration::from_millis(100));
        assert!((r.position_s - 0.05).abs() < 1e-9, "{r:?}");
        // Before the latency has passed, nothing is heard yet: the start.
        let r = t.reading_at(t0 + Duration::from_millis(20));
        assert!(r.position_s.abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_reading_does_not_run_on_when_the_output_stalls() {
        let t = Transport::new(ramp(100_000, 1000), false, 0.0);
        let t0 = Instant::now();
        let mut out = Vec::new();
        t.play();
        t.pull(&mut out, 10, t0);
        let r = t.reading_at(t0 + Duration::from_secs(10));
        assert!((r.position_s - MAX_EXTRAPOLATION_S).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn the_silent_output_pulls_what_the_wall_time_is_due_however_late_it_wakes() {
        let t = Transport::new(ramp(48_000 * 4, 48_000), false, 0.0);
        let start = Instant::now();
        let at = |s: f64| start + Duration::from_secs_f64(s);
        let mut block = Vec::new();
        t.play();
        let mut pulled = pull_due(&t, &mut block, start, 0, at(0.1));
        assert_eq!(pulled, 4_800);
        // Woken 250 ms late, the step pulls the whole 250 ms at once...
        pulled = pull_due(&t, &mut block, start, pulled, at(0.35));
        assert_eq!((pulled, block.len()), (16_800, 12_000 * 2));
        // ... a step with nothing due pulls nothing ...
        assert_eq!(pull_due(&t, &mut block, start, pulled, at(0.35)), pulled);
        // ... and one millisecond on, the clock reads the wall time less
        // that millisecond's pull (a block is heard from when it is pulled).
        pulled = pull_due(&t, &mut block, start, pulled, at(0.351));
        assert_eq!(pulled, 16_848);
        let r = t.reading_at(at(0.351));
        assert!((r.position_s - 0.35).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn the_silent_output_runs_on_its_own_thread_and_never_ahead_of_the_wall_time() {
        // Before the output opens: its thread, and so its clock, start after.
        let opened = Instant::now();
        let p = Playback::open(
            ramp(48_000 * 4, 48_000),
            &PlaybackOptions {
                silent: true,
                ..PlaybackOptions::default()
            },
        );
        assert!(p.no_device_reason().is_some());
        let t = p.transport().clone();
        t.play();
        // Bounded: the thread advances the clock by itself. How closely it
        // follows the wall time is the step's (above): here the scheduler
        // decides when it runs, and only what that cannot change is checked.
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let r = t.reading();
            let wall = opened.elapsed().as_secs_f64();
            assert!(r.playing);
            assert!(r.position_s <= wall + 1e-6, "{} s played after {wall} s", r.position_s);
            if r.position_s >= 0.2 {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "the silent clock stood at {} s",
                r.position_s
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    #[test]
    fn bad_files_are_errors_that_name_the_file() {
        let dir = std::env::temp_dir().join(format!("chorus-playback-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let junk = dir.join("junk.ogg");
        std::fs::write(&junk, b"this is not music").expect("write");
        let e = decode_file(&junk).expect_err("junk");
        assert!(e.to_string().contains("junk.ogg"), "{e}");
        let e = decode_file(&dir.join("missing.wav")).expect_err("missing");
        assert!(
            matches!(e, MusicError::Open { .. }) && e.to_string().contains("missing.wav"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
