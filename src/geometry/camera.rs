//! Pinhole camera: intrinsics, FOV <-> focal conversions and unprojection (`docs/formats.md`,
//! "Camera convention"). Pixel centres sit at integer coordinates, u = column, v = row.

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels. fx and fy are kept apart (ScanNet and NYU have fx != fy).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, focal from the FOV of the side
    /// `side_px` (the reference's convention: f = 0.5 * side / tan(fov / 2)).
    pub fn from_fov(fov_deg: f64, side_px: usize, width: usize, height: usize) -> Self {
        let f = focal_from_fov(fov_deg, side_px);
        Self::centred(f, f, width, height)
    }

    /// Principal point at the centre of a `width` x `height` image, pixel centres at integers.
    pub fn centred(fx: f64, fy: f64, width: usize, height: usize) -> Self {
        Self { fx, fy, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
    }

    /// The same camera with both focal lengths multiplied by `scale` (the focal perturbation).
    pub fn with_focal_scaled(self, scale: f64) -> Self {
        Self { fx: self.fx * scale, fy: self.fy * scale, ..self }
    }

    /// Camera-frame point of pixel (u, v) at planar depth z.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z]
    }

    /// Pixel of a camera-frame point (inverse of [`Self::unproject`]).
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [p[0] / p[2] * self.fx + self.cx, p[1] / p[2] * self.fy + self.cy]
    }

    pub fn is_finite_positive(&self) -> bool {
        self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0 && self.cx.is_finite() && self.cy.is_finite()
    }
}

/// Focal length in pixels for a full field of view `fov_deg` across `side_px` pixels.
pub fn focal_from_fov(fov_deg: f64, side_px: usize) -> f64 {
    0.5 * side_px as f64 / (fov_deg.to_radians() / 2.0).tan()
}

/// The half-height tangent of a view: tan(vfov / 2) = (height / 2) / fy.
pub fn view_tangent(height: f64, fy: f64) -> f64 {
    0.5 * height / fy
}

/// Full field of view in degrees across `side_px` pixels for focal `focal_px`.
pub fn fov_from_focal(focal_px: f64, side_px: usize) -> f64 {
    2.0 * (0.5 * side_px as f64 / focal_px).atan().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fov_focal_round_trip_and_known_values() {
        // Taskonomy point_202_view_5: fov 1.180512 rad over 512 px gives 382.1 px.
        let f = focal_from_fov(1.180512f64.to_degrees(), 512);
        assert!((f - 382.1).abs() < 0.05, "{f}");
        // 90 degrees over 512 px is exactly 256 px (Ken Burns fixture).
        assert!((focal_from_fov(90.0, 512) - 256.0).abs() < 1e-9);
        // The reference's initial guess: 60 degrees vertical, f0 = (H/2)/tan(30) ~ 0.866 H.
        assert!((focal_from_fov(60.0, 480) / 480.0 - 0.866_025).abs() < 1e-5);
        for fov in [20.0, 45.0, 60.0, 91.5, 120.0] {
            assert!((fov_from_focal(focal_from_fov(fov, 640), 640) - fov).abs() < 1e-9);
        }
    }

    #[test]
    fn unproject_then_project_is_identity() {
        let k = Intrinsics { fx: 577.87, fy: 580.1, cx: 319.5, cy: 239.5 };
        let p = k.unproject(10.0, 400.0, 2.5);
        assert!((p[2] - 2.5).abs() < 1e-12);
        assert!((p[0] - (10.0 - 319.5) / 577.87 * 2.5).abs() < 1e-12);
        let uv = k.project(p);
        assert!((uv[0] - 10.0).abs() < 1e-9 && (uv[1] - 400.0).abs() < 1e-9);
        let c = Intrinsics::centred(100.0, 100.0, 512, 512);
        assert_eq!((c.cx, c.cy), (255.5, 255.5));
    }
}
