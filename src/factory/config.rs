//! Build configuration (TOML). Every key has a default, written once in [`DEFAULTS`]; a
//! user's file is merged over it (tables merge, everything else replaces), so a config
//! names only what it changes. `configs/reference.toml` lists every key.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::factory::select::SourceEntry;
use crate::sample::{Normalisation, TaskConfig};

/// The documented defaults (the paper's values where the paper gives one).
pub const DEFAULTS: &str = r#"
# Dataset seed: every random draw derives from (seed, source, frame id, task, sample).
seed = 0
# Frames per shard: the unit of parallel work, of resuming and of --part splitting.
frames_per_shard = 64
# Voxels kept per sample at most (the reference keeps 100,000), chosen at random.
max_voxels = 100000
# Frames with a smaller fraction of valid depth pixels are skipped.
min_valid_fraction = 0.05
# Total frames of a mixed build, shared between sources by their `weight` (small sources
# are repeated with new perturbations); 0 = every selected frame of every source.
mix_frames = 0

[split]
# Fraction of scenes (not frames) held out for validation, marked in frames/split.
held_out_fraction = 0.0

[normalisation]
# The inference normalisation N, applied to every map the networks see, a user's or a
# perturbed ground-truth one (docs/contract.md). Scale-only modes keep an input's shift
# visible in the shape: p98: p / p98(p) (the default); max: p / max; median: p / median.
# reference: (p - min + offset) / p98(p - min + offset), the reference's inference code, and
# minmax: (p - min) / (max - min): both subtract the minimum, which removes any input shift,
# so their shift target is a property of the scene whatever D* was drawn.
mode = "p98"
# Added after subtracting the minimum in `reference` mode (the reference uses 0.5).
offset = 0.5
# What the maps are: "depth" (p = a (d + t), LeReS or Marigold outputs, sensors) or
# "disparity" (q = a / d + c, the affine-invariant inverse depth of MiDaS, DPT, Depth
# Anything). For disparity the samples are made from the truth's disparity, the shift is a
# disparity shift and the networks see the depth the corrected disparity implies
# (docs/contract.md, "Disparity maps"); it needs a scale-only mode (median, p98 or max).
map = "depth"

[shift]
enabled = true
samples_per_frame = 1
# uniform or log-uniform (log-uniform needs a positive range).
distribution = "uniform"
range = [-0.25, 0.8]
voxel_size = 0.01
# Focal scale the shift samples are unprojected with, uniform: the shift network at
# inference sees the first focal pass's estimate, not the true focal. [1, 1] = the truth.
jitter = [1.0, 1.0]
# Share of the shift samples given that focal scale; the others are unprojected with the
# true focal. 1 = every sample.
jitter_share = 1.0

[focal]
enabled = true
samples_per_frame = 1
distribution = "uniform"
range = [0.6, 1.25]
voxel_size = 0.005
# Shift D, uniform, added to the scale-free truth of the focal samples (not corrected):
# the first focal pass at inference sees a still-shifted map. [0, 0] = the true shape.
jitter = [0.0, 0.0]
# Share of the focal samples given that shift; the others are made from the true shape (as
# the passes after a right shift see it). 1 = every sample.
jitter_share = 1.0

[store]
# zstd level of the point chunks (1 fast .. 19 small).
zstd_level = 3
# Points per inner chunk: the read granularity within a shard.
points_per_chunk = 16384

[demo]
# What `pcmf demo --config` trains on this job's store besides the tiny shift network (its
# flags override these; not part of the store, so changing them keeps the store). A job
# turned into the other map kind (`pcmf demo --map`) gets these defaults back.
# The focal network's training config (a path from where pcmf runs), or "tiny": the tiny
# preset with 11 epochs.
focal_config = "tiny"
# Focal networks trained (consecutive seeds of that config) and evaluated as one ensemble.
focal_seeds = 1
"#;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BuildConfig {
    pub seed: u64,
    pub frames_per_shard: usize,
    pub max_voxels: usize,
    pub min_valid_fraction: f64,
    pub mix_frames: usize,
    pub split: SplitConfig,
    pub normalisation: Normalisation,
    pub shift: TaskConfig,
    pub focal: TaskConfig,
    pub store: StoreConfig,
    pub demo: DemoConfig,
    #[serde(default)]
    pub sources: Vec<SourceEntry>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    pub held_out_fraction: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StoreConfig {
    pub zstd_level: i32,
    pub points_per_chunk: usize,
}

/// What `pcmf demo` trains on the job's store (`[demo]`): the networks a job was measured
/// with, so `pcmf demo --config JOB` gives them without flags. Not recorded in the store.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// The focal network's training config, or [`TINY`] for the tiny preset.
    pub focal_config: String,
    /// Focal networks (consecutive seeds), evaluated as one ensemble.
    pub focal_seeds: u64,
}

/// The name of the tiny preset where a demo takes a focal training config.
pub const TINY: &str = "tiny";

/// A config that cannot be used: the reason names the key, the path the file (or the
/// built-in preset).
pub type ConfigError = crate::util::PathError;

impl BuildConfig {
    /// Parses TOML text merged over the defaults; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let err = |reason: String| ConfigError::new(origin, reason);
        let mut base: toml::Table = DEFAULTS.parse().expect("built-in defaults parse");
        let user: toml::Table = text.parse().map_err(|e: toml::de::Error| err(format!("bad TOML ({})", e.message().trim())))?;
        merge(&mut base, user);
        let cfg: BuildConfig = toml::Value::Table(base).try_into().map_err(|e: toml::de::Error| err(format!("bad config ({})", e.message().trim())))?;
        cfg.validate().map_err(err)?;
        Ok(cfg)
    }

    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::new(path, format!("cannot read config ({})", e.kind())))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    pub fn defaults() -> Self {
        Self::from_toml("", "<defaults>").expect("defaults are valid")
    }

    fn validate(&self) -> Result<(), String> {
        if self.frames_per_shard == 0 || self.max_voxels == 0 || self.store.points_per_chunk == 0 {
            return Err("frames_per_shard, max_voxels and store.points_per_chunk must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.min_valid_fraction) {
            return Err(format!("min_valid_fraction {} is not in [0, 1]", self.min_valid_fraction));
        }
        if !(0.0..1.0).contains(&self.split.held_out_fraction) {
            return Err(format!("split.held_out_fraction {} is not in [0, 1)", self.split.held_out_fraction));
        }
        for s in &self.sources {
            s.select.validate(s.config.open().name())?;
        }
        if !self.shift.enabled && !self.focal.enabled {
            return Err("both tasks are disabled".into());
        }
        if self.normalisation.map == crate::sample::MapKind::Disparity && !self.normalisation.mode.is_scale_only() {
            return Err(format!(
                "normalisation.map = \"disparity\" needs a scale-only normalisation.mode (median, p98 or max), not {:?}: subtracting the minimum would remove the disparity shift",
                self.normalisation.mode
            ));
        }
        self.shift.validate("shift")?;
        self.focal.validate("focal")?;
        if self.focal.enabled && self.focal.range[0] <= 0.0 {
            return Err(format!("focal.range {:?} must be positive (it scales the focal length)", self.focal.range));
        }
        if self.demo.focal_seeds == 0 {
            return Err("demo.focal_seeds 0: the demo trains at least one focal network".into());
        }
        if !(-7..=22).contains(&self.store.zstd_level) {
            return Err(format!("store.zstd_level {} is not in -7..=22", self.store.zstd_level));
        }
        Ok(())
    }
}

impl<'a> From<&'a BuildConfig> for crate::sample::SampleSettings<'a> {
    fn from(c: &'a BuildConfig) -> Self {
        Self {
            seed: c.seed,
            normalisation: &c.normalisation,
            min_valid_fraction: c.min_valid_fraction,
            max_voxels: c.max_voxels,
            shift: &c.shift,
            focal: &c.focal,
        }
    }
}

pub(crate) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = BuildConfig::defaults();
        assert_eq!(c.shift.range, [-0.25, 0.8]);
        assert_eq!(c.focal.range, [0.6, 1.25]);
        assert_eq!((c.shift.voxel_size, c.focal.voxel_size), (0.01, 0.005));
        assert_eq!(c.max_voxels, 100_000);
    }

    #[test]
    fn partial_tables_keep_other_defaults_and_typos_are_errors() {
        let c = BuildConfig::from_toml("[shift]\nrange = [0.0, 0.5]\n", "x.toml").unwrap();
        assert_eq!(c.shift.range, [0.0, 0.5]);
        assert_eq!(c.shift.voxel_size, 0.01);
        let e = BuildConfig::from_toml("[shift]\nrnage = [0.0, 0.5]\n", "x.toml").unwrap_err().to_string();
        assert!(e.contains("rnage") && e.ends_with("x.toml"), "{e}");
        let e = BuildConfig::from_toml("[focal]\nrange = [-1.0, 0.5]\n", "y.toml").unwrap_err().to_string();
        assert!(e.contains("focal.range"), "{e}");
        // Maps are depth unless a config says otherwise; disparity needs a scale-only mode.
        assert_eq!(BuildConfig::defaults().normalisation.map, crate::sample::MapKind::Depth);
        let c = BuildConfig::from_toml("[normalisation]\nmap = \"disparity\"\nmode = \"median\"\n", "d.toml").unwrap();
        assert_eq!(c.normalisation.map, crate::sample::MapKind::Disparity);
        let e = BuildConfig::from_toml("[normalisation]\nmap = \"disparity\"\nmode = \"minmax\"\n", "d.toml").unwrap_err().to_string();
        assert!(e.contains("scale-only") && e.ends_with("d.toml"), "{e}");
    }
}
