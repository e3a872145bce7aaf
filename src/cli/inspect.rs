use std::path::PathBuf;

use anyhow::Result;

use super::args::print_out;
use pcm_factory::store::{inspect, StoreReader};

/// Summarise a store: counts, targets, points per sample, bytes, config.
#[derive(clap::Args)]
pub struct Args {
    store: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let rep = inspect::report(&StoreReader::open(&a.store)?)?;
    print_out(&if a.json { serde_json::to_string_pretty(&rep)? } else { rep.to_string() })
}
