//! Synthetic CT volumes with known truth (`ctmesh phantom`), the yardstick of every stage.
//!
//! A [`Scene`] is a set of analytic primitives ([`Shape`]: sphere, box of any orientation,
//! capped cylinder, plate, hollow shell, half-space), each with a material and a priority;
//! where primitives overlap the highest priority wins (ties: the later one in the list),
//! outside all of them the background material (0, air). Coordinates are physical: voxel
//! `(i,j,k)` has its centre at `origin + (i,j,k)·spacing` (CONTRACT.md), so with the default
//! spacing 1 and origin 0 they are voxel units with centres at integers.
//!
//! **Truth.** [`Scene::material_at`] is exact. [`Scene::signed_distance`] composes the
//! primitives' exact signed distances with min/max (the region of material `m` is the union
//! over its primitives of each minus the higher-priority primitives of other materials), which
//! gives the right sign everywhere and a value that is never larger than the true distance.
//! It is the exact distance wherever one primitive's surface is the nearest surface and every
//! other primitive's surface is farther: then the material region near the point is that
//! primitive or its complement, and [`Scene::signed_distance_certified`] says so. That holds
//! near every interface except within about the distance to a junction curve (triple lines,
//! the rims where two primitives meet), where the value is a lower bound.
//!
//! **Rendering** (METHOD.md's input model: the partial-volume mix of the voxel's cube, blurred
//! by a Gaussian PSF, plus noise) comes in two kinds, see [`render`]:
//! - *exact* ([`Rendering::Exact`]): the continuous model itself, the voxel-box average of the
//!   Gaussian-blurred scene, in closed form. For parallel planes (`plane`, `thinplate`) it is
//!   the erf-based blurred step integrated over the box, exact to ~1e-12 of the contrast; for
//!   disjoint spheres and shells (`sphere`, `touching`) the closed-form blurred ball averaged
//!   over the box by 4³-point Gauss–Legendre quadrature, exact to 1e-6 at σ = 1.
//!   [`Renderer::exact_value`] evaluates it at any point. The sphere's 50 % level then sits at
//!   `R − (σ² + 1/12)/R` to 1e-4 voxel (tested).
//! - *sampled* for everything else: partial volumes by adaptive subdivision of the voxels
//!   that a surface crosses (closed-form plane fractions where one surface crosses a cell,
//!   tangent planes refined until the curvature error is below 1e-3 of a voxel, point samples
//!   at 1/16 voxel only where two surfaces meet: a few 1e-2 of a voxel's volume on junction
//!   curves), then a separable sampled Gaussian (radius ⌈4σ⌉, edge replication). Blurring
//!   box-averaged voxels with a sampled kernel sees a staircase of the smooth PSF: the same
//!   mean and variance (σ² + 1/12 per axis) and a profile symmetric about the surface, so edge
//!   positions are unbiased on average, but the profile's shape differs from the continuous
//!   model by up to 1e-2 of the contrast at σ = 1 (surfaces along the grid; 2e-3 for tilted
//!   ones), 4e-3 at σ = 1.6. That moves a linearly interpolated 50 % crossing by about
//!   ±0.015 voxel at σ = 1, depending on the surface's sub-voxel phase: compare sub-0.02-voxel
//!   accuracy on the exact phantoms.
//!
//! Noise is Gaussian from a counter-based hash of (seed, global voxel index), so a volume is
//! the same bytes whatever the slab size or thread count.

pub mod accuracy;
pub mod analytic;
pub mod named;
pub mod render;
pub mod shape;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::stats::fmt_num;
use crate::volume::{DType, VolumeInfo};
pub use named::{Options, PHANTOMS, build as build_named};
pub use render::Renderer;
pub use shape::{Shape, Vec3};

/// Errors of phantom scenes and their truth files; each names the flag or field at fault.
#[derive(Debug, thiserror::Error)]
pub enum PhantomError {
    #[error("unknown phantom '{name}': expected one of {valid}")]
    UnknownPhantom { name: String, valid: String },
    #[error("{flag}: {message}")]
    Flag { flag: String, message: String },
    #[error("scene field '{field}': {message}")]
    Field { field: String, message: String },
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source: a chain printer (`{:#}`) would say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a phantom truth file: {error}")]
    Json {
        path: PathBuf,
        error: serde_json::Error,
    },
    /// Ctrl-C or SIGTERM while rendering: nothing was written.
    #[error("interrupted; nothing was written")]
    Interrupted,
}

impl From<ConfigError> for PhantomError {
    fn from(e: ConfigError) -> Self {
        PhantomError::Flag {
            flag: e.flag,
            message: e.message,
        }
    }
}

fn field_error(field: impl Into<String>, message: impl Into<String>) -> PhantomError {
    PhantomError::Field {
        field: field.into(),
        message: message.into(),
    }
}

/// A material and its nominal CT value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub name: String,
    pub value: f64,
}

/// A shape with its material (index into [`Scene::materials`]) and priority.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    #[serde(flatten)]
    pub shape: Shape,
    pub material: usize,
    #[serde(default)]
    pub priority: i32,
}

/// A smooth drift of material values across the part, as cupping and ring-like oscillations
/// leave them (the paper's Fig. 3). With `r` the distance from the axis, a covered material's
/// value becomes `value · (1 − depth·max(0, 1 − r²/radius²) + ripple·sin(2π·r/wavelength))`,
/// evaluated at the voxel centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cupping {
    pub axis_point: Vec3,
    /// Unit direction of the axis.
    pub axis_dir: Vec3,
    pub radius: f64,
    /// Fractional dip at the axis, in `[0, 1)`.
    pub depth: f64,
    /// Amplitude of the oscillation as a fraction of the value (0 for none).
    #[serde(default)]
    pub ripple: f64,
    /// Period of the oscillation along the radius (needed when `ripple > 0`).
    #[serde(default)]
    pub wavelength: f64,
    /// Materials affected; empty means every material but the background.
    #[serde(default)]
    pub materials: Vec<usize>,
}

/// How voxels are computed from the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rendering {
    /// Adaptive partial volumes, then a sampled Gaussian kernel.
    #[default]
    Sampled,
    /// The closed-form blurred partial-volume profile; only for scenes of parallel planes
    /// (half-spaces, and plates whose bounds hold the volume) without cupping.
    Exact,
}

/// A phantom: the volume's grid, the materials, the primitives and how they are imaged.
/// It serialises to (and reads back from) the truth file, `OUT.truth.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub name: String,
    pub size: [u64; 3],
    #[serde(default = "unit_spacing")]
    pub spacing: Vec3,
    #[serde(default)]
    pub origin: Vec3,
    #[serde(default)]
    pub seed: u64,
    /// Gaussian PSF standard deviation, in voxels along each axis.
    #[serde(default)]
    pub psf: f64,
    /// Noise standard deviation as a fraction of the smallest contrast between materials.
    #[serde(default)]
    pub noise: f64,
    pub dtype: DType,
    pub materials: Vec<Material>,
    #[serde(default)]
    pub background: usize,
    pub primitives: Vec<Primitive>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cupping: Option<Cupping>,
    #[serde(default)]
    pub rendering: Rendering,
}

fn unit_spacing() -> Vec3 {
    [1.0; 3]
}

/// The largest PSF width accepted: its halo (⌈4σ⌉ planes each side) must stay small.
pub const MAX_PSF: f64 = 32.0;

/// A signed distance and whether it is exact (see [`Scene::signed_distance_certified`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignedDistance {
    pub value: f64,
    pub exact: bool,
}

impl Scene {
    /// Checks every field; errors name the field (`primitives[2].radius`) and the value.
    pub fn validate(&self) -> Result<(), PhantomError> {
        if self.size.contains(&0) {
            return Err(field_error(
                "size",
                format!("every size must be positive, got {:?}", self.size),
            ));
        }
        if self
            .size
            .iter()
            .try_fold(8u64, |acc, &d| acc.checked_mul(d))
            .is_none()
        {
            return Err(field_error("size", format!("{:?} is too large", self.size)));
        }
        if self.spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(field_error(
                "spacing",
                format!("expected positive finite numbers, got {:?}", self.spacing),
            ));
        }
        if self.origin.iter().any(|o| !o.is_finite()) {
            return Err(field_error(
                "origin",
                format!("expected finite numbers, got {:?}", self.origin),
            ));
        }
        if !(self.psf.is_finite() && (0.0..=MAX_PSF).contains(&self.psf)) {
            return Err(field_error(
                "psf",
                format!(
                    "expected a width from 0 to {MAX_PSF} voxels, got {}",
                    self.psf
                ),
            ));
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return Err(field_error(
                "noise",
                format!("expected a fraction ≥ 0, got {}", self.noise),
            ));
        }
        if self.materials.len() < 2 {
            return Err(field_error(
                "materials",
                format!(
                    "expected at least two materials, got {}",
                    self.materials.len()
                ),
            ));
        }
        if self.materials.len() > 255 {
            return Err(field_error(
                "materials",
                format!(
                    "expected at most 255 materials, got {}",
                    self.materials.len()
                ),
            ));
        }
        for (i, m) in self.materials.iter().enumerate() {
            let f = format!("materials[{i}]");
            if m.name.is_empty()
                || m.name
                    .chars()
                    .any(|c| c.is_whitespace() || c == '=' || c == ',' || c == '+')
            {
                return Err(field_error(
                    format!("{f}.name"),
                    format!(
                        "expected a name without spaces, '=', ',' or '+', got '{}'",
                        m.name
                    ),
                ));
            }
            if self.materials[..i].iter().any(|o| o.name == m.name) {
                return Err(field_error(
                    format!("{f}.name"),
                    format!("duplicate material name '{}'", m.name),
                ));
            }
            if !m.value.is_finite() {
                return Err(field_error(
                    format!("{f}.value"),
                    format!("expected a finite number, got {}", m.value),
                ));
            }
            if let Some((lo, hi)) = self.dtype.limits()
                && !(lo..=hi).contains(&m.value)
            {
                return Err(field_error(
                    "dtype",
                    format!(
                        "material '{}' has value {} outside the range of {} ({lo} to {hi})",
                        m.name, m.value, self.dtype
                    ),
                ));
            }
        }
        for i in 0..self.materials.len() {
            for j in 0..i {
                if self.materials[i].value == self.materials[j].value {
                    return Err(field_error(
                        format!("materials[{i}].value"),
                        format!(
                            "'{}' has the same value {} as '{}'",
                            self.materials[i].name, self.materials[i].value, self.materials[j].name
                        ),
                    ));
                }
            }
        }
        if self.background >= self.materials.len() {
            return Err(field_error(
                "background",
                format!(
                    "expected a material index below {}, got {}",
                    self.materials.len(),
                    self.background
                ),
            ));
        }
        if self.primitives.len() > u16::MAX as usize {
            return Err(field_error(
                "primitives",
                format!(
                    "expected at most {} primitives, got {}",
                    u16::MAX,
                    self.primitives.len()
                ),
            ));
        }
        for (i, p) in self.primitives.iter().enumerate() {
            let f = format!("primitives[{i}]");
            p.shape.validate(&f)?;
            if p.material >= self.materials.len() {
                return Err(field_error(
                    format!("{f}.material"),
                    format!(
                        "expected a material index below {}, got {}",
                        self.materials.len(),
                        p.material
                    ),
                ));
            }
        }
        if let Some(c) = &self.cupping {
            let bad = |what: &str, m: String| field_error(format!("cupping.{what}"), m);
            if c.axis_point.iter().any(|v| !v.is_finite()) {
                return Err(bad(
                    "axis_point",
                    format!("expected finite numbers, got {:?}", c.axis_point),
                ));
            }
            if !c.axis_dir.iter().all(|v| v.is_finite())
                || (shape::norm(c.axis_dir) - 1.0).abs() > 1e-9
            {
                return Err(bad(
                    "axis_dir",
                    format!("expected a unit vector, got {:?}", c.axis_dir),
                ));
            }
            if !(c.radius.is_finite() && c.radius > 0.0) {
                return Err(bad(
                    "radius",
                    format!("expected a positive number, got {}", c.radius),
                ));
            }
            if !(c.depth.is_finite() && (0.0..1.0).contains(&c.depth)) {
                return Err(bad(
                    "depth",
                    format!("expected a fraction in [0, 1), got {}", c.depth),
                ));
            }
            if !(c.ripple.is_finite() && (0.0..1.0).contains(&c.ripple)) {
                return Err(bad(
                    "ripple",
                    format!("expected a fraction in [0, 1), got {}", c.ripple),
                ));
            }
            if c.ripple > 0.0 && !(c.wavelength.is_finite() && c.wavelength > 0.0) {
                return Err(bad(
                    "wavelength",
                    format!(
                        "expected a positive number with ripple > 0, got {}",
                        c.wavelength
                    ),
                ));
            }
            if let Some(m) = c.materials.iter().find(|&&m| m >= self.materials.len()) {
                return Err(bad(
                    "materials",
                    format!(
                        "expected material indices below {}, got {m}",
                        self.materials.len()
                    ),
                ));
            }
        }
        if self.rendering == Rendering::Exact {
            render::Exact::new(self)?;
        }
        Ok(())
    }

    /// The grid and type of the rendered volume.
    pub fn volume_info(&self) -> VolumeInfo {
        VolumeInfo {
            dims: self.size,
            dtype: self.dtype,
            spacing: self.spacing,
            origin: self.origin,
        }
    }

    /// Physical position of the centre of voxel `(i, j, k)`.
    pub fn voxel_centre(&self, ijk: [u64; 3]) -> Vec3 {
        std::array::from_fn(|a| self.origin[a] + ijk[a] as f64 * self.spacing[a])
    }

    /// The winning primitive at `x`: the highest priority among those containing it, the
    /// later one on ties.
    fn winner(&self, x: Vec3) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, p) in self.primitives.iter().enumerate() {
            if p.shape.contains(x) && best.is_none_or(|b| p.priority >= self.primitives[b].priority)
            {
                best = Some(i);
            }
        }
        best
    }

    /// The material at `x` (exact).
    pub fn material_at(&self, x: Vec3) -> usize {
        self.winner(x)
            .map_or(self.background, |i| self.primitives[i].material)
    }

    /// Whether primitive `j` ranks above primitive `k` (priority, then list order).
    fn ranks_above(&self, j: usize, k: usize) -> bool {
        let (pj, pk) = (self.primitives[j].priority, self.primitives[k].priority);
        pj > pk || (pj == pk && j > k)
    }

    /// Signed distance from `x` to the region of `material`, negative inside: the min/max
    /// composition of the primitives' distances, exact where certified (see the module docs),
    /// a lower bound of the true distance elsewhere; `+∞` for a material absent from the scene.
    pub fn signed_distance(&self, x: Vec3, material: usize) -> f64 {
        self.signed_distance_certified(x, material).value
    }

    /// [`Scene::signed_distance`] with a certificate: `exact` is true when the nearest
    /// primitive surface `k` is exact at `x`, every other primitive's surface is strictly
    /// farther, and `material` lies on exactly one side of `k` there. Then, within the ball
    /// reaching the second-nearest surface, the region is `k` or its complement, so its
    /// distance is `|sdf_k(x)|`.
    pub fn signed_distance_certified(&self, x: Vec3, material: usize) -> SignedDistance {
        let n = self.primitives.len();
        let sd: Vec<(f64, bool)> = self
            .primitives
            .iter()
            .map(|p| p.shape.sdf_certified(x))
            .collect();
        // Region of `material` = [background: outside every primitive of another material]
        //   ∪ over its primitives k: P_k minus the higher-ranked primitives of other materials.
        let mut value = f64::INFINITY;
        if material == self.background {
            let mut t = f64::NEG_INFINITY;
            for (j, p) in self.primitives.iter().enumerate() {
                if p.material != material {
                    t = t.max(-sd[j].0);
                }
            }
            value = value.min(t);
        }
        for (k, p) in self.primitives.iter().enumerate() {
            if p.material != material {
                continue;
            }
            let mut t = sd[k].0;
            for (j, q) in self.primitives.iter().enumerate() {
                if q.material != material && self.ranks_above(j, k) {
                    t = t.max(-sd[j].0);
                }
            }
            value = value.min(t);
        }
        if value.is_infinite() || n == 0 {
            return SignedDistance {
                value,
                exact: false,
            };
        }
        // Certificate: a unique nearest surface that separates `material` from the rest.
        let (k, dk) = sd
            .iter()
            .enumerate()
            .map(|(i, s)| (i, s.0.abs()))
            .fold((0, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b });
        let unique = sd.iter().enumerate().all(|(j, s)| j == k || s.0.abs() > dk);
        let mut exact = false;
        if sd[k].1 && unique {
            let side = |k_inside: bool| {
                let mut best: Option<usize> = None;
                for (j, s) in sd.iter().enumerate() {
                    let inside = if j == k { k_inside } else { s.0 < 0.0 };
                    if inside && best.is_none_or(|b| !self.ranks_above(b, j)) {
                        best = Some(j);
                    }
                }
                best.map_or(self.background, |b| self.primitives[b].material)
            };
            let (m_in, m_out) = (side(true), side(false));
            if m_in != m_out && (m_in == material || m_out == material) {
                exact = true;
                let inside = self.material_at(x) == material;
                value = if inside { -dk } else { dk };
            }
        }
        SignedDistance { value, exact }
    }

    /// Distance from `x` to the nearest point where the material changes (exact where
    /// [`Scene::signed_distance_certified`] is, a lower bound elsewhere).
    pub fn distance_to_interface(&self, x: Vec3) -> f64 {
        self.signed_distance(x, self.material_at(x)).abs()
    }

    /// Unit outward normal of the region of `material` near `x`: the central-difference
    /// gradient (step 1e-5) of its signed distance.
    pub fn normal(&self, x: Vec3, material: usize) -> Vec3 {
        let h = 1e-5;
        let g: Vec3 = std::array::from_fn(|a| {
            let mut p = x;
            let mut q = x;
            p[a] += h;
            q[a] -= h;
            (self.signed_distance(p, material) - self.signed_distance(q, material)) / (2.0 * h)
        });
        shape::normalize(g)
    }

    /// The smallest difference between two material values.
    pub fn min_contrast(&self) -> f64 {
        let mut best = f64::INFINITY;
        for (i, a) in self.materials.iter().enumerate() {
            for b in &self.materials[..i] {
                best = best.min((a.value - b.value).abs());
            }
        }
        best
    }

    /// Absolute noise standard deviation, in CT units.
    pub fn noise_std(&self) -> f64 {
        self.noise * self.min_contrast()
    }

    /// Each material's tolerance for `-m NAME=VALUE+-TOL`: a third of the distance to the
    /// nearest other material value, and at least three noise standard deviations.
    pub fn tolerances(&self) -> Vec<f64> {
        let noise = 3.0 * self.noise_std();
        self.materials
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let gap = self
                    .materials
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, b)| (a.value - b.value).abs())
                    .fold(f64::INFINITY, f64::min);
                (gap / 3.0).max(noise)
            })
            .collect()
    }

    /// The `-m NAME=VALUE+-TOL ...` flags a user would pass for these materials, in the
    /// materials' order (so the labels of `extract` are the scene's material indices).
    pub fn flags(&self) -> String {
        self.materials
            .iter()
            .zip(self.tolerances())
            .map(|(m, t)| format!("-m {}={}+-{}", m.name, fmt_num(m.value), fmt_num(t)))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// The truth file: the scene, plus what a user needs to run the job on it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    #[serde(flatten)]
    pub scene: Scene,
    /// Noise standard deviation in CT units.
    pub noise_std: f64,
    /// Per material, the tolerance used in `flags`.
    pub tolerances: Vec<f64>,
    /// `-m NAME=VALUE+-TOL` for every material, in order.
    pub flags: String,
}

impl Truth {
    pub fn of(scene: &Scene) -> Truth {
        Truth {
            scene: scene.clone(),
            noise_std: scene.noise_std(),
            tolerances: scene.tolerances(),
            flags: scene.flags(),
        }
    }

    /// `OUT.nrrd` → `OUT.truth.json`.
    pub fn path_for(volume: &Path) -> PathBuf {
        volume.with_extension("truth.json")
    }

    pub fn to_json(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Reads and validates a truth file.
    pub fn read(path: &Path) -> Result<Truth, PhantomError> {
        let text = std::fs::read_to_string(path).map_err(|e| PhantomError::Io {
            path: path.to_path_buf(),
            error: e,
        })?;
        let t: Truth = serde_json::from_str(&text).map_err(|e| PhantomError::Json {
            path: path.to_path_buf(),
            error: e,
        })?;
        t.scene.validate()?;
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_spheres() -> Scene {
        Scene {
            name: "t".into(),
            size: [16, 16, 16],
            spacing: [1.0; 3],
            origin: [0.0; 3],
            seed: 0,
            psf: 1.0,
            noise: 0.0,
            dtype: DType::U16,
            materials: vec![
                Material {
                    name: "air".into(),
                    value: 1000.0,
                },
                Material {
                    name: "al".into(),
                    value: 12000.0,
                },
            ],
            background: 0,
            primitives: vec![
                Primitive {
                    shape: Shape::Sphere {
                        centre: [6.0, 8.0, 8.0],
                        radius: 4.0,
                    },
                    material: 1,
                    priority: 0,
                },
                Primitive {
                    shape: Shape::Sphere {
                        centre: [10.0, 8.0, 8.0],
                        radius: 4.0,
                    },
                    material: 1,
                    priority: 1,
                },
            ],
            cupping: None,
            rendering: Rendering::Sampled,
        }
    }

    #[test]
    fn overlapping_primitives_of_one_material_leave_no_interface_between_them() {
        let s = two_spheres();
        // (6.1, 8, 8) lies just inside the second sphere's surface, deep in the union: the
        // nearest interface is the union's outer surface, 3.9 away along −x… at least 3.
        let x = [6.1, 8.0, 8.0];
        let d = s.signed_distance_certified(x, 1);
        assert!(d.value < -3.0, "{d:?}");
        assert!(s.distance_to_interface(x) > 3.0);
        // Near the outer surface the value is certified exact.
        let y = [1.5, 8.0, 8.0];
        let d = s.signed_distance_certified(y, 1);
        assert!(d.exact && (d.value - 0.5).abs() < 1e-12, "{d:?}");
        let n = s.normal(y, 1);
        assert!((n[0] + 1.0).abs() < 1e-6, "{n:?}");
        // A material absent from the scene is infinitely far.
        let mut t = s.clone();
        t.materials.push(Material {
            name: "steel".into(),
            value: 30000.0,
        });
        assert_eq!(t.signed_distance(x, 2), f64::INFINITY);
    }

    #[test]
    fn invalid_scenes_name_the_field_and_the_value() {
        type Change = Box<dyn Fn(&mut Scene)>;
        let cases: Vec<(Change, &str)> = vec![
            (Box::new(|s| s.size = [16, 0, 16]), "'size'"),
            (Box::new(|s| s.spacing = [1.0, -1.0, 1.0]), "'spacing'"),
            (Box::new(|s| s.psf = f64::NAN), "'psf'"),
            (Box::new(|s| s.noise = -0.5), "'noise'"),
            (Box::new(|s| s.materials.truncate(1)), "'materials'"),
            (
                Box::new(|s| s.materials[1].name = "air".into()),
                "'materials[1].name'",
            ),
            (
                Box::new(|s| s.materials[1].name = "a=b".into()),
                "'materials[1].name'",
            ),
            (
                Box::new(|s| s.materials[1].value = 1000.0),
                "'materials[1].value'",
            ),
            (Box::new(|s| s.materials[1].value = 70000.0), "'dtype'"),
            (Box::new(|s| s.background = 5), "'background'"),
            (
                Box::new(|s| s.primitives[1].material = 3),
                "'primitives[1].material'",
            ),
            (
                Box::new(|s| {
                    s.primitives[0].shape = Shape::Cylinder {
                        a: [1.0; 3],
                        b: [1.0; 3],
                        radius: 1.0,
                    }
                }),
                "'primitives[0].b'",
            ),
            (
                Box::new(|s| {
                    s.cupping = Some(Cupping {
                        axis_point: [0.0; 3],
                        axis_dir: [0.0, 0.0, 1.0],
                        radius: 3.0,
                        depth: 1.5,
                        ripple: 0.0,
                        wavelength: 0.0,
                        materials: vec![],
                    })
                }),
                "'cupping.depth'",
            ),
        ];
        assert!(two_spheres().validate().is_ok());
        for (change, field) in cases {
            let mut s = two_spheres();
            change(&mut s);
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(field), "expected {field} in: {e}");
        }
    }

    #[test]
    fn flags_use_a_third_of_the_gap_or_three_noise_deviations() {
        let mut s = two_spheres();
        assert_eq!(s.flags(), "-m air=1000+-3667 -m al=12000+-3667");
        s.noise = 0.2; // σ = 2200, 3σ = 6600 > 11000/3
        for t in s.tolerances() {
            assert!((t - 6600.0).abs() < 1e-9, "{t}");
        }
        assert_eq!(s.flags(), "-m air=1000+-6600 -m al=12000+-6600");
        assert_eq!(
            Truth::path_for(Path::new("a/b.nrrd")),
            Path::new("a/b.truth.json")
        );
    }
}
