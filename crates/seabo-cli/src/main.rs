//! The `seabo` binary: a thin wrapper over [`seabo_cli::run`], plus the Ctrl-C handler that
//! only a standalone process may install.

/// mimalloc keeps the trainer's MiB-sized tensors instead of returning them to the kernel.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    seabo_cli::install_ctrlc_handler();
    std::process::exit(seabo_cli::run(std::env::args_os()));
}
