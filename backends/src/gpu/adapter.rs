//! Finding and describing Vulkan adapters.

use super::GpuError;

/// What lalo records about an adapter: identity, driver, and the limits and features that matter to it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterDesc {
    /// The adapter's name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// The driver's name, e.g. `llvmpipe`.
    pub driver: String,
    /// The driver's version string, e.g. `Mesa 22.3.6 (LLVM 15.0.6)`.
    pub driver_info: String,
    /// `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu` or `Other`.
    pub device_type: String,
    /// The wgpu backend (always `vulkan` here).
    pub backend: String,
    /// Largest storage-buffer binding, in bytes.
    pub max_storage_buffer_binding_size: u64,
    /// Largest workgroup count of one dispatch along each dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// Most invocations in one workgroup.
    pub max_compute_invocations_per_workgroup: u32,
    /// Whether GPU timestamp queries are offered.
    pub timestamp: bool,
    /// Whether shaders can be passed to the driver unmodified (SPIR-V runs).
    pub passthrough: bool,
}

impl AdapterDesc {
    fn of(a: &wgpu::Adapter) -> AdapterDesc {
        let info = a.get_info();
        let limits = a.limits();
        let features = a.features();
        AdapterDesc {
            name: info.name,
            driver: info.driver,
            driver_info: info.driver_info,
            device_type: format!("{:?}", info.device_type),
            backend: info.backend.to_str().to_owned(),
            max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
            max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
            max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
            timestamp: features.contains(wgpu::Features::TIMESTAMP_QUERY),
            passthrough: features.contains(wgpu::Features::PASSTHROUGH_SHADERS),
        }
    }
}

/// A Vulkan-only wgpu instance.
pub fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    })
}

/// Preference of a device type: lower is better.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

/// The Vulkan adapters, best first (discrete > integrated > virtual > CPU > other).
fn adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut v = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
    // Stable: adapters of one type keep the driver's order.
    v.sort_by_key(|a| rank(a.get_info().device_type));
    v
}

/// Every Vulkan adapter on this machine, best first.
pub fn list_adapters() -> Vec<AdapterDesc> {
    adapters(&instance()).iter().map(AdapterDesc::of).collect()
}

/// The best adapter, or the best whose name contains `filter` (case-insensitive); with `surface`, only
/// adapters that can present to it.
pub(super) fn choose(
    instance: &wgpu::Instance,
    filter: Option<&str>,
    from_env: bool,
    surface: Option<&wgpu::Surface<'_>>,
) -> Result<(wgpu::Adapter, AdapterDesc), GpuError> {
    let mut all = adapters(instance);
    if all.is_empty() {
        return Err(GpuError::NoAdapter);
    }
    if let Some(s) = surface {
        let names: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
        all.retain(|a| a.is_surface_supported(s));
        if all.is_empty() {
            return Err(GpuError::NoPresentingAdapter { available: names });
        }
    }
    let wanted = filter.map(str::to_lowercase);
    let pos = all.iter().position(|a| match &wanted {
        Some(f) => a.get_info().name.to_lowercase().contains(f.as_str()),
        None => true,
    });
    match pos {
        Some(i) => {
            let a = all.into_iter().nth(i).ok_or(GpuError::NoAdapter)?;
            let d = AdapterDesc::of(&a);
            Ok((a, d))
        }
        None => Err(GpuError::NoMatchingAdapter {
            filter: filter.unwrap_or_default().to_owned(),
            from_env,
            available: all.iter().map(|a| a.get_info().name).collect(),
        }),
    }
}
