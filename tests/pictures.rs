//! The pictures end to end (`ctmesh slice`, `ctmesh render`, `ctmesh info --histogram`):
//! PNGs decoded with the `png` crate and checked against the phantoms' analytic truth,
//! against meshes whose projections are known, and against the flags that asked for them.

mod common;

use std::path::Path;

use common::*;
use ctmesh::mesh::{Mesh, PlyFormat, write_ply};
use ctmesh::phantom::Scene;
use ctmesh::picture::histogram::{BAND_ALPHA, BAR, GRID, PLOT, PLOT_BG, WIDTH};
use ctmesh::picture::palette::{hue_of, material_colour, pair_colour, pair_hue};
use ctmesh::picture::raster::{Rgb, blend};
use ctmesh::picture::render::{BACKGROUND, RenderOptions, View, margin, render};

/// A decoded 8-bit RGB PNG.
struct Png {
    w: i64,
    h: i64,
    px: Vec<Rgb>,
}

impl Png {
    fn read(path: &Path) -> Png {
        let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut r = png::Decoder::new(std::io::BufReader::new(f))
            .read_info()
            .unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        let px = buf[..info.buffer_size()]
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        Png {
            w: info.width as i64,
            h: info.height as i64,
            px,
        }
    }

    fn at(&self, x: i64, y: i64) -> Rgb {
        self.px[(y * self.w + x) as usize]
    }
}

fn run_ok(args: &[&str]) {
    let (code, out, err) = ctmesh(args);
    assert_eq!(code, 0, "{args:?}\nstdout: {out}\nstderr: {err}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Axes of a slice: (across, down), as `ctmesh slice` documents them.
fn slice_axes(axis: usize) -> [usize; 2] {
    match axis {
        0 => [1, 2],
        1 => [0, 2],
        _ => [0, 1],
    }
}

/// The true interfaces of a phantom around one slice, in the slice picture's pixel units
/// (`(across, down)` pixel coordinates, and the distance off the plane, also in pixels):
/// the midpoints between neighbouring samples of different material, on a grid of `SUB`
/// samples per pixel in the plane and planes a quarter voxel apart within a voxel of it,
/// with their (sorted) material pair. `plane` holds those of the slice's own plane.
struct TrueInterface {
    pts: Vec<([f64; 3], [u8; 2])>,
    plane: Vec<([f64; 2], [u8; 2])>,
    /// `pts` by cell of `CELL` pixels, for queries within [`REACH`] pixels.
    grid: std::collections::HashMap<(i64, i64), Vec<u32>>,
}

const CELL: f64 = 4.0;
/// How far the distance queries look, in pixels; farther is reported as `∞`.
const REACH: f64 = 24.0;

const SUB: u64 = 2;
/// Planes each side of the slice, a quarter voxel apart.
const OFF: i64 = 4;

impl TrueInterface {
    fn of(scene: &Scene, axis: usize, index: u64, scale: u64) -> TrueInterface {
        assert_eq!(scene.spacing, [1.0; 3]);
        assert_eq!(scene.origin, [0.0; 3]);
        let [ua, va] = slice_axes(axis);
        let n = [scene.size[ua] * scale * SUB, scene.size[va] * scale * SUB];
        let nw = (2 * OFF + 1) as u64;
        // Sample (i, j, l) sits at pixel coordinate (i + ½)/SUB; voxel u = px/scale − ½;
        // plane l is (l − OFF)/4 voxel off the slice.
        let px = |i: u64| (i as f64 + 0.5) / SUB as f64;
        let vox = |p: f64| p / scale as f64 - 0.5;
        let off = |l: u64| (l as i64 - OFF) as f64 / 4.0;
        let at = |i: u64, j: u64, l: u64| ((l * n[1] + j) * n[0] + i) as usize;
        let mut mat = vec![0u8; (n[0] * n[1] * nw) as usize];
        for l in 0..nw {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let mut x = [0.0; 3];
                    x[axis] = index as f64 + off(l);
                    x[ua] = vox(px(i));
                    x[va] = vox(px(j));
                    mat[at(i, j, l)] = scene.material_at(x) as u8;
                }
            }
        }
        let mut pts = Vec::new();
        let mut plane = Vec::new();
        let s = scale as f64;
        for l in 0..nw {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let a = mat[at(i, j, l)];
                    for (di, dj, dl) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                        let (i2, j2, l2) = (i + di, j + dj, l + dl);
                        if i2 >= n[0] || j2 >= n[1] || l2 >= nw {
                            continue;
                        }
                        let b = mat[at(i2, j2, l2)];
                        if a != b {
                            let pair = [a.min(b), a.max(b)];
                            let m = [
                                (px(i) + px(i2)) / 2.0,
                                (px(j) + px(j2)) / 2.0,
                                (off(l) + off(l2)) / 2.0 * s,
                            ];
                            pts.push((m, pair));
                            if l == OFF as u64 && dl == 0 {
                                plane.push(([m[0], m[1]], pair));
                            }
                        }
                    }
                }
            }
        }
        assert!(!plane.is_empty(), "the slice crosses no interface");
        let mut grid: std::collections::HashMap<(i64, i64), Vec<u32>> = Default::default();
        for (k, (m, _)) in pts.iter().enumerate() {
            let key = ((m[0] / CELL).floor() as i64, (m[1] / CELL).floor() as i64);
            grid.entry(key).or_default().push(k as u32);
        }
        TrueInterface { pts, plane, grid }
    }

    /// The points within `r` (≤ [`REACH`]) pixels of the point `p` of the slice, in 3D,
    /// with their distances.
    fn within(&self, p: [f64; 2], r: f64) -> Vec<(f64, [u8; 2])> {
        assert!(r <= REACH);
        let c = ((p[0] / CELL).floor() as i64, (p[1] / CELL).floor() as i64);
        let k = (r / CELL).ceil() as i64;
        let mut out = Vec::new();
        for cy in c.1 - k..=c.1 + k {
            for cx in c.0 - k..=c.0 + k {
                for &i in self.grid.get(&(cx, cy)).into_iter().flatten() {
                    let (m, pair) = self.pts[i as usize];
                    let d = ((m[0] - p[0]).powi(2) + (m[1] - p[1]).powi(2) + m[2] * m[2]).sqrt();
                    if d <= r {
                        out.push((d, pair));
                    }
                }
            }
        }
        out
    }

    /// Distance (pixels) from the point `p` of the slice to the interface (of `pair`, if
    /// given), in 3D; `∞` beyond [`REACH`] or a voxel off the plane.
    fn dist(&self, p: [f64; 2], pair: Option<[u8; 2]>) -> f64 {
        self.within(p, REACH)
            .into_iter()
            .filter(|(_, q)| pair.is_none_or(|w| w == *q))
            .map(|(d, _)| d)
            .fold(f64::INFINITY, f64::min)
    }
}

fn pair_of(c: Rgb, n: u8) -> Option<[u8; 2]> {
    (1..n)
        .flat_map(|b| (0..b).map(move |a| [a, b]))
        .find(|p| pair_colour(p[0], p[1]) == c)
}

fn material_of(c: Rgb, n: u8) -> Option<u8> {
    (0..n).find(|&j| material_colour(j) == c)
}

/// What a slice picture's overlay looks like against the truth.
#[derive(Debug)]
struct Overlay {
    line_pixels: usize,
    /// Line pixels left out for lying near a triple junction.
    near_junction: usize,
    /// Line pixels farther than `tol` px from the interface of their own pair (in 3D: a
    /// section of a surface that grazes the plane may lie far from the plane's own
    /// crossing of it and still on the surface).
    far_lines: usize,
    worst_line: f64,
    /// Share of the true interface (away from junctions) with a line of its pair within
    /// 2 px.
    coverage: f64,
    marker_pixels: usize,
    /// Marker pixels farther than `tol` + the marker radius + half a voxel (a marker is
    /// the projection of a point up to half a voxel off the plane) from any interface.
    far_markers: usize,
    worst_marker: f64,
}

/// `junction`: leave out line pixels within that many pixels of two different true
/// interfaces (a triple junction, where the mesh may stray from both).
fn overlay(
    png: &Png,
    truth: &TrueInterface,
    slice: [i64; 2],
    n: u8,
    scale: f64,
    junction: Option<f64>,
    tol: f64,
) -> Overlay {
    let radius = (0.3 * scale).max(0.6);
    let mut lines: Vec<([f64; 2], [u8; 2])> = Vec::new();
    let mut o = Overlay {
        line_pixels: 0,
        near_junction: 0,
        far_lines: 0,
        worst_line: 0.0,
        coverage: 0.0,
        marker_pixels: 0,
        far_markers: 0,
        worst_marker: 0.0,
    };
    for y in 0..slice[1] {
        for x in 0..slice[0] {
            let c = png.at(x, y);
            let p = [x as f64 + 0.5, y as f64 + 0.5];
            if let Some(pair) = pair_of(c, n) {
                let d = truth.dist(p, Some(pair));
                o.line_pixels += 1;
                lines.push((p, pair));
                if let Some(r) = junction {
                    let near = truth.within(p, r);
                    if near.iter().any(|q| q.1 != near[0].1) {
                        o.near_junction += 1;
                        continue;
                    }
                }
                o.worst_line = o.worst_line.max(d);
                if d > tol {
                    o.far_lines += 1;
                }
            } else if material_of(c, n).is_some() {
                let d = truth.dist(p, None);
                o.marker_pixels += 1;
                o.worst_marker = o.worst_marker.max(d);
                if d > tol + radius + 0.5 * scale {
                    o.far_markers += 1;
                }
            } else {
                assert!(
                    c[0] == c[1] && c[1] == c[2],
                    "pixel ({x}, {y}) is {c:?}: neither grey nor overlay"
                );
            }
        }
    }
    // Converse: the true interface, one point per pixel it crosses, has a line of its
    // pair within 2 px.
    let mut seen = std::collections::HashSet::new();
    let (mut covered, mut total) = (0, 0);
    for (m, pair) in &truth.plane {
        if !seen.insert((m[0] as i64, m[1] as i64, *pair)) {
            continue;
        }
        if let Some(r) = junction
            && truth.within(*m, r).iter().any(|q| q.1 != *pair)
        {
            continue;
        }
        total += 1;
        let near = lines
            .iter()
            .any(|(p, q)| q == pair && (p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2) <= 4.0);
        covered += near as usize;
    }
    o.coverage = covered as f64 / total as f64;
    o
}

/// Checks the slice's greys: every voxel more than 3 voxels from the true interface shows
/// its material's value windowed to `[m_min − ε, m_max + ε]` (to within the noise), so
/// the values are read from the right plane in the right orientation. Returns how many
/// pixels were checked.
fn check_greys(png: &Png, case: &Case, axis: usize, index: u64, scale: u64) -> usize {
    let ms: Vec<ctmesh::materials::Material> = case
        .flags
        .iter()
        .filter(|f| f.contains('='))
        .map(|f| ctmesh::materials::parse_flag(f).unwrap())
        .collect();
    let lo = ms
        .iter()
        .map(|m| m.value - m.tol)
        .fold(f64::INFINITY, f64::min);
    let hi = ms
        .iter()
        .map(|m| m.value + m.tol)
        .fold(f64::NEG_INFINITY, f64::max);
    let [ua, va] = slice_axes(axis);
    let (w, h) = (case.scene.size[ua] * scale, case.scene.size[va] * scale);
    // Four noise deviations, and 6 greys for the blur tail and partial volumes.
    let noise = 4.0 * case.scene.noise_std() / (hi - lo) * 255.0 + 6.0;
    let mut checked = 0;
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let mut q = [0.0; 3];
            q[axis] = index as f64;
            q[ua] = (x / scale as i64) as f64;
            q[va] = (y / scale as i64) as f64;
            // A lower bound of the distance where not exact: only ever skips more voxels.
            if case.scene.distance_to_interface(q) <= 3.0 {
                continue;
            }
            let m = case.scene.material_at(q);
            let want = (case.scene.materials[m].value - lo) / (hi - lo) * 255.0;
            let c = png.at(x, y);
            assert!(
                c[0] == c[1] && c[1] == c[2] && (c[0] as f64 - want).abs() <= noise,
                "pixel ({x}, {y}) of material {m} is {c:?}, expected grey {want:.0}"
            );
            checked += 1;
        }
    }
    checked
}

/// The mean signed distance (voxels, negative inside material 1) of the marker pixels of
/// each colour of a two-material phantom: the `+n` half of a marker shows `label_plus`, so
/// the air half should lie outside the aluminium and the aluminium half inside.
fn marker_sides(png: &Png, case: &Case, axis: usize, index: u64, scale: u64) -> [f64; 2] {
    let [ua, va] = slice_axes(axis);
    let (w, h) = (case.scene.size[ua] * scale, case.scene.size[va] * scale);
    let mut sum = [0.0; 2];
    let mut n = [0usize; 2];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let Some(j) = material_of(png.at(x, y), 2) else {
                continue;
            };
            let mut q = [0.0; 3];
            q[axis] = index as f64;
            q[ua] = (x as f64 + 0.5) / scale as f64 - 0.5;
            q[va] = (y as f64 + 0.5) / scale as f64 - 0.5;
            sum[j as usize] += case.scene.signed_distance(q, 1);
            n[j as usize] += 1;
        }
    }
    assert!(n[0] > 20 && n[1] > 20, "marker halves {n:?}");
    [sum[0] / n[0] as f64, sum[1] / n[1] as f64]
}

#[test]
fn slice_lines_and_markers_lie_on_the_sphere_on_every_axis_and_with_mesh() {
    let case = phantom("sphere", Some([32, 32, 32]), None, None);
    let flags: Vec<&str> = case.flags.iter().map(String::as_str).collect();
    let vol = case.volume.display().to_string();
    for (axis, index) in [(2usize, None), (0, Some(13u64)), (1, Some(18))] {
        let out = case.path(&format!("slice{axis}.png"));
        let mut args = vec!["slice", vol.as_str(), "-o", s(&out), "--scale", "4", "-q"];
        args.extend(&flags);
        let ax = ["x", "y", "z"][axis];
        let idx = index.map(|i| i.to_string());
        args.extend(["--axis", ax]);
        if let Some(i) = &idx {
            args.extend(["--index", i.as_str()]);
        }
        run_ok(&args);
        let png = Png::read(&out);
        assert_eq!(png.w, 128);
        assert!(
            png.h > 128 && png.h < 128 + 120,
            "legend band of {} px",
            png.h - 160
        );
        let k = index.unwrap_or(16);
        let truth = TrueInterface::of(&case.scene, axis, k, 4);
        let o = overlay(&png, &truth, [128, 128], 2, 4.0, None, 2.0);
        eprintln!("sphere {ax} = {k}: {o:?}");
        assert!(check_greys(&png, &case, axis, k, 4) > 5000);
        let sides = marker_sides(&png, &case, axis, k, 4);
        eprintln!(
            "  marker halves: air at {:+.3}, aluminium at {:+.3} voxel",
            sides[0], sides[1]
        );
        // (The edge-points of a blurred sphere sit about σ²/R ≈ 0.1 voxel inside it.)
        assert!(
            sides[0] > 0.0 && sides[1] < 0.0 && sides[0] - sides[1] > 0.25,
            "{sides:?}"
        );
        assert!(o.line_pixels > 150, "{o:?}");
        assert_eq!(o.far_lines, 0, "{o:?}");
        assert!(o.coverage >= 0.97, "{o:?}");
        assert!(o.marker_pixels > 80, "{o:?}");
        assert_eq!(o.far_markers, 0, "{o:?}");
    }

    // --mesh draws the given mesh's section and no markers; --edge-points adds them.
    let mesh = case.path("sphere.ply");
    let edges = case.path("sphere_edges.ply");
    let (code, _, err) = case.extract(&mesh, &["--edge-points", s(&edges)]);
    assert_eq!(code, 0, "{err}");
    for with_points in [false, true] {
        let out = case.path("mesh.png");
        let mut args = vec!["slice", vol.as_str(), "-o", s(&out), "--scale", "4", "-q"];
        args.extend(&flags);
        args.extend(["--mesh", s(&mesh)]);
        if with_points {
            args.extend(["--edge-points", s(&edges)]);
        }
        run_ok(&args);
        let png = Png::read(&out);
        let truth = TrueInterface::of(&case.scene, 2, 16, 4);
        let o = overlay(&png, &truth, [128, 128], 2, 4.0, None, 2.0);
        eprintln!("sphere --mesh (edge-points {with_points}): {o:?}");
        assert!(
            o.line_pixels > 150 && o.far_lines == 0 && o.coverage >= 0.97,
            "{o:?}"
        );
        if with_points {
            assert!(o.marker_pixels > 80 && o.far_markers == 0, "{o:?}");
        } else {
            assert_eq!(o.marker_pixels, 0, "{o:?}");
        }
    }
}

#[test]
fn slice_of_three_materials_colours_each_interface_by_its_pair() {
    let case = phantom("three", Some([48, 48, 48]), None, None);
    let flags: Vec<&str> = case.flags.iter().map(String::as_str).collect();
    let vol = case.volume.display().to_string();
    for (axis, index) in [(2usize, 24u64), (0, 18)] {
        let out = case.path("three.png");
        let idx = index.to_string();
        let ax = ["x", "y", "z"][axis];
        let mut args = vec!["slice", vol.as_str(), "-o", s(&out), "--scale", "4", "-q"];
        args.extend(["--axis", ax, "--index", idx.as_str()]);
        args.extend(&flags);
        run_ok(&args);
        let png = Png::read(&out);
        assert_eq!(png.w, 192);
        let truth = TrueInterface::of(&case.scene, axis, index, 4);
        let pairs: std::collections::BTreeSet<[u8; 2]> = truth.plane.iter().map(|p| p.1).collect();
        assert!(
            pairs.len() >= 2,
            "the slice should cross several interfaces: {pairs:?}"
        );
        // Within 4 voxels of a triple junction the extracted mesh itself may stray from
        // both interfaces (the picture shows what the mesh is); away from them every line
        // pixel is within 3.25 px (0.8 voxel: the blur rounds the block's and the pin's
        // sharp rims, which the truth keeps and the curvature of the implicit functions
        // follows) of its own pair's interface.
        let o = overlay(&png, &truth, [192, 192], 3, 4.0, Some(16.0), 3.25);
        eprintln!("three {ax} = {index}: {o:?}");
        assert!(o.line_pixels > 250, "{o:?}");
        assert!(o.near_junction < o.line_pixels / 4, "{o:?}");
        assert_eq!(o.far_lines, 0, "{o:?}");
        assert!(o.coverage >= 0.9, "{o:?}");
        assert!(o.marker_pixels > 100, "{o:?}");
        assert!(
            (o.far_markers as f64) < 0.03 * o.marker_pixels as f64,
            "{o:?}"
        );
        assert!(check_greys(&png, &case, axis, index, 4) > 8000);
    }
}

/// Axis-aligned boxes, each of one material pair, as closed triangle meshes with outward
/// normals (front = `outside`, back = `inside`).
fn boxes(specs: &[([f32; 3], [f32; 3], u8, u8)]) -> Mesh {
    let mut m = Mesh::default();
    for &(lo, hi, inside, outside) in specs {
        let base = m.vertices.len() as u32;
        for i in 0..8 {
            m.vertices.push([
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]);
        }
        for q in [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ] {
            for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                m.faces.push(t.map(|v| base + v));
                m.front.push(outside);
                m.back.push(inside);
            }
        }
    }
    m
}

/// Pixels of the view area counted by the pair whose hue is nearest (within 6°), over
/// every pair of `n` materials; panics on a coloured pixel near none of them.
fn hue_counts(png: &Png, view_h: i64, n: u8) -> Vec<([u8; 2], usize)> {
    let pairs: Vec<[u8; 2]> = (1..n).flat_map(|b| (0..b).map(move |a| [a, b])).collect();
    let mut counts = vec![0usize; pairs.len()];
    for y in 0..view_h {
        for x in 0..png.w {
            let c = png.at(x, y);
            if c == BACKGROUND {
                continue;
            }
            let h = hue_of(c).unwrap_or_else(|| panic!("grey {c:?} at ({x}, {y}) in the view"));
            let (k, d) = pairs
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let d = (h - pair_hue(p[0], p[1])).abs();
                    (k, d.min(360.0 - d))
                })
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            assert!(d < 6.0, "hue {h} at ({x}, {y}) is no pair's");
            counts[k] += 1;
        }
    }
    pairs.into_iter().zip(counts).collect()
}

#[test]
fn render_shows_each_pair_of_the_mesh_and_no_other() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = boxes(&[
        ([0.0, 0.0, 0.0], [3.0, 3.0, 3.0], 1, 0),
        ([5.0, 0.0, 0.0], [8.0, 3.0, 3.0], 0, 2),
        ([10.0, 0.0, 0.0], [13.0, 3.0, 3.0], 3, 1),
    ]);
    let p = dir.path().join("boxes.ply");
    write_ply(&p, &mesh, PlyFormat::BinaryLittleEndian).unwrap();
    let out = dir.path().join("boxes.png");
    run_ok(&["render", s(&p), "-o", s(&out), "--size", "480,320", "-q"]);
    let png = Png::read(&out);
    assert_eq!((png.w, png.h), (480, 320));
    let r = render(
        &mesh,
        &[],
        &RenderOptions {
            width: 480,
            height: 320,
            view: View::Iso,
        },
    );
    assert_eq!(
        png.px, r.image.pixels,
        "the PNG holds what the library drew"
    );
    let counts = hue_counts(&png, r.view.h, 4);
    eprintln!("{counts:?}");
    for (pair, c) in counts {
        let present = [[0, 1], [0, 2], [1, 3]].contains(&pair);
        if present {
            assert!(c > 2000, "pair {pair:?}: {c} pixels");
        } else {
            assert_eq!(c, 0, "pair {pair:?} is not in the mesh");
        }
    }

    // A phantom's mesh: every visible pair of its three materials, nothing else.
    let case = phantom("three", Some([40, 40, 40]), None, None);
    let m = case.mesh("three.ply", &[]);
    let out = case.path("three.png");
    run_ok(&[
        "render",
        s(&case.path("three.ply")),
        "-o",
        s(&out),
        "--size",
        "320,240",
        "-q",
    ]);
    let png = Png::read(&out);
    let r = render(
        &m,
        &[],
        &RenderOptions {
            width: 320,
            height: 240,
            view: View::Iso,
        },
    );
    assert_eq!(png.px, r.image.pixels);
    let counts = hue_counts(&png, r.view.h, 3);
    eprintln!("three: {counts:?}");
    assert!(counts[0].1 > 5000, "air | aluminium: {counts:?}");
    assert!(counts[1].1 > 300, "air | steel: {counts:?}");
}

/// The bounding box of the non-background pixels of the view area.
fn silhouette(png: &Png, view_h: i64) -> [i64; 4] {
    let mut b = [i64::MAX, i64::MIN, i64::MAX, i64::MIN];
    for y in 0..view_h {
        for x in 0..png.w {
            if png.at(x, y) != BACKGROUND {
                b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
            }
        }
    }
    b
}

/// The pixel box the documented fit gives a bounding box of `bw × bh` (physical) in a
/// view of `vw × vh` pixels: scaled by min((vw − 2m)/bw, (vh − 2m)/bh), centred; the
/// pixels whose centres fall inside.
fn fitted(bw: f64, bh: f64, vw: i64, vh: i64) -> [i64; 4] {
    let m = margin(vw, vh);
    let s = ((vw as f64 - 2.0 * m) / bw).min((vh as f64 - 2.0 * m) / bh);
    let (cx, cy) = (vw as f64 / 2.0, vh as f64 / 2.0);
    let (x0, x1) = (cx - bw * s / 2.0, cx + bw * s / 2.0);
    let (y0, y1) = (cy - bh * s / 2.0, cy + bh * s / 2.0);
    [
        (x0 - 0.5).ceil() as i64,
        (x1 - 0.5).floor() as i64,
        (y0 - 0.5).ceil() as i64,
        (y1 - 0.5).floor() as i64,
    ]
}

#[test]
fn axis_views_show_the_projected_bounding_box() {
    let dir = tempfile::tempdir().unwrap();
    // An L of two boxes, extents 10 × 6 × 2: every view has its own aspect.
    let mesh = boxes(&[
        ([0.0, 0.0, 0.0], [10.0, 2.0, 2.0], 1, 0),
        ([0.0, 2.0, 0.0], [2.0, 6.0, 1.0], 2, 0),
    ]);
    let p = dir.path().join("l.ply");
    write_ply(&p, &mesh, PlyFormat::Ascii).unwrap();
    let case = phantom("three", Some([40, 36, 32]), None, None);
    let three = case.mesh("three.ply", &[]);
    for (name, m, path) in [
        ("L", &mesh, p.clone()),
        ("three", &three, case.path("three.ply")),
    ] {
        let lo: [f64; 3] = std::array::from_fn(|a| {
            m.vertices
                .iter()
                .map(|v| v[a] as f64)
                .fold(f64::INFINITY, f64::min)
        });
        let hi: [f64; 3] = std::array::from_fn(|a| {
            m.vertices
                .iter()
                .map(|v| v[a] as f64)
                .fold(f64::NEG_INFINITY, f64::max)
        });
        for (view, flag, across, up) in [
            (View::X, "x", 1, 2),
            (View::Y, "y", 0, 2),
            (View::Z, "z", 0, 1),
        ] {
            let out = dir.path().join(format!("{name}_{flag}.png"));
            run_ok(&[
                "render",
                s(&path),
                "-o",
                s(&out),
                "--size",
                "400,300",
                "--view",
                flag,
                "-q",
            ]);
            let png = Png::read(&out);
            assert_eq!((png.w, png.h), (400, 300));
            // The legend band's height, from the library (it is drawn below the view).
            let r = render(
                m,
                &[],
                &RenderOptions {
                    width: 400,
                    height: 300,
                    view,
                },
            );
            assert_eq!(png.px, r.image.pixels);
            let got = silhouette(&png, r.view.h);
            let want = fitted(hi[across] - lo[across], hi[up] - lo[up], 400, r.view.h);
            eprintln!("{name} view {flag}: silhouette {got:?}, projected box {want:?}");
            for k in 0..4 {
                assert!(
                    (got[k] - want[k]).abs() <= 1,
                    "{name} view {flag}: {got:?} vs {want:?}"
                );
            }
        }
    }
}

#[test]
fn histogram_bands_sit_at_the_given_values() {
    let case = phantom("three", Some([32, 32, 32]), None, None);
    let out = case.path("h.png");
    let vol = case.volume.display().to_string();
    let (code, json, err) = ctmesh(&[
        "info",
        &vol,
        "--histogram",
        s(&out),
        "-m",
        "low=5000+-1000",
        "-m",
        "high=20000+-2500",
        "--json",
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&json).unwrap();
    let (lo, hi) = (
        j["histogram"]["lo"].as_f64().unwrap(),
        j["histogram"]["hi"].as_f64().unwrap(),
    );
    let png = Png::read(&out);
    assert_eq!(png.w, WIDTH as i64);
    assert!(png.h > PLOT.y + PLOT.h);
    // The axis spans the histogram and both bands; both bands are inside the data here.
    let (alo, ahi) = (lo.min(4000.0), hi.max(22500.0));
    let x_of = |v: f64| PLOT.x as f64 + (v - alo) / (ahi - alo) * PLOT.w as f64;
    let y = PLOT.y + 2;
    for (j, (m, t)) in [(5000.0, 1000.0), (20000.0, 2500.0)]
        .into_iter()
        .enumerate()
    {
        let tints: Vec<Rgb> = [PLOT_BG, GRID, BAR]
            .iter()
            .map(|&u| blend(material_colour(j as u8), u, BAND_ALPHA))
            .collect();
        let cols: Vec<i64> = (0..png.w)
            .filter(|&x| tints.contains(&png.at(x, y)))
            .collect();
        assert!(!cols.is_empty(), "band {j} not drawn");
        let (a, b) = (cols[0], *cols.last().unwrap());
        assert_eq!(cols.len() as i64, b - a + 1, "band {j} has gaps");
        let (wa, wb) = (x_of(m - t), x_of(m + t));
        eprintln!("band {j}: columns {a}..={b}, expected {wa:.1}..{wb:.1}");
        assert!((a as f64 - wa).abs() <= 1.0 && (b as f64 + 1.0 - wb).abs() <= 1.0);
        // Every row of the plot is shaded across the band.
        for yy in PLOT.y..PLOT.y + PLOT.h {
            let c = png.at((a + b) / 2, yy);
            assert!(tints.contains(&c), "row {yy} of band {j}: {c:?}");
        }
    }

    // Without -m the bands are the materials `info` suggests.
    let out2 = case.path("h2.png");
    run_ok(&["info", &vol, "--histogram", s(&out2), "-q"]);
    let png = Png::read(&out2);
    let (code, json, _) = ctmesh(&["info", &vol, "--json", "-q"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&json).unwrap();
    let sugg = j["suggested"].as_array().unwrap();
    let (mut alo, mut ahi) = (lo, hi);
    for m in sugg {
        let (v, t) = (m["value"].as_f64().unwrap(), m["tol"].as_f64().unwrap());
        alo = alo.min(v - t);
        ahi = ahi.max(v + t);
    }
    let values: Vec<f64> = sugg.iter().map(|m| m["value"].as_f64().unwrap()).collect();
    assert!(!values.is_empty());
    for (k, &v) in values.iter().enumerate() {
        let x = (PLOT.x as f64 + (v - alo) / (ahi - alo) * PLOT.w as f64) as i64;
        let tint = blend(material_colour(k as u8), PLOT_BG, BAND_ALPHA);
        let bar = blend(material_colour(k as u8), BAR, BAND_ALPHA);
        let c = png.at(x, PLOT.y + 2);
        assert!(c == tint || c == bar, "no band {k} at x {x}: {c:?}");
    }
}

#[test]
fn pictures_have_the_size_asked_for() {
    let case = phantom("sphere", Some([40, 32, 24]), None, None);
    let flags: Vec<&str> = case.flags.iter().map(String::as_str).collect();
    let vol = case.volume.display().to_string();
    // (axis, scale flag, expected slice area): y shows x across and z down.
    for (axis, scale, want) in [
        ("z", Some("3"), [120, 96]),
        ("y", Some("2"), [80, 48]),
        ("x", None, [32 * 22, 24 * 22]),
        ("z", None, [40 * 16, 32 * 16]),
    ] {
        let out = case.path("size.png");
        let mut args = vec!["slice", vol.as_str(), "-o", s(&out), "--axis", axis, "-q"];
        args.extend(&flags);
        if let Some(sc) = scale {
            args.extend(["--scale", sc]);
        }
        run_ok(&args);
        let png = Png::read(&out);
        assert_eq!(png.w, want[0], "{axis} {scale:?}");
        // The slice fills the top rows; below it is the legend band (greys and swatches).
        assert!(
            png.h > want[1] && png.h < want[1] + 160,
            "{axis} {scale:?}: {}",
            png.h
        );
        assert!(want[0].min(want[1]) >= 512 || scale.is_some());
    }
    let m = boxes(&[([0.0; 3], [1.0; 3], 1, 0)]);
    let p = case.path("cube.ply");
    write_ply(&p, &m, PlyFormat::BinaryLittleEndian).unwrap();
    for (size, want) in [
        ("333,222", (333, 222)),
        ("16,16", (16, 16)),
        ("2000,90", (2000, 90)),
    ] {
        let out = case.path("r.png");
        run_ok(&["render", s(&p), "-o", s(&out), "--size", size, "-q"]);
        let png = Png::read(&out);
        assert_eq!((png.w, png.h), want, "--size {size}");
    }
    let out = case.path("r.png");
    run_ok(&["render", s(&p), "-o", s(&out), "-q"]);
    let png = Png::read(&out);
    assert_eq!((png.w, png.h), (1024, 768), "the default size");
}

fn one_line(stderr: &str) -> &str {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    lines[0]
}

#[test]
fn bad_picture_flags_give_one_line_and_leave_no_file() {
    let case = phantom("sphere", Some([16, 16, 16]), None, None);
    let vol = case.volume.display().to_string();
    let m = boxes(&[([0.0; 3], [1.0; 3], 1, 0)]);
    let good = case.path("cube.ply");
    write_ply(&good, &m, PlyFormat::BinaryLittleEndian).unwrap();
    let junk = case.path("junk.ply");
    std::fs::write(&junk, "solid not a ply\nfacet normal 0 0 1\n").unwrap();
    let text = case.path("mesh.txt");
    std::fs::write(&text, "ply\n").unwrap();
    let out = case.path("out.png");
    let o = s(&out).to_string();
    let mut flags: Vec<String> = case.flags.clone();
    flags.insert(0, vol.clone());
    let with = |cmd: &str, extra: &[&str]| -> Vec<String> {
        let mut a = vec![cmd.to_string()];
        if cmd == "slice" {
            a.extend(flags.iter().cloned());
        }
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let cases: Vec<(Vec<String>, &str)> = vec![
        (with("slice", &["-o", &o, "--axis", "w"]), "--axis"),
        (with("slice", &["-o", &o, "--index", "16"]), "--index"),
        (
            with("slice", &["-o", &o, "--axis", "x", "--index", "99"]),
            "--index",
        ),
        (with("slice", &["-o", &o, "--scale", "0"]), "--scale"),
        (with("slice", &["-o", &o, "--scale", "5000"]), "--scale"),
        (with("slice", &["-o", &o, "--mesh", s(&junk)]), "junk.ply"),
        (with("slice", &["-o", &o, "--mesh", s(&text)]), "--mesh"),
        (
            with(
                "slice",
                &["-o", &o, "--mesh", s(&good), "--edge-points", s(&junk)],
            ),
            "--edge-points",
        ),
        (
            with("slice", &["-o", &o, "--edge-points", s(&junk)]),
            "--mesh",
        ),
        (with("slice", &["-o", &o, "--psf", "-1"]), "--psf"),
        (with("slice", &["-o", &o, "--slab", "1"]), "--slab"),
        (
            with("slice", &["-o", s(&case.path("out.jpg"))]),
            "-o/--output",
        ),
        (
            with("render", &[s(&good), "-o", &o, "--size", "0,10"]),
            "--size",
        ),
        (
            with("render", &[s(&good), "-o", &o, "--size", "100"]),
            "--size",
        ),
        (with("render", &[s(&junk), "-o", &o]), "junk.ply"),
        (with("render", &[s(&text), "-o", &o]), "mesh.txt"),
        (
            with("render", &[s(&good), "-o", &o, "--view", "top"]),
            "--view",
        ),
        (
            with("render", &[s(&case.path("none.ply")), "-o", &o]),
            "none.ply",
        ),
        (
            with("info", &[&vol, "--histogram", s(&case.path("h.gif"))]),
            "--histogram",
        ),
        (with("info", &[&vol, "-m", "a=1+-1"]), "-m/--material"),
        (with("info", &[&vol, "--histogram", &o, "-m", "a=1"]), "a=1"),
    ];
    for (args, name) in cases {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = ctmesh(&refs);
        assert_ne!(code, 0, "{args:?} succeeded");
        let line = one_line(&err);
        assert!(
            line.contains(name),
            "{args:?}: '{line}' does not name {name}"
        );
        let left: Vec<String> = std::fs::read_dir(case.dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".png") || n.ends_with(".part") || n.ends_with(".jpg"))
            .collect();
        assert!(left.is_empty(), "{args:?} left {left:?}");
    }
}
