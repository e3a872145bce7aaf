use std::path::PathBuf;

use anyhow::Result;

use super::args::{print_out, DeviceArg};
use pcm_factory::workflows::study::{comparison_markdown, run as run_study, Comparison, StudyConfig};

/// Augmentation-range study: build each variant's store, train it once per seed, evaluate
/// every trained pair on the study's sets; compare with intervals and verdicts.
#[derive(clap::Args)]
pub struct Args {
    /// Study file (`configs/study-<name>.toml`).
    #[arg(long)]
    config: PathBuf,
    /// Output folder (default: `out/<study file name>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Training seeds, replacing the study file's `seeds` (e.g. 0,1,2).
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Trainings at once, replacing the study file's `jobs`.
    #[arg(long)]
    jobs: Option<usize>,
    #[command(flatten)]
    device: DeviceArg,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let mut study = StudyConfig::from_file(&a.config)?;
    if let Some(s) = a.seeds {
        anyhow::ensure!(!s.is_empty(), "--seeds needs at least one seed");
        study.seeds = s;
    }
    if let Some(j) = a.jobs {
        anyhow::ensure!(j > 0, "--jobs must be at least 1");
        study.jobs = j;
    }
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(a.config.file_stem().unwrap_or_default()));
    let results = run_study(&study, &out, a.device.device, !a.quiet)?;
    let c = Comparison::of(&study, &results);
    print_out(&format!("{}\ncomparison: {} (JSON and plots beside it)", comparison_markdown(&c), out.join("comparison.md").display()))
}
