//! METHOD.md Step 3, "Compounding", the part the paper leaves open: grid points where no
//! `f_j` is defined lie away from every interface, and still need a label for the mesh to
//! close. Each 6-connected region of such points takes the label most common among the
//! labelled grid points bordering it (ties: the lower label); a region with no labelled
//! border at all (a volume without edges) takes the material whose value is nearest the
//! region's mean CT value.
//!
//! Regions cross bricks, so this is a global connected-component problem solved in two
//! steps: [`local_regions`] over one brick's core (a pure function) codes the core's labels
//! as runs along x ([`RunLabels`]), undefined runs carrying their component; [`resolve`]
//! unites the regions of face-adjacent bricks through the runs of their facing rows and
//! decides every region's label; [`final_labels`] reads the finished labels of any box
//! from the bricks' runs. Everything works on runs, not points: a core is mostly one
//! undefined region, and its runs are few. Each run also carries what its values say
//! ([`RunValues`]: their range, the materials nearest to them) and each region the sums of
//! its values and their squares, for the component floor ([`super::topology`]). Component numbering (scan order of a component's
//! first point) is a pure function of the core's labels.

use crate::grid::{BrickGrid, Extent};

/// A grid point where no `f_j` is defined.
pub const UNDEFINED: u8 = 255;

/// Codes of [`RunLabels`] from this value up are components (`code − COMPONENT`).
pub const COMPONENT: u32 = 256;

/// A core's labels, run-length coded along x: per row `(y, z)` its maximal runs of one
/// code, in x order. A code below [`COMPONENT`] is a label; from it up, the component
/// `code − COMPONENT` of undefined points.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RunLabels {
    core: Extent,
    /// `row_start[r]..row_start[r + 1]`: the runs of row `r = y + ny·z` (core-relative).
    row_start: Vec<u32>,
    /// `(start x relative to the core, code)`; a run ends where the next one starts.
    pub(crate) runs: Vec<(u32, u32)>,
}

impl RunLabels {
    pub fn core(&self) -> &Extent {
        &self.core
    }

    /// Heap bytes held.
    pub fn heap_bytes(&self) -> u64 {
        (self.row_start.capacity() * 4 + self.runs.capacity() * 8) as u64
    }

    /// Number of runs (a measure of the memory held: 8 bytes each).
    pub fn len(&self) -> usize {
        self.runs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// The runs of core-relative row `(y, z)`.
    #[inline]
    pub(crate) fn row(&self, y: usize, z: usize) -> &[(u32, u32)] {
        let r = y + self.core.shape()[1] as usize * z;
        &self.runs[self.row_start[r] as usize..self.row_start[r + 1] as usize]
    }

    /// Index in [`RunLabels::len`]'s order of the first run of core-relative row `(y, z)`.
    #[inline]
    pub(crate) fn row_first(&self, y: usize, z: usize) -> usize {
        self.row_start[y + self.core.shape()[1] as usize * z] as usize
    }

    /// The code at point `p` of the core.
    pub fn code_at(&self, p: [i64; 3]) -> u32 {
        debug_assert!(self.core.contains(p));
        let l: [usize; 3] = std::array::from_fn(|a| (p[a] - self.core.min[a]) as usize);
        let row = self.row(l[1], l[2]);
        row[row.partition_point(|r| r.0 as usize <= l[0]) - 1].1
    }
}

/// Calls `f(code_a, code_b, length)` for every maximal x-interval on which runs of rows `a`
/// and `b` (both covering `[0, len)`) overlap.
#[inline]
fn overlaps(a: &[(u32, u32)], b: &[(u32, u32)], len: u32, mut f: impl FnMut(u32, u32, u32)) {
    overlapping_runs(a, b, len, |i, j, k| f(a[i].1, b[j].1, k));
}

/// Calls `f(i, j, length)` for every maximal x-interval on which run `a[i]` overlaps run
/// `b[j]` (both rows covering `[0, len)`).
#[inline]
pub(crate) fn overlapping_runs(
    a: &[(u32, u32)],
    b: &[(u32, u32)],
    len: u32,
    mut f: impl FnMut(usize, usize, u32),
) {
    let (mut i, mut j) = (0, 0);
    let mut x = 0;
    while i < a.len() && j < b.len() {
        let ea = a.get(i + 1).map_or(len, |r| r.0);
        let eb = b.get(j + 1).map_or(len, |r| r.0);
        let e = ea.min(eb);
        f(i, j, e - x);
        x = e;
        if ea == e {
            i += 1;
        }
        if eb == e {
            j += 1;
        }
    }
}

/// One brick's regions of undefined points.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegionBrick {
    pub core: Extent,
    pub n_comps: u32,
    /// `votes[c · n_materials + j]`: labelled 6-neighbours inside the core with label `j`.
    pub votes: Vec<u64>,
    pub value_sum: Vec<f64>,
    /// Per component, the sum of its values' squares (the interior noise, [`super::topology`]).
    pub value_sq: Vec<f64>,
    pub value_count: Vec<u64>,
    /// The core's labels, undefined points coded by component.
    pub labels: RunLabels,
    /// Per run (in [`RunLabels`]' order), what its values say ([`RunValues`]).
    pub run_values: Vec<RunValues>,
}

/// The values of one run: their range, and which materials are nearest to any of them (the
/// labels ISO50 would give its points), for [`super::topology`]'s value support.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunValues {
    pub lo: f32,
    pub hi: f32,
    /// Bit `j` (for `j < 31`): some value of the run is nearest material `j`; bit 31: nearest
    /// some material from 31 up.
    pub nearest: u32,
}

/// The [`RunValues::nearest`] bit of material `j`.
#[inline]
pub fn nearest_bit(j: usize) -> u32 {
    1 << j.min(31)
}

/// The material whose value is nearest `v` (ties: the lower index): ISO50's label, the
/// midpoints between adjacent material values being its thresholds.
#[inline]
pub fn nearest_material(v: f64, material_values: &[f64]) -> usize {
    let mut best = 0;
    for (j, m) in material_values.iter().enumerate().skip(1) {
        if (v - m).abs() < (v - material_values[best]).abs() {
            best = j;
        }
    }
    best
}

impl RegionBrick {
    /// Heap bytes held.
    pub fn heap_bytes(&self) -> u64 {
        (self.votes.capacity() * 8
            + self.value_sum.capacity() * 8
            + self.value_sq.capacity() * 8
            + self.value_count.capacity() * 8
            + self.run_values.capacity() * std::mem::size_of::<RunValues>()) as u64
            + self.labels.heap_bytes()
    }
}

pub(crate) struct UnionFind(Vec<u32>);

impl UnionFind {
    pub(crate) fn new(n: usize) -> Self {
        UnionFind((0..n as u32).collect())
    }
    pub(crate) fn find(&mut self, mut x: u32) -> u32 {
        while self.0[x as usize] != x {
            let p = self.0[x as usize];
            self.0[x as usize] = self.0[p as usize];
            x = p;
        }
        x
    }
    pub(crate) fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        // The smaller root wins, so the result does not depend on the order of unions.
        if a < b {
            self.0[b as usize] = a;
        } else if b < a {
            self.0[a as usize] = b;
        }
    }
}

/// Components of the undefined points of a core (6-connected). `labels` and `values` are
/// laid out over `core` (x fastest); `values` are summed per component in scan order.
/// `material_values` are the materials' values, in order.
pub fn local_regions(
    core: &Extent,
    labels: &[u8],
    values: &[f32],
    material_values: &[f64],
) -> RegionBrick {
    let n_materials = material_values.len();
    let s = core.shape();
    let (sx, sy, sz) = (s[0] as usize, s[1] as usize, s[2] as usize);
    let n = sx * sy * sz;
    assert_eq!(labels.len(), n);
    assert_eq!(values.len(), n);
    // Runs, undefined ones numbered provisionally in scan order.
    let mut row_start = Vec::with_capacity(sy * sz + 1);
    row_start.push(0);
    let mut runs: Vec<(u32, u32)> = Vec::new();
    let mut undefined = 0u32;
    for r in 0..sy * sz {
        let row = &labels[r * sx..(r + 1) * sx];
        let mut x = 0;
        while x < sx {
            let l = row[x];
            let len = row[x..].iter().position(|&v| v != l).unwrap_or(sx - x);
            let code = if l == UNDEFINED {
                undefined += 1;
                COMPONENT + undefined - 1
            } else {
                l as u32
            };
            runs.push((x as u32, code));
            x += len;
        }
        row_start.push(runs.len() as u32);
    }
    let row = |r: usize| row_start[r] as usize..row_start[r + 1] as usize;
    // Unite undefined runs overlapping in the rows below (y − 1) and behind (z − 1).
    let mut uf = UnionFind::new(undefined as usize);
    for z in 0..sz {
        for y in 0..sy {
            let r = y + sy * z;
            for (go, q) in [(y > 0, r.wrapping_sub(1)), (z > 0, r.wrapping_sub(sy))] {
                if go {
                    overlaps(&runs[row(r)], &runs[row(q)], sx as u32, |a, b, _| {
                        if a >= COMPONENT && b >= COMPONENT {
                            uf.union(a - COMPONENT, b - COMPONENT);
                        }
                    });
                }
            }
        }
    }
    // Number components in scan order of their first point (their first run).
    let mut root_comp = vec![u32::MAX; undefined as usize];
    let mut n_comps = 0u32;
    for run in runs.iter_mut() {
        if run.1 >= COMPONENT {
            let root = uf.find(run.1 - COMPONENT) as usize;
            if root_comp[root] == u32::MAX {
                root_comp[root] = n_comps;
                n_comps += 1;
            }
            run.1 = COMPONENT + root_comp[root];
        }
    }
    drop((uf, root_comp));
    let m = n_materials;
    let mut votes = vec![0u64; n_comps as usize * m];
    let mut value_sum = vec![0f64; n_comps as usize];
    let mut value_sq = vec![0f64; n_comps as usize];
    let mut value_count = vec![0u64; n_comps as usize];
    let vote = |votes: &mut [u64], c: u32, l: u32, k: u32| {
        if (l as usize) < m {
            votes[(c - COMPONENT) as usize * m + l as usize] += k as u64;
        }
    };
    for z in 0..sz {
        for y in 0..sy {
            let r = y + sy * z;
            let here = &runs[row(r)];
            for (i, &(x0, code)) in here.iter().enumerate() {
                if code < COMPONENT {
                    continue;
                }
                let c = (code - COMPONENT) as usize;
                let x1 = here.get(i + 1).map_or(sx as u32, |r| r.0);
                for &v in &values[r * sx + x0 as usize..r * sx + x1 as usize] {
                    value_sum[c] += v as f64;
                    value_sq[c] += v as f64 * v as f64;
                }
                value_count[c] += (x1 - x0) as u64;
                // Along x, the runs beside an undefined run are labelled (runs are maximal).
                if i > 0 {
                    vote(&mut votes, code, here[i - 1].1, 1);
                }
                if let Some(next) = here.get(i + 1) {
                    vote(&mut votes, code, next.1, 1);
                }
            }
            let neighbours = [
                (y > 0, r.wrapping_sub(1)),
                (y + 1 < sy, r + 1),
                (z > 0, r.wrapping_sub(sy)),
                (z + 1 < sz, r + sy),
            ];
            for (go, q) in neighbours {
                if go {
                    overlaps(here, &runs[row(q)], sx as u32, |a, b, k| {
                        if a >= COMPONENT && b < COMPONENT {
                            vote(&mut votes, a, b, k);
                        }
                    });
                }
            }
        }
    }
    let mut run_values = Vec::with_capacity(runs.len());
    for r in 0..sy * sz {
        let here = &runs[row(r)];
        for (i, &(x0, _)) in here.iter().enumerate() {
            let x1 = here.get(i + 1).map_or(sx as u32, |r| r.0);
            let vals = &values[r * sx + x0 as usize..r * sx + x1 as usize];
            let mut rv = RunValues {
                lo: f32::INFINITY,
                hi: f32::NEG_INFINITY,
                nearest: 0,
            };
            let mut nan = false;
            for &v in vals {
                rv.lo = rv.lo.min(v);
                rv.hi = rv.hi.max(v);
                nan |= v.is_nan();
            }
            // The values nearest one material form an interval: a run whose extremes share
            // it has no other (most runs, inside a material); the others are read point by
            // point.
            let (a, b) = (
                nearest_material(rv.lo as f64, material_values),
                nearest_material(rv.hi as f64, material_values),
            );
            rv.nearest = if a == b && !nan {
                nearest_bit(a)
            } else {
                vals.iter().fold(0, |m, &v| {
                    m | nearest_bit(nearest_material(v as f64, material_values))
                })
            };
            run_values.push(rv);
        }
    }
    RegionBrick {
        core: *core,
        n_comps,
        votes,
        value_sum,
        value_sq,
        value_count,
        labels: RunLabels {
            core: *core,
            row_start,
            runs,
        },
        run_values,
    }
}

/// Every run's finished label (`[brick][run]`): its own, or its region's from `resolved`.
pub fn run_labels(bricks: &[RegionBrick], resolved: &[Vec<u8>]) -> Vec<Vec<u8>> {
    bricks
        .iter()
        .zip(resolved)
        .map(|(b, res)| {
            b.labels
                .runs
                .iter()
                .map(|&(_, code)| {
                    if code < COMPONENT {
                        code as u8
                    } else {
                        res[(code - COMPONENT) as usize]
                    }
                })
                .collect()
        })
        .collect()
}

/// The label of every component of every brick (`[brick][component]`), after uniting
/// regions across brick faces. `bricks` are the bricks of `grid` in its order;
/// `material_values` decides regions with no labelled border.
pub fn resolve(grid: &BrickGrid, bricks: &[RegionBrick], material_values: &[f64]) -> Vec<Vec<u8>> {
    let m = material_values.len();
    let mut base = Vec::with_capacity(bricks.len() + 1);
    let mut total = 0u64;
    for b in bricks {
        base.push(total);
        total += b.n_comps as u64;
    }
    assert!(total < u32::MAX as u64, "too many regions");
    let mut uf = UnionFind::new(total as usize);
    let mut votes: Vec<u64> = bricks
        .iter()
        .flat_map(|b| b.votes.iter().copied())
        .collect();
    let mut sums: Vec<f64> = bricks
        .iter()
        .flat_map(|b| b.value_sum.iter().copied())
        .collect();
    let mut counts: Vec<u64> = bricks
        .iter()
        .flat_map(|b| b.value_count.iter().copied())
        .collect();
    // Links across the +x, +y, +z face of each brick, from the runs of the facing rows
    // (bricks of one grid share their extent across a face).
    for (bi, b) in bricks.iter().enumerate() {
        for axis in 0..3 {
            if b.core.max[axis] >= grid.volume.max[axis] {
                continue;
            }
            let mut q = b.core.min;
            q[axis] = b.core.max[axis];
            let nb = grid.brick_of(q) as usize;
            let other = &bricks[nb];
            let mut link = |a: u32, c: u32, k: u32| match (a >= COMPONENT, c >= COMPONENT) {
                (true, true) => uf.union(
                    (base[bi] + (a - COMPONENT) as u64) as u32,
                    (base[nb] + (c - COMPONENT) as u64) as u32,
                ),
                (true, false) if (c as usize) < m => {
                    votes[(base[bi] + (a - COMPONENT) as u64) as usize * m + c as usize] += k as u64
                }
                (false, true) if (a as usize) < m => {
                    votes[(base[nb] + (c - COMPONENT) as u64) as usize * m + a as usize] += k as u64
                }
                _ => {}
            };
            let s = b.core.shape().map(|v| v as usize);
            let (ra, rb) = (&b.labels, &other.labels);
            match axis {
                0 => {
                    for z in 0..s[2] {
                        for y in 0..s[1] {
                            let (la, lb) = (ra.row(y, z), rb.row(y, z));
                            if let (Some(a), Some(c)) = (la.last(), lb.first()) {
                                link(a.1, c.1, 1);
                            }
                        }
                    }
                }
                1 => {
                    for z in 0..s[2] {
                        overlaps(ra.row(s[1] - 1, z), rb.row(0, z), s[0] as u32, &mut link);
                    }
                }
                _ => {
                    for y in 0..s[1] {
                        overlaps(ra.row(y, s[2] - 1), rb.row(y, 0), s[0] as u32, &mut link);
                    }
                }
            }
        }
    }
    // Gather at the roots.
    for g in 0..total as u32 {
        let r = uf.find(g);
        if r != g {
            for j in 0..m {
                votes[r as usize * m + j] += votes[g as usize * m + j];
            }
            sums[r as usize] += sums[g as usize];
            counts[r as usize] += counts[g as usize];
        }
    }
    let decide = |r: usize| -> u8 {
        let v = &votes[r * m..(r + 1) * m];
        let best = (0..m)
            .max_by(|&a, &b| v[a].cmp(&v[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        if v[best] > 0 {
            return best as u8;
        }
        let mean = if counts[r] > 0 {
            sums[r] / counts[r] as f64
        } else {
            0.0
        };
        (0..m)
            .min_by(|&a, &b| {
                (material_values[a] - mean)
                    .abs()
                    .total_cmp(&(material_values[b] - mean).abs())
            })
            .unwrap_or(0) as u8
    };
    bricks
        .iter()
        .enumerate()
        .map(|(bi, b)| {
            (0..b.n_comps)
                .map(|c| decide(uf.find((base[bi] + c as u64) as u32) as usize))
                .collect()
        })
        .collect()
}

/// The finished labels of the grid points of `ext` (which must lie in the volume), x
/// fastest, from every run's label (`labels[brick][run]`: [`run_labels`], or the component
/// floor's, [`super::topology::floor`]). Reads runs, not points, of every brick `ext` touches.
pub fn final_labels(
    grid: &BrickGrid,
    bricks: &[RegionBrick],
    labels: &[Vec<u8>],
    ext: &Extent,
) -> Vec<u8> {
    debug_assert!(grid.volume.contains_extent(ext));
    let mut out = vec![0u8; ext.len() as usize];
    let mut k = 0;
    for z in ext.min[2]..ext.max[2] {
        for y in ext.min[1]..ext.max[1] {
            let mut x = ext.min[0];
            while x < ext.max[0] {
                let bi = grid.brick_of([x, y, z]) as usize;
                let b = &bricks[bi];
                let c = &b.core;
                let row = b
                    .labels
                    .row((y - c.min[1]) as usize, (z - c.min[2]) as usize);
                let (lo, hi) = (x - c.min[0], ext.max[0].min(c.max[0]) - c.min[0]);
                let first = b
                    .labels
                    .row_first((y - c.min[1]) as usize, (z - c.min[2]) as usize);
                let mut i = row.partition_point(|r| r.0 as i64 <= lo) - 1;
                let mut at = lo;
                while at < hi {
                    let end = row.get(i + 1).map_or(hi, |r| (r.0 as i64).min(hi));
                    let l = labels[bi][first + i];
                    let len = (end - at) as usize;
                    out[k..k + len].fill(l);
                    k += len;
                    at = end;
                    i += 1;
                }
                x = c.max[0];
            }
        }
    }
    debug_assert_eq!(k, out.len());
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small linear congruential generator for the tests' random volumes.
    pub(crate) fn lcg(seed: u64) -> impl FnMut() -> u32 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33) as u32
        }
    }

    /// Brute force over the whole volume: flood fill of undefined points, majority vote.
    pub(crate) fn brute(dims: [u64; 3], labels: &[u8], values: &[f32], mv: &[f64]) -> Vec<u8> {
        let e = Extent::from_dims(dims);
        let n = labels.len();
        let mut out = labels.to_vec();
        let mut seen = vec![false; n];
        for start in 0..n {
            if labels[start] != UNDEFINED || seen[start] {
                continue;
            }
            let mut stack = vec![start];
            let mut members = Vec::new();
            let mut votes = vec![0u64; mv.len()];
            seen[start] = true;
            while let Some(i) = stack.pop() {
                members.push(i);
                let p = crate::grid::global_coord(dims, i as u64);
                for (a, dlt) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
                    let mut q = p;
                    q[a] += dlt;
                    if !e.contains(q) {
                        continue;
                    }
                    let j = e.offset_of(q);
                    if labels[j] == UNDEFINED {
                        if !seen[j] {
                            seen[j] = true;
                            stack.push(j);
                        }
                    } else {
                        votes[labels[j] as usize] += 1;
                    }
                }
            }
            let best = (0..mv.len())
                .max_by(|&a, &b| votes[a].cmp(&votes[b]).then(b.cmp(&a)))
                .unwrap();
            let l = if votes[best] > 0 {
                best as u8
            } else {
                let mean =
                    members.iter().map(|&i| values[i] as f64).sum::<f64>() / members.len() as f64;
                (0..mv.len())
                    .min_by(|&a, &b| (mv[a] - mean).abs().total_cmp(&(mv[b] - mean).abs()))
                    .unwrap() as u8
            };
            for i in members {
                out[i] = l;
            }
        }
        out
    }

    pub(crate) fn bricks_of(
        dims: [u64; 3],
        core: [u64; 3],
        labels: &[u8],
        values: &[f32],
        mv: &[f64],
    ) -> (BrickGrid, Vec<RegionBrick>, Vec<Vec<u8>>) {
        let grid = BrickGrid::new(dims, core, [0; 3]);
        let whole = Extent::from_dims(dims);
        let bricks: Vec<RegionBrick> = grid
            .bricks()
            .map(|b| {
                let l: Vec<u8> = b
                    .core
                    .points()
                    .map(|p| labels[whole.offset_of(p)])
                    .collect();
                let v: Vec<f32> = b
                    .core
                    .points()
                    .map(|p| values[whole.offset_of(p)])
                    .collect();
                local_regions(&b.core, &l, &v, mv)
            })
            .collect();
        let res = resolve(&grid, &bricks, mv);
        (grid, bricks, res)
    }

    fn bricked(
        dims: [u64; 3],
        core: [u64; 3],
        labels: &[u8],
        values: &[f32],
        mv: &[f64],
    ) -> Vec<u8> {
        let (grid, bricks, res) = bricks_of(dims, core, labels, values, mv);
        final_labels(
            &grid,
            &bricks,
            &run_labels(&bricks, &res),
            &Extent::from_dims(dims),
        )
    }

    /// The components of one core point by point (scan-order numbering), with their
    /// votes and value sums: what [`local_regions`] computes from runs.
    #[allow(clippy::type_complexity)]
    fn pointwise(
        s: [usize; 3],
        labels: &[u8],
        values: &[f32],
        m: usize,
    ) -> (Vec<u32>, u32, Vec<u64>, Vec<f64>, Vec<u64>) {
        let n = s[0] * s[1] * s[2];
        let mut comp = vec![u32::MAX; n];
        let mut n_comps = 0;
        let at = |x: usize, y: usize, z: usize| x + s[0] * (y + s[1] * z);
        let nbrs = |i: usize| -> Vec<usize> {
            let (x, y, z) = (i % s[0], (i / s[0]) % s[1], i / (s[0] * s[1]));
            let mut v = Vec::new();
            if x > 0 {
                v.push(at(x - 1, y, z));
            }
            if x + 1 < s[0] {
                v.push(at(x + 1, y, z));
            }
            if y > 0 {
                v.push(at(x, y - 1, z));
            }
            if y + 1 < s[1] {
                v.push(at(x, y + 1, z));
            }
            if z > 0 {
                v.push(at(x, y, z - 1));
            }
            if z + 1 < s[2] {
                v.push(at(x, y, z + 1));
            }
            v
        };
        for i in 0..n {
            if labels[i] != UNDEFINED || comp[i] != u32::MAX {
                continue;
            }
            comp[i] = n_comps;
            let mut stack = vec![i];
            while let Some(k) = stack.pop() {
                for j in nbrs(k) {
                    if labels[j] == UNDEFINED && comp[j] == u32::MAX {
                        comp[j] = n_comps;
                        stack.push(j);
                    }
                }
            }
            n_comps += 1;
        }
        let mut votes = vec![0u64; n_comps as usize * m];
        let mut sums = vec![0f64; n_comps as usize];
        let mut counts = vec![0u64; n_comps as usize];
        for i in 0..n {
            let c = comp[i];
            if c == u32::MAX {
                continue;
            }
            sums[c as usize] += values[i] as f64;
            counts[c as usize] += 1;
            for j in nbrs(i) {
                if labels[j] != UNDEFINED && (labels[j] as usize) < m {
                    votes[c as usize * m + labels[j] as usize] += 1;
                }
            }
        }
        (comp, n_comps, votes, sums, counts)
    }

    #[test]
    fn runs_give_the_components_votes_and_sums_of_a_point_by_point_fill() {
        let mut rnd = lcg(7);
        for case in 0..80 {
            let shape = [1 + case % 9, 1 + (case / 3) % 7, 1 + (case / 5) % 6];
            let n = shape[0] * shape[1] * shape[2];
            let density = 1 + case % 7;
            // Labels 0..4 with 3 ≥ the two materials counted, so out-of-range labels vote
            // for nobody.
            let labels: Vec<u8> = (0..n)
                .map(|_| {
                    if rnd() % 10 < density as u32 {
                        (rnd() % 4) as u8
                    } else {
                        UNDEFINED
                    }
                })
                .collect();
            let values: Vec<f32> = (0..n).map(|_| (rnd() % 1000) as f32 * 0.37).collect();
            let core = Extent::new(
                [3, -2, 5],
                [
                    3 + shape[0] as i64,
                    -2 + shape[1] as i64,
                    5 + shape[2] as i64,
                ],
            );
            let mv = [0.0, 150.0, 300.0];
            let r = local_regions(&core, &labels, &values, &mv);
            // Each run's range and nearest materials, point by point.
            for z in 0..shape[2] {
                for y in 0..shape[1] {
                    let row = r.labels.row(y, z);
                    for (i, run) in row.iter().enumerate() {
                        let end = row.get(i + 1).map_or(shape[0] as u32, |n| n.0);
                        let at = (y + shape[1] * z) * shape[0];
                        let vals = &values[at + run.0 as usize..at + end as usize];
                        let rv = r.run_values[r.labels.row_first(y, z) + i];
                        let mask = vals
                            .iter()
                            .fold(0, |m, &v| m | nearest_bit(nearest_material(v as f64, &mv)));
                        assert_eq!(rv.nearest, mask, "case {case}");
                        assert_eq!(rv.lo, vals.iter().cloned().fold(f32::INFINITY, f32::min));
                        assert_eq!(
                            rv.hi,
                            vals.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
                        );
                    }
                }
            }
            let (comp, n_comps, votes, sums, counts) = pointwise(shape, &labels, &values, 3);
            assert_eq!(r.n_comps, n_comps, "case {case}");
            assert_eq!(r.votes, votes, "case {case}");
            assert_eq!(
                r.value_sum.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                sums.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "case {case}: sums in scan order"
            );
            assert_eq!(r.value_count, counts, "case {case}");
            for (i, p) in core.points().enumerate() {
                let want = if comp[i] == u32::MAX {
                    labels[i] as u32
                } else {
                    COMPONENT + comp[i]
                };
                assert_eq!(r.labels.code_at(p), want, "case {case} {p:?}");
            }
        }
    }

    #[test]
    fn bricked_regions_equal_a_global_flood_fill_on_random_volumes() {
        let mut rnd = lcg(99);
        let mv = [100.0, 500.0, 900.0];
        for case in 0..60 {
            let dims = [
                5 + (case % 7) as u64,
                4 + (case % 5) as u64,
                3 + (case % 4) as u64,
            ];
            let n = (dims[0] * dims[1] * dims[2]) as usize;
            // Mostly undefined, with scattered labels: many regions, some without any border.
            let density = 2 + case % 5;
            let labels: Vec<u8> = (0..n)
                .map(|_| {
                    if rnd() % 10 < density as u32 {
                        (rnd() % 3) as u8
                    } else {
                        UNDEFINED
                    }
                })
                .collect();
            let values: Vec<f32> = (0..n).map(|_| (rnd() % 1000) as f32).collect();
            let want = brute(dims, &labels, &values, &mv);
            for core in [[2, 2, 2], [3, 1, 2], [4, 5, 3], [64, 64, 64]] {
                assert_eq!(
                    bricked(dims, core, &labels, &values, &mv),
                    want,
                    "case {case} core {core:?}"
                );
            }
        }
    }

    #[test]
    fn final_labels_of_any_box_are_those_of_the_whole_volume() {
        let dims = [11u64, 9, 7];
        let n = 11 * 9 * 7;
        let mut rnd = lcg(3);
        let labels: Vec<u8> = (0..n)
            .map(|_| {
                if rnd() % 10 < 3 {
                    (rnd() % 3) as u8
                } else {
                    UNDEFINED
                }
            })
            .collect();
        let values = vec![0.0f32; n];
        let mv = [100.0, 500.0, 900.0];
        let want = brute(dims, &labels, &values, &mv);
        let whole = Extent::from_dims(dims);
        let (grid, bricks, res) = bricks_of(dims, [4, 3, 2], &labels, &values, &mv);
        for ext in [
            Extent::new([0, 0, 0], [11, 9, 7]),
            Extent::new([3, 2, 1], [9, 8, 4]),
            Extent::new([5, 0, 6], [6, 9, 7]),
            Extent::new([0, 4, 0], [11, 5, 7]),
        ] {
            let got = final_labels(&grid, &bricks, &run_labels(&bricks, &res), &ext);
            let exp: Vec<u8> = ext.points().map(|p| want[whole.offset_of(p)]).collect();
            assert_eq!(got, exp, "{ext:?}");
        }
    }

    #[test]
    fn a_volume_with_no_labels_takes_the_material_nearest_its_mean() {
        let dims = [6, 5, 4];
        let labels = vec![UNDEFINED; 120];
        let values = vec![880.0f32; 120];
        assert!(
            bricked(dims, [2, 2, 2], &labels, &values, &[100.0, 500.0, 900.0])
                .iter()
                .all(|&l| l == 2)
        );
    }
}
