//! The `seabo` binary: a thin wrapper over [`seabo_cli::run`].

fn main() {
    std::process::exit(seabo_cli::run(std::env::args_os()));
}
