//! Obstacle-aware pushing (Sec 4.1.3, 4.4.1): the robot builds the free pushing space from its
//! LiDAR and the controller keeps robot and box inside it.
//!
//! - grid geometry and the corridor field (steps 5–6, what the controller reads) are
//!   `push_models::grid` and `push_models::corridor`.
//! - [`occupancy`]: occupancy grid from scans with ray clearing (step 1–2).
//! - [`costmap`]: Nav2's inflation layer (step 2).
//! - [`voronoi`]: dynamic Euclidean distance map and Voronoi diagram, Lau et al. (step 3).
//! - [`astar`]: A* and the connectors to the diagram (step 4).
//! - [`planner`]: the pipeline; [`replan`]: the scan → replan loop without I/O (the service's
//!   core, and what the in-process evaluation runs); [`service`]: it on the Zenoh mesh
//!   (`push/<robot>/corridor`).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod astar;
pub mod costmap;
pub mod occupancy;
pub mod planner;
pub mod replan;
pub mod voronoi;

pub use planner::{
    last_leg_clearance, replan_reason, start_heading_penalty, PlanError, Planner, PlannerConfig,
};
pub use replan::{OnNoPath, Replan, Replanner};
pub mod service;

/// Arguments of the planner service (`pushctl planner`).
#[derive(Debug, Clone, clap::Args)]
pub struct PlannerArgs {
    /// Goal of the object, "X,Y" (also settable on push/<robot>/goal).
    #[arg(long, value_parser = push_models::types::parse_xy)]
    pub goal: Option<[f64; 2]>,
    /// Planner settings as a TOML file (fields of PlannerConfig; defaults for what is missing).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Box extents along its x and y axes, "X,Y" in m (its LiDAR returns are not obstacles).
    /// Default: the default world's box.
    #[arg(long, value_parser = push_models::types::parse_xy)]
    pub object_size: Option<[f64; 2]>,
}

/// Reads the planner settings file (or the defaults) and checks it.
pub fn read_config(path: Option<&std::path::Path>) -> anyhow::Result<PlannerConfig> {
    use anyhow::Context;
    let cfg: PlannerConfig = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("planner settings {}", p.display()))?
        }
        None => PlannerConfig::default(),
    };
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("planner settings: {e}"))?;
    Ok(cfg)
}

/// Runs the service with these arguments until Ctrl-C or SIGTERM.
pub async fn run_service(node: &push_node::Node, args: &PlannerArgs) -> anyhow::Result<()> {
    let cfg = service::ServiceConfig {
        planner: read_config(args.config.as_deref())?,
        goal: args.goal,
        object_size: args
            .object_size
            .unwrap_or_else(|| push_models::world::PushGeometry::default().object_size),
        republish: std::time::Duration::from_secs(1),
    };
    let stats = service::run(node, cfg, push_node::shutdown_signal()).await?;
    tracing::info!(?stats, "planner stopped");
    Ok(())
}
