use std::path::PathBuf;

use anyhow::Result;

use super::args::print_out;
use pcm_factory::render::{render_to_folder_with, Scene};
use pcm_factory::sources::sensor::SensorModel;

/// Render frames of a scene file to RGB-D in the 3D Ken Burns layout.
#[derive(clap::Args)]
pub struct Args {
    /// Scene file (scenes/*.toml).
    #[arg(long)]
    scene: PathBuf,
    #[arg(long, default_value_t = 10)]
    count: usize,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// First frame index (to extend an earlier render).
    #[arg(long, default_value_t = 0)]
    start: usize,
    /// See the depth through a sensor model (holes, noise, steps): none, kinect-v1,
    /// kinect-v2, realsense-d435, lidar (docs/sensors.md).
    #[arg(long, default_value = "none")]
    sensor: String,
    #[arg(long)]
    threads: Option<usize>,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let sensor =
        SensorModel::preset(&a.sensor).ok_or_else(|| anyhow::anyhow!("unknown sensor preset '{}' (presets: {})", a.sensor, SensorModel::PRESETS.join(", ")))?;
    let scene = Scene::load(&a.scene)?;
    let secs = render_to_folder_with(&scene, a.seed, a.start, a.count, &a.out, a.threads, !a.quiet, &sensor)?;
    print_out(&format!("rendered {} frames of {} to {} in {secs:.1} s ({:.2} frames/s)", a.count, scene.name, a.out.display(), a.count as f64 / secs))
}
