//! `plant-proc`: the plant emulator process of a tsm-rt stack (see `plant-proc --help`).

use clap::Parser;

#[global_allocator]
static ALLOCATOR: tsm_runtime::alloc_count::CountingAllocator = tsm_runtime::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    tsm_runtime::child::init_logging();
    plant_proc::process::run(plant_proc::process::PlantArgs::parse())
}
