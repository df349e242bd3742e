//! ROS map_server maps: a YAML file beside a PGM image.
//!
//! Written trinary (pixel 0 occupied, 254 free, 205 unknown, `negate: 0`,
//! `occupied_thresh: 0.65`, `free_thresh: 0.196`), the PGM's first row the top of the map.
//! Read with `negate` 0 or 1, `trinary` and `scale` modes (scale: values between the thresholds
//! are unknown), PGM P5 or P2. A rotated origin (non-zero yaw) is refused.

use std::path::{Path, PathBuf};

use super::{Cell, OccupancyGrid};

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}, line {line}: {msg}")]
    Yaml {
        path: PathBuf,
        line: usize,
        msg: String,
    },
    #[error("{path}: missing key `{key}`")]
    MissingKey { path: PathBuf, key: &'static str },
    #[error("{path}: {msg}")]
    Pgm { path: PathBuf, msg: PgmError },
    #[error("{path}: {msg}")]
    Unsupported { path: PathBuf, msg: String },
    /// The file is not a map_server YAML at all.
    #[error("{path} is not a map_server YAML map: it is {what}")]
    NotYaml { path: PathBuf, what: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> MapError + '_ {
    move |source| MapError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The largest map coordinate accepted (m).
pub const MAX_COORD_M: f64 = 1e6;

/// Writes `<stem>.yaml` and `<stem>.pgm` (the YAML names the image by its file name).
pub fn write_map(grid: &OccupancyGrid, yaml_path: &Path) -> Result<(), MapError> {
    let pgm_path = yaml_path.with_extension("pgm");
    let image = pgm_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let yaml = format!(
        "image: {image}\nmode: trinary\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.resolution_m, grid.origin[0], grid.origin[1]
    );
    let mut pgm = format!("P5\n{} {}\n255\n", grid.width, grid.height).into_bytes();
    pgm.reserve(grid.width * grid.height);
    for row in (0..grid.height).rev() {
        pgm.extend(
            grid.cells[row * grid.width..(row + 1) * grid.width]
                .iter()
                .map(|c| match c {
                    Cell::Occupied => 0u8,
                    Cell::Free => 254,
                    Cell::Unknown => 205,
                }),
        );
    }
    std::fs::write(yaml_path, yaml).map_err(io(yaml_path))?;
    std::fs::write(&pgm_path, pgm).map_err(io(&pgm_path))?;
    Ok(())
}

/// Reads a map_server map.
pub fn read_map(yaml_path: &Path) -> Result<OccupancyGrid, MapError> {
    let bytes = std::fs::read(yaml_path).map_err(io(yaml_path))?;
    let not_yaml = |what: &str| MapError::NotYaml {
        path: yaml_path.to_path_buf(),
        what: what.to_string(),
    };
    if bytes.starts_with(b"\x89MCAP") {
        return Err(not_yaml(
            "an MCAP recording (give it to `replay`, or `deploy --recording`)",
        ));
    }
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        return Err(not_yaml("a PGM image (give the YAML that names it)"));
    }
    let text = String::from_utf8(bytes).map_err(|_| not_yaml("binary data, not text"))?;
    parse_map(&text, yaml_path, |image| std::fs::read(image))
}

/// A map from the text of its YAML file (at `yaml_path`); `load` reads the image it names.
pub fn parse_map(
    text: &str,
    yaml_path: &Path,
    load: impl FnOnce(&Path) -> std::io::Result<Vec<u8>>,
) -> Result<OccupancyGrid, MapError> {
    let keys = Keys {
        y: parse_flat_yaml(text, yaml_path)?,
        path: yaml_path,
    };
    let resolution = keys.num("resolution", None)?;
    if !(resolution > 0.0 && resolution.is_finite()) {
        return Err(keys.bad(
            keys.need("resolution")?.1,
            format!("resolution must be positive, got {resolution}"),
        ));
    }
    let reading = keys.reading()?;
    let origin = keys.origin()?;
    let (image, _) = keys.need("image")?;
    let image_path = yaml_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(image.trim_matches('"').trim_matches('\''));
    let bytes = load(&image_path).map_err(io(&image_path))?;
    let (w, h, maxval, pixels) = parse_pgm(&bytes).map_err(|msg| MapError::Pgm {
        path: image_path.clone(),
        msg,
    })?;
    let mut cells = vec![Cell::Unknown; w * h];
    for row in 0..h {
        for col in 0..w {
            let v = f64::from(pixels[(h - 1 - row) * w + col]) / f64::from(maxval);
            cells[row * w + col] = reading.cell(v);
        }
    }
    Ok(OccupancyGrid {
        origin,
        resolution_m: resolution,
        width: w,
        height: h,
        cells,
    })
}

/// A map YAML's keys, each with its value and line, and the file they came from.
struct Keys<'a> {
    y: Vec<(String, String, usize)>,
    path: &'a Path,
}

/// How a map's pixels read (map_server's `negate`, `occupied_thresh` and `free_thresh`).
struct Reading {
    negate: bool,
    occupied: f64,
    free: f64,
}

impl Reading {
    /// A pixel of value `v` (0 to 1): map_server's occupancy p = 1 - v unless negated.
    fn cell(&self, v: f64) -> Cell {
        let p = if self.negate { v } else { 1.0 - v };
        if p > self.occupied {
            Cell::Occupied
        } else if p < self.free {
            Cell::Free
        } else {
            Cell::Unknown
        }
    }
}

impl Keys<'_> {
    fn need(&self, key: &'static str) -> Result<(&str, usize), MapError> {
        self.y
            .iter()
            .find(|(k, _, _)| k == key)
            .map(|(_, v, line)| (v.as_str(), *line))
            .ok_or(MapError::MissingKey {
                path: self.path.to_path_buf(),
                key,
            })
    }

    fn bad(&self, line: usize, msg: String) -> MapError {
        MapError::Yaml {
            path: self.path.to_path_buf(),
            line,
            msg,
        }
    }

    fn line_of(&self, key: &'static str) -> usize {
        self.need(key).map_or(0, |(_, l)| l)
    }

    /// `key` as a number, else `default` when it is absent.
    fn num(&self, key: &'static str, default: Option<f64>) -> Result<f64, MapError> {
        match (self.need(key), default) {
            (Ok((v, line)), _) => v
                .parse::<f64>()
                .map_err(|_| self.bad(line, format!("`{key}` is not a number: {v}"))),
            (Err(_), Some(d)) => Ok(d),
            (Err(e), None) => Err(e),
        }
    }

    /// The thresholds, `negate` and `mode` (trinary or scale, read alike), checked.
    fn reading(&self) -> Result<Reading, MapError> {
        let negate = self.num("negate", Some(0.0))?;
        let occ_t = self.num("occupied_thresh", Some(0.65))?;
        let free_t = self.num("free_thresh", Some(0.196))?;
        if !(occ_t > 0.0 && occ_t <= 1.0) {
            return Err(self.bad(
                self.line_of("occupied_thresh"),
                format!("occupied_thresh must be in (0, 1], got {occ_t}"),
            ));
        }
        if !(free_t >= 0.0 && free_t < occ_t) {
            return Err(self.bad(
                self.line_of("free_thresh"),
                format!(
                    "free_thresh must be >= 0 and below occupied_thresh ({occ_t}), got {free_t}"
                ),
            ));
        }
        if !(negate == 0.0 || negate == 1.0) {
            return Err(self.bad(
                self.line_of("negate"),
                format!("negate must be 0 or 1, got {negate}"),
            ));
        }
        let mode = self.need("mode").map_or("trinary", |(v, _)| v);
        if mode != "trinary" && mode != "scale" {
            return Err(MapError::Unsupported {
                path: self.path.to_path_buf(),
                msg: format!("mode `{mode}` (trinary and scale are read)"),
            });
        }
        Ok(Reading {
            negate: negate != 0.0,
            occupied: occ_t,
            free: free_t,
        })
    }

    /// `origin` as `[x, y]`: three finite numbers, within `MAX_COORD_M` of 0 (beyond a
    /// thousand kilometres, metre coordinates lose the precision a 5 cm cell needs), the yaw
    /// zero.
    fn origin(&self) -> Result<[f64; 2], MapError> {
        let (origin_s, origin_line) = self.need("origin")?;
        let malformed = || {
            self.bad(
                origin_line,
                format!("origin must be [x, y, yaw], got {origin_s}"),
            )
        };
        let origin: Vec<f64> = origin_s
            .trim_start_matches('[')
            .trim_end_matches(']')
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| malformed())?;
        if origin.len() != 3 || origin.iter().any(|v| !v.is_finite()) {
            return Err(malformed());
        }
        if origin[0].abs() > MAX_COORD_M || origin[1].abs() > MAX_COORD_M {
            return Err(self.bad(
                origin_line,
                format!(
                    "origin {origin_s} is more than {MAX_COORD_M:e} m from 0 (coordinates that large lose the precision of a cell)"
                ),
            ));
        }
        if origin[2].abs() > 1e-9 {
            return Err(MapError::Unsupported {
                path: self.path.to_path_buf(),
                msg: format!(
                    "rotated origin (yaw {}) is not supported: re-export the map axis-aligned",
                    origin[2]
                ),
            });
        }
        Ok([origin[0], origin[1]])
    }
}

/// `key: value` lines (map_server YAML is flat); comments and blank lines skipped.
fn parse_flat_yaml(text: &str, path: &Path) -> Result<Vec<(String, String, usize)>, MapError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split(" #").next().unwrap_or("").trim();
        if line.is_empty() || line.starts_with('#') || line == "---" {
            continue;
        }
        let Some((k, v)) = line.split_once(':') else {
            return Err(MapError::Yaml {
                path: path.to_path_buf(),
                line: i + 1,
                msg: format!("expected `key: value`, got `{line}`"),
            });
        };
        out.push((k.trim().to_string(), v.trim().to_string(), i + 1));
    }
    Ok(out)
}

/// What is wrong with a PGM image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PgmError {
    #[error("truncated header")]
    TruncatedHeader,
    #[error("bad {what}: {value}")]
    BadNumber { what: &'static str, value: String },
    #[error("bad size {width} x {height} or maxval {maxval}")]
    BadSize {
        width: usize,
        height: usize,
        maxval: usize,
    },
    #[error("image too large")]
    TooLarge,
    #[error("truncated: {have} bytes of pixels, {need} needed")]
    TruncatedPixels { have: usize, need: usize },
    #[error("not a PGM (magic `{0}`, expected P5 or P2)")]
    Magic(String),
}

/// Parses a binary (P5) or ASCII (P2) PGM with maxval below 256 or 65536.
fn parse_pgm(bytes: &[u8]) -> Result<(usize, usize, u16, Vec<u16>), PgmError> {
    let mut pos = 0;
    let mut token = || -> Result<String, PgmError> {
        loop {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < bytes.len() && bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
                continue;
            }
            break;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(PgmError::TruncatedHeader);
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token()?;
    let int = |value: String, what: &'static str| {
        value
            .parse::<usize>()
            .map_err(|_| PgmError::BadNumber { what, value })
    };
    let w = int(token()?, "width")?;
    let h = int(token()?, "height")?;
    let maxval = int(token()?, "maxval")?;
    if w == 0 || h == 0 || maxval == 0 || maxval > 65535 {
        return Err(PgmError::BadSize {
            width: w,
            height: h,
            maxval,
        });
    }
    let n = w
        .checked_mul(h)
        .filter(|&n| n <= 1 << 32)
        .ok_or(PgmError::TooLarge)?;
    let maxval16 = maxval as u16;
    match magic.as_str() {
        "P5" => {
            pos += 1; // the single whitespace after maxval
            let bpp = if maxval < 256 { 1 } else { 2 };
            let data = bytes.get(pos..).unwrap_or(&[]);
            if data.len() < n * bpp {
                return Err(PgmError::TruncatedPixels {
                    have: data.len(),
                    need: n * bpp,
                });
            }
            let px = if bpp == 1 {
                data[..n].iter().map(|&b| u16::from(b)).collect()
            } else {
                data[..2 * n]
                    .chunks_exact(2)
                    .map(|c| u16::from_be_bytes([c[0], c[1]]))
                    .collect()
            };
            Ok((w, h, maxval16, px))
        }
        "P2" => {
            // Each pixel takes two bytes at least: a header cannot make this reserve more.
            let mut px = Vec::with_capacity(n.min(bytes.len() / 2));
            for _ in 0..n {
                let v = int(token()?, "pixel")?;
                px.push(v.min(maxval) as u16);
            }
            Ok((w, h, maxval16, px))
        }
        other => Err(PgmError::Magic(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_every_cell() {
        let mut g = OccupancyGrid::new([-1.5, 2.25], 0.05, 7, 4, Cell::Free);
        g.set(0, 0, Cell::Occupied);
        g.set(6, 3, Cell::Unknown);
        g.set(3, 1, Cell::Occupied);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.yaml");
        write_map(&g, &p).unwrap();
        let back = read_map(&p).unwrap();
        assert_eq!(back, g);
        // The PGM's first row is the top of the map: cell (6, 3) is its first row, last pixel.
        let pgm = std::fs::read(dir.path().join("m.pgm")).unwrap();
        let header = b"P5\n7 4\n255\n".len();
        assert_eq!(pgm[header + 6], 205);
        assert_eq!(pgm[header + 3 * 7], 0);
    }

    #[test]
    fn negate_p2_and_rotated_origin() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.pgm"), "P2\n# c\n2 1\n255\n255 0\n").unwrap();
        let p = dir.path().join("a.yaml");
        std::fs::write(
            &p,
            "image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 1\n",
        )
        .unwrap();
        let g = read_map(&p).unwrap();
        assert_eq!(g.cells, vec![Cell::Occupied, Cell::Free]);
        std::fs::write(
            &p,
            "image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0.3]\nnegate: 0\n",
        )
        .unwrap();
        assert!(
            read_map(&p)
                .unwrap_err()
                .to_string()
                .contains("rotated origin")
        );
        std::fs::write(&p, "image: a.pgm\norigin: [0, 0, 0]\n").unwrap();
        assert!(read_map(&p).unwrap_err().to_string().contains("resolution"));
    }

    #[test]
    fn truncated_pgm_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.pgm"), b"P5\n10 10\n255\n\x00\x00").unwrap();
        let p = dir.path().join("a.yaml");
        std::fs::write(&p, "image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n").unwrap();
        assert!(read_map(&p).unwrap_err().to_string().contains("truncated"));
    }
}
