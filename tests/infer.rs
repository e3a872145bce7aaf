//! Inference and evaluation with trained networks: input formats, the focal-shift-focal
//! chain, the corrected cloud as PLY, and the evaluation report.
#![cfg(feature = "train")]

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use pcm_factory::factory::SourceConfig;
use pcm_factory::infer::{corrected_points, infer_paths, read_map, FocalMethod, InferOptions, MapKind, Pcm, RecoverOptions};
use pcm_factory::model::FocalOutput;
use pcm_factory::sample::{network_map, NormMode, Normalisation, Task};
use pcm_factory::sources::decode;
use pcm_factory::sources::frame::Frame;
use pcm_factory::train::{checkpoint, train, TrainOptions};
use pcm_factory::workflows::eval::{
    absrel_of_correction, absrel_of_map, absrel_scale_aligned, evaluate, frame_readers, store_build_config, EvalOptions, TestShift,
};

/// `pcmf infer`'s defaults for depth maps from 60 degrees, quiet, written beside the input.
fn infer_options() -> InferOptions {
    InferOptions {
        kind: MapKind::Depth,
        scale: 1.0,
        fov_deg: 60.0,
        focal_px: None,
        rgb: None,
        out: None,
        recover: RecoverOptions::default(),
        preview: false,
        progress: false,
    }
}

/// A trained shift and focal pair (1 epoch each on the box-room store), once per binary.
fn models() -> (PathBuf, PathBuf) {
    static ONCE: OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> = OnceLock::new();
    let (_, s, f) = ONCE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (s, f) = train_pair(&common::store(), 1, dir.path());
        (dir, s, f)
    });
    (s.clone(), f.clone())
}

/// A shift and a focal network of the small config trained on `store` for `epochs`, into
/// `dir`/shift and `dir`/focal.
fn train_pair(store: &Path, epochs: u64, dir: &Path) -> (PathBuf, PathBuf) {
    let mut tc = common::small();
    tc.optim.epochs = epochs;
    let run = |task: Task| {
        let out = dir.join(task.name());
        train(&TrainOptions { task, store: store.to_path_buf(), config: tc.clone(), out: out.clone(), resume: false, device: common::device(), quiet: true })
            .unwrap();
        out
    };
    (run(Task::Shift), run(Task::Focal))
}

/// A focal network of the small config, changed by `change`, trained 1 epoch on the box-room
/// store into `out`.
fn train_focal(out: &Path, change: impl FnOnce(&mut pcm_factory::train::TrainConfig)) {
    let mut tc = common::small();
    tc.optim.epochs = 1;
    change(&mut tc);
    train(&TrainOptions {
        task: Task::Focal,
        store: common::store(),
        config: tc,
        out: out.to_path_buf(),
        resume: false,
        device: common::device(),
        quiet: true,
    })
    .unwrap();
}

fn boxroom_frame(i: usize) -> Frame {
    let src = SourceConfig::parse_cli("boxrooms:8").unwrap().open();
    let refs = src.list().unwrap();
    src.read(&refs[i], true).unwrap()
}

/// Box room `i`'s true depth as `pcm`'s map (one that needs no correction), with a
/// 60-degree initial focal.
fn boxroom_map(pcm: &Pcm, i: usize) -> (pcm_factory::sample::NetworkMap, pcm_factory::geometry::camera::Intrinsics) {
    let frame = boxroom_frame(i);
    let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() }, Path::new("x")).unwrap();
    let f0 = pcm_factory::geometry::camera::focal_from_fov(60.0, frame.height);
    (map, pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height))
}

/// The test networks and [`boxroom_map`] `i`.
fn loaded_with_boxroom_map(i: usize) -> (Pcm, pcm_factory::sample::NetworkMap, pcm_factory::geometry::camera::Intrinsics) {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let (map, k0) = boxroom_map(&pcm, i);
    (pcm, map, k0)
}

#[test]
fn maps_read_from_png_exr_and_npy_with_their_values_scaled() {
    let tmp = tempfile::tempdir().unwrap();
    // 16-bit PNG, millimetres: 0 is invalid.
    let png = tmp.path().join("d.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(3, 2, vec![1000, 2000, 0, 4000, 500, 250]).unwrap().save(&png).unwrap();
    let m = read_map(&png, 0.001).unwrap();
    assert_eq!((m.width, m.height), (3, 2));
    assert_eq!(m.data, vec![1.0, 2.0, 0.0, 4.0, 0.5, 0.25]);
    // EXR (float32, NaN and negative invalid).
    let exr = tmp.path().join("d.exr");
    decode::write_depth_exr(&exr, 2, 2, &[1.5, f32::NAN, -1.0, 3.0]).unwrap();
    assert_eq!(read_map(&exr, 2.0).unwrap().data, vec![3.0, 0.0, 0.0, 6.0]);
    // .npy written by numpy: float32 and float64, (H, W) and (H, W, 1).
    let py = tmp.path().join("w.py");
    std::fs::write(
        &py,
        "import numpy as np, sys\nd = sys.argv[1]\n\
         np.save(d + '/a.npy', np.array([[2.0, 4.0], [0.0, 8.0]], dtype=np.float32))\n\
         np.save(d + '/b.npy', np.array([[2.0, 4.0], [0.0, 8.0]], dtype=np.float64)[:, :, None])\n\
         np.save(d + '/c.npy', np.zeros((2, 2, 3), dtype=np.float32))\n",
    )
    .unwrap();
    let st = std::process::Command::new(common::python()).arg(&py).arg(tmp.path()).status().unwrap();
    assert!(st.success());
    for f in ["a.npy", "b.npy"] {
        let m = read_map(&tmp.path().join(f), 1.0).unwrap();
        assert_eq!((m.width, m.height, m.data.clone()), (2, 2, vec![2.0, 4.0, 0.0, 8.0]), "{f}");
    }
    let e = read_map(&tmp.path().join("c.npy"), 1.0).unwrap_err().to_string();
    assert!(e.contains("shape") && e.contains("c.npy"), "{e}");
    let bad = tmp.path().join("x.npy");
    std::fs::write(&bad, b"not numpy").unwrap();
    assert!(read_map(&bad, 1.0).unwrap_err().to_string().contains("x.npy"));
}

#[test]
fn inference_chains_focal_shift_focal_and_writes_a_consistent_cloud() {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let frame = boxroom_frame(2);
    let depth = tmp.path().join("room-depth.exr");
    decode::write_depth_exr(&depth, frame.width, frame.height, &frame.depth_m).unwrap();
    let rgb = tmp.path().join("room.png");
    image::RgbImage::from_fn(frame.width as u32, frame.height as u32, |u, v| image::Rgb([u as u8, v as u8, 7])).save(&rgb).unwrap();
    let out = tmp.path().join("out/cloud.ply");
    let opts = InferOptions { rgb: Some(rgb), out: Some(out.clone()), recover: RecoverOptions::reference(), ..infer_options() };
    let res = infer_paths(&pcm, std::slice::from_ref(&depth), &opts).unwrap();
    let o = res.into_iter().next().unwrap().unwrap();
    let r = &o.recovery;
    // The chain: f1 = f0 / a1, f2 = f1 / a2, with f0 from a 60 degree vertical FOV.
    let f0 = 0.5 * frame.height as f64 / 30f64.to_radians().tan();
    assert!((r.initial_focal_px - f0).abs() < 1e-9);
    for s in [&r.steps[0], &r.steps[2]] {
        assert_eq!(s.used, s.output.clamp(pcm.focal_range[0], pcm.focal_range[1]));
    }
    assert!((r.steps[0].focal_px - f0 / r.steps[0].used).abs() < 1e-6);
    assert!((r.focal_px - f0 / (r.steps[0].used * r.steps[2].used)).abs() < 1e-6);
    assert!(r.shift >= pcm.shift_range[0] && r.shift <= pcm.shift_range[1]);
    let plane = decode::Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() };
    let map = pcm.prepare(&plane, Path::new("x")).unwrap();
    assert_eq!(r.shift, r.steps[1].output.clamp(pcm.shift_range[0], pcm.shift_range[1]).min(pcm.shift_cap(&map)));
    assert!(r.shift < map.range.0 as f64, "the nearest surface stays in front of the camera");
    // The same input gives the same answer.
    let again = infer_paths(&pcm, std::slice::from_ref(&depth), &opts).unwrap().into_iter().next().unwrap().unwrap();
    assert_eq!(again.recovery.focal_px, r.focal_px);
    // Test-time views: two views (a second draw, mirrored) give another answer, still the chain.
    let mut two = Pcm::load(&shift, &focal, common::device()).unwrap();
    two.views = 2;
    let o2 = infer_paths(&two, &[depth], &InferOptions { out: Some(tmp.path().join("out2/cloud.ply")), rgb: None, ..opts })
        .unwrap()
        .into_iter()
        .next()
        .unwrap()
        .unwrap();
    let r2 = &o2.recovery;
    assert_ne!(r2.steps[0].output, r.steps[0].output);
    assert!(r2.steps.iter().all(|s| s.output.is_finite()));
    assert!((r2.focal_px - f0 / (r2.steps[0].used * r2.steps[2].used)).abs() < 1e-6);

    // The PLY opens with a PLY parser: one coloured vertex per valid pixel left by the shift.
    let mut f = std::fs::File::open(&o.ply).unwrap();
    let ply = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new().read_ply(&mut f).unwrap();
    let verts = &ply.payload["vertex"];
    let valid = frame.depth_m.iter().filter(|&&d| d > 0.0).count();
    assert_eq!(verts.len(), valid - r.dropped_pixels);
    assert!(ply.header.elements["vertex"].properties.contains_key("red"));
    // The first vertex is the first pixel (row-major) whose corrected depth is positive.
    let plane = decode::Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() };
    let p = pcm.prepare(&plane, Path::new("x")).unwrap();
    let i0 = p.dn.iter().position(|&z| z.is_finite() && z as f64 - r.shift > 0.0).unwrap();
    let (u0, v0) = ((i0 % frame.width) as f64, (i0 / frame.width) as f64);
    assert_eq!((verts[0]["red"].clone(), verts[0]["green"].clone()), (ply_rs_bw::ply::Property::UChar(u0 as u8), ply_rs_bw::ply::Property::UChar(v0 as u8)));
    // Every vertex lies on its pixel's ray under the recovered focal: x/z = (u - cx)/f.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&o.json).unwrap()).unwrap();
    assert_eq!(json["recovery"]["focal_px"].as_f64().unwrap(), r.focal_px);
    let get = |v: &ply_rs_bw::ply::DefaultElement, k: &str| match v[k] {
        ply_rs_bw::ply::Property::Float(x) => x as f64,
        _ => panic!("{k} is not a float"),
    };
    let cx = (frame.width as f64 - 1.0) / 2.0;
    let first = &verts[0];
    let (x, y, z) = (get(first, "x"), -get(first, "y"), -get(first, "z"));
    assert!((x / z - (u0 - cx) / r.focal_px).abs() < 1e-5, "{} vs {}", x / z, (u0 - cx) / r.focal_px);
    let cy = (frame.height as f64 - 1.0) / 2.0;
    assert!((y / z - (v0 - cy) / r.focal_px).abs() < 1e-5, "{} vs {}", y / z, (v0 - cy) / r.focal_px);
    // Its depth is the shift-corrected normalised depth, back in input units.
    assert!((z - (p.dn[i0] as f64 - r.shift) * p.norm.scale).abs() < 1e-4 * z.max(1.0));
}

/// Maps too small to say anything about their focal or shift are refused with one line that
/// names the file (and nothing is written); a sparse map passes with a warning in its JSON.
#[test]
fn maps_too_small_are_refused_and_weak_ones_warned() {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let opts = InferOptions { out: Some(tmp.path().join("out")), ..infer_options() };
    let write = |name: &str, w: usize, h: usize, valid: &dyn Fn(usize, usize) -> bool| {
        let path = tmp.path().join(name);
        let data: Vec<f32> = (0..w * h).map(|i| if valid(i % w, i / w) { 1.0 + 0.01 * (i % w) as f32 } else { 0.0 }).collect();
        decode::write_depth_exr(&path, w, h, &data).unwrap();
        path
    };
    let one = write("one.exr", 1, 1, &|_, _| true);
    let four = write("four.exr", 4, 4, &|_, _| true);
    let few = write("few.exr", 40, 40, &|u, v| u < 20 && v < 40);
    let res = infer_paths(&pcm, &[one.clone(), four.clone(), few.clone()], &opts).unwrap();
    for (r, (path, why)) in res.iter().zip([(&one, "map is 1x1"), (&four, "map is 4x4"), (&few, "map has 800 valid pixels")]) {
        let e = format!("{:#}", r.as_ref().err().expect("refused"));
        assert!(e.contains(why) && e.contains(&path.display().to_string()) && !e.contains('\n'), "{e}");
    }
    assert!(!tmp.path().join("out").exists() || std::fs::read_dir(tmp.path().join("out")).unwrap().next().is_none(), "nothing written for refused maps");
    // A sparse box room (every sixth row and column kept: 2.8 % valid) is recovered, with a warning.
    let frame = boxroom_frame(2);
    let sparse: Vec<f32> = frame
        .depth_m
        .iter()
        .enumerate()
        .map(|(i, &d)| if (i % frame.width).is_multiple_of(6) && (i / frame.width).is_multiple_of(6) { d } else { 0.0 })
        .collect();
    let valid = sparse.iter().filter(|&&d| d > 0.0).count();
    assert!(valid >= pcm_factory::infer::depth_map::MIN_VALID_PIXELS, "{valid} pixels of a {}x{} room", frame.width, frame.height);
    let path = tmp.path().join("sparse.exr");
    decode::write_depth_exr(&path, frame.width, frame.height, &sparse).unwrap();
    let o = infer_paths(&pcm, &[path], &InferOptions { out: Some(tmp.path().join("sparse.ply")), ..opts }).unwrap().remove(0).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&o.json).unwrap()).unwrap();
    let w = doc["warnings"].as_array().unwrap();
    assert!(w.iter().any(|w| w.as_str().unwrap().starts_with("sparse: 2.")), "{w:?}");
}

/// `--preview`: the picture of a shifted box room before and after recovery. Each panel fits
/// its cloud by percentiles, so a cloud right up to scale lands on the truth's pixels: the
/// recovered room's panels match the truth's (whose walls are straight), the shifted one's
/// are bent away from them.
#[test]
fn the_preview_draws_the_recovered_room_where_the_truth_lies_and_the_shifted_one_bent() {
    use pcm_factory::geometry::camera::{focal_from_fov, Intrinsics};
    use pcm_factory::infer::preview::{Fit, View};
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for i in 0..8 {
        let frame = boxroom_frame(i);
        let p: Vec<f32> = frame.depth_m.iter().map(|&d| if d > 0.0 { d + 1.5 } else { 0.0 }).collect();
        let path = tmp.path().join(format!("room{i}.exr"));
        decode::write_depth_exr(&path, frame.width, frame.height, &p).unwrap();
        let opts = InferOptions { out: Some(tmp.path().join(format!("room{i}.ply"))), preview: true, ..infer_options() };
        let o = infer_paths(&pcm, &[path], &opts).unwrap().remove(0).unwrap();
        let png = o.preview.clone().expect("a preview");
        assert_eq!(png, tmp.path().join(format!("room{i}.preview.png")));
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), pcm_factory::infer::preview::size(2), "two clouds, two views each");
        // The solver's answer on the rooms it is sure of (the networks' on the others are
        // not the truth).
        let r = &o.recovery;
        if r.decision.focal != "planes" || (r.fov_vertical_deg - pcm_factory::geometry::camera::fov_from_focal(frame.intrinsics.fy, frame.height)).abs() > 1.0 {
            continue;
        }
        let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: p.clone() }, Path::new("x")).unwrap();
        let f0 = focal_from_fov(60.0, frame.height);
        let k0 = Intrinsics::centred(f0, f0, frame.width, frame.height);
        let after = pcm_factory::infer::corrected_points(&map, r, &k0);
        let before = pcm_factory::infer::points_at(&map, map.norm.target_for(0.0), f0, &k0);
        let truth = |i: usize| {
            let q = frame.intrinsics.unproject((i % frame.width) as f64, (i / frame.width) as f64, frame.depth_m[i] as f64);
            [q[0] as f32, q[1] as f32, q[2] as f32]
        };
        // Median pixel distance to the truth's pixel over the points both clouds hold.
        let off = |cloud: &[([f32; 3], usize)], view: View| {
            let (fc, ft) = (Fit::of(&cloud.iter().map(|c| c.0).collect::<Vec<_>>()), Fit::of(&cloud.iter().map(|c| truth(c.1)).collect::<Vec<_>>()));
            let mut d: Vec<f64> = cloud
                .iter()
                .map(|(q, i)| {
                    let (a, b) = (fc.pixel(view, *q), ft.pixel(view, truth(*i)));
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                })
                .collect();
            d.sort_by(f64::total_cmp);
            d[d.len() / 2]
        };
        for view in [View::Above, View::Side] {
            let (a, b) = (off(&after, view), off(&before, view));
            assert!(a < 2.0 && b > 4.0 * a.max(0.5), "room {i} {view:?}: after {a:.2} px, before {b:.2} px");
        }
        checked += 1;
    }
    assert!(checked >= 2, "the solver settled {checked} rooms");
}

#[test]
fn recovery_repeats_passes_until_the_focal_settles_or_uses_the_plane_solver() {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let mut solved = 0;
    for i in 0..8 {
        let frame = boxroom_frame(i);
        // A metric shift of 0.5 on the true depth; the true target of the map follows.
        let p: Vec<f32> = frame.depth_m.iter().map(|&d| if d > 0.0 { d + 0.5 } else { 0.0 }).collect();
        let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: p }, Path::new("x")).unwrap();
        let truth = map.norm.target_for(0.5);
        let f0 = pcm_factory::geometry::camera::focal_from_fov(30.0, frame.height);
        let k0 = pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height);
        // Converging: focal and shift passes alternate, first and last a focal pass; the focal
        // is the initial one divided by every focal pass's ratio; it stops once a pass after a
        // shift pass moves the focal by less than the tolerance, or at the pass limit.
        let o = RecoverOptions { max_passes: 6, ..RecoverOptions::with_method(FocalMethod::Net) };
        let r = pcm.recover(&map, &k0, &o).unwrap();
        let names: Vec<&str> = r.steps.iter().map(|s| s.network).collect();
        assert!(names.iter().enumerate().all(|(j, n)| *n == if j % 2 == 0 { "focal" } else { "shift" }), "{names:?}");
        assert_eq!(names.last(), Some(&"focal"));
        let focal_steps: Vec<f64> = r.steps.iter().filter(|s| s.network == "focal").map(|s| s.used).collect();
        assert!((r.focal_px - f0 / focal_steps.iter().product::<f64>()).abs() < 1e-6 * f0);
        let last = *focal_steps.last().unwrap();
        assert_eq!(r.converged, (last - 1.0).abs() < o.tolerance, "{focal_steps:?}");
        assert!(r.converged || focal_steps.len() == 6, "{focal_steps:?}");
        assert!(focal_steps.len() >= 2);
        assert_eq!(r.shift, r.steps[r.steps.len() - 2].used);
        // The reference: exactly focal, shift, focal.
        let r1 = pcm.recover(&map, &k0, &RecoverOptions::reference()).unwrap();
        assert_eq!(r1.steps.iter().map(|s| s.network).collect::<Vec<_>>(), ["focal", "shift", "focal"]);
        assert_eq!((r1.steps[0].output, r1.steps[1].output), (r.steps[0].output, r.steps[1].output), "the same first passes");
        // The plane solver: on a box room it finds the true focal and shift from a 30-degree
        // start, or says it cannot and keeps the initial focal.
        let rp = pcm.recover(&map, &k0, &RecoverOptions::with_method(FocalMethod::Planes)).unwrap();
        let sol = rp.planes.as_ref().unwrap();
        assert_eq!(rp.steps[0].network, "planes");
        let rb = pcm.recover(&map, &k0, &RecoverOptions::with_method(FocalMethod::Both)).unwrap();
        if sol.focal_ok {
            solved += 1;
            assert!((rp.focal_px / frame.intrinsics.fy - 1.0).abs() < 1e-3, "room {i}: {} vs {}", rp.focal_px, frame.intrinsics.fy);
            assert!((rp.shift - truth).abs() < 1e-3, "room {i}: shift {} vs {truth}", rp.shift);
            assert_eq!(rb.focal_px, rp.focal_px, "both: the solver's focal where its planes agree");
        } else {
            assert_eq!(rp.focal_px, f0);
            let rc = pcm.recover(&map, &k0, &RecoverOptions::with_method(FocalMethod::Net)).unwrap();
            assert_eq!(rb.focal_px, rc.focal_px, "both: the networks elsewhere");
            assert_eq!(rb.steps.len(), rc.steps.len() + 1);
        }
    }
    assert!(solved >= 4, "the solver found {solved} of 8 box rooms");
}

#[test]
fn batched_recoveries_of_many_maps_match_lone_ones_and_repeat_bit_for_bit() {
    use pcm_factory::geometry::camera::{focal_from_fov, Intrinsics};
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let maps: Vec<_> = (0..3)
        .map(|i| {
            let frame = boxroom_frame(i);
            let p: Vec<f32> = frame.depth_m.iter().map(|&d| if d > 0.0 { d + 0.3 * i as f32 } else { 0.0 }).collect();
            let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: p }, Path::new("x")).unwrap();
            (map, frame.width, frame.height)
        })
        .collect();
    let options = [RecoverOptions::reference(), RecoverOptions::with_method(FocalMethod::Net), RecoverOptions::default()];
    let fovs = [30.0, 60.0];
    let per_map = options.len() * fovs.len();
    let k0 = |i: usize| {
        let (_, w, h) = &maps[i / per_map];
        let f0 = focal_from_fov(fovs[i % fovs.len()], *h);
        Intrinsics::centred(f0, f0, *w, *h)
    };
    let refs: Vec<_> = maps.iter().map(|(m, _, _)| m).collect();
    let jobs: Vec<usize> = (0..maps.len() * per_map).map(|i| i / per_map).collect();
    let run = || {
        pcm_factory::infer::passes::recover_batched(&pcm, &refs, &jobs, |i, passes| {
            let o = &options[(i % per_map) / fovs.len()];
            pcm.recover_using(refs[jobs[i]], &k0(i), o, None, passes).unwrap()
        })
    };
    let (first, second) = (run(), run());
    for (i, (a, b)) in first.iter().zip(&second).enumerate() {
        // The same requests share the same forwards every time.
        assert_eq!((a.focal_px.to_bits(), a.shift.to_bits(), a.steps.len()), (b.focal_px.to_bits(), b.shift.to_bits(), b.steps.len()), "job {i}");
        // A lone recovery's first pass sees the same cloud: a batched forward may differ in
        // the last bits of an output, never more. (Later passes may part: a focal 1e-7 away
        // moves points across voxel borders and the fixed-size point draw changes.)
        let lone = pcm.recover(refs[jobs[i]], &k0(i), &options[(i % per_map) / fovs.len()]).unwrap();
        let (s, t) = (&a.steps[0], &lone.steps[0]);
        assert_eq!(s.network, t.network);
        assert!((s.output - t.output).abs() <= 1e-5 * t.output.abs().max(1.0), "job {i}: {} vs {}", s.output, t.output);
    }
}

#[test]
fn the_default_recovery_leaves_a_right_map_alone_and_says_who_decided() {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let (mut by_planes, mut focal_by_planes) = (0, 0);
    for i in 0..8 {
        // The true depth itself: a map that needs no correction.
        let frame = boxroom_frame(i);
        let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() }, Path::new("x")).unwrap();
        let f0 = pcm_factory::geometry::camera::focal_from_fov(60.0, frame.height);
        let k0 = pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height);
        let r = pcm.recover(&map, &k0, &RecoverOptions::default()).unwrap();
        assert_eq!(r.method, FocalMethod::Auto);
        let sol = r.planes.as_ref().expect("auto runs the solver");
        assert_eq!((r.decision.focal_confidence, r.decision.shift_confidence), (sol.focal_confidence, sol.shift_confidence));
        // The same recovery from a solution solved beforehand (as pcmf eval reuses it).
        let again = pcm.recover_with(&map, &k0, &RecoverOptions::default(), Some(&pcm.solve_planes(&map, &k0, &Default::default()))).unwrap();
        assert_eq!((again.shift, again.focal_px), (r.shift, r.focal_px));
        if sol.shift_ok {
            by_planes += 1;
            assert_eq!(r.decision.shift, "planes");
            assert!(r.shift.abs() < 1e-3, "room {i}: shift {} on a right map (bend {})", r.shift, sol.bend);
        } else {
            let (t, sd) = (r.decision.network_shift.unwrap(), r.decision.network_shift_spread.unwrap());
            let t = pcm.clamp_shift(&map, t);
            match r.decision.shift {
                // Shrunk toward 0 by the views' spread, never past it.
                "networks" => assert!(r.shift.abs() <= t.abs() + 1e-12 && r.shift * t >= 0.0, "{} vs {t} (sd {sd})", r.shift),
                // Turned down by the planes: the map keeps its depth.
                "planes" => assert_eq!(r.shift, 0.0),
                // Moved by the planes to their flattest shift between 0 and the proposal.
                "networks+planes" => {
                    assert!(r.shift * t > 0.0 && r.shift.abs() < t.abs(), "{} vs {t}", r.shift);
                    let (f, f0) = (sol.flatness_at(r.shift).unwrap(), sol.flatness_at(0.0).unwrap());
                    assert!(f < f0 / (1.0 + RecoverOptions::default().flat_tie), "flatness {f} at {} vs {f0} as given", r.shift);
                }
                other => panic!("shift decided by {other}"),
            }
        }
        if sol.focal_ok && sol.focal_confidence >= RecoverOptions::default().trust_focal {
            focal_by_planes += 1;
            assert_eq!(r.decision.focal, "planes");
            assert!((r.focal_px / frame.intrinsics.fy - 1.0).abs() < 1e-3, "room {i}: {} vs {}", r.focal_px, frame.intrinsics.fy);
        } else {
            assert_eq!(r.decision.focal, "networks");
        }
    }
    assert!(by_planes >= 4 && focal_by_planes >= 4, "the planes decided the shift of {by_planes} and the focal of {focal_by_planes} of 8 rooms");
    // A sparse map (depth on one pixel in nine, as a LiDAR scan) is not given to the networks.
    let frame = boxroom_frame(3);
    let sparse: Vec<f32> = frame
        .depth_m
        .iter()
        .enumerate()
        .map(|(i, &d)| if (i % frame.width).is_multiple_of(3) && (i / frame.width).is_multiple_of(3) { d + 0.5 } else { 0.0 })
        .collect();
    let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: sparse }, Path::new("x")).unwrap();
    let f0 = pcm_factory::geometry::camera::focal_from_fov(60.0, frame.height);
    // (The solver's focal is never trusted here, so the networks would be asked for it.)
    let never = RecoverOptions { trust_focal: 2.0, ..RecoverOptions::default() };
    let r = pcm.recover(&map, &pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height), &never).unwrap();
    assert!(r.decision.declined.as_deref().is_some_and(|d| d.contains("11.")), "{:?}", r.decision);
    assert_eq!(r.steps.iter().map(|s| s.network).collect::<Vec<_>>(), ["planes"]);
    assert_eq!((r.decision.focal, r.focal_px), ("guess", f0), "the initial focal stays");
}

#[test]
fn the_planes_keep_a_map_as_given_only_where_their_flatness_has_a_minimum_there() {
    // A stand-in network proposes a shift of 0.2 (no spread) and keeps the focal; the
    // solver's profile is set by hand, its own shift and focal left out.
    let (pcm, map, k0) = loaded_with_boxroom_map(2);
    let answer = |task: Task, _: f32, _: &pcm_factory::geometry::camera::Intrinsics, _: usize| Ok((if task == Task::Focal { 1.0 } else { 0.2 }, 0.0, 100));
    let mut sol = pcm.solve_planes(&map, &k0, &Default::default());
    (sol.shift_ok, sol.focal_ok, sol.focal_confidence) = (false, false, 0.0);
    let recover = |profile: Vec<[f64; 2]>, judge_at_bound: bool| {
        let sol = pcm_factory::infer::planes::Solution { profile, ..sol.clone() };
        let o = RecoverOptions { judge_at_bound, ..RecoverOptions::default() };
        let r = pcm.recover_using(&map, &k0, &o, Some(&sol), &answer).unwrap();
        (r.decision.shift, r.shift)
    };
    let grid = |f: fn(f64) -> f64| (0..=40).map(|i| -1.0 + 0.05 * i as f64).map(|t| [t, f(t)]).collect::<Vec<_>>();
    let t = pcm.clamp_shift(&map, 0.2);
    // Flatter and flatter past 0 toward the lowest shift searched: 0 is the flattest of
    // [0, 0.2] only because the interval ends there; the planes cannot judge and the
    // proposal stands (the previous rule turned it down).
    let (by, at) = recover(grid(|t| 2.0 + t), false);
    assert!(by == "networks" && (at - t).abs() < 1e-12, "{by} {at} vs {t}");
    assert_eq!(recover(grid(|t| 2.0 + t), true), ("planes", 0.0));
    // A minimum at 0.1 between 0 and the proposal: the planes move the proposal there,
    // either way, and also where they are flatter still at the lowest shift searched.
    for judge_at_bound in [false, true] {
        for profile in [grid(|t| 1.0 + 10.0 * (t - 0.1).powi(2)), grid(|t| if t < -0.9 { 0.5 } else { 1.0 + 10.0 * (t - 0.1).powi(2) })] {
            let (by, at) = recover(profile, judge_at_bound);
            assert!(by == "networks+planes" && (at - 0.1).abs() < 1e-9, "{by} {at}");
        }
    }
}

#[test]
fn a_finished_training_is_reused_only_for_the_same_config() {
    // The run `models()` trained: the small config, 1 epoch (what `pcmf demo` and `pcmf
    // study` ask before training again).
    let (_, focal) = models();
    let store = common::store();
    let mut tc = common::small();
    tc.optim.epochs = 1;
    let trained = |dir: &Path, tc: &pcm_factory::train::TrainConfig, store: &Path| pcm_factory::workflows::study::trained(dir, Task::Focal, tc, store);
    assert!(trained(&focal, &tc, &store));
    // More epochs than it ran, or another network (finer voxel grids), is not this training.
    let mut longer = tc.clone();
    longer.optim.epochs = 2;
    let mut finer = tc.clone();
    finer.model.resolution_multiplier *= 2.0;
    assert!(!trained(&focal, &longer, &store));
    assert!(!trained(&focal, &finer, &store));
    assert!(!trained(&focal.join("nothing-here"), &tc, &store));
    // The shift network's training is not the focal one's.
    assert!(!pcm_factory::workflows::study::trained(&focal, Task::Shift, &tc, &store));
    // The same config on a store built from another build config (a rebuilt store in the
    // same folder, say), or on no store, is not this training either.
    let other = tempfile::tempdir().unwrap();
    let mut cfg = common::boxroom_config(8, 8);
    cfg.split.held_out_fraction = 0.25;
    pcm_factory::factory::build(&cfg, &pcm_factory::factory::BuildOptions::new(other.path().join("s.zarr"))).unwrap();
    assert!(!trained(&focal, &tc, &other.path().join("s.zarr")));
    assert!(!trained(&focal, &tc, &other.path().join("none.zarr")));
}

#[test]
fn the_default_recovery_averages_its_network_passes_over_views() {
    // Every pass is answered by a stand-in that records the views asked for: the auto
    // recovery asks both networks for at least four, the networks alone for `Pcm::views`.
    let (pcm, map, k0) = loaded_with_boxroom_map(2);
    let asked = |o: &RecoverOptions| {
        let seen = std::sync::Mutex::new(Vec::new());
        // Focal output 0.9 (never settles at once), shift output 0.
        let answer = |task: Task, _: f32, _: &pcm_factory::geometry::camera::Intrinsics, views: usize| {
            seen.lock().unwrap().push((task, views));
            Ok((if task == Task::Focal { 0.9 } else { 0.0 }, 0.0, 100))
        };
        pcm.recover_using(&map, &k0, o, None, &answer).unwrap();
        seen.into_inner().unwrap()
    };
    // (The solver's focal is never trusted, so the focal network is asked.)
    let auto = asked(&RecoverOptions { trust_focal: 2.0, ..RecoverOptions::default() });
    assert!(auto.iter().any(|(t, _)| *t == Task::Focal), "{auto:?}");
    assert!(auto.iter().all(|(_, v)| *v == 4), "{auto:?}");
    let net = asked(&RecoverOptions::with_method(FocalMethod::Net));
    assert!(net.iter().any(|(t, _)| *t == Task::Shift) && net.iter().all(|(_, v)| *v == 1), "{net:?}");
}

#[test]
fn a_true_fov_focal_network_answers_its_fov_over_the_input_view_and_settles_there_from_any_guess() {
    let (shift, _) = models();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("focal-fov");
    train_focal(&out, |tc| tc.model.focal_output = FocalOutput::TrueFov);
    // The trainer reports the constant FOV's held-out error beside the mean predictor's.
    let m = &pcm_factory::train::read_metrics(&out.join("metrics.jsonl")).unwrap()[0];
    assert!(m.val_constant_fov.is_some_and(|c| c > 0.0 && c.is_finite()), "{m:?}");
    // Made a constant network (output weights 0, bias ln tan 25 deg: a 50-degree FOV), it
    // answers tan(25) / tan(fov_input / 2) from every input view.
    let l = checkpoint::load(&out, common::device()).unwrap();
    assert_eq!(l.meta.model.focal_output, FocalOutput::TrueFov);
    {
        let vars = l.vs.variables();
        let _g = tch::no_grad_guard();
        let _ = vars["out.weight"].shallow_clone().zero_();
        let _ = vars["out.bias"].shallow_clone().fill_(25f64.to_radians().tan().ln());
    }
    checkpoint::save_weights(&l.vs, &checkpoint::resolve(&out).with_file_name(&l.meta.weights)).unwrap();
    let pcm = Pcm::load(&shift, &out, common::device()).unwrap();
    let frame = boxroom_frame(1);
    let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: frame.depth_m.clone() }, Path::new("x")).unwrap();
    let k_at = |fov: f64| {
        let f = pcm_factory::geometry::camera::focal_from_fov(fov, frame.height);
        pcm_factory::geometry::camera::Intrinsics::centred(f, f, frame.width, frame.height)
    };
    for fov in [45.0f64, 50.0, 60.0] {
        let a = pcm.predict(Task::Focal, &map, 0.0, &k_at(fov)).unwrap().0;
        let want = 25f64.to_radians().tan() / (fov / 2.0).to_radians().tan();
        assert!((a - want).abs() < 1e-5, "from {fov} deg: {a} against {want}");
        // The networks alone: one focal pass lands on 50 degrees, the next says 1 and stops.
        let r = pcm.recover(&map, &k_at(fov), &RecoverOptions::with_method(FocalMethod::Net)).unwrap();
        assert!((r.focal_px / k_at(50.0).fy - 1.0).abs() < 1e-5, "from {fov} deg: {} px against {}", r.focal_px, k_at(50.0).fy);
        assert!(r.converged);
    }
}

#[test]
fn an_ensemble_answers_the_mean_of_its_members_and_refuses_members_that_see_other_clouds() {
    let (shift, focal) = models();
    // A second focal network: the same store and config, another seed.
    let tmp = tempfile::tempdir().unwrap();
    let other = tmp.path().join("focal-7");
    train_focal(&other, |tc| tc.seed = 7);
    let one = |f: &Path| Pcm::load(&shift, f, common::device()).unwrap();
    let (a, b) = (one(&focal), one(&other));
    let both = Pcm::load_ensembles(std::slice::from_ref(&shift), &[focal.clone(), other.clone()], common::device()).unwrap();
    let twice = Pcm::load_ensembles(std::slice::from_ref(&shift), &[focal.clone(), focal.clone()], common::device()).unwrap();
    assert_eq!((both.members(Task::Focal), both.members(Task::Shift)), (2, 1));
    let (map, k0) = boxroom_map(&a, 3);
    let (ya, yb) = (a.predict(Task::Focal, &map, 0.0, &k0).unwrap().0, b.predict(Task::Focal, &map, 0.0, &k0).unwrap().0);
    assert!((ya - yb).abs() > 1e-6, "two seeds answer alike ({ya} {yb}): the mean below would prove nothing");
    let y = both.predict(Task::Focal, &map, 0.0, &k0).unwrap().0;
    assert!((y - 0.5 * (ya + yb)).abs() < 1e-6, "ensemble {y}, members {ya} and {yb}");
    // The same member twice is the member, bit for bit; the shift network is untouched.
    assert_eq!(twice.predict(Task::Focal, &map, 0.0, &k0).unwrap().0, ya);
    assert_eq!(both.predict(Task::Shift, &map, 0.0, &k0).unwrap().0, a.predict(Task::Shift, &map, 0.0, &k0).unwrap().0);
    // A shift network among focal members, and members trained on other maps, are refused.
    let e = Pcm::load_ensembles(std::slice::from_ref(&shift), &[focal.clone(), shift.clone()], common::device()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("--focal-model is a shift network") && e.contains(&shift.display().to_string()), "{e}");
    let (_, _, disparity_focal) = disparity_models();
    let e = Pcm::load_ensembles(std::slice::from_ref(&shift), &[focal.clone(), disparity_focal.clone()], common::device()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("must see the same clouds") && e.contains(&disparity_focal.display().to_string()), "{e}");
    assert!(!e.contains('\n'), "one line: {e}");
}

#[test]
fn pixels_pushed_behind_the_camera_are_left_out_not_zeroed() {
    // The reference edits depth in place, so pixels pushed to <= 0 become 0 (infinite
    // disparity). Here they are dropped from the cloud and counted.
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let plane = decode::Plane { width: 4, height: 1, data: vec![1.0, 2.0, 3.0, 4.0] };
    let p = pcm.prepare(&plane, Path::new("mem")).unwrap();
    let k = pcm_factory::geometry::camera::Intrinsics::centred(2.0, 2.0, 4, 1);
    let mut r = pcm.recover(&p, &k, &RecoverOptions::reference()).unwrap_or_else(|e| panic!("{e}"));
    r.shift = p.dn[1] as f64; // pixel 0 and 1 end at <= 0
    let pts = corrected_points(&p, &r, &k);
    assert_eq!(pts.iter().map(|(_, i)| *i).collect::<Vec<_>>(), vec![2, 3]);
    assert!(pts.iter().all(|(q, _)| q[2] > 0.0));
}

#[test]
fn absrel_after_scale_alignment() {
    let gt = [1.0, 2.0, 4.0];
    assert!(absrel_scale_aligned(&[0.5, 1.0, 2.0], &gt) < 1e-12, "scale is free");
    // pred = gt + 1: s = <p,g>/<p,p> = (2 + 6 + 20) / (4 + 9 + 25) = 28/38.
    let s = 28.0 / 38.0;
    let want = ((s * 2.0 - 1.0f64).abs() / 1.0 + (s * 3.0 - 2.0f64).abs() / 2.0 + (s * 5.0 - 4.0f64).abs() / 4.0) / 3.0;
    assert!((absrel_scale_aligned(&[2.0, 3.0, 5.0], &gt) - want).abs() < 1e-12);
}

#[test]
fn evaluation_goes_through_the_users_path_on_a_stores_held_out_frames() {
    let (shift, focal) = models();
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let cfg = store_build_config(&common::store()).unwrap();
    let readers = frame_readers(&cfg, true, None).unwrap();
    let n = readers.len();
    let (_, _, val, _) = pcm_factory::train::open_task(&common::store(), Task::Shift).unwrap();
    assert_eq!(n, val.len(), "the store's held-out frames, re-read from its sources");
    let tmp = tempfile::tempdir().unwrap();
    let mut opts = EvalOptions::new(tmp.path().to_path_buf(), 1, TestShift::Relative(pcm.shift_draws), false);
    opts.initial_fovs = vec![20.0, 60.0, 70.0];
    opts.crops = vec![1.0, 0.5];
    opts.bins = 4;
    let rep = evaluate(&pcm, readers, &opts).unwrap();
    assert_eq!(rep.frames, 2 * n, "every frame at both crops");
    assert_eq!(rep.shift_rows[1..].iter().map(|b| b.n).sum::<usize>(), rep.frames);
    assert_eq!(rep.crop_rows.iter().map(|b| b.n).sum::<usize>(), rep.frames);
    // The report names the range the shift network's outputs are clamped to.
    assert_eq!(rep.shift_range, pcm.shift_range);
    assert!(rep.shift_range[0] < 0.0 && rep.shift_range[1] > 0.0, "{:?}", rep.shift_range);
    // The true target's correction reconstructs the truth up to scale.
    for r in &rep.per_frame {
        assert!(r.absrel_true_target < 1e-6, "{} crop {}: {}", r.id, r.crop, r.absrel_true_target);
        assert!((-0.25..=0.8).contains(&r.shift_draw) && (0.5..=2.0).contains(&r.scale));
    }
    // The first map recomputed by hand: p = scale (d / p98(d) + D*), the user's path on it.
    let first = &rep.per_frame[0];
    assert_eq!(first.crop, 1.0);
    let frame = frame_readers(&cfg, true, Some(1)).unwrap()[0]().unwrap();
    let s0 = pcm_factory::sample::percentile(&frame.depth_m, 0.98);
    let p: Vec<f32> = frame.depth_m.iter().map(|&d| if d > 0.0 { (first.scale * (d as f64 / s0 + first.shift_draw)).max(0.0) as f32 } else { 0.0 }).collect();
    let (mut pred, mut gt) = (Vec::new(), Vec::new());
    for (&q, &d) in p.iter().zip(&frame.depth_m) {
        if q > 0.0 && d > 0.0 {
            pred.push(q as f64);
            gt.push(d as f64);
        }
    }
    assert!((absrel_scale_aligned(&pred, &gt) - first.absrel_input).abs() < 1e-9);
    let map = pcm.prepare(&decode::Plane { width: frame.width, height: frame.height, data: p.clone() }, Path::new("x")).unwrap();
    let f0 = pcm_factory::geometry::camera::focal_from_fov(60.0, frame.height);
    let rec = pcm.recover(&map, &pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height), &RecoverOptions::default()).unwrap();
    assert_eq!(rec.shift, first.predicted_target, "the same recovery as pcmf infer");
    assert!((map.norm.target_for(first.scale * first.shift_draw) - first.true_target).abs() < 1e-12);
    let corrected: Vec<f64> = p.iter().zip(&frame.depth_m).filter(|(&q, &d)| q > 0.0 && d > 0.0).map(|(&q, _)| q as f64 / map.norm.scale - rec.shift).collect();
    assert!((absrel_scale_aligned(&corrected, &gt) - first.absrel_corrected).abs() < 1e-9);
    // The shift evidence: the last proposal as the recovery saw it, and the AbsRel of every
    // grid shift, which vanishes at the true target (the grid's nearest point within a step).
    let e = &first.shift_evidence;
    assert_eq!((e.network_shift, e.network_spread), (rec.decision.network_shift, rec.decision.network_shift_spread));
    for &[t, a] in &e.absrel_at {
        assert_eq!(a, absrel_of_correction(&p, &map, t, &frame.depth_m), "the grid's AbsRel at {t} is the correction's, bit for bit");
    }
    for r in &rep.per_frame {
        let grid = &r.shift_evidence.absrel_at;
        assert!(grid.windows(2).all(|w| (w[1][0] - w[0][0] - 0.02).abs() < 1e-9) && grid[0][0] == -0.3, "{grid:?}");
        let best = grid.iter().min_by(|a, b| a[1].total_cmp(&b[1])).unwrap();
        if (grid[0][0]..=grid[grid.len() - 1][0]).contains(&r.true_target) {
            assert!((best[0] - r.true_target).abs() <= 0.02 + 1e-9, "{} crop {}: least AbsRel at {} for T = {}", r.id, r.crop, best[0], r.true_target);
        }
    }
    let fy = frame.intrinsics.fy;
    assert!((first.focal_rel_error - (rec.focal_px - fy).abs() / fy).abs() < 1e-12);
    assert_eq!(first.method("auto").unwrap().sweep_rel_error[1], first.focal_rel_error, "the sweep's 60 degrees is the main recovery");
    let reference = first.method("reference").unwrap();
    let r1 = pcm.recover(&map, &pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height), &RecoverOptions::reference()).unwrap();
    assert_eq!((reference.target, reference.passes), (r1.shift, 3));
    // Every predictor has a focal row; the AUCs grow with the threshold.
    for key in ["reference", "converge", "planes", "both", "auto", "guess", "constant"] {
        let row = rep.focal_row(key);
        assert!(row.auc[0] <= row.auc[1] && row.auc[1] <= row.auc[2] && row.auc[2] <= 1.0, "{key}: {:?}", row.auc);
    }
    // Metric shifts: b = 0 leaves the input exact.
    let mut o0 = EvalOptions::new(tmp.path().to_path_buf(), 1, TestShift::Metric([0.0, 0.0]), false);
    o0.initial_fovs = vec![60.0];
    let r0 = evaluate(&pcm, frame_readers(&cfg, true, Some(3)).unwrap(), &o0).unwrap();
    assert!(r0.per_frame.iter().all(|r| r.absrel_input < 1e-6 && r.absrel_true_target < 1e-6));
    rep.write(tmp.path()).unwrap();
    for f in ["report.json", "report.md", "shift-absrel.png", "focal-initial-fov.png", "reliability-focal.png", "reliability-shift.png"] {
        assert!(tmp.path().join(f).is_file(), "{f}");
    }
    // The gallery: the best, median and worst map by AbsRel, each input, recovered and truth.
    assert_eq!(rep.gallery.iter().map(|g| g.rank.as_str()).collect::<Vec<_>>(), ["best", "median", "worst"]);
    let absrels: Vec<f64> = rep.per_frame.iter().map(|r| r.absrel_corrected).collect();
    let best = absrels.iter().copied().fold(f64::MAX, f64::min);
    assert!((rep.gallery[0].absrel_input - rep.per_frame.iter().find(|r| r.absrel_corrected == best).unwrap().absrel_input).abs() < 1e-12);
    for g in &rep.gallery {
        let img = image::open(tmp.path().join(&g.file)).unwrap();
        assert_eq!((img.width(), img.height()), pcm_factory::infer::preview::size(3), "{}", g.file);
    }
    // The report reads back as written, its empty bins (NaN, null in the JSON) included.
    let back: pcm_factory::workflows::eval::Report = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(back.markdown(), rep.markdown());
    // Only the default recovery: its figures are those of the full evaluation, bit for bit;
    // the others are left out of the tables.
    let only = EvalOptions { out: tmp.path().join("auto"), ..EvalOptions::new(tmp.path().to_path_buf(), 1, TestShift::Relative(pcm.shift_draws), false) }
        .with_methods(&[])
        .unwrap();
    let only = EvalOptions { initial_fovs: opts.initial_fovs.clone(), crops: opts.crops.clone(), bins: opts.bins, gallery: false, ..only };
    let auto = evaluate(&pcm, frame_readers(&cfg, true, None).unwrap(), &only).unwrap();
    assert_eq!(auto.per_frame.len(), rep.per_frame.len());
    for (a, r) in auto.per_frame.iter().zip(&rep.per_frame) {
        assert_eq!(a.methods.len(), 1);
        let (m, full) = (a.main(), r.main());
        assert_eq!(
            (m.target.to_bits(), m.absrel.to_bits(), m.focal_rel_error.to_bits(), m.sweep_fov_error_deg.iter().map(|x| x.to_bits()).collect::<Vec<_>>()),
            (
                full.target.to_bits(),
                full.absrel.to_bits(),
                full.focal_rel_error.to_bits(),
                full.sweep_fov_error_deg.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            ),
            "{} crop {}",
            a.id,
            a.crop
        );
    }
    for key in ["auto", "guess", "constant"] {
        assert_eq!(auto.focal_row(key).rel_median.to_bits(), rep.focal_row(key).rel_median.to_bits(), "{key}");
    }
    assert_eq!(auto.overall().absrel_corrected.to_bits(), rep.overall().absrel_corrected.to_bits());
    assert!(auto.overall().absrel_converge.is_nan() && auto.gallery.is_empty());
    assert!(auto.markdown().contains("| - | - | - | - |"), "{}", auto.markdown());
    assert!(auto.focal_rows.iter().all(|r| !["reference", "converge", "planes", "both"].contains(&r.key.as_str())));
    let e = EvalOptions::new(tmp.path().to_path_buf(), 1, TestShift::Relative(pcm.shift_draws), false).with_methods(&["fast".into()]).err().unwrap();
    assert!(e.to_string().contains("unknown recovery method 'fast'"), "{e}");
    let md = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
    assert!(
        md.contains("| true shift | n | input | networks, reference | networks, converged | planes | both | auto (default) | constant T =")
            && md.contains("| focal confidence | n | guess | solver | networks | auto |")
            && md.contains("best constant FOV")
            && md.contains("| 20 |"),
        "{md}"
    );
}

#[test]
fn evaluation_scores_an_analytic_plane_by_hand() {
    // A fronto-parallel two-level plane: true depths 1 and 2 (half the pixels each), given
    // as p = d + 1 (a metric shift of 1). Scale fit of p = {2, 3} to {1, 2}:
    // s = (2 + 6) / (4 + 9) = 8/13, AbsRel = (|16/13 - 1| + |24/13 - 2| / 2) / 2 = 2/13.
    let (w, h) = (8, 4);
    let truth: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { 1.0 } else { 2.0 }).collect();
    let p: Vec<f32> = truth.iter().map(|d| d + 1.0).collect();
    assert!((absrel_of_map(&p, MapKind::Depth, &truth) - 2.0 / 13.0).abs() < 1e-12);
    for mode in [NormMode::P98, NormMode::Reference, NormMode::Minmax, NormMode::Max, NormMode::Median] {
        let map = network_map(&p, w, h, &Normalisation { mode, offset: 0.5, map: MapKind::Depth }, 0.0).unwrap();
        // The true target (shift 1 in p's units) reconstructs the truth exactly.
        let t = map.norm.target_for(1.0);
        assert!(absrel_of_correction(&p, &map, t, &truth) < 1e-12, "{mode:?}");
        // No correction at all is the input up to the normalisation's offset: for the
        // scale-only modes exactly the input's 2/13.
        if mode.is_scale_only() {
            assert!((absrel_of_correction(&p, &map, 0.0, &truth) - 2.0 / 13.0).abs() < 1e-9, "{mode:?}");
        }
    }
}

#[test]
fn a_study_trains_every_variant_per_seed_reports_intervals_and_resumes_without_redoing_them() {
    use pcm_factory::workflows::study::intervals::{Interval, Verdict};
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base.toml");
    std::fs::write(
        &base,
        "frames_per_shard = 16\nmax_voxels = 3000\n[store]\npoints_per_chunk = 1024\n[split]\nheld_out_fraction = 0.25\n\
         [[sources]]\nkind = \"boxrooms\"\ncount = 40\nwidth = 64\nheight = 48\n",
    )
    .unwrap();
    let study_file = tmp.path().join("study-x.toml");
    let small =
        common::SMALL.replace("[model]", "[variants.train.model]").replace("[data]", "[variants.train.data]").replace("[optim]", "[variants.train.optim]");
    let variant = |name: &str, extra: &str| format!("[[variants]]\nname = \"{name}\"\n{extra}\n{small}\n");
    std::fs::write(
        &study_file,
        format!(
            "name = \"x\"\nbase = \"base.toml\"\nepochs = {{ shift = 1, focal = 1 }}\nseeds = [3, 4]\njobs = 2\n\
             [[eval.sets]]\nname = \"shifted\"\nmax_frames = 6\nshift_range = [-0.25, 0.8]\n\
             [[eval.sets]]\nname = \"b0\"\nmax_frames = 6\ncrops = [1.0, 0.5]\nshift_m = 0.0\n{}{}",
            variant("paper", ""),
            variant("narrow", "[variants.build.shift]\nrange = [0.0, 0.5]\n[variants.build.focal]\nrange = [0.8, 1.1]\n[variants.sources]\ncrop = [0.7, 1.0]")
        ),
    )
    .unwrap();
    let study = pcm_factory::workflows::study::StudyConfig::from_file(&study_file).unwrap();
    let (b, _) = study.variant_configs(&study.variants[1]).unwrap();
    assert_eq!((b.shift.range, b.focal.range), ([0.0, 0.5], [0.8, 1.1]));
    let out = tmp.path().join("out");
    let results = pcm_factory::workflows::study::run(&study, &out, common::device(), false).unwrap();
    assert_eq!(results.len(), 2);
    for r in &results {
        assert_eq!(r.seeds.iter().map(|s| s.seed).collect::<Vec<_>>(), [3, 4]);
        for s in &r.seeds {
            assert_eq!((s.reports[0].frames, s.reports[1].frames), (6, 12), "the b0 set has two crops");
            assert!(s.reports[0].overall().absrel_corrected.is_finite());
            // Maps that need no correction: the input is the truth up to scale.
            assert!(s.reports[1].overall().absrel_input < 1e-6);
        }
    }
    // One store per variant, one training per seed: the seeds' weights differ.
    let w = |seed: u64| std::fs::read(out.join(format!("paper/seed-{seed}/shift/best.safetensors"))).unwrap();
    assert_ne!(w(3), w(4));
    // The narrow variant's store really has the narrow ranges and every source the crop.
    let t: Vec<f32> = pcm_factory::store::StoreReader::open(&out.join("narrow/store.zarr")).unwrap().read_all("/shift/draw").unwrap();
    assert!(t.iter().all(|&d| (0.0..=0.5).contains(&d)));
    let cfg = pcm_factory::workflows::eval::store_build_config(&out.join("narrow/store.zarr")).unwrap();
    assert_eq!(cfg.sources[0].select.crop, Some([0.7, 1.0]));
    // The comparison's figures are the reports' figures; intervals and verdicts follow them.
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap()).unwrap();
    assert_eq!(c["baseline"], "paper");
    let absrel = &c["sets"][0]["figures"][0];
    assert_eq!(absrel["key"], "absrel");
    let values = |k: usize| -> Vec<f64> { results[k].seeds.iter().map(|s| 100.0 * s.reports[0].overall().absrel_corrected).collect() };
    let narrow = &absrel["variants"][1];
    let got: Vec<f64> = narrow["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(got, values(1));
    let d = Interval::paired(&values(1), &values(0));
    assert!((narrow["difference"]["mean"].as_f64().unwrap() - d.mean).abs() < 1e-9);
    assert!((narrow["difference"]["lo"].as_f64().unwrap() - d.lo).abs() < 1e-9);
    assert_eq!(narrow["verdict"], serde_json::to_value(Verdict::of(&d, true)).unwrap());
    assert_eq!(absrel["variants"][0]["verdict"], "baseline");
    assert!(c["sets"][1]["figures"][0]["label"].as_str().unwrap().contains("need no correction"));
    // The networks alone are a figure of their own, read against the best constant FOV.
    let nets = c["sets"][0]["figures"].as_array().unwrap().iter().find(|f| f["key"] == "focal-error-networks").unwrap();
    let nets_of = |k: usize| -> Vec<f64> { results[k].seeds.iter().map(|s| 100.0 * s.reports[0].focal_row("converge").rel_median).collect() };
    assert!(nets_of(0).iter().all(|x| x.is_finite()));
    let got: Vec<f64> = nets["variants"][0]["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(got, nets_of(0));
    let constant = 100.0 * results[0].seeds[0].reports[0].focal_row("constant").rel_median;
    assert!(constant.is_finite() && (c["sets"][0]["focal_error_constant"].as_f64().unwrap() - constant).abs() < 1e-9);
    let md = std::fs::read_to_string(out.join("comparison.md")).unwrap();
    assert!(md.contains("### shifted") && md.contains("### b0") && md.contains("| narrow |") && md.contains("95 %"), "{md}");
    for f in ["shifted-absrel.png", "b0-fov-error.png", "shifted-auc.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // A rerun redoes nothing: the checkpoints and figures stay as they were.
    let stamp = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let weights = out.join("narrow/seed-4/focal/best.safetensors");
    let before = stamp(&weights);
    let again = pcm_factory::workflows::study::run(&study, &out, common::device(), false).unwrap();
    assert_eq!(stamp(&weights), before);
    assert_eq!(again[1].seeds[1].reports[0].overall().absrel_corrected, results[1].seeds[1].reports[0].overall().absrel_corrected);
    // A report without the networks alone (an evaluation of the default recovery only) is
    // evaluated again.
    let edir = out.join("paper/seed-3/eval-shifted");
    let mut stale = again[0].seeds[0].reports[0].clone();
    stale.focal_rows.iter_mut().filter(|r| r.key == "converge").for_each(|r| r.rel_median = f64::NAN);
    stale.write(&edir).unwrap();
    let redone = pcm_factory::workflows::study::run(&study, &out, common::device(), false).unwrap();
    assert_eq!(redone[0].seeds[0].reports[0].focal_row("converge").rel_median, results[0].seeds[0].reports[0].focal_row("converge").rel_median);
    assert_eq!(stamp(&weights), before);
    // A set whose protocol changed is evaluated again; the trainings are kept.
    let mut changed = study.clone();
    changed.eval.sets[1].crops = vec![1.0];
    let third = pcm_factory::workflows::study::run(&changed, &out, common::device(), false).unwrap();
    assert_eq!((third[0].seeds[0].reports[1].frames, third[0].seeds[0].reports[0].frames), (6, 6));
    assert_eq!(stamp(&weights), before);
    // A variant may not change the held-out set; sets need plain, distinct names.
    for (bad, what) in [
        ("[[variants]]\nname = \"bad\"\n[variants.build]\nseed = 3\n", "seed"),
        ("[[eval.sets]]\nname = \"a\"\n[[eval.sets]]\nname = \"a\"\n[[variants]]\nname = \"v\"\n", "eval set name"),
        ("[[eval.sets]]\nname = \"a\"\nshift_m = 0.0\nshift_range = [0.0, 1.0]\n[[variants]]\nname = \"v\"\n", "more than one"),
        ("[[eval.sets]]\nname = \"a\"\nshift_share = 0.0\nshift_range = [0.0, 1.0]\n[[variants]]\nname = \"v\"\n", "more than one"),
    ] {
        std::fs::write(&study_file, format!("name = \"x\"\nbase = \"base.toml\"\n{bad}")).unwrap();
        let e = pcm_factory::workflows::study::StudyConfig::from_file(&study_file).unwrap_err().to_string();
        assert!(e.contains(what) && e.contains("study-x.toml"), "{e}");
    }
}

#[test]
fn version_1_stores_and_checkpoints_are_refused_with_the_command_that_rebuilds_them() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = common::boxroom_config(12, 8);
    cfg.split.held_out_fraction = 0.25;
    let store = tmp.path().join("old.zarr");
    pcm_factory::factory::build(&cfg, &pcm_factory::factory::BuildOptions::new(&store)).unwrap();
    let attrs = pcm_factory::store::StoreReader::open(&store).unwrap().attributes().clone();
    assert_eq!(attrs["contract"]["version"], 2);
    assert_eq!(attrs["contract"]["normalisation"]["mode"], "p98");
    let zarr_json = store.join("zarr.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&zarr_json).unwrap()).unwrap();
    v["attributes"]["format_version"] = 1.into();
    std::fs::write(&zarr_json, v.to_string()).unwrap();
    let one_line = |e: String, what: &str| {
        assert!(!e.contains('\n'), "{e}");
        assert!(e.contains("version 1") && e.contains(what) && e.contains("old"), "{e}");
    };
    // train and validate open the store through open_task; eval through its build config.
    one_line(pcm_factory::train::open_task(&store, Task::Shift).map(|_| ()).unwrap_err().to_string(), "pcmf build");
    let (shift, focal) = models();
    one_line(pcm_factory::train::validate(&shift, &store, 1, None, common::device()).map(|_| ()).unwrap_err().to_string(), "pcmf build");
    one_line(store_build_config(&store).map(|_| ()).unwrap_err().to_string(), "pcmf build");
    // A version-1 checkpoint given to infer / eval (Pcm::load) or validate.
    let old = tmp.path().join("old-shift");
    std::fs::create_dir_all(&old).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(shift.join("best.json")).unwrap()).unwrap();
    meta["format_version"] = 1.into();
    std::fs::write(old.join("best.json"), meta.to_string()).unwrap();
    let err = Pcm::load(&old, &focal, common::device()).map(|_| ()).unwrap_err();
    assert!(
        matches!(
            err,
            pcm_factory::infer::InferError::Train(pcm_factory::train::TrainError::Checkpoint(pcm_factory::train::checkpoint::CheckpointError::Version {
                version: 1,
                ..
            }))
        ),
        "{err:?}"
    );
    one_line(err.to_string(), "pcmf train --task shift");
    one_line(pcm_factory::train::validate(&old, &common::store(), 1, None, common::device()).map(|_| ()).unwrap_err().to_string(), "pcmf train");
}

#[test]
fn a_small_shift_network_beats_the_constant_predictor_through_the_users_path() {
    // (d) Trained for a few epochs on box rooms, scored on held-out rooms by pcmf eval's
    // user's path (perturbed maps through Pcm::recover), not on stored samples.
    let tmp = tempfile::tempdir().unwrap();
    // The shift samples are unprojected with focal errors like those the first focal pass
    // leaves (without them this network does worse than the constant on the user's path:
    // it has only seen true focals); the focal network is trained on the same rooms.
    let mut cfg = common::boxroom_config(240, 32);
    cfg.split.held_out_fraction = 0.2;
    cfg.shift.samples_per_frame = 2;
    cfg.shift.jitter = [0.7, 1.4];
    let store = tmp.path().join("rooms.zarr");
    pcm_factory::factory::build(&cfg, &pcm_factory::factory::BuildOptions::new(&store)).unwrap();
    let (shift, focal) = train_pair(&store, 12, tmp.path());
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    let mut opts = EvalOptions::new(tmp.path().join("eval"), 0, TestShift::Relative(pcm.shift_draws), false);
    opts.initial_fovs = vec![60.0];
    let rep = evaluate(&pcm, frame_readers(&store_build_config(&store).unwrap(), true, None).unwrap(), &opts).unwrap();
    let all = rep.overall();
    assert!(all.n >= 30, "{} held-out maps", all.n);
    assert!(
        all.absrel_corrected < 0.9 * all.absrel_constant && all.target_l1 < 0.9 * all.target_l1_constant,
        "network AbsRel {:.4} vs constant {:.4} (input {:.4}); T L1 {:.4} vs {:.4}",
        all.absrel_corrected,
        all.absrel_constant,
        all.absrel_input,
        all.target_l1,
        all.target_l1_constant
    );
}

#[test]
fn pcmf_eval_takes_a_configs_sources_metric_shifts_and_crops() {
    let (shift, focal) = models();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("rooms.toml");
    std::fs::write(&cfg, "[[sources]]\nkind = \"boxrooms\"\ncount = 3\nwidth = 64\nheight = 48\n").unwrap();
    let out = tmp.path().join("eval");
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
            .args(["eval", "--quiet", "--config"])
            .arg(&cfg)
            .arg("--shift-model")
            .arg(&shift)
            .arg("--focal-model")
            .arg(&focal)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&["--shift-m", "1", "--crop", "1,0.5", "--fov", "50"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["frames"], 6, "3 frames at 2 crops");
    assert_eq!(rep["shift"]["metric"], serde_json::json!([1.0, 1.0]));
    assert_eq!(rep["initial_fov"], 50.0);
    for f in rep["per_frame"].as_array().unwrap() {
        assert_eq!(f["shift_draw"], 1.0);
        assert!(f["absrel_input"].as_f64().unwrap() > 0.01 && f["absrel_true_target"].as_f64().unwrap() < 1e-6);
        // The FOV after each of the networks' focal passes: the reference's round has two,
        // the converged order up to its most, and the last is the recovery's own.
        let method = |key: &str| f["methods"].as_array().unwrap().iter().find(|m| m["key"] == key).unwrap().clone();
        for (key, most) in [("reference", 2), ("converge", RecoverOptions::default().max_passes)] {
            let m = method(key);
            let path: Vec<f64> = m["focal_passes_fov_deg"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
            assert!(path.len() >= 2 && path.len() <= most, "{key}: {path:?}");
            assert_eq!(*path.last().unwrap(), m["recovered_fov_deg"].as_f64().unwrap(), "{key}");
        }
        assert!(method("planes")["focal_passes_fov_deg"].as_array().unwrap().is_empty());
    }
    let half = rep["per_frame"].as_array().unwrap().iter().find(|f| f["crop"] == 0.5).unwrap();
    assert_eq!((half["width"].as_u64(), half["height"].as_u64()), (Some(32), Some(24)));
    let whole = rep["per_frame"].as_array().unwrap().iter().find(|f| f["crop"] == 1.0 && f["id"] == half["id"]).unwrap();
    let (fw, fh) = (whole["true_fov_deg"].as_f64().unwrap(), half["true_fov_deg"].as_f64().unwrap());
    // Same focal over half the height: tan(fov / 2) halves.
    assert!(((fh / 2.0).to_radians().tan() - 0.5 * (fw / 2.0).to_radians().tan()).abs() < 1e-9, "{fw} -> {fh}");
    // D* over a range of the user's instead of the shift network's own: the same test maps
    // for networks trained on other ranges; the rest of the network's distribution stays.
    let o = run(&["--shift-draw", "-0.2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let trained = Pcm::load(&shift, &focal, common::device()).unwrap().shift_draws;
    assert_eq!(rep["shift"]["relative"]["range"], serde_json::json!([-0.2, -0.2]));
    assert_eq!(rep["shift"]["relative"]["identity_share"].as_f64().unwrap_or(0.0), trained.identity_share);
    let draws: Vec<f64> = rep["per_frame"].as_array().unwrap().iter().map(|f| f["shift_draw"].as_f64().unwrap()).collect();
    assert!(draws.iter().all(|d| (*d as f32 == -0.2) || (trained.identity_share > 0.0 && *d == 0.0)) && draws.contains(&-0.2), "{draws:?}");
    // Bad options: one line, naming the problem.
    for (bad, named) in [(&["--crop", "1.5"][..], "--crop"), (&["--shift-m", "1", "--shift-draw", "0.5"][..], "--shift-draw")] {
        let o = run(bad);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(named) && e.trim().lines().count() == 1, "{bad:?}: {e}");
    }
}

/// A disparity store of box rooms (samples from the truth's disparity) and a shift and
/// focal pair trained on it for one epoch, once per binary.
fn disparity_models() -> (PathBuf, PathBuf, PathBuf) {
    static ONCE: OnceLock<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    let (_, store, s, f) = ONCE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = common::boxroom_config(48, 16);
        cfg.split.held_out_fraction = 0.25;
        cfg.normalisation = Normalisation { mode: NormMode::Median, offset: 0.0, map: MapKind::Disparity };
        cfg.shift.range = [-0.25, 1.0];
        let store = dir.path().join("disparity.zarr");
        pcm_factory::factory::build(&cfg, &pcm_factory::factory::BuildOptions::new(&store)).unwrap();
        let (s, f) = train_pair(&store, 1, dir.path());
        (dir, store, s, f)
    });
    (store.clone(), s.clone(), f.clone())
}

#[test]
fn disparity_maps_go_through_the_factory_the_trainer_infer_and_eval() {
    let (store, shift, focal) = disparity_models();
    // The store and the checkpoints record the kind.
    assert_eq!(store_build_config(&store).unwrap().normalisation.map, MapKind::Disparity);
    let pcm = Pcm::load(&shift, &focal, common::device()).unwrap();
    assert_eq!(pcm.map_kind(), MapKind::Disparity);
    // Evaluation: q = a / d + c with c a share of the median disparity; the true correction
    // scores 0, the plain inversion of a shifted map does not, that of an unshifted one does.
    let tmp = tempfile::tempdir().unwrap();
    let readers = || frame_readers(&store_build_config(&store).unwrap(), true, Some(4)).unwrap();
    let mut opts = EvalOptions::new(tmp.path().join("e"), 0, TestShift::Share([0.05, 1.0]), false);
    opts.initial_fovs = vec![60.0];
    let rep = evaluate(&pcm, readers(), &opts).unwrap();
    assert!(rep.frames >= 3);
    for f in &rep.per_frame {
        assert!(f.absrel_true_target < 1e-6 && f.absrel_input > 1e-3, "{} {}: {} {}", f.id, f.shift_draw, f.absrel_true_target, f.absrel_input);
    }
    opts.shift = TestShift::Share([0.0, 0.0]);
    let rep = evaluate(&pcm, readers(), &opts).unwrap();
    assert!(rep.per_frame.iter().all(|f| f.absrel_input < 1e-6 && f.true_target == 0.0));
    // pcmf infer --disparity: the JSON says the kind, and its shift in the input's units
    // corrects the map without the tool: depth = 1 / (q - shift_input_units), the PLY's z.
    let frame = boxroom_frame(2);
    let median = pcm_factory::sample::percentile(&MapKind::Disparity.of_depth(&frame.depth_m), 0.5);
    let q: Vec<f32> = frame.depth_m.iter().map(|&d| if d > 0.0 { (3.0 * (1.0 / d as f64 + 0.4 * median)) as f32 } else { 0.0 }).collect();
    let input = tmp.path().join("room-disparity.exr");
    decode::write_depth_exr(&input, frame.width, frame.height, &q).unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
            .args(["infer", "--quiet", "--depth"])
            .arg(&input)
            .arg("--shift-model")
            .arg(&shift)
            .arg("--focal-model")
            .arg(&focal)
            .arg("--out")
            .arg(tmp.path().join("room.ply"))
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&["--disparity"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("room.json")).unwrap()).unwrap();
    let r = &doc["recovery"];
    assert_eq!(r["map"], "disparity");
    let siu = r["shift_input_units"].as_f64().unwrap();
    let map = pcm.prepare(&read_map(&input, 1.0).unwrap(), &input).unwrap();
    let k0 = {
        let f0 = pcm_factory::geometry::camera::focal_from_fov(60.0, frame.height);
        pcm_factory::geometry::camera::Intrinsics::centred(f0, f0, frame.width, frame.height)
    };
    let rec = pcm.recover(&map, &k0, &RecoverOptions::default()).unwrap();
    assert!((rec.shift_input_units - siu).abs() < 1e-9, "the CLI and the library agree");
    for (p, i) in corrected_points(&map, &rec, &k0).iter().step_by(97) {
        let want = 1.0 / (q[*i] as f64 - siu);
        assert!((p[2] as f64 - want).abs() < 1e-4 * want, "pixel {i}: z {} vs 1 / (q - shift) {want}", p[2]);
    }
    // The other kind is refused in one line naming both kinds and the checkpoint.
    let o = run(&[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("disparity maps") && e.contains("depth maps") && e.contains("shift") && e.trim().lines().count() == 1, "{e}");
    let (depth_shift, depth_focal) = models();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
        .args(["infer", "--quiet", "--disparity", "--depth"])
        .arg(&input)
        .arg("--shift-model")
        .arg(&depth_shift)
        .arg("--focal-model")
        .arg(&depth_focal)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("trained on depth maps") && e.contains("are disparity maps") && e.trim().lines().count() == 1, "{e}");
    // A disparity network and a depth network are not a pair.
    let e = Pcm::load(&shift, &depth_focal, common::device()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("disparity") && e.contains("depth") && !e.contains('\n'), "{e}");
}

#[test]
fn pcmf_infer_takes_the_recovery_method_and_order() {
    let (shift, focal) = models();
    let tmp = tempfile::tempdir().unwrap();
    let frame = boxroom_frame(3);
    let depth = tmp.path().join("room-depth.exr");
    decode::write_depth_exr(&depth, frame.width, frame.height, &frame.depth_m).unwrap();
    let infer = |nets: &[&std::ffi::OsStr], extra: &[&str], out: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
            .args(["infer", "--quiet", "--depth"])
            .arg(&depth)
            .args(nets)
            .arg("--out")
            .arg(tmp.path().join(out))
            .args(extra)
            .output()
            .unwrap()
    };
    let run = |extra: &[&str], out: &str| infer(&["--shift-model".as_ref(), shift.as_os_str(), "--focal-model".as_ref(), focal.as_os_str()], extra, out);
    let json =
        |out: &str| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(tmp.path().join(out).with_extension("json")).unwrap()).unwrap() };
    let o = run(&["--focal-method", "planes"], "p.ply");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = &json("p.ply")["recovery"];
    assert_eq!((r["method"].as_str(), r["steps"][0]["network"].as_str()), (Some("planes"), Some("planes")));
    assert!(r["planes"]["planes"].as_array().is_some_and(|p| !p.is_empty()));
    let o = run(&["--focal-method", "net", "--order", "reference"], "r.ply");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = &json("r.ply")["recovery"];
    assert_eq!((r["order"].as_str(), r["steps"].as_array().map(Vec::len)), (Some("reference"), Some(3)));
    assert_eq!((r["decision"]["focal"].as_str(), r["decision"]["shift"].as_str()), (Some("networks"), Some("networks")));
    // The default: auto, with who decided and the solver's confidences in the JSON.
    let o = run(&[], "a.ply");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = &json("a.ply")["recovery"];
    assert_eq!(r["method"].as_str(), Some("auto"));
    let d = &r["decision"];
    assert!(["planes", "networks"].contains(&d["focal"].as_str().unwrap()) && ["planes", "networks"].contains(&d["shift"].as_str().unwrap()), "{d}");
    assert_eq!(d["focal_confidence"], r["planes"]["focal_confidence"]);
    assert_eq!(d["shift_confidence"], r["planes"]["shift_confidence"]);
    // --run: the networks a run folder's models.json names, the same recovery bit for bit.
    let folder = tmp.path().join("run");
    std::fs::create_dir(&folder).unwrap();
    pcm_factory::infer::ModelSet { shift: vec![shift.clone()], focal: vec![focal.clone()] }.write(&folder).unwrap();
    let by_run = |extra: &[&str], out: &str| infer(&["--run".as_ref(), folder.as_os_str()], extra, out);
    let o = by_run(&[], "b.ply");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(json("b.ply")["recovery"], json("a.ply")["recovery"]);
    let o = by_run(&["--focal-model", focal.to_str().unwrap()], "x.ply");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--focal-model"), "--run with --focal-model accepted");
    std::fs::remove_file(folder.join(pcm_factory::infer::MODELS_FILE)).unwrap();
    let o = by_run(&[], "x.ply");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("models.json") && e.contains("missing") && e.trim().lines().count() == 1, "{e}");
    for bad in [["--focal-method", "magic"], ["--order", "sideways"], ["--tolerance", "0"], ["--trust-focal", "2"]] {
        let o = run(&bad, "x.ply");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(bad[0].trim_start_matches("--").split('-').next().unwrap()) && e.trim().lines().count() == 1, "{bad:?}: {e}");
    }
}

#[test]
fn a_voxel_normal_focal_network_sees_the_normals_of_the_cloud_it_is_shown() {
    use pcm_factory::geometry::normals::{voxel_normals, VoxelKeys};
    use pcm_factory::sample::network_cloud;
    use pcm_factory::store::loader::{draw_picks, gather};
    use pcm_factory::util::seed::{rng, Stream};
    let (shift, focal) = models();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("focal-normals");
    train_focal(&out, |tc| tc.model.voxel_normals = 6);
    let pcm = Pcm::load(&shift, &out, common::device()).unwrap();
    let (map, k0) = boxroom_map(&pcm, 2);
    let got = pcm.predict(Task::Focal, &map, 0.0, &k0).unwrap().0;
    // The same answer by hand: the pass's cloud and draw (fixed seeds), its points' normals as
    // rows 3-5, through the network.
    let l = checkpoint::load(&out, common::device()).unwrap();
    let bc = &l.meta.store.build_config;
    let (voxel, cap) = (bc["focal"]["voxel_size"].as_f64().unwrap() as f32, bc["max_voxels"].as_u64().unwrap() as usize);
    let n = l.meta.train.data.points;
    let (cloud, _) = network_cloud(&map, 0.0, &k0, voxel, cap, &mut rng(0, &[b"infer", b"focal"])).unwrap();
    let picks = draw_picks(cloud.len(), n, &Stream::new(0, &[b"infer", b"focal", &0u64.to_le_bytes()]));
    let mut rows = vec![0f32; 6 * n];
    gather(&cloud.xyz(), &picks, &mut rows[..3 * n]);
    voxel_normals(&cloud, &VoxelKeys::new(&cloud), &picks, 6, &mut rows[3 * n..]);
    let answer = |rows: &[f32]| {
        let t = tch::Tensor::from_slice(rows).view([1, 6, n as i64]).to_device(common::device());
        tch::no_grad(|| l.model.forward_t(&t, false)).double_value(&[0])
    };
    assert!((answer(&rows) - got).abs() < 1e-6, "by hand {} against the pass's {got}", answer(&rows));
    // The normals count: the same points without them give another answer.
    let mut bare = rows.clone();
    bare[3 * n..].iter_mut().for_each(|v| *v = 0.0);
    assert!((answer(&bare) - got).abs() > 1e-6);
    // An ensemble's members must see the same clouds, normals included.
    let e = Pcm::load_ensembles(std::slice::from_ref(&shift), &[focal, out.clone()], common::device()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("voxel normals"), "{e}");
}
