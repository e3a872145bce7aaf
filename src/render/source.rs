//! Rendered scenes as a source: `kind = "scene"` renders frames of a scene file in memory
//! (nothing is written), so a build can train on synthetic data without image files.

use std::path::PathBuf;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::render::{render_frame, Scene};
use crate::sources::frame::{Frame, FrameError};
use crate::sources::{FrameRef, Source, SourceError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSourceConfig {
    /// Scene file (scenes/*.toml).
    pub path: PathBuf,
    #[serde(default = "default_count")]
    pub count: usize,
    /// Render seed: (scene file, seed, index) determines each frame.
    #[serde(default)]
    pub seed: u64,
    /// Name in reports and the store (default: the scene file's stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Overrides of the scene file's `[camera]` FOV (horizontal, degrees): its range, how it
    /// is drawn (`uniform` or `log-uniform`) and a list of FOVs to draw from instead. A knob
    /// for augmentation studies; absent keys keep the scene file's values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_deg: Option<[f32; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_distribution: Option<crate::render::viewpoint::FovDistribution>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_list_deg: Option<Vec<f32>>,
}

fn default_count() -> usize {
    100
}

pub struct SceneSource {
    cfg: SceneSourceConfig,
    name: String,
    scene: OnceLock<Result<Scene, String>>,
}

impl SceneSource {
    pub fn new(cfg: SceneSourceConfig) -> Self {
        let stem = cfg.path.file_stem().map_or("scene".into(), |s| s.to_string_lossy().to_string());
        let name = cfg.name.clone().unwrap_or(stem);
        Self { cfg, name, scene: OnceLock::new() }
    }

    fn scene(&self) -> Result<&Scene, String> {
        self.scene
            .get_or_init(|| {
                let mut scene = Scene::load(&self.cfg.path).map_err(|e| e.to_string())?;
                let c = &mut scene.file.camera;
                if let Some(r) = self.cfg.fov_deg {
                    c.fov_deg = r;
                }
                if let Some(d) = self.cfg.fov_distribution {
                    c.fov_distribution = d;
                }
                if let Some(l) = &self.cfg.fov_list_deg {
                    c.fov_list_deg = l.clone();
                }
                c.validate().map_err(|e| format!("{e} (with the source's FOV overrides): {}", self.cfg.path.display()))?;
                Ok(scene)
            })
            .as_ref()
            .map_err(Clone::clone)
    }
}

impl Source for SceneSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn list_counting(&self, _seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        self.scene().map_err(SourceError::Config)?;
        Ok((0..self.cfg.count).map(|i| FrameRef { id: format!("{i:05}"), path: self.cfg.path.clone(), offset: 0 }).collect())
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let scene = self.scene().map_err(|e| FrameError::new(&self.cfg.path, e))?;
        // Repeats in a mix carry a "#r<k>" suffix: same frame, other perturbations.
        let index: usize =
            frame.id.split('#').next().unwrap_or_default().parse().map_err(|_| FrameError::new(&self.cfg.path, format!("bad frame id '{}'", frame.id)))?;
        let r = render_frame(scene, self.cfg.seed, index, false).map_err(|e| FrameError::new(&e.path, e.reason))?;
        let (w, h) = (r.camera.width, r.camera.height);
        let mut f = Frame::from_depth(&self.name, &frame.id, w, h, r.depth, r.camera.intrinsics, 0.0, r.far_m, &self.cfg.path)?;
        if with_rgb {
            f.rgb = Some(r.rgb);
        }
        Ok(f)
    }
}
