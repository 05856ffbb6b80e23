//! GPU device handling: adapter and device selection (headless, or wrapping a device that
//! eframe/egui-wgpu created), the optional features the splat kernels can use and the fallback
//! chosen for each, shader loading, and small buffer helpers. This module knows nothing about
//! Gaussians; `splat` builds its pipelines on top of it.

mod buffer;
pub mod layout;
mod shader;

pub use buffer::{read_buffer, GrowBuffer, ReadBack};
pub use layout::Binding;
pub use shader::{ShaderSource, CONSTANTS};

use std::sync::{Arc, Mutex};

/// Workgroup size of every one-dimensional kernel (one thread per element).
pub const WORKGROUP_SIZE: u32 = 256;
/// Side of the square screen tiles that the rasterizer works on (gsplat's 16).
pub const TILE_SIZE: u32 = 16;
/// Pixels per tile = threads per rasterizer workgroup = Gaussians per shared-memory batch.
pub const TILE_PIXELS: u32 = TILE_SIZE * TILE_SIZE;
/// Elements each thread of the scan kernels handles, so one scan workgroup covers 1024.
pub const SCAN_PER_THREAD: u32 = 4;
/// Bits per radix-sort pass (16 buckets).
pub const RADIX_BITS: u32 = 4;
/// Elements one radix-sort workgroup handles per pass (four rounds of 256).
pub const SORT_BLOCK: u32 = 1024;

/// Floats per Gaussian in the screen-space gradient accumulator (13 used, padded to 16).
pub const GRAD2D_STRIDE: u32 = 16;

/// Workgroup counts for `groups` one-dimensional workgroups, folded into a second dimension
/// past the 65535 per-dimension limit (kernels linearise with `num_workgroups.x`).
pub fn grid(groups: u32) -> (u32, u32) {
    if groups <= 65535 {
        (groups.max(1), 1)
    } else {
        (65535, groups.div_ceil(65535))
    }
}

/// A bind group for group 0 of `pipeline` (whose layout the shader derived, so it holds only
/// the bindings that entry point uses) from (binding, resource) pairs.
pub fn bind_group(
    ctx: &GpuContext,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    entries: &[(Binding, wgpu::BindingResource)],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = entries
        .iter()
        .map(|(binding, resource)| wgpu::BindGroupEntry {
            binding: binding.index,
            resource: resource.clone(),
        })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// Storage buffers a splat kernel binds at most; the WebGPU default of 8 is enough on purpose.
pub const NEEDED_STORAGE_BUFFERS: u32 = 8;

/// Storage bindings a kernel needs when its parameters are in storage too.
pub const PARAMS_IN_STORAGE_BUFFERS: u32 = NEEDED_STORAGE_BUFFERS + 1;

/// The buffer usage of a per-call parameter buffer on this device.
pub fn params_usage(caps: GpuCaps) -> wgpu::BufferUsages {
    let storage = if caps.params_in_storage {
        wgpu::BufferUsages::STORAGE
    } else {
        wgpu::BufferUsages::empty()
    };
    wgpu::BufferUsages::UNIFORM | storage | wgpu::BufferUsages::COPY_DST
}

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter found (install a Vulkan driver; on a machine without a GPU, Mesa's lavapipe: \
         apt-get install mesa-vulkan-drivers libvulkan1): {0}"
    )]
    NoAdapter(String),
    #[error("could not open the GPU device on {adapter}: {source}")]
    Open {
        adapter: String,
        source: wgpu::RequestDeviceError,
    },
    #[error("{adapter} offers only {have} storage buffers per shader stage, the rasterizer needs {need}")]
    Limits {
        adapter: String,
        have: u32,
        need: u32,
    },
    #[error("GPU buffer read-back failed: {0}")]
    Map(String),
    #[error("GPU device lost or out of memory: {0}")]
    Lost(String),
    /// What wgpu reported outside any error scope (validation, out of memory) or the device's
    /// loss, returned by the next `wait` instead of wgpu's default handler panicking.
    #[error("GPU error: {0}")]
    Device(String),
}

/// The first GPU error of a device that no error scope caught, or its loss. Sticky: once an
/// object is invalid every later result built on it is too, so each later `wait` fails.
#[derive(Clone, Debug, Default)]
pub struct DeviceErrors(Arc<Mutex<Option<String>>>);

impl DeviceErrors {
    fn record(&self, what: String) {
        log::error!("{what}");
        if let Ok(mut slot) = self.0.lock() {
            slot.get_or_insert(what);
        }
    }

    pub fn first(&self) -> Option<String> {
        self.0.lock().ok().and_then(|s| s.clone())
    }
}

/// Environment variable that lowers the largest buffer the device allows (bytes), to try a
/// small GPU's out-of-memory path on any machine (tests set it).
pub const MAX_BUFFER_ENV: &str = "TOPOGS_GPU_MAX_BUFFER_BYTES";

/// Which optional paths the kernels take on this device. Each `false` selects a fallback that
/// every adapter supports, so the two settings of each give the same results (up to float
/// atomic ordering).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuCaps {
    /// Native `atomicAdd` on f32 in storage buffers; otherwise a compare-exchange loop on the bits.
    pub float_atomics: bool,
    /// Subgroup reductions before the per-Gaussian gradient atomics (one atomic per subgroup
    /// instead of one per pixel); otherwise every pixel adds its own contribution.
    pub subgroups: bool,
    /// GPU timestamps for per-stage timings (benchmarks only).
    pub timestamps: bool,
    /// Per-call parameters (frame, pass and loss parameters) bound as read-only storage
    /// instead of uniforms, on a CPU adapter. With our kernels reading uniform buffers,
    /// lavapipe (Mesa 22.3, which specializes shaders on the uniform values it reads) kept
    /// about 2.4 MiB of heap per training step for the device's life; one rasterize-backward
    /// dispatch alone kept about 730 KiB, with the same values every time. With the
    /// parameters in storage the heap stays flat (`tests/train_memory.rs`); the steps run
    /// 10-25% slower there, the price of a long run not running out of memory. GPUs keep
    /// uniforms.
    pub params_in_storage: bool,
}

/// Caller's wishes for `GpuContext::headless`; tests use them to force the fallbacks.
#[derive(Clone, Copy, Debug)]
pub struct GpuOptions {
    pub allow_float_atomics: bool,
    pub allow_subgroups: bool,
    pub allow_timestamps: bool,
    /// Parameters in storage on a CPU adapter ([`GpuCaps::params_in_storage`]); off only to
    /// measure the uniform path there.
    pub allow_params_in_storage: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            allow_float_atomics: true,
            allow_subgroups: true,
            allow_timestamps: true,
            allow_params_in_storage: true,
        }
    }
}

/// A device and queue plus what they can do. Cheap to clone (everything is reference counted),
/// so the trainer thread and the viewport can share one device.
#[derive(Clone, Debug)]
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter_info: Arc<wgpu::AdapterInfo>,
    pub caps: GpuCaps,
    /// Errors wgpu reported outside any scope, and the device's loss.
    pub errors: DeviceErrors,
}

impl GpuContext {
    /// Opens the first high-performance adapter without a window (CLI, tests, benches).
    pub fn headless(opts: GpuOptions) -> Result<Self, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let (features, limits) = Self::device_request(&adapter, opts)?;
        let name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("topogs"),
            required_features: features,
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|source| GpuError::Open {
            adapter: name,
            source,
        })?;
        Ok(Self::from_device(&adapter, device, queue))
    }

    /// The features and limits to ask for on `adapter`: the optional ones only where offered.
    /// An app that creates its own device (eframe's `WgpuSetup`) should request exactly these
    /// and then call [`GpuContext::from_device`].
    pub fn device_request(
        adapter: &wgpu::Adapter,
        opts: GpuOptions,
    ) -> Result<(wgpu::Features, wgpu::Limits), GpuError> {
        let have = adapter.features();
        let mut want = wgpu::Features::empty();
        if opts.allow_float_atomics {
            want |= wgpu::Features::SHADER_FLOAT32_ATOMIC;
        }
        if opts.allow_subgroups {
            want |= wgpu::Features::SUBGROUP;
        }
        if opts.allow_timestamps {
            want |= wgpu::Features::TIMESTAMP_QUERY;
        }
        let adapter_limits = adapter.limits();
        if adapter_limits.max_storage_buffers_per_shader_stage < NEEDED_STORAGE_BUFFERS {
            return Err(GpuError::Limits {
                adapter: adapter.get_info().name,
                have: adapter_limits.max_storage_buffers_per_shader_stage,
                need: NEEDED_STORAGE_BUFFERS,
            });
        }
        // Big scenes need big buffers (1M Gaussians of degree-3 SH is 192 MB), so take what the
        // adapter allows rather than WebGPU's conservative defaults.
        let cap = std::env::var(MAX_BUFFER_ENV)
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(u64::MAX);
        let limits = wgpu::Limits {
            // One more storage binding per kernel where the parameters move to storage.
            max_storage_buffers_per_shader_stage: if opts.allow_params_in_storage
                && Self::wants_params_in_storage(adapter)
            {
                PARAMS_IN_STORAGE_BUFFERS
            } else {
                wgpu::Limits::default().max_storage_buffers_per_shader_stage
            },
            max_storage_buffer_binding_size: adapter_limits
                .max_storage_buffer_binding_size
                .min(cap),
            max_buffer_size: adapter_limits.max_buffer_size.min(cap),
            max_compute_workgroups_per_dimension: adapter_limits
                .max_compute_workgroups_per_dimension,
            ..wgpu::Limits::default()
        };
        Ok((want & have, limits))
    }

    /// Whether kernels on `adapter` should read their parameters from storage (see
    /// [`GpuCaps::params_in_storage`]): a CPU adapter that allows the extra storage binding.
    pub fn wants_params_in_storage(adapter: &wgpu::Adapter) -> bool {
        adapter.get_info().device_type == wgpu::DeviceType::Cpu
            && adapter.limits().max_storage_buffers_per_shader_stage >= PARAMS_IN_STORAGE_BUFFERS
    }

    /// Wraps a device that someone else opened (e.g. egui-wgpu's render state). The optional
    /// paths follow the features that device was created with.
    pub fn from_device(adapter: &wgpu::Adapter, device: wgpu::Device, queue: wgpu::Queue) -> Self {
        let f = device.features();
        let caps = GpuCaps {
            float_atomics: f.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
            params_in_storage: adapter.get_info().device_type == wgpu::DeviceType::Cpu
                && device.limits().max_storage_buffers_per_shader_stage
                    >= PARAMS_IN_STORAGE_BUFFERS,
        };
        let info = adapter.get_info();
        log::info!(
            "gpu: {} ({:?}, {:?}); float atomics: {}, subgroup reductions: {}, timestamps: {}",
            info.name,
            info.backend,
            info.device_type,
            if caps.float_atomics {
                "native"
            } else {
                "compare-exchange loop"
            },
            if caps.subgroups {
                "on"
            } else {
                "off (one atomic per pixel)"
            },
            caps.timestamps
        );
        // wgpu's default for an error outside a scope is a panic, which took down the CLI or
        // the window on a too-large PLY or a densification past the adapter's limits.
        let errors = DeviceErrors::default();
        let e = errors.clone();
        device.on_uncaptured_error(Arc::new(move |err: wgpu::Error| {
            let what = match &err {
                wgpu::Error::OutOfMemory { .. } => format!("out of GPU memory: {err}"),
                _ => err.to_string(),
            };
            // wgpu's message spans lines ("Caused by:" and its causes): one line for the CLI.
            let line: Vec<&str> = what
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && *l != "Caused by:")
                .collect();
            e.record(line.join(": "));
        }));
        let e = errors.clone();
        device.set_device_lost_callback(move |reason, message| {
            if reason != wgpu::DeviceLostReason::Destroyed {
                e.record(format!("the GPU device was lost ({reason:?}): {message}"));
            }
        });
        GpuContext {
            device,
            queue,
            adapter_info: Arc::new(info),
            caps,
            errors,
        }
    }

    /// Whether one buffer of `bytes` fits the device's limits; the error says what needs how
    /// much. For callers that create buffers with `create_buffer_init`, which panics (not
    /// records) when the buffer it would fill is invalid.
    pub fn fits(&self, what: &str, bytes: u64) -> Result<(), GpuError> {
        let l = self.device.limits();
        let max = l.max_buffer_size.min(l.max_storage_buffer_binding_size);
        if bytes > max {
            return Err(GpuError::Device(format!(
                "{what} needs a {bytes}-byte buffer, {} allows {max}",
                self.adapter_info.name
            )));
        }
        Ok(())
    }

    /// The first error the device reported outside any scope, if any.
    pub fn check(&self) -> Result<(), GpuError> {
        match self.errors.first() {
            Some(e) => Err(GpuError::Device(e)),
            None => Ok(()),
        }
    }

    /// One line naming the adapter and the chosen paths, for benchmarks and `--verbose` output.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}), float atomics {}, subgroups {}, timestamps {}",
            self.adapter_info.name,
            self.adapter_info.backend,
            self.adapter_info.device_type,
            if self.caps.float_atomics {
                "native"
            } else {
                "CAS loop"
            },
            self.caps.subgroups,
            self.caps.timestamps
        )
    }

    /// Blocks until all submitted work finished; a lost device becomes an error, not a panic.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Lost(e.to_string()))?;
        self.check()
    }
}
