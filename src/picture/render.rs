//! `ctmesh render`: a multi-material mesh as a picture, by a software z-buffer rasterizer
//! (no GPU, no display).
//!
//! * **Camera**: orthographic, looking at the mesh along one of four directions (see
//!   [`View`]); the mesh's projected bounding box is fitted into the view area (the picture
//!   less the legend band) with a margin of [`margin`] pixels and centred.
//! * **Rasterizing**: vertices are transformed once into screen coordinates; the triangles
//!   are cut into one contiguous chunk per worker, each rasterized into its own depth and
//!   triangle-id buffer (pixel centres inside or on a triangle's edges are covered, so
//!   shared edges leave no cracks), and the buffers are merged per pixel: the nearest
//!   triangle wins, and on equal depth the lower triangle index — so the picture does not
//!   depend on the number of workers.
//! * **Shading** (once per pixel, deferred): Lambert plus ambient, `k = 0.25 + 0.75·|n·l|`
//!   with the light from over the viewer's upper-left shoulder; two-sided, so a face seen
//!   from behind is lit like one seen from the front, but drawn at 70 % of its brightness
//!   so the two sides can be told apart. The front side of a face is the one its normal
//!   points to, i.e. the side of `material_front`. Every face takes the colour of its
//!   unordered material pair (`palette::pair_colour`), scaled by `k`, which keeps its hue.
//! * **Legend**: a band at the bottom naming the pairs in the mesh, when it takes at most a
//!   third of the height.

use rayon::prelude::*;

use super::legend::{self, Entry, Swatch};
use super::palette::pair_colour;
use super::raster::{Image, Rect, Rgb, scale};
use crate::mesh::Mesh;

/// Where the camera looks from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// From `(+1, +1, +1)`, z up.
    Iso,
    /// From `+x`: y to the right, z up.
    X,
    /// From `−y`: x to the right, z up.
    Y,
    /// From `+z`: x to the right, y up.
    Z,
}

impl View {
    pub fn name(self) -> &'static str {
        match self {
            View::Iso => "iso",
            View::X => "x",
            View::Y => "y",
            View::Z => "z",
        }
    }

    /// Orthonormal `(right, up, back)`, right-handed; `back` points toward the viewer.
    pub fn axes(self) -> [[f64; 3]; 3] {
        match self {
            View::X => [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],
            View::Y => [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
            View::Z => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            View::Iso => {
                let r = 1.0 / 2f64.sqrt();
                let u = 1.0 / 6f64.sqrt();
                let b = 1.0 / 3f64.sqrt();
                [[-r, r, 0.0], [-u, -u, 2.0 * u], [b, b, b]]
            }
        }
    }
}

/// What to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    pub view: View,
}

/// The mapping from physical coordinates to the picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    pub right: [f64; 3],
    pub up: [f64; 3],
    pub back: [f64; 3],
    /// Pixels per physical unit.
    pub scale: f64,
    /// The projected `(right, up)` coordinates that land on `pixel_centre`.
    pub centre: [f64; 2],
    pub pixel_centre: [f64; 2],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Projection {
    /// `(x, y)` in continuous pixel coordinates (y down) and the depth (larger is nearer).
    pub fn project(&self, p: [f64; 3]) -> [f64; 3] {
        [
            self.pixel_centre[0] + (dot(p, self.right) - self.centre[0]) * self.scale,
            self.pixel_centre[1] - (dot(p, self.up) - self.centre[1]) * self.scale,
            dot(p, self.back),
        ]
    }
}

/// A finished picture and where things went.
pub struct Rendered {
    pub image: Image,
    pub projection: Projection,
    /// Where the mesh is drawn (the picture less the legend band).
    pub view: Rect,
    /// The legend band (zero height when left out).
    pub legend: Rect,
    /// Pixels covered by a face.
    pub covered: u64,
}

/// Background of the view area.
pub const BACKGROUND: Rgb = [250, 250, 250];
const LEGEND_BG: Rgb = [232, 232, 232];
const LEGEND_FG: Rgb = [20, 20, 20];
const AMBIENT: f64 = 0.25;
const DIFFUSE: f64 = 0.75;
/// Brightness of a face seen from behind, relative to its front.
pub const BACK_SIDE: f64 = 0.7;
const NONE: u32 = u32::MAX;

/// The margin around the fitted mesh in a view area of `w × h` pixels.
pub fn margin(w: i64, h: i64) -> f64 {
    (0.04 * w.min(h) as f64).max(4.0)
}

/// The sorted unordered material pairs of `mesh`'s faces.
pub fn pairs_of(mesh: &Mesh) -> Vec<[u8; 2]> {
    let mut seen = vec![false; 256 * 256];
    for (&f, &b) in mesh.front.iter().zip(&mesh.back) {
        let (lo, hi) = (f.min(b) as usize, f.max(b) as usize);
        seen[lo * 256 + hi] = true;
    }
    (0..256 * 256)
        .filter(|&k| seen[k])
        .map(|k| [(k / 256) as u8, (k % 256) as u8])
        .collect()
}

/// The bounding box of the face vertices in the view's `(right, up)` coordinates; `None`
/// for a mesh without a finite face vertex.
fn projected_bounds(mesh: &Mesh, right: [f64; 3], up: [f64; 3]) -> Option<[f64; 4]> {
    let mut used = vec![false; mesh.vertices.len()];
    for f in &mesh.faces {
        for &i in f {
            if let Some(u) = used.get_mut(i as usize) {
                *u = true;
            }
        }
    }
    let b = mesh
        .vertices
        .par_iter()
        .zip(used.par_iter())
        .filter(|(v, u)| **u && v.iter().all(|c| c.is_finite()))
        .map(|(v, _)| {
            let p = v.map(f64::from);
            let (x, y) = (dot(p, right), dot(p, up));
            [x, x, y, y]
        })
        .reduce(
            || {
                [
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ]
            },
            |a, b| {
                [
                    a[0].min(b[0]),
                    a[1].max(b[1]),
                    a[2].min(b[2]),
                    a[3].max(b[3]),
                ]
            },
        );
    (b[0] <= b[1]).then_some(b)
}

/// The projection that fits `mesh` into `view` for `v`.
pub fn fit(mesh: &Mesh, v: View, view: Rect) -> Projection {
    let [right, up, back] = v.axes();
    let pixel_centre = [
        view.x as f64 + view.w as f64 / 2.0,
        view.y as f64 + view.h as f64 / 2.0,
    ];
    let Some([x0, x1, y0, y1]) = projected_bounds(mesh, right, up) else {
        return Projection {
            right,
            up,
            back,
            scale: 1.0,
            centre: [0.0; 2],
            pixel_centre,
        };
    };
    let m = margin(view.w, view.h);
    let (aw, ah) = (
        (view.w as f64 - 2.0 * m).max(1.0),
        (view.h as f64 - 2.0 * m).max(1.0),
    );
    let (bw, bh) = (x1 - x0, y1 - y0);
    let scale = match (bw > 0.0, bh > 0.0) {
        (true, true) => (aw / bw).min(ah / bh),
        (true, false) => aw / bw,
        (false, true) => ah / bh,
        (false, false) => 1.0,
    };
    Projection {
        right,
        up,
        back,
        scale,
        centre: [(x0 + x1) / 2.0, (y0 + y1) / 2.0],
        pixel_centre,
    }
}

/// A worker's depth and triangle-id buffers over the view area.
struct ZBuffer {
    depth: Vec<f32>,
    id: Vec<u32>,
}

/// Rasterizes faces `first..first + faces.len()` into `zb` (view area `w × h`).
fn rasterize(
    faces: &[[u32; 3]],
    first: u32,
    screen: &[[f32; 3]],
    w: usize,
    h: usize,
    zb: &mut ZBuffer,
) {
    let (wf, hf) = (w as f32, h as f32);
    for (k, f) in faces.iter().enumerate() {
        let (Some(&a), Some(&b), Some(&c)) = (
            screen.get(f[0] as usize),
            screen.get(f[1] as usize),
            screen.get(f[2] as usize),
        ) else {
            continue;
        };
        let mut area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        let (b, c) = if area < 0.0 {
            area = -area;
            (c, b)
        } else {
            (b, c)
        };
        // Zero, or NaN from a vertex that is not finite.
        if area.is_nan() || area <= 0.0 {
            continue;
        }
        let minx = a[0].min(b[0]).min(c[0]);
        let maxx = a[0].max(b[0]).max(c[0]);
        let miny = a[1].min(b[1]).min(c[1]);
        let maxy = a[1].max(b[1]).max(c[1]);
        // Pixels whose centres (px + ½) lie in the box.
        let x0 = (minx - 0.5).ceil().max(0.0);
        let x1 = (maxx - 0.5).floor().min(wf - 1.0);
        let y0 = (miny - 0.5).ceil().max(0.0);
        let y1 = (maxy - 0.5).floor().min(hf - 1.0);
        if !(x0 <= x1 && y0 <= y1) {
            continue;
        }
        let inv = 1.0 / area;
        // Edge functions e_i(p) = (q − p_i) × (p_j − p_i), stepped per pixel.
        let e = |p: [f32; 3], q: [f32; 3], x: f32, y: f32| {
            (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
        };
        let id = first + k as u32;
        let (x0, x1, y0, y1) = (x0 as usize, x1 as usize, y0 as usize, y1 as usize);
        // Steps of each edge function along x: −(q_y − p_y).
        let dx = [-(c[1] - b[1]), -(a[1] - c[1]), -(b[1] - a[1])];
        for py in y0..=y1 {
            let yc = py as f32 + 0.5;
            let xc = x0 as f32 + 0.5;
            let mut w0 = e(b, c, xc, yc);
            let mut w1 = e(c, a, xc, yc);
            let mut w2 = e(a, b, xc, yc);
            let row = py * w;
            for px in x0..=x1 {
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    let z = (w0 * a[2] + w1 * b[2] + w2 * c[2]) * inv;
                    let i = row + px;
                    if z > zb.depth[i] {
                        zb.depth[i] = z;
                        zb.id[i] = id;
                    }
                }
                w0 += dx[0];
                w1 += dx[1];
                w2 += dx[2];
            }
        }
    }
}

/// Renders `mesh` (physical coordinates) with material `names` for the legend, on the
/// current rayon pool.
pub fn render(mesh: &Mesh, names: &[String], opts: &RenderOptions) -> Rendered {
    let (w, h) = (opts.width as i64, opts.height as i64);
    let pairs = pairs_of(mesh);
    let name = |j: u8| {
        names
            .get(j as usize)
            .cloned()
            .unwrap_or_else(|| format!("material {j}"))
    };
    let mut entries = vec![Entry::new(
        Swatch::None,
        format!("view {}, {} triangles", opts.view.name(), mesh.faces.len()),
    )];
    for p in &pairs {
        entries.push(Entry::new(
            Swatch::Fill(pair_colour(p[0], p[1])),
            format!("{} | {}", name(p[0]), name(p[1])),
        ));
    }
    if !pairs.is_empty() {
        entries.push(Entry::new(Swatch::None, "darker: a face seen from behind"));
    }
    let mut lh = legend::height(&entries, w);
    if lh > h / 3 {
        lh = 0;
    }
    let view = Rect::new(0, 0, w, h - lh);
    let legend_rect = Rect::new(0, h - lh, w, lh);
    let proj = fit(mesh, opts.view, view);

    // Screen coordinates of every vertex, once.
    let screen: Vec<[f32; 3]> = mesh
        .vertices
        .par_iter()
        .map(|v| proj.project(v.map(f64::from)).map(|c| c as f32))
        .collect();

    let (vw, vh) = (view.w as usize, view.h as usize);
    let n = vw * vh;
    // One buffer pair per worker, as many as fit in 512 MiB.
    let budget = ((512usize << 20) / (8 * n.max(1))).max(1);
    let parts = rayon::current_num_threads().clamp(1, budget);
    let chunk = mesh.faces.len().div_ceil(parts).max(1);
    let mut buffers: Vec<ZBuffer> = mesh
        .faces
        .par_chunks(chunk)
        .enumerate()
        .map(|(p, faces)| {
            let mut zb = ZBuffer {
                depth: vec![f32::NEG_INFINITY; n],
                id: vec![NONE; n],
            };
            rasterize(faces, (p * chunk) as u32, &screen, vw, vh, &mut zb);
            zb
        })
        .collect();
    drop(screen);

    // Merge: the nearest wins; on equal depth the earlier chunk, whose ids are lower.
    let mut ids = match buffers.len() {
        0 => vec![NONE; n],
        _ => std::mem::take(&mut buffers[0].id),
    };
    if buffers.len() > 1 {
        let (first, rest) = buffers.split_at_mut(1);
        let depth0 = &first[0].depth;
        ids.par_chunks_mut(vw.max(1))
            .enumerate()
            .for_each(|(row, out)| {
                let o = row * vw;
                for (x, id) in out.iter_mut().enumerate() {
                    let mut best = depth0[o + x];
                    for b in rest.iter() {
                        if b.depth[o + x] > best {
                            best = b.depth[o + x];
                            *id = b.id[o + x];
                        }
                    }
                }
            });
    }
    drop(buffers);

    // Shading, once per covered pixel.
    let [right, up, back] = [proj.right, proj.up, proj.back];
    let light = {
        let l: [f64; 3] = std::array::from_fn(|a| back[a] + 0.45 * up[a] - 0.3 * right[a]);
        let n = dot(l, l).sqrt();
        l.map(|c| c / n)
    };
    let mut image = Image::new(opts.width, opts.height, BACKGROUND);
    let covered = image.pixels[..n]
        .par_chunks_mut(vw.max(1))
        .zip(ids.par_chunks(vw.max(1)))
        .map(|(out, ids)| {
            let mut c = 0u64;
            for (px, &id) in out.iter_mut().zip(ids) {
                if id == NONE {
                    continue;
                }
                c += 1;
                let f = mesh.faces[id as usize];
                let v = f.map(|i| mesh.vertices[i as usize].map(f64::from));
                let e1: [f64; 3] = std::array::from_fn(|a| v[1][a] - v[0][a]);
                let e2: [f64; 3] = std::array::from_fn(|a| v[2][a] - v[0][a]);
                let nrm = [
                    e1[1] * e2[2] - e1[2] * e2[1],
                    e1[2] * e2[0] - e1[0] * e2[2],
                    e1[0] * e2[1] - e1[1] * e2[0],
                ];
                let len = dot(nrm, nrm).sqrt();
                let mut k = if len > 0.0 {
                    AMBIENT + DIFFUSE * (dot(nrm, light) / len).abs()
                } else {
                    AMBIENT
                };
                if dot(nrm, back) < 0.0 {
                    k *= BACK_SIDE;
                }
                let (fr, bk) = (mesh.front[id as usize], mesh.back[id as usize]);
                *px = scale(pair_colour(fr, bk), k);
            }
            c
        })
        .sum();
    if lh > 0 {
        legend::draw(&mut image, legend_rect, &entries, LEGEND_BG, LEGEND_FG);
    }
    Rendered {
        image,
        projection: proj,
        view,
        legend: legend_rect,
        covered,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z: f32, front: u8, back: u8) -> Mesh {
        Mesh {
            vertices: vec![[0.0, 0.0, z], [2.0, 0.0, z], [2.0, 1.0, z], [0.0, 1.0, z]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            front: vec![front; 2],
            back: vec![back; 2],
        }
    }

    #[test]
    fn view_axes_are_right_handed_and_orthonormal() {
        for v in [View::Iso, View::X, View::Y, View::Z] {
            let [r, u, b] = v.axes();
            let cross = [
                r[1] * u[2] - r[2] * u[1],
                r[2] * u[0] - r[0] * u[2],
                r[0] * u[1] - r[1] * u[0],
            ];
            for a in 0..3 {
                assert!((cross[a] - b[a]).abs() < 1e-12, "{v:?}");
            }
            assert!((dot(r, r) - 1.0).abs() < 1e-12 && dot(r, u).abs() < 1e-12);
        }
    }

    #[test]
    fn a_square_seen_from_above_fills_its_fitted_box_without_cracks() {
        let mesh = square(0.0, 0, 1);
        let r = render(
            &mesh,
            &[],
            &RenderOptions {
                width: 100,
                height: 100,
                view: View::Z,
            },
        );
        assert_eq!(
            r.legend.h, 0,
            "a 2-line legend is more than a third of 100 px? no"
        );
        let lit: Vec<(i64, i64)> = (0..100)
            .flat_map(|y| (0..100).map(move |x| (x, y)))
            .filter(|&(x, y)| r.image.get(x, y) != Some(BACKGROUND))
            .collect();
        let (xs, ys): (Vec<i64>, Vec<i64>) = lit.iter().copied().unzip();
        let bbox = [
            *xs.iter().min().unwrap(),
            *xs.iter().max().unwrap(),
            *ys.iter().min().unwrap(),
            *ys.iter().max().unwrap(),
        ];
        // 2 × 1 fitted into 92 × 92 (margin 4): 92 × 46 pixels, centred.
        assert_eq!(bbox, [4, 95, 27, 72]);
        assert_eq!(
            lit.len(),
            92 * 46,
            "every pixel of the box, the diagonal included"
        );
        assert_eq!(r.covered, 92 * 46);
        // The normal (+z) faces the viewer: front-lit colour of pair (0, 1).
        let c = r.image.get(50, 50).unwrap();
        let base = pair_colour(0, 1);
        let k = c[0].max(c[1]).max(c[2]) as f64 / base[0].max(base[1]).max(base[2]) as f64;
        assert!(k > BACK_SIDE, "front side drawn at {k}");
    }
}
