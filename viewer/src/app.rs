//! The window, its event loop, the live controls and the frame loop of `lalo view`.

use crate::orbit::Orbit;
use crate::present::{self, Bound, Presenter, Traffic};
use crate::rays::{output_bytes, RayStage};
use crate::report::{median, FrameRecord, ViewReport};
use crate::shade::{self, ShadeStage};
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::gpu::{self, Gpu, GpuRunOptions, ResidentKernel};
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder, Bvh};
use lalo_raytrace::heatmap::Shade;
use lalo_raytrace::kernel::{self, Traversal};
use lalo_raytrace::pipeline::{self, Backend, GpuKernel, RenderConfig, StackSize};
use lalo_raytrace::rays::RayKind;
use lalo_raytrace::{reference, Scene};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key as WinitKey, NamedKey};
use winit::window::{Window, WindowId};

/// How `lalo view` runs.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// The scene, lowering, backend (`wgsl` or `spv`), traversal, stack, size, camera, robustness, rays and
    /// adapter of the first frame, as `lalo render` takes them; `builder` is ignored (see `builders`). A ray
    /// kind's defaults (AO radius, light) are resolved once, at the first camera, so that orbiting moves the
    /// camera and not the light.
    pub render: RenderConfig,
    /// The BVH builders the builder key cycles through; the first is used first.
    pub builders: Vec<Builder>,
    /// Render this many frames, then exit (`None`: until the window is closed).
    pub frames: Option<u32>,
    /// Key presses to apply, one before each frame after the first.
    pub keys: Vec<Key>,
    /// Write the last frame, read back from the surface, here (needs `frames`).
    pub screenshot: Option<PathBuf>,
    /// Write every frame, read back from the surface, into this folder as `frame-NNNN.png`.
    pub screenshots: Option<PathBuf>,
    /// Write the JSON report of the run here when it ends.
    pub report: Option<PathBuf>,
    /// Where the screenshot key writes its image and report.
    pub out_dir: PathBuf,
    /// What the first frame shows (the `v` key cycles [`Shade::ALL`]).
    pub shade: Shade,
}

/// What a key does; [`Key::from_char`] gives the keyboard's (and `--keys`') letters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    /// The next lowering in [`Approach::ALL`].
    NextLowering,
    /// The previous lowering.
    PrevLowering,
    /// WGSL <-> SPIR-V.
    Backend,
    /// The next BVH builder.
    Builder,
    /// stack -> short-stack -> stackless.
    Traversal,
    /// One stack entry fewer.
    StackDown,
    /// One stack entry more.
    StackUp,
    /// The stack at the BVH's exact bound.
    StackAuto,
    /// Orbit left.
    OrbitLeft,
    /// Orbit right.
    OrbitRight,
    /// Orbit up.
    OrbitUp,
    /// Orbit down.
    OrbitDown,
    /// Move closer.
    ZoomIn,
    /// Move away.
    ZoomOut,
    /// Back to the first camera.
    Reset,
    /// The next shade of [`shade::CYCLE`].
    Shade,
    /// Write the current frame and its report.
    Screenshot,
    /// Close the window.
    Quit,
    /// Nothing (a frame with no key in a script).
    Nothing,
}

/// The keys, for `--help` and the terminal.
pub const KEYS_HELP: &str = "l/L next/previous lowering, b WGSL<->SPIR-V, h BVH builder, t traversal, \
[ and ] stack size, 0 stack auto, v shade (normal, nodes, triangles, restarts, stack, mismatch, simt-efficiency), \
w/a/s/d or arrows orbit (or drag), z/x zoom (or wheel), right-drag pan, r reset camera, p screenshot (PNG + JSON), q or Esc quit, . nothing (in --keys)";

/// Radians per orbit key press.
const ORBIT_STEP: f64 = 0.15;
/// Radians per pixel of mouse drag.
const DRAG_RADIANS: f64 = 0.01;
/// Consecutive frames the surface may refuse before the run gives up.
const MAX_SKIPPED: u32 = 200;

impl Key {
    /// The key typed as `c`.
    pub fn from_char(c: char) -> Option<Key> {
        Some(match c {
            'l' => Key::NextLowering,
            'L' => Key::PrevLowering,
            'b' => Key::Backend,
            'h' => Key::Builder,
            't' => Key::Traversal,
            '[' => Key::StackDown,
            ']' => Key::StackUp,
            '0' => Key::StackAuto,
            'a' => Key::OrbitLeft,
            'd' => Key::OrbitRight,
            'w' => Key::OrbitUp,
            's' => Key::OrbitDown,
            'z' => Key::ZoomIn,
            'x' => Key::ZoomOut,
            'r' => Key::Reset,
            'v' => Key::Shade,
            'p' => Key::Screenshot,
            'q' => Key::Quit,
            '.' => Key::Nothing,
            _ => return None,
        })
    }

    /// A script of keys, one character each (see [`KEYS_HELP`]).
    pub fn parse_script(s: &str) -> Result<Vec<Key>> {
        s.chars()
            .enumerate()
            .map(|(i, c)| {
                Key::from_char(c).ok_or_else(|| {
                    anyhow!(
                        "--keys: `{c}` at position {} is not a key of lalo view ({KEYS_HELP})",
                        i + 1
                    )
                })
            })
            .collect()
    }
}

/// Opens the window and runs until it is closed or `frames` are done; the report of the run.
pub fn run(opts: ViewOptions) -> Result<ViewReport> {
    if opts.screenshot.is_some() && opts.frames.is_none() {
        bail!("--screenshot writes the last of --frames K frames; give --frames");
    }
    if !opts
        .render
        .backend
        .target()
        .is_some_and(|t| t.info().vulkan)
    {
        bail!(
            "lalo view runs the kernel on the Vulkan adapter: --backend wgsl or spv, not {}",
            opts.render.backend.name()
        );
    }
    if opts.builders.is_empty() {
        bail!("no BVH builder given");
    }
    if opts.shade != Shade::Normal && opts.render.traces_ray_set() {
        bail!(
            "--shade {}: heatmaps are of the camera's rays; --rays {} traces a ray set",
            opts.shade.name(),
            opts.render.rays
        );
    }
    let no_display = std::env::var_os("DISPLAY").is_none_or(|d| d.is_empty());
    if no_display {
        bail!("{}", headless_message("$DISPLAY is not set"));
    }
    eprintln!("loading {}", opts.render.scene);
    let (scene, load) = Scene::load_with(&opts.render.scene, &opts.render.load)?;
    eprintln!("loaded: {load}");
    let camera = opts.render.camera_for(&scene);
    let rays = opts.render.rays.resolved(&scene, &camera);
    let event_loop =
        EventLoop::new().map_err(|e| anyhow!("{}", headless_message(&e.to_string())))?;
    let mut app = App {
        opts,
        scene,
        rays,
        orbit: Orbit::new(camera),
        bvhs: Vec::new(),
        live: None,
        error: None,
        frames: Vec::new(),
        frame: 0,
        skipped: 0,
        last_start: None,
        drag: None,
        cursor: None,
        shoot_next: false,
        report: None,
    };
    event_loop
        .run_app(&mut app)
        .map_err(|e| anyhow!("the window's event loop failed: {e}"))?;
    if let Some(e) = app.error {
        return Err(e);
    }
    app.report
        .ok_or_else(|| anyhow!("the window closed before the first frame"))
}

/// Why there is no window, and what to do instead.
fn headless_message(why: &str) -> String {
    format!(
        "lalo view needs a window and there is no display ({why}). To write the image to a file instead, run \
         `lalo render` with the same flags; to run the viewer without a screen, start it under a virtual X \
         server: `xvfb-run -a -s \"-screen 0 1280x1024x24\" lalo view --frames 3 --screenshot view.png`"
    )
}

/// The lowering, backend, builder, traversal, stack and shade the keys change.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Setup {
    lowering: Approach,
    backend: Backend,
    builder: usize,
    traversal: Traversal,
    stack: StackSize,
    shade: Shade,
}

/// Everything that exists once the window does.
struct Live {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    presenter: Presenter,
    setup: Setup,
    /// The kernel on the device, its bind groups, what it was built from; `None` until prepared.
    kernel: Option<(GpuKernel, ResidentKernel, Bound)>,
    /// The kernel that traces a ray set from the camera kernel's hits (`--rays`, `--ray-order shuffled`).
    rays: Option<RayStage>,
    /// The shade drawn on the host, for any but `normal`.
    shade: Option<ShadeStage>,
    /// A setup to build before the next frame (a key changed it, or the window was resized).
    pending: Option<Setup>,
    /// The last error from a switch, shown in the title.
    note: Option<String>,
}

struct App {
    opts: ViewOptions,
    scene: Scene,
    /// The ray kind traced, its defaults resolved at the first camera.
    rays: RayKind,
    orbit: Orbit,
    bvhs: Vec<(usize, Bvh)>,
    live: Option<Live>,
    error: Option<anyhow::Error>,
    frames: Vec<FrameRecord>,
    frame: u32,
    skipped: u32,
    last_start: Option<Instant>,
    drag: Option<MouseButton>,
    cursor: Option<(f64, f64)>,
    shoot_next: bool,
    report: Option<ViewReport>,
}

impl App {
    fn fail(&mut self, el: &ActiveEventLoop, e: anyhow::Error) {
        self.error = Some(e);
        el.exit();
    }

    fn open(&mut self, el: &ActiveEventLoop) -> Result<Live> {
        let (w, h) = (self.opts.render.width, self.opts.render.height);
        let attrs = Window::default_attributes()
            .with_title("lalo view")
            .with_inner_size(PhysicalSize::new(w, h));
        let window = Arc::new(
            el.create_window(attrs)
                .map_err(|e| anyhow!("{}", headless_message(&e.to_string())))?,
        );
        let instance = gpu::vulkan_instance();
        let surface = instance
            .create_surface(window.clone())
            .context("creating a Vulkan surface for the window")?;
        let gpu = Gpu::for_surface(&instance, &surface, self.opts.render.adapter.as_deref())
            .map_err(|e| anyhow!("{e}"))?;
        let caps = surface.get_capabilities(gpu.wgpu_adapter());
        let format = present::pick_format(&caps.formats)?;
        let mut usage = wgpu::TextureUsages::RENDER_ATTACHMENT;
        let wants_capture = self.opts.screenshot.is_some() || self.opts.screenshots.is_some();
        if caps.usages.contains(wgpu::TextureUsages::COPY_SRC) {
            usage |= wgpu::TextureUsages::COPY_SRC;
        } else if wants_capture {
            bail!(
                "the window's surface on {} cannot be copied from (no COPY_SRC usage), so a screenshot \
                 of what was presented cannot be read back; `lalo render` writes the kernel's image",
                gpu.adapter().name
            );
        }
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage,
            format,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: wgpu::PresentMode::AutoNoVsync,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps
                .alpha_modes
                .first()
                .copied()
                .unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: vec![],
            color_space: wgpu::SurfaceColorSpace::Auto,
        };
        surface.configure(gpu.device(), &config);
        let presenter = Presenter::new(&gpu, format);
        let r = &self.opts.render;
        let setup = Setup {
            lowering: r.lowering.unwrap_or(Approach::VectorLocals),
            backend: r.backend,
            builder: 0,
            traversal: r.traversal,
            stack: r.stack,
            shade: self.opts.shade,
        };
        let a = gpu.adapter();
        eprintln!(
            "lalo view on {} ({}, {}), surface {:?} {}x{}; keys: {KEYS_HELP}",
            a.name, a.driver_info, a.device_type, format, config.width, config.height
        );
        Ok(Live {
            window,
            surface,
            config,
            gpu,
            presenter,
            setup,
            kernel: None,
            rays: None,
            shade: None,
            pending: Some(setup),
            note: None,
        })
    }

    /// Builds, lowers, emits and uploads the kernel of `setup` at the surface's size; the compile
    /// milliseconds and the bytes written to the device (the kernel's buffers and the present pass's size).
    fn prepare(&mut self, setup: Setup) -> Result<(f64, u64)> {
        let live = self.live.as_ref().expect("window open");
        let window = (live.config.width, live.config.height);
        let (w, h) = shade::grid(setup.shade, window)?;
        let camera = self.orbit.camera();
        let cfg = RenderConfig {
            lowering: Some(setup.lowering),
            backend: setup.backend,
            traversal: setup.traversal,
            stack: setup.stack,
            width: w,
            height: h,
            camera: Some(camera),
            builder: Some(self.opts.builders[setup.builder]),
            ..self.opts.render.clone()
        };
        let start = Instant::now();
        let bvh = bvh_of(
            &mut self.bvhs,
            &self.scene,
            &self.opts.builders,
            setup.builder,
        )?;
        if setup.shade != Shade::Normal && cfg.traces_ray_set() {
            bail!(
                "--shade {}: heatmaps are of the camera's rays, not a ray set",
                setup.shade.name()
            );
        }
        let gk = pipeline::gpu_kernel(&cfg, &self.scene, bvh, &camera, setup.shade.is_counter())?;
        let compile_ms = start.elapsed().as_secs_f64() * 1e3;
        let live = self.live.as_mut().expect("window open");
        let opts = GpuRunOptions {
            timeout: self.opts.render.timeout,
            ..GpuRunOptions::default()
        };
        let rk = live
            .gpu
            .resident(&gk.kernel, &gk.shader, &gk.inputs, &opts)
            .map_err(|e| anyhow!("{e}"))?;
        let mut t = Traffic {
            up: rk.uploaded_bytes(),
            down: 0,
        };
        let bound = live.presenter.bind(&live.gpu, &rk, &mut t)?;
        let how = (setup.shade, cfg.warp_width, cfg.bounds_policy());
        live.rays = match cfg.traces_ray_set() {
            true => {
                let cfg = RenderConfig {
                    rays: self.rays,
                    ..cfg
                };
                let at = (&self.scene, bvh, &camera);
                Some(RayStage::new(&live.gpu, &live.presenter, &cfg, at, &mut t)?)
            }
            false => None,
        };
        live.shade = (setup.shade != Shade::Normal)
            .then(|| ShadeStage::new(&live.gpu, &live.presenter, how, window, &mut t));
        live.kernel = Some((gk, rk, bound));
        live.setup = setup;
        Ok((compile_ms, t.up))
    }

    /// What `key` changes.
    fn press(&mut self, key: Key, el: &ActiveEventLoop) {
        let Some(live) = self.live.as_mut() else {
            return;
        };
        let mut s = live.setup;
        let lowerings = Approach::ALL;
        let at = lowerings.iter().position(|&a| a == s.lowering).unwrap_or(0);
        let current_stack = live.kernel.as_ref().map_or(0, |(g, _, _)| g.config.stack);
        match key {
            Key::NextLowering => s.lowering = lowerings[(at + 1) % lowerings.len()],
            Key::PrevLowering => {
                s.lowering = lowerings[(at + lowerings.len() - 1) % lowerings.len()]
            }
            Key::Backend => {
                // The next GPU target of the target list.
                let gpus: Vec<Backend> = lalo_targets::TARGETS
                    .iter()
                    .filter(|t| t.info().vulkan)
                    .map(|&t| Backend::Kernel(t))
                    .collect();
                let i = gpus.iter().position(|&b| b == s.backend).unwrap_or(0);
                s.backend = gpus[(i + 1) % gpus.len()];
            }
            Key::Builder => s.builder = (s.builder + 1) % self.opts.builders.len(),
            Key::Traversal => {
                let all = Traversal::ALL;
                let i = all.iter().position(|&t| t == s.traversal).unwrap_or(0);
                s.traversal = all[(i + 1) % all.len()];
            }
            Key::StackDown => s.stack = StackSize::Fixed(current_stack.saturating_sub(1)),
            Key::StackUp => s.stack = StackSize::Fixed(current_stack + 1),
            Key::StackAuto => s.stack = StackSize::Auto,
            Key::OrbitLeft => self.orbit.orbit(-ORBIT_STEP, 0.0),
            Key::OrbitRight => self.orbit.orbit(ORBIT_STEP, 0.0),
            Key::OrbitUp => self.orbit.orbit(0.0, ORBIT_STEP),
            Key::OrbitDown => self.orbit.orbit(0.0, -ORBIT_STEP),
            Key::ZoomIn => self.orbit.zoom(0.8),
            Key::ZoomOut => self.orbit.zoom(1.25),
            Key::Reset => self.orbit.reset(),
            Key::Shade => s.shade = shade::next(s.shade),
            Key::Screenshot => self.shoot_next = true,
            Key::Quit => el.exit(),
            Key::Nothing => {}
        }
        if s != live.setup {
            live.pending = Some(s);
        }
    }
}

/// The BVH of builder `i`, built on first use.
fn bvh_of<'a>(
    bvhs: &'a mut Vec<(usize, Bvh)>,
    scene: &Scene,
    builders: &[Builder],
    i: usize,
) -> Result<&'a Bvh> {
    if !bvhs.iter().any(|(j, _)| *j == i) {
        let builder = builders[i];
        eprintln!(
            "building a {} BVH over {} triangles",
            builder.name(),
            scene.triangles.len()
        );
        let b = bvh::build(scene, &builder)?;
        bvh::validate(&b, scene).context("the built BVH is invalid")?;
        bvhs.push((i, b));
    }
    Ok(&bvhs.iter().find(|(j, _)| *j == i).expect("built above").1)
}

impl App {
    /// One frame: apply the scripted key, rebuild the kernel if asked, write the camera, run, count,
    /// present, read the readout (and the surface, for a screenshot). `Ok(false)` when the surface
    /// gave no texture this time.
    fn redraw(&mut self, el: &ActiveEventLoop) -> Result<bool> {
        if self.frame > 0 && self.skipped == 0 {
            if let Some(&key) = self.opts.keys.get(self.frame as usize - 1) {
                self.press(key, el);
            }
        }
        let start = Instant::now();
        let mut compile_ms = None;
        let mut upload_bytes = 0;
        let pending = self.live.as_mut().and_then(|l| l.pending.take());
        if let Some(setup) = pending {
            match self.prepare(setup) {
                Ok((ms, bytes)) => {
                    compile_ms = Some(ms);
                    upload_bytes = bytes;
                    self.live.as_mut().expect("open").note = None;
                }
                // The first kernel must build; a later switch that fails keeps the kernel shown.
                Err(e) if self.live.as_ref().is_some_and(|l| l.kernel.is_some()) => {
                    eprintln!("lalo view: switch refused: {e:#}");
                    self.live.as_mut().expect("open").note = Some(format!("{e:#}"));
                }
                Err(e) => return Err(e),
            }
        }
        let camera = self.orbit.camera();
        let live = self.live.as_mut().expect("window open");
        let (gk, rk, bound) = live.kernel.as_mut().expect("prepared above");
        let (w, h) = rk.grid();
        let params = kernel::camera_params_at(&camera, w, h, gk.origin);
        // Every write and readback of the frame after a rebuild is counted here, where it happens.
        let mut frame = Traffic {
            // Counted by the runtime at each uniform block it writes.
            up: rk
                .set_params(&live.gpu, &params)
                .map_err(|e| anyhow!("{e}"))?,
            down: 0,
        };
        let timeout = self.opts.render.timeout;
        // A ray set goes through the host before anything is drawn; its traffic is this frame's.
        let traced = match &live.rays {
            Some(stage) => Some(stage.frame(
                &live.gpu,
                &live.presenter,
                (gk, rk),
                (&self.scene, &camera),
                self.rays,
                self.opts.render.ray_order,
                timeout,
                &mut frame,
            )?),
            None => None,
        };
        // So does a shade: the kernel's outputs come back and the picture goes up.
        let shaded = match &live.shade {
            Some(stage) => {
                let bvh = bvh_of(
                    &mut self.bvhs,
                    &self.scene,
                    &self.opts.builders,
                    live.setup.builder,
                )?;
                let at = (&self.scene, bvh, &camera);
                let k = (&*gk, &*rk);
                Some(stage.frame(&live.gpu, &live.presenter, k, at, timeout, &mut frame)?)
            }
            None => None,
        };
        let texture = match live.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded => {
                return Ok(false)
            }
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                live.surface.configure(live.gpu.device(), &live.config);
                return Ok(false);
            }
            other => bail!("the window's surface gave no texture: {other:?}"),
        };
        let last = self.opts.frames.is_some_and(|n| self.frame + 1 >= n);
        // One capture of the presented texture, written wherever this frame is wanted.
        let mut shot_paths = Vec::new();
        let key_shot = self.shoot_next.then(|| {
            self.opts
                .out_dir
                .join(format!("lalo-view-{:04}.png", self.frame))
        });
        shot_paths.extend(key_shot.clone());
        if let Some(dir) = &self.opts.screenshots {
            shot_paths.push(dir.join(format!("frame-{:04}.png", self.frame)));
        }
        if last {
            shot_paths.extend(self.opts.screenshot.clone());
        }
        let (kernel, shown) = match (&live.rays, &live.shade) {
            (Some(stage), _) => (None, stage.bound()),
            (None, Some(stage)) => (None, stage.bound()),
            (None, None) => (Some(&*rk), &*bound),
        };
        let (index, capture) = live.presenter.frame(
            &live.gpu,
            kernel,
            shown,
            &texture.texture,
            !shot_paths.is_empty(),
        )?;
        live.window.pre_present_notify();
        live.gpu.queue().present(texture);
        let stats = match (&traced, &shaded) {
            (Some(t), _) => present::FrameStats {
                kernel_ms: Some(t.kernel_ms),
                overflow_pixels: t.overflow_pixels,
            },
            (None, Some(s)) => present::FrameStats {
                kernel_ms: s.kernel_ms,
                overflow_pixels: s.overflow_pixels,
            },
            (None, None) => live
                .presenter
                .stats(&live.gpu, index, timeout, &mut frame)?,
        };
        let rays = traced.map(|t| t.report);
        let traced_rays = rays
            .as_ref()
            .map_or(f64::from(w) * f64::from(h), |r| r.count as f64);
        let mut shot = Traffic::default();
        if let Some(cap) = capture {
            let ((cw, ch), rgba) = cap.read(&live.gpu, timeout, &mut shot)?;
            for path in &shot_paths {
                write_png(path, cw, ch, &rgba)?;
            }
            let told = key_shot
                .as_ref()
                .or(self.opts.screenshot.as_ref().filter(|_| last));
            if let Some(p) = told {
                eprintln!("wrote {}", p.display());
            }
        }
        let screenshot = shot_paths.last().map(|p| p.display().to_string());
        let frame_ms = self
            .last_start
            .map_or(start.elapsed(), |t| start.duration_since(t))
            .as_secs_f64()
            * 1e3;
        self.last_start = Some(start);
        let per_ms = stats.kernel_ms.unwrap_or(frame_ms);
        let s = live.setup;
        let mut record = FrameRecord {
            frame: self.frame,
            lowering: s.lowering.to_string(),
            backend: s.backend.name(),
            builder: self.opts.builders[s.builder].name(),
            traversal: gk.config.traversal.name(),
            stack_size: gk.config.stack,
            width: w,
            height: h,
            camera: camera.to_string(),
            compile_ms,
            kernel_ms: stats.kernel_ms,
            frame_ms,
            mrays_per_s: traced_rays / (per_ms * 1e3),
            rays,
            overflow_pixels: stats.overflow_pixels,
            camera_bytes_up: frame.up,
            readout_bytes_down: frame.down,
            upload_bytes,
            screenshot_bytes_down: shot.down,
            screenshot,
            shade: shaded.map(|s| s.report),
        };
        live.window
            .set_title(&title(&self.scene.name, &record, live.note.as_deref()));
        if let Some(png) = key_shot {
            self.shoot_next = false;
            let json = png.with_extension("json");
            let ids = kernel::decode(&rk.read_outputs(&live.gpu).map_err(|e| anyhow!("{e}"))?)?.ids;
            record.screenshot_bytes_down += output_bytes(rk);
            let shot = serde_json::json!({
                "scene": self.scene.name,
                "triangles": self.scene.triangles.len(),
                "frame": record,
                "adapter": adapter_name(&live.gpu),
                "hit_checksum": lalo_raytrace::hit_checksum(&ids),
                "rays": record.rays,
                "robust": gk.decisions.iter().map(|(f, d)| (f.to_string(), d.status)).collect::<std::collections::BTreeMap<_, _>>(),
            });
            std::fs::write(&json, serde_json::to_string_pretty(&shot)? + "\n")
                .with_context(|| format!("writing {}", json.display()))?;
            eprintln!("wrote {}", json.display());
        }
        self.frames.push(record);
        self.frame += 1;
        Ok(true)
    }

    /// The report of the frames so far.
    fn finish(&mut self) -> Result<()> {
        let Some(live) = self.live.as_ref() else {
            return Ok(());
        };
        let steady: Vec<&FrameRecord> = self
            .frames
            .iter()
            .filter(|f| f.compile_ms.is_none())
            .collect();
        let report = ViewReport {
            scene: self.scene.name.clone(),
            triangles: self.scene.triangles.len(),
            adapter: adapter_name(&live.gpu),
            surface_format: format!("{:?}", live.config.format),
            present_mode: format!("{:?}", live.config.present_mode),
            // A ray set's passes run alone, timed on the host ([`Presenter::run_waited`]).
            timing: if live.gpu.has_timestamps()
                && live.rays.is_none()
                && self.frames.iter().all(|f| f.shade.is_none())
            {
                "timestamp"
            } else {
                "host"
            },
            kernel_ms_median: median(steady.iter().filter_map(|f| f.kernel_ms).collect()),
            frame_ms_median: median(steady.iter().skip(1).map(|f| f.frame_ms).collect()),
            // The most any frame moved for the camera and readout (a rebuild's uploads are apart).
            bytes_up_per_frame: self
                .frames
                .iter()
                .map(|f| f.camera_bytes_up)
                .max()
                .unwrap_or(0),
            bytes_down_per_frame: self
                .frames
                .iter()
                .map(|f| f.readout_bytes_down)
                .max()
                .unwrap_or(0),
            frames: self.frames.clone(),
        };
        if let Some(path) = &self.opts.report {
            std::fs::write(path, report.to_json())
                .with_context(|| format!("writing the report {}", path.display()))?;
        }
        let (up, down) = match live.rays {
            Some(_) => ("the camera, rays and image", "both kernels' outputs"),
            None => ("the camera", "the readout"),
        };
        eprintln!(
            "{} frames; kernel {} ms median ({}), frame {} ms median; per frame {} bytes up ({up}), {} down \
             ({down})",
            report.frames.len(),
            report.kernel_ms_median.map_or("-".into(), |m| format!("{m:.2}")),
            report.timing,
            report.frame_ms_median.map_or("-".into(), |m| format!("{m:.2}")),
            report.bytes_up_per_frame,
            report.bytes_down_per_frame
        );
        self.report = Some(report);
        Ok(())
    }

    fn resize(&mut self, size: PhysicalSize<u32>) {
        let Some(live) = self.live.as_mut() else {
            return;
        };
        if size.width == 0
            || size.height == 0
            || (size.width, size.height) == (live.config.width, live.config.height)
        {
            return;
        }
        live.config.width = size.width;
        live.config.height = size.height;
        live.surface.configure(live.gpu.device(), &live.config);
        live.pending = Some(live.pending.unwrap_or(live.setup));
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.live.is_some() {
            return;
        }
        match self.open(el) {
            Ok(live) => {
                live.window.request_redraw();
                self.live = Some(live);
            }
            Err(e) => self.fail(el, e),
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::Resized(size) => self.resize(size),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                let key = match &event.logical_key {
                    WinitKey::Named(NamedKey::Escape) => Some(Key::Quit),
                    WinitKey::Named(NamedKey::ArrowLeft) => Some(Key::OrbitLeft),
                    WinitKey::Named(NamedKey::ArrowRight) => Some(Key::OrbitRight),
                    WinitKey::Named(NamedKey::ArrowUp) => Some(Key::OrbitUp),
                    WinitKey::Named(NamedKey::ArrowDown) => Some(Key::OrbitDown),
                    WinitKey::Character(c) => c.chars().next().and_then(Key::from_char),
                    _ => None,
                };
                if let Some(k) = key {
                    self.press(k, el);
                }
            }
            WindowEvent::MouseInput { state, button, .. } => {
                self.drag = (state == ElementState::Pressed).then_some(button);
            }
            WindowEvent::CursorMoved { position, .. } => {
                let now = (position.x, position.y);
                if let (Some(button), Some(before)) = (self.drag, self.cursor) {
                    let (dx, dy) = (now.0 - before.0, now.1 - before.1);
                    let h = self
                        .live
                        .as_ref()
                        .map_or(1.0, |l| f64::from(l.config.height));
                    match button {
                        MouseButton::Left => {
                            self.orbit.orbit(-dx * DRAG_RADIANS, dy * DRAG_RADIANS)
                        }
                        _ => self.orbit.pan(-dx / h, dy / h),
                    }
                }
                self.cursor = Some(now);
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => f64::from(y),
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                self.orbit.zoom(0.9f64.powf(lines));
            }
            WindowEvent::RedrawRequested => {
                match self.redraw(el) {
                    Ok(true) => self.skipped = 0,
                    Ok(false) => {
                        self.skipped += 1;
                        if self.skipped > MAX_SKIPPED {
                            return self.fail(
                                el,
                                anyhow!("the window's surface gave no texture for {MAX_SKIPPED} frames in a row"),
                            );
                        }
                    }
                    Err(e) => return self.fail(el, e),
                }
                if self.opts.frames.is_some_and(|n| self.frame >= n) {
                    el.exit();
                } else if let Some(l) = &self.live {
                    l.window.request_redraw();
                }
            }
            _ => {}
        }
    }

    fn exiting(&mut self, _el: &ActiveEventLoop) {
        if let Err(e) = self.finish() {
            self.error.get_or_insert(e);
        }
    }
}

/// The title bar's readout.
fn title(scene: &str, f: &FrameRecord, note: Option<&str>) -> String {
    let stack = match f.traversal {
        "stackless" => "stackless".to_string(),
        t => format!("{t} {}", f.stack_size),
    };
    let time = match f.kernel_ms {
        Some(ms) => format!("{ms:.2} ms GPU"),
        None => format!("{:.2} ms frame", f.frame_ms),
    };
    let mut t = format!(
        "lalo view · {scene} · {} {} · {stack} · {} · {time} · {:.1} Mrays/s · overflow {}",
        f.lowering, f.backend, f.builder, f.mrays_per_s, f.overflow_pixels
    );
    if let Some(c) = f.compile_ms {
        t.push_str(&format!(" · compiled in {c:.0} ms"));
    }
    if let Some(n) = note {
        t.push_str(" · refused: ");
        t.push_str(n);
    }
    t
}

fn adapter_name(gpu: &Gpu) -> String {
    let a = gpu.adapter();
    format!("{} ({}, {})", a.name, a.driver_info, a.device_type)
}

/// Writes RGBA8 rows as a PNG, creating its folder.
fn write_png(path: &Path, w: u32, h: u32, rgba: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    reference::write_png(path, w, h, rgba)
}
