//! What an evaluation keeps of each map: its figures and those of every recovery of it,
//! as written to `report.json` (`results`).

use serde::{Deserialize, Serialize};

/// One recovery of one map.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodResult {
    pub key: String,
    /// The recovered shift T (normalised units) and the scale-aligned AbsRel it leaves.
    pub target: f64,
    pub absrel: f64,
    /// From `initial_fov`: relative focal error, |vertical FOV error| (deg), the FOV found.
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
    pub recovered_fov_deg: f64,
    /// Passes run (network and solver) and whether the recovery converged (see
    /// [`crate::infer::Recovery::converged`]).
    pub passes: usize,
    pub converged: bool,
    /// The vertical FOV (deg) after each focal pass of the networks (empty where no network
    /// set the focal): with `initial_fov` and `true_fov_deg`, each pass's correction and
    /// error, so rules over the passes (stop when they wander, keep the first round) can be
    /// scored from a report without running it again.
    #[serde(default)]
    pub focal_passes_fov_deg: Vec<f64>,
    /// From each initial FOV of the sweep.
    pub sweep_rel_error: Vec<f64>,
    pub sweep_fov_error_deg: Vec<f64>,
    /// Who decided the focal and the shift (`planes`, `networks`, `guess` / `none`).
    pub focal_by: String,
    pub shift_by: String,
}

/// One evaluated map's figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameResult {
    pub source: String,
    pub id: String,
    pub crop: f64,
    pub width: usize,
    pub height: usize,
    pub true_fov_deg: f64,
    /// D* (relative) or b in metres (metric).
    pub shift_draw: f64,
    pub scale: f64,
    /// The true target T of the map after the inference normalisation, and the default
    /// recovery's.
    pub true_target: f64,
    pub predicted_target: f64,
    /// The constant predictor's T for this map (the mean training target, capped).
    pub constant_target: f64,
    /// Scale-aligned AbsRel against the truth: the input map, the default recovery's
    /// correction, the true-target correction and the constant predictor's.
    pub absrel_input: f64,
    pub absrel_corrected: f64,
    pub absrel_true_target: f64,
    pub absrel_constant: f64,
    /// Pixels with true depth that the perturbation left without data (p <= 0).
    pub lost_pixels: usize,
    /// The default recovery from `initial_fov`: relative error and |vertical FOV error| (deg).
    pub focal_rel_error: f64,
    pub fov_error_deg: f64,
    pub recovered_fov_deg: f64,
    /// Every recovery of [`super::methods`], in order.
    pub methods: Vec<MethodResult>,
    /// The plane solver's confidences for this map (see [`crate::infer::planes::Solution`]).
    pub solver_focal_confidence: f64,
    pub solver_shift_confidence: f64,
    pub solver_bend: f64,
    /// Whether the solver's planes agreed on a focal (whichever recoveries ran).
    #[serde(default)]
    pub solver_focal_ok: bool,
    /// What the default recovery's shift decision saw, to study other rules offline.
    #[serde(default)]
    pub shift_evidence: ShiftEvidence,
}

/// The evidence behind the default recovery's shift for one map: the shift network's last
/// proposal and its spread over views, the planes' flatness profile over shifts, and the
/// scale-aligned AbsRel any shift on a grid would leave (the AbsRel of a correction does not
/// depend on the focal, so a rule can be replayed on these numbers alone).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ShiftEvidence {
    pub network_shift: Option<f64>,
    pub network_spread: Option<f64>,
    /// [shift, flatness] (`crate::infer::planes::Solution::profile`).
    pub flatness: Vec<[f64; 2]>,
    /// [shift, AbsRel] for shifts from -0.3 to the map's cap in steps of 0.02.
    pub absrel_at: Vec<[f64; 2]>,
}

impl FrameResult {
    /// The recovery `key` of this map, if the evaluation ran it (`EvalOptions::methods`).
    pub fn method(&self, key: &str) -> Option<&MethodResult> {
        self.methods.iter().find(|m| m.key == key)
    }

    /// The default recovery, which every evaluation runs.
    pub fn main(&self) -> &MethodResult {
        self.method(super::MAIN).expect("every evaluation runs the default recovery")
    }
}
