//! The factory end to end: round trips, determinism, parts, resume after SIGKILL, bad
//! frames, compactness, and the Python reader.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use pcm_factory::factory::config::BuildConfig;
use pcm_factory::factory::SourceConfig;
use pcm_factory::factory::{build, BuildOptions};
use pcm_factory::sample::{make_samples, Task};
use pcm_factory::store::inspect;
use pcm_factory::store::StoreReader;

fn build_to(cfg: &BuildConfig, out: &Path, threads: usize, part: (u64, u64)) -> pcm_factory::factory::BuildSummary {
    let mut o = BuildOptions::new(out);
    o.threads = Some(threads);
    o.part = part;
    build(cfg, &o).unwrap()
}

#[test]
fn stored_samples_equal_the_sample_maker_output() {
    let cfg = common::boxroom_config(20, 8);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s.zarr");
    let s = build_to(&cfg, &out, 2, (0, 1));
    assert_eq!((s.frames_read, s.frames_skipped, s.shards_written), (20, 0, 3));
    assert!(s.store_complete);
    let r = StoreReader::open(&out).unwrap();
    let source = cfg.sources[0].open();
    let frames = source.list().unwrap();
    for i in [0usize, 7, 19] {
        let frame = source.read(&frames[i], false).unwrap();
        let made = make_samples(&frame, &cfg).unwrap();
        for m in &made.samples {
            let st = r.sample(m.task, i as u64).unwrap().unwrap();
            assert_eq!(st.target, m.target);
            assert_eq!(st.frame, i as u32);
            assert_eq!(st.xyz[0].len(), m.cloud.len());
            assert_eq!((st.before_cap as usize, st.dropped), (m.cloud.before_cap, m.dropped));
            assert_eq!(st.intrinsics[0], m.intrinsics.fx as f32);
            for j in [0, m.cloud.len() / 2, m.cloud.len() - 1] {
                let p = m.cloud.point(j);
                for (row, &v) in st.xyz.iter().zip(&p) {
                    assert!((row[j] - v).abs() < 1e-6);
                }
            }
        }
    }
    let ids: Vec<String> = r.read_all("/frames/id").unwrap();
    assert_eq!(ids[7], "room-000007");
    // The root attributes record the config, sources and final counts.
    let a = r.attributes();
    assert_eq!(a["config"]["shift"]["range"], serde_json::json!([-0.25, 0.8]));
    assert_eq!(a["sources"][0]["frames"], 20);
    assert_eq!(a["counts"]["frames_ok"], 20);
    assert_eq!(a["counts"]["tasks"]["focal"]["samples"], 20);
}

#[test]
fn cropped_sources_make_narrower_frames_with_moved_principal_points() {
    let mut cfg = common::boxroom_config(12, 8);
    cfg.sources[0].select.crop = Some([0.5, 0.8]);
    cfg.sources[0].select.crop_position = pcm_factory::factory::select::CropPosition::Anywhere;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("c.zarr");
    build_to(&cfg, &out, 2, (0, 1));
    let r = StoreReader::open(&out).unwrap();
    let (window, size): (Vec<u16>, Vec<u16>) = (r.read_all("/frames/window").unwrap(), r.read_all("/frames/size").unwrap());
    let k: Vec<f32> = r.read_all("/frames/intrinsics").unwrap();
    let source = cfg.sources[0].open();
    let frames = source.list().unwrap();
    let mut moved = 0;
    for i in 0..12 {
        let (x, y, w, h) = (window[4 * i] as usize, window[4 * i + 1] as usize, window[4 * i + 2] as usize, window[4 * i + 3] as usize);
        assert_eq!((size[2 * i] as usize, size[2 * i + 1] as usize), (w, h), "the samples are made from the window");
        assert!(x + w <= 64 && y + h <= 48 && (32..=52).contains(&w), "frame {i}: {x} {y} {w} {h}");
        let full = source.read(&frames[i], false).unwrap();
        // The same focal, the principal point moved by the window's corner.
        assert_eq!(k[4 * i + 1], full.intrinsics.fy as f32);
        assert_eq!(k[4 * i + 2], (full.intrinsics.cx - x as f64) as f32);
        moved += ((x, y) != ((64 - w) / 2, (48 - h) / 2)) as usize;
        // Its samples are the sample maker's output on the cropped frame.
        let made = make_samples(&full.cropped(x, y, w, h), &cfg).unwrap();
        let st = r.sample(Task::Focal, i as u64).unwrap().unwrap();
        assert_eq!((st.target, st.xyz[0].len()), (made.samples[1].target, made.samples[1].cloud.len()));
    }
    assert!(moved > 6, "off-centre windows: {moved} of 12");
    // The keys reach the recorded config; a bad range is one line naming the source.
    assert_eq!(r.attributes()["sources"][0]["config"]["crop"], serde_json::json!([0.5, 0.8]));
    let e = BuildConfig::from_toml("[[sources]]\nkind = \"boxrooms\"\ncount = 2\ncrop = [0.0, 0.5]\n", "x.toml").unwrap_err().to_string();
    assert!(e.contains("crop") && e.ends_with("x.toml"), "{e}");
    // Uncropped builds record the whole frame.
    let plain = tmp.path().join("p.zarr");
    build_to(&common::boxroom_config(3, 8), &plain, 1, (0, 1));
    let w: Vec<u16> = StoreReader::open(&plain).unwrap().read_all("/frames/window").unwrap();
    assert_eq!(&w[..4], &[0, 0, 64, 48]);
}

#[test]
fn store_bytes_do_not_depend_on_thread_count_and_parts_make_the_same_store() {
    let cfg = common::boxroom_config(30, 4);
    let tmp = tempfile::tempdir().unwrap();
    let (one, two, parts) = (tmp.path().join("1"), tmp.path().join("2"), tmp.path().join("p"));
    build_to(&cfg, &one, 1, (0, 1));
    build_to(&cfg, &two, 2, (0, 1));
    common::assert_same_files(&one, &two);
    // Two parts into one folder (as two array-job tasks on a shared file system).
    let first = build_to(&cfg, &parts, 2, (1, 2));
    assert!(!first.store_complete);
    assert_eq!(first.shards_written, 4); // shards 1, 3, 5, 7 of 8
    let partial = inspect::report(&StoreReader::open(&parts).unwrap()).unwrap();
    assert_eq!((partial.frames_ok, partial.frames_pending), (14, 16));
    let second = build_to(&cfg, &parts, 1, (0, 2));
    assert!(second.store_complete);
    common::assert_same_files(&one, &parts);
    // Another seed is another store.
    let mut other = cfg.clone();
    other.seed = 1;
    let three = tmp.path().join("3");
    build_to(&other, &three, 2, (0, 1));
    assert_ne!(common::files(&one)["shift/target/c/0"], common::files(&three)["shift/target/c/0"]);
}

#[test]
fn a_store_of_another_build_is_not_overwritten() {
    let cfg = common::boxroom_config(4, 4);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s");
    build_to(&cfg, &out, 1, (0, 1));
    let mut other = cfg.clone();
    other.shift.range = [0.0, 0.5];
    let mut o = BuildOptions::new(&out);
    o.threads = Some(1);
    let e = build(&other, &o).unwrap_err().to_string();
    assert!(e.contains("different 'config'") && e.ends_with(out.to_str().unwrap()), "{e}");
    // Rerunning the same build is a no-op that finds every shard done.
    let again = build_to(&cfg, &out, 1, (0, 1));
    assert_eq!((again.shards_already_done, again.shards_written), (1, 0));
    // What the demo trains on the store is not part of it: another [demo] is the same build,
    // and the store does not record it.
    let mut demo = cfg.clone();
    demo.demo.focal_config = "configs/train/focal-redraw.toml".into();
    demo.demo.focal_seeds = 3;
    let same = build_to(&demo, &out, 1, (0, 1));
    assert_eq!((same.shards_already_done, same.shards_written), (1, 0));
    assert!(StoreReader::open(&out).unwrap().build_config().get("demo").is_none());
    assert_eq!(pcm_factory::factory::store_build_config(&out).unwrap().demo, BuildConfig::defaults().demo);
}

fn done_shards(store: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(store.join("shards/done/c"))
        .map(|d| d.filter_map(Result::ok).map(|e| e.file_name().to_string_lossy().to_string()).filter(|n| !n.starts_with('.')).collect())
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn a_build_killed_with_sigkill_resumes_to_the_same_store() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = tmp.path().join("c.toml");
    std::fs::write(&cfg_path, "frames_per_shard = 4\n[[sources]]\nkind = \"boxrooms\"\ncount = 400\nwidth = 160\nheight = 120\n").unwrap();
    let pcmf = env!("CARGO_BIN_EXE_pcmf");
    let run = |out: &Path| {
        let mut c = Command::new(pcmf);
        c.args(["build", "--quiet", "--threads", "2", "--config"]).arg(&cfg_path).arg("--out").arg(out);
        c
    };
    let reference = tmp.path().join("ref");
    assert!(run(&reference).status().unwrap().success());

    let out = tmp.path().join("killed");
    let mut child = run(&out).spawn().unwrap();
    let t0 = Instant::now();
    while done_shards(&out).len() < 10 {
        assert!(t0.elapsed() < Duration::from_secs(120), "build made no progress");
        assert!(child.try_wait().unwrap().is_none(), "build finished before it could be killed; make it bigger");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let done = done_shards(&out);
    assert!(done.len() < 100, "killed too late to test anything: {} shards done", done.len());
    // Every shard marked done is complete and identical to the reference build's.
    let (got, want) = (common::files(&out), common::files(&reference));
    for g in &done {
        for (k, v) in &want {
            let parts: Vec<&str> = k.split('/').collect();
            // Chunk keys are <group>/<array>/c/<shard>[/0...]: the shard index follows "c".
            if let Some(i) = parts.iter().position(|p| *p == "c") {
                if parts[i + 1] == g && !k.starts_with("shards/") {
                    assert_eq!(got.get(k), Some(v), "{k} of done shard {g}");
                }
            }
        }
    }
    let stamp = |k: &str| std::fs::metadata(out.join(k)).unwrap().modified().unwrap();
    let before = stamp(&format!("shift/points/c/{}/0/0", done[0]));
    assert!(run(&out).status().unwrap().success());
    assert_eq!(stamp(&format!("shift/points/c/{}/0/0", done[0])), before, "a finished shard was redone");
    common::assert_same_files(&reference, &out);
}

#[test]
fn a_disk_that_fills_midway_stops_the_build_cleanly_and_a_rerun_completes_it() {
    a_write_fault_midway_stops_the_build_cleanly_and_a_rerun_completes_it(std::io::ErrorKind::StorageFull, "cannot write (no space left on device)");
}

#[test]
fn an_output_folder_that_turns_read_only_midway_stops_the_build_cleanly_and_a_rerun_completes_it() {
    a_write_fault_midway_stops_the_build_cleanly_and_a_rerun_completes_it(std::io::ErrorKind::ReadOnlyFilesystem, "cannot write (read-only file system)");
}

/// A build whose writes start failing (a [`common::FailingDisk`] of kind `fault` under the
/// store, failing past half the store's bytes) fails with one line containing `message`,
/// leaves only complete shards marked done and no temporaries, and a rerun without the fault
/// gives the bytes of an uninterrupted build.
fn a_write_fault_midway_stops_the_build_cleanly_and_a_rerun_completes_it(fault: std::io::ErrorKind, message: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = tmp.path().join("c.toml");
    std::fs::write(&cfg_path, "frames_per_shard = 4\n[[sources]]\nkind = \"boxrooms\"\ncount = 40\nwidth = 64\nheight = 48\n").unwrap();
    let cfg = BuildConfig::from_file(&cfg_path).unwrap();
    let run = |out: &Path, fault_after: Option<u64>| {
        let mut o = BuildOptions::new(out);
        o.threads = Some(2);
        o.storage = fault_after.map(|n| std::sync::Arc::new(common::FailingDisk::new(out, fault, n)) as _);
        pcm_factory::factory::build(&cfg, &o)
    };
    let reference = tmp.path().join("ref");
    run(&reference, None).unwrap();
    let total: u64 = common::files(&reference).values().map(|v| v.len() as u64).sum();
    let out = tmp.path().join("faulty");
    let e = run(&out, Some(total / 2)).expect_err("the build must fail when its writes fail").to_string();
    assert!(e.trim().lines().count() == 1 && e.contains(message), "{e}");
    // Some shards were done, not all; every shard marked done is identical to the reference's,
    // and no temporary or half-written file is left.
    let done = done_shards(&out);
    assert!(!done.is_empty() && done.len() < 10, "{done:?}");
    let (got, want) = (common::files(&out), common::files(&reference));
    for k in got.keys() {
        assert!(!k.split('/').any(|p| p.starts_with('.')), "left behind: {k}");
    }
    for (k, v) in &want {
        let parts: Vec<&str> = k.split('/').collect();
        if let Some(i) = parts.iter().position(|p| *p == "c") {
            if done.contains(&parts[i + 1].to_string()) && !k.starts_with("shards/") {
                assert_eq!(got.get(k), Some(v), "{k} of done shard {}", parts[i + 1]);
            }
        }
    }
    // With the fault gone, a rerun finishes the store: the bytes of an uninterrupted build.
    run(&out, None).unwrap();
    common::assert_same_files(&reference, &out);
}

#[test]
fn frames_whose_files_vanish_or_are_cut_short_are_skipped_and_a_retry_after_mending_matches_a_clean_build() {
    // A copy of the 7-Scenes frames (the shared data stays untouched).
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("7scenes");
    for e in std::fs::read_dir(common::real().join("7scenes")).unwrap() {
        let p = e.unwrap().path();
        let dest = data.join(p.file_name().unwrap());
        common::copy(&p, &dest);
        let mut perm = std::fs::metadata(&dest).unwrap().permissions();
        std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o644);
        std::fs::set_permissions(&dest, perm).unwrap();
    }
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, format!("frames_per_shard = 3\n[[sources]]\nkind = \"3dmatch\"\npath = \"{}\"\n", data.display())).unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_pcmf")).args(["build", "--quiet", "--config"]).arg(&cfg).arg("--out").arg(out).args(extra).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let reference = tmp.path().join("ref.zarr");
    run(&reference, &[]);
    // After listing would have found them: one depth file cut short, one gone.
    let (cut, gone) = (data.join("frame-000001.depth.png"), data.join("frame-000005.depth.png"));
    let (cut_bytes, gone_bytes) = (std::fs::read(&cut).unwrap(), std::fs::read(&gone).unwrap());
    let out = tmp.path().join("faulty.zarr");
    std::fs::write(&cut, &cut_bytes[..cut_bytes.len() / 3]).unwrap();
    let listed = pcm_factory::factory::list_sources(&BuildConfig::from_file(&cfg).unwrap(), false).unwrap();
    std::fs::remove_file(&gone).unwrap();
    let mut o = BuildOptions::new(&out);
    o.threads = Some(2);
    let s = pcm_factory::factory::build_listed(&BuildConfig::from_file(&cfg).unwrap(), &listed.0, &listed.1, &o).unwrap();
    assert_eq!(s.frames_skipped, 2, "{s}");
    let r = StoreReader::open(&out).unwrap();
    let errors: Vec<String> = r.read_all("/frames/error").unwrap();
    assert!(errors[1].ends_with("frame-000001.depth.png") && !errors[1].contains('\n'), "{}", errors[1]);
    assert!(errors[5].contains("cannot read") && errors[5].ends_with("frame-000005.depth.png"), "{}", errors[5]);
    // Mended: a plain rerun keeps the skipped frames (their shards are complete) ...
    std::fs::write(&cut, &cut_bytes).unwrap();
    std::fs::write(&gone, &gone_bytes).unwrap();
    run(&out, &[]);
    assert_eq!(StoreReader::open(&out).unwrap().read_all::<u8>("/frames/status").unwrap().iter().filter(|&&v| v == 2).count(), 2);
    // ... and --retry-skipped rebuilds just those shards: the bytes of a clean build.
    let stamp = |k: &str| std::fs::metadata(out.join(k)).unwrap().modified().unwrap();
    let untouched = stamp("shift/points/c/2/0/0");
    run(&out, &["--retry-skipped"]);
    common::assert_same_files(&reference, &out);
    assert_eq!(stamp("shift/points/c/2/0/0"), untouched, "a shard without skipped frames was redone");
}

#[test]
fn two_builds_with_different_configs_started_together_on_one_folder_one_refuses() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = |name: &str, seed: u64| {
        let p = tmp.path().join(name);
        std::fs::write(&p, format!("seed = {seed}\nframes_per_shard = 4\n[[sources]]\nkind = \"boxrooms\"\ncount = 24\nwidth = 64\nheight = 48\n")).unwrap();
        p
    };
    let (a, b) = (cfg("a.toml", 1), cfg("b.toml", 2));
    let start = |c: &Path, out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_pcmf"))
            .args(["build", "--quiet", "--threads", "1", "--config"])
            .arg(c)
            .arg("--out")
            .arg(out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (ref_a, ref_b) = (tmp.path().join("ref-a"), tmp.path().join("ref-b"));
    for (c, out) in [(&a, &ref_a), (&b, &ref_b)] {
        assert!(start(c, out).wait().unwrap().success());
    }
    for trial in 0..4 {
        let out = tmp.path().join(format!("both-{trial}"));
        let (pa, pb) = (start(&a, &out), start(&b, &out));
        let (oa, ob) = (pa.wait_with_output().unwrap(), pb.wait_with_output().unwrap());
        // Exactly one builds; the other refuses with one line; the store is the winner's, whole.
        assert!(oa.status.success() != ob.status.success(), "trial {trial}: {} / {}", String::from_utf8_lossy(&oa.stderr), String::from_utf8_lossy(&ob.stderr));
        let (loser, winner_ref) = if oa.status.success() { (ob, &ref_a) } else { (oa, &ref_b) };
        let e = String::from_utf8_lossy(&loser.stderr);
        assert!(e.trim().lines().count() == 1 && (e.contains("different") || e.contains("not a store")), "trial {trial}: {e}");
        common::assert_same_files(winner_ref, &out);
    }
}

#[test]
fn bad_frames_are_skipped_and_counted_or_fail_the_build_with_strict() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("tk");
    let real = common::real().join("taskonomy");
    let info = real.join("point_202_view_5_domain_point_info.json");
    let depth = real.join("point_202_view_5_domain_depth_zbuffer.png");
    for p in ["point_1_view_0", "point_2_view_0", "point_3_view_0"] {
        common::copy(&info, &src.join(format!("{p}_domain_point_info.json")));
        common::copy(&depth, &src.join(format!("{p}_domain_depth_zbuffer.png")));
    }
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(src.join("point_2_view_0_domain_depth_zbuffer.png"), &bytes[..1000]).unwrap();
    std::fs::write(src.join("point_3_view_0_domain_point_info.json"), "{").unwrap();
    let mut cfg = BuildConfig::defaults();
    cfg.sources.push(SourceConfig::parse_cli(&format!("taskonomy:{}", src.display())).unwrap().into());
    let out = tmp.path().join("s");
    let s = build_to(&cfg, &out, 2, (0, 1));
    assert_eq!((s.frames_read, s.frames_skipped), (1, 2));
    assert_eq!(s.skip_reasons.len(), 2, "{:?}", s.skip_reasons);
    assert!(s.skip_reasons.keys().any(|r| r.starts_with("bad depth PNG")));
    assert!(s.skip_reasons.keys().any(|r| r.starts_with("bad JSON")));
    let r = StoreReader::open(&out).unwrap();
    assert!(r.sample(Task::Shift, 0).unwrap().is_some());
    assert!(r.sample(Task::Shift, 1).unwrap().is_none() && r.sample(Task::Focal, 2).unwrap().is_none());
    let errors: Vec<String> = r.read_all("/frames/error").unwrap();
    assert!(errors[1].starts_with("bad depth PNG") && errors[1].ends_with("point_2_view_0_domain_depth_zbuffer.png"), "{}", errors[1]);
    assert_eq!(r.read_all::<u8>("/frames/status").unwrap(), vec![1, 2, 2]);

    let mut o = BuildOptions::new(tmp.path().join("strict"));
    o.strict = true;
    let e = build(&cfg, &o).unwrap_err().to_string();
    assert!(e.starts_with("bad frame (--strict): bad depth PNG") || e.starts_with("bad frame (--strict): bad JSON"), "{e}");
}

#[test]
fn real_frames_store_compactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = BuildConfig::defaults();
    cfg.shift.samples_per_frame = 2;
    for s in ["taskonomy:", "kenburns:"] {
        let dir = if s.starts_with('t') { "taskonomy" } else { "kenburns" };
        cfg.sources.push(SourceConfig::parse_cli(&format!("{s}{}", common::real().join(dir).display())).unwrap().into());
    }
    let out = tmp.path().join("s");
    let s = build_to(&cfg, &out, 2, (0, 1));
    assert_eq!((s.frames_read, s.frames_skipped), (5, 0));
    let rep = inspect::report(&StoreReader::open(&out).unwrap()).unwrap();
    for t in &rep.tasks {
        // Target: at most 40 % of the raw float32 xyz size.
        assert!(t.fraction_of_raw_xyz < 0.4, "{}: {}", t.task, t.fraction_of_raw_xyz);
        assert!(t.points_min > 1000);
    }
    assert_eq!(rep.tasks[0].samples, 10);
    let text = rep.to_string();
    assert!(text.contains("[shift] 10 samples of 10 slots") && text.contains("% of raw float32 xyz"), "{text}");
}

#[test]
fn python_reader_reads_what_the_factory_wrote() {
    let python = common::python();
    let cfg = common::boxroom_config(10, 4);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s.zarr");
    build_to(&cfg, &out, 2, (0, 1));
    let r = StoreReader::open(&out).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/read_store.py");
    for (task, i) in [(Task::Shift, 0u64), (Task::Focal, 9)] {
        let o = Command::new(&python).arg(&script).arg(&out).args(["--task", task.name(), "--sample", &i.to_string()]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let s = r.sample(task, i).unwrap().unwrap();
        assert_eq!(v["count"], s.xyz[0].len());
        assert_eq!(v["target"].as_f64().unwrap() as f32, s.target);
        assert_eq!(v["frame_id"], format!("room-{i:06}"));
        assert_eq!(v["shard_done"], true);
        assert_eq!(v["window"], serde_json::json!([0, 0, 64, 48]));
        let n = s.xyz[0].len();
        for a in 0..3 {
            let sum: f64 = s.xyz[a].iter().map(|&x| x as f64).sum();
            assert!((v["xyz_sum"][a].as_f64().unwrap() - sum).abs() < 1e-6 * sum.abs().max(1.0));
            assert_eq!(v["xyz_first"][a].as_f64().unwrap() as f32, s.xyz[a][0]);
            assert_eq!(v["xyz_last"][a].as_f64().unwrap() as f32, s.xyz[a][n - 1]);
        }
    }
}

#[test]
fn selection_mix_and_held_out_split_reach_the_store() {
    let tmp = tempfile::tempdir().unwrap();
    let list = tmp.path().join("keep.txt");
    std::fs::write(&list, (0..30).map(|i| format!("room-{i:06}\n")).collect::<String>()).unwrap();
    let cfg = BuildConfig::from_toml(
        &format!(
            "frames_per_shard = 8\nmix_frames = 20\nmax_voxels = 2000\n[split]\nheld_out_fraction = 0.3\n\
             [[sources]]\nkind = \"boxrooms\"\nname = \"a\"\ncount = 100\nwidth = 48\nheight = 32\nstep = 2\nlist = {:?}\nweight = 3.0\n\
             [[sources]]\nkind = \"boxrooms\"\nname = \"b\"\nseed = 9\ncount = 3\nwidth = 48\nheight = 32\nweight = 1.0\n",
            list.display().to_string()
        ),
        "t",
    )
    .unwrap();
    let out = tmp.path().join("s");
    let s = build_to(&cfg, &out, 2, (0, 1));
    assert_eq!(s.frames_read, 20, "{s}");
    let r = StoreReader::open(&out).unwrap();
    let ids: Vec<String> = r.read_all("/frames/id").unwrap();
    let src: Vec<u16> = r.read_all("/frames/source").unwrap();
    // Source a: ids 0..30 from the list, every second one (15 left), all 15 used.
    let a: Vec<&String> = ids.iter().zip(&src).filter(|(_, &s)| s == 0).map(|(i, _)| i).collect();
    assert_eq!(a.len(), 15);
    assert!(a.iter().all(|id| id[5..].parse::<u32>().unwrap() % 2 == 0 && id[5..].parse::<u32>().unwrap() < 30));
    // Source b: 3 frames repeated to its share of 5, repeats with their own ids.
    let b: Vec<&String> = ids.iter().zip(&src).filter(|(_, &s)| s == 1).map(|(i, _)| i).collect();
    assert_eq!(b.len(), 5);
    assert!(b.iter().any(|id| id.contains("#r1")));
    // The split follows the scene rule and is recorded per frame.
    let split: Vec<u8> = r.read_all("/frames/split").unwrap();
    for (i, id) in ids.iter().enumerate() {
        let name = if src[i] == 0 { "a" } else { "b" };
        assert_eq!(split[i] == 1, pcm_factory::factory::select::is_held_out(0, name, id, 0.3), "{id}");
    }
    assert_eq!(r.attributes()["n_frames_held_out"], split.iter().filter(|&&x| x == 1).count());
}

#[test]
fn a_sensor_model_reaches_the_store_and_what_evaluation_reads() {
    // Box rooms (perfect depth) seen through a Kinect v1 model: holes, recorded in the
    // store's config, reproducible, and the same frames come back to `pcmf eval --store`.
    let tmp = tempfile::tempdir().unwrap();
    let clean = common::boxroom_config(12, 4);
    let mut kinect = clean.clone();
    kinect.sources[0].sensor = pcm_factory::sources::sensor::SensorSpec::parse("kinect-v1".into()).unwrap();
    kinect.split.held_out_fraction = 0.5;
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    build_to(&clean, &a, 2, (0, 1));
    build_to(&kinect, &b, 2, (0, 1));
    build_to(&kinect, &c, 1, (0, 1));
    common::assert_same_files(&b, &c);
    let (ra, rb) = (StoreReader::open(&a).unwrap(), StoreReader::open(&b).unwrap());
    assert!(ra.attributes()["sources"][0]["config"].get("sensor").is_none());
    let recorded = &rb.attributes()["sources"][0]["config"]["sensor"];
    assert_eq!((recorded["preset"].as_str(), recorded["projector_baseline_m"].as_f64().map(|b| b as f32)), (Some("kinect-v1"), Some(0.075)));
    let (va, vb): (Vec<u32>, Vec<u32>) = (ra.read_all("/frames/valid_pixels").unwrap(), rb.read_all("/frames/valid_pixels").unwrap());
    assert!(va.iter().zip(&vb).all(|(x, y)| y < x), "{va:?} {vb:?}");
    // Evaluation re-reads the held-out frames through the recorded sensor.
    let cfg = pcm_factory::factory::store_build_config(&b).unwrap();
    assert_eq!(cfg.sources[0].sensor, kinect.sources[0].sensor);
    let split: Vec<u8> = rb.read_all("/frames/split").unwrap();
    let held: Vec<u32> = vb.iter().zip(&split).filter(|(_, &s)| s == 1).map(|(&v, _)| v).collect();
    let readers = pcm_factory::factory::frame_readers(&cfg, true, None).unwrap();
    let seen: Vec<u32> = readers.iter().map(|r| r().unwrap().valid.iter().filter(|&&v| v).count() as u32).collect();
    assert_eq!(seen, held);
    // A config file names the sensor by preset, with changes in a table.
    let toml = "[[sources]]\nkind = \"boxrooms\"\ncount = 4\nsensor = { preset = \"lidar\", scan_lines = 16 }\n";
    let parsed = BuildConfig::from_toml(toml, "s.toml").unwrap();
    assert_eq!((parsed.sources[0].sensor.0.preset.as_str(), parsed.sources[0].sensor.0.scan_lines), ("lidar", 16));
    let e = BuildConfig::from_toml(&toml.replace("lidar", "sonar"), "s.toml").unwrap_err().to_string();
    assert!(e.contains("unknown sensor preset 'sonar'") && e.ends_with("s.toml"), "{e}");
}

#[test]
fn build_errors_can_be_told_apart_by_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = common::boxroom_config(4, 2);
    let mut o = BuildOptions::new(tmp.path().join("a"));
    o.part = (3, 2);
    assert!(matches!(build(&cfg, &o), Err(pcm_factory::factory::BuildError::Part { part: 3, parts: 2 })));
    cfg.sources.clear();
    let e = build(&cfg, &BuildOptions::new(tmp.path().join("b"))).unwrap_err();
    assert!(matches!(e, pcm_factory::factory::BuildError::NoSources), "{e}");
    assert!(e.to_string().starts_with("no sources"), "{e}");
    // Nothing was written for either.
    assert!(!tmp.path().join("a").exists() && !tmp.path().join("b").exists());
}
