//! A counting global allocator for the tests that hold a sample path to no allocation: the
//! test binary installs it (`#[global_allocator] static GLOBAL: Counting = Counting;`) and
//! reads [`allocations`] around the calls it judges.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting each allocation of the calling thread.
pub struct Counting;

thread_local! {
    /// Allocations made by this thread (the test harness's own threads allocate too).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// This thread's allocations so far. Read through `black_box`: the optimiser may assume
/// allocator calls touch no other memory and move a plain read across them.
#[inline(never)]
pub fn allocations() -> usize {
    std::hint::black_box(ALLOCATIONS.with(Cell::get))
}

// SAFETY: every call is forwarded unchanged to the system allocator; the count is a
// thread-local that never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}
