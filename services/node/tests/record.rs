//! MCAP recordings: byte-exact round trip, the file's structure (summary, schemas before use,
//! chunk and message indexes, indexed access), and recovery of files cut at random offsets.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::record::{read_messages, read_recording_bytes, recover_messages, McapRecorder};
use push_proto::descriptor::Named;
use push_proto::msg;
use rand::{Rng, SeedableRng};

fn header(seq: u64, stamp_ns: u64) -> Option<msg::Header> {
    Some(msg::Header {
        stamp_ns,
        seq,
        frame_id: "world".into(),
    })
}

/// Writes `batches` batches of mixed messages, flushing after each; returns the expected
/// (topic, schema, bytes, log_time) in order and the file length after each flush.
/// (topic, schema, payload, log time) of each message written.
type Expected = Vec<(String, String, Vec<u8>, u64)>;

fn write(path: &std::path::Path, batches: usize) -> (Expected, Vec<u64>) {
    let mut rec = McapRecorder::create(path).unwrap_or_else(|e| panic!("{e}"));
    let mut expected = Vec::new();
    let mut flushed_at = Vec::new();
    let mut t = 1_000_000_000u64;
    for b in 0..batches {
        for i in 0..20u64 {
            t += 8_333_333;
            let seq = b as u64 * 20 + i;
            let cmd = msg::VelocityCommand {
                header: header(seq, t),
                v: 0.01 * i as f64,
                omega: -0.02 * i as f64,
            };
            let goal = msg::Goal {
                header: header(seq, t),
                x: b as f64,
                y: i as f64,
                tolerance: 0.0,
            };
            let raw = vec![0xde, 0xad, b as u8, i as u8];
            rec.write("push/r/cmd_vel", &cmd, t, t - 1)
                .unwrap_or_else(|e| panic!("{e}"));
            rec.write("push/r/goal", &goal, t + 1, t)
                .unwrap_or_else(|e| panic!("{e}"));
            rec.write_raw("push/r/unknown", None, &raw, t + 2, t + 2)
                .unwrap_or_else(|e| panic!("{e}"));
            expected.push((
                "push/r/cmd_vel".into(),
                msg::VelocityCommand::FULL_NAME.into(),
                prost::Message::encode_to_vec(&cmd),
                t,
            ));
            expected.push((
                "push/r/goal".into(),
                msg::Goal::FULL_NAME.into(),
                prost::Message::encode_to_vec(&goal),
                t + 1,
            ));
            expected.push(("push/r/unknown".into(), String::new(), raw, t + 2));
        }
        rec.flush().unwrap_or_else(|e| panic!("{e}"));
        flushed_at.push(std::fs::metadata(path).map(|m| m.len()).unwrap_or(0));
    }
    rec.finish().unwrap_or_else(|e| panic!("{e}"));
    (expected, flushed_at)
}

#[test]
fn round_trip_is_byte_exact_in_order_with_schemas() {
    let path = std::env::temp_dir().join(format!("push-record-rt-{}.mcap", std::process::id()));
    let (expected, _) = write(&path, 5);
    let back = read_messages(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back.len(), expected.len());
    for (m, (topic, schema, data, log_time)) in back.iter().zip(&expected) {
        assert_eq!(
            (&m.topic, &m.schema, &m.data, m.log_time),
            (topic, schema, data, *log_time)
        );
    }
    // Sequences count per channel from 0.
    let cmd_seqs: Vec<u32> = back
        .iter()
        .filter(|m| m.topic.ends_with("cmd_vel"))
        .map(|m| m.sequence)
        .collect();
    assert_eq!(cmd_seqs, (0..100).collect::<Vec<u32>>());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn file_has_summary_schemas_and_indexes() {
    let path = std::env::temp_dir().join(format!("push-record-idx-{}.mcap", std::process::id()));
    let (expected, _) = write(&path, 4);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let summary = mcap::Summary::read(&bytes)
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|| panic!("no summary"));
    assert_eq!(summary.channels.len(), 3);
    let names: Vec<String> = summary.schemas.values().map(|s| s.name.clone()).collect();
    assert!(
        names.contains(&msg::VelocityCommand::FULL_NAME.to_string())
            && names.contains(&msg::Goal::FULL_NAME.to_string()),
        "{names:?}"
    );
    for s in summary.schemas.values() {
        assert_eq!(s.encoding, "protobuf");
        assert!(
            !s.data.is_empty(),
            "schema {} carries the FileDescriptorSet",
            s.name
        );
    }
    let raw = summary
        .channels
        .values()
        .find(|c| c.topic == "push/r/unknown")
        .unwrap_or_else(|| panic!("raw channel"));
    assert!(
        raw.schema.is_none(),
        "unknown types are recorded without schema"
    );
    let stats = summary
        .stats
        .as_ref()
        .unwrap_or_else(|| panic!("statistics"));
    assert_eq!(stats.message_count, expected.len() as u64);
    assert_eq!(summary.chunk_indexes.len(), 4, "one chunk per flush");
    // Indexed access: every chunk's message indexes point at messages that decode.
    let mut indexed = 0;
    for chunk in &summary.chunk_indexes {
        let indexes = summary
            .read_message_indexes(&bytes, chunk)
            .unwrap_or_else(|e| panic!("{e}"));
        for (channel, entries) in indexes {
            for e in entries {
                let m = summary
                    .seek_message(&bytes, chunk, &e)
                    .unwrap_or_else(|err| panic!("{err}"));
                assert_eq!(m.channel.topic, channel.topic);
                indexed += 1;
            }
        }
    }
    assert_eq!(indexed, expected.len());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn truncated_files_recover_everything_before_the_last_flush() {
    let path = std::env::temp_dir().join(format!("push-record-cut-{}.mcap", std::process::id()));
    let (expected, flushed_at) = write(&path, 10);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let per_batch = expected.len() / flushed_at.len();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    for _ in 0..60 {
        let cut = rng.random_range(flushed_at[0] as usize..bytes.len());
        let rec = recover_messages(&bytes[..cut]);
        let complete = flushed_at.iter().filter(|&&f| f as usize <= cut).count();
        assert!(
            rec.messages.len() >= complete * per_batch,
            "cut at {cut}: {} messages, {complete} flushes before the cut",
            rec.messages.len()
        );
        for (m, (topic, _, data, _)) in rec.messages.iter().zip(&expected) {
            assert_eq!(
                (&m.topic, &m.data),
                (topic, data),
                "recovered messages are the recorded ones, in order"
            );
        }
    }
    let whole = recover_messages(&bytes);
    assert_eq!(
        (whole.messages.len(), whole.stopped.clone()),
        (expected.len(), None)
    );
    assert!(whole.is_whole() && whole.has_summary);
    let _ = std::fs::remove_file(&path);
}

/// Random damage to a real recording never panics or aborts the reader, and never passes
/// unnoticed: every single-byte change, anywhere in the file, is reported (chunk CRCs, the data
/// and summary sections' CRCs, the framing); what is read back is only recorded messages, in
/// order, byte for byte; and a damaged chunk costs only its own messages (the reader goes on
/// with the next chunk). Cases: `PUSH_FUZZ_CASES` (default 3000; set it higher for a longer
/// run), fixed seed.
#[test]
fn damaged_recordings_never_crash_the_reader_and_are_reported() {
    let path = std::env::temp_dir().join(format!("push-record-fuzz-{}.mcap", std::process::id()));
    let (expected, _) = write(&path, 10);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let _ = std::fs::remove_file(&path);
    assert!(read_recording_bytes(&bytes).is_whole());
    let cases: usize = std::env::var("PUSH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(2026);
    let (mut reported, mut lost_one_chunk) = (0usize, 0usize);
    for case in 0..cases {
        let mut damaged = bytes.clone();
        let kind = case % 4;
        let flips = if kind == 3 { rng.random_range(2..8) } else { 1 };
        for _ in 0..flips {
            let at = rng.random_range(0..damaged.len());
            damaged[at] ^= 1 << rng.random_range(0..8);
        }
        if kind == 2 {
            let cut = rng.random_range(0..damaged.len());
            damaged.truncate(cut);
        }
        let strict = read_recording_bytes(&damaged);
        let lenient = recover_messages(&damaged);
        for rec in [&strict, &lenient] {
            // Only recorded messages, in order, byte for byte.
            let mut next = expected.iter();
            for m in &rec.messages {
                assert!(
                    next.any(|(topic, _, data, t)| *topic == m.topic
                        && *data == m.data
                        && *t == m.log_time),
                    "case {case}: a message that was not recorded, or out of order"
                );
            }
        }
        if damaged != bytes {
            assert!(!strict.is_whole(), "case {case}: damage went unreported");
            reported += 1;
        }
        if kind == 0 && lenient.messages.len() == expected.len() - 60 {
            lost_one_chunk += 1;
        }
    }
    assert!(reported >= cases * 9 / 10, "{reported} of {cases} reported");
    // A flipped byte inside one of the ten chunks loses that chunk's 60 messages only.
    assert!(
        lost_one_chunk > 0,
        "no single-chunk loss among {cases} cases"
    );
}
