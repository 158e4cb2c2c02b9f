//! What the vcan cases with the project's own programs share: starting the
//! node (`driveline run`), `driveline tcu` and `driveline log` in scratch
//! directories, waiting for their readiness (`NOTIFY_SOCKET`), stopping them
//! so that every frame is accounted for, and reading their JSON summaries.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::notify::Notify;
use crate::{Outcome, Report};

pub const DRIVELINE: &str = env!("CARGO_BIN_EXE_driveline");

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

pub fn scratch(name: &str) -> PathBuf {
    scratch_with(name, GUEST_OVERRIDES)
}

/// What the guest's node changes in the bench config where timing is not
/// what a case tests. Under TCG a solver step costs tens of times what it
/// does natively: with the bench's 100 steps of 1e-5 s per 1 ms frame the
/// node computed a frame in about a period, so it ran in catch-up bursts of
/// 100 frames (`catch_up_max`) and skipped the rest (seen: 68 speed frames
/// in a 6 s tip-in, command-to-response 102 frames), and a case's clunks
/// depended on how far behind it fell. 20 steps of 5e-5 s (what the sweep
/// case already ran) cost a fifth; the frame period, the CAN cycles and the
/// command timeout stay the bench's.
pub const GUEST_OVERRIDES: &str = "[solver]\nstep_s = 5e-5\n";

/// The config every program of a case uses (node, controller, replay):
/// `dir/bench.toml`, written by [`scratch`].
pub fn config(dir: &Path) -> PathBuf {
    dir.join("bench.toml")
}

/// [`scratch`] with a `bench.toml` that extends the bench config with
/// `overrides` (TOML; empty: the bench config as it is).
pub fn scratch_with(name: &str, overrides: &str) -> PathBuf {
    let dir = scratch_dir(name);
    let text = format!(
        "# The bench config as the vcan guest runs it (tests/vcan/harness.rs).\nextends = {:?}\n{overrides}",
        repo().join("hil-configs/bench/vcan.toml").to_string_lossy()
    );
    std::fs::write(config(&dir), text).expect("writing the scratch config");
    dir
}

/// A scratch directory whose `bench.toml` extends `bench` (relative to the
/// repository) with `overrides` (TOML).
pub fn scratch_dir_extending(name: &str, bench: &str, overrides: &str) -> PathBuf {
    let dir = scratch_dir(name);
    let text = format!(
        "# {bench} as the vcan guest runs it (tests/vcan/harness.rs).\nextends = {:?}\n{overrides}",
        repo().join(bench).to_string_lossy()
    );
    std::fs::write(config(&dir), text).expect("writing the scratch config");
    dir
}

fn scratch_dir(name: &str) -> PathBuf {
    // Plain /tmp, not $TMPDIR: in the guest only /tmp, /run and /dev/shm are
    // writable, and a CI environment's TMPDIR may point into the read-only
    // share. When the checkout itself is under /tmp, the guest leaves /tmp
    // read-only (a tmpfs would hide the checkout): /run then.
    let leaf = format!("driveline-vcan-{name}-{}", std::process::id());
    for base in ["/tmp", "/run"] {
        let d = Path::new(base).join(&leaf);
        let _ = std::fs::remove_dir_all(&d);
        if std::fs::create_dir_all(&d).is_ok() {
            return d;
        }
    }
    panic!("no writable scratch directory in the guest (/tmp, /run)");
}

/// Starts the node on vcan0 until SIGTERM, recording into `dir`.
pub fn start_node(dir: &Path) -> Result<Child, String> {
    start_node_on(dir, "vcan0")
}

pub fn start_node_on(dir: &Path, iface: &str) -> Result<Child, String> {
    let rec = dir.join("rec").to_string_lossy().into_owned();
    start_node_with(dir, iface, &["--record", &rec])
}

/// The node on `iface` with the bench config and `extra` arguments.
pub fn start_node_with(dir: &Path, iface: &str, extra: &[&str]) -> Result<Child, String> {
    start_node_telemetry(dir, iface, extra, false)
}

/// [`start_node_with`], with telemetry on or off.
pub fn start_node_telemetry(
    dir: &Path,
    iface: &str,
    extra: &[&str],
    telemetry: bool,
) -> Result<Child, String> {
    // These cases are about CAN. Telemetry's publisher thread, waking every
    // millisecond, costs the TCG guest's two emulated CPUs enough to make
    // the node fall further behind (fewer frames per second, fewer clunks
    // within a peer's run); telemetry in the guest is covered by the
    // systemd VM test, whose logger unit follows the node, and by the soak.
    let mut args = extra.to_vec();
    if !telemetry {
        args.push("--no-telemetry");
    }
    spawn_node(dir, iface, &args, NODE_PRIORITY)
}

/// SCHED_FIFO priority of the node in the cases (the soak's): above the
/// controllers, Python and cangen that share the guest's two CPUs, so that
/// the node's frames are late only when the whole guest stalls, not because
/// a peer had the CPU.
pub const NODE_PRIORITY: u8 = 80;

/// The node on `iface` with the bench config, `extra` arguments and SCHED_FIFO
/// `priority` (0: none), returned once its loop runs: it says `READY=1` on
/// `NOTIFY_SOCKET` as it would to systemd. Before that its socket may not be
/// open yet, and a controller's first commands would be lost (seen: a node
/// whose telemetry set-up took the guest more than the 300-500 ms the cases
/// used to wait missed 14-16 commands, with no counter gap to show for it).
pub fn spawn_node(dir: &Path, iface: &str, extra: &[&str], priority: u8) -> Result<Child, String> {
    let mut cmd = Command::new(DRIVELINE);
    cmd
        // iceoryx2's files in the scratch directory: /tmp may be read-only here.
        .env("DRIVELINE_IPC_ROOT", dir.join("ipc"))
        .args(["run", "--can", iface, "--config"])
        .arg(config(dir))
        .args(["--priority", &priority.to_string(), "--stats-json"])
        .arg(dir.join("stats.json"))
        .args(extra)
        .stdout(std::fs::File::create(dir.join("node.out")).map_err(|e| e.to_string())?)
        .stderr(Stdio::inherit());
    Notify::bind(dir, "node")?
        .spawn_ready(&mut cmd, Duration::from_secs(60))
        .map_err(|e| {
            let out = std::fs::read_to_string(dir.join("node.out")).unwrap_or_default();
            format!("{e}\n{out}")
        })
}

/// Stops the node with SIGTERM, as systemd would: it must exit 0 with its statistics and record written.
pub fn finish_node(mut node: Child, dir: &Path) -> Result<serde_json::Value, String> {
    // SAFETY: signalling our own child by pid.
    unsafe { libc::kill(node.id() as libc::pid_t, libc::SIGTERM) };
    let status = node.wait().map_err(|e| e.to_string())?;
    let out = std::fs::read_to_string(dir.join("node.out")).unwrap_or_default();
    if !status.success() {
        return Err(format!("node exited with {status}:\n{out}"));
    }
    let text =
        std::fs::read_to_string(dir.join("stats.json")).map_err(|e| format!("stats.json: {e}"))?;
    serde_json::from_str(&text).map_err(|e| format!("stats.json: {e}"))
}

pub fn tcu(args: &[&str], duration: f64) -> Result<serde_json::Value, String> {
    tcu_on("vcan0", args, duration)
}

pub fn tcu_on(iface: &str, args: &[&str], duration: f64) -> Result<serde_json::Value, String> {
    let out = Command::new(DRIVELINE)
        .args([
            "tcu",
            "--can",
            iface,
            "--json",
            "--duration",
            &duration.to_string(),
        ])
        .args(args)
        .output()
        .map_err(|e| format!("cannot run driveline tcu: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "driveline tcu failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("tcu JSON: {e}"))
}

/// `driveline tcu` as a child that goes on listening after its last command
/// (`--linger`), so that the node can be stopped while it listens: see
/// [`stop_node_after`].
pub struct Controller {
    child: Child,
    json: PathBuf,
    last_command: std::sync::mpsc::Receiver<()>,
    stderr: std::thread::JoinHandle<String>,
    duration: f64,
}

impl Controller {
    /// `driveline tcu --json --duration DURATION --linger …` on `iface` with
    /// `args`, run through `wrapper` (e.g. `chrt -f 70`) when given, its
    /// summary into `dir/tcu.json`: a file, not a pipe, for an hour's summary
    /// (every clunk) is more than a pipe holds, and nothing reads it until the
    /// controller has exited.
    pub fn start(
        dir: &Path,
        iface: &str,
        wrapper: &[&str],
        args: &[&str],
        duration: f64,
    ) -> Result<Self, String> {
        let json = dir.join("tcu.json");
        let mut cmd = match wrapper.split_first() {
            Some((program, rest)) => {
                let mut c = Command::new(program);
                c.args(rest).arg(DRIVELINE);
                c
            }
            None => Command::new(DRIVELINE),
        };
        let mut child = cmd
            .args(["tcu", "--can", iface, "--json", "--duration"])
            .arg(duration.to_string())
            // An upper bound only: the case interrupts it once the node is stopped.
            .args(["--linger", "600"])
            .args(args)
            .stdout(std::fs::File::create(&json).map_err(|e| e.to_string())?)
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start driveline tcu: {e}"))?;
        let pipe = child.stderr.take().expect("stderr is piped");
        let (tx, last_command) = std::sync::mpsc::channel();
        // Read as it comes (a full pipe would stall the controller), pass it
        // on, and tell when the last command is out.
        let stderr = std::thread::spawn(move || {
            use std::io::BufRead;
            let mut all = String::new();
            for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                if line.starts_with("tcu: last command sent") {
                    let _ = tx.send(());
                } else {
                    eprintln!("{line}");
                }
                all.push_str(&line);
                all.push('\n');
            }
            all
        });
        Ok(Self {
            child,
            json,
            last_command,
            stderr,
            duration,
        })
    }

    /// Interrupts the listening controller; it reads what has arrived, then
    /// prints its summary.
    pub fn finish(mut self) -> Result<serde_json::Value, String> {
        // SAFETY: a plain signal to our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
        let status = self.child.wait().map_err(|e| e.to_string())?;
        let err = self.stderr.join().unwrap_or_default();
        if !status.success() {
            return Err(format!("driveline tcu exited with {status}: {err}"));
        }
        let text = std::fs::read_to_string(&self.json).map_err(|e| format!("tcu.json: {e}"))?;
        serde_json::from_str(&text).map_err(|e| format!("tcu JSON: {e}"))
    }
}

/// Opens `iface` and waits (up to 30 s) for two `HIL_NodeStatus` frames
/// saying `command_timeout`.
pub fn wait_for_two_timeouts(iface: &str) -> Outcome {
    use driveline_hil::can::Bus;
    let codec = bench_codec()?;
    let status_id = codec
        .message(driveline_hil::can::MessageKind::NodeStatus)
        .id();
    let mut bus = driveline_hil::can::socket::SocketCanBus::open(iface)
        .map_err(|e| format!("opening {iface}: {e}"))?;
    let mut rx = driveline_hil::can::E2eReceiver::new();
    let (mut timeouts_seen, mut last_state) = (0, String::from("none"));
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while timeouts_seen < 2 {
        if std::time::Instant::now() > deadline {
            return Err(format!(
                "the node did not time out after the controller's last command (last state seen: {last_state})"
            ));
        }
        let Some(f) = bus.recv() else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        if f.standard_id() != Some(status_id) {
            continue;
        }
        if let Ok(st) = codec.decode_node_status(&f, &mut rx) {
            last_state = st.state.label().to_owned();
            timeouts_seen += usize::from(last_state == "command_timeout");
        }
    }
    Ok(())
}

/// Waits until `controller` has sent its last command and `node` has read
/// it, stops the node with SIGTERM, then the controller: every command sent
/// reached the node before its stop, and every frame the node sent before its
/// stop reached the controller (its command timeout's clunks included).
/// `while_waiting` runs every 100 ms until the last command is out (the soak
/// samples memory there). Returns the node's statistics and the controller's
/// summary.
pub fn stop_node_after(
    node: Child,
    dir: &Path,
    controller: Controller,
    iface: &str,
    mut while_waiting: impl FnMut(),
) -> Result<(serde_json::Value, serde_json::Value), String> {
    // A stalled guest may put the controller well behind the wall clock.
    let deadline =
        std::time::Instant::now() + Duration::from_secs_f64(controller.duration * 2.0 + 60.0);
    loop {
        match controller
            .last_command
            .recv_timeout(Duration::from_millis(100))
        {
            Ok(()) => break,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout)
                if std::time::Instant::now() < deadline =>
            {
                while_waiting()
            }
            Err(_) => {
                let _ = controller.finish();
                let _ = finish_node(node, dir);
                return Err("the controller never said it sent its last command".into());
            }
        }
    }
    // The node has read the last command once its status says command
    // timeout in two frames seen on a socket opened after that command was
    // sent: the second one comes from a wake-up that began after the first
    // was sent, and so read its socket after the command was in it.
    if let Err(e) = wait_for_two_timeouts(iface) {
        let _ = controller.finish();
        let _ = finish_node(node, dir);
        return Err(e);
    }
    let stats = finish_node(node, dir)?;
    let t = controller.finish()?;
    Ok((stats, t))
}

/// The CAN codec of the bench config every case runs the node with.
pub fn bench_codec() -> Result<driveline_hil::can::Codec, String> {
    let cfg = driveline_hil::config::load(&repo().join("hil-configs/bench/vcan.toml"), &[])
        .map_err(|e| e.to_string())?;
    driveline_hil::can::Codec::for_config(&cfg).map_err(|e| e.to_string())
}

pub fn replay_matches(dir: &Path, r: &mut Report) -> Outcome {
    let out = Command::new(DRIVELINE)
        .arg("replay")
        .arg(dir.join("rec"))
        .arg("--config")
        .arg(config(dir))
        .output()
        .map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&out.stdout);
    r.say(text.lines().last().unwrap_or(""));
    if !out.status.success() || !text.contains("identical to the live run") {
        return Err(format!(
            "replay differs: {text}{}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(())
}

pub fn n(v: &serde_json::Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_f64()
        .unwrap_or(f64::NAN)
}

/// `driveline log` into `dir/NAME.mf4`, returned once it is subscribed.
pub fn start_logger(dir: &Path, name: &str) -> Result<Child, String> {
    let out = dir.join(format!("{name}.mf4"));
    let mut cmd = Command::new(DRIVELINE);
    cmd.env("DRIVELINE_IPC_ROOT", dir.join("ipc"))
        .args(["log", "--instance", "vcan", "--out"])
        .arg(&out)
        .arg("--summary-json")
        .arg(dir.join(format!("{name}.json")))
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    Notify::bind(dir, name)?.spawn_ready(&mut cmd, Duration::from_secs(60))
}

/// Command frames the node read and rejected, every reason.
pub fn rejected(stats: &serde_json::Value) -> f64 {
    [
        "rejected_wrong_length",
        "rejected_bad_crc",
        "rejected_repeated_counter",
        "rejected_skipped_counter",
        "rejected_out_of_range",
    ]
    .iter()
    .map(|k| n(stats, &["node", k]))
    .sum()
}

/// A node on vcan0 and its controller while a case runs. Dropped before
/// [`Running::stop`] (an error return), it stops and reaps both: a node left
/// running on vcan0 would disturb every case after it.
pub struct Running {
    pub dir: PathBuf,
    node: Option<Child>,
    controller: Option<Controller>,
    /// vcan0's `tx_packets` before the node started.
    tx_before: u64,
}

impl Running {
    /// [`stop_node_after`], then checks that every frame put on vcan0 while
    /// the node ran is the node's own, read by it, or in the kernel's count of
    /// frames dropped from its full socket. Returns the node's statistics, the
    /// controller's summary and that account as text.
    pub fn stop(mut self) -> Result<(serde_json::Value, serde_json::Value, String), String> {
        let (node, controller) = (self.node.take(), self.controller.take());
        let (stats, t) = stop_node_after(
            node.expect("running"),
            &self.dir,
            controller.expect("running"),
            "vcan0",
            || {},
        )?;
        let on_bus = vcan_tx_packets("vcan0")? - self.tx_before;
        let (own, read, dropped) = (
            n(&stats, &["bus", "tx_frames"]),
            n(&stats, &["bus", "rx_frames"]),
            n(&stats, &["bus", "rx_dropped"]),
        );
        let account = format!(
            "{on_bus} frames on vcan0 while the node ran: {own} its own, {read} read by it, \
             {dropped} dropped by the kernel from its full socket"
        );
        if on_bus as f64 != own + read + dropped {
            return Err(format!("frames unaccounted for: {account}"));
        }
        Ok((stats, t, account))
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(c) = self.controller.take() {
            let _ = c.finish();
        }
        if let Some(node) = self.node.take() {
            let _ = finish_node(node, &self.dir);
        }
    }
}

/// Frames sent on `iface` since it was made (every sender's, the kernel's count).
pub fn vcan_tx_packets(iface: &str) -> Result<u64, String> {
    let path = format!("/sys/class/net/{iface}/statistics/tx_packets");
    std::fs::read_to_string(&path)
        .map_err(|e| format!("{path}: {e}"))?
        .trim()
        .parse()
        .map_err(|e| format!("{path}: {e}"))
}

/// The node on vcan0 recording into a fresh `scratch(name)`, and, once it
/// runs, a controller playing `profile` for `secs` seconds. Nothing else may
/// send on vcan0 while they run but what the case adds (see [`Running::stop`]).
pub fn node_and_controller(name: &str, profile: &str, secs: f64) -> Result<Running, String> {
    let dir = scratch(name);
    let tx_before = vcan_tx_packets("vcan0")?;
    let node = start_node(&dir)?;
    let mut running = Running {
        dir,
        node: Some(node),
        controller: None,
        tx_before,
    };
    let config = config(&running.dir);
    running.controller = Some(Controller::start(
        &running.dir,
        "vcan0",
        &[],
        &["--config", &config.to_string_lossy(), "--profile", profile],
        secs,
    )?);
    Ok(running)
}

/// A Python peer that says `ready` on stderr once it has imported its
/// packages and opened the bus, then waits for a line on stdin: the case
/// starts the node in between (imports over the guest's 9p take 20-100 s,
/// and a node started first would spend them in command timeout, coasting).
pub struct ReadyPeer {
    child: Child,
    stderr: std::thread::JoinHandle<String>,
    what: &'static str,
}

impl ReadyPeer {
    /// Spawns `cmd` (stdio piped here) and waits up to 300 s for its `ready`.
    pub fn spawn(cmd: &mut Command, what: &'static str) -> Result<Self, String> {
        use std::io::BufRead;
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot run the {what}: {e}"))?;
        let (ready_tx, ready) = std::sync::mpsc::channel();
        let pipe = child.stderr.take().expect("stderr is piped");
        let stderr = std::thread::spawn(move || {
            let mut all = String::new();
            for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                if line == "ready" {
                    let _ = ready_tx.send(());
                }
                all.push_str(&line);
                all.push('\n');
            }
            all
        });
        let mut peer = Self {
            child,
            stderr,
            what,
        };
        // Imports over 9p: tens of seconds on a loaded machine.
        if ready.recv_timeout(Duration::from_secs(300)).is_err() {
            let _ = peer.child.kill();
            let _ = peer.child.wait();
            return Err(format!(
                "the {what} never said it was ready: {}",
                peer.stderr.join().unwrap_or_default()
            ));
        }
        Ok(peer)
    }

    /// Stops it (the case failed before it could go).
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Tells it to go, waits for it to finish, and returns its stdout.
    pub fn go(mut self) -> Result<Vec<u8>, String> {
        use std::io::Write;
        let go = self
            .child
            .stdin
            .take()
            .expect("stdin is piped")
            .write_all(b"go\n");
        let out = self.child.wait_with_output().map_err(|e| e.to_string())?;
        let err = self.stderr.join().unwrap_or_default();
        go.map_err(|e| format!("telling the {} to go: {e}", self.what))?;
        if !out.status.success() {
            return Err(format!("{} failed: {err}", self.what));
        }
        Ok(out.stdout)
    }
}
