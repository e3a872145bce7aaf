#![cfg(feature = "train")]
//! Scaling out: the PyTorch dataset against the Rust loader, concurrent `--part` processes
//! on one folder (killed and restarted), and PyTorch DDP training whose checkpoint `pcmf`
//! loads.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use pcm_factory::loader::{epoch_batches, make_batch, Augment};
use pcm_factory::sample::{Task, TaskConfig};
use pcm_factory::store::StoreReader;

fn tool(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools").join(name)
}

/// The batches `tools/store_dataset.py` writes: (epoch, ids, targets, xyz) per batch.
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
        let augment = Augment { roll_deg: if task == Task::Shift { 15.0 } else { 10.0 }, mirror: true, focal_redraw: (task == Task::Focal).then_some(focal_cfg) };
        let rust: Vec<(u64, Vec<u64>, Vec<f32>, Vec<f32>)> = (0..epochs)
            .flat_map(|e| {
                epoch_batches(&train, batch, seed, e, true, true).into_iter().enumerate().map(move |(i, ids)| (e, i, ids)).collect::<Vec<_>>()
            })
            .map(|(e, i, ids)| {
                let b = make_batch(&samples, &ids, i, points, seed, e, &augment).unwrap();
                (e, ids, b.target, b.xyz)
            })
            .collect();
        let common_args = |world: usize, rank: usize, workers: usize| -> Vec<String> {
            let mut a: Vec<String> = ["--task", task.name(), "--points", &points.to_string(), "--batch-size", &batch.to_string(), "--seed", &seed.to_string()]
                .iter()
                .map(|s| s.to_string())
                .collect();
            a.extend(["--epochs", &epochs.to_string(), "--world-size", &world.to_string(), "--rank", &rank.to_string(), "--workers", &workers.to_string()].map(String::from));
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
