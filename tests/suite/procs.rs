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

/// Tests that measure time with many processes or threads on 2 cores (the
/// music leader's and the clocks' runs) take this lock, so that one does not
/// load the machine under the other.
pub static TIMING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Takes [`TIMING`], whether or not a test that held it failed.
pub fn one_timing_test() -> std::sync::MutexGuard<'static, ()> {
    TIMING.lock().unwrap_or_else(|e| e.into_inner())
}
