//! An independent mesh checker: it sees only a finished [`Mesh`] (or a bare triangle list)
//! and knows nothing of the contouring, so tests can hold the mesher to what CONTRACT.md
//! promises.
//!
//! Per material `j` it takes the faces with `j` on one side, wound outward (see
//! [`Mesh::outward_faces`]), and counts what keeps them from being a closed, consistently
//! oriented, edge-manifold surface:
//!
//! * boundary edges — an undirected edge used by one face;
//! * non-manifold edges — used by more than two faces;
//! * orientation conflicts — used by two faces that run along it in the same direction
//!   (in a consistently oriented surface the two uses run opposite ways);
//! * degenerate faces — a repeated vertex index;
//!
//! and, for information, non-manifold vertices (whose ring of faces is not one cycle),
//! edge-connected components and the Euler characteristic `V − E + F` (`2 − 2g` per closed
//! orientable component of genus `g`). Over the whole mesh it counts out-of-range indices,
//! faces with the same material on both sides, zero-area faces, non-finite coordinates,
//! vertices no face uses, and vertices at the exact position of another vertex.
//!
//! It also counts, per material, *folded edges*: edges of two of the material's faces
//! whose normals lie more than 120° apart ([`FOLD_COS`]), where the surface turns back
//! on itself (a crease in a flat face, a face seen from behind). A defect of the geometry,
//! not of the topology, so not among [`MeshCheck::problems`].

use super::Mesh;
use crate::geom::{dot, norm, triangle_normal};

/// The checks of one oriented triangle surface.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SurfaceCheck {
    pub faces: usize,
    /// Distinct vertices used by the faces.
    pub vertices: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    pub boundary_edges: usize,
    pub non_manifold_edges: usize,
    pub orientation_conflicts: usize,
    pub degenerate_faces: usize,
    pub non_manifold_vertices: usize,
    /// Components connected through shared edges.
    pub components: usize,
    pub euler: i64,
}

impl SurfaceCheck {
    /// Closed, edge-manifold, consistently oriented, no repeated index in a face.
    pub fn is_closed_manifold(&self) -> bool {
        self.boundary_edges == 0
            && self.non_manifold_edges == 0
            && self.orientation_conflicts == 0
            && self.degenerate_faces == 0
    }
}

/// Two faces sharing an edge are folded where their normals' cosine is below this.
pub const FOLD_COS: f64 = -0.5;

/// One material's surface.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MaterialCheck {
    pub material: u8,
    pub surface: SurfaceCheck,
    /// Edges used by exactly two of the material's faces whose normals are more than 120°
    /// apart (module docs).
    pub folded_edges: usize,
}

/// Everything [`check`] found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MeshCheck {
    pub vertices: usize,
    pub faces: usize,
    /// `front`/`back` lengths differ from `faces`.
    pub bad_records: bool,
    pub bad_indices: usize,
    pub same_material_faces: usize,
    pub zero_area_faces: usize,
    pub non_finite_positions: usize,
    pub unreferenced_vertices: usize,
    /// Vertices whose position equals that of a vertex with a smaller index.
    pub duplicate_positions: usize,
    /// Every material that appears on a face, ascending.
    pub materials: Vec<MaterialCheck>,
}

impl MeshCheck {
    /// One line per violated invariant (empty when the mesh is a valid multi-material mesh
    /// whose every material boundary is closed, edge-manifold and consistently oriented).
    /// Non-manifold vertices, components and Euler characteristics are not judged here.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        let mut say = |n: usize, what: &str| {
            if n > 0 {
                p.push(format!("{n} {what}"));
            }
        };
        say(
            self.bad_records as usize,
            "front/back arrays of the wrong length",
        );
        say(self.bad_indices, "faces with an out-of-range vertex index");
        say(
            self.same_material_faces,
            "faces with one material on both sides",
        );
        say(self.zero_area_faces, "zero-area faces");
        say(self.non_finite_positions, "non-finite vertex positions");
        say(self.unreferenced_vertices, "unreferenced vertices");
        say(self.duplicate_positions, "duplicate vertex positions");
        for m in &self.materials {
            let s = &m.surface;
            let j = m.material;
            say(s.boundary_edges, &format!("boundary edges of material {j}"));
            say(
                s.non_manifold_edges,
                &format!("non-manifold edges of material {j}"),
            );
            say(
                s.orientation_conflicts,
                &format!("orientation conflicts of material {j}"),
            );
            say(
                s.degenerate_faces,
                &format!("degenerate faces of material {j}"),
            );
        }
        p
    }

    pub fn material(&self, j: u8) -> Option<&SurfaceCheck> {
        self.materials
            .iter()
            .find(|m| m.material == j)
            .map(|m| &m.surface)
    }
}

/// Checks a multi-material mesh.
pub fn check(mesh: &Mesh) -> MeshCheck {
    let nv = mesh.vertices.len();
    let mut r = MeshCheck {
        vertices: nv,
        faces: mesh.faces.len(),
        bad_records: mesh.front.len() != mesh.faces.len() || mesh.back.len() != mesh.faces.len(),
        ..MeshCheck::default()
    };
    if r.bad_records {
        return r;
    }
    let mut used = vec![false; nv];
    let mut materials = [false; 256];
    for (i, f) in mesh.faces.iter().enumerate() {
        if f.iter().any(|&v| v as usize >= nv) {
            r.bad_indices += 1;
            continue;
        }
        for &v in f {
            used[v as usize] = true;
        }
        if mesh.front[i] == mesh.back[i] {
            r.same_material_faces += 1;
        }
        materials[mesh.front[i] as usize] = true;
        materials[mesh.back[i] as usize] = true;
        let n = triangle_normal(f.map(|v| mesh.vertices[v as usize].map(f64::from)));
        if n.iter().all(|&x| x == 0.0) {
            r.zero_area_faces += 1;
        }
    }
    r.unreferenced_vertices = used.iter().filter(|&&u| !u).count();
    // +0 and −0 are the same position.
    let mut keys: Vec<[u32; 3]> = mesh
        .vertices
        .iter()
        .map(|v| v.map(|x| if x == 0.0 { 0 } else { x.to_bits() }))
        .collect();
    r.non_finite_positions = mesh
        .vertices
        .iter()
        .filter(|v| v.iter().any(|x| !x.is_finite()))
        .count();
    keys.sort_unstable();
    r.duplicate_positions = keys.windows(2).filter(|w| w[0] == w[1]).count();
    if r.bad_indices == 0 {
        for j in 0..=255u8 {
            if materials[j as usize] {
                let faces: Vec<[u32; 3]> = mesh.outward_faces(j).collect();
                r.materials.push(MaterialCheck {
                    material: j,
                    surface: check_surface(&faces),
                    folded_edges: folded_edges(&faces, &mesh.vertices),
                });
            }
        }
    }
    r
}

impl MeshCheck {
    /// Folded edges summed over the materials (an interface's edge counts for both of its
    /// materials).
    pub fn folded_edges(&self) -> usize {
        self.materials.iter().map(|m| m.folded_edges).sum()
    }
}

/// The edges used by exactly two of `faces` whose normals' cosine is below [`FOLD_COS`]
/// (faces of zero area have no normal and fold nothing).
pub fn folded_edges(faces: &[[u32; 3]], vertices: &[[f32; 3]]) -> usize {
    let normal = |f: &[u32; 3]| triangle_normal(f.map(|v| vertices[v as usize].map(f64::from)));
    let mut uses: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * faces.len());
    for (i, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a != b {
                uses.push((a.min(b), a.max(b), i as u32));
            }
        }
    }
    uses.sort_unstable();
    let mut folds = 0;
    let mut i = 0;
    while i < uses.len() {
        let mut j = i + 1;
        while j < uses.len() && (uses[j].0, uses[j].1) == (uses[i].0, uses[i].1) {
            j += 1;
        }
        if j - i == 2 {
            let (n1, n2) = (
                normal(&faces[uses[i].2 as usize]),
                normal(&faces[uses[i + 1].2 as usize]),
            );
            let (l1, l2) = (norm(n1), norm(n2));
            if l1 > 0.0 && l2 > 0.0 && dot(n1, n2) < FOLD_COS * l1 * l2 {
                folds += 1;
            }
        }
        i = j;
    }
    folds
}

/// Checks one oriented triangle surface (indices need not be dense).
pub fn check_surface(faces: &[[u32; 3]]) -> SurfaceCheck {
    let mut s = SurfaceCheck {
        faces: faces.len(),
        ..SurfaceCheck::default()
    };
    let good = |f: &[u32; 3]| f[0] != f[1] && f[1] != f[2] && f[0] != f[2];
    s.degenerate_faces = faces.iter().filter(|f| !good(f)).count();
    // Bucket the directed edges by their lower vertex and the rings by their centre
    // (counting sort: linear, no hashing).
    let nv = faces.iter().flatten().max().map_or(0, |&m| m as usize + 1);
    // Per vertex v: ring entries (b, c) of faces (v, b, c), and edge uses (hi, forward, face)
    // of the edges whose lower end is v.
    let mut start = vec![0u32; nv + 1];
    let mut estart = vec![0u32; nv + 1];
    for f in faces.iter().filter(|f| good(f)) {
        for k in 0..3 {
            start[f[k] as usize + 1] += 1;
            estart[f[k].min(f[(k + 1) % 3]) as usize + 1] += 1;
        }
    }
    for i in 0..nv {
        start[i + 1] += start[i];
        estart[i + 1] += estart[i];
    }
    let total = start[nv] as usize;
    let mut ring = vec![(0u32, 0u32); total];
    let mut ring_fill = start.clone();
    let mut edge = vec![(0u32, false, 0u32); total];
    let mut edge_fill = estart.clone();
    for (fi, f) in faces.iter().enumerate().filter(|(_, f)| good(f)) {
        for k in 0..3 {
            let (a, b, c) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
            let r = &mut ring_fill[a as usize];
            ring[*r as usize] = (b, c);
            *r += 1;
            let lo = a.min(b);
            let e = &mut edge_fill[lo as usize];
            edge[*e as usize] = (a.max(b), a < b, fi as u32);
            *e += 1;
        }
    }
    let mut uf = UnionFind::new(faces.len());
    for v in 0..nv {
        let (lo, hi) = (estart[v] as usize, edge_fill[v] as usize);
        let uses = &mut edge[lo..hi];
        uses.sort_unstable_by_key(|u| u.0);
        let mut i = 0;
        while i < uses.len() {
            let mut j = i + 1;
            while j < uses.len() && uses[j].0 == uses[i].0 {
                uf.union(uses[i].2 as usize, uses[j].2 as usize);
                j += 1;
            }
            s.edges += 1;
            let fwd = uses[i..j].iter().filter(|u| u.1).count();
            match j - i {
                1 => s.boundary_edges += 1,
                2 => {
                    if fwd != 1 {
                        s.orientation_conflicts += 1;
                    }
                }
                _ => s.non_manifold_edges += 1,
            }
            i = j;
        }
        let r = &ring[start[v] as usize..ring_fill[v] as usize];
        if !r.is_empty() {
            s.vertices += 1;
            if !is_single_cycle(r) {
                s.non_manifold_vertices += 1;
            }
        }
    }
    let mut roots: Vec<usize> = faces
        .iter()
        .enumerate()
        .filter(|(_, f)| good(f))
        .map(|(i, _)| uf.find(i))
        .collect();
    roots.sort_unstable();
    roots.dedup();
    s.components = roots.len();
    s.euler = s.vertices as i64 - s.edges as i64 + (s.faces - s.degenerate_faces) as i64;
    s
}

/// Whether the directed edges `a → b` form exactly one cycle through all of them.
fn is_single_cycle(ring: &[(u32, u32)]) -> bool {
    let next = |a: u32| -> Option<u32> {
        let mut it = ring.iter().filter(|e| e.0 == a);
        let b = it.next()?.1;
        if it.next().is_some() { None } else { Some(b) }
    };
    let start = ring[0].0;
    let mut a = start;
    for steps in 1..=ring.len() {
        match next(a) {
            Some(b) => a = b,
            None => return false,
        }
        if a == start {
            return steps == ring.len();
        }
    }
    false
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind((0..n).collect())
    }
    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] != x {
            self.0[x] = self.0[self.0[x]];
            x = self.0[x];
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tetrahedron with outward winding.
    fn tetra() -> Vec<[u32; 3]> {
        vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    }

    #[test]
    fn a_tetrahedron_is_a_closed_sphere() {
        let s = check_surface(&tetra());
        assert!(s.is_closed_manifold(), "{s:?}");
        assert_eq!((s.vertices, s.edges, s.faces), (4, 6, 4));
        assert_eq!(s.euler, 2);
        assert_eq!(s.components, 1);
        assert_eq!(s.non_manifold_vertices, 0);
    }

    #[test]
    fn a_missing_face_leaves_three_boundary_edges() {
        let s = check_surface(&tetra()[..3]);
        assert_eq!(s.boundary_edges, 3);
        assert!(!s.is_closed_manifold());
    }

    #[test]
    fn a_flipped_face_conflicts_on_all_three_edges() {
        let mut t = tetra();
        t[0] = [0, 1, 2];
        let s = check_surface(&t);
        assert_eq!(s.orientation_conflicts, 3);
        assert_eq!(s.boundary_edges, 0);
    }

    #[test]
    fn three_faces_on_one_edge_are_non_manifold() {
        let mut t = tetra();
        t.push([0, 1, 4]);
        t.push([0, 4, 1]);
        let s = check_surface(&t);
        assert_eq!(s.non_manifold_edges, 1);
    }

    #[test]
    fn two_tetrahedra_sharing_a_vertex_pinch_it() {
        let mut t = tetra();
        t.extend(
            tetra()
                .iter()
                .map(|f| f.map(|v| if v == 0 { 0 } else { v + 10 })),
        );
        let s = check_surface(&t);
        assert!(s.is_closed_manifold());
        assert_eq!(s.non_manifold_vertices, 1);
        assert_eq!(s.components, 2);
        assert_eq!(s.euler, 3);
    }

    #[test]
    fn mesh_level_counts_duplicates_and_unused_vertices() {
        let mesh = Mesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [-0.0, 0.0, 1.0],
                [5.0, 5.0, 5.0],
            ],
            // Material 1 inside: outward faces have 1 behind; the last face is stored the
            // other way round (reversed, 1 in front), which describes the same surface.
            faces: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 2, 3]],
            front: vec![0, 0, 0, 1],
            back: vec![1, 1, 1, 0],
        };
        let c = check(&mesh);
        assert_eq!(c.duplicate_positions, 1);
        assert_eq!(c.unreferenced_vertices, 2);
        let m1 = c.material(1).unwrap();
        assert_eq!(m1.orientation_conflicts, 0, "{m1:?}");
        let m0 = c.material(0).unwrap();
        assert!(m0.is_closed_manifold(), "{m0:?}");
        assert_eq!(c.problems().len(), 2, "{:?}", c.problems());
    }

    #[test]
    fn an_edge_is_folded_only_where_its_two_faces_turn_back() {
        // Two triangles on the edge (0,0,0)–(1,0,0), the second one's far vertex at angle
        // θ around the edge from the first's (θ = 180°: flat, 0°: folded flat onto it): their
        // normals lie 180° − θ apart.
        let fold_at = |deg: f64| {
            let t = deg.to_radians();
            let v = vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.5, 1.0, 0.0],
                [0.5, t.cos() as f32, t.sin() as f32],
            ];
            // Consistently oriented: (0,1,2) and (1,0,3).
            folded_edges(&[[0, 1, 2], [1, 0, 3]], &v)
        };
        assert_eq!(fold_at(180.0), 0, "flat");
        assert_eq!(fold_at(90.0), 0, "a right-angled crease");
        assert_eq!(fold_at(70.0), 0, "normals 110° apart: sharp, not folded");
        assert_eq!(fold_at(50.0), 1, "normals 130° apart: folded");
        assert_eq!(fold_at(5.0), 1, "folded back flat");
        // Edges used once or three times are the topology's business, not folds.
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0]];
        assert_eq!(folded_edges(&[[0, 1, 2]], &v), 0);
    }
}
