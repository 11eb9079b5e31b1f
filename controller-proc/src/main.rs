//! `controller-proc`: the controller process of a tsm-rt stack (see `controller-proc --help`).

use clap::Parser;

#[global_allocator]
static ALLOCATOR: shared_types::alloc_count::CountingAllocator = shared_types::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    shared_types::child::init_logging();
    controller_proc::process::run(controller_proc::process::ControllerArgs::parse())
}
