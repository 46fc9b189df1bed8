//! Multi-material dual contouring (METHOD.md Step 3) end to end through the library: analytic
//! fields against their truth, random and exhaustive label configurations against the
//! independent checker, brick-size invariance of the merged mesh, and the writers read back.

use std::collections::HashMap;
use std::path::Path;

use ctmesh::grid::{BrickGrid, Extent, global_index};
use ctmesh::mesh::{
    Frame, Mesh, MeshPiece, OUTSIDE, PlyFormat, check, check_surface, merge, solids, write_obj,
    write_ply, write_ply_to, write_stl,
};
use ctmesh::stage::contour::{
    ContourParams, ContourScratch, ContourStats, ImplicitField, LABEL_HALO, LabelBrick, Outside,
    contour_brick, label_extent,
};

// ---------------------------------------------------------------------------------------
// Fields and volumes

/// An analytic field: `f(j, x)` and its gradient, sampled at grid points for `value`.
struct Analytic {
    materials: u8,
    f: Box<dyn Fn(u8, [f64; 3]) -> f64>,
    g: Box<dyn Fn(u8, [f64; 3]) -> [f64; 3]>,
}

impl ImplicitField for Analytic {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        (j < self.materials).then(|| (self.f)(j, p.map(|v| v as f64)) as f32)
    }
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        (j < self.materials).then(|| (self.g)(j, x))
    }
}

/// A field given by its grid values; the gradient is that of the trilinear interpolation.
struct GridField {
    dims: [u64; 3],
    values: Vec<Vec<f32>>,
}

impl ImplicitField for GridField {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        let v = self.values.get(j as usize)?;
        Extent::from_dims(self.dims)
            .contains(p)
            .then(|| v[global_index(self.dims, p) as usize])
    }
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        let v = self.values.get(j as usize)?;
        let hi: [i64; 3] = std::array::from_fn(|a| self.dims[a] as i64 - 1);
        let c: [i64; 3] =
            std::array::from_fn(|a| (x[a].floor() as i64).clamp(0, (hi[a] - 1).max(0)));
        let t: [f64; 3] = std::array::from_fn(|a| (x[a] - c[a] as f64).clamp(0.0, 1.0));
        // An axis of one point is flat (both "corners" are the same point).
        let at = |d: [i64; 3]| {
            let q: [i64; 3] = std::array::from_fn(|a| (c[a] + d[a]).min(hi[a]));
            v[global_index(self.dims, q) as usize] as f64
        };
        let mut g = [0.0; 3];
        for k in 0..8 {
            let d = [k & 1, (k >> 1) & 1, k >> 2];
            let val = at(d);
            for a in 0..3 {
                let mut w = if d[a] == 1 { 1.0 } else { -1.0 };
                for b in 0..3 {
                    if b != a {
                        w *= if d[b] == 1 { t[b] } else { 1.0 - t[b] };
                    }
                }
                g[a] += w * val;
            }
        }
        Some(g)
    }
}

/// Labels = argmax of the field's values (ties to the lower material).
fn argmax_labels(dims: [u64; 3], field: &dyn ImplicitField, materials: u8) -> Vec<u8> {
    Extent::from_dims(dims)
        .points()
        .map(|p| {
            let mut best = (f32::NEG_INFINITY, 0u8);
            for j in 0..materials {
                let v = field.value(j, p).unwrap();
                if v > best.0 {
                    best = (v, j);
                }
            }
            best.1
        })
        .collect()
}

/// Contours the whole volume brick by brick (brick order) and returns the pieces.
fn pieces(
    dims: [u64; 3],
    labels: &[u8],
    field: &dyn ImplicitField,
    params: &ContourParams,
    core: [u64; 3],
) -> (Vec<MeshPiece>, ContourStats) {
    let grid = BrickGrid::new(dims, core, [LABEL_HALO; 3]);
    let mut scratch = ContourScratch::default();
    let mut stats = ContourStats::default();
    let mut out = Vec::new();
    for b in grid.bricks() {
        let (piece, s) = brick_piece(dims, labels, field, params, &b.core, &mut scratch);
        stats += s;
        out.push(piece);
    }
    (out, stats)
}

fn brick_piece(
    dims: [u64; 3],
    labels: &[u8],
    field: &dyn ImplicitField,
    params: &ContourParams,
    core: &Extent,
    scratch: &mut ContourScratch,
) -> (MeshPiece, ContourStats) {
    let ext = label_extent(core).intersect(&Extent::from_dims(dims));
    let lb = LabelBrick {
        extent: ext,
        labels: ext
            .points()
            .map(|p| labels[global_index(dims, p) as usize])
            .collect(),
    };
    let o = contour_brick(core, dims, &lb, field, params, scratch).unwrap();
    (o.piece, o.stats)
}

fn mesh_of(
    dims: [u64; 3],
    labels: &[u8],
    field: &dyn ImplicitField,
    params: &ContourParams,
) -> (Mesh, ContourStats) {
    let (p, s) = pieces(dims, labels, field, params, dims);
    (merge(p, &Frame::voxel()).unwrap(), s)
}

/// The default parameters with the box closure, for the solids.
const CLOSED: ContourParams = ContourParams {
    svd_threshold: 0.1,
    outside: Outside::Label(0),
    closure: true,
};

fn assert_valid(mesh: &Mesh, what: &str) {
    let c = check(mesh);
    let p = c.problems();
    assert!(p.is_empty(), "{what}: {p:?}");
}

/// The solids of `pieces` (box closure included, outside labelled [`OUTSIDE`]): every
/// material's faces and the outside's are closed, edge-manifold and oriented (the checker
/// sees the outside as one more material: the whole box), every material present encloses a
/// positive volume, and the materials' volumes add up to the volume the box surface
/// encloses. Returns the solids.
fn assert_solids(pieces: Vec<MeshPiece>, frame: &Frame, materials: u8, what: &str) -> Mesh {
    let s = solids(pieces, frame).unwrap();
    let c = check(&s);
    let p = c.problems();
    assert!(p.is_empty(), "{what}: solids: {p:?}\n{}", zero_area(&s));
    let total: f64 = (0..materials)
        .filter(|&j| c.material(j).is_some())
        .map(|j| {
            let v = enclosed_volume(&s, j);
            assert!(v > 0.0, "{what}: material {j} encloses {v}");
            v
        })
        .sum();
    let outside = -enclosed_volume(&s, OUTSIDE);
    assert!(
        (total - outside).abs() <= 1e-6 * outside.abs().max(1.0),
        "{what}: the materials enclose {total}, the box {outside}"
    );
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = norm(v);
    v.map(|x| x / l)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Signed volume enclosed by material `j`'s outward faces (divergence theorem).
fn enclosed_volume(mesh: &Mesh, j: u8) -> f64 {
    mesh.outward_faces(j)
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].map(f64::from));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

/// Vertices used by faces between `a` and `b` whose cells lie inside the volume (so not on
/// the caps of the virtual layer).
fn interface_vertices(mesh: &Mesh, dims: [u64; 3], a: u8, b: u8) -> Vec<[f64; 3]> {
    let mut used = vec![false; mesh.vertices.len()];
    for (i, f) in mesh.faces.iter().enumerate() {
        let (x, y) = (mesh.front[i], mesh.back[i]);
        if (x, y) == (a, b) || (x, y) == (b, a) {
            for &v in f {
                used[v as usize] = true;
            }
        }
    }
    mesh.vertices
        .iter()
        .zip(used)
        .filter(|(_, u)| *u)
        .map(|(v, _)| v.map(f64::from))
        .filter(|v| (0..3).all(|k| v[k] > 0.0 && v[k] < (dims[k] - 1) as f64))
        .collect()
}

fn sphere_field(c: [f64; 3], r: f64) -> Analytic {
    Analytic {
        materials: 2,
        f: Box::new(move |j, x| {
            let s = r - norm(sub(x, c));
            if j == 1 { s } else { -s }
        }),
        g: Box::new(move |j, x| {
            let n = unit(sub(x, c)).map(|v| -v);
            if j == 1 { n } else { n.map(|v| -v) }
        }),
    }
}

fn plane_field(n: [f64; 3], x0: [f64; 3]) -> Analytic {
    let n = unit(n);
    Analytic {
        materials: 2,
        f: Box::new(move |j, x| {
            let d = dot(n, sub(x, x0));
            if j == 1 { d } else { -d }
        }),
        g: Box::new(move |j, _| if j == 1 { n } else { n.map(|v| -v) }),
    }
}

// ---------------------------------------------------------------------------------------
// Analytic fields

#[test]
fn sphere_is_closed_and_within_a_small_fraction_of_a_voxel() {
    let dims = [30, 31, 29];
    let (c, r) = ([14.3, 15.1, 14.6], 10.2);
    let field = sphere_field(c, r);
    let labels = argmax_labels(dims, &field, 2);
    let (mesh, stats) = mesh_of(dims, &labels, &field, &ContourParams::default());
    assert_valid(&mesh, "sphere");
    let m1 = check(&mesh).material(1).cloned().unwrap();
    assert_eq!(
        (m1.components, m1.euler, m1.non_manifold_vertices),
        (1, 2, 0)
    );
    let d: Vec<f64> = mesh
        .vertices
        .iter()
        .map(|v| (norm(sub(v.map(f64::from), c)) - r).abs())
        .collect();
    let (med, max) = (median(d.clone()), d.iter().cloned().fold(0.0, f64::max));
    println!(
        "sphere R={r}: {} vertices, median |d| {med:.2e} voxel, max {max:.2e}",
        d.len()
    );
    assert!(med <= 0.07 && max < 0.5, "median {med}, max {max}");
    let vol = enclosed_volume(&mesh, 1);
    let truth = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!((vol / truth - 1.0).abs() < 0.01, "volume {vol} vs {truth}");
    assert_eq!(stats.midpoint_fallbacks + stats.normal_fallbacks, 0);
    assert_eq!(stats.cap_crossings, 0);
}

#[test]
fn tilted_plane_is_exact_and_its_caps_close_the_material() {
    let dims = [24, 20, 22];
    let (n, x0) = ([0.31, -0.52, 0.79], [11.7, 9.2, 10.4]);
    let field = plane_field(n, x0);
    let labels = argmax_labels(dims, &field, 2);
    let (mesh, stats) = mesh_of(dims, &labels, &field, &ContourParams::default());
    assert_valid(&mesh, "plane");
    // Material 1 is a box cut by the plane, closed by caps half a voxel outside the volume.
    let m1 = check(&mesh).material(1).cloned().unwrap();
    assert_eq!((m1.components, m1.euler), (1, 2));
    assert!(stats.cap_crossings > 0);
    let nu = unit(n);
    let d: Vec<f64> = interface_vertices(&mesh, dims, 0, 1)
        .iter()
        .map(|v| dot(nu, sub(*v, x0)).abs())
        .collect();
    let med = median(d.clone());
    let max = d.iter().cloned().fold(0.0, f64::max);
    println!(
        "plane: {} interior vertices, median |d| {med:.2e} voxel, max {max:.2e}",
        d.len()
    );
    assert!(med <= 0.03 && max < 1e-3, "median {med}, max {max}");
}

#[test]
fn three_materials_meet_in_closed_surfaces_with_triple_junctions() {
    // A sphere (materials 1 above the plane, 2 below) in material 0.
    let dims = [26, 26, 26];
    let (c, r) = ([12.6, 12.2, 12.9], 9.3);
    let (n, x0) = (unit([0.2, 0.45, -0.87]), [12.1, 12.5, 12.4]);
    let field = Analytic {
        materials: 3,
        f: Box::new(move |j, x| {
            let s = r - norm(sub(x, c));
            let d = dot(n, sub(x, x0));
            match j {
                0 => -s,
                1 => s.min(d),
                _ => s.min(-d),
            }
        }),
        g: Box::new(move |j, x| {
            let s = r - norm(sub(x, c));
            let d = dot(n, sub(x, x0));
            let gs = unit(sub(x, c)).map(|v| -v);
            match j {
                0 => gs.map(|v| -v),
                1 => {
                    if s < d {
                        gs
                    } else {
                        n
                    }
                }
                _ => {
                    if s < -d {
                        gs
                    } else {
                        n.map(|v| -v)
                    }
                }
            }
        }),
    };
    let labels = argmax_labels(dims, &field, 3);
    let (mesh, _) = mesh_of(dims, &labels, &field, &ContourParams::default());
    assert_valid(&mesh, "three materials");
    let ck = check(&mesh);
    for j in 0..3 {
        let s = ck.material(j).unwrap();
        assert_eq!((s.components, s.euler), (1, 2), "material {j}: {s:?}");
    }
    // All three interfaces exist, and some mesh edges carry three faces (the junction).
    let mut pairs = std::collections::BTreeSet::new();
    for i in 0..mesh.faces.len() {
        pairs.insert((
            mesh.back[i].min(mesh.front[i]),
            mesh.back[i].max(mesh.front[i]),
        ));
    }
    assert_eq!(
        pairs.into_iter().collect::<Vec<_>>(),
        vec![(0, 1), (0, 2), (1, 2)]
    );
    let mut uses: HashMap<(u32, u32), u32> = HashMap::new();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let triple = uses.values().filter(|&&u| u == 3).count();
    assert!(triple > 20, "{triple} junction edges");
    assert!(uses.values().all(|&u| u == 2 || u == 3));
    // The 1|2 interface away from the sphere lies on the plane.
    let d: Vec<f64> = interface_vertices(&mesh, dims, 1, 2)
        .iter()
        .filter(|v| norm(sub(**v, c)) < r - 2.0)
        .map(|v| dot(n, sub(*v, x0)).abs())
        .collect();
    let med = median(d);
    println!("three materials: plane part median |d| {med:.2e}, {triple} junction edges");
    assert!(med < 1e-3);
}

#[test]
fn two_touching_spheres_stay_manifold_at_the_contact() {
    // Same material: the zero set pinches at the contact point, placed at a cell centre and
    // at a grid point. Different materials: a triple point with the surrounding material.
    for (contact, same) in [
        ([12.5, 12.5, 12.5], true),
        ([12.0, 12.0, 12.0], true),
        ([12.5, 12.0, 12.3], false),
    ] {
        let r = 6.0;
        let dir = unit([1.0, 1.0, 0.0]);
        let c1: [f64; 3] = std::array::from_fn(|a| contact[a] - r * dir[a]);
        let c2: [f64; 3] = std::array::from_fn(|a| contact[a] + r * dir[a]);
        let field = Analytic {
            materials: if same { 2 } else { 3 },
            f: Box::new(move |j, x| {
                let (s1, s2) = (r - norm(sub(x, c1)), r - norm(sub(x, c2)));
                match (j, same) {
                    (0, _) => -s1.max(s2),
                    (1, true) => s1.max(s2),
                    (1, false) => s1.min(-s2),
                    _ => s2.min(-s1),
                }
            }),
            g: Box::new(move |j, x| {
                let (s1, s2) = (r - norm(sub(x, c1)), r - norm(sub(x, c2)));
                let g1 = unit(sub(x, c1)).map(|v| -v);
                let g2 = unit(sub(x, c2)).map(|v| -v);
                let neg = |g: [f64; 3]| g.map(|v| -v);
                match (j, same) {
                    (0, _) => neg(if s1 > s2 { g1 } else { g2 }),
                    (1, true) => {
                        if s1 > s2 {
                            g1
                        } else {
                            g2
                        }
                    }
                    (1, false) => {
                        if s1 < -s2 {
                            g1
                        } else {
                            neg(g2)
                        }
                    }
                    _ => {
                        if s2 < -s1 {
                            g2
                        } else {
                            neg(g1)
                        }
                    }
                }
            }),
        };
        let dims = [26, 26, 26];
        let m = field.materials;
        let labels = argmax_labels(dims, &field, m);
        let (mesh, _) = mesh_of(dims, &labels, &field, &ContourParams::default());
        assert_valid(&mesh, &format!("touching spheres at {contact:?}"));
        let ck = check(&mesh);
        let s1 = ck.material(1).unwrap();
        println!(
            "touching spheres at {contact:?} (same material: {same}): material 1 has {} \
             component(s), euler {}, {} pinched vertices",
            s1.components, s1.euler, s1.non_manifold_vertices
        );
    }
}

#[test]
fn one_voxel_thick_plate_is_closed_and_manifold() {
    let dims = [28, 26, 24];
    let n = unit([0.37, 0.61, 0.7]);
    let x0 = [13.2, 12.9, 11.6];
    for half in [0.5, 0.35] {
        let field = Analytic {
            materials: 2,
            f: Box::new(move |j, x| {
                let s = half - dot(n, sub(x, x0)).abs();
                if j == 1 { s } else { -s }
            }),
            g: Box::new(move |j, x| {
                let d = dot(n, sub(x, x0));
                let g = if d > 0.0 { n.map(|v| -v) } else { n };
                if j == 1 { g } else { g.map(|v| -v) }
            }),
        };
        let labels = argmax_labels(dims, &field, 2);
        let (mesh, stats) = mesh_of(dims, &labels, &field, &ContourParams::default());
        assert_valid(&mesh, &format!("plate of thickness {}", 2.0 * half));
        let s = check(&mesh).material(1).cloned().unwrap();
        println!(
            "plate thickness {}: {} faces, {} components, euler {}, {} face vertices, {} \
             pinched vertices",
            2.0 * half,
            s.faces,
            s.components,
            s.euler,
            stats.face_vertices,
            s.non_manifold_vertices
        );
    }
}

// ---------------------------------------------------------------------------------------
// Random and exhaustive label configurations

/// splitmix64.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Field values consistent with `labels`: ±0.5, or random magnitudes of the right sign.
fn field_for(dims: [u64; 3], labels: &[u8], materials: u8, rng: Option<&mut Rng>) -> GridField {
    let mut rng = rng;
    let values = (0..materials)
        .map(|j| {
            labels
                .iter()
                .map(|&l| {
                    let m = match rng.as_mut() {
                        Some(r) => 0.02 + r.unit() as f32,
                        None => 0.5,
                    };
                    if l == j { m } else { -m }
                })
                .collect()
        })
        .collect();
    GridField { dims, values }
}

/// The zero-area faces of a mesh, with their positions (for failure messages).
fn zero_area(mesh: &Mesh) -> String {
    let mut out = String::new();
    for (i, f) in mesh.faces.iter().enumerate() {
        let [a, b, c] = f.map(|v| mesh.vertices[v as usize].map(f64::from));
        let (d1, d2) = (sub(b, a), sub(c, a));
        let n = [
            d1[1] * d2[2] - d1[2] * d2[1],
            d1[2] * d2[0] - d1[0] * d2[2],
            d1[0] * d2[1] - d1[1] * d2[0],
        ];
        if n == [0.0; 3] {
            out += &format!("zero-area face {i} {f:?}: {a:?} {b:?} {c:?}\n");
        }
    }
    out
}

/// Contours `labels` (random or ±0.5 values, random outside rule unless given) and asserts
/// the checker finds nothing.
fn check_labels(
    dims: [u64; 3],
    labels: &[u8],
    materials: u8,
    rng: &mut Rng,
    what: &str,
    outside: Option<Outside>,
) -> (Mesh, ContourStats) {
    let random_values = rng.below(2) == 0;
    let field = field_for(dims, labels, materials, random_values.then_some(&mut *rng));
    let outside = outside.unwrap_or_else(|| {
        if rng.below(4) == 0 {
            Outside::Open
        } else {
            Outside::Label(rng.below(materials as u64) as u8)
        }
    });
    let params = ContourParams {
        outside,
        closure: true,
        ..ContourParams::default()
    };
    // Open mode closes only what does not touch the volume boundary: pad with one label.
    let (dims, labels, field) = if outside == Outside::Open {
        let pd = dims.map(|d| d + 2);
        let pad = rng.below(materials as u64) as u8;
        let mut pl = vec![pad; (pd[0] * pd[1] * pd[2]) as usize];
        for p in Extent::from_dims(dims).points() {
            pl[global_index(pd, [p[0] + 1, p[1] + 1, p[2] + 1]) as usize] =
                labels[global_index(dims, p) as usize];
        }
        let f = field_for(pd, &pl, materials, random_values.then_some(&mut *rng));
        (pd, pl, f)
    } else {
        (dims, labels.to_vec(), field)
    };
    let (mesh, stats) = mesh_of(dims, &labels, &field, &params);
    let c = check(&mesh);
    let p = c.problems();
    assert!(
        p.is_empty(),
        "{what} (dims {dims:?}, {outside:?}): {p:?}\n{}labels {labels:?}",
        zero_area(&mesh)
    );
    if outside != Outside::Open {
        let (p, _) = pieces(dims, &labels, &field, &params, dims);
        let what = format!("{what} (dims {dims:?}, {outside:?}), labels {labels:?}");
        assert_solids(p, &Frame::voxel(), materials, &what);
    }
    assert_eq!(stats.open_edges, 0, "{what}");
    assert_eq!(stats.midpoint_fallbacks + stats.inconsistent_crossings, 0);
    (mesh, stats)
}

#[test]
fn random_label_volumes_are_closed_manifold_and_oriented_per_material() {
    let mut rng = Rng(0x5eed_c0ff_ee00_0001);
    let mut face_vertices = 0;
    let mut pinched = 0;
    // Sized for a debug build; CTMESH_RANDOM_VOLUMES / CTMESH_RANDOM_MAX_DIM scale it up
    // (e.g. 50000 volumes up to 12³ in a release build).
    let env = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let n = env("CTMESH_RANDOM_VOLUMES", 500);
    let max_dim = env("CTMESH_RANDOM_MAX_DIM", 7).max(3);
    for i in 0..n {
        let materials = 2 + rng.below(3) as u8;
        let dims: [u64; 3] = std::array::from_fn(|_| 3 + rng.below(max_dim - 2));
        let len = (dims[0] * dims[1] * dims[2]) as usize;
        // Uniform noise, or biased towards one label (thin features, isolated voxels).
        let bias = rng.below(3);
        let labels: Vec<u8> = (0..len)
            .map(|_| match bias {
                0 => rng.below(materials as u64) as u8,
                1 => {
                    if rng.below(4) == 0 {
                        1 + rng.below(materials as u64 - 1) as u8
                    } else {
                        0
                    }
                }
                _ => {
                    if rng.below(5) < 3 {
                        rng.below(2) as u8
                    } else {
                        rng.below(materials as u64) as u8
                    }
                }
            })
            .collect();
        let what = format!("volume {i}");
        let (mesh, stats) = check_labels(dims, &labels, materials, &mut rng, &what, None);
        let c = check(&mesh);
        if c.materials
            .iter()
            .any(|m| m.surface.non_manifold_vertices > 0)
        {
            pinched += 1;
            // Two materials: every patch is one disk, so no vertex may be pinched. Pinches
            // come only from junctions of three or more materials.
            assert!(
                materials > 2,
                "{what}: a two-material mesh has a pinched vertex"
            );
        }
        face_vertices += stats.face_vertices;
    }
    println!("{n} random volumes: {pinched} with pinched vertices, {face_vertices} face vertices");
    // The test must reach the configurations that need face vertices.
    assert!(face_vertices > 0);
}

#[test]
fn random_smooth_multi_material_volumes_are_closed_manifold() {
    // Argmax of a few random blobs per material: realistic junction curves and points.
    let mut rng = Rng(0xb10b_5000_0000_0007);
    let (mut pinched, mut vertices) = (0, 0);
    for i in 0..60 {
        let materials = 3 + rng.below(3) as u8;
        let dims = [12, 11, 10];
        let blobs: Vec<(u8, [f64; 3], f64)> = (0..12)
            .map(|k| {
                (
                    (k % materials as usize) as u8,
                    std::array::from_fn(|a| rng.unit() * dims[a] as f64),
                    1.5 + 3.0 * rng.unit(),
                )
            })
            .collect();
        let values: Vec<Vec<f32>> = (0..materials)
            .map(|j| {
                Extent::from_dims(dims)
                    .points()
                    .map(|p| {
                        let x = p.map(|v| v as f64);
                        blobs
                            .iter()
                            .filter(|b| b.0 == j)
                            .map(|b| (-norm(sub(x, b.1)).powi(2) / (b.2 * b.2)).exp())
                            .sum::<f64>() as f32
                    })
                    .collect()
            })
            .collect();
        let field = GridField { dims, values };
        let labels = argmax_labels(dims, &field, materials);
        let (mesh, _) = mesh_of(dims, &labels, &field, &ContourParams::default());
        assert_valid(&mesh, &format!("smooth volume {i}"));
        let c = check(&mesh);
        pinched += c
            .materials
            .iter()
            .map(|m| m.surface.non_manifold_vertices)
            .sum::<usize>();
        vertices += mesh.vertices.len();
    }
    println!("smooth volumes: {pinched} pinched vertex uses among {vertices} vertices");
}

/// Components of the points with label `j` in a small block under 6- or 18-adjacency.
fn components(dims: [u64; 3], labels: &[u8], j: u8, diagonals: bool) -> usize {
    let pts: Vec<[i64; 3]> = Extent::from_dims(dims)
        .points()
        .filter(|p| labels[global_index(dims, *p) as usize] == j)
        .collect();
    let mut comp: Vec<usize> = (0..pts.len()).collect();
    fn find(c: &mut [usize], mut x: usize) -> usize {
        while c[x] != x {
            x = c[x];
        }
        x
    }
    for i in 0..pts.len() {
        for k in 0..i {
            let d: Vec<i64> = (0..3).map(|a| (pts[i][a] - pts[k][a]).abs()).collect();
            let s: i64 = d.iter().sum();
            let adjacent = d.iter().all(|&x| x <= 1) && (s == 1 || (diagonals && s == 2));
            if adjacent {
                let (a, b) = (find(&mut comp, i), find(&mut comp, k));
                comp[a] = b;
            }
        }
    }
    (0..pts.len())
        .map(|i| find(&mut comp, i))
        .collect::<std::collections::HashSet<_>>()
        .len()
}

#[test]
fn all_256_two_label_cubes_are_closed_with_the_topology_of_the_face_rule() {
    // A 2×2×2 block inside a 4³ grid, padded with 0 and with 1. The face rule connects
    // label 1 across checkerboard faces, so 1s form 18-connected components, 0s 6-connected.
    let dims = [4u64, 4, 4];
    let mut rng = Rng(7);
    for bits in 0..=255u32 {
        for pad in [0u8, 1] {
            let mut labels = vec![pad; 64];
            for k in 0..8 {
                let p = [
                    1 + (k & 1) as i64,
                    1 + ((k >> 1) & 1) as i64,
                    1 + (k >> 2) as i64,
                ];
                labels[global_index(dims, p) as usize] = ((bits >> k) & 1) as u8;
            }
            let inner = 1 - pad;
            let what = format!("cube {bits:08b}");
            let out = Some(Outside::Label(pad));
            let (mesh, _) = check_labels(dims, &labels, 2, &mut rng, &what, out);
            let expect = components(dims, &labels, inner, inner == 1);
            let got = check(&mesh).material(inner).map_or(0, |s| s.components);
            assert_eq!(got, expect, "cube {bits:08b} padded with {pad}");
        }
    }
}

/// Checks many small label blocks at once: each sits in its own slot of one volume, with a
/// layer of `pad` between slots (no cell touches two blocks, so each block is contoured as
/// if alone in a sea of `pad`). On failure the blocks are checked one by one to name the
/// culprit.
fn check_packed(block: [u64; 3], blocks: &[Vec<u8>], materials: u8, pad: u8, what: &str) {
    let per = (blocks.len() as f64).cbrt().ceil() as u64;
    let slots = [per, per, (blocks.len() as u64).div_ceil(per * per)];
    let dims: [u64; 3] = std::array::from_fn(|a| slots[a] * (block[a] + 1) + 1);
    let mut labels = vec![pad; (dims[0] * dims[1] * dims[2]) as usize];
    for (i, b) in blocks.iter().enumerate() {
        let i = i as u64;
        let s = [i % per, (i / per) % per, i / (per * per)];
        for (k, p) in Extent::from_dims(block).points().enumerate() {
            let q: [i64; 3] = std::array::from_fn(|a| p[a] + (1 + s[a] * (block[a] + 1)) as i64);
            labels[global_index(dims, q) as usize] = b[k];
        }
    }
    let mut rng = Rng(blocks.len() as u64);
    let field = field_for(dims, &labels, materials, Some(&mut rng));
    let params = ContourParams {
        outside: Outside::Label(pad),
        closure: true,
        ..ContourParams::default()
    };
    let (mesh, _) = mesh_of(dims, &labels, &field, &params);
    let (p, _) = pieces(dims, &labels, &field, &params, dims);
    let solid = solids(p, &Frame::voxel()).unwrap();
    if check(&mesh).problems().is_empty() && check(&solid).problems().is_empty() {
        return;
    }
    let bd = block.map(|d| d + 2);
    for (i, b) in blocks.iter().enumerate() {
        let mut l = vec![pad; (bd[0] * bd[1] * bd[2]) as usize];
        for (k, p) in Extent::from_dims(block).points().enumerate() {
            l[global_index(bd, [p[0] + 1, p[1] + 1, p[2] + 1]) as usize] = b[k];
        }
        let out = Some(Outside::Label(pad));
        check_labels(
            bd,
            &l,
            materials,
            &mut rng,
            &format!("{what} {i}: {b:?}"),
            out,
        );
    }
    panic!("{what}: the packed volume fails but no block alone does");
}

#[test]
fn all_three_label_cubes_are_closed() {
    // 3^8 labellings of one cell, in a sea of label 0 (even codes) or 2 (odd codes).
    for pad in [0u8, 2] {
        let blocks: Vec<Vec<u8>> = (0..3u32.pow(8))
            .filter(|code| (code % 2 == 0) == (pad == 0))
            .map(|code| {
                let mut c = code;
                (0..8)
                    .map(|_| {
                        let d = (c % 3) as u8;
                        c /= 3;
                        d
                    })
                    .collect()
            })
            .collect();
        check_packed([2, 2, 2], &blocks, 3, pad, "3-label cube");
    }
}

#[test]
fn all_two_label_cube_pairs_are_closed() {
    // 2^12 labellings of two cells sharing a face (the tube through an ambiguous face).
    let blocks: Vec<Vec<u8>> = (0..1u32 << 12)
        .map(|code| (0..12).map(|k| ((code >> k) & 1) as u8).collect())
        .collect();
    check_packed([2, 2, 3], &blocks, 2, 0, "cube pair");
}

#[test]
fn a_thin_tube_through_a_checkerboard_face_gets_face_vertices() {
    // Layers z = 1 and z = 3 all 0 around a checkerboard layer z = 2: the 1s (connected
    // across the face) form a diagonal bridge whose boundary is a tube through the face.
    let dims = [4u64, 4, 5];
    let mut labels = vec![0u8; 80];
    for p in [[1, 1, 2], [2, 2, 2]] {
        labels[global_index(dims, p) as usize] = 1;
    }
    let field = field_for(dims, &labels, 2, None);
    let (mesh, stats) = mesh_of(dims, &labels, &field, &ContourParams::default());
    assert_valid(&mesh, "bridge");
    let s = check(&mesh).material(1).cloned().unwrap();
    assert_eq!((s.components, s.euler), (1, 2));
    assert!(stats.face_vertices >= 2, "{stats:?}");
    // And the 0s as the connected pair: labels 1,0,1,0 with the 0s on the diagonal ... of 1s.
    let mut labels = vec![1u8; 80];
    for p in [[1, 1, 2], [2, 2, 2]] {
        labels[global_index(dims, p) as usize] = 0;
    }
    let field = field_for(dims, &labels, 2, None);
    let params = ContourParams {
        outside: Outside::Label(1),
        ..ContourParams::default()
    };
    let (mesh, _) = mesh_of(dims, &labels, &field, &params);
    assert_valid(&mesh, "two cavities");
    assert_eq!(check(&mesh).material(0).unwrap().components, 2);
}

// ---------------------------------------------------------------------------------------
// Seams

fn seam_volume() -> ([u64; 3], Vec<u8>, GridField, Analytic) {
    // Analytic three-material part plus a block of random labels (ambiguous cells, face
    // vertices) — both cross many brick boundaries.
    let dims = [37u64, 34, 33];
    let (c, r) = ([17.3, 16.2, 15.9], 11.4);
    let n = unit([0.3, -0.2, 0.93]);
    let f = move |j: u8, x: [f64; 3]| {
        let s = r - norm(sub(x, c));
        let d = dot(n, sub(x, [16.0, 17.0, 16.5]));
        match j {
            0 => -s,
            1 => s.min(d),
            _ => s.min(-d),
        }
    };
    let analytic = Analytic {
        materials: 3,
        f: Box::new(f),
        g: Box::new(move |j, x| {
            // Central differences of f: a smooth enough normal for the test.
            std::array::from_fn(|a| {
                let mut p = x;
                let mut q = x;
                p[a] += 1e-4;
                q[a] -= 1e-4;
                (f(j, p) - f(j, q)) / 2e-4
            })
        }),
    };
    let mut labels = argmax_labels(dims, &analytic, 3);
    let mut rng = Rng(99);
    for p in Extent::new([2, 20, 3], [14, 31, 12]).points() {
        labels[global_index(dims, p) as usize] = rng.below(3) as u8;
    }
    let mut grid = field_for(dims, &labels, 3, Some(&mut rng));
    // Keep the analytic values where the labels are analytic.
    for p in Extent::from_dims(dims).points() {
        if !Extent::new([2, 20, 3], [14, 31, 12]).contains(p) {
            for j in 0..3 {
                grid.values[j as usize][global_index(dims, p) as usize] =
                    f(j, p.map(|v| v as f64)) as f32;
            }
        }
    }
    (dims, labels, grid, analytic)
}

fn ply_bytes(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::new();
    write_ply_to(&mut out, mesh, PlyFormat::BinaryLittleEndian).unwrap();
    out
}

#[test]
fn merged_mesh_is_byte_identical_for_every_brick_shape_and_piece_order() {
    let (dims, labels, field, _) = seam_volume();
    let frame = Frame {
        origin: [-3.0, 1.5, 100.0],
        spacing: [0.5, 0.5, 0.75],
    };
    for outside in [Outside::Label(0), Outside::Open] {
        let params = ContourParams {
            outside,
            closure: true,
            ..ContourParams::default()
        };
        let (whole, whole_stats) = pieces(dims, &labels, &field, &params, dims);
        let reference = merge(whole, &frame).unwrap();
        assert!(whole_stats.face_vertices > 0, "no face vertex exercised");
        if outside == Outside::Label(0) {
            assert_valid(&reference, "seam volume");
        }
        let bytes = ply_bytes(&reference);
        let (whole, _) = pieces(dims, &labels, &field, &params, dims);
        let solid = if outside == Outside::Label(0) {
            assert_solids(whole, &frame, 3, "seam volume")
        } else {
            solids(whole, &frame).unwrap()
        };
        for core in [[16, 16, 16], [5, 7, 9], [17, 23, 31], [1, 2, 3]] {
            let (p, stats) = pieces(dims, &labels, &field, &params, core);
            // Every count, crossings included, is brick-shape invariant.
            assert_eq!(stats, whole_stats, "core {core:?}");
            let m = merge(p.clone(), &frame).unwrap();
            assert!(
                ply_bytes(&m) == bytes,
                "core {core:?}, {outside:?}: PLY differs"
            );
            // The solids too, box closure included.
            assert!(
                solids(p, &frame).unwrap() == solid,
                "core {core:?}, {outside:?}: solids differ"
            );
        }
        // Pieces computed out of order (reverse), then merged in brick order and in reverse.
        let grid = BrickGrid::new(dims, [5, 7, 9], [LABEL_HALO; 3]);
        let mut scratch = ContourScratch::default();
        let mut rev: Vec<(u64, MeshPiece)> = (0..grid.len())
            .rev()
            .map(|i| grid.brick(i))
            .map(|b| {
                let (p, _) = brick_piece(dims, &labels, &field, &params, &b.core, &mut scratch);
                (b.index, p)
            })
            .collect();
        let reversed = merge(rev.iter().map(|x| x.1.clone()), &frame).unwrap();
        assert!(ply_bytes(&reversed) == bytes);
        rev.sort_by_key(|x| x.0);
        let ordered = merge(rev.into_iter().map(|x| x.1), &frame).unwrap();
        assert!(ply_bytes(&ordered) == bytes);
    }
}

#[test]
fn every_key_has_one_owner_and_positions_are_unique() {
    let (dims, labels, field, _) = seam_volume();
    let (p, _) = pieces(dims, &labels, &field, &CLOSED, [5, 7, 9]);
    let mut owner: HashMap<u64, usize> = HashMap::new();
    for (i, piece) in p.iter().enumerate() {
        assert!(piece.vertices.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(piece.quads.windows(2).all(|w| w[0].edge < w[1].edge));
        assert!(piece.closure_vertices.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(
            piece
                .closure_quads
                .windows(2)
                .all(|w| w[0].edge < w[1].edge)
        );
        for v in piece.vertices.iter().chain(&piece.closure_vertices) {
            assert!(owner.insert(v.0, i).is_none(), "key {} emitted twice", v.0);
        }
    }
    // Every referenced key is owned by a brick with an index ≤ the referencing one, so a
    // streaming merge in brick order has every vertex by the time a polygon needs it.
    for (i, piece) in p.iter().enumerate() {
        for q in piece.quads.iter().chain(&piece.closure_quads) {
            for k in q.cells.iter().chain(q.splits.iter()) {
                if *k != ctmesh::mesh::NO_VERTEX {
                    assert!(owner[k] <= i, "key {k} owned by a later brick");
                }
            }
        }
    }
    let mesh = merge(p, &Frame::voxel()).unwrap();
    assert_eq!(check(&mesh).duplicate_positions, 0);
}

#[test]
fn without_the_closure_a_brick_emits_the_same_mesh_and_no_closure() {
    // The closure is computed only for the solids: every other output's pieces hold none,
    // and their mesh and counts are those of a run with it, for every brick shape.
    let (dims, labels, field, _) = seam_volume();
    let open = ContourParams::default();
    assert!(!open.closure, "the default is the interface mesh alone");
    assert_eq!(
        ContourParams {
            closure: true,
            ..open
        },
        CLOSED
    );
    for core in [dims, [5, 7, 9], [1, 2, 3]] {
        let (with, with_stats) = pieces(dims, &labels, &field, &CLOSED, core);
        let (without, without_stats) = pieces(dims, &labels, &field, &open, core);
        assert_eq!(with_stats, without_stats, "core {core:?}");
        assert!(
            with.iter().map(|p| p.closure_quads.len()).sum::<usize>() > 0
                && with.iter().map(|p| p.closure_vertices.len()).sum::<usize>() > 0,
            "core {core:?}: the closure is not exercised"
        );
        assert_eq!(with.len(), without.len());
        for (i, (w, o)) in with.iter().zip(&without).enumerate() {
            assert!(
                o.closure_quads.is_empty() && o.closure_vertices.is_empty(),
                "core {core:?}, brick {i}: closure without being asked"
            );
            assert!(
                w.quads == o.quads && w.vertices == o.vertices,
                "core {core:?}, brick {i}: the mesh depends on the closure"
            );
        }
        let frame = Frame::voxel();
        let (a, b) = (
            merge(with, &frame).unwrap(),
            merge(without, &frame).unwrap(),
        );
        assert!(ply_bytes(&a) == ply_bytes(&b), "core {core:?}: PLY differs");
    }
    // With the outside open there is no closure to emit, asked or not.
    let open_closed = ContourParams {
        outside: Outside::Open,
        ..CLOSED
    };
    let (p, _) = pieces(dims, &labels, &field, &open_closed, [5, 7, 9]);
    assert!(
        p.iter()
            .all(|p| p.closure_quads.is_empty() && p.closure_vertices.is_empty())
    );
}

/// Wraps a field and records every grid point and position it is asked about.
struct Recording<'a> {
    inner: &'a dyn ImplicitField,
    points: std::cell::RefCell<Vec<[i64; 3]>>,
    positions: std::cell::RefCell<Vec<[f64; 3]>>,
}

impl ImplicitField for Recording<'_> {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        self.points.borrow_mut().push(p);
        self.inner.value(j, p)
    }
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        self.positions.borrow_mut().push(x);
        self.inner.gradient(j, x)
    }
}

#[test]
fn a_brick_asks_the_field_only_inside_its_field_extent() {
    let (dims, labels, field, _) = seam_volume();
    let grid = BrickGrid::new(dims, [5, 7, 9], [LABEL_HALO; 3]);
    let mut scratch = ContourScratch::default();
    for b in grid.bricks() {
        let rec = Recording {
            inner: &field,
            points: Default::default(),
            positions: Default::default(),
        };
        brick_piece(
            dims,
            &labels,
            &rec,
            &ContourParams::default(),
            &b.core,
            &mut scratch,
        );
        let fe = ctmesh::stage::contour::field_extent(&b.core, dims);
        for p in rec.points.borrow().iter() {
            assert!(
                fe.contains(*p),
                "brick {}: f asked at {p:?} outside {fe:?}",
                b.index
            );
        }
        for x in rec.positions.borrow().iter() {
            assert!(
                (0..3).all(|a| x[a] >= fe.min[a] as f64 && x[a] <= (fe.max[a] - 1) as f64),
                "brick {}: gradient asked at {x:?} outside {fe:?}",
                b.index
            );
        }
    }
}

#[test]
fn flat_and_single_voxel_volumes_are_closed() {
    let mut rng = Rng(21);
    for dims in [[1u64, 1, 1], [6, 5, 1], [1, 7, 3], [2, 2, 2]] {
        let len = (dims[0] * dims[1] * dims[2]) as usize;
        for _ in 0..20 {
            let labels: Vec<u8> = (0..len).map(|_| rng.below(3) as u8).collect();
            let out = Some(Outside::Label(rng.below(3) as u8));
            check_labels(dims, &labels, 3, &mut rng, &format!("{dims:?}"), out);
        }
    }
    // One voxel of material 1 in the outside label 0: its caps (crossings at ±½ with axis
    // normals) put the eight cell vertices at the corners of the voxel: a unit cube.
    let (mesh, _) = mesh_of(
        [1, 1, 1],
        &[1],
        &field_for([1, 1, 1], &[1], 2, None),
        &ContourParams::default(),
    );
    assert_valid(&mesh, "single voxel");
    let s = check(&mesh).material(1).cloned().unwrap();
    assert_eq!((s.components, s.euler, s.vertices), (1, 2, 8));
    assert!((enclosed_volume(&mesh, 1) - 1.0).abs() < 0.01);
    assert!(
        mesh.vertices
            .iter()
            .flatten()
            .all(|c| (c.abs() - 0.5).abs() < 0.002)
    );
}

#[test]
fn a_label_brick_too_small_for_the_stencil_is_an_error() {
    let dims = [8u64, 8, 8];
    let field = field_for(dims, &[0; 512], 2, None);
    let core = Extent::new([2, 2, 2], [5, 5, 5]);
    let ext = Extent::new([2, 2, 2], [6, 6, 6]);
    let lb = LabelBrick {
        extent: ext,
        labels: vec![0; ext.len() as usize],
    };
    let mut s = ContourScratch::default();
    let e = contour_brick(&core, dims, &lb, &field, &ContourParams::default(), &mut s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("stencil needs"), "{e}");
    let lb = LabelBrick {
        extent: label_extent(&core),
        labels: vec![0; 3],
    };
    assert!(contour_brick(&core, dims, &lb, &field, &ContourParams::default(), &mut s).is_err());
}

// ---------------------------------------------------------------------------------------
// Writers

const PLY_HEADER: [&str; 11] = [
    "ply",
    "format {}",
    "element vertex {}",
    "property float x",
    "property float y",
    "property float z",
    "element face {}",
    "property list uchar uint vertex_indices",
    "property uchar material_front",
    "property uchar material_back",
    "end_header",
];

/// A small PLY reader for exactly CONTRACT.md's layout.
fn read_ply(bytes: &[u8]) -> Mesh {
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("end_header")
        + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    let lines: Vec<&str> = header.lines().collect();
    assert_eq!(lines.len(), PLY_HEADER.len(), "{header}");
    let mut nv = 0usize;
    let mut nf = 0usize;
    let mut ascii = false;
    for (got, want) in lines.iter().zip(PLY_HEADER) {
        if let Some(prefix) = want.strip_suffix("{}") {
            let rest = got.strip_prefix(prefix).unwrap_or_else(|| panic!("{got}"));
            match prefix {
                "format " => {
                    ascii = match rest {
                        "ascii 1.0" => true,
                        "binary_little_endian 1.0" => false,
                        _ => panic!("{rest}"),
                    }
                }
                "element vertex " => nv = rest.parse().unwrap(),
                _ => nf = rest.parse().unwrap(),
            }
        } else {
            assert_eq!(*got, want);
        }
    }
    let mut m = Mesh::default();
    let body = &bytes[end..];
    if ascii {
        let text = std::str::from_utf8(body).unwrap();
        let mut it = text.lines();
        for _ in 0..nv {
            let v: Vec<f32> = it
                .next()
                .unwrap()
                .split(' ')
                .map(|s| s.parse().unwrap())
                .collect();
            m.vertices.push([v[0], v[1], v[2]]);
        }
        for _ in 0..nf {
            let f: Vec<u32> = it
                .next()
                .unwrap()
                .split(' ')
                .map(|s| s.parse().unwrap())
                .collect();
            assert_eq!(f.len(), 6);
            assert_eq!(f[0], 3);
            m.faces.push([f[1], f[2], f[3]]);
            m.front.push(f[4] as u8);
            m.back.push(f[5] as u8);
        }
        assert!(it.next().is_none());
    } else {
        assert_eq!(body.len(), nv * 12 + nf * 15);
        let f32_at = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        for i in 0..nv {
            m.vertices
                .push([f32_at(12 * i), f32_at(12 * i + 4), f32_at(12 * i + 8)]);
        }
        for i in 0..nf {
            let o = nv * 12 + 15 * i;
            assert_eq!(body[o], 3);
            m.faces.push([u32_at(o + 1), u32_at(o + 5), u32_at(o + 9)]);
            m.front.push(body[o + 13]);
            m.back.push(body[o + 14]);
        }
    }
    m
}

#[test]
fn ply_round_trips_in_binary_and_ascii_with_the_contract_header() {
    let dir = tempfile::tempdir().unwrap();
    let (mesh, _) = seam_like_mesh();
    for format in [PlyFormat::BinaryLittleEndian, PlyFormat::Ascii] {
        let path = dir.path().join("out.ply");
        write_ply(&path, &mesh, format).unwrap();
        let back = read_ply(&std::fs::read(&path).unwrap());
        assert_eq!(back, mesh, "{format:?}");
    }
    // Nothing but the output in the folder (the temporary was renamed).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

fn seam_like_mesh() -> (Mesh, Frame) {
    let (dims, labels, field, _) = seam_volume();
    let frame = Frame {
        origin: [0.25, -7.0, 3.5],
        spacing: [0.9, 0.9, 1.1],
    };
    let (p, _) = pieces(
        dims,
        &labels,
        &field,
        &ContourParams::default(),
        [16, 16, 16],
    );
    (merge(p, &frame).unwrap(), frame)
}

#[test]
fn obj_has_one_group_per_material_pair_with_normals_from_first_to_second() {
    let dir = tempfile::tempdir().unwrap();
    let (mesh, _) = seam_like_mesh();
    let names = vec!["air".to_string(), "alu".to_string(), "steel".to_string()];
    let path = dir.path().join("part.obj");
    write_obj(&path, &mesh, &names).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let mut verts = Vec::new();
    let mut groups: Vec<(String, Vec<[u32; 3]>)> = Vec::new();
    for line in text.lines() {
        let mut w = line.split(' ');
        match w.next() {
            Some("v") => {
                let v: Vec<f32> = w.map(|s| s.parse().unwrap()).collect();
                verts.push([v[0], v[1], v[2]]);
            }
            Some("g") => groups.push((w.next().unwrap().to_string(), Vec::new())),
            Some("f") => {
                let f: Vec<u32> = w.map(|s| s.parse::<u32>().unwrap() - 1).collect();
                groups.last_mut().unwrap().1.push([f[0], f[1], f[2]]);
            }
            Some("#") => {}
            other => panic!("unexpected line {other:?}"),
        }
    }
    assert_eq!(verts, mesh.vertices);
    let names_seen: Vec<&str> = groups.iter().map(|g| g.0.as_str()).collect();
    assert_eq!(names_seen, ["air__alu", "air__steel", "alu__steel"]);
    // Group A__B with normals from A into B is the mesh's faces with back = A, front = B.
    for (g, faces) in &groups {
        let (a, b) = g.split_once("__").unwrap();
        let (a, b) = (
            names.iter().position(|n| n == a).unwrap() as u8,
            names.iter().position(|n| n == b).unwrap() as u8,
        );
        let mut want: Vec<[u32; 3]> = (0..mesh.faces.len())
            .filter(|&i| {
                (
                    mesh.back[i].min(mesh.front[i]),
                    mesh.back[i].max(mesh.front[i]),
                ) == (a, b)
            })
            .map(|i| {
                let f = mesh.faces[i];
                if mesh.back[i] == a {
                    f
                } else {
                    [f[0], f[2], f[1]]
                }
            })
            .collect();
        let mut got = faces.clone();
        want.sort();
        got.sort();
        assert_eq!(got, want, "group {g}");
    }
    // Bad names are refused before anything is written.
    let e = write_obj(
        &dir.path().join("x.obj"),
        &mesh,
        &["a b".into(), "c".into(), "d".into()],
    );
    assert!(e.is_err());
    let e = write_obj(&dir.path().join("y.obj"), &mesh, &names[..2]);
    assert!(e.unwrap_err().to_string().contains("material 2"));
    assert!(!dir.path().join("x.obj").exists() && !dir.path().join("y.obj").exists());
}

/// Reads a binary STL: (facet normals, triangles as positions).
fn read_stl(path: &Path) -> Vec<([f32; 3], [[f32; 3]; 3])> {
    let b = std::fs::read(path).unwrap();
    assert!(!b.starts_with(b"solid"));
    let n = u32::from_le_bytes(b[80..84].try_into().unwrap()) as usize;
    assert_eq!(b.len(), 84 + 50 * n);
    let f = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    (0..n)
        .map(|i| {
            let o = 84 + 50 * i;
            let v = |k: usize| [f(o + 12 * k), f(o + 12 * k + 4), f(o + 12 * k + 8)];
            (v(0), [v(1), v(2), v(3)])
        })
        .collect()
}

#[test]
fn stl_per_material_is_closed_oriented_outward_and_named_after_the_material() {
    let dir = tempfile::tempdir().unwrap();
    let frame = Frame {
        origin: [5.0, 0.0, -1.0],
        spacing: [0.4, 0.4, 0.4],
    };
    let dims = [20, 20, 20];
    let (c, r) = ([9.4, 9.7, 10.1], 6.3);
    let field = sphere_field(c, r);
    let labels = argmax_labels(dims, &field, 2);
    let (p, _) = pieces(dims, &labels, &field, &CLOSED, [8, 8, 8]);
    let mesh = solids(p, &frame).unwrap();
    let names = vec!["air".to_string(), "ball".to_string()];
    let paths = write_stl(&dir.path().join("whatever.stl"), &mesh, &names).unwrap();
    assert_eq!(
        paths,
        vec![dir.path().join("air.stl"), dir.path().join("ball.stl")]
    );
    assert!(!dir.path().join("whatever.stl").exists());
    for (j, p) in paths.iter().enumerate() {
        let tris = read_stl(p);
        // Weld by exact position, then check as a surface.
        let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
        let mut faces = Vec::new();
        let mut vol = 0.0;
        for (n, t) in &tris {
            let f = t.map(|v| {
                let k = v.map(f32::to_bits);
                let next = ids.len() as u32;
                *ids.entry(k).or_insert(next)
            });
            faces.push(f);
            let [a, b, c] = t.map(|v| v.map(f64::from));
            let cr = [
                (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1]),
                (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2]),
                (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]),
            ];
            // The facet normal agrees with the winding.
            assert!(dot(unit(cr), n.map(f64::from)) > 0.999);
            vol += dot(
                a,
                [
                    b[1] * c[2] - b[2] * c[1],
                    b[2] * c[0] - b[0] * c[2],
                    b[0] * c[1] - b[1] * c[0],
                ],
            ) / 6.0;
        }
        let s = check_surface(&faces);
        assert!(s.is_closed_manifold(), "{}: {s:?}", p.display());
        // The ball: one sphere. The air: the box (its outer shell, closed by the box
        // closure half a voxel outside the outer voxel centres) around the ball's cavity.
        let shells = if j == 1 { (1, 2) } else { (2, 4) };
        assert_eq!((s.components, s.euler), shells, "{}", p.display());
        // Outward: the ball encloses +V, the air the box less the ball.
        let truth = 4.0 / 3.0 * std::f64::consts::PI * (r * 0.4f64).powi(3);
        let box_volume = (20.0f64 * 0.4).powi(3);
        let want = if j == 1 { truth } else { box_volume - truth };
        assert!(
            (vol / want - 1.0).abs() < 0.02,
            "{}: volume {vol}, want {want}",
            p.display()
        );
    }
}

/// A field with a second field for the crossings it disagrees with the labels on.
struct WithFallback {
    field: Analytic,
    fallback: Option<Analytic>,
}

impl ImplicitField for WithFallback {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        self.field.value(j, p)
    }
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        self.field.gradient(j, x)
    }
    fn fallback(&self) -> Option<&dyn ImplicitField> {
        self.fallback.as_ref().map(|f| f as &dyn ImplicitField)
    }
}

/// Two materials split by the plane `x = c`, material 1 beyond it.
fn x_plane(c: f64) -> Analytic {
    plane_field([1.0, 0.0, 0.0], [c, 0.0, 0.0])
}

#[test]
fn a_crossing_the_field_disagrees_with_is_placed_by_its_fallback() {
    // Labels from the plane x = 3.3; the field's plane lies at x = 5.7, so on the crossed
    // edges (3, 4) it says both ends are material 0. Without a fallback the crossings clamp
    // to the edge's end; with the labels' own plane as the fallback they sit on it.
    let dims = [9, 6, 6];
    let labels = argmax_labels(dims, &x_plane(3.3), 2);
    let params = ContourParams {
        outside: Outside::Open,
        ..ContourParams::default()
    };
    let run = |fallback: Option<Analytic>| {
        let f = WithFallback {
            field: x_plane(5.7),
            fallback,
        };
        mesh_of(dims, &labels, &f, &params)
    };
    let (alone, s) = run(None);
    assert!(
        s.inconsistent_crossings > 0 && s.fallback_crossings == 0,
        "{s:?}"
    );
    assert!(
        alone.vertices.iter().all(|v| v[0] > 3.99),
        "clamped to the edges' ends"
    );
    let (mesh, s) = run(Some(x_plane(3.3)));
    assert_eq!(s.inconsistent_crossings, 0, "{s:?}");
    assert_eq!(s.fallback_crossings, s.crossings - s.cap_crossings, "{s:?}");
    assert!(!mesh.vertices.is_empty());
    for v in &mesh.vertices {
        assert!((v[0] - 3.3).abs() < 1e-4, "{v:?}");
    }
}
