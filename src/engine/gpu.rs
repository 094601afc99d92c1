//! The GPU engine: `shaders/step.wgsl` through wgpu, one invocation per instance, float32.
//! Instances go in batches that fit the device's storage-binding limit; the run is cut
//! into dispatches (state kept in buffers between them) sized from the measured rate so
//! that each takes about [`DISPATCH_TARGET_S`]: no submission runs long enough to trip a
//! watchdog, progress is reported between them, and where they begin changes no result.
//! Only metrics come back.

use wgpu::util::DeviceExt;

use super::Batch;
use super::layout::{
    BINDINGS, Binding, GpuArm, GpuInstance, GpuNominal, GpuParams, GpuState, TRACE_COLS,
    shader_source,
};
use crate::model::controller::Held;
use crate::model::metrics::Acc;
use crate::model::sim::{Start, start_window};
use crate::model::{Arm, InputGain, InstanceSpec, Metrics, Real, RefTable, SimConfig, TraceRow};
use crate::study::{P, Study};

pub use super::GpuError;

/// An opened device with the compiled pipeline.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    /// The step pipeline for the rigid transmission and for backlash.
    pipelines: [wgpu::ComputePipeline; 2],
    /// Invocations per workgroup the pipelines were compiled with.
    pub workgroup: u32,
    layout: wgpu::BindGroupLayout,
    /// "name (device type, backend)".
    pub adapter: String,
    /// Whether the adapter is a software rasterizer (lavapipe) or a CPU.
    pub software: bool,
    /// Largest storage binding, bytes (the device's limit; tests lower it to force
    /// several batches).
    pub max_binding: u64,
    /// Workgroups per grid dimension before the grid folds into 2-D (65 535 by the
    /// WebGPU limit; tests lower it to exercise the fold).
    pub max_groups_x: u32,
    /// How the integration is cut into dispatches.
    pub dispatch: Dispatch,
    /// Loop iterations one invocation may run per dispatch, where the driver limits them:
    /// llvmpipe (lavapipe) ends every loop of an invocation, silently, once all its loops
    /// together have run 65 535 iterations (Mesa's `LP_MAX_TGSI_LOOP_ITERATIONS`, "shared
    /// between every loop"), so a longer dispatch returns wrong numbers with no error.
    /// `None` on hardware adapters.
    pub loop_budget: Option<u64>,
    stats: std::sync::Mutex<DispatchStats>,
    kept: std::sync::Mutex<Vec<GpuState>>,
}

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

/// How the last run was cut: dispatches submitted, and the longest one's wall time; and
/// where its time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DispatchStats {
    pub dispatches: usize,
    pub longest_s: f64,
    /// The dispatches' wall time summed (submit to completion): the kernel's time.
    pub kernel_s: f64,
    /// Host work inside the engine: packing and uploading each batch (overlapped with the
    /// previous batch's dispatches, except the first) and reading back and closing the
    /// metrics. Building the jobs' specs (`Batch::of`) is the caller's.
    pub host_s: f64,
}

/// The most instances in one batch: 2^18 fill a data-centre GPU (an H100 holds about
/// 2.7e5 resident invocations at full occupancy, fewer at this kernel's register count),
/// and a run beyond it is cut into batches whose host work overlaps the GPU's.
pub const BATCH_MAX: usize = 1 << 18;

/// A batch on the device, ready to dispatch.
struct Prepared {
    n: usize,
    n_trace: usize,
    b_state: wgpu::Buffer,
    b_par: wgpu::Buffer,
    b_trace: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// How many samples each dispatch integrates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dispatch {
    /// Sized from the rate measured on the previous dispatches so that each takes about
    /// this many seconds: starting from one sample, growing at most fourfold per dispatch.
    Timed(f64),
    /// A fixed number of samples (tests: to show the results do not depend on it).
    Fixed(usize),
    /// One dispatch of no samples: the state as the shader forms it at sample 0, kept for
    /// [`Gpu::initial_states`] (tests: it must be `pack`'s, bit for bit).
    InitOnly,
}

/// The wall time a dispatch aims at: far below any driver watchdog (Windows' TDR fires at
/// 2 s), and long against the cost of a submission and wait (tens of microseconds on a
/// discrete GPU), so the device stays busy.
pub const DISPATCH_TARGET_S: f64 = 0.2;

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
        let workgroup = super::layout::workgroup_size(limits.max_compute_invocations_per_workgroup)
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

fn f2(a: [f64; 2]) -> [f32; 2] {
    [a[0] as f32, a[1] as f32]
}

/// The reference as the shader reads it, in float32: `q` = (q*, q̇*) on the plant grid,
/// `s` = (q*_hi, q*_lo, q̇*, q̈*) per sample (a head and tail, so differences of reference
/// angles are exact to the rounding of the small difference), `dq` = the per-step
/// increments of (q*, q̇*), differenced in float64.
pub struct RefTables {
    pub q: Vec<[f32; 4]>,
    pub s: Vec<[f32; 2]>,
    pub dq: Vec<[f32; 4]>,
    /// `(sin q*1, cos q*1, sin(q*1 + q*2), cos(q*1 + q*2))` on the plant grid, formed in
    /// float64: the window metrics' reference trigonometry.
    pub w: Vec<[f32; 4]>,
}

impl RefTables {
    pub fn of(table: &RefTable<f64>) -> RefTables {
        let q: Vec<[f32; 4]> = table
            .q
            .iter()
            .zip(&table.qd)
            .map(|(q, qd)| [q.x as f32, q.y as f32, qd.x as f32, qd.y as f32])
            .collect();
        // Per sample: q* split into float32 head and tail (q* = hi + lo to ~1e-15 rad), so
        // the controller's differences of reference angles are exact to float32 rounding of
        // the (small) difference; then q̇*, q̈*.
        let s: Vec<[f32; 2]> = table
            .samp
            .iter()
            .flat_map(|s| {
                let hi = [s[0].x as f32, s[0].y as f32];
                let lo = [
                    (s[0].x - hi[0] as f64) as f32,
                    (s[0].y - hi[1] as f64) as f32,
                ];
                [
                    hi,
                    lo,
                    [s[1].x as f32, s[1].y as f32],
                    [s[2].x as f32, s[2].y as f32],
                ]
            })
            .collect();
        let dq: Vec<[f32; 4]> = table
            .q
            .windows(2)
            .zip(table.qd.windows(2))
            .map(|(w, v)| {
                [
                    (w[1].x - w[0].x) as f32,
                    (w[1].y - w[0].y) as f32,
                    (v[1].x - v[0].x) as f32,
                    (v[1].y - v[0].y) as f32,
                ]
            })
            .collect();
        let w: Vec<[f32; 4]> = table
            .q
            .iter()
            .map(|q| {
                let (s1, c1) = q.x.sin_cos();
                let (s12, c12) = (q.x + q.y).sin_cos();
                [s1 as f32, c1 as f32, s12 as f32, c12 as f32]
            })
            .collect();
        RefTables { q, s, dq, w }
    }
}

/// The constants and initial state of one instance, computed in float64 on the host.
pub fn pack(
    spec: &InstanceSpec,
    sim: &SimConfig,
    q_ref0: [f64; 2],
    qd_ref0: [f64; 2],
) -> (GpuInstance, GpuState) {
    let arm = Arm::<f64>::new(&spec.arm);
    let nom = Arm::<f64>::new(&spec.nominal);
    let st = Start::of(spec, sim, q_ref0);
    let (q0, y0, v_hold, ud_hold, quantum) = (st.q0, st.y0, st.v_hold, st.ud_hold, st.quantum);
    let c = &spec.controller;
    let (diag, constant) = match c.input_gain {
        InputGain::Model => ([0.0, 0.0], 0),
        InputGain::Constant(m) => (m, 1),
    };
    let mut phi = [0f32; 25];
    for a in 0..5 {
        for b in 0..5 {
            // Φ − I + Γy e1ᵀ, formed in float64 (the shader's innovation form).
            // Zero outside the observer's n states, so the shader's unrolled 5 × 5
            // update leaves the padding as it is.
            if a >= c.observer.n || b >= c.observer.n {
                continue;
            }
            let eye = if a == b { 1.0 } else { 0.0 };
            let inj = if b == 0 { c.observer.gy[a] } else { 0.0 };
            phi[a * 5 + b] = (c.observer.phi[a][b] - eye + inj) as f32;
        }
    }
    let g = GpuInstance {
        arm: GpuArm {
            a1: arm.a1 as f32,
            a2: arm.a2 as f32,
            a3: arm.a3 as f32,
            g1: arm.g1 as f32,
            g2: arm.g2 as f32,
            b1: arm.b1 as f32,
            b2: arm.b2 as f32,
            fc1: arm.fc1 as f32,
            fc2: arm.fc2 as f32,
            inv_vs: arm.inv_vs as f32,
            jm: arm.jm as f32,
            inv_jm: arm.inv_jm as f32,
            bm: arm.bm as f32,
            ks: arm.ks as f32,
            cs: arm.cs as f32,
            alpha1: arm.alpha1 as f32,
            alpha2: arm.alpha2 as f32,
            l1: arm.l1 as f32,
            l2: arm.l2 as f32,
            _pad: 0.0,
        },
        nom: GpuNominal {
            a1: nom.a1 as f32,
            a2: nom.a2 as f32,
            a3: nom.a3 as f32,
            jm: nom.jm as f32,
            diag: f2(diag),
        },
        umax: f2(spec.arm.umax),
        ka: f2(spec.arm.ka),
        kp: f2(c.kp),
        kd: f2(c.kd),
        ki: f2(c.ki),
        q0: f2(q0),
        ud_hold: f2(ud_hold),
        v_hold: f2(v_hold),
        ts: c.ts as f32,
        tau_hat: (c.ts * c.d as f64) as f32,
        quantum: quantum as f32,
        dq: st.dq as u32,
        dr: st.dr as u32,
        d: c.d as u32,
        law: c.kind.def().law as u32,
        n_obs: c.observer.n as u32,
        const_gain: constant,
        _pad0: 0,
        phi,
        gv: c.observer.gv.map(|x| x as f32),
        gy: c.observer.gy.map(|x| x as f32),
        _pad1: 0.0,
        dl: [
            (spec.arm.l1 - spec.nominal.l1) as f32,
            (spec.arm.l2 - spec.nominal.l2) as f32,
        ],
        ..Default::default()
    };
    // Deviations from the reference (see shaders/step.wgsl): δ = φ = q_offset.
    let off = spec.q_offset;
    let mut s = GpuState {
        // Velocities too: the arm starts at rest, w = ψ = −q̇*(0).
        x: [
            off[0],
            off[1],
            -qd_ref0[0],
            -qd_ref0[1],
            off[0],
            off[1],
            -qd_ref0[0],
            -qd_ref0[1],
        ]
        .map(|x| x as f32),
        // The controller's angles are deviations from q* too: y − q*, ŷ0 − q*.
        y_prev: f2([y0[0] - q_ref0[0], y0[1] - q_ref0[1]]),
        ..Default::default()
    };
    s.z0[0] = (y0[0] - q_ref0[0]) as f32;
    s.z1[0] = (y0[1] - q_ref0[1]) as f32;
    let held = Held::of(c, v_hold);
    s.integ = f2(held.integ);
    s.z0[2] = held.rho0[0] as f32;
    s.z1[2] = held.rho0[1] as f32;
    let e0 = [q0[0] - q_ref0[0], q0[1] - q_ref0[1]];
    s.e2_prev = [(e0[0] * e0[0]) as f32, (e0[1] * e0[1]) as f32];
    // What the shader needs to form this state itself at sample 0.
    let g = GpuInstance {
        off: f2(off),
        y0d: s.y_prev,
        integ0: s.integ,
        rho00: [s.z0[2], s.z1[2]],
        e2_0: s.e2_prev,
        ..g
    };
    (g, s)
}

/// The metrics of a finished state: the GPU's accumulators closed exactly as the CPU
/// instance closes its own (`Acc::finish`, `start_window`).
pub fn metrics(
    s: &GpuState,
    sim: &SimConfig,
    spec: &InstanceSpec,
    table: &RefTable<f64>,
) -> Metrics {
    let v = |a: [f32; 2]| glam::DVec2::new(a[0] as f64, a[1] as f64);
    let mut acc = Acc::<f64> {
        ise: v(s.ise),
        ise_c: glam::DVec2::ZERO,
        e2_prev: glam::DVec2::ZERO,
        ub_j: v(s.ub_j),
        ub2: s.ub2 as f64,
        ee2: s.ee2 as f64,
        u_peak: v(s.u_peak),
        sat: s.sat as usize,
        samples: s.samples as usize,
    };
    let diverged_at = (s.diverged_at != 0).then_some(s.diverged_at as f64 * sim.h);
    if sim.n_window == 0 && diverged_at.is_none() {
        let (e, ee2) = start_window(spec, f64::to2(table.q[0]), f64::to2(table.p[0]));
        let e = glam::DVec2::from(e);
        acc.window(e, e * e, ee2);
    }
    acc.finish(diverged_at)
}

/// The predictor's window sums are re-formed from the history every this many samples
/// (and carried in between), bounding the running sums' drift.
pub const RESUM_SAMPLES: u32 = crate::model::controller::RESUM_SAMPLES as u32;

impl Gpu {
    /// Integrates every job of `batch` and returns their metrics in order.
    pub fn run(&self, batch: &Batch, progress: &dyn Fn(u64)) -> Result<Vec<Metrics>, GpuError> {
        Ok(self.run_traced(batch, progress, 0, 1)?.0)
    }

    /// The states the shader formed at sample 0 for `batch` (one dispatch of no samples).
    pub fn initial_states(&mut self, batch: &Batch) -> Result<Vec<GpuState>, GpuError> {
        let was = std::mem::replace(&mut self.dispatch, Dispatch::InitOnly);
        let r = self.run(batch, &|_| {});
        self.dispatch = was;
        r?;
        Ok(std::mem::take(
            &mut *self.kept.lock().unwrap_or_else(|e| e.into_inner()),
        ))
    }

    /// How the last run was cut into dispatches.
    pub fn last_run_stats(&self) -> DispatchStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Copies `size` bytes of `buf` back to the host.
    fn read(&self, buf: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
        self.read_with(buf, size, |b| b.to_vec())
    }

    /// Copies `size` bytes of `buf` to a mapped staging buffer and hands them to `f`
    /// where they lie (no copy to a vector).
    fn read_with<R>(
        &self,
        buf: &wgpu::Buffer,
        size: u64,
        f: impl FnOnce(&[u8]) -> R,
    ) -> Result<R, GpuError> {
        let dev = &self.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
        enc.copy_buffer_to_buffer(buf, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        dev.poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let out = f(&slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?);
        staging.unmap();
        Ok(out)
    }

    /// As [`Gpu::run`]; the first `trace_n` instances (of the first batch) also return a
    /// trace with one row every `every` samples (`mc-study sim --backend gpu --trace`).
    pub fn run_traced(
        &self,
        batch: &Batch,
        progress: &dyn Fn(u64),
        trace_n: usize,
        every: usize,
    ) -> Result<(Vec<Metrics>, Vec<Vec<TraceRow>>), GpuError> {
        let (specs, backlash, sim, table) =
            (&batch.specs[..], batch.backlash, &batch.sim, &batch.table);
        let dev = &self.device;
        let every = every.max(1);
        let mut traces = Vec::new();
        let n_samples = sim.n_steps / sim.r;
        let RefTables {
            q: rq,
            s: rs,
            dq: rdq,
            w: rw,
        } = RefTables::of(table);
        let ref_w = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("ref_w"),
            contents: bytemuck::cast_slice(&rw),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let ref_dq = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("ref_dq"),
            contents: bytemuck::cast_slice(&rdq),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let storage = wgpu::BufferUsages::STORAGE;
        let ref_q = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("ref_q"),
            contents: bytemuck::cast_slice(&rq),
            usage: storage,
        });
        let ref_s = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("ref_s"),
            contents: bytemuck::cast_slice(&rs),
            usage: storage,
        });
        let hist = specs.iter().map(|s| s.controller.d + 1).max().unwrap_or(1) as u64;
        let uhist = specs
            .iter()
            .map(|s| s.delay_steps / sim.r + 2)
            .max()
            .unwrap_or(2) as u64;
        // Batch size from the binding limit (the v history is the largest per-instance buffer).
        let per = (hist.max(uhist) * 8).max(size_of::<GpuInstance>() as u64);
        // At most BATCH_MAX, so a large run is several batches and the next one's packing
        // and upload overlap this one's integration.
        let batch = ((self.max_binding / per) as usize).clamp(1, BATCH_MAX);
        // The longest dispatch the driver's loop limit allows.
        let n_obs = specs
            .iter()
            .map(|s| s.controller.observer.n)
            .max()
            .unwrap_or(0) as u64;
        let max_len = match self.loop_budget {
            None => n_samples.max(1),
            Some(b) => samples_within(b, sim.r as u64, n_obs, hist - 1).ok_or_else(|| {
                GpuError::Limit(format!(
                    "{} plant steps per sample (sim.ts / sim.h) are too many for {}: its \
                     shaders stop every loop after 65 535 iterations in all, and at most {} fit",
                    sim.r,
                    self.adapter,
                    steps_within(b, n_obs, hist - 1)
                ))
            })?,
        };
        let mut out = Vec::with_capacity(specs.len());
        let mut done = 0u64;
        // (instance-samples per second, samples) of the last dispatch.
        let mut rate: Option<(f64, usize)> = None;
        let mut stats = DispatchStats::default();
        let trace_rows = n_samples.div_ceil(every);
        let layout = &self.layout;
        // Packs a batch's instances (in parallel) and uploads them with its fresh buffers;
        // the v history is not uploaded: the shader fills it with v_hold at sample 0.
        let prepare =
            |chunk: &[InstanceSpec], n_trace: usize| -> Result<(Prepared, f64), GpuError> {
                use rayon::prelude::*;
                let t0 = std::time::Instant::now();
                let n = chunk.len();
                let q0 = [table.q[0].x, table.q[0].y];
                let qd0 = [table.qd[0].x, table.qd[0].y];
                // Only the constants go up: the shader forms the initial state at sample 0.
                let insts: Vec<GpuInstance> =
                    chunk.par_iter().map(|s| pack(s, sim, q0, qd0).0).collect();
                let b_inst = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("inst"),
                    contents: bytemuck::cast_slice(&insts),
                    usage: storage,
                });
                let b_state = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("state"),
                    size: (n * size_of::<GpuState>()) as u64,
                    usage: storage | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                let empty = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                    dev.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(label),
                        size,
                        usage,
                        mapped_at_creation: false,
                    })
                };
                let b_v = empty("vbuf", hist * n as u64 * 8, storage);
                let b_u = empty("ubuf", uhist * n as u64 * 8, storage);
                let b_par = empty(
                    "params",
                    size_of::<GpuParams>() as u64,
                    wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                );
                let b_trace = empty(
                    "trace",
                    ((n_trace * trace_rows).max(1) * TRACE_COLS * 4) as u64,
                    storage | wgpu::BufferUsages::COPY_SRC,
                );
                let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("step"),
                    layout,
                    entries: &[
                        &b_par, &b_inst, &b_state, &b_v, &b_u, &ref_q, &ref_s, &ref_dq, &b_trace,
                        &ref_w,
                    ]
                    .iter()
                    .enumerate()
                    .map(|(i, b)| wgpu::BindGroupEntry {
                        binding: i as u32,
                        resource: b.as_entire_binding(),
                    })
                    .collect::<Vec<_>>(),
                });
                let p = Prepared {
                    n,
                    n_trace,
                    b_state,
                    b_par,
                    b_trace,
                    bind,
                };
                Ok((p, t0.elapsed().as_secs_f64()))
            };
        let chunks: Vec<&[InstanceSpec]> = specs.chunks(batch).collect();
        let mut kept: Vec<GpuState> = Vec::new();
        std::thread::scope(|scope| -> Result<(), GpuError> {
            // The next batch is packed and uploaded on another thread while the GPU
            // integrates this one.
            let mut next = chunks
                .first()
                .map(|c| scope.spawn(move || prepare(c, trace_n.min(c.len()))));
            for (bi, &chunk) in chunks.iter().enumerate() {
                let (pr, host_s) = next
                    .take()
                    .expect("prepared")
                    .join()
                    .expect("packing does not panic")?;
                stats.host_s += host_s;
                if let Some(&c) = chunks.get(bi + 1) {
                    next = Some(scope.spawn(move || prepare(c, 0)));
                }
                let Prepared {
                    n,
                    n_trace,
                    b_state,
                    b_par,
                    b_trace,
                    bind,
                } = pr;
                let groups = (n as u32).div_ceil(self.workgroup);
                let (gx, gy) = (
                    groups.min(self.max_groups_x),
                    groups.div_ceil(self.max_groups_x),
                );
                let mut k0 = 0;
                while k0 < n_samples {
                    let len = match self.dispatch {
                        Dispatch::InitOnly => 0,
                        Dispatch::Fixed(k) => k.max(1),
                        Dispatch::Timed(target) => match rate {
                            None => 1,
                            Some((r, last)) => {
                                ((target * r / n as f64) as usize).clamp(1, 4 * last)
                            }
                        },
                    }
                    .min(max_len);
                    let k1 = (k0 + len).min(n_samples);
                    let params = GpuParams {
                        n_inst: n as u32,
                        k0: k0 as u32,
                        k1: k1 as u32,
                        r: sim.r as u32,
                        n_window: sim.n_window as u32,
                        hist: hist as u32,
                        uhist: uhist as u32,
                        backlash: backlash as u32,
                        h: sim.h as f32,
                        e_fail2: (sim.e_fail * sim.e_fail) as f32,
                        trace_n: n_trace as u32,
                        trace_every: every as u32,
                        trace_rows: trace_rows as u32,
                        resum: RESUM_SAMPLES,
                        _p1: 0,
                        _p2: 0,
                    };
                    self.queue
                        .write_buffer(&b_par, 0, bytemuck::bytes_of(&params));
                    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("step"),
                    });
                    {
                        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some("step"),
                            timestamp_writes: None,
                        });
                        pass.set_pipeline(&self.pipelines[backlash as usize]);
                        pass.set_bind_group(0, &bind, &[]);
                        pass.dispatch_workgroups(gx, gy, 1);
                    }
                    let t0 = std::time::Instant::now();
                    self.queue.submit([enc.finish()]);
                    dev.poll(wgpu::PollType::wait_indefinitely())
                        .map_err(|e| GpuError::Readback(e.to_string()))?;
                    // Samples per second per instance, as measured: the next dispatch's size.
                    let dt = t0.elapsed().as_secs_f64().max(1e-6);
                    rate = Some(((k1 - k0) as f64 * n as f64 / dt, k1 - k0));
                    stats.dispatches += 1;
                    stats.longest_s = stats.longest_s.max(dt);
                    stats.kernel_s += dt;
                    if self.dispatch == Dispatch::InitOnly {
                        break;
                    }
                    k0 = k1;
                    progress(done + (n * k0 / n_samples) as u64);
                }
                let t_read = std::time::Instant::now();
                let size = (n * size_of::<GpuState>()) as u64;
                self.read_with(&b_state, size, |bytes| {
                    use rayon::prelude::*;
                    let st: &[GpuState] = bytemuck::cast_slice(bytes);
                    if self.dispatch == Dispatch::InitOnly {
                        kept.extend_from_slice(st);
                    }
                    out.par_extend(
                        st.par_iter()
                            .zip(chunk)
                            .map(|(s, spec)| metrics(s, sim, spec, table)),
                    );
                })?;
                stats.host_s += t_read.elapsed().as_secs_f64();
                if n_trace > 0 {
                    let bytes =
                        self.read(&b_trace, (n_trace * trace_rows * TRACE_COLS * 4) as u64)?;
                    let v: &[f32] = bytemuck::cast_slice(&bytes);
                    for (i, spec) in chunk.iter().enumerate().take(n_trace) {
                        let arm = Arm::<f64>::new(&spec.arm);
                        let rows = (0..trace_rows)
                            .map(|r| {
                                &v[(i * trace_rows + r) * TRACE_COLS
                                    ..(i * trace_rows + r + 1) * TRACE_COLS]
                            })
                            .take_while(|c| c[TRACE_COLS - 1] == 1.0)
                            .map(|c| {
                                let f = |j: usize| [c[j] as f64, c[j + 1] as f64];
                                let k = (c[0] as f64 / spec.controller.ts).round() as usize;
                                TraceRow {
                                    t: c[0] as f64,
                                    q: f(1),
                                    q_ref: f(3),
                                    y_hat0: f(5),
                                    rho0: f(7),
                                    v: f(9),
                                    u: f(11),
                                    ud: f(13),
                                    p: {
                                        let p = arm.fk(glam::DVec2::from(f(1)));
                                        [p.x, p.y]
                                    },
                                    p_ref: {
                                        let p = table.p[(k * sim.r).min(table.p.len() - 1)];
                                        [p.x, p.y]
                                    },
                                }
                            })
                            .collect();
                        traces.push(rows);
                    }
                }
                done += n as u64;
                progress(done);
            }
            Ok(())
        })?;
        *self.stats.lock().unwrap_or_else(|e| e.into_inner()) = stats;
        *self.kept.lock().unwrap_or_else(|e| e.into_inner()) = kept;
        Ok((out, traces))
    }
}
