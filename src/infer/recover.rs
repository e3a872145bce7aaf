//! One map's recovery: who decides the focal and the shift (the networks' passes, the
//! plane solver, or each unknown by the solver's confidence), and what comes back.

use serde::{Deserialize, Serialize};

use super::{InferError, MapKind, Pcm, Result, DEFAULT_TRUST_FOCAL};
use crate::geometry::camera::{fov_from_focal, Intrinsics};
use crate::sample::{NetworkMap, Task};

/// One pass of a recovery: a network's or the plane solver's.
#[derive(Clone, Debug, Serialize)]
pub struct Step {
    /// `focal`, `shift` (the networks) or `planes` (the solver; `voxels` is then 0).
    pub network: &'static str,
    /// The raw output: the focal ratio a (focal, planes) or the shift D (shift).
    pub output: f64,
    /// The output as used: clamped to the range the network was trained on.
    pub used: f64,
    pub focal_px: f64,
    pub shift: f64,
    /// Points the network saw (voxels, before drawing its fixed number of points).
    pub voxels: usize,
    /// The standard deviation of the output over the views (0 with one view).
    pub spread: f64,
}

/// Who decided each unknown of a recovery, and how sure it was.
#[derive(Clone, Debug, Serialize)]
pub struct Decision {
    /// `planes` (the solver's focal), `networks` (the focal passes) or `guess` (nothing
    /// moved it: the initial focal).
    pub focal: &'static str,
    /// `planes` (the shift the planes justify, 0 for a map as flat as given, or 0 where they
    /// turned the shift network's down), `networks` (the shift network's, shrunk by its
    /// spread), `networks+planes` (the shift between 0 and the network's that leaves the
    /// planes flattest) or `none`.
    pub shift: &'static str,
    /// The solver's confidences ([`crate::infer::planes::Solution::focal_confidence`],
    /// [`crate::infer::planes::Solution::shift_confidence`]); 0 where it did not run.
    pub focal_confidence: f64,
    pub shift_confidence: f64,
    /// The last shift-network pass's output and its spread over views, where it ran.
    pub network_shift: Option<f64>,
    pub network_shift_spread: Option<f64>,
    /// Why the networks were not asked (auto), e.g. a map too sparse for them.
    pub declined: Option<String>,
}

/// What the PCM recovered for one map.
#[derive(Clone, Debug, Serialize)]
pub struct Recovery {
    /// The kind of map: depth (the shift is a depth shift) or disparity (a disparity shift).
    pub map: MapKind,
    pub width: usize,
    pub height: usize,
    pub method: FocalMethod,
    pub order: Order,
    /// The last focal pass changed the focal by less than the tolerance (networks), or the
    /// solver's planes agreed (planes); the reference order counts as converged.
    pub converged: bool,
    pub initial_focal_px: f64,
    pub initial_fov_deg: f64,
    /// Every pass, in order.
    pub steps: Vec<Step>,
    /// Who decided the focal and the shift, and how sure it was.
    pub decision: Decision,
    /// The plane solver's answer, when it ran.
    pub planes: Option<crate::infer::planes::Solution>,
    /// The recovered shift T in normalised units (subtracted: N(p) - T; for a disparity
    /// map a disparity shift).
    pub shift: f64,
    /// The same shift in the input's units: depth d = p - shift_input_units, or for a
    /// disparity map corrected q = q - shift_input_units and depth = 1 / corrected q.
    pub shift_input_units: f64,
    pub focal_px: f64,
    pub fov_vertical_deg: f64,
    pub fov_horizontal_deg: f64,
    /// N(p) = (p - offset) / scale.
    pub norm_offset: f64,
    pub norm_scale: f64,
    /// Pixels pushed to non-positive depth by the shift (dropped, never set to 0).
    pub dropped_pixels: usize,
}

impl Pcm {
    /// method and order of `o` (see [`RecoverOptions`]).
    pub fn recover(&self, p: &NetworkMap, k0: &Intrinsics, o: &RecoverOptions) -> Result<Recovery> {
        self.recover_with(p, k0, o, None)
    }

    /// [`Pcm::recover`] with the plane solver's answer already known (`planes`, from
    /// [`Pcm::solve_planes`] with `o.planes`, seen from any initial focal): the solver does
    /// not depend on the initial guess, so an evaluation solves each map once.
    pub fn recover_with(&self, p: &NetworkMap, k0: &Intrinsics, o: &RecoverOptions, planes: Option<&crate::infer::planes::Solution>) -> Result<Recovery> {
        self.recover_using(p, k0, o, planes, &|task, correction, k, views| self.predict_views(task, p, correction, k, views))
    }

    /// [`Pcm::recover_with`] with the network passes answered by `passes` (task, correction,
    /// focal, views -> mean, spread, points): [`Pcm::predict_views`] on this map, or a
    /// [`crate::infer::passes`] round that batches the passes of many recoveries.
    pub fn recover_using(
        &self,
        p: &NetworkMap,
        k0: &Intrinsics,
        o: &RecoverOptions,
        planes: Option<&crate::infer::planes::Solution>,
        passes: &PassFn<'_>,
    ) -> Result<Recovery> {
        let mut steps = Vec::new();
        let uses_solver = o.focal_method != FocalMethod::Net;
        let sol = uses_solver.then(|| match planes {
            Some(s) => s.seen_from(k0.fy),
            None => self.solve_planes(p, k0, &o.planes),
        });
        let (mut k, mut shift, mut converged) = (*k0, 0.0, false);
        let mut decision = Decision {
            focal: "guess",
            shift: "none",
            focal_confidence: sol.as_ref().map_or(0.0, |s| s.focal_confidence),
            shift_confidence: sol.as_ref().map_or(0.0, |s| s.shift_confidence),
            network_shift: None,
            network_shift_spread: None,
            declined: None,
        };
        // What the solver settles before any network runs: (focal, shift) each when trusted.
        let (mut focal_fixed, mut shift_fixed) = (false, false);
        if let Some(sol) = &sol {
            let (trust_focal, trust_shift, shift_value) = match o.focal_method {
                FocalMethod::Net => unreachable!("the solver runs for the other methods"),
                // Its answers as they are: the focal where a pair agrees, the shift where the
                // planes constrain it (else the initial focal and no shift).
                FocalMethod::Planes => (sol.focal_ok, true, if sol.shift_ok { sol.shift } else { 0.0 }),
                FocalMethod::Both => (sol.focal_ok, sol.focal_ok && sol.shift_ok, sol.shift),
                // The focal where the solver is sure enough; the shift wherever the planes
                // can judge it, as much of it as they justify (none for a map as flat as given).
                FocalMethod::Auto => (sol.focal_ok && sol.focal_confidence >= o.trust_focal, sol.shift_ok, sol.shift_justified),
            };
            if trust_focal {
                k = scale_k(k0, sol.focal_ratio);
                focal_fixed = true;
                decision.focal = "planes";
            }
            if trust_shift {
                shift = shift_value.min(self.shift_cap(p));
                shift_fixed = true;
                decision.shift = if sol.shift_ok { "planes" } else { "none" };
            }
            steps.push(Step {
                network: "planes",
                output: sol.focal_ratio,
                used: if trust_focal { sol.focal_ratio } else { 1.0 },
                focal_px: k.fy,
                shift,
                voxels: 0,
                spread: 0.0,
            });
            // The solver's answer counts as converged where its focal is used.
            converged = focal_fixed;
        }
        let mut networks = match o.focal_method {
            FocalMethod::Planes => false,
            FocalMethod::Net => true,
            FocalMethod::Both | FocalMethod::Auto => !focal_fixed || !shift_fixed,
        };
        // The networks learnt from maps with depth nearly everywhere; a map with depth on a
        // small share of its pixels (a LiDAR scan) is not one they can judge.
        let valid_share = p.valid_pixels as f64 / (p.width * p.height).max(1) as f64;
        if networks && o.focal_method == FocalMethod::Auto && valid_share < o.min_network_valid {
            networks = false;
            decision.declined = Some(format!("depth on {:.1} % of the pixels, the networks want {:.0} %", 100.0 * valid_share, 100.0 * o.min_network_valid));
        }
        // The auto recovery judges the shift network by its spread over several views, and
        // averages the focal network's over several (one draw's points leave the focal noisy).
        let auto = o.focal_method == FocalMethod::Auto;
        let shift_views = if auto { self.views.max(o.shift_views) } else { self.views };
        let focal_views = if auto { self.views.max(o.focal_views) } else { self.views };
        // A shift pass gives two shifts: the one the next focal pass sees, and the one the
        // map is given if this pass is the last.
        let shift_pass = |k: &Intrinsics, steps: &mut Vec<Step>, decision: &mut Decision| -> Result<(f64, f64)> {
            let (d, sd, n) = passes(Task::Shift, 0.0, k, shift_views)?;
            let mut t = self.clamp_shift(p, d);
            let mut settled = t;
            decision.shift = "networks";
            if auto {
                // Shrink toward 0 (the map as given) as the views disagree: t^2 / (t^2 + sd^2).
                t *= t * t / (t * t + sd * sd).max(1e-300);
                settled = t;
                decision.network_shift = Some(d);
                decision.network_shift_spread = Some(sd);
                // Where the map shows planes, they judge the proposal even if they cannot fix
                // the shift themselves.
                if let (Some(sol), Some(f0)) = (&sol, sol.as_ref().and_then(|s| s.flatness_at(0.0))) {
                    // The focal passes see the proposal unless it leaves the planes less flat
                    // than as given (then the map as given; letting the proposal stand here
                    // too where the planes cannot judge it, below, moved the focal of maps
                    // that needed no correction: `docs/disparity.md`).
                    if sol.flatness_at(t).is_some_and(|ft| !(f0 >= ft)) {
                        t = 0.0;
                    }
                    // The map is given the shift between 0 and the proposal that leaves the
                    // planes flattest, and keeps its depth wherever it is within `flat_tie`
                    // of that (given to the focal passes too, this moved the focal of some
                    // real maps far: `docs/focal.md`).
                    if let Some((best, at)) = sol.flattest_between(settled) {
                        // Flattest at 0 of [0, t], but planes that only get flatter past 0
                        // toward the search's lowest shift say nothing about the proposal:
                        // it stands.
                        let flattest_at_0 = f0 <= (1.0 + o.flat_tie) * best;
                        if flattest_at_0 && (o.judge_at_bound || !sol.flattest_at_lowest_shift()) {
                            settled = 0.0;
                            decision.shift = "planes";
                        } else if !flattest_at_0 && at != settled {
                            settled = at;
                            decision.shift = "networks+planes";
                        }
                    }
                }
            }
            steps.push(Step { network: "shift", output: d, used: t, focal_px: k.fy, shift: t, voxels: n, spread: sd });
            Ok((t, settled))
        };
        // The shift the map is given after the last shift pass.
        let mut settled = None;
        if networks && focal_fixed {
            // The solver's focal, the shift network's shift.
            settled = Some(shift_pass(&k, &mut steps, &mut decision)?.1);
        } else if networks {
            // Focal, then shift, then focal again, ... (the reference stops after the second
            // focal pass); converged once a focal pass after a shift pass changes the focal by
            // less than the tolerance. A shift the solver fixed stays.
            let focal_passes = match o.order {
                Order::Reference => 2,
                Order::Converge => o.max_passes.max(2),
            };
            decision.focal = "networks";
            for pass in 0..focal_passes {
                // Focal: the output is f_input / f_true, so it divides.
                let (a, sd, n) = passes(Task::Focal, shift as f32, &k, focal_views)?;
                let a_used = a.clamp(self.focal_range[0], self.focal_range[1]);
                k = scale_k(&k, a_used);
                steps.push(Step { network: "focal", output: a, used: a_used, focal_px: k.fy, shift, voxels: n, spread: sd });
                if pass > 0 && (a_used - 1.0).abs() < o.tolerance {
                    converged = true;
                    break;
                }
                if pass + 1 == focal_passes {
                    converged = o.order == Order::Reference;
                    break;
                }
                if shift_fixed {
                    // Only the focal is left to settle; a second pass with the same shift is
                    // a plain repeat, so pass on to the next focal pass.
                    continue;
                }
                // Shift: the network sees the uncorrected map under the current focal.
                let (seen, given) = shift_pass(&k, &mut steps, &mut decision)?;
                shift = seen;
                settled = Some(given);
            }
        }
        if let Some(s) = settled {
            shift = s;
        }
        let dropped = p.dn.iter().filter(|&&z| z.is_finite() && z - (shift as f32) <= 0.0).count();
        Ok(Recovery {
            map: p.kind,
            width: p.width,
            height: p.height,
            method: o.focal_method,
            order: o.order,
            converged,
            initial_focal_px: k0.fy,
            initial_fov_deg: fov_from_focal(k0.fy, p.height),
            steps,
            decision,
            planes: sol,
            shift,
            shift_input_units: shift * p.norm.scale + p.norm.offset,
            focal_px: k.fy,
            fov_vertical_deg: fov_from_focal(k.fy, p.height),
            fov_horizontal_deg: fov_from_focal(k.fx, p.width),
            norm_offset: p.norm.offset,
            norm_scale: p.norm.scale,
            dropped_pixels: dropped,
        })
    }
}

/// A recovery's network passes: (task, correction, focal, views) -> (mean output, spread
/// over the views, points seen), as [`Pcm::predict_views`] answers them for one map.
pub type PassFn<'a> = dyn Fn(Task, f32, &Intrinsics, usize) -> Result<(f64, f64, usize)> + Sync + 'a;

/// Both focal lengths divided by the focal ratio a = f_input / f_true.
fn scale_k(k: &Intrinsics, a: f64) -> Intrinsics {
    Intrinsics { fx: k.fx / a, fy: k.fy / a, ..*k }
}

/// What recovers the focal (`pcmf infer --focal-method`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FocalMethod {
    /// The networks (focal and shift passes, see [`Order`]).
    Net,
    /// The plane solver ([`crate::infer::planes`]): focal and shift from the geometry alone; where
    /// it finds no agreeing orthogonal planes the initial focal stays.
    Planes,
    /// The solver's focal where it finds agreeing planes (with its shift, or the shift
    /// network's where the planes do not fix it), the networks elsewhere.
    Both,
    /// The default: each unknown from whoever can answer it. The focal from the solver where
    /// its confidence reaches `--trust-focal`, else the networks' passes; the shift from the
    /// planes wherever they constrain it, as much of it as their bend justifies (a map that
    /// is as flat as given keeps its depth), else the shift network's, shrunk toward 0 as its
    /// views disagree.
    Auto,
}

/// The order of the network passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// Focal, shift, focal: the reference's single round.
    Reference,
    /// Focal and shift passes until a focal pass changes the focal by less than the
    /// tolerance (or the pass limit): one focal pass corrects at most the training range of
    /// a*, so a far initial guess needs several.
    Converge,
}

/// A lower-case choice by its serde name, or a one-line error listing the choices.
fn parse_choice<T: serde::de::DeserializeOwned>(s: &str, what: &str, choices: &str) -> Result<T> {
    serde_json::from_value(serde_json::Value::String(s.into())).map_err(|_| InferError::Usage(format!("{what} '{s}': want {choices}")))
}

impl std::str::FromStr for FocalMethod {
    type Err = InferError;
    fn from_str(s: &str) -> Result<Self> {
        parse_choice(s, "focal method", "auto, net, planes or both")
    }
}

impl std::str::FromStr for Order {
    type Err = InferError;
    fn from_str(s: &str) -> Result<Self> {
        parse_choice(s, "order", "reference or converge")
    }
}

/// How [`Pcm::recover`] works.
#[derive(Clone, Debug)]
pub struct RecoverOptions {
    pub focal_method: FocalMethod,
    pub order: Order,
    /// Converged when a focal pass's |a - 1| is below this.
    pub tolerance: f64,
    /// Focal passes at most (`Order::Converge`).
    pub max_passes: usize,
    pub planes: crate::infer::planes::PlaneOptions,
    /// `Auto`: the solver's focal is used from this confidence up.
    pub trust_focal: f64,
    /// `Auto`: views the shift network's spread is measured over (at least).
    pub shift_views: usize,
    /// `Auto`: views each focal pass averages over (at least).
    pub focal_views: usize,
    /// `Auto`: the networks are asked only about maps with depth on at least this share of
    /// the pixels (the training frames have it nearly everywhere; the rest is left to the
    /// solver, or left as given).
    pub min_network_valid: f64,
    /// `Auto`: where the map shows planes, the shift network's proposal t is replaced by the
    /// shift of [0, t] that leaves them flattest, and by 0 (the map as given) where the map's
    /// planes as given are within this share of that flatness (a tie goes to the map as given).
    pub flat_tie: f64,
    /// `Auto`: the planes keep the map as given where it is the flattest of [0, t] even if
    /// they get flatter still past 0, all the way to the lowest shift searched (false: there
    /// they cannot judge and the proposal stands; true: the previous rule).
    pub judge_at_bound: bool,
}

impl Default for RecoverOptions {
    /// The auto recovery; its network passes converge to 1 % or 10 focal passes (enough to
    /// go from 20 to 70 degrees with a* clamped to 1.25 per pass).
    fn default() -> Self {
        Self {
            focal_method: FocalMethod::Auto,
            order: Order::Converge,
            tolerance: 0.01,
            max_passes: 10,
            planes: Default::default(),
            trust_focal: DEFAULT_TRUST_FOCAL,
            shift_views: 4,
            focal_views: 4,
            min_network_valid: 0.3,
            flat_tie: 0.02,
            judge_at_bound: false,
        }
    }
}

impl RecoverOptions {
    /// The networks alone, focal, shift, focal: the reference's.
    pub fn reference() -> Self {
        Self { focal_method: FocalMethod::Net, order: Order::Reference, ..Self::default() }
    }

    pub fn with_method(method: FocalMethod) -> Self {
        Self { focal_method: method, ..Self::default() }
    }
}
