//! The kernel's robustness features, `--robust auto|full|minimal|LIST`, and the analysis behind `auto`.
//!
//! | feature | what it guards against | where its code lives |
//! |---|---|---|
//! | `safe-inverse` | `1 / 0` and `0 * inf` in the slab test when a direction component is (near) zero | kernel |
//! | `ize` | the slab test's rounding culling a box the ray meets at its boundary (Ize 2013) | kernel |
//! | `watertight` | cracks between neighbours (Woop, Benthin, Wald 2013; else Möller-Trumbore) | kernel |
//! | `rebase` | world coordinates quantised to f32 far from the origin: the host subtracts the eye in f64 | host |
//! | `exact-edges` | an edge function that rounds to 0 but is not 0 exactly (ties on shared edges) | kernel |
//! | `plane-distance` | the barycentric distance and the sheared edges losing a triangle much larger than its distance | kernel, host |
//!
//! # The analysis of `auto`
//!
//! With `u = 2^-24`, f32's unit roundoff, for one scene, camera and image:
//!
//! - `safe-inverse`: the unnormalised direction `forward + sx right + sy up` is linear in the screen
//!   position, so each component takes its extremes at the image's corners. Left out when every component
//!   keeps one sign over the four corners with a magnitude above `1e-6` of the direction's (no ray component
//!   is 0 or rounds to below [`MIN_DIR`](crate::kernel::MIN_DIR)) and the eye is outside the scene's bounds
//!   (no box plane through the eye can give a far distance of exactly 0 that matters).
//! - `ize`, `watertight`: always included. No cheap analysis of a view rules out a ray meeting a box at its
//!   boundary or a shared edge, and their measured cost is within the noise of a frame.
//! - `rebase`: world coordinates carry an error up to `u M` (`M` the largest coordinate magnitude of the eye
//!   and the scene's bounds). Included when that exceeds 1/256 of a pixel's footprint at the nearest point
//!   of the scene's bounds (pinhole: distance x `2 tan(fov / 2) / height`; orthographic: `height / pixels`),
//!   or when the eye is inside the bounds (the nearest surface may be arbitrarily close).
//! - `exact-edges`: included when the view direction has a zero component (it is parallel to an axis or to
//!   a coordinate plane): then rays travel in coordinate planes, through vertices and edges with exactly
//!   representable coordinates, and the edge functions there are exactly 0. For any other view a ray meets
//!   an edge exactly with probability zero, and the f32 test is already watertight.
//! - `plane-distance`: the barycentric distance `t = (u z_a + v z_b + w z_c) / det` has an error up to about
//!   `8 u R` (`R` the largest distance of the triangle's vertices from the eye; pbrt-v3 derives a bound of
//!   this form), against the distance `D` from the eye to the triangle's bounding box. Included when some
//!   triangle has `8 u R > 2^-12 D`: then its distance can be wrong by more than the kernel's cull pad, and
//!   surfaces that close in depth can swap. The sheared vertices' errors, `u R` as well, move such a
//!   triangle's edges near the eye by `u R` too, which the edge moments it brings avoid. Its own plane is
//!   rounded too: the f32 normal turns it by up to `u` about the point its offset is taken at, which the
//!   host makes the f64 plane's point nearest the eye, so the plane is off by at most about `2 u t` at a
//!   hit at distance `t` however large the triangle (taken at a vertex it was off by `u R`, which put a
//!   tilted 1e5 ground behind a 1e-3 object seen from 5e-4; an untilted ground's normal is exact).
//!
//! `exact-edges` and `plane-distance` refine the watertight test and are left out without it. With
//! `plane-distance` the edge functions come from the host's f64 edge moments instead of the sheared
//! vertices, so `exact-edges`, which corrects the sheared ones, has no code in that kernel.

use anyhow::{bail, Result};
use glam::DVec3;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

use crate::camera::{Camera, Projection};
use crate::kernel::KernelConfig;
use crate::scene::Scene;

/// f32's unit roundoff.
const U: f64 = 1.0 / (1u64 << 24) as f64;

/// One robustness feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Feature {
    /// Replace tiny direction components before inverting.
    SafeInverse,
    /// Pad box far distances (Ize 2013).
    Ize,
    /// The watertight ray/triangle test.
    Watertight,
    /// Rebase the scene at the eye in f64 on the host.
    Rebase,
    /// Exact signs of the watertight test's edge functions.
    ExactEdges,
    /// The hit distance from the triangle's plane.
    PlaneDistance,
}

impl Feature {
    /// Every feature, in the order of the report.
    pub const ALL: [Feature; 6] = [
        Feature::SafeInverse,
        Feature::Ize,
        Feature::Watertight,
        Feature::Rebase,
        Feature::ExactEdges,
        Feature::PlaneDistance,
    ];

    /// The name on the command line and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Feature::SafeInverse => "safe-inverse",
            Feature::Ize => "ize",
            Feature::Watertight => "watertight",
            Feature::Rebase => "rebase",
            Feature::ExactEdges => "exact-edges",
            Feature::PlaneDistance => "plane-distance",
        }
    }
}

/// The features a kernel is built with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Robustness {
    /// Replace tiny direction components before inverting (no inf/NaN in the slab test).
    pub robust_inverse: bool,
    /// Pad box far distances (Ize 2013).
    pub ize_padding: bool,
    /// The watertight ray/triangle test (else Möller-Trumbore).
    pub watertight: bool,
    /// Rebase vertices and boxes at the eye in f64 before rounding them to f32.
    pub rebase: bool,
    /// Exact signs of the watertight test's edge functions.
    pub exact_edges: bool,
    /// The hit distance and edge functions from the triangle's plane and edge moments (precomputed in f64).
    pub plane_distance: bool,
}

impl Default for Robustness {
    /// The three measures of the original kernel, none of the newer ones.
    fn default() -> Self {
        Robustness {
            robust_inverse: true,
            ize_padding: true,
            watertight: true,
            rebase: false,
            exact_edges: false,
            plane_distance: false,
        }
    }
}

impl Robustness {
    /// `cfg` with these features (its traversal, stack and fma promise kept).
    pub fn configure(self, cfg: KernelConfig) -> KernelConfig {
        KernelConfig {
            robust_inverse: self.robust_inverse,
            ize_padding: self.ize_padding,
            watertight: self.watertight,
            rebase: self.rebase,
            exact_edges: self.exact_edges,
            plane_distance: self.plane_distance,
            ..cfg
        }
    }
    /// Every feature.
    pub const FULL: Robustness = Robustness {
        robust_inverse: true,
        ize_padding: true,
        watertight: true,
        rebase: true,
        exact_edges: true,
        plane_distance: true,
    };
    /// No feature.
    pub const MINIMAL: Robustness = Robustness {
        robust_inverse: false,
        ize_padding: false,
        watertight: false,
        rebase: false,
        exact_edges: false,
        plane_distance: false,
    };

    /// Whether `f` is on.
    pub fn has(&self, f: Feature) -> bool {
        match f {
            Feature::SafeInverse => self.robust_inverse,
            Feature::Ize => self.ize_padding,
            Feature::Watertight => self.watertight,
            Feature::Rebase => self.rebase,
            Feature::ExactEdges => self.exact_edges,
            Feature::PlaneDistance => self.plane_distance,
        }
    }

    /// This set with `f` turned on or off.
    pub fn with(mut self, f: Feature, on: bool) -> Robustness {
        *match f {
            Feature::SafeInverse => &mut self.robust_inverse,
            Feature::Ize => &mut self.ize_padding,
            Feature::Watertight => &mut self.watertight,
            Feature::Rebase => &mut self.rebase,
            Feature::ExactEdges => &mut self.exact_edges,
            Feature::PlaneDistance => &mut self.plane_distance,
        } = on;
        self
    }

    /// The features that are on, comma-separated (`none` for none).
    pub fn list(&self) -> String {
        let on: Vec<&str> = Feature::ALL
            .iter()
            .filter(|f| self.has(**f))
            .map(|f| f.name())
            .collect();
        if on.is_empty() {
            "none".into()
        } else {
            on.join(",")
        }
    }
}

/// What `--robust` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RobustChoice {
    /// Decided per scene and camera ([`analyse`]).
    #[default]
    Auto,
    /// Exactly these features.
    Set(Robustness),
}

impl RobustChoice {
    /// Parses `auto`, `full`, `minimal` or a comma-separated list of feature names (`none` for none).
    pub fn parse(s: &str) -> Result<RobustChoice> {
        Ok(match s.trim() {
            "auto" => RobustChoice::Auto,
            "full" => RobustChoice::Set(Robustness::FULL),
            "minimal" | "none" => RobustChoice::Set(Robustness::MINIMAL),
            list => {
                let mut r = Robustness::MINIMAL;
                for item in list.split(',').map(str::trim).filter(|i| !i.is_empty()) {
                    let Some(f) = Feature::ALL.into_iter().find(|f| f.name() == item) else {
                        let names: Vec<&str> = Feature::ALL.iter().map(|f| f.name()).collect();
                        bail!(
                            "--robust: unknown feature `{item}`; expected auto, full, minimal or a list of {}",
                            names.join(", ")
                        );
                    };
                    r = r.with(f, true);
                }
                RobustChoice::Set(r)
            }
        })
    }
}

impl fmt::Display for RobustChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobustChoice::Auto => write!(f, "auto"),
            RobustChoice::Set(r) if *r == Robustness::FULL => write!(f, "full"),
            RobustChoice::Set(r) if *r == Robustness::MINIMAL => write!(f, "minimal"),
            RobustChoice::Set(r) => write!(f, "{}", r.list()),
        }
    }
}

/// One feature's line of the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Decision {
    /// `included` or `left_out`.
    pub status: &'static str,
    /// Why.
    pub reason: String,
}

/// The report's `robust`: per feature name, whether it was included and why.
pub type Decisions = BTreeMap<&'static str, Decision>;

/// The features for `choice` on this scene, camera and image, with the reason for each.
pub fn resolve(
    choice: RobustChoice,
    scene: &Scene,
    camera: &Camera,
    width: u32,
    height: u32,
) -> (Robustness, Decisions) {
    let mut out = Decisions::new();
    let mut r = Robustness::MINIMAL;
    let auto = matches!(choice, RobustChoice::Auto);
    let asked = match choice {
        RobustChoice::Set(s) => Some(s),
        RobustChoice::Auto => None,
    };
    let analysis = auto.then(|| analyse(scene, camera, width, height));
    for f in Feature::ALL {
        let (mut on, mut reason) = match (&analysis, asked) {
            (Some(a), _) => a[&f].clone(),
            (None, Some(s)) => (s.has(f), format!("--robust {choice}")),
            (None, None) => unreachable!("auto has an analysis"),
        };
        if on && matches!(f, Feature::ExactEdges | Feature::PlaneDistance) && !r.watertight {
            on = false;
            reason = "it refines the watertight test, which is left out".into();
        }
        r = r.with(f, on);
        out.insert(
            f.name(),
            Decision {
                status: if on { "included" } else { "left_out" },
                reason,
            },
        );
    }
    // With plane distance the kernel decides edges from f64 edge moments, and the sheared test whose signs
    // exact edges make exact is not built: report what the kernel holds.
    if r.plane_distance && r.exact_edges {
        r = r.with(Feature::ExactEdges, false);
        out.insert(
            Feature::ExactEdges.name(),
            Decision {
                status: "left_out",
                reason: "plane-distance decides edges from f64 edge moments; the sheared test it would refine \
                         is not built"
                    .into(),
            },
        );
    }
    (r, out)
}

/// `auto`'s decision and reason for every feature (see the module documentation).
pub fn analyse(
    scene: &Scene,
    camera: &Camera,
    width: u32,
    height: u32,
) -> BTreeMap<Feature, (bool, String)> {
    let lo = DVec3::from(scene.bounds.min.map(f64::from));
    let hi = DVec3::from(scene.bounds.max.map(f64::from));
    let eye = camera.eye;
    let inside = (0..3).all(|k| lo[k] <= eye[k] && eye[k] <= hi[k]);
    let nearest = eye.clamp(lo, hi).distance(eye);
    let b = camera.basis();
    let aspect = f64::from(width) / f64::from(height);
    let mut out = BTreeMap::new();

    // Safe inverse: the direction's components over the image's corners.
    let (half_w, half_h) = match camera.projection {
        Projection::Pinhole { fov_deg } => {
            let t = (0.5 * fov_deg.to_radians()).tan();
            (t * aspect, t)
        }
        Projection::Orthographic { .. } => (0.0, 0.0),
    };
    let corners = [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
        .map(|(sx, sy)| b.forward + b.right * (sx * half_w) + b.up * (sy * half_h));
    let zero_axis = (0..3).find(|&k| {
        let s = corners.map(|d| d[k] / d.length());
        let one_sign = s.iter().all(|&c| c > 1e-6) || s.iter().all(|&c| c < -1e-6);
        !one_sign
    });
    out.insert(
        Feature::SafeInverse,
        match (zero_axis, inside) {
            (Some(k), _) => (
                true,
                format!(
                    "the direction's {} component changes sign or nears 0 over the image",
                    ["x", "y", "z"][k]
                ),
            ),
            (None, true) => (
                true,
                "the eye is inside the scene's bounds: a box plane may pass through it".into(),
            ),
            (None, false) => (
                false,
                "every direction component keeps its sign over the image, above 1e-6 of the \
                 direction, and the eye is outside the scene's bounds"
                    .into(),
            ),
        },
    );
    let always =
        "no analysis of a view rules it out, and its measured cost is within a frame's noise";
    out.insert(Feature::Ize, (true, always.into()));
    out.insert(Feature::Watertight, (true, always.into()));

    // Rebase: world rounding against a pixel's footprint at the nearest point of the scene.
    let m = [lo, hi, eye]
        .iter()
        .map(|v| v.abs().max_element())
        .fold(0.0, f64::max);
    let world_err = U * m;
    let footprint = match camera.projection {
        Projection::Pinhole { fov_deg } => {
            nearest * 2.0 * (0.5 * fov_deg.to_radians()).tan() / f64::from(height)
        }
        Projection::Orthographic { height: h } => h / f64::from(height),
    };
    out.insert(
        Feature::Rebase,
        if inside && matches!(camera.projection, Projection::Pinhole { .. }) {
            (
                true,
                format!(
                    "the eye is inside the scene's bounds; world coordinates carry errors up to {world_err:.1e}"
                ),
            )
        } else if world_err > footprint / 256.0 {
            (
                true,
                format!(
                    "world coordinates up to {m:.3e} carry f32 errors up to {world_err:.1e}, more than \
                     1/256 of the {footprint:.1e} pixel footprint at the scene"
                ),
            )
        } else {
            (
                false,
                format!(
                    "world coordinates up to {m:.3e} carry f32 errors up to {world_err:.1e}, below 1/256 \
                     of the {footprint:.1e} pixel footprint at the scene"
                ),
            )
        },
    );

    // Exact edges: a view direction with a zero component.
    let f = b.forward;
    let zero: Vec<&str> = (0..3)
        .filter(|&k| f[k] == 0.0)
        .map(|k| ["x", "y", "z"][k])
        .collect();
    out.insert(
        Feature::ExactEdges,
        if zero.is_empty() {
            (
                false,
                "the view direction has no zero component: rays meet edges exactly with probability 0"
                    .into(),
            )
        } else {
            (
                true,
                format!(
                    "the view direction's {} component{} 0: rays run in coordinate planes through \
                     exactly representable edges",
                    zero.join(", "),
                    if zero.len() == 1 { " is" } else { "s are" }
                ),
            )
        },
    );

    // Plane distance: the barycentric distance's error bound against the triangle's distance.
    let mut worst: (f64, u32) = (0.0, 0);
    for id in 0..scene.triangles.len() as u32 {
        let v = scene.triangle_f64(id).map(DVec3::from);
        let r = v.iter().map(|p| p.distance(eye)).fold(0.0, f64::max);
        let tlo = v[0].min(v[1]).min(v[2]);
        let thi = v[0].max(v[1]).max(v[2]);
        let d = eye.clamp(tlo, thi).distance(eye);
        let ratio = if d > 0.0 {
            8.0 * U * r / d
        } else {
            f64::INFINITY
        };
        if ratio > worst.0 {
            worst = (ratio, id);
        }
    }
    let limit = 1.0 / 4096.0;
    out.insert(
        Feature::PlaneDistance,
        if worst.0 > limit {
            (
                true,
                format!(
                    "triangle {}'s barycentric distance may be off by {:.1e} of its distance, more than \
                     the 2^-12 cull pad",
                    worst.1, worst.0
                ),
            )
        } else {
            (
                false,
                format!(
                    "every triangle's barycentric distance is within {:.1e} of its distance, below the \
                     2^-12 cull pad",
                    worst.0
                ),
            )
        },
    );
    out
}
