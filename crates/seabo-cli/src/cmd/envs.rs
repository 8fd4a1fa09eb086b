//! `seabo envs`: the registered environments and the defaults they give the other commands.

use anyhow::Result;

use crate::args::OutputArgs;

/// Arguments of `seabo envs`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Runs `seabo envs`.
pub fn run(a: &Args) -> Result<()> {
    let specs = seabo_envs::all()?;
    if a.output.json {
        println!("{}", serde_json::to_string(&specs)?);
        return Ok(());
    }
    println!("{:<22} {:<16} {:<30} config", "id", "base env", "default expert");
    for s in &specs {
        let c = &s.seabo;
        let expert = match &s.expert_dataset {
            Some(d) if s.expert_episodes == 1 => d.clone(),
            Some(d) => format!("{d} (best {})", s.expert_episodes),
            None => "-".into(),
        };
        println!(
            "{:<22} {:<16} {:<30} mode {} k {} alpha {} beta {} metric {}{}",
            s.id, s.base_id, expert, c.mode, c.k, c.alpha, c.beta, c.metric,
            if c.divide_by_action_dim { "" } else { " no-action-dim" }
        );
    }
    println!("\n`seabo annotate` uses a dataset's env spec for the expert and config flags you leave out;");
    println!("`import seabo` registers these ids with Gymnasium (gymnasium.make(\"SEABO-Hopper\")).");
    Ok(())
}
