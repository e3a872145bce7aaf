//! Focal and shift from the geometry alone: no training, no network.
//!
//! Rooms, streets and furniture are mostly planes at right angles. A wrong depth shift
//! bends planes (a plane's points r (z + e) no longer lie on one plane unless e = 0, for rays
//! r), while a wrong focal keeps them planar but changes the angles between them: unprojecting
//! with f0 instead of the true f scales x and y by k = f0 / f against z, so a true normal n
//! appears as n' ~ (k nx, k ny, nz), and two planes that are orthogonal in the truth satisfy
//! (n1x n2x + n1y n2y) / k^2 + n1z n2z = 0 in the wrong cloud's normals. So:
//!
//! 1. planes are found by RANSAC on a subsampled cloud (local three-point samples, then a
//!    least-squares refit of each plane's inliers; `samples`, its noise read off the map
//!    by `noise`);
//! 2. the shift is the one that makes those regions flattest (their summed squared
//!    thickness, relative to their depth, over a grid and then a golden-section search;
//!    the planes are found again at the new shift, a few rounds). A disparity map's shift
//!    keeps planes planar but tilts them, so there it is the one that makes the planes
//!    most nearly parallel or orthogonal (`shift`);
//! 3. the focal ratio k = f_input / f_true (`focal`) solves the orthogonality equation for each pair of
//!    plane orientations (fragments of one plane and parallel planes vote once), and the
//!    value that makes the most (area-weighted) pairs orthogonal wins; pairs whose angle
//!    barely moves with k (both planes parallel to the optical axis, or facing the camera)
//!    do not vote.
//!
//! The solver gives up ([`Solution::focal_ok`] false) when no well-conditioned pair agrees:
//! one wall, a floor alone, a top-down view of a table.

use serde::Serialize;

use crate::geometry::camera::Intrinsics;
use crate::sample::NetworkMap;

mod focal;
mod noise;
mod samples;
mod shift;

use focal::{orthogonal_focal, FocalVote};
pub use noise::Noise;
use samples::Samples;
use shift::{flattest_planes, squarest_planes};

/// Settings of the solver; the defaults suit maps of any size (they are subsampled).
#[derive(Clone, Debug)]
pub struct PlaneOptions {
    /// Samples along the longer image side (the map is subsampled to this grid).
    pub grid: usize,
    /// Planes looked for at most, largest first.
    pub max_planes: usize,
    /// A plane must hold at least this share of the samples.
    pub min_share: f64,
    /// Inlier distance, relative to the point's depth, at first; it halves each round down
    /// to `min_tolerance` (real sensors' noise: a tighter one breaks a noisy plane into
    /// fragments).
    pub tolerance: f64,
    pub min_tolerance: f64,
    /// Three-point hypotheses per plane.
    pub hypotheses: usize,
    /// Shift / plane rounds.
    pub rounds: usize,
    /// Angles within this many degrees of 90 count as orthogonal.
    pub angle_tolerance_deg: f64,
    /// A pair votes only if its angle changes by at least this many degrees when k changes
    /// by 10 % (otherwise its equation says little about k).
    pub min_sensitivity_deg: f64,
    /// Orientation pairs that must agree for the focal to be trusted (a room corner seen
    /// with its floor gives one: the floor is often too level to vote).
    pub min_pairs: usize,
    /// Seed of the RANSAC draws (the same map gives the same answer).
    pub seed: u64,
    /// Inliers lie within this many standard deviations of the map's own depth noise at
    /// their depth (estimated from the map, [`Noise`]), when that is wider than the relative
    /// tolerance: a sensor's noise grows with depth (Kinect-class: with its square), so a
    /// fixed relative floor breaks far planes into fragments.
    pub noise_sigmas: f64,
    /// The bend ratio (flatness of the planes unshifted over their flatness at the found
    /// shift) at which the found shift is applied in full; at 1 (the map is as flat as
    /// given) none of it is, in between a share (see [`Solution::shift_confidence`]).
    pub full_bend: f64,
    /// For a disparity map the ratio is the planes' Manhattan cost (`shift`) as given over
    /// at the found shift; the shift confidence is 0 up to this gain and 1 from twice it.
    /// Measured on held-out renders and real frames of five sensors together
    /// (`docs/disparity.md`): right shifts gained a median of 300x, those found in maps that
    /// needed none mostly 2-7x.
    pub disparity_gain: f64,
}

impl Default for PlaneOptions {
    fn default() -> Self {
        Self {
            grid: 96,
            max_planes: 8,
            min_share: 0.02,
            tolerance: 0.02,
            min_tolerance: 0.004,
            hypotheses: 300,
            rounds: 5,
            angle_tolerance_deg: 3.0,
            min_sensitivity_deg: 1.0,
            min_pairs: 1,
            seed: 0,
            noise_sigmas: 3.0,
            full_bend: 2.0,
            disparity_gain: 4.0,
        }
    }
}

/// A plane found in the cloud: unit normal n and offset d (n . x = d), the samples on it.
#[derive(Clone, Debug, Serialize)]
pub struct FoundPlane {
    pub normal: [f64; 3],
    pub offset: f64,
    /// Share of the samples.
    pub share: f64,
    /// RMS distance of its samples to the plane, relative to their mean depth.
    pub thickness: f64,
    #[serde(skip)]
    members: Vec<u32>,
    /// Variance of the members' normalised depth (plus a floor: a wall facing the camera
    /// has none), the scale of `flatness`.
    #[serde(skip)]
    depth_variance: f64,
}

/// What the solver found.
#[derive(Clone, Debug, Serialize)]
pub struct Solution {
    /// The shift T in normalised-depth units (subtracted: d = N(p) - T).
    pub shift: f64,
    /// k = f_input / f_true (the focal network's convention: the focal divides by it).
    pub focal_ratio: f64,
    /// Whether enough plane pairs agree on `focal_ratio`.
    pub focal_ok: bool,
    /// Whether the planes constrain the shift (some plane is oblique enough to bend).
    pub shift_ok: bool,
    /// Pairs of plane orientations that agree on the chosen focal, and how many voted at all.
    pub agreeing_pairs: usize,
    pub voting_pairs: usize,
    /// The focal found, in pixels of the map (the ratio to any initial focal f0 is
    /// f0 / focal_px); the reference cloud's focal when `focal_ok` is false.
    pub focal_px: f64,
    /// How sure the solver is of its focal, in [0, 1]: the product of the share of the voting
    /// weight that agrees (`agreement`), the margin over the best rival focal more than 15 %
    /// away (`margin`), the agreeing planes' area (`agreeing_area`, saturating at a quarter of
    /// the map) and the independent confirmations (1 - 2^-pairs: one pair always agrees with
    /// itself). 0 when no pair agrees.
    pub focal_confidence: f64,
    pub agreement: f64,
    pub margin: f64,
    pub agreeing_area: f64,
    /// How much flatter the planes are at the found shift than unshifted (flatness at 0 over
    /// flatness at `shift`; 1: the map is as flat as given).
    pub bend: f64,
    /// How sure the solver is that the map needs its shift, in [0, 1]: 0 where the shift is
    /// not constrained (`shift_ok` false) or the map is as flat as given, rising linearly
    /// with the bend ratio to 1 at [`PlaneOptions::full_bend`] (disparity maps: from 0 at
    /// [`PlaneOptions::disparity_gain`] to 1 at twice it).
    pub shift_confidence: f64,
    /// The shift the planes justify: `shift` times `shift_confidence` (a map whose planes are
    /// as flat unshifted keeps its depth).
    pub shift_justified: f64,
    /// The map's relative depth noise (sd over depth) at its median depth, as estimated.
    pub noise_rel: f64,
    pub planes: Vec<FoundPlane>,
    /// The final planes' flatness over the searched shifts, (shift, flatness) in increasing
    /// shift: how any proposed shift (a network's) bends or flattens them. Empty without
    /// planes.
    #[serde(skip)]
    pub profile: Vec<[f64; 2]>,
}

/// Solves a map's shift and focal ratio from its planes, seen with the initial intrinsics
/// `k0`, with shifts searched in `shift_bounds` (lowest, highest).
///
/// In exact arithmetic the answer does not depend on `k0` (a wrong focal maps planes to
/// planes), but the plane search measures distances in the distorted cloud, so its answer
/// would drift with the initial guess. It therefore always works in the cloud seen with a
/// 60-degree vertical FOV (`k0`'s principal point and aspect kept) and returns the ratio to
/// `k0`'s focal: the same focal from any initial guess.
pub fn solve(map: &NetworkMap, k0: &Intrinsics, shift_bounds: [f64; 2], o: &PlaneOptions) -> Solution {
    let f = crate::geometry::camera::focal_from_fov(REFERENCE_FOV_DEG, map.height);
    let k_ref = Intrinsics { fx: f * k0.fx / k0.fy, fy: f, ..*k0 };
    let sol = solve_once(map, &k_ref, shift_bounds, o);
    // Found focal: f / a_ref; its ratio to k0's: k0.fy / (f / a_ref).
    let focal_px = f / sol.focal_ratio;
    Solution { focal_ratio: if sol.focal_ok { k0.fy / focal_px } else { 1.0 }, focal_px, ..sol }
}

impl Solution {
    /// The planes' flatness at shift `t` (interpolated in [`Solution::profile`]; None without
    /// planes or outside the searched shifts).
    pub fn flatness_at(&self, t: f64) -> Option<f64> {
        profile_at(&self.profile, t)
    }

    /// The flattest the planes get between the map as given (shift 0) and a shift `t`, and
    /// where (see [`flattest_in`]).
    pub fn flattest_between(&self, t: f64) -> Option<(f64, f64)> {
        flattest_in(&self.profile, t)
    }

    /// Whether the planes are flattest at the lowest shift searched: where the map as given
    /// is also the flattest between 0 and a proposal, the planes only get flatter past 0
    /// toward the search's bound and have no minimum to judge the proposal by (on real maps
    /// mostly narrow crops, where a few planes fill the view).
    pub fn flattest_at_lowest_shift(&self) -> bool {
        flattest_at_lowest(&self.profile)
    }

    /// The same answer seen from another initial focal `f0` (pixels): the solver works in
    /// its reference cloud, so only the ratio changes.
    pub fn seen_from(&self, f0: f64) -> Solution {
        Solution { focal_ratio: if self.focal_ok { f0 / self.focal_px } else { 1.0 }, ..self.clone() }
    }
}

/// The minimum of a flatness profile over its points between 0 and `t` and at `t` itself
/// (interpolated), with its shift; of equal values the one nearest 0. None where the profile
/// does not reach `t`.
fn flattest_in(profile: &[[f64; 2]], t: f64) -> Option<(f64, f64)> {
    let (lo, hi) = (t.min(0.0), t.max(0.0));
    let mut best: Option<(f64, f64)> = None;
    let mut consider = |f: f64, at: f64| {
        if f.is_finite() && best.is_none_or(|(b, a): (f64, f64)| f < b || (f == b && at.abs() < a.abs())) {
            best = Some((f, at));
        }
    };
    for &[at, f] in profile.iter().filter(|q| q[0] >= lo && q[0] <= hi) {
        consider(f, at);
    }
    consider(profile_at(profile, t)?, t);
    best
}

/// Whether a flatness profile's minimum is at its lowest shift (see
/// [`Solution::flattest_at_lowest_shift`]); false without points.
fn flattest_at_lowest(profile: &[[f64; 2]]) -> bool {
    let Some(lowest) = profile.first().map(|q| q[0]) else { return false };
    let best = profile.iter().min_by(|a, b| a[1].total_cmp(&b[1])).expect("a profile with points");
    // Two searched shifts can differ in their last bits only (the grid's end and the
    // golden-section search's).
    best[0] - lowest <= 1e-9 * (1.0 + lowest.abs())
}

/// A flatness profile's value at `t`: exact at its points, linear between them; None without
/// points or outside them.
fn profile_at(profile: &[[f64; 2]], t: f64) -> Option<f64> {
    let i = profile.partition_point(|q| q[0] < t);
    if i == profile.len() {
        return None;
    }
    let b = profile[i];
    if b[0] == t || i == 0 {
        return (b[0] == t).then_some(b[1]);
    }
    let a = profile[i - 1];
    let f = (t - a[0]) / (b[0] - a[0]);
    Some(if a[1].is_finite() && b[1].is_finite() { a[1] + f * (b[1] - a[1]) } else { f64::INFINITY })
}

/// The vertical FOV of the cloud the solver searches (see [`solve`]).
pub const REFERENCE_FOV_DEG: f64 = 60.0;

fn solve_once(map: &NetworkMap, k0: &Intrinsics, shift_bounds: [f64; 2], o: &PlaneOptions) -> Solution {
    let s = Samples::of(map, k0, o.grid);
    let mut rng = crate::util::seed::rng(o.seed, &[b"planes"]);
    let (t, planes, shift_ok, profile) = match s.disparity_median {
        None => flattest_planes(&s, shift_bounds, o, &mut rng),
        Some(_) => squarest_planes(&s, shift_bounds, o, &mut rng),
    };
    let vote = orthogonal_focal(&planes, o).unwrap_or(FocalVote { k: 1.0, agreeing: 0, voting: 0, agreement: 0.0, margin: 0.0, area: 0.0 });
    let focal_ok = vote.agreeing >= o.min_pairs;
    let focal_confidence = if focal_ok { vote.agreement * vote.margin * (vote.area / 0.25).min(1.0) * (1.0 - 0.5f64.powi(vote.agreeing as i32)) } else { 0.0 };
    // Do no harm: how much flatter the shift makes the planes than the map as given.
    let bend = match (profile_at(&profile, 0.0), profile_at(&profile, t)) {
        // A floor far below any sensor's noise (thickness 3e-5 of the planes' depth spread)
        // keeps rounding on noise-free planes from reading as a bend.
        (Some(f0), Some(ft)) => ((f0 + 1e-9) / (ft + 1e-9)).max(1.0),
        _ => f64::INFINITY,
    };
    let shift_confidence = match (shift_ok, s.disparity_median) {
        (false, _) => 0.0,
        (true, None) => ((bend - 1.0) / (o.full_bend - 1.0).max(1e-9)).clamp(0.0, 1.0),
        (true, Some(_)) => (bend / o.disparity_gain.max(1e-9) - 1.0).clamp(0.0, 1.0),
    };
    Solution {
        shift: t,
        focal_ratio: vote.k,
        focal_ok,
        shift_ok,
        agreeing_pairs: vote.agreeing,
        voting_pairs: vote.voting,
        focal_px: k0.fy,
        focal_confidence,
        agreement: vote.agreement,
        margin: vote.margin,
        agreeing_area: vote.area,
        bend,
        shift_confidence,
        shift_justified: t * shift_confidence,
        noise_rel: s.noise.relative(),
        planes,
        profile,
    }
}

#[cfg(test)]
mod tests {
    use super::focal::true_angle;
    use super::*;
    use crate::render::boxrooms::{BoxRoomsConfig, RoomView};
    use crate::sample::network_map;
    use crate::sample::MapKind;
    use nalgebra::Vector3;
    use rand::RngExt;

    #[test]
    fn the_flattest_shift_between_0_and_a_proposal_is_the_profiles_minimum_there() {
        // Flattest at 0.3: a proposal beyond it stops there, one short of it stays, and a
        // proposal on the other side of 0 is left as given (0).
        let profile: Vec<[f64; 2]> = (0..=20).map(|i| -0.5 + 0.05 * i as f64).map(|t| [t, 1.0 + (t - 0.3).powi(2)]).collect();
        let (f, at) = flattest_in(&profile, 0.5).unwrap();
        assert!((at - 0.3).abs() < 1e-12 && (f - 1.0).abs() < 1e-12, "{at} {f}");
        let (f, at) = flattest_in(&profile, 0.12).unwrap();
        assert!((at - 0.12).abs() < 1e-12 && (f - (1.0 + 0.18f64.powi(2))).abs() < 1e-3, "{at} {f}");
        assert_eq!(flattest_in(&profile, -0.2).unwrap().1, 0.0);
        // Flat everywhere: the tie goes to the map as given; beyond the profile: no answer.
        let flat: Vec<[f64; 2]> = (0..=4).map(|i| [-0.2 + 0.1 * i as f64, 2.0]).collect();
        assert_eq!(flattest_in(&flat, 0.15), Some((2.0, 0.0)));
        assert_eq!(flattest_in(&flat, 0.5), None);
    }

    #[test]
    fn planes_flattest_at_the_lowest_shift_searched_are_told_apart() {
        // Flatter and flatter toward -1, with the search's two nearly equal first shifts.
        let mut falling: Vec<[f64; 2]> = vec![[-1.0, 1.0], [-1.0 + 6e-12, 1.0 + 1e-12]];
        falling.extend((1..=20).map(|i| -1.0 + 0.075 * i as f64).map(|t| [t, 2.0 + t]));
        assert!(flattest_at_lowest(&falling));
        // A minimum inside the range, or at its top: the planes judge.
        let inside: Vec<[f64; 2]> = (0..=20).map(|i| -1.0 + 0.075 * i as f64).map(|t| [t, 1.0 + (t - 0.3).powi(2)]).collect();
        assert!(!flattest_at_lowest(&inside));
        let rising: Vec<[f64; 2]> = (0..=20).map(|i| -1.0 + 0.075 * i as f64).map(|t| [t, 1.0 - t]).collect();
        assert!(!flattest_at_lowest(&rising));
        assert!(!flattest_at_lowest(&[]));
    }

    /// A box room, its depth shifted by `shift` and seen with the focal scaled by k.
    fn case(index: usize, shift: f64, k: f64) -> (Solution, f64, f64) {
        let cfg = BoxRoomsConfig::default();
        let view = RoomView::generate(&cfg, index);
        let depth = view.render_depth();
        let p: Vec<f32> = depth.iter().map(|&d| (d as f64 + shift) as f32).collect();
        let map = network_map(&p, view.width, view.height, &crate::factory::config::BuildConfig::defaults().normalisation, 0.0).unwrap();
        let k0 = view.intrinsics.with_focal_scaled(k);
        let truth = map.norm.target_for(shift);
        let sol = solve(&map, &k0, [-2.0, 0.9 * map.range.0 as f64], &PlaneOptions::default());
        (sol, truth, k)
    }

    #[test]
    fn recovers_a_box_rooms_focal_and_shift() {
        let mut solved = 0;
        for (index, shift, k) in [(3, 1.5, 1.3), (7, -0.4, 0.7), (11, 0.8, 1.0), (19, 2.0, 1.6)] {
            let (sol, truth, k) = case(index, shift, k);
            if !sol.focal_ok {
                continue;
            }
            solved += 1;
            assert!((sol.shift - truth).abs() < 1e-3, "room {index}: shift {} vs {truth}", sol.shift);
            assert!((sol.focal_ratio / k - 1.0).abs() < 1e-3, "room {index}: k {} vs {k} ({} planes)", sol.focal_ratio, sol.planes.len());
            assert!(sol.focal_confidence > 0.0 && sol.focal_confidence <= 1.0, "room {index}: {}", sol.focal_confidence);
            // The same answer from another initial focal: only the ratio moves.
            let other = sol.seen_from(2.0 * sol.focal_px);
            assert!((other.focal_ratio - 2.0).abs() < 1e-12);
        }
        assert!(solved >= 3, "only {solved} of 4 rooms solved");
    }

    #[test]
    fn recovers_a_box_rooms_focal_and_disparity_shift() {
        // The room's disparity q = 1 / d + c, seen with the focal scaled by k: the solver
        // searches the depth the shifted disparity implies and finds c and k.
        let mut normalisation = crate::factory::config::BuildConfig::defaults().normalisation;
        (normalisation.map, normalisation.mode) = (MapKind::Disparity, crate::sample::NormMode::Median);
        let mut solved = 0;
        for (index, share, k) in [(3, 0.5, 1.3), (7, -0.2, 0.7), (11, 0.9, 1.0), (19, 0.3, 1.2), (5, 0.6, 0.8), (11, 0.0, 1.1)] {
            let view = RoomView::generate(&BoxRoomsConfig::default(), index);
            let q: Vec<f32> = view.render_depth().iter().map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 }).collect();
            let c = share * crate::sample::percentile(&q, 0.5);
            let q: Vec<f32> = q.iter().map(|&v| if v > 0.0 && v as f64 + c > 0.0 { (v as f64 + c) as f32 } else { 0.0 }).collect();
            let map = network_map(&q, view.width, view.height, &normalisation, 0.0).unwrap();
            let truth = map.norm.target_for(c);
            let sol = solve(&map, &view.intrinsics.with_focal_scaled(k), [-1.0, 0.9 * map.low as f64], &PlaneOptions::default());
            if !sol.shift_ok {
                assert!(sol.shift_justified == 0.0, "room {index}: an unconstrained shift is not applied");
                continue;
            }
            solved += 1;
            assert!((sol.shift - truth).abs() < 1e-3, "room {index}: shift {} vs {truth}", sol.shift);
            assert!(sol.shift_confidence > 0.9, "room {index}: bend {}", sol.bend);
            // The focal follows the found shift, whose small error the tilt amplifies.
            assert!(sol.focal_ok && (sol.focal_ratio / k - 1.0).abs() < 5e-3, "room {index}: k {} vs {k}", sol.focal_ratio);
        }
        assert!(solved >= 4, "only {solved} of 6 rooms solved");
    }

    #[test]
    fn a_map_that_needs_no_shift_keeps_its_depth() {
        // Unshifted, the planes are as flat as given: no confidence in a shift, none applied.
        // Shifted, the bend is large: the whole shift is justified.
        let mut judged = 0;
        for index in [3, 11, 19] {
            let (sol, truth, _) = case(index, 0.0, 1.0);
            assert!(sol.bend < 1.05, "room {index}: bend {} at b = 0", sol.bend);
            assert!(sol.shift_justified.abs() < 1e-3, "room {index}: {} (truth {truth})", sol.shift_justified);
            let (sol, truth, _) = case(index, 1.5, 1.0);
            if sol.shift_ok {
                judged += 1;
                assert_eq!(sol.shift_confidence, 1.0, "room {index}: bend {}", sol.bend);
                assert!((sol.shift_justified - truth).abs() < 1e-3, "room {index}: {} vs {truth}", sol.shift_justified);
            }
        }
        assert!(judged >= 2, "the planes constrained the shift in {judged} of 3 rooms");
    }

    #[test]
    fn noise_is_read_off_the_map_and_grows_with_depth() {
        // A fronto-parallel ramp of depths 1..3 with noise of sd 0.002 z^2 (Kinect-like):
        // the estimate follows the square law within 20 % at each quartile.
        let (w, h) = (200, 200);
        let mut rng = crate::util::seed::rng(7, &[b"noise"]);
        let mut dn = Vec::with_capacity(w * h);
        for v in 0..h {
            for _ in 0..w {
                let z = 1.0 + 2.0 * v as f64 / h as f64;
                // A sum of 12 uniforms: close to normal, sd 1.
                let g: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
                dn.push((z + 0.002 * z * z * g) as f32);
            }
        }
        let map = NetworkMap { width: w, height: h, dn, range: (1.0, 3.0), ..Default::default() };
        let noise = Noise::of(&map, 2);
        for z in [1.3, 2.0, 2.7] {
            let (got, want) = (noise.at(z), 0.002 * z * z);
            assert!((got / want - 1.0).abs() < 0.2, "sd at {z}: {got} vs {want}");
        }
        assert!((noise.relative() / (0.002 * noise.depth[2]) - 1.0).abs() < 0.2, "{}", noise.relative());
        // A noise-free plane has none.
        let flat = NetworkMap { width: w, height: h, dn: vec![2.0; w * h], range: (2.0, 2.0), ..Default::default() };
        assert_eq!(Noise::of(&flat, 2).at(2.0), 0.0);
    }

    #[test]
    fn declines_a_view_without_orthogonal_pairs() {
        // Room 7's view holds one wall and box faces parallel to it: no pair constrains k.
        let (sol, truth, _) = case(7, -0.4, 0.7);
        assert!(!sol.focal_ok && sol.agreeing_pairs == 0, "{sol:?}");
        assert_eq!((sol.focal_ratio, sol.focal_confidence), (1.0, 0.0));
        // The shift still follows from the bent planes.
        assert!((sol.shift - truth).abs() < 1e-3, "{} vs {truth}", sol.shift);
    }

    #[test]
    fn orthogonality_equation() {
        // Two orthogonal planes (a room corner seen at 45 degrees), seen with k = 1.5: the
        // normals in the wrong cloud are (k nx, k ny, nz) normalised.
        let k = 1.5;
        let wrong = |n: [f64; 3]| {
            let v = Vector3::new(k * n[0], k * n[1], n[2]).normalize();
            FoundPlane { normal: [v.x, v.y, v.z], offset: 1.0, share: 0.4, thickness: 0.0, members: Vec::new(), depth_variance: 1.0 }
        };
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let planes = vec![wrong([s, 0.0, -s]), wrong([-s, 0.0, -s]), wrong([0.0, -1.0, 0.0])];
        let vote = orthogonal_focal(&planes, &PlaneOptions::default()).unwrap();
        assert!((vote.k - k).abs() < 1e-9, "{}", vote.k);
        assert_eq!(vote.agreeing, 1, "the floor pairs do not depend on k");
        assert_eq!((vote.agreement, vote.margin), (1.0, 1.0), "one voting pair, no rival");
        assert!((vote.area - 0.8).abs() < 1e-12, "the two walls: {}", vote.area);
        assert!((true_angle(&planes[0].normal, &planes[1].normal, k) - 90.0).abs() < 1e-9);
    }
}
