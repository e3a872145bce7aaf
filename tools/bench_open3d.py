"""Intel Embree through Open3D's RaycastingScene on the work `pcmf bench-render` casts: the
built-in grid (about 50,000 triangles, 3 m square, 2 m ahead, with bumps) or a mesh file seen
whole from its front, 512x512 rays at 60 degrees from the same eye. Prints M rays/s per thread
count over a few frames after a warm-up (as pcmf does). Used by tools/bench-raycast.sh.

    python tools/bench_open3d.py [--mesh FILE] [--threads 1,2]
"""

import argparse
import math
import time

import numpy as np
import open3d as o3d

W = H = 512
FOV = 60.0


def grid(triangles=50_000):
    # The formula of MeshBench::new (render/bench.rs), in float32.
    side = max(int(math.ceil(math.sqrt(triangles / 2.0))), 2)
    n = side + 1
    i, j = np.meshgrid(np.arange(n, dtype=np.float32), np.arange(n, dtype=np.float32))
    x = i / np.float32(side) * np.float32(3.0) - np.float32(1.5)
    y = j / np.float32(side) * np.float32(3.0) - np.float32(1.5)
    z = 2.0 + 0.15 * np.sin(x * 7.0) * np.cos(y * 5.0) + 0.05 * np.sin(x * 31.0 + y * 17.0)
    vertices = np.stack([x, y, z.astype(np.float32)], -1).reshape(-1, 3)
    a = (np.arange(side)[None, :] + n * np.arange(side)[:, None]).reshape(-1).astype(np.uint32)
    b, c, d = a + 1, a + n, a + n + 1
    tris = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).astype(np.uint32)
    return vertices, tris, np.zeros(3, np.float32)


def mesh(path):
    # As MeshBench::from_mesh: the mesh re-centred on the floor (render/mesh.rs), seen whole
    # from its -z side.
    v, t = read_obj(path) if path.lower().endswith(".obj") else read_ply(path)
    if len(t) == 0:
        raise SystemExit(f"{path}: no triangles")
    lo, hi = v.min(0), v.max(0)
    v = v + np.array([-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2], np.float32)
    lo, hi = v.min(0), v.max(0)
    half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
    back = half / math.tan(math.radians(30.0)) + 0.5 * (hi[2] - lo[2])
    eye = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2]) - back * 1.05], np.float32)
    return v, t, eye


def read_ply(path):
    m = o3d.io.read_triangle_mesh(path)
    return np.asarray(m.vertices, np.float32), np.asarray(m.triangles, np.uint32)


def read_obj(path):
    # Vertices and faces only, polygons as fans (as tobj triangulates them for pcmf);
    # Open3D's own reader drops the faces of OBJ files that mix polygon kinds.
    v, t = [], []
    for line in open(path, encoding="utf-8", errors="replace"):
        f = line.split()
        if not f:
            continue
        if f[0] == "v":
            v.append([float(x) for x in f[1:4]])
        elif f[0] == "f":
            idx = [int(x.split("/")[0]) for x in f[1:]]
            idx = [i - 1 if i > 0 else len(v) + i for i in idx]
            t += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    return np.array(v, np.float32), np.array(t, np.uint32).reshape(-1, 3)


def rays(eye):
    # Camera::ray: camera x = world -x, camera y (down) = world -y, z = +z; pixel centres at
    # integers, principal point at the image centre.
    f = (W / 2.0) / math.tan(math.radians(FOV / 2.0))
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([-(u - (W - 1) / 2.0) / f, -(v - (H - 1) / 2.0) / f, np.ones_like(u)], -1).astype(np.float32)
    o = np.broadcast_to(eye, d.shape)
    return np.concatenate([o, d], -1).reshape(-1, 6)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--frames", type=int, default=4)
    a = ap.parse_args()
    v, t, eye = mesh(a.mesh) if a.mesh else grid()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(t))
    r = o3d.core.Tensor(np.ascontiguousarray(rays(eye)))
    hits = np.isfinite(scene.cast_rays(r)["t_hit"].numpy()).mean()
    what = f"mesh {a.mesh}" if a.mesh else "built-in grid"
    print(f"Open3D {o3d.__version__} RaycastingScene (Embree), {what}: {len(t)} triangles; {W}x{H} rays, {FOV:.0f} deg FOV, {100 * hits:.1f} % of the rays hit")
    for n in [int(x) for x in a.threads.split(",")]:
        scene.cast_rays(r, nthreads=n)
        t0 = time.perf_counter()
        for _ in range(a.frames):
            scene.cast_rays(r, nthreads=n)
        rate = a.frames * W * H / (time.perf_counter() - t0)
        print(f"{n:>2} thread(s): Open3D cast_rays {rate / 1e6:5.2f} M rays/s")


if __name__ == "__main__":
    main()
