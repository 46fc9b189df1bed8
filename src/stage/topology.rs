//! METHOD.md Step 3, after "Compounding": the component floor. Every connected component of
//! the finished labels `l(x)` must be supported by the CT values; one that is not is a
//! product of noise (edge-points in homogeneous material, read by the graph-cut as an
//! interface) and takes the label of the component it borders most.
//!
//! Edges decide where an interface runs; only values can say that a material is there at
//! all. On reconstructed scans the noise is ramp-filtered, stronger in dense material and
//! along streaks, and its gradient maxima chain into edges; wherever the graph-cut gives
//! such an edge two labels a closed pocket appears (hundreds on an FBP scan of a plastic
//! block, where ISO50 finds one part). ISO50 cannot make such a pocket, since its topology
//! comes from the values: so ISO50's topology is the floor. A 6-connected component `C` of
//! material `j` is *supported* when
//! - some grid point of `C` has a value nearest `m_j` — a point ISO50 labels `j` — or
//! - `C` is a thin part or a small inclusion, which the blur keeps from reaching `m_j`
//!   (METHOD.md, "Thin parts"): with `k` the material of the component `C` borders most,
//!   the extreme value of `C` toward `m_j` lies beyond `m_k` by at least
//!   [`SUPPORT_NOISE`] times the noise of that neighbour's interior and [`SUPPORT_CONTRAST`]
//!   of the contrast `|m_j − m_k|`. Five deviations of the noise are not reached by the
//!   extremes of a pocket of noise; a quarter of the contrast is above the bands a
//!   cone-beam reconstruction leaves in the air beside flat faces (15 % on the test scans)
//!   and below the peak of a 0.8-voxel fin under a blur of one voxel (32 %). A part that
//!   peaks lower (the same fin under a blur of 1.6 voxels, 20 %) is left to what the
//!   values show, as ISO50 leaves it.
//!
//! The noise of a component is the standard deviation of the values of its *interior*: its
//! grid points where no `f_j` is defined, more than the implicit functions' reach from every
//! interface ([`super::regions`]); with fewer than [`MIN_INTERIOR`] of them, the pooled
//! interior deviation of its material, then the largest of any material.
//!
//! Unsupported components are relabelled smallest first (ties: the first in the volume's
//! scan order), each joining the neighbouring component it shares the most grid faces with
//! among those of another label (ties: the one first in scan order), which keeps nested
//! pockets right: a pocket inside a pocket joins it, and then both join what is around them.
//!
//! This is a global connected-component problem over every brick's runs
//! ([`super::regions::RunLabels`]): runs of one label are united along rows, between rows and
//! across brick faces; every count and choice is of grid points and faces, so the result
//! does not depend on the bricks.
//!
//! **The point floor.** A component can be supported and still reach where the values do
//! not put its material: a streak between two metal parts read as an air pocket larger than
//! the one its values dip into, a bulge of noise on a face. Before the component floor (which
//! then removes what it cuts off), brick by brick on the labels the implicit functions give
//! ([`point_floor`]), a grid point `x` keeps its label `j` when
//! - ISO50 gives `j` to `x` or to one of its 26 neighbours (the edges move an interface
//!   against ISO50's by under a voxel: blur, curvature, cupping), or
//! - `x` is a thin part's: its value lies beyond `m_k` toward `m_j` by [`POINT_CONTRAST`]
//!   of the contrast (`k` the material ISO50 gives `x`; a fifth, below the quarter a whole
//!   component needs, so that a thin fin whose peak barely reaches a quarter keeps its
//!   flanks and is not cut into pieces), or
//! - ISO50's `k` at `x` lies between `m_j` and the value of a material ISO50 gives a point
//!   within two voxels of `x` (on each axis): `x` is in the blurred transition between `j`
//!   and that material, where ISO50 reads the middle material (the false layer of a
//!   three-material junction, up to two voxels thick where the step is steep) and the
//!   edges are right.
//!
//! Any other point takes ISO50's label `k`. Each decision reads the values within
//! [`POINT_REACH`] of `x` and its own label only, so it does not depend on the bricks.

use std::collections::HashMap;

use super::regions::{
    COMPONENT, RegionBrick, UNDEFINED, UnionFind, nearest_bit, nearest_material, overlapping_runs,
};
use crate::grid::{BrickGrid, Extent, global_index};

/// A component's extreme value must lie this many noise deviations beyond its neighbour's
/// material value for a thin part's support.
pub const SUPPORT_NOISE: f64 = 5.0;
/// ... and this share of the contrast between the two materials.
pub const SUPPORT_CONTRAST: f64 = 0.25;
/// A point's value beyond `m_k` toward `m_j` by this share of the contrast keeps its label
/// `j` (the point floor's thin-part support).
pub const POINT_CONTRAST: f64 = 0.2;
/// How far the point floor reads around a point: a transition through a middle material
/// is up to two voxels wide.
pub const POINT_REACH: u64 = 2;
/// Interior points a component needs for a noise of its own.
pub const MIN_INTERIOR: u64 = 64;

/// What the floor found.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FloorReport {
    /// Connected components of the finished labels.
    pub components: u64,
    /// Of those, the ones the values do not support (relabelled).
    pub unsupported: u64,
    /// Grid points relabelled.
    pub points: u64,
    /// Grid points the point floor gave ISO50's label.
    #[serde(default)]
    pub trimmed: u64,
}

/// Calls `f(run_a, run_b, faces)` for every pair of runs that share grid faces (`faces` of
/// them), runs numbered globally (`base[brick] + run`): along rows, between rows of a core,
/// and across the +x, +y, +z faces of every brick.
fn adjacent_runs(
    grid: &BrickGrid,
    bricks: &[RegionBrick],
    base: &[u32],
    mut f: impl FnMut(u32, u32, u32),
) {
    for (bi, b) in bricks.iter().enumerate() {
        let s = b.core.shape().map(|v| v as usize);
        let l = &b.labels;
        let at = |y: usize, z: usize| base[bi] + l.row_first(y, z) as u32;
        for z in 0..s[2] {
            for y in 0..s[1] {
                let (here, g) = (l.row(y, z), at(y, z));
                for i in 1..here.len() as u32 {
                    f(g + i - 1, g + i, 1);
                }
                if y > 0 {
                    let h = at(y - 1, z);
                    overlapping_runs(here, l.row(y - 1, z), s[0] as u32, |i, j, k| {
                        f(g + i as u32, h + j as u32, k)
                    });
                }
                if z > 0 {
                    let h = at(y, z - 1);
                    overlapping_runs(here, l.row(y, z - 1), s[0] as u32, |i, j, k| {
                        f(g + i as u32, h + j as u32, k)
                    });
                }
            }
        }
        for axis in 0..3 {
            if b.core.max[axis] >= grid.volume.max[axis] {
                continue;
            }
            let mut q = b.core.min;
            q[axis] = b.core.max[axis];
            let nb = grid.brick_of(q) as usize;
            let o = &bricks[nb].labels;
            let other = |y: usize, z: usize| base[nb] + o.row_first(y, z) as u32;
            match axis {
                0 => {
                    for z in 0..s[2] {
                        for y in 0..s[1] {
                            let last = at(y, z) + l.row(y, z).len() as u32 - 1;
                            f(last, other(y, z), 1);
                        }
                    }
                }
                1 => {
                    for z in 0..s[2] {
                        let (g, h) = (at(s[1] - 1, z), other(0, z));
                        overlapping_runs(
                            l.row(s[1] - 1, z),
                            o.row(0, z),
                            s[0] as u32,
                            |i, j, k| f(g + i as u32, h + j as u32, k),
                        );
                    }
                }
                _ => {
                    for y in 0..s[1] {
                        let (g, h) = (at(y, s[2] - 1), other(y, 0));
                        overlapping_runs(
                            l.row(y, s[2] - 1),
                            o.row(y, 0),
                            s[0] as u32,
                            |i, j, k| f(g + i as u32, h + j as u32, k),
                        );
                    }
                }
            }
        }
    }
}

/// One connected component of the finished labels.
#[derive(Clone, Copy, Debug)]
struct Component {
    label: u8,
    points: u64,
    /// Global index of its first grid point in scan order (brick-independent tie-breaks).
    first: u64,
    lo: f32,
    hi: f32,
    nearest: u32,
    interior: u64,
    sum: f64,
    sq: f64,
}

impl Component {
    /// Sum of squared deviations of the interior values, and its degrees of freedom.
    fn scatter(&self) -> (f64, u64) {
        if self.interior < 2 {
            return (0.0, 0);
        }
        let n = self.interior as f64;
        (
            (self.sq - self.sum * self.sum / n).max(0.0),
            self.interior - 1,
        )
    }
}

/// The component floor (module docs) over the finished labels of phase 3: every run's label
/// (`[brick][run]`), unsupported components relabelled. `labels` are [`super::regions::run_labels`]'
/// result; `material_values` the materials' values in order.
pub fn floor(
    grid: &BrickGrid,
    bricks: &[RegionBrick],
    labels: &[Vec<u8>],
    material_values: &[f64],
) -> (Vec<Vec<u8>>, FloorReport) {
    let mut base = Vec::with_capacity(bricks.len());
    let mut total = 0u64;
    for b in bricks {
        base.push(total as u32);
        total += b.labels.len() as u64;
    }
    assert!(total < u32::MAX as u64, "too many label runs");
    let flat: Vec<u8> = labels.iter().flatten().copied().collect();
    let mut uf = UnionFind::new(total as usize);
    adjacent_runs(grid, bricks, &base, |a, b, _| {
        if flat[a as usize] == flat[b as usize] {
            uf.union(a, b);
        }
    });

    // Components, numbered in the order of their smallest run number.
    let dims = grid.volume.shape();
    let mut comp_of_root = vec![u32::MAX; total as usize];
    let mut comp = vec![0u32; total as usize];
    let mut comps: Vec<Component> = Vec::new();
    for (bi, b) in bricks.iter().enumerate() {
        let s = b.core.shape();
        let mut counted = vec![false; b.n_comps as usize];
        for z in 0..s[2] as usize {
            for y in 0..s[1] as usize {
                let row = b.labels.row(y, z);
                let first = b.labels.row_first(y, z);
                for (i, &(x0, code)) in row.iter().enumerate() {
                    let x1 = row.get(i + 1).map_or(s[0] as u32, |r| r.0);
                    let g = base[bi] + (first + i) as u32;
                    let root = uf.find(g) as usize;
                    if comp_of_root[root] == u32::MAX {
                        comp_of_root[root] = comps.len() as u32;
                        comps.push(Component {
                            label: flat[g as usize],
                            points: 0,
                            first: u64::MAX,
                            lo: f32::INFINITY,
                            hi: f32::NEG_INFINITY,
                            nearest: 0,
                            interior: 0,
                            sum: 0.0,
                            sq: 0.0,
                        });
                    }
                    let c = comp_of_root[root];
                    comp[g as usize] = c;
                    let k = &mut comps[c as usize];
                    let rv = &b.run_values[first + i];
                    let start = [
                        b.core.min[0] + x0 as i64,
                        b.core.min[1] + y as i64,
                        b.core.min[2] + z as i64,
                    ];
                    k.points += (x1 - x0) as u64;
                    k.first = k.first.min(global_index(dims, start));
                    k.lo = k.lo.min(rv.lo);
                    k.hi = k.hi.max(rv.hi);
                    k.nearest |= rv.nearest;
                    if code >= COMPONENT {
                        let u = (code - COMPONENT) as usize;
                        if !counted[u] {
                            counted[u] = true;
                            k.interior += b.value_count[u];
                            k.sum += b.value_sum[u];
                            k.sq += b.value_sq[u];
                        }
                    }
                }
            }
        }
    }
    drop((uf, comp_of_root));
    let mut report = FloorReport {
        components: comps.len() as u64,
        ..FloorReport::default()
    };

    // Candidates: no point ISO50 would give their label. Labels from 31 up share a bit and
    // are taken as supported.
    let candidate: Vec<bool> = comps
        .iter()
        .map(|c| c.label < 31 && c.nearest & nearest_bit(c.label as usize) == 0)
        .collect();
    if !candidate.iter().any(|&c| c) {
        return (labels.to_vec(), report);
    }
    let mut contacts: HashMap<(u32, u32), u64> = HashMap::new();
    adjacent_runs(grid, bricks, &base, |a, b, k| {
        let (ca, cb) = (comp[a as usize], comp[b as usize]);
        if ca != cb {
            if candidate[ca as usize] {
                *contacts.entry((ca, cb)).or_default() += k as u64;
            }
            if candidate[cb as usize] {
                *contacts.entry((cb, ca)).or_default() += k as u64;
            }
        }
    });
    let mut neighbours: HashMap<u32, Vec<(u32, u64)>> = HashMap::new();
    for (&(c, n), &k) in &contacts {
        neighbours.entry(c).or_default().push((n, k));
    }
    drop(contacts);

    // Interior noise: the component's own, else its material's pooled, else the largest.
    let m = material_values.len();
    let mut pooled = vec![(0.0, 0u64); m];
    for c in &comps {
        let (s, n) = c.scatter();
        if (c.label as usize) < m {
            pooled[c.label as usize].0 += s;
            pooled[c.label as usize].1 += n;
        }
    }
    let pooled: Vec<Option<f64>> = pooled
        .iter()
        .map(|&(s, n)| (n > 0).then(|| (s / n as f64).sqrt()))
        .collect();
    let largest = pooled.iter().flatten().cloned().fold(0.0, f64::max);
    let noise = |c: &Component| -> f64 {
        let (s, n) = c.scatter();
        if c.interior >= MIN_INTERIOR && n > 0 {
            (s / n as f64).sqrt()
        } else {
            pooled
                .get(c.label as usize)
                .copied()
                .flatten()
                .unwrap_or(largest)
        }
    };
    let value = |l: u8| material_values.get(l as usize).copied().unwrap_or(0.0);

    // Groups of components that were joined; a group's label is its root's.
    let mut groups = UnionFind::new(comps.len());
    let mut group_label: Vec<u8> = comps.iter().map(|c| c.label).collect();
    let mut order: Vec<u32> = (0..comps.len() as u32)
        .filter(|&c| candidate[c as usize])
        .collect();
    order.sort_by_key(|&c| (comps[c as usize].points, comps[c as usize].first));
    for c in order {
        let me = comps[c as usize];
        let Some(nb) = neighbours.get(&c) else {
            continue; // the whole volume is one component
        };
        let mine = group_label[groups.find(c) as usize];
        // The neighbour of another label it shares the most faces with.
        let best = nb
            .iter()
            .copied()
            .filter(|&(n, _)| group_label[groups.find(n) as usize] != mine)
            .max_by(|a, b| {
                a.1.cmp(&b.1)
                    .then(comps[b.0 as usize].first.cmp(&comps[a.0 as usize].first))
            });
        let Some((n, _)) = best else { continue };
        let around = comps[n as usize];
        let k_label = group_label[groups.find(n) as usize];
        let (mj, mk) = (value(me.label), value(k_label));
        let s = if mj > mk { 1.0 } else { -1.0 };
        let extreme = if s > 0.0 { me.hi } else { me.lo } as f64;
        let excess = s * (extreme - mk);
        let need = (SUPPORT_NOISE * noise(&around)).max(SUPPORT_CONTRAST * (mj - mk).abs());
        if excess >= need {
            continue; // a thin part or a small inclusion
        }
        report.unsupported += 1;
        report.points += me.points;
        // Join the neighbour's group: its label wins.
        groups.union(c, n);
        let root = groups.find(c);
        group_label[root as usize] = k_label;
    }
    let out = labels
        .iter()
        .enumerate()
        .map(|(bi, runs)| {
            (0..runs.len())
                .map(|i| {
                    let c = comp[base[bi] as usize + i];
                    group_label[groups.find(c) as usize]
                })
                .collect()
        })
        .collect();
    (out, report)
}

/// The point floor (module docs) on a core's labels `labels` (x fastest over `core`;
/// [`super::regions::UNDEFINED`] points are left alone), with the values `values` over
/// `read` (`core` grown by [`POINT_REACH`] points on every side) and the materials' values. Returns how
/// many points changed.
pub fn point_floor(
    labels: &mut [u8],
    core: &Extent,
    values: &[f32],
    read: &Extent,
    material_values: &[f64],
) -> u64 {
    debug_assert_eq!(labels.len() as u64, core.len());
    debug_assert_eq!(values.len() as u64, read.len());
    debug_assert!(read.contains_extent(&core.pad_by([POINT_REACH; 3])));
    let iso = |o: usize| nearest_material(values[o] as f64, material_values) as u8;
    // Whether ISO50 gives some point within `r` of `p` (on each axis) a material `want`s.
    let any_within = |p: [i64; 3], r: i64, want: &dyn Fn(u8) -> bool| {
        (p[2] - r..=p[2] + r).any(|z| {
            (p[1] - r..=p[1] + r)
                .any(|y| (p[0] - r..=p[0] + r).any(|x| want(iso(read.offset_of([x, y, z])))))
        })
    };
    // Whether `x` = `p` (offset `o` in `read`) keeps the cut's `j` against ISO50's `k`.
    let point_kept = |j: u8, k: u8, p: [i64; 3], o: usize| {
        let (mj, mk) = (material_values[j as usize], material_values[k as usize]);
        let toward = (values[o] as f64 - mk) * (mj - mk).signum();
        // `k` lies between `j` and `n`: `x` may be in a transition from `j` to `n`.
        let beyond = |n: u8| (mk - mj) * (mk - material_values[n as usize]) < 0.0;
        toward >= POINT_CONTRAST * (mj - mk).abs()
            || any_within(p, 1, &|n| n == j || beyond(n))
            || any_within(p, POINT_REACH as i64, &beyond)
    };
    let mut changed = 0u64;
    let s = core.shape().map(|v| v as usize);
    for (r, row) in labels.chunks_exact_mut(s[0].max(1)).enumerate() {
        let (y, z) = (
            core.min[1] + (r % s[1]) as i64,
            core.min[2] + (r / s[1]) as i64,
        );
        let base = read.offset_of([core.min[0], y, z]);
        for (i, l) in row.iter_mut().enumerate() {
            let j = *l;
            if j == UNDEFINED {
                continue;
            }
            let o = base + i;
            let k = iso(o);
            if j != k && !point_kept(j, k, [core.min[0] + i as i64, y, z], o) {
                *l = k;
                changed += 1;
            }
        }
    }
    changed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Extent;
    use crate::stage::regions::tests::{bricks_of, brute, lcg};
    use crate::stage::regions::{UNDEFINED, final_labels, nearest_material, run_labels};

    const MV: [f64; 3] = [1000.0, 5000.0, 9000.0];

    /// The floor by brute force over the whole volume: flood-filled components of the
    /// finished labels, the module's rule applied to them in its order.
    fn brute_floor(dims: [u64; 3], raw: &[u8], values: &[f32]) -> Vec<u8> {
        let e = Extent::from_dims(dims);
        let labels = brute(dims, raw, values, &MV);
        let n = labels.len();
        let mut comp = vec![u32::MAX; n];
        let mut comps: Vec<Vec<usize>> = Vec::new();
        let nbrs = |i: usize| -> Vec<usize> {
            let p = crate::grid::global_coord(dims, i as u64);
            let mut v = Vec::new();
            for (a, d) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
                let mut q = p;
                q[a] += d;
                if e.contains(q) {
                    v.push(e.offset_of(q));
                }
            }
            v
        };
        for s in 0..n {
            if comp[s] != u32::MAX {
                continue;
            }
            let c = comps.len() as u32;
            let mut members = vec![s];
            comp[s] = c;
            let mut k = 0;
            while k < members.len() {
                for q in nbrs(members[k]) {
                    if comp[q] == u32::MAX && labels[q] == labels[s] {
                        comp[q] = c;
                        members.push(q);
                    }
                }
                k += 1;
            }
            comps.push(members);
        }
        let label_of = |c: usize| labels[comps[c][0]];
        let stats = |c: usize| -> (u64, f64, f64) {
            let inner: Vec<f64> = comps[c]
                .iter()
                .filter(|&&i| raw[i] == UNDEFINED)
                .map(|&i| values[i] as f64)
                .collect();
            let m = inner.len() as f64;
            let mean = inner.iter().sum::<f64>() / m;
            let s = inner.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
            (inner.len() as u64, s, m - 1.0)
        };
        let mut pooled = [(0.0, 0.0); 3];
        for c in 0..comps.len() {
            let (k, s, dof) = stats(c);
            if k >= 2 {
                pooled[label_of(c) as usize].0 += s;
                pooled[label_of(c) as usize].1 += dof;
            }
        }
        let pooled: Vec<Option<f64>> = pooled
            .iter()
            .map(|&(s, d)| (d > 0.0).then(|| (s / d).sqrt()))
            .collect();
        let largest = pooled.iter().flatten().cloned().fold(0.0, f64::max);
        let noise = |c: usize| {
            let (k, s, dof) = stats(c);
            if k >= MIN_INTERIOR {
                (s / dof).sqrt()
            } else {
                pooled[label_of(c) as usize].unwrap_or(largest)
            }
        };
        let supported_iso = |c: usize| {
            comps[c]
                .iter()
                .any(|&i| nearest_material(values[i] as f64, &MV) == label_of(c) as usize)
        };
        let mut group: Vec<usize> = (0..comps.len()).collect();
        fn root(g: &[usize], mut x: usize) -> usize {
            while g[x] != x {
                x = g[x];
            }
            x
        }
        let mut glabel: Vec<u8> = (0..comps.len()).map(label_of).collect();
        let mut order: Vec<usize> = (0..comps.len()).filter(|&c| !supported_iso(c)).collect();
        order.sort_by_key(|&c| (comps[c].len(), comps[c][0]));
        for c in order {
            let mine = glabel[root(&group, c)];
            let mut contact: std::collections::BTreeMap<u32, u64> = Default::default();
            for &i in &comps[c] {
                for q in nbrs(i) {
                    if comp[q] != c as u32 {
                        *contact.entry(comp[q]).or_default() += 1;
                    }
                }
            }
            let best = contact
                .iter()
                .filter(|&(&o, _)| glabel[root(&group, o as usize)] != mine)
                .max_by(|a, b| {
                    a.1.cmp(b.1)
                        .then(comps[*b.0 as usize][0].cmp(&comps[*a.0 as usize][0]))
                })
                .map(|(&o, _)| o as usize);
            let Some(o) = best else { continue };
            let kl = glabel[root(&group, o)];
            let (mj, mk) = (MV[label_of(c) as usize], MV[kl as usize]);
            let s = if mj > mk { 1.0 } else { -1.0 };
            let ext = comps[c]
                .iter()
                .map(|&i| s * values[i] as f64)
                .fold(f64::NEG_INFINITY, f64::max);
            let need = (SUPPORT_NOISE * noise(o)).max(SUPPORT_CONTRAST * (mj - mk).abs());
            if ext - s * mk >= need {
                continue;
            }
            let (rc, ro) = (root(&group, c), root(&group, o));
            let r = rc.min(ro);
            group[rc] = r;
            group[ro] = r;
            glabel[r] = kl;
        }
        (0..n)
            .map(|i| glabel[root(&group, comp[i] as usize)])
            .collect()
    }

    fn bricked_floor(dims: [u64; 3], core: [u64; 3], raw: &[u8], values: &[f32]) -> Vec<u8> {
        let (grid, bricks, res) = bricks_of(dims, core, raw, values, &MV);
        let (l, _) = floor(&grid, &bricks, &run_labels(&bricks, &res), &MV);
        final_labels(&grid, &bricks, &l, &Extent::from_dims(dims))
    }

    #[test]
    fn the_bricked_floor_equals_a_global_flood_fill_on_random_volumes() {
        let mut rnd = lcg(5);
        let mut removed = 0;
        for case in 0..60 {
            let dims = [
                6 + (case % 7) as u64,
                5 + (case % 5) as u64,
                4 + (case % 4) as u64,
            ];
            let e = Extent::from_dims(dims);
            // Two slabs of material, scattered labels of any material, undefined points
            // between; values near each point's own material, some nearer another's.
            let raw: Vec<u8> = e
                .points()
                .map(|p| {
                    let r = rnd() % 10;
                    if r < 5 {
                        UNDEFINED
                    } else if r < 8 {
                        if p[0] < dims[0] as i64 / 2 { 0 } else { 1 }
                    } else {
                        (rnd() % 3) as u8
                    }
                })
                .collect();
            let values: Vec<f32> = e
                .points()
                .zip(&raw)
                .map(|(p, &l)| {
                    let home = if p[0] < dims[0] as i64 / 2 { 0 } else { 1 };
                    let m = if l == UNDEFINED || !rnd().is_multiple_of(4) {
                        home
                    } else {
                        l as usize
                    };
                    (MV[m] + (rnd() % 1500) as f64 - 750.0) as f32
                })
                .collect();
            let want = brute_floor(dims, &raw, &values);
            let plain = brute(dims, &raw, &values, &MV);
            removed += want.iter().zip(&plain).filter(|(a, b)| a != b).count();
            for core in [[2, 2, 2], [3, 1, 2], [4, 5, 3], [64, 64, 64]] {
                assert_eq!(
                    bricked_floor(dims, core, &raw, &values),
                    want,
                    "case {case} core {core:?}"
                );
            }
        }
        assert!(removed > 100, "the cases relabel too little: {removed}");
    }

    /// A 20×12×12 block of material 1 in material 0, values with noise of deviation `dev`;
    /// an extra region of `label` over `region` with the values `inside` there.
    fn block_with(region: Extent, label: u8, inside: f32, dev: f32) -> (Vec<u8>, Vec<u8>) {
        let dims = [24u64, 16, 16];
        let e = Extent::from_dims(dims);
        let block = Extent::new([2, 2, 2], [22, 14, 14]);
        let mut s = 17u64;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0 * 3f32.sqrt() * dev
        };
        let mut raw = Vec::new();
        let mut values = Vec::new();
        for p in e.points() {
            let (l, v) = if region.contains(p) {
                (label, inside)
            } else if block.contains(p) {
                (1, MV[1] as f32)
            } else {
                (0, MV[0] as f32)
            };
            // Points more than a voxel inside the block or outside it are interior.
            let deep = !Extent::new([1, 1, 1], [23, 15, 15]).contains(p)
                || Extent::new([4, 4, 4], [20, 12, 12]).contains(p);
            raw.push(if deep && !region.contains(p) {
                UNDEFINED
            } else {
                l
            });
            values.push(v + noise());
        }
        let out = bricked_floor(dims, [7, 5, 6], &raw, &values);
        (out, brute(dims, &raw, &values, &MV))
    }

    #[test]
    fn a_pocket_of_noise_is_relabelled_and_a_thin_part_or_a_real_pore_is_kept() {
        let pocket = Extent::new([9, 7, 7], [12, 9, 9]);
        let at = |l: &[u8]| l[(10 + 24 * (8 + 16 * 8)) as usize];
        // Air labels over values of the block (noise 100): not supported, relabelled.
        let (out, plain) = block_with(pocket, 0, MV[1] as f32 - 300.0, 100.0);
        assert_eq!((at(&plain), at(&out)), (0, 1));
        // A real pore: its values read air.
        let (out, _) = block_with(pocket, 0, MV[0] as f32 + 200.0, 100.0);
        assert_eq!(at(&out), 0);
        // A thin dark gap that never reaches air: 30 % of the contrast down, far beyond
        // five noise deviations: kept.
        let (out, _) = block_with(pocket, 0, (MV[1] - 0.3 * (MV[1] - MV[0])) as f32, 100.0);
        assert_eq!(at(&out), 0);
        // The same dip under noise five times as strong: within the noise, relabelled.
        let (out, _) = block_with(pocket, 0, (MV[1] - 0.3 * (MV[1] - MV[0])) as f32, 500.0);
        assert_eq!(at(&out), 1);
        // A dip of 8 % of the contrast in quiet data: below the contrast share, relabelled.
        let (out, _) = block_with(pocket, 0, (MV[1] - 0.08 * (MV[1] - MV[0])) as f32, 10.0);
        assert_eq!(at(&out), 1);
    }

    /// The point floor against its rule, point by point: a block of material 1 (values
    /// `MV[1]`) in material 0 (`MV[0]`), the cut's labels with extra layers of material 1.
    #[test]
    fn the_point_floor_gives_isos_label_only_beyond_a_voxel_of_isos_material() {
        let dims = [16u64, 12, 12];
        let e = Extent::from_dims(dims);
        let block = Extent::new([4, 3, 3], [10, 9, 9]);
        let mut values: Vec<f32> = e
            .points()
            .map(|p| if block.contains(p) { MV[1] } else { MV[0] } as f32)
            .collect();
        // A thin ridge at x = 13 (values 30 % of the contrast above m0): kept.
        for p in Extent::new([13, 5, 5], [14, 7, 7]).points() {
            values[e.offset_of(p)] = (MV[0] + 0.3 * (MV[1] - MV[0])) as f32;
        }
        // The cut: material 1 over x in [4, 14) (the block, a bulge of 4 voxels on its +x
        // face, over the ridge), an undefined point in the air.
        let wide = Extent::new([4, 3, 3], [14, 9, 9]);
        let cut: Vec<u8> = e
            .points()
            .map(|p| match p {
                [2, 2, 2] => UNDEFINED,
                _ if wide.contains(p) => 1,
                _ => 0,
            })
            .collect();
        let core = Extent::new([2, 2, 2], [14, 10, 10]);
        let mut labels: Vec<u8> = core.points().map(|p| cut[e.offset_of(p)]).collect();
        let changed = point_floor(&mut labels, &core, &values, &e, &MV[..2]);
        let mut want = 0;
        for (p, &l) in core.points().zip(&labels) {
            let expect = match p {
                [2, 2, 2] => UNDEFINED,
                // The block, and one voxel beyond its face: ISO50's 1 within reach.
                _ if block.pad_by([1; 3]).intersect(&wide).contains(p) => 1,
                // The ridge.
                [13, 5..=6, 5..=6] => 1,
                _ => 0,
            };
            if cut[e.offset_of(p)] != expect {
                want += 1;
            }
            assert_eq!(l, expect, "{p:?}");
        }
        assert_eq!(changed, want);
        assert!(changed > 60, "the case trims too little: {changed}");
    }

    /// Between air and steel, ISO50 reads aluminium in the blur: the cut's air there is
    /// kept where steel lies within two voxels, and the same air with no steel in reach
    /// (beyond a voxel of ISO50's air) is not.
    #[test]
    fn the_point_floor_keeps_a_transition_through_a_middle_material() {
        let dims = [14u64, 5, 5];
        let e = Extent::from_dims(dims);
        let core = Extent::new([2, 2, 2], [12, 3, 3]);
        let mv = [1000.0, 5000.0, 9000.0];
        // x: 0..4 air, 4..7 values of aluminium (the blur), then `beyond`; the cut says
        // air up to 7, then `beyond`'s label.
        let floor = |beyond: usize| {
            let values: Vec<f32> = e
                .points()
                .map(|p| match p[0] {
                    0..4 => mv[0],
                    4..7 => mv[1],
                    _ => mv[beyond],
                } as f32)
                .collect();
            let mut labels: Vec<u8> = core
                .points()
                .map(|p| if p[0] < 7 { 0 } else { beyond as u8 })
                .collect();
            let changed = point_floor(&mut labels, &core, &values, &e, &mv);
            (labels, changed)
        };
        // Steel beyond: every air point kept (x = 4 beside ISO50's air, 5 and 6 within two
        // voxels of its steel).
        let (steel, changed) = floor(2);
        assert_eq!(changed, 0);
        assert_eq!(steel, [0, 0, 0, 0, 0, 2, 2, 2, 2, 2]);
        // Aluminium beyond: x = 5 and 6 are more than a voxel from air and see no steel.
        let (al, changed) = floor(1);
        assert_eq!(changed, 2);
        assert_eq!(al, [0, 0, 0, 1, 1, 1, 1, 1, 1, 1]);
    }
}
