//! A frame's JSON header (`["perception-stream-frame", {...}]`): its format, the length of the
//! data it announces, and its two transforms in whichever matrix layout the robot writes.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde_json::{Map, Value};

/// A stream's data format (`format` in each header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Format {
    /// x, y, z: 3 little-endian float32 per point.
    Xyz,
    /// x, y, z, intensity.
    Xyzi,
    /// x, y, z, intensity, ring, time (s): a LiDAR sweep with each point's own time.
    Xyzirt,
    Rgb8,
    Gray8,
    Depth16,
}

impl Format {
    pub fn parse(s: &str) -> Option<Format> {
        Some(match s {
            "XYZ" => Format::Xyz,
            "XYZI" => Format::Xyzi,
            "XYZIRT" => Format::Xyzirt,
            "RGB8" => Format::Rgb8,
            "Gray8" => Format::Gray8,
            "Depth16" => Format::Depth16,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Format::Xyz => "XYZ",
            Format::Xyzi => "XYZI",
            Format::Xyzirt => "XYZIRT",
            Format::Rgb8 => "RGB8",
            Format::Gray8 => "Gray8",
            Format::Depth16 => "Depth16",
        }
    }

    /// Values per point (clouds) or per pixel (images).
    pub fn channels(self) -> usize {
        match self {
            Format::Xyz | Format::Rgb8 => 3,
            Format::Xyzi => 4,
            Format::Xyzirt => 6,
            Format::Gray8 | Format::Depth16 => 1,
        }
    }

    pub fn bytes_per_channel(self) -> usize {
        match self {
            Format::Xyz | Format::Xyzi | Format::Xyzirt => 4,
            Format::Rgb8 | Format::Gray8 => 1,
            Format::Depth16 => 2,
        }
    }

    pub fn is_cloud(self) -> bool {
        matches!(self, Format::Xyz | Format::Xyzi | Format::Xyzirt)
    }
}

/// Why a header cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeaderError {
    #[error("not JSON: {0}")]
    NotJson(String),
    #[error("not [\"perception-stream-frame\", {{fields}}]")]
    Shape,
    #[error("`{key}`: {why}")]
    Field { key: &'static str, why: String },
    #[error("unknown format `{0}` (XYZ, XYZI, XYZIRT, RGB8, Gray8, Depth16)")]
    Format(String),
    #[error("announces {0} x {1} x {2} bytes, more than a usize holds")]
    Overflow(usize, usize, usize),
}

/// A parsed header. The matrices are kept as sent; [`Layout`] turns them into transforms.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameHeader {
    pub format: Format,
    /// Points (clouds).
    pub size: Option<usize>,
    /// Pixels (images).
    pub width: Option<usize>,
    pub height: Option<usize>,
    /// `T-base-to-stream`: the sensor in the base frame (it maps sensor points into the base).
    pub base_from_sensor: Matrix4<f64>,
    /// `T-world-to-base`: the base in Digit's `world` frame, at this frame's time.
    pub world_from_base: Matrix4<f64>,
    /// `timestamp-mono` (float seconds on the robot's run-time clock, as the manual's clock
    /// conventions and a lab client have it; the stream reader checks the unit).
    pub timestamp_mono: Option<f64>,
    pub timestamp_utc: Option<f64>,
    /// `count`: the robot's frame counter (a gap is frames dropped before they were sent).
    pub count: Option<u64>,
    /// Every field, as sent.
    pub fields: Map<String, Value>,
}

impl FrameHeader {
    /// Parses the header's text (the whole `[...]`).
    pub fn parse(text: &[u8]) -> Result<FrameHeader, HeaderError> {
        let v: Value =
            serde_json::from_slice(text).map_err(|e| HeaderError::NotJson(e.to_string()))?;
        let Value::Array(parts) = v else {
            return Err(HeaderError::Shape);
        };
        let (Some(Value::String(kind)), Some(Value::Object(fields))) =
            (parts.first(), parts.get(1))
        else {
            return Err(HeaderError::Shape);
        };
        if kind != "perception-stream-frame" {
            return Err(HeaderError::Shape);
        }
        let fields = fields.clone();
        let format = match fields.get("format") {
            Some(Value::String(s)) => {
                Format::parse(s).ok_or_else(|| HeaderError::Format(s.clone()))?
            }
            _ => {
                return Err(HeaderError::Field {
                    key: "format",
                    why: "missing or not a string".into(),
                });
            }
        };
        let count = |key: &'static str| -> Result<Option<usize>, HeaderError> {
            match fields.get(key) {
                None | Some(Value::Null) => Ok(None),
                Some(v) => v
                    .as_u64()
                    .and_then(|n| usize::try_from(n).ok())
                    .map(Some)
                    .ok_or_else(|| HeaderError::Field {
                        key,
                        why: format!("must be a whole number >= 0, got {v}"),
                    }),
            }
        };
        let time = |key: &'static str| -> Result<Option<f64>, HeaderError> {
            match fields.get(key) {
                None | Some(Value::Null) => Ok(None),
                Some(v) => match v.as_f64() {
                    Some(t) if t.is_finite() => Ok(Some(t)),
                    _ => Err(HeaderError::Field {
                        key,
                        why: format!("must be a finite number, got {v}"),
                    }),
                },
            }
        };
        let h = FrameHeader {
            format,
            size: count("size")?,
            width: count("width")?,
            height: count("height")?,
            // Firmware of 2022 (SDK 1.1.1) names the sensor transform `T-device-to-stream`.
            base_from_sensor: if fields.contains_key("T-base-to-stream")
                || !fields.contains_key("T-device-to-stream")
            {
                matrix(&fields, "T-base-to-stream")?
            } else {
                matrix(&fields, "T-device-to-stream")?
            },
            world_from_base: matrix(&fields, "T-world-to-base")?,
            timestamp_mono: time("timestamp-mono")?,
            timestamp_utc: time("timestamp-utc")?,
            count: count("count")?.map(|n| n as u64),
            fields,
        };
        h.data_len()?;
        Ok(h)
    }

    /// The bytes of data that follow the header.
    pub fn data_len(&self) -> Result<usize, HeaderError> {
        let f = self.format;
        let missing = |key: &'static str| HeaderError::Field {
            key,
            why: format!("missing (a {} frame needs it)", f.name()),
        };
        let (a, b) = if f.is_cloud() {
            (self.size.ok_or_else(|| missing("size"))?, 1)
        } else {
            (
                self.width.ok_or_else(|| missing("width"))?,
                self.height.ok_or_else(|| missing("height"))?,
            )
        };
        let per = f.channels() * f.bytes_per_channel();
        a.checked_mul(b)
            .and_then(|n| n.checked_mul(per))
            .ok_or(HeaderError::Overflow(a, b, per))
    }
}

/// A 4x4 matrix field: 4 rows of 4 finite numbers.
fn matrix(fields: &Map<String, Value>, key: &'static str) -> Result<Matrix4<f64>, HeaderError> {
    let bad = |why: String| HeaderError::Field { key, why };
    let rows = fields
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| bad("missing or not a 4x4 array".into()))?;
    if rows.len() != 4 {
        return Err(bad(format!("{} rows, not 4", rows.len())));
    }
    let mut m = Matrix4::zeros();
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|r| r.len() == 4)
            .ok_or_else(|| bad(format!("row {i} is not 4 numbers")))?;
        for (j, x) in row.iter().enumerate() {
            m[(i, j)] = x
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("row {i} column {j} is not a finite number: {x}")))?;
        }
    }
    Ok(m)
}

/// How a stream writes its matrices, read as JSON rows: with the translation in the last
/// column (column vectors, `p' = T p`), or in the last row (row vectors, `p' = p T`, as
/// Agility's example client applies them). The manual writes its matrices column by column
/// (each inner array is a column): read as rows that is [`Layout::RowVector`], the
/// [`Layout::DOCUMENTED`] default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    ColumnVector,
    RowVector,
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Layout::ColumnVector => "column-vector",
            Layout::RowVector => "row-vector",
        })
    }
}

/// A matrix that is not a rigid transform in the stream's layout.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not a rigid transform in the {layout} layout: {why}")]
pub struct NotRigid {
    pub layout: Layout,
    pub why: String,
}

/// How far from rigid a matrix may be (orthonormality, the determinant, the fixed row).
pub const RIGID_TOLERANCE: f64 = 1e-4;

/// The offset below which a sensor would sit at the pelvis itself (none does on Digit).
const MIN_OFFSET_M: f64 = 1e-3;

impl Layout {
    /// The manual's: each inner JSON array is a column of the transform (so the fourth holds
    /// the translation); Agility's example and two lab clients agree.
    pub const DOCUMENTED: Layout = Layout::RowVector;

    /// The layout `base_from_sensor` is written in: the side that holds the sensor's offset
    /// from the pelvis (never zero on Digit) while the other is `[0, 0, 0, 1]`. `None` when it
    /// cannot tell (both or neither look so).
    pub fn detect(base_from_sensor: &Matrix4<f64>) -> Option<Layout> {
        let m = base_from_sensor;
        let unit = |a: [f64; 4]| {
            (a[0].abs() + a[1].abs() + a[2].abs()) < RIGID_TOLERANCE
                && (a[3] - 1.0).abs() < RIGID_TOLERANCE
        };
        let offset = |a: [f64; 3]| a[0].hypot(a[1]).hypot(a[2]) > MIN_OFFSET_M;
        let last_row = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        let last_col = [m[(0, 3)], m[(1, 3)], m[(2, 3)], m[(3, 3)]];
        let column = unit(last_row) && offset([m[(0, 3)], m[(1, 3)], m[(2, 3)]]);
        let row = unit(last_col) && offset([m[(3, 0)], m[(3, 1)], m[(3, 2)]]);
        match (column, row) {
            (true, false) => Some(Layout::ColumnVector),
            (false, true) => Some(Layout::RowVector),
            _ => None,
        }
    }

    /// The matrix as a rigid transform (column-vector convention), or why it is not one.
    pub fn rigid(self, m: &Matrix4<f64>) -> Result<Isometry3<f64>, NotRigid> {
        let m = match self {
            Layout::ColumnVector => *m,
            Layout::RowVector => m.transpose(),
        };
        let bad = |why: String| NotRigid { layout: self, why };
        let fixed = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)] - 1.0];
        if fixed.iter().any(|x| x.abs() > RIGID_TOLERANCE) {
            return Err(bad(format!(
                "the fixed row is {:?}, not [0, 0, 0, 1]",
                [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]]
            )));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let off = (r.transpose() * r - Matrix3::identity()).abs().max();
        if off > RIGID_TOLERANCE {
            return Err(bad(format!(
                "the rotation is not orthonormal (off by {off:.2e})"
            )));
        }
        let det = r.determinant();
        if (det - 1.0).abs() > RIGID_TOLERANCE {
            return Err(bad(format!(
                "the rotation's determinant is {det:.6}, not 1"
            )));
        }
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        Ok(Isometry3::from_parts(
            Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            rotation,
        ))
    }

    /// `iso` written in this layout (what a robot of this layout sends).
    pub fn write(self, iso: &Isometry3<f64>) -> Matrix4<f64> {
        let m = iso.to_homogeneous();
        match self {
            Layout::ColumnVector => m,
            Layout::RowVector => m.transpose(),
        }
    }
}

/// `m` as the header's JSON (4 rows of 4).
pub fn matrix_json(m: &Matrix4<f64>) -> Value {
    Value::Array(
        (0..4)
            .map(|i| Value::Array((0..4).map(|j| serde_json::json!(m[(i, j)])).collect()))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sensor() -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(0.12, -0.03, 0.41),
            Vector3::new(0.1, -0.4, 0.3),
        )
    }

    #[test]
    fn either_layout_is_detected_and_gives_the_same_transform() {
        let iso = sensor();
        for layout in [Layout::ColumnVector, Layout::RowVector] {
            let m = layout.write(&iso);
            assert_eq!(Layout::detect(&m), Some(layout));
            let back = layout.rigid(&m).unwrap();
            let p = nalgebra::Point3::new(1.0, 2.0, 3.0);
            assert!((back * p - iso * p).norm() < 1e-12);
            // Read in the other layout, the matrix is not rigid (its translation sits in the
            // fixed row).
            let other = match layout {
                Layout::ColumnVector => Layout::RowVector,
                Layout::RowVector => Layout::ColumnVector,
            };
            assert!(other.rigid(&m).is_err());
        }
        // A sensor at the pelvis itself cannot tell the layouts apart.
        assert_eq!(Layout::detect(&Matrix4::identity()), None);
    }

    #[test]
    fn a_non_rigid_matrix_is_refused_and_named() {
        let mut m = sensor().to_homogeneous();
        m[(0, 0)] *= 1.01;
        let e = Layout::ColumnVector.rigid(&m).unwrap_err();
        assert!(e.why.contains("orthonormal"), "{e}");
        let mut m = sensor().to_homogeneous();
        // A reflection: orthonormal, determinant -1.
        for i in 0..3 {
            m[(i, 0)] = -m[(i, 0)];
        }
        let e = Layout::ColumnVector.rigid(&m).unwrap_err();
        assert!(e.why.contains("determinant"), "{e}");
        // Within the tolerance is rigid.
        let mut m = sensor().to_homogeneous();
        m[(0, 0)] += 1e-6;
        assert!(Layout::ColumnVector.rigid(&m).is_ok());
    }

    fn header(fields: Value) -> Vec<u8> {
        serde_json::to_vec(&serde_json::json!(["perception-stream-frame", fields])).unwrap()
    }

    #[test]
    fn headers_give_their_data_length_or_say_what_is_wrong() {
        let id = matrix_json(&Matrix4::identity());
        let h = |f: Value| FrameHeader::parse(&header(f));
        let ok = h(serde_json::json!({"format": "XYZIRT", "size": 10,
            "T-base-to-stream": id, "T-world-to-base": id, "timestamp-mono": 12.5}))
        .unwrap();
        assert_eq!(ok.data_len().unwrap(), 10 * 6 * 4);
        assert_eq!(ok.timestamp_mono, Some(12.5));
        assert_eq!(ok.count, None);
        // 2022 firmware's name for the sensor transform, and a frame counter.
        let m = matrix_json(&sensor().to_homogeneous());
        let old = h(serde_json::json!({"format": "XYZ", "size": 1, "count": 41,
            "T-device-to-stream": m, "T-world-to-base": id}))
        .unwrap();
        assert_eq!(old.base_from_sensor, sensor().to_homogeneous());
        assert_eq!(old.count, Some(41));
        let img = h(
            serde_json::json!({"format": "Depth16", "width": 4, "height": 3,
            "T-base-to-stream": id, "T-world-to-base": id}),
        )
        .unwrap();
        assert_eq!(img.data_len().unwrap(), 4 * 3 * 2);
        for (fields, want) in [
            (
                serde_json::json!({"format": "XYZ", "T-base-to-stream": id, "T-world-to-base": id}),
                "`size`: missing",
            ),
            (
                serde_json::json!({"format": "PLY", "size": 1}),
                "unknown format `PLY`",
            ),
            (
                serde_json::json!({"format": "XYZ", "size": -1, "T-base-to-stream": id, "T-world-to-base": id}),
                "`size`: must be a whole number",
            ),
            (
                serde_json::json!({"format": "XYZ", "size": 1, "T-base-to-stream": [[1, 0]], "T-world-to-base": id}),
                "`T-base-to-stream`: 1 rows",
            ),
            (
                serde_json::json!({"format": "XYZ", "size": 1, "T-base-to-stream": id}),
                "`T-world-to-base`: missing",
            ),
            (
                serde_json::json!({"format": "XYZ", "size": u64::MAX, "T-base-to-stream": id, "T-world-to-base": id}),
                "more than a usize",
            ),
        ] {
            let e = h(fields).unwrap_err().to_string();
            assert!(e.contains(want), "want `{want}`: {e}");
        }
        assert_eq!(
            FrameHeader::parse(br#"["perception-streams", {}]"#).unwrap_err(),
            HeaderError::Shape
        );
    }
}
