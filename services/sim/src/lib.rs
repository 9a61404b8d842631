//! The pushing simulator (stands in for robot, mocap and LiDAR).
//!
//! - world files are `push_models::world` (the one definition of robot, object and limits).
//! - [`physics`]: the quasi-static simulator itself, pure and deterministic for a seed.
//! - [`clock`]: lockstep and real-time drivers.
//! - [`open_loop`]: open-loop baselines of recorded pushes (the analytical model, the
//!   prediction floor).
//! - [`datagen`]: data collection (Sec 3.3.1).
//! - [`service`]: the Zenoh service around them.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod clock;
pub mod datagen;
pub mod open_loop;
pub mod physics;
pub mod service;

pub use clock::ClockKind;
pub use physics::{Simulator, Snapshot};

/// Arguments of the simulator service (`push-sim` and `pushctl sim`).
#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// World: a built-in name (default, obstacles-1, obstacles-2, cylinder, cylinder-end,
    /// plastic-box, corridor-turn, strewn, dead-end, wall-goal, slalom-a/b, door-a/b, gaps-a/b) or
    /// a world file (TOML, overlaid on the default world). Default: the default world.
    #[arg(long)]
    pub world: Option<std::path::PathBuf>,
    /// Seed of the first episode (friction, pressure distribution, sensor noise).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Clock: real time (120 Hz state) or lockstep (one step per command).
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: ClockKind,
}

/// The world of these arguments, loaded and checked. Call it before joining the mesh, so that a
/// bad world is reported before the service says it started.
pub fn load_world(args: &SimArgs) -> anyhow::Result<push_models::world::WorldConfig> {
    use anyhow::Context;
    push_models::world::WorldConfig::load_or_default(args.world.as_deref())
        .context("loading the world")
}

/// Runs the simulator service with these arguments in `world` ([`load_world`]) on an already
/// started node until Ctrl-C or SIGTERM.
pub async fn run_service(
    node: &push_node::Node,
    args: &SimArgs,
    world: push_models::world::WorldConfig,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let sim = Simulator::new(world, args.seed);
    service::run(node, sim, args.clock, push_node::shutdown_signal())
        .await
        .context("simulator service")?;
    Ok(())
}
