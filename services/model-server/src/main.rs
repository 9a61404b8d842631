//! `push-model-server`: the model server as its own binary (the same as `pushctl model serve`).
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "push-model-server",
    about = "Batched ensemble rollouts on the Zenoh mesh"
)]
struct Cli {
    #[command(flatten)]
    mesh: push_node::MeshArgs,
    #[command(flatten)]
    serve: push_model_server::ServeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    push_node::init_tracing();
    let cli = Cli::parse();
    push_model_server::run(&cli.mesh, &cli.serve).await
}
