//! `deckwatch-aggregator`: thin command line over the library.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use deckwatch_aggregator::score::{score, ScoreParams};
use deckwatch_proto::fused::read_fused;
use deckwatch_proto::truth::read_truth;

#[derive(Parser)]
#[command(
    name = "deckwatch-aggregator",
    version,
    about = "deckwatch aggregator: fused tire histories and their score"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Score a fused output (tires.csv) against ground truth (truth.csv).
    Score {
        #[arg(long)]
        truth: PathBuf,
        #[arg(long)]
        output: PathBuf,
        /// Only truth frames with the vehicle wholly in X ∈ [A, B] m count for coverage.
        #[arg(long, value_name = "A:B")]
        covered_x: Option<String>,
        /// Also write the score as JSON here (`-`: stdout, after the table).
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn parse_range(s: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(':')
        .context("--covered-x takes A:B (metres)")?;
    let (a, b): (f64, f64) = (
        a.trim().parse().context("--covered-x: A is not a number")?,
        b.trim().parse().context("--covered-x: B is not a number")?,
    );
    if !(a.is_finite() && b.is_finite() && a < b) {
        bail!("--covered-x: {a}:{b} is not a range");
    }
    Ok((a, b))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Score {
            truth,
            output,
            covered_x,
            json,
        } => {
            let gt = read_truth(&truth)?;
            let out = read_fused(&output)?;
            let params = ScoreParams {
                covered_x: covered_x.as_deref().map(parse_range).transpose()?,
                ..ScoreParams::default()
            };
            let s = score(&gt, &out, &params);
            print!("{}", s.table());
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&s)?;
                if path.as_os_str() == "-" {
                    println!("{text}");
                } else {
                    std::fs::write(&path, text)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
