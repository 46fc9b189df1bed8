//! `ctmesh slice`: one slice of a CT volume as a picture, with what the method made of it.
//!
//! * The CT values, grey, windowed to the materials' range `min(m_j − ε_j) … max(m_j + ε_j)`
//!   (METHOD.md notation: `m_j` the representative value, `ε_j` the tolerance).
//! * The kept edge-points of Step 1 within half a voxel of the plane, as small discs split
//!   along the in-plane normal: the `+n` half in the colour of the material the graph-cut
//!   of Step 2 gave the `+n` offset-point (`label_plus`), the other half in that of the
//!   `−n` side (`label_minus`).
//! * The intersection of the Step 3 mesh with the plane, as lines coloured per material
//!   pair (the faces' `material_front`/`material_back`).
//! * A legend band below the slice naming the materials and the pairs drawn.
//!
//! Geometry: the slice of `axis` at voxel `index` shows the two other axes in increasing
//! order, the lower one across (columns, left to right) and the other down (rows, top to
//! bottom), with no flips. Voxel `(u, v)` of the slice is the block of `scale × scale`
//! pixels starting at `(u·scale, v·scale)`; a position `p` in voxel units (voxel centres at
//! whole numbers) is at pixel coordinate `(p + ½)·scale`. The slice fills the top-left
//! `n_u·scale × n_v·scale` pixels; the legend band is below it, as wide.

use super::PictureError;
use super::legend::{self, Entry, Swatch};
use super::palette::{material_colour, pair_colour};
use super::raster::{Image, MAX_SIDE, Rect, Rgb};
use crate::grid::Extent;
use crate::mesh::{Frame, Mesh};

/// Axis names for messages.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// The plane of voxels at `index` along `axis` (0 = x, 1 = y, 2 = z) of a volume of `dims`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plane {
    pub dims: [u64; 3],
    pub axis: usize,
    pub index: u64,
}

impl Plane {
    /// Checks that `index` lies in the volume (errors name `--index`).
    pub fn new(dims: [u64; 3], axis: usize, index: u64) -> Result<Plane, PictureError> {
        if axis > 2 {
            return Err(PictureError::flag(
                "--axis",
                format!("expected x, y or z, got axis {axis}"),
            ));
        }
        if index >= dims[axis] {
            return Err(PictureError::flag(
                "--index",
                format!(
                    "expected a slice 0..{} along {} of a {}×{}×{} volume, got {index}",
                    dims[axis] - 1,
                    AXES[axis],
                    dims[0],
                    dims[1],
                    dims[2]
                ),
            ));
        }
        Ok(Plane { dims, axis, index })
    }

    /// The slice's axes: across (columns), down (rows).
    pub fn axes(&self) -> [usize; 2] {
        match self.axis {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        }
    }

    /// Voxels across and down.
    pub fn size(&self) -> [u64; 2] {
        self.axes().map(|a| self.dims[a])
    }

    /// The plane as a one-voxel-thick extent; reading it gives the slice's values with
    /// the across axis fastest.
    pub fn extent(&self) -> Extent {
        let mut e = Extent::from_dims(self.dims);
        e.min[self.axis] = self.index as i64;
        e.max[self.axis] = self.index as i64 + 1;
        e
    }

    /// A position in voxel units projected into the slice `(across, down)`.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        self.axes().map(|a| p[a])
    }
}

/// One piece of the mesh's intersection with the plane, in slice voxel units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub a: [f64; 2],
    pub b: [f64; 2],
    /// `[material_front, material_back]` of the face it came from.
    pub pair: [u8; 2],
}

/// The intersection of `mesh` (physical coordinates in `frame`) with `plane`: per triangle
/// whose vertices lie on both sides (a vertex exactly on the plane counts as below it, so
/// no crossing is counted twice), the segment between its two edge crossings.
pub fn section(mesh: &Mesh, frame: &Frame, plane: &Plane) -> Vec<Segment> {
    let a = plane.axis;
    let k = plane.index as f64;
    // Voxel coordinates of every vertex, precomputed once (a vertex is in ~6 triangles).
    let inv: [f64; 3] = std::array::from_fn(|c| 1.0 / frame.spacing[c]);
    let vox: Vec<[f64; 3]> = mesh
        .vertices
        .iter()
        .map(|v| std::array::from_fn(|c| (v[c] as f64 - frame.origin[c]) * inv[c]))
        .collect();
    let mut out = Vec::new();
    for (i, f) in mesh.faces.iter().enumerate() {
        let p = f.map(|j| vox[j as usize]);
        let d = p.map(|q| q[a] - k);
        let above = d.map(|x| x > 0.0);
        if above[0] == above[1] && above[1] == above[2] {
            continue;
        }
        let mut ends = [[0.0; 2]; 2];
        let mut n = 0;
        for (s, t) in [(0, 1), (1, 2), (2, 0)] {
            if above[s] != above[t] && n < 2 {
                let w = d[s] / (d[s] - d[t]);
                let q: [f64; 3] = std::array::from_fn(|c| p[s][c] + w * (p[t][c] - p[s][c]));
                ends[n] = plane.project(q);
                n += 1;
            }
        }
        out.push(Segment {
            a: ends[0],
            b: ends[1],
            pair: [mesh.front[i], mesh.back[i]],
        });
    }
    out
}

/// An edge-point drawn on the slice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marker {
    /// Slice voxel units.
    pub pos: [f64; 2],
    /// The in-plane part of the normal in voxel units (not normalised; zero when the normal
    /// is along the slice axis).
    pub normal: [f64; 2],
    /// `label_plus`, `label_minus`.
    pub labels: [u8; 2],
}

/// The edge-points within half a voxel of `plane`, from `(position in voxel units, unit
/// normal in physical space, [label_plus, label_minus])`. A physical normal `n` is `n·s`
/// in voxel units (normals transform by the inverse transpose of `x ↦ x/s`).
pub fn markers(
    points: impl Iterator<Item = ([f64; 3], [f32; 3], [u8; 2])>,
    spacing: [f64; 3],
    plane: &Plane,
) -> Vec<Marker> {
    let k = plane.index as f64;
    points
        .filter(|(p, _, _)| (p[plane.axis] - k).abs() <= 0.5)
        .map(|(p, n, labels)| {
            let nv: [f64; 3] = std::array::from_fn(|c| n[c] as f64 * spacing[c]);
            Marker {
                pos: plane.project(p),
                normal: plane.project(nv),
                labels,
            }
        })
        .collect()
}

/// The scale that makes the short side at least 512 pixels, kept so the long side stays
/// within 8192 (and at least 1).
pub fn default_scale(size: [u64; 2]) -> u32 {
    let short = size[0].min(size[1]).max(1);
    let long = size[0].max(size[1]).max(1);
    512u64.div_ceil(short).min(8192 / long).max(1) as u32
}

/// Checks that a slice of `size` voxels at `scale` stays within [`MAX_SIDE`] pixels a side.
pub fn check_scale(size: [u64; 2], scale: u32) -> Result<(), PictureError> {
    if scale == 0 {
        return Err(PictureError::flag(
            "--scale",
            "expected a whole number ≥ 1, got 0",
        ));
    }
    let w = size[0] * scale as u64;
    let h = size[1] * scale as u64;
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(PictureError::flag(
            "--scale",
            format!(
                "a {}×{} slice at scale {scale} would be {w}×{h} pixels; at most {MAX_SIDE} a side",
                size[0], size[1]
            ),
        ));
    }
    Ok(())
}

/// Everything a slice picture shows.
pub struct SliceInput<'a> {
    pub plane: Plane,
    /// The slice's values, across fastest (`plane.size()` of them).
    pub values: &'a [f32],
    /// Grey 0 at `window[0]`, 255 at `window[1]`.
    pub window: [f64; 2],
    /// Material names by index.
    pub names: &'a [String],
    pub markers: &'a [Marker],
    pub segments: &'a [Segment],
    pub scale: u32,
    /// The legend's first line (what the slice is).
    pub caption: String,
}

/// Where a slice picture put things.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SliceLayout {
    pub scale: u32,
    /// The slice: `(0, 0, n_u·scale, n_v·scale)`.
    pub slice: Rect,
    /// The legend band below it.
    pub legend: Rect,
}

impl SliceLayout {
    /// Pixel coordinates of a position in slice voxel units.
    pub fn pixel_of(&self, uv: [f64; 2]) -> [f64; 2] {
        uv.map(|v| (v + 0.5) * self.scale as f64)
    }

    /// Width of the interface lines.
    pub fn line_width(&self) -> u32 {
        (self.scale / 6).max(1)
    }

    /// Radius of the edge-point discs.
    pub fn marker_radius(&self) -> f64 {
        (0.3 * self.scale as f64).max(0.6)
    }
}

/// The window `min(m_j − ε_j) … max(m_j + ε_j)`.
pub fn window(materials: &[crate::materials::Material]) -> [f64; 2] {
    let lo = materials
        .iter()
        .map(|m| m.value - m.tol)
        .fold(f64::INFINITY, f64::min);
    let hi = materials
        .iter()
        .map(|m| m.value + m.tol)
        .fold(f64::NEG_INFINITY, f64::max);
    [lo, hi]
}

fn name(names: &[String], j: u8) -> String {
    names
        .get(j as usize)
        .cloned()
        .unwrap_or_else(|| format!("#{j}"))
}

/// The unordered pairs of `segments`, sorted.
pub fn pairs_of(segments: &[Segment]) -> Vec<[u8; 2]> {
    let mut pairs: Vec<[u8; 2]> = segments
        .iter()
        .map(|s| [s.pair[0].min(s.pair[1]), s.pair[0].max(s.pair[1])])
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

const LEGEND_BG: Rgb = [24, 24, 24];
const LEGEND_FG: Rgb = [235, 235, 235];

/// Draws the slice picture.
pub fn draw(input: &SliceInput) -> (Image, SliceLayout) {
    let [nu, nv] = input.plane.size().map(|v| v as usize);
    let s = input.scale.max(1) as usize;
    let (w, h) = (nu * s, nv * s);

    let mut entries = vec![Entry::new(Swatch::None, input.caption.clone())];
    for (j, n) in input.names.iter().enumerate() {
        entries.push(Entry::new(
            Swatch::Fill(material_colour(j as u8)),
            n.clone(),
        ));
    }
    let pairs = pairs_of(input.segments);
    for p in &pairs {
        entries.push(Entry::new(
            Swatch::Line(pair_colour(p[0], p[1])),
            format!("{} | {}", name(input.names, p[0]), name(input.names, p[1])),
        ));
    }
    if !input.markers.is_empty() {
        entries.push(Entry::new(
            Swatch::Split(material_colour(0), material_colour(1)),
            "edge-points: material on each side",
        ));
    }
    let lh = legend::height(&entries, w as i64);
    let layout = SliceLayout {
        scale: s as u32,
        slice: Rect::new(0, 0, w as i64, h as i64),
        legend: Rect::new(0, h as i64, w as i64, lh),
    };
    let mut img = Image::new(w as u32, (h as i64 + lh) as u32, LEGEND_BG);

    // The CT values: one row of pixels per slice row, copied `s` times.
    let [lo, hi] = input.window;
    let k = if hi > lo { 255.0 / (hi - lo) } else { 0.0 };
    let mut row: Vec<Rgb> = vec![[0; 3]; w];
    for v in 0..nv {
        let vals = &input.values[v * nu..(v + 1) * nu];
        for (u, &x) in vals.iter().enumerate() {
            let g = if x.is_finite() {
                ((x as f64 - lo) * k).round().clamp(0.0, 255.0) as u8
            } else {
                0
            };
            row[u * s..(u + 1) * s].fill([g; 3]);
        }
        for r in 0..s {
            let y = v * s + r;
            img.pixels[y * w..(y + 1) * w].copy_from_slice(&row);
        }
    }

    let clip = layout.slice;
    let radius = layout.marker_radius();
    for m in input.markers {
        let (plus, minus) = (material_colour(m.labels[0]), material_colour(m.labels[1]));
        let n = m.normal;
        img.disc(layout.pixel_of(m.pos), radius, clip, |dx, dy| {
            if dx * n[0] + dy * n[1] > 0.0 {
                plus
            } else {
                minus
            }
        });
    }
    let t = layout.line_width();
    for seg in input.segments {
        let c = pair_colour(seg.pair[0], seg.pair[1]);
        img.line(layout.pixel_of(seg.a), layout.pixel_of(seg.b), c, t, clip);
    }
    legend::draw(&mut img, layout.legend, &entries, LEGEND_BG, LEGEND_FG);
    (img, layout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planes_check_their_index_and_name_their_axes() {
        let p = Plane::new([10, 20, 30], 1, 19).unwrap();
        assert_eq!(p.axes(), [0, 2]);
        assert_eq!(p.size(), [10, 30]);
        assert_eq!(p.extent(), Extent::new([0, 19, 0], [10, 20, 30]));
        let e = Plane::new([10, 20, 30], 1, 20).unwrap_err().to_string();
        assert!(
            e.starts_with("--index: ") && e.contains("0..19 along y"),
            "{e}"
        );
        assert_eq!(default_scale([64, 64]), 8);
        assert_eq!(default_scale([2000, 100]), 4);
        assert_eq!(default_scale([4000, 10]), 2);
        assert!(check_scale([64, 64], 300).is_err());
        assert!(check_scale([64, 64], 0).is_err());
    }

    /// A closed cube `[0,4]³` of material 1 in 0, two triangles a side, outward normals.
    fn cube() -> Mesh {
        let v: Vec<[f32; 3]> = (0..8)
            .map(|i| {
                [
                    (i & 1) as f32 * 4.0,
                    (i >> 1 & 1) as f32 * 4.0,
                    (i >> 2) as f32 * 4.0,
                ]
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut faces = Vec::new();
        for q in quads {
            faces.push([q[0], q[1], q[2]]);
            faces.push([q[0], q[2], q[3]]);
        }
        let n = faces.len();
        Mesh {
            vertices: v,
            faces,
            front: vec![0; n],
            back: vec![1; n],
        }
    }

    #[test]
    fn the_section_of_a_cube_is_its_square_outline() {
        let mesh = cube();
        // Spacing 0.5: the cube spans voxels 0..8; the plane z = 3 (voxel) is at 1.5.
        let frame = Frame {
            origin: [0.0; 3],
            spacing: [0.5; 3],
        };
        let plane = Plane::new([9, 9, 9], 2, 3).unwrap();
        let segs = section(&mesh, &frame, &plane);
        assert_eq!(segs.len(), 8, "two triangles on each of four sides");
        let mut len = 0.0;
        for s in &segs {
            for p in [s.a, s.b] {
                let on_edge = p.iter().any(|&c| c.abs() < 1e-9 || (c - 8.0).abs() < 1e-9);
                assert!(on_edge && p.iter().all(|&c| (-1e-9..=8.0 + 1e-9).contains(&c)));
            }
            len += ((s.a[0] - s.b[0]).powi(2) + (s.a[1] - s.b[1]).powi(2)).sqrt();
            assert_eq!(s.pair, [0, 1]);
        }
        assert!((len - 32.0).abs() < 1e-9, "perimeter {len}");
        let above = Plane::new([9, 9, 10], 2, 9).unwrap();
        assert!(section(&mesh, &frame, &above).is_empty());
    }

    #[test]
    fn markers_split_along_the_normal_and_lines_sit_on_their_segment() {
        let plane = Plane::new([8, 8, 8], 2, 4).unwrap();
        let ms = markers(
            [
                ([2.0, 3.0, 4.4], [1.0f32, 0.0, 0.0], [1u8, 0u8]),
                ([5.0, 5.0, 3.2], [1.0, 0.0, 0.0], [1, 0]),
            ]
            .into_iter(),
            [1.0; 3],
            &plane,
        );
        assert_eq!(ms.len(), 1, "only the point within half a voxel");
        let segs = [Segment {
            a: [6.0, 0.0],
            b: [6.0, 7.0],
            pair: [0, 1],
        }];
        let names = ["air".to_string(), "al".to_string()];
        let values = vec![0.0f32; 64];
        let (img, layout) = draw(&SliceInput {
            plane,
            values: &values,
            window: [0.0, 1.0],
            names: &names,
            markers: &ms,
            segments: &segs,
            scale: 10,
            caption: "test".into(),
        });
        assert_eq!((img.width, layout.slice.h), (80, 80));
        assert!(img.height > 80);
        // The marker at voxel (2, 3): centre pixel (25, 35); +x side material 1.
        assert_eq!(img.get(27, 35), Some(material_colour(1)));
        assert_eq!(img.get(23, 35), Some(material_colour(0)));
        assert_eq!(img.get(25, 40), Some([0; 3]));
        // The line x = 6 voxels is pixel column 65 (width 1 at scale 10).
        let line = pair_colour(0, 1);
        for y in 5..75 {
            assert_eq!(img.get(65, y), Some(line), "row {y}");
            assert_eq!(img.get(64, y), Some([0; 3]));
            assert_eq!(img.get(66, y), Some([0; 3]));
        }
    }
}
