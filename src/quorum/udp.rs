//! The datagram transport of the quorum server: its UDP port, of the
//! number of its TCP port (`protocol::datagram`). It answers clock pings,
//! hands every envelope's states and cycles to the table as if they came on
//! the connection that holds its token, and sends the means back to those
//! whose states come this way.

use std::sync::Arc;
use std::time::Duration;

use super::server::Shared;
use super::table::Action;
use crate::clock::unix_now;
use crate::protocol::Message;

/// The kernel's buffers of the datagram socket, each way (Linux doubles
/// them): a tick's means to 5 000 robots take about 1 MB.
pub(super) const BUFFER_BYTES: usize = 4 << 20;

/// Datagrams read before the table is locked once for all of them.
const BATCH: usize = 64;

/// Messages an envelope may hold (a state and a cycle, and room to spare).
pub const MAX_ENVELOPE_MESSAGES: usize = 4;

/// The server's UDP port (`protocol::datagram`): every `uping` answered at
/// once with the server's clock; every envelope's states and cycles applied
/// as if they came on the connection that holds its token, read in batches
/// of [`BATCH`] under one lock of the table. Anything else, and
/// anything from an address past its budget, is dropped unanswered.
pub(super) async fn serve(socket: Arc<tokio::net::UdpSocket>, shared: Arc<Shared>) {
    use crate::protocol::datagram;
    // One slot longer than the longest envelope, so that a longer one is
    // seen to be and dropped.
    let mut inbox = crate::udp_batch::Inbox::new(BATCH, datagram::MAX_ENVELOPE_LEN + 1);
    let mut limit = datagram::SourceLimit::default();
    // The messages of a batch: (token, from, message), and the tokens' text.
    let mut batch: Vec<(std::ops::Range<usize>, std::net::SocketAddr, Message)> = Vec::new();
    let mut tokens = String::new();
    let mut replies: Vec<(u64, Message)> = Vec::new();
    loop {
        if let Err(e) = socket.readable().await {
            tracing::debug!("datagram socket: {e}");
            tokio::time::sleep(Duration::from_millis(1)).await;
            continue;
        }
        match inbox.recv(&socket) {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
            Err(e) => {
                // An ICMP "unreachable" from an earlier answer, and the
                // like; a pause, so that an error that persists cannot
                // spin.
                tracing::debug!("datagram receive: {e}");
                tokio::time::sleep(Duration::from_millis(1)).await;
                continue;
            }
        }
        batch.clear();
        tokens.clear();
        let now = unix_now();
        for (bytes, from) in inbox.datagrams() {
            if !limit.allow(from.ip(), now) {
                if limit.refused.is_power_of_two() {
                    tracing::warn!(%from, refused = limit.refused, "datagrams past an address's budget: dropped");
                }
                continue;
            }
            if let Some((token, body)) = datagram::open(bytes) {
                // An honest envelope holds a state and a cycle: one that
                // holds more is dropped unparsed, so a stranger's costs
                // what its token's lookup does, not a page of parsing.
                if body.iter().filter(|&&b| b == b';').count() > MAX_ENVELOPE_MESSAGES {
                    continue;
                }
                let at = tokens.len();
                tokens.push_str(token);
                let range = at..tokens.len();
                datagram::each_message(body, crate::protocol::MAX_MESSAGE_LEN, |m| match m {
                    Ok(m) => batch.push((range.clone(), from, m)),
                    Err(e) => tracing::debug!(%from, "dropped a bad message in a datagram: {e}"),
                });
            } else if let Some(reply) = datagram::answer(bytes, now) {
                if let Err(e) = socket.try_send_to(&reply, from) {
                    tracing::debug!(%from, "datagram answer: {e}");
                }
            }
        }
        if batch.is_empty() {
            continue;
        }
        let now = unix_now();
        {
            let mut table = shared.table();
            for (token, from, m) in batch.drain(..) {
                if let Some((id, Action::Reply(r) | Action::Stop(r))) =
                    table.handle_datagram(&tokens[token], from, m, now)
                {
                    replies.push((id, r));
                }
            }
        }
        if !replies.is_empty() {
            let queues = shared.replies.lock().unwrap_or_else(|e| e.into_inner());
            for (id, r) in replies.drain(..) {
                // Never waited on: a full queue loses the answer, not time.
                if let Some(q) = queues.get(&id) {
                    let _ = q.try_send(r);
                }
            }
        }
    }
}

/// Makes the server's UDP port the sender to a multicast group: out of the
/// interface of its address, looped back to this host's members, one hop
/// (a venue's network, not past its router); returns the id the group's
/// envelopes carry, fresh for this server.
pub(super) fn open_group(socket: &tokio::net::UdpSocket) -> std::io::Result<Arc<str>> {
    let std::net::SocketAddr::V4(local) = socket.local_addr()? else {
        return Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "the group is IPv4, and the server listens on IPv6",
        ));
    };
    let sock = socket2::SockRef::from(socket);
    sock.set_multicast_if_v4(local.ip())?;
    sock.set_multicast_loop_v4(true)?;
    sock.set_multicast_ttl_v4(1)?;
    let id = crate::protocol::auth::fresh_nonce().map_err(|e| std::io::Error::other(e.to_string()))?;
    Ok(id.into())
}

/// One datagram of `body` (the mean and what rides with it) to each
/// receiver, in an envelope with its token, and one to the multicast group
/// (where there is one), in an envelope with its id;
/// [`crate::udp_batch::PER_CALL`] to a system call and none waited on: a
/// full buffer loses that robot this tick's mean, as a slow connection
/// skips to the newest.
pub(super) async fn send_means(
    socket: &tokio::net::UdpSocket,
    receivers: &[(u64, std::net::SocketAddr, Arc<str>)],
    group: Option<&(std::net::SocketAddrV4, Arc<str>)>,
    body: &[u8],
    outbox: &mut crate::udp_batch::Outbox,
) {
    outbox.clear();
    // The group's first: it stands for every robot that listens to it.
    if let Some((group, id)) = group {
        outbox.push((*group).into(), |b| crate::protocol::datagram::seal(id, body, b));
    }
    for (_, to, token) in receivers {
        outbox.push(*to, |b| crate::protocol::datagram::seal(token, body, b));
    }
    let sent = outbox.send(socket).await;
    if sent.lost > 0 {
        tracing::trace!(lost = sent.lost, "datagram means the kernel did not take");
    }
}
