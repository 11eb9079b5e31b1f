//! `plant-proc`: the plant emulator process of a tsm-rt stack (see `plant-proc --help`).

use clap::Parser;

#[global_allocator]
static ALLOCATOR: shared_types::alloc_count::CountingAllocator = shared_types::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    shared_types::child::init_logging();
    plant_proc::process::run(plant_proc::process::PlantArgs::parse())
}
