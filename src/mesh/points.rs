//! The kept edge-points as a PLY point cloud (`--edge-points E.ply`): float `x, y, z`
//! (physical), `nx, ny, nz` (unit normal), `gmag` (|g|), and uchar `label_plus`,
//! `label_minus` (the materials of the offset-points on the `+n` and `−n` sides; 255 where
//! the graph-cut has not run).

use std::io::Write;
use std::path::Path;

use super::ply::{element_count, split_header};
use crate::fsutil::AtomicFile;

/// One edge-point as written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointRecord {
    pub pos: [f32; 3],
    pub normal: [f32; 3],
    pub gmag: f32,
    pub label_plus: u8,
    pub label_minus: u8,
}

/// Writes `points` to `path` (binary little endian, or text with `ascii`), atomically.
pub fn write_points(path: &Path, points: &[PointRecord], ascii: bool) -> std::io::Result<()> {
    write_points_from(path, points.len(), points.iter().copied(), ascii)
}

/// [`write_points`] from `n` records made one at a time (no array of them in memory).
pub fn write_points_from(
    path: &Path,
    n: usize,
    points: impl Iterator<Item = PointRecord>,
    ascii: bool,
) -> std::io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    let mut written = 0usize;
    let format = if ascii {
        "ascii"
    } else {
        "binary_little_endian"
    };
    write!(
        f,
        "ply\nformat {format} 1.0\ncomment ctmesh edge-points\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\nproperty float gmag\n\
         property uchar label_plus\nproperty uchar label_minus\nend_header\n",
        n
    )?;
    for p in points {
        written += 1;
        if ascii {
            writeln!(
                f,
                "{} {} {} {} {} {} {} {} {}",
                p.pos[0],
                p.pos[1],
                p.pos[2],
                p.normal[0],
                p.normal[1],
                p.normal[2],
                p.gmag,
                p.label_plus,
                p.label_minus
            )?;
        } else {
            let mut rec = [0u8; 30];
            for (k, v) in p
                .pos
                .iter()
                .chain(&p.normal)
                .chain(std::iter::once(&p.gmag))
                .enumerate()
            {
                rec[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
            }
            rec[28] = p.label_plus;
            rec[29] = p.label_minus;
            f.write_all(&rec)?;
        }
    }
    if written != n {
        return Err(std::io::Error::other(format!(
            "{written} edge-points written, {n} announced"
        )));
    }
    f.commit()
}

/// Reads back what [`write_points`] wrote (binary form): for tests and tools.
pub fn read_points(path: &Path) -> std::io::Result<Vec<PointRecord>> {
    let bytes = std::fs::read(path)?;
    let bad = |m: &str| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {m}", path.display()),
        )
    };
    let (header, end) = split_header(&bytes).map_err(|m| bad(&m))?;
    if !header.contains("format binary_little_endian 1.0") {
        return Err(bad("not a binary little-endian PLY"));
    }
    let n = element_count(header, "vertex").map_err(|m| bad(&m))?;
    let body = &bytes[end..];
    if body.len() != n * 30 {
        return Err(bad("body length does not match the vertex count"));
    }
    let f = |r: &[u8], k: usize| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap());
    Ok(body
        .chunks_exact(30)
        .map(|r| PointRecord {
            pos: [f(r, 0), f(r, 1), f(r, 2)],
            normal: [f(r, 3), f(r, 4), f(r, 5)],
            gmag: f(r, 6),
            label_plus: r[28],
            label_minus: r[29],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_round_trip_and_the_text_form_has_the_same_header_fields() {
        let pts = vec![
            PointRecord {
                pos: [1.5, -2.0, 3.25],
                normal: [0.0, 0.6, 0.8],
                gmag: 1234.5,
                label_plus: 2,
                label_minus: 0,
            },
            PointRecord {
                pos: [0.0; 3],
                normal: [1.0, 0.0, 0.0],
                gmag: 1.0,
                label_plus: 255,
                label_minus: 255,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.ply");
        write_points(&p, &pts, false).unwrap();
        assert_eq!(read_points(&p).unwrap(), pts);
        let q = dir.path().join("t.ply");
        write_points(&q, &pts, true).unwrap();
        let text = std::fs::read_to_string(&q).unwrap();
        assert!(text.contains("format ascii 1.0") && text.contains("property uchar label_minus"));
        assert_eq!(text.lines().last().unwrap(), "0 0 0 1 0 0 1 255 255");
    }
}
