//! The renderer against analytic geometry, and a round trip render -> files -> reader ->
//! unprojection back onto the scene's surfaces.

mod common;

use std::path::Path;

use parry3d::math::{Pose, Rot3, Vector};
use parry3d::shape::SharedShape;
use pcm_factory::factory::SourceConfig;
use pcm_factory::render::shade::{Lighting, Material, Pattern};
use pcm_factory::render::world::{Object, World};
use pcm_factory::render::{render_frame, render_view, write_frame, Camera, Scene, SceneInstance};

fn instance(objects: Vec<Object>) -> SceneInstance {
    SceneInstance {
        world: World::new(objects),
        materials: vec![Material::new([0.5; 3], Pattern::Solid)],
        camera_region: (Vector::ZERO, Vector::ZERO),
        floor_y: 0.0,
        look_targets: vec![],
    }
}

fn slab(centre: Vector, half: Vector, rot: Rot3) -> Object {
    Object { shape: SharedShape::cuboid(half.x, half.y, half.z), world_from_object: Pose::from_parts(centre, rot), material: 0 }
}

fn lighting() -> Lighting {
    Lighting { lights: vec![(Vector::Y, 0.8)], ambient: 0.3 }
}

#[test]
fn tilted_plane_at_known_distance_has_analytic_planar_depth() {
    for (dist, tilt_deg) in [(2.0f32, 0.0f32), (3.5, 30.0), (5.0, -50.0)] {
        let rot = Rot3::from_rotation_x(tilt_deg.to_radians());
        let half_thick = 0.01;
        // The slab's front face passes through (0, 0, dist) with normal rot * (0, 0, -1).
        let centre = Vector::new(0.0, 0.0, dist) + rot * Vector::new(0.0, 0.0, half_thick);
        let inst = instance(vec![slab(centre, Vector::new(100.0, 100.0, half_thick), rot)]);
        let cam = Camera::new(Vector::ZERO, 0.0, 0.0, 0.0, 70.0, 96, 64);
        let r = render_view(&inst, &cam, &lighting(), 1000.0, 1, false, "plane", 0, 0);
        let n = rot * Vector::new(0.0, 0.0, -1.0);
        let k = cam.intrinsics;
        for v in 0..cam.height {
            for u in 0..cam.width {
                // Ray direction with camera-z = 1: t is the planar depth.
                let d = cam.world_from_camera * Vector::new(((u as f64 - k.cx) / k.fx) as f32, ((v as f64 - k.cy) / k.fy) as f32, 1.0);
                let want = n.dot(Vector::new(0.0, 0.0, dist)) / n.dot(d);
                let got = r.depth[v * cam.width + u];
                assert!((got - want).abs() < 1e-4 * want, "tilt {tilt_deg} ({u},{v}): {got} vs {want}");
            }
        }
        // Normals face the camera.
        let c = r.normal[(cam.height / 2) * cam.width + cam.width / 2];
        assert!((Vector::from(c) - n).length() < 1e-4, "{c:?} vs {n:?}");
    }
}

#[test]
fn box_room_seen_from_its_centre() {
    // A 4 m cube room of 0.1 m slabs; camera at the centre, turned arbitrarily.
    let (s, t) = (4.0f32, 0.1f32);
    let mut objects = Vec::new();
    for axis in 0..3 {
        for side in [-1.0f32, 1.0] {
            let mut c = Vector::splat(s / 2.0);
            c[axis] = if side < 0.0 { -t / 2.0 } else { s + t / 2.0 };
            let mut half = Vector::splat(s / 2.0 + t);
            half[axis] = t / 2.0;
            objects.push(slab(c, half, Rot3::IDENTITY));
        }
    }
    let inst = instance(objects);
    let eye = Vector::splat(s / 2.0);
    let cam = Camera::new(eye, 33.0, 12.0, -7.0, 90.0, 80, 80);
    let r = render_view(&inst, &cam, &lighting(), 1000.0, 1, true, "room", 0, 0);
    let k = cam.intrinsics;
    for v in 0..cam.height {
        for u in 0..cam.width {
            let d = cam.world_from_camera * Vector::new(((u as f64 - k.cx) / k.fx) as f32, ((v as f64 - k.cy) / k.fy) as f32, 1.0);
            // Exit of the interior box [0, s]^3 along the ray.
            let want = (0..3).map(|a| if d[a] > 0.0 { (s - eye[a]) / d[a] } else { -eye[a] / d[a] }).fold(f32::INFINITY, f32::min);
            let got = r.depth[v * cam.width + u];
            assert!((got - want).abs() < 1e-4 * want, "({u},{v}): {got} vs {want}");
        }
    }
    // Looking straight at a wall from 2 m: the centre pixel's depth is 2.
    let straight = Camera::new(eye, 0.0, 0.0, 0.0, 60.0, 63, 63);
    let r = render_view(&inst, &straight, &lighting(), 1000.0, 1, false, "room", 0, 0);
    assert!((r.depth[31 * 63 + 31] - 2.0).abs() < 1e-5);
}

#[test]
fn fov_and_focal_agree_and_points_project_back() {
    let scene = Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/indoor-room.toml")).unwrap();
    let f = render_frame(&scene, 3, 1, true).unwrap();
    let meta = f.meta();
    let fov = meta["fltFov"].as_f64().unwrap();
    let fx = meta["fx"].as_f64().unwrap();
    assert!((fx - 0.5 * 512.0 / (fov.to_radians() / 2.0).tan()).abs() < 1e-6 * fx);
    assert_eq!(meta["fx"], meta["fy"]);
    assert!((35.0..=100.0).contains(&fov));
    // A pixel's hit point, expressed in the camera frame, projects back onto that pixel.
    let cam = &f.camera;
    for (u, v) in [(10usize, 20usize), (256, 256), (500, 400)] {
        let z = f.depth[v * 512 + u];
        let p_world = cam.ray(u as f32, v as f32).dir * z + cam.eye;
        let p_cam = cam.world_from_camera.transpose() * (p_world - cam.eye);
        assert!((p_cam.z - z).abs() < 1e-4 * z, "planar depth");
        let uv = cam.intrinsics.project([p_cam.x as f64, p_cam.y as f64, p_cam.z as f64]);
        assert!((uv[0] - u as f64).abs() < 1e-2 && (uv[1] - v as f64).abs() < 1e-2, "{uv:?} vs ({u},{v})");
    }
}

#[test]
fn render_is_reproducible_from_file_seed_and_index() {
    let scene = Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/street.toml")).unwrap();
    let a = render_frame(&scene, 7, 2, true).unwrap();
    let b = render_frame(&scene, 7, 2, false).unwrap();
    assert_eq!(a.depth, b.depth);
    assert_eq!(a.rgb, b.rgb);
    assert_ne!(render_frame(&scene, 7, 3, true).unwrap().depth, a.depth);
    assert_ne!(render_frame(&scene, 8, 2, true).unwrap().depth, a.depth);
    // Streets have sky: misses carry the far value.
    assert!(a.depth.contains(&a.far_m));
}

#[test]
fn round_trip_render_files_reader_unprojection_lands_on_the_surfaces() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let tmp = tempfile::tempdir().unwrap();
    for name in ["indoor-room", "street", "corridor-stairs", "cornell-box"] {
        let scene = Scene::load(&dir.join(format!("{name}.toml"))).unwrap();
        let out = tmp.path().join(name);
        std::fs::create_dir_all(&out).unwrap();
        let f = render_frame(&scene, 0, 0, true).unwrap();
        write_frame(&out, &f, true, true).unwrap();
        assert!(out.join("00000-normal.png").is_file() && out.join("00000-id.png").is_file());
        // Read back with the Ken Burns reader.
        let src = SourceConfig::parse_cli(&format!("kenburns:{}", out.display())).unwrap().open();
        let frames = src.list().unwrap();
        assert_eq!(frames.len(), 1);
        let frame = src.read(&frames[0], true).unwrap();
        assert_eq!(frame.rgb.as_ref().unwrap()[1000], f.rgb[1000]);
        assert_eq!(frame.intrinsics, f.camera.intrinsics);
        let misses = f.depth.iter().filter(|&&d| d >= f.far_m).count();
        assert_eq!(frame.valid.iter().filter(|&&ok| !ok).count(), misses, "{name}: sky is no data");
        // Unproject every valid pixel into the world: it lies on a surface of the scene.
        let mut rng = pcm_factory::util::seed::rng(0, &[b"scene", name.as_bytes(), &0u64.to_le_bytes()]);
        let inst = scene.instance(&mut rng);
        let cam = &f.camera;
        let mut worst = 0.0f32;
        for i in (0..frame.depth_m.len()).step_by(37).filter(|&i| frame.valid[i]) {
            let (u, v) = ((i % frame.width) as f64, (i / frame.width) as f64);
            let p = frame.intrinsics.unproject(u, v, frame.depth_m[i] as f64);
            let p_world = cam.world_from_camera * Vector::new(p[0] as f32, p[1] as f32, p[2] as f32) + cam.eye;
            worst = worst.max(inst.world.distance_to_surface(p_world) / (frame.depth_m[i]));
        }
        assert!(worst < 1e-4, "{name}: a point lies {worst} x depth off the surfaces");
    }
}

#[test]
fn a_scene_source_builds_a_store_without_writing_images() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/plaza.toml");
    let mut cfg = pcm_factory::factory::config::BuildConfig::defaults();
    cfg.sources.push(SourceConfig::parse_cli(&format!("scene:{}#6", scene.display())).unwrap().into());
    let mut o = pcm_factory::factory::BuildOptions::new(tmp.path().join("s"));
    o.threads = Some(2);
    let s = pcm_factory::factory::build(&cfg, &o).unwrap();
    assert_eq!((s.frames_read, s.frames_skipped), (6, 0));
    let names: Vec<String> =
        walkdir::WalkDir::new(tmp.path()).into_iter().filter_map(Result::ok).map(|e| e.file_name().to_string_lossy().to_string()).collect();
    assert!(!names.iter().any(|n| n.ends_with(".png") || n.ends_with(".exr")));
}

#[test]
fn a_scene_sources_fov_overrides_replace_the_scene_files_camera_fovs() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/plaza.toml");
    let table =
        |extra: &str| -> SourceConfig { toml::from_str(&format!("kind = \"scene\"\npath = {:?}\ncount = 4\n{extra}", scene.display().to_string())).unwrap() };
    // Horizontal FOV of each frame, from its intrinsics.
    let fovs = |c: &SourceConfig| -> Vec<f64> {
        let src = c.open();
        src.list()
            .unwrap()
            .iter()
            .map(|r| {
                let f = src.read(r, false).unwrap();
                (2.0 * (f.width as f64 / (2.0 * f.intrinsics.fx)).atan()).to_degrees()
            })
            .collect()
    };
    for f in fovs(&table("fov_list_deg = [42.0, 77.0]")) {
        assert!((f - 42.0).abs() < 0.1 || (f - 77.0).abs() < 0.1, "{f}");
    }
    for f in fovs(&table("fov_deg = [30.0, 31.0]\nfov_distribution = \"log-uniform\"")) {
        assert!((29.9..31.1).contains(&f), "{f}");
    }
    // Without overrides the config serialises as before (stores keep their bytes).
    assert!(!toml::to_string(&table("")).unwrap().contains("fov"));
    // An override the camera cannot take is refused with the scene file named.
    let src = table("fov_deg = [10.0, 200.0]").open();
    let e = src.list().err().unwrap().to_string();
    assert!(e.contains("fov_deg") && e.contains("plaza.toml"), "{e}");
}

#[test]
fn rendering_through_a_sensor_writes_the_holes_a_build_with_that_sensor_sees() {
    use pcm_factory::sources::sensor::SensorModel;
    let tmp = tempfile::tempdir().unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/furnished-room.toml");
    let scene = Scene::load(&path).unwrap();
    let kinect = SensorModel::preset("kinect-v1").unwrap();
    pcm_factory::render::render_to_folder_with(&scene, 0, 0, 2, tmp.path(), Some(2), false, &kinect).unwrap();
    // The build's scene source with the same sensor and seeds.
    let entry: pcm_factory::factory::select::SourceEntry =
        toml::from_str(&format!("kind = \"scene\"\npath = {:?}\ncount = 2\nsensor = \"kinect-v1\"", path.display().to_string())).unwrap();
    let built = entry.open_with_sensor(0);
    let written = SourceConfig::parse_cli(&format!("kenburns:{}", tmp.path().display())).unwrap().open();
    let (refs_b, refs_w) = (built.list().unwrap(), written.list().unwrap());
    assert_eq!(refs_w.len(), 2);
    for (rb, rw) in refs_b.iter().zip(&refs_w) {
        let (b, w) = (built.read(rb, false).unwrap(), written.read(rw, false).unwrap());
        let holes = b.valid.iter().filter(|v| !**v).count();
        assert!(holes > b.valid.len() / 100, "the sensor made holes ({holes})");
        assert_eq!(b.valid, w.valid, "the written frame has the build's holes");
        let worst = b.depth_m.iter().zip(&w.depth_m).map(|(x, y)| (x - y).abs() / x.max(1e-3)).fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "depth differs by {worst}");
    }
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("00000-meta.json")).unwrap()).unwrap();
    assert_eq!(meta["sensor"], "kinect-v1");
}

#[test]
fn bad_scene_files_give_one_line_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let cases = [
        (write("typo.toml", "generator = \"room\"\n[room]\nwidht_m = [1.0, 2.0]\n"), "widht_m", "typo.toml"),
        (write("gen.toml", "generator = \"castle\"\n"), "castle", "gen.toml"),
        (write("fov.toml", "generator = \"room\"\n[camera]\nfov_deg = [10.0, 200.0]\n"), "fov_deg", "fov.toml"),
        (write("mesh.toml", "generator = \"meshes\"\n[[meshes.items]]\npath = \"nope.obj\"\n"), "bad OBJ", "nope.obj"),
        (write("dark.toml", "generator = \"room\"\n[room]\ndark_chance = 1.5\n"), "room.dark_chance 1.5 is not a probability", "dark.toml"),
        (write("aim.toml", "generator = \"room\"\n[camera]\naim_chance = -0.1\n"), "aim_chance", "aim.toml"),
    ];
    for (path, reason, file) in cases {
        let e = Scene::load(&path).err().unwrap().to_string();
        assert!(e.contains(reason) && e.ends_with(file) && !e.contains('\n'), "{e}");
    }
    // A camera that can never be placed: the error says why views were rejected.
    let p = write("tight.toml", "generator = \"room\"\n[camera]\nmax_tries = 5\nclearance_m = 50.0\n");
    let e = render_frame(&Scene::load(&p).unwrap(), 0, 0, false).err().unwrap().to_string();
    assert!(e.contains("no acceptable camera in 5 tries") && e.contains("5 too close") && e.ends_with("tight.toml"), "{e}");
}

#[test]
fn meshes_load_from_obj_and_ply() {
    use pcm_factory::render::mesh::Mesh;
    let cornell = Mesh::load(&common::real().join("meshes/cornell_box/CornellBox-Original.obj")).unwrap();
    // 18 quads, triangulated.
    assert_eq!(cornell.triangles.len(), 36);
    // Re-centred on the floor; about 2 x 2 x 2 units.
    let lo = cornell.vertices.iter().copied().fold(Vector::splat(f32::INFINITY), Vector::min);
    let hi = cornell.vertices.iter().copied().fold(Vector::splat(f32::NEG_INFINITY), Vector::max);
    assert_eq!(lo.y, 0.0);
    assert!((lo.x + hi.x).abs() < 1e-6 && (lo.z + hi.z).abs() < 1e-6);
    assert!(((hi - lo) - Vector::splat(2.0)).abs().max_element() < 0.1, "{:?}", hi - lo);
    let tmp = tempfile::tempdir().unwrap();
    let ply = tmp.path().join("t.ply");
    std::fs::write(
        &ply,
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n4 0 1 2 3\n",
    )
    .unwrap();
    let m = Mesh::load(&ply).unwrap();
    assert_eq!(m.triangles.len(), 3);
    std::fs::write(&ply, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 1 2\n").unwrap();
    let e = Mesh::load(&ply).unwrap_err().to_string();
    assert!(e.contains("indexes past 1 vertices") && e.ends_with("t.ply"), "{e}");
}

#[test]
fn every_scene_file_loads_and_renders() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(text.starts_with('#'), "{}: start with a comment saying what the scene is for", p.display());
            let scene = Scene::load(&p).unwrap_or_else(|e| panic!("{e}"));
            let f = render_frame(&scene, 0, 0, true).unwrap_or_else(|e| panic!("{e}"));
            let valid = f.depth.iter().filter(|&&d| d < f.far_m).count();
            assert!(valid > f.depth.len() / 3, "{}: mostly empty view", p.display());
            n += 1;
        }
    }
    assert!(n >= 5);
}

#[test]
fn mesh_bvh_agrees_with_parry_on_a_mesh() {
    use pcm_factory::render::mesh::Mesh;
    use pcm_factory::render::MeshBvh;
    let cornell = Mesh::load(&common::real().join("meshes/cornell_box/CornellBox-Original.obj")).unwrap();
    let fast = MeshBvh::new(&cornell.vertices, &cornell.triangles);
    let parry = cornell.scaled_shape(1.0);
    let cam = Camera::new(Vector::new(0.0, 1.0, -3.5), 0.0, 0.0, 0.0, 70.0, 64, 64);
    let (mut hits, mut both) = (0, 0);
    for v in 0..64 {
        for u in 0..64 {
            let ray = cam.ray(u as f32, v as f32);
            let a = fast.cast(ray.origin, ray.dir, f32::INFINITY).map(|h| h.1);
            let b = parry.cast_local_ray(&ray, f32::MAX, false);
            hits += a.is_some() as usize;
            if let (Some(a), Some(b)) = (a, b) {
                assert!((a - b).abs() < 1e-4 * b, "({u},{v}): {a} vs {b}");
                both += 1;
            } else {
                assert_eq!(a.is_some(), b.is_some(), "({u},{v})");
            }
        }
    }
    assert!(hits > 1000 && both == hits, "{hits} {both}");
}

#[test]
fn the_ray_casting_benchmark_takes_a_mesh_file_and_sees_it_whole() {
    let cornell = common::real().join("meshes/cornell_box/CornellBox-Original.obj");
    let b = pcm_factory::render::bench::MeshBench::from_mesh(&cornell).unwrap();
    assert_eq!(b.triangles(), 36);
    // Seen whole from the front: the box fills most of the view, with a margin around it.
    let hits = b.hit_share();
    assert!(hits > 0.6 && hits < 0.98, "{hits}");
    // The packets and the single rays agree on which of the view's rays hit; parry's casts
    // (another edge test) differ at a handful of rays along edges.
    use pcm_factory::render::bench::Method;
    let n = b.frame(Method::MeshBvhTiled);
    assert_eq!(b.frame(Method::Packets), n);
    assert!(b.frame(Method::DepthTiled).abs_diff(n) < 20, "{n}");
    let e = pcm_factory::render::bench::MeshBench::from_mesh(Path::new("/nonexistent/mesh.ply")).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("mesh.ply") && !e.contains('\n'), "{e}");
}

fn scene_file(dir: &Path, name: &str, text: &str) -> Scene {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    Scene::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn furnished_rooms_are_made_of_many_parts_of_many_shapes() {
    use parry3d::shape::ShapeType;
    let load = |name: &str| Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)).unwrap();
    let (new, old) = (load("furnished-room.toml"), load("indoor-room.toml"));
    let mut types = std::collections::BTreeSet::new();
    let (mut parts_new, mut parts_old) = (Vec::new(), Vec::new());
    for i in 0..20u64 {
        let inst = new.instance(&mut pcm_factory::util::seed::rng(i, &[b"t"]));
        types.extend(inst.world.objects.iter().map(|o| format!("{:?}", o.shape.shape_type())));
        parts_new.push(inst.world.objects.len() as f32);
        parts_old.push(old.instance(&mut pcm_factory::util::seed::rng(i, &[b"t"])).world.objects.len() as f32);
    }
    let (n, o) = (median(parts_new), median(parts_old));
    assert!(n > 3.0 * o, "furnished rooms: {n} parts, box rooms: {o}");
    for t in [ShapeType::Cuboid, ShapeType::RoundCuboid, ShapeType::Cylinder, ShapeType::Cone, ShapeType::Ball] {
        assert!(types.contains(&format!("{t:?}")), "no {t:?} in {types:?}");
    }
}

#[test]
fn a_second_room_is_seen_through_its_door_and_an_l_shape_has_its_corner_block() {
    let tmp = tempfile::tempdir().unwrap();
    let base = "generator = \"room\"\n[room]\ndoors = [0, 0]\nwindows = [0, 0]\nfurniture = [4, 4]\nstyle = \"families\"\n";
    // From the room's centre, look towards the back wall (z < 0): through the only opening
    // rays reach the second room behind it, never the distant enclosure (15 m and more).
    for (chance, behind_wall) in [(1.0, true), (0.0, false)] {
        let scene = scene_file(tmp.path(), "two.toml", &format!("{base}second_room_chance = {chance}\n"));
        let mut seen_behind = false;
        for i in 0..6u64 {
            let inst = scene.instance(&mut pcm_factory::util::seed::rng(i, &[b"two"]));
            let (lo, hi) = inst.camera_region;
            let eye = (lo + hi) * 0.5 + Vector::new(0.0, 1.0, 0.0);
            for a in -40..=40 {
                for e in -3..=6 {
                    let dir = Vector::new((a as f32 * 0.035).sin(), e as f32 * 0.1, -(a as f32 * 0.035).cos()).normalize();
                    let t = inst.world.cast(&parry3d::query::Ray::new(eye, dir), 100.0).expect("a closed room").t;
                    assert!(t < 14.0, "a ray left the rooms ({t} m)");
                    seen_behind |= (eye + dir * t).z < -0.13;
                }
            }
        }
        assert_eq!(seen_behind, behind_wall, "second_room_chance {chance}");
    }
    let scene = scene_file(tmp.path(), "l.toml", &format!("{base}l_shape_chance = 1.0\n"));
    for i in 0..4u64 {
        let inst = scene.instance(&mut pcm_factory::util::seed::rng(i, &[b"l"]));
        let (lo, hi) = inst.camera_region;
        let blocks = inst
            .world
            .objects
            .iter()
            .map(|o| o.shape.compute_aabb(&o.world_from_object))
            .filter(|b| b.mins.y == 0.0 && b.maxs.y >= 2.39 && b.mins.x >= lo.x - 0.31 && b.maxs.x <= hi.x + 0.31)
            .filter(|b| b.mins.z >= lo.z - 0.31 && b.maxs.z <= hi.z + 0.31 && b.maxs.x - b.mins.x >= 0.9 && b.maxs.z - b.mins.z >= 0.9)
            .count();
        assert_eq!(blocks, 1, "instance {i}");
    }
}

#[test]
fn user_assets_are_scattered_in_furnished_rooms() {
    let tmp = tempfile::tempdir().unwrap();
    let cornell = common::real().join("meshes/cornell_box/CornellBox-Original.obj");
    let text = format!(
        "generator = \"room\"\n[room]\nfurniture = [2, 2]\nstyle = \"families\"\n[[room.assets]]\npath = \"{}\"\ncount = [3, 3]\nscale = [0.2, 0.2]\n",
        cornell.display()
    );
    let scene = scene_file(tmp.path(), "assets.toml", &text);
    let inst = scene.instance(&mut pcm_factory::util::seed::rng(0, &[b"a"]));
    let meshes: Vec<_> = inst.world.objects.iter().filter(|o| o.shape.as_trimesh().is_some()).collect();
    assert_eq!(meshes.len(), 3);
    for m in meshes {
        let b = m.shape.compute_aabb(&m.world_from_object);
        // 2 units x 0.2, resting on the floor.
        assert!((b.maxs.y - b.mins.y - 0.4).abs() < 0.03 && b.mins.y.abs() < 1e-4, "{b:?}");
    }
}

#[test]
fn views_keep_to_the_median_depth_asked_for() {
    let tmp = tempfile::tempdir().unwrap();
    let text = "generator = \"room\"\n[room]\nstyle = \"families\"\n[camera]\nwidth = 128\nheight = 96\nmedian_depth_m = [2.0, 2.4]\n";
    let scene = scene_file(tmp.path(), "m.toml", text);
    for i in 0..5 {
        let f = render_frame(&scene, 0, i, false).unwrap();
        let m = median(f.depth.iter().copied().filter(|&d| d < f.far_m).collect());
        assert!((1.8..2.65).contains(&m), "frame {i}: median depth {m}");
    }
}

#[test]
fn the_scene_benchmark_reports_both_rounds_and_file_writing() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.toml");
    let r = pcm_factory::render::bench::scene_report(&[1], &scene, 2).unwrap();
    let rates: Vec<f64> = r.split("round ").skip(1).map(|c| c.split_whitespace().nth(1).unwrap().parse().unwrap()).collect();
    assert_eq!(rates.len(), 2, "{r}");
    assert!(rates.iter().all(|&x| x.is_finite() && x > 0.0), "{r}");
    let ms: f64 = r.split("writing files (as pcmf render, 1 thread): ").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    assert!(ms > 0.0, "{r}");
    let e = pcm_factory::render::bench::scene_report(&[1], Path::new("nope.toml"), 1).err().unwrap().to_string();
    assert!(e.contains("cannot read scene") && e.ends_with("nope.toml"), "{e}");
}

#[test]
fn aimed_views_look_straight_at_a_piece_of_furniture() {
    let tmp = tempfile::tempdir().unwrap();
    let base = "generator = \"room\"\n[room]\nfurniture = [6, 6]\nstyle = \"families\"\nlook_at_furniture = true\n[camera]\nwidth = 64\nheight = 48\nroll_deg = [0.0, 0.0]\naim_yaw_deg = [0.0, 0.0]\naim_pitch_deg = [0.0, 0.0]\n";
    for (chance, aimed_all) in [(1.0, true), (0.0, false)] {
        let scene = scene_file(tmp.path(), "aim.toml", &format!("{base}aim_chance = {chance}\n"));
        let mut aimed = 0;
        for i in 0..8usize {
            let f = render_frame(&scene, 0, i, false).unwrap();
            // The same instance the frame was rendered from.
            let idx = (i as u64).to_le_bytes();
            let inst = scene.instance(&mut pcm_factory::util::seed::rng(0, &[b"scene", scene.name.as_bytes(), &idx]));
            assert!(!inst.look_targets.is_empty());
            let axis = f.camera.world_from_camera.z_axis;
            let best = inst.look_targets.iter().map(|t| (*t - f.camera.eye).normalize().dot(axis)).fold(-1.0f32, f32::max);
            aimed += (best > 0.1f32.to_radians().cos()) as usize;
        }
        if aimed_all {
            assert_eq!(aimed, 8);
        } else {
            assert!(aimed <= 1, "{aimed} free views point at a piece");
        }
    }
}

#[test]
fn door_leaves_stand_open_into_the_room() {
    let tmp = tempfile::tempdir().unwrap();
    let text = "generator = \"room\"\n[room]\ndoors = [1, 1]\nwindows = [0, 0]\nfurniture = [8, 8]\nstyle = \"families\"\ndoor_leaf_chance = 1.0\n";
    let scene = scene_file(tmp.path(), "door.toml", text);
    for i in 0..6u64 {
        let inst = scene.instance(&mut pcm_factory::util::seed::rng(i, &[b"door"]));
        let (lo, hi) = inst.camera_region;
        // The leaf: a 4 cm slab as tall as the opening less a centimetre (2.04 m).
        let leaves: Vec<_> = inst
            .world
            .objects
            .iter()
            .filter(|o| o.shape.as_cuboid().is_some_and(|c| (c.half_extents.y - 1.02).abs() < 1e-4 && (c.half_extents.z - 0.02).abs() < 1e-4))
            .collect();
        assert_eq!(leaves.len(), 1, "instance {i}");
        // Its middle is inside the room (walls at 0.3 m outside the camera region), opened
        // at least 10 degrees about the hinge at the wall's face: half its width x sin 10
        // less half its thickness x cos 10 from every wall (shut, it would be in the wall).
        let c = leaves[0].world_from_object.translation;
        let inside = [c.x - (lo.x - 0.3), hi.x + 0.3 - c.x, c.z - (lo.z - 0.3), hi.z + 0.3 - c.z].into_iter().fold(f32::INFINITY, f32::min);
        let half = leaves[0].shape.as_cuboid().unwrap().half_extents.x;
        let a = 10f32.to_radians();
        assert!(inside > half * a.sin() - 0.02 * a.cos() - 1e-3, "instance {i}: {inside} m inside");
    }
}
