//! `plant-proc`: the plant emulator process of a tsm-rt stack (see `plant-proc --help`).

use clap::Parser;

#[global_allocator]
static ALLOCATOR: shared_types::alloc_count::CountingAllocator = shared_types::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
    plant_proc::process::run(plant_proc::process::PlantArgs::parse())
}
