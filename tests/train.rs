//! The trainer: gradients, overfitting, checkpoints, determinism, resume, bad input, and the
//! Python module giving the same predictions.
#![cfg(feature = "train")]

mod common;

use std::path::Path;

use pcm_factory::factory::{build, BuildOptions};
use pcm_factory::model::Pvcnn;
use pcm_factory::sample::Task;
use pcm_factory::store::loader::{make_batch, Augment, PointDraw};
use pcm_factory::train::checkpoint::{self, CheckpointError, CheckpointMeta};
use pcm_factory::train::sgd::Sgd;
use pcm_factory::train::{batch_tensors, open_task, predict, read_metrics, train, validate, TrainConfig, TrainError, TrainOptions};
use tch::{nn, Kind, Tensor};

use common::{small, store};

fn opts(task: Task, out: &Path, cfg: TrainConfig) -> TrainOptions {
    TrainOptions { task, store: store(), config: cfg, out: out.to_path_buf(), resume: false, device: common::device(), quiet: true }
}

#[test]
fn gradients_reach_every_parameter() {
    for task in [Task::Shift, Task::Focal] {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(common::device());
        let mut cfg = small().model;
        cfg.squeeze_excitation = true;
        let model = Pvcnn::new(&vs.root(), task, &cfg).unwrap();
        let xyz = Tensor::rand([4, 3, 200], (Kind::Float, common::device())) + 0.5;
        let loss = (model.forward_t(&xyz, true) - 0.3).abs().mean(Kind::Float);
        loss.backward();
        let vars = vs.trainable_variables();
        assert!(vars.len() > 20);
        for (name, t) in vs.variables() {
            if !t.requires_grad() {
                continue;
            }
            let g = t.grad();
            assert!(g.defined(), "{task:?}: no gradient for {name}");
            assert!(g.abs().sum(Kind::Float).double_value(&[]) > 0.0, "{task:?}: zero gradient for {name}");
        }
    }
}

#[test]
fn a_small_network_overfits_32_samples() {
    let (samples, train_ids, _, _) = open_task(&store(), Task::Shift).unwrap();
    let ids = &train_ids[..32];
    // The same points every step: only the network can lower the loss.
    let batch = make_batch(&samples, ids, 0, PointDraw::points(256), 0, 0, &Augment::NONE).unwrap();
    let (xyz, target, _) = batch_tensors(&batch, common::device());
    let mean = target.mean(Kind::Float);
    let baseline = (&target - &mean).abs().mean(Kind::Float).double_value(&[]);
    tch::manual_seed(0);
    let vs = nn::VarStore::new(common::device());
    let model = Pvcnn::new(&vs.root(), Task::Shift, &small().model).unwrap();
    let mut sgd = Sgd::new(&vs, 0.9, 0.0);
    // L1 gradients do not shrink near the optimum: decay the rate to settle.
    for i in 0..200 {
        let loss = (model.forward_t(&xyz, true) - &target).abs().mean(Kind::Float);
        sgd.zero_grad();
        loss.backward();
        sgd.step(0.02 * (1.0 - i as f64 / 200.0));
    }
    let fit = {
        let _g = tch::no_grad_guard();
        (model.forward_t(&xyz, false) - &target).abs().mean(Kind::Float).double_value(&[])
    };
    eprintln!("overfit: L1 {fit:.4}, mean predictor {baseline:.4}");
    assert!(fit < 0.1 * baseline, "after 200 steps: L1 {fit:.4} vs mean predictor {baseline:.4}");
}

#[test]
fn checkpoints_reload_to_the_same_predictions_and_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let summary = train(&opts(Task::Focal, &run, small())).unwrap();
    assert_eq!(summary.metrics.len(), 2);
    assert!(run.join("curves.png").is_file() && run.join("metrics.jsonl").is_file());
    let loaded = checkpoint::load(&run, common::device()).unwrap();
    assert_eq!(loaded.meta.metrics, summary.best);
    assert_eq!(loaded.meta.task, pcm_factory::sample::Task::Focal);
    // Recomputing the held-out error with the reloaded network gives the recorded figure.
    let (samples, _, val, _) = open_task(&store(), Task::Focal).unwrap();
    let pred = predict(&loaded.model, &samples, &val, 256, 8, 0, 1, common::device()).unwrap();
    let l1_of = |pred: &[f32]| pred.iter().zip(&val).map(|(p, &i)| (*p as f64 - samples.target[i as usize] as f64).abs()).sum::<f64>() / val.len() as f64;
    let l1 = l1_of(&pred);
    assert!((l1 - summary.best.val_l1).abs() < 1e-6, "{l1} vs {}", summary.best.val_l1);
    // `pcmf validate` with one view is the trainer's own validation figure.
    let v = validate(&run, &store(), 1, None, common::device()).unwrap();
    assert!((v.l1 - summary.best.val_l1).abs() < 1e-6 && (v.ratio - summary.best.val_ratio).abs() < 1e-6, "{v:?}");
    // Two views: the mean of that draw and a second, mirrored one, so the prediction moves
    // by half the second view's difference, and differs from one view.
    let two = predict(&loaded.model, &samples, &val, 256, 8, 0, 2, common::device()).unwrap();
    assert_ne!(two, pred);
    let second: Vec<f32> = two.iter().zip(&pred).map(|(t, p)| 2.0 * t - p).collect();
    assert!(second.iter().all(|x| x.is_finite()));
    assert!((validate(&run, &store(), 2, None, common::device()).unwrap().l1 - l1_of(&two)).abs() < 1e-6);
    // The JSON carries the model, the training config and the store's build config.
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("best.json")).unwrap()).unwrap();
    assert_eq!(meta["train"]["data"]["points"], 256);
    assert_eq!(meta["store"]["build_config"]["split"]["held_out_fraction"], 0.25);
    assert!(meta["parameters"].as_i64().unwrap() > 10_000);

    // A checkpoint of another architecture is refused with a clear error.
    let mut other = small().model;
    other.head = vec![16];
    let mut vs = nn::VarStore::new(common::device());
    Pvcnn::new(&vs.root(), Task::Focal, &other).unwrap();
    let err = checkpoint::load_weights(&mut vs, &run.join("best.safetensors")).unwrap_err();
    assert!(matches!(err, TrainError::Checkpoint(CheckpointError::Architecture { .. })), "{err:?}");
    let e = err.to_string();
    assert!(e.contains("another architecture") && e.contains("best.safetensors"), "{e}");
    // And a shift checkpoint is not a focal one: the input width differs.
    let mut vs = nn::VarStore::new(common::device());
    Pvcnn::new(&vs.root(), Task::Shift, &small().model).unwrap();
    assert!(checkpoint::load_weights(&mut vs, &run.join("best.safetensors")).unwrap_err().to_string().contains("another architecture"));
}

fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = walkdir::WalkDir::new(dir)
        .into_iter()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().is_file() && e.path().extension().is_some_and(|x| x == "safetensors"))
        .map(|e| (e.path().strip_prefix(dir).unwrap().display().to_string(), std::fs::read(e.path()).unwrap()))
        .collect();
    v.sort();
    v
}

fn without_timing(m: &[pcm_factory::train::checkpoint::EpochMetrics]) -> Vec<(u64, f64, f64, f64)> {
    m.iter().map(|m| (m.epoch, m.train_loss, m.val_l1, m.lr)).collect()
}

#[test]
fn training_is_deterministic_and_resume_continues_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    train(&opts(Task::Shift, &a, small())).unwrap();
    train(&opts(Task::Shift, &b, small())).unwrap();
    assert_eq!(files_of(&a), files_of(&b), "same seed, same weights");
    assert_eq!(without_timing(&read_metrics(&a.join("metrics.jsonl")).unwrap()), without_timing(&read_metrics(&b.join("metrics.jsonl")).unwrap()));

    // Planned for two epochs, interrupted after one, resumed: the same weights, optimizer
    // state and metrics as the uninterrupted run.
    pcm_factory::train::train_until(&opts(Task::Shift, &c, small()), 1).unwrap();
    assert_eq!(CheckpointMeta::read(&c.join("last.json")).unwrap().metrics.epoch, 1);
    assert!(train(&opts(Task::Shift, &c, small())).unwrap_err().to_string().contains("--resume"));
    let resumed = TrainOptions { resume: true, ..opts(Task::Shift, &c, small()) };
    train(&resumed).unwrap();
    assert_eq!(files_of(&a), files_of(&c), "resumed run == uninterrupted run");
    assert_eq!(without_timing(&read_metrics(&a.join("metrics.jsonl")).unwrap()), without_timing(&read_metrics(&c.join("metrics.jsonl")).unwrap()));
    let last = CheckpointMeta::read(&c.join("last.json")).unwrap();
    assert_eq!(last.metrics.epoch, 2);
}

#[test]
fn moving_average_is_validated_saved_and_resumed_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let (plain, a, c) = (tmp.path().join("plain"), tmp.path().join("a"), tmp.path().join("c"));
    let mut cfg = small();
    cfg.optim.ema_decay = 0.9;
    train(&opts(Task::Focal, &plain, small())).unwrap();
    let summary = train(&opts(Task::Focal, &a, cfg.clone())).unwrap();
    // The average does not steer training: the raw SGD weights are the plain run's, bit for
    // bit, while the checkpoint's (averaged) weights and their held-out error differ.
    let ckpt = |run: &Path, f: &str| std::fs::read(run.join("checkpoints").join(f)).unwrap();
    assert_eq!(ckpt(&a, "epoch-0002.train.safetensors"), ckpt(&plain, "epoch-0002.safetensors"));
    assert_ne!(ckpt(&a, "epoch-0002.safetensors"), ckpt(&plain, "epoch-0002.safetensors"));
    let plain_metrics = read_metrics(&plain.join("metrics.jsonl")).unwrap();
    assert_eq!(summary.metrics.iter().map(|m| m.train_loss).collect::<Vec<_>>(), plain_metrics.iter().map(|m| m.train_loss).collect::<Vec<_>>());
    assert!(summary.metrics.iter().zip(&plain_metrics).all(|(e, p)| e.val_l1 != p.val_l1));
    // The recorded figure is the averaged network's: `pcmf validate` (which loads the
    // checkpoint's weights) recomputes it.
    let v = validate(&a, &store(), 1, None, common::device()).unwrap();
    assert!((v.l1 - summary.best.val_l1).abs() < 1e-6, "{v:?} vs {:?}", summary.best);
    let last = CheckpointMeta::read(&a.join("last.json")).unwrap();
    assert_eq!(last.training_weights.as_deref(), Some("epoch-0002.train.safetensors"));
    assert_eq!(CheckpointMeta::read(&a.join("best.json")).unwrap().training_weights, None);
    // Interrupted after one epoch and resumed: the raw weights, the average and the
    // optimizer state continue exactly.
    pcm_factory::train::train_until(&opts(Task::Focal, &c, cfg.clone()), 1).unwrap();
    train(&TrainOptions { resume: true, ..opts(Task::Focal, &c, cfg) }).unwrap();
    assert_eq!(files_of(&a), files_of(&c), "resumed run == uninterrupted run");
    assert_eq!(without_timing(&read_metrics(&a.join("metrics.jsonl")).unwrap()), without_timing(&read_metrics(&c.join("metrics.jsonl")).unwrap()));
}

#[test]
fn bad_inputs_give_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    // A focal-only store given to the shift trainer.
    let mut cfg = common::boxroom_config(12, 8);
    cfg.shift.enabled = false;
    cfg.split.held_out_fraction = 0.25;
    let focal_only = tmp.path().join("focal.zarr");
    build(&cfg, &BuildOptions::new(&focal_only)).unwrap();
    let o = TrainOptions { store: focal_only.clone(), ..opts(Task::Shift, &tmp.path().join("r1"), small()) };
    let e = train(&o).unwrap_err().to_string();
    assert!(e.contains("no shift samples") && e.contains("focal.zarr"), "{e}");

    // No held-out split.
    let no_split = tmp.path().join("nosplit.zarr");
    build(&common::boxroom_config(12, 8), &BuildOptions::new(&no_split)).unwrap();
    let o = TrainOptions { store: no_split, ..opts(Task::Shift, &tmp.path().join("r2"), small()) };
    let e = train(&o).unwrap_err().to_string();
    assert!(e.contains("no held-out shift samples") && e.contains("nosplit.zarr"), "{e}");

    // Focal re-drawing asked of the shift network.
    let mut c = small();
    c.data.augment_focal_redraw = true;
    let e = train(&opts(Task::Shift, &tmp.path().join("r4"), c)).unwrap_err().to_string();
    assert!(e.contains("augment_focal_redraw") && e.contains("focal network only"), "{e}");

    // A store of another format version.
    let zarr_json = focal_only.join("zarr.json");
    let text = std::fs::read_to_string(&zarr_json).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["attributes"]["format_version"] = 99.into();
    std::fs::write(&zarr_json, v.to_string()).unwrap();
    let o = TrainOptions { store: focal_only, ..opts(Task::Focal, &tmp.path().join("r3"), small()) };
    let e = train(&o).unwrap_err().to_string();
    assert!(e.contains("format version") && e.contains("focal.zarr"), "{e}");
}

#[test]
fn python_module_gives_the_same_predictions() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let mut cfg = small();
    cfg.optim.epochs = 1;
    cfg.model.squeeze_excitation = true;
    // Resolution 16 devoxelises by gather, 4 by the dense matrix: both paths, both languages.
    cfg.model.blocks = vec![[16, 1, 16], [32, 1, 4], [64, 1, 0]];
    train(&opts(Task::Focal, &run, cfg)).unwrap();
    let loaded = checkpoint::load(&run, common::device()).unwrap();
    let (samples, _, val, _) = open_task(&store(), Task::Focal).unwrap();
    let batch = make_batch(&samples, &val[..8.min(val.len())], 0, PointDraw::points(256), 5, 5, &Augment::NONE).unwrap();
    let (xyz, _, _) = batch_tensors(&batch, common::device());
    let pred = tch::no_grad(|| loaded.model.forward_t(&xyz, false));
    let file = tmp.path().join("batch.safetensors");
    Tensor::write_safetensors(&[("xyz", &xyz), ("pred", &pred)], &file).unwrap();
    let out = std::process::Command::new(common::python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/pvcnn.py"))
        .args(["check", run.join("best.json").to_str().unwrap(), file.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let diff: f64 = stdout.trim().strip_prefix("max_abs_diff ").unwrap().parse().unwrap();
    assert!(diff <= 1e-4, "Python vs Rust: {diff}");
    // Not trivially equal: predictions vary across the batch.
    let p = Vec::<f32>::try_from(pred).unwrap();
    assert!(p.iter().any(|&v| (v - p[0]).abs() > 1e-4));
}

#[test]
fn checkpoint_errors_can_be_told_apart_by_kind() {
    let tmp = tempfile::tempdir().unwrap();
    // Missing: nothing to read.
    let missing = tmp.path().join("missing.json");
    match checkpoint::load(&missing, tch::Device::Cpu).map(|_| ()).unwrap_err() {
        TrainError::Checkpoint(CheckpointError::Unreadable { what: "checkpoint", path, .. }) => assert_eq!(path, missing),
        e => panic!("{e:?}"),
    }
    // Not a checkpoint: JSON of something else.
    let other = tmp.path().join("other.json");
    std::fs::write(&other, "{\"hello\": 1}").unwrap();
    match checkpoint::load(&other, tch::Device::Cpu).map(|_| ()).unwrap_err() {
        TrainError::Checkpoint(CheckpointError::Format { path, .. }) => assert_eq!(path, other),
        e => panic!("{e:?}"),
    }
    // Another version: the version read and the file.
    let newer = tmp.path().join("newer.json");
    std::fs::write(&newer, format!("{{\"format\": \"{}\", \"format_version\": 7}}", checkpoint::FORMAT)).unwrap();
    let err = checkpoint::load(&newer, tch::Device::Cpu).map(|_| ()).unwrap_err();
    match &err {
        TrainError::Checkpoint(CheckpointError::Version { version: 7, path, .. }) => assert_eq!(path, &newer),
        e => panic!("{e:?}"),
    }
    let e = err.to_string();
    assert!(e.contains("v7") && e.contains(&format!("v{}", checkpoint::FORMAT_VERSION)) && e.ends_with("newer.json"), "{e}");
    // A device that names none.
    assert!(matches!(pcm_factory::train::parse_device("gpu"), Err(TrainError::Device(d)) if d == "gpu"));
    assert!(matches!(pcm_factory::train::parse_device("cuda:x"), Err(TrainError::Device(_))));
}

#[test]
fn each_focal_sample_knows_the_view_it_was_unprojected_with() {
    // The view's tan(vfov / 2) times a* is the frame's true one: (height / 2) / fy*.
    let (samples, train_ids, val_ids, _) = open_task(&store(), Task::Focal).unwrap();
    let reader = pcm_factory::store::StoreReader::open(&store()).unwrap();
    let (size, k): (Vec<u16>, Vec<f32>) = (reader.read_all("/frames/size").unwrap(), reader.read_all("/frames/intrinsics").unwrap());
    for &i in train_ids.iter().chain(&val_ids) {
        let (i, f) = (i as usize, samples.frame[i as usize] as usize);
        let truth = 0.5 * size[2 * f + 1] as f64 / k[4 * f + 1] as f64;
        let seen = samples.view[i] as f64 * samples.target[i] as f64;
        assert!((seen / truth - 1.0).abs() < 1e-5, "sample {i}: {seen} against {truth}");
    }
    // A batch carries each sample's view, and a true-FOV network's answer is exp(y) / view.
    let batch = make_batch(&samples, &val_ids[..4], 0, PointDraw::points(64), 0, 0, &Augment::NONE).unwrap();
    assert_eq!(batch.view, val_ids[..4].iter().map(|&i| samples.view[i as usize]).collect::<Vec<_>>());
    let (y, view) = (Tensor::from_slice(&[0.0f32, (0.5f32).ln()]), Tensor::from_slice(&[0.5f32, 0.4]));
    let a = Vec::<f32>::try_from(pcm_factory::model::focal_ratio(pcm_factory::model::FocalOutput::TrueFov, &y, &view)).unwrap();
    assert!((a[0] - 2.0).abs() < 1e-6 && (a[1] - 1.25).abs() < 1e-6, "{a:?}");
    assert_eq!(pcm_factory::model::focal_ratio_of(pcm_factory::model::FocalOutput::Ratio, 0.9, 0.4), 0.9);
}

#[test]
fn a_log_loss_needs_a_focal_output_that_cannot_be_negative() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small();
    cfg.optim.epochs = 1;
    cfg.optim.loss = pcm_factory::train::Loss::LogL1;
    for task in [Task::Shift, Task::Focal] {
        let e = train(&opts(task, &tmp.path().join(task.name()), cfg.clone())).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("log-l1") && e.contains(task.name()) && !e.contains('\n'), "{e}");
    }
    // With ln a as the output it trains, starts at the mean target and validates in L1 of a.
    cfg.model.focal_output = pcm_factory::model::FocalOutput::LogRatio;
    let run = tmp.path().join("log");
    train(&opts(Task::Focal, &run, cfg)).unwrap();
    let m = &read_metrics(&run.join("metrics.jsonl")).unwrap()[0];
    assert!(m.train_loss.is_finite() && m.val_l1.is_finite() && m.val_l1 < 1.0, "{m:?}");
    assert_eq!(checkpoint::load(&run, common::device()).unwrap().meta.train.optim.loss, pcm_factory::train::Loss::LogL1);
}

#[test]
fn balanced_fov_weights_train_the_focal_network_only_and_not_beside_the_focal_redraw() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small();
    cfg.optim.epochs = 1;
    cfg.data.balance_fov = true;
    let e = train(&opts(Task::Shift, &tmp.path().join("shift"), cfg.clone())).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("balance_fov") && e.contains("shift"), "{e}");
    let mut redraw = cfg.clone();
    redraw.data.augment_focal_redraw = true;
    let e = train(&opts(Task::Focal, &tmp.path().join("redraw"), redraw)).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("balance_fov") && e.contains("augment_focal_redraw"), "{e}");
    // Weighted, the step differs from the unweighted one; the held-out error is the plain L1.
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    train(&opts(Task::Focal, &a, cfg.clone())).unwrap();
    cfg.data.balance_fov = false;
    train(&opts(Task::Focal, &b, cfg)).unwrap();
    let (ma, mb) = (&read_metrics(&a.join("metrics.jsonl")).unwrap()[0], &read_metrics(&b.join("metrics.jsonl")).unwrap()[0]);
    assert!(ma.train_loss.is_finite() && ma.train_loss != mb.train_loss, "{ma:?} {mb:?}");
    assert_eq!(ma.val_baseline, mb.val_baseline);
}

#[test]
fn voxel_normals_are_those_of_the_stored_cloud_at_the_drawn_points_and_turn_with_the_roll() {
    use pcm_factory::geometry::normals::{voxel_normals, VoxelKeys};
    use pcm_factory::store::loader::draw_picks;
    use pcm_factory::util::seed::Stream;
    let (samples, train_ids, _, _) = open_task(&store(), Task::Focal).unwrap();
    let ids = &train_ids[..4];
    // (The test frames are 64 x 48: their clouds are sparse at the focal voxel size, so a wide ball.)
    let (n, draw) = (256usize, PointDraw { points: 256, normal_radius: 6 });
    let plain = make_batch(&samples, ids, 0, draw, 9, 2, &Augment::NONE).unwrap();
    assert_eq!((plain.xyz.len(), plain.normals.len()), (4 * 3 * n, 4 * 3 * n));
    assert!(make_batch(&samples, ids, 0, PointDraw::points(n), 9, 2, &Augment::NONE).unwrap().normals.is_empty());
    let mut unit = 0;
    for (k, &id) in ids.iter().enumerate() {
        // The same normals from the stored cloud at the points the draw picked.
        let cloud = samples.cloud(id).unwrap();
        let picks = draw_picks(cloud.len(), n, &Stream::new(9, &[b"points", &2u64.to_le_bytes(), &id.to_le_bytes()]));
        let mut want = vec![0f32; 3 * n];
        voxel_normals(&cloud, &VoxelKeys::new(&cloud), &picks, 6, &mut want);
        assert_eq!(&plain.normals[k * 3 * n..(k + 1) * 3 * n], &want[..], "sample {id}");
        for j in 0..n {
            let g: Vec<f32> = (0..3).map(|a| want[a * n + j]).collect();
            let p: Vec<f32> = (0..3).map(|a| plain.xyz[k * 3 * n + a * n + j]).collect();
            let len = g.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!(len == 0.0 || (len - 1.0).abs() < 1e-5, "{g:?}");
            assert!(g.iter().zip(&p).map(|(a, b)| a * b).sum::<f32>() <= 1e-6, "faces the camera: {g:?} at {p:?}");
            unit += (len > 0.0) as usize;
        }
    }
    assert!(unit > 4 * n / 4, "many drawn points lie on a surface: {unit} of {}", 4 * n);
    // A roll and mirror turn the normals as they turn the points: z and the angle to the
    // point stay, and the batch's tensors carry them as rows 3-5.
    let rolled = make_batch(&samples, ids, 0, draw, 9, 2, &Augment { roll_deg: 40.0, mirror: true, focal_redraw: None }).unwrap();
    for k in 0..4 {
        for j in 0..n {
            let at = |b: &Vec<f32>, a: usize| b[k * 3 * n + a * n + j];
            assert!((at(&rolled.normals, 2) - at(&plain.normals, 2)).abs() < 1e-6);
            let dot = |b: &pcm_factory::store::loader::Batch| (0..3).map(|a| at(&b.normals, a) * at(&b.xyz, a)).sum::<f32>();
            assert!((dot(&rolled) - dot(&plain)).abs() < 1e-4);
        }
    }
    assert_ne!(rolled.normals, plain.normals);
    let (input, _, _) = batch_tensors(&rolled, common::device());
    assert_eq!(input.size(), [4, 6, n as i64]);
    let row3: Vec<f32> = Vec::try_from(input.get(1).get(3).to_device(tch::Device::Cpu)).unwrap();
    assert_eq!(&row3[..], &rolled.normals[3 * n..4 * n]);
}

#[test]
fn voxel_normals_refuse_the_focal_redraw_and_the_other_normals() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small();
    cfg.model.voxel_normals = 3;
    cfg.data.augment_focal_redraw = true;
    let e = train(&opts(Task::Focal, &tmp.path().join("a"), cfg.clone())).unwrap_err().to_string();
    assert!(e.contains("augment_focal_redraw") && e.contains("voxel_normals"), "{e}");
    cfg.data.augment_focal_redraw = false;
    cfg.model.normals = 8;
    let e = train(&opts(Task::Focal, &tmp.path().join("b"), cfg)).unwrap_err().to_string();
    assert!(e.contains("use one"), "{e}");
}
