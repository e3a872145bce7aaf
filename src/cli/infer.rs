use std::path::PathBuf;

use anyhow::{bail, Result};

use super::args::{print_out, DeviceArg, ModelsArg, ViewsArg};
use pcm_factory::infer::{expand_inputs, infer_paths, FocalMethod, InferOptions, MapKind, Order, Pcm, RecoverOptions};

/// Recover the focal length and depth shift of depth maps with trained networks; write JSON and a PLY cloud.
#[derive(clap::Args)]
pub struct Args {
    /// Depth or disparity maps (16-bit PNG, EXR, .npy), folders of them, or .txt lists.
    #[arg(long = "depth", required = true, num_args = 1..)]
    depth: Vec<PathBuf>,
    /// The maps hold affine-invariant inverse depth (disparity), as MiDaS, DPT and Depth
    /// Anything output; needs networks trained on disparity maps (`[normalisation] map`).
    #[arg(long)]
    disparity: bool,
    /// Multiplies the stored values (e.g. 0.001 for millimetre PNGs).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Colour image for the cloud (one input), or a folder of images named like the inputs.
    #[arg(long)]
    rgb: Option<PathBuf>,
    /// Initial vertical field of view in degrees (the reference's 60).
    #[arg(long, default_value_t = 60.0, conflicts_with = "focal")]
    fov: f64,
    /// Initial focal length in pixels instead of a FOV.
    #[arg(long)]
    focal: Option<f64>,
    #[command(flatten)]
    models: ModelsArg,
    /// One input: the PLY to write (JSON beside). Several: a folder. Default: beside each input.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write <stem>.preview.png beside the PLY: the cloud as given and as recovered, from
    /// above and from the side (coloured by --rgb, else by depth).
    #[arg(long)]
    preview: bool,
    #[command(flatten)]
    recover: RecoverArgs,
    #[command(flatten)]
    views: ViewsArg,
    #[command(flatten)]
    device: DeviceArg,
    #[arg(long)]
    quiet: bool,
}

/// How `pcmf infer` recovers the focal and shift.
#[derive(clap::Args)]
pub struct RecoverArgs {
    /// auto (each unknown from whoever can answer it: the plane solver's focal where its confidence reaches --trust-focal, its shift where the planes constrain it and as far as they bend, the networks elsewhere), net (the networks), planes (the plane solver, no training) or both (the solver where its planes agree, the networks elsewhere).
    #[arg(long, value_enum, default_value = "auto")]
    focal_method: super::args::FocalMethodArg,
    /// converge (focal and shift passes until the focal settles) or reference (focal, shift, focal).
    #[arg(long, value_enum, default_value = "converge")]
    order: super::args::OrderArg,
    /// Converged when a focal pass changes the focal by less than this fraction.
    #[arg(long, default_value_t = 0.01)]
    tolerance: f64,
    /// Focal passes at most (converge).
    #[arg(long, default_value_t = 10)]
    max_passes: usize,
    /// auto: the plane solver's focal confidence (0-1) from which its focal is used.
    #[arg(long, default_value_t = pcm_factory::infer::DEFAULT_TRUST_FOCAL)]
    trust_focal: f64,
    /// auto: point draws each focal pass averages over (at least; 1 is a single draw).
    #[arg(long, default_value_t = RecoverOptions::default().focal_views)]
    focal_views: usize,
}

impl RecoverArgs {
    fn options(&self) -> Result<RecoverOptions> {
        if !(self.tolerance > 0.0) || self.max_passes == 0 {
            bail!("--tolerance must be positive and --max-passes at least 1");
        }
        if !(0.0..=1.0).contains(&self.trust_focal) {
            bail!("--trust-focal {} is not a confidence in [0, 1]", self.trust_focal);
        }
        Ok(RecoverOptions {
            focal_method: FocalMethod::from(self.focal_method),
            order: Order::from(self.order),
            tolerance: self.tolerance,
            max_passes: self.max_passes,
            trust_focal: self.trust_focal,
            focal_views: self.focal_views,
            ..RecoverOptions::default()
        })
    }
}

pub fn run(a: Args) -> Result<()> {
    pcm_factory::util::keep_freed_memory();
    let models = a.models.paths()?;
    let mut pcm = Pcm::load_ensembles(&models.shift, &models.focal, a.device.device)?;
    pcm.views = a.views.n;
    let kind = if a.disparity { MapKind::Disparity } else { MapKind::Depth };
    pcm.accepts(kind).map_err(|e| anyhow::anyhow!("{e} (--disparity says they are disparity): {}", models.shift[0].display()))?;
    let inputs = expand_inputs(&a.depth)?;
    let opts = InferOptions {
        kind,
        scale: a.scale,
        fov_deg: a.fov,
        focal_px: a.focal,
        rgb: a.rgb,
        out: a.out,
        recover: a.recover.options()?,
        preview: a.preview,
        progress: !a.quiet,
    };
    let results = infer_paths(&pcm, &inputs, &opts)?;
    let mut failed = 0;
    for r in &results {
        match r {
            Ok(o) => {
                print_out(&o.to_string())?;
                if inputs.len() == 1 {
                    print_out(&std::fs::read_to_string(&o.json)?)?;
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    if failed > 0 {
        bail!("{failed} of {} inputs failed", results.len());
    }
    Ok(())
}
