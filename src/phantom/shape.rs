//! The analytic primitives of a phantom: their signed distance functions and the convex
//! constraints they are made of.
//!
//! Every shape is an intersection of at most eight *constraints* — half-spaces, ball
//! interiors or exteriors, infinite tubes — each with an exact signed distance. A point is
//! inside a shape when it is strictly inside every constraint. The renderer classifies cells
//! against the constraints (a cell crossed by exactly one of them is cut by one smooth
//! surface, whose fraction has a closed form); the truth queries use the shapes' own signed
//! distances, exact for sphere, box, cylinder, shell and half-space, and for the plate exact
//! inside and wherever a certificate says so (see [`Shape::sdf_certified`]).
//!
//! Coordinates are physical: voxel `(i,j,k)` has its centre at `origin + (i,j,k)·spacing`, so
//! with the default spacing 1 and origin 0 they are voxel units with centres at integers.

use serde::{Deserialize, Serialize};

use super::PhantomError;

use crate::geom::cross;
pub use crate::geom::{Vec3, add, dot, norm, normalize, scale, sub};

/// The rows of `Rz(z)·Ry(y)·Rx(x)` transposed: a box's local axes in world coordinates after
/// rotating it by `x`, then `y`, then `z` degrees about the world axes.
pub fn rotation_axes(degrees: Vec3) -> [Vec3; 3] {
    let [a, b, c] = degrees.map(f64::to_radians);
    let (sa, ca) = a.sin_cos();
    let (sb, cb) = b.sin_cos();
    let (sc, cc) = c.sin_cos();
    let r = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ];
    // Column j of R is local axis j in world coordinates.
    std::array::from_fn(|j| [r[0][j], r[1][j], r[2][j]])
}

/// One analytic primitive. The `type` tag and the field names are the truth file's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Shape {
    /// `|x − centre| < radius`.
    Sphere { centre: Vec3, radius: f64 },
    /// A box of any orientation: `|axes[a]·(x − centre)| < half_size[a]` for a = 0, 1, 2;
    /// `axes` are orthonormal (the box's local axes in world coordinates).
    #[serde(rename = "box")]
    Cuboid {
        centre: Vec3,
        half_size: Vec3,
        axes: [Vec3; 3],
    },
    /// A capped cylinder: points within `radius` of the segment `a`–`b`'s line, between the
    /// planes through `a` and `b` normal to it.
    Cylinder { a: Vec3, b: Vec3, radius: f64 },
    /// A slab `|normal·x − offset| < thickness/2` (unit normal), bounded to the axis-aligned
    /// box `[bounds_min, bounds_max]`.
    Plate {
        normal: Vec3,
        offset: f64,
        thickness: f64,
        bounds_min: Vec3,
        bounds_max: Vec3,
    },
    /// A hollow spherical shell `inner_radius < |x − centre| < outer_radius`.
    Shell {
        centre: Vec3,
        inner_radius: f64,
        outer_radius: f64,
    },
    /// The half-space `normal·x < offset` (unit normal).
    HalfSpace { normal: Vec3, offset: f64 },
}

/// A convex set with an exact signed distance (negative inside).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Constraint {
    /// `n·x < c`, unit `n`.
    Plane { n: Vec3, c: f64 },
    /// `|x − centre| < r` when `inside`, else `|x − centre| > r`.
    Ball { centre: Vec3, r: f64, inside: bool },
    /// Within `r` of the line through `a` along unit `u`.
    Tube { a: Vec3, u: Vec3, r: f64 },
}

impl Constraint {
    /// Exact signed distance to the constraint's surface, negative inside.
    #[inline]
    pub fn sdf(&self, x: Vec3) -> f64 {
        match *self {
            Constraint::Plane { n, c } => dot(n, x) - c,
            Constraint::Ball { centre, r, inside } => {
                let d = norm(sub(x, centre)) - r;
                if inside { d } else { -d }
            }
            Constraint::Tube { a, u, r } => {
                let p = sub(x, a);
                let t = dot(p, u);
                (dot(p, p) - t * t).max(0.0).sqrt() - r
            }
        }
    }

    /// How far the surface may be from `q` and still cut the box `q ± hs`: the support
    /// radius `Σ|n_a|·hs_a` for a plane, the half-diagonal otherwise.
    #[inline]
    pub fn reach(&self, hs: Vec3, half_diagonal: f64) -> f64 {
        match self {
            Constraint::Plane { n, .. } => {
                n[0].abs() * hs[0] + n[1].abs() * hs[1] + n[2].abs() * hs[2]
            }
            _ => half_diagonal,
        }
    }

    /// Radius of curvature of the surface (infinite for a plane).
    pub fn curvature_radius(&self) -> f64 {
        match self {
            Constraint::Plane { .. } => f64::INFINITY,
            Constraint::Ball { r, .. } | Constraint::Tube { r, .. } => *r,
        }
    }

    /// The constraint's tangent plane nearest `q`, as (unit normal pointing out of the
    /// constraint, signed distance of `q`); `None` where the normal is undefined (`q` on a
    /// ball's centre or a tube's axis).
    pub fn local_plane(&self, q: Vec3) -> Option<(Vec3, f64)> {
        match *self {
            Constraint::Plane { n, c } => Some((n, dot(n, q) - c)),
            Constraint::Ball { centre, r, inside } => {
                let v = sub(q, centre);
                let l = norm(v);
                if l == 0.0 {
                    return None;
                }
                let n = scale(v, 1.0 / l);
                Some(if inside {
                    (n, l - r)
                } else {
                    (scale(n, -1.0), r - l)
                })
            }
            Constraint::Tube { a, u, r } => {
                let p = sub(q, a);
                let radial = sub(p, scale(u, dot(p, u)));
                let l = norm(radial);
                if l == 0.0 {
                    return None;
                }
                Some((scale(radial, 1.0 / l), l - r))
            }
        }
    }
}

/// The constraints of one shape (at most eight).
#[derive(Clone, Copy, Debug)]
pub struct Constraints {
    items: [Constraint; 8],
    len: usize,
}

impl Constraints {
    fn new(list: &[Constraint]) -> Self {
        let mut items = [Constraint::Plane {
            n: [0.0; 3],
            c: 0.0,
        }; 8];
        items[..list.len()].copy_from_slice(list);
        Constraints {
            items,
            len: list.len(),
        }
    }

    pub fn as_slice(&self) -> &[Constraint] {
        &self.items[..self.len]
    }
}

/// Exact signed distance of an axis-aligned box `[lo, hi]`.
fn aabb_sdf(x: Vec3, lo: Vec3, hi: Vec3) -> f64 {
    let q: Vec3 = std::array::from_fn(|a| (lo[a] - x[a]).max(x[a] - hi[a]));
    let outside = norm(q.map(|v| v.max(0.0)));
    outside + q[0].max(q[1]).max(q[2]).min(0.0)
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Shape {
    /// A box rotated by `degrees` about x, then y, then z (see [`rotation_axes`]).
    pub fn cuboid(centre: Vec3, half_size: Vec3, degrees: Vec3) -> Shape {
        Shape::Cuboid {
            centre,
            half_size,
            axes: rotation_axes(degrees),
        }
    }

    /// A plate of the given thickness whose mid-plane passes through `point` with normal
    /// `normal` (normalised here), bounded to `[bounds_min, bounds_max]`.
    pub fn plate(
        point: Vec3,
        normal: Vec3,
        thickness: f64,
        bounds_min: Vec3,
        bounds_max: Vec3,
    ) -> Shape {
        let n = normalize(normal);
        Shape::Plate {
            normal: n,
            offset: dot(n, point),
            thickness,
            bounds_min,
            bounds_max,
        }
    }

    /// The half-space on the `−normal` side of the plane through `point`.
    pub fn half_space(point: Vec3, normal: Vec3) -> Shape {
        let n = normalize(normal);
        Shape::HalfSpace {
            normal: n,
            offset: dot(n, point),
        }
    }

    /// The shape's type tag as in the truth file.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Sphere { .. } => "sphere",
            Shape::Cuboid { .. } => "box",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Plate { .. } => "plate",
            Shape::Shell { .. } => "shell",
            Shape::HalfSpace { .. } => "half_space",
        }
    }

    /// Checks the parameters; `field` names the primitive in errors (`primitives[3]`).
    pub fn validate(&self, field: &str) -> Result<(), PhantomError> {
        let err = |what: &str, message: String| PhantomError::Field {
            field: format!("{field}.{what}"),
            message,
        };
        let unit = |what: &str, n: Vec3| {
            if !finite(&n) || (norm(n) - 1.0).abs() > 1e-9 {
                Err(err(what, format!("expected a unit vector, got {n:?}")))
            } else {
                Ok(())
            }
        };
        let positive = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(what, format!("expected a positive number, got {v}")))
            }
        };
        let point = |what: &str, p: &[f64]| {
            if finite(p) {
                Ok(())
            } else {
                Err(err(what, format!("expected finite numbers, got {p:?}")))
            }
        };
        match self {
            Shape::Sphere { centre, radius } => {
                point("centre", centre)?;
                positive("radius", *radius)
            }
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => {
                point("centre", centre)?;
                for h in half_size {
                    positive("half_size", *h)?;
                }
                for (i, a) in axes.iter().enumerate() {
                    unit("axes", *a)?;
                    for b in &axes[i + 1..] {
                        if dot(*a, *b).abs() > 1e-9 {
                            return Err(err(
                                "axes",
                                format!("expected orthonormal axes, got {axes:?}"),
                            ));
                        }
                    }
                }
                Ok(())
            }
            Shape::Cylinder { a, b, radius } => {
                point("a", a)?;
                point("b", b)?;
                positive("radius", *radius)?;
                if norm(sub(*b, *a)) == 0.0 {
                    return Err(err("b", "the end points a and b coincide".into()));
                }
                Ok(())
            }
            Shape::Plate {
                normal,
                offset,
                thickness,
                bounds_min,
                bounds_max,
            } => {
                unit("normal", *normal)?;
                point("offset", &[*offset])?;
                positive("thickness", *thickness)?;
                point("bounds_min", bounds_min)?;
                point("bounds_max", bounds_max)?;
                if (0..3).any(|a| bounds_min[a] >= bounds_max[a]) {
                    return Err(err(
                        "bounds_max",
                        format!(
                            "expected bounds_min < bounds_max, got {bounds_min:?} and {bounds_max:?}"
                        ),
                    ));
                }
                Ok(())
            }
            Shape::Shell {
                centre,
                inner_radius,
                outer_radius,
            } => {
                point("centre", centre)?;
                positive("outer_radius", *outer_radius)?;
                if !(inner_radius.is_finite() && *inner_radius >= 0.0) {
                    return Err(err(
                        "inner_radius",
                        format!("expected a number ≥ 0, got {inner_radius}"),
                    ));
                }
                if inner_radius >= outer_radius {
                    return Err(err(
                        "inner_radius",
                        format!(
                            "expected less than outer_radius {outer_radius}, got {inner_radius}"
                        ),
                    ));
                }
                Ok(())
            }
            Shape::HalfSpace { normal, offset } => {
                unit("normal", *normal)?;
                point("offset", &[*offset])
            }
        }
    }

    /// The constraints whose intersection is the shape.
    pub fn constraints(&self) -> Constraints {
        match *self {
            Shape::Sphere { centre, radius } => Constraints::new(&[Constraint::Ball {
                centre,
                r: radius,
                inside: true,
            }]),
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => {
                let mut v = Vec::with_capacity(6);
                for a in 0..3 {
                    let n = axes[a];
                    let c = dot(n, centre);
                    v.push(Constraint::Plane {
                        n,
                        c: c + half_size[a],
                    });
                    v.push(Constraint::Plane {
                        n: scale(n, -1.0),
                        c: -c + half_size[a],
                    });
                }
                Constraints::new(&v)
            }
            Shape::Cylinder { a, b, radius } => {
                let u = normalize(sub(b, a));
                Constraints::new(&[
                    Constraint::Tube { a, u, r: radius },
                    Constraint::Plane {
                        n: scale(u, -1.0),
                        c: -dot(u, a),
                    },
                    Constraint::Plane { n: u, c: dot(u, b) },
                ])
            }
            Shape::Plate {
                normal,
                offset,
                thickness,
                bounds_min,
                bounds_max,
            } => {
                let mut v = vec![
                    Constraint::Plane {
                        n: normal,
                        c: offset + thickness / 2.0,
                    },
                    Constraint::Plane {
                        n: scale(normal, -1.0),
                        c: -(offset - thickness / 2.0),
                    },
                ];
                for a in 0..3 {
                    let mut e = [0.0; 3];
                    e[a] = 1.0;
                    v.push(Constraint::Plane {
                        n: e,
                        c: bounds_max[a],
                    });
                    e[a] = -1.0;
                    v.push(Constraint::Plane {
                        n: e,
                        c: -bounds_min[a],
                    });
                }
                Constraints::new(&v)
            }
            Shape::Shell {
                centre,
                inner_radius,
                outer_radius,
            } => Constraints::new(&[
                Constraint::Ball {
                    centre,
                    r: outer_radius,
                    inside: true,
                },
                Constraint::Ball {
                    centre,
                    r: inner_radius,
                    inside: false,
                },
            ]),
            Shape::HalfSpace { normal, offset } => Constraints::new(&[Constraint::Plane {
                n: normal,
                c: offset,
            }]),
        }
    }

    /// Whether `x` lies strictly inside every constraint.
    pub fn contains(&self, x: Vec3) -> bool {
        self.sdf(x) < 0.0
    }

    /// Signed distance to the shape's surface, negative inside. Exact for every shape but
    /// the plate, whose value outside is a lower bound (see [`Shape::sdf_certified`]).
    pub fn sdf(&self, x: Vec3) -> f64 {
        self.sdf_certified(x).0
    }

    /// The signed distance and whether it is exact at `x`. Sphere, box, cylinder, shell and
    /// half-space are exact everywhere. The plate's `max(slab, bounds)` is exact inside; outside
    /// it is certified exact when the nearest point of the slab lies within the bounds or the
    /// nearest point of the bounds lies within the slab, and is otherwise a lower bound.
    pub fn sdf_certified(&self, x: Vec3) -> (f64, bool) {
        match *self {
            Shape::Sphere { centre, radius } => (norm(sub(x, centre)) - radius, true),
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => {
                let p = sub(x, centre);
                let q: Vec3 = std::array::from_fn(|a| dot(axes[a], p).abs() - half_size[a]);
                let outside = norm(q.map(|v| v.max(0.0)));
                (outside + q[0].max(q[1]).max(q[2]).min(0.0), true)
            }
            Shape::Cylinder { a, b, radius } => {
                let axis = sub(b, a);
                let len = norm(axis);
                let u = scale(axis, 1.0 / len);
                let p = sub(x, a);
                let t = dot(p, u);
                let rho = (dot(p, p) - t * t).max(0.0).sqrt();
                let dr = rho - radius;
                let dt = (t - len / 2.0).abs() - len / 2.0;
                let d = if dr > 0.0 || dt > 0.0 {
                    (dr.max(0.0).powi(2) + dt.max(0.0).powi(2)).sqrt()
                } else {
                    dr.max(dt)
                };
                (d, true)
            }
            Shape::Plate {
                normal,
                offset,
                thickness,
                bounds_min,
                bounds_max,
            } => {
                let h = dot(normal, x) - offset;
                let slab = h.abs() - thickness / 2.0;
                let bounds = aabb_sdf(x, bounds_min, bounds_max);
                let d = slab.max(bounds);
                if d <= 0.0 {
                    return (d, true);
                }
                let exact = if slab >= bounds {
                    // Nearest slab point: x moved onto the nearer face.
                    let y = sub(x, scale(normal, h - h.signum() * thickness / 2.0));
                    aabb_sdf(y, bounds_min, bounds_max) <= 0.0
                } else {
                    let y: Vec3 = std::array::from_fn(|a| x[a].clamp(bounds_min[a], bounds_max[a]));
                    (dot(normal, y) - offset).abs() <= thickness / 2.0
                };
                (d, exact)
            }
            Shape::Shell {
                centre,
                inner_radius,
                outer_radius,
            } => {
                let r = norm(sub(x, centre));
                (
                    (r - (outer_radius + inner_radius) / 2.0).abs()
                        - (outer_radius - inner_radius) / 2.0,
                    true,
                )
            }
            Shape::HalfSpace { normal, offset } => (dot(normal, x) - offset, true),
        }
    }

    /// An axis-aligned box that contains the shape (infinite for a half-space).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        match *self {
            Shape::Sphere { centre, radius } => {
                (centre.map(|c| c - radius), centre.map(|c| c + radius))
            }
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => {
                let ext: Vec3 = std::array::from_fn(|w| {
                    (0..3).map(|a| axes[a][w].abs() * half_size[a]).sum::<f64>()
                });
                (sub(centre, ext), add(centre, ext))
            }
            Shape::Cylinder { a, b, radius } => {
                let u = normalize(sub(b, a));
                // A disc of radius r normal to u reaches r·sqrt(1 − u_w²) along axis w.
                let ext: Vec3 =
                    std::array::from_fn(|w| radius * (1.0 - u[w] * u[w]).max(0.0).sqrt());
                (
                    std::array::from_fn(|w| a[w].min(b[w]) - ext[w]),
                    std::array::from_fn(|w| a[w].max(b[w]) + ext[w]),
                )
            }
            Shape::Plate {
                bounds_min,
                bounds_max,
                ..
            } => (bounds_min, bounds_max),
            Shape::Shell {
                centre,
                outer_radius,
                ..
            } => (
                centre.map(|c| c - outer_radius),
                centre.map(|c| c + outer_radius),
            ),
            Shape::HalfSpace { .. } => ([f64::NEG_INFINITY; 3], [f64::INFINITY; 3]),
        }
    }
}

/// Orthonormal completion: two unit vectors normal to unit `u` and to each other.
pub fn perpendiculars(u: Vec3) -> (Vec3, Vec3) {
    let helper = if u[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let a = normalize(cross(u, helper));
    (a, cross(u, a))
}

/// `n` directions spread evenly over the unit sphere (the Fibonacci lattice: equal-area
/// bands in `z`, successive points turned by the golden angle).
pub fn fibonacci_sphere(n: usize) -> impl Iterator<Item = Vec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n).map(move |i| {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let w = (1.0 - z * z).sqrt();
        let a = golden * i as f64;
        [w * a.cos(), w * a.sin(), z]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shapes() -> Vec<Shape> {
        vec![
            Shape::Sphere {
                centre: [1.0, -2.0, 0.5],
                radius: 3.0,
            },
            Shape::cuboid([0.3, 0.2, -0.1], [2.0, 1.0, 3.0], [10.0, -20.0, 35.0]),
            Shape::Cylinder {
                a: [-1.0, 0.0, 0.5],
                b: [2.0, 1.5, 3.0],
                radius: 1.2,
            },
            Shape::plate(
                [0.0, 0.0, 0.0],
                [0.2, 0.1, 1.0],
                1.5,
                [-2.0, -3.0, -2.0],
                [3.0, 2.0, 2.0],
            ),
            Shape::Shell {
                centre: [0.0, 0.5, 0.0],
                inner_radius: 1.5,
                outer_radius: 2.5,
            },
            Shape::half_space([0.1, 0.2, 0.3], [1.0, -2.0, 0.5]),
        ]
    }

    /// A deterministic pseudo-random point in `[-5, 5]³`.
    fn point(i: u64) -> Vec3 {
        let h = |k: u64| {
            let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 10.0 - 5.0
        };
        [h(1), h(2), h(3)]
    }

    /// Containment written independently of the signed distances.
    fn inside_brute(s: &Shape, x: Vec3) -> bool {
        match *s {
            Shape::Sphere { centre, radius } => norm(sub(x, centre)) < radius,
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => (0..3).all(|a| dot(axes[a], sub(x, centre)).abs() < half_size[a]),
            Shape::Cylinder { a, b, radius } => {
                let ab = sub(b, a);
                let t = dot(sub(x, a), ab) / dot(ab, ab);
                let foot = add(a, scale(ab, t));
                (0.0..1.0).contains(&t) && norm(sub(x, foot)) < radius
            }
            Shape::Plate {
                normal,
                offset,
                thickness,
                bounds_min,
                bounds_max,
            } => {
                (dot(normal, x) - offset).abs() < thickness / 2.0
                    && (0..3).all(|a| bounds_min[a] < x[a] && x[a] < bounds_max[a])
            }
            Shape::Shell {
                centre,
                inner_radius,
                outer_radius,
            } => {
                let r = norm(sub(x, centre));
                inner_radius < r && r < outer_radius
            }
            Shape::HalfSpace { normal, offset } => dot(normal, x) < offset,
        }
    }

    #[test]
    fn containment_signed_distance_and_constraints_agree() {
        for s in shapes() {
            s.validate("p").unwrap();
            let cons = s.constraints();
            for i in 0..4000 {
                let x = point(i);
                let want = inside_brute(&s, x);
                assert_eq!(s.contains(x), want, "{} at {x:?}", s.kind());
                let by_constraints = cons.as_slice().iter().all(|c| c.sdf(x) < 0.0);
                assert_eq!(by_constraints, want, "{} constraints at {x:?}", s.kind());
                let (lo, hi) = s.bounds();
                if want {
                    assert!(
                        (0..3).all(|a| lo[a] <= x[a] && x[a] <= hi[a]),
                        "{} bounds",
                        s.kind()
                    );
                }
            }
        }
    }

    /// Checks by membership alone that `d` is the distance from `x` to the surface of `s`:
    /// the foot point `x − d·∇d` has the surface within 1e-6 of it along the gradient (so the
    /// distance is at most |d| + 1e-6), and 4000 points spread on each of the spheres of radius
    /// 0.5|d|, 0.9|d| and (1 − 1e-6)|d| around `x` all share `x`'s membership (so, to the
    /// resolution of that sampling, no surface point is nearer).
    fn check_distance(s: &Shape, x: Vec3, d: f64) -> Result<(), String> {
        let inside = inside_brute(s, x);
        let h = 1e-7;
        let g = normalize(std::array::from_fn(|a| {
            let (mut p, mut q) = (x, x);
            p[a] += h;
            q[a] -= h;
            (s.sdf(p) - s.sdf(q)) / (2.0 * h)
        }));
        let foot = sub(x, scale(g, d));
        let before = inside_brute(s, add(foot, scale(g, d.signum() * 1e-6)));
        let after = inside_brute(s, sub(foot, scale(g, d.signum() * 1e-6)));
        if before != inside || after == inside {
            return Err(format!("no surface at the foot point {foot:?}"));
        }
        for r in [0.5, 0.9, 1.0 - 1e-6] {
            for dir in fibonacci_sphere(4000) {
                let y = add(x, scale(dir, r * d.abs()));
                if inside_brute(s, y) != inside {
                    return Err(format!("a surface nearer than {d}: at {y:?}"));
                }
            }
        }
        Ok(())
    }

    #[test]
    fn exact_signed_distances_pass_the_membership_checks() {
        for s in shapes() {
            let mut checked = 0;
            for i in 0..2000 {
                let x = point(i + 10_000);
                let (d, exact) = s.sdf_certified(x);
                if d.abs() > 1.5 || d.abs() < 1e-3 {
                    continue;
                }
                assert_eq!(d < 0.0, inside_brute(&s, x));
                if exact {
                    if let Err(e) = check_distance(&s, x, d) {
                        panic!("{} at {x:?}, sdf {d}: {e}", s.kind());
                    }
                    checked += 1;
                } else {
                    // A lower bound: nothing changes within |d|.
                    let e = check_distance(&s, x, d);
                    assert!(
                        e.as_ref().map_or_else(|m| !m.contains("nearer"), |_| true),
                        "{} bound at {x:?}: {e:?}",
                        s.kind()
                    );
                }
                if checked >= 40 {
                    break;
                }
            }
            assert!(
                checked >= 20,
                "{}: too few points near the surface",
                s.kind()
            );
        }
    }

    #[test]
    fn local_planes_point_out_of_their_constraint() {
        for s in shapes() {
            for c in s.constraints().as_slice() {
                for i in 0..50 {
                    let q = point(i + 777);
                    if let Some((n, d)) = c.local_plane(q) {
                        assert!((d - c.sdf(q)).abs() < 1e-12);
                        // Moving along n increases the signed distance at unit rate.
                        let e = 1e-6;
                        let slope = (c.sdf(add(q, scale(n, e))) - c.sdf(q)) / e;
                        assert!((slope - 1.0).abs() < 1e-4, "{c:?} at {q:?}: {slope}");
                    }
                }
            }
        }
    }

    #[test]
    fn rotation_axes_are_orthonormal_and_bad_shapes_are_named() {
        let ax = rotation_axes([13.0, -47.0, 101.0]);
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot(ax[i], ax[j]) - want).abs() < 1e-14);
            }
        }
        let bad = Shape::Sphere {
            centre: [0.0; 3],
            radius: -1.0,
        };
        let e = bad.validate("primitives[2]").unwrap_err().to_string();
        assert!(
            e.contains("primitives[2].radius") && e.contains("-1"),
            "{e}"
        );
        let bad = Shape::HalfSpace {
            normal: [1.0, 1.0, 0.0],
            offset: 0.0,
        };
        assert!(
            bad.validate("p")
                .unwrap_err()
                .to_string()
                .contains("unit vector")
        );
    }
}
