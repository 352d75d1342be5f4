//! Scenes, BVH builders, cameras, the f64 CPU reference renderer and image metrics.
