//! Many datagrams to a system call: Linux's `sendmmsg` and `recvmmsg`
//! behind a safe interface (one datagram a call elsewhere), for the quorum
//! server's datagram transport and the load generator's robots.
//!
//! A server that sends each of 5 000 robots its mean 50 times a second
//! makes 250 000 sends a second; one call each costs the kernel's entry
//! and exit 250 000 times over. [`Outbox`] hands the kernel up to
//! [`PER_CALL`] datagrams, each to its own address, in one call;
//! [`Inbox`] reads up to its number of slots in one.
//!
//! The unsafe code is here and only here: the headers the kernel reads are
//! built in one function from buffers that outlive the call, and the
//! addresses it writes are read back by their family.

use std::io;
use std::net::SocketAddr;
use std::ops::Range;

use tokio::net::UdpSocket;

/// Datagrams handed to the kernel in one call at most (Linux takes 1 024).
pub const PER_CALL: usize = 256;

/// How many of an [`Outbox`]'s datagrams the kernel took, and how many it
/// refused (a full buffer, an address it cannot reach): each refused one is
/// lost, and the rest still go.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    pub sent: usize,
    pub lost: usize,
}

/// Datagrams to send, each to its own address, written end to end into one
/// buffer (cleared and refilled, never reallocated once it has grown).
#[derive(Debug, Default)]
pub struct Outbox {
    bytes: Vec<u8>,
    items: Vec<(Range<usize>, SocketAddr)>,
}

impl Outbox {
    /// Empties it, keeping its buffers.
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.items.clear();
    }

    /// Adds one datagram to `to`, its bytes whatever `write` appends.
    pub fn push(&mut self, to: SocketAddr, write: impl FnOnce(&mut Vec<u8>)) {
        let at = self.bytes.len();
        write(&mut self.bytes);
        self.items.push((at..self.bytes.len(), to));
    }

    /// Datagrams held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Sends every datagram without waiting on the socket, [`PER_CALL`] to
    /// a call, and lets other tasks run between calls. Those tried while
    /// the socket is not writable (its buffer full, or a new socket the
    /// reactor has not yet seen writable) are lost.
    pub async fn send(&self, socket: &UdpSocket) -> Sent {
        let mut out = Sent::default();
        let mut next = 0;
        while next < self.items.len() {
            let end = (next + PER_CALL).min(self.items.len());
            match send_some(socket, &self.bytes, &self.items[next..end]) {
                Ok(n) if n > 0 => {
                    out.sent += n;
                    next += n;
                }
                Ok(_) | Err(_) => {
                    // The kernel took none: this one is lost, the next is
                    // tried (a full buffer may have room again).
                    out.lost += 1;
                    next += 1;
                }
            }
            if next < self.items.len() {
                tokio::task::yield_now().await;
            }
        }
        out
    }
}

/// Datagrams received, each in a slot of its own of one buffer.
#[derive(Debug)]
pub struct Inbox {
    bytes: Vec<u8>,
    slot_len: usize,
    got: Vec<(usize, SocketAddr)>,
}

impl Inbox {
    /// Room for `slots` datagrams of `slot_len` bytes each: a longer one is
    /// cut to `slot_len` (so a slot one byte longer than the longest
    /// datagram taken tells the too long ones apart).
    pub fn new(slots: usize, slot_len: usize) -> Self {
        let slots = slots.max(1);
        let slot_len = slot_len.max(1);
        Self {
            bytes: vec![0; slots * slot_len],
            slot_len,
            got: Vec::with_capacity(slots),
        }
    }

    /// Reads what has arrived, as many as it has slots, without waiting:
    /// how many it read, or `WouldBlock` when none had. What it read
    /// before replaces what it held.
    pub fn recv(&mut self, socket: &UdpSocket) -> io::Result<usize> {
        self.got.clear();
        recv_some(socket, &mut self.bytes, self.slot_len, &mut self.got)?;
        Ok(self.got.len())
    }

    /// The datagrams the last [`Inbox::recv`] read, in their order of
    /// arrival, each with its sender.
    pub fn datagrams(&self) -> impl Iterator<Item = (&[u8], SocketAddr)> + '_ {
        self.got.iter().enumerate().map(|(k, &(len, from))| {
            let at = k * self.slot_len;
            (&self.bytes[at..at + len], from)
        })
    }
}

#[cfg(target_os = "linux")]
mod sys {
    use std::io;
    use std::mem::{size_of, zeroed};
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
    use std::ops::Range;
    use std::os::fd::AsRawFd;

    use tokio::io::Interest;
    use tokio::net::UdpSocket;

    /// `a` as the kernel's socket address, and its length.
    fn raw_address(a: &SocketAddr) -> (libc::sockaddr_storage, libc::socklen_t) {
        // SAFETY: sockaddr_storage is plain integers; all zeroes is a valid
        // (empty) value of it.
        let mut storage: libc::sockaddr_storage = unsafe { zeroed() };
        let len = match a {
            SocketAddr::V4(a) => {
                // SAFETY: as above, for sockaddr_in.
                let mut sin: libc::sockaddr_in = unsafe { zeroed() };
                sin.sin_family = libc::AF_INET as libc::sa_family_t;
                sin.sin_port = a.port().to_be();
                sin.sin_addr = libc::in_addr {
                    s_addr: u32::from_ne_bytes(a.ip().octets()),
                };
                // SAFETY: sockaddr_storage is at least as large and as
                // aligned as every socket address, sockaddr_in included.
                unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin) };
                size_of::<libc::sockaddr_in>()
            }
            SocketAddr::V6(a) => {
                // SAFETY: as above, for sockaddr_in6.
                let mut sin6: libc::sockaddr_in6 = unsafe { zeroed() };
                sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
                sin6.sin6_port = a.port().to_be();
                sin6.sin6_flowinfo = a.flowinfo();
                sin6.sin6_addr = libc::in6_addr {
                    s6_addr: a.ip().octets(),
                };
                sin6.sin6_scope_id = a.scope_id();
                // SAFETY: as above.
                unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin6) };
                size_of::<libc::sockaddr_in6>()
            }
        };
        (storage, len as libc::socklen_t)
    }

    /// The address the kernel wrote, read by its family; `None` for a
    /// family that is neither IPv4 nor IPv6.
    fn socket_address(s: &libc::sockaddr_storage) -> Option<SocketAddr> {
        match i32::from(s.ss_family) {
            libc::AF_INET => {
                // SAFETY: the family says the storage holds a sockaddr_in,
                // and the storage is large and aligned enough for it.
                let sin: &libc::sockaddr_in = unsafe { &*(s as *const libc::sockaddr_storage).cast() };
                let ip = Ipv4Addr::from(sin.sin_addr.s_addr.to_ne_bytes());
                Some(SocketAddrV4::new(ip, u16::from_be(sin.sin_port)).into())
            }
            libc::AF_INET6 => {
                // SAFETY: as above, for sockaddr_in6.
                let sin6: &libc::sockaddr_in6 = unsafe { &*(s as *const libc::sockaddr_storage).cast() };
                let ip = Ipv6Addr::from(sin6.sin6_addr.s6_addr);
                Some(SocketAddrV6::new(ip, u16::from_be(sin6.sin6_port), sin6.sin6_flowinfo, sin6.sin6_scope_id).into())
            }
            _ => None,
        }
    }

    /// One `sendmmsg` of `items` (ranges of `bytes`, each to its address):
    /// how many the kernel took from the first on.
    pub(super) fn send_some(
        socket: &UdpSocket,
        bytes: &[u8],
        items: &[(Range<usize>, SocketAddr)],
    ) -> io::Result<usize> {
        let mut addresses: Vec<(libc::sockaddr_storage, libc::socklen_t)> =
            items.iter().map(|(_, a)| raw_address(a)).collect();
        let mut iovecs: Vec<libc::iovec> = items
            .iter()
            .map(|(r, _)| libc::iovec {
                // The kernel only reads through it (sendmmsg).
                iov_base: bytes[r.clone()].as_ptr() as *mut libc::c_void,
                iov_len: r.len(),
            })
            .collect();
        let mut headers: Vec<libc::mmsghdr> = addresses
            .iter_mut()
            .zip(iovecs.iter_mut())
            .map(|((address, len), iov)| {
                // SAFETY: mmsghdr is integers and pointers; zeroes are a
                // valid value (no control data, no flags).
                let mut h: libc::mmsghdr = unsafe { zeroed() };
                h.msg_hdr.msg_name = (address as *mut libc::sockaddr_storage).cast();
                h.msg_hdr.msg_namelen = *len;
                h.msg_hdr.msg_iov = iov;
                h.msg_hdr.msg_iovlen = 1;
                h
            })
            .collect();
        let count = headers.len() as libc::c_uint;
        socket.try_io(Interest::WRITABLE, || {
            // SAFETY: every header points into `addresses`, `iovecs` and
            // `bytes`, which outlive the call and are not moved during it;
            // `count` is the headers' number.
            let n = unsafe { libc::sendmmsg(socket.as_raw_fd(), headers.as_mut_ptr(), count, libc::MSG_DONTWAIT) };
            if n < 0 {
                Err(io::Error::last_os_error())
            } else {
                Ok(n as usize)
            }
        })
    }

    /// One `recvmmsg` into the slots of `bytes` (`slot_len` each): each
    /// datagram's length and sender pushed onto `got`.
    pub(super) fn recv_some(
        socket: &UdpSocket,
        bytes: &mut [u8],
        slot_len: usize,
        got: &mut Vec<(usize, SocketAddr)>,
    ) -> io::Result<()> {
        let slots = bytes.len() / slot_len;
        // SAFETY: plain integers, as in raw_address.
        let mut addresses: Vec<libc::sockaddr_storage> = (0..slots).map(|_| unsafe { zeroed() }).collect();
        let mut iovecs: Vec<libc::iovec> = bytes
            .chunks_exact_mut(slot_len)
            .map(|slot| libc::iovec {
                iov_base: slot.as_mut_ptr().cast(),
                iov_len: slot.len(),
            })
            .collect();
        let mut headers: Vec<libc::mmsghdr> = addresses
            .iter_mut()
            .zip(iovecs.iter_mut())
            .map(|(address, iov)| {
                // SAFETY: as in send_some.
                let mut h: libc::mmsghdr = unsafe { zeroed() };
                h.msg_hdr.msg_name = (address as *mut libc::sockaddr_storage).cast();
                h.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
                h.msg_hdr.msg_iov = iov;
                h.msg_hdr.msg_iovlen = 1;
                h
            })
            .collect();
        let count = headers.len() as libc::c_uint;
        let n = socket.try_io(Interest::READABLE, || {
            // SAFETY: every header points into `addresses`, `iovecs` and
            // `bytes` (each slot its own part), which outlive the call;
            // `count` is the headers' number; no timeout.
            let n = unsafe {
                libc::recvmmsg(
                    socket.as_raw_fd(),
                    headers.as_mut_ptr(),
                    count,
                    libc::MSG_DONTWAIT,
                    std::ptr::null_mut(),
                )
            };
            if n < 0 {
                Err(io::Error::last_os_error())
            } else {
                Ok(n as usize)
            }
        })?;
        for (h, address) in headers.iter().zip(&addresses).take(n) {
            // A datagram cut to its slot says so by filling it.
            let len = (h.msg_len as usize).min(slot_len);
            if let Some(from) = socket_address(address) {
                got.push((len, from));
            }
        }
        Ok(())
    }
}

#[cfg(target_os = "linux")]
use sys::{recv_some, send_some};

/// One datagram a call where there is no `sendmmsg`.
#[cfg(not(target_os = "linux"))]
fn send_some(socket: &UdpSocket, bytes: &[u8], items: &[(Range<usize>, SocketAddr)]) -> io::Result<usize> {
    match items.first() {
        Some((r, to)) => socket.try_send_to(&bytes[r.clone()], *to).map(|_| 1),
        None => Ok(0),
    }
}

/// One datagram a call where there is no `recvmmsg`.
#[cfg(not(target_os = "linux"))]
fn recv_some(
    socket: &UdpSocket,
    bytes: &mut [u8],
    slot_len: usize,
    got: &mut Vec<(usize, SocketAddr)>,
) -> io::Result<()> {
    let (n, from) = socket.try_recv_from(&mut bytes[..slot_len])?;
    got.push((n, from));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn runtime() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("a runtime")
    }

    #[test]
    fn an_outbox_s_datagrams_each_reach_their_own_address_intact() {
        runtime().block_on(async {
            let sender = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
            let mut receivers = Vec::new();
            for _ in 0..3 {
                receivers.push(UdpSocket::bind("127.0.0.1:0").await.expect("a socket"));
            }
            // More than one call's worth, to three addresses in turn, each
            // datagram of its own length.
            let total = PER_CALL + 44;
            let mut out = Outbox::default();
            for k in 0..total {
                let to = receivers[k % 3].local_addr().expect("an address");
                out.push(to, |b| b.extend(format!("datagram {k}:{}", "x".repeat(k % 17)).bytes()));
            }
            assert_eq!(out.len(), total);
            // A new socket is writable once the reactor has seen it so.
            sender.writable().await.expect("writable");
            assert_eq!(out.send(&sender).await, Sent { sent: total, lost: 0 });
            let from = sender.local_addr().expect("an address");
            for (r, receiver) in receivers.iter().enumerate() {
                let mut inbox = Inbox::new(64, 64);
                let mut got = Vec::new();
                let due = (0..total).filter(|k| k % 3 == r).count();
                while got.len() < due {
                    receiver.readable().await.expect("readable");
                    match inbox.recv(receiver) {
                        Ok(_) => got.extend(inbox.datagrams().map(|(b, a)| (b.to_vec(), a))),
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                        Err(e) => panic!("{e}"),
                    }
                }
                for (j, (bytes, sender_address)) in got.iter().enumerate() {
                    let k = r + 3 * j;
                    assert_eq!(bytes, format!("datagram {k}:{}", "x".repeat(k % 17)).as_bytes());
                    assert_eq!(*sender_address, from);
                }
            }
        });
    }

    #[test]
    fn a_datagram_longer_than_a_slot_fills_it_and_no_more() {
        runtime().block_on(async {
            let a = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
            let b = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
            let to = b.local_addr().expect("an address");
            a.send_to(&[7u8; 100], to).await.expect("sent");
            a.send_to(&[9u8; 5], to).await.expect("sent");
            let mut inbox = Inbox::new(4, 11);
            let mut got = Vec::new();
            while got.len() < 2 {
                b.readable().await.expect("readable");
                if let Ok(n) = inbox.recv(&b) {
                    assert!(n <= 2);
                    got.extend(inbox.datagrams().map(|(b, _)| b.to_vec()));
                }
            }
            assert_eq!(got, vec![vec![7u8; 11], vec![9u8; 5]]);
            assert_eq!(inbox.recv(&b).map_err(|e| e.kind()), Err(io::ErrorKind::WouldBlock));
        });
    }

    #[test]
    fn an_unreachable_datagram_is_lost_and_the_rest_still_go() {
        runtime().block_on(async {
            let sender = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
            let receiver = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
            let to = receiver.local_addr().expect("an address");
            let mut out = Outbox::default();
            out.push(to, |b| b.extend_from_slice(b"first"));
            // An IPv6 address from an IPv4 socket: refused by the kernel.
            out.push("[::1]:9".parse().expect("an address"), |b| b.extend_from_slice(b"lost"));
            out.push(to, |b| b.extend_from_slice(b"third"));
            // A new socket is writable once the reactor has seen it so.
            sender.writable().await.expect("writable");
            assert_eq!(out.send(&sender).await, Sent { sent: 2, lost: 1 });
            let mut inbox = Inbox::new(4, 16);
            let mut got = Vec::new();
            while got.len() < 2 {
                receiver.readable().await.expect("readable");
                if inbox.recv(&receiver).is_ok() {
                    got.extend(inbox.datagrams().map(|(b, _)| b.to_vec()));
                }
            }
            assert_eq!(got, vec![b"first".to_vec(), b"third".to_vec()]);
        });
    }
}
