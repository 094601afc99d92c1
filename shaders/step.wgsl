// One instance of the model per invocation, in float32, over a range of samples: plant
// (both transmissions), delay line, RK4, every controller's law, and the metrics.
//
// Compiled as engine::layout::shader_source() makes it: WORKGROUP_SIZE, TRACE_COLS, the
// binding numbers B_* and the laws LAW_* are WGSL consts defined there from the host's, and
// the structs the host shares are declared there.
//
// Rust twins, function by function in the same order: src/model/fastmath.rs (tanh, here
// exp_neg and fast_tanh, a float32 polynomial of its own; sin_cos is float32's own too,
// both twinned in step.rs), src/model/arm.rs (spring, deriv8, rk4), src/model/controller.rs
// (observe_joint, predict, control, command), src/model/metrics.rs (acc_command,
// acc_ise_step, acc_window), src/model/sim.rs (measure, applied, the sample loop). Its
// exact float32 twin, this algorithm line by line, is src/engine/step.rs.
//
// Intentional differences from the float64 model, all for float32 precision:
// - the plant's state is integrated as deviations from the reference: δ = q − q*(t_n),
//   w = q̇ − q̇*(t_n), φ = θm − q*(t_n), ψ = θ̇m − q̇*(t_n). The RK4 update is the twin's,
//   rearranged: δ_{n+1} = δ_n + (h/6 Σ k_q − Δq*_n), w_{n+1} = w_n + (h/6 Σ k_q̇ − Δq̇*_n),
//   with the reference increments computed in float64 on the host, so no absolute angle
//   (ulp 1.2e-7 rad) or velocity is ever accumulated; absolute values q*_n + δ,
//   q̇*_n + w appear only inside the derivative. The tracking error is δ itself, and the
//   end-effector error comes from difference formulas.
// - the observer runs in innovation (delta) form (observe_joint), and the controller's
//   angles are deviations from the reference as well: the measurement is y − q*(t_k)
//   (δ itself without quantization), the observer holds ŷ0 − q*(t_k), and the predictor
//   compares with q*(t_k + τ̂) − q*(t_k). The per-sample reference comes as a float32 head
//   and tail (hi + lo), so those differences of reference angles are exact to the
//   rounding of the small difference; no absolute angle enters the control law.
// - the predictor's window sums are carried from sample to sample as Kahan-compensated
//   running sums of v − v_hold and re-formed from the history every P.resum samples
//   (window_sums, slide_window); the float64 model sums the window afresh each sample.
// - sin/cos from our own polynomial once per step, the stages' by angle addition in float32.
// - no encoder noise (the host refuses studies that need it).

// The structs the host shares (GpuParams, GpuArm, GpuNominal, GpuInstance, GpuState) are
// declared in src/engine/layout.rs and prepended with the consts (`mc-study shader` prints
// the shader as compiled, with them).

// The transmission, fixed per pipeline (the host compiles one for each): with the rigid
// one the motor states do not exist and a step integrates NS = 4 states, not 8.
override BACKLASH: bool = true;
override NS: u32 = select(4u, 8u, BACKLASH);

@group(0) @binding(B_PARAMS) var<uniform> P: GpuParams;
@group(0) @binding(B_INST) var<storage, read> inst: array<GpuInstance>;
@group(0) @binding(B_STATE) var<storage, read_write> st: array<GpuState>;
@group(0) @binding(B_VBUF) var<storage, read_write> vbuf: array<vec2<f32>>;   // slot-major: [slot * n + i]
@group(0) @binding(B_UBUF) var<storage, read_write> ubuf: array<vec2<f32>>;   // slot-major
@group(0) @binding(B_REF_Q) var<storage, read> ref_q: array<vec4<f32>>;       // (q*, q̇*) on the plant grid
@group(0) @binding(B_REF_S) var<storage, read> ref_s: array<vec2<f32>>;       // (q*_hi, q*_lo, q̇*, q̈*) per sample, 4 entries each
@group(0) @binding(B_REF_DQ) var<storage, read> ref_dq: array<vec4<f32>>;     // (q*, q̇*)_{n+1} − (q*, q̇*)_n, float64-differenced
@group(0) @binding(B_TRACE) var<storage, read_write> trace: array<f32>;       // TRACE_COLS per row
@group(0) @binding(B_REF_W) var<storage, read> ref_w: array<vec4<f32>>;       // (sin q*1, cos q*1, sin q*12, cos q*12) on the plant grid, from float64

// This invocation's instance: its constants, its arm, its index and the batch size.
var<private> c: GpuInstance;
var<private> arm: GpuArm;
var<private> ii: u32;
var<private> nn: u32;

// ---- model/fastmath.rs ------------------------------------------------------------------

// sin and cos, written out rather than taken from the driver: Vulkan lets sin/cos be off by
// 2^-11 in absolute terms, and real drivers use fast approximations. Cody–Waite reduction
// by π/2 (three-part constant) and Cephes' sinf/cosf polynomials on |r| ≤ π/4: ~1 ulp.
fn sin_cos(x: f32) -> vec2<f32> {
    let j = round(x * 0.63661977236758134);
    let r = ((x - j * 1.5703125) - j * 4.837512969970703125e-4) - j * 7.54978995489188216e-8;
    let z = r * r;
    let s = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * -1.9515295891e-4));
    let co = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5));
    // The quadrant without branches: odd quadrants swap sin and cos, quadrants 2 and 3
    // negate sin, 1 and 2 negate cos (the twin's match, as selects).
    let q = u32(i32(j) & 3);
    let odd = (q & 1u) != 0u;
    let sv = select(s, co, odd);
    let cv = select(co, s, odd);
    return vec2<f32>(select(sv, -sv, q >= 2u), select(cv, -cv, q == 1u || q == 2u));
}

// e^y for y in [-80, 0]: 2^k e^r, |r| <= ln2/2, Taylor to r^6; 2^k built from its bits
// (the driver's exp2 need not be exact even for integers).
fn exp_neg(y: f32) -> f32 {
    let k = round(y * 1.4426950408889634);
    let r = (y - k * 0.693145751953125) - k * 1.428606765330187e-6;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.6666667e-1 + r * (4.1666668e-2 + r * (8.333334e-3 + r * 1.3888889e-3)))));
    return p * bitcast<f32>(u32(i32(k) + 127) << 23u);
}

// tanh as (1 - e)/(1 + e), e = e^{-2|x|} (fastmath::tanh reaches the same function in
// float64 by fdlibm's rational form of e^r, with one division).
fn fast_tanh(x: f32) -> f32 {
    let e = exp_neg(-2.0 * min(abs(x), 40.0));
    let t = (1.0 - e) / (1.0 + e);
    return select(t, -t, x < 0.0);
}

// ---- model/arm.rs -----------------------------------------------------------------------

// Arm::spring: the dead-zone spring's torque ks dz(Δ, α) + cs Δ̇ [|Δ| > α].
fn spring(delta: f32, ddelta: f32, alpha: f32) -> f32 {
    let dz = delta - clamp(delta, -alpha, alpha);
    var damp = 0.0;
    if (abs(delta) > alpha) { damp = arm.cs * ddelta; }
    return arm.ks * dz + damp;
}

// Arm::deriv8, on x = (δ1, δ2, w1, w2, φ1, φ2, ψ1, ψ2) with q = qref + δ,
// q̇ = qdref + w, θ̇m = qdref + ψ; returns the absolute derivative (q̇, q̈, θ̇m, θ̈m).
// `tr` = (sin q1, cos q1, sin q2, cos q2) at this point ([`trig`], [`trig_shift`]).
fn deriv8(x: array<f32, 8>, tr: vec4<f32>, qdref: vec2<f32>, ud: vec2<f32>) -> array<f32, 8> {
    let s1 = tr.x; let c1 = tr.y;
    let s2 = tr.z; let c2 = tr.w;
    let c12 = c1 * c2 - s1 * s2;
    let qd1 = qdref.x + x[2]; let qd2 = qdref.y + x[3];
    let thd1 = qdref.x + x[6]; let thd2 = qdref.y + x[7];
    let hh = arm.a2 * s2;
    let cor1 = -hh * qd2 * (2.0 * qd1 + qd2);
    let cor2 = hh * qd1 * qd1;
    let g1 = arm.g1 * c1 + arm.g2 * c12;
    let g2 = arm.g2 * c12;
    let f1 = arm.b1 * qd1 + arm.fc1 * fast_tanh(qd1 * arm.inv_vs);
    let f2 = arm.b2 * qd2 + arm.fc2 * fast_tanh(qd2 * arm.inv_vs);
    let bias1 = cor1 + g1 + f1;
    let bias2 = cor2 + g2 + f2;
    var extra = arm.jm;
    if (BACKLASH) { extra = 0.0; }
    let m11 = arm.a1 + 2.0 * arm.a2 * c2 + extra;
    let m12 = arm.a3 + arm.a2 * c2;
    let m22 = arm.a3 + extra;
    let inv_det = 1.0 / (m11 * m22 - m12 * m12);
    var o: array<f32, 8>;
    o[0] = qd1; o[1] = qd2;
    if (BACKLASH) {
        // Δ = θm − q = φ − δ and Δ̇ = ψ − w: differences of small numbers, exact-ish.
        let ts1 = spring(x[4] - x[0], x[6] - x[2], arm.alpha1);
        let ts2 = spring(x[5] - x[1], x[7] - x[3], arm.alpha2);
        let r1 = ts1 - bias1; let r2 = ts2 - bias2;
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = thd1; o[5] = thd2;
        o[6] = (ud.x - ts1 - thd1 * arm.bm) * arm.inv_jm;
        o[7] = (ud.y - ts2 - thd2 * arm.bm) * arm.inv_jm;
    } else {
        let r1 = ud.x - bias1 - qd1 * arm.bm;
        let r2 = ud.y - bias2 - qd2 * arm.bm;
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = 0.0; o[5] = 0.0; o[6] = 0.0; o[7] = 0.0;
    }
    return o;
}

// sin and cos of both joint angles q* + δ at a stage point, from our polynomial.
fn trig(qref: vec2<f32>, x: array<f32, 8>) -> vec4<f32> {
    let a = sin_cos(qref.x + x[0]);
    let b = sin_cos(qref.y + x[1]);
    return vec4<f32>(a.x, a.y, b.x, b.y);
}

// (sin(a + d), cos(a + d)) from (sin a, cos a) by angle addition, for |d| ≤ SHIFT_MAX:
// sin d and cos d − 1 by their series to d⁵ and d⁶ (the next terms are below 1e-10 of d
// there, far under float32 rounding), as fastmath::sin_cos_shift does in float64.
const SHIFT_MAX: f32 = 0.1;
fn shift(s: f32, co: f32, d: f32) -> vec2<f32> {
    let d2 = d * d;
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
    let cdm1 = -d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
    return vec2<f32>(s + (s * cdm1 + co * sd), co + (co * cdm1 - s * sd));
}

// The trigonometry at stage point xs from t0, that at the step's start x0, by angle
// addition over the stage's shift xs − x0 (a difference of small deviations, so exact
// to their rounding); directly where a shift is larger than SHIFT_MAX (a run blowing up).
fn trig_shift(t0: vec4<f32>, x0: array<f32, 8>, xs: array<f32, 8>, qref: vec2<f32>) -> vec4<f32> {
    let d1 = xs[0] - x0[0];
    let d2 = xs[1] - x0[1];
    if (abs(d1) > SHIFT_MAX || abs(d2) > SHIFT_MAX) { return trig(qref, xs); }
    return vec4<f32>(shift(t0.x, t0.y, d1), shift(t0.z, t0.w, d2));
}

// State::axpy: x + k a.
fn axpy(x: array<f32, 8>, k: array<f32, 8>, a: f32) -> array<f32, 8> {
    var o: array<f32, 8>;
    for (var j = 0u; j < NS; j++) { o[j] = x[j] + k[j] * a; }
    return o;
}

// Arm::rk4 in deviations: the stages are deviations from q*(t_n) throughout; the update
// subtracts Δq*_n from the angle increments before adding them to the (small) deviations.
fn rk4(x: array<f32, 8>, r: vec4<f32>, dr: vec4<f32>, ud: vec2<f32>, h: f32) -> array<f32, 8> {
    let qref = r.xy;
    let qdref = r.zw;
    // sin/cos once per step; the stages' by angle addition (as the CPU engine does).
    let t0 = trig(qref, x);
    let k1 = deriv8(x, t0, qdref, ud);
    let x2 = axpy(x, k1, 0.5 * h);
    let k2 = deriv8(x2, trig_shift(t0, x, x2, qref), qdref, ud);
    let x3 = axpy(x, k2, 0.5 * h);
    let k3 = deriv8(x3, trig_shift(t0, x, x3, qref), qdref, ud);
    let x4 = axpy(x, k3, h);
    let k4 = deriv8(x4, trig_shift(t0, x, x4, qref), qdref, ud);
    var o: array<f32, 8>;
    let sixth = h / 6.0;
    // Reference increment subtracted from each component: Δq* from the angles, Δq̇*
    // from the velocities (motor side alike).
    let sub = array<f32, 8>(dr.x, dr.y, dr.z, dr.w, dr.x, dr.y, dr.z, dr.w);
    for (var j = 0u; j < NS; j++) {
        let inc = (k1[j] + (k2[j] + k3[j]) * 2.0 + k4[j]) * sixth - sub[j];
        o[j] = x[j] + inc;
    }
    return o;
}

// Arm::fk's error in difference form: cos(a + d) − cos(a) and sin(a + d) − sin(a),
// without cancellation, from (sin a, cos a) = sc (a host table) and one sin_cos of d/2:
// sin(a + d/2) and cos(a + d/2) by angle addition.
fn dcs(sc: vec2<f32>, d: f32) -> vec2<f32> {
    let hh = sin_cos(0.5 * d);
    let ms = sc.x * hh.y + sc.y * hh.x;
    let mc = sc.y * hh.y - sc.x * hh.x;
    return vec2<f32>(-2.0 * ms * hh.x, 2.0 * mc * hh.x);
}

// ---- model/controller.rs ----------------------------------------------------------------

// q*(t_b) − q*(t_a) on the sample grid from the head/tail split.
fn ref_diff(b: u32, a: u32) -> vec2<f32> {
    return (ref_s[b * 4u] - ref_s[a * 4u]) + (ref_s[b * 4u + 1u] - ref_s[a * 4u + 1u]);
}

// Controller::observe_joint in innovation (delta) form, both joints: z = Φ z + Γv v + Γy y
// becomes z += phi z + Γv v + Γy (y − ŷ0) (host: phi = Φ − I + Γy e1ᵀ). Same map; but no
// product of the large gains with a whole angle, and the entries near identity are stored
// as increments. `yp` is y[k−1] − q*(t_{k−1}), `va` the v believed applied; afterwards
// ŷ0 − q* moves to the new reference point q*(t_k) (Φ − I + Γy e1ᵀ has a zero first
// column, so the shift commutes with the update).
fn observe_joint(z0: ptr<function, array<f32, 5>>, z1: ptr<function, array<f32, 5>>, yp: vec2<f32>, va: vec2<f32>, k: u32) {
    // Unrolled over all five states with constant indices (the matrix stays in registers;
    // a loop to n_obs indexed it dynamically, through memory). A smaller observer is
    // padded: its extra rows and columns add exact zeros, so the result is the loop's.
    // Both joints at once, joint 1 in .x, joint 2 in .y.
    var z: array<vec2<f32>, 5>;
    for (var b = 0u; b < 5u; b++) { z[b] = vec2<f32>((*z0)[b], (*z1)[b]); }
    let inn = yp - z[0];
    var o: array<vec2<f32>, 5>;
    var acc: vec2<f32>;
    acc = c.gv[0] * va + c.gy[0] * inn; acc = acc + c.phi[0] * z[0]; acc = acc + c.phi[1] * z[1]; acc = acc + c.phi[2] * z[2]; acc = acc + c.phi[3] * z[3]; acc = acc + c.phi[4] * z[4]; o[0] = z[0] + acc;
    acc = c.gv[1] * va + c.gy[1] * inn; acc = acc + c.phi[5] * z[0]; acc = acc + c.phi[6] * z[1]; acc = acc + c.phi[7] * z[2]; acc = acc + c.phi[8] * z[3]; acc = acc + c.phi[9] * z[4]; o[1] = z[1] + acc;
    acc = c.gv[2] * va + c.gy[2] * inn; acc = acc + c.phi[10] * z[0]; acc = acc + c.phi[11] * z[1]; acc = acc + c.phi[12] * z[2]; acc = acc + c.phi[13] * z[3]; acc = acc + c.phi[14] * z[4]; o[2] = z[2] + acc;
    acc = c.gv[3] * va + c.gy[3] * inn; acc = acc + c.phi[15] * z[0]; acc = acc + c.phi[16] * z[1]; acc = acc + c.phi[17] * z[2]; acc = acc + c.phi[18] * z[3]; acc = acc + c.phi[19] * z[4]; o[3] = z[3] + acc;
    acc = c.gv[4] * va + c.gy[4] * inn; acc = acc + c.phi[20] * z[0]; acc = acc + c.phi[21] * z[1]; acc = acc + c.phi[22] * z[2]; acc = acc + c.phi[23] * z[3]; acc = acc + c.phi[24] * z[4]; o[4] = z[4] + acc;
    let dq = ref_diff(k, k - 1u);
    o[0] = o[0] - dq;
    for (var b = 0u; b < 5u; b++) { (*z0)[b] = o[b].x; (*z1)[b] = o[b].y; }
}

// The predicted (ŷ0(t+τ̂) − q*(t_k), ŷ1(t+τ̂)) over τ̂ = D Ts with ÿ = v + ρ̂0 (ρ̂0 frozen),
// from the window sums s1 = Σ_j (v[k−D+j] − v_hold) and sw = Σ_j (v[k−D+j] − v_hold)(D − j − ½):
// Σ_j a[j] over a[j] = (v[k−D+j] − v_hold) + (ρ̂0 + v_hold), both parts small (ρ̂0 ≈ −v_hold
// on a held arm), so nothing of size D·|v_hold| ≈ 5e3 cancels.
fn predict(y0: vec2<f32>, y1: vec2<f32>, rho: vec2<f32>, s1: vec2<f32>, sw: vec2<f32>) -> array<vec2<f32>, 2> {
    let df = f32(c.d);
    let net = rho + c.v_hold;
    let a1 = s1 + net * df;
    let aw = sw + net * (df * df * 0.5);
    let y1p = y1 + a1 * c.ts;
    let y0p = y0 + y1 * c.tau_hat + aw * (c.ts * c.ts);
    return array<vec2<f32>, 2>(y0p, y1p);
}

// The control law at sample k on the predicted errors: ADRC subtracts ρ̂0, the PID its
// integral (advanced from k = 1 on). Returns v[k]. A new law is a new branch here.
fn control(k: u32, ep0: vec2<f32>, ep1: vec2<f32>, rho: vec2<f32>, integ: ptr<function, vec2<f32>>) -> vec2<f32> {
    let rb = (k + c.d) * 4u;
    var v = ref_s[rb + 3u] - c.kp * ep0 - c.kd * ep1;
    if (c.law == LAW_PID) {
        if (k > 0u) { *integ = *integ + ep0 * c.ts; }
        v = v - c.ki * *integ;
    } else {
        v = v - rho;
    }
    return v;
}

// Controller::command: u = M̂(q̂) v with q̂2 = q*_2(t_k) + (ŷ0 − q*)_2, or the constant gain.
fn command(k: u32, y0: vec2<f32>, v: vec2<f32>) -> vec2<f32> {
    if (c.const_gain != 0u) {
        return c.nom.diag * v;
    }
    let cc = sin_cos(ref_s[k * 4u].y + (ref_s[k * 4u + 1u].y + y0.y)).y;
    let m11 = c.nom.a1 + 2.0 * c.nom.a2 * cc + c.nom.jm;
    let m12 = c.nom.a3 + c.nom.a2 * cc;
    let m22 = c.nom.a3 + c.nom.jm;
    return vec2<f32>(m11 * v.x + m12 * v.y, m12 * v.x + m22 * v.y);
}

// ---- model/metrics.rs -------------------------------------------------------------------

// Acc::command: peak commanded torque and saturated samples.
fn acc_command(s: ptr<function, GpuState>, u: vec2<f32>) {
    let au = abs(u);
    (*s).u_peak = max((*s).u_peak, au);
    if (au.x >= c.umax.x || au.y >= c.umax.y) { (*s).sat += 1u; }
    (*s).samples += 1u;
}

// Acc::ise_step: trapezoid of e² over one step, Kahan-compensated.
fn acc_ise_step(s: ptr<function, GpuState>, e2: vec2<f32>) {
    let term = ((*s).e2_prev + e2) * (0.5 * P.h);
    let yk = term - (*s).ise_c;
    let t = (*s).ise + yk;
    (*s).ise_c = (t - (*s).ise) - yk;
    (*s).ise = t;
    (*s).e2_prev = e2;
}

// Acc::window at plant-grid point np: |e_i|, ‖e‖², and the end-effector error
// FK_true(q*+δ) − FK_nom(q*) = Σ l_i (Δcos, Δsin)_i + Σ (l_i − l̂_i)(cos, sin)(q*_i).
fn acc_window(s: ptr<function, GpuState>, np: u32, e: vec2<f32>, en2: f32) {
    let tw = ref_w[np];
    let r1 = tw.xy;
    let r12 = tw.zw;
    let d = arm.l1 * dcs(r1, e.x) + arm.l2 * dcs(r12, e.x + e.y)
        + c.dl.x * vec2<f32>(r1.y, r1.x) + c.dl.y * vec2<f32>(r12.y, r12.x);
    (*s).ub_j = max((*s).ub_j, abs(e));
    (*s).ub2 = max((*s).ub2, en2);
    (*s).ee2 = max((*s).ee2, dot(d, d));
}

// ---- model/sim.rs -----------------------------------------------------------------------

// Instance::measure without noise: the encoder's quantization of q*(t_k) + δ, as a
// deviation from q*(t_k) again.
fn measure(k: u32, delta: vec2<f32>) -> vec2<f32> {
    var y = delta;
    if (c.quantum > 0.0) {
        let qhi = ref_s[k * 4u];
        let qlo = ref_s[k * 4u + 1u];
        let ya = round((qhi + (qlo + y)) / c.quantum) * c.quantum;
        y = (ya - qhi) - qlo;
    }
    return y;
}

// v[m] from the v history (slot m mod L; mirrored twice on the CPU, a modulo here).
fn v_hist(m_plus: u32, L: u32) -> vec2<f32> {
    return vbuf[(m_plus % L) * nn + ii];
}

// Instance::applied: the command of sample k − back as it reaches the joints (the held
// torque before t = 0); `slot` is where it sits in the ring, (k − back) mod lu.
fn applied(k: u32, back: u32, slot: u32) -> vec2<f32> {
    if (k < back) { return c.ud_hold; }
    return ubuf[slot * nn + ii];
}

// The window sums formed afresh from the history v[k−D] … v[k−1].
fn window_sums(k: u32, L: u32) -> array<vec2<f32>, 2> {
    let df = f32(c.d);
    var s1 = vec2<f32>(0.0);
    var sw = vec2<f32>(0.0);
    for (var j = 0u; j < c.d; j++) {
        let aj = v_hist(k - c.d + j + 4096u * L, L) - c.v_hold;
        s1 += aj;
        sw += aj * (df - f32(j) - 0.5);
    }
    return array<vec2<f32>, 2>(s1, sw);
}

// Slides the window to v[k+1−D] … v[k]: v[k−D] (vout) leaves, v[k] enters, and each
// remaining term's weight grows by one. Kahan-compensated, so the running sums keep about
// the accuracy of a direct sum (s1 ≈ D·|v − v_hold|, sw ≈ D²/2 times that).
fn slide_window(w: ptr<function, array<vec2<f32>, 4>>, vout: vec2<f32>, v: vec2<f32>) {
    let df = f32(c.d);
    let xo = vout - c.v_hold;
    let xi = v - c.v_hold;
    let s1 = (*w)[0];
    let sw = (*w)[1];
    let c1 = (*w)[2];
    let cw = (*w)[3];
    let yw = ((s1 - xo * (df + 0.5)) + xi * 0.5) - cw;
    let tw = sw + yw;
    let ys = (xi - xo) - c1;
    let ts1 = s1 + ys;
    *w = array<vec2<f32>, 4>(ts1, tw, (ts1 - s1) - ys, (tw - sw) - yw);
}

// The downsampled trace of the first instances (the twin's TraceRow at sample k).
fn write_trace(k: u32, x: array<f32, 8>, y0: vec2<f32>, rho: vec2<f32>, v: vec2<f32>, u: vec2<f32>, udt: vec2<f32>) {
    let row = (ii * P.trace_rows + k / P.trace_every) * TRACE_COLS;
    let qr = ref_q[k * P.r].xy;
    trace[row] = f32(k) * c.ts;
    trace[row + 1u] = qr.x + x[0];
    trace[row + 2u] = qr.y + x[1];
    trace[row + 3u] = qr.x;
    trace[row + 4u] = qr.y;
    trace[row + 5u] = qr.x + y0.x;
    trace[row + 6u] = qr.y + y0.y;
    trace[row + 7u] = rho.x;
    trace[row + 8u] = rho.y;
    trace[row + 9u] = v.x;
    trace[row + 10u] = v.y;
    trace[row + 11u] = u.x;
    trace[row + 12u] = u.y;
    trace[row + 13u] = udt.x;
    trace[row + 14u] = udt.y;
    trace[row + 15u] = 1.0;
}

// Instance::sample then Instance::advance over each plant step, for samples k0 .. k1.
// Invocations per workgroup: the host's WORKGROUP_SIZE unless the pipeline overrides it
// (MC_STUDY_WORKGROUP, for measuring other sizes on a device without rebuilding).
override WG: u32 = WORKGROUP_SIZE;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= P.n_inst) { return; }
    ii = i;
    nn = P.n_inst;
    c = inst[i];
    arm = c.arm;
    var s: GpuState;
    if (P.k0 == 0u) {
        // The initial state, as gpu::pack forms it (the host uploads no state): at rest
        // on the offset, w = ψ = −q̇*(0); the observer on the first measurement.
        let qd0 = ref_q[0].zw;
        s.x = array<f32, 8>(c.off.x, c.off.y, -qd0.x, -qd0.y, c.off.x, c.off.y, -qd0.x, -qd0.y);
        s.y_prev = c.y0d;
        s.z0[0] = c.y0d.x;
        s.z1[0] = c.y0d.y;
        s.integ = c.integ0;
        s.z0[2] = c.rho00.x;
        s.z1[2] = c.rho00.y;
        s.e2_prev = c.e2_0;
    } else {
        s = st[i];
    }
    if (s.diverged_at != 0u) { return; }
    var x = s.x;
    var z0 = s.z0;
    var z1 = s.z1;
    var integ = s.integ;
    let L = c.d + 1u;
    let lu = c.dq + 2u;
    // The predictor's window sums (s1, sw) and their Kahan compensations (c1, cw): formed
    // from the history at every sample k ≡ 0 (mod P.resum), carried from sample to sample
    // in between (one history read per sample instead of D, so on a data-centre GPU the
    // kernel stays bound by arithmetic), and kept in the state across dispatches, so where
    // a dispatch begins changes nothing.
    var w = array<vec2<f32>, 4>(
        vec2<f32>(s.win[0], s.win[1]), vec2<f32>(s.win[2], s.win[3]),
        vec2<f32>(s.win[4], s.win[5]), vec2<f32>(s.win[6], s.win[7]));
    // The v history before sample 0 is v_hold: filled here, not uploaded.
    if (P.k0 == 0u) {
        for (var slot = 0u; slot < L; slot++) { vbuf[slot * nn + i] = c.v_hold; }
    }
    var va = c.v_hold;         // v[k−1−D], the v the observer believes was applied
    if (P.k0 > 0u) { va = v_hist(P.k0 - 1u - c.d + 4096u * L, L); }
    // Ring positions as counters, wrapped by compare (no modulo per sample): vs = k mod L
    // (v[k] goes there; v[k−D] is at vs + 1), us = k mod lu (u[k]; the commands of
    // samples k − dq − 1 and k − dq at us + 1 and us + 2), rs = k mod P.resum.
    var vs = P.k0 % L;
    var us = P.k0 % lu;
    var rs = P.k0 % P.resum;
    for (var k = P.k0; k < P.k1; k++) {
        if (rs == 0u) {
            let f = window_sums(k, L);
            w = array<vec2<f32>, 4>(f[0], f[1], vec2<f32>(0.0), vec2<f32>(0.0));
        }
        // Instance::sample at k: the measurement as a deviation from q*(t_k).
        var y = measure(k, vec2<f32>(x[0], x[1]));
        if (k == 0u) { y = s.y_prev; }
        // Controller::step: the observer with y[k−1], then predictor and law.
        if (k > 0u) { observe_joint(&z0, &z1, s.y_prev, va, k); }
        let y0 = vec2<f32>(z0[0], z1[0]);
        let y1 = vec2<f32>(z0[1], z1[1]);
        var rho = vec2<f32>(z0[2], z1[2]);
        if (c.law == LAW_PID) { rho = vec2<f32>(0.0); }
        let pr = predict(y0, y1, rho, w[0], w[1]);
        let ep0 = pr[0] - ref_diff(k + c.d, k);
        let ep1 = pr[1] - ref_s[(k + c.d) * 4u + 2u];
        let v = control(k, ep0, ep1, rho, &integ);
        let vnext = select(vs + 1u, 0u, vs + 1u == L);
        if (c.d > 0u) {
            let vout = vbuf[vnext * nn + i];
            slide_window(&w, vout, v);
            va = vout;
        } else {
            va = v;
        }
        vbuf[vs * nn + i] = v;
        let u = command(k, y0, v);
        s.y_prev = y;
        acc_command(&s, u);
        // The delay line: this interval's two torques (Instance::sample's ua, ub).
        ubuf[us * nn + i] = c.ka * clamp(u, -c.umax, c.umax);
        let u1 = select(us + 1u, us + 1u - lu, us + 1u >= lu);
        let u2 = select(us + 2u, us + 2u - lu, us + 2u >= lu);
        let ua = applied(k, c.dq + 1u, u1);
        let ub = applied(k, c.dq, u2);
        if (i < P.trace_n && (k % P.trace_every) == 0u) {
            var udt = ub;
            if (c.dr > 0u) { udt = ua; }
            write_trace(k, x, y0, rho, v, u, udt);
        }
        for (var st_i = 0u; st_i < P.r; st_i++) {
            var ud = ub;
            if (st_i < c.dr) { ud = ua; }
            let np = k * P.r + st_i + 1u;
            x = rk4(x, ref_q[np - 1u], ref_dq[np - 1u], ud, P.h);
            // Instance::advance: divergence, ISE, window maxima.
            let e = vec2<f32>(x[0], x[1]);
            let e2 = e * e;
            let en2 = e2.x + e2.y;
            if (!(en2 <= P.e_fail2)) {
                s.diverged_at = np;
                s.x = x; s.z0 = z0; s.z1 = z1; s.integ = integ;
                st[i] = s;
                return;
            }
            acc_ise_step(&s, e2);
            if (np >= P.n_window) { acc_window(&s, np, e, en2); }
        }
        vs = vnext;
        us = select(us + 1u, 0u, us + 1u == lu);
        rs = select(rs + 1u, 0u, rs + 1u == P.resum);
    }
    s.x = x; s.z0 = z0; s.z1 = z1; s.integ = integ;
    s.win = array<f32, 8>(w[0].x, w[0].y, w[1].x, w[1].y, w[2].x, w[2].y, w[3].x, w[3].y);
    st[i] = s;
}
