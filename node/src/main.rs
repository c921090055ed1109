//! `deckwatch-node`: the camera node daemon. Thin: parses the command
//! line, sets up logging, builds the config and calls the library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand, ValueEnum};
use deckwatch_node::config::NodeConfig;
use deckwatch_node::daemon::{self, Pace, Source};
use deckwatch_node::logging;

#[derive(Parser)]
#[command(
    name = "deckwatch-node",
    version,
    about = "deckwatch camera node: frames in, tire points out over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum PaceArg {
    Realtime,
    Fast,
}

#[derive(Subcommand)]
enum Command {
    /// Run on the live camera of the config.
    Run {
        #[arg(long)]
        config: PathBuf,
    },
    /// Replay a recorded stream as if it were the camera (never drops frames).
    Replay {
        #[arg(long)]
        config: PathBuf,
        /// A stream directory (the project's format, or an rpicam-vid recording).
        #[arg(long)]
        stream: PathBuf,
        #[arg(long, value_enum, default_value = "realtime")]
        pace: PaceArg,
    },
    /// Record the live camera with GPS times into a stream directory.
    Record {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Seconds to record (until SIGTERM/ctrl-c when absent).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Check a config (and load its models); print it resolved, or the error (exit 2).
    CheckConfig { file: PathBuf },
}

fn load(path: &std::path::Path) -> Result<NodeConfig, ExitCode> {
    NodeConfig::load(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

fn runtime() -> Result<tokio::runtime::Runtime, ExitCode> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| {
            eprintln!("error: starting the async runtime: {e}");
            ExitCode::FAILURE
        })
}

fn report(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = format!("{e:#}"), "failed");
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::CheckConfig { file } => {
            let cfg = match load(&file) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if let Err(e) = daemon::load_models(&cfg) {
                eprintln!("error: {e:#}");
                return ExitCode::from(2);
            }
            print!("{}", cfg.to_toml());
            return ExitCode::SUCCESS;
        }
        Command::Run { config } => load(&config).map(|c| (c, None, None)),
        Command::Replay {
            config,
            stream,
            pace,
        } => load(&config).map(|c| {
            let pace = match pace {
                PaceArg::Realtime => Pace::Realtime,
                PaceArg::Fast => Pace::Fast,
            };
            (c, Some(Source::Replay { stream, pace }), None)
        }),
        Command::Record {
            config,
            out,
            duration,
        } => load(&config).map(|c| (c, None, Some((out, duration)))),
    };
    let (cfg, replay, record) = match result {
        Ok(x) => x,
        Err(code) => return code,
    };
    logging::init(cfg.log.format, &cfg.log.level);
    let rt = match runtime() {
        Ok(r) => r,
        Err(code) => return code,
    };
    rt.block_on(async move {
        match record {
            Some((out, duration)) => {
                let d = duration
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .map(Duration::from_secs_f64);
                report(
                    deckwatch_node::record::record(
                        cfg,
                        out,
                        d,
                        deckwatch_proto::service::signals(),
                    )
                    .await
                    .map(|_| ()),
                )
            }
            None => {
                let source = replay.unwrap_or(Source::Live);
                report(
                    daemon::run(cfg, source, deckwatch_proto::service::signals())
                        .await
                        .map(|_| ()),
                )
            }
        }
    })
}
