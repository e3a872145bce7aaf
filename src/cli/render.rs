use std::path::PathBuf;

use anyhow::Result;

use super::args::print_out;
use pcm_factory::render::{render_to_folder, Scene};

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
    #[arg(long)]
    threads: Option<usize>,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let scene = Scene::load(&a.scene)?;
    let secs = render_to_folder(&scene, a.seed, a.start, a.count, &a.out, a.threads, !a.quiet)?;
    print_out(&format!("rendered {} frames of {} to {} in {secs:.1} s ({:.2} frames/s)", a.count, scene.name, a.out.display(), a.count as f64 / secs))
}
