//! The PointCloud2 decoder on real bytes: a hand-checked CDR layout, a real 32-ring sweep,
//! big-endian and XCDR2 encapsulations, and truncated input.

#![allow(clippy::unwrap_used)]

use pipeline::msg::{
    Datatype, Header, MsgError, PointCloud2, PointField, TfMessage, Time, Transform,
    TransformStamped,
};

const REAL: &[u8] = include_bytes!("../data/pointcloud2_32ring_cloudini.cdr");

fn small_cloud() -> PointCloud2 {
    PointCloud2 {
        header: Header {
            stamp: Time { sec: 7, nanosec: 9 },
            frame_id: "ab".into(),
        },
        height: 1,
        width: 1,
        fields: vec![PointField::new("x", 0, Datatype::F32)],
        is_bigendian: false,
        point_step: 4,
        row_step: 4,
        data: 1.5f32.to_le_bytes().to_vec(),
        is_dense: true,
    }
}

/// Alignment counts from the end of the 4-byte encapsulation header; each primitive aligns to
/// its own size; strings are a u32 length counting the NUL.
#[test]
fn cdr_byte_layout_follows_ros2_rules() {
    let mut expect: Vec<u8> = vec![0x00, 0x01, 0x00, 0x00]; // XCDR1 little-endian
    expect.extend(7i32.to_le_bytes()); // stamp.sec @0
    expect.extend(9u32.to_le_bytes()); // stamp.nanosec @4
    expect.extend(3u32.to_le_bytes()); // frame_id length @8, counts the NUL
    expect.extend(b"ab\0"); // @12..15
    expect.push(0); // pad to 16
    expect.extend(1u32.to_le_bytes()); // height @16
    expect.extend(1u32.to_le_bytes()); // width @20
    expect.extend(1u32.to_le_bytes()); // fields length @24
    expect.extend(2u32.to_le_bytes()); // name length @28
    expect.extend(b"x\0"); // @32..34
    expect.extend([0, 0]); // pad to 36
    expect.extend(0u32.to_le_bytes()); // offset @36
    expect.push(7); // datatype FLOAT32 @40
    expect.extend([0, 0, 0]); // pad to 44
    expect.extend(1u32.to_le_bytes()); // count @44
    expect.push(0); // is_bigendian @48
    expect.extend([0, 0, 0]); // pad to 52
    expect.extend(4u32.to_le_bytes()); // point_step @52
    expect.extend(4u32.to_le_bytes()); // row_step @56
    expect.extend(4u32.to_le_bytes()); // data length @60
    expect.extend(1.5f32.to_le_bytes()); // data @64
    expect.push(1); // is_dense @68
    let cloud = small_cloud();
    assert_eq!(cloud.to_cdr(), expect);
    assert_eq!(PointCloud2::from_cdr(&expect).unwrap(), cloud);
    // Trailing padding (as DDS adds up to a multiple of 4) is tolerated.
    let mut padded = expect.clone();
    padded.extend([0, 0, 0]);
    assert_eq!(PointCloud2::from_cdr(&padded).unwrap(), cloud);
}

#[test]
fn tf_doubles_align_to_8_in_xcdr1_and_4_in_xcdr2() {
    let msg = TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "map".into(),
            },
            child_frame_id: "base".into(),
            transform: Transform {
                translation: [1.0, 2.0, 3.0],
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
        }],
    };
    let xcdr1 = msg.to_cdr();
    // seq len @0, sec @4, nsec @8, "map\0" len @12 + 4 bytes @16..20, "base\0" len @20 + 5 @24..29,
    // then the first double aligned to 32.
    assert_eq!(&xcdr1[4 + 32..4 + 40], &1.0f64.to_le_bytes());
    assert_eq!(xcdr1.len(), 4 + 32 + 7 * 8);
    assert_eq!(TfMessage::from_cdr(&xcdr1).unwrap(), msg);

    // XCDR2 big-endian, by hand: doubles align to 4, so the first one sits at 32 too here only
    // because 29 rounds up to 32; shorten the child name to "bas" to see the difference.
    let mut be = vec![0x00, 0x06, 0x00, 0x00];
    be.extend(1u32.to_be_bytes());
    be.extend(1i32.to_be_bytes());
    be.extend(2u32.to_be_bytes());
    be.extend(4u32.to_be_bytes());
    be.extend(b"map\0");
    be.extend(4u32.to_be_bytes());
    be.extend(b"bas\0"); // ends at 28: a multiple of 4, not of 8
    for v in [1.0f64, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        be.extend(v.to_be_bytes());
    }
    let back = TfMessage::from_cdr(&be).unwrap();
    assert_eq!(back.transforms[0].child_frame_id, "bas");
    assert_eq!(back.transforms[0].transform, msg.transforms[0].transform);
}

#[test]
fn big_endian_encapsulation_and_big_endian_points() {
    let mut b = vec![0x00, 0x00, 0x00, 0x00];
    b.extend(7i32.to_be_bytes());
    b.extend(9u32.to_be_bytes());
    b.extend(3u32.to_be_bytes());
    b.extend(b"ab\0\0");
    b.extend(1u32.to_be_bytes());
    b.extend(2u32.to_be_bytes()); // two points
    b.extend(1u32.to_be_bytes());
    b.extend(2u32.to_be_bytes());
    b.extend(b"x\0\0\0");
    b.extend(0u32.to_be_bytes());
    b.extend([8, 0, 0, 0]); // FLOAT64
    b.extend(1u32.to_be_bytes());
    b.extend([1, 0, 0, 0]); // is_bigendian: the point data too
    b.extend(8u32.to_be_bytes());
    b.extend(16u32.to_be_bytes());
    b.extend(16u32.to_be_bytes());
    b.extend((-2.25f64).to_be_bytes());
    b.extend(1e-3f64.to_be_bytes());
    b.push(1);
    let c = PointCloud2::from_cdr(&b).unwrap();
    assert_eq!(c.header.frame_id, "ab");
    let mut xs = vec![];
    c.for_each_point(["x"], |[x]| xs.push(x)).unwrap();
    assert_eq!(xs, vec![-2.25, 1e-3]);
}

#[test]
fn real_32_ring_sweep_decodes() {
    let c = PointCloud2::from_cdr(REAL).unwrap();
    assert_eq!(c.header.frame_id, "lidar_link");
    assert_eq!((c.height, c.width, c.point_step), (1, 64000, 26));
    let names: Vec<&str> = c.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "intensity", "ring", "timestamp"]);
    let mut valid = 0;
    let mut rings = std::collections::BTreeSet::new();
    let mut low_z = vec![];
    let mut stamps = (f64::INFINITY, f64::NEG_INFINITY);
    c.for_each_point(
        ["x", "y", "z", "ring", "timestamp"],
        |[x, y, z, ring, t]| {
            if x == 0.0 && y == 0.0 && z == 0.0 {
                return; // no return
            }
            valid += 1;
            rings.insert(ring as u32);
            stamps = (stamps.0.min(t), stamps.1.max(t));
            let r = x.hypot(y);
            if (3.0..15.0).contains(&r) {
                low_z.push(z);
            }
        },
    )
    .unwrap();
    assert!(valid > 30_000, "{valid} valid points");
    assert!(
        rings.len() == 32 && *rings.last().unwrap() == 31,
        "{rings:?}"
    );
    // The unaligned float64 timestamps make sense: seconds since the epoch, one sweep long.
    assert!(stamps.0 > 1.5e9 && stamps.1 - stamps.0 < 0.2, "{stamps:?}");
    // The ground is roughly 1 m below the sensor: the 10th percentile of heights 3-15 m out.
    low_z.sort_by(f64::total_cmp);
    let p10 = low_z[low_z.len() / 10];
    assert!((-1.2..-0.8).contains(&p10), "10th percentile z {p10}");
}

#[test]
fn truncated_and_corrupt_input_is_an_error_not_a_panic() {
    for n in 0..300 {
        assert!(PointCloud2::from_cdr(&REAL[..n]).is_err(), "prefix {n}");
    }
    let cut = &REAL[..REAL.len() - 1000];
    assert!(matches!(
        PointCloud2::from_cdr(cut),
        Err(MsgError::Truncated { field: "data", .. })
    ));
    assert!(matches!(
        PointCloud2::from_cdr(&[0, 9, 0, 0, 0]),
        Err(MsgError::Encapsulation { id: 9 })
    ));
    // A layout that overruns the data is refused before any point is read.
    let mut c = PointCloud2::from_cdr(REAL).unwrap();
    c.width += 1;
    assert!(
        c.for_each_point(["x"], |_| {})
            .unwrap_err()
            .to_string()
            .contains("row_step")
    );
    c.row_step += 26;
    assert!(
        c.for_each_point(["x"], |_| {})
            .unwrap_err()
            .to_string()
            .contains("data holds")
    );
    c.width -= 1;
    c.row_step -= 26;
    c.fields[5].offset = 20;
    assert!(
        c.for_each_point(["timestamp"], |_| {})
            .unwrap_err()
            .to_string()
            .contains("overruns")
    );
    assert!(matches!(
        c.for_each_point(["rgb"], |_| {}),
        Err(MsgError::MissingField(_))
    ));
}
