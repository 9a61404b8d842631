//! `pushctl launch FILE`: one launch file, one mesh, one process per service.

use anyhow::{bail, Context, Result};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use push_node::{shutdown_signal, MeshArgs};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::process::{Child, Command};

/// Arguments of `pushctl launch`.
#[derive(Debug, clap::Args)]
pub struct LaunchArgs {
    /// Launch file (TOML).
    pub file: PathBuf,
    /// Stop everything after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// The launch file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// The mesh the services join.
    pub mesh: MeshSection,
    /// The services, started in order (none: the launcher is a bare router, e.g. the lab's).
    #[serde(rename = "service", default)]
    pub services: Vec<ServiceSection>,
}

/// `[mesh]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSection {
    /// Robot name.
    #[serde(default = "default_robot")]
    pub robot: String,
    /// Endpoint of the launcher's router, e.g. `tcp/127.0.0.1:7447`.
    pub listen: String,
}

fn default_robot() -> String {
    push_proto::keys::DEFAULT_ROBOT.to_string()
}

/// `[[service]]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceSection {
    /// Name, for the logs.
    pub name: String,
    /// The `pushctl` subcommand and its arguments.
    pub command: Vec<String>,
}

/// Parses a launch file.
pub fn load(path: &Path) -> Result<LaunchFile> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading launch file {}", path.display()))?;
    let file: LaunchFile =
        toml::from_str(&text).with_context(|| format!("launch file {}", path.display()))?;
    for s in &file.services {
        if s.command.is_empty() {
            bail!(
                "launch file {}: service {:?} has an empty command",
                path.display(),
                s.name
            );
        }
    }
    Ok(file)
}

struct Running {
    name: String,
    child: Child,
}

fn terminate(r: &Running) {
    if let Some(pid) = r.child.id() {
        if let Err(e) = kill(Pid::from_raw(pid as i32), Signal::SIGTERM) {
            tracing::warn!(service = %r.name, error = %e, "SIGTERM failed");
        }
    }
}

/// Runs the launch file until Ctrl-C, SIGTERM, `--seconds`, or a service exits.
pub async fn run(cli_mesh: &MeshArgs, args: &LaunchArgs) -> Result<()> {
    let file = load(&args.file)?;
    let robot = if cli_mesh.robot != push_proto::keys::DEFAULT_ROBOT {
        cli_mesh.robot.clone()
    } else {
        file.mesh.robot.clone()
    };
    let mut router_mesh = MeshArgs::loopback(
        &robot,
        "router",
        std::slice::from_ref(&file.mesh.listen),
        &[],
    );
    router_mesh.zenoh_config = cli_mesh.zenoh_config.clone();
    // `--secure DIR`: the router enforces the policy and every service shows its certificate
    // (the file's `mesh.listen` must then be a tls/ endpoint).
    let router_mesh = router_mesh.secured(cli_mesh.secure.as_deref(), cli_mesh.secure_mode);
    let router = router_mesh
        .open()
        .await
        .with_context(|| format!("starting the router on {}", file.mesh.listen))?;
    println!(
        "router of robot {robot} on {}: connect with --mode client --connect {}",
        file.mesh.listen,
        connect_endpoint(&file.mesh.listen)
    );
    let child_mesh = MeshArgs::loopback(
        &robot,
        "client",
        &[],
        std::slice::from_ref(&file.mesh.listen),
    )
    .secured(cli_mesh.secure.as_deref(), cli_mesh.secure_mode);
    let exe = std::env::current_exe().context("locating the pushctl executable")?;
    let mut running = Vec::new();
    for s in &file.services {
        let mut cmd = Command::new(&exe);
        cmd.args(&s.command)
            .args(child_mesh.to_flags())
            .kill_on_drop(true);
        push_harness::stack::child_of_this_process(&mut cmd);
        let child = cmd
            .spawn()
            .with_context(|| format!("starting service {}", s.name))?;
        tracing::info!(service = %s.name, pid = child.id(), "started");
        println!("started {} (pid {})", s.name, child.id().unwrap_or(0));
        running.push(Running {
            name: s.name.clone(),
            child,
        });
    }
    let deadline = async {
        match args.seconds {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await,
            None => std::future::pending().await,
        }
    };
    let first_exit = async {
        loop {
            for r in running.iter_mut() {
                if let Ok(Some(status)) = r.child.try_wait() {
                    return (r.name.clone(), status);
                }
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    let outcome = tokio::select! {
        _ = shutdown_signal() => None,
        _ = deadline => None,
        (name, status) = first_exit => Some((name, status)),
    };
    if let Some((name, status)) = &outcome {
        eprintln!("service {name} exited ({status}); stopping the others");
    }
    for r in &running {
        terminate(r);
    }
    for r in running.iter_mut() {
        match tokio::time::timeout(Duration::from_secs(3), r.child.wait()).await {
            Ok(Ok(status)) => println!("stopped {} ({status})", r.name),
            _ => {
                let _ = r.child.kill().await;
                println!("killed {} (did not stop within 3 s)", r.name);
            }
        }
    }
    let _ = router.close().await;
    match outcome {
        Some((name, status)) if !status.success() => bail!("service {name} failed: {status}"),
        _ => Ok(()),
    }
}

/// The endpoint another machine connects to for a router listening on `listen`: a wildcard
/// address (`0.0.0.0`, `[::]`) is this machine's address, which the user fills in.
pub fn connect_endpoint(listen: &str) -> String {
    listen
        .replace("0.0.0.0", "<this machine's address>")
        .replace("[::]", "<this machine's address>")
}
