//! The GPU engine: `shaders/step.wgsl` through wgpu, one invocation per instance, float32.
//! Instances go in batches that fit the device's storage-binding limit; the run is cut
//! into dispatches (state kept in buffers between them) sized from the measured rate so
//! that each takes about [`DISPATCH_TARGET_S`]: no submission runs long enough to trip a
//! watchdog, progress is reported between them, and where they begin changes no result.
//! Only metrics come back.
//!
//! `device` opens an adapter and knows its limits (the loop budget of llvmpipe); `run`
//! integrates a [`Batch`](super::Batch) on it; what goes up and comes back (the packed
//! instances, the reference tables, the metrics closed from the state) is the host side of
//! the shader contract, `engine::pack`, beside the structs of `engine::layout`.

mod device;
mod run;

use super::layout::GpuState;

pub use super::GpuError;
pub use super::pack::{RESUM_SAMPLES, RefTables, metrics, pack};
pub use device::{
    LLVMPIPE_LOOP_BUDGET, check_supported, quiet_device_select, samples_within, steps_within,
};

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
