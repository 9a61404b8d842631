//! `push-sim`: the simulator service as its own binary (the same as `pushctl sim`).
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "push-sim",
    about = "Quasi-static pushing simulator on the Zenoh mesh"
)]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    sim: push_sim::SimArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    let world = push_sim::load_world(&cli.sim)?;
    let node = push_node::Node::start(&cli.mesh, "sim").await?;
    let result = push_sim::run_service(&node, &cli.sim, world).await;
    node.close().await?;
    result
}
