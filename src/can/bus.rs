//! The bus the executive talks to: non-blocking receive and send of
//! [`CanFrame`]s (classic or CAN FD, standard or extended ids, carried as
//! they are), with counted failures. Implemented by SocketCAN
//! ([`super::socket`]: a classic or an FD socket) and by an in-process pair
//! of lock-free queues (the embedded default, tests), which carries every
//! kind of frame.

use std::sync::Arc;

use crossbeam::queue::ArrayQueue;
use serde::Serialize;

use super::CanFrame;

/// Why a frame was not sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TxError {
    /// The transmit queue is full (ENOBUFS / EAGAIN): the frame is dropped, never waited for.
    #[error("transmit queue full")]
    QueueFull,
    /// The interface is down or gone; the bus reconnects in the background of later calls.
    #[error("interface down")]
    Down,
    /// Any other send error (errno).
    #[error("send failed (errno {0})")]
    Other(i32),
}

/// Bus health counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct BusCounters {
    /// Frames received.
    pub rx_frames: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Frames dropped because the transmit queue was full.
    pub tx_queue_full: u64,
    /// Other send failures (interface down included).
    pub tx_errors: u64,
    /// CAN error frames received.
    pub error_frames: u64,
    /// Bus-off reports among the error frames.
    pub bus_off: u64,
    /// Times the interface was found down.
    pub interface_down: u64,
    /// Successful reconnections.
    pub reconnects: u64,
    /// Frames (of any id) that the kernel dropped because our socket's
    /// receive buffer was full (Linux `SO_MEMINFO`; 0 where the bus cannot tell).
    pub rx_dropped: u64,
}

/// A non-blocking CAN bus.
pub trait Bus {
    /// The next received frame, if one is waiting. Never blocks.
    fn recv(&mut self) -> Option<CanFrame>;
    /// Sends a frame. Never blocks; a full queue is an error, counted.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError>;
    /// Health counters.
    fn counters(&self) -> BusCounters;
    /// The interface name for logs (`vcan0`, `in-process`).
    fn name(&self) -> &str;
}

/// One end of an in-process bus: frames sent on one end are received on the other.
#[derive(Debug, Clone)]
pub struct InProcessBus {
    rx: Arc<ArrayQueue<CanFrame>>,
    tx: Arc<ArrayQueue<CanFrame>>,
    counters: BusCounters,
}

impl InProcessBus {
    /// Two connected ends, each direction holding up to `capacity` frames.
    pub fn pair(capacity: usize) -> (Self, Self) {
        let a = Arc::new(ArrayQueue::new(capacity.max(1)));
        let b = Arc::new(ArrayQueue::new(capacity.max(1)));
        (
            Self {
                rx: a.clone(),
                tx: b.clone(),
                counters: BusCounters::default(),
            },
            Self {
                rx: b,
                tx: a,
                counters: BusCounters::default(),
            },
        )
    }
}

impl Bus for InProcessBus {
    fn recv(&mut self) -> Option<CanFrame> {
        let f = self.rx.pop();
        self.counters.rx_frames += u64::from(f.is_some());
        f
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        match self.tx.push(*frame) {
            Ok(()) => {
                self.counters.tx_frames += 1;
                Ok(())
            }
            Err(_) => {
                self.counters.tx_queue_full += 1;
                Err(TxError::QueueFull)
            }
        }
    }

    fn counters(&self) -> BusCounters {
        self.counters
    }

    fn name(&self) -> &str {
        "in-process"
    }
}
