//! The GPU: adapter selection, one shared device per process, compiled pipelines, and a `Job`
//! that records the dispatches of one executor call, submits them once and reads results back.

use super::shaders::{self, ArithKind, BindingKind};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Why no GPU executor could be made.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GpuError {
    /// No adapter (or none matching `WGPU_ADAPTER_NAME`); the text says what to install.
    #[error("{0}")]
    NoAdapter(String),
    /// The adapter exists but cannot run the backend (no compute shaders, device request failed).
    #[error("{0}")]
    Device(String),
}

/// What to tell someone without a usable adapter.
pub const INSTALL_HINT: &str = "install a Vulkan driver — on Debian/Ubuntu `apt-get install -y mesa-vulkan-drivers libvulkan1` \
     gives lavapipe, a software Vulkan that runs on the CPU — or Mesa's OpenGL through EGL (`libegl-mesa0 libgl1-mesa-dri`, \
     the GL backend), or choose a backend and adapter with --gpu-backend / WGPU_BACKEND / WGPU_ADAPTER_NAME";

/// The wgpu backend to open the device on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GpuBackend {
    /// `WGPU_BACKEND` when it is set (wgpu's comma list: `vulkan`, `gl`, `metal`, `dx12`), else
    /// every backend, and wgpu's preferred adapter among them.
    Auto,
    Vulkan,
    /// OpenGL 4.3+ / OpenGL ES 3.1+ (on Linux through EGL).
    Gl,
    Metal,
    Dx12,
}

impl GpuBackend {
    /// The backends an instance is created with.
    pub fn backends(self) -> wgpu::Backends {
        match self {
            GpuBackend::Auto => wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all()),
            GpuBackend::Vulkan => wgpu::Backends::VULKAN,
            GpuBackend::Gl => wgpu::Backends::GL,
            GpuBackend::Metal => wgpu::Backends::METAL,
            GpuBackend::Dx12 => wgpu::Backends::DX12,
        }
    }

    /// Lower-case name, as in `--gpu-backend` and `WGPU_BACKEND`.
    pub fn name(self) -> &'static str {
        match self {
            GpuBackend::Auto => "auto",
            GpuBackend::Vulkan => "vulkan",
            GpuBackend::Gl => "gl",
            GpuBackend::Metal => "metal",
            GpuBackend::Dx12 => "dx12",
        }
    }
}

/// The backend [`shared`] opens its device on; [`choose_backend`] sets it.
static CHOICE: OnceLock<GpuBackend> = OnceLock::new();

/// Chooses the backend of this process's device (the CLI's `--gpu-backend`), before the first
/// GPU executor is made; it overrides `WGPU_BACKEND` unless it is [`GpuBackend::Auto`]. Choosing
/// again the same backend is fine; another one is an error, since the device exists once.
pub fn choose_backend(b: GpuBackend) -> Result<(), String> {
    let chosen = *CHOICE.get_or_init(|| b);
    if chosen != b {
        return Err(format!(
            "the GPU backend is already {}; cannot switch to {} in the same process",
            chosen.name(),
            b.name()
        ));
    }
    Ok(())
}

/// The wgpu name of an adapter's backend, lower-case (`vulkan`, `gl`, `metal`, `dx12`).
pub fn backend_name(b: wgpu::Backend) -> &'static str {
    match b {
        wgpu::Backend::Vulkan => "vulkan",
        wgpu::Backend::Gl => "gl",
        wgpu::Backend::Metal => "metal",
        wgpu::Backend::Dx12 => "dx12",
        wgpu::Backend::BrowserWebGpu => "webgpu",
        wgpu::Backend::Noop => "noop",
    }
}

/// The adapter a GPU run used, for reports (`crosscheck --json`, `run --json`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct AdapterReport {
    /// The adapter's name (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub name: String,
    /// The wgpu backend: "vulkan", "gl", "metal" or "dx12".
    pub backend: &'static str,
    /// "discrete", "integrated", "virtual", "cpu" or "other".
    pub device_type: &'static str,
    /// The driver and its version as the backend reports them (on GL, the GL version string).
    pub driver: String,
    /// What asked for this backend: "--gpu-backend", "WGPU_BACKEND" or "auto".
    pub chosen_by: &'static str,
}

/// A compute pipeline and the bindings its entry point uses (from naga's reflection).
pub struct StagePipeline {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
    pub bindings: Vec<(u32, BindingKind)>,
}

/// Shader modules by arithmetic and stage file, with their reflection.
type ModuleCache = HashMap<(ArithKind, &'static str), (wgpu::ShaderModule, shaders::Reflection)>;
/// Pipelines by arithmetic, entry point and pipeline constants ("NAME=value,…").
type PipelineCache = HashMap<(ArithKind, &'static str, String), Arc<StagePipeline>>;

/// The device every executor of this process shares (adapter selection and shader compilation
/// happen once; pipelines are cached here).
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// What chose the backend (see [`AdapterReport::chosen_by`]).
    pub chosen_by: &'static str,
    modules: Mutex<ModuleCache>,
    pipelines: Mutex<PipelineCache>,
}

static SHARED: OnceLock<Result<Arc<GpuContext>, GpuError>> = OnceLock::new();

/// The process-wide GPU context, created on first use.
pub fn shared() -> Result<Arc<GpuContext>, GpuError> {
    SHARED
        .get_or_init(|| GpuContext::create().map(Arc::new))
        .clone()
}

impl GpuContext {
    fn create() -> Result<GpuContext, GpuError> {
        // --gpu-backend (choose_backend), else WGPU_BACKEND, else every backend; the other wgpu
        // variables (WGPU_DEBUG, WGPU_GL_BACKEND, …) are honoured as wgpu defines them.
        let choice = *CHOICE.get_or_init(|| GpuBackend::Auto);
        let backends = choice.backends();
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let names: Vec<String> = adapters
            .iter()
            .map(|a| {
                format!(
                    "{} ({:?}, {:?})",
                    a.get_info().name,
                    a.get_info().device_type,
                    a.get_info().backend
                )
            })
            .collect();
        let adapter = match std::env::var("WGPU_ADAPTER_NAME") {
            Ok(want) => {
                let want_l = want.to_lowercase();
                adapters.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&want_l)).ok_or_else(|| {
                    GpuError::NoAdapter(format!(
                        "no GPU adapter matches WGPU_ADAPTER_NAME={want:?} (found: {}); {INSTALL_HINT}",
                        if names.is_empty() { "none".to_string() } else { names.join(", ") }
                    ))
                })?
            }
            Err(_) => pollster::block_on(
                instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::from_env()
                        .unwrap_or(wgpu::PowerPreference::HighPerformance),
                    ..Default::default()
                }),
            )
            .map_err(|e| {
                let searched = match (choice, std::env::var("WGPU_BACKEND")) {
                    (GpuBackend::Auto, Ok(v)) => format!("WGPU_BACKEND={v}"),
                    (GpuBackend::Auto, Err(_)) => "any backend".to_string(),
                    (b, _) => format!("--gpu-backend {}", b.name()),
                };
                GpuError::NoAdapter(format!(
                    "no GPU adapter found ({searched}: {e}); {INSTALL_HINT}"
                ))
            })?,
        };
        let info = adapter.get_info();
        if !adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
        {
            return Err(GpuError::Device(format!(
                "the adapter {} cannot run compute shaders; {INSTALL_HINT}",
                info.name
            )));
        }
        // Ask for everything the adapter offers: large images need large storage buffers.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("fixedpipe"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuError::Device(format!("cannot open a device on {}: {e}", info.name)))?;
        let chosen_by = if choice != GpuBackend::Auto {
            "--gpu-backend"
        } else if wgpu::Backends::from_env().is_some() {
            "WGPU_BACKEND"
        } else {
            "auto"
        };
        // Every call runs inside error scopes; anything that escapes them is reported, not a panic.
        device.on_uncaptured_error(Arc::new(|e| {
            eprintln!("fixedpipe: uncaptured wgpu error: {e}")
        }));
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            chosen_by,
            modules: Mutex::new(HashMap::new()),
            pipelines: Mutex::new(HashMap::new()),
        })
    }

    /// "name (type, backend, driver …)" for reports.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let driver = format!("{} {}", i.driver, i.driver_info);
        format!(
            "{} ({:?}, {:?}{})",
            i.name,
            i.device_type,
            i.backend,
            if driver.trim().is_empty() {
                String::new()
            } else {
                format!(", {}", driver.trim())
            }
        )
    }

    /// The adapter as a report.
    pub fn report(&self) -> AdapterReport {
        let i = &self.info;
        AdapterReport {
            name: i.name.clone(),
            backend: backend_name(i.backend),
            device_type: match i.device_type {
                wgpu::DeviceType::DiscreteGpu => "discrete",
                wgpu::DeviceType::IntegratedGpu => "integrated",
                wgpu::DeviceType::VirtualGpu => "virtual",
                wgpu::DeviceType::Cpu => "cpu",
                wgpu::DeviceType::Other => "other",
            },
            driver: format!("{} {}", i.driver, i.driver_info).trim().to_string(),
            chosen_by: self.chosen_by,
        }
    }

    /// The pipeline of an entry point with values for its pipeline constants (WGSL `override`s),
    /// compiled on first use.
    pub fn pipeline(
        &self,
        kind: ArithKind,
        entry: &'static str,
        constants: &[(&'static str, f64)],
    ) -> Result<Arc<StagePipeline>, String> {
        let key = (
            kind,
            entry,
            constants
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(","),
        );
        if let Some(p) = self.pipelines.lock().unwrap().get(&key) {
            return Ok(p.clone());
        }
        let stage =
            shaders::stage_of(entry).ok_or_else(|| format!("no shader defines `{entry}`"))?;
        let (module, bindings) = {
            let mut modules = self.modules.lock().unwrap();
            let (module, reflection) = match modules.entry((kind, stage.name)) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => {
                    let label = format!("{}/{}", kind.name(), stage.name);
                    let source = shaders::compose(kind, stage);
                    let reflection = shaders::reflect(&label, &source)?;
                    let module = self
                        .device
                        .create_shader_module(wgpu::ShaderModuleDescriptor {
                            label: Some(&label),
                            source: wgpu::ShaderSource::Wgsl(source.into()),
                        });
                    e.insert((module, reflection))
                }
            };
            (
                module.clone(),
                reflection
                    .entry_bindings
                    .get(entry)
                    .cloned()
                    .ok_or_else(|| format!("{} has no entry `{entry}`", stage.name))?,
            )
        };
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|&(binding, kind)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match kind {
                        BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                        BindingKind::Storage { read_only } => {
                            wgpu::BufferBindingType::Storage { read_only }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let layout = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(entry),
                entries: &entries,
            });
        let pipeline_layout = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    ..Default::default()
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(format!(
                "compiling {}/{entry} ({}) failed: {e}",
                kind.name(),
                key.2
            ));
        }
        let p = Arc::new(StagePipeline {
            pipeline,
            layout,
            bindings,
        });
        self.pipelines.lock().unwrap().insert(key, p.clone());
        Ok(p)
    }

    /// Refuses buffers the device cannot bind, with a message naming the limit.
    pub fn check_size(&self, bytes: u64, what: &str) -> Result<(), String> {
        let max = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        if bytes > max {
            return Err(format!(
                "{what} needs a {bytes}-byte buffer; this GPU binds at most {max} bytes"
            ));
        }
        Ok(())
    }
}

/// Rounds a buffer size up to what wgpu accepts (non-zero, a multiple of 16).
fn padded(len: u64) -> u64 {
    len.max(16).div_ceil(16) * 16
}

/// The dispatches of one executor call: recorded into one command buffer, submitted once, and
/// read back in one wait. Everything runs inside validation and out-of-memory error scopes, so a
/// GPU error becomes an `Err` of the call that caused it.
pub struct Job<'a> {
    ctx: &'a GpuContext,
    kind: ArithKind,
    /// The profile's rounding, the `NEAREST` pipeline constant of every shader.
    nearest: bool,
    encoder: Option<wgpu::CommandEncoder>,
    arith: wgpu::Buffer,
    reads: Vec<(wgpu::Buffer, u64)>,
    scopes: Option<(wgpu::ErrorScopeGuard, wgpu::ErrorScopeGuard)>,
}

impl<'a> Job<'a> {
    /// `arith_words`: the `ArithParams` uniform of the arithmetic (binding 0 of every shader);
    /// `nearest`: the profile rounds to nearest (else it truncates).
    pub fn new(
        ctx: &'a GpuContext,
        kind: ArithKind,
        arith_words: &[u32],
        nearest: bool,
    ) -> Job<'a> {
        let oom = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("fixedpipe job"),
            });
        let mut job = Job {
            ctx,
            kind,
            nearest,
            encoder: Some(encoder),
            arith: dummy(ctx),
            reads: Vec::new(),
            scopes: Some((oom, validation)),
        };
        job.arith = job.uniform(arith_words);
        job
    }

    /// A storage buffer holding `bytes`, readable, writable and copyable.
    pub fn storage(&self, bytes: &[u8], what: &str) -> Result<wgpu::Buffer, String> {
        self.ctx.check_size(bytes.len() as u64, what)?;
        let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(what),
            size: padded(bytes.len() as u64),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if !bytes.is_empty() {
            self.ctx.queue.write_buffer(&buf, 0, bytes);
        }
        Ok(buf)
    }

    /// A zero-filled storage buffer of `len` bytes.
    pub fn zeroed(&self, len: u64, what: &str) -> Result<wgpu::Buffer, String> {
        self.ctx.check_size(len, what)?;
        // wgpu zero-initialises new buffers.
        Ok(self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(what),
            size: padded(len),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// A uniform buffer from 32-bit words (WGSL structs of vec4s).
    pub fn uniform(&self, words: &[u32]) -> wgpu::Buffer {
        let mut w = words.to_vec();
        w.resize(w.len().div_ceil(4).max(1) * 4, 0);
        let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: (w.len() * 4) as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.ctx
            .queue
            .write_buffer(&buf, 0, bytemuck::cast_slice(&w));
        buf
    }

    /// Runs `entry` over a `width`×`height` grid (8×8 workgroups). `resources` gives a buffer for
    /// every binding ≥ 1 the entry point uses; binding 0 is the arithmetic's uniform.
    pub fn dispatch(
        &mut self,
        entry: &'static str,
        resources: &[(u32, &wgpu::Buffer)],
        width: u32,
        height: u32,
    ) -> Result<(), String> {
        self.dispatch_with(entry, &[], resources, width, height)
    }

    /// [`Job::dispatch`] with values for the entry point's own pipeline constants.
    pub fn dispatch_with(
        &mut self,
        entry: &'static str,
        constants: &[(&'static str, f64)],
        resources: &[(u32, &wgpu::Buffer)],
        width: u32,
        height: u32,
    ) -> Result<(), String> {
        if width == 0 || height == 0 {
            return Ok(());
        }
        let mut all = vec![("NEAREST", if self.nearest { 1.0 } else { 0.0 })];
        all.extend_from_slice(constants);
        let p = self.ctx.pipeline(self.kind, entry, &all)?;
        let mut entries = Vec::with_capacity(p.bindings.len());
        for &(binding, _) in &p.bindings {
            let buf = if binding == 0 {
                &self.arith
            } else {
                resources
                    .iter()
                    .find(|r| r.0 == binding)
                    .map(|r| r.1)
                    .ok_or_else(|| format!("{entry}: no buffer for binding {binding}"))?
            };
            entries.push(wgpu::BindGroupEntry {
                binding,
                resource: buf.as_entire_binding(),
            });
        }
        let bind_group = self
            .ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(entry),
                layout: &p.layout,
                entries: &entries,
            });
        let (gx, gy) = (width.div_ceil(8), height.div_ceil(8));
        let max = self.ctx.limits.max_compute_workgroups_per_dimension;
        if gx > max || gy > max {
            return Err(format!(
                "{entry}: a {width}×{height} grid needs {gx}×{gy} workgroups; this GPU allows {max} per dimension"
            ));
        }
        let mut pass =
            self.encoder
                .as_mut()
                .unwrap()
                .begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(entry),
                    timestamp_writes: None,
                });
        pass.set_pipeline(&p.pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(gx, gy, 1);
        Ok(())
    }

    /// Schedules a copy of the first `len` bytes of `buf` back to the host; returns its index in
    /// the vector [`Job::finish`] returns.
    pub fn read_back(&mut self, buf: &wgpu::Buffer, len: u64) -> usize {
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read back"),
            size: padded(len),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.encoder
            .as_mut()
            .unwrap()
            .copy_buffer_to_buffer(buf, 0, &staging, 0, padded(len));
        self.reads.push((staging, len));
        self.reads.len() - 1
    }

    /// Submits, waits, and returns the bytes of every read-back, or the first GPU error.
    pub fn finish(mut self) -> Result<Vec<Vec<u8>>, String> {
        let ctx = self.ctx;
        ctx.queue.submit([self.encoder.take().unwrap().finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        for (k, (buf, _)) in self.reads.iter().enumerate() {
            let tx = tx.clone();
            buf.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send((k, r));
            });
        }
        drop(tx);
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| format!("waiting for the GPU failed: {e}"))?;
        let mut mapped = vec![false; self.reads.len()];
        for (k, r) in rx.iter() {
            mapped[k] = r.is_ok();
        }
        let (oom, validation) = self.scopes.take().unwrap();
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(format!("GPU validation error: {e}"));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(format!("GPU out of memory: {e}"));
        }
        let mut out = Vec::with_capacity(self.reads.len());
        for (k, (buf, len)) in self.reads.iter().enumerate() {
            if !mapped[k] {
                return Err("reading a result back from the GPU failed".into());
            }
            let view = buf
                .slice(..)
                .get_mapped_range()
                .map_err(|e| format!("reading a result back from the GPU failed: {e}"))?;
            out.push(view[..*len as usize].to_vec());
            drop(view);
            buf.unmap();
        }
        Ok(out)
    }

    /// A 16-byte placeholder for bindings an entry point declares but this call does not need.
    pub fn placeholder(&self) -> wgpu::Buffer {
        dummy(self.ctx)
    }
}

impl Drop for Job<'_> {
    /// Error scopes must be popped innermost first, also when a call fails half way.
    fn drop(&mut self) {
        if let Some((oom, validation)) = self.scopes.take() {
            drop(validation);
            drop(oom);
        }
    }
}

fn dummy(ctx: &GpuContext) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("unused"),
        size: 16,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::UNIFORM
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}
