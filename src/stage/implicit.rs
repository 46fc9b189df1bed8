//! METHOD.md Step 3, "Implicit function per material" and "Compounding": the
//! partition-of-unity functions
//!
//! ```text
//! f_j(x) = Σ_{(p,ñ)∈P_j} w(|x−p|)·φ_p(x) / Σ_{(p,ñ)∈P_j} w(|x−p|),   w(r) = ((R−r)₊/(R·(r+ε)))²,  R = 3d
//! φ_p(x) = ñ·(x−p) − ½(x−p)ᵀK_p(x−p)   (METHOD.md's plane ñ·(x−p), bent by the point's curvature K_p)
//! ```
//!
//! The paper's weight is the modified-Shepard `((R − r)₊/(R·r))²`, singular at `r = 0`, so
//! `f_j` interpolates every point — and every point's noise: on a reconstructed scan the
//! mesh's vertices follow the scatter of the edge-points. With `ε =` [`SMOOTHING`]`·d` the
//! weight is bounded and `f_j` averages the points within about `ε` of `x`: a plane is
//! unchanged (its points' planes agree), and the vertex error drops on curved and noisy
//! surfaces (sphere of radius 20 at PSF 1, median 0.037 → 0.025 voxel; an FBP scan of an
//! aluminium cylinder at I0 = 10⁵, 0.036 → 0.032). For the labels `ε` stays half a voxel:
//! wider, an isolated grid point where a blurred steel–air edge passes aluminium's values
//! flips to aluminium (a speck on the `part` phantom). The crossings use a wider one
//! (below, "Crossings").
//!
//! **Curvature.** A point's plane `ñ·(x − p)` is the surface only where it is flat: on a
//! convex part every neighbour's plane lies outside the surface, and their average puts the
//! zero of `f_j` too far out — a wire 2 voxels across came out 0.13 voxel too thick, a
//! thin shell's faces drifted apart. Each point therefore carries its side's shape operator
//! `K` (the symmetric map of its tangent plane with `Δn ≈ −K·Δp`, least squares over the
//! neighbours within [`CURVATURE_REACH`]`·d` of the same two materials whose normals agree
//! within [`CURVATURE_COS`]; each coefficient shrunk by its significance, so a flat noisy
//! surface stays flat; none where the fit leaves over [`CURVATURE_MISFIT`] of the normals'
//! turning unexplained, as noise, streaks and junctions do; principal curvatures at most
//! `1/d`), and its term is the osculating quadric `ñ·(x − p) − ½(x − p)ᵀK(x − p)` (the other
//! side's is its negative). On the wire median vertex error 0.175 → 0.151 voxel (ISO50
//! 0.141); on the shell 0.146 → 0.126; on a sphere of radius 3 the largest error of `f`
//! within half a voxel of the surface 0.20 → 0.04 voxel. A blur-rounded sharp rim is
//! curved in the data and is followed as such. A point's `K` is a function of its
//! neighbours alone, so a job fits each once ([`curvatures`], brick by brick over the
//! points whose cell lies in the core) and phases 3 and 4 look them up ([`Known`]): the
//! same bits as fitting them in every brick that reaches them, two and a half times fewer
//! fits (1024×1024×240 part: regions 3.42 → 2.59 s, contour 4.51 → 3.09 s, the fitting
//! pass 0.89 s).
//!
//! **The blur's curvature bias (`--curvature-correction`, off by default).** Blurring an
//! indicator by a Gaussian of width σ is the heat flow for a time `σ²/2`, under which a
//! level set moves toward its centre of curvature by `σ²·H` to first order in `σ/R`
//! (`H = (κ₁ + κ₂)/2` the mean curvature: `σ²/R` on a sphere, `σ²/2R` on a cylinder,
//! outward for a hole); the maximum of `|g|` moves with it, and so does the fitted step.
//! So with a blur `σ` given ([`ImplicitParams::blur`]: the data's, the field's less the
//! pre-smoothing) each step point's term gets `+σ²·H` on its side's value (the other side
//! `−σ²·H`), `H` that side's mean curvature: the one coefficient of `Δn ≈ −H·Δp` over the
//! same neighbours as `K`, shrunk by its significance as `K`'s coefficients are, none where
//! `K` is none; `|H|` at most `1/(4σ)` (the first order holds while `R ≫ σ`) and `1/d`.
//! A thin part's face points are placed from its ridge and get none. On the phantoms,
//! whose blur is Gaussian, median vertex error: sphere of radius 20 at PSF 1, 0.046 →
//! 0.008 voxel; two touching spheres 0.082 → 0.016; `three` 0.052 → 0.042; the `cupping`
//! cylinder 0.034 → 0.020. The labels' functions, which place the crossings the corrected
//! ones disagree with, carry no correction ([`LazyImplicit::sibling`] derives it anew).
//! On the reconstructed fixtures the medians got worse on 14 of 18 (e.g.
//! `cone_steel_al_poly` 0.138 → 0.152, `ctl_air_plastic_i0_1e5` 0.039 → 0.047) while most
//! 95th percentiles improved: a reconstruction's blur is not that Gaussian (the
//! cone-beam ball of `thin_shell` already sits outside its radius), and `H` read from
//! noisy normals scatters flat faces. Hence opt-in.
//!
//! **Crossings (beyond the paper).** The labels and the crossings ask different things of
//! `f_j`: the labels its sign at grid points, the crossings the place of its zero. So the
//! contouring's functions ([`CrossingField`]) differ from the labels' in two ways.
//!
//! * A wider `ε =` [`CROSSING_SMOOTHING`]`·d`: the zero averages the edge-points of about a
//!   voxel and a half around it rather than following each one. On the reconstructed
//!   fixtures median vertex error 0.140 → 0.137 voxel (air–plastic, I0 = 10³), 0.071 →
//!   0.067 (10⁴; ISO50 0.070), 0.111 → 0.108 (air–aluminium, 10³), a wire 0.151 → 0.143,
//!   95th percentiles down by 0.01–0.05; labels, components and the phantoms' figures
//!   unchanged within 0.003.
//! * A *slab* for a thin part's faces. Its two faces lie within `R` of each other, and each
//!   face's planes reach across the part: at a grid point of the air just beside a
//!   1.5-voxel wall, the far face's points say "two voxels inside" and the near face's
//!   "half a voxel outside", so the zero moves outward and the wall comes out too thick (on
//!   a cone-beam scan of a hollow aluminium sphere with a 1.5-voxel wall, the mesh's inner
//!   face sat 0.34 voxel inside the cavity where its edge-points sat 0.17 inside it). So
//!   the term of a point placed on a thin part's face (`OrientedPoint::slab`: the offset
//!   stage's thin shift) is weighted, beyond `w(r)`, by `s(v) = 1/(1 + v⁴/T⁴)` of its own
//!   value `v = φ_p(x)` (`T =` [`SLAB`]`·d`): a grid point hears a face whose surface
//!   passes near it, and hardly the part's other face `w` further on (`s = 0.06` at
//!   `v = 2T`). Each face's own points agree on `v`, so a plane's `f` is unchanged; `s` is
//!   even and smooth in `v`, so `∇f` stays continuous. These points keep
//!   `ε =` [`THIN_SMOOTHING`]`·d`: wider, the two faces blur into each other again. On the
//!   hollow sphere median vertex error 0.126 → 0.081 voxel (ISO50 0.057, whose wall is
//!   thinner than the area of the reconstructed wall says).
//!
//! Where a crossing's labels disagree with these functions (`a < 0` or `b < 0`), the
//! labels' own functions place it ([`ImplicitField::fallback`]).
//!
//! evaluated at the grid points of a brick, and the compound label `l(x) = argmax_j f_j(x)`
//! over the materials whose `f_j` is defined (some point of `P_j` within `R`).
//!
//! Distances are physical (`x = p_voxel · spacing`), so anisotropic grids get round
//! supports. The two sides `(p, +n)`, `(p, −n)` of an edge-point (consecutive ids at one
//! position) share one distance and weight per grid point.
//!
//! Two evaluations give the same bits:
//!
//! * [`evaluate`] scatters: each oriented point adds its weight to the grid points within
//!   `R`, into 8³ tiles allocated only where points are (OpenVDB's sparse leaves), so a
//!   brick costs memory near its interfaces only. For the labels of every grid point.
//! * [`LazyImplicit`] evaluates where asked: a batch of grid points by a scatter restricted
//!   to them ([`LazyImplicit::evaluate_at`]), single points by gathering the points within
//!   `R` (binned by voxel cell), cached. For the contouring, which needs `f` only at the
//!   ends of crossed grid edges.
//!
//! Either way every grid point's sums receive exactly the points within `R` of it, in
//! ascending `id` order, with the same products, so a grid point's `f_j` is bit-identical in
//! every brick and every pass that evaluates it. Gradients `∇f_j(x)` (anywhere) sum the
//! points cell by cell in a fixed spatial order, the same in both.

use crate::geom::{cross, dot, floor_i64, normalize};
use crate::grid::Extent;
use crate::stage::contour::ImplicitField;
use crate::stage::regions::UNDEFINED;

/// `R = SUPPORT · d` (METHOD.md: support `3d`).
pub const SUPPORT: f64 = 3.0;

/// Below this fraction of `d`, a point counts as lying on the grid point (`w` is singular
/// there): the distance is capped so sums stay finite.
const MIN_R_FRACTION: f64 = 1e-4;

const TILE: i64 = 8;
const TILE_LEN: usize = (TILE * TILE * TILE) as usize;

/// One member of an oriented point set `P_j`: an edge-point, a unit normal pointing into
/// material `material`, and a global id that fixes the summation order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedPoint {
    pub id: u64,
    /// Position in voxel units (voxel centres at integers).
    pub pos: [f64; 3],
    /// Unit normal into the material, in physical space.
    pub normal: [f64; 3],
    pub material: u8,
    /// Whether the point's term is slabbed (module docs, "Crossings"): a thin part's face.
    pub slab: bool,
}

#[derive(Clone, Debug)]
pub struct ImplicitParams {
    pub spacing: [f64; 3],
    pub n_materials: usize,
    /// The slab `T` of the points' terms, in `d` (module docs, "Crossings"); 0 for none.
    pub slab: f64,
    /// `ε` of the weight, in `d` (module docs), but for a thin part's face points
    /// ([`THIN_SMOOTHING`]).
    pub smoothing: f64,
    /// The data's blur σ (physical) whose curvature bias the points' terms correct
    /// (module docs, "Curvature"); 0 for none.
    pub blur: f64,
}

impl ImplicitParams {
    /// The grid interval `d`: the smallest spacing.
    pub fn d(&self) -> f64 {
        self.spacing.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    pub fn support(&self) -> f64 {
        SUPPORT * self.d()
    }

    /// `1/T⁴` of the slab weight (0 where there is no slab).
    fn slab_scale(&self) -> f64 {
        if self.slab > 0.0 {
            1.0 / (self.slab * self.d()).powi(4)
        } else {
            0.0
        }
    }

    /// Voxels along each axis within which a point can reach a grid point, or be the
    /// neighbour of a point that does (its curvature): the halo of oriented points a brick
    /// must be given around the grid points it evaluates.
    pub fn reach(&self) -> [u64; 3] {
        let r = self.support() + CURVATURE_REACH * self.d();
        std::array::from_fn(|a| (r / self.spacing[a]).ceil() as u64 + 1)
    }
}

/// `ε = SMOOTHING · d` of the weight (module docs).
pub const SMOOTHING: f64 = 0.5;
/// `ε` of the crossings' functions, in `d` (module docs, "Crossings").
pub const CROSSING_SMOOTHING: f64 = 1.5;
/// `ε` of a thin part's face points whatever the functions' (module docs, "Crossings").
pub const THIN_SMOOTHING: f64 = 0.5;

/// The weight `w(r)` and `w'(r)` (module docs).
#[inline]
fn weight(r: f64, big_r: f64, d: f64, eps: f64) -> (f64, f64) {
    if r >= big_r {
        return (0.0, 0.0);
    }
    let eps = eps * d;
    let r = r.max(MIN_R_FRACTION * d);
    let re = r + eps;
    let q = (big_r - r) / (big_r * re);
    (
        q * q,
        -2.0 * (big_r - r) * (big_r + eps) / (big_r * big_r * re * re * re),
    )
}

/// The slab `T` of a thin part's point's term, in `d` (module docs, "Crossings").
pub const SLAB: f64 = 1.0;

/// The slab weight `s(v) = 1/(1 + v⁴/T⁴)` of a term whose surface lies `v` from the grid
/// point, and `ds/dv`.
#[inline]
fn slab_weight(v: f64, inv_t4: f64) -> (f64, f64) {
    let v2 = v * v;
    let u = 1.0 / (1.0 + v2 * v2 * inv_t4);
    (u, -4.0 * v2 * v * inv_t4 * u * u)
}

/// Squared distances above `R²·FAR` are beyond the support whatever the rounding of the
/// square root, so the exact test `√s ≥ R` is only taken below.
const FAR: f64 = 1.0 + 1e-9;

/// `f_j(x)` and `∇f_j(x)` (per physical unit).
pub type ValueGradient = (f64, [f64; 3]);

/// One edge-point's members of the point sets: the points of consecutive ids at one
/// position (the two sides `(p, +n)`, `(p, −n)`), so distances and weights are computed
/// once for both. Each material still receives its points in ascending id order.
#[derive(Clone, Copy, Debug)]
struct Site {
    pos: [f64; 3],
    /// Id of the first member; the second, if any, is `id + 1`.
    id: u64,
    normal: [[f64; 3]; 2],
    material: [u8; 2],
    members: usize,
    /// [`OrientedPoint::slab`] of the site's points.
    slab: bool,
    /// The grid points the scatter reaches from this site, `[lo, hi)` per axis (the
    /// gather tests the same bounds, so both see exactly the same points).
    lo: [i64; 3],
    hi: [i64; 3],
    /// The voxel cell holding `pos` (`floor`), for binning.
    cell: [i64; 3],
    /// The shape operator `K` of member 0's side (`xx, yy, zz, xy, xz, yz`, per physical
    /// unit; [`shape_operators`]); member 1's is `−K`.
    shape: [f64; 6],
    /// Member 0's blur correction (module docs, "Curvature"): `σ²·H`, physical.
    shift: f64,
    /// Member 0's mean curvature `H = (κ₁ + κ₂)/2` (per physical unit), shrunk by its
    /// significance; 0 where the shape operator is.
    mean_curvature: f64,
}

/// `dᵀKd` for a symmetric `K` stored as `xx, yy, zz, xy, xz, yz`, and `K·d`.
#[inline]
fn quadratic(k: &[f64; 6], d: [f64; 3]) -> (f64, [f64; 3]) {
    let kd = [
        k[0] * d[0] + k[3] * d[1] + k[4] * d[2],
        k[3] * d[0] + k[1] * d[1] + k[5] * d[2],
        k[4] * d[0] + k[5] * d[1] + k[2] * d[2],
    ];
    (d[0] * kd[0] + d[1] * kd[1] + d[2] * kd[2], kd)
}

impl Site {
    /// `+1` for member 0 (whose normal [`Site::shape`] was fitted with), `−1` for member 1,
    /// whose normal is the opposite.
    #[inline]
    fn side(&self, k: usize) -> f64 {
        if k == 0 { 1.0 } else { -1.0 }
    }

    /// The site's terms at a grid point `d = x − pos` away (physical), squared distance
    /// `rr`: for each member of a material below `n`, `add(k, m, w·(n_k·d), w)` in f32, with
    /// the weight `w` of the partition of unity; nothing beyond the support `big_r`
    /// (`far2 = big_r²·FAR` is the cheap test first). The one place the scatter, the lazy
    /// scatter and the gather form their sums, so all three agree to the bit.
    #[inline]
    fn splat(
        &self,
        d: [f64; 3],
        rr: f64,
        (far2, big_r, grid_d, slab, smoothing): (f64, f64, f64, f64, f64),
        n: usize,
        mut add: impl FnMut(usize, usize, f32, f32),
    ) {
        if rr > far2 {
            return;
        }
        let r = rr.sqrt();
        if r >= big_r {
            return;
        }
        let eps = if self.slab { THIN_SMOOTHING } else { smoothing };
        let (w, _) = weight(r, big_r, grid_d, eps);
        let q = quadratic(&self.shape, d).0;
        let slab = if self.slab { slab } else { 0.0 };
        for k in 0..self.members {
            let m = self.material[k] as usize;
            if m >= n {
                continue;
            }
            let nk = self.normal[k];
            let val =
                nk[0] * d[0] + nk[1] * d[1] + nk[2] * d[2] + self.side(k) * (self.shift - 0.5 * q);
            let wk = w * slab_weight(val, slab).0;
            add(k, m, (wk * val) as f32, wk as f32);
        }
    }
}

/// The grid points `[x0, x1) ⊆ [lo, hi)` of a row that may lie within `R` of site `s`, where
/// `room = R² − dy² − dz²` (physical) is left for `dx²`: `[⌈pos − h⌉ − 1, ⌊pos + h⌋ + 2)`,
/// a point of slack for rounding, by truncation (`trunc v ≤ ⌈v⌉` and `trunc v ≥ ⌊v⌋` for
/// either sign; `floor` is a library call here). The exact test is the caller's.
#[inline]
fn row_span(s: &Site, lo: i64, hi: i64, room: f64, sp: f64) -> (i64, i64) {
    let h = room.max(0.0).sqrt() / sp;
    let x0 = ((s.pos[0] - h) as i64 - 1).max(lo);
    let x1 = ((s.pos[0] + h) as i64 + 2).min(hi);
    (x0, x1.max(x0))
}

/// A site's shape operator and mean curvature, fitted once for the whole job
/// ([`curvatures`]) and looked up by the id of its first member after.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curvature {
    /// [`Site::shape`]'s `xx, yy, zz, xy, xz, yz`.
    pub shape: [f64; 6],
    pub mean: f64,
}

/// The curvatures of the sites fitted before, by the id of a site's first member; `None`
/// fits them here.
pub type Known<'a> = Option<&'a (dyn Fn(u64) -> Option<Curvature> + Sync)>;

/// Sites of id-sorted points, with the shape operators of those whose support reaches the
/// cells of `extent` (the others only lend their normals to their neighbours'), or, with
/// `known`, every site's looked up.
fn sites_of(
    points: &[OrientedPoint],
    params: &ImplicitParams,
    extent: &Extent,
    known: Known,
) -> Vec<Site> {
    let mut out = bare_sites(points, params);
    match known {
        Some(k) => {
            for t in &mut out {
                if let Some(c) = k(t.id) {
                    t.shape = c.shape;
                    t.mean_curvature = c.mean;
                }
            }
        }
        None => {
            let needed = extent.pad_by([1; 3]);
            shape_operators(&mut out, params, |t| {
                !(0..3).any(|a| t.hi[a] <= needed.min[a] || t.lo[a] >= needed.max[a])
            });
        }
    }
    set_shifts(&mut out, params);
    out
}

/// The curvature of every site of id-sorted `points` whose cell lies in `core` (`points`
/// must hold every point with its voxel in `core.pad_by(`[`curvature_halo`]`)`), by the id
/// of its first member: a pure function of each site's neighbours, the same whichever brick
/// fits it.
pub fn curvatures(
    mut points: Vec<OrientedPoint>,
    params: &ImplicitParams,
    core: &Extent,
) -> Vec<(u64, Curvature)> {
    points.sort_by_key(|p| p.id);
    let mut sites = bare_sites(&points, params);
    drop(points);
    shape_operators(&mut sites, params, |t| core.contains(t.cell));
    sites
        .iter()
        .filter(|t| core.contains(t.cell))
        .map(|t| {
            (
                t.id,
                Curvature {
                    shape: t.shape,
                    mean: t.mean_curvature,
                },
            )
        })
        .collect()
}

/// How far (voxels, on each axis) beyond a core [`curvatures`] needs the points: a site's
/// neighbours lie within [`CURVATURE_REACH`]`·d` of it, and an edge-point's position within
/// 1.5 voxels of its voxel.
pub fn curvature_halo(params: &ImplicitParams) -> [u64; 3] {
    std::array::from_fn(|a| {
        ((CURVATURE_REACH * params.d()) / params.spacing[a] + 1.5).ceil() as u64 + 1
    })
}

/// The sites of id-sorted points, without their shape operators.
fn bare_sites(points: &[OrientedPoint], params: &ImplicitParams) -> Vec<Site> {
    let big_r = params.support();
    let sp = params.spacing;
    let mut out = Vec::with_capacity(points.len() / 2 + 1);
    let mut i = 0;
    while i < points.len() {
        let p = points[i];
        let pair = points
            .get(i + 1)
            .filter(|q| q.pos == p.pos && q.id == p.id + 1)
            .copied();
        i += if pair.is_some() { 2 } else { 1 };
        let q = pair.unwrap_or(p);
        out.push(Site {
            pos: p.pos,
            id: p.id,
            normal: [p.normal, q.normal],
            material: [p.material, q.material],
            members: 1 + pair.is_some() as usize,
            slab: p.slab,
            lo: std::array::from_fn(|a| -floor_i64(big_r / sp[a] - p.pos[a])),
            hi: std::array::from_fn(|a| floor_i64(p.pos[a] + big_r / sp[a]) + 1),
            cell: std::array::from_fn(|a| floor_i64(p.pos[a])),
            shape: [0.0; 6],
            shift: 0.0,
            mean_curvature: 0.0,
        });
    }
    out
}

/// Every site's blur correction [`Site::shift`] under `params.blur` (module docs,
/// "Curvature"): `σ²·H`, none without a blur.
fn set_shifts(sites: &mut [Site], params: &ImplicitParams) {
    let b2 = params.blur * params.blur;
    // The first-order bias holds while the radius of curvature is well above σ: at a
    // blur-rounded edge (radius ≈ σ) the shift stays under a quarter of σ.
    let kmax = (1.0 / (CURVATURE_MIN_RADIUS * params.d())).min(CURVATURE_BLUR_LIMIT / params.blur);
    for t in sites {
        // A thin part's faces are placed from its ridge, not from a step's maximum.
        t.shift = if params.blur > 0.0 && !t.slab {
            b2 * t.mean_curvature.clamp(-kmax, kmax)
        } else {
            0.0
        };
    }
}

/// Neighbours within this many `d` of a point give its shape operator.
pub const CURVATURE_REACH: f64 = 2.0;
/// ... those whose normal is within this cosine of its own (the same sheet: not the other
/// face of a thin part, nor the other face at a sharp edge).
pub const CURVATURE_COS: f64 = 0.3;
/// The radius of curvature (in `d`) below which a shape operator is clamped.
const CURVATURE_MIN_RADIUS: f64 = 1.0;
/// A shape operator explains at least `1 −` this share of the normals' turning.
pub const CURVATURE_MISFIT: f64 = 0.35;
/// `|H|·σ` at most in the blur correction (module docs, "Curvature").
const CURVATURE_BLUR_LIMIT: f64 = 0.25;
/// A shape operator needs at least this many neighbours.
const CURVATURE_MIN_NEIGHBOURS: usize = 5;

/// The shape operator `K` of every site's member-0 side (module docs, "Curvature"): the
/// symmetric `2 × 2` map `S` of the tangent plane with `Δn ≈ −S·Δp` over the neighbours of
/// the same materials and sheet within [`CURVATURE_REACH`]`·d`, weighted by
/// `(1 − r/reach)²`, least squares; `K = 0` where fewer than [`CURVATURE_MIN_NEIGHBOURS`]
/// or the fit is singular. A pure function of the sites within the reach, summed in the
/// bins' fixed spatial order, so every brick gets the same bits.
fn shape_operators(sites: &mut [Site], params: &ImplicitParams, wanted: impl Fn(&Site) -> bool) {
    if sites.is_empty() {
        return;
    }
    let sp = params.spacing;
    let reach = CURVATURE_REACH * params.d();
    let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
    for t in sites.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(t.cell[a]);
            hi[a] = hi[a].max(t.cell[a] + 1);
        }
    }
    let bins = Bins::new(sites, Extent::new(lo, hi));
    let pad: [f64; 3] = std::array::from_fn(|a| reach / sp[a]);
    for t in sites.iter_mut() {
        if !wanted(t) {
            continue;
        }
        let n = t.normal[0];
        // A tangent basis fixed by `n` alone.
        let helper = if n[0].abs() < 0.6 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let e1 = normalize(cross(n, helper));
        let e2 = cross(n, e1);
        let (mut ata, mut atb, mut count) = ([[0.0f64; 3]; 3], [0.0f64; 3], 0usize);
        let (mut btb, mut wsum) = (0.0f64, 0.0f64);
        // The mean curvature alone, `Δn ≈ −H·Δp` in the tangent plane: one coefficient.
        let (mut hn, mut hd, mut nn) = (0.0f64, 0.0f64, 0.0f64);
        let box_ = Extent::new(
            std::array::from_fn(|a| floor_i64(t.pos[a] - pad[a])),
            std::array::from_fn(|a| floor_i64(t.pos[a] + pad[a]) + 1),
        );
        bins.visit_ball(&box_, t.pos, sp, reach, |u| {
            if u.id == t.id || u.material != t.material || u.members != t.members {
                return;
            }
            let m = u.normal[0];
            if n[0] * m[0] + n[1] * m[1] + n[2] * m[2] < CURVATURE_COS {
                return;
            }
            let dp: [f64; 3] = std::array::from_fn(|a| (u.pos[a] - t.pos[a]) * sp[a]);
            let r = (dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]).sqrt();
            if r >= reach || r == 0.0 {
                return;
            }
            let w = (1.0 - r / reach).powi(2);
            let dn: [f64; 3] = std::array::from_fn(|a| m[a] - n[a]);
            let (p1, p2) = (dot(dp, e1), dot(dp, e2));
            let (n1, n2) = (dot(dn, e1), dot(dn, e2));
            hn += w * (n1 * p1 + n2 * p2);
            hd += w * (p1 * p1 + p2 * p2);
            nn += w * (n1 * n1 + n2 * n2);
            // Rows (p1, p2, 0)·(a, b, c) = −n1 and (0, p1, p2)·(a, b, c) = −n2.
            for (row, rhs) in [([p1, p2, 0.0], -n1), ([0.0, p1, p2], -n2)] {
                for i in 0..3 {
                    for j in 0..3 {
                        ata[i][j] += w * row[i] * row[j];
                    }
                    atb[i] += w * row[i] * rhs;
                }
                btb += w * rhs * rhs;
                wsum += w;
            }
            count += 1;
        });
        if count < CURVATURE_MIN_NEIGHBOURS {
            continue;
        }
        let m = nalgebra::Matrix3::from_fn(|i, j| ata[i][j]);
        let Some(inv) = m.try_inverse() else { continue };
        let rhs = nalgebra::Vector3::new(atb[0], atb[1], atb[2]);
        let mut x = inv * rhs;
        if !x.iter().all(|v| v.is_finite()) {
            continue;
        }
        // Each coefficient shrunk by its own significance, `max(0, 1 − se²/x²)`: on a flat
        // surface the fit is the normals' noise, and noise taken for curvature would move
        // the surface.
        let rows = 2 * count;
        let rss = (btb - x.dot(&rhs)).max(0.0);
        // Normals that turn every way (noise, streaks, junctions) have no curvature.
        if rss > CURVATURE_MISFIT * btb {
            continue;
        }
        let var = rss / wsum * rows as f64 / (rows - 3) as f64;
        if hd > 0.0 {
            // H shrunk by its significance as the coefficients below are (one coefficient
            // over the same rows).
            let h = -hn / hd;
            let res = (nn - h * h * hd).max(0.0);
            let se2 = res / wsum * rows as f64 / (rows - 1) as f64 / hd;
            t.mean_curvature = h * (1.0 - se2 / (h * h)).max(0.0);
        }
        for i in 0..3 {
            let se2 = var * inv[(i, i)];
            x[i] *= (1.0 - se2 / (x[i] * x[i])).max(0.0);
        }
        // Principal curvatures at most `1/(CURVATURE_MIN_RADIUS·d)`: the quadric stands for
        // the surface only within its radius of the point, and a blur-rounded sharp edge
        // would otherwise bend its neighbours' planes across the faces.
        let (mut a, mut b, mut c) = (x[0], x[1], x[2]);
        let kmax = 1.0 / (CURVATURE_MIN_RADIUS * params.d());
        let (mean, diff) = (0.5 * (a + c), (0.25 * (a - c) * (a - c) + b * b).sqrt());
        let (k1, k2) = (mean + diff, mean - diff);
        let scale = |k: f64| if k.abs() > kmax { kmax / k.abs() } else { 1.0 };
        let (s1, s2) = (scale(k1), scale(k2));
        if s1 < 1.0 || s2 < 1.0 {
            // S = k1·u uᵀ + k2·v vᵀ with the eigenvectors u ⟂ v, clamped.
            let theta = 0.5 * (2.0 * b).atan2(a - c);
            let (cs, sn) = (theta.cos(), theta.sin());
            let (k1, k2) = (k1 * s1, k2 * s2);
            a = k1 * cs * cs + k2 * sn * sn;
            c = k1 * sn * sn + k2 * cs * cs;
            b = (k1 - k2) * cs * sn;
        }
        // K = a·e1e1ᵀ + b·(e1e2ᵀ + e2e1ᵀ) + c·e2e2ᵀ.
        let k = |i: usize, j: usize| {
            a * e1[i] * e1[j] + b * (e1[i] * e2[j] + e2[i] * e1[j]) + c * e2[i] * e2[j]
        };
        t.shape = [k(0, 0), k(1, 1), k(2, 2), k(0, 1), k(0, 2), k(1, 2)];
    }
}

/// Sites binned by voxel cell: sorted by cell (x fastest) and id within a cell, with the
/// first site of every row of cells, so a ball is visited row by row without hashing.
#[derive(Clone)]
struct Bins {
    region: Extent,
    /// `row_start[r]..row_start[r + 1]`: the sites of row `r = y + ny·z` of the region.
    row_start: Vec<u32>,
    sites: Vec<Site>,
}

impl Bins {
    /// Sites whose cell lies outside `region` are dropped.
    fn new(sites: &[Site], region: Extent) -> Bins {
        let s = region.shape();
        let rows = (s[1] * s[2]) as usize;
        let mut keyed: Vec<(u64, u32)> = sites
            .iter()
            .enumerate()
            .filter(|(_, t)| region.contains(t.cell))
            .map(|(i, t)| (region.offset_of(t.cell) as u64, i as u32))
            .collect();
        // Equal cells keep ascending id (sites come in id order).
        keyed.sort_unstable();
        let mut row_start = vec![0u32; rows + 1];
        for (k, _) in &keyed {
            row_start[(k / s[0]) as usize + 1] += 1;
        }
        for r in 0..rows {
            row_start[r + 1] += row_start[r];
        }
        Bins {
            region,
            row_start,
            sites: keyed.into_iter().map(|k| sites[k.1 as usize]).collect(),
        }
    }

    /// Sites in the voxel cells of `box_` that may lie within `radius` (physical) of `c`
    /// (rows of cells wholly farther are skipped), cell by cell (z, y, x order), in
    /// ascending id order within each cell.
    #[inline]
    fn visit_ball(
        &self,
        box_: &Extent,
        c: [f64; 3],
        sp: [f64; 3],
        radius: f64,
        mut f: impl FnMut(&Site),
    ) {
        let b = box_.intersect(&self.region);
        if b.is_empty() {
            return;
        }
        let ny = self.region.shape()[1] as i64;
        // Distance from c to the cell interval [k, k + 1) along an axis, physical.
        let gap =
            |k: i64, a: usize| ((k as f64 - c[a]).max(c[a] - (k + 1) as f64)).max(0.0) * sp[a];
        for z in b.min[2]..b.max[2] {
            let gz = gap(z, 2);
            for y in b.min[1]..b.max[1] {
                let gy = gap(y, 1);
                if gy * gy + gz * gz >= radius * radius {
                    continue;
                }
                let r = ((y - self.region.min[1]) + ny * (z - self.region.min[2])) as usize;
                let row = &self.sites[self.row_start[r] as usize..self.row_start[r + 1] as usize];
                let first = row.partition_point(|t| t.cell[0] < b.min[0]);
                for t in &row[first..] {
                    if t.cell[0] >= b.max[0] {
                        break;
                    }
                    f(t);
                }
            }
        }
    }

    /// `f_j` and `∇f_j` of every material at `x` (voxel units) into `out[j]`: the
    /// quotient rule on the two sums, each material's sums in visit order.
    fn values_and_gradients(
        &self,
        x: [f64; 3],
        params: &ImplicitParams,
        acc: &mut Vec<[f64; 8]>,
        out: &mut Vec<Option<ValueGradient>>,
    ) {
        let d = params.d();
        let big_r = params.support();
        let sp = params.spacing;
        let n = params.n_materials;
        let reach: [f64; 3] = std::array::from_fn(|a| big_r / sp[a]);
        let box_ = Extent::new(
            std::array::from_fn(|a| floor_i64(x[a] - reach[a])),
            std::array::from_fn(|a| floor_i64(x[a] + reach[a]) + 1),
        );
        let far2 = big_r * big_r * FAR;
        // Per material: num, den, gnum[3], gden[3].
        acc.clear();
        acc.resize(n, [0.0; 8]);
        self.visit_ball(&box_, x, sp, big_r, |p| {
            let dv: [f64; 3] = std::array::from_fn(|a| (x[a] - p.pos[a]) * sp[a]);
            let r2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
            if r2 > far2 {
                return;
            }
            let r = r2.sqrt();
            if r >= big_r {
                return;
            }
            let eps = if p.slab {
                THIN_SMOOTHING
            } else {
                params.smoothing
            };
            let (w, dw) = weight(r, big_r, d, eps);
            let rr = r.max(MIN_R_FRACTION * d);
            let dr: [f64; 3] = std::array::from_fn(|a| dv[a] / rr);
            let (q, kd) = quadratic(&p.shape, dv);
            let slab = if p.slab { params.slab_scale() } else { 0.0 };
            for k in 0..p.members {
                let m = p.material[k] as usize;
                if m >= n {
                    continue;
                }
                let nk = p.normal[k];
                let side = p.side(k);
                let val =
                    nk[0] * dv[0] + nk[1] * dv[1] + nk[2] * dv[2] + side * (p.shift - 0.5 * q);
                let (sv, dsv) = slab_weight(val, slab);
                let wk = w * sv;
                let s = &mut acc[m];
                s[0] += wk * val;
                s[1] += wk;
                for a in 0..3 {
                    let dval = nk[a] - side * kd[a];
                    let dwk = dw * dr[a] * sv + w * dsv * dval;
                    s[2 + a] += dwk * val + wk * dval;
                    s[5 + a] += dwk;
                }
            }
        });
        out.clear();
        out.extend(acc.iter().map(|s| {
            let (num, den) = (s[0], s[1]);
            (den > 0.0).then(|| {
                (
                    num / den,
                    std::array::from_fn(|a| (s[2 + a] * den - num * s[5 + a]) / (den * den)),
                )
            })
        }));
    }

    /// The f32 sums `(num, den)` of every material at grid point `p`, exactly as
    /// [`evaluate`] scatters them: the same sites (same bounds and distance tests), the
    /// same products, added in ascending id order. `buf` is scratch.
    fn sums_at(
        &self,
        p: [i64; 3],
        params: &ImplicitParams,
        buf: &mut Vec<(u64, u8, f32, f32)>,
        out: &mut [(f32, f32)],
    ) {
        let d = params.d();
        let big_r = params.support();
        let r2 = big_r * big_r;
        let sp = params.spacing;
        let n = params.n_materials;
        let x = p.map(|v| v as f64);
        // One cell more on each side and a slightly larger radius than the scatter's
        // reach: the bounds tests below decide, the box only has to hold every candidate.
        let box_ = Extent::new(
            std::array::from_fn(|a| floor_i64(x[a] - big_r / sp[a]) - 1),
            std::array::from_fn(|a| floor_i64(x[a] + big_r / sp[a]) + 2),
        );
        let far2 = r2 * FAR;
        let slab = params.slab_scale();
        let smoothing = params.smoothing;
        buf.clear();
        // Rows of cells at least R away hold no site within R (the distances computed from
        // the sites are no smaller than the gaps computed from the cells).
        self.visit_ball(&box_, x, sp, big_r, |s| {
            if (0..3).any(|a| p[a] < s.lo[a] || p[a] >= s.hi[a]) {
                return;
            }
            let dz = (x[2] - s.pos[2]) * sp[2];
            let dy = (x[1] - s.pos[1]) * sp[1];
            if dy * dy + dz * dz >= r2 {
                return;
            }
            let dx = (x[0] - s.pos[0]) * sp[0];
            let rr = dx * dx + dy * dy + dz * dz;
            s.splat(
                [dx, dy, dz],
                rr,
                (far2, big_r, d, slab, smoothing),
                n,
                |k, m, num, den| buf.push((s.id + k as u64, m as u8, num, den)),
            );
        });
        // Cells are visited in space order; the sums need id order.
        buf.sort_unstable_by_key(|c| c.0);
        out.fill((0.0, 0.0));
        for &(_, m, num, den) in buf.iter() {
            let o = &mut out[m as usize];
            o.0 += num;
            o.1 += den;
        }
    }
}

/// The region a brick's gradient queries can reach: every cell within `R` of `extent`.
fn bins_region(extent: &Extent, params: &ImplicitParams) -> Extent {
    let big_r = params.support();
    extent.pad_by(std::array::from_fn(|a| {
        (big_r / params.spacing[a]).ceil() as u64 + 1
    }))
}

const NO_TILE: u32 = u32::MAX;

/// `f_j` for every material at the grid points of an extent, stored sparsely.
pub struct ImplicitBrick {
    extent: Extent,
    n: usize,
    tiles_shape: [i64; 3],
    /// Per tile: [`NO_TILE`] where no point reaches, else its place in `pool`.
    tile_at: Vec<u32>,
    /// Tiles of `[material][point][num, den]`.
    pool: Vec<f32>,
    sites: Vec<Site>,
    /// Built on the first gradient query.
    bins: std::sync::OnceLock<Bins>,
    params: ImplicitParams,
}

/// Evaluates every `f_j` at the grid points of `extent`. `points` must hold every oriented
/// point within `R` of those grid points (those with voxels in `extent.pad_by(reach)`);
/// others are ignored.
pub fn evaluate(
    points: Vec<OrientedPoint>,
    extent: &Extent,
    params: &ImplicitParams,
) -> ImplicitBrick {
    evaluate_known(points, extent, params, None)
}

/// [`evaluate`] with the sites' curvatures fitted before ([`curvatures`]).
pub fn evaluate_known(
    mut points: Vec<OrientedPoint>,
    extent: &Extent,
    params: &ImplicitParams,
    known: Known,
) -> ImplicitBrick {
    points.sort_by_key(|p| p.id);
    let sites = sites_of(&points, params, extent, known);
    drop(points);
    let n = params.n_materials;
    let d = params.d();
    let big_r = params.support();
    let r2 = big_r * big_r;
    let sp = params.spacing;
    let ts: [i64; 3] = std::array::from_fn(|a| (extent.shape()[a] as i64 + TILE - 1) / TILE);
    let mut tile_at = vec![NO_TILE; (ts[0] * ts[1] * ts[2]) as usize];
    let stride = n * TILE_LEN * 2;
    let mut pool: Vec<f32> = Vec::new();
    let far2 = r2 * FAR;
    let slab = params.slab_scale();
    let smoothing = params.smoothing;
    // Sites in ascending id: each grid point's sums receive their points in id order.
    for s in &sites {
        if s.material[..s.members].iter().all(|&m| m as usize >= n) {
            continue;
        }
        let lo: [i64; 3] = std::array::from_fn(|a| s.lo[a].max(extent.min[a]));
        let hi: [i64; 3] = std::array::from_fn(|a| s.hi[a].min(extent.max[a]));
        for z in lo[2]..hi[2] {
            let dz = (z as f64 - s.pos[2]) * sp[2];
            let lz = z - extent.min[2];
            for y in lo[1]..hi[1] {
                let dy = (y as f64 - s.pos[1]) * sp[1];
                if dy * dy + dz * dz >= r2 {
                    continue;
                }
                let ly = y - extent.min[1];
                let trow = ts[0] * ((ly / TILE) + ts[1] * (lz / TILE));
                let orow = TILE * ((ly % TILE) + TILE * (lz % TILE));
                let (x0, x1) = row_span(s, lo[0], hi[0], r2 - (dy * dy + dz * dz), sp[0]);
                for x in x0..x1 {
                    let dx = (x as f64 - s.pos[0]) * sp[0];
                    let rr = dx * dx + dy * dy + dz * dz;
                    let lx = x - extent.min[0];
                    let t = (trow + lx / TILE) as usize;
                    let cell = 2 * (orow + lx % TILE) as usize;
                    s.splat(
                        [dx, dy, dz],
                        rr,
                        (far2, big_r, d, slab, smoothing),
                        n,
                        |_, m, num, den| {
                            // A tile's sums are made when a site first reaches it.
                            if tile_at[t] == NO_TILE {
                                tile_at[t] = (pool.len() / stride) as u32;
                                pool.resize(pool.len() + stride, 0.0);
                            }
                            let i = tile_at[t] as usize * stride + cell + 2 * m * TILE_LEN;
                            pool[i] += num;
                            pool[i + 1] += den;
                        },
                    );
                }
            }
        }
    }
    ImplicitBrick {
        extent: *extent,
        n,
        tiles_shape: ts,
        tile_at,
        pool,
        sites,
        bins: std::sync::OnceLock::new(),
        params: params.clone(),
    }
}

impl ImplicitBrick {
    /// The tile holding grid point `p` and `p`'s offset in it.
    #[inline]
    fn tile_of(&self, p: [i64; 3]) -> Option<(&[f32], usize)> {
        if !self.extent.contains(p) {
            return None;
        }
        let l: [i64; 3] = std::array::from_fn(|a| p[a] - self.extent.min[a]);
        let t = (l[0] / TILE
            + self.tiles_shape[0] * (l[1] / TILE + self.tiles_shape[1] * (l[2] / TILE)))
            as usize;
        let at = self.tile_at[t];
        if at == NO_TILE {
            return None;
        }
        let stride = self.n * TILE_LEN * 2;
        let tile = &self.pool[at as usize * stride..(at as usize + 1) * stride];
        let o = ((l[0] % TILE) + TILE * ((l[1] % TILE) + TILE * (l[2] % TILE))) as usize;
        Some((tile, o))
    }

    #[inline]
    fn sums(&self, m: usize, p: [i64; 3]) -> Option<(f32, f32)> {
        if m >= self.n {
            return None;
        }
        let (tile, o) = self.tile_of(p)?;
        let k = 2 * (m * TILE_LEN + o);
        (tile[k + 1] > 0.0).then(|| (tile[k], tile[k + 1]))
    }

    /// `f_j` at grid point `p` (physical units), `None` where undefined or outside the extent.
    pub fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        self.sums(j as usize, p).map(|(num, den)| num / den)
    }

    /// `l(p) = argmax_j f_j(p)` over the defined `f_j` (ties: the lower material).
    pub fn label(&self, p: [i64; 3]) -> Option<u8> {
        let (tile, o) = self.tile_of(p)?;
        argmax(tile, o, self.n)
    }

    /// [`Self::label`] of every grid point of the extent (x fastest), [`UNDEFINED`] where
    /// no `f_j` is defined; tiles no point reaches are skipped whole.
    pub fn labels(&self) -> Vec<u8> {
        let s = self.extent.shape().map(|v| v as i64);
        let mut out = vec![UNDEFINED; (s[0] * s[1] * s[2]) as usize];
        let ts = self.tiles_shape;
        let stride = self.n * TILE_LEN * 2;
        for tz in 0..ts[2] {
            for ty in 0..ts[1] {
                for tx in 0..ts[0] {
                    let at = self.tile_at[(tx + ts[0] * (ty + ts[1] * tz)) as usize];
                    if at == NO_TILE {
                        continue;
                    }
                    let tile = &self.pool[at as usize * stride..(at as usize + 1) * stride];
                    let (x0, y0, z0) = (tx * TILE, ty * TILE, tz * TILE);
                    for z in z0..(z0 + TILE).min(s[2]) {
                        for y in y0..(y0 + TILE).min(s[1]) {
                            let row = (s[0] * (y + s[1] * z)) as usize;
                            let orow = (TILE * ((y - y0) + TILE * (z - z0))) as usize;
                            for x in x0..(x0 + TILE).min(s[0]) {
                                if let Some(l) = argmax(tile, orow + (x - x0) as usize, self.n) {
                                    out[row + x as usize] = l;
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }

    /// `f_j` and `∇f_j` (per physical unit) at any point `x` in voxel units, from the points
    /// themselves (the quotient rule on the two sums).
    pub fn value_and_gradient(&self, j: u8, x: [f64; 3]) -> Option<(f64, [f64; 3])> {
        let mut all = Vec::new();
        self.values_and_gradients(x, &mut all);
        all.get(j as usize).copied().flatten()
    }

    /// [`Self::value_and_gradient`] of every material at once (one visit of the points),
    /// into `out[j]`. Each material's sums see its points in the same order as one at a time.
    pub fn values_and_gradients(&self, x: [f64; 3], out: &mut Vec<Option<ValueGradient>>) {
        let bins = self
            .bins
            .get_or_init(|| Bins::new(&self.sites, bins_region(&self.extent, &self.params)));
        bins.values_and_gradients(x, &self.params, &mut Vec::new(), out);
    }
}

/// The label of tile offset `o`: argmax over the defined materials, ties to the lower.
#[inline]
fn argmax(tile: &[f32], o: usize, n: usize) -> Option<u8> {
    let mut best: Option<(u8, f32)> = None;
    for j in 0..n {
        let k = 2 * (j * TILE_LEN + o);
        if tile[k + 1] > 0.0 {
            let v = tile[k] / tile[k + 1];
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((j as u8, v));
            }
        }
    }
    best.map(|b| b.0)
}

/// The set bits of `[x0, x1)` in a row bitset, ascending.
struct Bits<'a> {
    row: &'a [u64],
    word: usize,
    cur: u64,
    end: i64,
}

impl Bits<'_> {
    #[inline]
    fn next(&mut self) -> Option<i64> {
        loop {
            if self.cur != 0 {
                let b = self.cur.trailing_zeros() as i64;
                self.cur &= self.cur - 1;
                let x = self.word as i64 * 64 + b;
                return (x < self.end).then_some(x);
            }
            self.word += 1;
            if self.word >= self.row.len() || self.word as i64 * 64 >= self.end {
                return None;
            }
            self.cur = self.row[self.word];
        }
    }
}

#[inline]
fn bits_in(row: &[u64], x0: i64, x1: i64) -> Bits<'_> {
    if x1 <= x0 {
        return Bits {
            row,
            word: row.len(),
            cur: 0,
            end: x1,
        };
    }
    let word = (x0 / 64) as usize;
    Bits {
        row,
        word,
        cur: row[word] & (!0u64 << (x0 % 64)),
        end: x1,
    }
}

/// Edge of the cache tiles of [`LazyImplicit`] (4³ points: a surface touches few).
const LAZY_TILE: i64 = 4;
const LAZY_TILE_LEN: usize = (LAZY_TILE * LAZY_TILE * LAZY_TILE) as usize;
/// Cache marks (f32 bit patterns no quotient of the sums produces: NaN payloads).
const NOT_COMPUTED: u32 = 0x7fc0_dead;
const NOT_DEFINED: u32 = 0x7fc0_beef;
const PENDING: u32 = 0x7fc0_f00d;

/// `f_j` evaluated lazily: at a grid point only when asked (by gathering the points within
/// `R` of it; all materials at once, cached), and `∇f_j` at any point. Values are
/// bit-identical to [`evaluate`]'s at the same grid point, and gradients to
/// [`ImplicitBrick::values_and_gradients`], so a brick may take its labels from one pass and
/// its crossings from another. Contouring needs `f` only at the ends of crossed edges, a
/// small part of a brick's grid points.
pub struct LazyImplicit {
    extent: Extent,
    params: ImplicitParams,
    bins: Bins,
    /// `bins.sites` in ascending id order (positions in `bins.sites`).
    by_id: Vec<u32>,
    cache: std::cell::RefCell<LazyCache>,
}

struct LazyCache {
    tiles_shape: [i64; 3],
    tile_at: Vec<u32>,
    /// Per tile: `[point][material]` as f32 bits, or the marks.
    pool: Vec<u32>,
    buf: Vec<(u64, u8, f32, f32)>,
    sums: Vec<(f32, f32)>,
    acc: Vec<[f64; 8]>,
    /// Per pool slot, the `(num, den)` of a batch being scattered.
    batch: Vec<(f32, f32)>,
    pending: Vec<usize>,
    bits: Vec<u64>,
    last_at: Option<[u64; 3]>,
    last: Vec<Option<ValueGradient>>,
    gathered: u64,
    scattered: u64,
}

impl LazyCache {
    /// The pool slot of grid point `l` (extent-relative), its tile allocated if need be.
    #[inline]
    fn slot(&mut self, l: [i64; 3], n: usize) -> usize {
        let ts = self.tiles_shape;
        let t =
            (l[0] / LAZY_TILE + ts[0] * (l[1] / LAZY_TILE + ts[1] * (l[2] / LAZY_TILE))) as usize;
        let stride = n * LAZY_TILE_LEN;
        if self.tile_at[t] == NO_TILE {
            self.tile_at[t] = (self.pool.len() / stride) as u32;
            self.pool.resize(self.pool.len() + stride, NOT_COMPUTED);
        }
        let o = ((l[0] % LAZY_TILE)
            + LAZY_TILE * ((l[1] % LAZY_TILE) + LAZY_TILE * (l[2] % LAZY_TILE)))
            as usize;
        self.tile_at[t] as usize * stride + o * n
    }
}

impl LazyImplicit {
    /// `points` must hold every oriented point within `R` of the grid points of `extent`
    /// (those with voxels in `extent.pad_by(reach)`), as for [`evaluate`]; values are
    /// given at the grid points of `extent` (`None` outside), gradients anywhere within
    /// `extent`'s cells.
    pub fn new(points: Vec<OrientedPoint>, extent: &Extent, params: &ImplicitParams) -> Self {
        Self::new_known(points, extent, params, None)
    }

    /// [`Self::new`] with the sites' curvatures fitted before ([`curvatures`]).
    pub fn new_known(
        mut points: Vec<OrientedPoint>,
        extent: &Extent,
        params: &ImplicitParams,
        known: Known,
    ) -> Self {
        points.sort_by_key(|p| p.id);
        let sites = sites_of(&points, params, extent, known);
        drop(points);
        let bins = Bins::new(&sites, bins_region(extent, params));
        let mut by_id: Vec<u32> = (0..bins.sites.len() as u32).collect();
        by_id.sort_unstable_by_key(|&i| bins.sites[i as usize].id);
        Self::of_bins(bins, by_id, extent, params)
    }

    /// The same points under other weights (`params` differing in `slab`, `smoothing` and
    /// `blur` only), without fitting their curvatures again.
    pub fn sibling(&self, params: &ImplicitParams) -> Self {
        debug_assert_eq!(
            (self.params.spacing, self.params.n_materials),
            (params.spacing, params.n_materials)
        );
        let mut bins = self.bins.clone();
        set_shifts(&mut bins.sites, params);
        Self::of_bins(bins, self.by_id.clone(), &self.extent, params)
    }

    fn of_bins(bins: Bins, by_id: Vec<u32>, extent: &Extent, params: &ImplicitParams) -> Self {
        let ts: [i64; 3] =
            std::array::from_fn(|a| (extent.shape()[a] as i64 + LAZY_TILE - 1) / LAZY_TILE);
        LazyImplicit {
            extent: *extent,
            params: params.clone(),
            bins,
            by_id,
            cache: std::cell::RefCell::new(LazyCache {
                tiles_shape: ts,
                tile_at: vec![NO_TILE; (ts[0] * ts[1] * ts[2]) as usize],
                pool: Vec::new(),
                buf: Vec::new(),
                sums: vec![(0.0, 0.0); params.n_materials],
                acc: Vec::new(),
                batch: Vec::new(),
                pending: Vec::new(),
                bits: Vec::new(),
                last_at: None,
                last: Vec::new(),
                gathered: 0,
                scattered: 0,
            }),
        }
    }

    /// `f_j` at grid point `p` (physical units), `None` where undefined or outside the extent.
    pub fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        let n = self.params.n_materials;
        if j as usize >= n || !self.extent.contains(p) {
            return None;
        }
        let mut guard = self.cache.borrow_mut();
        let c = &mut *guard;
        let l: [i64; 3] = std::array::from_fn(|a| p[a] - self.extent.min[a]);
        let slot = c.slot(l, n);
        if c.pool[slot] == NOT_COMPUTED {
            self.bins.sums_at(p, &self.params, &mut c.buf, &mut c.sums);
            for (m, &(num, den)) in c.sums.iter().enumerate() {
                c.pool[slot + m] = if den > 0.0 {
                    (num / den).to_bits()
                } else {
                    NOT_DEFINED
                };
            }
            c.gathered += 1;
        }
        let v = c.pool[slot + j as usize];
        (v != NOT_DEFINED).then(|| f32::from_bits(v))
    }

    /// Evaluates `f` at the grid points given (those of the extent not yet evaluated) in one
    /// scatter of the sites in ascending id order over just those points — the sums of
    /// [`evaluate`], without its work at every other grid point.
    pub fn evaluate_at(&self, points: &[[i64; 3]]) {
        let n = self.params.n_materials;
        if n == 0 {
            return;
        }
        let mut guard = self.cache.borrow_mut();
        let c = &mut *guard;
        c.pending.clear();
        for p in points {
            if !self.extent.contains(*p) {
                continue;
            }
            let l: [i64; 3] = std::array::from_fn(|a| p[a] - self.extent.min[a]);
            let slot = c.slot(l, n);
            if c.pool[slot] == NOT_COMPUTED {
                c.pool[slot] = PENDING;
                c.pending.push(slot);
            }
        }
        if c.pending.is_empty() {
            return;
        }
        // Per row of the extent, a bit per pending point: rows without any are skipped.
        let es = self.extent.shape().map(|v| v as usize);
        let words = es[0].div_ceil(64);
        c.bits.clear();
        c.bits.resize(words * es[1] * es[2], 0);
        for p in points {
            if !self.extent.contains(*p) {
                continue;
            }
            let l: [usize; 3] = std::array::from_fn(|a| (p[a] - self.extent.min[a]) as usize);
            c.bits[words * (l[1] + es[1] * l[2]) + l[0] / 64] |= 1 << (l[0] % 64);
        }
        c.batch.clear();
        c.batch.resize(c.pool.len(), (0.0, 0.0));
        let d = self.params.d();
        let big_r = self.params.support();
        let r2 = big_r * big_r;
        let sp = self.params.spacing;
        let e = self.extent;
        let far2 = r2 * FAR;
        let slab = self.params.slab_scale();
        let smoothing = self.params.smoothing;
        let ts = c.tiles_shape;
        let stride = n * LAZY_TILE_LEN;
        for &i in &self.by_id {
            let s = &self.bins.sites[i as usize];
            let lo: [i64; 3] = std::array::from_fn(|a| s.lo[a].max(e.min[a]));
            let hi: [i64; 3] = std::array::from_fn(|a| s.hi[a].min(e.max[a]));
            for z in lo[2]..hi[2] {
                let dz = (z as f64 - s.pos[2]) * sp[2];
                let lz = z - e.min[2];
                for y in lo[1]..hi[1] {
                    let dy = (y as f64 - s.pos[1]) * sp[1];
                    if dy * dy + dz * dz >= r2 {
                        continue;
                    }
                    let ly = y - e.min[1];
                    let row = &c.bits[words * (ly + es[1] as i64 * lz) as usize..][..words];
                    let mut mask = bits_in(row, lo[0] - e.min[0], hi[0] - e.min[0]);
                    let trow = ts[0] * (ly / LAZY_TILE + ts[1] * (lz / LAZY_TILE));
                    let orow = LAZY_TILE * ((ly % LAZY_TILE) + LAZY_TILE * (lz % LAZY_TILE));
                    while let Some(lx) = mask.next() {
                        let x = lx + e.min[0];
                        let at = c.tile_at[(trow + lx / LAZY_TILE) as usize];
                        let slot = at as usize * stride + (orow + lx % LAZY_TILE) as usize * n;
                        debug_assert_eq!(c.pool[slot], PENDING);
                        let dx = (x as f64 - s.pos[0]) * sp[0];
                        let rr = dx * dx + dy * dy + dz * dz;
                        let batch = &mut c.batch;
                        s.splat(
                            [dx, dy, dz],
                            rr,
                            (far2, big_r, d, slab, smoothing),
                            n,
                            |_, m, num, den| {
                                let b = &mut batch[slot + m];
                                b.0 += num;
                                b.1 += den;
                            },
                        );
                    }
                }
            }
        }
        for &slot in &c.pending {
            for m in 0..n {
                let (num, den) = c.batch[slot + m];
                c.pool[slot + m] = if den > 0.0 {
                    (num / den).to_bits()
                } else {
                    NOT_DEFINED
                };
            }
        }
        c.scattered += c.pending.len() as u64;
    }

    /// `f_j` and `∇f_j` (per physical unit) of every material at `x` (voxel units), into
    /// `out[j]`; bit-identical to [`ImplicitBrick::values_and_gradients`].
    pub fn values_and_gradients(&self, x: [f64; 3], out: &mut Vec<Option<ValueGradient>>) {
        let mut c = self.cache.borrow_mut();
        self.bins
            .values_and_gradients(x, &self.params, &mut c.acc, out);
    }

    /// Grid points evaluated so far: `(by the scatter of evaluate_at, one by one)`.
    pub fn evaluated(&self) -> (u64, u64) {
        let c = self.cache.borrow();
        (c.scattered, c.gathered)
    }
}

impl ImplicitField for LazyImplicit {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        LazyImplicit::value(self, j, p)
    }

    fn prepare(&self, points: &[[i64; 3]]) {
        self.evaluate_at(points);
    }

    /// Per voxel (the physical gradient times the spacing). The contouring asks for `∇f_j1`
    /// and `∇f_j2` at each crossing in turn: the last point's gradients are kept.
    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        let key = x.map(f64::to_bits);
        let mut guard = self.cache.borrow_mut();
        let c = &mut *guard;
        if c.last_at != Some(key) {
            c.last_at = Some(key);
            self.bins
                .values_and_gradients(x, &self.params, &mut c.acc, &mut c.last);
        }
        let sp = self.params.spacing;
        c.last
            .get(j as usize)
            .copied()
            .flatten()
            .map(|(_, g)| std::array::from_fn(|a| g[a] * sp[a]))
    }
}

/// The contouring's field (module docs, "Crossings"): the crossings' `f_j` for the
/// crossings and their normals, and where they disagree with the labels, the labels' `f_j`.
pub struct CrossingField {
    crossings: LazyImplicit,
    labels: LazyImplicit,
}

impl CrossingField {
    /// The crossings' functions under `params`, the labels' under `labels` (the same points,
    /// spacing and materials); `points` as for [`LazyImplicit::new`].
    pub fn new(
        points: Vec<OrientedPoint>,
        extent: &Extent,
        params: &ImplicitParams,
        labels: &ImplicitParams,
    ) -> Self {
        Self::new_known(points, extent, params, labels, None)
    }

    /// [`Self::new`] with the sites' curvatures fitted before ([`curvatures`]).
    pub fn new_known(
        points: Vec<OrientedPoint>,
        extent: &Extent,
        params: &ImplicitParams,
        labels: &ImplicitParams,
        known: Known,
    ) -> Self {
        let crossings = LazyImplicit::new_known(points, extent, params, known);
        let labels = crossings.sibling(labels);
        CrossingField { crossings, labels }
    }
}

impl ImplicitField for CrossingField {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        self.crossings.value(j, p)
    }

    fn prepare(&self, points: &[[i64; 3]]) {
        self.crossings.evaluate_at(points);
    }

    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        ImplicitField::gradient(&self.crossings, j, x)
    }

    fn fallback(&self) -> Option<&dyn ImplicitField> {
        Some(&self.labels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params_of(spacing: [f64; 3], n_materials: usize) -> ImplicitParams {
        ImplicitParams {
            spacing,
            n_materials,
            slab: SLAB,
            smoothing: SMOOTHING,
            blur: 0.0,
        }
    }

    fn params() -> ImplicitParams {
        params_of([1.0; 3], 2)
    }

    /// Points on the plane `n·x = c` on a jittered lattice, both sides' sets.
    fn plane_points(n: [f64; 3], c: f64, extent: &Extent) -> Vec<OrientedPoint> {
        let mut out = Vec::new();
        let mut id = 0;
        for z in extent.min[2] - 4..extent.max[2] + 4 {
            for y in extent.min[1] - 4..extent.max[1] + 4 {
                // Solve for x on the plane.
                let (yf, zf) = (y as f64 + 0.3, z as f64 - 0.2);
                let x = (c - n[1] * yf - n[2] * zf) / n[0];
                let pos = [x, yf, zf];
                out.push(OrientedPoint {
                    id,
                    pos,
                    normal: n,
                    material: 1,
                    slab: false,
                });
                out.push(OrientedPoint {
                    id: id + 1,
                    pos,
                    normal: [-n[0], -n[1], -n[2]],
                    material: 0,
                    slab: false,
                });
                id += 2;
            }
        }
        out
    }

    #[test]
    fn a_plane_point_set_gives_the_exact_signed_distance() {
        let len = (1.0f64 + 0.09 + 0.04).sqrt();
        let n = [1.0 / len, 0.3 / len, 0.2 / len];
        let e = Extent::new([0, 0, 0], [12, 10, 9]);
        let b = evaluate(plane_points(n, 5.3, &e), &e, &params());
        let mut defined = 0;
        for p in e.points() {
            let dist = n[0] * p[0] as f64 + n[1] * p[1] as f64 + n[2] * p[2] as f64 - 5.3;
            match b.value(1, p) {
                Some(v) => {
                    defined += 1;
                    assert!((v as f64 - dist).abs() < 1e-4, "{p:?}: {v} vs {dist}");
                    assert!((b.value(0, p).unwrap() as f64 + dist).abs() < 1e-4);
                    assert_eq!(b.label(p), Some(if dist > 0.0 { 1 } else { 0 }), "{p:?}");
                    if dist.abs() < 2.0 {
                        let x = [p[0] as f64 + 0.25, p[1] as f64, p[2] as f64];
                        let (f, g) = b.value_and_gradient(1, x).unwrap();
                        assert!((f - (dist + 0.25 * n[0])).abs() < 1e-6);
                        for a in 0..3 {
                            assert!((g[a] - n[a]).abs() < 1e-6, "gradient {g:?} vs {n:?}");
                        }
                    }
                }
                None => assert!(dist.abs() > 2.0, "{p:?} undefined at distance {dist}"),
            }
        }
        assert!(defined > 200);
    }

    /// Points on a sphere (centre `c`, radius `rho`) about a voxel apart (a Fibonacci
    /// lattice), normals into the inside (material 1).
    fn sphere_points(c: [f64; 3], rho: f64) -> Vec<OrientedPoint> {
        let n = (4.0 * std::f64::consts::PI * rho * rho).round() as usize;
        let mut out = Vec::new();
        for (i, u) in crate::phantom::shape::fibonacci_sphere(n).enumerate() {
            let pos = std::array::from_fn(|a| c[a] + rho * u[a]);
            let id = 2 * i as u64;
            out.push(OrientedPoint {
                id,
                pos,
                normal: u.map(|v| -v),
                material: 1,
                slab: false,
            });
            out.push(OrientedPoint {
                id: id + 1,
                pos,
                normal: u,
                material: 0,
                slab: false,
            });
        }
        out
    }

    #[test]
    fn on_a_curved_surface_each_point_bends_its_plane_by_its_curvature() {
        // A sphere of radius 3: within half a voxel of it, the flat planes of the points
        // around put every grid point too far inside (the surface bulges out, 0.2 voxel);
        // the shape operators, fitted from the neighbours' normals, bend them back (0.04:
        // what is left is the quadric's own error, `s⁴/(8ρ³)`).
        let (c, rho) = ([8.3, 7.9, 8.1], 3.0);
        let pts = sphere_points(c, rho);
        let p = params();
        let e = Extent::new([0, 0, 0], [17, 17, 17]);
        let b = evaluate(pts.clone(), &e, &p);
        let sites = sites_of(&pts, &p, &e, None);
        for t in &sites {
            // K = I/ρ in the tangent plane of the inside's side: `nᵀKn = 0`, trace 2/ρ.
            let (q, _) = quadratic(&t.shape, t.normal[0]);
            let trace = t.shape[0] + t.shape[1] + t.shape[2];
            assert!(q.abs() < 0.01 && (trace - 2.0 / rho).abs() < 0.05, "{t:?}");
        }
        let (mut worst, mut worst_flat) = (0.0f64, 0.0f64);
        for g in e.points() {
            let x = g.map(|v| v as f64);
            let sd = rho - (0..3).map(|a| (x[a] - c[a]).powi(2)).sum::<f64>().sqrt();
            if sd.abs() > 0.5 {
                continue;
            }
            worst = worst.max((b.value(1, g).unwrap() as f64 - sd).abs());
            // The same sums with flat planes.
            let (mut num, mut den) = (0.0, 0.0);
            for q in pts.iter().filter(|q| q.material == 1) {
                let dv: [f64; 3] = std::array::from_fn(|a| x[a] - q.pos[a]);
                let r = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]).sqrt();
                let w = weight(r, p.support(), 1.0, p.smoothing).0;
                num += w * (q.normal[0] * dv[0] + q.normal[1] * dv[1] + q.normal[2] * dv[2]);
                den += w;
            }
            worst_flat = worst_flat.max((num / den - sd).abs());
        }
        assert!(worst < 0.05, "curved: {worst}");
        assert!(worst_flat > 0.15, "flat planes: {worst_flat}");
    }

    #[test]
    fn values_at_a_grid_point_do_not_depend_on_the_extent_evaluated() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for id in 0..400 {
            let pos = [rnd() * 20.0, rnd() * 20.0, rnd() * 20.0];
            let v = [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            pts.push(OrientedPoint {
                id,
                pos,
                normal: v.map(|c| c / l),
                material: (id % 2) as u8,
                slab: false,
            });
        }
        let whole = Extent::new([0, 0, 0], [20, 20, 20]);
        let all = evaluate(pts.clone(), &whole, &params());
        let reach = params().reach();
        for sub in [
            Extent::new([3, 4, 5], [9, 17, 11]),
            Extent::new([0, 0, 0], [7, 7, 7]),
        ] {
            let region = sub.pad_by(reach);
            let mut mine: Vec<_> = pts
                .iter()
                .filter(|p| region.contains(p.pos.map(|c| c.floor() as i64)))
                .cloned()
                .collect();
            mine.reverse(); // input order must not matter
            let part = evaluate(mine, &sub, &params());
            for p in sub.points() {
                for j in 0..2 {
                    assert_eq!(
                        all.value(j, p).map(f32::to_bits),
                        part.value(j, p).map(f32::to_bits),
                        "{p:?}"
                    );
                }
            }
        }
    }

    /// Random edge-points as the pipeline makes them (pairs at one position, ids 2k and
    /// 2k+1, the two sides' materials differing), some lone points, and a material out of
    /// range.
    fn random_points(count: u64, size: f64, seed: u64) -> Vec<OrientedPoint> {
        let mut s = seed;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts = Vec::new();
        for k in 0..count {
            // Some positions on grid points and on cell faces (the capped weight, the
            // bounds of the scatter).
            let pos: [f64; 3] = std::array::from_fn(|_| match (rnd() * 8.0) as u32 {
                0 => (rnd() * size).floor(),
                1 => (rnd() * size).floor() + 0.5,
                _ => rnd() * size,
            });
            let v = [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let n = v.map(|c| c / l);
            let a = (rnd() * 3.0) as u8;
            let b = (a + 1 + (rnd() * 2.0) as u8) % 3;
            // A third of the sites on a thin part's face (the slab).
            let slab = k % 3 == 0;
            pts.push(OrientedPoint {
                id: 2 * k,
                pos,
                normal: n,
                material: a,
                slab,
            });
            match (rnd() * 10.0) as u32 {
                0 => {} // a lone point
                1 => pts.push(OrientedPoint {
                    id: 2 * k + 1,
                    pos,
                    normal: n.map(|c| -c),
                    material: 7, // beyond n_materials: ignored
                    slab,
                }),
                _ => pts.push(OrientedPoint {
                    id: 2 * k + 1,
                    pos,
                    normal: n.map(|c| -c),
                    material: b,
                    slab,
                }),
            }
        }
        pts
    }

    #[test]
    fn the_lazy_field_is_bit_identical_to_the_scatter_at_every_grid_point() {
        for (spacing, seed) in [([1.0; 3], 5), ([0.9, 1.0, 1.35], 6)] {
            let params = params_of(spacing, 3);
            let pts = random_points(500, 22.0, seed);
            let e = Extent::new([2, 1, 3], [19, 21, 17]);
            let region = e.pad_by(params.reach());
            let mine: Vec<OrientedPoint> = pts
                .iter()
                .filter(|p| region.contains(p.pos.map(|c| c.floor() as i64)))
                .copied()
                .collect();
            let scatter = evaluate(mine.clone(), &e, &params);
            // One by one (gathers) in one field, all at once (scatter) in another, with
            // repeats and points outside the extent in the list.
            let gather = LazyImplicit::new(mine.clone(), &e, &params);
            let mut some: Vec<[i64; 3]> = e.pad_by([1; 3]).points().collect();
            some.reverse();
            some.extend(e.points().step_by(3));
            let batch = LazyImplicit::new(mine.clone(), &e, &params);
            batch.evaluate_at(&some);
            // A sibling made from a field under other weights is that field under these.
            let other = ImplicitParams {
                slab: 0.0,
                smoothing: CROSSING_SMOOTHING,
                blur: 0.0,
                ..params.clone()
            };
            let sibling = LazyImplicit::new(mine.clone(), &e, &other).sibling(&params);
            assert_eq!(batch.evaluated(), (e.len(), 0));
            let mut defined = 0;
            for p in e.points() {
                for j in 0..4u8 {
                    let want = scatter.value(j, p).map(f32::to_bits);
                    assert_eq!(gather.value(j, p).map(f32::to_bits), want, "{p:?} {j}");
                    assert_eq!(batch.value(j, p).map(f32::to_bits), want, "{p:?} {j}");
                    assert_eq!(sibling.value(j, p).map(f32::to_bits), want, "{p:?} {j}");
                    defined += want.is_some() as u32;
                }
            }
            assert!(defined > 1000, "{defined}");
            assert_eq!(gather.evaluated(), (0, e.len()));
            assert_eq!(batch.evaluated(), (e.len(), 0), "nothing evaluated twice");
            assert_eq!(gather.value(0, e.max), None, "outside the extent");
            // Gradients anywhere in the extent's cells.
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for (k, p) in e.points().enumerate().step_by(7) {
                let x = p.map(|c| c as f64 + 0.37 * ((k % 3) as f64));
                scatter.values_and_gradients(x, &mut a);
                gather.values_and_gradients(x, &mut b);
                let bits = |v: &Vec<Option<ValueGradient>>| -> Vec<Option<[u64; 4]>> {
                    v.iter()
                        .map(|o| {
                            o.map(|(f, g)| {
                                [f.to_bits(), g[0].to_bits(), g[1].to_bits(), g[2].to_bits()]
                            })
                        })
                        .collect()
                };
                assert_eq!(bits(&a), bits(&b), "{x:?}");
                for j in 0..3u8 {
                    let g = ImplicitField::gradient(&gather, j, x);
                    let want = a[j as usize].map(|(_, g)| [0, 1, 2].map(|i| g[i] * spacing[i]));
                    assert_eq!(g, want);
                }
            }
        }
    }

    #[test]
    fn scattered_values_match_the_formula_summed_directly() {
        let params = params_of([1.0, 1.2, 0.8], 3);
        let pts = random_points(300, 16.0, 11);
        let e = Extent::new([0, 0, 0], [16, 14, 18]);
        let f = evaluate(pts.clone(), &e, &params);
        let big_r = params.support();
        let d = params.d();
        for p in e.points() {
            for j in 0..3u8 {
                let (mut num, mut den) = (0.0f64, 0.0f64);
                for q in pts.iter().filter(|q| q.material == j) {
                    let dv: [f64; 3] =
                        std::array::from_fn(|a| (p[a] as f64 - q.pos[a]) * params.spacing[a]);
                    let r = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]).sqrt();
                    if r < big_r {
                        let rr = r.max(MIN_R_FRACTION * d);
                        let v = q.normal[0] * dv[0] + q.normal[1] * dv[1] + q.normal[2] * dv[2];
                        let eps = if q.slab {
                            THIN_SMOOTHING
                        } else {
                            params.smoothing
                        };
                        let mut w = ((big_r - rr) / (big_r * (rr + eps * d))).powi(2);
                        if q.slab {
                            w /= 1.0 + (v / (SLAB * d)).powi(4);
                        }
                        num += w * v;
                        den += w;
                    }
                }
                match f.value(j, p) {
                    None => assert_eq!(den, 0.0, "{p:?} {j}"),
                    Some(v) => {
                        let want = num / den;
                        assert!(
                            (v as f64 - want).abs() < 1e-3 * (1.0 + want.abs()),
                            "{p:?} {j}: {v} vs {want}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn labels_of_the_extent_are_the_label_of_every_grid_point() {
        let params = params_of([1.0; 3], 3);
        // An extent whose shape is no multiple of the tile, sparsely covered.
        let e = Extent::new([-3, 2, 1], [27, 13, 30]);
        let f = evaluate(random_points(60, 30.0, 3), &e, &params);
        let labels = f.labels();
        assert_eq!(labels.len() as u64, e.len());
        let mut seen = [0usize; 4];
        for (k, p) in e.points().enumerate() {
            let want = f.label(p).unwrap_or(UNDEFINED);
            assert_eq!(labels[k], want, "{p:?}");
            seen[(want as usize).min(3)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 0), "{seen:?}");
    }

    #[test]
    fn f_interpolates_a_point_on_a_grid_point_and_is_undefined_beyond_the_support() {
        let pts = vec![
            OrientedPoint {
                id: 0,
                pos: [5.0, 5.0, 5.0],
                normal: [0.0, 0.0, 1.0],
                material: 1,
                slab: false,
            },
            OrientedPoint {
                id: 1,
                pos: [5.5, 5.0, 5.0],
                normal: [0.0, 1.0, 0.0],
                material: 1,
                slab: false,
            },
        ];
        let e = Extent::new([0, 0, 0], [12, 12, 12]);
        let b = evaluate(pts, &e, &params());
        assert!(b.value(1, [5, 5, 5]).unwrap().abs() < 1e-6);
        assert!(b.value(1, [5, 5, 7]).is_some());
        assert!(
            b.value(1, [5, 5, 8]).is_none(),
            "3d away is outside the open support"
        );
        assert!(b.value(0, [5, 5, 5]).is_none());
    }

    /// Both faces of a plate `[0, w)` along x (material 1 inside, 0 outside), points on a
    /// jittered lattice of each face.
    fn plate_points(w: f64, slab: bool) -> Vec<OrientedPoint> {
        let mut out = Vec::new();
        let mut id = 0;
        for (x, nx) in [(0.0, 1.0), (w, -1.0)] {
            for z in -6..18 {
                for y in -6..18 {
                    let pos = [x, y as f64 + 0.3, z as f64 - 0.2];
                    for (normal, material) in [([nx, 0.0, 0.0], 1), ([-nx, 0.0, 0.0], 0)] {
                        out.push(OrientedPoint {
                            id,
                            pos,
                            normal,
                            material,
                            slab,
                        });
                        id += 1;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn the_slab_keeps_a_thin_plates_faces_apart() {
        // A 1.5-voxel plate: without the slab each face's planes reach across it and the
        // zeros of f_1 − f_0 move outward (−0.13 and 1.63); with it, the faces stay within
        // a few hundredths of a voxel of their places.
        let w = 1.5;
        let e = Extent::new([-4, 0, 0], [6, 12, 12]);
        let zero_near = |f: &LazyImplicit, x0: i64| {
            zero_near_opt(f, x0).unwrap_or_else(|| panic!("no crossing on ({x0}, {})", x0 + 1))
        };
        let with = LazyImplicit::new(plate_points(w, true), &e, &params());
        let without = LazyImplicit::new(plate_points(w, false), &e, &params());
        let (lo, hi) = (zero_near(&with, -1), zero_near(&with, 1));
        assert!(lo.abs() < 0.05 && (hi - w).abs() < 0.05, "slab: {lo} {hi}");
        // Unslabbed points see no slab whatever the params say.
        match (zero_near_opt(&without, -1), zero_near_opt(&without, 1)) {
            (Some(lo), Some(hi)) => assert!(hi - lo > w + 0.2, "plain: {lo} {hi}"),
            other => panic!("plain: the plate's faces vanished: {other:?}"),
        }
    }

    /// [`the_slab_keeps_a_thin_plates_faces_apart`]'s crossing, or `None` where the edge has
    /// none.
    fn zero_near_opt(f: &LazyImplicit, x0: i64) -> Option<f64> {
        let h = |x: i64| {
            let p = [x, 6, 6];
            Some(f.value(1, p)? as f64 - f.value(0, p)? as f64)
        };
        let (a, b) = (h(x0)?, h(x0 + 1)?);
        (a * b < 0.0).then(|| x0 as f64 + a / (a - b))
    }

    #[test]
    fn slabbed_gradients_are_the_derivatives_of_the_values() {
        // Central differences of f along each axis against ∇f, at points between grid
        // points, on random slabbed and plain points.
        let params = params_of([1.0, 1.1, 0.9], 3);
        let pts = random_points(400, 16.0, 21);
        let e = Extent::new([2, 2, 2], [14, 14, 14]);
        let f = evaluate(pts, &e, &params);
        let h = 1e-5;
        let mut checked = 0;
        for (k, p) in e.points().enumerate().step_by(11) {
            let x = p.map(|c| c as f64 + 0.31 + 0.02 * (k % 5) as f64);
            for j in 0..3u8 {
                let Some((_, g)) = f.value_and_gradient(j, x) else {
                    continue;
                };
                for a in 0..3 {
                    let at = |t: f64| {
                        let mut y = x;
                        y[a] += t;
                        f.value_and_gradient(j, y).map(|v| v.0)
                    };
                    let (Some(up), Some(down)) = (at(h), at(-h)) else {
                        continue;
                    };
                    // Per physical unit: the step is h voxels, h·spacing physical.
                    let fd = (up - down) / (2.0 * h * params.spacing[a]);
                    assert!(
                        (fd - g[a]).abs() < 1e-4 * (1.0 + g[a].abs()),
                        "{x:?} {j} axis {a}: {fd} vs {}",
                        g[a]
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 500, "{checked}");
    }

    #[test]
    fn the_crossings_wider_smoothing_averages_the_scatter_of_a_noisy_plane() {
        // A plane x = 6.3 whose points scatter along its normal (0.15 voxel, a
        // reconstructed scan's edge-points at I0 ≈ 10³–10⁴): the zero of f_1 − f_0 on the
        // grid edges (6, 7) scatters less with the crossings' ε than with the labels' (rms
        // 0.059 and 0.068 voxel).
        let mut s = 99u64;
        let mut gauss = || {
            let mut u = || {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        let mut pts = Vec::new();
        for z in -4..24 {
            for y in -4..24 {
                let pos = [6.3 + 0.15 * gauss(), y as f64 + 0.3, z as f64 - 0.2];
                for (k, (nx, material)) in [(1.0, 1u8), (-1.0, 0u8)].into_iter().enumerate() {
                    pts.push(OrientedPoint {
                        id: 2 * (pts.len() as u64 / 2) + k as u64,
                        pos,
                        normal: [nx, 0.0, 0.0],
                        material,
                        slab: false,
                    });
                }
            }
        }
        let e = Extent::new([0, 0, 0], [12, 20, 20]);
        let rms = |smoothing: f64| {
            let params = ImplicitParams {
                smoothing,
                ..params()
            };
            let f = LazyImplicit::new(pts.clone(), &e, &params);
            let mut sum = 0.0;
            let mut n = 0;
            for z in 2..18 {
                for y in 2..18 {
                    let h = |x: i64| {
                        let p = [x, y, z];
                        f.value(1, p).unwrap() as f64 - f.value(0, p).unwrap() as f64
                    };
                    let (a, b) = (h(6), h(7));
                    assert!(a < 0.0 && b > 0.0, "({y}, {z}): {a} {b}");
                    let x = 6.0 + a / (a - b);
                    sum += (x - 6.3) * (x - 6.3);
                    n += 1;
                }
            }
            (sum / n as f64).sqrt()
        };
        let (labels, crossings) = (rms(SMOOTHING), rms(CROSSING_SMOOTHING));
        assert!(
            crossings < 0.92 * labels,
            "rms {crossings} with the crossings' ε, {labels} with the labels'"
        );
    }

    fn assert_same_bits(got: Option<f32>, want: Option<f32>) {
        assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits));
    }

    #[test]
    fn a_sibling_under_other_weights_is_the_field_made_under_them() {
        // A sphere's points carry curvature, so a blur shifts their terms: a sibling taken
        // from the blurred, wider field must drop that shift as well as change its weights.
        let (c, rho) = ([8.3, 7.9, 8.1], 5.0);
        let pts = sphere_points(c, rho);
        let e = Extent::new([0, 0, 0], [17, 17, 17]);
        let blurred = ImplicitParams {
            smoothing: CROSSING_SMOOTHING,
            blur: 1.0,
            ..params()
        };
        let from = LazyImplicit::new(pts.clone(), &e, &blurred);
        let sibling = from.sibling(&params());
        let direct = evaluate(pts, &e, &params());
        let (mut defined, mut shifted) = (0, 0);
        for p in e.points() {
            for j in 0..2 {
                let want = direct.value(j, p);
                assert_same_bits(sibling.value(j, p), want);
                defined += want.is_some() as u32;
                shifted += (from.value(j, p) != want) as u32;
            }
        }
        assert!(
            defined > 500 && shifted > 500,
            "{defined} defined, {shifted} differ"
        );
    }

    #[test]
    fn curvatures_fitted_once_by_cores_give_the_fields_fitted_in_place() {
        // A sphere's points, their curvatures fitted core by core (2³ cores over the
        // extent, each with its halo of points), then looked up: the labels' field and the
        // crossings' bit for bit as where each fits its own, and the curvatures not zero.
        let (c, rho) = ([8.3, 7.9, 8.1], 5.0);
        let pts = sphere_points(c, rho);
        let e = Extent::new([0, 0, 0], [17, 17, 17]);
        let p = params();
        let halo = curvature_halo(&p);
        let mut table = std::collections::HashMap::new();
        for z in [0, 9] {
            for y in [0, 9] {
                for x in [0, 9] {
                    let core = Extent::new([x, y, z], [x + 9, y + 9, z + 9]);
                    let near = core.pad_by(halo);
                    let mine: Vec<OrientedPoint> = pts
                        .iter()
                        .filter(|q| near.contains(q.pos.map(|v| v.floor() as i64)))
                        .copied()
                        .collect();
                    for (id, k) in curvatures(mine, &p, &core) {
                        assert!(table.insert(id, k).is_none(), "site {id} fitted twice");
                    }
                }
            }
        }
        assert!(table.values().any(|k| k.mean.abs() > 0.05), "no curvature");
        let known = |id: u64| table.get(&id).copied();
        let known: Known = Some(&known);
        let direct = evaluate(pts.clone(), &e, &p);
        let looked_up = evaluate_known(pts.clone(), &e, &p, known);
        let crossing = ImplicitParams {
            smoothing: CROSSING_SMOOTHING,
            slab: SLAB,
            ..params()
        };
        let lazy = CrossingField::new(pts.clone(), &e, &crossing, &p);
        let lazy_known = CrossingField::new_known(pts, &e, &crossing, &p, known);
        let mut defined = 0;
        for q in e.points() {
            for j in 0..2 {
                let want = direct.value(j, q);
                assert_same_bits(looked_up.value(j, q), want);
                assert_same_bits(lazy_known.value(j, q), lazy.value(j, q));
                defined += want.is_some() as u32;
            }
        }
        assert!(defined > 500, "{defined}");
    }
}
