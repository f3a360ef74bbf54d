//! Camera models of a view (paper §4.2: scaled orthographic for monocular footage, calibrated
//! perspective for multi-view). Image coordinates are pixels, x right, y down, with the origin at
//! the top-left corner of the top-left pixel (pixel centres at +0.5). The world is y up.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Camera {
    /// u = cx + s·X, v = cy − s·Y; the camera looks along −z (a body facing +z faces it).
    ScaledOrthographic {
        /// Pixels per metre.
        scale: f64,
        principal: [f64; 2],
        image_size: [u32; 2],
    },
    /// OpenCV convention: X_c = R·X + t (camera x right, y down, z forward);
    /// u = fx·x_c/z_c + s·y_c/z_c + cx, v = fy·y_c/z_c + cy with K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]].
    Perspective {
        k: [[f64; 3]; 3],
        r: [[f64; 3]; 3],
        t: [f64; 3],
        image_size: [u32; 2],
    },
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

impl Camera {
    pub fn image_size(&self) -> [u32; 2] {
        match self {
            Camera::ScaledOrthographic { image_size, .. }
            | Camera::Perspective { image_size, .. } => *image_size,
        }
    }

    /// (u, v, depth): pixel position and distance along the viewing direction (larger is
    /// farther). Points behind a perspective camera get a negative depth.
    pub fn project(&self, p: [f64; 3]) -> [f64; 3] {
        match self {
            Camera::ScaledOrthographic {
                scale, principal, ..
            } => [
                principal[0] + scale * p[0],
                principal[1] - scale * p[1],
                -p[2],
            ],
            Camera::Perspective { k, r, t, .. } => {
                let c = [
                    dot(r[0], p) + t[0],
                    dot(r[1], p) + t[1],
                    dot(r[2], p) + t[2],
                ];
                let (x, y) = (c[0] / c[2], c[1] / c[2]);
                [
                    k[0][0] * x + k[0][1] * y + k[0][2],
                    k[1][1] * y + k[1][2],
                    c[2],
                ]
            }
        }
    }

    /// A perspective camera at `eye` looking at `target` with world `up`, square pixels of focal
    /// length `focal` (pixels) and the principal point at the image centre.
    pub fn look_at(
        eye: [f64; 3],
        target: [f64; 3],
        up: [f64; 3],
        focal: f64,
        size: [u32; 2],
    ) -> Camera {
        let z = normalize(sub(target, eye));
        let x = normalize(cross(z, up));
        let y = cross(z, x);
        let r = [x, y, z];
        let t = [-dot(x, eye), -dot(y, eye), -dot(z, eye)];
        Camera::Perspective {
            k: [
                [focal, 0.0, size[0] as f64 / 2.0],
                [0.0, focal, size[1] as f64 / 2.0],
                [0.0, 0.0, 1.0],
            ],
            r,
            t,
            image_size: size,
        }
    }

    /// Why the camera is unusable, if it is.
    pub fn problem(&self) -> Option<String> {
        let size = self.image_size();
        if size[0] == 0 || size[1] == 0 {
            return Some("image size is zero".into());
        }
        match self {
            Camera::ScaledOrthographic {
                scale, principal, ..
            } => {
                if !(scale.is_finite() && *scale > 0.0 && principal.iter().all(|v| v.is_finite())) {
                    return Some("scaled orthographic camera needs a positive finite scale".into());
                }
            }
            Camera::Perspective { k, r, t, .. } => {
                let finite = k
                    .iter()
                    .chain(r.iter())
                    .flatten()
                    .chain(t.iter())
                    .all(|v| v.is_finite());
                if !finite {
                    return Some("camera has non-finite numbers".into());
                }
                if !(k[0][0] > 0.0 && k[1][1] > 0.0) || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
                    return Some("intrinsics K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0".into());
                }
                for i in 0..3 {
                    for j in 0..3 {
                        let e = dot(r[i], r[j]) - if i == j { 1.0 } else { 0.0 };
                        if e.abs() > 1e-6 {
                            return Some("rotation R is not orthonormal".into());
                        }
                    }
                }
                if dot(cross(r[0], r[1]), r[2]) < 0.0 {
                    return Some("rotation R is a reflection (det −1)".into());
                }
            }
        }
        None
    }
}

/// The cameras of a camera file, `{"views": [camera, …]}` (one per view, in view order; see
/// the README for the conventions), each checked ([`Camera::problem`]).
pub fn read_camera_file(path: &std::path::Path) -> Result<Vec<Camera>, String> {
    #[derive(Deserialize)]
    struct CameraFile {
        views: Vec<Camera>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let f: CameraFile = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a camera file: {e}", path.display()))?;
    for (i, c) in f.views.iter().enumerate() {
        if let Some(why) = c.problem() {
            return Err(format!("{}: camera {i}: {why}", path.display()));
        }
    }
    Ok(f.views)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_puts_the_target_at_the_principal_point() {
        let c = Camera::look_at(
            [3.0, 1.0, 4.0],
            [0.0, 0.5, 0.0],
            [0.0, 1.0, 0.0],
            800.0,
            [640, 360],
        );
        assert!(c.problem().is_none());
        let p = c.project([0.0, 0.5, 0.0]);
        assert!((p[0] - 320.0).abs() < 1e-9 && (p[1] - 180.0).abs() < 1e-9);
        assert!((p[2] - (9.0f64 + 0.25 + 16.0).sqrt()).abs() < 1e-9);
        // World up is image up (smaller v).
        assert!(c.project([0.0, 1.5, 0.0])[1] < 180.0);
    }

    #[test]
    fn orthographic_is_y_flipped_and_depth_is_minus_z() {
        let c = Camera::ScaledOrthographic {
            scale: 100.0,
            principal: [320.0, 180.0],
            image_size: [640, 360],
        };
        assert_eq!(c.project([1.0, 1.0, 0.5]), [420.0, 80.0, -0.5]);
    }

    #[test]
    fn bad_cameras_are_named() {
        let mut c = Camera::look_at([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], 500.0, [64, 64]);
        if let Camera::Perspective { r, .. } = &mut c {
            r[0][0] *= 2.0;
        }
        assert!(c.problem().unwrap().contains("orthonormal"));
        let o = Camera::ScaledOrthographic {
            scale: -1.0,
            principal: [0.0; 2],
            image_size: [64, 64],
        };
        assert!(o.problem().is_some());
    }
}
