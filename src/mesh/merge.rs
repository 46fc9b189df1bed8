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
//! Streaming: each piece lists its vertices in ascending key order and its polygons in
//! ascending edge order, so a merge that spills may write every piece as two sorted runs
//! and k-way merge them; [`Merger`] keeps them in memory and sorts once.
//!
//! Triangulation. A polygon is the quad of the four cell vertices around its edge,
//! counter-clockwise seen from `front`, with at most one *face vertex* inserted between
//! two consecutive cell vertices (where the contouring splits an ambiguous face). A plain
//! quad is cut along its shorter diagonal (physical length; a tie goes to the diagonal that
//! holds the smallest key); a polygon with face vertices is fanned from its first face
//! vertex. Where that would make a triangle of exactly zero area (at the f32 positions
//! written) and the other diagonal, or a fan from another face vertex, would not, that one
//! is taken. Either way every new edge is one no other polygon can have (a diagonal joins two
//! cells that share only this grid edge; a face vertex belongs to exactly two polygons, and
//! their other vertices differ), so triangulating never makes an edge non-manifold. The
//! winding is kept, so every triangle's normal points from `back` into `front`.

use super::{Frame, Mesh, MeshError};

/// Marks an absent face vertex in [`Quad::splits`].
pub const NO_VERTEX: u64 = u64::MAX;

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
}

/// What one brick contributes: the vertices it owns and the polygons of the grid edges it
/// owns.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeshPiece {
    /// `(key, position in voxel units)`, ascending key.
    pub vertices: Vec<(u64, [f64; 3])>,
    /// Ascending `edge`.
    pub quads: Vec<Quad>,
}

/// Collects pieces (in any order) and welds them.
#[derive(Default)]
pub struct Merger {
    vertices: Vec<(u64, [f64; 3])>,
    quads: Vec<Quad>,
}

impl Merger {
    pub fn new() -> Merger {
        Merger::default()
    }

    pub fn push(&mut self, piece: MeshPiece) {
        self.vertices.extend(piece.vertices);
        self.quads.extend(piece.quads);
    }

    /// Welds, triangulates and maps to physical coordinates through `frame`.
    pub fn finish(mut self, frame: &Frame) -> Result<Mesh, MeshError> {
        // Keys are unique, so an unstable sort is deterministic.
        self.vertices.sort_unstable_by_key(|v| v.0);
        if let Some(w) = self.vertices.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(MeshError::DuplicateKey { key: w[0].0 });
        }
        if self.vertices.len() as u64 > u32::MAX as u64 {
            return Err(MeshError::TooManyVertices {
                count: self.vertices.len() as u64,
            });
        }
        self.quads.sort_unstable_by_key(|q| q.edge);
        if let Some(w) = self.quads.windows(2).find(|w| w[0].edge == w[1].edge) {
            return Err(MeshError::DuplicateFace { edge: w[0].edge });
        }

        let keys: Vec<u64> = self.vertices.iter().map(|v| v.0).collect();
        let phys: Vec<[f64; 3]> = self
            .vertices
            .iter()
            .map(|v| frame.to_physical(v.1))
            .collect();
        let index = |key: u64, edge: u64| -> Result<u32, MeshError> {
            keys.binary_search(&key)
                .map(|i| i as u32)
                .map_err(|_| MeshError::MissingVertex { key, edge })
        };

        let mut mesh = Mesh {
            vertices: phys.iter().map(|p| p.map(|x| x as f32)).collect(),
            faces: Vec::with_capacity(self.quads.len() * 2),
            front: Vec::with_capacity(self.quads.len() * 2),
            back: Vec::with_capacity(self.quads.len() * 2),
        };
        let mut poly: Vec<(u32, u64)> = Vec::with_capacity(8);
        for q in &self.quads {
            poly.clear();
            // Positions of the face vertices in the polygon.
            let mut at_split = [0usize; 4];
            let mut splits = 0;
            for i in 0..4 {
                poly.push((index(q.cells[i], q.edge)?, q.cells[i]));
                if q.splits[i] != NO_VERTEX {
                    at_split[splits] = poly.len();
                    splits += 1;
                    poly.push((index(q.splits[i], q.edge)?, q.splits[i]));
                }
            }
            let first_split = (splits > 0).then_some(at_split[0]);
            let verts = &mesh.vertices;
            let flat = |t: [u32; 3]| zero_area(t.map(|i| verts[i as usize]));
            let mut tris = [[0u32; 3]; 6];
            let n = poly.len();
            match first_split {
                None => {
                    let v = [poly[0].0, poly[1].0, poly[2].0, poly[3].0];
                    let d02 = dist2(phys[v[0] as usize], phys[v[2] as usize]);
                    let d13 = dist2(phys[v[1] as usize], phys[v[3] as usize]);
                    let mut cut02 = if d02 != d13 {
                        d02 < d13
                    } else {
                        // The diagonal holding the smallest key.
                        let k = (0..4).min_by_key(|&i| poly[i].1).unwrap_or(0);
                        k % 2 == 0
                    };
                    let split = |cut02: bool| {
                        if cut02 {
                            [[v[0], v[1], v[2]], [v[0], v[2], v[3]]]
                        } else {
                            [[v[1], v[2], v[3]], [v[1], v[3], v[0]]]
                        }
                    };
                    // Never a zero-area triangle where the other diagonal avoids it.
                    if split(cut02).iter().any(|&t| flat(t))
                        && !split(!cut02).iter().any(|&t| flat(t))
                    {
                        cut02 = !cut02;
                    }
                    tris[..2].copy_from_slice(&split(cut02));
                }
                Some(s) => {
                    let fan = |s: usize, out: &mut [[u32; 3]]| {
                        for i in 1..n - 1 {
                            out[i - 1] = [poly[s].0, poly[(s + i) % n].0, poly[(s + i + 1) % n].0];
                        }
                    };
                    fan(s, &mut tris);
                    // Never a zero-area triangle where a fan from another face vertex avoids
                    // it (fans from face vertices are the triangulations that keep every new
                    // edge unique).
                    if tris[..n - 2].iter().any(|&t| flat(t)) {
                        let mut alt = [[0u32; 3]; 6];
                        for &at in &at_split[1..splits] {
                            fan(at, &mut alt);
                            if !alt[..n - 2].iter().any(|&t| flat(t)) {
                                tris = alt;
                                break;
                            }
                        }
                    }
                }
            }
            let count = if first_split.is_none() { 2 } else { n - 2 };
            for t in &tris[..count] {
                mesh.faces.push(*t);
                mesh.front.push(q.front);
                mesh.back.push(q.back);
            }
        }
        Ok(mesh)
    }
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
        }
    }

    #[test]
    fn vertices_follow_keys_and_faces_follow_edges_whatever_the_piece_order() {
        let a = MeshPiece {
            vertices: vec![(10, [0.0, 0.0, 0.0]), (30, [1.0, 0.0, 0.0])],
            quads: vec![quad(7, [10, 30, 40, 20])],
        };
        let b = MeshPiece {
            vertices: vec![(20, [0.0, 1.0, 0.0]), (40, [1.0, 1.2, 0.0])],
            quads: vec![quad(3, [20, 40, 30, 10])],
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
    fn a_tie_between_diagonals_goes_to_the_smallest_key() {
        let square = |keys: [u64; 4]| MeshPiece {
            vertices: vec![
                (keys[0], [0.0, 0.0, 0.0]),
                (keys[1], [1.0, 0.0, 0.0]),
                (keys[2], [1.0, 1.0, 0.0]),
                (keys[3], [0.0, 1.0, 0.0]),
            ],
            quads: vec![quad(0, keys)],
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
        };
        let m = merge([p], &Frame::voxel()).unwrap();
        assert_eq!(m.faces, vec![[4, 1, 2], [4, 2, 3], [4, 3, 0]]);
    }

    #[test]
    fn a_key_emitted_twice_or_missing_is_an_error() {
        let a = MeshPiece {
            vertices: vec![(1, [0.0; 3])],
            quads: vec![],
        };
        assert!(matches!(
            merge([a.clone(), a], &Frame::voxel()),
            Err(MeshError::DuplicateKey { key: 1 })
        ));
        let b = MeshPiece {
            vertices: vec![(1, [0.0; 3]), (2, [0.0; 3]), (3, [0.0; 3])],
            quads: vec![quad(9, [1, 2, 3, 4])],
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
        };
        let f = Frame {
            origin: [1.0, 1.0, 1.0],
            spacing: [0.5, 0.25, 2.0],
        };
        assert_eq!(merge([p], &f).unwrap().vertices, vec![[1.5, 1.5, 7.0]]);
    }
}
