//! Orbit, pan and zoom of a camera around its target, as the viewer's mouse and keys drive it.
//!
//! The camera is left exactly as given until it is first moved, so frame 0 of `lalo view` renders the
//! same rays as `lalo render` with the same camera.

use glam::DVec3;
use lalo_raytrace::{Camera, Projection};

/// Steepest elevation, in radians, so the view never lines up with the up vector.
const MAX_PITCH: f64 = 1.5;

/// An orbiting camera: yaw and pitch of the eye around the target in the frame of the camera's up.
#[derive(Clone, Copy, Debug)]
pub struct Orbit {
    initial: Camera,
    camera: Camera,
    yaw: f64,
    pitch: f64,
    distance: f64,
}

impl Orbit {
    /// Starts at `camera`.
    pub fn new(camera: Camera) -> Orbit {
        let (yaw, pitch, distance) = angles(&camera);
        Orbit {
            initial: camera,
            camera,
            yaw,
            pitch,
            distance,
        }
    }

    /// The current camera.
    pub fn camera(&self) -> Camera {
        self.camera
    }

    /// Back to the camera it started at.
    pub fn reset(&mut self) {
        *self = Orbit::new(self.initial);
    }

    /// Turns the eye around the target by `dyaw` (about the up vector) and `dpitch` radians.
    pub fn orbit(&mut self, dyaw: f64, dpitch: f64) {
        self.yaw += dyaw;
        self.pitch = (self.pitch + dpitch).clamp(-MAX_PITCH, MAX_PITCH);
        self.place();
    }

    /// Moves eye and target along the image plane by fractions of the view's height.
    pub fn pan(&mut self, right: f64, up: f64) {
        let b = self.camera.basis();
        let scale = match self.camera.projection {
            Projection::Pinhole { fov_deg } => {
                2.0 * self.distance * (0.5 * fov_deg.to_radians()).tan()
            }
            Projection::Orthographic { height } => height,
        };
        let shift = (b.right * right + b.up * up) * scale;
        self.camera.target += shift;
        self.place();
    }

    /// Moves the eye towards the target by `factor` of its distance (pinhole), or narrows the view by
    /// it (orthographic); a factor above 1 moves away.
    pub fn zoom(&mut self, factor: f64) {
        let factor = factor.clamp(1e-3, 1e3);
        match &mut self.camera.projection {
            Projection::Pinhole { .. } => self.distance *= factor,
            Projection::Orthographic { height } => *height *= factor,
        }
        self.place();
    }

    /// Recomputes the eye from the angles and distance.
    fn place(&mut self) {
        let (e1, e2, up) = frame(self.camera.up);
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let dir = (e1 * cy + e2 * sy) * cp + up * sp;
        let eye = self.camera.target + dir * self.distance;
        if eye.is_finite() && eye != self.camera.target {
            self.camera.eye = eye;
        }
    }
}

/// Yaw, pitch and distance of the eye seen from the target.
fn angles(c: &Camera) -> (f64, f64, f64) {
    let (e1, e2, up) = frame(c.up);
    let v = c.eye - c.target;
    let distance = v.length();
    let d = v / distance;
    let pitch = d
        .dot(up)
        .clamp(-1.0, 1.0)
        .asin()
        .clamp(-MAX_PITCH, MAX_PITCH);
    let yaw = d.dot(e2).atan2(d.dot(e1));
    (yaw, pitch, distance)
}

/// Two unit vectors perpendicular to `up` and to each other, and `up` normalised.
fn frame(up: DVec3) -> (DVec3, DVec3, DVec3) {
    let up = up.normalize();
    let (e1, e2) = up.any_orthonormal_pair();
    (e1, e2, up)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::parse("eye=60,48,75;target=-3,0,-6;fov=40").unwrap()
    }

    #[test]
    fn unmoved_is_the_camera_given() {
        let o = Orbit::new(camera());
        assert_eq!(o.camera(), camera());
    }

    #[test]
    fn a_full_turn_comes_back_and_keeps_the_distance() {
        let mut o = Orbit::new(camera());
        let d0 = (o.camera().eye - o.camera().target).length();
        o.orbit(0.7, 0.0);
        assert!((o.camera().eye - camera().eye).length() > 1.0);
        let d1 = (o.camera().eye - o.camera().target).length();
        assert!((d1 - d0).abs() < 1e-9 * d0);
        o.orbit(2.0 * std::f64::consts::PI - 0.7, 0.0);
        assert!((o.camera().eye - camera().eye).length() < 1e-9 * d0);
        o.reset();
        assert_eq!(o.camera(), camera());
    }

    #[test]
    fn pitch_stops_short_of_the_pole() {
        let mut o = Orbit::new(camera());
        o.orbit(0.0, 10.0);
        let c = o.camera();
        let d = (c.eye - c.target).normalize();
        assert!(d.dot(DVec3::Y) < 1.0 - 1e-3);
        // Still a valid camera: its basis is finite.
        assert!(c.basis().right.is_finite());
    }

    #[test]
    fn zoom_and_pan_move_as_asked() {
        let mut o = Orbit::new(camera());
        let d0 = (o.camera().eye - o.camera().target).length();
        o.zoom(0.5);
        let d1 = (o.camera().eye - o.camera().target).length();
        assert!((d1 - 0.5 * d0).abs() < 1e-9 * d0);
        let t0 = o.camera().target;
        o.pan(0.1, 0.0);
        let moved = o.camera().target - t0;
        assert!(moved.dot(o.camera().basis().right) > 0.0);
        assert!(moved.dot(o.camera().basis().forward).abs() < 1e-9);
    }
}
