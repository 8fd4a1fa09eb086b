//! The `seabo` binary: a thin wrapper over [`seabo_cli::run`], plus the Ctrl-C handler that
//! only a standalone process may install.

fn main() {
    seabo_cli::install_ctrlc_handler();
    std::process::exit(seabo_cli::run(std::env::args_os()));
}
