//! SocketCAN transport (`vcan0`, `can0`) with the `socketcan` crate: a raw
//! socket in non-blocking mode, error frames enabled, and reconnection when the
//! interface goes down or disappears.
//!
//! Two kinds of socket, chosen when the bus is opened: [`SocketCanBus::open`]
//! a classic one (classic frames only, as the node's own DBC needs), and
//! [`SocketCanBus::open_fd`] one in CAN FD mode (`CAN_RAW_FD_FRAMES`), which
//! receives and sends classic and FD frames alike, for a map with FD
//! messages. Both carry standard and extended ids (the kernel's EFF flag).
//! An FD frame handed to a classic bus is refused with `EINVAL`, the errno
//! the kernel gives for an FD-sized write to a classic socket.
//!
//! Every data frame read is counted (`rx_frames`) and handed on, whatever
//! its id or kind: which are the node's is the codec's to say, and the node
//! counts the rest as unknown ids. (While frames were classic-only this
//! layer dropped extended-id frames unseen.) Remote frames are skipped;
//! error frames are counted, bus-off reports among them, on either kind of
//! socket.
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
use std::os::fd::{AsRawFd, RawFd};

use socketcan::id::FdFlags;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, CanFrame as SocketFrame, CanSocket,
    EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId,
};

use super::bus::{Bus, BusCounters, TxError};
use super::frame::CanId;
use super::CanFrame;

/// A SocketCAN bus.
#[derive(Debug)]
pub struct SocketCanBus {
    iface: String,
    /// Open an FD-mode socket (and reopen one after an outage).
    fd_mode: bool,
    socket: Option<RawSocket>,
    counters: BusCounters,
    /// Drops counted by sockets closed before this one (a reconnect starts at 0).
    dropped_before: u64,
    retry_every: std::time::Duration,
    last_retry: std::time::Instant,
}

/// The open socket, of the kind the bus was opened for.
#[derive(Debug)]
enum RawSocket {
    /// Classic frames only.
    Classic(CanSocket),
    /// `CAN_RAW_FD_FRAMES`: classic and FD frames.
    Fd(CanFdSocket),
}

/// One read, whichever kind of socket made it.
enum Received {
    /// A data frame; `None` if it could not be made a [`CanFrame`] (it
    /// cannot happen with the kernel's frames, but stays total).
    Data(Option<CanFrame>),
    /// A remote frame: not for us.
    Remote,
    /// An error frame's error bits.
    Error(u32),
}

impl RawSocket {
    fn raw_fd(&self) -> RawFd {
        match self {
            RawSocket::Classic(s) => s.as_raw_fd(),
            RawSocket::Fd(s) => s.as_raw_fd(),
        }
    }

    fn read(&self) -> io::Result<Received> {
        Ok(match self {
            RawSocket::Classic(s) => match s.read_frame()? {
                SocketFrame::Data(f) => Received::Data(from_classic(&f)),
                SocketFrame::Remote(_) => Received::Remote,
                SocketFrame::Error(e) => Received::Error(e.error_bits()),
            },
            RawSocket::Fd(s) => match s.read_frame()? {
                CanAnyFrame::Normal(f) => Received::Data(from_classic(&f)),
                CanAnyFrame::Fd(f) => Received::Data(from_fd(&f)),
                CanAnyFrame::Remote(_) => Received::Remote,
                CanAnyFrame::Error(e) => Received::Error(e.error_bits()),
            },
        })
    }
}

fn our_id(id: Id) -> CanId {
    match id {
        Id::Standard(id) => CanId::Standard(id.as_raw()),
        Id::Extended(id) => CanId::Extended(id.as_raw()),
    }
}

fn their_id(id: CanId) -> Option<Id> {
    match id {
        CanId::Standard(id) => StandardId::new(id).map(Id::Standard),
        CanId::Extended(id) => ExtendedId::new(id).map(Id::Extended),
    }
}

fn from_classic(f: &CanDataFrame) -> Option<CanFrame> {
    CanFrame::new_classic(our_id(f.id()), f.data()).ok()
}

fn from_fd(f: &CanFdFrame) -> Option<CanFrame> {
    // The crate pads a received FD payload to an FD length, so this holds.
    CanFrame::new_fd(our_id(f.id()), f.data(), f.is_brs())
        .ok()
        .map(|c| c.with_esi(f.is_esi()))
}

/// The size of a `canfd_frame`: the MTU of an interface that carries CAN FD.
const CANFD_MTU: u32 = 72;

/// The interface's MTU from sysfs, or `None` if it cannot be read (then the
/// kernel has the last word, at send).
fn interface_mtu(iface: &str) -> Option<u32> {
    let path = std::path::Path::new("/sys/class/net")
        .join(iface)
        .join("mtu");
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// Receive buffer asked for, bytes. A reader descheduled for a while (a loaded
/// machine, a TCG guest) must not lose frames: vcan and the CAN core drop
/// silently when a socket's buffer is full.
const RCVBUF_BYTES: libc::c_int = 1 << 20;

fn open(iface: &str, fd_mode: bool) -> io::Result<RawSocket> {
    let s = if fd_mode {
        let s = CanFdSocket::open(iface)?;
        configure(&s)?;
        RawSocket::Fd(s)
    } else {
        let s = CanSocket::open(iface)?;
        configure(&s)?;
        RawSocket::Classic(s)
    };
    Ok(s)
}

/// Non-blocking, every error frame, a large receive buffer.
fn configure<S: Socket + SocketOptions + AsRawFd>(s: &S) -> io::Result<()> {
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
    Ok(())
}

/// The socket's count of frames the kernel dropped because its receive
/// buffer was full (`SO_MEMINFO`'s `SK_MEMINFO_DROPS`), or `None` if the
/// kernel does not say.
fn kernel_drops(fd: RawFd) -> Option<u32> {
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
    /// Opens `iface` for classic frames (standard and extended ids); fails at
    /// once if the interface does not exist (a clear start-up error).
    pub fn open(iface: &str) -> io::Result<Self> {
        Self::open_as(iface, false)
    }

    /// Opens `iface` in CAN FD mode: classic and FD frames, standard and
    /// extended ids, for a map with FD messages. Fails at once if the
    /// interface does not exist, or says it cannot carry FD frames (an MTU
    /// below `CANFD_MTU`, 72: `ip link set <iface> mtu 72`), where the kernel
    /// would otherwise refuse every FD frame at send with `EINVAL`.
    pub fn open_fd(iface: &str) -> io::Result<Self> {
        // At start-up only: a reopen after an outage finds the same device.
        if let Some(mtu) = interface_mtu(iface) {
            if mtu < CANFD_MTU {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!(
                        "{iface} has MTU {mtu}: a classic CAN interface, no CAN FD \
                         (`ip link set {iface} mtu 72`)"
                    ),
                ));
            }
        }
        Self::open_as(iface, true)
    }

    fn open_as(iface: &str, fd_mode: bool) -> io::Result<Self> {
        Ok(Self {
            iface: iface.to_owned(),
            fd_mode,
            socket: Some(open(iface, fd_mode)?),
            counters: BusCounters::default(),
            dropped_before: 0,
            retry_every: std::time::Duration::from_millis(100),
            last_retry: std::time::Instant::now(),
        })
    }

    /// Whether this bus carries CAN FD frames ([`SocketCanBus::open_fd`]).
    pub const fn is_fd(&self) -> bool {
        self.fd_mode
    }

    /// Brings `rx_dropped` up to the socket's own count.
    fn note_drops(&mut self, fd: RawFd) {
        if let Some(d) = kernel_drops(fd) {
            self.counters.rx_dropped = self.dropped_before + u64::from(d);
        }
    }

    fn went_down(&mut self) {
        if let Some(s) = self.socket.take() {
            self.note_drops(s.raw_fd());
            // A reopened socket counts from 0 again.
            self.dropped_before = self.counters.rx_dropped;
            self.counters.interface_down += 1;
            self.last_retry = std::time::Instant::now();
        }
    }
}

/// The socketcan frame for `frame` on a socket of this kind, or `None` if
/// that socket cannot carry it (an FD frame on a classic socket).
enum Outgoing {
    Classic(CanDataFrame),
    Fd(CanFdFrame),
}

fn outgoing(frame: &CanFrame, fd_socket: bool) -> Option<Outgoing> {
    let id = their_id(frame.can_id())?;
    if !frame.is_fd() {
        return CanDataFrame::new(id, frame.data()).map(Outgoing::Classic);
    }
    if !fd_socket {
        return None;
    }
    let mut flags = FdFlags::empty();
    flags.set(FdFlags::BRS, frame.is_brs());
    flags.set(FdFlags::ESI, frame.is_esi());
    CanFdFrame::with_flags(id, frame.data(), flags).map(Outgoing::Fd)
}

impl Bus for SocketCanBus {
    fn recv(&mut self) -> Option<CanFrame> {
        let Some(s) = self.socket.as_ref() else {
            if self.last_retry.elapsed() >= self.retry_every {
                self.last_retry = std::time::Instant::now();
                if let Ok(s) = open(&self.iface, self.fd_mode) {
                    self.socket = Some(s);
                    self.counters.reconnects += 1;
                }
            }
            return None;
        };
        loop {
            match s.read() {
                // Every data frame, of any id or kind: which are ours is
                // the node's to say (it counts the others as unknown ids).
                Ok(Received::Data(f)) => {
                    self.counters.rx_frames += 1;
                    if let Some(frame) = f {
                        return Some(frame);
                    }
                }
                Ok(Received::Remote) => continue,
                Ok(Received::Error(bits)) => {
                    self.counters.error_frames += 1;
                    if bits & libc::CAN_ERR_BUSOFF != 0 {
                        self.counters.bus_off += 1;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    // Empty: every drop so far is in the socket's count (one
                    // getsockopt per wake-up that emptied the socket).
                    let fd = s.raw_fd();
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
        let Some(out) = outgoing(frame, matches!(s, RawSocket::Fd(_))) else {
            self.counters.tx_errors += 1;
            return Err(TxError::Other(libc::EINVAL));
        };
        let sent = match (s, &out) {
            (RawSocket::Classic(s), Outgoing::Classic(f)) => s.write_frame(f),
            (RawSocket::Fd(s), Outgoing::Classic(f)) => s.write_frame(f),
            (RawSocket::Fd(s), Outgoing::Fd(f)) => s.write_frame(f),
            // `outgoing` makes no FD frame for a classic socket.
            (RawSocket::Classic(_), Outgoing::Fd(_)) => {
                Err(io::Error::from_raw_os_error(libc::EINVAL))
            }
        };
        match sent {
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

#[cfg(test)]
mod tests {
    //! The conversions to and from the `socketcan` crate's frames, which need
    //! no kernel (this project's kernels have no AF_CAN; the vcan suite runs
    //! the sockets themselves in a guest).
    use super::*;
    use socketcan::Frame as _;

    fn frames() -> Vec<CanFrame> {
        let data: Vec<u8> = (0..64).collect();
        vec![
            CanFrame::new(0x123, &data[..4]).unwrap(),
            CanFrame::new(0x7FF, &[]).unwrap(),
            CanFrame::new_extended(0x123, &data[..8]).unwrap(),
            CanFrame::new_extended(0x1FFF_FFFF, &data[..1]).unwrap(),
            CanFrame::new_fd(CanId::Standard(0x100), &data[..12], false).unwrap(),
            CanFrame::new_fd(CanId::Standard(0x100), &data[..3], true).unwrap(),
            CanFrame::new_fd(CanId::Extended(0x18DA_F110), &data, true)
                .unwrap()
                .with_esi(true),
            CanFrame::new_fd(CanId::Extended(0), &[], false).unwrap(),
        ]
    }

    /// What a read of `out` gives back.
    fn back(out: &Outgoing) -> Option<CanFrame> {
        match out {
            Outgoing::Classic(f) => from_classic(f),
            Outgoing::Fd(f) => from_fd(f),
        }
    }

    #[test]
    fn frames_convert_to_socketcan_and_back_unchanged() {
        for f in frames() {
            let out = outgoing(&f, true).unwrap();
            assert_eq!(back(&out), Some(f), "{f}");
            match &out {
                Outgoing::Classic(s) => {
                    assert!(!f.is_fd());
                    assert_eq!(s.is_extended(), f.is_extended(), "{f}");
                    assert_eq!(s.raw_id(), f.id(), "{f}");
                }
                Outgoing::Fd(s) => {
                    assert!(f.is_fd());
                    assert_eq!(s.is_extended(), f.is_extended(), "{f}");
                    // The kernel's EFF flag in the id word for a 29-bit id.
                    let eff = s.id_word() & libc::CAN_EFF_FLAG != 0;
                    assert_eq!(eff, f.is_extended(), "{f}");
                    assert_eq!((s.is_brs(), s.is_esi()), (f.is_brs(), f.is_esi()), "{f}");
                    assert_eq!(s.data(), f.data(), "{f}");
                }
            }
        }
    }

    #[test]
    fn a_classic_socket_takes_classic_frames_of_either_id_and_no_fd_frame() {
        for f in frames() {
            match outgoing(&f, false) {
                Some(out) => {
                    assert!(!f.is_fd(), "{f}");
                    assert_eq!(back(&out), Some(f));
                }
                None => assert!(f.is_fd(), "{f}"),
            }
        }
    }

    #[test]
    fn a_received_fd_frame_keeps_its_flags_and_length() {
        let id = ExtendedId::new(0x0CF0_0400).unwrap();
        let data = [0xA5; 20];
        let s = CanFdFrame::with_flags(id, &data, FdFlags::BRS | FdFlags::ESI).unwrap();
        let f = from_fd(&s).unwrap();
        assert_eq!(f.can_id(), CanId::Extended(0x0CF0_0400));
        assert!(f.is_fd() && f.is_brs() && f.is_esi());
        assert_eq!(f.data(), &data[..]);
        assert_eq!(f.to_string(), format!("0CF00400##3{}", "A5".repeat(20)));
    }
}
