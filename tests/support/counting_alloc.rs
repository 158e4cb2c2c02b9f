//! A counting global allocator, for the tests that a loop allocates nothing
//! (`tests/node_loop.rs`, `tests/no_alloc_step.rs`, `tests/telemetry_ipc.rs`,
//! `tests/can_codec.rs`, `tests/can_map.rs`).
//!
//! Included with `#[path = "support/counting_alloc.rs"] mod counting_alloc;`,
//! which makes it the test binary's global allocator: the system allocator,
//! with every allocation (zeroed ones included) and reallocation counted on
//! a thread inside [`allocations_in`]. Frees are not counted (freeing is not
//! what the loops must avoid; allocating is). The count is the thread's own:
//! only the calling thread's allocations count, the harness's threads and
//! the other tests running beside are not the loop.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // Const-initialised without a destructor, so the allocator may use them
    // at any time in the thread's life, without allocating itself.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    // Counted here and forwarded whole: the default would count it too (it
    // calls `alloc`), but would zero by hand what calloc hands out zeroed.
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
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

/// Runs `f` on this thread and returns its result with the allocations and
/// reallocations it made on this thread.
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCATIONS.with(Cell::get);
    // Restored, not cleared, afterwards: a call inside another keeps the outer one counting.
    let was = COUNTING.with(|c| c.replace(true));
    let r = f();
    COUNTING.with(|c| c.set(was));
    (r, ALLOCATIONS.with(Cell::get) - before)
}
