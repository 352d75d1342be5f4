//! lalo's raytracer: scenes, BVH builders, cameras, the BVH traversal kernels written with the IR builder,
//! the render pipeline shared by `lalo render` and the benchmarks, the f64 CPU reference renderer and image
//! metrics.

pub mod builtin;
pub mod bvh;
pub mod camera;
pub mod heatmap;
pub mod kernel;
pub mod metrics;
mod obj;
pub mod pipeline;
mod ply;
pub mod rays;
pub mod reference;
pub mod robust;
pub mod scene;
pub mod wide;

pub use bvh::{Builder, Bvh, BvhStats, SahParams};
pub use camera::{Camera, Projection, Ray};
pub use metrics::{compare, hit_checksum, Comparison, Pixels};
pub use reference::{render, Accel, Frame, Hit};
pub use scene::{Aabb, LoadOptions, LoadReport, Scene};
