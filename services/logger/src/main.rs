//! `push-logger`: the logger service as its own binary (the same as `pushctl log record`).
use clap::Parser;

#[derive(Parser)]
#[command(name = "push-logger", about = "Record the Zenoh mesh to MCAP")]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    logger: push_logger::LoggerArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    push_logger::run_service(&cli.mesh, &cli.logger)
        .await
        .map(|_| ())
}
