//! Readers on the real frames in ../shared/data/real, their layouts, and bad input.

mod common;

use std::path::{Path, PathBuf};

use pcm_factory::factory::SourceConfig;
use pcm_factory::sources::frame::Frame;
use pcm_factory::sources::Source;

fn open(kind: &str, path: &Path) -> Box<dyn Source> {
    SourceConfig::parse_cli(&format!("{kind}:{}", path.display())).unwrap().open()
}

fn read_only(kind: &str, path: &Path) -> Frame {
    let s = open(kind, path);
    let frames = s.list().unwrap();
    assert_eq!(frames.len(), 1, "{frames:?}");
    s.read(&frames[0], true).unwrap()
}

fn stats(f: &Frame) -> (f32, f32, f32, f64) {
    let mut v: Vec<f32> = f.depth_m.iter().zip(&f.valid).filter(|(_, &ok)| ok).map(|(&d, _)| d).collect();
    v.sort_by(f32::total_cmp);
    (v[0], v[v.len() / 2], v[v.len() - 1], v.len() as f64 / (f.width * f.height) as f64)
}

const TASKONOMY_POINT: &str = "point_202_view_5_domain_";

fn taskonomy_file(domain: &str, ext: &str) -> PathBuf {
    common::real().join("taskonomy").join(format!("{TASKONOMY_POINT}{domain}.{ext}"))
}

#[test]
fn taskonomy_real_frame_matches_its_provenance() {
    let f = read_only("taskonomy", &common::real().join("taskonomy"));
    assert_eq!((f.width, f.height, f.id.as_str()), (512, 512, "point_202_view_5"));
    // field_of_view_rads = 1.180512 over 512 px: f = 256 / tan(fov / 2) = 382.1 px.
    assert!((f.intrinsics.fx - 382.1).abs() < 0.05 && f.intrinsics.fx == f.intrinsics.fy);
    assert_eq!((f.intrinsics.cx, f.intrinsics.cy), (255.5, 255.5));
    let (min, median, max, valid) = stats(&f);
    assert!((min - 0.996).abs() < 0.002, "{min}");
    assert!((median - 3.01).abs() < 0.01, "{median}");
    assert!((max - 8.07).abs() < 0.01, "{max}");
    assert!((valid - 0.923).abs() < 0.001, "{valid}");
    assert_eq!(f.rgb.as_ref().unwrap().len(), 512 * 512);
}

#[test]
fn omnidata_renders_take_the_fov_from_their_fixatedpose_file() {
    // omnidata's Replica render names its pose JSON `fixatedpose`: field_of_view_rads =
    // 1.0934502 over 512 px, so f = 256 / tan(fov / 2) = 420.63 px.
    let f = read_only("taskonomy", &common::real().join("omnidata/replica"));
    assert_eq!((f.width, f.height, f.id.as_str()), (512, 512, "point_47_view_25"));
    assert!((f.intrinsics.fx - 420.63).abs() < 0.01 && f.intrinsics.fx == f.intrinsics.fy, "{}", f.intrinsics.fx);
    let (min, _, max, valid) = stats(&f);
    assert!(min > 0.1 && max < 20.0 && valid > 0.5, "{min} {max} {valid}");
}

#[test]
fn taskonomy_three_layouts_read_the_same_frame() {
    let reference = read_only("taskonomy", &common::real().join("taskonomy"));
    let tmp = tempfile::tempdir().unwrap();
    // Per-building domain folders, and the omnidata layout.
    for (root, depth_dir, info_dir) in [("old", "bldg/depth_zbuffer", "bldg/point_info"), ("omni", "depth_zbuffer/taskonomy/bldg", "point_info/taskonomy/bldg")]
    {
        let r = tmp.path().join(root);
        common::copy(&taskonomy_file("depth_zbuffer", "png"), &r.join(depth_dir).join(format!("{TASKONOMY_POINT}depth_zbuffer.png")));
        common::copy(&taskonomy_file("point_info", "json"), &r.join(info_dir).join(format!("{TASKONOMY_POINT}point_info.json")));
        let f = read_only("taskonomy", &r);
        assert!(f.id.ends_with("point_202_view_5") && f.id.contains("bldg"), "{}", f.id);
        assert_eq!(f.depth_m, reference.depth_m);
        assert_eq!(f.intrinsics, reference.intrinsics);
    }
}

#[test]
fn taskonomy_euclidean_depth_is_converted_to_z() {
    let tmp = tempfile::tempdir().unwrap();
    common::copy(&taskonomy_file("depth_euclidean", "png"), &tmp.path().join(format!("{TASKONOMY_POINT}depth_euclidean.png")));
    common::copy(&taskonomy_file("point_info", "json"), &tmp.path().join(format!("{TASKONOMY_POINT}point_info.json")));
    let e = read_only("taskonomy", tmp.path());
    let z = read_only("taskonomy", &common::real().join("taskonomy"));
    // The converted ray lengths agree with the z-buffer to within the 1/512 m quantisation
    // and a little disagreement at depth edges.
    let diffs: Vec<f32> = (0..z.depth_m.len()).filter(|&i| z.valid[i] && e.valid[i]).map(|i| (z.depth_m[i] - e.depth_m[i]).abs()).collect();
    let median = {
        let mut d = diffs.clone();
        d.sort_by(f32::total_cmp);
        d[d.len() / 2]
    };
    assert!(median < 0.004, "median |z - converted| = {median}");
    // Without conversion the corners would differ by ~20 %: check conversion happened.
    let corner = 10 * 512 + 10;
    assert!(z.valid[corner] && (z.depth_m[corner] - e.depth_m[corner]).abs() < 0.02 * z.depth_m[corner]);
}

#[test]
fn kenburns_real_sample_has_four_views_and_sky_masked() {
    let s = open("kenburns", &common::real().join("kenburns"));
    let frames = s.list().unwrap();
    let ids: Vec<&str> = frames.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(ids, ["00001-bl", "00001-br", "00001-tl", "00001-tr"]);
    for fr in &frames {
        let f = s.read(fr, true).unwrap();
        assert_eq!((f.width, f.height), (512, 512));
        // fltFov 90 over 512 px: f = 256.
        assert!((f.intrinsics.fx - 256.0).abs() < 1e-9);
        let (min, _, max, valid) = stats(&f);
        // Raw values about 137..900 (centimetres) -> metres; sky (~65000) is no data.
        assert!(min > 1.3 && max < 470.0, "{min} {max}");
        assert!(valid > 0.3 && valid <= 1.0);
    }
}

#[test]
fn kenburns_depth_in_a_sibling_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let kb = common::real().join("kenburns");
    common::copy(&kb.join("00001-meta.json"), &tmp.path().join("scene-mode/00001-meta.json"));
    common::copy(&kb.join("00001-tl-image.png"), &tmp.path().join("scene-mode/00001-tl-image.png"));
    common::copy(&kb.join("00001-tl-depth.exr"), &tmp.path().join("scene-mode-depth/00001-tl-depth.exr"));
    let f = read_only("kenburns", tmp.path());
    assert_eq!(f.id, "scene-mode-depth/00001-tl");
    assert!(f.rgb.is_some());
}

/// The one-line error a reader gives for a frame.
fn read_error(kind: &str, root: &Path) -> String {
    let s = open(kind, root);
    let frames = s.list().unwrap();
    assert_eq!(frames.len(), 1);
    let e = s.read(&frames[0], false).unwrap_err().to_string();
    assert!(!e.contains('\n'), "one line: {e}");
    e
}

fn taskonomy_with(depth: Option<&[u8]>, info: Option<&str>) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join(format!("{TASKONOMY_POINT}depth_zbuffer.png"));
    match depth {
        Some(bytes) => std::fs::write(&d, bytes).unwrap(),
        None => common::copy(&taskonomy_file("depth_zbuffer", "png"), &d),
    }
    if let Some(text) = info {
        std::fs::write(tmp.path().join(format!("{TASKONOMY_POINT}point_info.json")), text).unwrap();
    }
    tmp
}

const GOOD_INFO: &str = r#"{"field_of_view_rads": 1.180512, "resolution": 512}"#;

fn png16(w: u32, h: u32, v: u16) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([v]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

#[test]
fn bad_taskonomy_input_gives_one_line_errors_naming_the_file() {
    let good = std::fs::read(taskonomy_file("depth_zbuffer", "png")).unwrap();
    let depth = "depth_zbuffer.png";
    let info = "point_info.json";
    let cases: Vec<(Option<Vec<u8>>, Option<&str>, &str, &str)> = vec![
        (Some(good[..good.len() / 2].to_vec()), Some(GOOD_INFO), "bad depth PNG", depth),
        (Some(b"not a png at all".to_vec()), Some(GOOD_INFO), "bad depth PNG", depth),
        (
            Some({
                let img = image::GrayImage::from_pixel(512, 512, image::Luma([9]));
                let mut out = std::io::Cursor::new(Vec::new());
                img.write_to(&mut out, image::ImageFormat::Png).unwrap();
                out.into_inner()
            }),
            Some(GOOD_INFO),
            "8-bit, 1 channel(s), expected 16-bit",
            depth,
        ),
        (None, None, "cannot read", info),
        (None, Some("{\"field_of_view_rads\": "), "bad JSON", info),
        (None, Some("{\"resolution\": 512}"), "missing number 'field_of_view_rads'", info),
        (None, Some("{\"field_of_view_rads\": -1.0}"), "expected a positive number", info),
        (None, Some(r#"{"field_of_view_rads": 1.18, "resolution": 256}"#), "resolution 256", depth),
        (Some(png16(512, 512, 65535)), Some(GOOD_INFO), "no valid pixel", depth),
    ];
    for (bytes, info_text, reason, file) in cases {
        let tmp = taskonomy_with(bytes.as_deref(), info_text);
        let e = read_error("taskonomy", tmp.path());
        assert!(e.contains(reason), "expected '{reason}' in: {e}");
        assert!(e.ends_with(file), "expected the {file} path last in: {e}");
    }
}

#[test]
fn bad_kenburns_input_gives_one_line_errors_naming_the_file() {
    let kb = common::real().join("kenburns");
    let setup = |depth: Option<Vec<u8>>, meta: &str, image: bool| {
        let tmp = tempfile::tempdir().unwrap();
        match depth {
            Some(b) => std::fs::write(tmp.path().join("00001-tl-depth.exr"), b).unwrap(),
            None => common::copy(&kb.join("00001-tl-depth.exr"), &tmp.path().join("00001-tl-depth.exr")),
        }
        std::fs::write(tmp.path().join("00001-meta.json"), meta).unwrap();
        if image {
            image::RgbImage::new(256, 256).save(tmp.path().join("00001-tl-image.png")).unwrap();
        }
        tmp
    };
    let good = std::fs::read(kb.join("00001-tl-depth.exr")).unwrap();
    let nan_exr = {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("x.exr");
        let mut d = vec![300.0f32; 64 * 64];
        d[5] = f32::NAN;
        pcm_factory::sources::decode::write_depth_exr(&p, 64, 64, &d).unwrap();
        std::fs::read(p).unwrap()
    };
    let cases = [
        (Some(good[..good.len() / 3].to_vec()), r#"{"fltFov": 90.0}"#, false, "bad depth EXR", "depth.exr"),
        (Some(nan_exr), r#"{"fltFov": 90.0}"#, false, "1 NaN/inf values", "depth.exr"),
        (None, r#"{"intSample": 1}"#, false, "missing number 'fltFov'", "meta.json"),
        (None, r#"{"fltFov": 190.0}"#, false, "not below 180", "meta.json"),
        (None, r#"{"fltFov": 90.0}"#, true, "depth is 512x512 but its image is 256x256", "depth.exr"),
    ];
    for (depth, meta, image, reason, file) in cases {
        let tmp = setup(depth, meta, image);
        let e = read_error("kenburns", tmp.path());
        assert!(e.contains(reason), "expected '{reason}' in: {e}");
        assert!(e.ends_with(file), "expected the {file} path last in: {e}");
    }
}

#[test]
fn missing_source_folder_is_a_clear_error() {
    let e = open("taskonomy", Path::new("/nonexistent/pcmf")).list().unwrap_err().to_string();
    assert_eq!(e, "source folder does not exist: /nonexistent/pcmf");
    let e = SourceConfig::parse_cli("scannet").unwrap_err().to_string();
    assert!(e.contains("KIND:PATH"), "{e}");
    let e = SourceConfig::parse_cli("nosuch:/x").unwrap_err().to_string();
    assert!(e.contains("nosuch"), "{e}");
}

/// Regression inputs found by fuzzing (`tools/fuzz.sh`, fuzz/): each, replayed through the
/// reader its name's prefix says, gives a value or a one-line error naming the file, never a
/// panic. Prefixes: `exr-` and `png-` (depth decoders; these inputs are all bad, so an error),
/// `map-` (`pcmf infer`'s map reader; the extension says the format), `config-` (a build
/// config), `scene-` (a scene file), `mesh-` (.obj / .ply), `sens-` (a ScanNet .sens).
#[test]
fn fuzz_found_inputs_are_errors() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let bytes = std::fs::read(&p).unwrap();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        let kind = name.split('-').next().unwrap_or_default();
        let r: Result<(), String> = match kind {
            "exr" => Err(pcm_factory::sources::decode::depth_exr(&bytes, &p).map(|_| ()).expect_err(&name).to_string()),
            "png" => Err(pcm_factory::sources::decode::depth_png16(&bytes, &p).map(|_| ()).expect_err(&name).to_string()),
            "map" => pcm_factory::infer::depth_map::read_map(&p, 1.0).map(|_| ()).map_err(|e| e.to_string()),
            "config" => pcm_factory::factory::config::BuildConfig::from_file(&p).map(|_| ()).map_err(|e| e.to_string()),
            "scene" => pcm_factory::render::scene::Scene::load(&p).map(|_| ()).map_err(|e| e.to_string()),
            "mesh" => pcm_factory::render::mesh::Mesh::load(&p).map(|_| ()).map_err(|e| e.to_string()),
            "sens" => pcm_factory::sources::scannet::list_sens(&p).map(|_| ()).map_err(|e| e.to_string()),
            _ => panic!("{name}: unknown regression kind '{kind}'"),
        };
        if let Err(e) = r {
            assert!(e.ends_with(&name) && !e.contains('\n'), "{e}");
        }
        n += 1;
    }
    assert!(n >= 1);
}

#[test]
fn a_dataset_of_symbolic_links_reads_like_the_files_and_a_link_loop_ends() {
    // As git-annex, DataLad and DVC lay datasets out: every file a link, here into ../shared.
    let tmp = tempfile::tempdir().unwrap();
    let linked = tmp.path().join("building/scene");
    std::fs::create_dir_all(&linked).unwrap();
    for e in std::fs::read_dir(common::real().join("taskonomy")).unwrap() {
        let p = e.unwrap().path();
        std::os::unix::fs::symlink(&p, linked.join(p.file_name().unwrap())).unwrap();
    }
    // A link back up the tree must not make the listing run forever.
    std::os::unix::fs::symlink(tmp.path(), linked.join("loop")).unwrap();
    let via_links = read_only("taskonomy", tmp.path());
    let direct = read_only("taskonomy", &common::real().join("taskonomy"));
    assert_eq!((via_links.width, via_links.height), (direct.width, direct.height));
    assert!(via_links.depth_m == direct.depth_m && via_links.intrinsics == direct.intrinsics);
    assert_eq!(open("taskonomy", tmp.path()).list().unwrap()[0].id, "building/scene/point_202_view_5");
}

#[test]
fn a_source_that_lists_no_frames_is_an_error_naming_it_its_folder_and_the_names_it_wants() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("notes.txt"), "not a frame").unwrap();
    let cfg = pcm_factory::factory::config::BuildConfig::from_toml(
        &format!("[[sources]]\nkind = \"taskonomy\"\nname = \"tk-subset\"\npath = \"{}\"\n", tmp.path().display()),
        "test",
    )
    .unwrap();
    let e = pcm_factory::factory::list_sources(&cfg, false).map(|_| ()).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e}");
    assert!(e.contains("'tk-subset' lists no frames") && e.contains(&tmp.path().display().to_string()) && e.contains("_domain_depth_zbuffer.png"), "{e}");
    // And the build fails with it instead of writing an empty store.
    let out = tmp.path().join("s.zarr");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
        .args(["build", "--quiet", "--source"])
        .arg(format!("3dmatch:{}", tmp.path().display()))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("frame-*.depth.png") && e.trim().lines().count() == 1, "{e}");
    assert!(!out.exists(), "no store for an empty source");
}

#[test]
fn pcmf_stats_sets_renders_and_real_frames_side_by_side() {
    let tmp = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pcmf"))
        .args(["stats", "--quiet", "--source", "boxrooms:6", "--source"])
        .arg(format!("3dmatch:{}", common::real().join("7scenes").display()))
        .arg("--out")
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| boxrooms (6 frames) | 3dmatch (10 frames) |"), "{table}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("stats.json")).unwrap()).unwrap();
    let stat = |g: usize, key: &str| -> Vec<f64> { v[g]["frames"].as_array().unwrap().iter().map(|f| f[key].as_f64().unwrap()).collect() };
    // Analytic rooms have depth everywhere; the Kinect frames have holes, and 7-Scenes' camera
    // is about 45 degrees vertical.
    assert!(stat(0, "holes").iter().all(|&h| h == 0.0));
    assert!(stat(1, "holes").iter().all(|&h| h > 0.05 && h < 0.3), "{:?}", stat(1, "holes"));
    assert!(stat(1, "vfov_deg").iter().all(|&f| (f - 44.6).abs() < 0.5), "{:?}", stat(1, "vfov_deg"));
    assert!(stat(0, "near_far").iter().chain(&stat(1, "near_far")).all(|&r| r > 0.0 && r < 1.0));
    for k in 0..5 {
        assert!(tmp.path().join(format!("stats-{k}.png")).is_file(), "stats-{k}.png");
    }
}

#[test]
fn a_listing_counts_every_entry_it_walks_past() {
    // The progress counter is the caller's: it counts the folder's entries (files, and the
    // folder itself), not only the frames the listing keeps.
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir(tmp.path().join("seq")).unwrap();
    for name in ["frame-000000.depth.png", "frame-000000.color.png", "notes.txt"] {
        std::fs::write(tmp.path().join("seq").join(name), b"").unwrap();
    }
    let seen = std::sync::atomic::AtomicU64::new(0);
    let frames = open("3dmatch", tmp.path()).list_counting(&seen).unwrap();
    assert_eq!(frames.len(), 1);
    assert_eq!(seen.load(std::sync::atomic::Ordering::Relaxed), 5, "the root, seq/ and its three files");
}
