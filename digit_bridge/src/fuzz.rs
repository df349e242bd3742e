//! The entry points of the fuzz targets (`digit_bridge/fuzz/`, run with `cargo fuzz`): the
//! robot's frames as the client reads them, and a client's frames as the mock handles them.
//! The regression test (`tests/bridge.rs`) runs every input the fuzzer kept
//! (`fuzz/regressions/TARGET/`) through the same function in CI.

use crate::mock::{MockConfig, Realism, handle_offline};
use crate::perception::stream::{FrameReader, StreamConfig};
use crate::perception::{DecodeError, FrameDecoder, Limits, RawFrame};
use crate::protocol::{Event, Frame, Request};

/// A fuzz target: bytes in, a panic on a broken promise.
pub type Target = fn(&[u8]);

/// The targets, by name.
pub const TARGETS: &[(&str, Target)] = &[
    ("client_frame", client_frame),
    ("mock_frames", mock_frames),
    ("stream_frames", stream_frames),
];

/// One frame from the robot, as the client and the followers read it: an accepted frame
/// prints back to itself, and a pose read from it is finite.
pub fn client_frame(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(f) = Frame::parse(text) else {
        return;
    };
    assert_eq!(
        Frame::parse(&f.to_text()).as_ref(),
        Ok(&f),
        "frame round trip"
    );
    let event = Event::read(&f);
    if let Some((p, vel)) = event.base_pose() {
        assert!(
            p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite(),
            "finite pose {p:?}"
        );
        if let Some(v) = vel {
            assert!(
                v.vx.is_finite() && v.vy.is_finite() && v.wz.is_finite(),
                "finite velocity"
            );
        }
    }
}

/// A client's frames, one per line, as the realistic mock handles them, with 50 ms of
/// simulated time after each: an accepted request writes back to itself, every reply is a
/// frame, and the robot's pose stays finite whatever it was told.
pub fn mock_frames(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let lines: Vec<&str> = text.lines().take(64).collect();
    for line in &lines {
        if let Ok(f) = Frame::parse(line)
            && let Ok(req) = Request::parse(&f)
        {
            let again = Request::parse(&req.frame(f.refnum));
            assert_eq!(again.as_ref(), Ok(&req), "request round trip");
        }
    }
    let cfg = MockConfig {
        realism: Some(Realism::default()),
        ..MockConfig::default()
    };
    let (replies, pose) = handle_offline(cfg, &lines, 0.05);
    for r in &replies {
        assert!(Frame::parse(r).is_ok(), "the mock sends frames: {r}");
    }
    assert!(
        pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite(),
        "finite pose {pose:?}"
    );
}

/// A perception stream's bytes as the frame decoder reads them, in chunks whose sizes the
/// input's first byte sets: the frames (and the frames dropped, with why) are the same in any
/// chunking as in one piece, each frame holds exactly the data its header announces, and every
/// point a frame gives is finite and counted.
pub fn stream_frames(data: &[u8]) {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let limits = Limits {
        max_header_bytes: 4096,
        max_data_bytes: 1 << 20,
    };
    let decode = |step: usize| -> Vec<Result<RawFrame, DecodeError>> {
        let mut d = FrameDecoder::new(limits);
        let mut out = vec![];
        for c in bytes.chunks(step.max(1)) {
            d.push(c);
            while let Some(f) = d.next_frame() {
                out.push(f);
            }
        }
        out
    };
    let whole = decode(bytes.len());
    assert_eq!(
        decode(usize::from(chunk)),
        whole,
        "the same in any chunking"
    );
    let mut reader = FrameReader::new(&StreamConfig::new("fuzz"));
    for f in whole.iter().flatten() {
        assert_eq!(
            Ok(f.data.len()),
            f.header.data_len(),
            "exactly the data announced"
        );
        if let Some(sf) = reader.read(f, tokio::time::Instant::now()) {
            assert!(
                sf.cloud.points.iter().flatten().all(|v| v.is_finite()),
                "finite points"
            );
            let c = sf.cloud.counts;
            let n = (f.data.len() / (f.header.format.channels() * 4)) as u64;
            assert_eq!(
                c.kept + c.zero + c.non_finite + c.out_of_range + c.body,
                n,
                "every point counted"
            );
        }
    }
}
