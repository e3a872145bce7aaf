use std::path::PathBuf;

use anyhow::Result;

use super::args::{build_config, parse_part, print_out};
use pcm_factory::factory::SourceConfig;
use pcm_factory::factory::{build, dry_run, BuildOptions};

/// Build a sample store from RGB-D sources.
#[derive(clap::Args)]
pub struct Args {
    /// Build config (TOML); every key not given keeps its default.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output store folder (default: `out/<config name>.zarr`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Build only part I of N (shards g with g % N == I), e.g. 0/4.
    #[arg(long, value_name = "I/N", value_parser = parse_part)]
    part: Option<(u64, u64)>,
    /// Extra source, KIND:PATH (taskonomy:DIR, kenburns:DIR, boxrooms:COUNT); repeatable.
    #[arg(long = "source", value_name = "KIND:PATH")]
    sources: Vec<String>,
    /// Fail on the first bad frame instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Rebuild finished shards that hold skipped frames (after mending the frames' files).
    #[arg(long)]
    retry_skipped: bool,
    /// List and select the frames, print the counts, build nothing.
    #[arg(long)]
    dry_run: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut cfg = build_config(a.config.as_deref())?;
    for s in &a.sources {
        cfg.sources.push(SourceConfig::parse_cli(s)?.into());
    }
    if a.dry_run {
        return print_out(&dry_run(&cfg, !a.quiet)?.to_string());
    }
    let out = a.out.unwrap_or_else(|| {
        let stem = a.config.as_ref().and_then(|p| p.file_stem()).map_or("store".into(), |s| s.to_string_lossy().to_string());
        PathBuf::from("out").join(format!("{stem}.zarr"))
    });
    let mut opts = BuildOptions::new(&out);
    opts.threads = a.threads;
    opts.strict = a.strict;
    opts.retry_skipped = a.retry_skipped;
    opts.progress = !a.quiet;
    opts.part = a.part.unwrap_or((0, 1));
    let summary = build(&cfg, &opts)?;
    print_out(&format!("{summary}\nstore: {}", out.display()))
}
