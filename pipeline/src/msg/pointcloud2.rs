use super::cdr::{Reader, Writer};
use super::{Header, MsgError};

/// `sensor_msgs/PointField` datatypes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Datatype {
    I8 = 1,
    U8 = 2,
    I16 = 3,
    U16 = 4,
    I32 = 5,
    U32 = 6,
    F32 = 7,
    F64 = 8,
}

impl Datatype {
    pub fn from_code(code: u8) -> Option<Self> {
        use Datatype::*;
        Some(match code {
            1 => I8,
            2 => U8,
            3 => I16,
            4 => U16,
            5 => I32,
            6 => U32,
            7 => F32,
            8 => F64,
            _ => return None,
        })
    }
    pub fn size(self) -> usize {
        use Datatype::*;
        match self {
            I8 | U8 => 1,
            I16 | U16 => 2,
            I32 | U32 | F32 => 4,
            F64 => 8,
        }
    }
    /// Reads one value; `b` holds exactly `size()` bytes.
    fn read(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }
            }};
        }
        use Datatype::*;
        match self {
            I8 => f64::from(b[0] as i8),
            U8 => f64::from(b[0]),
            I16 => f64::from(num!(i16, 2)),
            U16 => f64::from(num!(u16, 2)),
            I32 => f64::from(num!(i32, 4)),
            U32 => f64::from(num!(u32, 4)),
            F32 => f64::from(num!(f32, 4)),
            F64 => num!(f64, 8),
        }
    }
}

/// `sensor_msgs/PointField`.
#[derive(Debug, Clone, PartialEq)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

impl PointField {
    pub fn new(name: &str, offset: u32, datatype: Datatype) -> Self {
        PointField {
            name: name.to_string(),
            offset,
            datatype: datatype as u8,
            count: 1,
        }
    }
}

/// `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: Vec<u8>,
    pub is_dense: bool,
}

impl PointCloud2 {
    /// Decodes a ROS 2 CDR message (with its encapsulation header).
    pub fn from_cdr(buf: &[u8]) -> Result<Self, MsgError> {
        Self::read(&mut Reader::cdr(buf)?)
    }

    /// Decodes a ROS 1 message.
    pub fn from_ros1(buf: &[u8]) -> Result<Self, MsgError> {
        Self::read(&mut Reader::ros1(buf))
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        let header = Header::read(r)?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        // A PointField is at least 4 (name length) + 4 + 1 + 4 bytes.
        let n_fields = r.seq_len(13, "fields")?;
        let mut fields = Vec::with_capacity(n_fields);
        for _ in 0..n_fields {
            let name = r.string("fields[].name")?;
            let offset = r.u32("fields[].offset")?;
            let datatype = r.u8("fields[].datatype")?;
            let count = r.u32("fields[].count")?;
            fields.push(PointField {
                name,
                offset,
                datatype,
                count,
            });
        }
        let is_bigendian = r.bool("is_bigendian")?;
        let point_step = r.u32("point_step")?;
        let row_step = r.u32("row_step")?;
        let data = r.bytes("data")?.to_vec();
        let is_dense = r.bool("is_dense")?;
        // Whatever follows (CDR trailing padding) is tolerated.
        Ok(PointCloud2 {
            header,
            height,
            width,
            fields,
            is_bigendian,
            point_step,
            row_step,
            data,
            is_dense,
        })
    }

    /// Encodes as little-endian XCDR1, as a ROS 2 publisher does.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.len(self.fields.len());
        for f in &self.fields {
            w.string(&f.name);
            w.u32(f.offset);
            w.u8(f.datatype);
            w.u32(f.count);
        }
        w.bool(self.is_bigendian);
        w.u32(self.point_step);
        w.u32(self.row_step);
        w.bytes(&self.data);
        w.bool(self.is_dense);
        w.finish()
    }

    /// Number of points the header announces.
    pub fn len(&self) -> usize {
        self.height as usize * self.width as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The layout of the named fields, validated against `point_step`, `row_step` and the data.
    pub fn layout(&self, names: &[&str]) -> Result<PointLayout, MsgError> {
        let ps = self.point_step as usize;
        let rs = self.row_step as usize;
        let w = self.width as usize;
        let h = self.height as usize;
        if w > 0 && h > 0 {
            if ps == 0 {
                return Err(MsgError::Layout("point_step is 0".into()));
            }
            if ps.checked_mul(w).is_none_or(|row| row > rs) {
                return Err(MsgError::Layout(format!(
                    "row_step {rs} is shorter than width {w} x point_step {ps}"
                )));
            }
            let need = rs.checked_mul(h - 1).and_then(|v| v.checked_add(ps * w));
            if need.is_none_or(|n| n > self.data.len()) {
                return Err(MsgError::Layout(format!(
                    "data holds {} bytes, {h} rows of row_step {rs} need {}",
                    self.data.len(),
                    need.map_or("more".to_string(), |n| n.to_string())
                )));
            }
        }
        let mut fields = Vec::with_capacity(names.len());
        for name in names {
            let f = self
                .fields
                .iter()
                .find(|f| f.name == *name)
                .ok_or_else(|| MsgError::MissingField(name.to_string()))?;
            let dt = Datatype::from_code(f.datatype).ok_or_else(|| MsgError::Datatype {
                name: f.name.clone(),
                datatype: f.datatype,
            })?;
            if f.offset as usize + dt.size() > ps {
                return Err(MsgError::Layout(format!(
                    "field `{}` at offset {} ({} bytes) overruns point_step {ps}",
                    f.name,
                    f.offset,
                    dt.size()
                )));
            }
            fields.push((f.offset as usize, dt));
        }
        Ok(PointLayout {
            fields,
            point_step: ps,
            row_step: rs,
            width: w,
            height: h,
            big_endian: self.is_bigendian,
        })
    }

    /// Calls `f` with the values of the named fields for every point, in row-major order.
    pub fn for_each_point<const N: usize>(
        &self,
        names: [&str; N],
        mut f: impl FnMut([f64; N]),
    ) -> Result<(), MsgError> {
        let l = self.layout(&names)?;
        // No columns (or no rows): no points, whatever row_step claims (the layout's data check
        // only holds when both are non-zero).
        if l.width == 0 || l.height == 0 {
            return Ok(());
        }
        for row in 0..l.height {
            let row_bytes = &self.data[row * l.row_step..];
            for col in 0..l.width {
                let p = &row_bytes[col * l.point_step..(col + 1) * l.point_step];
                let mut v = [0.0; N];
                for (k, (off, dt)) in l.fields.iter().enumerate() {
                    v[k] = dt.read(&p[*off..*off + dt.size()], l.big_endian);
                }
                f(v);
            }
        }
        Ok(())
    }
}

/// Where the requested fields sit in each point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointLayout {
    pub fields: Vec<(usize, Datatype)>,
    pub point_step: usize,
    pub row_step: usize,
    pub width: usize,
    pub height: usize,
    pub big_endian: bool,
}
