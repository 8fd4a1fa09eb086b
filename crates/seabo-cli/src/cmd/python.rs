//! `seabo sweep` and `seabo report`: written in Python (`seabo.sweep`, `seabo.report`; Ray and
//! matplotlib live there), so the binary hands them to the Python that has seabo installed.
//! The `seabo` console script of the Python package dispatches them itself; this is the path of
//! a `cargo install`ed binary.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result};

/// Everything after the subcommand, passed on untouched (`--help` included).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct Args {
    /// Arguments of the Python command (`seabo sweep --help` lists them).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    pub args: Vec<OsString>,
}

/// The interpreter: `$SEABO_PYTHON`, else the active virtual environment's, else `python3`.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("SEABO_PYTHON") {
        return p.into();
    }
    if let Some(venv) = std::env::var_os("VIRTUAL_ENV") {
        let p = PathBuf::from(venv).join("bin").join("python");
        if p.exists() {
            return p;
        }
    }
    "python3".into()
}

/// Runs `python -m seabo COMMAND ARGS...` in place of this process (Unix) or as a child whose
/// exit code becomes ours.
pub fn run(command: &str, a: &Args) -> Result<i32> {
    let py = python();
    let found = Command::new(&py)
        .args(["-c", "import importlib.util, sys; sys.exit(importlib.util.find_spec('seabo') is None)"])
        .status();
    if !found.is_ok_and(|s| s.success()) {
        anyhow::bail!(
            "`seabo {command}` runs in Python, and {} has no seabo package: pip install \"seabo[sweep]\" \
             there, or set SEABO_PYTHON (or activate the virtual environment) to a Python that has it",
            py.display()
        );
    }
    let mut cmd = Command::new(&py);
    cmd.args(["-m", "seabo", command]).args(&a.args);
    let hint = || format!("cannot start `{} -m seabo {command}`", py.display());
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        let err = cmd.exec(); // returns only on failure
        Err(err).with_context(hint)
    }
    #[cfg(not(unix))]
    {
        let status = cmd.status().with_context(hint)?;
        Ok(status.code().unwrap_or(1))
    }
}
