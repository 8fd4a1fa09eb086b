//! The `seabo` command: `annotate`, `convert`, `info`, `train`, `eval`, `finetune`, `envs`, `completions`,
//! and `sweep` and `report` (handed to Python).
//!
//! A library so that the Python package can expose the same command (`seabo` console script)
//! by calling [`run`]. One module per subcommand under [`cmd`]; add a subcommand by adding a
//! module and a variant to [`Command`].

use std::ffi::OsString;

use clap::{Parser, Subcommand};

pub mod args;
pub mod cmd;
pub mod plot;

/// `seabo`: SEABO rewards for offline RL datasets (Minari, D4RL).
#[derive(Debug, Parser)]
#[command(name = "seabo", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands. Those with numeric flags take negative numbers as values (`--beta -1`), so
/// that the range check names the flag instead of clap calling `-1` an unexpected argument.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Relabel a dataset's rewards with SEABO and write it as a new Minari dataset.
    #[command(allow_negative_numbers = true)]
    Annotate(cmd::annotate::Args),
    /// Convert D4RL HDF5 to Minari, or Minari hdf5 <-> arrow (rewards untouched).
    #[command(allow_negative_numbers = true)]
    Convert(cmd::convert::Args),
    /// Episodes, steps, spaces and return statistics; SEABO reward agreement with --expert.
    #[command(allow_negative_numbers = true)]
    Info(cmd::info::Args),
    /// Train IQL, TD3+BC, ReBRAC or BC on a dataset's rewards or SEABO rewards; evaluate in the dataset's Gymnasium env.
    #[command(allow_negative_numbers = true)]
    Train(Box<cmd::train::TrainArgs>),
    /// Evaluate a `seabo train` run's checkpoint in Gymnasium.
    #[command(allow_negative_numbers = true)]
    Eval(cmd::train::EvalArgs),
    /// Continue a trained IQL or TD3+BC run online in a Gymnasium env (`--env SEABO-Hopper`: SEABO's reward).
    #[command(allow_negative_numbers = true)]
    Finetune(Box<cmd::finetune::FinetuneArgs>),
    /// List the registered environments (envs/*.toml) and the defaults they give.
    Envs(cmd::envs::Args),
    /// Run a grid of trainings (datasets x methods x seeds) on Ray: `seabo sweep SWEEP.toml` (Python; needs seabo[sweep]).
    Sweep(cmd::python::Args),
    /// Tables with bootstrap CIs, aggregate statistics and plots of finished runs: `seabo report SWEEP_DIR` (Python).
    Report(cmd::python::Args),
    /// Print a shell completion script: `seabo completions bash > ~/.local/share/bash-completion/completions/seabo`.
    Completions {
        /// The shell: bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
}

/// Exit code for a run stopped by Ctrl-C.
pub const EXIT_INTERRUPTED: i32 = 130;

/// Parses `args` (the first item is the program name), runs the subcommand and returns the
/// process exit code: 0 success, 1 error (printed on stderr), 2 usage error, 130 interrupted.
///
/// Installs no signal handler: long loops stop when [`seabo_data::atomic::check_cancel`] says
/// so, i.e. when the embedder asked for it: the `seabo` binary by calling
/// [`seabo_data::atomic::request_cancel`] from its Ctrl-C handler ([`install_ctrlc_handler`]),
/// the Python bindings through a probe of Python's own signal handling. An earlier request is
/// cleared first, so every call starts uninterrupted.
pub fn run<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            let code = e.exit_code();
            let _ = e.print();
            return code;
        }
    };
    seabo_data::atomic::reset_cancel();
    let result = match &cli.command {
        Command::Annotate(a) => cmd::annotate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Train(a) => cmd::train::run_train(a),
        Command::Eval(a) => cmd::train::run_eval(a),
        Command::Finetune(a) => cmd::finetune::run(a),
        Command::Envs(a) => cmd::envs::run(a),
        Command::Sweep(a) => return exit_code(cmd::python::run("sweep", a)),
        Command::Report(a) => return exit_code(cmd::python::run("report", a)),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(*shell, &mut Cli::command(), "seabo", &mut std::io::stdout());
            Ok(())
        }
    };
    exit_code(result.map(|()| 0))
}

/// The exit code of a command's result: its own on success, 1 on an error (printed on stderr),
/// 130 when it was interrupted.
fn exit_code(result: anyhow::Result<i32>) -> i32 {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            if is_interrupted(&e) {
                EXIT_INTERRUPTED
            } else {
                1
            }
        }
    }
}

/// Whether `e` is a stop on request (Ctrl-C) anywhere in its chain.
pub fn is_interrupted(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        matches!(c.downcast_ref::<seabo_data::DataError>(), Some(seabo_data::DataError::Interrupted))
            || c.downcast_ref::<seabo_learn::LearnError>().is_some_and(|l| l.is_interrupted())
    })
}

/// For a standalone process only (the `seabo` binary): makes the first Ctrl-C stop the running
/// command cleanly (partial output removed, exit code 130) and a second one exit at once.
/// It takes SIGINT for the rest of the process, so embedders (Python) must not call it.
pub fn install_ctrlc_handler() {
    let _ = ctrlc::set_handler(|| {
        static HITS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        if HITS.fetch_add(1, std::sync::atomic::Ordering::SeqCst) > 0 {
            std::process::exit(EXIT_INTERRUPTED);
        }
        eprintln!("\ninterrupted: stopping and removing partial output (Ctrl-C again to force)");
        seabo_data::atomic::request_cancel();
    });
}

#[cfg(test)]
mod tests {
    /// No two flags of a subcommand share a long name (clap checks this only in debug
    /// builds, and the test suite runs in release).
    #[test]
    fn flag_names_are_unique() {
        use clap::CommandFactory;
        for sub in super::Cli::command().get_subcommands() {
            let mut longs: Vec<&str> = sub.get_arguments().filter_map(|a| a.get_long()).collect();
            let n = longs.len();
            longs.sort_unstable();
            longs.dedup();
            assert_eq!(longs.len(), n, "`seabo {}` has a flag twice: {longs:?}", sub.get_name());
        }
    }

    /// The defaults the SEABO reward flags document (`[default: X]` in `seabo annotate --help`)
    /// are the kernel config's `Default`, so help and behaviour cannot drift apart.
    #[test]
    fn documented_reward_defaults_are_the_configs() {
        use clap::CommandFactory;
        let defaults = serde_json::to_value(seabo_core::SeaboConfig::default()).unwrap();
        let cmd = super::Cli::command();
        let annotate = cmd.find_subcommand("annotate").expect("annotate");
        let mut checked = 0;
        for arg in annotate.get_arguments() {
            let (Some(long), Some(help)) = (arg.get_long(), arg.get_help()) else { continue };
            let help = help.to_string();
            let Some(documented) = help.rsplit_once("[default: ").map(|(_, d)| d.trim_end_matches(['.', ']'])) else {
                continue;
            };
            // "the dataset env's spec (`seabo envs`), else 1.0": the config's default is the last
            let documented = documented.rsplit_once(", else ").map_or(documented, |(_, d)| d);
            let Some(value) = defaults.get(long) else { continue };
            let want = match value {
                serde_json::Value::String(s) => s.clone(),
                v => v.to_string(),
            };
            let num = |s: &str| s.parse::<f64>().ok();
            let same = documented == want || (num(documented).is_some() && num(documented) == num(&want));
            assert!(same, "--{long} documents [default: {documented}], SeaboConfig::default() has {want}");
            checked += 1;
        }
        assert!(checked >= 6, "only {checked} documented reward defaults found");
    }
}
