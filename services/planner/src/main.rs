//! `push-planner`: the planner service as its own binary (the same as `pushctl planner`).
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "push-planner",
    about = "LiDAR pushing-corridor planner on the Zenoh mesh"
)]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    planner: push_planner::PlannerArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    let node = push_node::Node::start(&cli.mesh, "planner").await?;
    let result = push_planner::run_service(&node, &cli.planner).await;
    node.close().await?;
    result
}
