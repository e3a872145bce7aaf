//! Running the evaluation: each map perturbed, recovered by every method (the plane solver
//! solved once per map) and scored; the maps in parallel, gathered into a [`Report`].

use std::path::Path;

use indicatif::ProgressStyle;
use rand::RngExt;
use rayon::prelude::*;

use super::metrics::{absrel_of_correction, absrel_of_corrections, absrel_of_map, best_constant_fov, mean};
use super::report::{reliability, FocalRow, GalleryEntry, Report, ShiftRow, SweepRow};
use super::results::{FrameResult, MethodResult, ShiftEvidence};
use super::{EvalOptions, TestShift, MAIN};
use crate::geometry::camera::{focal_from_fov, fov_from_focal, Intrinsics};
use crate::infer::planes::Solution;
use crate::infer::{Pcm, RecoverOptions, Recovery};
use crate::sample::{percentile, NetworkMap};
use crate::sources::decode::Plane;
use crate::sources::frame::Frame;
use crate::workflows::{Result, WorkflowError};

/// The centre `fraction` of a frame (width and height), with its intrinsics: the same
/// focal over a smaller image, so a narrower FOV.
pub fn crop_centre(frame: &Frame, fraction: f64) -> Frame {
    if fraction >= 1.0 {
        return frame.clone();
    }
    let (w, h) = (((frame.width as f64 * fraction).round() as usize).max(1), ((frame.height as f64 * fraction).round() as usize).max(1));
    frame.cropped((frame.width - w) / 2, (frame.height - h) / 2, w, h)
}

/// The test map of a frame: its perturbed map (of the networks' kind: depth, or disparity
/// 1 / d*) and the shift in the map's units.
pub fn perturbed_map(pcm: &Pcm, frame: &Frame, shift: &TestShift, scale: f64, rng: &mut impl rand::Rng) -> (Vec<f32>, f64, f64) {
    let mode = pcm.normalisation.mode;
    let truth = pcm.map_kind().of_depth(&frame.depth_m);
    let (s0, draw) = match shift {
        TestShift::Relative(t) => (percentile(&truth, mode.truth_quantile()), t.draw(rng)),
        TestShift::Metric([lo, hi]) => (1.0, if lo == hi { *lo } else { rng.random_range(*lo..*hi) }),
        TestShift::Share([lo, hi]) => (percentile(&truth, 0.5), if lo == hi { *lo } else { rng.random_range(*lo..*hi) }),
    };
    let p = truth.iter().map(|&d| {
        let v = scale * (d as f64 / s0 + draw);
        if d > 0.0 && v > 0.0 {
            v as f32
        } else {
            0.0
        }
    });
    (p.collect(), draw, scale * draw)
}

/// Recoveries run together (their network passes batched): more fill the batches (every
/// forward has one shape, so a round's last, thin passes cost as much as full ones), each
/// holding its map in memory meanwhile. An evaluation of fewer methods takes more maps a
/// round: 24 maps of all five methods, 120 of the default alone.
const RECOVERIES_PER_ROUND: usize = 120;

/// A test map made from a (cropped) frame, solved by the plane solver, ready to recover.
pub struct TestMap {
    frame: Frame,
    crop: f64,
    scale: f64,
    shift_draw: f64,
    true_target: f64,
    p: Vec<f32>,
    map: NetworkMap,
    /// The solver does not depend on the initial guess: solved once, reused by every
    /// method and every initial FOV of the sweep.
    solution: Solution,
}

/// The initial FOVs each method recovers a map from: the main one, then the sweep's others.
fn initial_fovs(opts: &EvalOptions) -> Vec<f64> {
    let mut fovs = vec![opts.initial_fov];
    fovs.extend(opts.initial_fovs.iter().copied().filter(|&f| f != opts.initial_fov));
    fovs
}

/// Perturbs a (cropped) frame into its test map and solves its planes.
pub fn test_map(pcm: &Pcm, frame: Frame, crop: f64, opts: &EvalOptions) -> Result<TestMap> {
    let path = Path::new(&frame.id);
    let mut rng = crate::util::seed::rng(opts.seed, &[b"eval", frame.source.as_bytes(), frame.id.as_bytes(), &crop.to_le_bytes()]);
    let [lo, hi] = opts.scale_range;
    let scale = if lo == hi { lo } else { rng.random_range(lo.ln()..hi.ln()).exp() };
    let (p, shift_draw, shift_p) = perturbed_map(pcm, &frame, &opts.shift, scale, &mut rng);
    let plane = Plane { width: frame.width, height: frame.height, data: p };
    let map = pcm.prepare(&plane, path)?;
    let true_target = map.norm.target_for(shift_p);
    let (w, h) = (frame.width, frame.height);
    let f_main = focal_from_fov(opts.initial_fov, h);
    let solution = pcm.solve_planes(&map, &Intrinsics::centred(f_main, f_main, w, h), &RecoverOptions::default().planes);
    Ok(TestMap { frame, crop, scale, shift_draw, true_target, p: plane.data, map, solution })
}

/// Recovers test maps by every method from every initial FOV (`initial_fovs`), all their
/// network passes batched (`crate::infer::passes`): per map, per method, per FOV.
fn recover_all(pcm: &Pcm, maps: &[TestMap], opts: &EvalOptions) -> Vec<Vec<Vec<Result<Recovery>>>> {
    let choices = opts.chosen_methods();
    let fovs = initial_fovs(opts);
    let per_map = choices.len() * fovs.len();
    let jobs: Vec<usize> = (0..maps.len() * per_map).map(|i| i / per_map).collect();
    let networks: Vec<&NetworkMap> = maps.iter().map(|m| &m.map).collect();
    let mut out = crate::infer::passes::recover_batched(pcm, &networks, &jobs, |i, passes| {
        let t = &maps[i / per_map];
        let (o, fov) = (&choices[(i % per_map) / fovs.len()].2, fovs[i % fovs.len()]);
        let (w, h) = (t.frame.width, t.frame.height);
        let f0 = focal_from_fov(fov, h);
        pcm.recover_using(&t.map, &Intrinsics::centred(f0, f0, w, h), o, Some(&t.solution), passes)
    })
    .into_iter();
    maps.iter().map(|_| choices.iter().map(|_| out.by_ref().take(fovs.len()).map(|r| r.map_err(Into::into)).collect()).collect()).collect()
}

/// Evaluates one (cropped) frame through the user's path.
pub fn eval_frame(pcm: &Pcm, frame: &Frame, crop: f64, opts: &EvalOptions) -> Result<FrameResult> {
    let t = test_map(pcm, frame.clone(), crop, opts)?;
    let recoveries = recover_all(pcm, std::slice::from_ref(&t), opts).pop().expect("one map");
    score(pcm, t, recoveries, opts)
}

/// Scores a test map's recoveries (per method, per FOV of `initial_fovs`) against its truth.
fn score(pcm: &Pcm, t: TestMap, recoveries: Vec<Vec<Result<Recovery>>>, opts: &EvalOptions) -> Result<FrameResult> {
    let TestMap { frame, crop, scale, shift_draw, true_target, p, map, solution } = t;
    let p = &p;
    let (w, h) = (frame.width, frame.height);
    let truth = &frame.depth_m;
    let fy = frame.intrinsics.fy;
    let fov_true = fov_from_focal(fy, h);
    let errors = |f: f64| ((f - fy).abs() / fy, (fov_from_focal(f, h) - fov_true).abs());
    let fovs = initial_fovs(opts);
    let mut methods = Vec::new();
    let mut main_decision = None;
    for ((key, _, _), from) in opts.chosen_methods().iter().zip(recoveries) {
        let from: Vec<Recovery> = from.into_iter().collect::<Result<_>>()?;
        let r = &from[0];
        if *key == MAIN {
            main_decision = Some(r.decision.clone());
        }
        let (mut sweep_rel, mut sweep_fov) = (Vec::new(), Vec::new());
        for &fov0 in &opts.initial_fovs {
            let at = fovs.iter().position(|&f| f == fov0).expect("every sweep FOV is recovered");
            let (rel, fov) = errors(from[at].focal_px);
            sweep_rel.push(rel);
            sweep_fov.push(fov);
        }
        let (focal_rel_error, fov_error_deg) = errors(r.focal_px);
        methods.push(MethodResult {
            key: key.to_string(),
            target: r.shift,
            absrel: absrel_of_correction(p, &map, r.shift, truth),
            focal_rel_error,
            fov_error_deg,
            recovered_fov_deg: r.fov_vertical_deg,
            passes: r.steps.len(),
            converged: r.converged,
            focal_passes_fov_deg: r.steps.iter().filter(|s| s.network == "focal").map(|s| fov_from_focal(s.focal_px, h)).collect(),
            sweep_rel_error: sweep_rel,
            sweep_fov_error_deg: sweep_fov,
            focal_by: r.decision.focal.to_string(),
            shift_by: r.decision.shift.to_string(),
        });
    }
    let main = methods.iter().find(|m| m.key == MAIN).expect("the default recovery is evaluated").clone();
    let decision = &main_decision.expect("the default recovery is evaluated");
    let cap = pcm.shift_cap(&map);
    let shift_evidence = ShiftEvidence {
        network_shift: decision.network_shift,
        network_spread: decision.network_shift_spread,
        flatness: solution.profile.clone(),
        absrel_at: absrel_of_corrections(p, &map, (0..).map(|i| -0.3 + 0.02 * i as f64).take_while(|&t| t <= cap), truth),
    };
    // The constant predictor replaces the shift network inside the same recovery, cap included.
    let constant = pcm.shift_mean.clamp(pcm.shift_range[0], pcm.shift_range[1]).min(pcm.shift_cap(&map));
    Ok(FrameResult {
        source: frame.source.clone(),
        id: frame.id.clone(),
        crop,
        width: w,
        height: h,
        true_fov_deg: fov_true,
        shift_draw,
        scale,
        true_target,
        predicted_target: main.target,
        constant_target: constant,
        absrel_input: absrel_of_map(p, map.kind, truth),
        absrel_corrected: main.absrel,
        absrel_true_target: absrel_of_correction(p, &map, true_target, truth),
        absrel_constant: absrel_of_correction(p, &map, constant, truth),
        lost_pixels: truth.iter().zip(p).filter(|(&d, &q)| d > 0.0 && q <= 0.0).count(),
        focal_rel_error: main.focal_rel_error,
        fov_error_deg: main.fov_error_deg,
        recovered_fov_deg: main.recovered_fov_deg,
        methods,
        solver_focal_confidence: solution.focal_confidence,
        solver_shift_confidence: solution.shift_confidence,
        solver_bend: solution.bend,
        solver_focal_ok: solution.focal_ok,
        shift_evidence,
    })
}

/// Evaluates frames in parallel (decoding and clouds; the networks run one at a time).
pub fn evaluate(pcm: &Pcm, frames: Vec<Box<dyn Fn() -> Result<Frame> + Send + Sync + '_>>, opts: &EvalOptions) -> Result<Report> {
    let pb = crate::util::progress::bar((frames.len() * opts.crops.len()) as u64, opts.progress);
    pb.set_style(ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} maps ({per_sec}, eta {eta})").expect("template").progress_chars("=> "));
    // A few frames at a time: read, perturbed and solved in parallel, then all their
    // recoveries at once so that the network passes of many maps share a forward.
    let maps_per_round = RECOVERIES_PER_ROUND.div_ceil(opts.chosen_methods().len());
    let per_round = maps_per_round.div_ceil(opts.crops.len()).max(1);
    let mut outcomes: Vec<Result<FrameResult>> = Vec::new();
    // Which frame (reader) each outcome came from, for the gallery.
    let mut frame_of: Vec<usize> = Vec::new();
    for (c, chunk) in frames.chunks(per_round).enumerate() {
        let made: Vec<(usize, Result<TestMap>)> = chunk
            .par_iter()
            .enumerate()
            .map(|(j, read)| {
                let at = c * per_round + j;
                match read() {
                    Ok(f) => opts.crops.iter().map(|&c| (at, test_map(pcm, crop_centre(&f, c), c, opts))).collect(),
                    Err(e) => vec![(at, Err(e))],
                }
            })
            .collect::<Vec<Vec<_>>>()
            .into_iter()
            .flatten()
            .collect();
        frame_of.extend(made.iter().map(|(at, _)| *at));
        let made: Vec<Result<TestMap>> = made.into_iter().map(|(_, m)| m).collect();
        let (maps, failed): (Vec<_>, Vec<_>) = made.into_iter().enumerate().partition(|(_, m)| m.is_ok());
        let (at, tests): (Vec<usize>, Vec<TestMap>) = maps.into_iter().map(|(i, m)| (i, m.expect("partitioned"))).unzip();
        let recovered = recover_all(pcm, &tests, opts);
        let mut scored: Vec<(usize, Result<FrameResult>)> =
            at.into_par_iter().zip(tests).zip(recovered).map(|((i, t), r)| (i, score(pcm, t, r, opts))).collect();
        scored.extend(failed.into_iter().map(|(i, m)| (i, Err(m.err().expect("partitioned")))));
        scored.sort_by_key(|(i, _)| *i);
        pb.inc(scored.len() as u64);
        outcomes.extend(scored.into_iter().map(|(_, r)| r));
    }
    pb.finish_and_clear();
    let mut results = Vec::new();
    let mut read_from = Vec::new();
    let mut skipped = 0;
    for (o, at) in outcomes.into_iter().zip(frame_of) {
        match o {
            Ok(r) => {
                results.push(r);
                read_from.push(at);
            }
            Err(e) => {
                skipped += 1;
                if opts.progress {
                    eprintln!("skipped: {e:#}");
                }
            }
        }
    }
    if results.is_empty() {
        return Err(WorkflowError::NothingEvaluated { skipped });
    }
    let constant = pcm.shift_mean.clamp(pcm.shift_range[0], pcm.shift_range[1]);
    let all: Vec<&FrameResult> = results.iter().collect();
    let mut shift_rows = vec![ShiftRow::of("all".into(), &all)];
    let [lo, hi] = opts.shift.range();
    if hi > lo {
        let w = (hi - lo) / opts.bins as f64;
        for b in 0..opts.bins {
            let (a, z) = (lo + b as f64 * w, lo + (b + 1) as f64 * w);
            let inside: Vec<&FrameResult> =
                results.iter().filter(|r| r.shift_draw >= a && (r.shift_draw < z || (b == opts.bins - 1 && r.shift_draw <= z))).collect();
            shift_rows.push(ShiftRow::of(format!("{a:.2} .. {z:.2}"), &inside));
        }
    }
    let crop_rows = if opts.crops.len() > 1 {
        opts.crops.iter().map(|&c| ShiftRow::of(format!("crop {c}"), &results.iter().filter(|r| r.crop == c).collect::<Vec<_>>())).collect()
    } else {
        Vec::new()
    };
    let mut names: Vec<&str> = Vec::new();
    for r in &results {
        if !names.contains(&r.source.as_str()) {
            names.push(&r.source);
        }
    }
    let source_rows = if names.len() > 1 {
        names.iter().map(|&n| ShiftRow::of(format!("source {n}"), &results.iter().filter(|r| r.source == n).collect::<Vec<_>>())).collect()
    } else {
        Vec::new()
    };
    let focal_reliability = reliability(&results, |r| r.solver_focal_confidence, Some(opts.initial_fov));
    let shift_reliability = reliability(&results, |r| r.solver_shift_confidence, None);
    let guess_errors = |fov0: f64| {
        let rel: Vec<f64> = results
            .iter()
            .map(|r| {
                let (f, ft) = (focal_from_fov(fov0, r.height), focal_from_fov(r.true_fov_deg, r.height));
                (f - ft).abs() / ft
            })
            .collect();
        let fov: Vec<f64> = results.iter().map(|r| (fov0 - r.true_fov_deg).abs()).collect();
        (rel, fov)
    };
    let best = best_constant_fov(&results);
    let rows_from = |fov0: f64, sweep: Option<usize>| {
        let mut rows: Vec<FocalRow> = opts
            .chosen_methods()
            .into_iter()
            .map(|(key, label, _)| {
                let pick = |r: &FrameResult| {
                    let m = r.method(key).expect("a chosen recovery ran on every map");
                    match sweep {
                        Some(i) => (m.sweep_rel_error[i], m.sweep_fov_error_deg[i]),
                        None => (m.focal_rel_error, m.fov_error_deg),
                    }
                };
                FocalRow::of(key, label.to_string(), results.iter().map(|r| pick(r).0), results.iter().map(|r| pick(r).1))
            })
            .collect();
        let (g_rel, g_fov) = guess_errors(fov0);
        rows.push(FocalRow::of("guess", format!("the {fov0:.0}-degree guess itself"), g_rel.into_iter(), g_fov.into_iter()));
        rows
    };
    let mut focal_rows = rows_from(opts.initial_fov, None);
    let (b_rel, b_fov) = guess_errors(best);
    focal_rows.push(FocalRow::of("constant", format!("best constant FOV ({best:.2} deg, chosen on these frames)"), b_rel.into_iter(), b_fov.into_iter()));
    let sweep = opts.initial_fovs.iter().enumerate().map(|(i, &fov0)| SweepRow { initial_fov: fov0, rows: rows_from(fov0, Some(i)) }).collect();
    let solver_share = mean(results.iter().map(|r| r.solver_focal_ok as u8 as f64));
    let (gallery, gallery_images) = if opts.gallery { gallery(pcm, &frames, &results, &read_from, opts)? } else { (Vec::new(), Vec::new()) };
    Ok(Report {
        map: pcm.map_kind(),
        frames: results.len(),
        skipped,
        shift: opts.shift.clone(),
        scale_range: opts.scale_range,
        crops: opts.crops.clone(),
        initial_fov: opts.initial_fov,
        constant_target: constant,
        shift_range: pcm.shift_range,
        shift_rows,
        crop_rows,
        source_rows,
        focal_reliability,
        shift_reliability,
        focal_rows,
        solver_share,
        best_constant_fov: best,
        sweep,
        gallery,
        gallery_images,
        per_frame: results,
    })
}

/// The gallery's maps: the best, median and worst by the default recovery's AbsRel (as many
/// as there are distinct maps), each drawn before recovery, after it and as the truth.
/// Each map is made again from its frame (the same seed gives the same test map) and
/// recovered alone by `pcmf infer`'s default; the pictures and their captions are of that
/// recovery (a lone recovery may differ from a batched one in the last bits).
fn gallery(
    pcm: &Pcm,
    frames: &[Box<dyn Fn() -> Result<Frame> + Send + Sync + '_>],
    results: &[FrameResult],
    read_from: &[usize],
    opts: &EvalOptions,
) -> Result<(Vec<GalleryEntry>, Vec<image::RgbImage>)> {
    let mut order: Vec<usize> = (0..results.len()).collect();
    order.sort_by(|&a, &b| results[a].absrel_corrected.total_cmp(&results[b].absrel_corrected));
    let mut picks: Vec<(&'static str, usize)> = Vec::new();
    for (rank, at) in [("best", 0), ("median", order.len() / 2), ("worst", order.len() - 1)] {
        if !picks.iter().any(|(_, i)| *i == order[at]) {
            picks.push((rank, order[at]));
        }
    }
    let drawn: Vec<Result<(GalleryEntry, image::RgbImage)>> = picks
        .par_iter()
        .map(|&(rank, i)| {
            let r = &results[i];
            let frame = crop_centre(&frames[read_from[i]]()?, r.crop);
            let t = test_map(pcm, frame, r.crop, opts)?;
            let (w, h) = (t.frame.width, t.frame.height);
            let f0 = focal_from_fov(opts.initial_fov, h);
            let k0 = Intrinsics::centred(f0, f0, w, h);
            let rec = pcm.recover_with(&t.map, &k0, &opts.auto, Some(&t.solution))?;
            let absrel = absrel_of_correction(&t.p, &t.map, rec.shift, &t.frame.depth_m);
            let rgb = t.frame.rgb.as_deref();
            let before = crate::infer::points_at(&t.map, t.map.norm.target_for(0.0), f0, &k0);
            let after = crate::infer::corrected_points(&t.map, &rec, &k0);
            let depth = &t.frame.depth_m;
            let truth = crate::infer::cloud_of(w, h, &t.frame.intrinsics, |i| Some(depth[i] as f64).filter(|&d| d > 0.0));
            let clouds = [
                crate::infer::preview_cloud(format!("input (AbsRel {:.1} %, {:.0} deg)", 100.0 * r.absrel_input, opts.initial_fov), &before, rgb),
                crate::infer::preview_cloud(format!("recovered (AbsRel {:.1} %, {:.1} deg)", 100.0 * absrel, rec.fov_vertical_deg), &after, rgb),
                crate::infer::preview_cloud(format!("truth ({:.1} deg)", r.true_fov_deg), &truth, rgb),
            ];
            let title = format!("{rank} of {} maps by AbsRel: {} {} (crop {})", results.len(), r.source, r.id, r.crop);
            let img = crate::infer::preview::draw(&clouds, &title).map_err(|e| WorkflowError::Usage(format!("gallery picture: {e}")))?;
            let entry = GalleryEntry {
                rank: rank.to_string(),
                source: r.source.clone(),
                id: r.id.clone(),
                crop: r.crop,
                absrel_input: r.absrel_input,
                absrel_corrected: absrel,
                fov_error_deg: (rec.fov_vertical_deg - r.true_fov_deg).abs(),
                file: format!("gallery/{rank}.png"),
            };
            Ok((entry, img))
        })
        .collect();
    Ok(drawn.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip())
}
