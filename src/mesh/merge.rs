//! The seam merge (STYLE.md 5 and 7): per-brick [`MeshPiece`]s in, one [`Mesh`] out.
//!
//! Every vertex carries a global 64-bit key that exactly one brick emits (its owner, see
//! [`crate::stage::contour`]); polygons refer to keys, also to keys owned by other bricks.
//! Welding is therefore a join on keys, with no tolerance and no dependence on how the
//! volume was cut:
//!
//! * vertex `i` of the mesh is the `i`-th smallest key;
//! * faces follow the ascending global id of the grid edge they are dual to, the triangles
//!   of one polygon consecutively.
//!
//! Both orders are global, so the merged mesh (and every byte written from it) is the same
//! whatever the brick shape and whatever order the pieces arrive in.
//!
//! Streaming ([`merge_slabs`]): keys and grid-edge ids grow with z, so the pieces of one
//! layer of bricks (a slab) hold a contiguous run of vertices and of faces; a merge that
//! spilled its pieces to disk reads them back slab by slab and writes the output as it
//! goes, with two slabs in memory. [`Merger`] is the same merge over one slab in memory.
//!
//! Triangulation. A polygon is the quad of the four cell vertices around its edge,
//! counter-clockwise seen from `front`, with at most one *face vertex* inserted between
//! two consecutive cell vertices (where the contouring splits an ambiguous face). A plain
//! quad is cut along the diagonal whose two triangles' normals agree best (the more planar
//! split: the other may turn back on itself, a fold that `mesh::check` counts; on the
//! reconstructed scans this takes the folded edges from 54 to 6 on `ctl_air_plastic_i0_1e3`,
//! 394 to 104 on `ctl_plastic_al_i0_1e3`, 611 to 455 on a 256×256×60 `part`, the vertices
//! unmoved); where both splits are equally planar (to [`PLANAR`]), along its shorter
//! diagonal (physical length; a tie goes to the diagonal that holds the smallest key). A
//! polygon with face vertices is fanned from its first face vertex. Where that would make
//! a triangle of exactly zero area (at the f32 positions written) and the other diagonal,
//! or a fan from another face vertex, would not, that one is taken. Either way every new
//! edge is one no other polygon can have (a diagonal joins two cells that share only this
//! grid edge; a face vertex belongs to exactly two polygons, and
//! their other vertices differ), so triangulating never makes an edge non-manifold. The
//! winding is kept, so every triangle's normal points from `back` into `front`.
//!
//! **The box closure.** Besides the interface mesh a piece carries the faces that close the
//! surrounding material at the volume's box ([`MeshPiece::closure_quads`], with the vertices
//! only they use, [`MeshPiece::closure_vertices`]; see [`crate::stage::contour`]). They are
//! welded and triangulated by the same rules, in the same global orders, and handed to
//! [`MeshOut::closure_vertex`] / [`MeshOut::closure_face`], which the interface writers
//! (PLY, VTP, OBJ) ignore: only the per-material solids ([`Solids`], the STL files) use them.
//! Closure vertices are numbered after all interface vertices. The contouring emits them only
//! when asked ([`crate::stage::contour::ContourParams::closure`]), so pieces without them
//! merge into the same interface mesh, and the solids need pieces contoured with them.

use super::{Frame, Mesh, MeshError};
use crate::geom::{dot, norm, triangle_normal};

/// Marks an absent face vertex in [`Quad::splits`].
pub const NO_VERTEX: u64 = u64::MAX;

/// Which side of a face lies outside the volume: faces on the volume's box (the caps that
/// close a material where it meets the box, and the box closure) have one side in the
/// virtual layer of grid points around the volume.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Beyond {
    /// Both sides are inside the volume: an interface between two materials.
    #[default]
    Neither,
    /// The `back` side is outside the volume.
    Back,
    /// The `front` side is outside the volume.
    Front,
}

/// The label of the outside of the volume in [`Solids`]: faces on the volume's box have it
/// on their outer side. Never a material (there are at most 255, numbered 0 to 254).
pub const OUTSIDE: u8 = u8::MAX;

/// The polygon dual to one crossed grid edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Quad {
    /// Global id of the grid edge (orders the faces of the mesh).
    pub edge: u64,
    /// Keys of the vertices of the four cells around the edge, counter-clockwise seen from
    /// the `front` side (so the normal points from `back` into `front`).
    pub cells: [u64; 4],
    /// `splits[i]`: key of the face vertex between `cells[i]` and `cells[(i + 1) % 4]`, or
    /// [`NO_VERTEX`].
    pub splits: [u64; 4],
    pub front: u8,
    pub back: u8,
    /// Whether one side is outside the volume (a face on the volume's box).
    pub beyond: Beyond,
}

/// What one brick contributes: the vertices it owns and the polygons of the grid edges it
/// owns, and the same for the box closure of the surrounding material.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeshPiece {
    /// `(key, position in voxel units)`, ascending key.
    pub vertices: Vec<(u64, [f64; 3])>,
    /// Ascending `edge`.
    pub quads: Vec<Quad>,
    /// Vertices used by the box closure alone, `(key, position)`, ascending key (keys
    /// distinct from every key of `vertices`). Empty unless the contouring was asked for
    /// the closure.
    pub closure_vertices: Vec<(u64, [f64; 3])>,
    /// The box closure's polygons, ascending `edge`; their `cells` and `splits` may name keys
    /// of `vertices` and of `closure_vertices` (of this piece or another).
    pub closure_quads: Vec<Quad>,
}

impl MeshPiece {
    /// A copy of the vertices alone: all that [`Pass::Vertices`] reads.
    pub fn vertices_only(&self) -> MeshPiece {
        MeshPiece {
            vertices: self.vertices.clone(),
            closure_vertices: self.closure_vertices.clone(),
            ..MeshPiece::default()
        }
    }
}

/// Which of its two passes over a slab [`merge_slabs`] asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pass {
    /// Only the pieces' vertices are read; the slab is asked for again.
    Vertices,
    /// Vertices and polygons; the slab's last read.
    Faces,
}

/// Collects pieces (in any order) and welds them.
#[derive(Default)]
pub struct Merger {
    whole: MeshPiece,
}

impl Merger {
    pub fn new() -> Merger {
        Merger::default()
    }

    pub fn push(&mut self, piece: MeshPiece) {
        self.whole.vertices.extend(piece.vertices);
        self.whole.quads.extend(piece.quads);
        self.whole.closure_vertices.extend(piece.closure_vertices);
        self.whole.closure_quads.extend(piece.closure_quads);
    }

    /// Welds, triangulates and maps to physical coordinates through `frame`.
    pub fn finish(self, frame: &Frame) -> Result<Mesh, MeshError> {
        let mut mesh = Mesh::default();
        self.finish_into(frame, &mut mesh)?;
        Ok(mesh)
    }

    /// Welds into any [`MeshOut`] (a [`Solids`] to have the box closure too).
    pub fn finish_into(self, frame: &Frame, out: &mut dyn MeshOut) -> Result<(), MeshError> {
        let mut whole = self.whole;
        let totals = Totals::of(&whole);
        merge_slabs(1, totals, frame, out, |_, pass| {
            Ok::<_, MeshError>(vec![match pass {
                Pass::Vertices => whole.vertices_only(),
                Pass::Faces => std::mem::take(&mut whole),
            }])
        })
    }
}

/// Where a merged mesh goes, vertex by vertex and then face by face (a file written as
/// it streams, or a [`Mesh`] in memory).
///
/// The interface mesh is `begin`, the vertices, then the faces; a face on the volume's box
/// comes through [`MeshOut::box_face`] (by default an ordinary face). Among the vertices
/// and faces come the box closure's ([`MeshOut::closure_vertex`], numbered after the
/// interface vertices, and [`MeshOut::closure_face`]), which by default go nowhere.
pub trait MeshOut {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError>;
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError>;
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError>;
    /// A face of the interface mesh on the volume's box: the side `beyond` says lies
    /// outside the volume (its label is the surrounding material's).
    fn box_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        let _ = beyond;
        self.face(t, front, back)
    }
    /// A vertex of the box closure alone.
    fn closure_vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        let _ = p;
        Ok(())
    }
    /// A face of the box closure: the surrounding material (both labels) against the
    /// outside on the side `beyond`.
    fn closure_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        let _ = (t, front, back, beyond);
        Ok(())
    }
}

/// Every material as a solid: the interface mesh with the outside of the volume labelled
/// [`OUTSIDE`] on the faces on the box, and the box closure of the surrounding material
/// appended (its vertices after the interface vertices, its faces after the interface
/// faces). Each material's faces ([`Mesh::outward_faces`]) then bound exactly that
/// material's region of the volume: a closed surface enclosing its volume, which is what
/// the STL files hold.
#[derive(Default)]
pub struct Solids {
    mesh: Mesh,
    closure_vertices: Vec<[f32; 3]>,
    closure: Mesh,
}

impl Solids {
    pub fn new() -> Solids {
        Solids::default()
    }

    /// The solids as one mesh (materials and [`OUTSIDE`]).
    pub fn finish(self) -> Mesh {
        let mut m = self.mesh;
        m.vertices.extend(self.closure_vertices);
        m.faces.extend(self.closure.faces);
        m.front.extend(self.closure.front);
        m.back.extend(self.closure.back);
        m
    }
}

/// `(front, back)` with the side beyond the volume relabelled [`OUTSIDE`].
fn outside_labels(front: u8, back: u8, beyond: Beyond) -> (u8, u8) {
    match beyond {
        Beyond::Neither => (front, back),
        Beyond::Back => (front, OUTSIDE),
        Beyond::Front => (OUTSIDE, back),
    }
}

impl MeshOut for Solids {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.mesh.begin(vertices, faces)
    }
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.mesh.vertex(p)
    }
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        self.mesh.face(t, front, back)
    }
    fn box_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        let (f, b) = outside_labels(front, back, beyond);
        self.mesh.face(t, f, b)
    }
    fn closure_vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.closure_vertices.push(p);
        Ok(())
    }
    fn closure_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        let (f, b) = outside_labels(front, back, beyond);
        self.closure.face(t, f, b)
    }
}

impl MeshOut for Mesh {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.vertices.reserve(vertices as usize);
        self.faces.reserve(faces as usize);
        self.front.reserve(faces as usize);
        self.back.reserve(faces as usize);
        Ok(())
    }
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.vertices.push(p);
        Ok(())
    }
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        self.faces.push(t);
        self.front.push(front);
        self.back.push(back);
        Ok(())
    }
}

/// Both sinks fed by one merge, each call to both in turn: a file written as it streams and
/// the per-material solids kept for a report.
pub struct Tee<'a>(pub &'a mut dyn MeshOut, pub &'a mut dyn MeshOut);

impl MeshOut for Tee<'_> {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.0.begin(vertices, faces)?;
        self.1.begin(vertices, faces)
    }
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.0.vertex(p)?;
        self.1.vertex(p)
    }
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        self.0.face(t, front, back)?;
        self.1.face(t, front, back)
    }
    fn box_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        self.0.box_face(t, front, back, beyond)?;
        self.1.box_face(t, front, back, beyond)
    }
    fn closure_vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.0.closure_vertex(p)?;
        self.1.closure_vertex(p)
    }
    fn closure_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        self.0.closure_face(t, front, back, beyond)?;
        self.1.closure_face(t, front, back, beyond)
    }
}

/// The vertex and triangle counts of pieces, known before they are merged (a PLY header
/// comes first).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Totals {
    pub vertices: u64,
    pub triangles: u64,
}

impl Totals {
    pub fn of(p: &MeshPiece) -> Totals {
        Totals {
            vertices: p.vertices.len() as u64,
            triangles: p
                .quads
                .iter()
                .map(|q| 2 + q.splits.iter().filter(|&&s| s != NO_VERTEX).count() as u64)
                .sum(),
        }
    }
}

impl std::ops::AddAssign for Totals {
    fn add_assign(&mut self, o: Totals) {
        self.vertices += o.vertices;
        self.triangles += o.triangles;
    }
}

/// One slab's vertices, ascending key, with the global index of the first.
#[derive(Default)]
struct SlabVertices {
    base: u64,
    keys: Vec<u64>,
    phys: Vec<[f64; 3]>,
    written: Vec<[f32; 3]>,
}

impl SlabVertices {
    /// The interface vertices and the closure vertices of a slab's pieces (taken out of
    /// them), numbered from `bases[0]` and `bases[1]`.
    fn both(
        pieces: &mut [MeshPiece],
        bases: [u64; 2],
        frame: &Frame,
    ) -> Result<(SlabVertices, SlabVertices), MeshError> {
        let v = pieces
            .iter_mut()
            .flat_map(|p| std::mem::take(&mut p.vertices))
            .collect();
        let c = pieces
            .iter_mut()
            .flat_map(|p| std::mem::take(&mut p.closure_vertices))
            .collect();
        Ok((
            SlabVertices::of(v, bases[0], frame)?,
            SlabVertices::of(c, bases[1], frame)?,
        ))
    }

    fn of(
        mut v: Vec<(u64, [f64; 3])>,
        base: u64,
        frame: &Frame,
    ) -> Result<SlabVertices, MeshError> {
        // Keys are unique, so an unstable sort is deterministic.
        v.sort_unstable_by_key(|v| v.0);
        if let Some(w) = v.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(MeshError::DuplicateKey { key: w[0].0 });
        }
        let phys: Vec<[f64; 3]> = v.iter().map(|v| frame.to_physical(v.1)).collect();
        Ok(SlabVertices {
            base,
            keys: v.iter().map(|v| v.0).collect(),
            written: phys.iter().map(|p| p.map(|x| x as f32)).collect(),
            phys,
        })
    }

    fn find(&self, key: u64) -> Option<usize> {
        self.keys.binary_search(&key).ok()
    }
}

/// Welds pieces slab by slab into `out` (STYLE.md 7: count → prefix → fill). Slab `s`
/// holds the pieces of the bricks of the `s`-th layer of bricks in z; `load(s, pass)` gives
/// them (from memory or from disk) and is called twice per slab, first for
/// [`Pass::Vertices`] (the quads may be left out), then for [`Pass::Faces`]. Every key of slab `s` is smaller than every key of slab `s + 1`,
/// and a polygon of slab `s` refers only to vertices of slabs `s − 1` and `s` (the cells
/// around a grid edge lie at or below it), so two slabs are in memory at a time and the
/// bytes are those of one merge of everything: vertex `i` is the `i`-th smallest key,
/// faces follow the grid-edge ids.
pub fn merge_slabs<E: From<MeshError>>(
    slabs: usize,
    totals: Totals,
    frame: &Frame,
    out: &mut dyn MeshOut,
    mut load: impl FnMut(usize, Pass) -> Result<Vec<MeshPiece>, E>,
) -> Result<(), E> {
    if totals.vertices > u32::MAX as u64 {
        return Err(MeshError::TooManyVertices {
            count: totals.vertices,
        }
        .into());
    }
    out.begin(totals.vertices, totals.triangles)?;
    // Vertices: the interface vertices in key order, the closure's numbered after all of
    // them (also in key order).
    let mut bases = Vec::with_capacity(slabs + 1);
    let (mut base, mut closure_base) = (0u64, totals.vertices);
    let (mut last_key, mut last_closure_key) = (None, None);
    for s in 0..slabs {
        let mut pieces = load(s, Pass::Vertices)?;
        let (v, c) = SlabVertices::both(&mut pieces, [base, closure_base], frame)?;
        for (v, last) in [(&v, &mut last_key), (&c, &mut last_closure_key)] {
            if let (Some(k), Some(&first)) = (*last, v.keys.first())
                && first <= k
            {
                return Err(MeshError::DuplicateKey { key: first }.into());
            }
            *last = v.keys.last().copied().or(*last);
        }
        for p in &v.written {
            out.vertex(*p)?;
        }
        for p in &c.written {
            out.closure_vertex(*p)?;
        }
        bases.push([base, closure_base]);
        base += v.keys.len() as u64;
        closure_base += c.keys.len() as u64;
    }
    if base != totals.vertices {
        return Err(MeshError::Count {
            what: "vertices",
            expected: totals.vertices,
            found: base,
        }
        .into());
    }
    if closure_base - totals.vertices > u32::MAX as u64 - totals.vertices {
        return Err(MeshError::TooManyVertices {
            count: closure_base,
        }
        .into());
    }
    // Faces.
    let mut prev = [SlabVertices::default(), SlabVertices::default()];
    let mut last_edge = [None, None];
    let mut faces = 0u64;
    let mut tris = Vec::with_capacity(6);
    for (s, &slab_bases) in bases.iter().enumerate() {
        let mut pieces = load(s, Pass::Faces)?;
        let (v, c) = SlabVertices::both(&mut pieces, slab_bases, frame)?;
        let cur = [v, c];
        let lookup = |key: u64| -> Option<VertexAt> {
            cur.iter().chain(&prev).find_map(|slab| {
                let i = slab.find(key)?;
                Some(((slab.base + i as u64) as u32, slab.phys[i], slab.written[i]))
            })
        };
        for closure in [false, true] {
            let mut quads: Vec<Quad> = pieces
                .iter_mut()
                .flat_map(|p| {
                    std::mem::take(if closure {
                        &mut p.closure_quads
                    } else {
                        &mut p.quads
                    })
                })
                .collect();
            quads.sort_unstable_by_key(|q| q.edge);
            let last = &mut last_edge[closure as usize];
            for q in &quads {
                if last.is_some_and(|e| e >= q.edge) {
                    return Err(MeshError::DuplicateFace { edge: q.edge }.into());
                }
                *last = Some(q.edge);
                tris.clear();
                triangulate(q, &lookup, closure, &mut tris)?;
                for &t in &tris {
                    match (closure, q.beyond) {
                        (true, _) => out.closure_face(t, q.front, q.back, q.beyond)?,
                        (false, Beyond::Neither) => out.face(t, q.front, q.back)?,
                        (false, b) => out.box_face(t, q.front, q.back, b)?,
                    }
                }
                if !closure {
                    faces += tris.len() as u64;
                }
            }
        }
        prev = cur;
    }
    if faces != totals.triangles {
        return Err(MeshError::Count {
            what: "triangles",
            expected: totals.triangles,
            found: faces,
        }
        .into());
    }
    Ok(())
}

/// The two splits of a quad whose normals' cosines differ by less than this are equally
/// planar, and the shorter diagonal decides.
const PLANAR: f64 = 1e-9;

/// A vertex as the triangulation sees it: global index, physical position, position as
/// written.
type VertexAt = (u32, [f64; 3], [f32; 3]);

/// The triangles of one polygon (see the module doc), as global vertex indices.
/// `lookup(key)` gives a vertex's index, physical position and position as written.
///
/// `closure`: a box-closure polygon, whose diagonals no other polygon of the same solid can
/// hold (every polygon meeting two of its cells crosses their shared face along the
/// closure polygon's own edge there), so where every fan from a face vertex makes a
/// zero-area triangle, a fan from any of its vertices that does not is taken.
fn triangulate(
    q: &Quad,
    lookup: &dyn Fn(u64) -> Option<VertexAt>,
    closure: bool,
    tris: &mut Vec<[u32; 3]>,
) -> Result<(), MeshError> {
    // (index, key, physical, written) around the polygon.
    let mut poly: Vec<(u32, u64, [f64; 3], [f32; 3])> = Vec::with_capacity(8);
    let at = |key: u64, poly: &mut Vec<_>| -> Result<(), MeshError> {
        let (i, p, w) = lookup(key).ok_or(MeshError::MissingVertex { key, edge: q.edge })?;
        poly.push((i, key, p, w));
        Ok(())
    };
    // Positions of the face vertices in the polygon.
    let mut at_split = [0usize; 4];
    let mut splits = 0;
    for i in 0..4 {
        at(q.cells[i], &mut poly)?;
        if q.splits[i] != NO_VERTEX {
            at_split[splits] = poly.len();
            splits += 1;
            at(q.splits[i], &mut poly)?;
        }
    }
    let flat = |t: [usize; 3]| zero_area(t.map(|k| poly[k].3));
    let n = poly.len();
    if splits == 0 {
        let d02 = dist2(poly[0].2, poly[2].2);
        let d13 = dist2(poly[1].2, poly[3].2);
        // The cosine between the normals of a split's two triangles.
        let agree = |t: [[usize; 3]; 2]| {
            let n = t.map(|t| triangle_normal(t.map(|k| poly[k].2)));
            dot(n[0], n[1]) / (norm(n[0]) * norm(n[1]))
        };
        let (a02, a13) = (agree([[0, 1, 2], [0, 2, 3]]), agree([[1, 2, 3], [1, 3, 0]]));
        let mut cut02 = if a02.is_finite() && a13.is_finite() && (a02 - a13).abs() > PLANAR {
            a02 > a13
        } else if d02 != d13 {
            d02 < d13
        } else {
            // The diagonal holding the smallest key.
            let k = (0..4).min_by_key(|&i| poly[i].1).unwrap_or(0);
            k % 2 == 0
        };
        let split = |cut02: bool| {
            if cut02 {
                [[0, 1, 2], [0, 2, 3]]
            } else {
                [[1, 2, 3], [1, 3, 0]]
            }
        };
        // Never a zero-area triangle where the other diagonal avoids it.
        if split(cut02).iter().any(|&t| flat(t)) && !split(!cut02).iter().any(|&t| flat(t)) {
            cut02 = !cut02;
        }
        for t in split(cut02) {
            tris.push(t.map(|k| poly[k].0));
        }
    } else {
        let fan = |s: usize| -> Vec<[usize; 3]> {
            (1..n - 1)
                .map(|i| [s, (s + i) % n, (s + i + 1) % n])
                .collect()
        };
        let mut best = fan(at_split[0]);
        // Never a zero-area triangle where a fan from another face vertex avoids it (fans
        // from face vertices are the triangulations that keep every new edge unique).
        if best.iter().any(|&t| flat(t)) {
            let others = if closure { 0..n } else { 0..0 };
            for s in at_split[1..splits].iter().copied().chain(others) {
                let alt = fan(s);
                if !alt.iter().any(|&t| flat(t)) {
                    best = alt;
                    break;
                }
            }
        }
        for t in best {
            tris.push(t.map(|k| poly[k].0));
        }
    }
    Ok(())
}

/// Welds `pieces` into one mesh (see the module doc for the orders).
pub fn merge(
    pieces: impl IntoIterator<Item = MeshPiece>,
    frame: &Frame,
) -> Result<Mesh, MeshError> {
    let mut m = Merger::new();
    for p in pieces {
        m.push(p);
    }
    m.finish(frame)
}

/// Welds `pieces` into the per-material solids: [`Solids`], box closure included (the
/// pieces must be contoured with [`crate::stage::contour::ContourParams::closure`], or the
/// surrounding material stays open at the box).
pub fn solids(
    pieces: impl IntoIterator<Item = MeshPiece>,
    frame: &Frame,
) -> Result<Mesh, MeshError> {
    let mut m = Merger::new();
    for p in pieces {
        m.push(p);
    }
    let mut out = Solids::new();
    m.finish_into(frame, &mut out)?;
    Ok(out.finish())
}

/// Whether a triangle has exactly zero area at the positions written (f32; the products
/// of f32 differences are exact in f64, so the test is exact).
fn zero_area(p: [[f32; 3]; 3]) -> bool {
    let d = |k: usize, i: usize| p[k][i] as f64 - p[0][i] as f64;
    d(1, 1) * d(2, 2) == d(1, 2) * d(2, 1)
        && d(1, 2) * d(2, 0) == d(1, 0) * d(2, 2)
        && d(1, 0) * d(2, 1) == d(1, 1) * d(2, 0)
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(edge: u64, cells: [u64; 4]) -> Quad {
        Quad {
            edge,
            cells,
            splits: [NO_VERTEX; 4],
            front: 1,
            back: 0,
            beyond: Beyond::Neither,
        }
    }

    #[test]
    fn vertices_follow_keys_and_faces_follow_edges_whatever_the_piece_order() {
        let a = MeshPiece {
            vertices: vec![(10, [0.0, 0.0, 0.0]), (30, [1.0, 0.0, 0.0])],
            quads: vec![quad(7, [10, 30, 40, 20])],
            ..MeshPiece::default()
        };
        let b = MeshPiece {
            vertices: vec![(20, [0.0, 1.0, 0.0]), (40, [1.0, 1.2, 0.0])],
            quads: vec![quad(3, [20, 40, 30, 10])],
            ..MeshPiece::default()
        };
        let f = Frame::voxel();
        let m1 = merge([a.clone(), b.clone()], &f).unwrap();
        let m2 = merge([b, a], &f).unwrap();
        assert_eq!(m1, m2);
        assert_eq!(
            m1.vertices,
            vec![
                [0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.2, 0.0]
            ]
        );
        // Edge 3 first. Its quad (20,40,30,10) = indices (1,3,2,0): diagonals 1–2 (√2) and
        // 3–0 (√2.44): cut along 1–2, keeping the winding.
        assert_eq!(m1.faces[0], [1, 3, 2]);
        assert_eq!(m1.faces[1], [1, 2, 0]);
        assert_eq!(m1.faces.len(), 4);
    }

    #[test]
    fn a_bent_quad_is_cut_along_the_diagonal_that_does_not_fold_it() {
        // A quad folded along 0–2: vertex 3 lies back over the triangle (0, 1, 2), so the cut
        // 0–2, although the shorter diagonal, gives two triangles whose normals are 150°
        // apart (a fold); the cut 1–3 gives two 107° apart.
        let (c, sn) = (150f64.to_radians().cos(), 150f64.to_radians().sin());
        let piece = MeshPiece {
            vertices: vec![
                (10, [0.0, 0.0, 0.0]),
                (11, [3.0, -2.5, 0.0]),
                (12, [1.0, 1.0, 0.0]),
                // Rotated 150° about the 0–2 axis from (−0.9, 1.2, 0)'s side.
                (13, {
                    let (u, v) = (
                        [0.5f64.sqrt(), 0.5f64.sqrt(), 0.0],
                        [-0.5f64.sqrt(), 0.5f64.sqrt(), 0.0],
                    );
                    let (a, b) = (0.15, 1.0);
                    let w = [0.0, 0.0, 1.0];
                    std::array::from_fn(|k| a * u[k] + b * (c * v[k] + sn * w[k]))
                }),
            ],
            quads: vec![quad(0, [10, 11, 12, 13])],
            ..MeshPiece::default()
        };
        let m = merge([piece.clone()], &Frame::voxel()).unwrap();
        let d02 = dist2([0.0; 3], [1.0, 1.0, 0.0]);
        assert!(
            d02 < dist2([3.0, -2.5, 0.0], piece.vertices[3].1),
            "0–2 is the shorter diagonal"
        );
        assert_eq!(m.faces, vec![[1, 2, 3], [1, 3, 0]], "cut 1–3");
        assert_eq!(crate::mesh::check(&m).folded_edges(), 0);
    }

    #[test]
    fn a_tie_between_diagonals_goes_to_the_smallest_key() {
        let square = |keys: [u64; 4]| MeshPiece {
            vertices: vec![
                (keys[0], [0.0, 0.0, 0.0]),
                (keys[1], [1.0, 0.0, 0.0]),
                (keys[2], [1.0, 1.0, 0.0]),
                (keys[3], [0.0, 1.0, 0.0]),
            ],
            quads: vec![quad(0, keys)],
            ..MeshPiece::default()
        };
        let m = merge([square([5, 1, 7, 9])], &Frame::voxel()).unwrap();
        // Key 1 (cells[1]) is smallest: cut 1–3. Indices: 5→1, 1→0, 7→2, 9→3.
        assert_eq!(m.faces, vec![[0, 2, 3], [0, 3, 1]]);
        let m = merge([square([1, 5, 7, 9])], &Frame::voxel()).unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn the_shorter_diagonal_yields_to_one_without_a_zero_area_triangle() {
        let p = MeshPiece {
            vertices: vec![
                (1, [0.0, 0.0, 0.0]),
                (2, [1.0, 0.0, 0.0]),
                (3, [2.0, 0.0, 0.0]),
                (4, [1.0, 5.0, 0.0]),
            ],
            quads: vec![quad(0, [1, 2, 3, 4])],
            ..MeshPiece::default()
        };
        let m = merge([p], &Frame::voxel()).unwrap();
        assert_eq!(m.faces, vec![[1, 2, 3], [1, 3, 0]]);
    }

    #[test]
    fn a_polygon_with_face_vertices_is_fanned_from_the_first() {
        let p = MeshPiece {
            vertices: vec![
                (1, [0.0, 0.0, 0.0]),
                (2, [1.0, 0.0, 0.0]),
                (3, [1.0, 1.0, 0.0]),
                (4, [0.0, 1.0, 0.0]),
                (5, [0.5, -0.1, 0.0]),
            ],
            quads: vec![Quad {
                splits: [5, NO_VERTEX, NO_VERTEX, NO_VERTEX],
                ..quad(0, [1, 2, 3, 4])
            }],
            ..MeshPiece::default()
        };
        let m = merge([p], &Frame::voxel()).unwrap();
        assert_eq!(m.faces, vec![[4, 1, 2], [4, 2, 3], [4, 3, 0]]);
    }

    #[test]
    fn a_key_emitted_twice_or_missing_is_an_error() {
        let a = MeshPiece {
            vertices: vec![(1, [0.0; 3])],
            quads: vec![],
            ..MeshPiece::default()
        };
        assert!(matches!(
            merge([a.clone(), a], &Frame::voxel()),
            Err(MeshError::DuplicateKey { key: 1 })
        ));
        let b = MeshPiece {
            vertices: vec![(1, [0.0; 3]), (2, [0.0; 3]), (3, [0.0; 3])],
            quads: vec![quad(9, [1, 2, 3, 4])],
            ..MeshPiece::default()
        };
        assert!(matches!(
            merge([b], &Frame::voxel()),
            Err(MeshError::MissingVertex { key: 4, edge: 9 })
        ));
    }

    #[test]
    fn positions_go_through_the_frame() {
        let p = MeshPiece {
            vertices: vec![(1, [1.0, 2.0, 3.0])],
            quads: vec![],
            ..MeshPiece::default()
        };
        let f = Frame {
            origin: [1.0, 1.0, 1.0],
            spacing: [0.5, 0.25, 2.0],
        };
        assert_eq!(merge([p], &f).unwrap().vertices, vec![[1.5, 1.5, 7.0]]);
    }
}
