#!/usr/bin/env python3
"""Opens ctmesh's outputs with the tools other programs use and checks what they promise.

    scripts/check-outputs.py --volume V.nrrd --ply M.ply --vtp M.vtp --colored C.ply \
                             --stl DIR/A.stl DIR/B.stl ...

- the .vtp with VTK's vtkXMLPolyDataReader (ParaView's reader): the cell arrays
  material_front, material_back and pair present, pair the active cell scalars, the
  material and pair names in the field data, the point and triangle counts and the labels
  equal to those of the PLY of the same run;
- each STL with trimesh: watertight, winding consistent, positive volume; the volumes add up
  to the volume's box (its voxels, each a cell of the grid's spacing: the solids are closed
  half a voxel outside the outer voxel centres);
- the coloured PLY: the same vertices, faces and labels as the plain one, and one colour per
  material pair, every pair a different colour (trimesh's face colours, as a viewer shows).

Needs numpy, vtk and trimesh (pip install numpy vtk trimesh); the Rust tests do not.
Prints one line per check and exits non-zero if any fails.
"""

import argparse
import sys

import numpy as np
import trimesh
import vtk
from vtk.util.numpy_support import vtk_to_numpy

failures = []


def check(ok, what):
    print(("ok    " if ok else "FAIL  ") + what)
    if not ok:
        failures.append(what)


def read_ply(path):
    """ctmesh's multi-material PLY (binary little endian), read with numpy alone."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    if "format binary_little_endian 1.0" not in header:
        sys.exit(f"{path}: only binary little endian PLY is read here")
    nv = int(header.split("element vertex ")[1].split()[0])
    nf = int(header.split("element face ")[1].split()[0])
    colors = "property uchar red" in header
    verts = np.frombuffer(data, dtype="<f4", count=3 * nv, offset=end).reshape(nv, 3)
    rec = np.dtype(
        [("n", "u1"), ("v", "<u4", 3), ("front", "u1"), ("back", "u1")]
        + ([("rgb", "u1", 3)] if colors else [])
    )
    faces = np.frombuffer(data, dtype=rec, count=nf, offset=end + 12 * nv)
    return verts, faces, colors


def pair_id(front, back):
    lo = np.minimum(front, back).astype(np.int64)
    hi = np.maximum(front, back).astype(np.int64)
    return hi * (hi - 1) // 2 + lo


def nrrd_box_volume(path):
    """The volume's box: sizes times spacings from the NRRD header."""
    sizes, spacing = None, None
    with open(path, "rb") as f:
        for raw in f:
            line = raw.decode(errors="replace").strip()
            if not line:
                break
            if line.startswith("sizes:"):
                sizes = [int(v) for v in line.split(":", 1)[1].split()]
            elif line.startswith("spacings:"):
                spacing = [float(v) for v in line.split(":", 1)[1].split()]
            elif line.startswith("space directions:"):
                vecs = line.split(":", 1)[1].replace("(", " ").replace(")", " ").split()
                nums = [float(v) for v in " ".join(vecs).replace(",", " ").split()]
                spacing = [np.linalg.norm(nums[3 * a:3 * a + 3]) for a in range(3)]
    spacing = spacing or [1.0, 1.0, 1.0]
    return float(np.prod(sizes[:3]) * np.prod(spacing[:3])), sizes


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--volume", required=True, help="the NRRD the outputs were made from")
    ap.add_argument("--ply", required=True, help="the multi-material PLY")
    ap.add_argument("--vtp", required=True, help="the .vtp of the same run")
    ap.add_argument("--colored", required=True, help="the --colors PLY of the same run")
    ap.add_argument("--stl", nargs="+", required=True, help="every material's STL")
    a = ap.parse_args()

    verts, faces, _ = read_ply(a.ply)
    nv, nf = len(verts), len(faces)
    print(f"{a.ply}: {nv} vertices, {nf} triangles")

    # The .vtp, through VTK.
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(a.vtp)
    r.Update()
    pd = r.GetOutput()
    check(r.GetErrorCode() == 0 and pd is not None, f"{a.vtp}: vtkXMLPolyDataReader reads it")
    check(pd.GetNumberOfPoints() == nv, f"{a.vtp}: {pd.GetNumberOfPoints()} points, the PLY has {nv}")
    check(pd.GetNumberOfPolys() == nf, f"{a.vtp}: {pd.GetNumberOfPolys()} triangles, the PLY has {nf}")
    pts = vtk_to_numpy(pd.GetPoints().GetData())
    check(np.array_equal(pts, verts), f"{a.vtp}: points equal the PLY's vertices")
    conn = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    check(np.array_equal(conn, faces["v"]), f"{a.vtp}: triangles equal the PLY's faces")
    cd = pd.GetCellData()
    for name in ["material_front", "material_back", "pair"]:
        arr = cd.GetArray(name)
        check(arr is not None and arr.GetNumberOfTuples() == nf,
              f"{a.vtp}: cell array {name} with {nf} values")
    if not failures:
        front = vtk_to_numpy(cd.GetArray("material_front"))
        back = vtk_to_numpy(cd.GetArray("material_back"))
        pair = vtk_to_numpy(cd.GetArray("pair"))
        check(np.array_equal(front, faces["front"]) and np.array_equal(back, faces["back"]),
              f"{a.vtp}: material_front and material_back equal the PLY's")
        check(np.array_equal(pair, pair_id(front, back)), f"{a.vtp}: pair = hi(hi-1)/2 + lo")
    scalars = cd.GetScalars()
    check(scalars is not None and scalars.GetName() == "pair",
          f"{a.vtp}: pair is the active cell scalar (ParaView colours by it)")
    fd = pd.GetFieldData()
    names = fd.GetAbstractArray("material_names")
    pairs = fd.GetAbstractArray("pair_names")
    if names is not None and pairs is not None:
        names = [names.GetValue(k) for k in range(names.GetNumberOfValues())]
        pairs = [pairs.GetValue(k) for k in range(pairs.GetNumberOfValues())]
        print(f"      field data: material_names {names}, pair_names {pairs}")
        n = len(names)
        check(len(pairs) == n * (n - 1) // 2, f"{a.vtp}: a name for each of the {n * (n - 1) // 2} pairs")
        check(int(np.max(faces["front"])) < n and int(np.max(faces["back"])) < n,
              f"{a.vtp}: every label on a face has a name")
    else:
        check(False, f"{a.vtp}: field data material_names and pair_names")

    # The STL solids, through trimesh.
    box, sizes = nrrd_box_volume(a.volume)
    total = 0.0
    for path in a.stl:
        m = trimesh.load(path, force="mesh")
        ok = m.is_watertight and m.is_winding_consistent and m.volume > 0
        print(f"      {path}: {len(m.faces)} triangles, volume {m.volume:.3f}")
        check(m.is_watertight, f"{path}: watertight")
        check(m.is_winding_consistent, f"{path}: winding consistent")
        check(m.volume > 0, f"{path}: positive volume ({m.volume:.3f})")
        total += m.volume if ok else 0.0
    rel = total / box - 1.0
    check(abs(rel) < 1e-4,
          f"the STL volumes add up to {total:.3f}, the box {sizes[:3]} holds {box:.3f} ({100 * rel:+.5f} %)")

    # The coloured PLY.
    cverts, cfaces, colors = read_ply(a.colored)
    check(colors, f"{a.colored}: red, green, blue per face")
    check(np.array_equal(cverts, verts) and np.array_equal(cfaces["v"], faces["v"])
          and np.array_equal(cfaces["front"], faces["front"])
          and np.array_equal(cfaces["back"], faces["back"]),
          f"{a.colored}: the same vertices, faces and labels as {a.ply}")
    t = trimesh.load(a.colored, process=False)
    fc = np.asarray(t.visual.face_colors)[:, :3]
    check(len(fc) == nf and np.array_equal(fc, cfaces["rgb"]),
          f"{a.colored}: trimesh shows the faces in the file's colours")
    ids = pair_id(faces["front"], faces["back"])
    by_pair = {}
    for k in np.unique(ids):
        cols = np.unique(fc[ids == k], axis=0)
        by_pair[int(k)] = [tuple(int(v) for v in c) for c in cols]
    print(f"      colour by pair id: {by_pair}")
    check(all(len(c) == 1 for c in by_pair.values()), f"{a.colored}: one colour per material pair")
    distinct = {c[0] for c in by_pair.values()}
    check(len(distinct) == len(by_pair), f"{a.colored}: every pair a different colour")

    print(f"{len(failures)} failed" if failures else "all checks passed")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
