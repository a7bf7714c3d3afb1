//! The stream transport of the quorum server: the paper's protocol, one
//! TCP connection per participant, each with its reader, its writer of the
//! broadcasts and its replies, and the limits that hold a hostile client
//! to its own connection.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch, Notify, Semaphore};

use super::server::{Broadcast, Shared};
use super::table::Action;
use crate::clock::unix_now;
use crate::protocol::auth::fresh_nonce;
use crate::protocol::{Frame, Framer, Message};

/// Takes connections on `listener` for good, each served on a task of its
/// own, at most `max_connections` at once (more are told the server is
/// full and closed).
pub(super) async fn accept(
    listener: &TcpListener,
    shared: &Arc<Shared>,
    rx: &watch::Receiver<Arc<Broadcast>>,
    max_connections: usize,
) {
    let slots = Arc::new(Semaphore::new(max_connections));
    let next_id = AtomicU64::new(1);
    loop {
        let accepted = listener.accept().await;
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of file descriptors and the like: wait, do not spin.
                tracing::warn!("accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(permit) = slots.clone().try_acquire_owned() else {
            tracing::warn!(%peer, "connection refused: server full");
            tokio::spawn(refuse_full(stream));
            continue;
        };
        let id = next_id.fetch_add(1, Ordering::Relaxed);
        let shared = shared.clone();
        let rx = rx.clone();
        tokio::spawn(async move {
            shared.table().connect(id);
            tracing::debug!(id, %peer, "connected");
            let challenge = match fresh_nonce() {
                Ok(nonce) => shared.table().challenge(id, nonce),
                Err(e) => {
                    // No nonce, no admission: the connection stays
                    // unadmitted (it can only be refused).
                    tracing::error!(id, "no random nonce for the challenge: {e}");
                    None
                }
            };
            serve_connection(id, stream, &shared, rx, challenge).await;
            shared.replies.lock().unwrap_or_else(|e| e.into_inner()).remove(&id);
            shared.table().disconnect(id);
            tracing::debug!(id, %peer, "disconnected");
            drop(permit);
        });
    }
}

async fn refuse_full(mut stream: TcpStream) {
    let reply = Message::Error {
        code: crate::protocol::ErrorCode::Refused,
        text: "server full".into(),
    };
    let _ = stream.write_all(reply.to_wire().as_bytes()).await;
}

/// Replies queued for one connection. When it is full the connection's
/// reader waits: a client that floods messages without reading its replies
/// only slows itself down, and nothing grows without bound.
const REPLY_QUEUE: usize = 64;

/// A connection must take part this soon after it opens (a well-formed
/// message and, on a keyed show, its admission; or watching where observers
/// are allowed), else it is closed: a slowloris that trickles a byte a
/// second, or a connection that never speaks, does not hold a slot.
pub const ENGAGE_WITHIN_S: f64 = 5.0;

/// A write to a connection that takes longer than this closes it: a client
/// that never reads (its socket buffer full) is dropped, not waited on.
pub const WRITE_STALL_S: f64 = 2.0;

/// Messages read from one connection per second at most, sustained (and in
/// one burst). An honest robot sends about 120 (states and cycles at 50 Hz,
/// pings at 20 Hz); past the budget the server reads that connection more
/// slowly, so a flood costs the others nothing but the bytes (TCP pushes
/// back on the sender).
pub const MESSAGE_BUDGET_PER_S: f64 = 2000.0;

/// The kernel's send buffer for each connection (Linux doubles it): what a
/// client that does not read can make the server hold, and enough for a
/// watcher of a thousand robots (130 kB a broadcast) on a Wi-Fi round trip
/// of tens of milliseconds. Past it, writes stall and [`WRITE_STALL_S`]
/// closes the connection.
pub const SEND_BUFFER_BYTES: usize = 128 * 1024;

async fn serve_connection(
    id: u64,
    stream: TcpStream,
    shared: &Shared,
    mut rx: watch::Receiver<Arc<Broadcast>>,
    challenge: Option<Message>,
) {
    let _ = stream.set_nodelay(true);
    let _ = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES);
    let (mut reader, mut writer) = stream.into_split();
    let (reply_tx, mut reply_rx) = mpsc::channel::<Message>(REPLY_QUEUE);
    shared
        .replies
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(id, reply_tx.clone());
    if let Some(c) = challenge {
        let _ = reply_tx.try_send(c);
    }
    let watching = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer_watching = watching.clone();
    // The broadcasts go only to those the table lets receive them (all, on
    // an open server).
    let receives = Arc::new(std::sync::atomic::AtomicBool::new(shared.table().receives(id)));
    let writer_receives = receives.clone();
    // The cycle goes only to those who said hello: a version-1 robot gets
    // exactly the paper's messages.
    let greeted = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer_greeted = greeted.clone();
    // A connection whose means go by datagram has nothing to write at a
    // broadcast: its writer stops waking for them (thousands of wakes a
    // tick otherwise) until a state comes on the connection again.
    let stream_state = Arc::new(Notify::new());
    let writer_stream_state = stream_state.clone();
    let write_task = async move {
        let mut out = String::new();
        let mut by_datagram = false;
        // Since when its states come on the connection again: a broadcast
        // the table made before then may still list it.
        let mut on_stream_since = std::time::Instant::now();
        loop {
            out.clear();
            tokio::select! {
                changed = rx.changed(), if !by_datagram => {
                    if changed.is_err() {
                        return;
                    }
                    let b = rx.borrow_and_update().clone();
                    if !writer_receives.load(Ordering::Relaxed) {
                        continue;
                    }
                    let watching = writer_watching.load(Ordering::Relaxed);
                    if watching {
                        out.push_str(&b.peers);
                    }
                    let listed = b.by_datagram.binary_search(&id).is_ok();
                    if listed && !watching && b.made.is_some_and(|m| m > on_stream_since) {
                        by_datagram = true;
                    } else if !listed || b.made.is_none_or(|m| m <= on_stream_since) {
                        out.push_str(&b.mean);
                        if writer_greeted.load(Ordering::Relaxed) {
                            out.push_str(&b.cycle);
                        }
                    }
                }
                () = writer_stream_state.notified(), if by_datagram => {
                    by_datagram = false;
                    on_stream_since = std::time::Instant::now();
                    continue;
                }
                reply = reply_rx.recv() => match reply {
                    Some(m) => m.write_to(&mut out),
                    None => return,
                },
            }
            if out.is_empty() {
                continue;
            }
            match tokio::time::timeout(Duration::from_secs_f64(WRITE_STALL_S), writer.write_all(out.as_bytes())).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return,
                Err(_) => {
                    tracing::warn!(id, "closed: it has not read for {WRITE_STALL_S} s");
                    return;
                }
            }
        }
    };
    let read_task = async {
        let mut framer = Framer::new();
        let mut buf = vec![0u8; 4096];
        let mut stop = false;
        let mut logged_refusal = false;
        // A token bucket of messages (MESSAGE_BUDGET_PER_S).
        let mut budget = MESSAGE_BUDGET_PER_S;
        let mut refilled = tokio::time::Instant::now();
        loop {
            let n = match reader.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            let now = unix_now();
            let mut replies = Vec::new();
            let mut frames = 0usize;
            let mut states = false;
            framer.push(&buf[..n], |frame| match frame {
                Frame::Message(m) => {
                    frames += 1;
                    states |= matches!(m, Message::State(_));
                    if matches!(m, Message::Hello { .. }) {
                        greeted.store(true, Ordering::Relaxed);
                    }
                    if let Message::Error { code, text } = &m {
                        tracing::debug!(id, "client reports {}: {text}", code.as_str());
                    }
                    let mut table = shared.table();
                    let action = table.handle(id, m, now);
                    if let Some(p) = table.participant(id) {
                        watching.store(p.watching, Ordering::Relaxed);
                    }
                    receives.store(table.receives(id), Ordering::Relaxed);
                    drop(table);
                    match action {
                        Action::None => {}
                        Action::Reply(r) => replies.push(r),
                        Action::Stop(r) => {
                            replies.push(r);
                            stop = true;
                        }
                    }
                }
                Frame::Invalid(e) => {
                    frames += 1;
                    tracing::debug!(id, "dropped a bad message: {e}");
                    replies.push(e.reply());
                }
            });
            if states {
                // Its means come back on the connection from the next
                // broadcast (the table says so now).
                stream_state.notify_one();
            }
            for r in replies {
                if let Message::Error { code, text } = &r {
                    // Once per connection: a client that keeps sending what
                    // is refused must not flood the log. No error text holds
                    // a key or a token.
                    if !std::mem::replace(&mut logged_refusal, true) {
                        tracing::warn!(id, "refused ({}): {text}", code.as_str());
                    }
                }
                if reply_tx.send(r).await.is_err() {
                    return;
                }
            }
            if stop {
                // Let the acknowledgement go out before the server goes.
                tokio::time::sleep(Duration::from_millis(20)).await;
                shared.stop.notify_one();
            }
            let at = tokio::time::Instant::now();
            budget = (budget + at.duration_since(refilled).as_secs_f64() * MESSAGE_BUDGET_PER_S)
                .min(MESSAGE_BUDGET_PER_S)
                - frames as f64;
            refilled = at;
            if budget < 0.0 {
                // Over the budget: read this connection again only once it
                // has earned back what it spent.
                tokio::time::sleep(Duration::from_secs_f64(-budget / MESSAGE_BUDGET_PER_S)).await;
            }
        }
        if framer.pending() > 0 {
            tracing::debug!(id, bytes = framer.pending(), "hang-up inside a message");
        }
    };
    // A connection that has not begun to take part by the deadline goes.
    let deadline = async {
        tokio::time::sleep(Duration::from_secs_f64(ENGAGE_WITHIN_S)).await;
        if shared.table().engaged(id) {
            std::future::pending::<()>().await;
        }
    };
    // Either half ending ends the connection.
    tokio::select! {
        _ = write_task => {}
        _ = read_task => {}
        _ = deadline => tracing::debug!(id, "closed: not taking part {ENGAGE_WITHIN_S} s after it opened"),
    }
}
