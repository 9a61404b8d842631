//! `pushctl`: the one command users type.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

mod demo;
mod launch;
mod plan;
mod topics;

use push_harness::{bench, datagen as data, eval, playback as log, training as model};

use clap::{Parser, Subcommand};
use push_node::{init_tracing, MeshArgs, Node};

#[derive(Parser)]
#[command(
    name = "pushctl",
    version,
    about = "Zenoh-networked object pushing with a non-holonomic robot"
)]
struct Cli {
    #[command(flatten)]
    mesh: MeshArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pushing simulator service.
    Sim(push_sim::SimArgs),
    /// Run the MPPI pushing controller service.
    Mppi(push_controller::MppiArgs),
    /// Run the obstacle-aware planner service (LiDAR -> pushing corridor).
    Planner(push_planner::PlannerArgs),
    /// Run the mocap service (NatNet + UKF), replay a capture or log through it, or filter a CSV.
    Mocap(MocapCommand),
    /// The Husky ROS 2 bridge (rmw_zenoh or zenoh-bridge-ros2dds), and its encode/decode/drive tools.
    Bridge(push_husky_bridge::BridgeArgs),
    /// The live view: serve the mesh to Foxglove (WebSocket, default ws://127.0.0.1:8765) as a 3D
    /// scene: robot, box, goal, MPPI rollouts, corridor, LiDAR, mocap, events.
    View(push_view::ViewArgs),
    /// Start a set of services from a launch file, each as its own process, on one mesh.
    Launch(launch::LaunchArgs),
    /// List the live services (liveliness) and the streams on the mesh with their rates.
    Topics(topics::TopicsArgs),
    /// The demo: the simulator service and a scripted push over a loopback mesh.
    Demo(demo::DemoArgs),
    /// Collect a pushing dataset in the simulator (Sec 3.3.1) as MCAP.
    Datagen(data::DatagenArgs),
    /// Train the probabilistic ensemble on a dataset or logger recording.
    Train(model::TrainArgs),
    /// Model tools (evaluation).
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Run a benchmark suite (Table 5.2) for one or more methods, lockstep, all cores.
    Eval(eval::EvalArgs),
    /// Benchmarks (simulator speed, mesh latency).
    Bench(bench::BenchArgs),
    /// Recordings: record the mesh (the logger), inspect, recover a cut-off file.
    #[command(subcommand)]
    Log(log::LogCommand),
    /// Draw the planner's layers (costmap, Voronoi, path, corridor) for a world and goal.
    Plan(plan::PlanArgs),
    /// Publish a recording back into the mesh with its recorded timing.
    Replay(log::ReplayArgs),
}

/// `pushctl mocap [flags]` runs the service; `pushctl mocap filter ...` filters recorded poses.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct MocapCommand {
    #[command(subcommand)]
    sub: Option<MocapSub>,
    #[command(flatten)]
    run: push_mocap::MocapArgs,
}

#[derive(Subcommand)]
enum MocapSub {
    /// Filter recorded poses offline (t,x,y,theta in; t,x,y,theta,vx,vy,omega,valid out) with
    /// the service's filter and settings.
    Filter(push_mocap::FilterArgs),
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    init_tracing();
    let cli = Cli::parse();
    match cli.command {
        Command::Sim(args) => {
            let node = Node::start(&cli.mesh, "sim").await?;
            let result = push_sim::run_service(&node, &args).await;
            node.close().await?;
            result
        }
        Command::Mppi(args) => {
            let world =
                push_models::world::WorldConfig::load_or_default(args.world_limits.as_deref())?;
            let node = Node::start(&cli.mesh, "mppi").await?;
            let result = push_controller::run_service(&node, &args, &world).await;
            node.close().await?;
            result
        }
        Command::Planner(args) => {
            let node = Node::start(&cli.mesh, "planner").await?;
            let result = push_planner::run_service(&node, &args).await;
            node.close().await?;
            result
        }
        Command::Mocap(MocapCommand {
            sub: Some(MocapSub::Filter(args)),
            ..
        }) => {
            let (rows, outliers) = push_mocap::filter_csv(&args)?;
            println!(
                "filtered {rows} poses into {} ({outliers} outliers gated)",
                args.out.display()
            );
            Ok(())
        }
        Command::Mocap(MocapCommand { sub: None, run }) => {
            let node = Node::start(&cli.mesh, "mocap").await?;
            let result = push_mocap::run_service(&node, &run).await;
            node.close().await?;
            result
        }
        Command::View(args) => {
            let node = Node::start(&cli.mesh, "view").await?;
            let result = push_view::run_service(&node, &args).await;
            node.close().await?;
            result
        }
        Command::Bridge(args) => push_husky_bridge::cli::run(&cli.mesh, &args).await,
        Command::Launch(args) => launch::run(&cli.mesh, &args).await,
        Command::Topics(args) => topics::run(&cli.mesh, &args).await,
        Command::Demo(args) => demo::run(&cli.mesh, &args).await,
        Command::Datagen(args) => data::datagen(&cli.mesh.robot, &args),
        Command::Train(args) => model::run_train(&args),
        Command::Model(model::ModelCommand::Eval(args)) => model::run_eval(&args),
        Command::Model(model::ModelCommand::Serve(args)) => {
            push_model_server::run(&cli.mesh, &args).await
        }
        Command::Eval(args) => eval::run(&args),
        Command::Bench(args) => bench::run(&cli.mesh, &args).await,
        Command::Log(cmd) => log::run(&cli.mesh, &cmd).await,
        Command::Plan(args) => plan::run(&args),
        Command::Replay(args) => log::run_replay(&cli.mesh, &args).await.map(|_| ()),
    }
}
