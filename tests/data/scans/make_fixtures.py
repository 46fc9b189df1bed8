#!/usr/bin/env python3
"""Makes the reconstructed-scan fixtures of this folder with scripts/simulate-scan.py, and
writes fixtures.json and README.md from the list below.

    python3 tests/data/scans/make_fixtures.py            # every fixture (about 13 minutes on 2 cores)
    python3 tests/data/scans/make_fixtures.py NAME ...   # only these, then the index files
    python3 tests/data/scans/make_fixtures.py --index    # only fixtures.json and README.md

Run from anywhere; needs itk-rtk, numpy, scipy, pynrrd (see the script's docstring).
"""

import json
import os
import shlex
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", "..", ".."))
SCRIPT = os.path.join("scripts", "simulate-scan.py")

CTL = "--geometry parallel --mono 60 --scatter 0 --detector-blur 0.5 --projections 360 --top 8000"
# (name, what it shows, arguments of simulate-scan.py without -o)
FIXTURES = []
for pair, preset, vox, seed in (("air_plastic", "plastic_block", 0.25, 100),
                                ("air_al", "al_cylinder", 0.1, 110),
                                ("plastic_al", "plastic_al", 0.15, 120)):
    a, b = pair.split("_")
    for k, i0 in enumerate(("1e3", "1e4", "1e5")):
        FIXTURES.append((
            f"ctl_{pair}_i0_{i0}",
            f"noise-only control {a}|{b} at I0 {i0}: parallel FBP, monochromatic 60 keV, no scatter "
            f"({'PMMA block turned 12° in air' if preset == 'plastic_block' else 'capped Al cylinder in air' if preset == 'al_cylinder' else 'Al block inside a PMMA cylinder in air'})",
            f"{preset} {CTL} --voxel-mm {vox} --i0 {i0} --seed {seed + k + 1}"))
FIXTURES += [
    ("cupping_al_cyl",
     "cupping from beam hardening (and a little scatter): a capped Al cylinder 21 mm across, 120 kVp, parallel FBP",
     "cupping --geometry parallel --kvp 120 --filter-al 1 --bins 8 --voxel-mm 0.4 --scatter 0.03 --i0 2e4 --seed 201"),
    ("steel_in_plastic",
     "metal streaks: a steel pin and a thin steel staple in a PMMA block, 120 kVp, parallel FBP",
     "steel_in_plastic --geometry parallel --kvp 120 --filter-al 1 --bins 8 --voxel-mm 0.2 --scatter 0.02 --i0 1e4 --seed 301"),
    ("steel_in_al",
     "steel pin and ball in an Al cylinder: streaks, beam hardening; 150 kVp, cone-beam FDK (±12°)",
     "steel_in_al --geometry cone --cone-angle 12 --kvp 150 --filter-al 1 --filter-cu 0.25 --bins 8 --voxel-mm 0.15 --scatter 0.03 --i0 2e4 --projections 480 --seed 302"),
    ("cone_al_block",
     "cone-beam artefacts at flat faces far from the mid plane: an Al block whose top/bottom faces are 22 voxels off it, FDK ±15°, monochromatic",
     "cone_block --geometry cone --cone-angle 15 --mono 60 --scatter 0 --voxel-mm 0.25 --i0 1e4 --seed 401"),
    ("cone_steel_al_poly",
     "cone-beam and metal: a tall Al block with a steel pin, a steel disc near its top face and a steel ball; 150 kVp, FDK ±15°, scatter",
     "cone_steel_al --size 72 --geometry cone --cone-angle 15 --kvp 150 --filter-al 1 --bins 8 --voxel-mm 0.15 --scatter 0.03 --i0 2e4 --projections 480 --seed 402"),
    ("thin_fins",
     "thin walls next to thin gaps: pairs of Al fins 0.8, 1.2, 1.6, 2 voxels thick on a base, each pair's gap as wide as its fins; parallel FBP, 100 kVp",
     "fins --geometry parallel --kvp 100 --filter-al 1 --bins 6 --voxel-mm 0.2 --scatter 0.01 --i0 2e4 --seed 501"),
    ("thin_fins_tight",
     "Al fins 0.8–2 voxels thick on a base, each next to a gap of 0.8–2 voxels (no spacing); cone-beam FDK ±12°, 100 kVp",
     "fins_tight --geometry cone --cone-angle 12 --kvp 100 --filter-al 1 --bins 6 --voxel-mm 0.2 --scatter 0.01 --i0 2e4 --seed 502"),
    ("thin_shell",
     "a hollow Al sphere with a 1.5-voxel wall (and an Al ball inside it, the reference); cone-beam FDK ±12°, 120 kVp",
     "shell --geometry cone --cone-angle 12 --kvp 120 --filter-al 1 --bins 6 --voxel-mm 0.25 --scatter 0.01 --i0 1e4 --seed 601"),
    ("wire",
     "Al wires 2 and 1.5 voxels in diameter in air, slightly tilted, beside an Al reference bar; parallel FBP, 100 kVp",
     "wire --geometry parallel --kvp 100 --filter-al 1 --bins 6 --voxel-mm 0.2 --scatter 0.01 --i0 1e4 --seed 701"),
]


def command(name, args):
    return f"python3 {SCRIPT} {args} -o tests/data/scans/{name}.nrrd"


def make(name, args):
    t = time.time()
    cmd = [sys.executable, SCRIPT] + shlex.split(args) + ["-o", f"tests/data/scans/{name}.nrrd"]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return time.time() - t


def write_index():
    made = [(n, w, a) for n, w, a in FIXTURES if os.path.exists(os.path.join(HERE, f"{n}.truth.json"))]
    items = [{"name": n, "file": f"{n}.nrrd", "truth": f"{n}.truth.json", "what": w} for n, w, _ in made]
    with open(os.path.join(HERE, "fixtures.json"), "w") as f:
        json.dump(items, f, indent=2)
        f.write("\n")
    rows = []
    for n, w, a in made:
        with open(os.path.join(HERE, f"{n}.truth.json")) as f:
            t = json.load(f)
        flags = f" Truth: `{t['flags']}`, noise_std {t['noise_std']:g}, psf {t['psf']:g}."
        rows.append(f"- `{n}.nrrd` — {w}.{flags} Made by `{command(n, a)}`")
    text = f"""# Reconstructed-scan fixtures

Simulated CT scans of analytic phantoms: `scripts/simulate-scan.py` voxelises the scene on a
3× finer grid, forward-projects it with RTK's Joseph projector (parallel beam or circular cone
beam, 360°), applies a polychromatic (or monochromatic) spectrum, scatter, detector blur and
Poisson noise, and reconstructs with RTK's FDK (filtered back-projection for parallel beam).
So the noise is ramp-filtered and correlated, and the artefacts are a reconstruction's:
cupping, metal streaks, cone-beam artefacts, the field of view (voxels outside the
reconstruction cylinder, and outside the double cone for cone beam, are 0, which is none of
the materials: the truth still calls them background).

Each `NAME.nrrd` (u16, gzip, spacing 1, origin 0) has `NAME.truth.json` beside it in the
schema of `ctmesh::phantom::Truth`: the scene's primitives in voxel coordinates, the material
values measured on the reconstruction (median of the voxels ≥ 3 voxels from any interface),
tolerances a user would give (max(3 × robust std, half the 2–98 % range) of those voxels, at
most 45 % of the gap to the nearest other value), `flags` to pass to `ctmesh extract`,
`noise_std` (robust std of the background's deep voxels) and `psf` (the system blur: the
isotropic Gaussian σ that best fits an ideal — monochromatic, noise- and scatter-free —
reconstruction of the same scan near the interfaces). `noise` is 0: the noise is in the data.
`fixtures.json` lists them for the tests.

What to expect of them, beyond noise: values drift inside a material (cupping, streaks,
shading), so the tolerances are wide where the artefacts are strong (capped at 45 % of the
gap: e.g. PMMA next to steel); thin parts (fins, wires, the shell's wall) never reach their
material's value, which is measured on a thick piece of the same material in the same scan;
flat faces seen edge-on along long paths (cylinder caps, fin planes) move inward by up to
~0.3 voxel, the exponential edge-gradient effect of a blurred detector (real physics, not
a bug); cone-beam faces far from the mid plane are smeared axially.

Remake them all with `python3 tests/data/scans/make_fixtures.py` (about 13 minutes on 2
cores; deterministic: the same bytes for the same commands), or some with
`python3 tests/data/scans/make_fixtures.py NAME ...`. Commands are run from the repository root.

{chr(10).join(rows)}
"""
    with open(os.path.join(HERE, "README.md"), "w") as f:
        f.write(text)


def main():
    args = sys.argv[1:]
    names = [n for n, _, _ in FIXTURES]
    if args == ["--index"]:
        write_index()
        return
    unknown = [a for a in args if a not in names]
    if unknown:
        raise SystemExit(f"unknown fixture(s) {unknown}: expected some of {names}")
    total = 0.0
    for n, _, a in FIXTURES:
        if args and n not in args:
            continue
        total += make(n, a)
        write_index()
    write_index()
    print(f"made in {total:.0f} s")


if __name__ == "__main__":
    main()
