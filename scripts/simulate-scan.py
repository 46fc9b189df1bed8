#!/usr/bin/env python3
"""Scans a ctmesh phantom scene like a real CT scanner, with RTK, and writes the reconstruction.

    python3 scripts/simulate-scan.py PRESET -o OUT.nrrd [options]
    python3 scripts/simulate-scan.py --scene X.truth.json -o OUT.nrrd [options]
    python3 scripts/simulate-scan.py --list

Writes OUT.nrrd (u16, gzip, spacing 1, origin 0: truth coordinates are voxel indices) and
OUT.truth.json beside it, in the schema of ctmesh's `Truth` (src/phantom/mod.rs), with the
material values and tolerances *measured* on the reconstruction.

What it models
--------------
1. The scene's analytic primitives (sphere, box, cylinder, plate, shell, half-space; priority
   and background exactly as `Scene::material_at`) voxelised on a grid `--supersample` times
   finer per axis (default 3).
2. Attenuation: NIST-XCOM-like mass attenuation coefficients (total, with coherent) of air,
   PMMA ("plastic"), aluminium and iron ("steel"), log-log interpolated, times the densities,
   in 1/mm, times the voxel size `--voxel-mm`. A polychromatic spectrum: Kramers' law
   (kVp − E)/E photons per keV, through `--filter-al`/`--filter-cu` mm of filtration,
   energy-weighted (an energy-integrating detector), cut into `--bins` energy bins; or
   `--mono E` for one energy. Air is taken as vacuum (its μ is < 1e-4/mm).
3. Forward projection with RTK's Joseph projector of each material's supersampled indicator
   map (the path length through each material; projection is linear, so the per-bin line
   integral Σ_m μ_m(E_b)·L_m is exactly the projection of that bin's attenuation map, at a
   cost per material instead of per bin), onto a detector `--det-supersample` times finer
   than its pixels (the pixel aperture is integrated), for a circular cone-beam orbit
   (`--geometry cone`: source-isocentre distance from `--cone-angle`, magnification
   `--magnification`) or parallel beam (RTK's SDD = 0), over 360°.
4. Physics on the projections: primary I = Σ_b w_b·exp(−p_b); detector blur (Gaussian,
   `--detector-blur` pixels) on the fine detector, then binning to pixels; scatter
   S = `--scatter` × (the primary's attenuated fraction 1 − I, blurred by a Gaussian of 15 % of
   the detector width): it is zero where nothing is in the beam, like a flat field; Poisson
   noise at `--i0` photons per pixel (seeded numpy PCG64); p = −ln(max(N, 1)/I0).
5. Reconstruction with RTK's FDK (`FDKConeBeamReconstructionFilter`; Hann window cut at
   `--hann` of Nyquist; for parallel geometry the same filter does parallel FBP), on the
   phantom's grid. The rotation axis is the volume's z axis through its centre.
6. Field of view: voxels outside the reconstruction cylinder (radius `--fov`, default half the
   smaller in-plane size) and, for cone beam, outside the double cone that every projection
   sees, are set to 0, as scanners do.
7. Scanner units: u16 = clip(round(offset + scale·μ[1/mm]), 0, 65535), `--offset` 1000 (air),
   `--scale` by default auto-ranged like a scanner: the densest material's reconstructed level
   (median of its deep voxels) maps to `--top` (30000).

The truth: materials' `value` is the median of the reconstruction's voxels at least 3 voxels
from any interface (inside the field of view); `tolerances` max(3 × robust std, half the
2–98 % range) of those voxels, at most 45 % of the gap to the nearest other material;
`noise_std` the robust std of the background's deep voxels; `psf` the system blur: the
isotropic Gaussian σ (voxels) that best fits an ideal
reconstruction of the same scan (monochromatic at the spectrum's mean energy, no scatter, no
noise) near the interfaces when applied to the partial-volume rendering of the scene (ctmesh's
"sampled" model); `noise` 0 (the noise is in the data).

What it does not model
----------------------
Focal-spot blur, detector lag, ring artefacts (ideal gain correction), the detector's energy
response and Swank noise, correlated detector noise (the blur is applied before the Poisson
noise), electronic noise, K-edges inside a bin, Compton-scatter physics (scatter is a smooth
heuristic), rotation-axis misalignment, motion, and any beam-hardening or metal-artefact
correction (there is none: that is the point). Materials other than the four above are mapped
to the nearest of them by name or by value rank (`--kind NAME=KIND` to set one).

Deterministic for a given `--seed` (RTK's projector and FDK are deterministic; checked by
hashing two runs).
"""

import argparse
import json
import math
import os
import time

import numpy as np
from scipy import ndimage

# --------------------------------------------------------------------------------------------
# Attenuation data: mass attenuation coefficient μ/ρ (cm²/g, total with coherent scattering),
# NIST XCOM / X-ray mass attenuation tables (rounded), and densities (g/cm³).

ENERGIES = np.array([15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0, 150.0, 200.0])
MU_RHO = {
    "air": [1.614, 0.7779, 0.3538, 0.2485, 0.2080, 0.1875, 0.1662, 0.1541, 0.1356, 0.1233],
    "plastic": [1.154, 0.5714, 0.3032, 0.2350, 0.2074, 0.1924, 0.1751, 0.1641, 0.1456, 0.1328],
    "aluminium": [7.955, 3.441, 1.128, 0.5685, 0.3681, 0.2778, 0.2018, 0.1704, 0.1378, 0.1223],
    "steel": [57.08, 25.68, 8.176, 3.629, 1.958, 1.205, 0.5952, 0.3717, 0.1964, 0.1460],
    "copper": [74.05, 33.79, 10.92, 4.862, 2.613, 1.593, 0.7630, 0.4584, 0.2217, 0.1559],
}
DENSITY = {"air": 1.205e-3, "plastic": 1.19, "aluminium": 2.699, "steel": 7.874, "copper": 8.96}
KIND_ORDER = ["air", "plastic", "aluminium", "steel"]


def mu_per_mm(kind, energy_kev):
    """Linear attenuation coefficient in 1/mm at the given energies (log-log interpolation)."""
    e = np.clip(np.asarray(energy_kev, dtype=float), ENERGIES[0], ENERGIES[-1])
    mr = np.exp(np.interp(np.log(e), np.log(ENERGIES), np.log(MU_RHO[kind])))
    return mr * DENSITY[kind] / 10.0


def kind_of_name(name):
    n = name.lower()
    if n in ("air", "vacuum", "void") or n.startswith("air"):
        return "air"
    if any(s in n for s in ("plast", "pmma", "pom", "poly", "abs", "resin", "nylon", "peek")):
        return "plastic"
    if n.startswith("al") or "alu" in n:
        return "aluminium"
    if any(s in n for s in ("steel", "iron", "fe", "inconel", "metal")):
        return "steel"
    return None


def spectrum(args):
    """(bin energies keV, signal weights summing to 1, description)."""
    if args.mono is not None:
        return np.array([args.mono]), np.array([1.0]), f"monochromatic {args.mono:g} keV"
    kvp, nb = args.kvp, args.bins
    if nb < 2:
        raise SystemExit("--bins: a polychromatic spectrum needs at least 2 bins (or --mono E)")
    lo = 15.0
    e = np.linspace(lo, kvp, 2000, endpoint=False) + (kvp - lo) / 4000
    photons = (kvp - e) / e  # Kramers, per keV
    filt = np.exp(-mu_per_mm("aluminium", e) * args.filter_al - mu_per_mm("copper", e) * args.filter_cu)
    signal = photons * filt * e  # energy-integrating detector
    edges = np.linspace(lo, kvp, nb + 1)
    energies, weights = [], []
    for b in range(nb):
        m = (e >= edges[b]) & (e < edges[b + 1])
        s = signal[m].sum()
        weights.append(s)
        energies.append((signal[m] * e[m]).sum() / s if s > 0 else e[m].mean())
    w = np.array(weights)
    keep = w > 1e-4 * w.sum()
    w = w[keep] / w[keep].sum()
    en = np.array(energies)[keep]
    desc = (f"{kvp:g} kVp, {args.filter_al:g} mm Al + {args.filter_cu:g} mm Cu, {len(en)} bins "
            f"(mean {float((w * en).sum()):.1f} keV)")
    return en, w, desc


# --------------------------------------------------------------------------------------------
# Scene geometry: material_at for the ctmesh shape types, in numpy.

def rotation_axes(deg):
    a, b, c = np.radians(deg)
    sa, ca, sb, cb, sc, cc = math.sin(a), math.cos(a), math.sin(b), math.cos(b), math.sin(c), math.cos(c)
    r = [[cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
         [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
         [-sb, cb * sa, cb * ca]]
    return [[r[0][j], r[1][j], r[2][j]] for j in range(3)]


def unit(v):
    v = np.asarray(v, dtype=float)
    return list(v / np.linalg.norm(v))


def contains(p, x, y, z):
    """Boolean mask of points strictly inside primitive p (the Rust `Shape::contains`)."""
    t = p["type"]
    if t == "sphere":
        c = p["centre"]
        return (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 < p["radius"] ** 2
    if t == "box":
        c, h, ax = p["centre"], p["half_size"], p["axes"]
        m = None
        for a in range(3):
            d = np.abs(ax[a][0] * (x - c[0]) + ax[a][1] * (y - c[1]) + ax[a][2] * (z - c[2])) < h[a]
            m = d if m is None else (m & d)
        return m
    if t == "cylinder":
        a, b, r = np.asarray(p["a"], float), np.asarray(p["b"], float), p["radius"]
        axis = b - a
        ln = np.linalg.norm(axis)
        u = axis / ln
        px, py, pz = x - a[0], y - a[1], z - a[2]
        tt = px * u[0] + py * u[1] + pz * u[2]
        rho2 = np.maximum(px * px + py * py + pz * pz - tt * tt, 0.0)
        return (np.sqrt(rho2) < r) & (np.abs(tt - ln / 2) < ln / 2)
    if t == "plate":
        n, lo, hi = p["normal"], p["bounds_min"], p["bounds_max"]
        h = n[0] * x + n[1] * y + n[2] * z - p["offset"]
        m = np.abs(h) < p["thickness"] / 2
        for q, a in ((x, 0), (y, 1), (z, 2)):
            m &= (q > lo[a]) & (q < hi[a])
        return m
    if t == "shell":
        c = p["centre"]
        r = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
        ri, ro = p["inner_radius"], p["outer_radius"]
        return np.abs(r - (ro + ri) / 2) < (ro - ri) / 2
    if t == "half_space":
        n = p["normal"]
        return n[0] * x + n[1] * y + n[2] * z < p["offset"]
    raise SystemExit(f"unknown shape type '{t}'")


def material_at(scene, x, y, z):
    """Material index at points (arrays of one shape): the highest priority containing
    primitive, the later one on ties; the background outside all."""
    lab = np.full(np.broadcast(x, y, z).shape, scene.get("background", 0), dtype=np.uint8)
    best = np.full(lab.shape, -np.inf)
    for p in scene["primitives"]:
        pr = p.get("priority", 0)
        m = contains(p, x, y, z) & (pr >= best)
        lab[m] = p["material"]
        best[m] = pr
    return lab


def voxelise(scene, ss):
    """Fine labels (nx·ss, ny·ss, nz·ss) at sub-voxel centres, and labels at voxel centres."""
    nx, ny, nz = scene["size"]
    org, sp = scene.get("origin", [0, 0, 0]), scene.get("spacing", [1, 1, 1])
    f = [org[a] + (np.arange(scene["size"][a] * ss) + 0.5) / ss * sp[a] - 0.5 * sp[a] for a in range(3)]
    fine = np.empty((nx * ss, ny * ss, nz * ss), dtype=np.uint8)
    X, Y = np.meshgrid(f[0], f[1], indexing="ij")
    for k in range(nz * ss):
        fine[:, :, k] = material_at(scene, X, Y, np.full_like(X, f[2][k]))
    c = [org[a] + np.arange(scene["size"][a]) * sp[a] for a in range(3)]
    CX, CY, CZ = np.meshgrid(c[0], c[1], c[2], indexing="ij")
    centre = material_at(scene, CX, CY, CZ)
    return fine, centre


# --------------------------------------------------------------------------------------------
# Presets: scenes in the truth schema, sized by N (the cubic volume edge).

def mat(*names):
    return [{"name": n, "value": float(1000 + 1000 * i)} for i, n in enumerate(names)]


def box(c, h, deg=(0, 0, 0), m=1, pr=0):
    return {"type": "box", "centre": list(map(float, c)), "half_size": list(map(float, h)),
            "axes": rotation_axes(deg), "material": m, "priority": pr}


def cyl(a, b, r, m=1, pr=0):
    return {"type": "cylinder", "a": list(map(float, a)), "b": list(map(float, b)),
            "radius": float(r), "material": m, "priority": pr}


def sph(c, r, m=1, pr=0):
    return {"type": "sphere", "centre": list(map(float, c)), "radius": float(r), "material": m, "priority": pr}


def shell(c, ri, ro, m=1, pr=0):
    return {"type": "shell", "centre": list(map(float, c)), "inner_radius": float(ri),
            "outer_radius": float(ro), "material": m, "priority": pr}


def plate(point, normal, t, lo, hi, m=1, pr=0):
    n = unit(normal)
    return {"type": "plate", "normal": n, "offset": float(np.dot(n, point)), "thickness": float(t),
            "bounds_min": list(map(float, lo)), "bounds_max": list(map(float, hi)), "material": m, "priority": pr}


def preset_plastic_block(n):
    c = (n - 1) / 2
    s = n / 48
    return mat("air", "plastic"), [box((c + 0.3, c - 0.2, c + 0.1), (12 * s, 9 * s, 13 * s), (0, 0, 12))], 0.25


def preset_al_cylinder(n):
    c = (n - 1) / 2
    s = n / 48
    return mat("air", "aluminium"), [cyl((c + 0.35, c - 0.25, c - 15 * s), (c + 0.35, c - 0.25, c + 15 * s), 14 * s)], 0.1


def preset_plastic_al(n):
    c = (n - 1) / 2
    s = n / 48
    return mat("air", "plastic", "aluminium"), [
        cyl((c + 0.2, c - 0.3, c - 17 * s), (c + 0.2, c - 0.3, c + 17 * s), 20 * s, m=1),
        box((c - 0.4, c + 0.3, c + 0.2), (8 * s, 7 * s, 11 * s), (0, 0, 20), m=2, pr=1),
    ], 0.15


def preset_cupping(n):
    c = (n - 1) / 2
    s = n / 64
    return mat("air", "aluminium"), [cyl((c + 0.3, c - 0.2, c - 22 * s), (c + 0.3, c - 0.2, c + 22 * s), 26 * s)], 0.4


def preset_steel_in_plastic(n):
    c = (n - 1) / 2
    s = n / 64
    prims = [box((c, c, c), (19 * s, 17 * s, 22 * s), (0, 0, 7), m=1)]
    # a steel pin (thick enough for deep voxels) and a steel staple (a U of thin wire)
    prims.append(cyl((c - 8 * s, c + 2 * s, c - 18 * s), (c - 8 * s, c + 2.6 * s, c + 18 * s), 3.6 * s, m=2, pr=1))
    w = 1.4 * s
    x0, x1, yy, z0, z1 = c + 5 * s, c + 12 * s, c - 6 * s, c - 12 * s, c + 12 * s
    prims += [cyl((x0, yy, z0), (x0, yy, z1), w, m=2, pr=1), cyl((x1, yy, z0), (x1, yy, z1), w, m=2, pr=1),
              cyl((x0 - w, yy, z1), (x1 + w, yy, z1), w, m=2, pr=1)]
    return mat("air", "plastic", "steel"), prims, 0.2


def preset_steel_in_al(n):
    c = (n - 1) / 2
    s = n / 64
    prims = [cyl((c + 0.2, c - 0.3, c - 22 * s), (c + 0.2, c - 0.3, c + 22 * s), 22 * s, m=1),
             cyl((c - 7 * s, c + 4 * s, c - 16 * s), (c - 7 * s, c + 4 * s, c + 16 * s), 4 * s, m=2, pr=1),
             sph((c + 9 * s, c - 6 * s, c + 3 * s), 4.5 * s, m=2, pr=1)]
    return mat("air", "aluminium", "steel"), prims, 0.15


def preset_cone_block(n):
    c = (n - 1) / 2
    s = n / 64
    # top and bottom faces 22·s voxels off the central plane
    return mat("air", "aluminium"), [box((c + 0.3, c - 0.2, c + 0.25), (14 * s, 13 * s, 22 * s), (0, 0, 9))], 0.25


def preset_cone_steel_al(n):
    c = (n - 1) / 2
    s = n / 64
    prims = [box((c + 0.2, c - 0.3, c + 0.3), (14 * s, 12 * s, 21 * s), (0, 0, 6), m=1),
             cyl((c - 6 * s, c, c - 17 * s), (c - 6 * s, c, c + 17 * s), 3.5 * s, m=2, pr=1),
             # a steel disc lying flat near the top face: flat steel faces far from the mid plane
             cyl((c + 6 * s, c + 2 * s, c + 14 * s), (c + 6 * s, c + 2 * s, c + 18.5 * s), 5.5 * s, m=2, pr=1),
             sph((c + 7 * s, c - 5 * s, c - 12 * s), 4 * s, m=2, pr=1)]
    return mat("air", "aluminium", "steel"), prims, 0.15


def fin_plates(c, s, pairs, spacer):
    """Aluminium fins (plates normal to ~x) standing on a base: for each (thickness, gap) a
    fin, then the gap, then (spacer > 0) a second fin of the same thickness and a wider gap."""
    prims = [box((c, c - 14 * s, c), (24 * s, 5 * s, 20 * s), (0, 0, 0), m=1)]
    base_top = c - 9 * s
    tilt = unit((1, 0.035, 0.02))
    width = sum((2 * t + g if spacer else t + g) for t, g in pairs) * s + spacer * s * (len(pairs) - 1)
    x = c - width / 2
    for t, g in pairs:
        t, g = t * s, g * s
        for _ in range(2 if spacer else 1):
            prims.append(plate((x + t / 2, c, c), tilt, t, (c - 26 * s, base_top - 1, c - 20 * s),
                               (c + 26 * s, c + 20 * s, c + 20 * s), m=1))
            x += t + g
        if spacer:
            x += spacer * s - g
    return prims


def preset_fins(n):
    c = (n - 1) / 2
    s = n / 64
    pairs = [(0.8, 0.8), (1.2, 1.2), (1.6, 1.6), (2.0, 2.0)]
    return mat("air", "aluminium"), fin_plates(c, s, pairs, 4.0), 0.2


def preset_fins_tight(n):
    """Fins and gaps 0.8–2 voxels wide, each fin next to a gap of another width, no spacer."""
    c = (n - 1) / 2
    s = n / 64
    pairs = [(0.8, 1.6), (1.6, 0.8), (1.0, 2.0), (2.0, 1.0), (1.2, 1.2), (0.8, 0.8), (1.4, 1.0),
             (1.0, 1.4), (2.0, 2.0)]
    return mat("air", "aluminium"), fin_plates(c, s, pairs, 0.0), 0.2


def preset_shell(n):
    c = (n - 1) / 2
    s = n / 64
    ctr = (c + 0.3, c - 0.2, c + 0.15)
    return mat("air", "aluminium"), [shell(ctr, 16.5 * s, 18 * s, m=1), sph(ctr, 8 * s, m=1)], 0.25


def preset_wire(n):
    c = (n - 1) / 2
    s = n / 64
    prims = [cyl((c - 6 * s, c + 0.3, c - 24 * s), (c - 4 * s, c + 1.1, c + 24 * s), 1.0 * s, m=1),
             cyl((c + 3 * s, c - 5.4, c - 24 * s), (c + 3.6 * s, c - 5 * s, c + 24 * s), 0.75 * s, m=1),
             # an aluminium reference bar: the wires have no voxel deep inside
             box((c + 16 * s, c + 10 * s, c), (5 * s, 5 * s, 20 * s), (0, 0, 0), m=1)]
    return mat("air", "aluminium"), prims, 0.2


PRESETS = {
    "plastic_block": (preset_plastic_block, 48, "PMMA block in air, turned 12° about z"),
    "al_cylinder": (preset_al_cylinder, 48, "capped aluminium cylinder in air"),
    "plastic_al": (preset_plastic_al, 48, "aluminium block inside a PMMA cylinder, in air"),
    "cupping": (preset_cupping, 64, "large capped aluminium cylinder (diameter 52/64 of the size)"),
    "steel_in_plastic": (preset_steel_in_plastic, 64, "PMMA block with a steel pin and a steel staple"),
    "steel_in_al": (preset_steel_in_al, 64, "aluminium cylinder with a steel pin and a steel ball"),
    "cone_block": (preset_cone_block, 64, "aluminium block whose top/bottom faces are 22/64 of the size off the mid plane"),
    "cone_steel_al": (preset_cone_steel_al, 64, "tall aluminium block with a steel pin, a steel disc near its top face and a steel ball"),
    "fins": (preset_fins, 64, "pairs of aluminium fins 0.8, 1.2, 1.6, 2 voxels thick on a base, each pair's gap as wide as its fins"),
    "fins_tight": (preset_fins_tight, 64, "aluminium fins 0.8–2 voxels thick on a base, separated by gaps of 0.8–2 voxels, no spacing"),
    "shell": (preset_shell, 64, "hollow aluminium sphere, wall 1.5 voxels, with an aluminium ball inside"),
    "wire": (preset_wire, 64, "aluminium wires 2 and 1.5 voxels in diameter in air, with an aluminium reference bar"),
}


def scene_from_preset(name, n):
    fn, default_n, what = PRESETS[name]
    n = n or default_n
    mats, prims, voxel_mm = fn(n)
    scene = {"name": name, "size": [n, n, n], "spacing": [1.0, 1.0, 1.0], "origin": [0.0, 0.0, 0.0],
             "seed": 0, "psf": 0.0, "noise": 0.0, "dtype": "u16", "materials": mats, "background": 0,
             "primitives": prims, "rendering": "sampled"}
    return scene, voxel_mm, what


def scale_scene(scene, size):
    """Scales a scene to a new size (one ratio for all axes)."""
    r = [size[a] / scene["size"][a] for a in range(3)]
    if max(r) - min(r) > 1e-9:
        raise SystemExit(f"--size: {size} is not a uniform scaling of the scene's {scene['size']}")
    r = r[0]
    org = np.asarray(scene.get("origin", [0, 0, 0]), float)
    P = lambda v: list(map(float, org + (np.asarray(v, float) - org) * r))
    for p in scene["primitives"]:
        for k in ("centre", "a", "b", "bounds_min", "bounds_max"):
            if k in p:
                p[k] = P(p[k])
        for k in ("radius", "inner_radius", "outer_radius", "thickness"):
            if k in p:
                p[k] *= r
        if "half_size" in p:
            p["half_size"] = [h * r for h in p["half_size"]]
        if "offset" in p:
            p["offset"] = float(np.dot(p["normal"], org) + (p["offset"] - np.dot(p["normal"], org)) * r)
    scene["size"] = list(size)
    return scene


# --------------------------------------------------------------------------------------------
# Scanning with RTK.

def itk_image(arr, spacing, origin):
    import itk
    im = itk.GetImageFromArray(np.ascontiguousarray(arr, dtype=np.float32))
    im.SetSpacing([float(s) for s in spacing])
    im.SetOrigin([float(o) for o in origin])
    return im


def to_rtk(a):
    """(x, y, z) ctmesh array → ITK array [Z_rtk, Y_rtk, X_rtk] with RTK's rotation axis Y = z."""
    return np.ascontiguousarray(a.transpose(1, 2, 0))


def from_rtk(a):
    return np.ascontiguousarray(a.transpose(2, 0, 1))


class Geometry:
    def __init__(self, args, size):
        nx, ny, nz = size
        self.kind = args.geometry
        self.fov = args.fov if args.fov else min(nx, ny) / 2.0
        self.half_height = nz / 2.0
        pix = args.pixel
        if self.kind == "cone":
            vh = self.half_height + 1.0
            self.sid = args.sid if args.sid else vh / math.tan(math.radians(args.cone_angle))
            self.sdd = self.sid * args.magnification
            if self.sid <= self.fov * 1.05:
                raise SystemExit(f"the source ({self.sid:.1f} voxels) is inside the field of view")
            uh = self.fov * self.sid / math.sqrt(self.sid ** 2 - self.fov ** 2) + 1.0
            self.mag = self.sdd / self.sid
        else:
            vh = self.half_height + 1.0
            uh = self.fov + 1.0
            self.sid, self.sdd, self.mag = 1000.0, 0.0, 1.0
        self.nu = 2 * int(math.ceil(uh / pix))
        self.nv = 2 * int(math.ceil(vh / pix))
        self.v_half = self.nv * pix / 2  # at the isocentre
        self.pixel = pix
        self.nproj = args.projections
        self.angles = np.arange(self.nproj) * 360.0 / self.nproj

    def rtk(self):
        from itk import RTK as rtk
        g = rtk.ThreeDCircularProjectionGeometry.New()
        for a in self.angles:
            g.AddProjection(self.sid, self.sdd, float(a))
        return g

    def stack(self, det_ss):
        """An empty projection stack at detector sampling pixel/det_ss."""
        p = self.pixel / det_ss * self.mag
        nu, nv = self.nu * det_ss, self.nv * det_ss
        return itk_image(np.zeros((self.nproj, nv, nu), np.float32), [p, p, 1.0],
                         [-(nu - 1) / 2 * p, -(nv - 1) / 2 * p, 0.0])

    def fov_mask(self, size):
        nx, ny, nz = size
        x = np.arange(nx) - (nx - 1) / 2
        y = np.arange(ny) - (ny - 1) / 2
        z = np.arange(nz) - (nz - 1) / 2
        X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
        r = np.sqrt(X ** 2 + Y ** 2)
        m = r <= self.fov
        if self.kind == "cone":
            # every projection sees (r, z) iff |z|·SID/(SID − r) ≤ v_half (the nearest-source pose)
            m &= np.abs(Z) <= self.v_half * (self.sid - r) / self.sid - 0.5
        return m

    def describe(self):
        if self.kind == "cone":
            ang = math.degrees(math.atan(self.v_half / self.sid))
            fan = math.degrees(math.atan(self.nu * self.pixel / 2 / self.sid))
            return (f"cone beam, SID {self.sid:.1f} SDD {self.sdd:.1f} voxels (magnification {self.mag:g}), "
                    f"cone ±{ang:.1f}°, fan ±{fan:.1f}°, detector {self.nu}x{self.nv} px of {self.pixel:g} voxel at "
                    f"the isocentre, {self.nproj} projections over 360°, FOV radius {self.fov:g}")
        return (f"parallel beam, detector {self.nu}x{self.nv} px of {self.pixel:g} voxel, {self.nproj} projections "
                f"over 360°, FOV radius {self.fov:g}")


def forward_project(fine, mats, ss, geom, det_ss, log):
    """Path lengths (voxel units) through each material, on the fine detector:
    {material: array [nproj, nv·det_ss, nu·det_ss]}."""
    import itk
    from itk import RTK as rtk
    IT = itk.Image[itk.F, 3]
    n = [s // ss for s in fine.shape]
    org = [-(n[0] - 1) / 2 - 0.5 + 0.5 / ss, -(n[2] - 1) / 2 - 0.5 + 0.5 / ss, -(n[1] - 1) / 2 - 0.5 + 0.5 / ss]
    g = geom.rtk()
    out = {}
    for m in mats:
        t = time.time()
        vol = itk_image(to_rtk((fine == m).astype(np.float32)), [1.0 / ss] * 3, org)
        fp = rtk.JosephForwardProjectionImageFilter[IT, IT].New()
        fp.SetInput(0, geom.stack(det_ss))
        fp.SetInput(1, vol)
        fp.SetGeometry(g)
        fp.Update()
        out[m] = itk.GetArrayFromImage(fp.GetOutput())
        log(f"  forward projection of material {m}: max path {out[m].max():.1f} voxels, {time.time() - t:.1f} s")
    return out


def fdk(proj, geom, size, hann):
    import itk
    from itk import RTK as rtk
    IT = itk.Image[itk.F, 3]
    nx, ny, nz = size
    p = geom.pixel * geom.mag
    pim = itk_image(proj, [p, p, 1.0], [-(geom.nu - 1) / 2 * p, -(geom.nv - 1) / 2 * p, 0.0])
    rec0 = itk_image(np.zeros((ny, nz, nx), np.float32), [1.0, 1.0, 1.0],
                     [-(nx - 1) / 2, -(nz - 1) / 2, -(ny - 1) / 2])
    f = rtk.FDKConeBeamReconstructionFilter[IT].New()
    f.SetInput(0, rec0)
    f.SetInput(1, pim)
    f.SetGeometry(geom.rtk())
    f.GetRampFilter().SetTruncationCorrection(0.0)
    f.GetRampFilter().SetHannCutFrequency(float(hann))
    f.Update()
    return from_rtk(itk.GetArrayFromImage(f.GetOutput()))


# --------------------------------------------------------------------------------------------
# Truth measured on the reconstruction.

def interface_distance(fine, ss):
    """Per voxel centre, the distance (voxels) to the nearest sub-voxel sample of another material."""
    d = np.zeros(fine.shape, np.float32)
    for m in np.unique(fine):
        inside = fine == m
        if inside.all():
            d[:] = np.inf
            continue
        d[inside] = ndimage.distance_transform_edt(inside, sampling=1.0 / ss)[inside]
    o = ss // 2
    return d[o::ss, o::ss, o::ss]


def robust_std(v):
    return 1.4826 * float(np.median(np.abs(v - np.median(v))))


def fit_psf(ideal, fine, values, ss, near, log):
    """The system blur: the Gaussian σ that best fits (least squares) an ideal reconstruction
    of the same scan (monochromatic, no scatter, no noise) near the interfaces when applied to
    the box-averaged (partial-volume) rendering of the scene with the ideal values: one σ for
    all axes (so weighted by the interfaces' areas), and for the record an in-plane and an
    axial one."""
    n = [s // ss for s in fine.shape]
    lut = np.asarray(values, np.float64)
    pv = lut[fine].reshape(n[0], ss, n[1], ss, n[2], ss).mean(axis=(1, 3, 5))
    data = ideal[near].astype(np.float64)
    memo = {}

    def cost(sx, sz):
        key = (round(sx, 3), round(sz, 3))
        if key not in memo:
            r = ndimage.gaussian_filter(pv, (sx, sx, sz), mode="nearest")[near] - data
            memo[key] = float(np.mean(r * r))
        return memo[key]

    sx = sz = 1.0
    for step in (0.1, 0.1, 0.02, 0.02):
        span = 10 if step == 0.1 else 5
        sx = min((max(0.0, sx + step * i) for i in range(-span, span + 1)), key=lambda v: cost(v, sz))
        sz = min((max(0.0, sz + step * i) for i in range(-span, span + 1)), key=lambda v: cost(sx, v))
    iso = 1.0
    for step in (0.1, 0.02):
        span = 10 if step == 0.1 else 5
        iso = min((max(0.0, iso + step * i) for i in range(-span, span + 1)), key=lambda v: cost(v, v))
    contrast = float(np.ptp(lut))
    log(f"  PSF fit on the ideal reconstruction: isotropic σ {iso:.2f} voxel (rms residual "
        f"{math.sqrt(cost(iso, iso)) / contrast * 100:.1f} % of the contrast); in-plane σ {sx:.2f}, axial σ {sz:.2f}")
    return iso


def fmt_num(v):
    return str(int(round(v)))


def deep_masks(scene, centre, dist, fov, log):
    """Per material, the voxels inside the field of view at least 3 voxels from any interface
    (fewer than 20 such voxels: the deepest tenth of the material's voxels, with a warning)."""
    masks = []
    for m, mat_ in enumerate(scene["materials"]):
        sel = (centre == m) & fov
        deep = sel & (dist >= 3.0)
        if deep.sum() < 20 and sel.any():
            depth = max(0.5, float(np.percentile(dist[sel], 90)))
            deep = sel & (dist >= depth)
            log(f"  warning: material '{mat_['name']}' has fewer than 20 voxels 3 voxels deep; "
                f"using those ≥ {depth:.1f} deep")
        if not deep.any():
            raise SystemExit(f"material '{mat_['name']}' has no voxel inside the field of view")
        masks.append(deep)
    return masks


def measure_truth(scene, vol, fine, centre, ss, fov, dist, deep, ideal, ideal_values, log):
    nm = len(scene["materials"])
    values, spreads, tol_raw, halfr = [], [], [], []
    for m in range(nm):
        v = vol[deep[m]].astype(np.float64)
        rs = robust_std(v)
        hr = float(np.percentile(v, 98) - np.percentile(v, 2)) / 2
        values.append(float(np.median(v)))
        spreads.append(rs)
        tol_raw.append(max(3 * rs, hr))
        halfr.append(hr)
    vals = [float(round(v)) for v in values]
    for i in range(nm):
        for j in range(i):
            if vals[i] == vals[j]:
                vals[i] += 1.0
    tols = []
    for i in range(nm):
        gap = min(abs(vals[i] - vals[j]) for j in range(nm) if j != i)
        tols.append(float(max(1.0, round(min(tol_raw[i], 0.45 * gap)))))
    bg = scene.get("background", 0)
    near = (dist < 2.5) & ndimage.binary_erosion(fov, iterations=2)
    psf = fit_psf(ideal, fine, ideal_values, ss, near, log)
    for i, m in enumerate(scene["materials"]):
        cap = " (capped at 45 % of the gap)" if tols[i] < round(tol_raw[i]) else ""
        log(f"  {m['name']:>10}: value {vals[i]:.0f}, robust std {spreads[i]:.1f}, 2–98 % half-range "
            f"{halfr[i]:.1f}, tolerance {tols[i]:.0f}{cap} ({int(deep[i].sum())} deep voxels)")
    return vals, tols, spreads[bg], psf


# --------------------------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Presets: " + ", ".join(PRESETS))
    ap.add_argument("preset", nargs="?", help="a preset scene (--list names them)")
    ap.add_argument("--scene", help="a truth JSON written by `ctmesh phantom` (its scene is scanned)")
    ap.add_argument("--list", action="store_true", help="list the presets")
    ap.add_argument("-o", "--output", help="OUT.nrrd (OUT.truth.json is written beside it)")
    ap.add_argument("--name", help="the scene name in the truth (default: the output's stem)")
    ap.add_argument("--size", help="N or X,Y,Z: the volume size (presets are cubes; a --scene is scaled)")
    ap.add_argument("--geometry", choices=["cone", "parallel"], default="cone")
    ap.add_argument("--cone-angle", type=float, default=12.0,
                    help="half cone angle (degrees) at the detector's top edge; sets the SID (default 12)")
    ap.add_argument("--sid", type=float, help="source-isocentre distance in voxels (overrides --cone-angle)")
    ap.add_argument("--magnification", type=float, default=2.0, help="SDD/SID (default 2)")
    ap.add_argument("--projections", type=int, default=360, help="projections over 360° (default 360)")
    ap.add_argument("--pixel", type=float, default=1.0, help="detector pixel at the isocentre, voxels (default 1)")
    ap.add_argument("--det-supersample", type=int, default=2, help="detector samples per pixel per axis (default 2)")
    ap.add_argument("--fov", type=float, help="reconstruction cylinder radius, voxels (default half the smaller in-plane size)")
    ap.add_argument("--voxel-mm", type=float, help="voxel size in mm (default: the preset's, else 0.2)")
    ap.add_argument("--mono", type=float, help="monochromatic at this energy (keV)")
    ap.add_argument("--kvp", type=float, default=120.0, help="tube voltage (default 120)")
    ap.add_argument("--filter-al", type=float, default=1.0, help="mm of aluminium filtration (default 1)")
    ap.add_argument("--filter-cu", type=float, default=0.0, help="mm of copper filtration (default 0)")
    ap.add_argument("--bins", type=int, default=6, help="energy bins of the polychromatic spectrum (default 6)")
    ap.add_argument("--i0", type=float, default=1e4, help="photons per detector pixel in the flat field (default 1e4)")
    ap.add_argument("--scatter", type=float, default=0.0,
                    help="scatter: this fraction of the blurred attenuated primary (default 0)")
    ap.add_argument("--detector-blur", type=float, default=0.5, help="detector Gaussian σ in pixels (default 0.5)")
    ap.add_argument("--hann", type=float, default=1.0, help="Hann window cut-off as a fraction of Nyquist (0: none)")
    ap.add_argument("--supersample", type=int, default=3, help="voxelisation samples per voxel per axis (default 3)")
    ap.add_argument("--offset", type=float, default=1000.0, help="scanner value of μ = 0 (default 1000)")
    ap.add_argument("--scale", type=float, help="scanner units per 1/mm (default: auto, the densest material's level → --top)")
    ap.add_argument("--top", type=float, default=30000.0, help="scanner value of the densest material (auto scale; default 30000)")
    ap.add_argument("--kind", action="append", default=[], metavar="NAME=KIND",
                    help=f"physical material of a scene material: one of {', '.join(KIND_ORDER)}")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--preview", help="also write a PNG of the three central slices")
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args()

    if args.list:
        for k, (fn, n, what) in PRESETS.items():
            print(f"{k:<18} {n}^3  {what}")
        return
    if (args.preset is None) == (args.scene is None):
        ap.error("give one preset or --scene FILE")
    if not args.output:
        ap.error("-o OUT.nrrd is required")
    log = (lambda *a: None) if args.quiet else (lambda s: print(s, flush=True))
    t_all = time.time()

    size = None
    if args.size:
        parts = [int(v) for v in args.size.split(",")]
        size = parts * 3 if len(parts) == 1 else parts
        if len(size) != 3 or min(size) < 8:
            ap.error("--size: expected N or X,Y,Z, each ≥ 8")
    if args.preset:
        if args.preset not in PRESETS:
            ap.error(f"unknown preset '{args.preset}': expected one of {', '.join(PRESETS)}")
        if size and len(set(size)) != 1:
            ap.error("--size: presets are cubes, give one N")
        scene, voxel_mm, what = scene_from_preset(args.preset, size[0] if size else None)
    else:
        with open(args.scene) as f:
            scene = json.load(f)
        for k in ("noise_std", "tolerances", "flags", "cupping"):
            scene.pop(k, None)
        sp = np.asarray(scene.get("spacing", [1, 1, 1]), float)
        org = np.asarray(scene.get("origin", [0, 0, 0]), float)
        if np.ptp(sp) > 1e-12:
            raise SystemExit("--scene: anisotropic spacing is not supported")
        if sp[0] != 1.0 or org.any():
            # Express the scene in voxel units (spacing 1, origin 0).
            for p in scene["primitives"]:
                for k in ("centre", "a", "b", "bounds_min", "bounds_max"):
                    if k in p:
                        p[k] = list(map(float, (np.asarray(p[k]) - org) / sp[0]))
                for k in ("radius", "inner_radius", "outer_radius", "thickness"):
                    if k in p:
                        p[k] /= sp[0]
                if "half_size" in p:
                    p["half_size"] = [h / sp[0] for h in p["half_size"]]
                if "offset" in p:
                    p["offset"] = float((p["offset"] - np.dot(p["normal"], org)) / sp[0])
            scene["spacing"], scene["origin"] = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]
        if size:
            scene = scale_scene(scene, size)
        voxel_mm, what = 0.2, f"scene '{scene.get('name', '?')}' from {args.scene}"
    if args.voxel_mm:
        voxel_mm = args.voxel_mm
    scene["spacing"], scene["origin"] = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]
    scene["name"] = args.name or os.path.basename(args.output).split(".")[0]
    size = [int(s) for s in scene["size"]]
    nm = len(scene["materials"])

    # physical kinds
    kinds = [kind_of_name(m["name"]) for m in scene["materials"]]
    for kv in args.kind:
        k, _, v = kv.partition("=")
        if v not in KIND_ORDER:
            ap.error(f"--kind {kv}: expected one of {', '.join(KIND_ORDER)}")
        idx = [i for i, m in enumerate(scene["materials"]) if m["name"] == k]
        if not idx:
            ap.error(f"--kind {kv}: no material '{k}' in the scene")
        kinds[idx[0]] = v
    if None in kinds:
        order = sorted(range(nm), key=lambda i: scene["materials"][i]["value"])
        for rank, i in enumerate(order):
            if kinds[i] is None:
                kinds[i] = KIND_ORDER[min(rank, len(KIND_ORDER) - 1)]
    energies, weights, spec_desc = spectrum(args)
    mu = {m: mu_per_mm(kinds[m], energies) for m in range(nm)}  # 1/mm per bin
    mu_mean = {m: float((weights * mu[m]).sum()) for m in range(nm)}
    scale = args.scale

    geom = Geometry(args, size)
    ss, dss = args.supersample, args.det_supersample
    log(f"{scene['name']}: {what}; {size[0]}x{size[1]}x{size[2]} voxels of {voxel_mm:g} mm")
    log(f"  {geom.describe()}")
    log(f"  spectrum {spec_desc}: " + ", ".join(f"{e:.0f} keV ×{w:.2f}" for e, w in zip(energies, weights)))
    for m in range(nm):
        log(f"  material {m} '{scene['materials'][m]['name']}' = {kinds[m]}: μ " +
            " ".join(f"{v:.4f}" for v in mu[m]) + f" /mm (mean {mu_mean[m]:.4f})")
    log(f"  I0 {args.i0:g}, scatter {args.scatter:g}, detector blur {args.detector_blur:g} px, "
        f"Hann {args.hann:g}, supersampling {ss} (detector {dss}), seed {args.seed}")

    t = time.time()
    fine, centre = voxelise(scene, ss)
    log(f"  voxelised on {fine.shape[0]}x{fine.shape[1]}x{fine.shape[2]}: {time.time() - t:.1f} s")
    fov = geom.fov_mask(size)
    bg = scene.get("background", 0)
    outside = (centre != bg) & ~fov
    if outside.any():
        log(f"  warning: {int(outside.sum())} voxels of non-background material lie outside the field of view")

    # 3. forward projection of each attenuating material
    t = time.time()
    atten = [m for m in range(nm) if kinds[m] != "air"]
    paths = forward_project(fine, atten, ss, geom, dss, log)
    t_fp = time.time() - t

    # 4. physics
    t = time.time()
    shape = next(iter(paths.values())).shape if paths else (geom.nproj, geom.nv * dss, geom.nu * dss)
    primary = np.zeros(shape, np.float64)
    thickest = 0.0
    for b in range(len(energies)):
        pb = np.zeros(shape, np.float64)
        for m in atten:
            pb += mu[m][b] * voxel_mm * paths[m]
        thickest = max(thickest, float(pb.max()))
        primary += weights[b] * np.exp(-pb)
    # the ideal scan for the PSF fit: one energy (the spectrum's mean), no scatter, no noise
    e_ref = float((weights * energies).sum())
    ideal_mu = [float(mu_per_mm(kinds[m], e_ref)) if kinds[m] != "air" else 0.0 for m in range(nm)]
    ideal = np.zeros(shape, np.float64)
    for m in atten:
        ideal += ideal_mu[m] * voxel_mm * paths[m]
    ideal = np.exp(-ideal)
    del paths
    log(f"  primary transmission: min {primary.min():.4f} (largest optical depth {thickest:.2f} in the softest bin)")
    if args.detector_blur > 0:
        primary = ndimage.gaussian_filter(primary, (0, args.detector_blur * dss, args.detector_blur * dss), mode="nearest")
    primary = primary.reshape(geom.nproj, geom.nv, dss, geom.nu, dss).mean(axis=(2, 4))
    if args.detector_blur > 0:
        ideal = ndimage.gaussian_filter(ideal, (0, args.detector_blur * dss, args.detector_blur * dss), mode="nearest")
    ideal = -np.log(ideal.reshape(geom.nproj, geom.nv, dss, geom.nu, dss).mean(axis=(2, 4)))
    signal = primary.copy()
    if args.scatter > 0:
        s = 0.15 * geom.nu
        scat = args.scatter * ndimage.gaussian_filter(1.0 - primary, (0, s, s), mode="nearest")
        signal += scat
        spr = scat / primary
        log(f"  scatter: mean {scat.mean():.4f} of I0, scatter-to-primary ratio up to {spr.max():.2f}")
    rng = np.random.Generator(np.random.PCG64(args.seed))
    counts = rng.poisson(args.i0 * signal).astype(np.float64)
    starved = float((counts < 1).mean())
    proj = -np.log(np.maximum(counts, 1.0) / args.i0)
    log(f"  photon counts: min {counts.min():.0f}, {starved * 100:.3f} % of pixels below 1 count; {time.time() - t:.1f} s")

    # 5. reconstruction; μ in 1/voxel → 1/mm
    t = time.time()
    rec = fdk(proj.astype(np.float32), geom, size, args.hann) / voxel_mm
    ideal = fdk(ideal.astype(np.float32), geom, size, args.hann) / voxel_mm
    if os.environ.get("SIMSCAN_DEBUG"):
        np.save(os.environ["SIMSCAN_DEBUG"], ideal)
    t_rec = time.time() - t
    log(f"  forward projections {t_fp:.1f} s, FDK {t_rec:.1f} s")

    # 6–7. field of view, scanner units
    dist = interface_distance(fine, ss)
    deep = deep_masks(scene, centre, dist, fov, log)
    if not args.scale:
        # like a scanner's auto-ranging: the densest material's reconstructed level → --top
        densest = max(range(nm), key=lambda m: mu_mean[m])
        level = float(np.median(rec[deep[densest]]))
        scale = (args.top - args.offset) / level
        log(f"  scale {scale:.1f} units per 1/mm ('{scene['materials'][densest]['name']}' reconstructs at "
            f"μ {level:.4f}/mm → {args.top:g})")
    vol = np.clip(np.rint(args.offset + scale * rec), 0, 65535)
    vol[~fov] = 0
    vol = vol.astype(np.uint16)

    # truth
    vals, tols, noise_std, psf = measure_truth(scene, vol, fine, centre, ss, fov, dist, deep, ideal,
                                               ideal_mu, log)
    for m in range(nm):
        scene["materials"][m]["value"] = vals[m]
    scene.update({"seed": args.seed, "psf": round(psf, 2), "noise": 0.0, "dtype": "u16",
                  "rendering": "sampled"})
    order = ["name", "size", "spacing", "origin", "seed", "psf", "noise", "dtype", "materials",
             "background", "primitives", "rendering"]
    truth = {k: scene[k] for k in order}
    truth["noise_std"] = round(noise_std, 2)
    truth["tolerances"] = tols
    truth["flags"] = " ".join(f"-m {m['name']}={fmt_num(m['value'])}+-{fmt_num(t)}"
                              for m, t in zip(scene["materials"], tols))

    import nrrd
    out = args.output
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    scan_desc = (f"{args.geometry} I0={args.i0:g} {'mono ' + format(args.mono, 'g') + 'keV' if args.mono else spec_desc} "
                 f"scatter={args.scatter:g} blur={args.detector_blur:g} proj={args.projections} voxel={voxel_mm:g}mm "
                 f"seed={args.seed}")
    header = {"type": "uint16", "dimension": 3, "space": "left-posterior-superior",
              "sizes": list(size), "space directions": np.eye(3), "space origin": np.zeros(3),
              "kinds": ["domain"] * 3, "endian": "little", "encoding": "gzip",
              "ctmesh_scan": scan_desc}
    nrrd.write(out, vol, header, index_order="F",
               compression_level=9,
               custom_field_map={"ctmesh_scan": "string"})
    # pynrrd's header comments carry the date: replace them so the bytes depend on the inputs only
    with open(out, "rb") as f:
        raw = f.read()
    head, _, body = raw.partition(b"\n\n")
    lines = [ln for ln in head.split(b"\n") if not ln.startswith(b"#")]
    tname = os.path.basename(out)[:-5] + ".truth.json" if out.endswith(".nrrd") else os.path.basename(out) + ".truth.json"
    lines.insert(1, f"# scripts/simulate-scan.py scan of '{scene['name']}'; truth in {tname}".encode())
    with open(out, "wb") as f:
        f.write(b"\n".join(lines) + b"\n\n" + body)
    tpath = out[:-5] + ".truth.json" if out.endswith(".nrrd") else out + ".truth.json"
    with open(tpath, "w") as f:
        json.dump(truth, f, indent=2)
        f.write("\n")
    log(f"  noise_std {truth['noise_std']}, psf {truth['psf']}")
    log(f"  flags: {truth['flags']}")
    log(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB) and {tpath} in {time.time() - t_all:.1f} s")

    if args.preview:
        write_preview(args.preview, vol, truth)


def write_preview(path, vol, truth):
    from PIL import Image
    nx, ny, nz = vol.shape
    vals = [m["value"] for m in truth["materials"]]
    lo, hi = 0.0, max(vals) * 1.1
    sl = [vol[:, :, nz // 2].T, vol[:, ny // 2, :].T, vol[nx // 2, :, :].T]
    pad = 4
    h = max(s.shape[0] for s in sl)
    w = sum(s.shape[1] for s in sl) + pad * 2
    canvas = np.zeros((h, w), np.float64)
    x = 0
    for s in sl:
        canvas[: s.shape[0], x: x + s.shape[1]] = s[::-1] if s is not sl[0] else s
        x += s.shape[1] + pad
    img = np.clip((canvas - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    Image.fromarray(img).resize((w * 4, h * 4), Image.NEAREST).save(path)


if __name__ == "__main__":
    main()
