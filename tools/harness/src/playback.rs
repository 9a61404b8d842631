//! `pushctl log record | info | recover` and `pushctl replay`: recordings of the mesh (written by
//! the logger service, `services/logger`) inspected, repaired and played back into the mesh.

use anyhow::{bail, Context, Result};
use prost::Message;
use push_node::record::{recover_messages, McapRecorder, RecordedMessage};
use push_node::MeshArgs;
use push_proto::descriptor::Named;
use push_proto::msg;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `pushctl log ...`
#[derive(Debug, clap::Subcommand)]
pub enum LogCommand {
    /// Record the mesh to MCAP (the logger service) until Ctrl-C.
    Record(push_logger::LoggerArgs),
    /// Channels, schemas, message counts, rates and duration of a recording.
    Info(InfoArgs),
    /// Rewrite a recording that was cut off (no summary, half a chunk) as a whole file.
    Recover(RecoverArgs),
    /// Copy a recording and add the live view's 3D scene topics (Foxglove schemas), so that it
    /// opens in Foxglove's 3D panel as the run looked live. `pushctl replay` of the result still
    /// works: it publishes the recorded streams and leaves the scene topics out.
    Scene(SceneArgs),
}

/// Arguments of `pushctl log scene`.
#[derive(Debug, clap::Args)]
pub struct SceneArgs {
    /// The recording (a logger or demo recording).
    pub input: PathBuf,
    /// Where to write the copy with the scene topics (a new file; never the input).
    pub output: PathBuf,
    /// World file or built-in name (default, obstacles-1, obstacles-2) the run was in: the
    /// robot's and the box's geometry and the obstacles drawn.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Robot whose streams become the scene (default: the robot of the recording's state
    /// stream).
    #[arg(long)]
    pub robot: Option<String>,
}

/// What `pushctl log scene` wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneReport {
    /// The robot drawn.
    pub robot: String,
    /// Recorded messages copied.
    pub copied: u64,
    /// Scene messages added.
    pub scene: u64,
    /// Recorded messages of the robot that did not decode or validate (copied, not drawn).
    pub invalid: u64,
    /// Why reading the input stopped early, if it did.
    pub damaged: Option<String>,
}

/// The robot of a recording: the first `push/<robot>/state` channel.
fn recorded_robot(messages: &[RecordedMessage]) -> Option<String> {
    let suffix = format!("/{}", push_proto::keys::Stream::State.suffix());
    messages.iter().find_map(|m| {
        let rest = m
            .topic
            .strip_prefix(push_proto::keys::ROOT)?
            .strip_prefix('/')?;
        let robot = rest.strip_suffix(&suffix)?;
        (!robot.contains('/')).then(|| robot.to_string())
    })
}

/// `pushctl log scene`: copies `input` to `output` and adds the scene topics the live view
/// (`push-view`) would have shown, computed by the same [`push_view::SceneBuilder`].
pub fn add_scene(
    input: &Path,
    output: &Path,
    robot: Option<&str>,
    world: &push_models::world::WorldConfig,
) -> Result<SceneReport> {
    let Read {
        mut messages,
        damaged,
        ..
    } = read(input)?;
    if output.exists() && input.canonicalize().ok() == output.canonicalize().ok() {
        bail!(
            "log scene writes a new file: {} is the input",
            output.display()
        );
    }
    let robot = match robot {
        Some(r) => r.to_string(),
        None => recorded_robot(&messages).with_context(|| {
            format!(
                "{} has no push/<robot>/state channel: name the robot with --robot",
                input.display()
            )
        })?,
    };
    push_proto::keys::check_name("robot", &robot)?;
    messages.sort_by_key(|m| m.log_time);
    let mut builder =
        push_view::SceneBuilder::new(push_view::SceneConfig::for_robot(&robot), world.clone());
    let mut rec = McapRecorder::create(output)?;
    let mut meta = BTreeMap::new();
    meta.insert("scene_of".to_string(), input.display().to_string());
    meta.insert("robot".to_string(), robot.clone());
    rec.metadata("push.scene", meta)?;
    let mut report = SceneReport {
        robot: robot.clone(),
        copied: 0,
        scene: 0,
        invalid: 0,
        damaged,
    };
    let write_scene = |rec: &mut McapRecorder<_>, o: push_view::Output, log_time: u64| {
        let Some(schema) = o.message.schema() else {
            return Ok(());
        };
        let publish = if o.stamp_ns > 0 { o.stamp_ns } else { log_time };
        rec.write_foreign(
            &o.topic,
            &schema.name,
            &schema.data,
            &o.message.encode(),
            log_time,
            publish,
        )
    };
    if let Some(first) = messages.first() {
        write_scene(
            &mut rec,
            builder.world_scene(first.log_time),
            first.log_time,
        )?;
        report.scene += 1;
    }
    for m in &messages {
        let schema = (!m.schema.is_empty()).then_some(m.schema.as_str());
        rec.write_raw(&m.topic, schema, &m.data, m.log_time, m.publish_time)?;
        report.copied += 1;
        let Some(stream) = push_view::stream_of_key(&robot, &m.topic) else {
            continue;
        };
        match push_view::decode_stream(stream, &m.data) {
            Ok(Some(decoded)) => {
                for o in builder.convert(&decoded) {
                    write_scene(&mut rec, o, m.log_time)?;
                    report.scene += 1;
                }
            }
            Ok(None) => {}
            Err(_) => report.invalid += 1,
        }
    }
    rec.finish()?;
    Ok(report)
}

/// Arguments of `pushctl log info`.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The recording.
    pub file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `pushctl log recover`.
#[derive(Debug, clap::Args)]
pub struct RecoverArgs {
    /// The damaged recording.
    pub input: PathBuf,
    /// Where to write the repaired one.
    pub output: PathBuf,
}

/// One channel of [`Info`].
#[derive(Debug, Serialize)]
pub struct ChannelInfo {
    /// Topic (key expression).
    pub topic: String,
    /// Protobuf type, empty for raw bytes.
    pub schema: String,
    /// Messages.
    pub messages: u64,
    /// The channel's rate while it runs (one over the median gap between messages), Hz.
    pub rate_hz: f64,
}

/// What `pushctl log info` reports.
#[derive(Debug, Serialize)]
pub struct Info {
    /// File.
    pub file: String,
    /// Whether the file has its summary and indexes (a whole recording).
    pub has_summary: bool,
    /// Why reading stopped early, for a cut-off file.
    pub damaged: Option<String>,
    /// Messages.
    pub messages: u64,
    /// First to last log time, s.
    pub duration_s: f64,
    /// Channels by topic.
    pub channels: Vec<ChannelInfo>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The controller's cycles, from its recorded diagnostics (`None`: none recorded).
    pub controller: Option<crate::cycles::CycleStats>,
    /// Episode events (goal reached, timeout, contact lost, collision), in order.
    pub events: Vec<EventInfo>,
}

/// One recorded episode event.
#[derive(Debug, Serialize)]
pub struct EventInfo {
    /// Seconds after the recording's first message.
    pub t_s: f64,
    /// Topic.
    pub topic: String,
    /// Kind (`EVENT_KIND_GOAL_REACHED`, ...).
    pub kind: String,
    /// Reason.
    pub reason: String,
    /// Detail.
    pub detail: String,
}

/// Every readable message of a recording, its metadata, whether it has a summary, and what was
/// damaged (`None`: nothing).
struct Read {
    messages: Vec<RecordedMessage>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    has_summary: bool,
    damaged: Option<String>,
}

/// The problems of a read as one line: the first few, with their offsets, and how many.
fn damage_line(rec: &push_node::record::Recovered) -> Option<String> {
    let problems = rec.problems();
    if problems.is_empty() {
        return None;
    }
    let shown = problems.len().min(3);
    let mut line = problems[..shown].join("; ");
    if problems.len() > shown {
        line += &format!("; and {} more", problems.len() - shown);
    }
    Some(line)
}

fn read(path: &Path) -> Result<Read> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if !bytes.starts_with(mcap::MAGIC) {
        bail!(
            "{} is not an MCAP recording ({})",
            path.display(),
            if bytes.is_empty() {
                "the file is empty".to_string()
            } else {
                format!("{} bytes without the MCAP magic", bytes.len())
            }
        );
    }
    let rec = recover_messages(&bytes);
    Ok(Read {
        damaged: damage_line(&rec),
        messages: rec.messages,
        metadata: rec.metadata,
        has_summary: rec.has_summary,
    })
}

/// A gap between two messages of one channel longer than this is a pause (a recording's break, a
/// dataset's episodes 1000 s apart on its clock), not part of the stream's running time, ns.
const PAUSE_NS: u64 = 1_000_000_000;

/// The rate a channel runs at while it runs, Hz (0 for fewer than two messages): the messages
/// over the span they cover, with the pauses ([`PAUSE_NS`]) left out of both. Not the median
/// gap: a stream that publishes in bursts (the simulator's 12 states of a control step sent
/// together) has a median gap far below its period, and read 136.4 Hz for 1185 messages in
/// 10.0 s.
pub fn rate_between_messages(mut times: Vec<u64>) -> f64 {
    times.sort_unstable();
    let (count, span) = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|gap| *gap <= PAUSE_NS)
        .fold((0u64, 0u64), |(n, total), gap| (n + 1, total + gap));
    if span == 0 {
        0.0
    } else {
        count as f64 * 1e9 / span as f64
    }
}

/// Inspects a recording (whole or cut off).
pub fn info(path: &Path) -> Result<Info> {
    let Read {
        messages,
        metadata,
        has_summary,
        damaged,
    } = read(path)?;
    let mut channels: BTreeMap<(String, String), Vec<u64>> = BTreeMap::new();
    for m in &messages {
        channels
            .entry((m.topic.clone(), m.schema.clone()))
            .or_default()
            .push(m.log_time);
    }
    let first = messages.iter().map(|m| m.log_time).min().unwrap_or(0);
    let last = messages.iter().map(|m| m.log_time).max().unwrap_or(0);
    let mut cycles = crate::cycles::CycleLog::default();
    let mut any_cycle = false;
    let mut events = Vec::new();
    for m in &messages {
        // A payload that does not decode as its schema says is left out of both (it is counted
        // in its channel above).
        if m.schema == <msg::ControllerDiagnostics as Named>::FULL_NAME {
            if let Ok(d) = msg::ControllerDiagnostics::decode(m.data.as_slice()) {
                cycles.observe(&d);
                any_cycle = true;
            }
        } else if m.schema == <msg::EpisodeEvent as Named>::FULL_NAME {
            if let Ok(e) = msg::EpisodeEvent::decode(m.data.as_slice()) {
                events.push(EventInfo {
                    t_s: m.log_time.saturating_sub(first) as f64 * 1e-9,
                    topic: m.topic.clone(),
                    kind: msg::EventKind::try_from(e.kind)
                        .map_or_else(|_| e.kind.to_string(), |k| k.as_str_name().to_string()),
                    reason: e.reason,
                    detail: e.detail,
                });
            }
        }
    }
    Ok(Info {
        controller: any_cycle.then(|| cycles.stats()),
        events,
        file: path.display().to_string(),
        has_summary,
        damaged,
        messages: messages.len() as u64,
        duration_s: last.saturating_sub(first) as f64 * 1e-9,
        channels: channels
            .into_iter()
            .map(|((topic, schema), times)| ChannelInfo {
                topic,
                schema,
                messages: times.len() as u64,
                rate_hz: rate_between_messages(times),
            })
            .collect(),
        metadata,
    })
}

/// Writes the messages readable in `input` to a whole file `output`; returns (messages, why the
/// input stopped early).
pub fn recover(input: &Path, output: &Path) -> Result<(u64, Option<String>)> {
    let Read {
        messages,
        damaged: stopped,
        ..
    } = read(input)?;
    if input.canonicalize().ok() == output.canonicalize().ok() && output.exists() {
        bail!(
            "recover writes a new file: {} is the input",
            output.display()
        );
    }
    let mut rec = McapRecorder::create(output)?;
    let mut meta = BTreeMap::new();
    meta.insert("recovered_from".to_string(), input.display().to_string());
    meta.insert(
        "stopped".to_string(),
        stopped.clone().unwrap_or_else(|| "whole file".into()),
    );
    rec.metadata("push.recover", meta)?;
    for m in &messages {
        let schema = (!m.schema.is_empty()).then_some(m.schema.as_str());
        rec.write_raw(&m.topic, schema, &m.data, m.log_time, m.publish_time)?;
    }
    rec.finish()?;
    Ok((messages.len() as u64, stopped))
}

/// `pushctl log ...`
pub async fn run(mesh: &MeshArgs, cmd: &LogCommand) -> Result<()> {
    match cmd {
        LogCommand::Record(args) => push_logger::run_service(mesh, args).await.map(|_| ()),
        LogCommand::Info(args) => {
            let i = info(&args.file)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&i)?);
            } else {
                let span = if i.metadata.contains_key("dataset") {
                    "a dataset (its trajectories are 1000 s apart on its clock)".to_string()
                } else {
                    format!("over {:.3} s", i.duration_s)
                };
                println!(
                    "{}: {} messages, {span}, summary: {}",
                    i.file,
                    i.messages,
                    if i.has_summary {
                        "yes"
                    } else {
                        "no (cut off? try pushctl log recover)"
                    }
                );
                if let Some(d) = &i.damaged {
                    println!("damaged or cut off (kept what is readable): {d}");
                }
                println!("| topic | type | messages | rate [Hz] |\n|---|---|---|---|");
                for c in &i.channels {
                    println!(
                        "| {} | {} | {} | {:.1} |",
                        c.topic,
                        if c.schema.is_empty() {
                            "(raw)"
                        } else {
                            &c.schema
                        },
                        c.messages,
                        c.rate_hz
                    );
                }
                for (name, entries) in &i.metadata {
                    println!("metadata {name}: {entries:?}");
                }
                if let Some(c) = &i.controller {
                    println!("controller: {}", c.line());
                }
                for e in &i.events {
                    println!(
                        "{:>8.2} s {} {} ({}) {}",
                        e.t_s, e.topic, e.kind, e.reason, e.detail
                    );
                }
            }
            Ok(())
        }
        LogCommand::Scene(args) => {
            let world = push_models::world::WorldConfig::load_or_default(args.world.as_deref())?;
            let r = add_scene(&args.input, &args.output, args.robot.as_deref(), &world)?;
            println!(
                "{}: {} recorded messages and {} scene messages of {} (open it in Foxglove's 3D panel){}{}",
                args.output.display(),
                r.copied,
                r.scene,
                r.robot,
                if r.invalid > 0 {
                    format!("; {} messages did not decode and are copied but not drawn", r.invalid)
                } else {
                    String::new()
                },
                r.damaged
                    .map(|d| format!("; the input is damaged or cut off: {d}"))
                    .unwrap_or_default()
            );
            Ok(())
        }
        LogCommand::Recover(args) => {
            let (n, stopped) = recover(&args.input, &args.output)?;
            println!(
                "{n} messages written to {} ({})",
                args.output.display(),
                stopped.map_or("the input was whole".into(), |s| format!(
                    "input stopped: {s}"
                ))
            );
            Ok(())
        }
    }
}

/// Arguments of `pushctl replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    pub file: PathBuf,
    /// Speed factor (2 = twice as fast), or "max" for no waiting.
    #[arg(long, default_value = "1")]
    pub speed: String,
    /// Play the recording again and again until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Only topics matching this regular expression.
    #[arg(long)]
    pub topics: Option<String>,
    /// Start this many seconds into the recording.
    #[arg(long)]
    pub start: Option<f64>,
    /// End this many seconds into the recording.
    #[arg(long)]
    pub end: Option<f64>,
    /// Also publish recorded velocity commands (`.../cmd_vel`): they drive whatever robot listens.
    #[arg(long)]
    pub allow_commands: bool,
}

/// What a replay did.
#[derive(Debug, Default, Clone, Copy)]
pub struct ReplayStats {
    /// Messages published.
    pub published: u64,
    /// Velocity commands held back (no `--allow-commands`).
    pub commands_skipped: u64,
}

/// A channel of the view's topics (`/<robot>/scene/...`, `pushctl log scene`), which a replay
/// leaves out: they are drawings of the mesh's messages, and a name that starts with `/` is never
/// a Zenoh key.
pub fn is_view_topic(topic: &str) -> bool {
    topic.starts_with('/')
}

/// The messages a replay publishes, in log-time order.
pub fn select(
    messages: Vec<RecordedMessage>,
    args: &ReplayArgs,
) -> Result<(Vec<RecordedMessage>, u64)> {
    let re = args
        .topics
        .as_deref()
        .map(regex::Regex::new)
        .transpose()
        .context("--topics")?;
    let first = messages.iter().map(|m| m.log_time).min().unwrap_or(0);
    let at = |s: Option<f64>, default: u64| {
        s.map_or(default, |s| first.saturating_add((s.max(0.0) * 1e9) as u64))
    };
    let (from, to) = (at(args.start, 0), at(args.end, u64::MAX));
    let command_suffix = format!("/{}", push_proto::keys::Stream::CmdVel.suffix());
    let mut skipped = 0;
    let mut out: Vec<RecordedMessage> = messages
        .into_iter()
        .filter(|m| m.log_time >= from && m.log_time <= to)
        // The view's scene topics (`pushctl log scene`) are drawings, not messages of the mesh.
        .filter(|m| !is_view_topic(&m.topic))
        .filter(|m| re.as_ref().is_none_or(|r| r.is_match(&m.topic)))
        .filter(|m| {
            let command = m.topic.ends_with(&command_suffix);
            if command && !args.allow_commands {
                skipped += 1;
            }
            !command || args.allow_commands
        })
        .collect();
    out.sort_by_key(|m| m.log_time);
    Ok((out, skipped))
}

/// Publishes the selected messages with the recorded spacing divided by `speed` (`None`: as fast
/// as possible). The last 2 ms before each message are spun, not slept, for sub-ms timing.
pub async fn replay(
    session: &push_node::zenoh::Session,
    messages: &[RecordedMessage],
    speed: Option<f64>,
    bar: &indicatif::ProgressBar,
) -> Result<u64> {
    use push_node::zenoh::bytes::Encoding;
    let mut publishers = std::collections::HashMap::new();
    let first = messages.first().map_or(0, |m| m.log_time);
    let t0 = tokio::time::Instant::now();
    for m in messages {
        if let Some(s) = speed {
            let target = t0 + Duration::from_secs_f64((m.log_time - first) as f64 * 1e-9 / s);
            if let Some(coarse) = target.checked_sub(Duration::from_millis(2)) {
                tokio::time::sleep_until(coarse).await;
            }
            while tokio::time::Instant::now() < target {
                std::hint::spin_loop();
            }
        }
        let key = (m.topic.clone(), m.schema.clone());
        let p = match publishers.entry(key) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => {
                let encoding = if m.schema.is_empty() {
                    Encoding::ZENOH_BYTES
                } else {
                    Encoding::APPLICATION_PROTOBUF.with_schema(m.schema.clone())
                };
                v.insert(
                    session
                        .declare_publisher(m.topic.clone())
                        .encoding(encoding)
                        .await
                        .map_err(|e| {
                            anyhow::anyhow!("declaring a publisher on {}: {e}", m.topic)
                        })?,
                )
            }
        };
        p.put(m.data.clone())
            .await
            .map_err(|e| anyhow::anyhow!("publishing on {}: {e}", m.topic))?;
        bar.inc(1);
    }
    Ok(messages.len() as u64)
}

/// `pushctl replay`
pub async fn run_replay(mesh: &MeshArgs, args: &ReplayArgs) -> Result<ReplayStats> {
    let speed = match args.speed.as_str() {
        "max" => None,
        s => match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Some(v),
            _ => bail!("--speed {s:?}: a factor > 0 or \"max\""),
        },
    };
    let Read {
        messages,
        damaged: stopped,
        ..
    } = read(&args.file)?;
    if let Some(s) = stopped {
        tracing::warn!(file = %args.file.display(), stopped = %s, "recording is cut off: replaying what is readable");
    }
    let (messages, commands_skipped) = select(messages, args)?;
    if commands_skipped > 0 {
        tracing::warn!(
            commands_skipped,
            "velocity commands not replayed (pass --allow-commands to drive a robot with them)"
        );
    }
    if messages.is_empty() {
        bail!(
            "nothing to replay from {} with these filters",
            args.file.display()
        );
    }
    let session = mesh.open_with_retry(Duration::from_secs(10)).await?;
    // Give late subscribers a moment to see the publishers before the first message.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut stats = ReplayStats {
        published: 0,
        commands_skipped,
    };
    loop {
        let bar = crate::progress::bar_with(
            messages.len() as u64,
            "replay (messages)",
            "replay {bar:30} {pos}/{len} msgs {per_sec} elapsed {elapsed}",
        );
        let shutdown = push_node::shutdown_signal();
        tokio::select! {
            r = replay(&session, &messages, speed, &bar) => stats.published += r?,
            _ = shutdown => { bar.finish_and_clear(); break; }
        }
        bar.finish_and_clear();
        if !args.repeat {
            break;
        }
    }
    let held = if stats.commands_skipped > 0 {
        format!(" ({} velocity commands held back)", stats.commands_skipped)
    } else {
        String::new()
    };
    println!(
        "replayed {} messages from {}{held}",
        stats.published,
        args.file.display()
    );
    let _ = session.close().await;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(stamp_ns: u64) -> Option<msg::Header> {
        Some(msg::Header {
            stamp_ns,
            seq: 0,
            frame_id: "world".into(),
        })
    }

    /// A short recording of robot `r1`: states at 120 Hz, one diagnostics message, an event and
    /// a stream the view does not draw.
    fn write_recording(path: &Path) {
        let mut rec = McapRecorder::create(path).unwrap();
        let t0 = 1_000_000_000;
        for i in 0..60u64 {
            let t = t0 + i * 8_333_333;
            let s = msg::PushState {
                header: header(t),
                robot: Some(msg::RobotState {
                    header: header(t),
                    x: i as f64 * 0.01,
                    ..Default::default()
                }),
                object: Some(msg::ObjectState {
                    header: header(t),
                    x: 0.8 + i as f64 * 0.01,
                    ..Default::default()
                }),
                contact: None,
                episode: 1,
            };
            rec.write("push/r1/state", &s, t, t).unwrap();
        }
        let d = msg::ControllerDiagnostics {
            header: header(t0),
            chosen: Some(msg::Trajectory2D {
                robot: vec![msg::Pose2D::default(); 3],
                object: vec![msg::Pose2D::default(); 3],
                ..Default::default()
            }),
            ..Default::default()
        };
        rec.write("push/r1/mppi/diag", &d, t0, t0).unwrap();
        let e = msg::EpisodeEvent {
            header: header(t0),
            kind: msg::EventKind::GoalReached as i32,
            episode: 1,
            ..Default::default()
        };
        rec.write("push/r1/events", &e, t0 + 1, t0 + 1).unwrap();
        let c = msg::VelocityCommand {
            header: header(t0),
            v: 0.3,
            omega: 0.0,
        };
        rec.write("push/r1/cmd_vel", &c, t0 + 2, t0 + 2).unwrap();
        rec.finish().unwrap();
    }

    #[test]
    fn a_channel_rate_is_its_rate_while_it_runs_not_over_the_gaps() {
        // Two episodes of 10 Hz, 1000 s apart.
        let mut times: Vec<u64> = (0..20).map(|i| i * 100_000_000).collect();
        times.extend((0..20).map(|i| 1_000_000_000_000 + i * 100_000_000));
        assert!((rate_between_messages(times) - 10.0).abs() < 1e-9);
        assert_eq!(rate_between_messages(vec![5]), 0.0);
    }

    #[test]
    fn a_channel_that_publishes_in_bursts_reads_its_count_over_its_span() {
        // 120 Hz in bursts: the 12 states of each 0.1 s control step 1 ms apart, for 10 s. The
        // median gap (1 ms) read 1000 Hz; the count over the span reads the stream's 120.
        let times: Vec<u64> = (0..100u64)
            .flat_map(|step| (0..12u64).map(move |i| step * 100_000_000 + i * 1_000_000))
            .collect();
        let span_s = (times[times.len() - 1] - times[0]) as f64 * 1e-9;
        let rate = rate_between_messages(times.clone());
        assert!(
            (rate - (times.len() - 1) as f64 / span_s).abs() < 1e-9,
            "{rate}"
        );
        assert!((rate - 121.0).abs() < 0.1, "{rate}");
        // All at one instant: no span, no rate.
        assert_eq!(rate_between_messages(vec![7, 7, 7]), 0.0);
    }

    #[test]
    fn a_recording_gains_the_scene_topics_and_keeps_every_recorded_message() {
        let dir = std::env::temp_dir().join(format!("push-scene-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (input, output) = (dir.join("run.mcap"), dir.join("scene.mcap"));
        write_recording(&input);
        let world = push_models::world::WorldConfig::default_world();
        let r = add_scene(&input, &output, None, &world).unwrap();
        assert_eq!(r.robot, "r1", "the robot is found from the state channel");
        assert_eq!(r.copied, 63);
        // 60 states at 120 Hz over 0.5 s give 15 robot updates at 30 Hz (4 topics each), plus
        // the diagnostics, the event, the command and the world.
        assert_eq!(r.scene, 15 * 4 + 1 + 1 + 1 + 1, "{r:?}");
        // The copy is in log-time order (the recording's order where times are equal).
        let mut original = push_node::record::read_messages(&input).unwrap();
        original.sort_by_key(|m| m.log_time);
        let out = push_node::record::read_messages(&output).unwrap();
        let recorded: Vec<_> = out.iter().filter(|m| !is_view_topic(&m.topic)).collect();
        assert_eq!(recorded.len(), original.len());
        for (a, b) in original.iter().zip(&recorded) {
            assert_eq!(
                (&a.topic, &a.schema, &a.data),
                (&b.topic, &b.schema, &b.data)
            );
        }
        let scene_topics: std::collections::BTreeSet<(&str, &str)> = out
            .iter()
            .filter(|m| is_view_topic(&m.topic))
            .map(|m| (m.topic.as_str(), m.schema.as_str()))
            .collect();
        assert!(scene_topics.contains(&("/r1/scene/robot", "foxglove.SceneUpdate")));
        assert!(scene_topics.contains(&("/r1/scene/mppi", "foxglove.SceneUpdate")));
        assert!(scene_topics.contains(&("/r1/events", "foxglove.Log")));
        assert!(scene_topics.contains(&("/r1/tf", "foxglove.FrameTransforms")));
        assert!(scene_topics.contains(&("/r1/cmd_vel", "push.v1.VelocityCommand")));
        assert!(scene_topics.contains(&("/r1/velocity", "push.v1.VelocityCommand")));
        // A replay of the result publishes what was recorded, not the drawings.
        let args = ReplayArgs::parse_from_test(&output);
        let (selected, commands) = select(out, &args).unwrap();
        assert_eq!(commands, 1);
        assert_eq!(selected.len(), original.len() - 1);
        assert!(selected.iter().all(|m| m.topic.starts_with("push/")));
        // The input is never overwritten.
        assert!(add_scene(&input, &input, None, &world).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    impl ReplayArgs {
        fn parse_from_test(file: &Path) -> ReplayArgs {
            use clap::Parser;
            #[derive(clap::Parser)]
            struct Cli {
                #[command(flatten)]
                replay: ReplayArgs,
            }
            Cli::parse_from(["replay", &file.display().to_string()]).replay
        }
    }
}
