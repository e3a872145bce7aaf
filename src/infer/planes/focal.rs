//! The focal ratio from the orthogonality of plane pairs.

use nalgebra::Vector3;

use super::{FoundPlane, PlaneOptions};

/// The angle (degrees) between two wrong-focal normals once x and y are divided by k.
pub(super) fn true_angle(n1: &[f64; 3], n2: &[f64; 3], k: f64) -> f64 {
    let a = Vector3::new(n1[0] / k, n1[1] / k, n1[2]).normalize();
    let b = Vector3::new(n2[0] / k, n2[1] / k, n2[2]).normalize();
    a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Planes grouped by orientation (normals within `angle_deg`, either sign): parallel planes
/// and fragments of one plane say the same about the focal, so they vote once, with their
/// summed share. Returns each group's share-weighted mean normal and share.
pub(super) fn orientation_groups(planes: &[FoundPlane], angle_deg: f64) -> Vec<([f64; 3], f64)> {
    let cos = angle_deg.to_radians().cos();
    let mut groups: Vec<(Vector3<f64>, f64)> = Vec::new();
    let mut sorted: Vec<&FoundPlane> = planes.iter().collect();
    sorted.sort_by(|a, b| b.share.total_cmp(&a.share));
    for p in sorted {
        let n = Vector3::from(p.normal);
        match groups.iter_mut().find(|(g, _)| g.normalize().dot(&n).abs() > cos) {
            Some((g, share)) => {
                let n = if g.dot(&n) < 0.0 { -n } else { n };
                *g += n * p.share;
                *share += p.share;
            }
            None => groups.push((n * p.share, p.share)),
        }
    }
    groups
        .into_iter()
        .map(|(g, share)| {
            let g = g.normalize();
            ([g.x, g.y, g.z], share)
        })
        .collect()
}

/// What the orientation pairs say about the focal ratio.
pub(super) struct FocalVote {
    pub(super) k: f64,
    pub(super) agreeing: usize,
    pub(super) voting: usize,
    /// Agreeing weight over voting weight.
    pub(super) agreement: f64,
    /// 1 - (the best rival's weight, k more than 15 % away) / (the winner's weight).
    pub(super) margin: f64,
    /// Share of the samples on the orientation groups of the agreeing pairs.
    pub(super) area: f64,
}

/// The focal ratio k on which the most orientation pairs agree, with how strongly.
pub(super) fn orthogonal_focal(planes: &[FoundPlane], o: &PlaneOptions) -> Option<FocalVote> {
    let groups = orientation_groups(planes, 2.0 * o.angle_tolerance_deg);
    // (k, weight, pair) for every well-conditioned pair with a solution.
    let mut votes = Vec::new();
    for i in 0..groups.len() {
        for j in i + 1..groups.len() {
            let (a, b) = (&groups[i].0, &groups[j].0);
            let c = -(a[0] * b[0] + a[1] * b[1]) / (a[2] * b[2]);
            if !(c.is_finite() && c > 0.0) {
                continue;
            }
            let k = c.sqrt();
            if !(0.1..10.0).contains(&k) {
                continue;
            }
            let sensitivity = (true_angle(a, b, k * 1.1) - true_angle(a, b, k / 1.1)).abs();
            if sensitivity < o.min_sensitivity_deg {
                continue;
            }
            votes.push((k, groups[i].1.min(groups[j].1), (i, j)));
        }
    }
    if votes.is_empty() {
        return None;
    }
    let agreeing = |k: f64| -> Vec<usize> {
        (0..votes.len())
            .filter(|&v| {
                let (i, j) = votes[v].2;
                (true_angle(&groups[i].0, &groups[j].0, k) - 90.0).abs() < o.angle_tolerance_deg
            })
            .collect()
    };
    let score = |k: f64| agreeing(k).iter().map(|&v| votes[v].1).sum::<f64>();
    let best = votes.iter().map(|v| v.0).max_by(|a, b| score(*a).total_cmp(&score(*b)))?;
    // The weighted mean of log k over the agreeing pairs.
    let inl = agreeing(best);
    let (sw, swl) = inl.iter().fold((0.0, 0.0), |(sw, swl), &v| (sw + votes[v].1, swl + votes[v].1 * votes[v].0.ln()));
    let k = (swl / sw).exp();
    let total: f64 = votes.iter().map(|v| v.1).sum();
    let rival = votes.iter().map(|v| v.0).filter(|r| (r / k).ln().abs() > 1.15f64.ln()).map(score).fold(0.0, f64::max);
    let mut on: Vec<usize> = inl.iter().flat_map(|&v| [votes[v].2 .0, votes[v].2 .1]).collect();
    on.sort_unstable();
    on.dedup();
    Some(FocalVote {
        k,
        agreeing: inl.len(),
        voting: votes.len(),
        agreement: sw / total,
        margin: (1.0 - rival / sw).max(0.0),
        area: on.iter().map(|&g| groups[g].1).sum(),
    })
}
