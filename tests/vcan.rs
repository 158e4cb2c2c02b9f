//! Tests on real SocketCAN: virtual CAN interfaces (vcan) of a Linux kernel.
//!
//! This project's machines run a kernel without CAN (`socket(AF_CAN)` fails
//! with EAFNOSUPPORT), so the cases run where they can:
//!
//! - **natively**, when `vcan0` can be opened and managed here (a kernel with
//!   vcan, and the right to run `ip link`);
//! - otherwise **in a throwaway QEMU guest** with Debian's own kernel:
//!   `vcan_suite` runs `tests/vcan/run-in-vm.sh` on this very test binary,
//!   asking for `vcan_suite_in_guest` with `DRIVELINE_IN_VM=1`; the guest
//!   chroots into the host's `/`, so the binary, `ip`, `tc` and Python run
//!   there unchanged. One boot serves all cases (boot to command: 5–20 s
//!   on these 2-core machines, depending on their load).
//!
//! Under CI (`CI=true`) a guest that cannot be set up or booted fails the
//! test; elsewhere a machine where setup is impossible (not root, packages
//! missing) skips it with a loud message.
//!
//! Guest freezes of 20–175 ms happen under TCG (`docs/vcan.md`), so
//! the cases check behaviour, never timing: waits are generous deadlines.
//!
//! To add a case, write `fn(&mut Report) -> Outcome` and list it in
//! [`CASES`]. Programs run in the guest from their usual paths: the node is
//! `Command::new(env!("CARGO_BIN_EXE_driveline"))`, a Python peer
//! `Command::new("/usr/bin/python3")` or the interpreter `pyenv which python3`
//! names (not the pyenv shim on `PATH`: a shell script that costs seconds
//! over 9p). `/tmp`, `/run` and `/dev/shm` are
//! the guest's own tmpfs; the rest of `/` is read-only.

use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions, StandardId,
};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

#[path = "vcan/controllers.rs"]
mod controllers;
#[path = "vcan/faults.rs"]
mod faults;
#[path = "vcan/fd.rs"]
mod fd;
#[path = "vcan/floods.rs"]
mod floods;
#[path = "vcan/harness.rs"]
mod harness;
#[path = "support/notify.rs"]
mod notify;
#[path = "vcan/oem.rs"]
mod oem;
#[path = "support/python_venv.rs"]
mod python_venv;
#[path = "vcan/soak.rs"]
mod soak;

/// Set by the host-side [`vcan_suite`] for the test binary it runs in the guest.
const IN_VM: &str = "DRIVELINE_IN_VM";

/// Kill the guest after this long, plus the soak's length and replay
/// ([`guest_timeout_s`]); a boot plus the other cases takes 2-4 minutes on
/// the project's 2-core machines.
const GUEST_TIMEOUT_S: u32 = 900;

/// [`GUEST_TIMEOUT_S`] plus twice the soak's length (run, then replay).
fn guest_timeout_s() -> u32 {
    GUEST_TIMEOUT_S + (2.0 * soak::soak_seconds()) as u32
}

/// `DRIVELINE_VCAN_CASES`: run only the cases whose names contain one of
/// its comma-separated words (e.g. `soak` for an hour-long soak alone).
fn selected(case: &Case) -> bool {
    match std::env::var("DRIVELINE_VCAN_CASES") {
        Ok(v) if !v.trim().is_empty() => v
            .split(',')
            .any(|w| !w.trim().is_empty() && case.name.contains(w.trim())),
        _ => true,
    }
}

/// Generous: the guest may freeze for a few hundred ms at a time.
const DEADLINE: Duration = Duration::from_secs(10);

type Outcome = Result<(), String>;

/// One vcan case: what it shows, and the code that shows it.
struct Case {
    name: &'static str,
    what: &'static str,
    run: fn(&mut Report) -> Outcome,
}

/// Every vcan case, run in this order in one kernel.
const CASES: &[Case] = &[
    Case {
        name: "raw_sockets_exchange_frames_in_order",
        what: "two raw CAN sockets on vcan0: 100 frames sent, all received in order \
               with non-blocking reads",
        run: raw_sockets_exchange_frames_in_order,
    },
    Case {
        name: "full_transmit_queue_gives_enobufs",
        what: "vcan1 with its default noqueue, or a one-frame pfifo, never refuses a frame \
               (a slow reader loses frames instead); with a tbf qdisc shaping it, a full \
               queue gives ENOBUFS, on non-blocking and blocking sockets alike, and no \
               accepted frame is lost",
        run: full_transmit_queue_gives_enobufs,
    },
    Case {
        name: "interface_down_gives_enetdown_then_recovers",
        what: "vcan0 down: sends fail with ENETDOWN and readers get ENETDOWN once; \
               vcan0 up again: the same sockets work, after one stale ENETDOWN on a \
               socket that neither sent nor read during the outage",
        run: interface_down_gives_enetdown_then_recovers,
    },
    Case {
        name: "node_and_tcu_through_a_tip_in",
        what: "driveline run on vcan0 and driveline tcu playing the paper's tip-in: speed frames \
               decode to consistent speeds, every clunk the node opens arrives as a frame, no \
               E2E errors either way, status running, and the record replays identically",
        run: controllers::node_and_tcu_through_a_tip_in,
    },
    Case {
        name: "node_counts_and_survives_injected_faults",
        what: "bad CRC, frozen and skipped counters, short frames, out-of-range requests, then \
               silence until the node's status says command timeout: each counted by kind, \
               the silence's timeout, back to running, replay identical",
        run: faults::node_counts_and_survives_injected_faults,
    },
    Case {
        name: "python_can_and_cantools_drive_the_node",
        what: "an independent controller in python-can + cantools (its own CRC) drives the node: \
               every frame either way passes the other side's E2E checks, clunks arrive",
        run: controllers::python_can_and_cantools_drive_the_node,
    },
    Case {
        name: "node_survives_interface_down_and_up",
        what: "vcan1 down for 0.5 s under the node and a controller: the outage and the \
               reconnection counted, a command timeout, back to running",
        run: faults::node_survives_interface_down_and_up,
    },
    Case {
        name: "node_counts_a_full_transmit_queue",
        what: "vcan1 shaped to a fifth of the node's frame rate: ENOBUFS counted as a full \
               transmit queue, the loop keeps its frames",
        run: faults::node_counts_a_full_transmit_queue,
    },
    Case {
        name: "node_survives_a_killed_logger",
        what: "a telemetry logger killed with SIGKILL beside the node during a tip-in: the node \
               goes on, a second logger follows it to the end, the record replays identically",
        run: faults::node_survives_a_killed_logger,
    },
    Case {
        name: "tcu_sweep_rate_agrees_with_the_offline_sweep",
        what: "driveline tcu --sweep-rate drives the node through two tip-in rates; its sweep.csv \
               has the offline sweep's columns and manifest, no clunk frame lost, exactly the \
               node's clunk events (its record replayed), and, when the node kept up with \
               the controller, the same double-sided clunks per mesh as driveline sweep",
        run: controllers::tcu_sweep_rate_agrees_with_the_offline_sweep,
    },
    Case {
        name: "node_counts_an_unknown_id_flood_at_full_bus_load",
        what: "cangen floods vcan0 with an id the DBC does not know, faster than a 500 kbit/s \
               bus's full load, beside a controller: every unknown frame counted, every command \
               accepted, every clunk frame received, replay identical",
        run: floods::node_counts_an_unknown_id_flood_at_full_bus_load,
    },
    Case {
        name: "node_keeps_its_frames_under_a_flood_beyond_any_bus",
        what: "cangen floods vcan0 with 20 000 frames and no gap: the node reads it within its receive \
               budget (hits counted), keeps computing, is running again after the flood, replay \
               identical",
        run: floods::node_keeps_its_frames_under_a_flood_beyond_any_bus,
    },
    Case {
        name: "socket_can_bus_carries_fd_and_extended_frames",
        what: "SocketCanBus::open_fd on vcan3: classic and FD frames, standard and extended \
               ids, arrive unchanged on another FD socket; a classic socket receives the classic \
               ones only, sends extended ids and refuses FD frames (EINVAL, counted); an MTU-16 \
               interface is refused by open_fd",
        run: fd::bus_carries_fd_and_extended_frames,
    },
    Case {
        name: "removed_interface_needs_new_sockets",
        what: "vcan2 deleted: readers get ENODEV; vcan2 created again: old sockets stay \
               unbound and dead, new sockets work",
        run: removed_interface_needs_new_sockets,
    },
    Case {
        name: "opendbc_peer_drives_the_node_on_vw_mqb",
        what: "the VW MQB bench against a DSG controller built on opendbc's packer: the torque \
               limit reaches the engine, every node frame carries opendbc's checksum and an \
               unbroken counter at its cycle, a corrupted command is counted and survived, \
               nothing is lost, the record replays, cantools decodes the same values",
        run: oem::opendbc_peer_drives_the_node_on_vw_mqb,
    },
    Case {
        name: "opendbc_peer_drives_the_node_on_toyota",
        what: "the Toyota bench against an opendbc-packed pedal: Toyota checksums and counters \
               at their cycles, a pedal beyond its range counted and survived, nothing lost, \
               the record replays, cantools decodes the same values",
        run: oem::opendbc_peer_drives_the_node_on_toyota,
    },
    Case {
        name: "driveline_tcu_speaks_the_oem_map",
        what: "driveline tcu on the VW MQB map: Getriebe_11 with a torque request and a bad CRC \
               the Volkswagen way; every node frame passes the map's checks",
        run: oem::driveline_tcu_speaks_the_mqb_map,
    },
    Case {
        name: "soak_node_controller_and_logger",
        what: "minutes of node + controller playing a seeded random throttle stream + telemetry \
               logger, cyclictest beside them: overruns within the noise floor, flat memory, \
               node, controller, logger and record counters equal, replay identical \
               (DRIVELINE_SOAK_S, DRIVELINE_SOAK_SEED)",
        run: soak::soak_node_controller_and_logger,
    },
];

/// What a case prints as it goes, indented under its name.
struct Report;

impl Report {
    fn say(&mut self, line: impl AsRef<str>) {
        println!("    {}", line.as_ref());
    }
}

// ---------------------------------------------------------------------------
// Entry points

/// The vcan cases, natively or through the guest.
#[test]
fn vcan_suite() {
    if std::env::var_os(IN_VM).is_some() {
        return; // the guest runs vcan_suite_in_guest only
    }
    match native_vcan() {
        Ok(()) => {
            println!("vcan: this kernel has vcan; running the cases natively");
            // SAFETY: set before any case starts a thread.
            unsafe { std::env::set_var("DRIVELINE_PEER_PYTHON", peer_python()) };
            set_opendbc_env();
            run_cases();
        }
        Err(why) => {
            loud(&format!("vcan: {why}; running the cases in a QEMU guest"));
            set_opendbc_env();
            run_in_guest();
        }
    }
}

/// The vcan cases inside the guest; started by [`vcan_suite`], not by hand.
#[test]
#[ignore = "runs inside the vcan guest, started by vcan_suite"]
fn vcan_suite_in_guest() {
    assert!(
        std::env::var_os(IN_VM).is_some(),
        "vcan_suite_in_guest runs inside the guest only: run vcan_suite"
    );
    run_cases();
}

fn run_cases() {
    let mut failed = Vec::new();
    for case in CASES.iter().filter(|c| selected(c)) {
        println!("vcan case {}: {}", case.name, case.what);
        let start = Instant::now();
        let outcome = std::panic::catch_unwind(|| (case.run)(&mut Report))
            .unwrap_or_else(|_| Err("panicked".to_string()));
        match outcome {
            Ok(()) => println!("  ok ({:.2} s)", start.elapsed().as_secs_f64()),
            Err(why) => {
                println!("  FAILED: {why}");
                failed.push(case.name);
            }
        }
    }
    assert!(failed.is_empty(), "vcan cases failed: {failed:?}");
}

/// Whether the cases can run here: vcan0 opens (creating it if need be) and
/// can be managed with `ip link`.
fn native_vcan() -> Result<(), String> {
    // Interface index 0: a raw socket bound to all CAN interfaces, which
    // opens wherever the kernel has CAN raw sockets at all.
    if let Err(e) = CanSocket::open_iface(0) {
        return Err(format!("this kernel has no CAN raw sockets ({e})"));
    }
    if CanSocket::open("vcan0").is_err() {
        ip(&["link", "add", "dev", "vcan0", "type", "vcan"])
            .map_err(|e| format!("no vcan0 and cannot create it: {e}"))?;
    }
    ip(&["link", "set", "dev", "vcan0", "up"]).map_err(|e| format!("cannot manage vcan0: {e}"))?;
    ensure_vcan("vcan1").map_err(|e| format!("cannot set up vcan1: {e}"))
}

/// Straight to stderr, past the test harness's capture of `println!`, like
/// the guest's own output.
fn loud(msg: &str) {
    let _ = writeln!(io::stderr().lock(), "{msg}");
}

fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// A Python with python-can and cantools (the venv of tests/support/python-venv.sh with
/// tests/cantools/requirements.txt), made on the host.
fn peer_python() -> String {
    if let Ok(p) = std::env::var("DRIVELINE_PEER_PYTHON") {
        return p;
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cantools-venv");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/python-venv.sh");
    let requirements =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cantools/requirements.txt");
    let out = Command::new("bash")
        .arg(&script)
        .arg(&venv)
        .arg(&requirements)
        .arg("cantools")
        .stderr(std::process::Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "tests/support/python-venv.sh failed: the python-can peer needs it"
    );
    String::from_utf8_lossy(&out.stdout).trim().to_owned()
}

/// The opendbc peer's Python (the venv of tests/support/python-venv.sh with
/// tests/opendbc/requirements.txt, made on the host) and opendbc's DBC
/// directory, for the OEM cases; the guest inherits both.
fn set_opendbc_env() {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("opendbc-venv");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("bash")
        .arg(root.join("tests/support/python-venv.sh"))
        .arg(&venv)
        .arg(root.join("tests/opendbc/requirements.txt"))
        .arg("opendbc")
        .stderr(std::process::Stdio::inherit())
        .output()
        .expect("bash");
    assert!(
        out.status.success(),
        "tests/support/python-venv.sh failed: the opendbc peer needs it"
    );
    let python = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    let dir = python_venv::opendbc_dbc_dir(Path::new(&python));
    // SAFETY: set before any case starts a thread.
    unsafe {
        std::env::set_var(oem::OPENDBC_PYTHON, python);
        std::env::set_var("DRIVELINE_DBC_PATH", dir);
    }
}

fn run_in_guest() {
    let exe = std::env::current_exe().expect("path of this test binary");
    // <target>/<profile>/deps/vcan-<hash>: the guest image is cached beside.
    let target = exe
        .ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vcan/run-in-vm.sh");
    let mut cmd = Command::new("bash");
    cmd.arg(&script)
        .args(["--timeout", &guest_timeout_s().to_string()]);
    cmd.arg("--")
        .arg(&exe)
        .args(["--exact", "vcan_suite_in_guest", "--ignored", "--nocapture"])
        .args(["--test-threads", "1"])
        .env(IN_VM, "1")
        .env("VCAN_VM_DIR", target.join("vcan-vm"))
        .env("DRIVELINE_PEER_PYTHON", peer_python());
    let start = Instant::now();
    let status = cmd
        .status()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    loud(&format!(
        "vcan: guest run took {:.1} s in all",
        start.elapsed().as_secs_f64()
    ));
    match status.code() {
        Some(0) => {}
        Some(77) if !in_ci() => loud(
            "!!! vcan tests SKIPPED: this machine cannot set up the QEMU guest\n\
             !!! (see the setup message above: run as root, or install\n\
             !!! qemu-system-x86 linux-image-amd64 busybox-static cpio kmod).\n\
             !!! Under CI=true this is a failure.",
        ),
        Some(77) => panic!("CI: the vcan guest cannot be set up on this machine"),
        Some(124) => panic!("the vcan guest timed out after {} s", guest_timeout_s()),
        Some(125) => panic!("the vcan guest failed to boot or to start the cases"),
        code => panic!("vcan cases failed in the guest (exit status {code:?})"),
    }
}

// ---------------------------------------------------------------------------
// Cases

fn raw_sockets_exchange_frames_in_order(r: &mut Report) -> Outcome {
    const ID: u16 = 0x101;
    const N: usize = 100;
    let tx = open_nonblocking("vcan0")?;
    let rx = open_nonblocking("vcan0")?;
    rx.set_filters(&[CanFilter::new(ID.into(), 0x7ff)])
        .map_err(ctx("set filter"))?;
    let sent: Vec<CanFrame> = (0..N).map(|i| frame(ID, i as u16, i % 7)).collect();
    let mut would_block = 0;
    for f in &sent {
        loop {
            match tx.write_frame(f) {
                Ok(()) => break,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    would_block += 1;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(format!("send: {e}")),
            }
        }
    }
    r.say(format!(
        "sent {N} frames 0x{ID:03x} (send would have blocked {would_block} times)"
    ));
    let got = receive(&rx, N, DEADLINE)?;
    if got.len() != N {
        return Err(format!("received {} of {N} frames", got.len()));
    }
    for (i, (a, b)) in sent.iter().zip(&got).enumerate() {
        if a.raw_id() != b.raw_id() || a.data() != b.data() {
            return Err(format!("frame {i}: sent {a:?}, received {b:?}"));
        }
    }
    r.say("received all 100, in order, with the data sent");
    Ok(())
}

fn full_transmit_queue_gives_enobufs(r: &mut Report) -> Outcome {
    const ID: u16 = 0x202;
    let iface = "vcan1";
    ensure_vcan(iface)?;
    let _restore = Qdisc(iface);

    // (a) The default: noqueue. vcan hands every frame straight to the
    // receivers, so the sender never sees a full queue; a reader that does
    // not keep up loses frames from its own receive buffer instead.
    let n = 5000;
    let tx = open_nonblocking(iface)?;
    let rx = open_nonblocking(iface)?;
    rx.set_filters(&[CanFilter::new(ID.into(), 0x7ff)])
        .map_err(ctx("set filter"))?;
    let a = blast(&tx, ID, n);
    r.say(format!(
        "noqueue: {n} non-blocking sends, nobody reading: {} accepted, {} ENOBUFS, \
         {} would block, {} other errors",
        a.ok, a.enobufs, a.would_block, a.other
    ));
    let kept = receive(&rx, n, Duration::from_millis(500))?.len();
    r.say(format!(
        "noqueue: the reader then finds {kept} of them; the rest overflowed its buffer"
    ));
    if a.enobufs != 0 || a.ok != n {
        return Err("noqueue vcan refused frames: the finding above no longer holds".into());
    }
    drop((tx, rx));

    // (a2) A one-frame FIFO (what a small txqueuelen gives a real CAN
    // driver): still never full, because vcan never stops its queue; the
    // qdisc hands each frame on at once.
    tc(&[
        "qdisc", "replace", "dev", iface, "root", "pfifo", "limit", "1",
    ])?;
    let tx = open_nonblocking(iface)?;
    let a2 = blast(&tx, ID, n);
    r.say(format!(
        "pfifo limit 1: {n} non-blocking sends: {} accepted, {} ENOBUFS, {} would block, \
         {} other errors",
        a2.ok, a2.enobufs, a2.would_block, a2.other
    ));
    if a2.enobufs != 0 || a2.ok != n {
        return Err("a one-frame pfifo on vcan refused frames: the finding no longer holds".into());
    }
    drop(tx);

    // (b) A shaped queue: about 78 frames/s (16-byte CAN skbs at 10 kbit/s),
    // room for 10 queued. Sends beyond that are dropped by the qdisc, which
    // the CAN core reports as ENOBUFS.
    tc(&[
        "qdisc", "replace", "dev", iface, "root", "tbf", "rate", "10kbit", "burst", "160", "limit",
        "160",
    ])?;
    let tx = open_nonblocking(iface)?;
    let rx = open_nonblocking(iface)?;
    rx.set_filters(&[CanFilter::new(ID.into(), 0x7ff)])
        .map_err(ctx("set filter"))?;
    let b = blast(&tx, ID, 200);
    r.say(format!(
        "tbf: 200 non-blocking sends: {} accepted, {} ENOBUFS, {} would block, {} other",
        b.ok, b.enobufs, b.would_block, b.other
    ));
    if b.enobufs == 0 {
        return Err("no ENOBUFS from a full tbf queue".into());
    }
    if b.other != 0 {
        return Err("unexpected send errors".into());
    }
    // Every accepted frame arrives, in order; refused ones never do.
    let got = receive(&rx, b.accepted.len(), DEADLINE)?;
    let got_seq: Vec<u16> = got.iter().map(seq).collect();
    if got_seq != b.accepted {
        return Err(format!("accepted {:?}, received {:?}", b.accepted, got_seq));
    }
    r.say(format!(
        "tbf: the reader gets exactly the {} accepted frames, in order",
        got.len()
    ));

    // A blocking socket does not wait for room: it gets ENOBUFS just the same
    // (a write timeout guards against a hang should that ever change).
    let txb = CanSocket::open(iface).map_err(ctx("open"))?;
    txb.set_write_timeout(Duration::from_secs(2))
        .map_err(ctx("set write timeout"))?;
    let mut blocking = Blast::default();
    for i in 0..200 {
        let before = Instant::now();
        blocking.record(i, txb.write_frame(&frame(ID, i, 8)));
        if before.elapsed() > Duration::from_secs(1) {
            r.say("blocking: a send waited over a second");
        }
    }
    r.say(format!(
        "tbf: 200 blocking sends: {} accepted, {} ENOBUFS, {} timed out, {} other",
        blocking.ok, blocking.enobufs, blocking.would_block, blocking.other
    ));
    if blocking.enobufs == 0 {
        return Err("a blocking socket saw no ENOBUFS from the full queue".into());
    }
    // Once the queue drains, sends are accepted again.
    drain(&rx);
    std::thread::sleep(Duration::from_millis(500));
    tx.write_frame(&frame(ID, 9999, 2))
        .map_err(ctx("send after the queue drained"))?;
    let got = receive(&rx, 1, DEADLINE)?;
    if got.len() != 1 || seq(&got[0]) != 9999 {
        return Err(format!("after draining: received {got:?}"));
    }
    r.say("tbf: after the queue drained, a send is accepted and arrives");
    Ok(())
}

fn interface_down_gives_enetdown_then_recovers(r: &mut Report) -> Outcome {
    const ID: u16 = 0x303;
    let iface = "vcan0";
    let _up = LinkUp(iface);
    let tx = open_nonblocking(iface)?;
    let rx = open_nonblocking(iface)?;
    let idle = open_nonblocking(iface)?; // neither sends nor reads during the outage
    for s in [&rx, &idle] {
        s.set_filters(&[CanFilter::new(ID.into(), 0x7ff)])
            .map_err(ctx("set filter"))?;
    }
    for i in 0..3 {
        tx.write_frame(&frame(ID, i, 2)).map_err(ctx("send"))?;
    }
    r.say("sent 3 frames and left them unread; taking vcan0 down");
    ip(&["link", "set", "dev", iface, "down"])?;

    for attempt in 1..=2 {
        match tx.write_frame(&frame(ID, 100, 2)) {
            Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {
                r.say(format!("down: send {attempt} gives ENETDOWN"))
            }
            other => return Err(format!("down: send {attempt} gave {other:?}")),
        }
    }
    let seen = read_all(&rx);
    r.say(format!("down: the reader sees {}", describe(&seen)));
    if seen.first() != Some(&Read::Error(libc::ENETDOWN)) {
        return Err("down: the reader's first read was not ENETDOWN".into());
    }
    let queued: Vec<Read> = (0..3).map(Read::Frame).collect();
    if seen[1..] != queued[..] {
        return Err("down: the frames queued before the outage are not all there".into());
    }

    ip(&["link", "set", "dev", iface, "up"])?;
    r.say("vcan0 up again");
    // The sender: its error was taken by the first failed send.
    tx.write_frame(&frame(ID, 200, 2))
        .map_err(ctx("up: send on the old socket"))?;
    let got = receive(&rx, 1, DEADLINE)?;
    if got.iter().map(seq).collect::<Vec<_>>() != [200] {
        return Err(format!("up: the old reader received {got:?}"));
    }
    r.say("up: the same sender and reader exchange a frame at once");
    // The idle socket still holds the outage's error: one stale ENETDOWN,
    // then its frames (the 3 queued before, and the new one).
    let seen = read_all_until(&idle, 4, DEADLINE);
    r.say(format!("up: the idle socket sees {}", describe(&seen)));
    let mut expected = vec![Read::Error(libc::ENETDOWN)];
    expected.extend([0, 1, 2, 200].map(Read::Frame));
    let without_stale = &expected[1..];
    if seen != expected && seen != without_stale {
        return Err("up: the idle socket did not recover as expected".into());
    }
    // An idle sender, likewise.
    let idle_tx = open_nonblocking(iface)?;
    ip(&["link", "set", "dev", iface, "down"])?;
    ip(&["link", "set", "dev", iface, "up"])?;
    let first = idle_tx.write_frame(&frame(ID, 300, 2));
    let second = idle_tx.write_frame(&frame(ID, 301, 2));
    r.say(format!(
        "a sender idle through a down/up: first send {}, second send {}",
        result_name(&first),
        result_name(&second)
    ));
    if second.is_err() {
        return Err("the idle sender did not recover".into());
    }
    Ok(())
}

fn removed_interface_needs_new_sockets(r: &mut Report) -> Outcome {
    const ID: u16 = 0x404;
    let iface = "vcan2";
    ensure_vcan(iface)?;
    let _remove = Removed(iface);
    let old_tx = open_nonblocking(iface)?;
    let old_rx = open_nonblocking(iface)?;
    ip(&["link", "del", "dev", iface])?;
    let seen = read_all(&old_rx);
    r.say(format!("deleted: the reader sees {}", describe(&seen)));
    if seen.first() != Some(&Read::Error(libc::ENODEV)) {
        return Err("deleted: the reader saw no ENODEV".into());
    }
    let sends: Vec<String> = (0..2)
        .map(|i| result_name(&old_tx.write_frame(&frame(ID, i, 1))))
        .collect();
    r.say(format!("deleted: two sends give {}", sends.join(", ")));

    ensure_vcan(iface)?;
    r.say("vcan2 created again");
    let old = old_tx.write_frame(&frame(ID, 10, 1));
    r.say(format!(
        "re-created: the old sender gets {}",
        result_name(&old)
    ));
    if old.is_ok() {
        return Err("re-created: the old sender works (it should be unbound)".into());
    }
    let new_tx = open_nonblocking(iface)?;
    let new_rx = open_nonblocking(iface)?;
    new_tx
        .write_frame(&frame(ID, 20, 1))
        .map_err(ctx("send on a new socket"))?;
    let got = receive(&new_rx, 1, DEADLINE)?;
    if got.iter().map(seq).collect::<Vec<_>>() != [20] {
        return Err(format!("re-created: the new reader received {got:?}"));
    }
    // Delivery to every socket of an interface happens at once, so once the
    // new reader has the frame the old one would have it too, if bound.
    let old_seen = read_all(&old_rx);
    r.say(format!(
        "re-created: new sockets exchange a frame; the old reader sees {}",
        describe(&old_seen)
    ));
    if old_seen.iter().any(|x| matches!(x, Read::Frame(_))) {
        return Err("re-created: the old reader still receives".into());
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Helpers

fn ctx(what: &'static str) -> impl Fn(io::Error) -> String {
    move |e| format!("{what}: {e}")
}

fn open_nonblocking(iface: &str) -> Result<CanSocket, String> {
    let s = CanSocket::open(iface).map_err(|e| format!("open {iface}: {e}"))?;
    s.set_nonblocking(true).map_err(ctx("set non-blocking"))?;
    Ok(s)
}

/// A frame whose first two bytes carry a sequence number, `len` bytes long
/// (at least 2).
fn frame(id: u16, seq: u16, len: usize) -> CanFrame {
    let mut data = [0xa5u8; 8];
    data[..2].copy_from_slice(&seq.to_be_bytes());
    let id = StandardId::new(id).expect("11-bit id");
    CanFrame::new(id, &data[..len.clamp(2, 8)]).expect("valid frame")
}

fn seq(f: &CanFrame) -> u16 {
    u16::from_be_bytes([f.data()[0], f.data()[1]])
}

/// Non-blocking reads until `n` frames arrived or `deadline` passed.
fn receive(s: &CanSocket, n: usize, deadline: Duration) -> Result<Vec<CanFrame>, String> {
    let end = Instant::now() + deadline;
    let mut got = Vec::with_capacity(n);
    while got.len() < n {
        match s.read_frame() {
            Ok(f) => got.push(f),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                if Instant::now() > end {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(format!("receive: {e}")),
        }
    }
    Ok(got)
}

fn drain(s: &CanSocket) {
    while s.read_frame().is_ok() {}
}

/// One non-blocking read's outcome, for comparing what a socket saw.
#[derive(Debug, PartialEq)]
enum Read {
    Frame(u16),
    Error(i32),
}

/// Everything a non-blocking socket has to give now, up to "would block".
fn read_all(s: &CanSocket) -> Vec<Read> {
    read_all_until(s, usize::MAX, Duration::ZERO)
}

/// Reads until `frames` frames arrived (waiting up to `deadline`), or, with
/// a zero deadline, until the first "would block".
fn read_all_until(s: &CanSocket, frames: usize, deadline: Duration) -> Vec<Read> {
    let end = Instant::now() + deadline;
    let mut seen = Vec::new();
    let mut n = 0;
    while n < frames && seen.len() < 1000 {
        match s.read_frame() {
            Ok(f) => {
                seen.push(Read::Frame(seq(&f)));
                n += 1;
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                if Instant::now() >= end {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => seen.push(Read::Error(e.raw_os_error().unwrap_or(-1))),
        }
    }
    seen
}

fn errno_name(e: i32) -> String {
    match e {
        libc::ENETDOWN => "ENETDOWN".into(),
        libc::ENODEV => "ENODEV".into(),
        libc::ENXIO => "ENXIO".into(),
        libc::ENOBUFS => "ENOBUFS".into(),
        libc::EAGAIN => "EAGAIN".into(),
        _ => format!("errno {e}"),
    }
}

fn describe(seen: &[Read]) -> String {
    if seen.is_empty() {
        return "nothing".into();
    }
    let parts: Vec<String> = seen
        .iter()
        .map(|x| match x {
            Read::Frame(s) => format!("frame #{s}"),
            Read::Error(e) => errno_name(*e),
        })
        .collect();
    parts.join(", ")
}

fn result_name(r: &io::Result<()>) -> String {
    match r {
        Ok(()) => "ok".into(),
        Err(e) => e.raw_os_error().map_or_else(|| e.to_string(), errno_name),
    }
}

/// What a burst of sends gave.
#[derive(Default)]
struct Blast {
    ok: usize,
    enobufs: usize,
    would_block: usize,
    other: usize,
    /// Sequence numbers of the accepted frames.
    accepted: Vec<u16>,
}

impl Blast {
    fn record(&mut self, seq: u16, r: io::Result<()>) {
        match r {
            Ok(()) => {
                self.ok += 1;
                self.accepted.push(seq);
            }
            Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) => self.enobufs += 1,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => self.would_block += 1,
            Err(_) => self.other += 1,
        }
    }
}

fn blast(tx: &CanSocket, id: u16, n: usize) -> Blast {
    let mut b = Blast::default();
    for i in 0..n {
        b.record(i as u16, tx.write_frame(&frame(id, i as u16, 8)));
    }
    b
}

fn run(tool: &str, args: &[&str]) -> Outcome {
    let out = Command::new(tool)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {tool}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{tool} {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn ip(args: &[&str]) -> Outcome {
    run("ip", args)
}

fn tc(args: &[&str]) -> Outcome {
    run("tc", args)
}

/// Creates a vcan interface if it is missing, and brings it up.
fn ensure_vcan(iface: &str) -> Outcome {
    if !Path::new("/sys/class/net").join(iface).exists() {
        ip(&["link", "add", "dev", iface, "type", "vcan"])?;
    }
    ip(&["link", "set", "dev", iface, "up"])
}

/// Puts an interface's default qdisc back when dropped.
struct Qdisc<'a>(&'a str);

impl Drop for Qdisc<'_> {
    fn drop(&mut self) {
        let _ = tc(&["qdisc", "del", "dev", self.0, "root"]);
    }
}

/// Brings an interface up when dropped.
struct LinkUp<'a>(&'a str);

impl Drop for LinkUp<'_> {
    fn drop(&mut self) {
        let _ = ip(&["link", "set", "dev", self.0, "up"]);
    }
}

/// Deletes an interface when dropped.
struct Removed<'a>(&'a str);

impl Drop for Removed<'_> {
    fn drop(&mut self) {
        let _ = ip(&["link", "del", "dev", self.0]);
    }
}
