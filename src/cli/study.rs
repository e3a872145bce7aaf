use std::path::PathBuf;

use anyhow::Result;

use super::args::{print_out, DeviceArg};
use pcm_factory::apps::study::{comparison_markdown, run as run_study, StudyConfig};

/// Augmentation-range study: build, train and evaluate each variant; compare them.
#[derive(clap::Args)]
pub struct Args {
    /// Study file (configs/study-<name>.toml).
    #[arg(long)]
    config: PathBuf,
    /// Output folder (default: out/<study file name>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    device: DeviceArg,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let study = StudyConfig::from_file(&a.config)?;
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(a.config.file_stem().unwrap_or_default()));
    let results = run_study(&study, &out, a.device.device, !a.quiet)?;
    print_out(&format!("{}\ncomparison: {} (plots beside it)", comparison_markdown(&study, &results), out.join("comparison.md").display()))
}
