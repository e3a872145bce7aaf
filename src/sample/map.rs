//! The inference normalisation of a map, one function for the factory and `pcmf infer`:
//! what the values are ([`MapKind`]), how a map is made scale- (and shift-) free
//! ([`Normalisation`]), and the map as the networks see it ([`NetworkMap`]).

use serde::{Deserialize, Serialize};

use super::stats::RankPair;
use super::{percentile_in, PositiveStats, SampleError};

/// What the values of a map are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapKind {
    /// Depth up to a scale and a shift: p = a (d + t) (LeReS, Marigold; sensors).
    #[default]
    Depth,
    /// Inverse depth up to a scale and a shift: q = a / d + c (MiDaS, DPT, Depth Anything).
    Disparity,
}

/// The farthest implied depth a disparity cloud keeps, in units of the map's median depth:
/// corrected disparities below 1/20 of the median (a sky, a far window) imply depths that
/// say nothing of the scene's shape and would stretch the cloud without bound.
pub const FARTHEST_IMPLIED: f32 = 20.0;

impl MapKind {
    pub fn name(self) -> &'static str {
        match self {
            MapKind::Depth => "depth",
            MapKind::Disparity => "disparity",
        }
    }

    /// The depth (up to scale) that a map value `v` implies once corrected by `t`: v - t for
    /// depth, 1 / (v - t) for disparity. Not positive (or not finite) where it has none.
    pub fn depth_of(self, v: f64, t: f64) -> f64 {
        match self {
            MapKind::Depth => v - t,
            MapKind::Disparity if v - t > 0.0 => 1.0 / (v - t),
            MapKind::Disparity => f64::NEG_INFINITY,
        }
    }

    /// The map of this kind that a true depth map shows (disparity: 1 / d; 0 = no data); a
    /// depth map is borrowed as it is.
    pub fn of_depth(self, depth: &[f32]) -> std::borrow::Cow<'_, [f32]> {
        match self {
            MapKind::Depth => std::borrow::Cow::Borrowed(depth),
            MapKind::Disparity => depth.iter().map(|&d| if d > 0.0 && d.is_finite() { 1.0 / d } else { 0.0 }).collect(),
        }
    }
}

impl std::fmt::Display for MapKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The inference normalisation N (contract v2, `docs/contract.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormMode {
    /// p / p98(p): scale-only, the default.
    P98,
    /// (p - min + offset) / p98(p - min + offset): the reference's inference code.
    Reference,
    Minmax,
    Max,
    Median,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    pub mode: NormMode,
    /// Added after subtracting the minimum in `reference` mode (the reference uses 0.5).
    pub offset: f64,
    /// What the maps are: depth (the default) or disparity. Stores and checkpoints of
    /// before this key are depth.
    #[serde(default)]
    pub map: MapKind,
}

/// d_n = (d - offset) / scale.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormParams {
    pub offset: f64,
    pub scale: f64,
}

impl Normalisation {
    /// Parameters for the positive depths of one map (others are no data), given their
    /// stats; `buf` is scratch.
    pub fn params(&self, depth: &[f32], st: &PositiveStats, buf: &mut Vec<f32>) -> NormParams {
        let (min, max) = (st.min as f64, st.max as f64);
        match self.mode {
            NormMode::P98 => NormParams { offset: 0.0, scale: percentile_in(depth, st, 0.98, buf) },
            NormMode::Reference => {
                let offset = min - self.offset;
                NormParams { offset, scale: percentile_in(depth, st, 0.98, buf) - offset }
            }
            NormMode::Minmax => NormParams { offset: min, scale: max - min },
            NormMode::Max => NormParams { offset: 0.0, scale: max },
            NormMode::Median => NormParams { offset: 0.0, scale: percentile_in(depth, st, 0.5, buf) },
        }
    }
}

impl NormMode {
    /// Whether N only divides: then N(c p) = N(p) for any c > 0, and a shift of p stays
    /// visible in the shape of N(p) (contract v2, I4). `reference` and `minmax` subtract
    /// the minimum, which removes any shift of the input.
    pub fn is_scale_only(self) -> bool {
        matches!(self, NormMode::P98 | NormMode::Max | NormMode::Median)
    }

    /// The quantile of the scale statistic that makes a ground-truth map scale-free before
    /// it is perturbed (step 1 of the contract): the mode's own for the scale-only modes,
    /// p98 for the others.
    pub fn truth_quantile(self) -> f64 {
        match self {
            NormMode::Max => 1.0,
            NormMode::Median => 0.5,
            _ => 0.98,
        }
    }
}

impl NormParams {
    /// The shift network's target for a map p that is the true depth (times any scale)
    /// plus `shift`, in p's units: T = (shift - offset) / scale, so that
    /// N(p) - T = (p - shift) / scale, proportional to the true depth (contract v2, I2).
    pub fn target_for(&self, shift: f64) -> f64 {
        (shift - self.offset) / self.scale
    }
}

/// A map as the networks see it: N(p). Made by [`network_map`] for a user's map in
/// `pcmf infer` and for every perturbed ground-truth map in the factory (one code path).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NetworkMap {
    /// Depth or disparity: what `dn` holds and what a correction of it means.
    pub kind: MapKind,
    pub width: usize,
    pub height: usize,
    /// N(p), -inf where p has no data, so that one `z > 0` test both skips those pixels
    /// and finds the points a correction pushes behind the camera.
    pub dn: Vec<f32>,
    /// Smallest and largest N(p) of the valid pixels.
    pub range: (f32, f32),
    /// N(p) = (p - offset) / scale.
    pub norm: NormParams,
    pub valid_pixels: usize,
    /// The median and the 2nd percentile of N(p) (disparity maps: the median sets the
    /// implied depth's scale, the 2nd percentile bounds a correction; 0 for depth maps).
    pub median: f32,
    pub low: f32,
}

impl NetworkMap {
    /// The depth (up to scale) of pixel `i` once corrected by `t`, in the map's own terms:
    /// (N(p) - t) scale for depth maps (the input's units), 1 / ((N(q) - t) scale) for
    /// disparity maps (the depth the corrected input disparity q - t scale implies). Not
    /// positive where the pixel has none.
    pub fn corrected_depth(&self, i: usize, t: f64) -> f64 {
        let v = self.dn[i] as f64;
        if !v.is_finite() {
            return f64::NEG_INFINITY;
        }
        match self.kind {
            MapKind::Depth => (v - t) * self.norm.scale,
            MapKind::Disparity => MapKind::Disparity.depth_of(v * self.norm.scale, t * self.norm.scale),
        }
    }

    /// The depth a disparity map's cloud is made of at correction `t`, per pixel (-inf
    /// without one): (median N(q) - t) / (N(q) - t), the implied depth with the median
    /// pixel at 1, kept up to [`FARTHEST_IMPLIED`]; with the smallest and largest kept.
    pub(super) fn implied_depth(&self, t: f32, out: &mut Vec<f32>) -> (f32, f32) {
        let m = self.median - t;
        let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
        out.clear();
        out.extend(self.dn.iter().map(|&q| {
            let z = m / (q - t);
            if q - t > 0.0 && m > 0.0 && z <= FARTHEST_IMPLIED {
                lo = lo.min(z);
                hi = hi.max(z);
                z
            } else {
                f32::NEG_INFINITY
            }
        }));
        if hi < lo {
            (0.0, 0.0)
        } else {
            (lo, hi)
        }
    }
}

/// The inference normalisation of a map p (any unit; not positive = no data): the one
/// function that turns a map into the networks' input.
pub fn network_map(p: &[f32], width: usize, height: usize, normalisation: &Normalisation, min_valid_fraction: f64) -> Result<NetworkMap, SampleError> {
    let mut out = NetworkMap::default();
    network_map_into(p, width, height, normalisation, min_valid_fraction, &mut Vec::new(), &mut out)?;
    Ok(out)
}

/// [`network_map`] into a reused map; `scratch` is reused between calls.
pub fn network_map_into(
    p: &[f32],
    width: usize,
    height: usize,
    normalisation: &Normalisation,
    min_valid_fraction: f64,
    scratch: &mut Vec<f32>,
    out: &mut NetworkMap,
) -> Result<(), SampleError> {
    assert_eq!(p.len(), width * height, "map size");
    let st = super::valid_stats(p, min_valid_fraction)?;
    let norm = normalisation.params(p, &st, scratch);
    if !(norm.scale > 0.0 && norm.scale.is_finite()) {
        return Err(SampleError::Flat);
    }
    write_normalised(p.iter().copied(), &st, norm, width, height, normalisation.map, out);
    if normalisation.map == MapKind::Disparity {
        let (offset, inv_scale) = (norm.offset as f32, (1.0 / norm.scale) as f32);
        let mut at = |q: f64| ((percentile_in(p, &st, q, scratch) as f32) - offset) * inv_scale;
        (out.median, out.low) = (at(0.5), at(0.02));
    }
    Ok(())
}

/// N(p) = (p - offset) / scale of a map p (not positive = no data, -inf in N) whose
/// positive values' statistics are `st`, into `out` (a depth map's median and low at 0).
fn write_normalised(p: impl Iterator<Item = f32>, st: &PositiveStats, norm: NormParams, width: usize, height: usize, kind: MapKind, out: &mut NetworkMap) {
    let inv_scale = (1.0 / norm.scale) as f32;
    let offset = norm.offset as f32;
    out.dn.clear();
    out.dn.extend(p.map(|d| if d > 0.0 { (d - offset) * inv_scale } else { f32::NEG_INFINITY }));
    out.kind = kind;
    out.width = width;
    out.height = height;
    out.range = ((st.min - offset) * inv_scale, (st.max - offset) * inv_scale);
    out.norm = norm;
    out.valid_pixels = st.n;
    (out.median, out.low) = (0.0, 0.0);
}

/// What a frame's scale-free truth d*_n tells every map made from it by a shift: its
/// positive values' count and range, and the order statistics of the normalisation's
/// percentile.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TruthOrder {
    pub st: PositiveStats,
    pub quantile: RankPair,
}

impl Normalisation {
    /// The quantile of a scale-only percentile normalisation of depth maps (p98, median),
    /// which a shifted map's [`TruthOrder`] gives without selecting; `None` for the others.
    pub(crate) fn shiftable_quantile(&self) -> Option<f64> {
        match (self.map, self.mode) {
            (MapKind::Depth, NormMode::P98) => Some(0.98),
            (MapKind::Depth, NormMode::Median) => Some(0.5),
            _ => None,
        }
    }
}

/// [`network_map_into`] of the map p = d*_n + `shift` that [`super::perturb_into`] makes,
/// without making p, its statistics or its percentile: where every valid pixel stays
/// positive (fl(min + shift) > 0; rounding is monotone, so then none is dropped), p's
/// count is the truth's, its range and its percentile's order statistics are the truth's
/// plus the shift, and one pass writes N(p) as [`network_map_into`] writes it. The same bits as the long way (a test checks
/// it). Returns false, with nothing written, where it does not apply (a shift that drops
/// pixels, a normalisation without [`Normalisation::shiftable_quantile`]).
pub(crate) fn shifted_network_map_into(
    truth: &[f32],
    order: &TruthOrder,
    shift: f32,
    width: usize,
    height: usize,
    normalisation: &Normalisation,
    out: &mut NetworkMap,
) -> bool {
    let st = PositiveStats { n: order.st.n, min: order.st.min + shift, max: order.st.max + shift };
    if normalisation.shiftable_quantile().is_none() || st.n == 0 || !(st.min > 0.0) || truth.len() != width * height {
        return false;
    }
    let scale = order.quantile.mapped(|v| v + shift).value();
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    let p = truth.iter().map(|&d| super::perturbed(d, shift));
    write_normalised(p, &st, NormParams { offset: 0.0, scale }, width, height, normalisation.map, out);
    true
}
