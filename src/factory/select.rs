//! Which frames of each source a build uses: a frame step, an optional list of ids, a cap
//! or fraction, a weight in a mixed build, and a held-out split by scene. Every choice is a
//! function of (dataset seed, source name, frame id), so it is reproducible and does not
//! depend on listing order or thread timing.

use std::collections::HashSet;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::sources::SourceConfig;
use crate::sources::sensor::SensorSpec;
use crate::sources::FrameRef;

/// Per-source selection keys, written in the same `[[sources]]` table as the source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// Keep every `step`-th listed frame (ScanNet's consecutive frames are near-duplicates).
    #[serde(default = "one")]
    pub step: usize,
    /// A text file of frame ids to use, one per line (e.g. a train split); others are dropped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub list: Option<PathBuf>,
    /// Use at most this many frames (a reproducible random subset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_frames: Option<usize>,
    /// Use this fraction of the frames (a reproducible random subset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
    /// Share of the source in a mixed build (`mix_frames` at the top of the config).
    #[serde(default = "unit")]
    pub weight: f64,
    /// Crop each frame before its samples are made: both sides by one fraction drawn
    /// uniformly from this range (a frame of the same focal and a narrower FOV, so a
    /// dataset whose camera never changes still shows the focal network many FOVs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop: Option<[f64; 2]>,
    /// Where the crop window lies: `centre`, or `anywhere` (uniform over the positions; the
    /// principal point moves with it).
    #[serde(default, skip_serializing_if = "CropPosition::is_centre")]
    pub crop_position: CropPosition,
    /// Each selected frame is used this many times, every copy with its own perturbations
    /// and crop (ids `<id>#d<k>`): a small source of real frames is not drowned by a large
    /// rendered one. Copies of a frame are always on the same side of the split.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub repeat: usize,
    /// The scenes of this source held out for validation, by name: a frame is held out when
    /// its id lies in one of these folders (`tum-fr1xyz` holds out `tum-fr1xyz/seq-01/...`).
    /// Replaces the random split of `[split] held_out_fraction` for this source, so a
    /// benchmark names the sensors and sequences it never trains on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_scenes: Option<Vec<String>>,
    /// Keep only this source's held-out frames: it is evaluated and validated on but never
    /// trained on (a study's "without this source" variant keeps the same held-out set).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held_out_only: bool,
}

/// Where a crop window lies in its frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CropPosition {
    #[default]
    Centre,
    Anywhere,
}

impl CropPosition {
    fn is_centre(&self) -> bool {
        *self == CropPosition::Centre
    }
}

/// A crop window in a frame's pixels: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl Selection {
    /// The crop window of a `width` x `height` frame, drawn from (dataset seed, source,
    /// frame id); None when the source is not cropped.
    pub fn crop_window(&self, width: usize, height: usize, seed: u64, source: &str, id: &str) -> Option<Window> {
        use rand::RngExt;
        let [lo, hi] = self.crop?;
        let mut rng = crate::util::seed::rng(seed, &[b"crop", source.as_bytes(), id.as_bytes()]);
        let f = if lo < hi { rng.random_range(lo..=hi) } else { lo };
        let (w, h) = (((width as f64 * f).round() as usize).clamp(1, width), ((height as f64 * f).round() as usize).clamp(1, height));
        let (x, y) = match self.crop_position {
            CropPosition::Centre => ((width - w) / 2, (height - h) / 2),
            CropPosition::Anywhere => (rng.random_range(0..=width - w), rng.random_range(0..=height - h)),
        };
        Some(Window { x, y, width: w, height: h })
    }
}

fn one() -> usize {
    1
}
fn is_one(n: &usize) -> bool {
    *n == 1
}
fn unit() -> f64 {
    1.0
}

impl Default for Selection {
    fn default() -> Self {
        Self {
            step: 1,
            list: None,
            max_frames: None,
            fraction: None,
            weight: 1.0,
            crop: None,
            crop_position: CropPosition::Centre,
            repeat: 1,
            held_out_scenes: None,
            held_out_only: false,
        }
    }
}

const SELECTION_KEYS: [&str; 10] = ["step", "list", "max_frames", "fraction", "weight", "crop", "crop_position", "repeat", "held_out_scenes", "held_out_only"];

/// A `[[sources]]` table: the source, how to select its frames and the sensor they are
/// seen through (`sensor`, default none).
#[derive(Clone, Debug, PartialEq)]
pub struct SourceEntry {
    pub config: SourceConfig,
    pub select: Selection,
    pub sensor: SensorSpec,
}

impl From<SourceConfig> for SourceEntry {
    fn from(config: SourceConfig) -> Self {
        Self { config, select: Selection::default(), sensor: SensorSpec::default() }
    }
}

impl SourceEntry {
    /// The source's reader, seen through its sensor model.
    pub fn open_with_sensor(&self, seed: u64) -> Box<dyn crate::sources::Source> {
        crate::sources::sensor::wrap(self.config.open(), &self.sensor.0, seed)
    }
}

impl std::ops::Deref for SourceEntry {
    type Target = SourceConfig;
    fn deref(&self) -> &SourceConfig {
        &self.config
    }
}

impl<'de> Deserialize<'de> for SourceEntry {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut table = toml::Table::deserialize(d)?;
        let mut sel = toml::Table::new();
        for k in SELECTION_KEYS {
            if let Some(v) = table.remove(k) {
                sel.insert(k.into(), v);
            }
        }
        let sensor = match table.remove("sensor") {
            Some(v) => SensorSpec::parse(v).map_err(D::Error::custom)?,
            None => SensorSpec::default(),
        };
        let config = SourceConfig::deserialize(toml::Value::Table(table)).map_err(D::Error::custom)?;
        let select = Selection::deserialize(toml::Value::Table(sel)).map_err(D::Error::custom)?;
        Ok(Self { config, select, sensor })
    }
}

impl Serialize for SourceEntry {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::Error;
        let mut m = match serde_json::to_value(&self.config).map_err(S::Error::custom)? {
            serde_json::Value::Object(m) => m,
            _ => return Err(S::Error::custom("source config is not a table")),
        };
        if let serde_json::Value::Object(sel) = serde_json::to_value(&self.select).map_err(S::Error::custom)? {
            m.extend(sel);
        }
        // Written only when it does something: configs without one record what they did before.
        if !self.sensor.0.is_none() {
            m.insert("sensor".into(), serde_json::to_value(&self.sensor).map_err(S::Error::custom)?);
        }
        m.serialize(s)
    }
}

impl Selection {
    pub(crate) fn validate(&self, source: &str) -> Result<(), String> {
        if self.step == 0 {
            return Err(format!("source '{source}': step must be at least 1"));
        }
        if let Some(f) = self.fraction {
            if !(f > 0.0 && f <= 1.0) {
                return Err(format!("source '{source}': fraction {f} is not in (0, 1]"));
            }
        }
        if let Some([lo, hi]) = self.crop {
            if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
                return Err(format!("source '{source}': crop {:?} must satisfy 0 < lo <= hi <= 1 (fractions of the frame's sides)", [lo, hi]));
            }
        }
        if self.repeat == 0 {
            return Err(format!("source '{source}': repeat must be at least 1"));
        }
        if let Some(scenes) = &self.held_out_scenes {
            if let Some(bad) = scenes.iter().find(|s| s.is_empty() || s.contains('#') || s.starts_with('/') || s.ends_with('/')) {
                return Err(format!("source '{source}': held_out_scenes entry '{bad}' must be a folder of frame ids (no leading or trailing '/', no '#')"));
            }
        }
        if !(self.weight >= 0.0 && self.weight.is_finite()) {
            return Err(format!("source '{source}': weight {} must be a non-negative number", self.weight));
        }
        Ok(())
    }
}

/// A stable pseudo-random rank of a frame (for subsets).
fn rank(seed: u64, source: &str, id: &str, what: &[u8]) -> u64 {
    crate::util::seed::derive(seed, &[what, source.as_bytes(), id.as_bytes()])
}

/// Keeps the `k` frames of lowest rank, in their listed order.
fn subset(frames: Vec<FrameRef>, k: usize, seed: u64, source: &str) -> Vec<FrameRef> {
    if k >= frames.len() {
        return frames;
    }
    let mut order: Vec<(u64, usize)> = frames.iter().enumerate().map(|(i, f)| (rank(seed, source, &f.id, b"subset"), i)).collect();
    order.sort_unstable();
    let mut keep: Vec<usize> = order[..k].iter().map(|&(_, i)| i).collect();
    keep.sort_unstable();
    let mut frames: Vec<Option<FrameRef>> = frames.into_iter().map(Some).collect();
    keep.into_iter().map(|i| frames[i].take().expect("each index once")).collect()
}

/// Applies list, step, fraction and cap to one source's listed frames.
pub fn select(frames: Vec<FrameRef>, sel: &Selection, seed: u64, source: &str) -> Result<Vec<FrameRef>, String> {
    let mut frames = frames;
    if let Some(list) = &sel.list {
        let text = std::fs::read_to_string(list).map_err(|e| format!("cannot read frame list ({}): {}", e.kind(), list.display()))?;
        let wanted: HashSet<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).collect();
        frames.retain(|f| wanted.contains(f.id.as_str()));
    }
    if sel.step > 1 {
        frames = frames.into_iter().step_by(sel.step).collect();
    }
    if let Some(f) = sel.fraction {
        let k = (frames.len() as f64 * f).round() as usize;
        frames = subset(frames, k, seed, source);
    }
    if let Some(k) = sel.max_frames {
        frames = subset(frames, k, seed, source);
    }
    Ok(frames)
}

/// Frames each source contributes to a mix of `total` frames by weight. A source with
/// fewer frames than its share is repeated; repeats get ids `<id>#r<k>`, so their
/// perturbations differ.
pub fn mix(per_source: Vec<Vec<FrameRef>>, weights: &[f64], total: usize, seed: u64, names: &[String]) -> Vec<Vec<FrameRef>> {
    let sum: f64 = weights.iter().sum();
    per_source
        .into_iter()
        .enumerate()
        .map(|(i, frames)| {
            let want = if sum > 0.0 { (total as f64 * weights[i] / sum).round() as usize } else { 0 };
            if frames.is_empty() || want <= frames.len() {
                return subset(frames, want, seed, &names[i]);
            }
            let mut out = Vec::with_capacity(want);
            let mut round = 0;
            while out.len() < want {
                let take = (want - out.len()).min(frames.len());
                let picked = subset(frames.clone(), take, seed.wrapping_add(round), &names[i]);
                out.extend(picked.into_iter().map(|mut f| {
                    if round > 0 {
                        f.id = format!("{}#r{round}", f.id);
                    }
                    f
                }));
                round += 1;
            }
            out
        })
        .collect()
}

/// Every frame `repeat` times in a row, the copies with ids `<id>#d<k>` (k >= 1), so their
/// perturbations and crops differ.
pub fn repeat(frames: Vec<FrameRef>, repeat: usize) -> Vec<FrameRef> {
    if repeat <= 1 {
        return frames;
    }
    let mut out = Vec::with_capacity(frames.len() * repeat);
    for f in frames {
        let copies: Vec<FrameRef> = (1..repeat).map(|k| FrameRef { id: format!("{}#d{k}", f.id), ..f.clone() }).collect();
        out.push(f);
        out.extend(copies);
    }
    out
}

/// The id of the frame a copy was made of (the id itself for an original).
fn original_id(id: &str) -> &str {
    id.split_once('#').map_or(id, |(a, _)| a)
}

/// Whether a frame id is a copy of another (a mix's repeat `#r<k>` or a `repeat` copy
/// `#d<k>`): the same depth read again, which an evaluation scores once.
pub fn is_copy(id: &str) -> bool {
    id.contains('#')
}

/// Whether a frame is held out under this source's selection: in one of its
/// `held_out_scenes`, or else by the random split of scenes.
pub fn held_out_by(sel: &Selection, seed: u64, source: &str, id: &str, fraction: f64) -> bool {
    match &sel.held_out_scenes {
        Some(scenes) => scenes.iter().any(|s| in_scene(id, s)),
        None => is_held_out(seed, source, id, fraction),
    }
}

/// Whether frame `id` (a copy's too) lies in the folder `scene` of its source.
pub fn in_scene(id: &str, scene: &str) -> bool {
    original_id(id).strip_prefix(scene).is_some_and(|rest| rest.starts_with('/'))
}

/// The scene a frame belongs to, for splitting: its id's folder (Taskonomy building,
/// ScanNet scene, Ken Burns scene folder), or the id itself when it has no folder
/// (generated sources, where every frame is its own scene).
pub fn scene_of(id: &str) -> &str {
    let id = original_id(id);
    id.rsplit_once('/').map_or(id, |(dir, _)| dir)
}

/// Whether a frame is held out for validation: scenes, not frames, are split, so
/// near-duplicate frames of one scene never straddle the split.
pub fn is_held_out(seed: u64, source: &str, id: &str, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    let r = rank(seed, source, scene_of(id), b"split");
    (r as f64 / u64::MAX as f64) < fraction
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(n: usize) -> Vec<FrameRef> {
        (0..n).map(|i| FrameRef { id: format!("scene{}/{i}", i / 10), path: PathBuf::new(), offset: 0 }).collect()
    }

    #[test]
    fn crop_windows_are_reproducible_and_inside_the_frame() {
        let centre = Selection { crop: Some([0.5, 0.9]), ..Default::default() };
        let anywhere = Selection { crop_position: CropPosition::Anywhere, ..centre.clone() };
        assert_eq!(Selection::default().crop_window(640, 480, 0, "s", "a"), None);
        for id in ["a", "b", "c", "d"] {
            let w = centre.crop_window(640, 480, 3, "s", id).unwrap();
            assert_eq!(w, centre.crop_window(640, 480, 3, "s", id).unwrap());
            assert!((320..=576).contains(&w.width) && (w.width as f64 / 640.0 - w.height as f64 / 480.0).abs() < 0.01);
            assert_eq!((w.x, w.y), ((640 - w.width) / 2, (480 - w.height) / 2));
            let a = anywhere.crop_window(640, 480, 3, "s", id).unwrap();
            assert!(a.x + a.width <= 640 && a.y + a.height <= 480);
        }
        assert!(Selection { crop: Some([0.6, 1.2]), ..Default::default() }.validate("s").unwrap_err().contains("crop"));
    }

    #[test]
    fn step_fraction_and_cap_are_reproducible_ordered_subsets() {
        let sel = Selection { step: 2, fraction: Some(0.5), ..Default::default() };
        let a = select(frames(100), &sel, 1, "s").unwrap();
        assert_eq!(a.len(), 25);
        assert_eq!(a, select(frames(100), &sel, 1, "s").unwrap());
        assert_ne!(a, select(frames(100), &sel, 2, "s").unwrap());
        let idx: Vec<usize> = a.iter().map(|f| f.id.rsplit('/').next().unwrap().parse().unwrap()).collect();
        assert!(idx.windows(2).all(|w| w[0] < w[1]) && idx.iter().all(|i| i % 2 == 0));
        let capped = select(frames(100), &Selection { max_frames: Some(7), ..Default::default() }, 1, "s").unwrap();
        assert_eq!(capped.len(), 7);
    }

    #[test]
    fn mix_follows_weights_and_repeats_small_sources() {
        let names = vec!["a".to_string(), "b".to_string()];
        let m = mix(vec![frames(100), frames(10)], &[3.0, 1.0], 40, 0, &names);
        assert_eq!((m[0].len(), m[1].len()), (30, 10));
        let m = mix(vec![frames(100), frames(4)], &[1.0, 1.0], 20, 0, &names);
        assert_eq!(m[1].len(), 10);
        let ids: HashSet<&str> = m[1].iter().map(|f| f.id.as_str()).collect();
        assert_eq!(ids.len(), 10, "repeats have distinct ids");
    }

    #[test]
    fn repeats_are_distinct_copies_on_one_side_of_the_split() {
        let r = repeat(frames(3), 3);
        let ids: Vec<&str> = r.iter().map(|f| f.id.as_str()).collect();
        assert_eq!(ids, ["scene0/0", "scene0/0#d1", "scene0/0#d2", "scene0/1", "scene0/1#d1", "scene0/1#d2", "scene0/2", "scene0/2#d1", "scene0/2#d2"]);
        assert_eq!(repeat(frames(3), 1), frames(3));
        assert_eq!(ids.iter().filter(|i| !is_copy(i)).count(), 3);
        // A copy goes where its frame goes, by the random split and by name.
        let named = Selection { held_out_scenes: Some(vec!["tum-fr1xyz".into()]), ..Default::default() };
        for id in ["tum-fr1xyz/seq-01/frame-000001", "tum-fr1xyz/seq-01/frame-000001#d2"] {
            assert!(held_out_by(&named, 0, "s", id, 0.0), "{id}");
        }
        for id in ["tum-fr1xyz2/seq-01/frame-000001", "tum-fr1xyz", "d435/seq-01/frame-000001"] {
            assert!(!held_out_by(&named, 0, "s", id, 0.9), "{id}");
        }
        assert!(in_scene("a/seq-02/f#d1", "a/seq-02") && !in_scene("a/seq-02/f", "a/seq-0"));
        for f in frames(200) {
            let copy = format!("{}#d1", f.id);
            assert_eq!(held_out_by(&Selection::default(), 7, "s", &f.id, 0.3), held_out_by(&Selection::default(), 7, "s", &copy, 0.3));
        }
        let bad = |sel: Selection| sel.validate("s").unwrap_err();
        assert!(bad(Selection { repeat: 0, ..Default::default() }).contains("repeat"));
        assert!(bad(Selection { held_out_scenes: Some(vec!["tum/".into()]), ..Default::default() }).contains("held_out_scenes"));
    }

    #[test]
    fn split_is_by_scene() {
        let held: Vec<bool> = frames(1000).iter().map(|f| is_held_out(5, "s", &f.id, 0.3)).collect();
        for scene in held.chunks(10) {
            assert!(scene.iter().all(|&h| h == scene[0]), "a scene straddles the split");
        }
        let n = held.chunks(10).filter(|s| s[0]).count();
        assert!((15..=45).contains(&n), "{n} of 100 scenes held out");
        assert_eq!(scene_of("room-000001"), "room-000001");
        assert_eq!(scene_of("bldg/point_1_view_2#r1"), "bldg");
    }
}
