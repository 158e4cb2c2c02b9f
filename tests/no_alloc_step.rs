//! The step loop allocates nothing: a counting global allocator around many
//! steps of every scheme, with the clunk detector, through real clunks.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use driveline_hil::clunk::ClunkDetector;
use driveline_hil::config::load_embedded;
use driveline_hil::solver::{Scheme, SolverSettings, Stepper};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only the test thread's allocations count: the harness's own threads are not the loop.
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_through_clunks_allocates_nothing() {
    let cfg = load_embedded(&[]).unwrap();
    let p = &cfg.scenario.mean_torque;
    for scheme in Scheme::ALL {
        let mut st = Stepper::new(
            &cfg.model,
            SolverSettings {
                scheme,
                ..cfg.solver
            },
        )
        .unwrap();
        let (th, w) = cfg
            .model
            .steady_state(p.at(0.0), cfg.initial_engine_speed_rad_s)
            .unwrap();
        st.set_state(&th, &w, p.at(0.0), 0).unwrap();
        let mut det = ClunkDetector::new(&cfg.model, cfg.clunk);
        let mut notices = 0u32;
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        // Through the tip-out and its clunks (0.73–1.1 s).
        for k in 1..=110_000u64 {
            let rep = st.step(p.at(k as f64 * 1e-5));
            det.process(&rep, st.time_s(), |_| notices += 1);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(notices > 0, "{scheme:?}: the run must pass through clunks");
        assert!(st.counts().contact_switches > 0);
        assert_eq!(
            after - before,
            0,
            "{scheme:?}: {} allocations in the step loop",
            after - before
        );
    }
}
