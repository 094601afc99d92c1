//! Everything the host and `shaders/step.wgsl` share, defined once here: the structs that
//! cross (flat `#[repr(C)]` Pod types, u32/f32 only, explicit padding; `GpuArm` made from
//! the arm's field list), each with its WGSL text and its field offsets (`fields`, for the
//! test against naga's layout of that text), and the constants the shader is compiled with
//! (workgroup size, trace row width, binding numbers, the control laws). [`shader_source`]
//! prepends both to the shader file, which declares neither.

use bytemuck::{Pod, Zeroable};

/// A Rust type as WGSL names it, for the struct text [`shader_source`] prepends.
pub trait Wgsl {
    fn wgsl() -> String;
}

impl Wgsl for f32 {
    fn wgsl() -> String {
        "f32".into()
    }
}

impl Wgsl for u32 {
    fn wgsl() -> String {
        "u32".into()
    }
}

/// `[f32; 2]` is a `vec2<f32>` (8-aligned in WGSL, which the layout test checks the Rust
/// offsets against); other lengths an array.
impl<const N: usize> Wgsl for [f32; N] {
    fn wgsl() -> String {
        if N == 2 {
            "vec2<f32>".into()
        } else {
            format!("array<f32, {N}>")
        }
    }
}

impl<const N: usize> Wgsl for [u32; N] {
    fn wgsl() -> String {
        format!("array<u32, {N}>")
    }
}

/// Declares a struct shared with WGSL (its size checked where one is given), lists its
/// fields' offsets, and writes its WGSL twin's text: the same name and fields, the doc
/// lines as comments.
macro_rules! gpu_struct {
    ($(#[doc = $sd:literal])* pub struct $name:ident $(= $size:literal)? {
        $($(#[doc = $d:literal])* pub $f:ident : $t:ty,)*
    }) => {
        $(#[doc = $sd])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
        pub struct $name {
            $($(#[doc = $d])* pub $f: $t,)*
        }
        $(const _: () = assert!(size_of::<$name>() == $size);)?
        impl $name {
            /// `(field, byte offset)` in declaration order, as the WGSL twin must lay them
            /// out; a field of no size (padding not needed) has no twin.
            pub fn fields() -> Vec<(&'static str, usize)> {
                [$((stringify!($f), std::mem::offset_of!($name, $f), size_of::<$t>()),)*]
                    .into_iter()
                    .filter(|f| f.2 > 0)
                    .map(|f| (f.0, f.1))
                    .collect()
            }
            /// The WGSL struct, as [`shader_source`] prepends it to the shader.
            pub fn wgsl_struct() -> String {
                let mut s = String::new();
                $(s.push_str(&format!("//{}\n", $sd));)*
                s.push_str(concat!("struct ", stringify!($name), " {\n"));
                $(if size_of::<$t>() > 0 {
                    $(s.push_str(&format!("    //{}\n", $d));)*
                    s.push_str(&format!("    {}: {},\n", stringify!($f), <$t as Wgsl>::wgsl()));
                })*
                s.push_str("}\n");
                s
            }
        }
        impl Wgsl for $name {
            fn wgsl() -> String {
                stringify!($name).into()
            }
        }
    };
}

/// `GpuArm` from the arm's field list (`model::arm::arm_fields`): every coefficient as
/// `f32`, padded to an even count (so the `vec2` after it in `GpuInstance` falls where
/// WGSL aligns it), and its packer from `Arm<f64>`.
macro_rules! gpu_arm {
    ($($(#[doc = $d:literal])* $f:ident,)*) => {
        /// Padding of `GpuArm`: one `f32` where the coefficients are odd in number.
        pub const ARM_PAD: usize = [$(stringify!($f),)*].len() % 2;

        gpu_struct! {
            /// The true arm's coefficients (`model::Arm`'s fields, in its order).
            pub struct GpuArm {
                $($(#[doc = $d])* pub $f: f32,)*
                pub _pad: [f32; ARM_PAD],
            }
        }

        impl GpuArm {
            /// The arm's coefficients, each rounded once to float32.
            pub fn of(arm: &crate::model::Arm<f64>) -> GpuArm {
                GpuArm {
                    $($f: arm.$f as f32,)*
                    _pad: [0.0; ARM_PAD],
                }
            }
        }
    };
}

gpu_struct! {
    /// Per-dispatch parameters (a uniform).
    pub struct GpuParams = 64 {
        pub n_inst: u32,
        /// First sample of this dispatch and one past its last.
        pub k0: u32,
        pub k1: u32,
        /// Plant steps per sample.
        pub r: u32,
        pub n_window: u32,
        /// v-history slots per instance (D_max + 1).
        pub hist: u32,
        /// Command-history slots per instance (dq_max + 2).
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
}

crate::model::arm::arm_fields!(gpu_arm);

gpu_struct! {
    /// What the controller knows of the arm: the nominal inertia for `u = M̂(ŷ0) v`, or
    /// the constant diagonal gain.
    pub struct GpuNominal = 24 {
        pub a1: f32,
        pub a2: f32,
        pub a3: f32,
        pub jm: f32,
        /// `diag(M̂11(q*(0)), M̂22)` where the input gain is constant.
        pub diag: [f32; 2],
    }
}

gpu_struct! {
    /// One instance's constants.
    pub struct GpuInstance {
        pub arm: GpuArm,
        pub nom: GpuNominal,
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
        /// Encoder quantum; 0: no quantization.
        pub quantum: f32,
        /// The true delay as whole samples and remaining plant steps.
        pub dq: u32,
        pub dr: u32,
        /// Prediction horizon in samples.
        pub d: u32,
        /// The control law, `model::controller::Law as u32` (WGSL `LAW_*`).
        pub law: u32,
        pub n_obs: u32,
        pub const_gain: u32,
        pub _pad0: u32,
        /// Innovation-form observer matrix `Φ − I + Γy e1ᵀ`, row-major 5 × 5.
        pub phi: [f32; 25],
        pub gv: [f32; 5],
        pub gy: [f32; 5],
        pub _pad1: f32,
        /// True minus nominal link lengths.
        pub dl: [f32; 2],
        /// The initial state's values the shader sets at sample 0 (the state is not
        /// uploaded): the angle offset (δ = φ), y − q* and ŷ0 − q* at t = 0, the PID
        /// integrator, ρ̂0, and e² at t = 0, as `gpu::pack` forms them.
        pub off: [f32; 2],
        pub y0d: [f32; 2],
        pub integ0: [f32; 2],
        pub rho00: [f32; 2],
        pub e2_0: [f32; 2],
    }
}

gpu_struct! {
    /// One instance's running state, kept on the device between dispatches.
    pub struct GpuState = 192 {
        /// `(δ1, δ2, w1, w2, φ1, φ2, ψ1, ψ2)`: deviations from the reference.
        pub x: [f32; 8],
        /// Observer state per joint, `ŷ0` as a deviation from `q*(t_k)`.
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
        /// The predictor's running window sums and their Kahan compensations, carried from
        /// one dispatch to the next (s1.x, s1.y, sw.x, sw.y, c1.x, c1.y, cw.x, cw.y), so
        /// that the results do not depend on where dispatches begin: the sums are formed
        /// afresh from the history only every `GpuParams::resum` samples.
        pub win: [f32; 8],
        pub _pad: [u32; 3],
    }
}

/// Invocations per workgroup, unless `MC_STUDY_WORKGROUP` says otherwise
/// ([`workgroup_size`]). On lavapipe 32, 64, 128 and 256 measured the same to within the
/// machine's noise (docs/engines.md); the choice for a data-centre GPU is its to measure.
pub const WORKGROUP_SIZE: u32 = 64;

/// The workgroup size the GPU engine compiles its pipelines with: `MC_STUDY_WORKGROUP` if
/// set (a power of two from 32 to 1024, within the device's limit), else
/// [`WORKGROUP_SIZE`]. The shader's `WG` override; results do not depend on it.
pub fn workgroup_size(device_max: u32) -> Result<u32, String> {
    match std::env::var("MC_STUDY_WORKGROUP") {
        Err(_) => Ok(WORKGROUP_SIZE),
        Ok(v) => match v.trim().parse::<u32>() {
            Ok(n) if n.is_power_of_two() && (32..=1024).contains(&n) && n <= device_max => Ok(n),
            _ => Err(format!(
                "MC_STUDY_WORKGROUP = {v:?}: expected a power of two from 32 to {} (this device's limit)",
                device_max.min(1024)
            )),
        },
    }
}

/// Values per trace row: t, q, q*, ŷ0, ρ̂0, v, u, ud (two each but t), and a written flag.
pub const TRACE_COLS: usize = 16;

/// The binding of each buffer of the step pipeline (group 0), in this order.
pub const BINDINGS: [(&str, Binding); 10] = [
    ("B_PARAMS", Binding::Uniform),
    ("B_INST", Binding::ReadOnly),
    ("B_STATE", Binding::ReadWrite),
    ("B_VBUF", Binding::ReadWrite),
    ("B_UBUF", Binding::ReadWrite),
    ("B_REF_Q", Binding::ReadOnly),
    ("B_REF_S", Binding::ReadOnly),
    ("B_REF_DQ", Binding::ReadOnly),
    ("B_TRACE", Binding::ReadWrite),
    ("B_REF_W", Binding::ReadOnly),
];

/// How a binding is accessed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    Uniform,
    ReadOnly,
    ReadWrite,
}

/// The shader file as written (without the constants of [`shader_source`]).
pub const STEP_WGSL: &str = include_str!("../../shaders/step.wgsl");

/// The shader as compiled: the shared constants as WGSL `const`s, the shared structs, then
/// `step.wgsl`.
pub fn shader_source() -> String {
    let mut s =
        String::from("// Generated by engine::layout::shader_source from the host's constants.\n");
    s.push_str(&format!("const WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n"));
    s.push_str(&format!("const TRACE_COLS: u32 = {TRACE_COLS}u;\n"));
    for (i, (name, _)) in BINDINGS.iter().enumerate() {
        s.push_str(&format!("const {name}: u32 = {i}u;\n"));
    }
    for law in crate::model::controller::Law::ALL {
        s.push_str(&format!(
            "const {}: u32 = {}u;\n",
            law.wgsl_name(),
            law as u32
        ));
    }
    s.push_str("\n// The structs the host shares (engine::layout), with its doc lines.\n");
    for text in [
        GpuParams::wgsl_struct(),
        GpuArm::wgsl_struct(),
        GpuNominal::wgsl_struct(),
        GpuInstance::wgsl_struct(),
        GpuState::wgsl_struct(),
    ] {
        s.push_str(&text);
    }
    s.push('\n');
    s.push_str(STEP_WGSL);
    s
}
