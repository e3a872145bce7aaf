//! Scan-dataset readers (3DMatch/7-Scenes, ScanNet export and .sens, user layouts) on the
//! 7-Scenes fixture frames, and their bad-input errors.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};

use pcm_factory::factory::SourceConfig;
use pcm_factory::sources::frame::Frame;
use pcm_factory::sources::Source;

fn seven() -> PathBuf {
    common::real().join("7scenes")
}

fn read_all(cfg: &str) -> Vec<Frame> {
    let cfg: SourceConfig = toml::from_str(cfg).unwrap();
    let s = cfg.open();
    s.list().unwrap().iter().map(|f| s.read(f, true).unwrap()).collect()
}

fn open(spec: &str) -> Box<dyn Source> {
    SourceConfig::parse_cli(spec).unwrap().open()
}

#[test]
fn seven_scenes_frames_match_their_provenance() {
    let s = open(&format!("3dmatch:{}", seven().display()));
    let frames = s.list().unwrap();
    assert_eq!(frames.len(), 10);
    assert_eq!(frames[3].id, "frame-000003");
    let f = s.read(&frames[0], true).unwrap();
    assert_eq!((f.width, f.height), (640, 480));
    assert_eq!((f.intrinsics.fx, f.intrinsics.fy, f.intrinsics.cx, f.intrinsics.cy), (585.0, 585.0, 320.0, 240.0));
    let valid: Vec<f32> = f.depth_m.iter().zip(&f.valid).filter(|(_, &ok)| ok).map(|(&d, _)| d).collect();
    let (lo, hi) = valid.iter().fold((f32::INFINITY, 0.0f32), |(a, b), &d| (a.min(d), b.max(d)));
    assert!(lo >= 0.79 && hi <= 3.58, "{lo} {hi}");
    assert!(f.rgb.is_some());
}

/// A ScanNet SensReader export built from the 7-Scenes frames (same conventions), with an
/// eleventh frame named 10 to check numeric order.
fn scannet_export(root: &Path, intrinsics_rows: usize) -> PathBuf {
    let scene = root.join("scene0000_00");
    for (i, src) in (0..10).chain([0]).enumerate() {
        let stem = format!("frame-{src:06}");
        common::copy(&seven().join(format!("{stem}.depth.png")), &scene.join(format!("depth/{i}.png")));
        common::copy(&seven().join(format!("{stem}.color.jpg")), &scene.join(format!("color/{i}.jpg")));
        common::copy(&seven().join(format!("{stem}.pose.txt")), &scene.join(format!("pose/{i}.txt")));
    }
    let rows = ["585 0 320 0", "0 585 240 0", "0 0 1 0", "0 0 0 1"];
    std::fs::create_dir_all(scene.join("intrinsic")).unwrap();
    std::fs::write(scene.join("intrinsic/intrinsic_depth.txt"), rows[..intrinsics_rows].join("\n")).unwrap();
    scene
}

#[test]
fn scannet_export_reads_in_numeric_order_like_the_3dmatch_frames() {
    let tmp = tempfile::tempdir().unwrap();
    scannet_export(tmp.path(), 4);
    let s = open(&format!("scannet:{}", tmp.path().display()));
    let frames = s.list().unwrap();
    let ids: Vec<&str> = frames.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(ids, (0..11).map(|i| format!("scene0000_00/{i}")).collect::<Vec<_>>());
    let seven_frames = read_all(&format!("kind = \"3dmatch\"\npath = {:?}", seven().display().to_string()));
    let f2 = s.read(&frames[2], true).unwrap();
    assert_eq!(f2.depth_m, seven_frames[2].depth_m);
    assert_eq!(f2.intrinsics, seven_frames[2].intrinsics);
    assert_eq!(f2.rgb.as_ref().unwrap().len(), 640 * 480);
}

#[test]
fn scannet_intrinsics_with_three_rows_is_an_error_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    scannet_export(tmp.path(), 3);
    let s = open(&format!("scannet:{}", tmp.path().display()));
    let e = s.read(&s.list().unwrap()[0], false).unwrap_err().to_string();
    assert!(e.starts_with("matrix has 3 rows, expected 4") && e.ends_with("intrinsic_depth.txt"), "{e}");
}

/// Writes a version-4 .sens file from the 7-Scenes frames: zlib depth, JPEG colour.
/// `claimed` overrides the frame count in the header; `lost` frames get -inf poses.
fn write_sens(path: &Path, claimed: Option<u64>, depth_size: (u32, u32), lost: &[usize]) {
    let mut out = Vec::new();
    let f32s = |out: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    out.extend_from_slice(&4u32.to_le_bytes());
    let name = b"StructureSensor";
    out.extend_from_slice(&(name.len() as u64).to_le_bytes());
    out.extend_from_slice(name);
    let k = [585.0, 0.0, 320.0, 0.0, 0.0, 585.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let eye = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    for m in [&k, &eye, &k, &eye] {
        f32s(&mut out, m);
    }
    out.extend_from_slice(&2i32.to_le_bytes()); // JPEG colour
    out.extend_from_slice(&1i32.to_le_bytes()); // zlib depth
    for v in [640u32, 480, depth_size.0, depth_size.1] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&1000f32.to_le_bytes());
    out.extend_from_slice(&claimed.unwrap_or(10).to_le_bytes());
    for i in 0..10 {
        let stem = format!("frame-{i:06}");
        let png = image::open(seven().join(format!("{stem}.depth.png"))).unwrap().into_luma16();
        let raw: Vec<u8> = png.as_raw().iter().flat_map(|v| v.to_le_bytes()).collect();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&raw).unwrap();
        let depth = z.finish().unwrap();
        let colour = std::fs::read(seven().join(format!("{stem}.color.jpg"))).unwrap();
        let pose = if lost.contains(&i) { [f32::NEG_INFINITY; 16] } else { eye };
        f32s(&mut out, &pose);
        for v in [i as u64, i as u64, colour.len() as u64, depth.len() as u64] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&colour);
        out.extend_from_slice(&depth);
    }
    std::fs::write(path, out).unwrap();
}

#[test]
fn sens_file_streams_the_same_frames_as_the_export() {
    let tmp = tempfile::tempdir().unwrap();
    let sens = tmp.path().join("scene0001_00.sens");
    write_sens(&sens, None, (640, 480), &[4]);
    let s = open(&format!("scannet:{}", sens.display()));
    let frames = s.list().unwrap();
    assert_eq!(frames.len(), 10);
    assert_eq!(frames[7].id, "scene0001_00/7");
    let seven_frames = read_all(&format!("kind = \"3dmatch\"\npath = {:?}", seven().display().to_string()));
    for i in [0usize, 4, 9] {
        // Frame 4 lost tracking (-inf pose): still a valid depth map.
        let f = s.read(&frames[i], true).unwrap();
        assert_eq!(f.depth_m, seven_frames[i].depth_m, "frame {i}");
        assert_eq!(f.intrinsics, seven_frames[i].intrinsics);
        assert_eq!(f.rgb.as_ref().unwrap().len(), 640 * 480);
    }
    // A folder of scenes holding .sens files lists them too.
    let nested = tmp.path().join("scans/scene0001_00");
    std::fs::create_dir_all(&nested).unwrap();
    std::fs::rename(&sens, nested.join("scene0001_00.sens")).unwrap();
    let frames = open(&format!("scannet:{}", tmp.path().join("scans").display())).list().unwrap();
    assert_eq!((frames.len(), frames[0].id.as_str()), (10, "scene0001_00/0"));
}

#[test]
fn bad_sens_files_give_one_line_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let list_err = |p: &Path| open(&format!("scannet:{}", p.display())).list().unwrap_err().to_string();
    let p = tmp.path().join("more.sens");
    write_sens(&p, Some(12), (640, 480), &[]);
    let e = list_err(&p);
    assert!(e.contains("says 12 frames but frame 10 is missing") && e.ends_with("more.sens"), "{e}");
    let p = tmp.path().join("cut.sens");
    write_sens(&p, None, (640, 480), &[]);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 5000]).unwrap();
    let e = list_err(&p);
    assert!(e.contains("frame 9 is cut short") && e.ends_with("cut.sens"), "{e}");
    std::fs::write(&p, &bytes[..100]).unwrap();
    assert!(list_err(&p).starts_with("truncated .sens header"));
    let mut v3 = bytes.clone();
    v3[0] = 3;
    std::fs::write(&p, &v3).unwrap();
    assert!(list_err(&p).starts_with("not a version-4 .sens file (version 3)"));
    // The header's depth size disagrees with the frames' payload.
    let p = tmp.path().join("size.sens");
    write_sens(&p, None, (320, 240), &[]);
    let s = open(&format!("scannet:{}", p.display()));
    let frames = s.list();
    let e = match frames {
        Err(e) => e.to_string(),
        Ok(frames) => s.read(&frames[0], false).unwrap_err().to_string(),
    };
    assert!((e.contains("expected 153600") || e.contains("implausible sizes")) && e.ends_with("size.sens"), "{e}");
}

#[test]
fn custom_layouts_with_each_kind_of_intrinsics() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    for i in 0..3 {
        common::copy(&seven().join(format!("frame-{i:06}.depth.png")), &root.join(format!("seq/depth/{i:04}.png")));
        common::copy(&seven().join(format!("frame-{i:06}.color.jpg")), &root.join(format!("seq/rgb/{i:04}.jpg")));
    }
    std::fs::write(root.join("seq/K.txt"), "585 0 320\n0 585 240\n0 0 1\n").unwrap();
    std::fs::write(root.join("seq/K.json"), r#"{"fx": 585, "fy": 585, "cx": 320, "cy": 240}"#).unwrap();
    let base = format!("kind = \"custom\"\npath = {:?}\ndepth_glob = \"**/depth/*.png\"\nrgb = \"{{dir}}/../rgb/{{stem}}.jpg\"\n", root.display().to_string());
    let reference = read_all(&format!("kind = \"3dmatch\"\npath = {:?}", seven().display().to_string()));
    for intr in ["intrinsics = [585.0, 585.0, 320.0, 240.0]", "intrinsics_file = \"{dir}/../K.txt\"", "intrinsics_file = \"{dir}/../K.json\""] {
        let frames = read_all(&format!("{base}{intr}\n"));
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[1].id, "seq/depth/0001");
        assert_eq!(frames[1].depth_m, reference[1].depth_m, "{intr}");
        assert_eq!(frames[1].intrinsics, reference[1].intrinsics, "{intr}");
        assert!(frames[1].rgb.is_some());
    }
    // A FOV: 2 atan(320 / 585) across the width gives fx = 585 (centre at (W-1)/2).
    let fov = 2.0 * (320.0f64 / 585.0).atan().to_degrees();
    let frames = read_all(&format!("{base}fov_deg = {fov}\n"));
    assert!((frames[0].intrinsics.fx - 585.0).abs() < 1e-9 && frames[0].intrinsics.cx == 319.5);
    // Near/far limits and invalid codes apply.
    let frames = read_all(&format!("{base}intrinsics = [585.0, 585.0, 320.0, 240.0]\nfar_m = 1.5\n"));
    assert!(frames[0].depth_m.iter().all(|&d| d < 1.5));
    // Zero or two intrinsics options is a configuration error.
    let cfg: SourceConfig = toml::from_str(&base).unwrap();
    let e = cfg.open().list().unwrap_err().to_string();
    assert!(e.contains("exactly one of intrinsics, fov_deg, intrinsics_file"), "{e}");
}
