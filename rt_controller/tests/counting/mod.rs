//! A counting global allocator for the allocation tests and the client benchmark: it forwards
//! every call to the system allocator and counts heap operations (allocations,
//! deallocations, reallocations) on threads that armed it, so tests running in parallel never
//! see each other's.
//!
//! Included by `tests/alloc_free_cycle.rs` (`mod counting;`) and `benches/fci_clients.rs`
//! (through `#[path]`); it installs itself as the binary's global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The allocator.
pub struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

/// Counts one heap operation if this thread is armed.
fn note() {
    if ARMED.with(|a| a.get()) {
        COUNT.with(|c| c.set(c.get() + 1));
    }
}

/// Heap operations counted on this thread so far.
pub fn counted() -> u64 {
    COUNT.with(|c| c.get())
}

/// Starts (`true`) or stops counting on this thread.
pub fn arm(armed: bool) {
    ARMED.with(|a| a.set(armed));
}

/// Runs `f` counting this thread's heap operations; returns its result and the count.
#[allow(dead_code)] // the benchmark counts from inside the client's callback instead
pub fn count_on_this_thread<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = counted();
    arm(true);
    let out = f();
    arm(false);
    (out, counted() - before)
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
