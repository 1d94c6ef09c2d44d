//! Adapter choice, the device with the adapter's real limits, adapter listing, and device-loss
//! and validation-error tracking.
//!
//! Policy: a hardware adapter (discrete, then integrated, then virtual GPU) when present, else the
//! software adapter (Mesa lavapipe, `DeviceType::Cpu`). `WGPU_BACKEND` restricts the backends
//! (CI sets `vulkan`, because without a Vulkan driver wgpu silently falls back to a GL adapter
//! that lacks most features). The device is created with `adapter.limits()`: wgpu's defaults
//! would cap storage bindings and buffer sizes far below what the hardware offers.

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a wait for submitted work may take before it counts as a hang: 120 s. The engine
/// paces its submits at about 0.25 s (gpu::pacing), so a wait this long is a GPU that stopped,
/// not a slow one; without a bound a hung device would block the host forever (Linux has no
/// watchdog for compute work on a headless GPU).
pub const DEFAULT_POLL_TIMEOUT: Duration = Duration::from_secs(120);

/// The bound on a software adapter (lavapipe): 600 s. It runs the kernels on the host's cores,
/// shared with every other process, and has no watchdog to protect; a submit is paced from the
/// last one's time, but the first (one step, with the cold-started deepest points of every
/// pair) of 1e5 AR 2 spheroids takes tens of seconds on a quiet 2-core host and outlasted 120 s
/// on a loaded one (benches/RESULTS.md).
pub const SOFTWARE_POLL_TIMEOUT: Duration = Duration::from_secs(600);

/// A device, its queue, and what is known about the adapter behind it.
pub struct GpuContext {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with (the adapter's own).
    pub limits: wgpu::Limits,
    lost: Arc<Mutex<Option<String>>>,
    errors: Arc<Mutex<Vec<String>>>,
    /// The wait bound of [`Self::wait`], in nanoseconds.
    poll_timeout_ns: AtomicU64,
}

/// One adapter as `ellipdem adapters` lists it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_storage_buffers_per_shader_stage: u32,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_compute_invocations_per_workgroup: u32,
    /// Whether `--backend gpu` would pick this adapter.
    pub preferred: bool,
}

/// The instance, from wgpu's environment variables. wgpu validates every indirect dispatch by
/// default with a compute pass of its own; the engine's only indirect arguments are the build
/// sizes that `rebuild_decide` copies from a host template or sets to zero
/// (shaders/list_rebuild.wgsl), so that pass would double the dispatches of every step for
/// nothing. `WGPU_VALIDATION_INDIRECT_CALL=1` turns it back on.
///
/// wgpu reports no device memory size, so a scene too large for the device is caught when its
/// buffers are created: with a resource-creation threshold of 95% of the driver's memory
/// budget (D3D12, and Vulkan with VK_EXT_memory_budget), creation past it is an out-of-memory
/// error, which `GpuEngine::new` reports with its estimate (gpu::footprint) instead of the
/// driver over-subscribing memory or losing the device.
fn instance() -> wgpu::Instance {
    let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    descriptor.memory_budget_thresholds.for_resource_creation = Some(95);
    if std::env::var_os("WGPU_VALIDATION_INDIRECT_CALL").is_none() {
        descriptor
            .flags
            .remove(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL);
    }
    wgpu::Instance::new(descriptor)
}

fn backends() -> wgpu::Backends {
    wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all())
}

/// Rank of a device type: lower is preferred (hardware before software).
fn preference(device_type: wgpu::DeviceType) -> u32 {
    match device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn enumerate() -> Vec<wgpu::Adapter> {
    let instance = instance();
    let mut adapters = pollster::block_on(instance.enumerate_adapters(backends()));
    // Stable: equal ranks keep wgpu's order (Vulkan before GL on Linux).
    adapters.sort_by_key(|a| preference(a.get_info().device_type));
    adapters
}

/// Whether an adapter is real graphics hardware (discrete, integrated or virtual GPU), as opposed
/// to a software rasteriser such as Mesa's llvmpipe/lavapipe (`DeviceType::Cpu`), which runs the
/// kernels on the host's own cores, or an adapter of unknown kind (`Other`).
pub fn is_hardware(info: &wgpu::AdapterInfo) -> bool {
    preference(info.device_type) <= preference(wgpu::DeviceType::VirtualGpu)
}

/// The adapters as `run --backend auto` sees them.
pub enum AdapterSearch {
    /// The preferred hardware adapter.
    Hardware(wgpu::Adapter),
    /// No hardware adapter; these others (software or unknown kind) exist, named
    /// "<name> (<backend>, <device type>)".
    NoHardware(Vec<String>),
}

/// The preferred hardware adapter, or what else there is.
pub fn find_hardware() -> AdapterSearch {
    let adapters = enumerate();
    let others = adapters
        .iter()
        .map(|a| {
            let i = a.get_info();
            format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
        })
        .collect();
    match adapters.into_iter().find(|a| is_hardware(&a.get_info())) {
        Some(a) => AdapterSearch::Hardware(a),
        None => AdapterSearch::NoHardware(others),
    }
}

fn no_adapter_message() -> String {
    format!(
        "no GPU adapter found (backends {:?}); install a GPU driver, or the software adapter \
         (Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1) and set WGPU_BACKEND=vulkan",
        backends()
    )
}

/// Every adapter, preferred first.
pub fn list_adapters() -> Vec<AdapterSummary> {
    enumerate()
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let info = a.get_info();
            let limits = a.limits();
            AdapterSummary {
                name: info.name.clone(),
                backend: format!("{:?}", info.backend),
                device_type: format!("{:?}", info.device_type),
                driver: info.driver.clone(),
                driver_info: info.driver_info.clone(),
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
                max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
                max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
                preferred: k == 0,
            }
        })
        .collect()
}

impl GpuContext {
    /// The preferred adapter (see the module docs) with a device at its real limits.
    pub fn new() -> Result<Self> {
        let adapter = enumerate()
            .into_iter()
            .next()
            .ok_or_else(|| Error::Gpu(no_adapter_message()))?;
        Self::from_adapter(adapter)
    }

    pub fn from_adapter(adapter: wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Timestamp queries only where offered: `ellipdem bench` splits a step's time by stage
        // with them; the engine itself needs no optional feature.
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("ellipdem"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| {
            Error::Gpu(format!(
                "{} ({:?}): cannot create a device: {e}",
                info.name, info.backend
            ))
        })?;
        let lost = Arc::new(Mutex::new(None));
        let lost_in = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut l) = lost_in.lock() {
                *l = Some(format!("{reason:?}: {message}"));
            }
        });
        let errors = Arc::new(Mutex::new(Vec::new()));
        let errors_in = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut list) = errors_in.lock() {
                list.push(e.to_string());
            }
        }));
        let poll_timeout = if info.device_type == wgpu::DeviceType::Cpu {
            SOFTWARE_POLL_TIMEOUT
        } else {
            DEFAULT_POLL_TIMEOUT
        };
        let context = Self {
            adapter,
            device,
            queue,
            info,
            limits,
            lost,
            errors,
            poll_timeout_ns: AtomicU64::new(poll_timeout.as_nanos() as u64),
        };
        super::precision::check_adapter(&context)?;
        Ok(context)
    }

    /// One context per process, for tests and tools that would otherwise create dozens of
    /// devices. `Err` (cached) when no adapter exists. A context whose device was lost is
    /// replaced by a fresh one at the next call: engines already holding the dead one still
    /// report the loss (pointing to their last checkpoint), new ones get a working device.
    pub fn shared() -> Result<Arc<GpuContext>> {
        type Slot = Option<std::result::Result<Arc<GpuContext>, Error>>;
        static SHARED: Mutex<Slot> = Mutex::new(None);
        let mut slot = SHARED
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if matches!(&*slot, Some(Ok(context)) if context.is_lost()) {
            *slot = None;
        }
        slot.get_or_insert_with(|| GpuContext::new().map(Arc::new))
            .clone()
    }

    /// Whether the device was lost (destroyed, reset by the driver, or a failed poll).
    pub fn is_lost(&self) -> bool {
        // A loss is reported by the callback, which runs during a poll.
        let _ = self.device.poll(wgpu::PollType::Poll);
        self.lost.lock().map_or(true, |l| l.is_some())
    }

    /// Whether the device can time GPU work (timestamp queries at pass boundaries).
    pub fn has_timestamps(&self) -> bool {
        self.device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// "<adapter name> (<backend>)".
    pub fn describe(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// One line on the adapter and the limits the engine relies on, for `--backend gpu`.
    pub fn report(&self) -> String {
        let l = &self.limits;
        format!(
            "GPU adapter: {} ({:?}, {:?}, driver {} {}); limits used: max_storage_buffer_binding_size \
             {} B, max_buffer_size {} B, max_storage_buffers_per_shader_stage {}, \
             max_compute_workgroups_per_dimension {}",
            self.info.name,
            self.info.backend,
            self.info.device_type,
            self.info.driver,
            self.info.driver_info,
            l.max_storage_buffer_binding_size,
            l.max_buffer_size,
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_workgroups_per_dimension
        )
    }

    /// An error when the device was lost or a wgpu validation error happened since the last
    /// check. `last_good` names the last step whose state was read back, for the message.
    pub fn check(&self, last_good: Option<u64>) -> Result<()> {
        if let Some(reason) = self.lost.lock().ok().and_then(|l| l.clone()) {
            return Err(Error::Gpu(format!(
                "the GPU device ({}) was lost ({reason}); its state is gone and this run cannot \
                 continue: restart from the last checkpoint{}",
                self.describe(),
                last_good.map_or(String::new(), |s| format!(
                    " (the last state read from the device was at step {s})"
                ))
            )));
        }
        let errors: Vec<String> = self
            .errors
            .lock()
            .map(|mut e| std::mem::take(&mut *e))
            .unwrap_or_default();
        if !errors.is_empty() {
            return Err(Error::Gpu(format!("wgpu reported: {}", errors.join("; "))));
        }
        Ok(())
    }

    /// The longest a wait for submitted work may take ([`DEFAULT_POLL_TIMEOUT`], on a software
    /// adapter [`SOFTWARE_POLL_TIMEOUT`], unless set).
    pub fn poll_timeout(&self) -> Duration {
        Duration::from_nanos(self.poll_timeout_ns.load(Ordering::Relaxed))
    }

    /// Sets the wait bound for every engine on this context (tests set a tiny one to see a
    /// hang reported).
    pub fn set_poll_timeout(&self, timeout: Duration) {
        let ns = timeout.as_nanos().min(u64::MAX as u128) as u64;
        self.poll_timeout_ns.store(ns, Ordering::Relaxed);
    }

    /// Waits for all submitted work, at most [`Self::poll_timeout`]. A poll failure is reported
    /// like a lost device, and so is a wait past the bound: the work is still queued or running,
    /// so nothing read from this device afterwards could be trusted.
    pub fn wait(&self, last_good: Option<u64>) -> Result<()> {
        let timeout = self.poll_timeout();
        let poll = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(timeout),
        });
        if let Err(e) = poll {
            let reason = match e {
                wgpu::PollError::Timeout => format!(
                    "submitted work did not finish within {:.3} s (a hung GPU, or one far slower \
                     than the engine's pacing of about 0.25 s per submit assumed)",
                    timeout.as_secs_f64()
                ),
                other => format!("poll failed: {other}"),
            };
            if let Ok(mut l) = self.lost.lock() {
                l.get_or_insert(reason);
            }
        }
        self.check(last_good)
    }
}
