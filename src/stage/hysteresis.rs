//! Hysteresis across bricks (METHOD.md Step 1, "Hysteresis"): keep an edge-voxel if it is
//! 26-connected, through edge-voxels with `|g| > T_low`, to one with `|g| > T_high` — a global
//! connectivity, traced across brick boundaries.
//!
//! Two steps, so that what crosses between bricks is only their boundary layers:
//! 1. per brick, [`local_components`]: union-find of the core's candidates (`|g| > T_low`)
//!    by 26-connectivity into local components, each strong if it holds a point with
//!    `|g| > T_high`. Components that touch the core's boundary layer (the outermost voxel
//!    layer on each face not on the volume's boundary) get a slot in the brick's [`Seam`],
//!    with the boundary candidates keyed by global voxel index (64-bit);
//! 2. globally, [`resolve`]: a union-find over the seam slots of all bricks, joined by the
//!    26-neighbour links between boundary candidates of neighbouring bricks (across faces,
//!    edges and corners); a slot is kept if its global root is strong.
//!
//! A component that touches no boundary is kept if it is strong ([`LocalComponents::kept`]).

use crate::grid::{BrickGrid, Extent, global_coord, global_index};
use crate::stage::edges::{BrickEdges, EdgePoint};

/// No component (a point with `|g| ≤ T_low`) or no seam slot (an interior component).
pub const NONE: u32 = u32::MAX;

/// Errors of the global step: the seams handed over do not match the grid.
#[derive(Debug, thiserror::Error)]
pub enum HysteresisError {
    #[error("hysteresis: {got} brick seams for a grid of {want} bricks")]
    Count { got: usize, want: u64 },
    #[error(
        "hysteresis: seam {index} has core {got:?}, but brick {index} of the grid has {want:?}"
    )]
    Core {
        index: usize,
        got: Extent,
        want: Extent,
    },
}

/// The local components of one brick.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LocalComponents {
    /// Per point of the brick's [`BrickEdges`]: its component, or [`NONE`] if `|g| ≤ T_low`.
    pub component: Vec<u32>,
    /// Per component: holds a point with `|g| > T_high`.
    pub strong: Vec<bool>,
    /// Per component: its slot in the brick's [`Seam`], or [`NONE`] if it stays inside.
    pub seam_slot: Vec<u32>,
}

/// What one brick hands to the global step: its boundary layer.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Seam {
    pub core: Extent,
    /// Per slot (a component touching the boundary layer): strong.
    pub strong: Vec<bool>,
    /// The candidates of the boundary layer: (global voxel index, slot), sorted by index.
    pub points: Vec<(u64, u32)>,
}

/// Union-find with path halving and union by size; deterministic.
struct UnionFind {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> UnionFind {
        UnionFind {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = p;
        }
        x
    }

    fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        self.link(a, b);
    }

    /// Joins the trees of roots `a` and `b`; returns the root of the joined tree.
    fn link(&mut self, mut a: u32, mut b: u32) -> u32 {
        if a == b {
            return a;
        }
        if self.size[a as usize] < self.size[b as usize]
            || (self.size[a as usize] == self.size[b as usize] && b < a)
        {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b as usize] = a;
        self.size[a as usize] += self.size[b as usize];
        a
    }
}

/// Whether `v` lies in the outermost layer of `core` on a face shared with another brick.
fn on_seam(v: [i64; 3], core: &Extent, dims: [u64; 3]) -> bool {
    (0..3).any(|a| {
        (v[a] == core.min[a] && core.min[a] > 0)
            || (v[a] == core.max[a] - 1 && core.max[a] < dims[a] as i64)
    })
}

/// Step 1 of the hysteresis on one brick: candidates are the points with `g > t_low`.
/// (The floor `detect` ran with must not exceed `t_low`, or candidates are missing.)
pub fn local_components(edges: &BrickEdges, t_low: f64, t_high: f64) -> (LocalComponents, Seam) {
    let pts = &edges.points;
    label_points(
        &edges.core,
        edges.dims,
        pts.len(),
        |i| (pts[i].index, pts[i].g),
        t_low,
        t_high,
    )
}

/// [`local_components`] of `n` points given as `point(i) = (global index, |g|)`, sorted by
/// index, all inside `core`.
pub fn label_points(
    core: &Extent,
    dims: [u64; 3],
    n: usize,
    point: impl Fn(usize) -> (u64, f32),
    t_low: f64,
    t_high: f64,
) -> (LocalComponents, Seam) {
    // Decoded once: a global index costs two 64-bit divisions.
    let coords: Vec<[i64; 3]> = (0..n).map(|i| global_coord(dims, point(i).0)).collect();
    label_with(core, dims, n, &point, |i| coords[i], t_low, t_high)
}

/// [`label_points`] with the caller's coordinates (`coord(i)`, global voxel, consistent with
/// the indices) — `detect` knows them already.
///
/// The points are sorted, so they come plane (`z`) by plane, each plane in x-fastest order:
/// a point's 13 preceding neighbours lie in its own plane (`(x − 1, y)`, `(x − 1 ..= x + 1,
/// y − 1)`) and in the plane below. The candidates of those two planes are kept in two
/// dense slot planes over the core (grown by one voxel in x and y, so that no neighbour
/// needs a bounds test), which a few hundred kilobytes hold for any core of 128².
pub fn label_with(
    core: &Extent,
    dims: [u64; 3],
    n: usize,
    point: impl Fn(usize) -> (u64, f32),
    coord: impl Fn(usize) -> [i64; 3],
    t_low: f64,
    t_high: f64,
) -> (LocalComponents, Seam) {
    let core = *core;
    let shape = core.shape().map(|s| s as usize);
    let w = shape[0] + 2;
    let plane = w * (shape[1] + 2);
    let pos =
        |v: [i64; 3]| (v[0] - core.min[0] + 1) as usize + w * (v[1] - core.min[1] + 1) as usize;
    let candidate = |i: usize| point(i).1 as f64 > t_low;
    let mut uf = UnionFind::new(n);
    let mut slots = vec![NONE; 2 * plane];
    // Per slot plane: the z it holds and the range of points of that plane.
    let mut held = [(i64::MIN, 0usize, 0usize); 2];
    let same = [1, w + 1, w, w - 1];
    let mut b = 0;
    while b < n {
        let z = coord(b)[2];
        let mut e = b + 1;
        while e < n && coord(e)[2] == z {
            e += 1;
        }
        let sp = (z & 1) as usize;
        let (lo, hi) = slots.split_at_mut(plane);
        let (cur, below) = if sp == 0 { (lo, &*hi) } else { (hi, &*lo) };
        // This slot plane held plane z − 2 or older: empty it.
        for j in held[sp].1..held[sp].2 {
            cur[pos(coord(j))] = NONE;
        }
        held[sp] = (z, b, e);
        let adjacent = held[1 - sp].0 == z - 1;
        for i in b..e {
            if !candidate(i) {
                continue;
            }
            let p = pos(coord(i));
            cur[p] = i as u32;
            // The root of i's tree so far (i is new: its own).
            let mut root = i as u32;
            let mut join = |j: u32| {
                if j != NONE {
                    let r = uf.find(j);
                    root = uf.link(root, r);
                }
            };
            for d in same {
                join(cur[p - d]);
            }
            if adjacent {
                for r in [p - w, p, p + w] {
                    join(below[r - 1]);
                    join(below[r]);
                    join(below[r + 1]);
                }
            }
        }
        b = e;
    }

    // Components and seam slots, numbered in order of first appearance.
    let mut root_comp = vec![NONE; n];
    let mut local = LocalComponents {
        component: vec![NONE; n],
        strong: Vec::new(),
        seam_slot: Vec::new(),
    };
    let mut seam = Seam {
        core,
        strong: Vec::new(),
        points: Vec::new(),
    };
    for i in 0..n {
        if !candidate(i) {
            continue;
        }
        let r = uf.find(i as u32) as usize;
        if root_comp[r] == NONE {
            root_comp[r] = local.strong.len() as u32;
            local.strong.push(false);
            local.seam_slot.push(NONE);
        }
        let c = root_comp[r];
        local.component[i] = c;
        if point(i).1 as f64 > t_high {
            local.strong[c as usize] = true;
        }
    }
    for i in 0..n {
        let c = local.component[i];
        if c == NONE || !on_seam(coord(i), &core, dims) {
            continue;
        }
        if local.seam_slot[c as usize] == NONE {
            local.seam_slot[c as usize] = seam.strong.len() as u32;
            seam.strong.push(local.strong[c as usize]);
        }
        seam.points.push((point(i).0, local.seam_slot[c as usize]));
    }
    (local, seam)
}

/// Step 2: joins the seams of all bricks (`seams[b]` from brick `b` of `grid`) and returns,
/// per brick and seam slot, whether the slot's global component is strong (kept). Each
/// brick's links to its neighbours are found in parallel (on the rayon pool the caller
/// installs: the driver's), the union is serial in brick order, so the result does not
/// depend on the thread count.
pub fn resolve(grid: &BrickGrid, seams: &[Seam]) -> Result<Vec<Vec<bool>>, HysteresisError> {
    use rayon::prelude::*;
    check(grid, seams)?;
    let links: Vec<_> = (0..seams.len())
        .into_par_iter()
        .map(|b| seam_links(grid, seams, b))
        .collect();
    Ok(join(seams, &links))
}

/// That there is one seam per brick of `grid`, each of its brick's core.
fn check(grid: &BrickGrid, seams: &[Seam]) -> Result<(), HysteresisError> {
    if seams.len() as u64 != grid.len() {
        return Err(HysteresisError::Count {
            got: seams.len(),
            want: grid.len(),
        });
    }
    for (b, s) in seams.iter().enumerate() {
        let want = grid.brick(b as u64).core;
        if s.core != want {
            return Err(HysteresisError::Core {
                index: b,
                got: s.core,
                want,
            });
        }
    }
    Ok(())
}

/// The links of brick `b`'s seam points to their 26-neighbours in the seams of the bricks
/// after it (each link between two bricks is found from the lower one): `(slot in b, brick,
/// slot in that brick)`, in the order [`join`] unites them. `seams` must pass [`check`].
fn seam_links(grid: &BrickGrid, seams: &[Seam], b: usize) -> Vec<(u32, u32, u32)> {
    let dims = grid.volume.shape();
    let s = &seams[b];
    let mut links = Vec::new();
    for &(index, slot) in &s.points {
        let v = global_coord(dims, index);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let q = [v[0] + dx, v[1] + dy, v[2] + dz];
                    if !grid.volume.contains(q) || s.core.contains(q) {
                        continue;
                    }
                    let nb = grid.brick_of(q) as usize;
                    if nb < b {
                        continue;
                    }
                    let key = global_index(dims, q);
                    let other = &seams[nb].points;
                    if let Ok(k) = other.binary_search_by_key(&key, |e| e.0) {
                        links.push((slot, nb as u32, other[k].1));
                    }
                }
            }
        }
    }
    links
}

/// Unites the seam slots along `links[b]` ([`seam_links`] of each brick `b`, in brick
/// order) and returns, per brick and seam slot, whether its global component is strong.
fn join(seams: &[Seam], links: &[Vec<(u32, u32, u32)>]) -> Vec<Vec<bool>> {
    let mut offset = Vec::with_capacity(seams.len() + 1);
    offset.push(0u32);
    for (b, s) in seams.iter().enumerate() {
        offset.push(offset[b] + s.strong.len() as u32);
    }
    let total = offset[seams.len()] as usize;
    let mut uf = UnionFind::new(total);
    for (b, l) in links.iter().enumerate() {
        for &(slot, nb, other) in l {
            uf.union(offset[b] + slot, offset[nb as usize] + other);
        }
    }
    let mut strong = vec![false; total];
    for (b, s) in seams.iter().enumerate() {
        for (slot, &st) in s.strong.iter().enumerate() {
            if st {
                let r = uf.find(offset[b] + slot as u32);
                strong[r as usize] = true;
            }
        }
    }
    seams
        .iter()
        .enumerate()
        .map(|(b, s)| {
            (0..s.strong.len() as u32)
                .map(|slot| strong[uf.find(offset[b] + slot) as usize])
                .collect()
        })
        .collect()
}

impl LocalComponents {
    /// Per component: kept (strong itself if interior, else its global root's verdict from
    /// [`resolve`] for this brick).
    pub fn kept(&self, resolved: &[bool]) -> Vec<bool> {
        self.strong
            .iter()
            .zip(&self.seam_slot)
            .map(|(&st, &slot)| {
                if slot == NONE {
                    st
                } else {
                    resolved[slot as usize]
                }
            })
            .collect()
    }

    /// Per point of the brick: kept.
    pub fn kept_points(&self, resolved: &[bool]) -> Vec<bool> {
        let kept = self.kept(resolved);
        self.component
            .iter()
            .map(|&c| c != NONE && kept[c as usize])
            .collect()
    }
}

/// The kept points of a brick, in order.
pub fn keep(edges: &BrickEdges, local: &LocalComponents, resolved: &[bool]) -> Vec<EdgePoint> {
    local
        .kept_points(resolved)
        .iter()
        .zip(&edges.points)
        .filter_map(|(&k, p)| k.then_some(*p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::edges::EdgeStats;
    use std::collections::HashMap;

    fn point(dims: [u64; 3], v: [i64; 3], g: f32) -> EdgePoint {
        EdgePoint {
            index: global_index(dims, v),
            p: v.map(|c| c as f64),
            n: [1.0, 0.0, 0.0],
            g,
            sigma: f32::NAN,
        }
    }

    /// Splits global points into per-brick edge lists, as `detect` would return them.
    fn split(grid: &BrickGrid, pts: &[EdgePoint]) -> Vec<BrickEdges> {
        let dims = grid.volume.shape();
        let mut per: Vec<Vec<EdgePoint>> = vec![Vec::new(); grid.len() as usize];
        for p in pts {
            per[grid.brick_of(global_coord(dims, p.index)) as usize].push(*p);
        }
        per.into_iter()
            .enumerate()
            .map(|(b, mut points)| {
                points.sort_by_key(|p| p.index);
                BrickEdges {
                    core: grid.brick(b as u64).core,
                    dims,
                    points,
                    stats: EdgeStats::default(),
                }
            })
            .collect()
    }

    /// Kept flags by global index through the brick-wise path.
    fn bricked(grid: &BrickGrid, pts: &[EdgePoint], lo: f64, hi: f64) -> HashMap<u64, bool> {
        let edges = split(grid, pts);
        let (locals, seams): (Vec<_>, Vec<_>) =
            edges.iter().map(|e| local_components(e, lo, hi)).unzip();
        let resolved = resolve(grid, &seams).unwrap();
        let mut out = HashMap::new();
        for (b, e) in edges.iter().enumerate() {
            for (p, k) in e.points.iter().zip(locals[b].kept_points(&resolved[b])) {
                out.insert(p.index, k);
            }
        }
        out
    }

    #[test]
    fn every_one_of_the_26_neighbours_joins_and_nothing_two_voxels_away_does() {
        let dims = [7, 7, 7];
        let core = Extent::from_dims(dims);
        let c = [3i64, 3, 3];
        for dz in -2..=2i64 {
            for dy in -2..=2i64 {
                for dx in -2..=2i64 {
                    if (dx, dy, dz) == (0, 0, 0) {
                        continue;
                    }
                    let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                    let mut pts = [point(dims, c, 5.0), point(dims, q, 5.0)];
                    pts.sort_by_key(|p| p.index);
                    let (local, _) =
                        label_points(&core, dims, 2, |i| (pts[i].index, pts[i].g), 1.0, 10.0);
                    let adjacent = dx.abs() <= 1 && dy.abs() <= 1 && dz.abs() <= 1;
                    assert_eq!(
                        local.component[0] == local.component[1],
                        adjacent,
                        "offset {:?}",
                        [dx, dy, dz]
                    );
                }
            }
        }
    }

    /// Kept flags by a plain global union-find over all candidates.
    fn brute(dims: [u64; 3], pts: &[EdgePoint], lo: f64, hi: f64) -> HashMap<u64, bool> {
        let by_index: HashMap<u64, usize> =
            pts.iter().enumerate().map(|(i, p)| (p.index, i)).collect();
        let mut uf = UnionFind::new(pts.len());
        let vol = Extent::from_dims(dims);
        for (i, p) in pts.iter().enumerate() {
            if p.g as f64 <= lo {
                continue;
            }
            let v = global_coord(dims, p.index);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let q = [v[0] + dx, v[1] + dy, v[2] + dz];
                        if !vol.contains(q) {
                            continue;
                        }
                        if let Some(&j) = by_index.get(&global_index(dims, q))
                            && pts[j].g as f64 > lo
                        {
                            uf.union(i as u32, j as u32);
                        }
                    }
                }
            }
        }
        let mut strong = vec![false; pts.len()];
        for (i, p) in pts.iter().enumerate() {
            if p.g as f64 > hi {
                let r = uf.find(i as u32);
                strong[r as usize] = true;
            }
        }
        pts.iter()
            .enumerate()
            .map(|(i, p)| {
                (
                    p.index,
                    p.g as f64 > lo && strong[uf.find(i as u32) as usize],
                )
            })
            .collect()
    }

    #[test]
    fn a_weak_chain_linked_to_a_strong_edge_only_through_a_neighbouring_brick_is_kept() {
        let dims = [12, 8, 8];
        let grid = BrickGrid::new(dims, [6, 8, 8], [0; 3]);
        let (lo, hi) = (1.0, 10.0);
        // Brick 0: strong (3,1,1) — weak (4,1,1), (5,1,1); brick 1: weak (6,1,2), (6,1,3);
        // back in brick 0: weak (5,1,4), (4,1,4), (3,2,5). Brick 0 alone sees two components.
        // Also a weak chain across a face diagonal into brick 1 from an isolated weak start.
        let chain = [
            ([3, 1, 1], 20.0),
            ([4, 1, 1], 2.0),
            ([5, 1, 1], 2.0),
            ([6, 1, 2], 2.0),
            ([6, 1, 3], 2.0),
            ([5, 1, 4], 2.0),
            ([4, 1, 4], 2.0),
            ([3, 2, 5], 2.0),
        ];
        let lonely = [([4, 6, 6], 2.0), ([5, 6, 6], 2.0), ([6, 5, 5], 2.0)];
        let below = [([7, 1, 1], 0.5)]; // neighbour of (6,1,2), but not a candidate
        let pts: Vec<EdgePoint> = chain
            .iter()
            .chain(&lonely)
            .chain(&below)
            .map(|&(v, g)| point(dims, v, g))
            .collect();
        let kept = bricked(&grid, &pts, lo, hi);
        for (v, _) in chain {
            assert!(
                kept[&global_index(dims, v)],
                "{v:?} of the chain was dropped"
            );
        }
        for (v, _) in lonely.iter().chain(&below) {
            assert!(!kept[&global_index(dims, *v)], "{v:?} should be dropped");
        }
        // Brick 0 alone holds (5,1,4), (4,1,4), (3,2,5) as a weak component: only the
        // seam makes it kept.
        let edges = split(&grid, &pts);
        let (local, _) = local_components(&edges[0], lo, hi);
        let i = edges[0]
            .points
            .iter()
            .position(|p| p.index == global_index(dims, [4, 1, 4]))
            .unwrap();
        assert!(!local.strong[local.component[i] as usize]);
        assert_ne!(local.seam_slot[local.component[i] as usize], NONE);
    }

    #[test]
    fn chains_cross_brick_edges_and_corners() {
        let dims = [8, 8, 8];
        let grid = BrickGrid::new(dims, [4, 4, 4], [0; 3]);
        // Diagonal through the corner shared by all eight bricks, strong only at the start.
        let pts: Vec<EdgePoint> = [
            ([2, 2, 2], 20.0),
            ([3, 3, 3], 2.0),
            ([4, 4, 4], 2.0),
            ([5, 5, 5], 2.0),
            // Across the edge x = 3|4, y = 3|4 only (z stays in one brick layer).
            ([4, 3, 1], 2.0),
            ([3, 4, 1], 2.0),
            ([2, 5, 1], 20.0),
        ]
        .iter()
        .map(|&(v, g)| point(dims, v, g))
        .collect();
        let kept = bricked(&grid, &pts, 1.0, 10.0);
        assert!(kept.values().all(|&k| k), "{kept:?}");
    }

    #[test]
    fn brick_wise_hysteresis_equals_a_global_union_find_on_random_candidates() {
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        for dims in [[13u64, 11, 9], [7, 16, 5], [20, 3, 12]] {
            for density in [0.15, 0.35] {
                let mut pts = Vec::new();
                for p in Extent::from_dims(dims).points() {
                    if (next() % 1000) as f64 / 1000.0 < density {
                        // |g| in [0, 12): some below T_low, a few above T_high.
                        let g = (next() % 1200) as f32 / 100.0;
                        pts.push(point(dims, p, g));
                    }
                }
                let want = brute(dims, &pts, 1.0, 11.0);
                assert!(want.values().any(|&k| k) && want.values().any(|&k| !k));
                for core in [
                    [1, 1, 1],
                    [2, 3, 4],
                    [4, 4, 4],
                    [5, 7, 3],
                    [6, 2, 9],
                    [64, 64, 64],
                ] {
                    let grid = BrickGrid::new(dims, core, [0; 3]);
                    let got = bricked(&grid, &pts, 1.0, 11.0);
                    assert_eq!(got, want, "dims {dims:?} core {core:?} density {density}");
                }
            }
        }
    }

    #[test]
    fn seams_hold_only_the_boundary_layer_and_mismatched_seams_are_refused() {
        let dims = [10, 10, 10];
        let grid = BrickGrid::new(dims, [5, 10, 10], [0; 3]);
        let pts: Vec<EdgePoint> = Extent::from_dims(dims)
            .points()
            .map(|v| point(dims, v, 5.0))
            .collect();
        let edges = split(&grid, &pts);
        let (_, seam) = local_components(&edges[0], 1.0, 10.0);
        // Only the face x = 4 borders another brick: 100 points.
        assert_eq!(seam.points.len(), 100);
        assert!(
            seam.points
                .iter()
                .all(|&(i, _)| global_coord(dims, i)[0] == 4)
        );
        let (_, seam1) = local_components(&edges[1], 1.0, 10.0);
        assert!(matches!(
            resolve(&grid, std::slice::from_ref(&seam)),
            Err(HysteresisError::Count { .. })
        ));
        assert!(matches!(
            resolve(&grid, &[seam1.clone(), seam1]),
            Err(HysteresisError::Core { .. })
        ));
    }
}
