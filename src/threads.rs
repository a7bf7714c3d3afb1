//! A thread with a stop flag, stopped and joined when dropped: the probes
//! and attacks of `hostile`, the studio watcher's datagram pings, the
//! embedded server.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// A named thread running `run(&stop)`; dropping it sets the flag and
/// waits for the thread to end.
pub(crate) struct Stopped {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Stopped {
    /// Starts `run` on a thread named `name`; it should return soon after
    /// its flag is set.
    pub(crate) fn spawn(name: String, run: impl FnOnce(&AtomicBool) + Send + 'static) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new().name(name).spawn(move || run(&s))?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
