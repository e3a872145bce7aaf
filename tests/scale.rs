//! Scaling out: the PyTorch dataset against the Rust loader, concurrent `--part` processes
//! on one folder (killed and restarted), and PyTorch DDP training whose checkpoint `pcmf`
//! loads.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use std::time::{Duration, Instant};

#[cfg(feature = "train")]
use pcm_factory::sample::{Task, TaskConfig};
#[cfg(feature = "train")]
use pcm_factory::store::loader::{epoch_batches, make_batch, Augment, PointDraw};
#[cfg(feature = "train")]
use pcm_factory::store::StoreReader;

#[cfg(feature = "train")]
fn tool(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools").join(name)
}

/// The batches `tools/store_dataset.py` writes: (epoch, ids, targets, xyz) per batch.
#[cfg(feature = "train")]
fn python_batches(store: &Path, out: &Path, args: &[&str], points: usize) -> Vec<(u64, Vec<u64>, Vec<f32>, Vec<f32>)> {
    let o = Command::new(common::python()).arg(tool("store_dataset.py")).arg(store).arg(out).args(args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let record: Vec<serde_json::Value> = serde_json::from_slice(&std::fs::read(out.join("batches.json")).unwrap()).unwrap();
    let raw = std::fs::read(out.join("xyz.f32")).unwrap();
    let mut floats = raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    record
        .iter()
        .map(|r| {
            let ids: Vec<u64> = r["ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
            let target: Vec<f32> = r["target"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
            let xyz: Vec<f32> = floats.by_ref().take(ids.len() * 3 * points).collect();
            (r["epoch"].as_u64().unwrap(), ids, target, xyz)
        })
        .collect()
}

#[cfg(feature = "train")]
#[test]
fn the_pytorch_dataset_draws_the_rust_loaders_batches_bit_for_bit() {
    let store = common::store();
    let r = StoreReader::open(&store).unwrap();
    let focal_cfg: TaskConfig = serde_json::from_value(r.attributes()["config"]["focal"].clone()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (batch, seed, epochs) = (4usize, 3u64, 2u64);
    for (task, extra) in [(Task::Shift, vec!["--roll-deg", "15", "--mirror"]), (Task::Focal, vec!["--roll-deg", "10", "--mirror", "--focal-redraw"])] {
        let samples = r.task_samples(task).unwrap();
        let train = samples.ids(false);
        // Points per draw: some samples have more (a subset is drawn), some fewer (every point
        // plus repeats): both branches of the draw are compared.
        let mut counts: Vec<u32> = train.iter().map(|&i| samples.count[i as usize]).collect();
        counts.sort();
        let points = counts[counts.len() / 8] as usize;
        assert!(counts[0] < points as u32 && *counts.last().unwrap() > points as u32, "{counts:?}");
        let augment =
            Augment { roll_deg: if task == Task::Shift { 15.0 } else { 10.0 }, mirror: true, focal_redraw: (task == Task::Focal).then_some(focal_cfg) };
        let rust: Vec<(u64, Vec<u64>, Vec<f32>, Vec<f32>)> = (0..epochs)
            .flat_map(|e| epoch_batches(&train, batch, seed, e, true, true).into_iter().enumerate().map(move |(i, ids)| (e, i, ids)).collect::<Vec<_>>())
            .map(|(e, i, ids)| {
                let b = make_batch(&samples, &ids, i, PointDraw::points(points), seed, e, &augment).unwrap();
                (e, ids, b.target, b.xyz)
            })
            .collect();
        let common_args = |world: usize, rank: usize, workers: usize| -> Vec<String> {
            let mut a: Vec<String> = ["--task", task.name(), "--points", &points.to_string(), "--batch-size", &batch.to_string(), "--seed", &seed.to_string()]
                .iter()
                .map(|s| s.to_string())
                .collect();
            a.extend(
                ["--epochs", &epochs.to_string(), "--world-size", &world.to_string(), "--rank", &rank.to_string(), "--workers", &workers.to_string()]
                    .map(String::from),
            );
            a.extend(extra.iter().map(|s| s.to_string()));
            a
        };
        // One process with two DataLoader workers: the Rust loader's batches, bit for bit.
        let args = common_args(1, 0, 2);
        let py = python_batches(&store, &tmp.path().join(format!("{}-1", task.name())), &args.iter().map(String::as_str).collect::<Vec<_>>(), points);
        assert_eq!(py.len(), rust.len(), "{}: batch count", task.name());
        for (k, (p, q)) in py.iter().zip(&rust).enumerate() {
            assert_eq!((p.0, &p.1), (q.0, &q.1), "{} batch {k}: epoch and ids", task.name());
            assert_eq!(p.2, q.2, "{} batch {k}: targets", task.name());
            assert!(p.3 == q.3, "{} batch {k}: points differ", task.name());
        }
        // Two ranks: each holds half of every batch; rank 0's half then rank 1's is the batch.
        let halves: Vec<_> = (0..2)
            .map(|rank| {
                let args = common_args(2, rank, 0);
                python_batches(&store, &tmp.path().join(format!("{}-2-{rank}", task.name())), &args.iter().map(String::as_str).collect::<Vec<_>>(), points)
            })
            .collect();
        assert_eq!(halves[0].len(), rust.len());
        for (k, q) in rust.iter().enumerate() {
            let (a, b) = (&halves[0][k], &halves[1][k]);
            assert_eq!((a.1.len(), b.1.len()), (batch / 2, batch / 2));
            assert_eq!([a.1.clone(), b.1.clone()].concat(), q.1, "{} batch {k}: ranks' ids", task.name());
            assert!([a.3.clone(), b.3.clone()].concat() == q.3, "{} batch {k}: ranks' points", task.name());
        }
    }
}

/// `pcmf build --part I/N` on a config of 240 box rooms, 4 frames per shard (60 shards).
fn part_build(cfg: &Path, out: &Path, part: Option<(u64, u64)>) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pcmf"));
    c.args(["build", "--quiet", "--threads", "1", "--config"]).arg(cfg).arg("--out").arg(out);
    if let Some((i, n)) = part {
        c.arg("--part").arg(format!("{i}/{n}"));
    }
    c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped());
    c
}

fn parts_config(dir: &Path) -> PathBuf {
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "frames_per_shard = 4\n[[sources]]\nkind = \"boxrooms\"\ncount = 240\nwidth = 128\nheight = 96\n").unwrap();
    cfg
}

fn done_shards(store: &Path) -> Vec<u64> {
    std::fs::read_dir(store.join("shards/done/c"))
        .map(|d| d.filter_map(Result::ok).filter_map(|e| e.file_name().to_string_lossy().parse().ok()).collect())
        .unwrap_or_default()
}

#[test]
fn four_parts_built_at_once_one_killed_and_restarted_make_the_single_process_store() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = parts_config(tmp.path());
    let reference = tmp.path().join("ref");
    assert!(part_build(&cfg, &reference, None).status().unwrap().success());
    let out = tmp.path().join("parts");
    let mut children: Vec<_> = (0..4).map(|i| part_build(&cfg, &out, Some((i, 4))).spawn().unwrap()).collect();
    // Part 2 is killed (SIGKILL) once it has finished two shards and before it finishes all 15.
    let t0 = Instant::now();
    while done_shards(&out).iter().filter(|&&g| g % 4 == 2).count() < 2 {
        assert!(t0.elapsed() < Duration::from_secs(120), "part 2 made no progress");
        assert!(children[2].try_wait().unwrap().is_none(), "part 2 finished before it could be killed; make the build bigger");
        std::thread::sleep(Duration::from_millis(2));
    }
    children[2].kill().unwrap();
    children[2].wait().unwrap();
    let killed_with = done_shards(&out).iter().filter(|&&g| g % 4 == 2).count();
    for (i, c) in children.into_iter().enumerate().filter(|(i, _)| *i != 2) {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "part {i}: {}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(killed_with < 15 && done_shards(&out).len() < 60, "part 2 was killed after it finished");
    // Restarted, it does the rest: the store is the single-process build's, byte for byte.
    let o = part_build(&cfg, &out, Some((2, 4))).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    common::assert_same_files(&reference, &out);
}

#[test]
fn the_same_part_given_to_two_processes_at_once_one_refuses_and_nothing_is_corrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = parts_config(tmp.path());
    let reference = tmp.path().join("ref");
    assert!(part_build(&cfg, &reference, None).status().unwrap().success());
    let rest = |out: &Path| {
        for i in [0, 2, 3] {
            assert!(part_build(&cfg, out, Some((i, 4))).status().unwrap().success());
        }
    };
    // While another process holds part 1 (here this test, holding its lock), a process given
    // part 1 refuses with one line naming the lock, and writes nothing.
    let out = tmp.path().join("held");
    assert!(part_build(&cfg, &out, Some((0, 4))).status().unwrap().success());
    let before = common::files(&out);
    let lock = pcm_factory::store::PartLock::acquire(&out, 1, 4).unwrap();
    let o = part_build(&cfg, &out, Some((1, 4))).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.trim().lines().count() == 1, "{e}");
    assert!(e.contains("part 1/4 is being built by another process") && e.contains(".pcmf-part-1-of-4"), "{e}");
    let mut after = common::files(&out);
    after.retain(|k, _| !k.starts_with(".pcmf-part-"));
    assert!(after == before, "the refused process wrote nothing");
    drop(lock);
    assert!(part_build(&cfg, &out, Some((1, 4))).status().unwrap().success(), "the lock is gone with its holder");
    rest(&out);
    common::assert_same_files(&reference, &out);
    // Two processes started together with the same part: one refuses unless the other was
    // already done when it looked (then it finds the part done); either way the store is whole.
    for trial in 0..3 {
        let out = tmp.path().join(format!("twice-{trial}"));
        let (a, b) = (part_build(&cfg, &out, Some((1, 4))).spawn().unwrap(), part_build(&cfg, &out, Some((1, 4))).spawn().unwrap());
        for o in [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()] {
            let e = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success() || e.contains("part 1/4 is being built by another process"), "trial {trial}: {e}");
        }
        rest(&out);
        common::assert_same_files(&reference, &out);
    }
}

/// `tools/train_ddp.py` on `processes` processes (torchrun, gloo) with the small test network.
#[cfg(feature = "train")]
fn train_ddp(store: &Path, task: &str, out: &Path, processes: usize, extra: &[&str]) -> Vec<serde_json::Value> {
    let cfg = out.with_extension("toml");
    std::fs::write(&cfg, common::SMALL).unwrap();
    let mut c = Command::new(common::python());
    if processes > 1 {
        c.args(["-m", "torch.distributed.run", "--standalone", "--nproc-per-node", &processes.to_string()]);
    }
    c.arg(tool("train_ddp.py"))
        .arg("--store")
        .arg(store)
        .args(["--task", task, "--workers", "0", "--threads", "1", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(out)
        .args(extra);
    let o = c.env("PCMF_BIN", env!("CARGO_BIN_EXE_pcmf")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(out.join("metrics.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[cfg(feature = "train")]
fn weights(run: &Path) -> std::collections::BTreeMap<String, Vec<f32>> {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("best.json")).unwrap()).unwrap();
    let t = tch::Tensor::read_safetensors(run.join(meta["weights"].as_str().unwrap())).unwrap();
    t.into_iter().map(|(k, v)| (k, Vec::<f32>::try_from(v.flatten(0, -1)).unwrap())).collect()
}

#[cfg(feature = "train")]
#[test]
fn ddp_training_keeps_ranks_identical_matches_one_process_and_its_checkpoint_loads_into_pcmf() {
    let store = common::store();
    let tmp = tempfile::tempdir().unwrap();
    // Two processes, two epochs: every rank holds rank 0's weights after every step.
    let two = tmp.path().join("two");
    let metrics = train_ddp(&store, "shift", &two, 2, &["--check-sync"]);
    assert_eq!(metrics.len(), 2);
    for m in &metrics {
        assert_eq!((m["processes"].as_u64(), m["max_rank_weight_diff"].as_f64()), (Some(2), Some(0.0)), "{m}");
        assert!(m["val_l1"].as_f64().unwrap().is_finite());
    }
    // The checkpoint loads into pcmf: its held-out error through the Rust network and loader
    // is the one the Python run measured (the same draws; float differences only).
    let v = pcm_factory::train::validate(&two, &store, 1, None, common::device()).unwrap();
    let py = metrics[1]["val_l1"].as_f64().unwrap();
    assert!((v.l1 - py).abs() < 1e-4, "pcmf validate {} vs the Python run's {py}", v.l1);
    // Five SGD steps on 2 processes are five steps on 1 process with the same global batch
    // (batch norm synchronised): in float64 they agree to rounding (float32 differs by
    // rounding amplified through max pooling's choices, docs/scaling.md).
    let (one, two_procs) = (tmp.path().join("f64-1"), tmp.path().join("f64-2"));
    train_ddp(&store, "shift", &one, 1, &["--stop-after-steps", "5", "--dtype", "float64"]);
    train_ddp(&store, "shift", &two_procs, 2, &["--stop-after-steps", "5", "--dtype", "float64"]);
    let (w1, w2) = (weights(&one), weights(&two_procs));
    assert_eq!(w1.keys().collect::<Vec<_>>(), w2.keys().collect::<Vec<_>>());
    let diff = w1.iter().flat_map(|(k, a)| a.iter().zip(&w2[k]).map(|(x, y)| (x - y).abs())).fold(0f32, f32::max);
    assert!(diff < 1e-6, "five steps: max |weight difference| {diff}");
    // A focal network trained the same way: both load into pcmf eval through its CLI.
    let focal = tmp.path().join("focal");
    train_ddp(&store, "focal", &focal, 1, &["--stop-after-steps", "2"]);
    let o = Command::new(env!("CARGO_BIN_EXE_pcmf"))
        .args(["eval", "--quiet", "--max-frames", "2", "--store"])
        .arg(&store)
        .arg("--shift-model")
        .arg(&two)
        .arg("--focal-model")
        .arg(&focal)
        .arg("--out")
        .arg(tmp.path().join("eval"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("eval/report.json")).unwrap()).unwrap();
    assert_eq!((report["frames"].as_u64(), report["per_frame"].as_array().map(Vec::len)), (Some(2), Some(2)), "{report}");
}

#[test]
fn the_cluster_scripts_build_the_single_process_store() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, "frames_per_shard = 2\n[[sources]]\nkind = \"boxrooms\"\ncount = 24\nwidth = 48\nheight = 36\n").unwrap();
    let reference = tmp.path().join("ref");
    assert!(part_build(&cfg, &reference, None).status().unwrap().success());
    let script = |name: &str| Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/cluster").join(name);
    // 4 parts, 2 at a time (GNU parallel when installed, else the shell loop).
    let out = tmp.path().join("parallel");
    let o = Command::new("bash")
        .arg(script("parallel-build.sh"))
        .arg(&cfg)
        .arg(&out)
        .args(["4", "2", "1"])
        .env("PCMF_BIN", env!("CARGO_BIN_EXE_pcmf"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("frames: 24 (24 ok, 0 skipped, 0 not built yet)"), "the last part prints the store counts");
    common::assert_same_files(&reference, &out);
    // The Slurm array job's 3 tasks, as Slurm would start them (here one after another).
    let out = tmp.path().join("slurm");
    for task in ["2", "0", "1"] {
        let o = Command::new("bash")
            .arg(script("slurm-build.sh"))
            .arg(&cfg)
            .arg(&out)
            .env("PCMF_BIN", env!("CARGO_BIN_EXE_pcmf"))
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap();
        assert!(o.status.success(), "task {task}: {}", String::from_utf8_lossy(&o.stderr));
    }
    common::assert_same_files(&reference, &out);
}

/// The Python tools are a package: built from `tools/pyproject.toml` (copied away, so the
/// checkout gets no build folders) and imported from elsewhere with no path edits.
#[test]
fn the_python_tools_install_as_a_package_and_import_without_path_edits() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools");
    std::fs::create_dir_all(src.join("pcmf_tools")).unwrap();
    std::fs::copy(root.join("pyproject.toml"), src.join("pyproject.toml")).unwrap();
    for e in std::fs::read_dir(root.join("pcmf_tools")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "py") {
            std::fs::copy(&p, src.join("pcmf_tools").join(p.file_name().unwrap())).unwrap();
        }
    }
    let target = tmp.path().join("site");
    let o = std::process::Command::new(common::python())
        .args(["-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--disable-pip-version-check", "--target"])
        .arg(&target)
        .arg(&src)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // From a folder outside the checkout: only the installed package can be found.
    let o = std::process::Command::new(common::python())
        .current_dir(tmp.path())
        .env("PYTHONPATH", &target)
        .args(["-c", "import pcmf_tools.train_ddp as t, pcmf_tools.store_dataset as d; print(t.__file__); print(d.open_store.__module__)"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.lines().next().unwrap().starts_with(&target.display().to_string()), "{out}");
    assert_eq!(out.lines().nth(1), Some("pcmf_tools.read_store"));
}
