use std::path::PathBuf;

use anyhow::Result;

use super::args::{print_out, DeviceArg, ViewsArg};

/// Score a trained network on a store's held-out samples (the trainer's validation, or averaged over views).
#[derive(clap::Args)]
pub struct Args {
    /// A run folder (its best checkpoint) or a checkpoint JSON.
    #[arg(long)]
    model: PathBuf,
    #[arg(long)]
    store: PathBuf,
    /// Points per view (default: the checkpoint's training setting).
    #[arg(long)]
    points: Option<usize>,
    #[command(flatten)]
    views: ViewsArg,
    #[command(flatten)]
    device: DeviceArg,
}

pub fn run(a: Args) -> Result<()> {
    let v = pcm_factory::train::validate(&a.model, &a.store, a.views.n, a.points, a.device.device)?;
    print_out(&v.to_string())
}
