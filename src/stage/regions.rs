//! METHOD.md Step 3, "Compounding", the part the paper leaves open: grid points where no
//! `f_j` is defined lie away from every interface, and still need a label for the mesh to
//! close. Each 6-connected region of such points takes the label most common among the
//! labelled grid points bordering it (ties: the lower label); a region with no labelled
//! border at all (a volume without edges) takes the material whose value is nearest the
//! region's mean CT value.
//!
//! Regions cross bricks, so this is a global connected-component problem solved in two
//! steps: [`local_regions`] over one brick's core (a pure function) keeps only the core's
//! one-point-thick boundary shell; [`resolve`] unites the regions of face-adjacent bricks
//! through their shells, keyed by 64-bit global point index, and decides every region's
//! label. Component numbering is a pure function of the core's labels, so a later pass
//! that recomputes the same labels recomputes the same components.

use crate::grid::{BrickGrid, Extent, global_index};

/// A grid point where no `f_j` is defined.
pub const UNDEFINED: u8 = 255;

/// One brick's regions of undefined points.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegionBrick {
    pub core: Extent,
    /// Component of each core point (x fastest), `u32::MAX` where labelled.
    pub comp: Vec<u32>,
    pub n_comps: u32,
    /// `votes[c · n_materials + j]`: labelled 6-neighbours inside the core with label `j`.
    pub votes: Vec<u64>,
    pub value_sum: Vec<f64>,
    pub value_count: Vec<u64>,
    /// The core's boundary points as `(global index, code)`, sorted by index; code < 256 is
    /// a label, code ≥ 256 is component `code − 256`.
    pub shell: Vec<(u64, u32)>,
}

struct UnionFind(Vec<u32>);

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind((0..n as u32).collect())
    }
    fn find(&mut self, mut x: u32) -> u32 {
        while self.0[x as usize] != x {
            let p = self.0[x as usize];
            self.0[x as usize] = self.0[p as usize];
            x = p;
        }
        x
    }
    fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        // The smaller root wins, so the result does not depend on the order of unions.
        if a < b {
            self.0[b as usize] = a;
        } else if b < a {
            self.0[a as usize] = b;
        }
    }
}

/// Components of the undefined points of a core. `labels` and `values` are laid out over
/// `core` (x fastest).
pub fn local_regions(
    core: &Extent,
    dims: [u64; 3],
    labels: &[u8],
    values: &[f32],
    n_materials: usize,
) -> RegionBrick {
    let s = core.shape();
    let (sx, sy, sz) = (s[0] as usize, s[1] as usize, s[2] as usize);
    let n = sx * sy * sz;
    assert_eq!(labels.len(), n);
    let mut uf = UnionFind::new(n);
    let idx = |x: usize, y: usize, z: usize| x + sx * (y + sy * z);
    for z in 0..sz {
        for y in 0..sy {
            for x in 0..sx {
                let i = idx(x, y, z);
                if labels[i] != UNDEFINED {
                    continue;
                }
                if x + 1 < sx && labels[i + 1] == UNDEFINED {
                    uf.union(i as u32, (i + 1) as u32);
                }
                if y + 1 < sy && labels[i + sx] == UNDEFINED {
                    uf.union(i as u32, (i + sx) as u32);
                }
                if z + 1 < sz && labels[i + sx * sy] == UNDEFINED {
                    uf.union(i as u32, (i + sx * sy) as u32);
                }
            }
        }
    }
    // Number components in scan order of their first point.
    let mut comp = vec![u32::MAX; n];
    let mut root_comp = vec![u32::MAX; n];
    let mut n_comps = 0u32;
    for i in 0..n {
        if labels[i] == UNDEFINED {
            let r = uf.find(i as u32) as usize;
            if root_comp[r] == u32::MAX {
                root_comp[r] = n_comps;
                n_comps += 1;
            }
            comp[i] = root_comp[r];
        }
    }
    let m = n_materials;
    let mut votes = vec![0u64; n_comps as usize * m];
    let mut value_sum = vec![0f64; n_comps as usize];
    let mut value_count = vec![0u64; n_comps as usize];
    let mut shell = Vec::new();
    for z in 0..sz {
        for y in 0..sy {
            for x in 0..sx {
                let i = idx(x, y, z);
                let on_shell =
                    x == 0 || y == 0 || z == 0 || x + 1 == sx || y + 1 == sy || z + 1 == sz;
                if on_shell {
                    let p = [
                        core.min[0] + x as i64,
                        core.min[1] + y as i64,
                        core.min[2] + z as i64,
                    ];
                    let code = if labels[i] == UNDEFINED {
                        256 + comp[i]
                    } else {
                        labels[i] as u32
                    };
                    shell.push((global_index(dims, p), code));
                }
                let c = comp[i];
                if c == u32::MAX {
                    continue;
                }
                value_sum[c as usize] += values[i] as f64;
                value_count[c as usize] += 1;
                let mut vote = |j: usize| {
                    let l = labels[j];
                    if l != UNDEFINED && (l as usize) < m {
                        votes[c as usize * m + l as usize] += 1;
                    }
                };
                if x > 0 {
                    vote(i - 1);
                }
                if x + 1 < sx {
                    vote(i + 1);
                }
                if y > 0 {
                    vote(i - sx);
                }
                if y + 1 < sy {
                    vote(i + sx);
                }
                if z > 0 {
                    vote(i - sx * sy);
                }
                if z + 1 < sz {
                    vote(i + sx * sy);
                }
            }
        }
    }
    shell.sort_unstable_by_key(|e| e.0);
    RegionBrick {
        core: *core,
        comp,
        n_comps,
        votes,
        value_sum,
        value_count,
        shell,
    }
}

/// The label of every component of every brick (`[brick][component]`), after uniting
/// regions across brick faces. `material_values` decides regions with no labelled border.
pub fn resolve(grid: &BrickGrid, bricks: &[RegionBrick], material_values: &[f64]) -> Vec<Vec<u8>> {
    let m = material_values.len();
    let dims = grid.volume.shape();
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
    // Links across the +x, +y, +z face of each brick.
    let lookup = |b: &RegionBrick, g: u64| -> Option<u32> {
        b.shell
            .binary_search_by_key(&g, |e| e.0)
            .ok()
            .map(|k| b.shell[k].1)
    };
    let mut cross_votes: Vec<(u32, u8)> = Vec::new();
    for (bi, b) in bricks.iter().enumerate() {
        for axis in 0..3 {
            if b.core.max[axis] >= grid.volume.max[axis] {
                continue;
            }
            let mut q = b.core.min;
            q[axis] = b.core.max[axis];
            let nb = grid.brick_of(q) as usize;
            let other = &bricks[nb];
            let mut face = b.core;
            face.min[axis] = b.core.max[axis] - 1;
            for p in face.points() {
                let mut pn = p;
                pn[axis] += 1;
                if !other.core.contains(pn) {
                    continue;
                }
                let (Some(a), Some(c)) = (
                    lookup(b, global_index(dims, p)),
                    lookup(other, global_index(dims, pn)),
                ) else {
                    continue;
                };
                match (a >= 256, c >= 256) {
                    (true, true) => uf.union(
                        (base[bi] + (a - 256) as u64) as u32,
                        (base[nb] + (c - 256) as u64) as u32,
                    ),
                    (true, false) => {
                        cross_votes.push(((base[bi] + (a - 256) as u64) as u32, c as u8))
                    }
                    (false, true) => {
                        cross_votes.push(((base[nb] + (c - 256) as u64) as u32, a as u8))
                    }
                    (false, false) => {}
                }
            }
        }
    }
    for (g, l) in cross_votes {
        if (l as usize) < m {
            votes[g as usize * m + l as usize] += 1;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over the whole volume: flood fill of undefined points, majority vote.
    fn brute(dims: [u64; 3], labels: &[u8], values: &[f32], mv: &[f64]) -> Vec<u8> {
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

    fn bricked(
        dims: [u64; 3],
        core: [u64; 3],
        labels: &[u8],
        values: &[f32],
        mv: &[f64],
    ) -> Vec<u8> {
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
                local_regions(&b.core, dims, &l, &v, mv.len())
            })
            .collect();
        let res = resolve(&grid, &bricks, mv);
        let mut out = labels.to_vec();
        for (bi, b) in bricks.iter().enumerate() {
            for (k, p) in b.core.points().enumerate() {
                if b.comp[k] != u32::MAX {
                    out[whole.offset_of(p)] = res[bi][b.comp[k] as usize];
                }
            }
        }
        out
    }

    #[test]
    fn bricked_regions_equal_a_global_flood_fill_on_random_volumes() {
        let mut s = 99u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33) as u32
        };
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
