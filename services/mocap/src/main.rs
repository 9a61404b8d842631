//! `push-mocap`: the mocap service as its own binary (the same as `pushctl mocap`).
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "push-mocap",
    about = "OptiTrack NatNet ingest + UKF state estimation on the Zenoh mesh"
)]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    mocap: push_mocap::MocapArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    let node = push_node::Node::start(&cli.mesh, "mocap").await?;
    let result = push_mocap::run_service(&node, &cli.mocap).await;
    node.close().await?;
    result
}
