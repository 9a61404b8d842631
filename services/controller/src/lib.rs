//! The pushing controllers behind one [`controller::Controller`] trait: MPPI with the learned
//! ensemble (Sec 4.1), the Krivic et al. baseline (Sec 4.2.1) and SAC (Sec 4.2.2); the MPPI
//! service, and the service that runs a baseline on the mesh in the controller's place.
//!
//! - [`costs`]: the cost terms Eq 4.8–4.15, one function each (from `push_models`).
//! - [`controller`]: sampling, importance weighting, warm start.
//! - [`collision_guard`]: the last check of a command against the planner's map.
//! - [`krivic`]: the Krivic et al. baseline behind the same [`controller::Controller`] trait.
//! - [`sac`]: the SAC baseline (Sec 4.2.2): a trained policy behind the same trait.
//! - [`deadline`]: anytime MPPI, the samples K a live cycle can afford.
//! - [`gate`]: the episode bookkeeping every controller service runs a cycle's inputs through.
//! - [`episode`]: when a push is done (goal reached, stalled near the goal, time limit).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod collision_guard;
pub mod controller;
/// The cost terms (Eq 4.8–4.18): they live in `push_models` so that a model server scores rollouts
/// with the code a controller scores them with.
pub use push_models::costs;
pub mod deadline;
pub mod episode;
pub mod gate;
pub mod krivic;
pub mod sac;

pub use controller::{Mppi, MppiConfig};
pub mod baseline_service;
pub mod service;

/// Arguments of the MPPI service (`pushctl mppi`).
#[derive(Debug, Clone, clap::Args)]
pub struct MppiArgs {
    /// Goal of the object, "X,Y" (also settable on push/<robot>/goal).
    #[arg(long, value_parser = parse_goal)]
    pub goal: Option<[f64; 2]>,
    /// Model name served on the mesh; omit to roll out in-process only.
    #[arg(long)]
    pub remote_model: Option<String>,
    /// Model directory for in-process rollouts (and the fallback).
    #[arg(long, default_value = "models/trained/sim-box")]
    pub model: std::path::PathBuf,
    /// MPPI settings as a TOML file (fields of `MppiConfig`, with a `[weights]` table of
    /// `CostWeights`; defaults for what is missing). Without it, the model's own `mppi.toml`
    /// where its directory has one.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Samples K (overrides the config).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Horizon T (overrides the config).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Seed of the sampling noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// World (robot limits and substeps of the kinematics, the robot's and object's geometry).
    #[arg(long)]
    pub world_limits: Option<std::path::PathBuf>,
    /// Episode time limit, s: the episode ends with a timeout event after this long (Sec 5.1.2:
    /// 30 s in open space; Table 5.3's suite uses 90 s).
    #[arg(long, default_value_t = episode::EpisodeRules::default().time_limit)]
    pub time_limit: f64,
    /// Episode stall radius, m: within it an object that has not come closer for a second ends
    /// the episode ("stalled", judged by its distance). App. B.1's suite uses 1 m: a cylinder
    /// at rest on its rolling line can only be pushed farther along it.
    #[arg(long, default_value_t = episode::EpisodeRules::default().stall_radius)]
    pub stall_radius: f64,
    /// Precision of the network's products: bf16 (the hidden layers on AMX tiles, or with
    /// AVX512-BF16 dot products, where the CPU has them; f32 on other CPUs) or f32.
    #[arg(long, default_value = "bf16")]
    pub precision: push_models::inference::Precision,
    /// A cycle's compute budget as a share of the control period: K shrinks when a cycle takes
    /// longer and grows back when there is room (anytime MPPI).
    #[arg(long, default_value_t = deadline::DeadlineConfig::default().budget_share)]
    pub cycle_budget: f64,
    /// Fewest samples K the deadline may cut to.
    #[arg(long, default_value_t = deadline::DeadlineConfig::default().min_samples)]
    pub min_samples: usize,
    /// Every cycle draws the configured K, whatever it costs (no anytime MPPI).
    #[arg(long)]
    pub fixed_samples: bool,
    /// Keep the cycle's phase when its query queued behind other clients' on the model server
    /// (by default the next cycle moves later by that wait, so controllers sharing a server
    /// spread themselves over the period).
    #[arg(long)]
    pub no_phase_yield: bool,
}

/// Parses "X,Y".
pub fn parse_goal(s: &str) -> Result<[f64; 2], String> {
    push_models::types::parse_xy(s).map_err(|e| format!("goal {e}"))
}

/// Reads a settings file (TOML; missing fields keep their defaults), or the defaults when there
/// is no file: MPPI settings ([`MppiConfig`]), cost weights, Krivic settings. `what` names the
/// kind of file in errors.
pub fn read_settings<T: serde::de::DeserializeOwned + Default>(
    path: Option<&std::path::Path>,
    what: &str,
) -> anyhow::Result<T> {
    use anyhow::Context;
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{what} {}", path.display()))
}

/// A model's own MPPI settings, `mppi.toml` in its directory, where it has them: settings
/// belong to the object and its model (the thesis pushed its 12-member cylinder model with
/// K = 80), not to a code path.
pub fn model_mppi_settings(model: &std::path::Path) -> Option<std::path::PathBuf> {
    let file = push_models::ensemble::resolve_model_dir(model).join("mppi.toml");
    file.is_file().then_some(file)
}

/// The MPPI settings the arguments describe: the file (or the model's own, or the defaults),
/// then the overrides.
pub fn config_from_args(args: &MppiArgs) -> anyhow::Result<MppiConfig> {
    let file = args
        .config
        .clone()
        .or_else(|| model_mppi_settings(&args.model));
    let mut cfg: MppiConfig = read_settings(file.as_deref(), "MPPI settings")?;
    if let Some(k) = args.samples {
        cfg.samples = k;
    }
    if let Some(t) = args.horizon {
        cfg.horizon = t;
    }
    cfg.seed = args.seed;
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("MPPI settings: {e}"))?;
    Ok(cfg)
}

/// Runs the service with these arguments until Ctrl-C or SIGTERM.
pub async fn run_service(
    node: &push_node::Node,
    args: &MppiArgs,
    world: &push_models::world::WorldConfig,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let predictor = match push_models::ensemble::load(&args.model) {
        Ok((e, _)) => {
            let p = push_models::inference::Predictor::new(&e, args.precision);
            tracing::info!(kernel = p.kernel_name(), "in-process inference kernels");
            Some(p)
        }
        Err(e) if args.remote_model.is_some() => {
            tracing::warn!(error = %e, "no in-process model: no fallback if the model server stops");
            None
        }
        Err(e) => return Err(e).with_context(|| format!("loading {}", args.model.display())),
    };
    let rules = episode::EpisodeRules::with_limits(args.time_limit, args.stall_radius)
        .map_err(|e| anyhow::anyhow!("episode rules (--time-limit, --stall-radius): {e}"))?;
    let deadline = deadline::DeadlineConfig {
        adaptive: !args.fixed_samples,
        budget_share: args.cycle_budget,
        min_samples: args.min_samples,
        yield_phase: !args.no_phase_yield,
        ..deadline::DeadlineConfig::default()
    };
    deadline
        .validate()
        .map_err(|e| anyhow::anyhow!("deadline (--cycle-budget, --min-samples): {e}"))?;
    let cfg = service::ServiceConfig {
        mppi: config_from_args(args)?,
        rules,
        remote_model: args.remote_model.clone(),
        goal: args.goal,
        state_timeout: 0.25,
        substeps: world.physics.substeps as usize,
        limits: world.robot.limits,
        geometry: world.push_geometry(),
        deadline,
        envelope: push_models::envelope::Envelope::default(),
        precision: Some(args.precision),
    };
    let stats = service::run(node, cfg, predictor, push_node::shutdown_signal()).await?;
    tracing::info!(?stats, "mppi stopped");
    Ok(())
}

/// Arguments of a baseline controller service (`pushctl baseline`).
#[derive(Debug, Clone, clap::Args)]
pub struct BaselineArgs {
    /// The method: sac (a trained policy, Sec 4.2.2) or krivic (Krivic et al., Sec 4.2.1).
    #[arg(long, value_parser = ["sac", "krivic"])]
    pub method: String,
    /// Goal of the object, "X,Y" (also settable on push/<robot>/goal).
    #[arg(long, value_parser = parse_goal)]
    pub goal: Option<[f64; 2]>,
    /// The SAC policy directory (`pushctl sac train`).
    #[arg(long, default_value = "models/trained/sac-box")]
    pub policy: std::path::PathBuf,
    /// SAC's action: the actor's mean (deterministic) or a draw from its Gaussian.
    #[arg(long, value_enum, default_value_t = sac::SacAction::Mean)]
    pub sac_action: sac::SacAction,
    /// Seed of the drawn actions (`--sac-action sampled`).
    #[arg(long, default_value_t = 0)]
    pub sac_seed: u64,
    /// Krivic et al. settings as a TOML file (fields of `KrivicConfig`).
    #[arg(long)]
    pub krivic_config: Option<std::path::PathBuf>,
    /// World (robot limits, control period).
    #[arg(long)]
    pub world_limits: Option<std::path::PathBuf>,
    /// Episode time limit, s (as the MPPI service's).
    #[arg(long, default_value_t = episode::EpisodeRules::default().time_limit)]
    pub time_limit: f64,
    /// Episode stall radius, m (as the MPPI service's).
    #[arg(long, default_value_t = episode::EpisodeRules::default().stall_radius)]
    pub stall_radius: f64,
}

/// Runs a baseline controller in the controller's place until Ctrl-C or SIGTERM.
pub async fn run_baseline_service(
    node: &push_node::Node,
    args: &BaselineArgs,
    world: &push_models::world::WorldConfig,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let rules = episode::EpisodeRules::with_limits(args.time_limit, args.stall_radius)
        .map_err(|e| anyhow::anyhow!("episode rules (--time-limit, --stall-radius): {e}"))?;
    let cfg = baseline_service::BaselineConfig {
        rules,
        goal: args.goal,
        state_timeout: 0.25,
        dt: world.physics.control_dt,
        limits: world.robot.limits,
        envelope: push_models::envelope::Envelope::default(),
    };
    let shutdown = push_node::shutdown_signal();
    let stats = if args.method == "sac" {
        let (policy, card) = push_models::policy::load_policy(&args.policy)
            .with_context(|| format!("loading the SAC policy {}", args.policy.display()))?;
        if (card.dt - cfg.dt).abs() > 1e-9 {
            anyhow::bail!(
                "the policy {} acts every {} s, the world's control period is {} s",
                card.name,
                card.dt,
                cfg.dt
            );
        }
        let c = sac::SacController::from_card(std::sync::Arc::new(policy), &card, cfg.limits)
            .with_action(args.sac_action, args.sac_seed, card.log_std_bounds());
        tracing::info!(policy = %card.name, "SAC policy loaded");
        baseline_service::run(node, baseline_service::BaselineLoop::new(cfg, c), shutdown).await?
    } else {
        let k: krivic::KrivicConfig =
            read_settings(args.krivic_config.as_deref(), "Krivic settings")?;
        let c = krivic::Krivic::new(k, cfg.limits);
        baseline_service::run(node, baseline_service::BaselineLoop::new(cfg, c), shutdown).await?
    };
    tracing::info!(?stats, "baseline controller stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        mppi: MppiArgs,
    }

    #[test]
    fn the_episode_time_limit_is_a_flag_with_the_thesis_default() {
        let default = Cli::try_parse_from(["mppi"]).unwrap().mppi;
        assert_eq!(
            default.time_limit,
            episode::EpisodeRules::default().time_limit
        );
        assert_eq!(default.time_limit, 30.0);
        let longer = Cli::try_parse_from(["mppi", "--time-limit", "90"])
            .unwrap()
            .mppi;
        assert_eq!(longer.time_limit, 90.0);
        assert!(Cli::try_parse_from(["mppi", "--time-limit", "soon"]).is_err());
    }
}
