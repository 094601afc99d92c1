//! Structs shared with `shaders/step.wgsl`, defined once here as flat `#[repr(C)]` Pod
//! types (u32/f32 only, explicit padding). Keep in sync with the WGSL twins; a test checks
//! both sizes with naga.

use bytemuck::{Pod, Zeroable};

/// Per-dispatch parameters (WGSL `Params`, a uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct GpuParams {
    pub n_inst: u32,
    pub k0: u32,
    pub k1: u32,
    pub r: u32,
    pub n_window: u32,
    pub hist: u32,
    pub uhist: u32,
    pub backlash: u32,
    pub h: f32,
    pub e_fail2: f32,
    /// The first `trace_n` instances write a trace row every `trace_every` samples.
    pub trace_n: u32,
    pub trace_every: u32,
    pub trace_rows: u32,
    /// The predictor's window sums are re-formed from the history at every sample
    /// `k ≡ 0 (mod resum)`, and carried in between (also across dispatches).
    pub resum: u32,
    pub _p1: u32,
    pub _p2: u32,
}
const _: () = assert!(size_of::<GpuParams>() == 64);

/// Values per trace row: t, q, q*, ŷ0, ρ̂0, v, u, ud (two each but t), and a written flag.
pub const TRACE_COLS: usize = 16;

/// One instance's constants (WGSL `Inst`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuInstance {
    /// a1 a2 a3 g1 g2 b1 b2 fc1 fc2 inv_vs jm inv_jm bm ks cs alpha1 alpha2 l1 l2 0
    pub arm: [f32; 20],
    /// nominal a1 a2 a3 jm, constant-gain diagonal (m11, m22)
    pub nom: [f32; 6],
    pub umax: [f32; 2],
    pub ka: [f32; 2],
    pub kp: [f32; 2],
    pub kd: [f32; 2],
    pub ki: [f32; 2],
    pub q0: [f32; 2],
    pub ud_hold: [f32; 2],
    pub v_hold: [f32; 2],
    pub ts: f32,
    pub tau_hat: f32,
    pub quantum: f32,
    pub dq: u32,
    pub dr: u32,
    pub d: u32,
    pub pid: u32,
    pub n_obs: u32,
    pub const_gain: u32,
    pub _pad0: u32,
    pub phi: [f32; 25],
    pub gv: [f32; 5],
    pub gy: [f32; 5],
    pub _pad1: f32,
    /// True minus nominal link lengths.
    pub dl: [f32; 2],
}
const _: () = assert!(size_of::<GpuInstance>() == 360);

/// One instance's running state, kept on the device between dispatches (WGSL `St`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct GpuState {
    pub x: [f32; 8],
    pub z0: [f32; 5],
    pub z1: [f32; 5],
    pub y_prev: [f32; 2],
    pub integ: [f32; 2],
    pub ise: [f32; 2],
    pub ise_c: [f32; 2],
    pub e2_prev: [f32; 2],
    pub ub_j: [f32; 2],
    pub u_peak: [f32; 2],
    pub ub2: f32,
    pub ee2: f32,
    pub sat: u32,
    pub samples: u32,
    /// Plant step of divergence; 0: none.
    pub diverged_at: u32,
    /// The predictor's running window sums and their Kahan compensations, carried from one
    /// dispatch to the next (s1.x, s1.y, sw.x, sw.y, c1.x, c1.y, cw.x, cw.y), so that the
    /// results do not depend on where dispatches begin: the sums are formed afresh from
    /// the history only every `GpuParams::resum` samples.
    pub win: [f32; 8],
    pub _pad: [u32; 3],
}
const _: () = assert!(size_of::<GpuState>() == 192);

/// The shader source, validated by naga in the tests.
pub const STEP_WGSL: &str = include_str!("../../shaders/step.wgsl");
