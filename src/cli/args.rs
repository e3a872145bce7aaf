//! Arguments and helpers shared by several commands.

use anyhow::{bail, Context, Result};

/// `--views` of the commands that run trained networks.
#[cfg(feature = "train")]
#[derive(clap::Args)]
pub struct ViewsArg {
    /// Views averaged per prediction: each draws its own points, odd ones mirrored (1: a single draw, as in training).
    #[arg(long = "views", default_value_t = 1)]
    pub n: usize,
}

/// `--device` of the commands that run the networks.
#[cfg(feature = "train")]
#[derive(clap::Args)]
pub struct DeviceArg {
    /// auto (CUDA when present), cpu, cuda, cuda:N.
    #[arg(long, default_value = "auto", value_parser = pcm_factory::train::parse_device)]
    pub device: tch::Device,
}

/// The networks of `pcmf infer` and `pcmf eval`: a run folder's `models.json` (`--run`, as
/// `pcmf demo` leaves it) or the checkpoints named one by one.
#[cfg(feature = "train")]
#[derive(clap::Args)]
pub struct ModelsArg {
    /// A run folder whose models.json names its networks (pcmf demo writes one: the shift
    /// network and every focal seed of the ensemble it evaluated).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["shift_model", "focal_model"])]
    pub run: Option<std::path::PathBuf>,
    /// The shift network's checkpoint (a run folder or its .json); several, comma-separated
    /// or repeated, make an ensemble whose outputs are averaged.
    #[arg(long, value_delimiter = ',', required_unless_present = "run")]
    pub shift_model: Vec<std::path::PathBuf>,
    /// The focal network's checkpoint; several make an ensemble, as for --shift-model.
    #[arg(long, value_delimiter = ',', required_unless_present = "run")]
    pub focal_model: Vec<std::path::PathBuf>,
}

#[cfg(feature = "train")]
impl ModelsArg {
    /// The shift and focal checkpoints, read from `--run`'s record when given.
    pub fn paths(&self) -> Result<pcm_factory::infer::ModelSet> {
        match &self.run {
            Some(run) => Ok(pcm_factory::infer::ModelSet::read(run)?),
            None => Ok(pcm_factory::infer::ModelSet { shift: self.shift_model.clone(), focal: self.focal_model.clone() }),
        }
    }
}

/// `--task`: which network ([`pcm_factory::sample::Task`]).
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum TaskArg {
    /// The depth-shift network.
    Shift,
    /// The focal-length network.
    Focal,
}

impl From<TaskArg> for pcm_factory::sample::Task {
    fn from(t: TaskArg) -> Self {
        match t {
            TaskArg::Shift => Self::Shift,
            TaskArg::Focal => Self::Focal,
        }
    }
}

/// `--map`: the kind of map ([`pcm_factory::sample::MapKind`]).
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum MapArg {
    /// Depth up to scale and shift.
    Depth,
    /// Inverse depth up to scale and shift (affine-invariant disparity).
    Disparity,
}

impl From<MapArg> for pcm_factory::sample::MapKind {
    fn from(m: MapArg) -> Self {
        match m {
            MapArg::Depth => Self::Depth,
            MapArg::Disparity => Self::Disparity,
        }
    }
}

/// `--preset` of `pcmf train` ([`pcm_factory::train::Preset`]).
#[cfg(feature = "train")]
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum PresetArg {
    /// 2 CPU cores, minutes.
    Tiny,
    /// The paper's network (about 5.3 M parameters) and optimiser.
    Paper,
}

#[cfg(feature = "train")]
impl From<PresetArg> for pcm_factory::train::Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Tiny => Self::Tiny,
            PresetArg::Paper => Self::Paper,
        }
    }
}

/// `--focal-method` of `pcmf infer` ([`pcm_factory::infer::FocalMethod`]).
#[cfg(feature = "train")]
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum FocalMethodArg {
    Auto,
    Net,
    Planes,
    Both,
}

#[cfg(feature = "train")]
impl From<FocalMethodArg> for pcm_factory::infer::FocalMethod {
    fn from(m: FocalMethodArg) -> Self {
        match m {
            FocalMethodArg::Auto => Self::Auto,
            FocalMethodArg::Net => Self::Net,
            FocalMethodArg::Planes => Self::Planes,
            FocalMethodArg::Both => Self::Both,
        }
    }
}

/// `--order` of `pcmf infer` ([`pcm_factory::infer::Order`]).
#[cfg(feature = "train")]
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum OrderArg {
    Converge,
    Reference,
}

#[cfg(feature = "train")]
impl From<OrderArg> for pcm_factory::infer::Order {
    fn from(o: OrderArg) -> Self {
        match o {
            OrderArg::Converge => Self::Converge,
            OrderArg::Reference => Self::Reference,
        }
    }
}

/// Prints to stdout; a closed pipe (`| head`) ends the output quietly instead of panicking.
pub fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    match writeln!(std::io::stdout(), "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

/// `--part I/N`.
pub fn parse_part(s: &str) -> Result<(u64, u64)> {
    let (i, n) = s.split_once('/').context("--part wants I/N, e.g. 0/4")?;
    let (i, n): (u64, u64) = (i.trim().parse().context("--part I")?, n.trim().parse().context("--part N")?);
    if n == 0 || i >= n {
        bail!("--part {i}/{n}: want 0 <= I < N");
    }
    Ok((i, n))
}

/// A build config file, or the defaults.
pub fn build_config(path: Option<&std::path::Path>) -> Result<pcm_factory::factory::config::BuildConfig> {
    Ok(match path {
        Some(p) => pcm_factory::factory::config::BuildConfig::from_file(p)?,
        None => pcm_factory::factory::config::BuildConfig::defaults(),
    })
}
