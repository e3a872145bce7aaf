use std::path::PathBuf;

use anyhow::Result;

use super::args::{build_config, print_out};
use pcm_factory::factory::SourceConfig;
use pcm_factory::workflows::stats::{markdown, source_stats, write_histograms};

/// Statistics of RGB-D frames per source, side by side: near/far ratio, depth edges, holes, edges beside holes, lone missing pixels, largest plane, FOV (table and PNG histograms).
#[derive(clap::Args)]
pub struct Args {
    /// A source, KIND:PATH; repeatable (each is a column).
    #[arg(long = "source", value_name = "KIND:PATH")]
    sources: Vec<String>,
    /// A build config: each of its sources is a column.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A store: the sources it was built from.
    #[arg(long, conflicts_with = "config")]
    store: Option<PathBuf>,
    /// Frames read per source at most (in listing order).
    #[arg(long, default_value_t = 200)]
    max_frames: usize,
    /// Folder for stats.json and the histograms (`stats-<k>.png`).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut cfg = match &a.store {
        Some(s) => pcm_factory::factory::store_build_config(s)?,
        None => build_config(a.config.as_deref())?,
    };
    for s in &a.sources {
        cfg.sources.push(SourceConfig::parse_cli(s)?.into());
    }
    let groups = source_stats(&cfg, Some(a.max_frames), !a.quiet)?;
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out)?;
        std::fs::write(out.join("stats.json"), serde_json::to_string_pretty(&groups)?)?;
        write_histograms(&groups, out)?;
    }
    for g in groups.iter().filter(|g| !g.skipped.is_empty()) {
        eprintln!("{}: {} frames skipped, e.g. {}", g.source, g.skipped.len(), g.skipped[0]);
    }
    print_out(&markdown(&groups))
}
