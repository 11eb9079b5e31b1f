//! Cross-crate tests of tsm-rt: the thesis traces and claims, the plants, the laws, the link,
//! the URDF dynamics against Pinocchio, and the no-allocation proofs.
//!
//! One test binary with a module per subject, so that `cargo test --release` links one
//! thin-LTO binary here instead of ten. Run one subject with
//! `cargo test --release -p tsm-tests --test cross link::`.

/// Allocations are counted per thread (`tsm_tests::count_allocations`), so the allocation
/// tests stay exact while the harness runs other tests beside them.
#[global_allocator]
static GLOBAL: tsm_tests::ThreadCountingAllocator = tsm_tests::ThreadCountingAllocator;

mod dynamics_alloc;
mod dynamics_reference;
mod ingest_alloc;
mod ipc_alloc;
mod laws;
mod link;
mod no_allocation;
mod robots;
mod standard_plant;
mod thesis_claims;
mod thesis_reference;
