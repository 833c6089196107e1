//! The `plpp` command line: thin wrappers over the library.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "plpp", version, about = "Pseudo-LiDAR++ as a service")]
struct Cli {
    /// Log as JSON lines instead of text.
    #[arg(long, global = true, env = "PLPP_LOG_JSON")]
    log_json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Stereo pair -> depth map (.png or .npy).
    Estimate(plpp::stereo::cli::EstimateArgs),
    /// Run the gRPC + REST inference service until SIGTERM/SIGINT.
    Serve(plpp::service::Config),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logging(cli.log_json);
    match cli.command {
        Command::Estimate(a) => a.run()?,
        Command::Serve(c) => tokio::runtime::Runtime::new()?.block_on(plpp::service::serve(c))?,
    }
    Ok(())
}

/// Logs to stderr; the level comes from `RUST_LOG` (default `info`).
fn init_logging(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if json {
        builder.json().init();
    } else {
        builder.init();
    }
}
