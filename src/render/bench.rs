//! The ray-casting benchmark: a 512x512, 60-degree view filled by a displaced grid mesh of
//! about 50,000 triangles, cast several ways on the current rayon pool.

use std::time::Instant;

use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use rayon::prelude::*;

use super::packet::{Packet, PacketBvh, LANES};
use super::primitive::MeshBvh;
use super::viewpoint::Camera;

#[derive(Clone, Copy, Debug)]
pub enum Method {
    /// One `cast_local_ray_and_get_normal` per pixel in row order (the baseline).
    PlainLoop,
    /// Depth-only casts in 8x8 tiles (coherent rays share BVH paths in cache).
    DepthTiled,
    /// Casts with normals in 8x8 tiles.
    NormalTiled,
    /// Depth-only casts in 8x8 tiles through [`MeshBvh`] (obvhs CWBVH).
    MeshBvhTiled,
    /// Each 8x8 tile as one 64-ray packet through the packet BVH.
    Packets,
}

pub struct MeshBench {
    mesh: TriMesh,
    fast: MeshBvh,
    packets: PacketBvh,
    camera: Camera,
    /// The built-in grid fills the view; a user's mesh may not.
    fills_view: bool,
}

impl MeshBench {
    /// A grid of about `triangles` triangles, 3 m square, 2 m ahead, with bumps.
    pub fn new(triangles: usize) -> Self {
        let side = ((triangles as f64 / 2.0).sqrt().ceil() as usize).max(2);
        let n = side + 1;
        let mut vertices = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f32 / side as f32 * 3.0 - 1.5, j as f32 / side as f32 * 3.0 - 1.5);
                let z = 2.0 + 0.15 * (x * 7.0).sin() * (y * 5.0).cos() + 0.05 * (x * 31.0 + y * 17.0).sin();
                vertices.push(Vector::new(x, y, z));
            }
        }
        let mut idx = Vec::with_capacity(2 * side * side);
        for j in 0..side {
            for i in 0..side {
                let a = (j * n + i) as u32;
                let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
                idx.push([a, b, d]);
                idx.push([a, d, c]);
            }
        }
        let fast = MeshBvh::new(&vertices, &idx);
        let packets = PacketBvh::new(&vertices, &idx);
        let mesh = TriMesh::new(vertices, idx).expect("valid grid");
        // Looking along +z from the origin (yaw 0).
        let camera = Camera::new(Vector::ZERO, 0.0, 0.0, 0.0, 60.0, 512, 512);
        Self { mesh, fast, packets, camera, fills_view: true }
    }

    /// A mesh file (OBJ or PLY) seen whole from its front (-z side), 512x512 at 60 degrees.
    pub fn from_mesh(path: &std::path::Path) -> Result<Self, super::mesh::MeshError> {
        let m = super::mesh::Mesh::load(path)?;
        let lo = m.vertices.iter().copied().fold(Vector::splat(f32::INFINITY), Vector::min);
        let hi = m.vertices.iter().copied().fold(Vector::splat(f32::NEG_INFINITY), Vector::max);
        // Far enough back that the larger of its width and height spans the view.
        let half = 0.5 * (hi.x - lo.x).max(hi.y - lo.y);
        let back = half / 30f32.to_radians().tan() + 0.5 * (hi.z - lo.z);
        let camera = Camera::new(Vector::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), 0.5 * (lo.z + hi.z) - back * 1.05), 0.0, 0.0, 0.0, 60.0, 512, 512);
        let fast = MeshBvh::new(&m.vertices, &m.triangles);
        let packets = PacketBvh::new(&m.vertices, &m.triangles);
        let mesh = TriMesh::new(m.vertices, m.triangles).map_err(|e| super::mesh::MeshError { reason: format!("{e:?}"), path: path.to_path_buf() })?;
        Ok(Self { mesh, fast, packets, camera, fills_view: false })
    }

    /// Share of the view's rays that hit the mesh.
    pub fn hit_share(&self) -> f64 {
        self.frame(Method::MeshBvhTiled) as f64 / (self.camera.width * self.camera.height) as f64
    }

    pub fn triangles(&self) -> usize {
        self.mesh.indices().len()
    }

    fn cast(&self, method: Method, ray: &Ray) -> bool {
        match method {
            Method::PlainLoop | Method::NormalTiled => self.mesh.cast_local_ray_and_get_normal(ray, f32::MAX, true).is_some(),
            Method::DepthTiled => self.mesh.cast_local_ray(ray, f32::MAX, true).is_some(),
            Method::MeshBvhTiled => self.fast.cast(ray.origin, ray.dir, f32::INFINITY).is_some(),
            Method::Packets => unreachable!("packets are cast a tile at a time"),
        }
    }

    /// Top-left corners of the view's 8x8 tiles.
    fn tiles(&self) -> Vec<(usize, usize)> {
        let (w, h) = (self.camera.width, self.camera.height);
        (0..h).step_by(8).flat_map(|v| (0..w).step_by(8).map(move |u| (u, v))).collect()
    }

    /// Casts one frame; returns the number of hits.
    pub fn frame(&self, method: Method) -> usize {
        let (w, h) = (self.camera.width, self.camera.height);
        match method {
            Method::PlainLoop => (0..h).into_par_iter().map(|v| (0..w).filter(|&u| self.cast(method, &self.camera.ray(u as f32, v as f32))).count()).sum(),
            Method::Packets => self
                .tiles()
                .par_iter()
                .map(|&(u0, v0)| {
                    let mut p = Packet::new(self.camera.eye);
                    for v in v0..(v0 + 8).min(h) {
                        for u in u0..(u0 + 8).min(w) {
                            p.set((v - v0) * 8 + (u - u0), self.camera.ray(u as f32, v as f32).dir, f32::INFINITY);
                        }
                    }
                    self.packets.cast(&mut p);
                    p.hit[..LANES].iter().filter(|&&h| h != u32::MAX).count()
                })
                .sum(),
            _ => self
                .tiles()
                .par_iter()
                .map(|&(u0, v0)| {
                    let mut hits = 0;
                    for v in v0..(v0 + 8).min(h) {
                        for u in u0..(u0 + 8).min(w) {
                            hits += self.cast(method, &self.camera.ray(u as f32, v as f32)) as usize;
                        }
                    }
                    hits
                })
                .sum(),
        }
    }

    /// Rays per second over a few frames (after one warm-up frame).
    pub fn rays_per_second(&self, method: Method) -> f64 {
        let rays = self.camera.width * self.camera.height;
        let hits = self.frame(method);
        assert!(!self.fills_view || hits == rays, "every ray should hit the grid");
        let frames = 4;
        let t = Instant::now();
        for _ in 0..frames {
            std::hint::black_box(self.frame(method));
        }
        (frames * rays) as f64 / t.elapsed().as_secs_f64()
    }
}

/// `pcmf bench-render`'s report: rays per second of each method on each thread count, on the
/// built-in grid or on `mesh` (an OBJ or PLY file).
pub fn report(threads: &[usize], mesh: Option<&std::path::Path>) -> Result<String, super::SceneError> {
    use std::fmt::Write as _;
    let (b, what) = match mesh {
        Some(p) => {
            let b = MeshBench::from_mesh(p)?;
            let what = format!("mesh {}: {} triangles; 512x512 rays, 60 deg FOV, {:.1} % of the rays hit", p.display(), b.triangles(), 100.0 * b.hit_share());
            (b, what)
        }
        None => {
            let b = MeshBench::new(50_000);
            let what = format!("built-in grid: {} triangles; 512x512 rays, 60 deg FOV, every ray hits", b.triangles());
            (b, what)
        }
    };
    let mut out = what + "\n";
    for &n in threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| super::SceneError { reason: format!("thread pool ({e})"), path: mesh.map(|p| p.to_path_buf()).unwrap_or_default() })?;
        let [base, depth, normal, fast, packets] =
            [Method::PlainLoop, Method::DepthTiled, Method::NormalTiled, Method::MeshBvhTiled, Method::Packets].map(|m| pool.install(|| b.rays_per_second(m)));
        let _ = writeln!(
            out,
            "{n:>2} thread(s): parry plain loop (TriMesh::cast_local_ray_and_get_normal) {:5.2} M rays/s | parry depth-only tiled {:5.2} | parry with normals tiled {:5.2} | MeshBvh (obvhs CWBVH) tiled {:5.2} | 64-ray packets (PacketBvh) {:5.2} M rays/s ({:.2}x the plain loop, {:.2}x MeshBvh)",
            base / 1e6,
            depth / 1e6,
            normal / 1e6,
            fast / 1e6,
            packets / 1e6,
            packets / base,
            packets / fast
        );
    }
    Ok(out)
}

/// `pcmf bench-render --scene`: whole renders of a scene file in memory, as the factory's
/// `scene:` source makes them (depth and colour, 512x512 unless the file says otherwise, no
/// files), frames per second on each thread count (frames spread over the threads, each frame
/// on one), in two rounds of `frames` so that a peak RSS growing with the frame count shows;
/// then writing the frames' files (EXR depth, PNG colour, JSON) measured apart.
pub fn scene_report(threads: &[usize], scene_file: &std::path::Path, frames: usize) -> Result<String, super::SceneError> {
    use std::fmt::Write as _;
    let scene = super::Scene::load(scene_file)?;
    let err = |reason: String| super::SceneError { reason, path: scene_file.to_path_buf() };
    let frames = frames.max(1);
    let mut out = format!("scene {}: whole frames in memory (depth + colour), {frames} frames per round\n", scene_file.display());
    for &n in threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().map_err(|e| err(format!("thread pool ({e})")))?;
        let mut cells = Vec::new();
        for round in 0..2 {
            crate::util::reset_peak_rss();
            let t = Instant::now();
            pool.install(|| (round * frames..(round + 1) * frames).into_par_iter().try_for_each(|i| super::render_frame(&scene, 0, i, false).map(drop)))?;
            let fps = frames as f64 / t.elapsed().as_secs_f64();
            cells.push(format!(
                "round {}: {fps:6.2} frames/s ({:.2} per thread), peak RSS {:.0} MiB",
                round + 1,
                fps / n as f64,
                crate::util::peak_rss_mib().unwrap_or(f64::NAN)
            ));
        }
        let _ = writeln!(out, "{n:>2} thread(s): {}", cells.join(" | "));
    }
    let tmp = std::env::temp_dir().join(format!("pcmf-bench-render-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).map_err(|e| super::SceneError { reason: format!("cannot create ({})", e.kind()), path: tmp.clone() })?;
    let rendered: Vec<super::Rendered> = (0..4).map(|i| super::render_frame(&scene, 0, i, false)).collect::<Result<_, _>>()?;
    let t = Instant::now();
    let written = rendered.iter().try_for_each(|f| super::write_frame(&tmp, f, false, false));
    let _ = std::fs::remove_dir_all(&tmp);
    written?;
    let _ = writeln!(out, "writing files (as pcmf render, 1 thread): {:.1} ms per frame", t.elapsed().as_secs_f64() * 1e3 / rendered.len() as f64);
    Ok(out)
}
