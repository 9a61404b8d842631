//! `push-husky-bridge`: the bridge as its own binary (the same as `pushctl bridge`).
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "push-husky-bridge",
    about = "Husky ROS 2 bridge (rmw_zenoh / zenoh-bridge-ros2dds) with last-hop safety"
)]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    bridge: push_husky_bridge::BridgeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    push_husky_bridge::cli::run(&cli.mesh, &cli.bridge).await
}
