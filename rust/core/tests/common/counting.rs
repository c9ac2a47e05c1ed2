//! A counting global allocator for the allocation tests (`zero_alloc.rs`, `integrate_alloc.rs`,
//! `train_seds_alloc.rs`, `tick_alloc.rs`, `latent.rs`): each test crate installs it with
//! `#[global_allocator] static GLOBAL: Counting = Counting;` and counts on its own thread only.
#![allow(unsafe_code)] // a GlobalAlloc impl is unsafe by definition; test-only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The allocator: forwards to `System`, counting allocations and reallocations.
pub struct Counting;

/// Allocations (and reallocations) counted so far on threads that turned counting on.
pub static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread counts: the test harness's main thread may allocate at any
    // time (e.g. its "running for over 60 seconds" notice on a loaded machine), which made the
    // global count flaky. A const-initialised Cell<bool> has no destructor and never allocates.
    pub static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        System.realloc(p, l, n)
    }
}

/// The allocations `f` makes on this thread (counting on only while it runs).
#[allow(dead_code)] // not every test crate that installs the allocator counts through it
pub fn allocations(f: impl FnOnce()) -> usize {
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    f();
    let n = ALLOCS.load(Ordering::SeqCst) - before;
    COUNTING.with(|c| c.set(false));
    n
}
