//! Music: a small synthesizer (the demo music and the test tracks), WAV
//! files, tempo and beat detection, playback on a clock exact to the sample,
//! and the leader oscillator that the music's position drives.
//!
//! * [`synth`]: drums, bass and chords at a tempo, with swing, noise and a
//!   tempo-free intro; every beat's time is known.
//! * [`wav`]: 16-bit PCM WAV out, PCM or float WAV in.
//! * [`bar_model`]: the learned choice of a bar's length in beats.
//! * [`tempo`]: onset envelope, tempo by a comb over the envelope's
//!   autocorrelation, beats by dynamic programming, and the MIREX beat
//!   F-measure.
//! * [`playback`]: decoding (WAV, OGG Vorbis, MP3, FLAC), the transport
//!   (play, pause, seek, loop) and its clock, rodio's device output or a
//!   silent one. The only part with I/O.
//! * [`leader`]: the leader's state read off the clock (pure).
//! * [`live`]: a causal beat tracker for music heard live (pure).
//! * [`live_input`]: the audio input it hears (cpal), or a file as if live.
//! * [`wave`]: a recording's outline for drawing under a time line (pure).

pub mod bar_model;
pub mod grid;
pub mod leader;
pub mod live;
pub mod live_input;
pub mod playback;
pub mod spectrum;
pub mod synth;
pub mod tempo;
pub mod wav;
pub mod wave;
