//! `driveline map …`: signal maps — check one against its DBC, or write a
//! starter map for an ECU of a DBC.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use driveline_hil::can::dbc::read_dbc;
use driveline_hil::can::map::compile::{Compiled, VehicleContext};
use driveline_hil::can::map::template::template;
use driveline_hil::can::map::{CompiledMap, TxTrigger};
use driveline_hil::can::signal::{ByteOrder, SignalLayout, MAX_PAYLOAD_LEN};
use driveline_hil::config;
use driveline_hil::quantity::{Command, CommandValues, Quantity, QuantityValues};

/// `driveline map`'s subcommands.
#[derive(clap::Subcommand)]
pub enum Args {
    /// Compile a map against its DBC and print every mapped message: id, cycle,
    /// sender, each signal with its quantity or command, its conversion and one
    /// encoded sample frame. Exits non-zero, listing every mistake, if the map is wrong.
    Check {
        /// The map file (default: the config's `node.can_map`, else the built-in map
        /// of dbc/driveline-hil.dbc).
        #[arg(long)]
        map: Option<PathBuf>,
        /// The vehicle's run config: its map (unless `--map` names one) and its tyre
        /// radius (default: the embedded baseline).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Write a starter map for the ECU the node stands in for: its messages and
    /// signals, with the quantities their names and units suggest marked for
    /// the user to confirm.
    Template {
        /// The DBC.
        #[arg(long)]
        dbc: PathBuf,
        /// The ECU (a node of the DBC's BU_ list) the node stands in for.
        #[arg(long)]
        ecu: String,
        /// Where to write the map (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Runs a map subcommand.
pub fn run(a: Args) -> Result<()> {
    match a {
        Args::Check { map, config } => check(map, config),
        Args::Template { dbc, ecu, out } => {
            let parsed = read_dbc(&dbc)?;
            let name = dbc
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let text = template(&parsed, &name, &ecu)?;
            match out {
                Some(path) => {
                    std::fs::write(&path, text)
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    eprintln!(
                        "wrote {}; next: driveline map check --map {}",
                        path.display(),
                        path.display()
                    );
                }
                None => print!("{text}"),
            }
            Ok(())
        }
    }
}

fn check(map: Option<PathBuf>, config: Option<PathBuf>) -> Result<()> {
    let cfg = config::load_or_embedded(config.as_deref(), &[])?;
    let vehicle = VehicleContext {
        tyre_radius_m: cfg.node.tyre_radius_m,
    };
    let compiled = match &map {
        Some(path) => CompiledMap::load(path, vehicle),
        None => CompiledMap::for_config(&cfg),
    };
    let Compiled { map, warnings } = match compiled {
        Ok(c) => c,
        Err(e) => {
            // Every mistake, then the exit status.
            for w in &e.warnings {
                eprintln!("warning: {w}");
            }
            for err in &e.errors {
                eprintln!("error: {err}");
            }
            bail!(
                "{} error(s) in the signal map; nothing was sent",
                e.errors.len()
            );
        }
    };
    println!(
        "map {}\n  dbc {}\n  bus {:?}, driver demand {:?}, intervention {:?}{}",
        map.source,
        map.dbc,
        map.bus,
        map.torque.driver,
        map.torque.intervention,
        map.torque
            .reference_nm
            .map(|r| format!(", reference torque {r} N·m"))
            .unwrap_or_default()
    );
    for m in &map.rx {
        println!(
            "\nreceive {} {}  {} bytes, from {}, timeout {} ms ({:?}){}",
            m.name,
            id(m.id.id, m.id.extended),
            m.len,
            m.sender.as_deref().unwrap_or("?"),
            m.timeout_ms,
            m.on_timeout,
            if m.optional {
                ", optional: the timeout runs once it has been seen"
            } else {
                ""
            }
        );
        protocol(
            m.counter.as_ref().map(|c| (c.modulus, c.width_bits())),
            m.checksum.as_ref().map(|k| k.algorithm.name()),
        );
        let mut values = CommandValues::default();
        for s in &m.signals {
            println!(
                "  {:<28} {:<20} {}  ×{} → SI, limits [{}, {}]{}",
                s.name,
                s.command.name(),
                layout(&s.layout),
                s.to_si,
                s.limits.0,
                s.limits.1,
                s.mux.map(|p| format!(", page m{p}")).unwrap_or_default()
            );
            values.set(s.command, sample_command(s.command));
        }
        let mut data = [0u8; MAX_PAYLOAD_LEN];
        let len = usize::from(m.encode(&values, 1, &mut data));
        println!(
            "  sample (counter 1): {}#{}",
            id(m.id.id, m.id.extended),
            hex(&data[..len])
        );
    }
    let values = sample_quantities();
    for m in &map.tx {
        let when = match m.trigger {
            TxTrigger::Cycle => format!("every {} ms", m.cycle_ms),
            TxTrigger::Clunk => "on each clunk event".to_owned(),
        };
        println!(
            "\n{} {} {}  {} bytes{}, {when}, as {}",
            if m.restbus { "restbus" } else { "send" },
            m.name,
            id(m.id.id, m.id.extended),
            m.len,
            if m.fd { " (CAN FD)" } else { "" },
            m.sender.as_deref().unwrap_or("?")
        );
        protocol(
            m.counter.as_ref().map(|c| (c.modulus, c.width_bits())),
            m.checksum.as_ref().map(|k| k.algorithm.name()),
        );
        for (i, p) in m.pages.iter().enumerate() {
            if m.pages.len() > 1 {
                println!("  page {i}:");
            }
            for s in &p.signals {
                println!(
                    "  {:<28} {:<22} {}  SI ×{}",
                    s.name,
                    s.quantity.name(),
                    layout(&s.layout),
                    s.from_si
                );
            }
        }
        for (name, v) in &m.constants {
            println!("  {name:<28} constant {v}");
        }
        for page in 0..m.pages.len() {
            let mut data = [0u8; MAX_PAYLOAD_LEN];
            let len = usize::from(m.encode(page, &values, page as u32 + 1, &mut data));
            println!(
                "  sample (counter {}): {}#{}",
                page + 1,
                id(m.id.id, m.id.extended),
                hex(&data[..len])
            );
        }
    }
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let restbus = map.tx.iter().filter(|m| m.restbus).count();
    println!(
        "\nok: {} received and {} sent messages ({} of them restbus); samples encode the middle of each quantity's operating range",
        map.rx.len(),
        map.tx.len(),
        restbus
    );
    Ok(())
}

fn protocol(counter: Option<(u32, u8)>, checksum: Option<&str>) {
    match (counter, checksum) {
        (None, None) => println!("  no counter, no checksum"),
        (c, k) => println!(
            "  counter {}, checksum {}",
            c.map_or("none".to_owned(), |(m, w)| format!("{w} bits mod {m}")),
            k.unwrap_or("none")
        ),
    }
}

fn layout(l: &SignalLayout) -> String {
    format!(
        "{}|{}@{}{} ({},{})",
        l.start_bit(),
        l.bit_len(),
        if l.byte_order() == ByteOrder::Intel {
            1
        } else {
            0
        },
        if l.is_signed() { "-" } else { "+" },
        l.factor(),
        l.offset()
    )
}

fn id(id: u32, extended: bool) -> String {
    if extended {
        format!("{id:08X}")
    } else {
        format!("{id:03X}")
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

fn sample_quantities() -> QuantityValues {
    let mut v = QuantityValues::default();
    for q in Quantity::ALL {
        let x = q.operating_range().map_or(1.0, |(lo, hi)| 0.5 * (lo + hi));
        v.set(q, x);
    }
    v
}

fn sample_command(c: Command) -> f64 {
    match c {
        Command::ThrottlePct | Command::TorqueRequestPct => 25.0,
        Command::TorqueRequestNm => 100.0,
        Command::RequestActive | Command::GearRequest => 1.0,
        Command::BrakeTorqueNm => 500.0,
        Command::GradePct => 4.0,
        Command::ClutchCapacityNm => 200.0,
    }
}
