//! A counting global allocator for the stack's processes: it lets `plant-proc` and
//! `controller-proc` prove, on every run, that their steady-state loops allocate nothing
//! (the count is reported to the supervisor and lands in summary.json).
//!
//! Installed, it counts every allocation (this doc-test is its own binary and installs it):
//!
//! ```
//! use tsm_runtime::alloc_count::{allocations, CountingAllocator};
//!
//! #[global_allocator]
//! static A: CountingAllocator = CountingAllocator;
//!
//! fn main() {
//!     let before = allocations();
//!     let v = std::hint::black_box(vec![1_u8; 16]);
//!     assert_eq!(allocations() - before, 1, "one allocation between two reads counts one");
//!     let before = allocations();
//!     std::hint::black_box(v.iter().map(|&x| u64::from(x)).sum::<u64>());
//!     assert_eq!(allocations(), before, "code that does not allocate leaves the count alone");
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting allocations and reallocations (one relaxed atomic add each).
pub struct CountingAllocator;

// SAFETY: forwards to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations so far in this process (0 forever if the counting allocator is not installed).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}
