//! `seabo convert`: D4RL HDF5 -> Minari, and Minari between its storage formats (hdf5, arrow, parquet).

use anyhow::{Context, Result};
use seabo_data::{Format, Source};

use crate::args::{D4rlArgs, OutputArgs, RootArgs};

/// Arguments of `seabo convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset to convert: a D4RL .hdf5 file, a Minari id or a dataset folder.
    pub dataset: String,
    /// Id of the new Minari dataset.
    #[arg(long)]
    pub out: String,
    /// Storage format of the new dataset: hdf5, arrow or parquet [default: arrow for a Minari hdf5 source, hdf5 otherwise].
    #[arg(long, value_parser = super::annotate::parse_format)]
    pub format: Option<Format>,
    /// Replace the output dataset if it exists.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub d4rl: D4rlArgs,
    #[command(flatten)]
    pub root: RootArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Runs `seabo convert`.
pub fn run(a: &Args) -> Result<()> {
    let source = seabo_data::resolve(&a.dataset).with_context(|| format!("cannot open {}", a.dataset))?;
    let format = a.format.unwrap_or(match source {
        Source::Minari { format: Format::Hdf5, .. } => Format::Arrow,
        _ => Format::Hdf5,
    });
    let opts = seabo_data::ConvertOptions {
        dataset: a.dataset.clone(),
        out_id: a.out.clone(),
        format,
        force: a.force,
        root: a.root.root.clone(),
        d4rl: a.d4rl.options(),
    };
    let report =
        seabo_data::convert(&opts, &a.output.progress()).with_context(|| format!("cannot convert {}", a.dataset))?;
    if a.output.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "wrote {} ({}, {} episodes, {} steps) to {} in {:.2} s",
            report.out_id,
            report.format,
            report.episodes,
            report.steps,
            report.path.display(),
            report.seconds
        );
    }
    Ok(())
}
