// One instance of shared/model.md per invocation, float32: plant (both transmissions),
// delay line, RK4, the three controllers, and the metrics, over a chunk of samples.
// Rust twin: src/model/sim.rs (Instance), src/model/arm.rs (Arm::deriv8),
// src/model/controller.rs (Controller::step), src/model/metrics.rs (Acc).
// Intentional differences from the twin, all for float32 precision:
// - the plant's state is integrated as deviations from the reference: δ = q − q*(t_n),
//   w = q̇ − q̇*(t_n), φ = θm − q*(t_n), ψ = θ̇m − q̇*(t_n). The RK4 update is the twin's,
//   rearranged: δ_{n+1} = δ_n + (h/6 Σ k_q − Δq*_n), w_{n+1} = w_n + (h/6 Σ k_q̇ − Δq̇*_n),
//   with the reference increments computed in float64 on the host, so no absolute angle
//   (ulp 1.2e-7 rad) or velocity is ever accumulated; absolute values q*_n + δ,
//   q̇*_n + w appear only inside the derivative. The tracking error is δ itself, and the
//   end-effector error comes from difference formulas.
// - the observer runs in innovation (delta) form (see the observer update below), and the
//   controller's angles are deviations from the reference as well: the measurement is
//   y − q*(t_k) (δ itself without quantization), the observer holds ŷ0 − q*(t_k), and the
//   predictor compares with q*(t_k + τ̂) − q*(t_k). The per-sample reference comes as a
//   float32 head and tail (hi + lo), so those differences of reference angles are exact
//   to the rounding of the small difference; no absolute angle enters the control law.
// - sin/cos at every stage from our own polynomial (no angle addition).
// - no encoder noise (the host refuses studies that need it).

// Keep in sync with `GpuParams` in src/engine/layout.rs (64 bytes).
struct Params {
    n_inst: u32,
    k0: u32,            // first sample of this chunk
    k1: u32,            // one past its last sample
    r: u32,             // plant steps per sample
    n_window: u32,
    hist: u32,          // v-history slots per instance (2 * (Dmax + 1))
    uhist: u32,         // command-history slots per instance (dqmax + 2)
    backlash: u32,
    h: f32,
    e_fail2: f32,
    trace_n: u32,       // the first trace_n instances write a trace
    trace_every: u32,   // one trace row every this many samples
    trace_rows: u32,    // rows per traced instance
    resum: u32,         // the window sums are re-formed at every sample k ≡ 0 (mod resum)
    _p1: u32,
    _p2: u32,
}

// Keep in sync with `GpuInstance` in src/engine/layout.rs (360 bytes).
struct Inst {
    arm: array<f32, 20>,     // a1 a2 a3 g1 g2 b1 b2 fc1 fc2 inv_vs jm inv_jm bm ks cs alpha1 alpha2 l1 l2 -
    nom: array<f32, 6>,      // nominal a1 a2 a3 jm, constant-gain diag (m11, m22)
    umax: vec2<f32>,
    ka: vec2<f32>,
    kp: vec2<f32>,
    kd: vec2<f32>,
    ki: vec2<f32>,
    q0: vec2<f32>,
    ud_hold: vec2<f32>,
    v_hold: vec2<f32>,
    ts: f32,
    tau_hat: f32,
    quantum: f32,            // 0: no quantization
    dq: u32,
    dr: u32,
    d: u32,
    pid: u32,
    n_obs: u32,
    const_gain: u32,
    _pad0: u32,
    phi: array<f32, 25>,
    gv: array<f32, 5>,
    gy: array<f32, 5>,
    _pad1: f32,
    dl: vec2<f32>,           // true minus nominal link lengths
}

// Keep in sync with `GpuState` in src/engine/layout.rs (192 bytes).
struct St {
    x: array<f32, 8>,
    z0: array<f32, 5>,
    z1: array<f32, 5>,
    y_prev: vec2<f32>,
    integ: vec2<f32>,
    ise: vec2<f32>,
    ise_c: vec2<f32>,
    e2_prev: vec2<f32>,
    ub_j: vec2<f32>,
    u_peak: vec2<f32>,
    ub2: f32,
    ee2: f32,
    sat: u32,
    samples: u32,
    diverged_at: u32,        // plant step of divergence, 0: none
    win: array<f32, 8>,      // the predictor's window sums s1, sw and compensations c1, cw
    _pad: array<u32, 3>,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> inst: array<Inst>;
@group(0) @binding(2) var<storage, read_write> st: array<St>;
@group(0) @binding(3) var<storage, read_write> vbuf: array<vec2<f32>>;   // slot-major: [slot * n + i]
@group(0) @binding(4) var<storage, read_write> ubuf: array<vec2<f32>>;   // slot-major
@group(0) @binding(5) var<storage, read> ref_q: array<vec4<f32>>;        // (q*, q̇*) on the plant grid
@group(0) @binding(6) var<storage, read> ref_s: array<vec2<f32>>;        // (q*_hi, q*_lo, q̇*, q̈*) per sample, 4 entries each
@group(0) @binding(7) var<storage, read> ref_dq: array<vec4<f32>>;       // (q*, q̇*)_{n+1} − (q*, q̇*)_n, float64-differenced
@group(0) @binding(8) var<storage, read_write> trace: array<f32>;        // 16 per row, see TRACE_COLS

var<private> A: array<f32, 20>;

// q*(t_b) − q*(t_a) on the sample grid from the head/tail split.
fn ref_diff(b: u32, a: u32) -> vec2<f32> {
    return (ref_s[b * 4u] - ref_s[a * 4u]) + (ref_s[b * 4u + 1u] - ref_s[a * 4u + 1u]);
}

// sin and cos, written out rather than taken from the driver: Vulkan lets sin/cos be off by
// 2^-11 in absolute terms, and real drivers use fast approximations. Cody–Waite reduction
// by π/2 (three-part constant) and Cephes' sinf/cosf polynomials on |r| ≤ π/4: ~1 ulp.
fn sincos(x: f32) -> vec2<f32> {
    let j = round(x * 0.63661977236758134);
    let r = ((x - j * 1.5703125) - j * 4.837512969970703125e-4) - j * 7.54978995489188216e-8;
    let z = r * r;
    let s = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * -1.9515295891e-4));
    let c = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5));
    switch (i32(j) & 3) {
        case 0: { return vec2<f32>(s, c); }
        case 1: { return vec2<f32>(c, -s); }
        case 2: { return vec2<f32>(-s, -c); }
        default: { return vec2<f32>(-c, s); }
    }
}

// e^y for y in [-80, 0]: 2^k e^r, |r| <= ln2/2, Taylor to r^6; 2^k built from its bits
// (the driver's exp2 need not be exact even for integers).
fn exp_neg(y: f32) -> f32 {
    let k = round(y * 1.4426950408889634);
    let r = (y - k * 0.693145751953125) - k * 1.428606765330187e-6;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.6666667e-1 + r * (4.1666668e-2 + r * (8.333334e-3 + r * 1.3888889e-3)))));
    return p * bitcast<f32>(u32(i32(k) + 127) << 23u);
}

// tanh as the CPU twin forms it (model/fastmath.rs): (1 - e)/(1 + e), e = e^{-2|x|}.
fn tanh_m(x: f32) -> f32 {
    let e = exp_neg(-2.0 * min(abs(x), 40.0));
    let t = (1.0 - e) / (1.0 + e);
    return select(t, -t, x < 0.0);
}

fn spring(delta: f32, ddelta: f32, alpha: f32) -> f32 {
    let dz = delta - clamp(delta, -alpha, alpha);
    var damp = 0.0;
    if (abs(delta) > alpha) { damp = A[14] * ddelta; }
    return A[13] * dz + damp;
}

// Arm::deriv8, on x = (δ1, δ2, w1, w2, φ1, φ2, ψ1, ψ2) with q = qref + δ,
// q̇ = qdref + w, θ̇m = qdref + ψ; returns the absolute derivative (q̇, q̈, θ̇m, θ̈m).
fn deriv(x: array<f32, 8>, qref: vec2<f32>, qdref: vec2<f32>, ud: vec2<f32>) -> array<f32, 8> {
    let t1 = sincos(qref.x + x[0]);
    let t2 = sincos(qref.y + x[1]);
    let s1 = t1.x; let c1 = t1.y;
    let s2 = t2.x; let c2 = t2.y;
    let c12 = c1 * c2 - s1 * s2;
    let qd1 = qdref.x + x[2]; let qd2 = qdref.y + x[3];
    let thd1 = qdref.x + x[6]; let thd2 = qdref.y + x[7];
    let hh = A[1] * s2;
    let cor1 = -hh * qd2 * (2.0 * qd1 + qd2);
    let cor2 = hh * qd1 * qd1;
    let g1 = A[3] * c1 + A[4] * c12;
    let g2 = A[4] * c12;
    let f1 = A[5] * qd1 + A[7] * tanh_m(qd1 * A[9]);
    let f2 = A[6] * qd2 + A[8] * tanh_m(qd2 * A[9]);
    let bias1 = cor1 + g1 + f1;
    let bias2 = cor2 + g2 + f2;
    var extra = A[10];
    if (P.backlash != 0u) { extra = 0.0; }
    let m11 = A[0] + 2.0 * A[1] * c2 + extra;
    let m12 = A[2] + A[1] * c2;
    let m22 = A[2] + extra;
    let inv_det = 1.0 / (m11 * m22 - m12 * m12);
    var o: array<f32, 8>;
    o[0] = qd1; o[1] = qd2;
    if (P.backlash != 0u) {
        // Δ = θm − q = φ − δ and Δ̇ = ψ − w: differences of small numbers, exact-ish.
        let ts1 = spring(x[4] - x[0], x[6] - x[2], A[15]);
        let ts2 = spring(x[5] - x[1], x[7] - x[3], A[16]);
        let r1 = ts1 - bias1; let r2 = ts2 - bias2;
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = thd1; o[5] = thd2;
        o[6] = (ud.x - ts1 - thd1 * A[12]) * A[11];
        o[7] = (ud.y - ts2 - thd2 * A[12]) * A[11];
    } else {
        let r1 = ud.x - bias1 - qd1 * A[12];
        let r2 = ud.y - bias2 - qd2 * A[12];
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = 0.0; o[5] = 0.0; o[6] = 0.0; o[7] = 0.0;
    }
    return o;
}

fn axpy(x: array<f32, 8>, k: array<f32, 8>, a: f32) -> array<f32, 8> {
    var o: array<f32, 8>;
    for (var j = 0u; j < 8u; j++) { o[j] = x[j] + k[j] * a; }
    return o;
}

// Stages are deviations from q*(t_n) throughout; the update subtracts Δq*_n from the
// angle increments before adding them to the (small) deviations.
fn rk4(x: array<f32, 8>, r: vec4<f32>, dr: vec4<f32>, ud: vec2<f32>, h: f32) -> array<f32, 8> {
    let qref = r.xy;
    let qdref = r.zw;
    let k1 = deriv(x, qref, qdref, ud);
    let k2 = deriv(axpy(x, k1, 0.5 * h), qref, qdref, ud);
    let k3 = deriv(axpy(x, k2, 0.5 * h), qref, qdref, ud);
    let k4 = deriv(axpy(x, k3, h), qref, qdref, ud);
    var o: array<f32, 8>;
    let sixth = h / 6.0;
    // Reference increment subtracted from each component: Δq* from the angles, Δq̇*
    // from the velocities (motor side alike).
    let sub = array<f32, 8>(dr.x, dr.y, dr.z, dr.w, dr.x, dr.y, dr.z, dr.w);
    for (var j = 0u; j < 8u; j++) {
        let inc = (k1[j] + (k2[j] + k3[j]) * 2.0 + k4[j]) * sixth - sub[j];
        o[j] = x[j] + inc;
    }
    return o;
}

// cos(a + d) − cos(a) and sin(a + d) − sin(a), without cancellation.
fn dcs(a: f32, d: f32) -> vec2<f32> {
    let m = sincos(a + 0.5 * d);
    let h = sincos(0.5 * d).x;
    return vec2<f32>(-2.0 * m.x * h, 2.0 * m.y * h);
}

fn sat(u: vec2<f32>, umax: vec2<f32>, ka: vec2<f32>) -> vec2<f32> {
    return ka * clamp(u, -umax, umax);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= P.n_inst) { return; }
    let n = P.n_inst;
    let c = inst[i];
    A = c.arm;
    var s = st[i];
    if (s.diverged_at != 0u) { return; }
    var x = s.x;
    var z0 = s.z0;
    var z1 = s.z1;
    let L = c.d + 1u;
    let lu = c.dq + 2u;
    // The predictor's sums over the window v[k−D] … v[k−1], of v − v_hold (smaller than v,
    // so less rounding): formed from the history at every sample k ≡ 0 (mod P.resum), and
    // carried from sample to sample in between (one history read per sample instead of D,
    // so on a data-centre GPU the kernel stays bound by arithmetic). Re-forming them bounds
    // the running sums' drift to P.resum samples; they travel in the state across
    // dispatches, so where a dispatch begins changes nothing.
    let vh = c.v_hold;
    var s1 = vec2<f32>(s.win[0], s.win[1]);   // Σ_j (v[k−D+j] − v_hold)
    var sw = vec2<f32>(s.win[2], s.win[3]);   // Σ_j (v[k−D+j] − v_hold)(D − j − ½)
    var c1 = vec2<f32>(s.win[4], s.win[5]);   // their Kahan compensations
    var cw = vec2<f32>(s.win[6], s.win[7]);
    let df = f32(c.d);
    var va = vh;               // v[k−1−D], the v the observer believes was applied
    if (P.k0 > 0u) { va = vbuf[((P.k0 - 1u - c.d + 4096u * L) % L) * n + i]; }
    for (var k = P.k0; k < P.k1; k++) {
        if (k % P.resum == 0u) {
            s1 = vec2<f32>(0.0); sw = vec2<f32>(0.0); c1 = vec2<f32>(0.0); cw = vec2<f32>(0.0);
            for (var j = 0u; j < c.d; j++) {
                let aj = vbuf[((k - c.d + j + 4096u * L) % L) * n + i] - vh;
                s1 += aj;
                sw += aj * (df - f32(j) - 0.5);
            }
        }
        // Controller::step at sample k (Instance::sample).
        // The measurement as a deviation from q*(t_k).
        var y = vec2<f32>(x[0], x[1]);
        if (c.quantum > 0.0) {
            let qhi = ref_s[k * 4u];
            let qlo = ref_s[k * 4u + 1u];
            let ya = round((qhi + (qlo + y)) / c.quantum) * c.quantum;
            y = (ya - qhi) - qlo;
        }
        if (k == 0u) { y = s.y_prev; }
        // v history: slot of v[m] is m mod L (mirrored twice on the CPU; here modulo).
        if (k > 0u) {
            let yp = s.y_prev;
            var o0: array<f32, 5>;
            var o1: array<f32, 5>;
            // Innovation (delta) form of z = Φ z + Γv v + Γy y (host: phi = Φ − I + Γy e1ᵀ):
            // z += phi z + Γv v + Γy (y − ŷ0). Same map; but no product of the large gains
            // with a whole angle, and the entries near identity are stored as increments.
            let inn0 = yp.x - z0[0];
            let inn1 = yp.y - z1[0];
            for (var a = 0u; a < c.n_obs; a++) {
                var acc0 = c.gv[a] * va.x + c.gy[a] * inn0;
                var acc1 = c.gv[a] * va.y + c.gy[a] * inn1;
                for (var b = 0u; b < c.n_obs; b++) {
                    acc0 += c.phi[a * 5u + b] * z0[b];
                    acc1 += c.phi[a * 5u + b] * z1[b];
                }
                o0[a] = z0[a] + acc0; o1[a] = z1[a] + acc1;
            }
            // ŷ0 − q* moves to the new reference point (Φ − I + Γy e1ᵀ has a zero first
            // column, so the shift commutes with the update).
            let dq = ref_diff(k, k - 1u);
            o0[0] = o0[0] - dq.x; o1[0] = o1[0] - dq.y;
            z0 = o0; z1 = o1;
        }
        let y0 = vec2<f32>(z0[0], z1[0]);
        let y1 = vec2<f32>(z0[1], z1[1]);
        var rho = vec2<f32>(z0[2], z1[2]);
        if (c.pid != 0u) { rho = vec2<f32>(0.0); }
        // Σ_j a[j] over a[j] = v[k−D+j] + ρ̂0 = (v[k−D+j] − v_hold) + (ρ̂0 + v_hold): both
        // parts small (ρ̂0 ≈ −v_hold on a held arm), so nothing of size D·|v_hold| ≈ 5e3
        // cancels.
        let net = rho + vh;
        let a1 = s1 + net * df;
        let aw = sw + net * (df * df * 0.5);
        let y1p = y1 + a1 * c.ts;
        let y0p = y0 + y1 * c.tau_hat + aw * (c.ts * c.ts);
        let rb = (k + c.d) * 4u;
        let ep0 = y0p - ref_diff(k + c.d, k);
        let ep1 = y1p - ref_s[rb + 2u];
        var v = ref_s[rb + 3u] - c.kp * ep0 - c.kd * ep1;
        if (c.pid != 0u) {
            if (k > 0u) { s.integ = s.integ + ep0 * c.ts; }
            v = v - c.ki * s.integ;
        } else {
            v = v - rho;
        }
        // Slide the window to v[k+1−D] … v[k]: v[k−D] leaves (it is also the next
        // sample's v_applied), v[k] enters; each remaining term's weight grows by one.
        if (c.d > 0u) {
            let vout = vbuf[((k - c.d + 4096u * L) % L) * n + i];
            let xo = vout - vh;
            let xi = v - vh;
            // Kahan-compensated, so the running sums keep about the accuracy of a direct
            // sum (s1 ≈ D·|v − v_hold|, sw ≈ D²/2 times that).
            let yw = ((s1 - xo * (df + 0.5)) + xi * 0.5) - cw;
            let tw = sw + yw;
            cw = (tw - sw) - yw;
            sw = tw;
            let ys = (xi - xo) - c1;
            let ts1 = s1 + ys;
            c1 = (ts1 - s1) - ys;
            s1 = ts1;
            va = vout;
        } else {
            va = v;
        }
        vbuf[(k % L) * n + i] = v;
        var u: vec2<f32>;
        if (c.const_gain != 0u) {
            u = vec2<f32>(c.nom[4], c.nom[5]) * v;
        } else {
            let cc = sincos(ref_s[k * 4u].y + (ref_s[k * 4u + 1u].y + y0.y)).y;
            let m11 = c.nom[0] + 2.0 * c.nom[1] * cc + c.nom[3];
            let m12 = c.nom[2] + c.nom[1] * cc;
            let m22 = c.nom[2] + c.nom[3];
            u = vec2<f32>(m11 * v.x + m12 * v.y, m12 * v.x + m22 * v.y);
        }
        s.y_prev = y;
        // Acc::command
        let au = abs(u);
        s.u_peak = max(s.u_peak, au);
        if (au.x >= c.umax.x || au.y >= c.umax.y) { s.sat += 1u; }
        s.samples += 1u;
        ubuf[(k % lu) * n + i] = sat(u, c.umax, c.ka);
        var ua = c.ud_hold;
        var ub = c.ud_hold;
        if (k >= c.dq + 1u) { ua = ubuf[((k - c.dq - 1u) % lu) * n + i]; }
        if (k >= c.dq) { ub = ubuf[((k - c.dq) % lu) * n + i]; }
        // The downsampled trace of the first instances (the twin's TraceRow at sample k).
        if (i < P.trace_n && (k % P.trace_every) == 0u) {
            let row = (i * P.trace_rows + k / P.trace_every) * 16u;
            let qr = ref_q[k * P.r].xy;
            var udt = ub;
            if (c.dr > 0u) { udt = ua; }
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
        for (var st_i = 0u; st_i < P.r; st_i++) {
            var ud = ub;
            if (st_i < c.dr) { ud = ua; }
            let np = k * P.r + st_i + 1u;
            x = rk4(x, ref_q[np - 1u], ref_dq[np - 1u], ud, P.h);
            let rq = ref_q[np];
            let e = vec2<f32>(x[0], x[1]);
            let e2 = e * e;
            let en2 = e2.x + e2.y;
            if (!(en2 <= P.e_fail2)) {
                s.diverged_at = np;
                s.x = x; s.z0 = z0; s.z1 = z1;
                st[i] = s;
                return;
            }
            // Acc::ise_step (Kahan)
            let term = (s.e2_prev + e2) * (0.5 * P.h);
            let yk = term - s.ise_c;
            let t = s.ise + yk;
            s.ise_c = (t - s.ise) - yk;
            s.ise = t;
            s.e2_prev = e2;
            if (np >= P.n_window) {
                // FK_true(q*+δ) − FK_nom(q*) = Σ l_i (Δcos, Δsin)_i + Σ (l_i − l̂_i)(cos, sin)(q*_i)
                let a12 = rq.x + rq.y;
                let r1 = sincos(rq.x);
                let r12 = sincos(a12);
                let d = A[17] * dcs(rq.x, e.x) + A[18] * dcs(a12, e.x + e.y)
                    + c.dl.x * vec2<f32>(r1.y, r1.x) + c.dl.y * vec2<f32>(r12.y, r12.x);
                s.ub_j = max(s.ub_j, abs(e));
                s.ub2 = max(s.ub2, en2);
                s.ee2 = max(s.ee2, dot(d, d));
            }
        }
    }
    s.x = x; s.z0 = z0; s.z1 = z1;
    s.win = array<f32, 8>(s1.x, s1.y, sw.x, sw.y, c1.x, c1.y, cw.x, cw.y);
    st[i] = s;
}
