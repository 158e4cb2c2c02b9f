//! `SocketCanBus` on a vcan with CAN FD and extended ids: what
//! `SocketCanBus::open_fd` sends arrives unchanged on another FD socket, a
//! classic socket sees the classic frames only (the kernel's rule) and
//! refuses to send an FD frame, and an interface with a classic MTU is
//! refused at open.

use std::time::{Duration, Instant};

use driveline_hil::can::socket::SocketCanBus;
use driveline_hil::can::{Bus, CanFrame, CanId, TxError};

use crate::{ensure_vcan, ip, Outcome, Removed, Report, DEADLINE};

/// Polls `bus` until `n` frames arrived or `deadline` passed.
fn receive(bus: &mut SocketCanBus, n: usize, deadline: Duration) -> Vec<CanFrame> {
    let end = Instant::now() + deadline;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < end {
        match bus.recv() {
            Some(f) => got.push(f),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    got
}

fn open(iface: &str, fd: bool) -> Result<SocketCanBus, String> {
    let bus = if fd {
        SocketCanBus::open_fd(iface)
    } else {
        SocketCanBus::open(iface)
    };
    bus.map_err(|e| format!("open {iface} (fd: {fd}): {e}"))
}

pub fn bus_carries_fd_and_extended_frames(r: &mut Report) -> Outcome {
    let iface = "vcan3";
    ensure_vcan(iface)?;
    let _remove = Removed(iface);
    let data: Vec<u8> = (0..64).collect();
    let err = |e: driveline_hil::can::FrameError| e.to_string();
    let frames = [
        CanFrame::new(0x123, &data[..8]).map_err(err)?,
        CanFrame::new_extended(0x18DA_F110, &data[..3]).map_err(err)?,
        CanFrame::new_fd(CanId::Standard(0x124), &data[..12], true).map_err(err)?,
        CanFrame::new_fd(CanId::Extended(0x1234_ABCD), &data, false).map_err(err)?,
    ];
    let classic: Vec<CanFrame> = frames.iter().copied().filter(|f| !f.is_fd()).collect();

    let mut tx = open(iface, true)?;
    let mut rx_fd = open(iface, true)?;
    let mut rx_classic = open(iface, false)?;
    for f in &frames {
        tx.send(f)
            .map_err(|e| format!("FD socket: send {f}: {e}"))?;
    }
    let got = receive(&mut rx_fd, frames.len(), DEADLINE);
    r.say(format!(
        "FD socket sent {} frames; another FD socket received {}",
        frames.len(),
        got.len()
    ));
    if got != frames {
        return Err(format!("FD socket: sent {frames:?}, received {got:?}"));
    }
    let got = receive(&mut rx_classic, classic.len(), DEADLINE);
    if got != classic {
        return Err(format!(
            "classic socket: expected the classic frames {classic:?}, received {got:?}"
        ));
    }
    // Nothing more: the kernel gives a classic socket no FD frame.
    let more = receive(&mut rx_classic, 1, Duration::from_millis(200));
    if !more.is_empty() {
        return Err(format!("classic socket: also received {more:?}"));
    }
    r.say("a classic socket received the two classic frames (standard, extended) only");

    // A classic socket sends extended ids, and refuses FD frames itself.
    let fd_frame = frames[2];
    match rx_classic.send(&fd_frame) {
        Err(TxError::Other(e)) if e == libc::EINVAL => {}
        other => {
            return Err(format!(
                "classic socket: send of an FD frame gave {other:?}"
            ))
        }
    }
    rx_classic
        .send(&frames[1])
        .map_err(|e| format!("classic socket: send of an extended frame: {e}"))?;
    let got = receive(&mut rx_fd, 1, DEADLINE);
    if got != [frames[1]] {
        return Err(format!(
            "extended frame from a classic socket: received {got:?}"
        ));
    }
    let (t, f, c) = (tx.counters(), rx_fd.counters(), rx_classic.counters());
    r.say(format!(
        "counters: sender tx {}, FD reader rx {}, classic socket rx {} tx {} tx errors {}",
        t.tx_frames, f.rx_frames, c.rx_frames, c.tx_frames, c.tx_errors
    ));
    if (
        t.tx_frames,
        f.rx_frames,
        c.rx_frames,
        c.tx_frames,
        c.tx_errors,
    ) != (4, 5, 2, 1, 1)
    {
        return Err("counters differ from the frames sent and received".into());
    }
    drop((tx, rx_fd, rx_classic));

    // An interface with a classic MTU (16) carries no FD frame: refused at open.
    ip(&["link", "set", "dev", iface, "down"])?;
    ip(&["link", "set", "dev", iface, "mtu", "16"])?;
    ip(&["link", "set", "dev", iface, "up"])?;
    match SocketCanBus::open_fd(iface) {
        Err(e) => r.say(format!("MTU 16: open_fd refused: {e}")),
        Ok(_) => return Err("open_fd accepted an interface with MTU 16".into()),
    }
    open(iface, false).map(drop)?;
    r.say("MTU 16: a classic open still works");
    Ok(())
}
