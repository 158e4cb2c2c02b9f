//! SocketCAN transport (`vcan0`, `can0`) with the `socketcan` crate: a raw
//! socket in non-blocking mode, error frames enabled, and reconnection when the
//! interface goes down or disappears.
//!
//! Reads and writes never wait. `ENOBUFS`/`EAGAIN` on send (the kernel's
//! transmit queue is full) drops the frame and counts it. `ENETDOWN`/`ENODEV`
//! closes the socket and counts an interface-down event; while down,
//! [`Bus::recv`] tries to reopen every 100 ms of wall-clock time (a socket and
//! a bind: two syscalls, not a wait; the time check is the vDSO clock), so the
//! node keeps simulating and comes back by itself when the interface does.
//!
//! Frames the kernel drops because the socket's receive buffer is full are
//! counted too (`rx_dropped`): the socket's own drop count (`SO_MEMINFO`),
//! read whenever a read finds the socket empty and before a socket is
//! closed, so the count is exact at every wake-up that emptied the socket.

use std::io;

use socketcan::{CanFrame as SocketFrame, EmbeddedFrame, Socket, SocketOptions, StandardId};

use super::bus::{Bus, BusCounters, TxError};
use super::CanFrame;

/// A SocketCAN bus.
#[derive(Debug)]
pub struct SocketCanBus {
    iface: String,
    socket: Option<socketcan::CanSocket>,
    counters: BusCounters,
    /// Drops counted by sockets closed before this one (a reconnect starts at 0).
    dropped_before: u64,
    retry_every: std::time::Duration,
    last_retry: std::time::Instant,
}

/// Receive buffer asked for, bytes. A reader descheduled for a while (a loaded
/// machine, a TCG guest) must not lose frames: vcan and the CAN core drop
/// silently when a socket's buffer is full.
const RCVBUF_BYTES: libc::c_int = 1 << 20;

fn open(iface: &str) -> io::Result<socketcan::CanSocket> {
    use std::os::fd::AsRawFd as _;
    let s = socketcan::CanSocket::open(iface)?;
    s.set_nonblocking(true)?;
    s.set_error_filter_accept_all()?;
    let fd = s.as_raw_fd();
    let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    let v: *const libc::c_void = (&RCVBUF_BYTES as *const libc::c_int).cast();
    // SAFETY: `fd` is the open socket, `v` points at a c_int of length `len`.
    // FORCE (root or CAP_NET_ADMIN) passes rmem_max; otherwise the plain call is capped by it.
    unsafe {
        if libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, v, len) != 0 {
            libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, v, len);
        }
    }
    Ok(s)
}

/// The socket's count of frames the kernel dropped because its receive
/// buffer was full (`SO_MEMINFO`'s `SK_MEMINFO_DROPS`), or `None` if the
/// kernel does not say.
fn kernel_drops(fd: std::os::fd::RawFd) -> Option<u32> {
    let mut info = [0u32; libc::SK_MEMINFO_DROPS as usize + 1];
    let mut len = std::mem::size_of_val(&info) as libc::socklen_t;
    // SAFETY: `info` is a writable buffer of `len` bytes; the kernel writes
    // at most that many.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_MEMINFO,
            info.as_mut_ptr().cast(),
            &mut len,
        )
    };
    let needed = (libc::SK_MEMINFO_DROPS as usize + 1) * std::mem::size_of::<u32>();
    (rc == 0 && len as usize >= needed).then_some(info[libc::SK_MEMINFO_DROPS as usize])
}

fn is_down(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO)
    )
}

impl SocketCanBus {
    /// Opens `iface`; fails at once if the interface does not exist (a clear start-up error).
    pub fn open(iface: &str) -> io::Result<Self> {
        Ok(Self {
            iface: iface.to_owned(),
            socket: Some(open(iface)?),
            counters: BusCounters::default(),
            dropped_before: 0,
            retry_every: std::time::Duration::from_millis(100),
            last_retry: std::time::Instant::now(),
        })
    }

    /// Brings `rx_dropped` up to the socket's own count.
    fn note_drops(&mut self, fd: std::os::fd::RawFd) {
        if let Some(d) = kernel_drops(fd) {
            self.counters.rx_dropped = self.dropped_before + u64::from(d);
        }
    }

    fn went_down(&mut self) {
        if let Some(s) = self.socket.take() {
            use std::os::fd::AsRawFd as _;
            self.note_drops(s.as_raw_fd());
            // A reopened socket counts from 0 again.
            self.dropped_before = self.counters.rx_dropped;
            self.counters.interface_down += 1;
            self.last_retry = std::time::Instant::now();
        }
    }
}

impl Bus for SocketCanBus {
    fn recv(&mut self) -> Option<CanFrame> {
        let Some(s) = self.socket.as_ref() else {
            if self.last_retry.elapsed() >= self.retry_every {
                self.last_retry = std::time::Instant::now();
                if let Ok(s) = open(&self.iface) {
                    self.socket = Some(s);
                    self.counters.reconnects += 1;
                }
            }
            return None;
        };
        loop {
            match s.read_frame() {
                Ok(SocketFrame::Data(f)) => {
                    let id = match f.id() {
                        socketcan::Id::Standard(id) => id.as_raw(),
                        // The node's messages are all 11-bit: others are not for us.
                        socketcan::Id::Extended(_) => continue,
                    };
                    self.counters.rx_frames += 1;
                    if let Ok(frame) = CanFrame::new(id, f.data()) {
                        return Some(frame);
                    }
                }
                Ok(SocketFrame::Remote(_)) => continue,
                Ok(SocketFrame::Error(e)) => {
                    self.counters.error_frames += 1;
                    if e.error_bits() & libc::CAN_ERR_BUSOFF != 0 {
                        self.counters.bus_off += 1;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    // Empty: every drop so far is in the socket's count (one
                    // getsockopt per wake-up that emptied the socket).
                    use std::os::fd::AsRawFd as _;
                    let fd = s.as_raw_fd();
                    self.note_drops(fd);
                    return None;
                }
                Err(e) if is_down(&e) => {
                    self.went_down();
                    return None;
                }
                Err(_) => return None,
            }
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        let Some(s) = self.socket.as_ref() else {
            self.counters.tx_errors += 1;
            return Err(TxError::Down);
        };
        // Classic standard-id frames only, as before (FD and extended ids: next).
        let Some(id) = frame
            .standard_id()
            .filter(|_| !frame.is_fd())
            .and_then(StandardId::new)
        else {
            self.counters.tx_errors += 1;
            return Err(TxError::Other(libc::EINVAL));
        };
        let Some(f) = socketcan::CanDataFrame::new(id, frame.data()) else {
            self.counters.tx_errors += 1;
            return Err(TxError::Other(libc::EINVAL));
        };
        match s.write_frame(&f) {
            Ok(()) => {
                self.counters.tx_frames += 1;
                Ok(())
            }
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock
                    || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                self.counters.tx_queue_full += 1;
                Err(TxError::QueueFull)
            }
            Err(e) if is_down(&e) => {
                self.counters.tx_errors += 1;
                self.went_down();
                Err(TxError::Down)
            }
            Err(e) => {
                self.counters.tx_errors += 1;
                Err(TxError::Other(e.raw_os_error().unwrap_or(0)))
            }
        }
    }

    fn counters(&self) -> BusCounters {
        self.counters
    }

    fn name(&self) -> &str {
        &self.iface
    }
}
