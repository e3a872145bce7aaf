use std::path::PathBuf;

use anyhow::Result;

use super::args::{print_out, DeviceArg, MapArg};
use pcm_factory::workflows::demo::{demo, DemoOptions};

/// End to end on the built-in scenes: render + build, train both networks (tiny), evaluate.
#[derive(clap::Args)]
pub struct Args {
    /// The kind of maps the networks are trained for: depth (configs/default.toml, into
    /// out/demo) or disparity (configs/disparity.toml, into out/demo-disparity).
    #[arg(long, value_enum, default_value = "depth")]
    map: MapArg,
    /// The build config (instead of the map kind's; a depth config with `--map disparity`
    /// gets the disparity job's normalisation and shift range). Its run goes to
    /// out/demo-<config name> (out/demo-disparity-<config name>) unless --out is given.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value_t = 24)]
    shift_epochs: u64,
    /// Focal epochs: 11 with the tiny preset, the config's own with --focal-config, unless given
    /// (docs/training.md, "What more training buys": 5 gives a better focal through the user's
    /// path but bends correct maps more).
    #[arg(long)]
    focal_epochs: Option<u64>,
    /// A training config for the focal network instead of the job's `[demo] focal_config` (the
    /// tiny preset for configs/default.toml; configs/real-mix.toml names
    /// configs/train/focal-redraw.toml, 60 epochs of fresh focal draws, whose networks alone
    /// beat the tiny one's through the user's path: docs/training.md, "Sixty epochs of fresh
    /// focal draws"). `tiny` is the tiny preset with 11 epochs.
    #[arg(long)]
    focal_config: Option<PathBuf>,
    /// The focal network's voxel resolution multiplier (the tiny preset's 0.5; 1.0, the paper's
    /// grids, gives the validation sensors a better focal and 7-Scenes a worse one, at several
    /// times the training and evaluation time: docs/training.md, "Finer voxel grids for the focal
    /// network").
    #[arg(long)]
    focal_resolution: Option<f64>,
    /// Focal networks to train (consecutive seeds of the focal config; the second and later into
    /// focal-seed-K beside focal/), evaluated as one ensemble: three of
    /// configs/train/focal-redraw.toml meet the focal targets on the validation sensors where one
    /// does not (docs/training.md, "The mixed demo's own store"). Default: the job's `[demo]
    /// focal_seeds` (1 for configs/default.toml, 3 for configs/real-mix.toml).
    #[arg(long)]
    focal_seeds: Option<u64>,
    /// Held-out frames evaluated (all when absent).
    #[arg(long)]
    max_eval_frames: Option<usize>,
    #[command(flatten)]
    device: DeviceArg,
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let t0 = std::time::Instant::now();
    if let Some(r) = a.focal_resolution.filter(|r| !(*r > 0.0 && r.is_finite())) {
        anyhow::bail!("--focal-resolution {r} is not a positive multiplier");
    }
    if a.focal_seeds == Some(0) {
        anyhow::bail!("--focal-seeds 0: the demo trains at least one focal network");
    }
    let (config, out) = match a.map {
        MapArg::Depth => ("configs/default.toml", "out/demo"),
        MapArg::Disparity => ("configs/disparity.toml", "out/demo-disparity"),
    };
    // Another job's demo goes beside the default one (out/demo-real-mix for
    // configs/real-mix.toml), so neither run's store and networks replace the other's.
    let out = a.out.unwrap_or_else(|| match a.config.as_deref().and_then(|c| c.file_stem()).and_then(|s| s.to_str()) {
        Some(stem) if Some(stem) != std::path::Path::new(config).file_stem().and_then(|s| s.to_str()) => format!("{out}-{stem}").into(),
        _ => out.into(),
    });
    let o = DemoOptions {
        map: a.map.into(),
        config: a.config.unwrap_or_else(|| config.into()),
        out: out.clone(),
        shift_epochs: a.shift_epochs,
        focal_epochs: a.focal_epochs,
        focal_config: a.focal_config,
        focal_resolution: a.focal_resolution,
        focal_seeds: a.focal_seeds,
        max_eval_frames: a.max_eval_frames,
        device: a.device.device,
    };
    let (reports, times) = demo(&o)?;
    let titled = reports.len() > 1;
    let text: Vec<String> =
        reports.iter().map(|(name, r)| if titled { format!("# Held-out {}\n\n{}", name.replace('-', " "), r.markdown()) } else { r.markdown() }).collect();
    print_out(&format!(
        "{}\ndemo: {}\ntotal {:.1} min; report, plots, gallery/ pictures and checkpoints under {dir} (times in timings.json)\n\
         recover a map with these networks: pcmf infer --depth MAP --run {dir}",
        text.join("\n"),
        times.summary(),
        t0.elapsed().as_secs_f64() / 60.0,
        dir = out.display()
    ))
}
