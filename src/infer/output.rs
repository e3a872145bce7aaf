//! What `pcmf infer` writes: the corrected cloud (PLY) and a JSON per input, read from
//! files, folders and lists of paths.

use std::io::Write;
use std::path::Path;

use super::{read_map, InferError, MapKind, Pcm, RecoverOptions, Recovery, Result};
use crate::geometry::camera::Intrinsics;
use crate::sample::NetworkMap;
use crate::sources::decode;
use crate::util::PathError;

/// The corrected cloud: depth (N(p) - T) * scale = p - (T scale + offset) (for a disparity
/// map the depth 1 / (q - T scale) it implies, up to [`crate::sample::FARTHEST_IMPLIED`]
/// times its median), unprojected with the recovered focal; pixels without positive
/// corrected depth are left out.
pub fn corrected_points(p: &NetworkMap, r: &Recovery, k0: &Intrinsics) -> Vec<([f32; 3], usize)> {
    points_at(p, r.shift, r.focal_px, k0)
}

/// The cloud of `p` corrected by the shift `t` (normalised units) and unprojected with the
/// vertical focal `focal_px` (k0's aspect and centre), each point with its pixel index. The
/// map as given: `t = p.norm.target_for(0.0)` and k0's focal.
pub fn points_at(p: &NetworkMap, t: f64, focal_px: f64, k0: &Intrinsics) -> Vec<([f32; 3], usize)> {
    let k = Intrinsics { fx: focal_px * k0.fx / k0.fy, fy: focal_px, ..*k0 };
    let far = match p.kind {
        MapKind::Depth => f64::INFINITY,
        MapKind::Disparity => crate::sample::FARTHEST_IMPLIED as f64 / ((p.median as f64 - t) * p.norm.scale),
    };
    cloud_of(p.width, p.height, &k, |i| Some(p.corrected_depth(i, t)).filter(|&z| z.is_finite() && z > 0.0 && z <= far))
}

/// The pixels of a `width` x `height` map that have a depth (`depth(i)`, row-major index),
/// unprojected with `k`, each with its pixel index: the one loop behind the PLY, the previews
/// and the gallery's truth.
pub fn cloud_of(width: usize, height: usize, k: &Intrinsics, depth: impl Fn(usize) -> Option<f64>) -> Vec<([f32; 3], usize)> {
    let mut out = Vec::new();
    for v in 0..height {
        for u in 0..width {
            let i = v * width + u;
            if let Some(z) = depth(i) {
                let q = k.unproject(u as f64, v as f64, z);
                out.push(([q[0] as f32, q[1] as f32, q[2] as f32], i));
            }
        }
    }
    out
}

/// Writes a binary little-endian PLY (x, y, z float; red, green, blue uchar when colours
/// are given), through a temporary name.
pub fn write_ply(path: &Path, points: &[([f32; 3], usize)], rgb: Option<&[[u8; 3]]>) -> Result<()> {
    crate::util::atomic::write_via(path, |tmp| -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(tmp)?);
        write!(w, "ply\nformat binary_little_endian 1.0\ncomment pcm-factory: PCM-corrected point cloud\nelement vertex {}\n", points.len())?;
        write!(w, "property float x\nproperty float y\nproperty float z\n")?;
        if rgb.is_some() {
            write!(w, "property uchar red\nproperty uchar green\nproperty uchar blue\n")?;
        }
        writeln!(w, "end_header")?;
        for (p, i) in points {
            // Camera frame (x right, y down, z forward) to the viewers' y-up: flip y and z.
            for c in [p[0], -p[1], -p[2]] {
                w.write_all(&c.to_le_bytes())?;
            }
            if let Some(rgb) = rgb {
                w.write_all(&rgb[*i])?;
            }
        }
        w.flush()
    })?;
    Ok(())
}

/// A cloud of [`points_at`] for [`crate::infer::preview`], coloured by `rgb` (per pixel) when given.
pub fn preview_cloud(label: String, points: &[([f32; 3], usize)], rgb: Option<&[[u8; 3]]>) -> crate::infer::preview::Cloud {
    let colours = rgb.map(|c| points.iter().map(|(_, i)| c[*i]).collect());
    crate::infer::preview::Cloud::new(label, points.iter().map(|(q, _)| *q).collect(), colours)
}

/// How `pcmf infer` reads its inputs and where it writes.
pub struct InferOptions {
    pub kind: MapKind,
    /// Multiplies the stored values (e.g. 0.001 for millimetre PNGs; any scale works).
    pub scale: f64,
    /// Initial vertical FOV in degrees (the reference's 60 by default) or focal in pixels.
    pub fov_deg: f64,
    pub focal_px: Option<f64>,
    /// Colour image (one input) or a folder of colour images named like the inputs.
    pub rgb: Option<std::path::PathBuf>,
    /// One input: the PLY path (the JSON goes beside it). Several: a folder.
    pub out: Option<std::path::PathBuf>,
    pub recover: RecoverOptions,
    /// Also write `<stem>.preview.png`: the cloud before and after recovery, from above and
    /// from the side ([`crate::infer::preview`]).
    pub preview: bool,
    pub progress: bool,
}

/// Expands the inputs: files as given, folders to their .png/.exr/.npy files (sorted), and
/// .txt files to the paths they list (one per line, relative to the list). A folder whose
/// file names say which are depth (`frame-000000.depth.png` beside `frame-000000.color.png`,
/// as 7-Scenes, 3DMatch and ScanNet exports name them) gives those only; a folder's
/// `euclidean` maps (distance along the ray, as Taskonomy's `depth_euclidean` beside its
/// `depth_zbuffer`) are not z-depth and are left out.
pub fn expand_inputs(inputs: &[std::path::PathBuf]) -> Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    let names_depth = |f: &Path| f.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.to_ascii_lowercase().contains("depth"));
    for p in inputs {
        if p.is_dir() {
            let mut v: Vec<_> = std::fs::read_dir(p)
                .map_err(|e| PathError::new(p, format!("cannot list ({e})")))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().and_then(|e| e.to_str()).is_some_and(|e| ["png", "exr", "npy"].contains(&e.to_ascii_lowercase().as_str())))
                .filter(|f| !f.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.contains("-image.") || n.to_ascii_lowercase().contains("euclidean")))
                .collect();
            if v.iter().any(|f| names_depth(f)) {
                v.retain(|f| names_depth(f));
            }
            v.sort();
            out.extend(v);
        } else if p.extension().is_some_and(|e| e == "txt") {
            let text = std::fs::read_to_string(p).map_err(|e| PathError::new(p, format!("cannot read list ({e})")))?;
            let base = p.parent().unwrap_or(Path::new("."));
            out.extend(text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(|l| base.join(l)));
        } else {
            out.push(p.clone());
        }
    }
    if out.is_empty() {
        return Err(InferError::NoMaps);
    }
    Ok(out)
}

/// One input's result: where its JSON, PLY and preview went.
pub struct InferOutput {
    pub input: std::path::PathBuf,
    pub json: std::path::PathBuf,
    pub ply: std::path::PathBuf,
    pub preview: Option<std::path::PathBuf>,
    pub recovery: Recovery,
}

impl std::fmt::Display for InferOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.recovery;
        write!(
            f,
            "{}: shift {:.4} (normalised; {:.4} in input units), focal {:.1} px, FOV {:.1} deg vertical / {:.1} horizontal -> {}",
            self.input.display(),
            r.shift,
            r.shift_input_units,
            r.focal_px,
            r.fov_vertical_deg,
            r.fov_horizontal_deg,
            self.ply.display()
        )?;
        if let Some(p) = &self.preview {
            write!(f, ", {}", p.display())?;
        }
        Ok(())
    }
}

fn colour_for(input: &Path, rgb: Option<&Path>, single: bool) -> Option<std::path::PathBuf> {
    let rgb = rgb?;
    if single && rgb.is_file() {
        return Some(rgb.to_path_buf());
    }
    let stem = input.file_stem()?.to_str()?;
    let stem = stem.strip_suffix("-depth").unwrap_or(stem);
    ["png", "jpg", "jpeg"].iter().flat_map(|e| [rgb.join(format!("{stem}.{e}")), rgb.join(format!("{stem}-image.{e}"))]).find(|p| p.is_file())
}

/// Where each input's PLY goes (its JSON beside it): `out` itself for one input given a
/// `.ply`, `out/<stem>.ply` for several, else `<input>.pcm.ply` beside the input. Two inputs
/// that would write the same files (maps of the same name from two folders into one `out`)
/// are refused before anything is written, naming both.
pub fn output_paths(inputs: &[std::path::PathBuf], out: Option<&Path>) -> Result<Vec<std::path::PathBuf>> {
    let single = inputs.len() == 1;
    let plys: Vec<std::path::PathBuf> = inputs
        .iter()
        .map(|input| match out {
            Some(o) if single && o.extension().is_some_and(|e| e == "ply") => o.to_path_buf(),
            Some(dir) => dir.join(format!("{}.ply", input.file_stem().and_then(|s| s.to_str()).unwrap_or("cloud"))),
            None => input.with_extension("pcm.ply"),
        })
        .collect();
    let mut seen = std::collections::HashMap::new();
    for (ply, input) in plys.iter().zip(inputs) {
        if let Some(first) = seen.insert(ply, input) {
            let reason = format!("would be written for two inputs, {} and {} (give them separate --out folders)", first.display(), input.display());
            return Err(PathError::new(ply, reason).into());
        }
    }
    Ok(plys)
}

/// Runs the PCM on every input (in parallel; the networks one pass at a time) and writes
/// `<stem>.json` and `<stem>.ply` for each ([`output_paths`]; an error there stops
/// everything before anything is written). A bad input fails alone, with its reason.
pub fn infer_paths(pcm: &Pcm, inputs: &[std::path::PathBuf], opts: &InferOptions) -> Result<Vec<Result<InferOutput>>> {
    use rayon::prelude::*;
    let single = inputs.len() == 1;
    let plys = output_paths(inputs, opts.out.as_deref())?;
    let pb = crate::util::progress::bar(inputs.len() as u64, opts.progress && !single);
    pb.set_style(indicatif::ProgressStyle::with_template("infer [{bar:30}] {pos}/{len} maps ({per_sec}, eta {eta})").unwrap().progress_chars("=> "));
    let results = inputs
        .par_iter()
        .zip(&plys)
        .map(|(input, ply)| {
            let r = (|| -> Result<InferOutput> {
                pcm.accepts(opts.kind)?;
                let depth = read_map(input, opts.scale)?;
                let mut warnings = crate::infer::depth_map::check_size(&depth, input)?;
                let p = pcm.prepare(&depth, input)?;
                let f0 = opts.focal_px.unwrap_or_else(|| crate::geometry::camera::focal_from_fov(opts.fov_deg, depth.height));
                let k0 = Intrinsics::centred(f0, f0, depth.width, depth.height);
                let recovery = pcm.recover(&p, &k0, &opts.recover).map_err(|e| InferError::Map { path: input.clone(), source: Box::new(e) })?;
                let ply = ply.clone();
                let colours = match colour_for(input, opts.rgb.as_deref(), single) {
                    Some(c) => {
                        let img = decode::rgb8(&c)?;
                        if (img.width, img.height) != (depth.width, depth.height) {
                            let reason = format!("colour image is {}x{}, the depth map {}x{}", img.width, img.height, depth.width, depth.height);
                            return Err(PathError::new(&c, reason).into());
                        }
                        Some(img.data)
                    }
                    None => None,
                };
                let points = corrected_points(&p, &recovery, &k0);
                write_ply(&ply, &points, colours.as_deref())?;
                let json = ply.with_extension("json");
                let preview = if opts.preview {
                    let path = ply.with_extension("preview.png");
                    let before = points_at(&p, p.norm.target_for(0.0), k0.fy, &k0);
                    let title = format!("{}: before and after recovery", input.file_name().and_then(|n| n.to_str()).unwrap_or("map"));
                    let clouds = [preview_cloud(format!("as given ({:.1} deg)", crate::geometry::camera::fov_from_focal(k0.fy, depth.height)), &before, colours.as_deref()), preview_cloud(format!("recovered ({:.1} deg, shift {:.3})", recovery.fov_vertical_deg, recovery.shift), &points, colours.as_deref())];
                    crate::infer::preview::write_png(&path, &clouds, &title)?;
                    Some(path)
                } else {
                    None
                };
                // A pass's cloud of fewer voxels than the valid-pixel minimum: the networks saw each
                // point several times over (voxels merge the pixels of a far, small or flat scene).
                if let Some(n) = recovery.steps.iter().filter(|s| s.network != "planes").map(|s| s.voxels).min().filter(|&n| n < crate::infer::depth_map::MIN_VALID_PIXELS) {
                    warnings.push(format!("few voxels: a network pass saw a cloud of {n} voxels (fewer than {})", crate::infer::depth_map::MIN_VALID_PIXELS));
                }
                if recovery.planes.as_ref().is_some_and(|s| s.voting_pairs == 0) {
                    warnings.push("one plane or none: the plane solver found no two plane orientations to judge the focal by".to_string());
                }
                for w in &warnings {
                    eprintln!("warning: {w}: {}", input.display());
                }
                let doc = serde_json::json!({"input": input.display().to_string(), "ply": ply.display().to_string(), "kind": opts.kind, "warnings": warnings, "recovery": recovery});
                crate::util::atomic::write_bytes(&json, (serde_json::to_string_pretty(&doc)? + "\n").as_bytes())?;
                Ok(InferOutput { input: input.clone(), json, ply, preview, recovery })
            })();
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer::InferError;

    #[test]
    fn inputs_expand_to_the_maps_of_folders_and_lists_and_none_is_an_error() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("maps");
        std::fs::create_dir(&dir).unwrap();
        // Nothing but a colour image: no map.
        std::fs::write(dir.join("a-image.png"), b"").unwrap();
        assert!(matches!(expand_inputs(std::slice::from_ref(&dir)), Err(InferError::NoMaps)));
        // Maps in name order, the colour image left out; a list's lines relative to it.
        for f in ["b.npy", "a.png", "c.exr"] {
            std::fs::write(dir.join(f), b"").unwrap();
        }
        let list = tmp.path().join("list.txt");
        std::fs::write(&list, "# a comment\nmaps/c.exr\n\n").unwrap();
        let got = expand_inputs(&[dir.clone(), list]).unwrap();
        assert_eq!(got, vec![dir.join("a.png"), dir.join("b.npy"), dir.join("c.exr"), tmp.path().join("maps/c.exr")]);
        // A folder of RGB-D frames: the names that say depth are the maps.
        let frames = tmp.path().join("frames");
        std::fs::create_dir(&frames).unwrap();
        for f in ["frame-000001.color.png", "frame-000000.depth.png", "frame-000000.color.png", "frame-000001.depth.png"] {
            std::fs::write(frames.join(f), b"").unwrap();
        }
        assert_eq!(expand_inputs(std::slice::from_ref(&frames)).unwrap(), vec![frames.join("frame-000000.depth.png"), frames.join("frame-000001.depth.png")]);
        // Taskonomy's: the z-buffer map, not the distances along the rays.
        let views = tmp.path().join("views");
        std::fs::create_dir(&views).unwrap();
        for f in ["point_1_view_2_domain_rgb.png", "point_1_view_2_domain_depth_euclidean.png", "point_1_view_2_domain_depth_zbuffer.png"] {
            std::fs::write(views.join(f), b"").unwrap();
        }
        assert_eq!(expand_inputs(std::slice::from_ref(&views)).unwrap(), vec![views.join("point_1_view_2_domain_depth_zbuffer.png")]);
        // A list that cannot be read names itself.
        let missing = tmp.path().join("missing.txt");
        match expand_inputs(std::slice::from_ref(&missing)) {
            Err(InferError::Path(e)) => assert!(e.path == missing && e.reason.starts_with("cannot read list"), "{e}"),
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn two_inputs_that_would_write_the_same_files_are_refused_before_any_is_written() {
        let (a, b) = (std::path::PathBuf::from("seq-a/frame-000000.depth.png"), std::path::PathBuf::from("seq-b/frame-000000.depth.png"));
        let out = Path::new("results");
        // Beside each input, or one `out/<stem>.ply` per input where the stems differ.
        assert_eq!(output_paths(&[a.clone(), b.clone()], None).unwrap(), vec![a.with_extension("pcm.ply"), b.with_extension("pcm.ply")]);
        let c = std::path::PathBuf::from("seq-a/frame-000001.depth.png");
        assert_eq!(output_paths(&[a.clone(), c], Some(out)).unwrap(), vec![out.join("frame-000000.depth.ply"), out.join("frame-000001.depth.ply")]);
        // One input and a .ply: that file.
        assert_eq!(output_paths(std::slice::from_ref(&a), Some(Path::new("x/cloud.ply"))).unwrap(), vec![Path::new("x/cloud.ply").to_path_buf()]);
        // Two maps of one name into one folder: the error names the file and both inputs.
        match output_paths(&[a.clone(), b.clone()], Some(out)) {
            Err(InferError::Path(e)) => {
                assert_eq!(e.path, out.join("frame-000000.depth.ply"));
                assert!(e.reason.contains("seq-a/frame-000000.depth.png") && e.reason.contains("seq-b/frame-000000.depth.png"), "{e}");
            }
            r => panic!("{r:?}"),
        }
    }
}
