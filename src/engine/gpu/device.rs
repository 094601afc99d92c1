//! Opening a device: the adapter chosen (hardware first, or by name), the pipelines
//! compiled, and the limits the run must keep (the storage-binding size, llvmpipe's loop
//! budget); and what the shader does not model.

use super::{DISPATCH_TARGET_S, Dispatch, Gpu, GpuError};
use crate::engine::layout::{BINDINGS, Binding, shader_source};
use crate::engine::pack::RESUM_SAMPLES;
use crate::study::{P, Study};

/// The loop budget on llvmpipe: its limit of 65 535 less a margin.
pub const LLVMPIPE_LOOP_BUDGET: u64 = 60_000;

/// The most samples one dispatch may integrate within `budget` loop iterations per
/// invocation, counted generously from `shaders/step.wgsl`: per sample the sample loop
/// itself, the observer's (n_obs + 1)² nested iterations, and per plant step the step
/// loop, four 8-element loops in the RK4 stage (counted although drivers unroll them) and
/// a few more; per re-forming of the window sums, D + 1 (at most one more than every
/// `RESUM_SAMPLES` samples, and one at the dispatch's start), and D + 1 more for filling
/// the v history at sample 0. `None`: not one sample fits.
pub fn samples_within(budget: u64, r: u64, n_obs: u64, d_max: u64) -> Option<usize> {
    let per_resum = d_max + 1;
    let avail = budget.checked_sub(3 * per_resum)?;
    // len · per_sample + (len / RESUM_SAMPLES) · per_resum ≤ avail
    let len = avail * RESUM_SAMPLES as u64
        / (iters_per_sample(r, n_obs) * RESUM_SAMPLES as u64 + per_resum);
    (len >= 1).then_some(len as usize)
}

/// The most plant steps per sample for which [`samples_within`] fits one sample.
pub fn steps_within(budget: u64, n_obs: u64, d_max: u64) -> u64 {
    let per_resum = d_max + 1;
    let avail = budget.saturating_sub(3 * per_resum);
    // One sample fits while iters_per_sample(r) ≤ avail − per_resum / RESUM_SAMPLES.
    let per_sample_max =
        (avail * RESUM_SAMPLES as u64).saturating_sub(per_resum) / RESUM_SAMPLES as u64;
    per_sample_max.saturating_sub(iters_per_sample(0, n_obs)) / ITERS_PER_STEP
}

/// Loop iterations per plant step, counted as in [`samples_within`].
const ITERS_PER_STEP: u64 = 38;

/// Loop iterations per sample of `r` plant steps with an `n_obs`-state observer.
fn iters_per_sample(r: u64, n_obs: u64) -> u64 {
    2 + (n_obs + 1).pow(2) + r * ITERS_PER_STEP
}

fn describe(a: &wgpu::Adapter) -> (String, bool) {
    let i = a.get_info();
    (
        format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend),
        i.device_type == wgpu::DeviceType::Cpu,
    )
}

/// Keeps Mesa's Vulkan device-select layer from printing `error: XDG_RUNTIME_DIR is invalid
/// or not set in the environment.` at every adapter enumeration. The Vulkan loader loads that
/// layer implicitly; it asks the Wayland compositor which GPU is the desktop's, and libwayland
/// prints the line wherever there is no session directory (containers, CI, ssh without a
/// login session). mc-study orders adapters itself (hardware first, or `--adapter`), so the
/// layer adds nothing here: where `XDG_RUNTIME_DIR` is not a directory and the user has not
/// set `NODEVICE_SELECT`, this sets `NODEVICE_SELECT=1`, the layer's documented off switch.
///
/// # Safety
/// It sets a process environment variable: call it before any other thread starts (first
/// thing in `main`). The test harness gets the same setting from `.cargo/config.toml`.
pub unsafe fn quiet_device_select() {
    let session =
        std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
    if !session && std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: the caller guarantees no other thread runs yet.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

impl Gpu {
    /// Opens the first adapter whose name contains `name` (any adapter if `None`;
    /// hardware adapters first).
    pub fn open(name: Option<&str>) -> Result<Gpu, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        adapters.sort_by_key(|a| describe(a).1);
        let all: Vec<String> = adapters.iter().map(|a| describe(a).0).collect();
        let adapter = adapters
            .into_iter()
            .find(|a| {
                name.is_none_or(|n| a.get_info().name.to_lowercase().contains(&n.to_lowercase()))
            })
            .ok_or_else(|| {
                GpuError::NoAdapter(
                    name.unwrap_or("").to_string(),
                    if all.is_empty() {
                        "none".into()
                    } else {
                        all.join(", ")
                    },
                )
            })?;
        let (desc, software) = describe(&adapter);
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("mc-study"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(desc.clone(), e.to_string()))?;
        // Errors in what follows come back as values, not as wgpu's panicking default handler.
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("step.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shader_source().into()),
        });
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let entries: Vec<wgpu::BindGroupLayoutEntry> = BINDINGS
            .iter()
            .enumerate()
            .map(|(i, (_, b))| {
                let ty = match b {
                    Binding::Uniform => wgpu::BufferBindingType::Uniform,
                    Binding::ReadOnly => wgpu::BufferBindingType::Storage { read_only: true },
                    Binding::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                };
                entry(i as u32, ty)
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("step"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("step"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let workgroup =
            crate::engine::layout::workgroup_size(limits.max_compute_invocations_per_workgroup)
                .map_err(|e| GpuError::Device(desc.clone(), e))?;
        // One pipeline per transmission (the shader's BACKLASH override).
        let pipelines = [false, true].map(|backlash| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(if backlash {
                    "step (backlash)"
                } else {
                    "step (rigid)"
                }),
                layout: Some(&pl),
                module: &module,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[
                        ("BACKLASH", if backlash { 1.0 } else { 0.0 }),
                        ("WG", workgroup as f64),
                    ],
                    ..Default::default()
                },
                cache: None,
            })
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Device(
                desc,
                format!("the shader does not build: {e}"),
            ));
        }
        // A later device error (lost device, out of memory) is reported, not panicked on;
        // the readback then fails with an error.
        device.on_uncaptured_error(std::sync::Arc::new(|e| {
            crate::note!("error: GPU device: {e}")
        }));
        Ok(Gpu {
            device,
            queue,
            pipelines,
            layout,
            workgroup,
            adapter: desc,
            software,
            max_binding: limits.max_storage_buffer_binding_size as u64,
            max_groups_x: 65_535,
            dispatch: Dispatch::Timed(DISPATCH_TARGET_S),
            loop_budget: software.then_some(LLVMPIPE_LOOP_BUDGET),
            stats: Default::default(),
            kept: Default::default(),
        })
    }
}

/// Refuses what the shader does not model (encoder noise).
pub fn check_supported(study: &Study) -> Result<(), GpuError> {
    let noisy = study.nominal.get(P::SIGMA_MEAS) > 0.0
        || study
            .sweep
            .iter()
            .any(|a| a.def.slot == P::SIGMA_MEAS && a.values.iter().any(|v| *v > 0.0))
        || study.random.iter().any(|r| r.def.slot == P::SIGMA_MEAS);
    if noisy {
        return Err(GpuError::Unsupported(
            "encoder noise (plant.sigma_meas > 0)".into(),
        ));
    }
    Ok(())
}
