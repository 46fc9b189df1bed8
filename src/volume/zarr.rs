//! Zarr volumes in: a Zarr v2 or v3 array in (z, y, x) order, or the level-0 array of an
//! OME-Zarr multiscale image with its scale, read with the `zarrs` crate from the
//! filesystem. Reading a volume is no METHOD.md step; this is where the pipeline's input
//! comes from.
//!
//! INPUT is the array's folder (`.zarray` or `zarr.json` with `"node_type": "array"`) or the
//! OME-Zarr group's (`.zgroup` + `.zattrs`, or `zarr.json` with `"node_type": "group"`).
//! The voxels are decoded chunk by chunk ([`BlockDecoder`]): one row of chunks along x at a
//! time (memory: chunk depth × chunk height × the volume's width) is decoded and its rows
//! written at their places in the cache file, which is then mapped. A chunk that is not
//! stored takes the array's fill value (Zarr's rule); a chunk that fails to decode is an
//! error naming its key (`c/0/1/0`, `0.1.0`).
//!
//! What is honoured (the Zarr v2 and v3 specifications; OME-NGFF 0.4 and 0.5, whose
//! `multiscales` live in `.zattrs` or under `ome` in `zarr.json`'s attributes):
//! - `shape`: the last three dimensions are z, y, x (C order, x fastest as CONTRACT.md
//!   wants; a v2 array of `order: "F"` is transposed by zarrs on read). Leading dimensions
//!   (OME's t and c) must have size 1; fewer than three dimensions is refused.
//! - `data_type` / `dtype`: uint8, int8, uint16, int16, uint32, int32, float32, float64 in
//!   either byte order; any other (bool, 64-bit integers, float16, complex, strings) is
//!   refused naming it. `fill_value` for unstored chunks. Every codec / compressor zarrs
//!   is built with here: bytes, transpose, gzip, zlib, zstd, blosc, crc32c, sharding.
//! - `dimension_names` (v3) or `_ARRAY_DIMENSIONS` (v2, xarray's): when given, the last
//!   three must be z, y, x (any case); anything else is refused, not silently reordered.
//! - OME-Zarr `multiscales[0]`: `datasets[0].path` is the array read (level 0, full
//!   resolution); `axes` (names, `type`, `unit`), whose last three must be the spatial
//!   z, y, x; the `coordinateTransformations` of that dataset and then of the multiscale
//!   (each `scale`, then an optional `translation`) compose into spacing and origin.
//!   `unit` of the spatial axes is converted to millimetres (angstrom … kilometer, the UDUNITS
//!   length names OME-NGFF lists); an unknown unit is refused; without `unit` the numbers
//!   are taken as they are. Other levels are not read.
//!
//! A plain array has spacing 1 and origin 0.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::Value;
use zarrs::array::{Array, DataType};
use zarrs::array_subset::ArraySubset;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::Group;

use super::cache::BlockWriter;
use super::{BlockDecoder, DType, Endian, Payload, Source, VolumeError, VolumeInfo};

type Store = FilesystemStore;

/// What OME-Zarr metadata says of level 0.
#[derive(Clone, Debug, PartialEq)]
struct Placement {
    path: String,
    spacing: [f64; 3],
    origin: [f64; 3],
}

/// Parses the array or OME-Zarr group at `dir`.
pub fn read(dir: &Path) -> Result<Source, VolumeError> {
    let store = Arc::new(
        FilesystemStore::new(dir)
            .map_err(|e| VolumeError::format(dir, format!("not a readable Zarr store: {e}")))?,
    );
    let (array_path, placement) = if is_group(dir)? {
        let group = Group::open(store.clone(), "/")
            .map_err(|e| VolumeError::format(dir, format!("not a readable Zarr group: {e}")))?;
        let attrs = Value::Object(group.attributes().clone());
        let p = ome_placement(&attrs).map_err(|(field, m)| VolumeError::field(dir, &field, m))?;
        (format!("/{}", p.path.trim_matches('/')), Some(p))
    } else {
        ("/".to_string(), None)
    };
    let at = match array_path.trim_start_matches('/') {
        "" => dir.to_path_buf(),
        sub => dir.join(sub),
    };
    let array = Array::open(store, &array_path)
        .map_err(|e| VolumeError::format(&at, format!("not a readable Zarr array: {e}")))?;
    let shape = array.shape().to_vec();
    if shape.len() < 3 {
        return Err(VolumeError::field(
            &at,
            "shape",
            format!("{shape:?}: expected at least three dimensions, (z, y, x) last"),
        ));
    }
    let lead = shape.len() - 3;
    if let Some(d) = shape[..lead].iter().position(|&n| n != 1) {
        return Err(VolumeError::field(
            &at,
            "shape",
            format!(
                "{shape:?}: dimension {d} has size {}; ctmesh reads one (z, y, x) volume, every \
                 leading dimension (time, channel) of size 1",
                shape[d]
            ),
        ));
    }
    check_dimension_names(&array, &at)?;
    let dtype = match array.data_type() {
        DataType::UInt8 => DType::U8,
        DataType::Int8 => DType::I8,
        DataType::UInt16 => DType::U16,
        DataType::Int16 => DType::I16,
        DataType::UInt32 => DType::U32,
        DataType::Int32 => DType::I32,
        DataType::Float32 => DType::F32,
        DataType::Float64 => DType::F64,
        other => {
            return Err(VolumeError::field(
                &at,
                "data_type",
                format!(
                    "{other} refused: expected uint8, int8, uint16, int16, uint32, int32, \
                     float32 or float64"
                ),
            ));
        }
    };
    let (spacing, origin) = placement
        .map(|p| (p.spacing, p.origin))
        .unwrap_or(([1.0; 3], [0.0; 3]));
    let info = VolumeInfo {
        dims: [shape[lead + 2], shape[lead + 1], shape[lead]],
        dtype,
        spacing,
        origin,
    };
    Ok(Source {
        info,
        payload: Payload::Blocks {
            path: at.clone(),
            // zarrs hands decoded elements over in the host's byte order.
            endian: if cfg!(target_endian = "big") {
                Endian::Big
            } else {
                Endian::Little
            },
            decoder: Box::new(ChunkDecoder {
                array,
                path: at,
                dtype,
            }),
        },
    })
}

/// Whether the node at `dir` is a group (else an array).
fn is_group(dir: &Path) -> Result<bool, VolumeError> {
    if dir.join(".zarray").is_file() {
        return Ok(false);
    }
    if dir.join(".zgroup").is_file() {
        return Ok(true);
    }
    let meta = dir.join("zarr.json");
    let text = std::fs::read_to_string(&meta).map_err(|e| VolumeError::io(&meta, e))?;
    let json: Value = serde_json::from_str(&text)
        .map_err(|e| VolumeError::format(&meta, format!("not valid JSON: {e}")))?;
    match json.get("node_type").and_then(Value::as_str) {
        Some("array") => Ok(false),
        Some("group") => Ok(true),
        other => Err(VolumeError::field(
            &meta,
            "node_type",
            format!("expected \"array\" or \"group\", got {other:?}"),
        )),
    }
}

fn check_dimension_names(array: &Array<Store>, at: &Path) -> Result<(), VolumeError> {
    let (field, names): (&str, Vec<Option<String>>) = match array.dimension_names() {
        Some(n) => ("dimension_names", n.clone()),
        None => match array
            .attributes()
            .get("_ARRAY_DIMENSIONS")
            .and_then(Value::as_array)
        {
            Some(n) => (
                "_ARRAY_DIMENSIONS",
                n.iter().map(|v| v.as_str().map(String::from)).collect(),
            ),
            None => return Ok(()),
        },
    };
    if names.iter().all(Option::is_none) {
        return Ok(());
    }
    let last: Vec<String> = names
        .iter()
        .rev()
        .take(3)
        .rev()
        .map(|n| n.clone().unwrap_or_default().to_ascii_lowercase())
        .collect();
    if last != ["z", "y", "x"] {
        return Err(VolumeError::field(
            at,
            field,
            format!(
                "{names:?}: expected the last three to be z, y, x (ctmesh does not reorder axes)"
            ),
        ));
    }
    Ok(())
}

/// Millimetres per unit, for the UDUNITS length units OME-NGFF names.
fn mm_per(unit: &str) -> Option<f64> {
    Some(match unit {
        "angstrom" => 1e-7,
        "attometer" => 1e-15,
        "centimeter" => 10.0,
        "decimeter" => 100.0,
        "exameter" => 1e21,
        "femtometer" => 1e-12,
        "foot" => 304.8,
        "gigameter" => 1e12,
        "hectometer" => 1e5,
        "inch" => 25.4,
        "kilometer" => 1e6,
        "megameter" => 1e9,
        "meter" => 1e3,
        "micrometer" => 1e-3,
        "mile" => 1_609_344.0,
        "millimeter" => 1.0,
        "nanometer" => 1e-6,
        "parsec" => 3.085_677_581_491_367e19,
        "petameter" => 1e18,
        "picometer" => 1e-9,
        "terameter" => 1e15,
        "yard" => 914.4,
        "yoctometer" => 1e-21,
        "yottameter" => 1e27,
        "zeptometer" => 1e-18,
        "zettameter" => 1e24,
        _ => return None,
    })
}

type MetaError = (String, String);

/// Level 0's path, spacing and origin from an OME-Zarr group's attributes.
fn ome_placement(attrs: &Value) -> Result<Placement, MetaError> {
    let err = |f: &str, m: String| (f.to_string(), m);
    // OME-NGFF 0.5 nests its keys under "ome"; 0.4 and earlier put them at the top.
    let ms = attrs
        .get("ome")
        .and_then(|o| o.get("multiscales"))
        .or_else(|| attrs.get("multiscales"))
        .ok_or_else(|| {
            err(
                "multiscales",
                "a Zarr group without OME-Zarr multiscales metadata: give the array's folder"
                    .into(),
            )
        })?;
    let m = ms
        .as_array()
        .and_then(|a| a.first())
        .ok_or_else(|| err("multiscales", "expected a non-empty list".into()))?;
    let axes = m.get("axes").and_then(Value::as_array);
    let ds = m
        .get("datasets")
        .and_then(Value::as_array)
        .and_then(|d| d.first())
        .ok_or_else(|| {
            err(
                "multiscales[0].datasets",
                "expected a non-empty list".into(),
            )
        })?;
    let path = ds
        .get("path")
        .and_then(Value::as_str)
        .ok_or_else(|| err("multiscales[0].datasets[0].path", "missing".into()))?
        .to_string();
    let n = match axes {
        Some(a) => a.len(),
        None => 3,
    };
    let mut unit_mm = [1.0; 3];
    if let Some(axes) = axes {
        if n < 3 {
            return Err(err(
                "multiscales[0].axes",
                format!("{n} axes: expected at least z, y, x"),
            ));
        }
        for (a, name) in ["z", "y", "x"].iter().enumerate() {
            let axis = &axes[n - 3 + a];
            // 0.3 lists names as strings; 0.4+ as objects with name, type, unit.
            let got = axis
                .as_str()
                .or_else(|| axis.get("name").and_then(Value::as_str))
                .unwrap_or("");
            let kind = axis.get("type").and_then(Value::as_str);
            if !got.eq_ignore_ascii_case(name) || kind.is_some_and(|k| k != "space") {
                return Err(err(
                    "multiscales[0].axes",
                    format!(
                        "axis {} is {axis}: expected the last three axes to be the spatial z, y, x",
                        n - 3 + a
                    ),
                ));
            }
            if let Some(u) = axis.get("unit").and_then(Value::as_str) {
                unit_mm[a] = mm_per(u).ok_or_else(|| {
                    err(
                        "multiscales[0].axes",
                        format!("unit '{u}' of axis {name} is not a length unit ctmesh knows"),
                    )
                })?;
            }
        }
    }
    let mut scale = vec![1.0; n];
    let mut shift = vec![0.0; n];
    // The dataset's transformations apply first, then the multiscale's (OME-NGFF 0.4).
    for (field, list) in [
        (
            "multiscales[0].datasets[0].coordinateTransformations",
            ds.get("coordinateTransformations"),
        ),
        (
            "multiscales[0].coordinateTransformations",
            m.get("coordinateTransformations"),
        ),
    ] {
        let Some(list) = list else { continue };
        let list = list
            .as_array()
            .ok_or_else(|| err(field, "expected a list".into()))?;
        for t in list {
            let kind = t.get("type").and_then(Value::as_str).unwrap_or("");
            let nums = |key: &str| -> Result<Vec<f64>, MetaError> {
                let v: Option<Vec<f64>> = t
                    .get(key)
                    .and_then(Value::as_array)
                    .map(|a| a.iter().map(Value::as_f64).collect())
                    .and_then(|v: Option<Vec<f64>>| v);
                match v {
                    Some(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
                    _ => Err(err(
                        field,
                        format!("{kind} {t}: expected {n} numbers under '{key}'"),
                    )),
                }
            };
            match kind {
                "scale" => {
                    let s = nums("scale")?;
                    for a in 0..n {
                        scale[a] *= s[a];
                        shift[a] *= s[a];
                    }
                }
                "translation" => {
                    let s = nums("translation")?;
                    for a in 0..n {
                        shift[a] += s[a];
                    }
                }
                "identity" => {}
                other => {
                    return Err(err(
                        field,
                        format!(
                            "transformation '{other}' refused: expected scale, translation or \
                             identity"
                        ),
                    ));
                }
            }
        }
    }
    // (z, y, x) → (x, y, z).
    let zyx = |v: &[f64], a: usize| v[n - 1 - a] * unit_mm[2 - a];
    let spacing = [zyx(&scale, 0), zyx(&scale, 1), zyx(&scale, 2)];
    if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(err(
            "multiscales[0].datasets[0].coordinateTransformations",
            format!("scale gives spacing {spacing:?}: expected positive numbers"),
        ));
    }
    Ok(Placement {
        path,
        spacing,
        origin: [zyx(&shift, 0), zyx(&shift, 1), zyx(&shift, 2)],
    })
}

/// Decodes the array one row of chunks at a time into the cache.
struct ChunkDecoder {
    array: Array<Store>,
    path: PathBuf,
    dtype: DType,
}

impl BlockDecoder for ChunkDecoder {
    fn decode(&mut self, out: &mut BlockWriter) -> Result<(), VolumeError> {
        let shape = self.array.shape().to_vec();
        let grid = self.array.chunk_grid_shape().clone();
        let lead = shape.len() - 3;
        let (nz, ny, nx) = (shape[lead], shape[lead + 1], shape[lead + 2]);
        let size = self.dtype.size() as u64;
        let row_bytes = (nx * size) as usize;
        let mut buf: Vec<u8> = Vec::new();
        let mut idx = vec![0u64; shape.len()];
        for cz in 0..grid[lead] {
            for cy in 0..grid[lead + 1] {
                idx[lead] = cz;
                idx[lead + 1] = cy;
                idx[lead + 2] = 0;
                let first = self.chunk_subset(&idx)?;
                let (z0, dz) = (first.start()[lead], first.shape()[lead]);
                let (y0, dy) = (first.start()[lead + 1], first.shape()[lead + 1]);
                buf.clear();
                buf.resize(dz as usize * dy as usize * row_bytes, 0);
                for cx in 0..grid[lead + 2] {
                    idx[lead + 2] = cx;
                    let sub = self.chunk_subset(&idx)?;
                    let (x0, dx) = (sub.start()[lead + 2], sub.shape()[lead + 2]);
                    let bytes = self
                        .array
                        .retrieve_array_subset(&sub)
                        .and_then(|b| b.into_fixed().map_err(Into::into))
                        .map_err(|e| self.chunk_error(&idx, e))?;
                    let chunk_row = (dx * size) as usize;
                    if bytes.len() != dz as usize * dy as usize * chunk_row {
                        return Err(self.chunk_error(
                            &idx,
                            format!(
                                "decoded to {} bytes, expected {}",
                                bytes.len(),
                                dz * dy * dx * size
                            ),
                        ));
                    }
                    for (r, src) in bytes.chunks_exact(chunk_row).enumerate() {
                        let at = r * row_bytes + (x0 * size) as usize;
                        buf[at..at + chunk_row].copy_from_slice(src);
                    }
                }
                for (r, row) in buf.chunks_exact(row_bytes).enumerate() {
                    let (z, y) = (z0 + r as u64 / dy, y0 + r as u64 % dy);
                    debug_assert!(z < nz && y < ny);
                    out.write_at((z * ny + y) * nx * size, row)?;
                }
            }
        }
        Ok(())
    }
}

impl ChunkDecoder {
    fn chunk_subset(&self, idx: &[u64]) -> Result<ArraySubset, VolumeError> {
        self.array
            .chunk_subset_bounded(idx)
            .map_err(|e| self.chunk_error(idx, e))
    }

    fn chunk_error(&self, idx: &[u64], e: impl std::fmt::Display) -> VolumeError {
        VolumeError::format(
            &self.path,
            format!(
                "chunk {} (key {}): not decodable (corrupt or truncated?): {e}",
                format_index(idx),
                self.array.chunk_key(idx)
            ),
        )
    }
}

fn format_index(idx: &[u64]) -> String {
    let v: Vec<String> = idx.iter().map(u64::to_string).collect();
    format!("[{}]", v.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ome_scale_translation_and_units_compose_into_spacing_and_origin_in_mm() {
        let attrs: Value = serde_json::from_str(
            r#"{"multiscales": [{"version": "0.4",
              "axes": [{"name": "c", "type": "channel"},
                       {"name": "z", "type": "space", "unit": "micrometer"},
                       {"name": "y", "type": "space", "unit": "micrometer"},
                       {"name": "x", "type": "space", "unit": "millimeter"}],
              "datasets": [{"path": "s0", "coordinateTransformations": [
                  {"type": "scale", "scale": [1, 4, 2, 0.5]},
                  {"type": "translation", "translation": [0, 100, 10, 1]}]}],
              "coordinateTransformations": [{"type": "scale", "scale": [1, 2, 2, 2]}]}]}"#,
        )
        .unwrap();
        let p = ome_placement(&attrs).unwrap();
        assert_eq!(p.path, "s0");
        assert_eq!(p.spacing, [1.0, 0.004, 0.008]);
        assert_eq!(p.origin, [2.0, 0.02, 0.2]);
    }

    #[test]
    fn ome_05_nests_under_ome_and_bad_axes_or_units_are_refused() {
        let v05: Value = serde_json::from_str(
            r#"{"ome": {"version": "0.5", "multiscales": [{
              "axes": [{"name": "z", "type": "space"}, {"name": "y", "type": "space"},
                       {"name": "x", "type": "space"}],
              "datasets": [{"path": "0", "coordinateTransformations": [
                  {"type": "scale", "scale": [3, 2, 1]}]}]}]}}"#,
        )
        .unwrap();
        assert_eq!(ome_placement(&v05).unwrap().spacing, [1.0, 2.0, 3.0]);
        let swapped: Value = serde_json::from_str(
            r#"{"multiscales": [{"axes": ["z", "x", "y"], "datasets": [{"path": "0"}]}]}"#,
        )
        .unwrap();
        let (f, m) = ome_placement(&swapped).unwrap_err();
        assert_eq!(f, "multiscales[0].axes");
        assert!(m.contains("spatial z, y, x"), "{m}");
        let unit: Value = serde_json::from_str(
            r#"{"multiscales": [{"axes": [{"name": "z", "unit": "furlong"}, "y", "x"],
               "datasets": [{"path": "0"}]}]}"#,
        )
        .unwrap();
        assert!(ome_placement(&unit).unwrap_err().1.contains("furlong"));
        let none: Value = serde_json::from_str(r#"{"foo": 1}"#).unwrap();
        assert!(
            ome_placement(&none)
                .unwrap_err()
                .1
                .contains("give the array's folder")
        );
    }
}
