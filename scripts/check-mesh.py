#!/usr/bin/env python3
# usage: scripts/check-mesh.py MESH.ply  (numpy; independent of ctmesh, for big outputs)
# Independent check of a ctmesh PLY: per material, the faces with it on one side (oriented
# outward) must form a closed, edge-manifold, consistently oriented surface; no duplicate
# vertex positions.
import numpy as np, sys
p = sys.argv[1]
f = open(p, 'rb'); hdr = b''
while not hdr.endswith(b'end_header\n'): hdr += f.readline()
h = hdr.decode().split('\n')
nv = int([l for l in h if l.startswith('element vertex')][0].split()[2])
nf = int([l for l in h if l.startswith('element face')][0].split()[2])
v = np.fromfile(f, dtype='<f4', count=3 * nv).reshape(nv, 3)
rec = np.dtype([('n', 'u1'), ('a', '<u4'), ('b', '<u4'), ('c', '<u4'), ('front', 'u1'), ('back', 'u1')])
F = np.fromfile(f, dtype=rec, count=nf)
assert (F['n'] == 3).all()
print(f"{nv} vertices, {nf} faces")
u = np.unique(v.view(np.dtype((np.void, 12))).ravel())
print("duplicate positions:", nv - len(u)); del u
tri = np.stack([F['a'], F['b'], F['c']], 1).astype(np.int64)
mats = np.union1d(np.unique(F['front']), np.unique(F['back']))
for m in mats:
    # Faces with m behind them are oriented outward from m as they are; with m in front, flipped.
    t = np.concatenate([tri[F['back'] == m], tri[F['front'] == m][:, ::-1]])
    if len(t) == 0: continue
    d = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    key = d[:, 0] * nv + d[:, 1]
    rkey = d[:, 1] * nv + d[:, 0]
    und = np.minimum(key, rkey)
    _, cnt = np.unique(und, return_counts=True)
    boundary = (cnt == 1).sum(); nonman = (cnt > 2).sum()
    k = np.sort(key)
    dup_directed = (k[1:] == k[:-1]).sum()
    print(f"material {m}: {len(t)} faces, boundary edges {boundary}, non-manifold edges {nonman}, orientation conflicts {dup_directed}")
