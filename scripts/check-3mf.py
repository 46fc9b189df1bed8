#!/usr/bin/env python3
"""Reads a ctmesh 3MF with trimesh (an independent reader; not needed by the tests) and checks
what ctmesh promises of it: one object per material, named after it, each a closed
(watertight), consistently wound solid of positive volume, and, with --box X,Y,Z (the
volume's physical size: dims times spacing), the volumes adding up to the box's.

    pip install trimesh lxml networkx
    ctmesh extract scan.nrrd -m air=… -m steel=… -o part.3mf
    python3 scripts/check-3mf.py part.3mf [--names air,steel] [--box 3,5,25]

Exits 1 with a line per failed check.
"""

import argparse
import sys
import zipfile

import trimesh


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--names", help="the materials, in order, comma-separated")
    ap.add_argument("--box", help="the volume's physical size X,Y,Z")
    a = ap.parse_args()

    with zipfile.ZipFile(a.path) as z:
        parts = sorted(z.namelist())
    print(f"{a.path}: parts {parts}")
    scene = trimesh.load(a.path, force="scene", process=False)
    failed = []
    total = 0.0
    names = []
    for name, g in scene.geometry.items():
        names.append(name)
        ok = g.is_watertight and g.is_winding_consistent and g.volume > 0
        total += g.volume
        print(
            f"  {name}: {len(g.vertices)} vertices, {len(g.faces)} triangles, "
            f"watertight {g.is_watertight}, winding consistent {g.is_winding_consistent}, "
            f"volume {g.volume:.6g}, bounds {g.bounds.tolist()}"
        )
        if not ok:
            failed.append(f"{name}: not a closed, outward solid")
    if a.names:
        want = a.names.split(",")
        if sorted(names) != sorted(want):
            failed.append(f"objects {names}, expected {want}")
    if a.box:
        x, y, z = (float(v) for v in a.box.split(","))
        box = x * y * z
        print(f"  sum of volumes {total:.6g}, box {box:.6g} (ratio {total / box:.6f})")
        if abs(total / box - 1) > 1e-4:
            failed.append(f"volumes add up to {total}, the box is {box}")
    for f in failed:
        print(f"FAILED: {f}")
    print("ok" if not failed else f"{len(failed)} check(s) failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
