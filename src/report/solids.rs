//! Materials, interfaces and closed components of a finished multi-material mesh: what a CT
//! user reads off a part (how much aluminium, which pores and inclusions, where), computed
//! from the mesh alone (and the volume's box, when known).
//!
//! **Each material's closed surface.** A face separates `back` from `front`; material `j`'s
//! surface is every face with `j` on one side, wound so that its normal points out of `j`
//! ([`crate::mesh::Mesh::outward_faces`]'s rule). With the per-material solids of the
//! contouring ([`crate::mesh::Solids`]: the caps on the box face [`OUTSIDE`], and the box
//! closure bounds the surrounding material) every material's surface is closed, so:
//!
//! * its **shells** are the edge-connected pieces of that surface (the contouring's surfaces
//!   are edge-manifold per material, so a shell is a closed, oriented surface);
//! * a shell's **volume** is the divergence theorem's `V = Σ det(a−c, b−c, d−c) / 6` over its
//!   outward triangles `(a, b, d)` (any reference point `c`; the box's centre is taken, to keep
//!   the sums' rounding small), positive for a shell that bounds a solid from outside and
//!   negative for a cavity's wall (a pore's surface seen from the aluminium around it); its
//!   first moment `Σ det(…)/6 · (a + b + d − 3c)/4` gives the centroid;
//! * a **component** is a solid: a positive shell with the cavity shells directly inside it.
//!   A cavity belongs to the smallest positive shell of its material that encloses it, found
//!   by the parity of a ray's crossings ([`RayIndex`]). Its volume, area and centroid sum
//!   over its shells; its bounding box is its outer shell's.
//!
//! **From a PLY alone** (as `ctmesh extract` writes it) the surrounding material 0 has no box
//! closure: its faces are its interfaces and the caps of the materials that reach the box,
//! so its shells are cavities with no positive shell around them (*orphans*). Taken
//! together they bound the part of material 0 that is connected to the outside of the box,
//! one component: with the box known, its volume is the box's plus the orphans' (negative)
//! volumes, its box faces the box's area less every cap's. The caps themselves are told by
//! position: the triangles whose three vertices all lie beyond the outer voxel centres
//! on the same side of the same axis (a cap's four cells are all in the layer of cells
//! outside the voxel centres; an interface face's are not, [`crate::stage::contour`]). A
//! part of material 0 that reaches the box apart from that outer one (a blind hole opening
//! on the box) is counted in it, since the PLY joins them outside the box.
//!
//! **Touching the border.** A component touches the volume's border when one of its faces
//! lies on the box (a cap, a box-closure face): the component is cut by the field of view,
//! and its volume and shape are those of the part inside it.

use rayon::prelude::*;

use crate::mesh::{Mesh, OUTSIDE};

/// The volume's grid: where its box lies (half a voxel outside the outer voxel centres,
/// CONTRACT.md's positions).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct VolumeBox {
    pub dims: [u64; 3],
    pub origin: [f64; 3],
    pub spacing: [f64; 3],
}

impl VolumeBox {
    pub fn of(info: &crate::volume::VolumeInfo) -> VolumeBox {
        VolumeBox {
            dims: info.dims,
            origin: info.origin,
            spacing: info.spacing,
        }
    }

    /// The box's low corner, `origin − spacing/2`.
    pub fn min(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] - 0.5 * self.spacing[a])
    }

    /// The box's high corner, `origin + (dims − ½)·spacing`.
    pub fn max(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + (self.dims[a] as f64 - 0.5) * self.spacing[a])
    }

    pub fn centre(&self) -> [f64; 3] {
        let (lo, hi) = (self.min(), self.max());
        std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]))
    }

    pub fn volume(&self) -> f64 {
        (0..3)
            .map(|a| self.dims[a] as f64 * self.spacing[a])
            .product()
    }

    pub fn area(&self) -> f64 {
        let e: [f64; 3] = std::array::from_fn(|a| self.dims[a] as f64 * self.spacing[a]);
        2.0 * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0])
    }

    /// A voxel's volume.
    pub fn voxel_volume(&self) -> f64 {
        self.spacing.iter().product()
    }

    /// Position in voxel units (voxel centres at whole numbers).
    pub fn voxel(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| (p[a] - self.origin[a]) / self.spacing[a])
    }

    /// Per axis, whether `p` lies below the first voxel centre (`-1`), above the last
    /// (`+1`), or between (`0`), with a margin of 10⁻⁴ voxel against rounding: a vertex of a
    /// box cell lies at least the contouring's cell margin (10⁻³) beyond.
    fn beyond(&self, p: [f64; 3]) -> [i8; 3] {
        let v = self.voxel(p);
        std::array::from_fn(|a| {
            if v[a] < -1e-4 {
                -1
            } else if v[a] > self.dims[a] as f64 - 1.0 + 1e-4 {
                1
            } else {
                0
            }
        })
    }

    /// Whether a triangle lies on the box: its three vertices beyond the outer voxel
    /// centres on the same side of one axis.
    pub fn on_box(&self, t: [[f64; 3]; 3]) -> bool {
        let b = t.map(|p| self.beyond(p));
        (0..3).any(|a| b[0][a] != 0 && b[0][a] == b[1][a] && b[1][a] == b[2][a])
    }
}

/// One material's totals.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct MaterialTotals {
    pub material: u8,
    /// The material's volume; `None` for the surrounding material of a PLY when the box is
    /// not known (its volume is the box's less the others').
    pub volume: Option<f64>,
    /// Its closed surface: `interface_area + border_area`.
    pub area: f64,
    /// Its boundary with the other materials inside the volume.
    pub interface_area: f64,
    /// Its boundary on the volume's box (`None` when the box is not known).
    pub border_area: Option<f64>,
    pub components: usize,
}

/// One closed component: a solid of one material.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Component {
    pub material: u8,
    /// Its volume, the cavities' taken off.
    pub volume: f64,
    /// Its closed surface: the outer shell's and the cavities' walls, the faces on the box
    /// included.
    pub area: f64,
    /// The part of `area` on the volume's box.
    pub border_area: f64,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    pub centroid: [f64; 3],
    /// Shells inside it that bound cavities (other materials, or pores).
    pub cavities: usize,
    /// Whether it reaches the volume's border (`None` when the box is not known).
    pub touches_border: Option<bool>,
    /// The component of material 0 joined to the outside of the box (from a PLY alone).
    pub outside: bool,
}

impl Component {
    /// The diameter of the ball of the same volume, `(6V/π)^(1/3)`.
    pub fn equivalent_diameter(&self) -> f64 {
        (6.0 * self.volume.max(0.0) / std::f64::consts::PI).cbrt()
    }

    /// The area of the ball of the same volume over the area, `π^(1/3)·(6V)^(2/3) / A`
    /// (1 for a ball, less for any other shape).
    pub fn sphericity(&self) -> Option<f64> {
        (self.area > 0.0 && self.volume > 0.0)
            .then(|| std::f64::consts::PI.cbrt() * (6.0 * self.volume).powf(2.0 / 3.0) / self.area)
    }
}

/// Everything [`analyse`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Analysis {
    /// Every material up to the largest one on a face, in order.
    pub materials: Vec<MaterialTotals>,
    /// `(a, b, area)` per unordered pair `a < b` with an interface, ascending.
    pub interfaces: Vec<(u8, u8, f64)>,
    /// Largest volume first.
    pub components: Vec<Component>,
    /// What could not be accounted for (a surface that encloses no solid).
    pub warnings: Vec<String>,
}

/// Per face: its triangle (physical, relative to the reference point) and whether it lies
/// on the box.
struct Faces {
    tri: Vec<[[f64; 3]; 3]>,
    on_box: Vec<bool>,
}

/// One shell of one material.
#[derive(Clone, Debug, Default)]
struct Shell {
    /// Faces (indices into the mesh) with their outward winding.
    faces: Vec<(u32, bool)>,
    volume: f64,
    moment: [f64; 3],
    area: f64,
    border_area: f64,
    lo: [f64; 3],
    hi: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// A triangle's area.
pub fn triangle_area(t: [[f64; 3]; 3]) -> f64 {
    0.5 * norm(cross(sub(t[1], t[0]), sub(t[2], t[0])))
}

/// The faces of material `j`, as `(face, flipped)`: outward from `j`.
fn faces_of(mesh: &Mesh, j: u8) -> Vec<(u32, bool)> {
    (0..mesh.faces.len())
        .filter_map(|k| {
            let (f, b) = (mesh.front[k], mesh.back[k]);
            if b == j && f != j {
                Some((k as u32, false))
            } else if f == j && b != j {
                Some((k as u32, true))
            } else {
                None
            }
        })
        .collect()
}

/// Union-find with path halving.
fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
}

/// The edge-connected pieces of `faces` (each `(face, flipped)`), in the order of their
/// first face.
fn shells_of(mesh: &Mesh, faces: &[(u32, bool)]) -> Vec<Vec<(u32, bool)>> {
    let mut edges: Vec<(u64, u32)> = Vec::with_capacity(3 * faces.len());
    for (i, &(k, _)) in faces.iter().enumerate() {
        let t = mesh.faces[k as usize];
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let key = ((a.min(b) as u64) << 32) | a.max(b) as u64;
            edges.push((key, i as u32));
        }
    }
    edges.par_sort_unstable();
    let mut parent: Vec<u32> = (0..faces.len() as u32).collect();
    for w in edges.windows(2) {
        if w[0].0 == w[1].0 {
            let (a, b) = (find(&mut parent, w[0].1), find(&mut parent, w[1].1));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut index = vec![u32::MAX; faces.len()];
    let mut out: Vec<Vec<(u32, bool)>> = Vec::new();
    for (i, &f) in faces.iter().enumerate() {
        let r = find(&mut parent, i as u32) as usize;
        if index[r] == u32::MAX {
            index[r] = out.len() as u32;
            out.push(Vec::new());
        }
        out[index[r] as usize].push(f);
    }
    out
}

/// A shell's sums over its outward triangles, relative to the reference point.
fn measure(faces: Vec<(u32, bool)>, all: &Faces) -> Shell {
    let mut s = Shell {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
        ..Shell::default()
    };
    for &(k, flipped) in &faces {
        let t = all.tri[k as usize];
        let (a, b, d) = if flipped {
            (t[0], t[2], t[1])
        } else {
            (t[0], t[1], t[2])
        };
        let det = dot(a, cross(b, d)) / 6.0;
        s.volume += det;
        for c in 0..3 {
            s.moment[c] += det * (a[c] + b[c] + d[c]) / 4.0;
            for p in [a, b, d] {
                s.lo[c] = s.lo[c].min(p[c]);
                s.hi[c] = s.hi[c].max(p[c]);
            }
        }
        let area = triangle_area(t);
        s.area += area;
        if all.on_box[k as usize] {
            s.border_area += area;
        }
    }
    s.faces = faces;
    s
}

/// Rays along +x through the faces of a set of shells: the triangles indexed by the cells
/// of a grid over their projection onto the (y, z) plane.
struct RayIndex {
    lo: [f64; 2],
    cell: [f64; 2],
    n: [usize; 2],
    /// Per cell `start[c]..start[c + 1]` into `items`.
    start: Vec<u32>,
    /// `(face, shell)`.
    items: Vec<(u32, u32)>,
}

impl RayIndex {
    /// Indexes the faces of `shells[i]` for every `i` in `which`.
    fn new(shells: &[Shell], which: &[usize], all: &Faces) -> RayIndex {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut count = 0usize;
        for &i in which {
            let s = &shells[i];
            for c in 0..2 {
                lo[c] = lo[c].min(s.lo[c + 1]);
                hi[c] = hi[c].max(s.hi[c + 1]);
            }
            count += s.faces.len();
        }
        // About two faces per cell, at most 2048 cells a side.
        let side = ((count as f64 / 2.0).sqrt().ceil() as usize).clamp(1, 2048);
        let n = [side; 2];
        let cell: [f64; 2] = std::array::from_fn(|c| ((hi[c] - lo[c]) / side as f64).max(1e-12));
        let cell_of = |v: f64, c: usize| -> usize {
            (((v - lo[c]) / cell[c]).floor().max(0.0) as usize).min(n[c] - 1)
        };
        let mut pairs: Vec<(u32, u32, u32)> = Vec::new();
        for &i in which {
            for &(k, _) in &shells[i].faces {
                let t = all.tri[k as usize];
                let (mut a, mut b) = ([usize::MAX; 2], [0usize; 2]);
                for p in t {
                    for c in 0..2 {
                        let q = cell_of(p[c + 1], c);
                        a[c] = a[c].min(q);
                        b[c] = b[c].max(q);
                    }
                }
                for z in a[1]..=b[1] {
                    for y in a[0]..=b[0] {
                        pairs.push(((y + n[0] * z) as u32, k, i as u32));
                    }
                }
            }
        }
        pairs.sort_unstable();
        let mut start = vec![0u32; n[0] * n[1] + 1];
        for &(c, _, _) in &pairs {
            start[c as usize + 1] += 1;
        }
        for c in 0..n[0] * n[1] {
            start[c + 1] += start[c];
        }
        RayIndex {
            lo,
            cell,
            n,
            start,
            items: pairs.into_iter().map(|(_, k, i)| (k, i)).collect(),
        }
    }

    /// The shells crossed an odd number of times by the ray from `q` along +x.
    fn enclosing(&self, q: [f64; 3], all: &Faces) -> Vec<u32> {
        let cy = ((q[1] - self.lo[0]) / self.cell[0]).floor();
        let cz = ((q[2] - self.lo[1]) / self.cell[1]).floor();
        if cy < 0.0 || cz < 0.0 || cy >= self.n[0] as f64 || cz >= self.n[1] as f64 {
            return Vec::new();
        }
        let c = cy as usize + self.n[0] * cz as usize;
        let mut crossed: Vec<u32> = Vec::new();
        for &(k, shell) in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
            let t = all.tri[k as usize];
            // Signed areas of the (y, z) projection: q is inside when all three agree.
            let e = |a: [f64; 3], b: [f64; 3]| {
                (b[1] - a[1]) * (q[2] - a[2]) - (b[2] - a[2]) * (q[1] - a[1])
            };
            let w = [e(t[1], t[2]), e(t[2], t[0]), e(t[0], t[1])];
            let sum = w[0] + w[1] + w[2];
            let inside = (w.iter().all(|&x| x > 0.0) || w.iter().all(|&x| x < 0.0)) && sum != 0.0;
            if !inside {
                continue;
            }
            let x = (w[0] * t[0][0] + w[1] * t[1][0] + w[2] * t[2][0]) / sum;
            if x > q[0] {
                crossed.push(shell);
            }
        }
        crossed.sort_unstable();
        let mut odd = Vec::new();
        let mut i = 0;
        while i < crossed.len() {
            let mut j = i;
            while j < crossed.len() && crossed[j] == crossed[i] {
                j += 1;
            }
            if (j - i) % 2 == 1 {
                odd.push(crossed[i]);
            }
            i = j;
        }
        odd
    }
}

/// A point on a shell in general position: inside its largest triangle, off its centroid
/// (a centroid of a symmetric triangle can line up with the grid's other vertices).
fn probe(shell: &Shell, all: &Faces) -> [f64; 3] {
    let mut best = (0.0, 0u32);
    for &(k, _) in &shell.faces {
        let a = triangle_area(all.tri[k as usize]);
        if a > best.0 {
            best = (a, k);
        }
    }
    let t = all.tri[best.1 as usize];
    let w = [0.3141, 0.3337, 0.3522];
    std::array::from_fn(|c| w[0] * t[0][c] + w[1] * t[1][c] + w[2] * t[2][c])
}

/// Materials, interfaces and components of `mesh` (physical coordinates). Faces may carry
/// [`OUTSIDE`] (the per-material solids); without it the mesh is taken as `ctmesh extract`
/// writes its PLY, and with `bounds` its caps are found by position.
pub fn analyse(mesh: &Mesh, bounds: Option<&VolumeBox>) -> Analysis {
    let solids = mesh.front.iter().chain(&mesh.back).any(|&m| m == OUTSIDE);
    let centre = match bounds {
        Some(b) => b.centre(),
        None => {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for v in &mesh.vertices {
                for c in 0..3 {
                    lo[c] = lo[c].min(v[c] as f64);
                    hi[c] = hi[c].max(v[c] as f64);
                }
            }
            if mesh.vertices.is_empty() {
                [0.0; 3]
            } else {
                std::array::from_fn(|c| 0.5 * (lo[c] + hi[c]))
            }
        }
    };
    let tri: Vec<[[f64; 3]; 3]> = mesh
        .faces
        .par_iter()
        .map(|f| f.map(|i| sub(mesh.vertices[i as usize].map(f64::from), centre)))
        .collect();
    let on_box: Vec<bool> = (0..mesh.faces.len())
        .into_par_iter()
        .map(|k| {
            if solids {
                mesh.front[k] == OUTSIDE || mesh.back[k] == OUTSIDE
            } else {
                bounds.is_some_and(|b| {
                    let t = tri[k].map(|p| std::array::from_fn(|c| p[c] + centre[c]));
                    b.on_box(t)
                })
            }
        })
        .collect();
    let all = Faces { tri, on_box };

    let top = mesh
        .front
        .iter()
        .chain(&mesh.back)
        .copied()
        .filter(|&m| m != OUTSIDE)
        .max();
    let n = top.map_or(0, |t| t as usize + 1);
    let mut out = Analysis::default();

    // Interfaces: faces between two materials, off the box.
    let mut pair_area = std::collections::BTreeMap::<(u8, u8), f64>::new();
    for k in 0..mesh.faces.len() {
        let (f, b) = (mesh.front[k], mesh.back[k]);
        if all.on_box[k] || f == b || f == OUTSIDE || b == OUTSIDE {
            continue;
        }
        *pair_area.entry((f.min(b), f.max(b))).or_default() += triangle_area(all.tri[k]);
    }
    out.interfaces = pair_area.iter().map(|(&(a, b), &s)| (a, b, s)).collect();

    let unshift = |p: [f64; 3]| -> [f64; 3] { std::array::from_fn(|c| p[c] + centre[c]) };
    for j in 0..n as u8 {
        let faces = faces_of(mesh, j);
        let shells: Vec<Shell> = shells_of(mesh, &faces)
            .into_par_iter()
            .map(|f| measure(f, &all))
            .collect();
        let positive: Vec<usize> = (0..shells.len())
            .filter(|&i| shells[i].volume > 0.0)
            .collect();
        let negative: Vec<usize> = (0..shells.len())
            .filter(|&i| shells[i].volume <= 0.0)
            .collect();
        // Each cavity to the smallest positive shell enclosing it.
        let mut owner: Vec<Option<usize>> = vec![None; shells.len()];
        if !negative.is_empty() && !positive.is_empty() {
            let index = RayIndex::new(&shells, &positive, &all);
            let found: Vec<Option<usize>> = negative
                .par_iter()
                .map(|&i| {
                    let q = probe(&shells[i], &all);
                    index
                        .enclosing(q, &all)
                        .into_iter()
                        .map(|s| s as usize)
                        .filter(|&s| shells[s].volume > 0.0)
                        .min_by(|&a, &b| {
                            shells[a]
                                .volume
                                .total_cmp(&shells[b].volume)
                                .then(a.cmp(&b))
                        })
                })
                .collect();
            for (&i, o) in negative.iter().zip(found) {
                owner[i] = o;
            }
        }
        let mut comps: Vec<Component> = Vec::new();
        let mut slot = vec![usize::MAX; shells.len()];
        for &i in &positive {
            let s = &shells[i];
            slot[i] = comps.len();
            comps.push(Component {
                material: j,
                volume: s.volume,
                area: s.area,
                border_area: s.border_area,
                bbox_min: unshift(s.lo),
                bbox_max: unshift(s.hi),
                centroid: s.moment,
                cavities: 0,
                touches_border: None,
                outside: false,
            });
        }
        let mut orphans: Vec<usize> = Vec::new();
        for &i in &negative {
            let s = &shells[i];
            match owner[i] {
                Some(p) => {
                    let c = &mut comps[slot[p]];
                    c.volume += s.volume;
                    c.area += s.area;
                    c.border_area += s.border_area;
                    for a in 0..3 {
                        c.centroid[a] += s.moment[a];
                    }
                    c.cavities += 1;
                }
                None => orphans.push(i),
            }
        }
        let mut totals = MaterialTotals {
            material: j,
            ..MaterialTotals::default()
        };
        if !orphans.is_empty() {
            let (v, a, ba): (f64, f64, f64) = orphans.iter().fold((0.0, 0.0, 0.0), |acc, &i| {
                (
                    acc.0 + shells[i].volume,
                    acc.1 + shells[i].area,
                    acc.2 + shells[i].border_area,
                )
            });
            match bounds {
                Some(b) if j == 0 && !solids => {
                    // The outside of the box, less what the orphans enclose; the box's faces
                    // less the caps (which the orphans hold) are its border.
                    let bv = b.volume();
                    let border = (b.area() - ba).max(0.0);
                    let bc = sub(b.centre(), centre);
                    let m: [f64; 3] = std::array::from_fn(|c| {
                        bv * bc[c] + orphans.iter().map(|&i| shells[i].moment[c]).sum::<f64>()
                    });
                    comps.push(Component {
                        material: j,
                        volume: bv + v,
                        area: a - ba + border,
                        border_area: border,
                        bbox_min: b.min(),
                        bbox_max: b.max(),
                        centroid: m,
                        cavities: orphans.len(),
                        touches_border: Some(border > 0.0),
                        outside: true,
                    });
                }
                _ if j == 0 && !solids => {
                    // Without the box the outside's volume is not known.
                    totals.interface_area += a;
                    totals.area += a;
                    out.warnings.push(format!(
                        "material 0 surrounds the volume: without the volume's box its volume and its component joined to the outside ({} surfaces, area {:.6}) are not known",
                        orphans.len(),
                        a
                    ));
                }
                _ => out.warnings.push(format!(
                    "material {j}: {} closed surfaces (volume {v:.6}, area {a:.6}) enclose no solid of it: the mesh is not a closed multi-material mesh",
                    orphans.len()
                )),
            }
        }
        let unknown_outside = j == 0 && !solids && bounds.is_none() && !orphans.is_empty();
        for c in &mut comps {
            let v = c.volume;
            c.centroid = if v != 0.0 {
                unshift(c.centroid.map(|m| m / v))
            } else {
                unshift([0.0; 3])
            };
            c.touches_border = bounds.map(|_| c.border_area > 0.0);
        }
        let volume: f64 = comps.iter().map(|c| c.volume).sum();
        let area: f64 = comps.iter().map(|c| c.area).sum();
        let border: f64 = comps.iter().map(|c| c.border_area).sum();
        totals.volume = if unknown_outside { None } else { Some(volume) };
        totals.area += area;
        totals.interface_area += area - border;
        totals.border_area = bounds.map(|_| border);
        totals.components = comps.len();
        out.materials.push(totals);
        out.components.extend(comps);
    }
    out.components.sort_by(|a, b| {
        b.volume
            .total_cmp(&a.volume)
            .then(a.material.cmp(&b.material))
            .then(a.centroid[2].total_cmp(&b.centroid[2]))
            .then(a.centroid[1].total_cmp(&b.centroid[1]))
            .then(a.centroid[0].total_cmp(&b.centroid[0]))
    });
    out
}

/// The interface mesh of the per-material solids, as `ctmesh extract` writes its PLY: the
/// box closure's faces (material 0 against [`OUTSIDE`]) dropped and [`OUTSIDE`] on the caps
/// named material 0 again, the vertices only the closure used dropped.
pub fn interface_mesh(solids: &Mesh) -> Mesh {
    let mut m = Mesh::default();
    for k in 0..solids.faces.len() {
        let (f, b) = (solids.front[k], solids.back[k]);
        if (f == OUTSIDE && b == 0) || (b == OUTSIDE && f == 0) {
            continue;
        }
        let name = |x: u8| if x == OUTSIDE { 0 } else { x };
        m.faces.push(solids.faces[k]);
        m.front.push(name(f));
        m.back.push(name(b));
    }
    // The interface vertices come first and every one is used; those of the closure alone
    // come after them.
    let used = m
        .faces
        .iter()
        .flatten()
        .max()
        .map_or(0, |&i| i as usize + 1);
    m.vertices = solids.vertices[..used].to_vec();
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 12 triangles of the box `[lo, hi]`, wound outward.
    fn cube(mesh: &mut Mesh, lo: [f32; 3], hi: [f32; 3], inside: u8, outside: u8) {
        let base = mesh.vertices.len() as u32;
        for i in 0..8 {
            mesh.vertices.push([
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]);
        }
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        for q in quads {
            for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                mesh.faces.push(t.map(|v| v + base));
                mesh.front.push(outside);
                mesh.back.push(inside);
            }
        }
    }

    #[test]
    fn a_cube_with_a_cavity_is_one_component_of_its_volume_less_the_cavity() {
        // Material 1: [0,10]³; material 2: [2,4]³ inside it; material 3: [6,9]×[6,9]×[6,9]
        // inside it; material 0 outside.
        let mut m = Mesh::default();
        cube(&mut m, [0.0; 3], [10.0; 3], 1, 0);
        cube(&mut m, [2.0; 3], [4.0; 3], 2, 1);
        cube(&mut m, [6.0; 3], [9.0; 3], 3, 1);
        let a = analyse(&m, None);
        let c1: Vec<&Component> = a.components.iter().filter(|c| c.material == 1).collect();
        assert_eq!(c1.len(), 1);
        assert!((c1[0].volume - (1000.0 - 8.0 - 27.0)).abs() < 1e-9);
        assert!((c1[0].area - (600.0 + 24.0 + 54.0)).abs() < 1e-9);
        assert_eq!(c1[0].cavities, 2);
        assert_eq!(c1[0].bbox_max, [10.0; 3]);
        assert!((a.materials[2].volume.unwrap() - 8.0).abs() < 1e-9);
        assert_eq!(a.components[0].material, 1, "largest first");
        // The centroid of the cube less its cavities.
        let cx = (1000.0 * 5.0 - 8.0 * 3.0 - 27.0 * 7.5) / 965.0;
        assert!(
            (c1[0].centroid[0] - cx).abs() < 1e-9,
            "{:?}",
            c1[0].centroid
        );
        // Without the box the surrounding material's volume is not known, nor the border.
        assert_eq!(a.materials[0].volume, None);
        assert_eq!(c1[0].touches_border, None);
        assert_eq!(
            a.interfaces,
            vec![(0, 1, 600.0), (1, 2, 24.0), (1, 3, 54.0)]
        );
        let s = c1[0].sphericity().unwrap();
        assert!(s > 0.0 && s < 1.0);
    }

    #[test]
    fn a_cavity_goes_to_the_smallest_solid_around_it() {
        // Nested: 1 in [0,20]³ holding 0 in [2,18]³ holding 1 in [4,16]³ holding 2 in [6,8]³.
        let mut m = Mesh::default();
        cube(&mut m, [0.0; 3], [20.0; 3], 1, 0);
        cube(&mut m, [2.0; 3], [18.0; 3], 0, 1);
        cube(&mut m, [4.0; 3], [16.0; 3], 1, 0);
        cube(&mut m, [6.0; 3], [8.0; 3], 2, 1);
        let a = analyse(&m, None);
        let mut v1: Vec<f64> = a
            .components
            .iter()
            .filter(|c| c.material == 1)
            .map(|c| c.volume)
            .collect();
        v1.sort_by(f64::total_cmp);
        assert_eq!(v1.len(), 2);
        assert!((v1[0] - (1728.0 - 8.0)).abs() < 1e-9 && (v1[1] - (8000.0 - 4096.0)).abs() < 1e-9);
        // The pocket of material 0 is a component of it (with its island as cavity).
        let pocket: Vec<&Component> = a
            .components
            .iter()
            .filter(|c| c.material == 0 && !c.outside)
            .collect();
        assert_eq!(pocket.len(), 1);
        assert!((pocket[0].volume - (4096.0 - 1728.0)).abs() < 1e-9);
        assert_eq!(pocket[0].cavities, 1);
    }

    #[test]
    fn the_box_gives_the_outside_its_volume_and_caps_their_border() {
        // A volume of 10³ voxels, spacing 1: the box is [-0.5, 9.5]³. Material 1 fills
        // [-0.5, 9.5]×[-0.5, 9.5]×[-0.5, 3], its caps on five box faces.
        let b = VolumeBox {
            dims: [10; 3],
            origin: [0.0; 3],
            spacing: [1.0; 3],
        };
        let mut m = Mesh::default();
        cube(&mut m, [-0.5; 3], [9.5, 9.5, 3.0], 1, 0);
        let a = analyse(&m, Some(&b));
        let slab = 10.0 * 10.0 * 3.5;
        assert!((a.materials[1].volume.unwrap() - slab).abs() < 1e-9);
        assert!((a.materials[0].volume.unwrap() - (1000.0 - slab)).abs() < 1e-9);
        assert_eq!(a.interfaces, vec![(0, 1, 100.0)]);
        let c1 = a.components.iter().find(|c| c.material == 1).unwrap();
        assert_eq!(c1.touches_border, Some(true));
        assert!((c1.border_area - (100.0 + 4.0 * 35.0)).abs() < 1e-9);
        let c0 = a.components.iter().find(|c| c.material == 0).unwrap();
        assert!(c0.outside && c0.touches_border == Some(true));
        assert!((c0.border_area - (600.0 - 240.0)).abs() < 1e-9);
        assert!((c0.area - (c0.border_area + 100.0)).abs() < 1e-9);
        assert!((c0.centroid[2] - (3.0 + 9.5) / 2.0).abs() < 1e-9);
        // A part inside does not touch it.
        let mut m = Mesh::default();
        cube(&mut m, [2.0; 3], [4.0; 3], 1, 0);
        let a = analyse(&m, Some(&b));
        assert_eq!(a.components[1].touches_border, Some(false));
        assert_eq!(a.components[0].touches_border, Some(true));
    }

    #[test]
    fn caps_are_told_by_position() {
        let b = VolumeBox {
            dims: [10; 3],
            origin: [0.0; 3],
            spacing: [1.0; 3],
        };
        assert!(b.on_box([[-0.5, 1.0, 1.0], [-0.6, 2.0, 1.0], [-0.4, 1.0, 2.0]]));
        // Two vertices beyond, one inside: an interface face near the box.
        assert!(!b.on_box([[-0.5, 1.0, 1.0], [-0.5, 2.0, 1.0], [0.4, 1.0, 2.0]]));
        // Beyond on different axes (an edge of the box): no.
        assert!(!b.on_box([[-0.5, 1.0, 1.0], [1.0, -0.5, 1.0], [-0.5, -0.5, 2.0]]));
        assert!(b.on_box([[9.5, 1.0, 1.0], [9.2, 2.0, 1.0], [9.4, 1.0, 2.0]]));
        assert_eq!(b.volume(), 1000.0);
        assert_eq!(b.min(), [-0.5; 3]);
    }
}
