//! METHOD.md Step 2, the minimisation of `E`, one **cut block** at a time, so that the
//! edge-point graph of a volume larger than memory never has to be held whole.
//!
//! The volume is split into fixed blocks of [`CUT_BLOCK`]³ voxels — fixed, so the result
//! depends on neither the brick size, nor the thread count, nor the memory limit. A block's
//! problem is the graph of [`crate::stage::graph`] restricted to the offset-points of its
//! own edge-points; an edge to an offset-point of a neighbouring block, whose label is held
//! fixed, becomes the unary term `w·[l ≠ l_fixed]` (the edges reach one voxel, so the
//! block and a one-voxel ring around it hold all a block needs). Each block is minimised by
//! α-expansion starting from its current labels ([`crate::maxflow::solve_from`]), so no
//! block solve raises `E`.
//!
//! The blocks are visited in eight colours by the parity of their block coordinates: two
//! blocks of one colour are at least a block apart and share no edge, so they are solved in
//! parallel with the same result as one after the other (block Gauss–Seidel). Sweeps repeat
//! over the blocks whose neighbours' labels changed since they were last solved, until none
//! did. A volume within one block in every axis is one block with no ring: exactly the
//! α-expansion of the whole graph, as the paper.

use crate::grid::{Brick, BrickGrid, Extent, global_coord, global_index};
use crate::materials::Material;
use crate::maxflow::{MaxflowError, PottsProblem, solve_from};
use crate::stage::edges::EdgePoint;
use crate::stage::energy::{self, EnergyParams};
use crate::stage::graph::{self, Neighbours};
use crate::stage::offsets::PackedOffset;

/// Edge length of a cut block, voxels.
pub const CUT_BLOCK: u64 = 128;

/// Cap on sweeps over the blocks; reached only if labels keep changing by rounding noise.
pub const MAX_SWEEPS: usize = 16;

/// The cut blocks of a volume: cores of [`CUT_BLOCK`]³, padded by the one-voxel ring.
pub fn blocks(dims: [u64; 3]) -> BrickGrid {
    BrickGrid::new(dims, [CUT_BLOCK; 3], [1; 3])
}

/// The colour of a block, 0–7: blocks of one colour share no edge.
pub fn colour(b: &Brick) -> usize {
    (b.coord[0] & 1 | (b.coord[1] & 1) << 1 | (b.coord[2] & 1) << 2) as usize
}

/// The blocks whose core or one-voxel ring holds voxel `v`: the blocks that see its labels.
pub fn blocks_touching(grid: &BrickGrid, v: [i64; 3]) -> impl Iterator<Item = u64> + '_ {
    let range = |a: usize| {
        let lo = (v[a] - 1).max(0) as u64 / CUT_BLOCK;
        let hi = ((v[a] + 1) as u64 / CUT_BLOCK).min(grid.counts[a] - 1);
        lo..=hi
    };
    let (rx, ry, rz) = (range(0), range(1), range(2));
    let c = grid.counts;
    rz.flat_map(move |z| {
        let rx = rx.clone();
        ry.clone()
            .flat_map(move |y| rx.clone().map(move |x| x + c[0] * (y + c[1] * z)))
    })
}

/// What the block solves read: the kept edge-points (ascending global voxel index) and
/// their offset-points, with the energy's settings.
pub struct CutInput<'a> {
    pub dims: [u64; 3],
    pub spacing: [f64; 3],
    pub points: &'a [EdgePoint],
    pub offsets: &'a [[PackedOffset; 2]],
    pub materials: &'a [Material],
    pub energy: EnergyParams,
    /// [`Neighbours::AlongSurface`] (the robust data term) rather than every pair.
    pub along_surface: bool,
}

/// Where each grid row (`y`, `z`) of points starts in the sorted points: `starts[y + Y·z]`
/// is the first point at or after voxel `(0, y, z)` (4 bytes per row).
pub struct RowIndex {
    dims: [u64; 3],
    starts: Vec<u32>,
}

impl RowIndex {
    pub fn new(points: &[EdgePoint], dims: [u64; 3]) -> RowIndex {
        assert!(points.len() < u32::MAX as usize);
        let rows = (dims[1] * dims[2]) as usize;
        let mut starts = vec![0u32; rows + 1];
        let mut k = 0usize;
        for (r, s) in starts.iter_mut().enumerate() {
            let first = r as u64 * dims[0];
            while k < points.len() && points[k].index < first {
                k += 1;
            }
            *s = k as u32;
        }
        RowIndex { dims, starts }
    }

    /// The points whose voxels lie in `e` (within the volume), ascending.
    pub fn points_in(&self, points: &[EdgePoint], e: &Extent) -> Vec<u32> {
        let d = self.dims;
        let mut out = Vec::new();
        if e.is_empty() {
            return out;
        }
        for z in e.min[2]..e.max[2] {
            for y in e.min[1]..e.max[1] {
                let r = (y as u64 + d[1] * z as u64) as usize;
                let (a, b) = (self.starts[r] as usize, self.starts[r + 1] as usize);
                let row = &points[a..b];
                let lo = global_index(d, [e.min[0], y, z]);
                let hi = global_index(d, [e.max[0], y, z]);
                let i = row.partition_point(|p| p.index < lo);
                let j = row.partition_point(|p| p.index < hi);
                out.extend((a + i) as u32..(a + j) as u32);
            }
        }
        out
    }
}

/// One block's share of the graph.
pub struct BlockGraph {
    /// Global numbers of the block's own edge-points, ascending; own point `i` has the
    /// local nodes `2i` (`+n` side) and `2i + 1`.
    pub own: Vec<u32>,
    /// The data term of the own nodes, `materials` costs per node.
    pub unary: Vec<f32>,
    /// Edges between own nodes (local numbers), `λ·S`, in the order of `graph::build`.
    pub inner: Vec<(u32, u32, f32)>,
    /// Edges from an own node (local) to a node of the ring (global node number `2k + s`).
    pub outer: Vec<(u32, u32, f32)>,
}

/// The block's graph: its points and those of its one-voxel ring, their edges, the data
/// term of its own nodes.
pub fn block_graph(input: &CutInput, rows: &RowIndex, block: &Brick) -> BlockGraph {
    let own: Vec<u32> = rows.points_in(input.points, &block.core);
    let mut out = BlockGraph {
        unary: Vec::with_capacity(own.len() * 2 * input.materials.len()),
        own,
        inner: Vec::new(),
        outer: Vec::new(),
    };
    if out.own.is_empty() {
        return out;
    }
    let list: Vec<u32> = rows.points_in(input.points, &block.padded);
    let pt = |l: usize| &input.points[list[l] as usize];
    let voxels: Vec<u64> = (0..list.len()).map(|l| pt(l).index).collect();
    let normals: Vec<[f64; 3]> = (0..list.len()).map(|l| pt(l).n.map(f64::from)).collect();
    let positions: Vec<[f64; 3]> = (0..list.len()).map(|l| pt(l).p).collect();
    // Local own number of each listed point, `u32::MAX` for the ring.
    let mut local = vec![u32::MAX; list.len()];
    let mut next = 0u32;
    for (l, slot) in local.iter_mut().enumerate() {
        if block.core.contains(global_coord(input.dims, voxels[l])) {
            *slot = next;
            next += 1;
        }
    }
    debug_assert_eq!(next as usize, out.own.len());
    let which = if input.along_surface {
        Neighbours::AlongSurface {
            positions: &positions,
            spacing: input.spacing,
        }
    } else {
        Neighbours::All
    };
    let pairs = graph::build(input.dims, &voxels, &normals, which);
    let side = |n: u32| input.offsets[list[(n / 2) as usize] as usize][(n % 2) as usize].unpack();
    for (a, b) in pairs {
        let (la, lb) = (local[(a / 2) as usize], local[(b / 2) as usize]);
        let global = |n: u32| 2 * list[(n / 2) as usize] + n % 2;
        let own_node = |l: u32, n: u32| 2 * l + n % 2;
        match (la != u32::MAX, lb != u32::MAX) {
            (false, false) => continue,
            (true, true) => {
                let w = energy::smoothness(&side(a), &side(b), &input.energy);
                out.inner.push((own_node(la, a), own_node(lb, b), w));
            }
            (true, false) => {
                let w = energy::smoothness(&side(a), &side(b), &input.energy);
                out.outer.push((own_node(la, a), global(b), w));
            }
            (false, true) => {
                let w = energy::smoothness(&side(a), &side(b), &input.energy);
                out.outer.push((own_node(lb, b), global(a), w));
            }
        }
    }
    for &k in &out.own {
        for q in &input.offsets[k as usize] {
            energy::data_costs(&q.unpack(), input.materials, &input.energy, &mut out.unary);
        }
    }
    out
}

/// The labels a block solve gave its own points, with its figures.
pub struct BlockSolution {
    pub labels: Vec<[u8; 2]>,
    /// Whether any own label changed.
    pub changed: bool,
    pub components: u64,
    pub rounds: u64,
    pub moves: u64,
}

/// α-expansion of one block with the ring's labels fixed, from the current `labels` (one
/// pair per edge-point of the whole volume).
pub fn solve_block(
    g: &BlockGraph,
    n_labels: usize,
    labels: &[[u8; 2]],
) -> Result<BlockSolution, MaxflowError> {
    let mut unary = g.unary.clone();
    for &(a, node, w) in &g.outer {
        let fixed = labels[(node / 2) as usize][(node % 2) as usize] as usize;
        for (j, u) in unary[a as usize * n_labels..(a as usize + 1) * n_labels]
            .iter_mut()
            .enumerate()
        {
            if j != fixed {
                *u += w;
            }
        }
    }
    let initial: Vec<u32> = g
        .own
        .iter()
        .flat_map(|&k| labels[k as usize].map(u32::from))
        .collect();
    let problem = PottsProblem::new(n_labels, unary, g.inner.clone())?;
    let sol = solve_from(&problem, &initial)?;
    let changed = sol.labels != initial;
    Ok(BlockSolution {
        labels: sol
            .labels
            .chunks_exact(2)
            .map(|l| [l[0] as u8, l[1] as u8])
            .collect(),
        changed,
        components: sol.stats.components.len() as u64,
        rounds: sol.stats.max_rounds() as u64,
        moves: sol.stats.total_moves() as u64,
    })
}

/// A block's share of `E(labels)`: its own nodes' data terms, its inner edges, and the
/// edges to the ring whose own point comes first (so every edge of the graph is counted
/// by exactly one block); with the number of those edges.
pub fn block_energy(g: &BlockGraph, n_labels: usize, labels: &[[u8; 2]]) -> (f64, u64) {
    let label = |node: u32| labels[(node / 2) as usize][(node % 2) as usize];
    let own_label = |a: u32| labels[g.own[(a / 2) as usize] as usize][(a % 2) as usize];
    let mut e = 0.0;
    for (a, row) in g.unary.chunks_exact(n_labels).enumerate() {
        e += row[own_label(a as u32) as usize] as f64;
    }
    let mut edges = g.inner.len() as u64;
    for &(a, b, w) in &g.inner {
        if own_label(a) != own_label(b) {
            e += w as f64;
        }
    }
    for &(a, node, w) in &g.outer {
        if g.own[(a / 2) as usize] < node / 2 {
            edges += 1;
            if own_label(a) != label(node) {
                e += w as f64;
            }
        }
    }
    (e, edges)
}

/// The data term's own choice for one edge-point's two offset-points: per side the
/// material of least cost (the lowest on ties, as α-expansion's start).
pub fn argmin_labels(q: &[PackedOffset; 2], input: &CutInput, costs: &mut Vec<f32>) -> [u8; 2] {
    q.map(|s| {
        costs.clear();
        energy::data_costs(&s.unpack(), input.materials, &input.energy, costs);
        let mut best = 0;
        for (l, &v) in costs.iter().enumerate().skip(1) {
            if v < costs[best] {
                best = l;
            }
        }
        best as u8
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(dims: [u64; 3], v: [i64; 3]) -> EdgePoint {
        EdgePoint {
            index: global_index(dims, v),
            p: v.map(|c| c as f64),
            n: [1.0, 0.0, 0.0],
            g: 1.0,
            sigma: f32::NAN,
        }
    }

    #[test]
    fn row_index_finds_exactly_the_points_of_an_extent() {
        let dims = [9, 7, 5];
        let mut s = 11u64;
        let pts: Vec<EdgePoint> = (0..dims.iter().product::<u64>())
            .filter(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
                (s >> 60) < 5
            })
            .map(|i| point(dims, global_coord(dims, i)))
            .collect();
        let rows = RowIndex::new(&pts, dims);
        for e in [
            Extent::new([0, 0, 0], [9, 7, 5]),
            Extent::new([2, 1, 1], [5, 6, 3]),
            Extent::new([8, 6, 4], [9, 7, 5]),
            Extent::new([3, 3, 3], [3, 4, 4]),
        ] {
            let want: Vec<u32> = (0..pts.len() as u32)
                .filter(|&k| e.contains(global_coord(dims, pts[k as usize].index)))
                .collect();
            assert_eq!(rows.points_in(&pts, &e), want, "{e:?}");
        }
    }

    #[test]
    fn blocks_touching_a_voxel_are_those_whose_padded_extent_holds_it() {
        let grid = blocks([300, 260, 129]);
        for v in [
            [0, 0, 0],
            [127, 128, 128],
            [128, 127, 0],
            [255, 256, 64],
            [299, 259, 128],
        ] {
            let mut got: Vec<u64> = blocks_touching(&grid, v).collect();
            got.sort();
            let want: Vec<u64> = grid
                .bricks()
                .filter(|b| b.padded.contains(v))
                .map(|b| b.index)
                .collect();
            assert_eq!(got, want, "{v:?}");
        }
    }

    #[test]
    fn a_block_of_one_colour_never_reads_or_writes_another_of_that_colour() {
        // A block solve writes its core and reads its one-voxel ring: two blocks solved at
        // once must not reach into each other's core.
        let grid = blocks([700, 300, 260]);
        assert_eq!(grid.counts, [6, 3, 3]);
        let all: Vec<Brick> = grid.bricks().collect();
        for a in &all {
            for b in &all {
                if a.index != b.index && colour(a) == colour(b) {
                    assert!(a.padded.intersect(&b.core).is_empty(), "{a:?} / {b:?}");
                }
            }
        }
        // And the colouring is not trivially satisfied: neighbours do touch.
        let (a, b) = (grid.brick(0), grid.brick(1));
        assert!(!a.padded.intersect(&b.core).is_empty());
    }
}
