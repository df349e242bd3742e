//! The fault matrix (issue #14, item 2, the input side): for each input kind, a table of
//! corruptions of real bytes. Every case must give an error or a counted skip naming the
//! input: never a panic, never more than a bounded time. (An allocation of what a corrupt
//! length claims would abort the whole test process, so a passing run also shows none was
//! made; a finer allocation bound needs a counting allocator, which `unsafe_code = "forbid"`
//! rules out here.)

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::time::{Duration, Instant};

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const TIME_BOUND: Duration = Duration::from_secs(20);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs one case: no panic, within the time bound; the outcome's text.
fn case(name: &str, f: impl FnOnce() -> String + std::panic::UnwindSafe) -> String {
    let t = Instant::now();
    let out = std::panic::catch_unwind(f).unwrap_or_else(|_| panic!("{name}: panicked"));
    let took = t.elapsed();
    assert!(took <= TIME_BOUND, "{name}: took {took:?}");
    out
}

/// The MCAP path as `replay` reads it (stage one end to end).
fn perceive(bytes: Vec<u8>) -> String {
    let cfg = pipeline::Config::default();
    match pipeline::perception::perceive(std::io::Cursor::new(bytes), "case.mcap", &cfg) {
        Ok(p) => format!(
            "ok: {} clouds, {} damage, {} skipped",
            p.summary.stats.clouds,
            p.summary.damage.len(),
            p.summary.stats.skipped_undecodable + p.summary.stats.skipped_no_tf
        ),
        Err(e) => {
            let t = e.to_string();
            assert!(t.contains("case.mcap"), "the error names the input: {t}");
            format!("error: {t}")
        }
    }
}

/// The offsets of the top-level records after the magic: (opcode, offset of the length).
fn records(bytes: &[u8]) -> Vec<(u8, usize)> {
    let mut out = vec![];
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((op, at + 1));
        at = match at.checked_add(9 + len) {
            Some(n) => n,
            None => break,
        };
    }
    out
}

#[test]
fn corrupt_recordings_give_errors_or_counted_skips_never_a_crash() {
    let bytes = std::fs::read(root().join("recordings/paper_single.mcap")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let mut outcomes = std::collections::BTreeMap::<String, usize>::new();
    let mut note = |k: &str, out: String| {
        let kind = out.split(':').next().unwrap_or("").to_string();
        *outcomes.entry(format!("{k} {kind}")).or_default() += 1;
    };
    // Truncation at many offsets (the header, inside chunks, in the summary).
    for k in 0..24 {
        let at = if k < 4 {
            [0, 4, 8, 20][k]
        } else {
            rng.random_range(0..bytes.len())
        };
        let b = bytes[..at].to_vec();
        let out = case(&format!("truncated at {at}"), || perceive(b));
        // A file cut short is never read as whole: an error, or damage counted.
        assert!(
            out.starts_with("error") || !out.contains(" 0 damage"),
            "cut at {at}: {out}"
        );
        note("truncated", out);
    }
    // Bit flips at seeded positions, one per copy, and bursts of 64.
    for k in 0..24 {
        let mut b = bytes.clone();
        let n = if k % 2 == 0 { 1 } else { 64 };
        for _ in 0..n {
            let i = rng.random_range(0..b.len());
            b[i] ^= 1 << rng.random_range(0..8);
        }
        note("bit flips", case(&format!("bit flips {k}"), || perceive(b)));
    }
    // Zeroed and duplicated blocks.
    for k in 0..8 {
        let mut b = bytes.clone();
        let (i, n) = (
            rng.random_range(0..b.len() - 4096),
            rng.random_range(16..4096),
        );
        if k % 2 == 0 {
            b[i..i + n].fill(0);
        } else {
            let block = b[i..i + n].to_vec();
            b.splice(i..i, block);
        }
        note("blocks", case(&format!("block {k}"), || perceive(b)));
    }
    // Record lengths that claim gigabytes, and lengths of exactly u64::MAX.
    for (k, (_, len_at)) in records(&bytes).into_iter().take(12).enumerate() {
        let mut b = bytes.clone();
        let claim: u64 = if k % 2 == 0 { 1 << 40 } else { u64::MAX };
        b[len_at..len_at + 8].copy_from_slice(&claim.to_le_bytes());
        let out = case(&format!("record {k} claims {claim} bytes"), || perceive(b));
        assert!(
            out.starts_with("error") || !out.contains(" 0 damage"),
            "record {k}: {out}"
        );
        note("huge length", out);
    }
    // Not MCAP at all, and empty.
    note(
        "not mcap",
        case("not mcap", || perceive(b"PK\x03\x04 a zip file".to_vec())),
    );
    note("empty", case("empty", || perceive(Vec::new())));
    println!("{outcomes:#?}");
}

/// A real PointCloud2 message from the recording, as CDR bytes.
fn real_cloud() -> Vec<u8> {
    let bytes = std::fs::read(root().join("recordings/paper_single.mcap")).unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name == "sensor_msgs/msg/PointCloud2")
        {
            return m.data.to_vec();
        }
    }
    panic!("no cloud in the recording")
}

#[test]
fn corrupt_pointcloud2_bytes_are_refused_or_decoded_never_a_crash() {
    let cloud = real_cloud();
    assert!(pipeline::msg::PointCloud2::from_cdr(&cloud).is_ok());
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let read_all = |b: Vec<u8>| {
        let cdr = pipeline::msg::PointCloud2::from_cdr(&b);
        let ros1 = pipeline::msg::PointCloud2::from_ros1(&b);
        let tf = pipeline::msg::TfMessage::from_cdr(&b);
        // A decoded cloud's points can be walked without running past its data.
        let mut points = 0usize;
        if let Ok(pc) = &cdr {
            let _ = pc.for_each_point(["x", "y", "z"], |_| points += 1);
        }
        format!("{} {} {} {points}", cdr.is_ok(), ros1.is_ok(), tf.is_ok())
    };
    for k in 0..200 {
        let mut b = cloud.clone();
        match k % 4 {
            0 => b.truncate(rng.random_range(0..b.len())),
            1 => {
                // A length or count field near the header claiming gigabytes.
                let i = rng.random_range(0..b.len().min(256) - 4);
                b[i..i + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            }
            2 => {
                for _ in 0..8 {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            _ => {
                // NaN and infinity in the point data.
                let i = rng.random_range(b.len() / 2..b.len() - 4);
                let v = if k % 8 == 3 { f32::NAN } else { f32::INFINITY };
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        case(&format!("cloud case {k}"), || read_all(b));
    }
}

#[test]
fn corrupt_map_server_maps_are_refused_never_a_crash() {
    let tmp = tempfile::tempdir().unwrap();
    let yaml = std::fs::read_to_string(root().join("recordings/paper_single_gt.yaml")).unwrap();
    let pgm = std::fs::read(root().join("recordings/paper_single_gt.pgm")).unwrap();
    let image = yaml
        .lines()
        .find_map(|l| l.strip_prefix("image:"))
        .unwrap()
        .trim()
        .to_string();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let run = |y: String, p: Vec<u8>, name: String| {
        std::fs::write(tmp.path().join("m.yaml"), &y).unwrap();
        std::fs::write(tmp.path().join(&image), &p).unwrap();
        let path = tmp.path().join("m.yaml");
        case(&name, move || match pipeline::grid::read_map(&path) {
            Ok(g) => format!("ok {}x{}", g.width, g.height),
            Err(e) => format!("error {e}"),
        })
    };
    for k in 0..40 {
        let cut = rng.random_range(0..pgm.len());
        run(
            yaml.clone(),
            pgm[..cut].to_vec(),
            format!("pgm cut at {cut}"),
        );
        let mut p = pgm.clone();
        let i = rng.random_range(0..p.len().min(20));
        p[i] = b"9-0 x\n"[k % 6];
        run(yaml.clone(), p, format!("pgm header byte {i}"));
    }
    for bad in [
        "resolution: 0",
        "resolution: -0.05",
        "resolution: nan",
        "resolution: inf",
        "origin: [nan, 0, 0]",
        "origin: [1e308, 1e308, 0]",
        "occupied_thresh: 0.1",
        "free_thresh: 2",
        "negate: 7",
        "mode: raw",
    ] {
        let key = bad.split(':').next().unwrap();
        let y: String = yaml
            .lines()
            .filter(|l| !l.starts_with(key))
            .chain([bad])
            .collect::<Vec<_>>()
            .join("\n");
        let out = run(y, pgm.clone(), bad.to_string());
        assert!(out.starts_with("error"), "{bad}: {out}");
    }
    // A header claiming a huge image.
    let mut p = b"P5\n4000000000 4000000000\n255\n".to_vec();
    p.extend_from_slice(&[0; 64]);
    let out = run(yaml.clone(), p, "huge pgm".into());
    assert!(out.starts_with("error"), "{out}");
}

/// A case's run end to end (perceive, barriers, plan between the scene's start and goal): an
/// error naming the input, or a run whose path, if any, keeps off every obstacle of the ground
/// truth (every cell each chord touches).
fn plan_outcome(
    msgs: &[super::field_recordings::Msg],
    gt: &pipeline::grid::OccupancyGrid,
) -> String {
    use pipeline::grid::Cell;
    let meta = Default::default();
    let bytes = super::field_recordings::write(msgs, &meta);
    let cfg = pipeline::Config::default();
    // The scene's metadata is gone with `meta`: the query is the scene's own start and goal.
    let ends = (
        Some(pipeline::run::Endpoint {
            x: 0.9,
            y: 0.8,
            theta: None,
        }),
        Some(pipeline::run::Endpoint {
            x: 7.45,
            y: 6.8,
            theta: None,
        }),
    );
    let source = pipeline::run::Source::Recording(std::io::Cursor::new(bytes));
    match pipeline::run::run("case.mcap", source, &cfg, ends.0, ends.1, 1) {
        Err(e) => {
            let t = e.to_string();
            assert!(t.contains("case.mcap"), "the error names the input: {t}");
            t.split([':', ';'])
                .next()
                .unwrap_or("")
                .chars()
                .take(50)
                .collect()
        }
        Ok(run) => match run.plan() {
            None => "no path".into(),
            Some(plan) => {
                // Every cell each chord touches (the supercover walk), not samples along it.
                for w in plan.waypoints.windows(2) {
                    let (a, b) = (w[0].p(), w[1].p());
                    pipeline::grid::for_each_cell(a, b, gt.origin, gt.resolution_m, |c, r| {
                        let on_map =
                            c >= 0 && r >= 0 && (c as usize) < gt.width && (r as usize) < gt.height;
                        let hit = on_map && gt.get(c as usize, r as usize) == Cell::Occupied;
                        assert!(
                            !hit,
                            "a path through an obstacle cell ({c}, {r}) on {a:?} -> {b:?}"
                        );
                    });
                }
                "path".into()
            }
        },
    }
}

/// Wrong schema names and encodings, NaN, infinity and huge values in every float of the
/// transforms and of the points, zero and absurd cloud sizes: each a rewrite of a real
/// recording (paper_single), each ending in an error naming the input, or in a run whose path
/// keeps off the ground truth's obstacles.
#[test]
fn wrong_schemas_bad_floats_and_bad_sizes_give_errors_or_safe_paths() {
    use super::field_recordings::{Msg, bundled, gt, map_tf, read};
    use pipeline::msg::PointCloud2;
    let (msgs, _) = read(&bundled("paper_single"));
    let truth = gt("paper_single");
    const CLOUD: &str = "sensor_msgs/msg/PointCloud2";
    const TF: &str = "tf2_msgs/msg/TFMessage";
    let mut cases: Vec<(String, Vec<Msg>)> = Vec::new();
    let retag = |of: &str, schema: &str, encoding: &str| -> Vec<Msg> {
        msgs.iter()
            .map(|m| match m.schema == of {
                true => Msg {
                    schema: schema.into(),
                    encoding: encoding.into(),
                    ..m.clone()
                },
                false => m.clone(),
            })
            .collect()
    };
    for (of, schema, encoding) in [
        (CLOUD, "sensor_msgs/msg/PointCloud", "cdr"),
        (CLOUD, "sensor_msgs/PointCloud2", "ros1"),
        (CLOUD, "foxglove.PointCloud", "json"),
        (CLOUD, CLOUD, "protobuf"),
        (CLOUD, "", "cdr"),
        (TF, "geometry_msgs/msg/TransformStamped", "cdr"),
        (TF, "tf2_msgs/TFMessage", "ros1"),
        (TF, "foxglove.FrameTransforms", "json"),
    ] {
        cases.push((
            format!("{of} as {schema:?} in {encoding}"),
            retag(of, schema, encoding),
        ));
    }
    // Every float of a transform (translation x y z, rotation x y z w), in every TF message or
    // in every tenth.
    for k in 0..7 {
        for v in [f64::NAN, f64::INFINITY, 1e12, 5e5] {
            for every in [1, 10] {
                let mut i = 0usize;
                let out = map_tf(&msgs, |_, mut tf| {
                    i += 1;
                    if i.is_multiple_of(every) {
                        for t in &mut tf.transforms {
                            match k {
                                0..3 => t.transform.translation[k] = v,
                                _ => t.transform.rotation_xyzw[k - 3] = v,
                            }
                        }
                    }
                    tf
                });
                cases.push((format!("tf float {k} = {v} in 1 of {every}"), out));
            }
        }
    }
    // Every float field of the points (x, y, z, intensity...) in every seventh point.
    let clouds = |f: &dyn Fn(PointCloud2) -> PointCloud2| -> Vec<Msg> {
        msgs.iter()
            .map(|m| match m.schema == CLOUD {
                true => Msg {
                    data: f(PointCloud2::from_cdr(&m.data).unwrap()).to_cdr(),
                    ..m.clone()
                },
                false => m.clone(),
            })
            .collect()
    };
    for name in ["x", "y", "z", "intensity"] {
        for v in [f32::NAN, f32::INFINITY, 1e30] {
            let set = |mut pc: PointCloud2| {
                if let Some(f) = pc.fields.iter().find(|f| f.name == name) {
                    let (off, step) = (f.offset as usize, pc.point_step as usize);
                    if f.datatype == 7 {
                        // FLOAT32
                        for p in (0..pc.data.len() / step).step_by(7) {
                            pc.data[p * step + off..p * step + off + 4]
                                .copy_from_slice(&v.to_le_bytes());
                        }
                    }
                }
                pc
            };
            cases.push((format!("point {name} = {v} in 1 of 7"), clouds(&set)));
        }
    }
    // Zero and absurd sizes, every cloud.
    type Resize<'a> = &'a dyn Fn(&mut PointCloud2);
    let sizes: [(&str, Resize); 8] = [
        ("width 0", &|pc| pc.width = 0),
        ("height 0", &|pc| pc.height = 0),
        ("point_step 0", &|pc| pc.point_step = 0),
        ("row_step 0", &|pc| pc.row_step = 0),
        ("point_step 1", &|pc| pc.point_step = 1),
        ("no fields", &|pc| pc.fields.clear()),
        ("x beyond the point", &|pc| {
            pc.fields[0].offset = u32::MAX - 2
        }),
        ("width x 1000", &|pc| {
            pc.width = pc.width.saturating_mul(1000)
        }),
    ];
    for (name, f) in sizes {
        cases.push((
            name.to_string(),
            clouds(&|mut pc| {
                f(&mut pc);
                pc
            }),
        ));
    }
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    for (name, case_msgs) in &cases {
        let out = case(name, || plan_outcome(case_msgs, &truth));
        *tally.entry(out).or_default() += 1;
    }
    eprintln!("{} cases: {tally:?}", cases.len());
}
