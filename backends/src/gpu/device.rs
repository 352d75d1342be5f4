//! Opening the device on the chosen adapter, and the waits and error checks every step of a run makes.

use super::{adapter, error_chain, AdapterDesc, Gpu, GpuError, ADAPTER_ENV};
use lalo_ir::Kernel;
use std::sync::{Arc, Mutex};
use std::time::Duration;

impl Gpu {
    /// Opens the best Vulkan adapter (discrete > integrated > virtual > CPU), or the first whose name
    /// contains `filter`, else `LALO_ADAPTER`; requests passthrough shaders and timestamps where offered.
    pub fn new(filter: Option<&str>) -> Result<Gpu, GpuError> {
        Gpu::open(&adapter::instance(), filter, None)
    }

    /// As [`Gpu::new`], among the adapters of `instance` that can present to `surface` (made from the
    /// same instance, see [`super::vulkan_instance`]).
    pub fn for_surface(
        instance: &wgpu::Instance,
        surface: &wgpu::Surface<'_>,
        filter: Option<&str>,
    ) -> Result<Gpu, GpuError> {
        Gpu::open(instance, filter, Some(surface))
    }

    fn open(
        instance: &wgpu::Instance,
        filter: Option<&str>,
        surface: Option<&wgpu::Surface<'_>>,
    ) -> Result<Gpu, GpuError> {
        let env = std::env::var(ADAPTER_ENV).ok().filter(|s| !s.is_empty());
        let (filter, from_env) = match (filter, env.as_deref()) {
            (Some(f), _) => (Some(f), false),
            (None, Some(e)) => (Some(e), true),
            (None, None) => (None, false),
        };
        let (adapter, desc) = adapter::choose(instance, filter, from_env, surface)?;

        let offered = adapter.features();
        let wanted = wgpu::Features::PASSTHROUGH_SHADERS
            | wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES;
        let required_features = offered & wanted;
        // Ask for the adapter's own limits: the defaults would hide e.g. a 2 GiB storage binding.
        let required_limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("lalo"),
            required_features,
            required_limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuError::RequestDevice {
            adapter: desc.name.clone(),
            message: error_chain(&e),
        })?;

        let lost = Arc::new(Mutex::new(None));
        let lost_cb = Arc::clone(&lost);
        device.set_device_lost_callback(move |reason, message| {
            if reason != wgpu::DeviceLostReason::Destroyed {
                *lost_cb.lock().unwrap_or_else(|p| p.into_inner()) =
                    Some(format!("{reason:?}: {message}"));
            }
        });
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let uncaptured_cb = Arc::clone(&uncaptured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            uncaptured_cb
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(error_chain(&e));
        }));

        Ok(Gpu {
            timestamps: required_features.contains(wgpu::Features::TIMESTAMP_QUERY),
            passthrough: required_features.contains(wgpu::Features::PASSTHROUGH_SHADERS),
            adapter: desc,
            raw_adapter: adapter,
            device,
            queue,
            lost,
            uncaptured,
        })
    }

    /// The adapter this device runs on.
    pub fn adapter(&self) -> &AdapterDesc {
        &self.adapter
    }

    /// The wgpu adapter (for a surface's capabilities).
    pub fn wgpu_adapter(&self) -> &wgpu::Adapter {
        &self.raw_adapter
    }

    /// The wgpu device, for callers that add their own passes (the viewer's present pass).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The device's queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Whether SPIR-V can be run unmodified.
    pub fn has_passthrough(&self) -> bool {
        self.passthrough
    }

    /// Whether dispatches are timed with GPU timestamps.
    pub fn has_timestamps(&self) -> bool {
        self.timestamps
    }

    /// Waits (bounded) for submission `index`.
    pub(super) fn wait(
        &self,
        k: &Kernel,
        index: wgpu::SubmissionIndex,
        timeout: Duration,
        what: &'static str,
    ) -> Result<(), GpuError> {
        let r = self.device.poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: Some(timeout),
        });
        self.check_no_loss(k)?;
        match r {
            Ok(_) => Ok(()),
            Err(wgpu::PollError::Timeout) => Err(GpuError::Timeout {
                kernel: k.name.clone(),
                seconds: timeout.as_secs_f64(),
                what,
            }),
            Err(e) => Err(GpuError::Run {
                kernel: k.name.clone(),
                message: e.to_string(),
            }),
        }
    }

    pub(super) fn check_no_loss(&self, k: &Kernel) -> Result<(), GpuError> {
        match self.lost.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
            Some(message) => Err(GpuError::DeviceLost {
                kernel: k.name.clone(),
                message: message.clone(),
            }),
            None => Ok(()),
        }
    }

    pub(super) fn take_uncaptured(&self) -> Option<String> {
        let mut v = self.uncaptured.lock().unwrap_or_else(|p| p.into_inner());
        if v.is_empty() {
            None
        } else {
            Some(std::mem::take(&mut *v).join("; "))
        }
    }
}
