//! Command-line arguments shared by `push-mocap` and `pushctl mocap`, and the offline filter of
//! `pushctl mocap filter`.

use crate::config::MocapConfig;
use crate::service::{self, Outputs, Source};
use crate::tracker::{BodyTracker, FilterConfig};
use anyhow::{bail, Context, Result};
use push_models::Pose2;
use std::io::{BufRead, Write};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};

/// Arguments of the mocap service.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MocapArgs {
    /// Settings file (TOML: [natnet], [frames], [robot], [object], [filter], [publish]).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// NatNet server address (overrides the file).
    #[arg(long)]
    pub server: Option<Ipv4Addr>,
    /// Receive unicast instead of multicast.
    #[arg(long)]
    pub unicast: bool,
    /// Data port (the multicast port, or the local unicast port).
    #[arg(long)]
    pub data_port: Option<u16>,
    /// Command port of the server.
    #[arg(long)]
    pub command_port: Option<u16>,
    /// Feed a recorded NatNet capture or an MCAP log through the filter instead of a live server.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Replay speed (× real time; 0 = as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Take poses only from push/<robot>/mocap/pose (no NatNet).
    #[arg(long)]
    pub poses_only: bool,
    /// Record every NatNet datagram to this MCAP file (replay it with --replay).
    #[arg(long)]
    pub capture: Option<PathBuf>,
    /// Write every body's filtered state to this CSV.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Rate of `push/<robot>/state`, Hz, overriding the file (0: every frame, so a controller
    /// cycle starts on a state at most a frame old).
    #[arg(long)]
    pub state_rate: Option<f64>,
    /// The world whose object is pushed (a world file or a built-in name): without a settings
    /// file, the object's rigid body is the one named after its shape (`box`, `cylinder`).
    #[arg(long)]
    pub world: Option<PathBuf>,
}

impl MocapArgs {
    /// The settings: the file (or defaults) with the flags applied.
    pub fn settings(&self) -> Result<MocapConfig> {
        let mut cfg = match &self.config {
            Some(p) => MocapConfig::load(p)?,
            None => MocapConfig::default(),
        };
        if let (None, Some(w)) = (&self.config, &self.world) {
            let world = push_models::world::WorldConfig::load(w)
                .with_context(|| format!("world {}", w.display()))?;
            cfg.object.name = Some(world.object.shape.as_str().to_string());
        }
        if let Some(s) = self.server {
            cfg.natnet.server = s;
        }
        if self.unicast {
            cfg.natnet.multicast = false;
        }
        if let Some(p) = self.data_port {
            cfg.natnet.data_port = p;
        }
        if let Some(p) = self.command_port {
            cfg.natnet.command_port = p;
        }
        if let Some(r) = self.state_rate {
            cfg.publish.state_rate = r;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Where poses come from.
    pub fn source(&self) -> Result<Source> {
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            bail!("--speed must be ≥ 0, got {}", self.speed);
        }
        Ok(match (&self.replay, self.poses_only) {
            (Some(_), true) => bail!("--replay and --poses-only exclude each other"),
            (Some(p), false) => Source::Replay {
                path: p.clone(),
                speed: self.speed,
            },
            (None, true) => Source::PosesOnly,
            (None, false) => Source::NatNet,
        })
    }
}

/// Runs the service until Ctrl-C / SIGTERM (or the end of a replay).
pub async fn run_service(node: &push_node::Node, args: &MocapArgs) -> Result<()> {
    let cfg = args.settings()?;
    let source = args.source()?;
    let outputs = Outputs {
        capture: args.capture.clone(),
        csv: args.out.clone(),
    };
    let stats = service::run(node, cfg, source, outputs, push_node::shutdown_signal()).await?;
    tracing::info!(?stats, "mocap stopped");
    Ok(())
}

/// Arguments of `pushctl mocap filter`.
#[derive(Debug, Clone, clap::Args)]
pub struct FilterArgs {
    /// Poses: CSV with a header naming at least t,x,y,theta (seconds, metres, radians, world frame);
    /// an empty or NaN x, y or theta is a frame without a pose.
    #[arg(long = "in")]
    pub input: PathBuf,
    /// States: CSV t,x,y,theta,vx,vy,omega,valid.
    #[arg(long)]
    pub out: PathBuf,
    /// Service settings whose filter to use.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which body's filter: robot (non-holonomic) or object.
    #[arg(long, default_value = "robot", value_parser = ["robot", "object"])]
    pub body: String,
}

/// One row of the poses file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRow {
    /// Time, s.
    pub t: f64,
    /// Pose, or `None` for a frame without one.
    pub pose: Option<Pose2>,
}

/// Reads `t,x,y,theta` rows (columns found by the header's names).
pub fn read_poses(path: &Path) -> Result<Vec<PoseRow>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = lines
        .next()
        .transpose()?
        .with_context(|| format!("{}: empty file", path.display()))?;
    let names: Vec<String> = header
        .split(',')
        .map(|s| s.trim().to_ascii_lowercase())
        .collect();
    let col = |n: &str| {
        names.iter().position(|h| h == n).with_context(|| {
            format!(
                "{}: no column {n:?} in the header {header:?}",
                path.display()
            )
        })
    };
    let (ct, cx, cy, ch) = (col("t")?, col("x")?, col("y")?, col("theta")?);
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |c: usize| -> Result<f64> {
            match f.get(c).copied() {
                None | Some("") => Ok(f64::NAN),
                Some(s) => s.parse::<f64>().with_context(|| {
                    format!("{} line {}: {s:?} is not a number", path.display(), i + 2)
                }),
            }
        };
        let t = num(ct)?;
        if !t.is_finite() {
            bail!(
                "{} line {}: the time must be a number",
                path.display(),
                i + 2
            );
        }
        let (x, y, th) = (num(cx)?, num(cy)?, num(ch)?);
        let pose = (x.is_finite() && y.is_finite() && th.is_finite()).then(|| Pose2::new(x, y, th));
        rows.push(PoseRow { t, pose });
    }
    Ok(rows)
}

/// Filters recorded poses with the service's filter; returns (rows written, outliers).
pub fn filter_csv(args: &FilterArgs) -> Result<(usize, u64)> {
    let cfg = match &args.config {
        Some(p) => MocapConfig::load(p)?,
        None => MocapConfig::default(),
    };
    let filter: FilterConfig = if args.body == "robot" {
        cfg.robot_filter()
    } else {
        cfg.object_filter()
    };
    let rows = read_poses(&args.input)?;
    let mut tracker = BodyTracker::new(filter);
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "t,x,y,theta,vx,vy,omega,valid")?;
    let mut written = 0;
    for r in &rows {
        match tracker.step(r.t, r.pose) {
            Some(e) => writeln!(
                w,
                "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
                r.t, e.x[0], e.x[1], e.x[2], e.x[3], e.x[4], e.x[5], e.valid as u8
            )?,
            None => writeln!(w, "{},,,,,,,0", r.t)?,
        }
        written += 1;
    }
    w.flush()?;
    Ok((written, tracker.stats.outliers))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_objects_rigid_body_is_named_after_the_worlds_object() {
        let settings = |world: Option<&str>| {
            MocapArgs {
                world: world.map(PathBuf::from),
                ..MocapArgs::default()
            }
            .settings()
            .map(|c| c.object.name)
        };
        assert_eq!(settings(None).ok().flatten().as_deref(), Some("box"));
        assert_eq!(
            settings(Some("cylinder")).ok().flatten().as_deref(),
            Some("cylinder")
        );
        assert_eq!(
            settings(Some("plastic-box")).ok().flatten().as_deref(),
            Some("box")
        );
        assert!(settings(Some("no-such-world")).is_err());
    }
}
