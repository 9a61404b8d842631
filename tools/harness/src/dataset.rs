//! Data pipelines: a dataset or a logger recording read, filtered (Sec 3.3.2) and split by
//! trajectory (70/10/20), with what was dropped and why.

use anyhow::{Context, Result};
use push_models::dataset::{preprocess, split_by_trajectory, ContactFilter, Split, VelocityFilter};
use push_node::recording::read_trajectories;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Preprocessing and split options shared by train and eval.
#[derive(Debug, Clone, clap::Args)]
pub struct DataOptions {
    /// Dataset or logger recording (MCAP).
    #[arg(long)]
    pub data: PathBuf,
    /// Contact slack ε of Eq 3.16–3.17, m.
    #[arg(long, default_value_t = 0.05)]
    pub epsilon: f64,
    /// Velocity outlier threshold, m/s.
    #[arg(long, default_value_t = 1.0)]
    pub max_linear: f64,
    /// Yaw-rate outlier threshold, rad/s.
    #[arg(long, default_value_t = 2.0)]
    pub max_angular: f64,
    /// Seed of the 70/10/20 split by trajectory.
    #[arg(long, default_value_t = 0)]
    pub split_seed: u64,
    /// Cut trajectories into pieces of this many samples before the split (0: only when the data
    /// has fewer than 10 trajectories, into about ten pieces of 5 to 20 samples, as a recording of
    /// a few long pushes needs).
    #[arg(long, default_value_t = 0)]
    pub chunk_steps: usize,
    /// World the data came from (a world file or a built-in name; default world when absent):
    /// its robot and object set the contact filter, the floor and the analytical baseline, and
    /// the model card records its object.
    #[arg(long)]
    pub world: Option<PathBuf>,
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Reads, filters and splits a dataset; prints what was dropped and why. Returns the split, what
/// the model card records of the dataset, and the dataset's world (`--world`).
pub fn load_split(
    opts: &DataOptions,
) -> Result<(
    Split,
    BTreeMap<String, serde_json::Value>,
    push_models::world::WorldConfig,
)> {
    let raw = read_trajectories(&opts.data, 0.1, 0.25)
        .with_context(|| format!("reading {}", opts.data.display()))?;
    let world = push_models::world::WorldConfig::load_or_default(opts.world.as_deref())
        .context("the dataset's world (--world)")?;
    let contact = ContactFilter::for_geometry(&world.push_geometry(), opts.epsilon);
    let velocity = VelocityFilter {
        max_linear: opts.max_linear,
        max_angular: opts.max_angular,
    };
    let (segments, report) = preprocess(&raw, &contact, &velocity);
    eprintln!(
        "{}: {} trajectories, {} samples; dropped {} out of contact (Eq 3.16-3.17, eps {} m), {} velocity outliers; {} samples kept in {} segments",
        opts.data.display(),
        raw.len(),
        report.samples_in,
        report.out_of_contact,
        opts.epsilon,
        report.velocity_outliers,
        report.kept,
        report.segments
    );
    let ids = segments
        .iter()
        .map(|t| t.id)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let samples: usize = segments.iter().map(|t| t.samples.len()).sum();
    let chunk = match opts.chunk_steps {
        // At least ten pieces, so that validation and test get some.
        0 if ids < 10 => Some((samples / 10).clamp(5, 20)),
        0 => None,
        n => Some(n),
    };
    let segments = match chunk {
        Some(n) => {
            let pieces = push_models::dataset::chunk_trajectories(&segments, n);
            eprintln!(
                "{ids} trajectories cut into {} pieces of at most {n} samples for the split",
                pieces.len()
            );
            pieces
        }
        None => segments,
    };
    let split = split_by_trajectory(segments, 0.7, 0.1, opts.split_seed);
    let mut info = BTreeMap::new();
    info.insert("chunk_steps".into(), serde_json::json!(chunk));
    info.insert(
        "path".into(),
        serde_json::json!(opts.data.display().to_string()),
    );
    info.insert("sha256".into(), serde_json::json!(sha256_file(&opts.data)?));
    info.insert("trajectories".into(), serde_json::json!(raw.len()));
    info.insert("filter".into(), serde_json::to_value(report)?);
    info.insert("contact_filter".into(), serde_json::to_value(contact)?);
    info.insert(
        "world".into(),
        serde_json::json!(opts
            .world
            .as_ref()
            .map_or("default".into(), |p| p.display().to_string())),
    );
    info.insert("object".into(), serde_json::to_value(&world.object)?);
    info.insert("velocity_filter".into(), serde_json::to_value(velocity)?);
    info.insert("split".into(), serde_json::json!({"train": 0.7, "validation": 0.1, "test": 0.2, "seed": opts.split_seed, "by": "trajectory"}));
    Ok((split, info, world))
}
