//! The built `chorus` binary as child processes: killed when their guard
//! drops, so a failing test leaves nothing running.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// A child process killed on drop.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `chorus`, logging warnings only.
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_chorus"));
    c.env("RUST_LOG", "warn");
    c
}

/// `chorus server --listen LISTEN EXTRA…`, with the address it printed.
pub fn server(listen: &str, extra: &[&str]) -> (Proc, String) {
    let mut child = bin()
        .args(["server", "--listen", listen])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn the server");
    let mut line = String::new();
    let stdout = child.stdout.take().expect("stdout");
    BufReader::new(stdout).read_line(&mut line).expect("read the address");
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected server output `{line}`"))
        .to_string();
    (Proc(child), addr)
}

/// The machine, shared between tests that run robots as processes. Tests
/// that measure time with many processes or threads on 2 cores (the music
/// leader's and the clocks' runs), or that load the machine on purpose (the
/// hostile clients), hold it alone, so that one does not load the machine
/// under another; the other tests that assert every step of a robot was
/// coupled share it, so that none of them runs beside those.
pub static MACHINE: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Holds [`MACHINE`] alone, whether or not a test that held it failed.
pub fn one_timing_test() -> std::sync::RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(|e| e.into_inner())
}

/// Shares [`MACHINE`] with other such tests (never with one that holds it
/// alone).
pub fn beside_others() -> std::sync::RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(|e| e.into_inner())
}
