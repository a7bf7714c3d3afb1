//! Live input: the default input device (line-in or a microphone, through
//! cpal) heard by the causal tracker ([`super::live::LiveBeats`]), and a
//! file heard as if it were live (fed at the pace of the clock), for a
//! rehearsal or a test on a machine with no sound card. The only I/O of
//! the live tracker.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::live::LiveBeats;

/// An open input stream; dropping it stops the input.
pub struct LiveInput {
    /// The beats it hears.
    pub beats: Arc<LiveBeats>,
    /// What it listens to, for the log.
    pub description: String,
    #[cfg(feature = "audio")]
    _stream: Option<rodio::cpal::Stream>,
    _feeder: Option<std::thread::JoinHandle<()>>,
}

/// Why the input could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// No input device (no sound card, or none configured).
    #[error("no audio input device: {0}")]
    NoDevice(String),
    /// The device would not give audio.
    #[error("the audio input would not open: {0}")]
    Stream(String),
    /// The file would not decode.
    #[error(transparent)]
    File(#[from] super::playback::MusicError),
}

/// Mono from interleaved `channels`.
#[cfg(feature = "audio")]
fn mono(data: &[f32], channels: usize) -> Vec<f32> {
    let c = channels.max(1);
    data.chunks(c).map(|f| f.iter().sum::<f32>() / f.len() as f32).collect()
}

/// Listens to the default input device, a cycle every `per_cycle` beats.
#[cfg(feature = "audio")]
pub fn open_default(per_cycle: usize) -> Result<LiveInput, InputError> {
    use rodio::cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
    use rodio::cpal::SampleFormat;
    let host = rodio::cpal::default_host();
    let device = host
        .default_input_device()
        .ok_or_else(|| InputError::NoDevice("the system has none".into()))?;
    let supported = device
        .default_input_config()
        .map_err(|e| InputError::NoDevice(e.to_string()))?;
    let channels = usize::from(supported.channels());
    let rate = supported.sample_rate();
    let beats = Arc::new(LiveBeats::new(rate, per_cycle));
    let config = supported.config();
    // The audio's thread only hands the samples on (with when they came);
    // the analysis runs on a thread of its own.
    let (tx, rx) = std::sync::mpsc::channel::<(Vec<f32>, Instant)>();
    let stream = match supported.sample_format() {
        SampleFormat::F32 => input_stream::<f32>(&device, config, channels, tx),
        SampleFormat::F64 => input_stream::<f64>(&device, config, channels, tx),
        SampleFormat::I16 => input_stream::<i16>(&device, config, channels, tx),
        SampleFormat::I32 => input_stream::<i32>(&device, config, channels, tx),
        SampleFormat::U16 => input_stream::<u16>(&device, config, channels, tx),
        SampleFormat::I8 => input_stream::<i8>(&device, config, channels, tx),
        SampleFormat::U8 => input_stream::<u8>(&device, config, channels, tx),
        other => return Err(InputError::Stream(format!("sample format {other:?} is not read"))),
    }
    .map_err(|e| InputError::Stream(e.to_string()))?;
    let b = beats.clone();
    let worker = std::thread::Builder::new()
        .name("chorus-live-beats".into())
        .spawn(move || {
            // Until the stream (and its sender) is dropped.
            for (chunk, at) in rx {
                b.hear_at(&chunk, at);
            }
        })
        .map_err(|e| InputError::Stream(e.to_string()))?;
    stream.play().map_err(|e| InputError::Stream(e.to_string()))?;
    Ok(LiveInput {
        beats,
        description: format!("the default input device ({rate} Hz, {channels} channels)"),
        _stream: Some(stream),
        _feeder: Some(worker),
    })
}

/// A stream of `T` samples, handed on as mono `f32` with when they came.
#[cfg(feature = "audio")]
fn input_stream<T>(
    device: &rodio::cpal::Device,
    config: rodio::cpal::StreamConfig,
    channels: usize,
    tx: std::sync::mpsc::Sender<(Vec<f32>, Instant)>,
) -> Result<rodio::cpal::Stream, rodio::cpal::Error>
where
    T: rodio::cpal::SizedSample,
    f32: rodio::cpal::FromSample<T>,
{
    use rodio::cpal::traits::DeviceTrait;
    device.build_input_stream::<T, _, _>(
        config,
        move |data: &[T], _| {
            let f: Vec<f32> = data.iter().map(|s| s.to_sample::<f32>()).collect();
            let _ = tx.send((mono(&f, channels), Instant::now()));
        },
        |e| tracing::warn!("audio input: {e}"),
        None,
    )
}

/// Without the `audio` feature there is no device to listen to.
#[cfg(not(feature = "audio"))]
pub fn open_default(_per_cycle: usize) -> Result<LiveInput, InputError> {
    Err(InputError::NoDevice("built without the `audio` feature".into()))
}

/// Hears `path` as if it were live: fed in 10 ms blocks at the pace of
/// the clock from now, until its end or `stop`.
pub fn open_file(path: &std::path::Path, per_cycle: usize, stop: Arc<AtomicBool>) -> Result<LiveInput, InputError> {
    let pcm = super::playback::decode_file(path)?;
    let rate = pcm.rate();
    let samples = pcm.to_mono();
    let beats = Arc::new(LiveBeats::new(rate, per_cycle));
    let b = beats.clone();
    let block = (rate as usize / 100).max(1);
    let feeder = std::thread::Builder::new()
        .name("chorus-live-file".into())
        .spawn(move || {
            let start = Instant::now();
            for (i, chunk) in samples.chunks(block).enumerate() {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                // Each block once the clock has reached its end, stamped
                // with that moment (however late the thread woke).
                let due = Duration::from_secs_f64(((i + 1) * block) as f64 / f64::from(rate));
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
                b.hear_at(chunk, start + due);
            }
        })
        .map_err(|e| InputError::Stream(e.to_string()))?;
    Ok(LiveInput {
        beats,
        description: format!("{} heard as if live", path.display()),
        #[cfg(feature = "audio")]
        _stream: None,
        _feeder: Some(feeder),
    })
}
