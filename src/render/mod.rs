//! The synthetic data generators: scene files -> RGB-D frames in the 3D Ken Burns layout, and
//! analytic box rooms ([`boxrooms`], a source of exact frames that needs no files).
//!
//! [`scene`] turns a scene file into a member of its family, `viewpoint` samples a view,
//! [`world`] casts rays (parry3d shapes in a BVH, tested in
//! closed form by `primitive`), [`shade`] colours hits, and
//! [`write_frame`] writes `<n>-image.png`, `<n>-depth.exr`, `<n>-meta.json`.

pub mod bench;
pub mod boxrooms;
mod builder;
mod fittings;
mod furniture;
pub mod mesh;
mod packet;
mod primitive;
pub mod scene;
mod scene_file;
pub mod shade;
pub mod source;
mod street;
mod viewpoint;
pub mod world;

use std::path::Path;

use parry3d::math::Vector;
use rand::RngExt;
use rayon::prelude::*;
use serde_json::json;

use packet::{Packet, LANES};
pub use primitive::MeshBvh;
pub use scene::{Scene, SceneError, SceneInstance};
use shade::Lighting;
use world::Hit;

/// Side of the square tiles a view is cast in (one packet of rays each).
const TILE: usize = 8;
const _: () = assert!(TILE * TILE == LANES);
pub use viewpoint::{Camera, CameraParams};

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub camera: Camera,
    /// Planar z-depth in metres, row-major; `far_m` where the ray hit nothing.
    pub depth: Vec<f32>,
    pub far_m: f32,
    /// World-frame unit normals (zero for misses).
    pub normal: Vec<[f32; 3]>,
    /// Object index per pixel, u32::MAX for misses.
    pub ids: Vec<u32>,
    pub rgb: Vec<[u8; 3]>,
    /// Scene name, seed and index: what determines the frame.
    pub scene: String,
    pub seed: u64,
    pub index: usize,
    /// The sensor model the depth was seen through ([`Rendered::see_through`]), if any.
    pub sensor: Option<String>,
}

/// Renders member `index` of a scene family for `seed`. `parallel` splits the rows over
/// rayon threads (for single large frames; batch renders parallelise over frames instead).
pub fn render_frame(scene: &Scene, seed: u64, index: usize, parallel: bool) -> Result<Rendered, SceneError> {
    let idx = (index as u64).to_le_bytes();
    let mut rng = crate::util::seed::rng(seed, &[b"scene", scene.name.as_bytes(), &idx]);
    let inst = scene.instance(&mut rng);
    let p = &scene.file.render;
    let camera = viewpoint::sample_camera(&inst, &scene.file.camera, p.far_m, &mut rng)
        .map_err(|reason| SceneError { reason: format!("frame {index}: {reason}"), path: scene.path.clone() })?;
    let lights = (0..p.lights.clamp(1, 2))
        .map(|i| {
            let (az, el) = (rng.random_range(0.0..std::f32::consts::TAU), rng.random_range(0.5f32..1.3));
            (Vector::new(az.cos() * el.cos(), el.sin(), az.sin() * el.cos()), if i == 0 { 0.8 } else { 0.35 })
        })
        .collect();
    let lighting = Lighting { lights, ambient: p.ambient };
    Ok(render_view(&inst, &camera, &lighting, p.far_m, p.samples_per_pixel.max(1), parallel, &scene.name, seed, index))
}

#[allow(clippy::too_many_arguments)]
pub fn render_view(
    inst: &SceneInstance,
    cam: &Camera,
    lighting: &Lighting,
    far_m: f32,
    spp: usize,
    parallel: bool,
    scene: &str,
    seed: u64,
    index: usize,
) -> Rendered {
    let (w, h) = (cam.width, cam.height);
    let mut out = Rendered {
        camera: cam.clone(),
        depth: vec![0.0; w * h],
        far_m,
        normal: vec![[0.0; 3]; w * h],
        ids: vec![0; w * h],
        rgb: vec![[0; 3]; w * h],
        scene: scene.to_string(),
        seed,
        index,
        sensor: None,
    };
    // A band of up to eight rows into its slices of the four planes (no per-row buffers:
    // fresh pages were a tenth of a render), cast as 8x8 tiles: each tile's centre rays are
    // one packet (the same hits as one ray at a time); jittered samples are cast one by one.
    let band = |(b, (depth, normal, ids, rgb)): (usize, (&mut [f32], &mut [[f32; 3]], &mut [u32], &mut [[u8; 3]]))| {
        let rows = depth.len() / w;
        let mut normals = [Vector::ZERO; LANES];
        for u0 in (0..w).step_by(TILE) {
            let cols = TILE.min(w - u0);
            let mut packet = Packet::new(cam.eye);
            for dv in 0..rows {
                for du in 0..cols {
                    packet.set(dv * TILE + du, cam.ray((u0 + du) as f32, (b * TILE + dv) as f32).dir, far_m);
                }
            }
            inst.world.cast_packet(&mut packet, &mut normals);
            for dv in 0..rows {
                for du in 0..cols {
                    let (u, v, lane, k) = (u0 + du, b * TILE + dv, dv * TILE + du, dv * w + u0 + du);
                    let ray = parry3d::query::Ray::new(cam.eye, Vector::new(packet.dir[0][lane], packet.dir[1][lane], packet.dir[2][lane]));
                    let centre = (packet.hit[lane] != u32::MAX).then(|| Hit { t: packet.t[lane], normal: normals[lane], object: packet.hit[lane] });
                    (depth[k], normal[k], ids[k]) = match centre {
                        Some(hit) => (hit.t, hit.normal.to_array(), hit.object),
                        None => (far_m, [0.0; 3], u32::MAX),
                    };
                    let mut c = [0.0f32; 3];
                    for s in 0..spp {
                        // Sample 0 is the centre ray already cast; the others are jittered.
                        let (r, hit) = if s == 0 {
                            (ray, centre)
                        } else {
                            let (ju, jv) = jitter(u, v, s);
                            let r = cam.ray(u as f32 + ju, v as f32 + jv);
                            (r, inst.world.cast(&r, far_m))
                        };
                        let col = match hit {
                            Some(hit) => {
                                let p = cam.eye + r.dir * hit.t;
                                let m = &inst.materials[inst.world.objects[hit.object as usize].material as usize];
                                lighting.shade(m.albedo_at(p), hit.normal)
                            }
                            None => Lighting::sky(ray.dir),
                        };
                        for k in 0..3 {
                            c[k] += col[k] / spp as f32;
                        }
                    }
                    rgb[k] = shade::to_srgb8(c);
                }
            }
        }
    };
    if w > 0 {
        let n = w * TILE;
        if parallel {
            let planes = (out.depth.par_chunks_mut(n), out.normal.par_chunks_mut(n), out.ids.par_chunks_mut(n), out.rgb.par_chunks_mut(n));
            planes.into_par_iter().enumerate().for_each(band);
        } else {
            let (d, n, i, c) = (out.depth.chunks_mut(n), out.normal.chunks_mut(n), out.ids.chunks_mut(n), out.rgb.chunks_mut(n));
            d.zip(n).zip(i).zip(c).map(|(((d, n), i), c)| (d, n, i, c)).enumerate().for_each(band);
        }
    }
    out
}

/// Sub-pixel offsets in [-0.5, 0.5) from a hash of (u, v, sample): deterministic jitter.
fn jitter(u: usize, v: usize, s: usize) -> (f32, f32) {
    let mut x = (u as u64) << 40 ^ (v as u64) << 20 ^ s as u64;
    x = x.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 29;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    let a = (x >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
    let b = ((x >> 16) & 0xff_ffff) as f32 / (1u64 << 24) as f32 - 0.5;
    (a, b)
}

impl Rendered {
    /// The Ken Burns-style meta JSON (plus what the renderer knows).
    /// The depth as a depth sensor would have measured it: holes become 0 (no data in the
    /// Ken Burns layout), the sky stays at `far_m`; `meta.json` names the sensor.
    pub fn see_through(&mut self, sensor: &crate::sources::sensor::SensorModel, seed: u64) -> Result<(), SceneError> {
        let (w, h) = (self.camera.width, self.camera.height);
        let id = format!("{:05}", self.index);
        let path = Path::new(&self.scene);
        let mut f = crate::sources::frame::Frame::from_depth(&self.scene, &id, w, h, self.depth.clone(), self.camera.intrinsics, 0.0, self.far_m, path)?;
        f.rgb = Some(self.rgb.clone());
        crate::sources::sensor::apply(sensor, &mut f, seed);
        for ((d, &z), &ok) in self.depth.iter_mut().zip(&f.depth_m).zip(&f.valid) {
            if *d < self.far_m {
                *d = if ok { z } else { 0.0 };
            }
        }
        self.sensor = Some(sensor.preset.clone());
        Ok(())
    }

    pub fn meta(&self) -> serde_json::Value {
        let k = &self.camera.intrinsics;
        let r = self.camera.world_from_camera;
        let e = self.camera.eye;
        let m = [
            [r.x_axis.x, r.y_axis.x, r.z_axis.x, e.x],
            [r.x_axis.y, r.y_axis.y, r.z_axis.y, e.y],
            [r.x_axis.z, r.y_axis.z, r.z_axis.z, e.z],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut meta = json!({
            "intSample": self.index,
            "fltFov": self.camera.fov_deg,
            "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
            "width": self.camera.width, "height": self.camera.height,
            "depth_unit_m": 1.0,
            "depth_far": self.far_m,
            "depth_kind": "planar z",
            "world_from_camera": m,
            "camera_axes": "x right, y down, z forward; world y up",
            "scene": self.scene,
            "seed": self.seed,
            "index": self.index,
        });
        if let Some(sensor) = &self.sensor {
            meta["sensor"] = sensor.as_str().into();
        }
        meta
    }
}

/// Writes `<n>-image.png`, `<n>-depth.exr`, `<n>-meta.json` (and optionally normals and
/// ids) into `dir`, `n` being the zero-padded index.
pub fn write_frame(dir: &Path, f: &Rendered, normals: bool, ids: bool) -> Result<(), SceneError> {
    let (w, h) = (f.camera.width as u32, f.camera.height as u32);
    let stem = dir.join(format!("{:05}", f.index));
    let name = |s: &str| stem.with_file_name(format!("{:05}-{s}", f.index));
    let failed = |file: &str, e: &dyn std::fmt::Display| SceneError { reason: format!("cannot write ({e})"), path: name(file) };
    let rgb: Vec<u8> = f.rgb.iter().flatten().copied().collect();
    image::save_buffer(name("image.png"), &rgb, w, h, image::ColorType::Rgb8).map_err(|e| failed("image.png", &e))?;
    crate::sources::decode::write_depth_exr(&name("depth.exr"), w as usize, h as usize, &f.depth)?;
    if normals {
        let n: Vec<u8> = f.normal.iter().flat_map(|n| n.map(|c| ((c * 0.5 + 0.5) * 255.0).round() as u8)).collect();
        image::save_buffer(name("normal.png"), &n, w, h, image::ColorType::Rgb8).map_err(|e| failed("normal.png", &e))?;
    }
    if ids {
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, f.ids.iter().map(|&i| i.min(65535) as u16).collect()).expect("size");
        img.save(name("id.png")).map_err(|e| failed("id.png", &e))?;
    }
    let meta = serde_json::to_vec_pretty(&f.meta()).expect("json");
    std::fs::write(name("meta.json"), meta).map_err(|e| failed("meta.json", &e))
}

/// Renders frames `start..start + count` of a scene into `out` (the Ken Burns layout of
/// [`write_frame`]) on `threads` threads (all cores when None), with a progress bar when
/// `progress`. Returns the seconds it took.
pub fn render_to_folder(scene: &Scene, seed: u64, start: usize, count: usize, out: &Path, threads: Option<usize>, progress: bool) -> Result<f64, SceneError> {
    render_to_folder_with(scene, seed, start, count, out, threads, progress, &crate::sources::sensor::SensorModel::none())
}

/// [`render_to_folder`], every frame's depth seen through a sensor model first (holes,
/// noise, steps; `SensorModel::none()`: the exact depth), drawn from (seed, scene name,
/// frame index) exactly as a build's scene source with that sensor and dataset seed draws it.
#[allow(clippy::too_many_arguments)]
pub fn render_to_folder_with(
    scene: &Scene,
    seed: u64,
    start: usize,
    count: usize,
    out: &Path,
    threads: Option<usize>,
    progress: bool,
    sensor: &crate::sources::sensor::SensorModel,
) -> Result<f64, SceneError> {
    use indicatif::ProgressStyle;
    let err = |reason: String| SceneError { reason, path: out.to_path_buf() };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.unwrap_or(0)).build().map_err(|e| err(format!("thread pool: {e}")))?;
    std::fs::create_dir_all(out).map_err(|e| err(format!("cannot create the output folder ({})", e.kind())))?;
    let bar = crate::util::progress::bar(count as u64, progress);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames {per_sec} ETA {eta}").expect("template").progress_chars("=> "),
    );
    let t0 = std::time::Instant::now();
    let (normals, ids) = (scene.file.render.write_normals, scene.file.render.write_ids);
    pool.install(|| {
        (start..start + count).into_par_iter().try_for_each(|i| -> Result<(), SceneError> {
            let mut f = render_frame(scene, seed, i, false)?;
            if !sensor.is_none() {
                f.see_through(sensor, seed)?;
            }
            write_frame(out, &f, normals, ids)?;
            bar.inc(1);
            Ok(())
        })
    })?;
    bar.finish_and_clear();
    Ok(t0.elapsed().as_secs_f64())
}
