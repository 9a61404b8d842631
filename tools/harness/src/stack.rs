//! Services as child processes of `pushctl` on one loopback mesh, as they run on the robot: what
//! `pushctl demo` and `pushctl eval --realtime` start. The caller's process is the mesh's router;
//! every service joins it as a client.

use anyhow::{bail, Context, Result};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use push_node::wait_for_service;
use push_node::zenoh::Session;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

/// One service to start: its liveliness name and its `pushctl` arguments (mesh flags aside).
#[derive(Debug, Clone)]
pub struct ServiceSpec {
    /// The service's name on the mesh (`push/<robot>/alive/<name>/*`).
    pub name: String,
    /// `pushctl` arguments, e.g. `["sim", "--clock", "realtime"]`.
    pub args: Vec<String>,
}

impl ServiceSpec {
    /// A service from its name and arguments.
    pub fn new(name: &str, args: &[&str]) -> ServiceSpec {
        ServiceSpec {
            name: name.to_string(),
            args: args.iter().map(|a| a.to_string()).collect(),
        }
    }

    /// Appends arguments.
    pub fn arg(mut self, a: impl Into<String>) -> ServiceSpec {
        self.args.push(a.into());
        self
    }
}

/// The environment variable that tells a service started by a stack which process started it:
/// the service stops when that process dies, however it dies ([`stop_with_parent`]).
pub const PARENT_ENV: &str = "PUSH_STOP_WITH_PARENT";

/// Marks `cmd` as a child that stops with this process (see [`stop_with_parent`]).
pub fn child_of_this_process(cmd: &mut tokio::process::Command) {
    cmd.env(PARENT_ENV, std::process::id().to_string());
}

/// In a service a stack started ([`PARENT_ENV`] set): asks the kernel to send SIGTERM when the
/// parent dies (`PR_SET_PDEATHSIG`), so a `kill -9` of `pushctl demo` or `launch` never leaves its
/// services running (SIGTERM lets them close what they hold: the logger its recording); exits at
/// once if the parent is already gone. A no-op elsewhere.
pub fn stop_with_parent() {
    let Some(parent) = std::env::var(PARENT_ENV)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return;
    };
    #[cfg(target_os = "linux")]
    {
        if let Err(e) = nix::sys::prctl::set_pdeathsig(Signal::SIGTERM) {
            tracing::warn!(error = %e, "cannot ask to stop with the parent process");
        }
        if nix::unistd::getppid() != Pid::from_raw(parent) {
            eprintln!("the process that started this service ({parent}) is gone: not starting");
            std::process::exit(1);
        }
    }
}

/// Running services, each its own process. Dropping the stack kills what is still running;
/// [`Stack::stop`] asks them to stop first.
pub struct Stack {
    procs: Vec<(String, tokio::process::Child)>,
    /// Where the services' logs go, if not to this process's stderr.
    logs: Option<std::path::PathBuf>,
}

/// The last `n` lines of a file (empty when it cannot be read).
fn last_lines(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

impl Stack {
    /// Starts `exe <args> <mesh flags>` for every service, in order. With `logs`, each service's
    /// stderr goes to `<logs>/<name>.log` (a long evaluation's terminal stays readable and every
    /// warning is kept); without, it is this process's stderr.
    pub fn spawn(
        exe: &Path,
        services: &[ServiceSpec],
        mesh_flags: &[String],
        logs: Option<&Path>,
    ) -> Result<Stack> {
        let mut stack = Stack {
            procs: Vec::new(),
            logs: logs.map(Path::to_path_buf),
        };
        if let Some(dir) = logs {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        for s in services {
            let mut cmd = tokio::process::Command::new(exe);
            cmd.args(&s.args)
                .args(mesh_flags)
                .stdin(Stdio::null())
                .kill_on_drop(true);
            child_of_this_process(&mut cmd);
            if let Some(dir) = logs {
                let path = log_path(dir, &s.name);
                let file = std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?;
                cmd.stdout(Stdio::null()).stderr(file);
            }
            let child = cmd
                .spawn()
                .with_context(|| format!("starting {} ({})", s.name, exe.display()))?;
            stack.procs.push((s.name.clone(), child));
        }
        Ok(stack)
    }

    /// The services' names and process ids.
    pub fn pids(&self) -> Vec<(&str, u32)> {
        self.procs
            .iter()
            .map(|(n, c)| (n.as_str(), c.id().unwrap_or(0)))
            .collect()
    }

    /// Waits until every service's liveliness token is on the mesh; an error names the first
    /// one that did not come up, or that exited (with its status).
    pub async fn wait_until_up(
        &mut self,
        session: &Session,
        robot: &str,
        timeout: Duration,
    ) -> Result<()> {
        for i in 0..self.procs.len() {
            let name = self.procs[i].0.clone();
            if !wait_for_service(session, robot, &name, timeout).await {
                if let Ok(Some(status)) = self.procs[i].1.try_wait() {
                    let said = self
                        .logs
                        .as_deref()
                        .map(|dir| last_lines(&log_path(dir, &name), 5))
                        .filter(|l| !l.is_empty())
                        .map(|l| format!("; its log ends:\n{l}"))
                        .unwrap_or_default();
                    bail!("{name} exited before it came up ({status}){said}");
                }
                bail!("{name} did not come up within {timeout:?}");
            }
        }
        Ok(())
    }

    /// Sends SIGTERM to every service, waits up to 3 s each, and kills what is left.
    pub async fn stop(mut self) {
        for (_, c) in &self.procs {
            if let Some(pid) = c.id() {
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
            }
        }
        for (_, c) in self.procs.iter_mut() {
            if tokio::time::timeout(Duration::from_secs(3), c.wait())
                .await
                .is_err()
            {
                let _ = c.kill().await;
            }
        }
    }
}

/// Where [`Stack::spawn`] writes a service's stderr.
pub fn log_path(dir: &Path, service: &str) -> PathBuf {
    dir.join(format!("{service}.log"))
}
