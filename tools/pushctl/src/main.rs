//! `pushctl`: the one command users type.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

mod demo;
mod launch;
mod plan;
mod topics;

use push_harness::{bench, datagen as data, eval, playback as log, training as model};

use clap::{Parser, Subcommand};
use push_node::{init_tracing_verbose, MeshArgs, Node};

#[derive(Parser)]
#[command(
    name = "pushctl",
    version,
    about = "Zenoh-networked object pushing with a non-holonomic robot"
)]
struct Cli {
    /// More log lines: -v adds Zenoh's warnings, -vv everything at debug (`RUST_LOG` overrides
    /// both).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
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
    /// Run a baseline controller (sac or krivic) in the controller's place on the mesh: the MPPI
    /// service's keys, liveliness token and episode rules, so the bridge drives the robot with it.
    Baseline(push_controller::BaselineArgs),
    /// Run the obstacle-aware planner service (LiDAR -> pushing corridor).
    Planner(push_planner::PlannerArgs),
    /// Run the mocap service (NatNet + UKF), replay a capture or log through it, or filter a CSV.
    Mocap(MocapCommand),
    /// The Husky ROS 2 bridge (rmw_zenoh or zenoh-bridge-ros2dds), and its encode/decode/drive tools.
    Bridge(push_husky_bridge::BridgeArgs),
    /// The lab's hardware played by the simulator: the OptiTrack Motive stand-in (`twin
    /// motive`) and the Husky A200 stand-in on ROS 2 (`twin base`), run under `<robot>_world`.
    #[command(subcommand)]
    Twin(push_harness::twin::cli::TwinCommand),
    /// The live view: serve the mesh to Foxglove (WebSocket, default ws://127.0.0.1:8765) as a 3D
    /// scene: robot, box, goal, MPPI rollouts, corridor, LiDAR, mocap, events.
    View(push_view::ViewArgs),
    /// The secure mesh: make the lab CA and the identities' certificates (`mesh certs`), print
    /// the router's access-control policy (`mesh policy`).
    #[command(subcommand)]
    Mesh(push_harness::secure::MeshCommand),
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
    /// The SAC baseline: train its policy on the simulator (`sac train`).
    #[command(subcommand)]
    Sac(SacCommand),
    /// The model: evaluate it open-loop (`model eval`), or serve it on the mesh (`model serve`).
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Run an evaluation suite (table-5.2, table-5.3, clutter, appendix-b1, appendix-b1-side,
    /// appendix-b2, smoke or a file) for one or more methods: lockstep on all cores, or over the mesh, or in real time.
    Eval(eval::EvalArgs),
    /// Benchmarks: the MPPI cycle, the model server, the planner, the simulator, mesh latency,
    /// the logger, mocap, the bridge (each writes bench.json, most a bench.md).
    Bench(bench::BenchArgs),
    /// Recordings: record the mesh (the logger), inspect, recover a cut-off file.
    #[command(subcommand)]
    Log(log::LogCommand),
    /// Draw the planner's layers (costmap, Voronoi, path, corridor) for a world and goal.
    Plan(plan::PlanArgs),
    /// Publish a recording back into the mesh with its recorded timing.
    Replay(log::ReplayArgs),
}

/// `pushctl sac ...`
#[derive(Subcommand)]
enum SacCommand {
    /// Train the SAC pushing policy (Sec 4.2.2) on the simulator: SB3's defaults, many
    /// simulators at once, the best policy kept, a learning curve.
    Train(push_harness::sac::SacTrainArgs),
    /// Pick a training run's policy on validation episodes (Table 5.2's goals, seeds the suite
    /// never uses) among the kept one, the checkpoints and the final one.
    Select(push_harness::sac::SacSelectArgs),
    /// Draw a training run's learning curves again from its `learning_curve.csv`.
    Curve {
        /// The run's output folder.
        dir: std::path::PathBuf,
    },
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
async fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    init_tracing_verbose(cli.verbose);
    push_harness::stack::stop_with_parent();
    match run(cli).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// An error and its causes on one line, `what: why: why`, each said once: a cause whose text the
/// line already holds (an error that prints its source and also returns it) is left out.
fn report(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Sim(args) => {
            let world = push_sim::load_world(&args)?;
            let node = Node::start(&cli.mesh, "sim").await?;
            let result = push_sim::run_service(&node, &args, world).await;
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
        Command::Baseline(args) => {
            let world =
                push_models::world::WorldConfig::load_or_default(args.world_limits.as_deref())?;
            // The controller's place: the identity and liveliness token the bridge follows and
            // the secure mesh lets command the robot.
            let node = Node::start(&cli.mesh, "mppi").await?;
            let result = push_controller::run_baseline_service(&node, &args, &world).await;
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
            let world = push_view::service::load_world(&args)?;
            let node = Node::start(&cli.mesh, "view").await?;
            let result = push_view::run_service(&node, &args, world).await;
            node.close().await?;
            result
        }
        Command::Mesh(cmd) => push_harness::secure::run(&cmd),
        Command::Twin(cmd) => push_harness::twin::cli::run(&cli.mesh, &cmd).await,
        Command::Bridge(args) => push_husky_bridge::cli::run(&cli.mesh, &args).await,
        Command::Launch(args) => launch::run(&cli.mesh, &args).await,
        Command::Topics(args) => topics::run(&cli.mesh, &args).await,
        Command::Demo(args) => demo::run(&cli.mesh, &args).await,
        Command::Datagen(args) => data::datagen(&cli.mesh.robot, &args),
        Command::Train(args) => model::run_train(&args),
        Command::Sac(SacCommand::Train(args)) => push_harness::sac::run_train(&args),
        Command::Sac(SacCommand::Select(args)) => push_harness::sac::run_select(&args),
        Command::Sac(SacCommand::Curve { dir }) => push_harness::sac::run_curve(&dir),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_says_each_cause_once() {
        let os = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file (os error 2)");
        let inner = anyhow::Error::new(os).context("/x/model.json: No such file (os error 2)");
        let e = inner.context("loading /x");
        assert_eq!(
            report(&e),
            "loading /x: /x/model.json: No such file (os error 2)"
        );
    }
}
