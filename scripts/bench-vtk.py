#!/usr/bin/env python3
"""VTK's vtkFlyingEdges3D on a raw NRRD at the ISO50 levels of the given materials: the
baseline `scripts/bench` compares `ctmesh extract --method iso` with (same volume, same
levels, same thread count). Not needed by the tests.

    scripts/bench-vtk.py VOLUME.nrrd OUT.ply THREADS VALUE [VALUE ...]

Prints one line: the wall time of the whole process (read, contour, write) and of the
contouring alone, and the triangle count.
"""
import sys
import time

START = time.perf_counter()

import numpy as np  # noqa: E402
import vtk  # noqa: E402
from vtk.util import numpy_support  # noqa: E402

DTYPES = {"uint8": "u1", "uchar": "u1", "int8": "i1", "uint16": "u2", "ushort": "u2",
          "int16": "i2", "short": "i2", "uint32": "u4", "int32": "i4", "float": "f4",
          "double": "f8"}


def read_nrrd(path):
    """The voxels of an attached, raw-encoded NRRD as a (z, y, x) array, memory-mapped."""
    with open(path, "rb") as f:
        header = {}
        offset = 0
        for line in iter(f.readline, b""):
            offset += len(line)
            text = line.decode("latin-1").rstrip("\r\n")
            if text == "":
                break
            if text.startswith("#") or ":" not in text or text.startswith("NRRD"):
                continue
            key, value = text.split(":", 1)
            header[key.strip()] = value.strip().lstrip("=").strip()
    if header.get("encoding", "raw") != "raw":
        sys.exit(f"{path}: encoding: expected raw, got {header.get('encoding')}")
    sizes = [int(s) for s in header["sizes"].split()]
    dtype = np.dtype(DTYPES[header["type"]])
    if header.get("endian", "little") == "big":
        dtype = dtype.newbyteorder(">")
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=tuple(sizes[::-1]))


def main():
    if len(sys.argv) < 5:
        sys.exit(__doc__)
    path, out, threads = sys.argv[1], sys.argv[2], int(sys.argv[3])
    values = sorted(float(v) for v in sys.argv[4:])
    levels = [(a + b) / 2 for a, b in zip(values, values[1:])]
    vtk.vtkSMPTools.SetBackend("STDThread")
    vtk.vtkSMPTools.Initialize(threads)
    vox = read_nrrd(path)
    image = vtk.vtkImageData()
    image.SetDimensions(vox.shape[2], vox.shape[1], vox.shape[0])
    flat = numpy_support.numpy_to_vtk(np.ascontiguousarray(vox).ravel(), deep=False)
    image.GetPointData().SetScalars(flat)
    t0 = time.perf_counter()
    fe = vtk.vtkFlyingEdges3D()
    fe.SetInputData(image)
    fe.SetNumberOfContours(len(levels))
    for i, level in enumerate(levels):
        fe.SetValue(i, level)
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOn()
    fe.Update()
    contour = time.perf_counter() - t0
    writer = vtk.vtkPLYWriter()
    writer.SetFileName(out)
    writer.SetInputData(fe.GetOutput())
    writer.SetFileTypeToBinary()
    writer.Write()
    whole = time.perf_counter() - START
    tris = fe.GetOutput().GetNumberOfCells()
    print(f"vtk          wall {whole:7.2f} s  contour {contour:.2f}s  levels {levels}  "
          f"{tris} triangles  threads {threads}")


if __name__ == "__main__":
    main()
