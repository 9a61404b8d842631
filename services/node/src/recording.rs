//! Datasets as MCAP recordings (the same format the logger records on the robot, so a lab
//! recording is a dataset too): `PushState` on `push/<robot>/state`, `VelocityCommand` on
//! `push/<robot>/cmd_vel`, one episode per trajectory.

use crate::convert::{command_to_msg, object_to_msg, robot_to_msg};
use crate::record::{read_recording, McapRecorder, RecordError};
use push_models::dataset::{Sample, Trajectory};
use push_models::types::UnicycleCommand;
use push_proto::keys::{self, Stream};
use push_proto::msg;
use std::collections::BTreeMap;
use std::path::Path;
use thiserror::Error;

/// Errors reading or writing a dataset.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// MCAP I/O.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A message on a state or command channel did not decode.
    #[error("{path}: message {index} on {topic} does not decode: {detail}")]
    Decode {
        /// File.
        path: String,
        /// Message index in the file.
        index: usize,
        /// Channel.
        topic: String,
        /// Why.
        detail: String,
    },
    /// Nothing usable in the file.
    #[error("{path}: no PushState messages on a `.../state` channel")]
    Empty {
        /// File.
        path: String,
    },
}

/// Seconds between episodes on the recording's time line (keeps log times increasing).
const EPISODE_SPACING_NS: u64 = 1_000_000_000_000;

/// Writes trajectories as an MCAP dataset; `metadata` goes into a `dataset` metadata record.
pub fn write_dataset(
    path: &Path,
    robot: &str,
    trajectories: &[Trajectory],
    metadata: BTreeMap<String, String>,
) -> Result<(), DatasetError> {
    let mut rec = McapRecorder::create(path)?;
    rec.metadata("dataset", metadata)?;
    let state_topic = keys::stream(robot, Stream::State);
    let cmd_topic = keys::stream(robot, Stream::CmdVel);
    let mut seq = 0u64;
    for (i, t) in trajectories.iter().enumerate() {
        for s in &t.samples {
            let stamp = i as u64 * EPISODE_SPACING_NS + (s.t * 1e9).round() as u64;
            let header = msg::Header {
                stamp_ns: stamp,
                seq,
                frame_id: "world".into(),
            };
            seq += 1;
            let state = msg::PushState {
                header: Some(header.clone()),
                robot: Some(robot_to_msg(&s.robot, header.clone())),
                object: Some(object_to_msg(&s.object, header.clone())),
                contact: None,
                episode: t.id,
            };
            rec.write(&state_topic, &state, stamp, stamp)?;
            rec.write(
                &cmd_topic,
                &command_to_msg(&s.command, header),
                stamp,
                stamp,
            )?;
        }
    }
    rec.finish()?;
    Ok(())
}

/// Reads a dataset or a logger recording and pairs robot state, object state and command every
/// `period` seconds per episode: the latest state and the latest command at each tick (a command
/// older than `command_timeout` counts as stop, as the base does).
pub fn read_trajectories(
    path: &Path,
    period: f64,
    command_timeout: f64,
) -> Result<Vec<Trajectory>, DatasetError> {
    let p = path.display().to_string();
    // A damaged recording gives what is readable (training from a log cut off by a crash or a
    // flipped bit keeps its good chunks); what was skipped is said, with the offsets.
    let rec = read_recording(path)?;
    for problem in rec.problems() {
        tracing::warn!(file = %p, %problem, "damaged recording: reading what is readable");
    }
    let messages = rec.messages;
    let mut states: BTreeMap<u64, Vec<(u64, msg::PushState)>> = BTreeMap::new();
    let mut commands: Vec<(u64, UnicycleCommand)> = Vec::new();
    for (index, m) in messages.iter().enumerate() {
        let decode_err = |detail: String| DatasetError::Decode {
            path: p.clone(),
            index,
            topic: m.topic.clone(),
            detail,
        };
        if m.topic.ends_with("/state") && m.schema == "push.v1.PushState" {
            let s = push_proto::decode_checked::<msg::PushState>(&m.data)
                .map_err(|e| decode_err(e.to_string()))?;
            let stamp = s.header.as_ref().map_or(m.log_time, |h| h.stamp_ns);
            states.entry(s.episode).or_default().push((stamp, s));
        } else if m.topic.ends_with("/cmd_vel") && m.schema == "push.v1.VelocityCommand" {
            let c = push_proto::decode_checked::<msg::VelocityCommand>(&m.data)
                .map_err(|e| decode_err(e.to_string()))?;
            let stamp = c.header.as_ref().map_or(m.log_time, |h| h.stamp_ns);
            commands.push((stamp, crate::convert::command_from_msg(&c)));
        }
    }
    if states.is_empty() {
        return Err(DatasetError::Empty { path: p });
    }
    commands.sort_by_key(|c| c.0);
    let period_ns = (period * 1e9).round() as u64;
    let timeout_ns = (command_timeout * 1e9).round() as u64;
    let tolerance = period_ns / 20;
    let mut out = Vec::new();
    for (episode, mut list) in states {
        list.sort_by_key(|s| s.0);
        let t0 = list[0].0;
        let t_end = list[list.len() - 1].0;
        let mut samples = Vec::new();
        let mut si = 0;
        let mut tick = t0;
        while tick <= t_end + tolerance {
            while si + 1 < list.len() && list[si + 1].0 <= tick + tolerance {
                si += 1;
            }
            let ci = commands.partition_point(|c| c.0 <= tick + tolerance);
            let command = match ci.checked_sub(1).map(|i| commands[i]) {
                Some((stamp, c)) if tick + tolerance - stamp <= timeout_ns => c,
                _ => UnicycleCommand::STOP,
            };
            if let Some((robot, object)) = crate::convert::push_state_from_msg(&list[si].1) {
                samples.push(Sample {
                    t: (tick - t0) as f64 * 1e-9,
                    robot,
                    object,
                    command,
                });
            }
            tick += period_ns;
        }
        out.push(Trajectory {
            id: episode,
            samples,
        });
    }
    Ok(out)
}
