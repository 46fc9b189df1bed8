//! Step 3's polygonisation (METHOD.md, "Dual Contouring on the input grid"): multi-material
//! dual contouring of a label field on the input grid, with a manifold guarantee, one brick
//! at a time, seamed by global keys.
//!
//! Input: a label `l(p)` per grid point and the implicit functions `f_j` (through
//! [`ImplicitField`]). Output: a [`MeshPiece`] per brick, welded by [`crate::mesh::merge`].
//!
//! **Crossings.** A grid edge `(v1, v2)` is crossed when `j1 = l(v1) ≠ j2 = l(v2)`. Its
//! crossing is the zero of the linear interpolation of `h = f_j1 − f_j2`:
//! `x = v1 + t·(v2 − v1)`, `t = a / (a + b)`, `a = f_j1(v1) − f_j2(v1)`,
//! `b = f_j2(v2) − f_j1(v2)` — METHOD.md's formula. Where an `f` is undefined, `x` is the
//! edge midpoint (counted: [`ContourStats::midpoint_fallbacks`]); where the labels disagree
//! with the `f`s (`a < 0` or `b < 0`), `t` is clamped into the edge (counted:
//! `inconsistent_crossings`). `t` is kept in `[CROSSING_MARGIN, 1 − CROSSING_MARGIN]` so no
//! crossing sits on a grid point. Its normal is `∇(f_j1 − f_j2)(x)`, or the edge direction
//! where a gradient is undefined or zero (counted: `normal_fallbacks`).
//!
//! **Patches (the manifold guarantee, beyond the paper).** One vertex per cell makes a
//! material's boundary non-manifold in ambiguous cells, so a cell gets one vertex per
//! *patch*. On each of the cell's six faces the crossed edges are linked by the *face rule*,
//! which depends on that face's four labels only, so the two cells sharing a face agree:
//!
//! * a face is *ambiguous* when one diagonal pair of corners carries one label and each of
//!   the other two corners a different one (`A,x,A,y` around the face, `x, y ≠ A`). Then
//!   the pair `A` is connected across the face and the other two corners are cut off, each
//!   linking its own two edges — except on a two-label checkerboard `A,B,A,B`, where the
//!   pair with the *larger* label is the connected one. (For `x ≠ y` connecting `A` is
//!   forced: cutting `A` would meet four materials in one point and join both of `A`'s
//!   segments into one patch on both sides of the face, which is non-manifold for `A`.)
//! * on every other face all crossed edges are linked (one interface component: a single
//!   curve, or curves meeting in a junction point).
//!
//! The patches are the connected components of the cell's crossed edges under these links
//! (numbered by their lowest local edge). Every patch has at least three edges, so a cell
//! has at most four. For each material `j` every face component holds 0 or 2 of the edges
//! with `j` on one side, so every mesh edge across a face is used by exactly two of `j`'s
//! faces — unless an ambiguous face's two components belong to the same patch on *both*
//! sides (a thin tube through the face), which would give four. There, and only there, the
//! face gets a *face vertex* per component (at the midpoint of the component's two
//! crossings, on the face), and the polygons of those edges go through it. The decision
//! needs only the labels of the two cells, which every brick that touches the face has.
//!
//! **Cell vertex.** Each patch's vertex minimises the QEF of its crossings (Ju et al. 2002):
//! `min Σ (nᵢ·(x − pᵢ))²`, solved about the mass point `m` with a symmetric eigen
//! decomposition, dropping directions whose singular value is below `svd_threshold` times
//! the largest. It is kept inside its cell shrunk by [`CELL_MARGIN`]: a solution outside is
//! pulled back towards `m` along the line between them (counted: `clamped_vertices`). Two
//! patches of one cell whose vertices coincide (symmetric configurations) are moved apart,
//! each towards its own mass point ([`SEPARATION`]; counted: `separated_vertices`). With the
//! margins this keeps vertices of the mesh at distinct positions (at the f32 resolution of
//! coordinates up to a few thousand voxels).
//!
//! **Polygons and orientation.** Each crossed edge `(p, p + e_a)` with all four cells around
//! it present gives one polygon: the vertices of those cells' patches that hold the edge,
//! in the order `p, p − e_b, p − e_b − e_c, p − e_c` (`b = a+1`, `c = a+2` mod 3), which
//! runs counter-clockwise around `+e_a`, with face vertices inserted between two cells where
//! their shared face is split. `material_back = l(p)` and `material_front = l(p + e_a)`: the
//! normal points along `+e_a`, from back into front (CONTRACT.md).
//!
//! **Volume boundary.** With [`Outside::Label`]`(j)` the volume is surrounded by one layer of
//! virtual grid points labelled `j` (no `f` is asked there: crossings to them lie at the
//! edge midpoint with the axis as normal, counted as `cap_crossings`), which closes every
//! material's boundary half a voxel outside the outer voxel centres. With [`Outside::Open`]
//! surfaces end where they meet the volume boundary (`open_edges` counts the crossed edges
//! left without a polygon). The caps are marked ([`Beyond`]) with the side in the virtual
//! layer.
//!
//! **Box closure (beyond the paper).** With [`Outside::Label`]`(j)` material `j`'s faces
//! alone do not bound its region of the volume: where `j` touches the volume's box there is
//! no face (the virtual layer is `j` too), and the caps of the other materials are their
//! boundary with the outside, not with `j`. So each brick also emits, apart from the mesh
//! ([`MeshPiece::closure_quads`]), a polygon for every grid edge from the virtual layer to
//! a real point labelled `j`, through the same four cells as an interface polygon would
//! take, reusing their patch vertices where the polygon meets the interfaces and caps
//! (see `Ctx::closure_quad` for the rule) and, in a box cell with no patch, the cell's
//! centre, which lies on the box half a voxel outside the outer voxel centres
//! ([`CLOSURE_SLOT`], [`MeshPiece::closure_vertices`]). These polygons and the caps together
//! cover the box once; with the interfaces, `j`'s faces and the closure bound `j`'s region
//! as a closed, consistently oriented surface, as every other material's faces do (tested on
//! every configuration the mesh itself is tested on). Only the per-material solids (STL)
//! use it, and on a large volume it is millions of polygons (one per grid point of `j` on
//! each face of the box), so it is emitted only when asked for ([`ContourParams::closure`]); the
//! interface mesh does not depend on it.
//!
//! **Ownership and keys (the seam rule, STYLE.md 5).** A cell is named by its min corner. A
//! brick owns the cells whose min corner lies in its core, and the grid edges whose lower
//! endpoint lies in its core (in [`Outside::Label`] mode the bricks at the low faces of the
//! volume also own the virtual layer at −1 in front of them: [`owned_extent`]). A vertex's
//! key is `cell_index·16 + slot`, with `cell_index` the linear index of `c + 1` over
//! `dims + 1` (so the virtual layer fits), slot `0..4` the patches and `4 + 2n + k` the
//! face vertices of the cell's low face across axis `n`. The owner of a vertex is the owner
//! of its cell; a polygon refers to keys of cells other bricks own, which it can name from
//! labels alone because patches and face splits depend on labels only.
//!
//! **Halo.** Cells in the core need their corners up to `core.max`; the polygons of edges
//! owned by the core need the four cells around each edge, from `core.min − 1`; so labels
//! are read over `core` grown by [`LABEL_HALO`] = 1 on every side ([`label_extent`]),
//! and `f_j` at the grid points of owned cells ([`field_extent`]).
//!
//! **Cost.** A brick's work follows its interfaces, not its volume: cells and edges with a
//! label change are found by comparing whole rows of labels, only those cells get a
//! topology (indexed densely, the index cleared entry by entry between bricks), and before
//! any crossing is computed the field is told every grid point whose `f` will be read
//! ([`ImplicitField::prepare`]), so a lazily evaluated field can evaluate them in one pass.

use std::sync::LazyLock;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::grid::Extent;
use crate::mesh::{Beyond, MeshPiece, NO_VERTEX, Quad};

/// The implicit functions `f_j` of METHOD.md Step 3, positive inside material `j`.
pub trait ImplicitField {
    /// `f_j` at grid point `p` (global voxel coordinates); `None` where undefined.
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32>;
    /// `∇f_j` at any point `x` (voxel units, per voxel); `None` where undefined.
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]>;
    /// Called once per brick before its crossings are computed, with every grid point where
    /// [`Self::value`] will then be asked (some more than once): a field that evaluates on
    /// demand may evaluate them all in one pass. The default does nothing.
    fn prepare(&self, _points: &[[i64; 3]]) {}
    /// A second field for the crossings where this one disagrees with the labels (`a < 0`
    /// or `b < 0`): its crossing and normal are taken there if it agrees. The default has
    /// none.
    fn fallback(&self) -> Option<&dyn ImplicitField> {
        None
    }
}

/// Label stencil radius: cells around owned edges reach one point below the core, cell
/// corners one point above it.
pub const LABEL_HALO: u64 = 1;

/// Cell vertices stay this far (voxel units) inside their cell, so vertices of different
/// cells never coincide and never lie on a face (where face vertices are).
pub const CELL_MARGIN: f64 = 1e-3;

/// Crossings stay this far (in edge parameter) from the grid points.
pub const CROSSING_MARGIN: f64 = 1e-3;

/// Patch vertices of one cell closer than this (on every axis) are moved apart.
pub const SEPARATION: f64 = 1e-3;

/// Key slots per cell: patches `0..MAX_PATCHES`, face vertices `4..10`, the box closure's
/// vertex [`CLOSURE_SLOT`].
pub const KEY_SLOTS: u64 = 16;

/// The key slot of a box cell's closure vertex (a cell with no patch).
pub const CLOSURE_SLOT: u64 = 10;

/// At most this many patches in one cell (each has at least three of the twelve edges).
pub const MAX_PATCHES: u8 = 4;

/// What lies beyond the volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outside {
    /// Nothing: surfaces that reach the volume boundary stay open there.
    Open,
    /// A layer of grid points with this label: every material boundary is closed.
    Label(u8),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContourParams {
    /// QEF truncation: singular values below this fraction of the largest are dropped.
    pub svd_threshold: f64,
    pub outside: Outside,
    /// With [`Outside::Label`], also emit the box closure ([`MeshPiece::closure_quads`] and
    /// [`MeshPiece::closure_vertices`]; empty without it). Only the per-material solids
    /// read it; ignored with [`Outside::Open`].
    pub closure: bool,
}

impl Default for ContourParams {
    /// Ju et al.'s truncation 0.1; the volume embedded in material 0 (by convention the first
    /// material named, the surrounding air); no box closure (the interface mesh alone).
    fn default() -> Self {
        ContourParams {
            svd_threshold: 0.1,
            outside: Outside::Label(0),
            closure: false,
        }
    }
}

/// Labels over `extent` (x fastest), which must cover [`label_extent`] of the core within
/// the volume. Values outside the volume are ignored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelBrick {
    pub extent: Extent,
    pub labels: Vec<u8>,
}

/// Counts of what the contouring of a brick did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ContourStats {
    pub cell_vertices: u64,
    pub face_vertices: u64,
    pub quads: u64,
    pub crossings: u64,
    /// Crossings to a virtual point outside the volume (no `f` asked).
    pub cap_crossings: u64,
    /// Crossings at the edge midpoint because an `f` was undefined.
    pub midpoint_fallbacks: u64,
    /// Crossings where the labels disagree with the `f`s (clamped into the edge).
    pub inconsistent_crossings: u64,
    /// Crossings taken from the field's fallback, where the field disagreed with the labels
    /// and the fallback did not ([`ImplicitField::fallback`]).
    #[serde(default)]
    pub fallback_crossings: u64,
    /// Crossings whose normal is the edge direction (gradient undefined or zero).
    pub normal_fallbacks: u64,
    /// Cell vertices whose QEF minimum lay outside the cell.
    pub clamped_vertices: u64,
    /// Cell vertices moved off another patch vertex of their cell.
    pub separated_vertices: u64,
    /// Crossed edges on the volume boundary left without a polygon ([`Outside::Open`]).
    pub open_edges: u64,
}

impl std::ops::AddAssign for ContourStats {
    fn add_assign(&mut self, o: ContourStats) {
        self.cell_vertices += o.cell_vertices;
        self.face_vertices += o.face_vertices;
        self.quads += o.quads;
        self.crossings += o.crossings;
        self.cap_crossings += o.cap_crossings;
        self.midpoint_fallbacks += o.midpoint_fallbacks;
        self.inconsistent_crossings += o.inconsistent_crossings;
        self.fallback_crossings += o.fallback_crossings;
        self.normal_fallbacks += o.normal_fallbacks;
        self.clamped_vertices += o.clamped_vertices;
        self.separated_vertices += o.separated_vertices;
        self.open_edges += o.open_edges;
    }
}

/// One brick's result.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContourOutput {
    pub piece: MeshPiece,
    pub stats: ContourStats,
}

#[derive(Debug, thiserror::Error)]
pub enum ContourError {
    #[error("contour: brick core {core:?} is empty or not inside the volume of {dims:?} voxels")]
    CoreOutsideVolume { core: Extent, dims: [u64; 3] },
    #[error("contour: the labels given cover {got:?}; this brick's stencil needs {needed:?}")]
    LabelsTooSmall { needed: Extent, got: Extent },
    #[error("contour: label brick over {extent:?} holds {got} labels, expected {expected}")]
    LabelLength {
        extent: Extent,
        expected: u64,
        got: usize,
    },
}

/// The labels a brick with this core reads (intersect with the volume for what a
/// [`LabelBrick`] must hold).
pub fn label_extent(core: &Extent) -> Extent {
    core.pad_by([LABEL_HALO; 3])
}

/// The grid points where a brick with this core asks for `f_j`: the corners of its cells.
pub fn field_extent(core: &Extent, dims: [u64; 3]) -> Extent {
    Extent::new(core.min, std::array::from_fn(|a| core.max[a] + 1))
        .intersect(&Extent::from_dims(dims))
}

/// The cells (by min corner) and the lower endpoints of the grid edges a brick owns.
pub fn owned_extent(core: &Extent, outside: Outside) -> Extent {
    let lo = matches!(outside, Outside::Label(_)) as i64;
    Extent::new(
        std::array::from_fn(|a| if core.min[a] == 0 { -lo } else { core.min[a] }),
        core.max,
    )
}

/// The key of slot `slot` of cell `c` (min corner, may be −1 on an axis).
#[inline]
pub fn cell_key(dims: [u64; 3], c: [i64; 3], slot: u64) -> u64 {
    let e = [dims[0] + 1, dims[1] + 1];
    let i = (c[0] + 1) as u64 + e[0] * ((c[1] + 1) as u64 + e[1] * (c[2] + 1) as u64);
    i * KEY_SLOTS + slot
}

/// The cell and slot of a key.
pub fn key_cell(dims: [u64; 3], key: u64) -> ([i64; 3], u64) {
    let i = key / KEY_SLOTS;
    let e = [dims[0] + 1, dims[1] + 1];
    let c = [
        (i % e[0]) as i64 - 1,
        ((i / e[0]) % e[1]) as i64 - 1,
        (i / (e[0] * e[1])) as i64 - 1,
    ];
    (c, key % KEY_SLOTS)
}

/// The global id of grid edge `(p, p + e_a)` (orders the faces of the merged mesh).
#[inline]
pub fn edge_id(dims: [u64; 3], p: [i64; 3], a: usize) -> u64 {
    let e = [dims[0] + 2, dims[1] + 2];
    let i = (p[0] + 1) as u64 + e[0] * ((p[1] + 1) as u64 + e[1] * (p[2] + 1) as u64);
    i * 3 + a as u64
}

/// Reusable buffers (one per worker). The dense per-cell and per-edge indices are sized
/// for the largest brick seen and kept empty between bricks (only the entries a brick set
/// are cleared), so a brick costs time in proportion to its interfaces, not its volume.
#[derive(Default)]
pub struct ContourScratch {
    labels: Vec<u8>,
    /// Per cell of the topology extent: its place in `cells`, or [`NO_CELL`].
    topo_at: Vec<u32>,
    /// The cells with a label change, in z, y, x order.
    cells: Vec<ActiveCell>,
    /// Per owned edge (3 per point): its place in `crossings`, or [`NO_CROSSING`].
    crossing_at: Vec<u32>,
    crossings: Vec<Crossing>,
    /// The entries of `crossing_at` set.
    crossing_slots: Vec<usize>,
    patch: Vec<Crossing>,
    /// One row's label-change flags.
    mask: Vec<u8>,
    /// The grid points handed to [`ImplicitField::prepare`].
    ends: Vec<[i64; 3]>,
}

const NO_CELL: u32 = u32::MAX;
const NO_CROSSING: u32 = u32::MAX;

/// A cell with a label change: its index in the topology extent, min corner and patches.
#[derive(Clone, Copy, Debug)]
struct ActiveCell {
    at: usize,
    c: [i64; 3],
    topo: CellTopo,
}

/// Contours one brick: the vertices of the cells it owns and the polygons of the grid
/// edges it owns (see the module doc for the rules).
pub fn contour_brick(
    core: &Extent,
    dims: [u64; 3],
    labels: &LabelBrick,
    field: &dyn ImplicitField,
    params: &ContourParams,
    scratch: &mut ContourScratch,
) -> Result<ContourOutput, ContourError> {
    let volume = Extent::from_dims(dims);
    if core.is_empty() || !volume.contains_extent(core) {
        return Err(ContourError::CoreOutsideVolume { core: *core, dims });
    }
    if labels.labels.len() as u64 != labels.extent.len() {
        return Err(ContourError::LabelLength {
            extent: labels.extent,
            expected: labels.extent.len(),
            got: labels.labels.len(),
        });
    }
    let work = label_extent(core);
    let needed = work.intersect(&volume);
    if !labels.extent.contains_extent(&needed) {
        return Err(ContourError::LabelsTooSmall {
            needed,
            got: labels.extent,
        });
    }

    let outside = match params.outside {
        Outside::Open => None,
        Outside::Label(j) => Some(j),
    };
    let points = match outside {
        None => volume,
        Some(_) => volume.pad_by([1; 3]),
    };
    let space = Space {
        volume,
        points,
        cells: Extent::new(points.min, std::array::from_fn(|a| points.max[a] - 1)),
    };

    // Labels over the work extent, virtual points resolved.
    let ContourScratch {
        labels: wl,
        topo_at,
        cells,
        crossing_at,
        crossings,
        crossing_slots,
        patch,
        mask,
        ends,
    } = scratch;
    // The dense indices are all-empty between bricks: clear what the last brick set.
    for cell in cells.drain(..) {
        topo_at[cell.at] = NO_CELL;
    }
    for slot in crossing_slots.drain(..) {
        crossing_at[slot] = NO_CROSSING;
    }
    crossings.clear();
    wl.clear();
    wl.resize(work.len() as usize, outside.unwrap_or(0));
    {
        let src = labels.extent;
        let ws = work.shape();
        for z in needed.min[2]..needed.max[2] {
            for y in needed.min[1]..needed.max[1] {
                let s0 = src.offset_of([needed.min[0], y, z]);
                let d0 = work.offset_of([needed.min[0], y, z]);
                let n = (needed.max[0] - needed.min[0]) as usize;
                wl[d0..d0 + n].copy_from_slice(&labels.labels[s0..s0 + n]);
            }
        }
        debug_assert_eq!(wl.len() as u64, ws[0] * ws[1] * ws[2]);
    }
    let wstr = work.strides();
    let corner_off: [usize; 8] =
        std::array::from_fn(|k| (k & 1) * wstr[0] + ((k >> 1) & 1) * wstr[1] + (k >> 2) * wstr[2]);

    // Topology of every cell the brick looks at (its own and those around its edges) with
    // a label change, found row by row: a cell changes where one of its four corner
    // columns differs within itself or from the next.
    let tcells = Extent::new(std::array::from_fn(|a| core.min[a] - 1), core.max);
    let (wflat, tflat) = (Flat::new(&work), Flat::new(&tcells));
    if topo_at.len() < tcells.len() as usize {
        topo_at.resize(tcells.len() as usize, NO_CELL);
    }
    let scan = tcells.intersect(&space.cells);
    for z in scan.min[2]..scan.max[2] {
        for y in scan.min[1]..scan.max[1] {
            let (x0, len) = (scan.min[0], (scan.max[0] - scan.min[0]) as usize);
            let i0 = wflat.at([x0, y, z]);
            let r00 = &wl[i0..i0 + len + 1];
            let r10 = &wl[i0 + wstr[1]..i0 + wstr[1] + len + 1];
            let r01 = &wl[i0 + wstr[2]..i0 + wstr[2] + len + 1];
            let r11 = &wl[i0 + wstr[1] + wstr[2]..i0 + wstr[1] + wstr[2] + len + 1];
            mask.clear();
            mask.extend(
                r00.iter()
                    .zip(r10)
                    .zip(r01)
                    .zip(r11)
                    .map(|(((&a, &b), &c), &d)| (a ^ b) | (a ^ c) | (a ^ d)),
            );
            for x in 0..len {
                if mask[x] | mask[x + 1] | (r00[x] ^ r00[x + 1]) == 0 {
                    continue;
                }
                let c = [x0 + x as i64, y, z];
                let base = i0 + x;
                let l: [u8; 8] = std::array::from_fn(|k| wl[base + corner_off[k]]);
                let at = tflat.at(c);
                topo_at[at] = cells.len() as u32;
                cells.push(ActiveCell {
                    at,
                    c,
                    topo: cell_topology(&l),
                });
            }
        }
    }

    let owned = owned_extent(core, params.outside);
    let cross_pts = Extent::new(owned.min, std::array::from_fn(|a| owned.max[a] + 1));
    if crossing_at.len() < cross_pts.len() as usize * 3 {
        crossing_at.resize(cross_pts.len() as usize * 3, NO_CROSSING);
    }

    // The grid points whose f the crossings will read: the ends, inside the volume, of the
    // crossed edges of the owned cells (face vertices use edges of those cells too).
    let tb = tables();
    let own_cells = owned.intersect(&space.cells);
    ends.clear();
    for cell in cells.iter() {
        if !inside(&own_cells, cell.c) {
            continue;
        }
        for e in 0..12 {
            if cell.topo.patch[e] == CellTopo::NONE {
                continue;
            }
            let p = add(cell.c, tb.edge_lower[e]);
            let mut q = p;
            q[tb.edge_axis[e] as usize] += 1;
            if inside(&space.volume, p) && inside(&space.volume, q) {
                ends.push(p);
                ends.push(q);
            }
        }
    }
    field.prepare(ends);

    let mut ctx = Ctx {
        space,
        work: wflat,
        labels: wl,
        tcells: tflat,
        topo_at,
        cells,
        cross_pts: Flat::new(&cross_pts),
        crossing_at,
        crossings,
        crossing_slots,
        field,
        owned,
        stats: ContourStats::default(),
    };
    let mut piece = MeshPiece::default();

    // Vertices, ascending key: cells in global order, slots ascending within a cell.
    for i in 0..ctx.cells.len() {
        let ActiveCell { c, topo: t, .. } = ctx.cells[i];
        if !inside(&own_cells, c) {
            continue;
        }
        let mut xs = [[0.0; 3]; MAX_PATCHES as usize];
        let mut anchors = [[[0.0; 3]; 2]; MAX_PATCHES as usize];
        for k in 0..t.count {
            patch.clear();
            for e in 0..12 {
                if t.patch[e] == k {
                    let p = add(c, tb.edge_lower[e]);
                    patch.push(ctx.crossing(p, tb.edge_axis[e] as usize));
                }
            }
            let (x, clamped) = place_vertex(patch, c, params.svd_threshold);
            ctx.stats.clamped_vertices += clamped as u64;
            xs[k as usize] = x;
            anchors[k as usize] = [mass_point(patch), patch[0].pos];
        }
        let n = t.count as usize;
        ctx.stats.separated_vertices += separate(&mut xs[..n], &anchors[..n], c);
        for (k, x) in xs[..n].iter().enumerate() {
            ctx.stats.cell_vertices += 1;
            piece.vertices.push((cell_key(dims, c, k as u64), *x));
        }
        for n in 0..3 {
            let mut lo = c;
            lo[n] -= 1;
            if !inside(&space.cells, lo) {
                continue;
            }
            let Some(diag) = ctx.face_split(c, n) else {
                continue;
            };
            let (b, cc) = ((n + 1) % 3, (n + 2) % 3);
            for comp in 0..2i64 {
                // The cut corner (u, v) = (comp, ·) and its two edges on the face.
                let u = comp;
                let v = if diag == 0 { comp } else { 1 - comp };
                let mut along_b = c;
                along_b[cc] += v;
                let mut along_c = c;
                along_c[b] += u;
                let x1 = ctx.crossing(along_b, b).pos;
                let x2 = ctx.crossing(along_c, cc).pos;
                let x = std::array::from_fn(|i| 0.5 * (x1[i] + x2[i]));
                ctx.stats.face_vertices += 1;
                piece
                    .vertices
                    .push((cell_key(dims, c, 4 + 2 * n as u64 + comp as u64), x));
            }
        }
    }

    // Polygons, ascending edge id: the owned points row by row, those with a neighbour
    // of another label along +x, +y or +z first found by comparing whole rows.
    for z in owned.min[2]..owned.max[2] {
        for y in owned.min[1]..owned.max[1] {
            let (x0, len) = (owned.min[0], (owned.max[0] - owned.min[0]) as usize);
            let i0 = wflat.at([x0, y, z]);
            {
                let l = &ctx.labels;
                let r = &l[i0..i0 + len];
                let rx = &l[i0 + 1..i0 + 1 + len];
                let ry = &l[i0 + wstr[1]..i0 + wstr[1] + len];
                let rz = &l[i0 + wstr[2]..i0 + wstr[2] + len];
                mask.clear();
                mask.extend(
                    r.iter()
                        .zip(rx)
                        .zip(ry)
                        .zip(rz)
                        .map(|(((&a, &b), &c), &d)| (a ^ b) | (a ^ c) | (a ^ d)),
                );
            }
            for (x, &changes) in mask.iter().enumerate() {
                if changes == 0 {
                    continue;
                }
                let p = [x0 + x as i64, y, z];
                for a in 0..3 {
                    let mut q = p;
                    q[a] += 1;
                    if !inside(&space.points, p) || !inside(&space.points, q) {
                        continue;
                    }
                    let (lp, lq) = (ctx.label(p), ctx.label(q));
                    if lp == lq {
                        continue;
                    }
                    let (b, cc) = ((a + 1) % 3, (a + 2) % 3);
                    let around = [p, sub(p, b), sub(sub(p, b), cc), sub(p, cc)];
                    if around.iter().any(|c| !inside(&space.cells, *c)) {
                        ctx.stats.open_edges += 1;
                        continue;
                    }
                    let cells: [u64; 4] = std::array::from_fn(|i| {
                        let c = around[i];
                        let off = [
                            (p[0] - c[0]) as u8,
                            (p[1] - c[1]) as u8,
                            (p[2] - c[2]) as u8,
                        ];
                        let patch = ctx.topo_of(c).patch[local_edge(a, off)];
                        debug_assert!(patch < MAX_PATCHES, "crossed edge without patch");
                        cell_key(dims, c, patch as u64)
                    });
                    // Faces between consecutive cells: (point, normal axis) of each.
                    let faces = [(p, b), (sub(p, b), cc), (sub(p, cc), b), (p, cc)];
                    let splits: [u64; 4] = std::array::from_fn(|i| {
                        let (fq, n) = faces[i];
                        match ctx.face_split(fq, n) {
                            Some(diag) => {
                                let comp = face_component(fq, n, diag, p, q);
                                cell_key(dims, fq, 4 + 2 * n as u64 + comp)
                            }
                            None => NO_VERTEX,
                        }
                    });
                    ctx.stats.quads += 1;
                    let beyond = if !inside(&space.volume, p) {
                        Beyond::Back
                    } else if !inside(&space.volume, q) {
                        Beyond::Front
                    } else {
                        Beyond::Neither
                    };
                    piece.quads.push(Quad {
                        edge: edge_id(dims, p, a),
                        cells,
                        splits,
                        front: lq,
                        back: lp,
                        beyond,
                    });
                }
            }
        }
    }

    if let (Some(j), true) = (outside, params.closure) {
        ctx.closure(dims, j, &own_cells, &mut piece);
    }

    Ok(ContourOutput {
        piece,
        stats: ctx.stats,
    })
}

#[derive(Clone, Copy)]
struct Space {
    volume: Extent,
    /// Grid points that exist: the volume, or the volume and one virtual layer.
    points: Extent,
    /// Cells (by min corner) whose eight corners exist.
    cells: Extent,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Crossing {
    pos: [f64; 3],
    normal: [f64; 3],
}

struct Ctx<'a> {
    space: Space,
    work: Flat,
    labels: &'a [u8],
    tcells: Flat,
    topo_at: &'a [u32],
    cells: &'a [ActiveCell],
    cross_pts: Flat,
    crossing_at: &'a mut [u32],
    crossings: &'a mut Vec<Crossing>,
    crossing_slots: &'a mut Vec<usize>,
    field: &'a dyn ImplicitField,
    /// Cells (and edges) this brick owns.
    owned: Extent,
    stats: ContourStats,
}

impl Ctx<'_> {
    #[inline]
    fn label(&self, p: [i64; 3]) -> u8 {
        self.labels[self.work.at(p)]
    }

    #[inline]
    fn topo_of(&self, c: [i64; 3]) -> &CellTopo {
        match self.topo_at[self.tcells.at(c)] {
            NO_CELL => &CellTopo::EMPTY,
            i => &self.cells[i as usize].topo,
        }
    }

    /// The box closure of the surrounding material `j` (see the module doc): the vertices
    /// of the owned box cells without a patch, and a polygon for every owned grid edge
    /// between a virtual point and a real point labelled `j`.
    fn closure(&self, dims: [u64; 3], j: u8, own_cells: &Extent, piece: &mut MeshPiece) {
        let d: [i64; 3] = dims.map(|v| v as i64);
        // Vertices, ascending key: the box cells row by row (a row inside the box in y and
        // z has box cells only at its two ends).
        for z in own_cells.min[2]..own_cells.max[2] {
            for y in own_cells.min[1]..own_cells.max[1] {
                let row_on_box = z == -1 || z == d[2] - 1 || y == -1 || y == d[1] - 1;
                let (x0, x1) = (own_cells.min[0], own_cells.max[0]);
                let mut visit = |x: i64| {
                    let c = [x, y, z];
                    if self.topo_of(c).count == 0 {
                        let centre = c.map(|v| v as f64 + 0.5);
                        piece
                            .closure_vertices
                            .push((cell_key(dims, c, CLOSURE_SLOT), centre));
                    }
                };
                if row_on_box {
                    (x0..x1).for_each(&mut visit);
                } else {
                    for x in [-1, d[0] - 1] {
                        if (x0..x1).contains(&x) {
                            visit(x);
                        }
                    }
                }
            }
        }
        // Polygons: per axis, the owned edges from the virtual layer below the volume to
        // its first layer, and from its last layer to the virtual layer above it.
        let real = Extent::new(
            std::array::from_fn(|a| self.owned.min[a].max(0)),
            std::array::from_fn(|a| self.owned.max[a].min(d[a])),
        );
        for a in 0..3 {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            for lower in [-1, d[a] - 1] {
                if !(self.owned.min[a]..self.owned.max[a]).contains(&lower) {
                    continue;
                }
                for u in real.min[b]..real.max[b] {
                    for v in real.min[c]..real.max[c] {
                        let mut p = [0i64; 3];
                        (p[a], p[b], p[c]) = (lower, u, v);
                        if let Some(q) = self.closure_quad(dims, j, p, a) {
                            piece.closure_quads.push(q);
                        }
                    }
                }
            }
        }
        piece.closure_quads.sort_unstable_by_key(|q| q.edge);
    }

    /// The closure polygon of the box edge `(p, p + e_a)` (one end virtual, the other real),
    /// if its real end is labelled `j`. Around the edge lie the same four cells as around
    /// an interface edge, in the same counter-clockwise order; the polygon passes through
    /// each cell from the face it shares with the previous cell to the one it shares with
    /// the next. On each such face lies a second edge from the real end `r` to its
    /// neighbour `s`: where `s` has another label, that edge is crossed and the polygon
    /// takes the cell's patch holding it (the vertex the interface face of that edge and the
    /// cap of `s` use); otherwise the cell has at most one patch, and the polygon takes it,
    /// or, in a cell with none, the cell's closure vertex. A cell whose two faces give two
    /// patches contributes both, in order (the second as a split).
    fn closure_quad(&self, dims: [u64; 3], j: u8, p: [i64; 3], a: usize) -> Option<Quad> {
        let mut q = p;
        q[a] += 1;
        let low = !inside(&self.space.volume, p);
        let r = if low { q } else { p };
        if self.label(r) != j {
            return None;
        }
        let (b, cc) = ((a + 1) % 3, (a + 2) % 3);
        let around = [p, sub(p, b), sub(sub(p, b), cc), sub(p, cc)];
        // The neighbour of r on the face between cells i and i + 1.
        let dirs = [(cc, 1i64), (b, -1), (cc, -1), (b, 1)];
        let vertex = |cell: [i64; 3], (m, step): (usize, i64)| -> u64 {
            let mut s = r;
            s[m] += step;
            let topo = self.topo_of(cell);
            if self.label(s) != j {
                let lower = if step > 0 { r } else { s };
                let off = [0, 1, 2].map(|k| (lower[k] - cell[k]) as u8);
                let patch = topo.patch[local_edge(m, off)];
                debug_assert!(patch < MAX_PATCHES, "crossed box edge without a patch");
                cell_key(dims, cell, patch as u64)
            } else if topo.count > 0 {
                debug_assert_eq!(topo.count, 1, "a box cell with an uncrossed edge");
                cell_key(dims, cell, 0)
            } else {
                cell_key(dims, cell, CLOSURE_SLOT)
            }
        };
        let mut cells = [0u64; 4];
        let mut splits = [NO_VERTEX; 4];
        for i in 0..4 {
            let enter = vertex(around[i], dirs[(i + 3) % 4]);
            let leave = vertex(around[i], dirs[i]);
            cells[i] = enter;
            if leave != enter {
                splits[i] = leave;
            }
        }
        Some(Quad {
            edge: edge_id(dims, p, a),
            cells,
            splits,
            front: j,
            back: j,
            beyond: if low { Beyond::Back } else { Beyond::Front },
        })
    }

    /// The crossing of edge `(p, p + e_a)`, computed once per brick.
    fn crossing(&mut self, p: [i64; 3], a: usize) -> Crossing {
        let slot = self.cross_pts.at(p) * 3 + a;
        let i = self.crossing_at[slot];
        if i != NO_CROSSING {
            return self.crossings[i as usize];
        }
        let mut st = ContourStats::default();
        let x = self.compute_crossing(p, a, &mut st);
        // Several bricks compute the crossing of an edge on their common face; only the owner
        // of the edge's first existing cell (p, p − e_b, p − e_c, p − e_b − e_c) counts it,
        // so the summed counts do not depend on the brick shape.
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        let first = [p, sub(p, b), sub(p, c), sub(sub(p, b), c)]
            .into_iter()
            .find(|c| inside(&self.space.cells, *c));
        if first.is_some_and(|c| inside(&self.owned, c)) {
            self.stats += st;
        }
        self.crossing_at[slot] = self.crossings.len() as u32;
        self.crossing_slots.push(slot);
        self.crossings.push(x);
        x
    }

    fn compute_crossing(&self, p: [i64; 3], a: usize, st: &mut ContourStats) -> Crossing {
        let mut q = p;
        q[a] += 1;
        let (j1, j2) = (self.label(p), self.label(q));
        let mut axis = [0.0; 3];
        axis[a] = 1.0;
        let at = |t: f64| -> [f64; 3] { std::array::from_fn(|i| p[i] as f64 + t * axis[i]) };
        st.crossings += 1;
        if !inside(&self.space.volume, p) || !inside(&self.space.volume, q) {
            st.cap_crossings += 1;
            return Crossing {
                pos: at(0.5),
                normal: axis,
            };
        }
        // The zero of `f_j1 − f_j2` along the edge: `Ok(t)` where the field agrees with
        // the labels, `Err(t)` clamped where it does not, `None` where an `f` is undefined.
        let zero = |field: &dyn ImplicitField| {
            let f = |j: u8, v: [i64; 3]| field.value(j, v).map(f64::from);
            match (f(j1, p), f(j2, p), f(j1, q), f(j2, q)) {
                (Some(f1p), Some(f2p), Some(f1q), Some(f2q)) => {
                    let (ea, eb) = (f1p - f2p, f2q - f1q);
                    let sum = ea + eb;
                    Some(if ea >= 0.0 && eb >= 0.0 && sum > 0.0 && sum.is_finite() {
                        Ok(ea / sum)
                    } else if sum.is_finite() && sum != 0.0 && (ea / sum).is_finite() {
                        Err((ea / sum).clamp(0.0, 1.0))
                    } else {
                        Err(0.5)
                    })
                }
                _ => None,
            }
        };
        let mut field = self.field;
        let t = match zero(field) {
            Some(Ok(t)) => t,
            Some(Err(t)) => match self.field.fallback().map(|fb| (fb, zero(fb))) {
                Some((fb, Some(Ok(t)))) => {
                    st.fallback_crossings += 1;
                    field = fb;
                    t
                }
                _ => {
                    st.inconsistent_crossings += 1;
                    t
                }
            },
            None => {
                st.midpoint_fallbacks += 1;
                0.5
            }
        };
        let pos = at(t.clamp(CROSSING_MARGIN, 1.0 - CROSSING_MARGIN));
        let g = match (field.gradient(j1, pos), field.gradient(j2, pos)) {
            (Some(g1), Some(g2)) => {
                let n: [f64; 3] = std::array::from_fn(|i| g1[i] - g2[i]);
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                (len > 1e-12 && len.is_finite()).then(|| n.map(|x| x / len))
            }
            _ => None,
        };
        let normal = g.unwrap_or_else(|| {
            st.normal_fallbacks += 1;
            axis
        });
        Crossing { pos, normal }
    }

    /// Whether face `(q, n)` — between cells `q − e_n` and `q` — carries face vertices,
    /// and if so which diagonal of corners is cut off (0: `(0,0),(1,1)`; 1: `(1,0),(0,1)`
    /// in the face's `(u, v)` = axes `(n+1, n+2)`).
    fn face_split(&self, q: [i64; 3], n: usize) -> Option<u8> {
        let (b, cc) = ((n + 1) % 3, (n + 2) % 3);
        let corner = |u: i64, v: i64| {
            let mut x = q;
            x[b] += u;
            x[cc] += v;
            self.label(x)
        };
        let diag = cut_corners([corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)])?;
        let hi = self.topo_of(q);
        let lo = self.topo_of(sub(q, n));
        // One edge of each cut corner: the one along b from (u, v), i.e. from (0, v).
        let mut same = true;
        let cut: [(u8, u8); 2] = if diag == 0 {
            [(0, 0), (1, 1)]
        } else {
            [(1, 0), (0, 1)]
        };
        for cell in [(hi, 0u8), (lo, 1u8)] {
            let e: [usize; 2] = std::array::from_fn(|k| {
                let mut off = [0u8; 3];
                off[n] = cell.1;
                off[cc] = cut[k].1;
                local_edge(b, off)
            });
            same &= cell.0.patch[e[0]] == cell.0.patch[e[1]];
        }
        same.then_some(diag)
    }
}

/// The face rule: for labels around a face in cyclic order `(0,0),(1,0),(1,1),(0,1)`, which
/// diagonal pair of corners is cut off (0: corners 0 and 2; 1: corners 1 and 3), or `None`
/// for a face with one interface component.
#[inline]
fn cut_corners(a: [u8; 4]) -> Option<u8> {
    if a[0] == a[2] && a[1] != a[0] && a[3] != a[0] {
        // Connect the pair 0–2, unless it is a checkerboard with the larger label on 1–3.
        if a[1] == a[3] && a[1] > a[0] {
            Some(0)
        } else {
            Some(1)
        }
    } else if a[1] == a[3] && a[0] != a[1] && a[2] != a[1] {
        Some(0)
    } else {
        None
    }
}

/// Which component (0 or 1, the `u` of its cut corner) of split face `(q, n)` holds the
/// face edge `(p1, p2)`.
fn face_component(q: [i64; 3], n: usize, diag: u8, p1: [i64; 3], p2: [i64; 3]) -> u64 {
    let (b, cc) = ((n + 1) % 3, (n + 2) % 3);
    for p in [p1, p2] {
        let (u, v) = (p[b] - q[b], p[cc] - q[cc]);
        let cut = if diag == 0 { u == v } else { u != v };
        if cut {
            return u as u64;
        }
    }
    debug_assert!(false, "edge of a split face touches no cut corner");
    0
}

/// The patches of one cell: `patch[e]` for each of the 12 local edges (`NONE` where not
/// crossed), and how many there are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct CellTopo {
    patch: [u8; 12],
    count: u8,
}

impl CellTopo {
    const NONE: u8 = 0xFF;
    const EMPTY: CellTopo = CellTopo {
        patch: [Self::NONE; 12],
        count: 0,
    };
}

/// Local numbering of a cell: corner `k = dx + 2dy + 4dz`; edge `4a + u + 2v` along axis
/// `a` from the corner with offset `u` along `a+1` and `v` along `a+2`; face `2n + s` at
/// offset `s` across axis `n`, its corners listed cyclically as `(u, v)` =
/// `(0,0),(1,0),(1,1),(0,1)` along axes `(n+1, n+2)` and `edges[i]` joining corners `i`
/// and `i+1`.
struct Tables {
    edge_lower: [[i64; 3]; 12],
    edge_axis: [u8; 12],
    edge_corners: [[u8; 2]; 12],
    face_corners: [[u8; 4]; 6],
    face_edges: [[u8; 4]; 6],
}

fn tables() -> &'static Tables {
    static T: LazyLock<Tables> = LazyLock::new(|| {
        let corner = |d: [u8; 3]| d[0] + 2 * d[1] + 4 * d[2];
        let mut t = Tables {
            edge_lower: [[0; 3]; 12],
            edge_axis: [0; 12],
            edge_corners: [[0; 2]; 12],
            face_corners: [[0; 4]; 6],
            face_edges: [[0; 4]; 6],
        };
        for a in 0..3 {
            for uv in 0..4u8 {
                let mut d = [0u8; 3];
                d[(a + 1) % 3] = uv & 1;
                d[(a + 2) % 3] = uv >> 1;
                let e = local_edge(a, d);
                t.edge_lower[e] = d.map(i64::from);
                t.edge_axis[e] = a as u8;
                let mut d2 = d;
                d2[a] = 1;
                t.edge_corners[e] = [corner(d), corner(d2)];
            }
        }
        for n in 0..3 {
            for s in 0..2u8 {
                let f = 2 * n + s as usize;
                let cyc = [(0u8, 0u8), (1, 0), (1, 1), (0, 1)];
                let ds: [[u8; 3]; 4] = cyc.map(|(u, v)| {
                    let mut d = [0u8; 3];
                    d[n] = s;
                    d[(n + 1) % 3] = u;
                    d[(n + 2) % 3] = v;
                    d
                });
                for i in 0..4 {
                    t.face_corners[f][i] = corner(ds[i]);
                    let (d1, d2) = (ds[i], ds[(i + 1) % 4]);
                    let ax = (0..3).find(|&k| d1[k] != d2[k]).unwrap_or(0);
                    let lower = if d1[ax] < d2[ax] { d1 } else { d2 };
                    t.face_edges[f][i] = local_edge(ax, lower) as u8;
                }
            }
        }
        t
    });
    &T
}

/// Local index of the edge along `axis` whose lower corner has offset `off` in the cell.
#[inline]
fn local_edge(axis: usize, off: [u8; 3]) -> usize {
    4 * axis + off[(axis + 1) % 3] as usize + 2 * off[(axis + 2) % 3] as usize
}

/// Patches of a cell with corner labels `l` (see the module doc).
fn cell_topology(l: &[u8; 8]) -> CellTopo {
    let t = tables();
    let crossed: [bool; 12] = std::array::from_fn(|e| {
        let [u, v] = t.edge_corners[e];
        l[u as usize] != l[v as usize]
    });
    let mut parent: [u8; 12] = std::array::from_fn(|i| i as u8);
    fn find(p: &mut [u8; 12], mut x: u8) -> u8 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    let union = |p: &mut [u8; 12], a: u8, b: u8| {
        let (ra, rb) = (find(p, a), find(p, b));
        if ra != rb {
            p[ra.max(rb) as usize] = ra.min(rb);
        }
    };
    for f in 0..6 {
        let lab = t.face_corners[f].map(|c| l[c as usize]);
        let e = t.face_edges[f];
        match cut_corners(lab) {
            Some(d) => {
                for k in [d as usize, d as usize + 2] {
                    union(&mut parent, e[(k + 3) % 4], e[k]);
                }
            }
            None => {
                let mut first = None;
                for &x in &e {
                    if crossed[x as usize] {
                        match first {
                            None => first = Some(x),
                            Some(f0) => union(&mut parent, f0, x),
                        }
                    }
                }
            }
        }
    }
    let mut topo = CellTopo::EMPTY;
    let mut id = [CellTopo::NONE; 12];
    for e in 0..12u8 {
        if crossed[e as usize] {
            let r = find(&mut parent, e) as usize;
            if id[r] == CellTopo::NONE {
                id[r] = topo.count;
                topo.count += 1;
            }
            topo.patch[e as usize] = id[r];
        }
    }
    debug_assert!(topo.count <= MAX_PATCHES);
    topo
}

/// The smallest and largest eigenvalue of the symmetric 3×3 matrix with upper triangle
/// `a = [a00, a01, a02, a11, a12, a22]`, in closed form (Smith 1961), used only to decide
/// whether truncation can apply.
fn eigenvalue_bounds(a: &[f64; 6]) -> Option<(f64, f64)> {
    let p1 = a[1] * a[1] + a[2] * a[2] + a[4] * a[4];
    let q = (a[0] + a[3] + a[5]) / 3.0;
    let (b0, b1, b2) = (a[0] - q, a[3] - q, a[5] - q);
    let p2 = b0 * b0 + b1 * b1 + b2 * b2 + 2.0 * p1;
    if p2.is_nan() || p2 <= 0.0 || !p2.is_finite() {
        // A multiple of the identity (or not finite): let the eigen path decide.
        return None;
    }
    let p = (p2 / 6.0).sqrt();
    let det = b0 * (b1 * b2 - a[4] * a[4]) - a[1] * (a[1] * b2 - a[4] * a[2])
        + a[2] * (a[1] * a[4] - b1 * a[2]);
    let r = (det / (2.0 * p * p * p)).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let lmax = q + 2.0 * p * phi.cos();
    let lmin = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    Some((lmin, lmax))
}

/// The middle eigenvalue at most this share of the largest for [`rank_one_axis`].
const RANK_ONE_GAP: f64 = 0.5;

/// The pseudo-inverse step `Σ vᵢ(vᵢ·Aᵀb)/λᵢ` over the eigenpairs of `AᵀA` above the cut
/// (`cut2` of the largest), by a full eigen decomposition, added to `x` term by term.
fn eigen_step(ata: Matrix3<f64>, atb: &Vector3<f64>, cut2: f64, x: &mut Vector3<f64>) {
    let eig = SymmetricEigen::new(ata);
    let lmax = eig.eigenvalues.amax();
    if lmax > 0.0 {
        for i in 0..3 {
            let l = eig.eigenvalues[i];
            if l > cut2 * lmax {
                let v = eig.eigenvectors.column(i);
                *x += v * (v.dot(atb) / l);
            }
        }
    }
}

/// [`eigen_step`] where one eigenvalue alone is above the cut (a plane: the commonest
/// cell), `(lmin, lmax)` the bounds of [`eigenvalue_bounds`]: that eigenvector is the cross
/// product of two rows of `AᵀA − λI`, well conditioned while the other two lie far below
/// it. `None` where that is not the case.
fn plane_step(
    a: &[f64; 6],
    (lmin, lmax): (f64, f64),
    atb: &Vector3<f64>,
    cut2: f64,
) -> Option<Vector3<f64>> {
    let lmid = a[0] + a[3] + a[5] - lmin - lmax;
    if !(lmax > 0.0 && lmid <= cut2 * lmax && lmid < RANK_ONE_GAP * lmax) {
        return None;
    }
    let v = rank_one_axis(a, lmax)?;
    Some(v * (v.dot(atb) / lmax))
}

/// The unit eigenvector of the symmetric `a` (`xx, xy, xz, yy, yz, zz`) for its eigenvalue
/// `l`, from the largest cross product of two rows of `a − l·I`; `None` where all are
/// degenerate.
fn rank_one_axis(a: &[f64; 6], l: f64) -> Option<Vector3<f64>> {
    let r0 = Vector3::new(a[0] - l, a[1], a[2]);
    let r1 = Vector3::new(a[1], a[3] - l, a[4]);
    let r2 = Vector3::new(a[2], a[4], a[5] - l);
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let n = best.norm();
    (n > 0.0 && n.is_finite()).then(|| best / n)
}

fn mass_point(pts: &[Crossing]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for x in pts {
        for (m, p) in m.iter_mut().zip(x.pos) {
            *m += p;
        }
    }
    m.map(|v| v / pts.len() as f64)
}

/// Two patches of one cell can have the same QEF minimum (symmetric configurations). Such
/// vertices are pulled a quarter of the way towards their own anchor — the patch's mass
/// point, or, where the mass points coincide too, its first crossing (patches share no
/// edge, so these differ). Returns how many vertices moved.
fn separate(xs: &mut [[f64; 3]], anchors: &[[[f64; 3]; 2]], c: [i64; 3]) -> u64 {
    let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < SEPARATION);
    let mut moved = 0;
    for i in 0..xs.len() {
        for j in i + 1..xs.len() {
            if !close(xs[i], xs[j]) {
                continue;
            }
            let which = close(anchors[i][0], anchors[j][0]) as usize;
            for k in [i, j] {
                let t = anchors[k][which];
                xs[k] = std::array::from_fn(|a| {
                    let lo = c[a] as f64 + CELL_MARGIN;
                    let hi = (c[a] + 1) as f64 - CELL_MARGIN;
                    (xs[k][a] + 0.25 * (t[a] - xs[k][a])).clamp(lo, hi)
                });
            }
            moved += 2;
        }
    }
    moved
}

/// The QEF minimum of a patch's crossings, kept inside cell `c` (see the module doc).
/// Returns the position and whether it had to be pulled into the cell.
fn place_vertex(pts: &[Crossing], c: [i64; 3], svd_threshold: f64) -> ([f64; 3], bool) {
    let m = Vector3::from(mass_point(pts));
    // AᵀA and Aᵀb accumulated by hand (six distinct entries; cheaper than 3×3 products).
    let mut a = [0.0f64; 6];
    let mut atb = [0.0f64; 3];
    for x in pts {
        let n = x.normal;
        let d = n[0] * (x.pos[0] - m[0]) + n[1] * (x.pos[1] - m[1]) + n[2] * (x.pos[2] - m[2]);
        a[0] += n[0] * n[0];
        a[1] += n[0] * n[1];
        a[2] += n[0] * n[2];
        a[3] += n[1] * n[1];
        a[4] += n[1] * n[2];
        a[5] += n[2] * n[2];
        for i in 0..3 {
            atb[i] += n[i] * d;
        }
    }
    let ata = Matrix3::new(a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5]);
    let atb = Vector3::from(atb);
    let cut2 = svd_threshold * svd_threshold;
    let mut x = m;
    // Where every eigenvalue is clearly above the cut nothing is truncated and the
    // pseudo-inverse is the inverse: a Cholesky solve gives the same minimum, much cheaper.
    let bounds = eigenvalue_bounds(&a);
    let full_rank = bounds
        .filter(|(lmin, lmax)| *lmin > 4.0 * cut2 * *lmax)
        .and_then(|_| ata.cholesky());
    if let Some(ch) = full_rank {
        x += ch.solve(&atb);
    } else if let Some(step) = bounds.and_then(|b| plane_step(&a, b, &atb, cut2)) {
        x += step;
    } else {
        eigen_step(ata, &atb, cut2, &mut x);
    }
    let lo: [f64; 3] = std::array::from_fn(|a| c[a] as f64 + CELL_MARGIN);
    let hi: [f64; 3] = std::array::from_fn(|a| (c[a] + 1) as f64 - CELL_MARGIN);
    let inside = |p: &Vector3<f64>| (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]);
    if inside(&x) && x.iter().all(|v| v.is_finite()) {
        return ([x[0], x[1], x[2]], false);
    }
    // Pull back along the line to the mass point (itself kept inside).
    let mc = Vector3::from(std::array::from_fn(|a| m[a].clamp(lo[a], hi[a])));
    let d = x - mc;
    let mut s: f64 = 1.0;
    for a in 0..3 {
        if !d[a].is_finite() {
            s = 0.0;
        } else if d[a] > 0.0 {
            s = s.min((hi[a] - mc[a]) / d[a]);
        } else if d[a] < 0.0 {
            s = s.min((lo[a] - mc[a]) / d[a]);
        }
    }
    let s = s.max(0.0);
    let y: [f64; 3] = std::array::from_fn(|a| {
        if s == 0.0 {
            mc[a]
        } else {
            (mc[a] + s * d[a]).clamp(lo[a], hi[a])
        }
    });
    (y, true)
}

/// Offsets into a buffer laid out over an extent (x fastest), with the strides computed once.
#[derive(Clone, Copy)]
struct Flat {
    min: [i64; 3],
    s1: i64,
    s2: i64,
}

impl Flat {
    fn new(e: &Extent) -> Flat {
        let s = e.shape();
        Flat {
            min: e.min,
            s1: s[0] as i64,
            s2: (s[0] * s[1]) as i64,
        }
    }

    /// `p` must lie in the extent (the slice index checks the range).
    #[inline]
    fn at(&self, p: [i64; 3]) -> usize {
        ((p[0] - self.min[0]) + (p[1] - self.min[1]) * self.s1 + (p[2] - self.min[2]) * self.s2)
            as usize
    }
}

#[inline]
fn inside(e: &Extent, p: [i64; 3]) -> bool {
    p[0] >= e.min[0]
        && p[0] < e.max[0]
        && p[1] >= e.min[1]
        && p[1] < e.max[1]
        && p[2] >= e.min[2]
        && p[2] < e.max[2]
}

#[inline]
fn add(p: [i64; 3], d: [i64; 3]) -> [i64; 3] {
    [p[0] + d[0], p[1] + d[1], p[2] + d[2]]
}

#[inline]
fn sub(p: [i64; 3], axis: usize) -> [i64; 3] {
    let mut q = p;
    q[axis] -= 1;
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A field that records the points it was prepared with and checks every value asked
    /// against them.
    struct Prepared {
        points: std::cell::RefCell<std::collections::HashSet<[i64; 3]>>,
        calls: std::cell::Cell<u32>,
        asked: std::cell::Cell<u32>,
    }

    impl ImplicitField for Prepared {
        fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
            assert!(self.points.borrow().contains(&p), "{p:?} was not prepared");
            self.asked.set(self.asked.get() + 1);
            Some(j as f32 * 0.1 + (p[0] % 3) as f32 * 0.01)
        }
        fn gradient(&self, _: u8, _: [f64; 3]) -> Option<[f64; 3]> {
            Some([1.0, 0.0, 0.0])
        }
        fn prepare(&self, points: &[[i64; 3]]) {
            self.calls.set(self.calls.get() + 1);
            self.points.borrow_mut().extend(points.iter().copied());
        }
    }

    #[test]
    fn prepare_is_told_every_grid_point_a_brick_asks_for_before_it_asks() {
        let dims = [9u64, 7, 6];
        let volume = Extent::from_dims(dims);
        let mut seed = 77u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        let labels: Vec<u8> = (0..volume.len()).map(|_| (rnd() % 3) as u8).collect();
        let lb = LabelBrick {
            extent: volume,
            labels,
        };
        let mut scratch = ContourScratch::default();
        for outside in [Outside::Label(0), Outside::Open] {
            let params = ContourParams {
                outside,
                ..ContourParams::default()
            };
            for core in [
                volume,
                Extent::new([0, 0, 0], [4, 3, 6]),
                Extent::new([4, 3, 2], [9, 7, 5]),
            ] {
                let f = Prepared {
                    points: Default::default(),
                    calls: Default::default(),
                    asked: Default::default(),
                };
                contour_brick(&core, dims, &lb, &f, &params, &mut scratch).unwrap();
                assert_eq!(f.calls.get(), 1);
                assert!(f.asked.get() > 0);
                let fe = field_extent(&core, dims);
                assert!(f.points.borrow().iter().all(|p| fe.contains(*p)));
            }
        }
    }

    #[test]
    fn tables_are_consistent() {
        let t = tables();
        for e in 0..12 {
            let [u, v] = t.edge_corners[e];
            assert_eq!(u ^ v, 1 << t.edge_axis[e], "edge {e}");
            let lower = t.edge_lower[e];
            assert_eq!(u as i64, lower[0] + 2 * lower[1] + 4 * lower[2]);
        }
        for f in 0..6 {
            let mut seen = std::collections::HashSet::new();
            for i in 0..4 {
                let e = t.face_edges[f][i] as usize;
                let ends = t.edge_corners[e];
                let (c1, c2) = (t.face_corners[f][i], t.face_corners[f][(i + 1) % 4]);
                assert!(
                    ends.contains(&c1) && ends.contains(&c2),
                    "face {f} edge {i}"
                );
                assert!(seen.insert(e));
            }
        }
    }

    #[test]
    fn the_face_rule_depends_on_the_face_only_not_on_where_its_cycle_starts() {
        // Rotating or reflecting the cycle must cut the same physical corners.
        let mut all = Vec::new();
        for a in 0..3u8 {
            for b in 0..3u8 {
                for c in 0..3u8 {
                    for d in 0..3u8 {
                        all.push([a, b, c, d]);
                    }
                }
            }
        }
        let cut_set = |l: [u8; 4]| -> Option<[bool; 4]> {
            cut_corners(l).map(|d| std::array::from_fn(|i| i % 2 == d as usize))
        };
        for l in all {
            let base = cut_set(l);
            for r in 0..4 {
                let rot: [u8; 4] = std::array::from_fn(|i| l[(i + r) % 4]);
                let got = cut_set(rot).map(|s| std::array::from_fn(|i| s[(i + 4 - r) % 4]));
                assert_eq!(got, base, "{l:?} rotated by {r}");
                let refl: [u8; 4] = std::array::from_fn(|i| l[(4 - i + r) % 4]);
                let got = cut_set(refl).map(|s| std::array::from_fn(|i| s[(4 - i + r) % 4]));
                assert_eq!(got, base, "{l:?} reflected at {r}");
            }
        }
        // The checkerboard connects the larger label; A,x,A,y connects A.
        assert_eq!(cut_corners([1, 0, 1, 0]), Some(1));
        assert_eq!(cut_corners([0, 1, 0, 1]), Some(0));
        assert_eq!(cut_corners([0, 1, 0, 2]), Some(1));
        assert_eq!(cut_corners([2, 0, 1, 0]), Some(0));
        assert_eq!(cut_corners([0, 1, 2, 3]), None);
        assert_eq!(cut_corners([0, 0, 1, 2]), None);
    }

    fn topo_of_bits(bits: u8) -> CellTopo {
        cell_topology(&std::array::from_fn(|k| (bits >> k) & 1))
    }

    #[test]
    fn classic_cells_have_the_expected_patches() {
        // One corner: one triangle.
        let t = topo_of_bits(0b0000_0001);
        assert_eq!(t.count, 1);
        assert_eq!(t.patch.iter().filter(|&&p| p == 0).count(), 3);
        // Two opposite corners of the cube: two triangles.
        assert_eq!(topo_of_bits(0b1000_0001).count, 2);
        // Two diagonal corners on a face, label 1 (larger) connected: one band of 6 edges.
        let t = topo_of_bits(0b0000_1001);
        assert_eq!(t.count, 1);
        assert_eq!(t.patch.iter().filter(|&&p| p == 0).count(), 6);
        // Same corners labelled 0 in a cell of 1s: the 0s are cut off: two triangles.
        assert_eq!(topo_of_bits(!0b0000_1001).count, 2);
        // Label 1 on a tetrahedron of corners (1, 2, 4, 7, or its complement): every face is
        // a checkerboard, the 1s connect on all of them, the four 0 corners are cut off.
        assert_eq!(topo_of_bits(0b1001_0110).count, 4);
        assert_eq!(topo_of_bits(!0b1001_0110).count, 4);
        // A half: one quad.
        assert_eq!(topo_of_bits(0b0101_0101).count, 1);
    }

    #[test]
    fn every_patch_has_at_least_three_edges_on_every_label_configuration() {
        // All 3-label cells (3^8) and the 2-label ones among them.
        for code in 0..3u32.pow(8) {
            let mut c = code;
            let l: [u8; 8] = std::array::from_fn(|_| {
                let d = (c % 3) as u8;
                c /= 3;
                d
            });
            let t = cell_topology(&l);
            assert!(t.count <= MAX_PATCHES);
            for k in 0..t.count {
                assert!(t.patch.iter().filter(|&&p| p == k).count() >= 3, "{l:?}");
            }
        }
    }

    #[test]
    fn a_nearly_planar_cell_takes_the_same_step_as_the_full_eigen_solve() {
        use crate::geom::normalize;
        // `AᵀA` of the normals of tilted planes turned by up to a few degrees (one
        // eigenvalue above the cut), and random `Aᵀb`: the closed-form axis against
        // nalgebra's decomposition; two clear directions are no plane.
        let mut next = crate::stage::regions::tests::lcg(17);
        let mut rnd = move || next() as f64 / 4294967296.0;
        let cut2 = 0.01;
        for k in 0..500 {
            let n0 = normalize([rnd() - 0.5, rnd() - 0.5, rnd() - 0.5]);
            let mut a = [0.0; 6];
            for _ in 0..3 + (rnd() * 4.0) as usize {
                let t = 0.05 * (rnd() - 0.5);
                let n = normalize([n0[0] + t, n0[1] - t, n0[2] + 0.5 * t]);
                let (x, y, z) = (n[0], n[1], n[2]);
                for (s, v) in a.iter_mut().zip([x * x, x * y, x * z, y * y, y * z, z * z]) {
                    *s += v;
                }
            }
            let atb = Vector3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5);
            let ata = Matrix3::new(a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5]);
            let bounds = eigenvalue_bounds(&a).expect("not a multiple of the identity");
            let step = plane_step(&a, bounds, &atb, cut2).expect("a plane");
            let mut want = Vector3::zeros();
            eigen_step(ata, &atb, cut2, &mut want);
            assert!((step - want).norm() < 1e-9, "{k}: {step:?} vs {want:?}");
        }
        // Two planes at right angles: no plane step.
        let a = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let b = eigenvalue_bounds(&a).unwrap();
        assert!(plane_step(&a, b, &Vector3::new(1.0, 1.0, 0.0), cut2).is_none());
    }

    #[test]
    fn qef_finds_the_corner_of_three_planes_and_stays_in_the_cell() {
        // Planes x = 0.3, y = 0.6, z = 0.2 in cell (0,0,0).
        let pts = [
            Crossing {
                pos: [0.3, 0.0, 0.0],
                normal: [1.0, 0.0, 0.0],
            },
            Crossing {
                pos: [0.3, 1.0, 1.0],
                normal: [1.0, 0.0, 0.0],
            },
            Crossing {
                pos: [0.0, 0.6, 0.0],
                normal: [0.0, 1.0, 0.0],
            },
            Crossing {
                pos: [1.0, 0.0, 0.2],
                normal: [0.0, 0.0, 1.0],
            },
        ];
        let (x, clamped) = place_vertex(&pts, [0, 0, 0], 0.1);
        assert!(!clamped);
        for (got, want) in x.iter().zip([0.3, 0.6, 0.2]) {
            assert!((got - want).abs() < 1e-12, "{x:?}");
        }
        // A plane alone: the mass point projected onto it (one direction kept).
        let plane = [
            Crossing {
                pos: [0.5, 0.0, 0.0],
                normal: [1.0, 0.0, 0.0],
            },
            Crossing {
                pos: [0.5, 1.0, 0.0],
                normal: [1.0, 0.0, 0.0],
            },
            Crossing {
                pos: [0.5, 1.0, 1.0],
                normal: [1.0, 0.0, 0.0],
            },
        ];
        let (x, _) = place_vertex(&plane, [0, 0, 0], 0.1);
        assert!((x[0] - 0.5).abs() < 1e-12 && (x[1] - 2.0 / 3.0).abs() < 1e-12);
        // Corner far outside: pulled back inside, towards the mass point.
        let far = [
            Crossing {
                pos: [1.0, 0.0, 0.5],
                normal: [1.0, -0.05, 0.0],
            },
            Crossing {
                pos: [0.0, 1.0, 0.5],
                normal: [-0.05, 1.0, 0.0],
            },
            Crossing {
                pos: [0.5, 0.5, 0.0],
                normal: [0.0, 0.0, 1.0],
            },
        ];
        let (x, clamped) = place_vertex(&far, [4, 5, 6], 0.1);
        assert!(clamped);
        for a in 0..3 {
            let o = [4.0, 5.0, 6.0][a];
            assert!(
                x[a] >= o + CELL_MARGIN && x[a] <= o + 1.0 - CELL_MARGIN,
                "{x:?}"
            );
        }
    }

    #[test]
    fn closed_form_eigenvalue_bounds_match_nalgebra() {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..200 {
            let mut a = [0.0; 6];
            for _ in 0..4 {
                let n = [rnd(), rnd(), rnd()];
                a[0] += n[0] * n[0];
                a[1] += n[0] * n[1];
                a[2] += n[0] * n[2];
                a[3] += n[1] * n[1];
                a[4] += n[1] * n[2];
                a[5] += n[2] * n[2];
            }
            let m = Matrix3::new(a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5]);
            let e = SymmetricEigen::new(m).eigenvalues;
            let (lo, hi) = eigenvalue_bounds(&a).unwrap();
            assert!(
                (lo - e.min()).abs() < 1e-9 && (hi - e.max()).abs() < 1e-9,
                "{a:?}"
            );
        }
    }

    #[test]
    fn keys_round_trip_including_the_virtual_layer() {
        let dims = [7, 5, 3];
        for c in [[-1, -1, -1], [6, 4, 2], [3, -1, 0]] {
            for slot in [0, 3, 9] {
                assert_eq!(key_cell(dims, cell_key(dims, c, slot)), (c, slot));
            }
        }
        assert!(cell_key(dims, [0, 0, 0], 15) < cell_key(dims, [1, 0, 0], 0));
        assert!(edge_id(dims, [-1, 0, 0], 2) < edge_id(dims, [0, 0, 0], 0));
    }

    #[test]
    fn owned_extents_tile_the_cells_with_the_virtual_layer() {
        let dims = [5u64, 4, 3];
        let grid = crate::grid::BrickGrid::new(dims, [2, 3, 2], [0; 3]);
        let all = Extent::new([-1; 3], [5, 4, 3]);
        let mut seen = std::collections::HashMap::new();
        for b in grid.bricks() {
            for c in owned_extent(&b.core, Outside::Label(0)).points() {
                *seen.entry(c).or_insert(0) += 1;
            }
        }
        assert_eq!(seen.len() as u64, all.len());
        assert!(seen.values().all(|&n| n == 1));
    }
}
