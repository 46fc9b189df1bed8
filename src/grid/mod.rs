//! Extents and the brick grid.
//!
//! Every range here is half-open, `[min, max)`, in global voxel coordinates (64-bit, so
//! volumes over 2³¹ voxels are ordinary). The nesting is `volume ⊇ padded ⊇ core`:
//! a brick *owns* its core; its padded extent is the core grown by the halo and cropped to
//! the volume; its sample extent is the core grown by the halo *without* cropping — the
//! box a stage actually sees, where voxels outside the volume replicate the edge voxel
//! (METHOD.md, "Bricks": clamp at the outer boundary). Because every brick sees the same
//! clamped field, a per-voxel quantity in a core comes out bit-identical whatever the brick
//! size.

use serde::{Deserialize, Serialize};

/// A half-open box `[min, max)` of voxel (or grid-point, or cell) coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Extent {
    pub min: [i64; 3],
    pub max: [i64; 3],
}

impl Extent {
    /// `[min, max)`; an inverted axis gives an empty extent.
    pub fn new(min: [i64; 3], max: [i64; 3]) -> Self {
        Extent { min, max }
    }

    /// `[0, dims)`.
    pub fn from_dims(dims: [u64; 3]) -> Self {
        Extent {
            min: [0; 3],
            max: [dims[0] as i64, dims[1] as i64, dims[2] as i64],
        }
    }

    /// Edge lengths (0 on an empty or inverted axis).
    pub fn shape(&self) -> [u64; 3] {
        std::array::from_fn(|a| (self.max[a] - self.min[a]).max(0) as u64)
    }

    /// Number of points inside.
    pub fn len(&self) -> u64 {
        let s = self.shape();
        s[0] * s[1] * s[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn contains(&self, p: [i64; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] < self.max[a])
    }

    /// Whether `other` lies entirely inside `self`.
    pub fn contains_extent(&self, other: &Extent) -> bool {
        other.is_empty()
            || (0..3).all(|a| other.min[a] >= self.min[a] && other.max[a] <= self.max[a])
    }

    pub fn intersect(&self, other: &Extent) -> Extent {
        Extent {
            min: std::array::from_fn(|a| self.min[a].max(other.min[a])),
            max: std::array::from_fn(|a| self.max[a].min(other.max[a])),
        }
    }

    /// The extent grown by `radius` on every side of each axis (ITK's `PadByRadius`).
    pub fn pad_by(&self, radius: [u64; 3]) -> Extent {
        Extent {
            min: std::array::from_fn(|a| self.min[a] - radius[a] as i64),
            max: std::array::from_fn(|a| self.max[a] + radius[a] as i64),
        }
    }

    /// Offset of global point `p` in a buffer laid out over this extent, x fastest.
    /// `p` must lie inside.
    #[inline]
    pub fn offset_of(&self, p: [i64; 3]) -> usize {
        debug_assert!(self.contains(p), "{p:?} outside {self:?}");
        let s = self.shape();
        ((p[0] - self.min[0]) as u64
            + s[0] * ((p[1] - self.min[1]) as u64 + s[1] * (p[2] - self.min[2]) as u64))
            as usize
    }

    /// Buffer strides `(1, sx, sx·sy)` for a buffer laid out over this extent.
    pub fn strides(&self) -> [usize; 3] {
        let s = self.shape();
        [1, s[0] as usize, (s[0] * s[1]) as usize]
    }

    /// The offsets, in a buffer laid out over `self` (x fastest), of the rows of `part`
    /// (which must lie inside `self`), in `part`'s order.
    pub fn rows_of(&self, part: &Extent) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        debug_assert!(part.is_empty() || self.contains_extent(part));
        let (p, nx) = (*part, part.shape()[0] as usize);
        (p.min[2]..p.max[2])
            .flat_map(move |z| (p.min[1]..p.max[1]).map(move |y| (y, z)))
            .filter(move |_| nx > 0)
            .map(move |(y, z)| {
                let o = self.offset_of([p.min[0], y, z]);
                o..o + nx
            })
    }

    /// The values of `data` (laid out over `self`) on `part`, copied row by row.
    pub fn crop<T: Copy>(&self, data: &[T], part: &Extent) -> Vec<T> {
        let mut out = Vec::with_capacity(part.len() as usize);
        for r in self.rows_of(part) {
            out.extend_from_slice(&data[r]);
        }
        out
    }

    /// Every point inside, x fastest then y then z.
    pub fn points(&self) -> impl Iterator<Item = [i64; 3]> + '_ {
        let e = *self;
        (e.min[2]..e.max[2]).flat_map(move |z| {
            (e.min[1]..e.max[1]).flat_map(move |y| (e.min[0]..e.max[0]).map(move |x| [x, y, z]))
        })
    }
}

/// One brick of a [`BrickGrid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Brick {
    /// Position in the traversal order (x fastest over brick coordinates, then y, then z),
    /// which is also the order in which the driver's sink receives results.
    pub index: u64,
    /// Brick coordinates in the grid of bricks.
    pub coord: [u64; 3],
    /// The voxels this brick owns. The cores of all bricks tile the volume exactly.
    pub core: Extent,
    /// Core grown by the halo, cropped to the volume.
    pub padded: Extent,
    /// Core grown by the halo, not cropped: the box the driver reads (with edge
    /// replication outside the volume) and hands to a stage.
    pub sample: Extent,
}

/// A volume cut into bricks of a fixed core shape (the last brick on an axis may be smaller).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BrickGrid {
    pub volume: Extent,
    pub core_shape: [u64; 3],
    pub halo: [u64; 3],
    pub counts: [u64; 3],
}

impl BrickGrid {
    /// `core_shape` entries are clamped to `[1, dims]`.
    pub fn new(dims: [u64; 3], core_shape: [u64; 3], halo: [u64; 3]) -> Self {
        let core_shape: [u64; 3] = std::array::from_fn(|a| core_shape[a].clamp(1, dims[a].max(1)));
        let counts = std::array::from_fn(|a| dims[a].div_ceil(core_shape[a]));
        BrickGrid {
            volume: Extent::from_dims(dims),
            core_shape,
            halo,
            counts,
        }
    }

    pub fn len(&self) -> u64 {
        self.counts[0] * self.counts[1] * self.counts[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The brick at traversal position `index`.
    pub fn brick(&self, index: u64) -> Brick {
        let c = self.counts;
        let coord = [index % c[0], (index / c[0]) % c[1], index / (c[0] * c[1])];
        let min: [i64; 3] = std::array::from_fn(|a| (coord[a] * self.core_shape[a]) as i64);
        let max: [i64; 3] =
            std::array::from_fn(|a| (min[a] + self.core_shape[a] as i64).min(self.volume.max[a]));
        let core = Extent::new(min, max);
        let sample = core.pad_by(self.halo);
        Brick {
            index,
            coord,
            core,
            padded: sample.intersect(&self.volume),
            sample,
        }
    }

    /// All bricks in traversal order.
    pub fn bricks(&self) -> impl ExactSizeIterator<Item = Brick> + Send + '_ {
        (0..self.len() as usize).map(|i| self.brick(i as u64))
    }

    /// The brick whose core holds voxel `p` (which must lie in the volume).
    pub fn brick_of(&self, p: [i64; 3]) -> u64 {
        let c: [u64; 3] = std::array::from_fn(|a| p[a] as u64 / self.core_shape[a]);
        c[0] + self.counts[0] * (c[1] + self.counts[1] * c[2])
    }
}

/// Linear global index of voxel `p` in a volume of `dims` (x fastest), 64-bit.
#[inline]
pub fn global_index(dims: [u64; 3], p: [i64; 3]) -> u64 {
    p[0] as u64 + dims[0] * (p[1] as u64 + dims[1] * p[2] as u64)
}

/// Voxel coordinates of a linear global index.
#[inline]
pub fn global_coord(dims: [u64; 3], i: u64) -> [i64; 3] {
    [
        (i % dims[0]) as i64,
        ((i / dims[0]) % dims[1]) as i64,
        (i / (dims[0] * dims[1])) as i64,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crop_holds_the_parts_points_in_its_order() {
        let whole = Extent::new([-2, 1, 3], [5, 6, 8]);
        let data: Vec<usize> = (0..whole.len() as usize).collect();
        for part in [
            Extent::new([0, 2, 4], [3, 5, 7]),
            Extent::new([-2, 1, 3], [5, 6, 8]),
            Extent::new([4, 5, 7], [5, 6, 8]),
            Extent::new([1, 2, 4], [1, 5, 7]),
        ] {
            let want: Vec<usize> = part.points().map(|p| whole.offset_of(p)).collect();
            assert_eq!(whole.crop(&data, &part), want, "{part:?}");
        }
    }

    #[test]
    fn cores_tile_the_volume_exactly_for_odd_shapes() {
        let dims = [37, 23, 11];
        for core in [
            [1, 1, 1],
            [16, 16, 16],
            [17, 23, 31],
            [5, 7, 3],
            [100, 100, 100],
        ] {
            let g = BrickGrid::new(dims, core, [2, 2, 2]);
            let mut seen = vec![0u8; (dims[0] * dims[1] * dims[2]) as usize];
            for (i, b) in g.bricks().enumerate() {
                assert_eq!(b.index, i as u64);
                assert!(g.volume.contains_extent(&b.padded));
                assert!(b.padded.contains_extent(&b.core));
                assert_eq!(
                    b.sample.shape(),
                    std::array::from_fn(|a| b.core.shape()[a] + 4)
                );
                for p in b.core.points() {
                    seen[global_index(dims, p) as usize] += 1;
                    assert_eq!(g.brick_of(p), b.index);
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "core {core:?} does not tile");
        }
    }

    #[test]
    fn global_index_round_trips_beyond_32_bits() {
        let dims = [3200, 3200, 1300];
        let p = [3199, 3000, 1299];
        let i = global_index(dims, p);
        assert!(i > u32::MAX as u64);
        assert_eq!(global_coord(dims, i), p);
    }

    #[test]
    fn offset_of_matches_points_order() {
        let e = Extent::new([-2, 3, 1], [3, 5, 4]);
        for (n, p) in e.points().enumerate() {
            assert_eq!(e.offset_of(p), n);
        }
        assert_eq!(e.len(), 5 * 2 * 3);
    }
}
