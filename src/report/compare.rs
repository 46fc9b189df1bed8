//! Where the job's surface differs from the ISO50 surface of the same volume (the surface a
//! threshold-based tool gives): by the materials on the two sides, and by distance.
//!
//! Both meshes are taken as their interfaces inside the volume (faces on the box left out).
//! For every face of one, the nearest point of the other is found (a uniform grid of
//! triangles, one cell a voxel, searched ring by ring until no unseen cell can hold a
//! nearer point, out to [`SEARCH_VOXELS`]); the face
//! **differs** when the triangle holding that point separates another unordered pair of
//! materials, or when there is none within the search radius. The *differing area* is the
//! area of the job's faces that differ, *differing area ISO50* that of ISO50's — where ISO50
//! puts a spurious layer of a middle material between two others (its 50 % levels cross the
//! blurred step between air and steel at aluminium's value) the first is that interface's
//! area and the second about twice it, the layer's two faces. The **distance** between the
//! surfaces is the distribution of the face centroids' nearest distances, both ways pooled
//! and weighted by area (median, 95th percentile; a face with no counterpart within the
//! search radius counts at the radius).
//!
//! The picture of where they differ most is the slice, along any axis, holding the most
//! differing area (both meshes' differing faces, binned by the voxel slice their centroid
//! lies in).

use rayon::prelude::*;

use super::solids::{VolumeBox, triangle_area};
use crate::mesh::{Mesh, OUTSIDE};

/// How far the nearest-point search reaches, in voxels (the largest spacing).
pub const SEARCH_VOXELS: f64 = 4.0;

/// One mesh's interfaces inside the volume.
pub struct Surface {
    tri: Vec<[[f64; 3]; 3]>,
    pair: Vec<(u8, u8)>,
    area: Vec<f64>,
}

impl Surface {
    /// The faces of `mesh` between two materials, off the volume's box (caps and box
    /// closure left out, whether marked [`OUTSIDE`] or told by position).
    pub fn of(mesh: &Mesh, bounds: &VolumeBox) -> Surface {
        let kept: Vec<(usize, [[f64; 3]; 3])> = (0..mesh.faces.len())
            .into_par_iter()
            .filter_map(|k| {
                let (f, b) = (mesh.front[k], mesh.back[k]);
                if f == b || f == OUTSIDE || b == OUTSIDE {
                    return None;
                }
                let t = mesh.faces[k].map(|i| mesh.vertices[i as usize].map(f64::from));
                (!bounds.on_box(t)).then_some((k, t))
            })
            .collect();
        Surface {
            pair: kept
                .iter()
                .map(|&(k, _)| {
                    let (f, b) = (mesh.front[k], mesh.back[k]);
                    (f.min(b), f.max(b))
                })
                .collect(),
            area: kept.iter().map(|&(_, t)| triangle_area(t)).collect(),
            tri: kept.into_iter().map(|(_, t)| t).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.tri.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tri.is_empty()
    }

    pub fn total_area(&self) -> f64 {
        self.area.iter().sum()
    }

    fn centroid(&self, k: usize) -> [f64; 3] {
        let t = self.tri[k];
        std::array::from_fn(|c| (t[0][c] + t[1][c] + t[2][c]) / 3.0)
    }
}

/// The closest point of triangle `t` to `p` (Ericson, *Real-Time Collision Detection*,
/// 5.1.5), as its squared distance.
fn distance2(p: [f64; 3], t: &[[f64; 3]; 3]) -> f64 {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (a, b, c) = (t[0], t[1], t[2]);
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let at = |s: f64, u: [f64; 3], base: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|i| base[i] + s * u[i])
    };
    let d2 = |q: [f64; 3]| {
        let d = sub(p, q);
        dot(d, d)
    };
    let (d1, d2_) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2_ <= 0.0 {
        return d2(a);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return d2(b);
    }
    let vc = d1 * d4 - d3 * d2_;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return d2(at(d1 / (d1 - d3), ab, a));
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return d2(c);
    }
    let vb = d5 * d2_ - d1 * d6;
    if vb <= 0.0 && d2_ >= 0.0 && d6 <= 0.0 {
        return d2(at(d2_ / (d2_ - d6), ac, a));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return d2(at(w, sub(c, b), b));
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    d2(std::array::from_fn(|i| a[i] + ab[i] * v + ac[i] * w))
}

/// A surface's triangles by grid cell (cells of [`CELL_VOXELS`]): every cell a triangle's
/// bounding box overlaps lists it.
struct Grid<'a> {
    surface: &'a Surface,
    lo: [f64; 3],
    cell: f64,
    /// `(cell key, triangle)`, sorted.
    items: Vec<(u64, u32)>,
    /// Cell key → its range of `items`.
    cells: std::collections::HashMap<u64, (u32, u32)>,
}

/// Edge of a grid cell, in voxels: triangles are about a voxel across, so a cell holds a few
/// and most nearest points are found in the first cell or its ring (cells farther than the
/// best point found so far are skipped).
const CELL_VOXELS: f64 = 1.0;

const BITS: u32 = 21;

fn key(c: [i64; 3]) -> Option<u64> {
    let lim = 1i64 << BITS;
    c.iter()
        .all(|&v| (0..lim).contains(&v))
        .then(|| (c[0] as u64) | ((c[1] as u64) << BITS) | ((c[2] as u64) << (2 * BITS)))
}

impl<'a> Grid<'a> {
    fn new(surface: &'a Surface, lo: [f64; 3], cell: f64) -> Grid<'a> {
        let cell_of = |p: [f64; 3]| -> [i64; 3] {
            std::array::from_fn(|c| ((p[c] - lo[c]) / cell).floor() as i64)
        };
        let mut items: Vec<(u64, u32)> = surface
            .tri
            .par_iter()
            .enumerate()
            .flat_map_iter(|(k, t)| {
                let (mut a, mut b) = ([i64::MAX; 3], [i64::MIN; 3]);
                for p in t {
                    let q = cell_of(*p);
                    for c in 0..3 {
                        a[c] = a[c].min(q[c]);
                        b[c] = b[c].max(q[c]);
                    }
                }
                let mut out = Vec::new();
                for z in a[2]..=b[2] {
                    for y in a[1]..=b[1] {
                        for x in a[0]..=b[0] {
                            if let Some(key) = key([x, y, z]) {
                                out.push((key, k as u32));
                            }
                        }
                    }
                }
                out
            })
            .collect();
        items.par_sort_unstable();
        let mut cells = std::collections::HashMap::new();
        let mut i = 0;
        while i < items.len() {
            let mut j = i;
            while j < items.len() && items[j].0 == items[i].0 {
                j += 1;
            }
            cells.insert(items[i].0, (i as u32, j as u32));
            i = j;
        }
        Grid {
            surface,
            lo,
            cell,
            items,
            cells,
        }
    }

    fn cell_items(&self, c: [i64; 3]) -> &[(u64, u32)] {
        match key(c).and_then(|k| self.cells.get(&k)) {
            Some(&(a, b)) => &self.items[a as usize..b as usize],
            None => &[],
        }
    }

    /// The nearest triangle to `p` within `radius`: `(distance, triangle)`.
    fn nearest(&self, p: [f64; 3], radius: f64) -> Option<(f64, u32)> {
        let c: [i64; 3] = std::array::from_fn(|i| ((p[i] - self.lo[i]) / self.cell).floor() as i64);
        let mut best: Option<(f64, u32)> = None;
        for r in 0i64.. {
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                        // A cell farther than the best found cannot hold a nearer point.
                        if let Some((b, _)) = best {
                            let gap: f64 = (0..3)
                                .map(|i| {
                                    let lo = self.lo[i] + q[i] as f64 * self.cell;
                                    let g = (lo - p[i]).max(p[i] - lo - self.cell).max(0.0);
                                    g * g
                                })
                                .sum();
                            if gap >= b {
                                continue;
                            }
                        }
                        for &(_, t) in self.cell_items(q) {
                            let d = distance2(p, &self.surface.tri[t as usize]);
                            if best.is_none_or(|(b, bt)| d < b || (d == b && t < bt)) {
                                best = Some((d, t));
                            }
                        }
                    }
                }
            }
            // Every triangle not yet seen lies outside the block of cells searched, at least
            // `margin` from p.
            let margin = (0..3)
                .map(|i| {
                    let lo = self.lo[i] + (c[i] - r) as f64 * self.cell;
                    let hi = self.lo[i] + (c[i] + r + 1) as f64 * self.cell;
                    (p[i] - lo).min(hi - p[i])
                })
                .fold(f64::INFINITY, f64::min);
            if best.is_some_and(|(d, _)| d.sqrt() <= margin) || margin >= radius {
                break;
            }
        }
        best.map(|(d, t)| (d.sqrt(), t))
            .filter(|&(d, _)| d <= radius)
    }
}

/// One material pair's areas in both meshes.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PairComparison {
    pub a: u8,
    pub b: u8,
    pub area: f64,
    pub area_iso50: f64,
    pub differing_area: f64,
    pub differing_area_iso50: f64,
}

/// The slice where the surfaces differ most.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SliceChoice {
    /// 0 = x, 1 = y, 2 = z.
    pub axis: usize,
    pub index: u64,
    /// The differing area (both meshes) whose centroids lie in that slice.
    pub differing_area: f64,
}

/// Everything [`compare`] found; lengths and areas in the volume's physical units.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// The job's interface area inside the volume, and ISO50's.
    pub area: f64,
    pub area_iso50: f64,
    /// The job's faces whose nearest ISO50 face has another material pair (or none is
    /// within the search radius), and that share of `area`.
    pub differing_area: f64,
    pub differing_fraction: f64,
    /// The same the other way: ISO50's faces whose nearest face of the job differs.
    pub differing_area_iso50: f64,
    pub differing_fraction_iso50: f64,
    /// Both meshes' area with no counterpart within the search radius.
    pub unmatched_area: f64,
    /// Nearest distances between the surfaces, both ways pooled, area-weighted.
    pub distance_median: f64,
    pub distance_p95: f64,
    pub distance_median_voxels: f64,
    pub distance_p95_voxels: f64,
    pub search_radius: f64,
    pub pairs: Vec<PairComparison>,
    /// `None` when the surfaces do not differ anywhere.
    pub slice: Option<SliceChoice>,
}

/// Per face of `from`: `(distance, differs)` against `to`.
fn match_faces(from: &Surface, to: &Grid, radius: f64) -> Vec<(f64, bool)> {
    (0..from.len())
        .into_par_iter()
        .map(|k| match to.nearest(from.centroid(k), radius) {
            Some((d, t)) => (d, to.surface.pair[t as usize] != from.pair[k]),
            None => (radius, true),
        })
        .collect()
}

/// The value below which a share `q` of the weight lies.
fn weighted_quantile(v: &[(f64, f64)], q: f64) -> f64 {
    let total: f64 = v.iter().map(|x| x.1).sum();
    if v.is_empty() || total <= 0.0 {
        return f64::NAN;
    }
    let mut acc = 0.0;
    for &(d, w) in v {
        acc += w;
        if acc >= q * total {
            return d;
        }
    }
    v[v.len() - 1].0
}

/// Compares the job's mesh `job` with the ISO50 mesh `iso` of the same volume.
pub fn compare(job: &Surface, iso: &Surface, bounds: &VolumeBox) -> Comparison {
    let voxel = bounds.spacing.iter().copied().fold(0.0, f64::max);
    let radius = SEARCH_VOXELS * voxel;
    // Cell faces off the whole and half voxels, where a part's flat faces often lie (a point
    // on a cell face must look into the next cells).
    let lo = bounds.min().map(|v| v - 1.3183 * voxel);
    let cell = CELL_VOXELS * voxel;
    let (gj, gi) = (Grid::new(job, lo, cell), Grid::new(iso, lo, cell));
    let from_job = match_faces(job, &gi, radius);
    let from_iso = match_faces(iso, &gj, radius);

    let mut c = Comparison {
        area: job.total_area(),
        area_iso50: iso.total_area(),
        search_radius: radius,
        ..Comparison::default()
    };
    let mut pairs = std::collections::BTreeMap::<(u8, u8), PairComparison>::new();
    let mut dist: Vec<(f64, f64)> = Vec::with_capacity(job.len() + iso.len());
    let mut bins: [Vec<f64>; 3] = std::array::from_fn(|a| vec![0.0; bounds.dims[a] as usize]);
    for (s, m, is_iso) in [(job, &from_job, false), (iso, &from_iso, true)] {
        for (k, &(d, differs)) in m.iter().enumerate() {
            let a = s.area[k];
            dist.push((d, a));
            let p = pairs.entry(s.pair[k]).or_insert_with(|| PairComparison {
                a: s.pair[k].0,
                b: s.pair[k].1,
                ..PairComparison::default()
            });
            if is_iso {
                p.area_iso50 += a;
            } else {
                p.area += a;
            }
            if d >= radius {
                c.unmatched_area += a;
            }
            if !differs {
                continue;
            }
            if is_iso {
                c.differing_area_iso50 += a;
                p.differing_area_iso50 += a;
            } else {
                c.differing_area += a;
                p.differing_area += a;
            }
            let v = bounds.voxel(s.centroid(k));
            for (ax, bin) in bins.iter_mut().enumerate() {
                let i = v[ax].round().clamp(0.0, (bounds.dims[ax] - 1) as f64) as usize;
                bin[i] += a;
            }
        }
    }
    c.differing_fraction = if c.area > 0.0 {
        c.differing_area / c.area
    } else {
        0.0
    };
    c.differing_fraction_iso50 = if c.area_iso50 > 0.0 {
        c.differing_area_iso50 / c.area_iso50
    } else {
        0.0
    };
    dist.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    c.distance_median = weighted_quantile(&dist, 0.5);
    c.distance_p95 = weighted_quantile(&dist, 0.95);
    c.distance_median_voxels = c.distance_median / voxel;
    c.distance_p95_voxels = c.distance_p95 / voxel;
    c.pairs = pairs.into_values().collect();
    for (axis, bin) in bins.iter().enumerate() {
        for (index, &area) in bin.iter().enumerate() {
            if area > 0.0 && c.slice.is_none_or(|s| area > s.differing_area) {
                c.slice = Some(SliceChoice {
                    axis,
                    index: index as u64,
                    differing_area: area,
                });
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_weighted_by_area() {
        let v = [(0.1, 1.0), (0.2, 1.0), (0.3, 2.0)];
        assert_eq!(weighted_quantile(&v, 0.25), 0.1);
        assert_eq!(weighted_quantile(&v, 0.5), 0.2);
        assert_eq!(weighted_quantile(&v, 0.51), 0.3);
        assert!(weighted_quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn closest_points_on_a_triangle() {
        let t = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        assert_eq!(distance2([0.5, 0.5, 3.0], &t), 9.0);
        assert_eq!(distance2([-1.0, -1.0, 0.0], &t), 2.0);
        assert_eq!(distance2([3.0, 0.0, 0.0], &t), 1.0);
        assert_eq!(distance2([1.0, -2.0, 0.0], &t), 4.0);
        assert!((distance2([2.0, 2.0, 0.0], &t) - 2.0).abs() < 1e-12);
    }

    /// A square `[0, n]²` at height `z` between materials `a` (below) and `b`, two triangles
    /// per unit cell.
    fn sheet(m: &mut Mesh, n: u32, z: f32, a: u8, b: u8) {
        let base = m.vertices.len() as u32;
        for y in 0..=n {
            for x in 0..=n {
                m.vertices.push([x as f32, y as f32, z]);
            }
        }
        let v = |x: u32, y: u32| base + x + (n + 1) * y;
        for y in 0..n {
            for x in 0..n {
                for t in [
                    [v(x, y), v(x + 1, y), v(x + 1, y + 1)],
                    [v(x, y), v(x + 1, y + 1), v(x, y + 1)],
                ] {
                    m.faces.push(t);
                    m.front.push(b);
                    m.back.push(a);
                }
            }
        }
    }

    #[test]
    fn a_spurious_layer_differs_on_both_of_its_faces_and_a_shift_is_a_distance() {
        let bounds = VolumeBox {
            dims: [12; 3],
            origin: [0.0; 3],
            spacing: [1.0; 3],
        };
        // The job: one interface 0|2 at z = 5. ISO50: 0|1 at 4.6 and 1|2 at 5.4 over half of
        // it (x < 5), 0|2 at 5.25 over the other half.
        let mut job = Mesh::default();
        sheet(&mut job, 10, 5.0, 0, 2);
        let mut iso = Mesh::default();
        let mut left = Mesh::default();
        sheet(&mut left, 10, 4.6, 0, 1);
        sheet(&mut left, 10, 5.4, 1, 2);
        sheet(&mut iso, 10, 5.25, 0, 2);
        // Keep ISO50's layer over x < 5 and its plain sheet over x > 5.
        let keep = |m: &Mesh, f: &dyn Fn(f32) -> bool| -> Mesh {
            let mut out = Mesh {
                vertices: m.vertices.clone(),
                ..Mesh::default()
            };
            for k in 0..m.faces.len() {
                let cx = m.faces[k]
                    .iter()
                    .map(|&i| m.vertices[i as usize][0])
                    .sum::<f32>()
                    / 3.0;
                if f(cx) {
                    out.faces.push(m.faces[k]);
                    out.front.push(m.front[k]);
                    out.back.push(m.back[k]);
                }
            }
            out
        };
        let l = keep(&left, &|x| x < 5.0);
        let r = keep(&iso, &|x| x > 5.0);
        let mut both = l.clone();
        let off = both.vertices.len() as u32;
        both.vertices.extend(&r.vertices);
        both.faces
            .extend(r.faces.iter().map(|f| f.map(|i| i + off)));
        both.front.extend(&r.front);
        both.back.extend(&r.back);
        let c = compare(
            &Surface::of(&job, &bounds),
            &Surface::of(&both, &bounds),
            &bounds,
        );
        assert!((c.area - 100.0).abs() < 1e-9);
        assert!((c.area_iso50 - 150.0).abs() < 1e-9);
        assert!((c.differing_area - 50.0).abs() < 1e-9, "{c:?}");
        assert!((c.differing_area_iso50 - 100.0).abs() < 1e-9, "{c:?}");
        // Pooled: 100 of area at 0.25 (the shifted sheet, both ways), 150 at 0.4 (the layer's
        // two faces and the sheet above them).
        assert!((c.distance_median - 0.4).abs() < 1e-6, "{c:?}");
        assert!((c.distance_p95 - 0.4).abs() < 1e-6, "{c:?}");
        assert_eq!(c.unmatched_area, 0.0);
        let s = c.slice.unwrap();
        assert_eq!(s.axis, 2, "{s:?}");
        assert_eq!(s.index, 5);
    }
}
