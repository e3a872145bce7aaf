use std::path::PathBuf;

use anyhow::{bail, Result};

use super::args::{print_out, DeviceArg, MapArg, ModelsArg, ViewsArg};
use pcm_factory::infer::Pcm;
use pcm_factory::workflows::eval::{evaluate, frame_readers, readers_for, sources_of_kind, store_build_config, EvalOptions, TestShift};

/// Which of a store's sources `--only` keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum KindArg {
    /// Scene files and box rooms.
    Rendered,
    /// Every source read from recorded frames.
    Recorded,
}

/// Evaluate trained networks: shift recovery (AbsRel), focal recovery, initial-FOV robustness.
#[derive(clap::Args)]
pub struct Args {
    /// A store: its held-out frames, re-read from its recorded sources.
    #[arg(long, conflicts_with = "sources")]
    store: Option<PathBuf>,
    /// With --store: only the held-out frames of its rendered sources (scene files, box
    /// rooms), or only those of its recorded ones.
    #[arg(long, value_enum, requires = "store")]
    only: Option<KindArg>,
    /// Frames of any source instead, KIND:PATH; repeatable.
    #[arg(long = "source", value_name = "KIND:PATH")]
    sources: Vec<String>,
    #[command(flatten)]
    models: ModelsArg,
    #[arg(long)]
    out: PathBuf,
    /// A build config whose sources are evaluated (every frame), e.g. a `custom` layout.
    #[arg(long, conflicts_with = "store")]
    config: Option<PathBuf>,
    #[arg(long)]
    max_frames: Option<usize>,
    /// Seed of the test perturbations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A metric shift in metres added to the true depth, LO,HI (uniform) or one value,
    /// instead of D* drawn from the shift network's training distribution.
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "M")]
    shift_m: Option<Vec<f64>>,
    /// A shift as a share of the map's median instead (LO,HI or one value): for disparity
    /// networks the disparity shift c = K median(1 / d) (0: the map is right).
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "K")]
    shift_share: Option<Vec<f64>>,
    /// D* over this range instead (LO,HI or one value), drawn as the shift network's training
    /// distribution draws it: the same test maps for shift networks trained on other ranges.
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_name = "D", allow_negative_numbers = true)]
    shift_draw: Option<Vec<f64>>,
    /// The kind of test maps: the networks' own by default; naming the other is refused.
    #[arg(long, value_enum)]
    map: Option<MapArg>,
    /// Centre crops to evaluate, as fractions of the frame (e.g. 1,0.7,0.5): narrower FOVs.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    crop: Vec<f64>,
    /// Initial vertical FOV of the recovery, degrees.
    #[arg(long, default_value_t = 60.0)]
    fov: f64,
    /// No robustness sweep over initial FOVs 20-70 (each sweep point is a whole recovery of
    /// every map, six in all): the report's figures from --fov alone, in a sixth of the time.
    #[arg(long)]
    no_sweep: bool,
    /// Only these recoveries (and their sweeps), comma-separated: reference, converge,
    /// planes, both, auto. auto, the default recovery, always runs; the figures of those
    /// that run are the same as in a full evaluation.
    #[arg(long, value_delimiter = ',', value_name = "METHOD")]
    methods: Option<Vec<String>>,
    /// No gallery (pictures of the best, median and worst map in gallery/).
    #[arg(long)]
    no_gallery: bool,
    /// The auto recovery: point draws each focal pass averages over (as `pcmf infer --focal-views`).
    #[arg(long, default_value_t = pcm_factory::infer::RecoverOptions::default().focal_views)]
    focal_views: usize,
    #[command(flatten)]
    views: ViewsArg,
    #[command(flatten)]
    device: DeviceArg,
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let models = a.models.paths()?;
    let mut pcm = Pcm::load_ensembles(&models.shift, &models.focal, a.device.device)?;
    pcm.views = a.views.n;
    let readers = match (&a.store, a.only) {
        (Some(store), Some(only)) => frame_readers(&sources_of_kind(&store_build_config(store)?, only == KindArg::Rendered)?, true, a.max_frames)?,
        _ => readers_for(a.store.as_deref(), a.config.as_deref(), &a.sources, a.max_frames)?,
    };
    if a.crop.iter().any(|&c| !(c > 0.0 && c <= 1.0)) {
        bail!("--crop {:?}: each crop is a fraction in (0, 1]", a.crop);
    }
    if let Some(m) = a.map {
        pcm.accepts(m.into()).map_err(|e| anyhow::anyhow!("{e}: {}", models.shift[0].display()))?;
    }
    let shift = TestShift::from_cli(a.shift_m.as_deref(), a.shift_share.as_deref(), a.shift_draw.as_deref(), pcm.shift_draws)?;
    if matches!(shift, TestShift::Metric(_)) && pcm.map_kind() == pcm_factory::sample::MapKind::Disparity {
        bail!("--shift-m is a depth shift in metres; the networks take disparity maps: give --shift-share K (a share of the median disparity)");
    }
    let mut opts = EvalOptions::new(a.out.clone(), a.seed, shift, !a.quiet);
    if let Some(m) = &a.methods {
        opts = opts.with_methods(m)?;
    }
    opts.gallery = !a.no_gallery;
    opts.crops = a.crop;
    opts.initial_fov = a.fov;
    if a.no_sweep {
        opts.initial_fovs.clear();
    }
    opts.auto.focal_views = a.focal_views;
    let report = evaluate(&pcm, readers, &opts)?;
    report.write(&a.out)?;
    let gallery = if report.gallery.is_empty() { String::new() } else { format!("\ngallery: {}", a.out.join("gallery").display()) };
    print_out(&format!("{}\nreport: {}{gallery}", report.markdown(), a.out.join("report.md").display()))
}
