//! Pinhole and orthographic cameras, their SPEC syntax, and a default that frames a scene.
//!
//! SPEC: `eye=x,y,z;target=x,y,z;up=x,y,z;fov=DEG` (pinhole, vertical field of view in degrees) or
//! `ortho;eye=x,y,z;target=x,y,z;up=x,y,z;height=H` (orthographic, `H` the world-space height of the view;
//! the width follows the image's aspect ratio). `up` defaults to `0,1,0`, `fov` to 45.
//!
//! Pixel `(x, y)` with `y = 0` the top row samples its centre: `sx = 2 (x + 0.5) / w - 1` and
//! `sy = 1 - 2 (y + 0.5) / h`, so both lie in (-1, 1). It is computed as `(2x + 1 - w)` and `(h - 1 - 2y)`
//! half-pixel steps from the centre ([`Camera::half_steps`]), in f64 here and in f32 by the kernel, so
//! that both place symmetric pixels symmetrically and exactly representable centres exactly.

use anyhow::{bail, Result};
use glam::DVec3;
use std::fmt;

use crate::scene::Aabb;

/// A ray in f64; `dir` is unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Where the ray starts (t = 0).
    pub origin: DVec3,
    /// The unit direction.
    pub dir: DVec3,
}

/// How the camera projects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// All rays start at the eye; vertical field of view in degrees, in (0, 180).
    Pinhole {
        /// Vertical field of view in degrees.
        fov_deg: f64,
    },
    /// Parallel rays along the view direction from a plane through the eye.
    Orthographic {
        /// World-space height of the view.
        height: f64,
    },
}

/// A validated camera: eye, target and up are finite, eye differs from target, up is not parallel to the view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The eye position.
    pub eye: DVec3,
    /// The point looked at.
    pub target: DVec3,
    /// The up hint.
    pub up: DVec3,
    /// The projection.
    pub projection: Projection,
}

/// The orthonormal frame of a camera: `forward` into the scene, `right` and `up` spanning the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Basis {
    /// The unit view direction.
    pub forward: DVec3,
    /// The unit image-right direction.
    pub right: DVec3,
    /// The unit image-up direction.
    pub up: DVec3,
}

impl Camera {
    /// A camera, after checking its parameters.
    pub fn new(eye: DVec3, target: DVec3, up: DVec3, projection: Projection) -> Result<Camera> {
        for (what, v) in [("eye", eye), ("target", target), ("up", up)] {
            if !v.is_finite() {
                bail!("camera: {what} {v} is not finite");
            }
        }
        if eye == target {
            bail!("camera: eye and target are the same point {eye}");
        }
        match projection {
            Projection::Pinhole { fov_deg } if !(fov_deg > 0.0 && fov_deg < 180.0) => {
                bail!("camera: fov must be strictly between 0 and 180 degrees, got {fov_deg}")
            }
            Projection::Orthographic { height } if !(height > 0.0 && height.is_finite()) => {
                bail!("camera: height must be positive and finite, got {height}")
            }
            _ => {}
        }
        let cam = Camera {
            eye,
            target,
            up,
            projection,
        };
        let b = cam.basis();
        if !(b.forward.is_finite() && b.right.is_finite() && b.right.length() > 0.5) {
            bail!("camera: up {up} is parallel to the view direction (or zero)");
        }
        Ok(cam)
    }

    /// Parses the SPEC syntax of the module documentation.
    pub fn parse(spec: &str) -> Result<Camera> {
        let mut parts = spec.split(';').map(str::trim).peekable();
        let ortho = parts.peek() == Some(&"ortho");
        if ortho {
            parts.next();
        }
        let (mut eye, mut target, mut up, mut fov, mut height) = (None, None, None, None, None);
        for part in parts.filter(|p| !p.is_empty()) {
            let Some((key, value)) = part.split_once('=') else {
                bail!("camera spec: `{part}` is not KEY=VALUE (in `{spec}`)");
            };
            let (key, value) = (key.trim(), value.trim());
            let slot = match (key, ortho) {
                ("eye", _) => Slot::Vec(&mut eye),
                ("target", _) => Slot::Vec(&mut target),
                ("up", _) => Slot::Vec(&mut up),
                ("fov", false) => Slot::Num(&mut fov),
                ("height", true) => Slot::Num(&mut height),
                ("fov", true) => {
                    bail!("camera spec: `fov` is for pinhole cameras; `ortho` takes `height`")
                }
                ("height", false) => {
                    bail!("camera spec: `height` is for orthographic cameras; start the spec with `ortho;`")
                }
                _ => bail!(
                    "camera spec: unknown key `{key}` (known: eye, target, up, {})",
                    if ortho { "height" } else { "fov" }
                ),
            };
            match slot {
                Slot::Vec(s) => {
                    if s.is_some() {
                        bail!("camera spec: `{key}` is given twice");
                    }
                    let nums: Vec<Option<f64>> =
                        value.split(',').map(|c| c.trim().parse().ok()).collect();
                    match nums.as_slice() {
                        [Some(x), Some(y), Some(z)] => *s = Some(DVec3::new(*x, *y, *z)),
                        _ => bail!(
                            "camera spec: `{key}={value}` needs three comma-separated numbers"
                        ),
                    }
                }
                Slot::Num(s) => {
                    if s.is_some() {
                        bail!("camera spec: `{key}` is given twice");
                    }
                    let Ok(v) = value.parse::<f64>() else {
                        bail!("camera spec: `{key}={value}` needs a number");
                    };
                    *s = Some(v);
                }
            }
        }
        let Some(eye) = eye else {
            bail!("camera spec: `eye=x,y,z` is missing (in `{spec}`)");
        };
        let Some(target) = target else {
            bail!("camera spec: `target=x,y,z` is missing (in `{spec}`)");
        };
        let projection = if ortho {
            let Some(height) = height else {
                bail!("camera spec: an `ortho` camera needs `height=H`");
            };
            Projection::Orthographic { height }
        } else {
            Projection::Pinhole {
                fov_deg: fov.unwrap_or(45.0),
            }
        };
        Camera::new(eye, target, up.unwrap_or(DVec3::Y), projection)
    }

    /// A 45-degree pinhole camera looking at the centre of `bounds` from above, front and right, as close
    /// as it can be with all eight corners of `bounds` inside a square view of that angle (so inside any
    /// image at least as wide as it is high), plus 5%.
    pub fn framing(bounds: &Aabb) -> Camera {
        let lo = DVec3::from(bounds.min.map(f64::from));
        let hi = DVec3::from(bounds.max.map(f64::from));
        let center = 0.5 * (lo + hi);
        let fov_deg: f64 = 45.0;
        let back = DVec3::new(0.55, 0.45, 1.0).normalize();
        let frame = Camera {
            eye: center + back,
            target: center,
            up: DVec3::Y,
            projection: Projection::Pinhole { fov_deg },
        }
        .basis();
        let tan = (0.5 * fov_deg.to_radians()).tan();
        // A corner at offset o from the centre is in view when |o.right| and |o.up| <= tan * depth, with
        // depth = dist + o.forward.
        let mut dist = f64::MIN_POSITIVE;
        for i in 0..8 {
            let pick = |k: usize, axis: usize| if i >> k & 1 == 0 { lo[axis] } else { hi[axis] };
            let o = DVec3::new(pick(0, 0), pick(1, 1), pick(2, 2)) - center;
            let side = o.dot(frame.right).abs().max(o.dot(frame.up).abs());
            dist = dist.max(side / tan - o.dot(frame.forward));
        }
        Camera {
            eye: center + back * (1.05 * dist),
            target: center,
            up: DVec3::Y,
            projection: Projection::Pinhole { fov_deg },
        }
    }

    /// The camera's orthonormal frame.
    pub fn basis(&self) -> Basis {
        let forward = (self.target - self.eye).normalize();
        let right = forward.cross(self.up).normalize();
        Basis {
            forward,
            right,
            up: right.cross(forward),
        }
    }

    /// The ray through the centre of pixel `(x, y)` of a `width` x `height` image.
    pub fn ray(&self, x: u32, y: u32, width: u32, height: u32) -> Ray {
        self.ray_with(&self.basis(), x, y, width, height)
    }

    /// As [`Camera::ray`], with the basis computed once by the caller.
    ///
    /// The pixel's offset from the image centre is `(2x + 1 - w)` and `(h - 1 - 2y)` half-pixel steps
    /// ([`Camera::half_steps`]): both counts are exact integers, so each offset is one rounding of a product.
    /// Pixels placed symmetrically get symmetric rays, and a centre that is a representable multiple of the
    /// step is exact: the kernel computes the same in f32.
    pub fn ray_with(&self, b: &Basis, x: u32, y: u32, width: u32, height: u32) -> Ray {
        let i = f64::from(2 * x + 1) - f64::from(width);
        let j = f64::from(height) - f64::from(2 * y + 1);
        let (right, up) = self.half_steps(b, height);
        match self.projection {
            Projection::Pinhole { .. } => Ray {
                origin: self.eye,
                dir: (b.forward + right * i + up * j).normalize(),
            },
            Projection::Orthographic { .. } => Ray {
                origin: self.eye + right * i + up * j,
                dir: b.forward,
            },
        }
    }

    /// Half a pixel's step along image right and up in an image `height` pixels high (pixels are square):
    /// the unit `right` and `up` of `b` times `tan(fov / 2) / height` (pinhole, per unit of the view
    /// direction) or half the view's height over `height` (orthographic).
    pub fn half_steps(&self, b: &Basis, height: u32) -> (DVec3, DVec3) {
        let half = match self.projection {
            Projection::Pinhole { fov_deg } => (0.5 * fov_deg.to_radians()).tan(),
            Projection::Orthographic { height } => 0.5 * height,
        };
        let step = half / f64::from(height);
        (b.right * step, b.up * step)
    }
}

enum Slot<'a> {
    Vec(&'a mut Option<DVec3>),
    Num(&'a mut Option<f64>),
}

impl fmt::Display for Camera {
    /// Writes the camera back in SPEC syntax (`Camera::parse` reads it back exactly).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = |v: DVec3| format!("{:?},{:?},{:?}", v.x, v.y, v.z);
        if let Projection::Orthographic { .. } = self.projection {
            write!(f, "ortho;")?;
        }
        write!(
            f,
            "eye={};target={};up={};",
            v(self.eye),
            v(self.target),
            v(self.up)
        )?;
        match self.projection {
            Projection::Pinhole { fov_deg } => write!(f, "fov={fov_deg:?}"),
            Projection::Orthographic { height } => write!(f, "height={height:?}"),
        }
    }
}
