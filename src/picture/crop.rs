//! A box of a volume seen as a volume of its own, so `ctmesh slice` can run the extract
//! phases on a slab around one slice instead of the whole scan.
//!
//! The crop keeps the physical frame: its origin is the parent's position of the crop's
//! first voxel, so edge-points and mesh vertices come out in the parent's physical
//! coordinates (and voxel coordinates differ by [`CropVolume::offset`] only). Reads follow
//! the [`Volume`] contract *for the crop*: voxels outside it replicate the crop's edge
//! voxel, exactly as if the crop were the whole scan — which is what the graph-cut and
//! the contouring then see.

use crate::grid::Extent;
use crate::volume::{Volume, VolumeInfo};

/// `extent` of `inner` (non-empty, inside the parent volume).
pub struct CropVolume<'a> {
    inner: &'a dyn Volume,
    extent: Extent,
    info: VolumeInfo,
}

/// The slab `[index − half, index + half]` along `axis`, whole across the other two axes,
/// clipped to the volume.
pub fn slab(dims: [u64; 3], axis: usize, index: u64, half: u64) -> Extent {
    let mut e = Extent::from_dims(dims);
    e.min[axis] = index.saturating_sub(half) as i64;
    e.max[axis] = index.saturating_add(half).saturating_add(1).min(dims[axis]) as i64;
    e
}

impl<'a> CropVolume<'a> {
    /// `extent` is clipped to the parent volume; `None` if nothing is left.
    pub fn new(inner: &'a dyn Volume, extent: Extent) -> Option<CropVolume<'a>> {
        let parent = inner.info();
        let extent = extent.intersect(&Extent::from_dims(parent.dims));
        if extent.is_empty() {
            return None;
        }
        let info = VolumeInfo {
            dims: extent.shape(),
            dtype: parent.dtype,
            spacing: parent.spacing,
            origin: parent.world(extent.min.map(|v| v as f64)),
        };
        Some(CropVolume {
            inner,
            extent,
            info,
        })
    }

    /// Where the crop's voxel (0, 0, 0) is in the parent.
    pub fn offset(&self) -> [i64; 3] {
        self.extent.min
    }

    /// The crop in the parent's voxel coordinates.
    pub fn extent(&self) -> Extent {
        self.extent
    }
}

impl Volume for CropVolume<'_> {
    fn info(&self) -> &VolumeInfo {
        &self.info
    }

    fn read_box(&self, ext: &Extent, out: &mut [f32]) {
        let own = Extent::from_dims(self.info.dims);
        let o = self.extent.min;
        let shift = |e: &Extent| {
            Extent::new(
                std::array::from_fn(|a| e.min[a] + o[a]),
                std::array::from_fn(|a| e.max[a] + o[a]),
            )
        };
        if own.contains_extent(ext) {
            self.inner.read_box(&shift(ext), out);
            return;
        }
        // Part of `ext` lies outside the crop: read the clamped box once, then replicate
        // its edge voxels (each output voxel takes the nearest voxel of the crop).
        let clamp = |v: i64, a: usize| v.clamp(0, own.max[a] - 1);
        let inside = Extent::new(
            std::array::from_fn(|a| clamp(ext.min[a], a)),
            std::array::from_fn(|a| clamp(ext.max[a] - 1, a) + 1),
        );
        let mut buf = vec![0f32; inside.len() as usize];
        self.inner.read_box(&shift(&inside), &mut buf);
        let s = ext.shape().map(|v| v as usize);
        let st = inside.strides();
        let xs: Vec<usize> = (ext.min[0]..ext.max[0])
            .map(|x| (clamp(x, 0) - inside.min[0]) as usize)
            .collect();
        let mut k = 0;
        for z in ext.min[2]..ext.max[2] {
            let zo = (clamp(z, 2) - inside.min[2]) as usize * st[2];
            for y in ext.min[1]..ext.max[1] {
                let row = zo + (clamp(y, 1) - inside.min[1]) as usize * st[1];
                for (dst, &x) in out[k..k + s[0]].iter_mut().zip(&xs) {
                    *dst = buf[row + x];
                }
                k += s[0];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::DType;

    /// A volume whose voxel value is its own position, `x + 100 y + 10000 z`.
    struct Coords(VolumeInfo);

    impl Volume for Coords {
        fn info(&self) -> &VolumeInfo {
            &self.0
        }
        fn read_box(&self, ext: &Extent, out: &mut [f32]) {
            let d = self.0.dims.map(|v| v as i64);
            for (o, p) in out.iter_mut().zip(ext.points()) {
                let c: [i64; 3] = std::array::from_fn(|a| p[a].clamp(0, d[a] - 1));
                *o = (c[0] + 100 * c[1] + 10000 * c[2]) as f32;
            }
        }
    }

    #[test]
    fn a_crop_reads_its_box_and_replicates_its_own_edges() {
        let v = Coords(VolumeInfo {
            dims: [9, 8, 30],
            dtype: DType::F32,
            spacing: [0.5, 1.0, 2.0],
            origin: [1.0, 2.0, 3.0],
        });
        let e = slab(v.0.dims, 2, 12, 4);
        assert_eq!(e, Extent::new([0, 0, 8], [9, 8, 17]));
        assert_eq!(slab(v.0.dims, 2, 28, 4).max[2], 30);
        assert_eq!(slab(v.0.dims, 2, 1, 4).min[2], 0);
        let c = CropVolume::new(&v, e).unwrap();
        assert_eq!(c.info().dims, [9, 8, 9]);
        assert_eq!(c.info().origin, [1.0, 2.0, 19.0]);
        // A box reaching outside the crop on every side, also past the parent's x edge.
        let ext = Extent::new([-2, 5, -3], [11, 10, 12]);
        let mut got = vec![0f32; ext.len() as usize];
        c.read_box(&ext, &mut got);
        for (g, p) in got.iter().zip(ext.points()) {
            let x = p[0].clamp(0, 8);
            let y = p[1].clamp(0, 7);
            let z = p[2].clamp(0, 8) + 8;
            assert_eq!(*g, (x + 100 * y + 10000 * z) as f32, "{p:?}");
        }
        let inner = Extent::new([1, 1, 1], [3, 4, 5]);
        let mut got = vec![0f32; inner.len() as usize];
        c.read_box(&inner, &mut got);
        assert_eq!(got[0], (1 + 100 + 10000 * 9) as f32);
        assert!(CropVolume::new(&v, Extent::new([0, 0, 40], [9, 8, 50])).is_none());
    }
}
