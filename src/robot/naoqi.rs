//! The NAOqi sink: joint commands to a real NAO's ALMotion.
//!
//! It speaks to the robot through a small bridge on libqi's Python binding
//! (`bridge/naoqi_bridge.py`, compiled into the binary and run with
//! `python3 -c`), which the agent starts and supervises: a bridge that dies
//! is started again. Commands go to it through a mailbox of one, so the
//! oscillator loop never waits and the robot never gets a stale command.
//! Every angle has been clamped to its joint's limits before it gets here
//! (see [`super::motion`]).
//!
//! Each loop posts `angleInterpolation(names, angles, 0.15, true)` without
//! waiting for it: the pose 150 ms ahead, to be reached in 150 ms, and each
//! new call takes the joints over from the one before (ALMotion gives a
//! joint to the newest task). `setAngles` cannot say when to arrive, only
//! how fast to go, so it cannot keep the paper's horizon. `docs/real-robots.md`
//! says more.

use std::io::{BufRead as _, BufReader, Write as _};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::motion::JointCommand;
use super::sink::{CommandSink, SinkError};

/// The bridge's source.
pub const BRIDGE_PY: &str = include_str!("../../bridge/naoqi_bridge.py");

/// How long the safe rest may take before the bridge is stopped.
const REST_WAIT: Duration = Duration::from_secs(8);

#[derive(Default)]
struct Mailbox {
    /// Control lines (start, rest), in order.
    control: Vec<String>,
    /// The newest move.
    latest: Option<String>,
    closed: bool,
}

struct Shared {
    mail: Mutex<Mailbox>,
    ready: Condvar,
    /// The bridge confirmed the safe rest.
    rested: AtomicBool,
    /// Whether the bridge reaches the NAO, and what the NAO last said of
    /// its body.
    link_up: AtomicBool,
    body: Mutex<Option<crate::protocol::Telemetry>>,
}

impl Shared {
    fn mail(&self) -> std::sync::MutexGuard<'_, Mailbox> {
        self.mail.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A NAO through ALMotion.
pub struct NaoqiSink {
    shared: Arc<Shared>,
    supervisor: Option<JoinHandle<()>>,
}

fn json_line(op: &str, c: &JointCommand) -> String {
    serde_json::json!({
        "op": op,
        "names": c.names(),
        "angles": c.angles,
        "duration": c.duration_s,
    })
    .to_string()
}

impl NaoqiSink {
    /// Starts the bridge to the NAO at `url` (`tcp://HOST:9559`) with
    /// `python` (a Python 3 that has the `qi` package).
    pub fn start(url: &str, python: &str) -> Result<Self, SinkError> {
        if !url.starts_with("tcp://") && !url.starts_with("tcps://") {
            return Err(SinkError::Bridge(format!(
                "--nao {url}: expected tcp://HOST:PORT (NAOqi listens on 9559)"
            )));
        }
        // Fail early, with the reason, when Python or qi is missing.
        let probe = Command::new(python)
            .args(["-c", "import qi"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .output()
            .map_err(|e| SinkError::Bridge(format!("cannot run `{python}`: {e}")))?;
        if !probe.status.success() {
            return Err(SinkError::Bridge(format!(
                "`{python} -c 'import qi'` failed ({}): install libqi's Python binding with `pip install qi`",
                String::from_utf8_lossy(&probe.stderr).trim()
            )));
        }
        let shared = Arc::new(Shared {
            mail: Mutex::new(Mailbox::default()),
            ready: Condvar::new(),
            rested: AtomicBool::new(false),
            link_up: AtomicBool::new(false),
            body: Mutex::new(None),
        });
        let (s, url, python) = (shared.clone(), url.to_string(), python.to_string());
        let supervisor = std::thread::Builder::new()
            .name("chorus-naoqi".into())
            .spawn(move || supervise(&s, &url, &python))
            .map_err(|e| SinkError::Bridge(format!("cannot start its thread: {e}")))?;
        Ok(Self {
            shared,
            supervisor: Some(supervisor),
        })
    }
}

impl CommandSink for NaoqiSink {
    fn telemetry(&self) -> Option<crate::protocol::Telemetry> {
        let up = self.shared.link_up.load(Ordering::Relaxed);
        let body = self.shared.body.lock().unwrap_or_else(|e| e.into_inner()).clone();
        Some(match body {
            // What it said while the link was up; the link as it is now.
            Some(t) => crate::protocol::Telemetry { link_up: up, ..t },
            None => crate::protocol::Telemetry {
                battery: None,
                hottest: None,
                stiffness: None,
                posture: crate::protocol::Posture::Unknown,
                link_up: up,
            },
        })
    }

    fn identify(&mut self) {
        self.shared.mail().control.push(r#"{"op":"identify"}"#.to_string());
        self.shared.ready.notify_all();
    }

    fn start(&mut self, first: &JointCommand) -> Result<(), SinkError> {
        self.shared.mail().control.push(json_line("start", first));
        self.shared.ready.notify_all();
        Ok(())
    }

    fn command(&mut self, c: &JointCommand) -> Result<(), SinkError> {
        self.shared.mail().latest = Some(json_line("move", c));
        self.shared.ready.notify_all();
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        {
            let mut m = self.shared.mail();
            m.latest = None;
            m.control.push(r#"{"op":"rest"}"#.to_string());
            m.closed = true;
        }
        self.shared.ready.notify_all();
        if let Some(t) = self.supervisor.take() {
            let _ = t.join();
        }
        if self.shared.rested.load(Ordering::Relaxed) {
            Ok(())
        } else {
            Err(SinkError::Bridge(
                "the NAO did not confirm the safe rest (it may be away, or still stiff)".into(),
            ))
        }
    }
}

impl Drop for NaoqiSink {
    fn drop(&mut self) {
        if self.supervisor.is_some() {
            let _ = self.finish();
        }
    }
}

fn spawn_bridge(python: &str, url: &str) -> std::io::Result<Child> {
    Command::new(python)
        .args(["-u", "-c", BRIDGE_PY, url])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
}

/// Runs the bridge, feeds it, restarts it when it dies, until the rest.
fn supervise(shared: &Arc<Shared>, url: &str, python: &str) {
    let mut backoff = Duration::from_millis(200);
    // The start line, resent to a restarted bridge.
    let mut start_line: Option<String> = None;
    loop {
        let mut child = match spawn_bridge(python, url) {
            Ok(c) => c,
            Err(e) => {
                tracing::error!("cannot start the NAOqi bridge: {e}");
                if shared.mail().closed {
                    return;
                }
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        let events = child.stdout.take().map(|out| {
            let s = shared.clone();
            std::thread::spawn(move || read_events(&s, out))
        });
        let Some(mut stdin) = child.stdin.take() else {
            tracing::error!("the NAOqi bridge has no stdin");
            let _ = child.kill();
            return;
        };
        if let Some(line) = &start_line {
            if writeln!(stdin, "{line}").is_err() {
                tracing::warn!("the NAOqi bridge died at once");
            }
        }
        let resting = feed(shared, &mut stdin, &mut child, &mut start_line);
        drop(stdin);
        if resting {
            let deadline = Instant::now() + REST_WAIT;
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
            if let Some(t) = events {
                let _ = t.join();
            }
            return;
        }
        let status = child.wait();
        if let Some(t) = events {
            let _ = t.join();
        }
        tracing::warn!("the NAOqi bridge stopped ({status:?}); starting it again");
        std::thread::sleep(backoff);
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

/// Writes the mailbox to the bridge until the rest is sent (true) or the
/// bridge dies (false).
fn feed(shared: &Shared, stdin: &mut ChildStdin, child: &mut Child, start_line: &mut Option<String>) -> bool {
    loop {
        let (lines, resting) = {
            let mut m = shared.mail();
            if m.control.is_empty() && m.latest.is_none() {
                m = shared
                    .ready
                    .wait_timeout(m, Duration::from_millis(100))
                    .map(|(g, _)| g)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
            let mut lines: Vec<String> = std::mem::take(&mut m.control);
            let resting = lines.iter().any(|l| l.contains(r#""op":"rest""#));
            if !resting {
                lines.extend(m.latest.take());
            }
            (lines, resting)
        };
        for l in &lines {
            if l.contains(r#""op":"start""#) {
                *start_line = Some(l.clone());
            }
            if writeln!(stdin, "{l}").and_then(|_| stdin.flush()).is_err() {
                return resting;
            }
        }
        if resting {
            return true;
        }
        if let Ok(Some(_)) = child.try_wait() {
            return false;
        }
    }
}

/// The bridge's telemetry event as the protocol carries it: the values
/// that are there and in range, the others unknown.
fn body_of(v: &serde_json::Value) -> crate::protocol::Telemetry {
    use crate::protocol::{Posture, Telemetry};
    let unit = |x: Option<f64>| x.filter(|x| (0.0..=1.0).contains(x));
    let hottest = match (v["hottest_c"].as_f64(), v["hottest"].as_str()) {
        (Some(c), Some(j)) if (-50.0..=200.0).contains(&c) && crate::choreo::Joint::from_name(j).is_some() => {
            Some((c, j.to_string()))
        }
        _ => None,
    };
    Telemetry {
        battery: unit(v["battery"].as_f64()),
        hottest,
        stiffness: unit(v["stiffness"].as_f64()),
        posture: match v["fallen"].as_bool() {
            Some(true) => Posture::Fallen,
            Some(false) => Posture::Standing,
            None => Posture::Unknown,
        },
        link_up: true,
    }
}

fn read_events(shared: &Shared, out: std::process::ChildStdout) {
    for line in BufReader::new(out).lines() {
        let Ok(line) = line else { break };
        let v: serde_json::Value = match serde_json::from_str(&line) {
            Ok(v) => v,
            Err(_) => {
                tracing::debug!("NAOqi bridge: {line}");
                continue;
            }
        };
        match v["event"].as_str() {
            Some("connected") => {
                shared.link_up.store(true, Ordering::Relaxed);
                tracing::info!(url = v["url"].as_str().unwrap_or(""), "NAO connected");
            }
            Some("telemetry") => {
                *shared.body.lock().unwrap_or_else(|e| e.into_inner()) = Some(body_of(&v));
            }
            Some("disconnected") => {
                shared.link_up.store(false, Ordering::Relaxed);
                tracing::warn!(
                    reason = v["reason"].as_str().unwrap_or(""),
                    retry_s = v["retry_s"].as_f64().unwrap_or(0.0),
                    "NAO away; reconnecting"
                )
            }
            Some("rested") => {
                let reached = v["reached"].as_bool().unwrap_or(false);
                shared.rested.store(reached, Ordering::Relaxed);
                if reached {
                    tracing::info!("NAO at rest, stiffness off");
                } else {
                    tracing::error!("the NAO did not reach its safe rest: it may still be stiff");
                }
            }
            Some("error") => tracing::warn!("NAOqi bridge: {}", v["text"].as_str().unwrap_or("")),
            _ => tracing::debug!("NAOqi bridge: {line}"),
        }
    }
}
