//! A forward of an inference batch with the fused point <-> voxel transfers and with the
//! autograd ops, alternated in one process on the same weights and clouds; checks that both
//! give the same bits and prints the best time of each.
//!
//!     cargo run --release --example bench_forward -- [tiny|paper] [BATCH] [POINTS] [ROUNDS]
//!
//! `PCMF_FUSED_TRANSFERS=0` / `1` with `ROUNDS` 0 runs one path only (its peak memory, with
//! `/usr/bin/time -v`).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use pcm_factory::model::{fused, Pvcnn};
use pcm_factory::sample::Task;
use pcm_factory::train::{Preset, TrainConfig};
use tch::{Device, Kind, Tensor};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.to_string());
    let preset = if arg(0, "tiny") == "paper" { Preset::Paper } else { Preset::Tiny };
    let (b, n, rounds): (i64, i64, usize) =
        (arg(1, "32").parse().expect("BATCH"), arg(2, "2048").parse().expect("POINTS"), arg(3, "5").parse().expect("ROUNDS"));
    let config = TrainConfig::preset(preset).expect("preset");
    tch::manual_seed(0);
    let vs = tch::nn::VarStore::new(Device::Cpu);
    let model = Pvcnn::new(&vs.root(), Task::Shift, &config.model).expect("model");
    let xyz = Tensor::rand([b, 3, n], (Kind::Float, Device::Cpu));
    let _no_grad = tch::no_grad_guard();
    let forward = || {
        let t = std::time::Instant::now();
        let y = Vec::<f32>::try_from(model.forward_t(&xyz, false)).expect("prediction");
        (t.elapsed().as_secs_f64(), y)
    };
    if rounds == 0 {
        let (s, _) = forward();
        println!("{} preset, {b} x {n} points, one forward ({}): {:.1} ms", preset.name(), if fused::enabled() { "fused" } else { "autograd" }, s * 1e3);
        return;
    }
    let (mut best, mut outputs) = ([f64::MAX; 2], [Vec::new(), Vec::new()]);
    for _ in 0..rounds {
        for (i, on) in [true, false].into_iter().enumerate() {
            fused::set_enabled(on);
            let (s, y) = forward();
            best[i] = best[i].min(s);
            outputs[i] = y;
        }
    }
    let same = outputs[0].iter().zip(&outputs[1]).all(|(a, b)| a.to_bits() == b.to_bits());
    println!(
        "{} preset, {b} x {n} points, best of {rounds}: fused {:.1} ms, autograd ops {:.1} ms ({:.2}x); predictions {}",
        preset.name(),
        best[0] * 1e3,
        best[1] * 1e3,
        best[1] / best[0],
        if same { "bit for bit the same" } else { "DIFFER" }
    );
    assert!(same, "the fused transfers changed a prediction");
}
