//! `pushctl datagen`: the thesis's data collection in the simulator, written as an MCAP dataset.

use crate::progress::bar;
use anyhow::{Context, Result};
use push_models::world::WorldConfig;
use push_node::recording::write_dataset;
use push_sim::datagen::{collect, DatagenConfig};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `pushctl datagen`.
#[derive(Debug, clap::Args)]
pub struct DatagenArgs {
    /// Trajectories to collect.
    #[arg(long, default_value_t = DatagenConfig::default().trajectories)]
    pub trajectories: usize,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// World file (default world when omitted).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Longest trajectory, control steps (0.1 s each).
    #[arg(long, default_value_t = DatagenConfig::default().max_steps)]
    pub max_steps: usize,
    /// Range of the robot's initial heading relative to the box, ± degrees (Table 3.1: 5; the default is wider, see `push_sim::datagen`).
    #[arg(long, default_value_t = DatagenConfig::default().relative_heading_deg)]
    pub relative_heading_deg: f64,
    /// Output MCAP file.
    #[arg(long, default_value = "out/data/sim.mcap")]
    pub out: PathBuf,
}

/// `pushctl datagen`
pub fn datagen(robot: &str, args: &DatagenArgs) -> Result<()> {
    let world = WorldConfig::load_or_default(args.world.as_deref())?;
    let cfg = DatagenConfig {
        trajectories: args.trajectories,
        seed: args.seed,
        max_steps: args.max_steps,
        relative_heading_deg: args.relative_heading_deg,
        ..DatagenConfig::default()
    };
    cfg.validate().map_err(|e| {
        anyhow::anyhow!("datagen settings (--max-steps, --relative-heading-deg): {e}")
    })?;
    let progress = bar(cfg.trajectories as u64, "collecting");
    let (trajectories, summary) = collect(&world, &cfg, |i| progress.set_position(i as u64));
    progress.finish_and_clear();
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("generator".into(), "pushctl datagen".into());
    meta.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    meta.insert(
        "world".into(),
        args.world
            .as_ref()
            .map_or("default".into(), |p| p.display().to_string()),
    );
    meta.insert("config".into(), serde_json::to_string(&cfg)?);
    write_dataset(&args.out, robot, &trajectories, meta)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    println!("dataset written to {}", args.out.display());
    Ok(())
}
