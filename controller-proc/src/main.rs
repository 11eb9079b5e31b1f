//! `controller-proc`: the controller process of a tsm-rt stack (see `controller-proc --help`).

use clap::Parser;

#[global_allocator]
static ALLOCATOR: tsm_runtime::alloc_count::CountingAllocator = tsm_runtime::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    tsm_runtime::child::init_logging();
    controller_proc::process::run(controller_proc::process::ControllerArgs::parse())
}
