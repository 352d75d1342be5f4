//! What `lalo view` records: one entry per frame and a summary, as JSON.

use serde::Serialize;

/// One presented frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameRecord {
    /// Frame number, from 0.
    pub frame: u32,
    /// The lowering (`approach/variant`).
    pub lowering: String,
    /// `wgsl` or `spv`.
    pub backend: &'static str,
    /// `median` or `sah`.
    pub builder: &'static str,
    /// `stack`, `short-stack` or `stackless`.
    pub traversal: &'static str,
    /// Stack entries of the kernel (0 for stackless).
    pub stack_size: u32,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// The camera, as `--camera` takes it.
    pub camera: String,
    /// Milliseconds to build, lower, simplify and emit the kernel, when this frame recompiled it.
    pub compile_ms: Option<f64>,
    /// The kernel's compute pass by GPU timestamps (`null` without them); with a ray set, the ray kernel's
    /// pass from submit to done on the host. A frame that rebuilt the kernel
    /// is left out of the medians: its first dispatch is not a steady frame (on lavapipe its timestamps
    /// read far below the steady frames', for reasons not examined).
    pub kernel_ms: Option<f64>,
    /// Host time from one frame's start to the next's (acquire, encode, submit, wait, present).
    pub frame_ms: f64,
    /// Million rays per second over `kernel_ms` (else `frame_ms`): the ray set's rays when one is traced.
    pub mrays_per_s: f64,
    /// The ray set traced after the camera's rays (kind, order, count, hits, the camera pass's time,
    /// checksum), as `lalo render`'s report gives it; `null` for camera rays alone.
    pub rays: Option<lalo_raytrace::pipeline::RaysReport>,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: u32,
    /// Bytes written from host to device this frame for the camera (uniform blocks), counted at each write;
    /// with a ray set, its rays and the composed image as well.
    pub camera_bytes_up: u64,
    /// Bytes mapped and read by the host this frame for the readout (timestamps, overflow count); with a ray
    /// set, both kernels' outputs instead.
    pub readout_bytes_down: u64,
    /// Bytes written when this frame rebuilt the kernel (uniform blocks, scene, BVH, the image size), else 0.
    pub upload_bytes: u64,
    /// Bytes mapped for a screenshot of this frame (padded rows; the outputs too for the `p` key), else 0.
    pub screenshot_bytes_down: u64,
    /// Where the screenshot of this frame was written.
    pub screenshot: Option<String>,
    /// The shade drawn on the host instead of the image (its name and range, or the pixels the mismatch
    /// overlay marked), as `lalo render`'s report gives it; `null` for the normal image. The kernel of a
    /// counter shade is the instrumented one, whose time is no timing: its `kernel_ms` is `null`.
    pub shade: Option<lalo_raytrace::pipeline::ShadeReport>,
}

/// The run of `lalo view`: where it ran and every frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewReport {
    /// The scene's name.
    pub scene: String,
    /// Its triangles.
    pub triangles: usize,
    /// The adapter (name, driver, device type).
    pub adapter: String,
    /// The surface's texture format.
    pub surface_format: String,
    /// The present mode.
    pub present_mode: String,
    /// `timestamp` (GPU) or `host` (no timestamp queries, or a ray set traced): where `kernel_ms` comes from.
    pub timing: &'static str,
    /// Median kernel milliseconds over frames that did not recompile.
    pub kernel_ms_median: Option<f64>,
    /// Median frame milliseconds over frames that did not recompile.
    pub frame_ms_median: Option<f64>,
    /// Host-to-device bytes per frame for the camera (the image itself stays on the device): the most
    /// any frame wrote.
    pub bytes_up_per_frame: u64,
    /// Device-to-host bytes per frame for the readout: the most any frame read.
    pub bytes_down_per_frame: u64,
    /// Every frame.
    pub frames: Vec<FrameRecord>,
}

impl ViewReport {
    /// The report as pretty-printed JSON with a final newline.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serialises") + "\n"
    }
}

/// The median of `v` (`None` when empty).
pub(crate) fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}
