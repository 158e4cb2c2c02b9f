//! The clutches, the torque converter and the gear in telemetry (issue 15
//! item 8): the frame samples the node's telemetry tap builds for the
//! converter car with its lock-up clutch closed and the six-speed gearbox,
//! driven through its 2→3 power-on upshift by the scenario's controller over
//! CAN, hold the drivetrain's own values frame by frame — 2nd, then the
//! shift's phases with the on-coming clutch in its slot, then 3rd — with the
//! converter locked (speed ratio 1) and the lock-up clutch stuck throughout.
//!
//! The samples are taken from the tap's queues, where the publisher thread
//! would take them, so no iceoryx2 service is needed.

use std::path::Path;
use std::sync::Arc;

use driveline_hil::can::map::CompiledMap;
use driveline_hil::can::BusCounters;
use driveline_hil::node::executive::{FrameInfo, FrameObserver};
use driveline_hil::node::{NodeCore, NodeSink};
use driveline_hil::plant::solver::ClutchState;
use driveline_hil::rt::sched::RtReport;
use driveline_hil::rt::Nanos;
use driveline_hil::telemetry::payload::{
    clutch_code, FrameSample, StatusSample, CLUTCH_NONE, CLUTCH_STUCK, GEAR_SLOT, ONCOMING_SLOT,
};
use driveline_hil::telemetry::{TelemetryOptions, TelemetryQueues, TelemetryTap};
use driveline_hil::tools::tcu::scenario_stand_in;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

/// The node's frames go nowhere; only telemetry is looked at.
struct Nowhere;
impl NodeSink for Nowhere {
    fn send(&mut self, _: driveline_hil::can::CanFrame) {}
}

/// What the drivetrain itself says about one frame, read beside the sample.
struct Truth {
    gear: u8,
    requested: u8,
    phase: u8,
    /// State and slip of the lock-up clutch, the engaged gear's and (in a
    /// shift) the on-coming gear's, by the drivetrain's own clutch indices.
    clutches: Vec<(u8, f64)>,
}

struct Run {
    frames: Vec<(FrameSample, Truth)>,
    status: Vec<StatusSample>,
    /// Allocations in the tap's per-frame work.
    allocs: u64,
}

fn run_converter_upshift() -> Run {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/converter-upshift.toml");
    // The config closes the lock-up clutch with the scenario's
    // `clutch_capacity_nm` (a constant 1000 N·m), which the scenario's
    // controller sends as the `clutch_capacity` command (TCU_ClutchCmd).
    let cfg = driveline_hil::config::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let mut core = NodeCore::new(&cfg, map()).unwrap();
    let mut tcu = scenario_stand_in(&cfg, map());
    let queues = Arc::new(TelemetryQueues::new(false));
    let mut tap = TelemetryTap::new(
        &cfg,
        &TelemetryOptions {
            instance: format!("test-{}-clutches", std::process::id()),
            steps: false,
            interface: "in-process".into(),
        },
        &RtReport::default(),
        queues.clone(),
    )
    .unwrap();
    let n_el = cfg.model.powertrain.element_clutch_count();
    assert_eq!(n_el, 1, "the lock-up clutch is the only clutch element");
    let mut sink = Nowhere;
    let mut run = Run {
        frames: Vec::new(),
        status: Vec::new(),
        allocs: 0,
    };
    let frames = (cfg.scenario.duration_s / cfg.node.frame_period_s).round() as u64;
    for k in 0..frames {
        tcu.frames_at(k as f64 * cfg.node.frame_period_s, &mut |f| {
            core.receive(&f, &mut sink);
        });
        core.run_frame(true, &mut sink);
        let info = FrameInfo {
            frame_index: k,
            wake_latency_ns: 0,
            compute_ns: 0,
            catch_up_remaining: 0,
            started: Nanos(0),
            now: Nanos(k * 1_000_000),
            overruns: 0,
            skipped_frames: 0,
            outbox_dropped: 0,
            bus: BusCounters::default(),
        };
        let ((), allocs) = counting_alloc::allocations_in(|| tap.frame(&core, &info));
        run.allocs += allocs;
        let d = core.drivetrain();
        let clutch = |i: usize| (clutch_code(d.clutch_state(i)), d.clutch_slip_rad_s(i));
        let mut clutches = vec![clutch(0), clutch(n_el + usize::from(d.gear()) - 1)];
        if let Some(sh) = d.shift() {
            clutches.push(clutch(n_el + usize::from(sh.to) - 1));
        }
        let truth = Truth {
            gear: d.gear(),
            requested: d.requested_gear(),
            phase: d.shift_phase().code(),
            clutches,
        };
        let sample = queues.pop_frame().expect("a frame sample per frame");
        assert!(queues.pop_frame().is_none(), "one sample per frame");
        run.frames.push((sample, truth));
        run.status
            .extend(std::iter::from_fn(|| queues.pop_status()));
    }
    assert_eq!(queues.dropped(), 0);
    // The lock-up clutch's own state, as the solver has it, at the end.
    assert_eq!(core.drivetrain().clutch_state(0), ClutchState::Stuck);
    run
}

#[test]
fn frames_show_the_gear_the_shift_the_locked_converter_and_the_clutches() {
    let run = run_converter_upshift();
    assert_eq!(run.frames.len(), 1600);

    // The status names the slots and says what the frames carry.
    let st = run.status.first().expect("a status with the first frame");
    assert_eq!(st.clutches(), ["lockup", GEAR_SLOT, ONCOMING_SLOT]);
    assert!(st.has_converter());
    assert_eq!(st.gear_count, 6);

    // Every frame is the drivetrain's own values, slot by slot.
    for (f, t) in &run.frames {
        let at = f.sim_time_s;
        assert_eq!(f.n_clutches, 3, "t = {at}");
        assert_eq!(
            (f.gear, f.requested_gear, f.shift_phase),
            (t.gear, t.requested, t.phase),
            "t = {at}"
        );
        for (k, &(state, slip)) in t.clutches.iter().enumerate() {
            assert_eq!(f.clutch_state[k], state, "slot {k} at t = {at}");
            assert_eq!(f.clutch_slip_rad_s[k], slip, "slot {k} at t = {at}");
        }
        if t.clutches.len() == 2 {
            // No shift: the on-coming slot holds nothing, and says so.
            assert_eq!(f.clutch_state[2], CLUTCH_NONE, "t = {at}");
            assert_eq!(
                (
                    f.clutch_slip_rad_s[2],
                    f.clutch_torque_nm[2],
                    f.clutch_capacity_nm[2]
                ),
                (0.0, 0.0, 0.0),
                "t = {at}"
            );
        }
        // The lock-up clutch holds, so the converter turns as one piece: a
        // stuck clutch is a stiff spring, whose twist rate moves the speed
        // ratio by a few per cent in the shift (open, it sits at 0.7–0.8).
        assert_eq!(f.clutch_state[0], CLUTCH_STUCK, "t = {at}");
        assert_eq!(f.clutch_capacity_nm[0], 1000.0, "t = {at}");
        assert!(
            (f.converter_speed_ratio - 1.0).abs() < 0.05,
            "speed ratio {} at t = {at}",
            f.converter_speed_ratio
        );
        assert!(f.clutch_state[3] == 0 && f.clutch_slip_rad_s[3] == 0.0);
    }

    let mean_sr = run
        .frames
        .iter()
        .map(|(f, _)| f.converter_speed_ratio)
        .sum::<f64>()
        / run.frames.len() as f64;
    assert!((mean_sr - 1.0).abs() < 1e-3, "mean speed ratio {mean_sr}");

    // 2nd up to the request at 0.6 s, its clutch stuck.
    let before: Vec<_> = run
        .frames
        .iter()
        .filter(|(f, _)| f.sim_time_s < 0.599)
        .collect();
    assert!(before.len() > 500);
    for (f, _) in &before {
        assert_eq!((f.gear, f.requested_gear, f.shift_phase), (2, 2, 0));
        assert_eq!(f.clutch_state[1], CLUTCH_STUCK, "t = {}", f.sim_time_s);
    }

    // The shift: 2nd to 3rd through its phases, the on-coming clutch in its
    // slot taking the torque over.
    let shifting: Vec<&FrameSample> = run
        .frames
        .iter()
        .map(|(f, _)| f)
        .filter(|f| f.shift_phase != 0)
        .collect();
    assert!(!shifting.is_empty(), "no frame shows a shift");
    let start = shifting[0].sim_time_s;
    assert!(
        (start - 0.6).abs() < 2.5e-3,
        "the shift shows from {start} s"
    );
    for f in &shifting {
        assert_eq!((f.gear, f.requested_gear), (2, 3), "t = {}", f.sim_time_s);
        assert_ne!(f.clutch_state[2], CLUTCH_NONE, "t = {}", f.sim_time_s);
    }
    let mut phases: Vec<u8> = run.frames.iter().map(|(f, _)| f.shift_phase).collect();
    phases.dedup();
    assert!(
        phases == [0, 2, 3, 0] || phases == [0, 1, 2, 3, 0],
        "phases in order {phases:?}"
    );
    assert!(
        shifting
            .iter()
            .any(|f| f.clutch_capacity_nm[2] > 0.0 && f.clutch_torque_nm[2].abs() > 0.0),
        "the on-coming clutch never carries torque"
    );

    // 3rd at the end, its clutch stuck in the engaged slot.
    let (last, _) = run.frames.last().unwrap();
    assert_eq!(
        (last.gear, last.requested_gear, last.shift_phase),
        (3, 3, 0)
    );
    assert_eq!(last.clutch_state[1], CLUTCH_STUCK);
    assert_eq!(last.clutch_state[2], CLUTCH_NONE);

    // Building the samples allocates nothing, through the shift too.
    assert_eq!(run.allocs, 0, "{} allocations in the tap", run.allocs);
}
