//! `driveline tcu`: the transmission-controller stand-in on a CAN interface,
//! with fault injection, and the live tip-in-rate sweep (`--sweep-rate`).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};

use driveline_hil::can::map::CompiledMap;
use driveline_hil::can::socket::SocketCanBus;
use driveline_hil::can::Bus;
use driveline_hil::config::{self, Override};
use driveline_hil::quantity::Command;
use driveline_hil::tools::live_sweep::{self, RateSweep};
use driveline_hil::tools::tcu::{self, Window};

/// Arguments of `driveline tcu`.
#[derive(clap::Args)]
pub struct Args {
    /// SocketCAN interface.
    #[arg(long)]
    can: String,
    /// Config whose scenario and throttle map make the default profile.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `scenario` (the config's tip-in/out), `tip:FROM:TO:AT:RATE:HOLD` (%, %, s, %/s, s),
    /// `step:FROM:TO:AT`, `random:SEED:LENGTH` (a seeded random stream of holds and ramps over
    /// LENGTH s, for soaks), or `csv:FILE` (t_s,throttle_pct rows).
    #[arg(long, default_value = "scenario")]
    profile: String,
    /// Send commands this long, s.
    #[arg(long, default_value_t = 3.0, value_parser = super::non_negative_secs)]
    duration: f64,
    /// After the last command, go on receiving the node's frames this long, s (SIGINT or
    /// SIGTERM ends it early, after reading what has arrived). Says on stderr when the last
    /// command is sent: a test harness then stops the node and sees every frame it sent.
    #[arg(long, default_value_t = 0.0, value_parser = super::non_negative_secs)]
    linger: f64,
    /// Send bad CRCs during FROM:TO (s); repeatable.
    #[arg(long, value_name = "FROM:TO")]
    bad_crc: Vec<Window>,
    /// Freeze the alive counter during FROM:TO.
    #[arg(long, value_name = "FROM:TO")]
    frozen_counter: Vec<Window>,
    /// Skip counter values during FROM:TO.
    #[arg(long, value_name = "FROM:TO")]
    skip_counter: Vec<Window>,
    /// Send frames one byte short during FROM:TO.
    #[arg(long, value_name = "FROM:TO")]
    wrong_length: Vec<Window>,
    /// Send nothing during FROM:TO.
    #[arg(long, value_name = "FROM:TO")]
    silence: Vec<Window>,
    /// Send a command beyond its DBC range (valid counter and checksum) during FROM:TO.
    #[arg(long, value_name = "FROM:TO")]
    out_of_range: Vec<Window>,
    /// Ask for NM N·m of engine torque during FROM:TO (the controller's intervention,
    /// request active); repeatable. Needs a map whose command messages carry a torque request.
    #[arg(long, value_name = "FROM:TO:NM")]
    torque_request: Vec<tcu::TorqueRequest>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Sweep the tip-in rate (`scenario.tip.rise_rate_nm_per_s`, N·m/s): one run of the
    /// scenario per rate, as `driveline sweep --param` does offline, into `--out DIR/sweep.csv`.
    #[arg(
        long,
        value_name = "START:STOP:STEPS",
        requires = "out",
        conflicts_with_all = ["profile", "duration", "linger", "bad_crc", "frozen_counter", "skip_counter", "wrong_length", "silence", "out_of_range", "torque_request"]
    )]
    sweep_rate: Option<String>,
    /// Output directory of `--sweep-rate`: sweep.csv, sweep.json, tcu-sweep.json.
    #[arg(long, requires = "sweep_rate")]
    out: Option<PathBuf>,
    /// Cruise between the runs of `--sweep-rate`, s (default: from the slowest modal damping).
    #[arg(long, requires = "sweep_rate")]
    settle: Option<f64>,
    /// Override a config field (the node must run with the same overrides).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
}

/// Plays the profile (or the sweep) on the bus and prints what the node sent back.
pub fn run(a: Args) -> Result<()> {
    if let (Some(range), Some(out)) = (&a.sweep_rate, &a.out) {
        // Every check before the bus is opened: bad input sends nothing.
        let sweep = live_sweep::prepare(a.config.as_deref(), &a.set, range, a.settle)?;
        let mut bus = open(&a.can)?;
        let stop = super::stop_on_signal()?;
        return sweep_rate(sweep, &mut bus, &stop, out, a.json);
    }
    let cfg = config::load_or_embedded(a.config.as_deref(), &a.set)?;
    // The node's own map: its command messages are ours to send, its
    // messages ours to check.
    let compiled = CompiledMap::for_config(&cfg)?;
    for w in &compiled.warnings {
        eprintln!("warning: {w}");
    }
    let map = compiled.map;
    let profile = tcu::parse_profile(&a.profile, &cfg)?;
    if !a.torque_request.is_empty()
        && !map.receives(Command::TorqueRequestNm)
        && !map.receives(Command::TorqueRequestPct)
    {
        anyhow::bail!(
            "--torque-request: the command messages of {} carry no torque request",
            map.source
        );
    }
    if !a.bad_crc.is_empty() && map.rx.iter().all(|m| m.checksum.is_none()) {
        eprintln!(
            "warning: --bad-crc: no command message of {} has a checksum; a payload bit is flipped, which the node cannot catch",
            map.source
        );
    }
    let faults = tcu::FaultPlan {
        bad_crc: a.bad_crc,
        frozen_counter: a.frozen_counter,
        skipped_counter: a.skip_counter,
        wrong_length: a.wrong_length,
        silence: a.silence,
        out_of_range: a.out_of_range,
    };
    let period_s = tcu::command_period_s(&map);
    let mut stand_in = tcu::TcuStandIn::new(map, profile, faults).with_requests(a.torque_request);
    let mut bus = open(&a.can)?;
    let stop = super::stop_on_signal()?;
    let schedule = tcu::Schedule {
        period_s,
        duration_s: a.duration,
        linger_s: a.linger,
    };
    let (json, linger) = (a.json, a.linger);
    let summary = tcu::run_on_bus(
        &mut stand_in,
        &mut bus,
        &schedule,
        &stop,
        |c| {
            if !json {
                println!(
                    "t = {:8.4} s  clunk #{:<3} {} {} {} v = {:.4} m/s severity {:.3e} J",
                    c.t_s,
                    c.event_counter,
                    c.mesh,
                    c.flank,
                    c.sided,
                    c.impact_velocity_m_s,
                    c.severity_j
                );
            }
        },
        |s| {
            if linger > 0.0 {
                eprintln!(
                    "tcu: last command sent ({} in all); listening {linger} s more",
                    s.commands_sent
                );
            }
        },
    );
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("{}", tcu::describe(&summary));
    }
    Ok(())
}

fn open(iface: &str) -> Result<SocketCanBus> {
    SocketCanBus::open(iface).with_context(|| format!("opening CAN interface `{iface}`"))
}

/// `--sweep-rate`: warns why the live and offline tables may differ, plays the
/// sweep (one line per run on stdout, or the report as JSON at the end) and
/// writes `out`.
fn sweep_rate(
    mut sweep: RateSweep,
    bus: &mut impl Bus,
    stop: &AtomicBool,
    out: &Path,
    json: bool,
) -> Result<()> {
    let p = sweep.plan();
    for w in &p.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "driveline tcu --sweep-rate on {}: {} runs of {} s, {:.2} s settling pause{}, {:.2} s lead-in at {:.1} % throttle: {:.1} s in all",
        bus.name(),
        p.runs.len(),
        p.runs.first().map_or(0.0, |r| r.duration_s),
        p.settle_s,
        p.settle_basis.as_ref().map_or_else(String::new, |b| format!(
            " (mode {} at {:.2} Hz, ζ = {}: envelope τ = {:.3} s)",
            b.mode, b.frequency_hz, b.damping_ratio, b.envelope_time_constant_s
        )),
        p.lead_in_s,
        p.cruise_pct,
        sweep.end_s()
    );
    let meshes = p.meshes.clone();
    let total = p.runs.len();
    let planned_warnings = p.warnings.len();
    let mut clock = driveline_hil::rt::MonotonicClock;
    live_sweep::run_live(&mut sweep, bus, &mut clock, stop, |i, r| {
        if !json {
            println!("{}", live_sweep::describe_run(i, total, r, &meshes));
        }
    })?;
    let outcome = sweep.finish(bus.name())?;
    live_sweep::write_outcome(out, &outcome)?;
    // The plan's own warnings were printed at the start; these came from the bus.
    for w in outcome.report.warnings.iter().skip(planned_warnings) {
        eprintln!("warning: {w}");
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&outcome.report)?);
    } else {
        println!(
            "wrote {}/sweep.csv, sweep.json, tcu-sweep.json ({} lost clunk frames)",
            out.display(),
            outcome.report.lost_clunk_frames
        );
    }
    Ok(())
}
