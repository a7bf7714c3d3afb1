//! `chorus leader`, `chorus tempo` and `chorus make-demo-music`.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Args;

use chorus::music::leader::{MusicLeader, BEATS_PER_CYCLE};
use chorus::music::playback::{decode_file, Pcm, Playback, PlaybackOptions};
use chorus::music::{synth, tempo, wav};
use chorus::robot::{self, RobotConfig};

#[derive(Args, Debug)]
pub struct LeaderArgs {
    /// The music: WAV, OGG Vorbis, MP3 or FLAC.
    #[arg(long, required_unless_present_any = ["live_input", "live_file"])]
    music: Option<PathBuf>,
    /// Lead with a live band instead: the default audio input (line-in or
    /// a microphone), its beats found as they are heard
    /// (`chorus::music::live`), a cycle every `--beats-per-cycle` beats.
    #[arg(long, conflicts_with_all = ["music", "live_file"])]
    live_input: bool,
    /// The same, hearing this file as if it were live (fed at the pace of
    /// the clock, played nowhere): a rehearsal with no band, or a test.
    #[arg(long, value_name = "FILE", conflicts_with = "music")]
    live_file: Option<PathBuf>,
    /// Beats in one cycle when leading live.
    #[arg(long, default_value_t = 4)]
    beats_per_cycle: usize,
    /// The quorum server.
    #[arg(long, default_value = "127.0.0.1:7400")]
    server: String,
    /// Oscillator period T in seconds (default: the choreography's, else one
    /// bar of four beats at the music's tempo).
    #[arg(long)]
    period: Option<f64>,
    /// Take the period from this dance (duration / cycles).
    #[arg(long)]
    choreography: Option<PathBuf>,
    /// Output latency to take away from the position, ms.
    #[arg(long, default_value_t = 0.0)]
    latency_ms: f64,
    /// Stop at the end of the music instead of looping.
    #[arg(long)]
    no_loop: bool,
    /// Never open a sound device: a silent clock.
    #[arg(long)]
    silent: bool,
    /// Name announced to the server.
    #[arg(long, default_value = "music")]
    name: String,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Readings of the music's clock per second: the state sent is at most
    /// one reading old (its time stamp is the reading's).
    #[arg(long, default_value_t = 100.0)]
    loop_rate: f64,
    /// The leader key file, to be admitted as the leader by a server that
    /// has one (a robot's show key does not admit a leader).
    #[arg(long, env = "CHORUS_LEADER_KEY", value_name = "FILE")]
    leader_key: Option<PathBuf>,
}

/// The leader's timing: `--period` as given; else the music's beat map,
/// a cycle every as many beats as the dance's period holds at the music's
/// tempo (with `--choreography`) or every bar, from the first downbeat, so
/// that each cycle starts on its beat however the tempo moves.
fn leader_timing(a: &LeaderArgs, pcm: &Pcm) -> anyhow::Result<(MusicLeader, String)> {
    if let Some(p) = a.period {
        chorus::bounds::check("--period", p, chorus::bounds::PERIOD_S, " s")?;
        let leader = MusicLeader::new(p).context("the period must be positive")?;
        return Ok((leader, "--period".into()));
    }
    // The dance's grid, corrected by hand in the studio, over the analysis.
    let dance = a.choreography.as_ref().map(|p| chorus::choreo::load(p)).transpose()?;
    if let (Some(dance), Some(path)) = (&dance, &a.choreography) {
        if let Some(g) = dance.music.as_ref().and_then(|m| m.grid.as_ref()) {
            let mut gaps: Vec<f64> = g.beats.windows(2).map(|w| w[1] - w[0]).collect();
            gaps.sort_by(f64::total_cmp);
            let beat = gaps.get(gaps.len() / 2).copied().unwrap_or(0.5);
            let per_cycle = (dance.period_s() / beat).round().max(1.0) as usize;
            let leader = MusicLeader::on_beat_map(&g.beats, &g.downbeats, per_cycle)
                .with_context(|| format!("{}: its music grid has too few beats to lead by", path.display()))?;
            return Ok((
                leader,
                format!(
                    "{}'s corrected beat grid ({} beats), a cycle every {per_cycle} beats",
                    path.display(),
                    g.beats.len()
                ),
            ));
        }
    }
    let analysis = tempo::analyze(&pcm.to_mono(), pcm.rate()).with_context(|| {
        format!(
            "{}: too short or too quiet for a beat map (it needs about 4 s of beats); give --period",
            a.music
                .as_deref()
                .unwrap_or(std::path::Path::new("the music"))
                .display()
        )
    })?;
    let (per_cycle, from) = match (&a.choreography, &dance) {
        (Some(path), Some(dance)) => {
            let beats = (dance.period_s() * analysis.bpm / 60.0).round().max(1.0) as usize;
            (
                beats,
                format!("{}'s period ({} beats at the music's tempo)", path.display(), beats),
            )
        }
        // Four beats, not the meter found: the meter is the analysis's
        // least sure figure (docs/results.md i), and a wrong one would
        // change every follower's speed by a quarter or more.
        _ => (
            BEATS_PER_CYCLE as usize,
            format!("{BEATS_PER_CYCLE} beats (bars of {} found)", analysis.meter),
        ),
    };
    let leader = MusicLeader::on_beat_map(&analysis.beats, &analysis.downbeats, per_cycle)
        .context("the music has too few beats to lead by")?;
    Ok((
        leader,
        format!(
            "the music's beat map ({:.1} BPM median, {} beats), a cycle every {from}",
            analysis.bpm,
            analysis.beats.len()
        ),
    ))
}

pub fn leader(a: LeaderArgs, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    chorus::bounds::check("--latency-ms", a.latency_ms, chorus::bounds::AUDIO_LATENCY_MS, " ms")?;
    if a.live_input || a.live_file.is_some() {
        return live_leader(a, stop);
    }
    let music = a.music.clone().context("--music (or --live-input, --live-file)")?;
    let pcm = decode_file(&music)?;
    let (music_leader, from) = leader_timing(&a, &pcm)?;
    let period_s = music_leader.period_s();
    let duration_s = pcm.duration_s();
    let playback = Playback::open(
        pcm,
        &PlaybackOptions {
            latency_s: a.latency_ms / 1000.0,
            looping: !a.no_loop,
            silent: a.silent,
        },
    );
    match playback.no_device_reason() {
        None => outln!("playing {} on the sound device", music.display()),
        Some(why) => outln!("playing {} on a silent clock (no audio device: {why})", music.display()),
    }
    outln!(
        "{duration_s:.1} s of music, period {period_s:.3} s from {from}: {:.1} cycles; leading {}",
        duration_s / period_s,
        a.server
    );
    if (duration_s / period_s - (duration_s / period_s).round()).abs() > 0.01 && !a.no_loop {
        tracing::warn!("the music is not a whole number of cycles: each loop jolts the phase");
    }
    let transport = playback.transport().clone();
    transport.play();
    let config = RobotConfig {
        server: a.server,
        name: a.name,
        period_s,
        duration_s: a.duration.map(|d| super::positive("--duration", d)).transpose()?,
        loop_rate_hz: a.loop_rate,
        leader_key: super::load_show_key(a.leader_key.as_deref())?,
        ..RobotConfig::default()
    };
    // Away from the studio, the music follows the operator's cues itself.
    let summary = robot::run_music_leader_following_cues(config, stop, transport, music_leader)?;
    tracing::info!(?summary, "leader stopped");
    Ok(())
}

/// `chorus leader --live-input` / `--live-file`: the leader on a band's
/// beats, as they are heard.
fn live_leader(a: LeaderArgs, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    if !(1..=64).contains(&a.beats_per_cycle) {
        anyhow::bail!("--beats-per-cycle: {} is not within 1 to 64", a.beats_per_cycle);
    }
    let input = match &a.live_file {
        Some(f) => chorus::music::live_input::open_file(f, a.beats_per_cycle, stop.clone())?,
        None => chorus::music::live_input::open_default(a.beats_per_cycle)?,
    };
    outln!(
        "listening to {}: leading {} once two beats are heard, a cycle every {} beats",
        input.description,
        a.server,
        a.beats_per_cycle
    );
    let config = RobotConfig {
        server: a.server,
        name: a.name,
        // Until a tempo is heard: 120 BPM.
        period_s: a.beats_per_cycle as f64 * 0.5,
        duration_s: a.duration.map(|d| super::positive("--duration", d)).transpose()?,
        loop_rate_hz: a.loop_rate,
        leader_key: super::load_show_key(a.leader_key.as_deref())?,
        ..RobotConfig::default()
    };
    let summary = robot::run_music_leader_live(config, stop, input.beats.clone())?;
    tracing::info!(?summary, bpm = ?input.beats.bpm(), beats = input.beats.beats().len(), "live leader stopped");
    Ok(())
}

#[derive(Args, Debug)]
pub struct TempoArgs {
    /// A music file: WAV, OGG Vorbis, MP3 or FLAC.
    file: PathBuf,
    /// Print the beat map as JSON: {"bpm": median, "beats": [..],
    /// "downbeats": [..], "meter": beats a bar, "tempo": [{"t", "bpm"}, ..]}.
    #[arg(long)]
    json: bool,
    /// Track the beats as a live band's would be: the file heard from
    /// its start, 512 samples at a time, by the causal tracker
    /// (`chorus::music::live`), each beat announced before it falls. With
    /// --json: {"bpm": the last tempo, "beats": [..], "announced": [..]}.
    #[arg(long)]
    live: bool,
    /// Print what the bar model weighs, as JSON: the tracked beats, each
    /// beat's phase inputs and, for every bar length, its best phase and
    /// features (the training data of scripts/beats/train_bars.py).
    #[arg(long, conflicts_with = "live")]
    bar_features: bool,
}

pub fn tempo(a: TempoArgs) -> anyhow::Result<()> {
    let pcm = decode_file(&a.file)?;
    if a.live {
        let beats = chorus::music::live::track(&pcm.to_mono(), pcm.rate(), 512);
        let bpm = beats.last().map(|b| 60.0 / b.period_s);
        if a.json {
            let v = serde_json::json!({
                "bpm": bpm,
                "beats": beats.iter().map(|b| b.t).collect::<Vec<f64>>(),
                "announced": beats.iter().map(|b| b.announced_s).collect::<Vec<f64>>(),
            });
            outln!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            let ahead: Vec<f64> = beats.iter().map(|b| b.t - b.announced_s).collect();
            let mean_ahead = ahead.iter().sum::<f64>() / ahead.len().max(1) as f64;
            outln!(
                "{} beats heard live, the last at {}, each announced {:.0} ms before it falls (mean)",
                beats.len(),
                bpm.map_or("no tempo".into(), |b| format!("{b:.2} BPM")),
                mean_ahead * 1e3
            );
            let times = beats
                .iter()
                .map(|b| format!("{:.3}", b.t))
                .collect::<Vec<String>>()
                .join(" ");
            outln!("beats (s): {times}");
        }
        return Ok(());
    }
    let too_short = || {
        format!(
            "{}: too short or too quiet for a beat map (it needs about 4 s of beats)",
            a.file.display()
        )
    };
    if a.bar_features {
        let f = tempo::bar_features(&pcm.to_mono(), pcm.rate()).with_context(too_short)?;
        outln!("{}", serde_json::to_string(&f)?);
        return Ok(());
    }
    let analysis = tempo::analyze(&pcm.to_mono(), pcm.rate()).with_context(too_short)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&analysis)?);
    } else {
        let (lo, hi) = analysis.tempo_range();
        outln!(
            "{:.2} BPM (median; {lo:.1} to {hi:.1} along the song), {} beats, {} bars of {}",
            analysis.bpm,
            analysis.beats.len(),
            analysis.downbeats.len(),
            analysis.meter
        );
        let times = |v: &[f64]| v.iter().map(|t| format!("{t:.3}")).collect::<Vec<String>>().join(" ");
        outln!("beats (s): {}", times(&analysis.beats));
        outln!("downbeats (s): {}", times(&analysis.downbeats));
    }
    Ok(())
}

/// The sample rate of the demo music, Hz.
pub const DEMO_RATE: u32 = 22_050;

pub fn make_demo_music(output: PathBuf) -> anyhow::Result<()> {
    let r = synth::demo_music(DEMO_RATE);
    chorus::fsutil::write_atomic(&output, &wav::encode(&r.samples, DEMO_RATE))
        .with_context(|| format!("writing {}", output.display()))?;
    outln!(
        "wrote {} ({:.1} s at 120 BPM, {} Hz mono)",
        output.display(),
        r.samples.len() as f64 / f64::from(DEMO_RATE),
        DEMO_RATE
    );
    Ok(())
}
