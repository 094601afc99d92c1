// One instance of shared/model.md per invocation, float32: plant (both transmissions),
// delay line, RK4, the three controllers, and the metrics, over a chunk of samples.
// Rust twin: src/model/sim.rs (Instance), src/model/arm.rs (Arm::deriv8),
// src/model/controller.rs (Controller::step), src/model/metrics.rs (Acc).
// Intentional differences from the twin: float32; sin/cos/tanh from WGSL (no angle
// addition); no encoder noise (the host refuses studies that need it).

// Keep in sync with `GpuParams` in src/engine/layout.rs (48 bytes).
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
    _p0: u32,
    _p1: u32,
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
    _pad1: array<f32, 3>,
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
    _pad: array<u32, 11>,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> inst: array<Inst>;
@group(0) @binding(2) var<storage, read_write> st: array<St>;
@group(0) @binding(3) var<storage, read_write> vbuf: array<vec2<f32>>;   // slot-major: [slot * n + i]
@group(0) @binding(4) var<storage, read_write> ubuf: array<vec2<f32>>;   // slot-major
@group(0) @binding(5) var<storage, read> ref_q: array<vec4<f32>>;        // (q*, p*) on the plant grid
@group(0) @binding(6) var<storage, read> ref_s: array<vec2<f32>>;        // (q*, q̇*, q̈*) per sample, 3 entries each

var<private> A: array<f32, 20>;

fn spring(delta: f32, ddelta: f32, alpha: f32) -> f32 {
    let dz = delta - clamp(delta, -alpha, alpha);
    var damp = 0.0;
    if (abs(delta) > alpha) { damp = A[14] * ddelta; }
    return A[13] * dz + damp;
}

// Arm::deriv8
fn deriv(x: array<f32, 8>, ud: vec2<f32>) -> array<f32, 8> {
    let s1 = sin(x[0]); let c1 = cos(x[0]);
    let s2 = sin(x[1]); let c2 = cos(x[1]);
    let c12 = c1 * c2 - s1 * s2;
    let qd1 = x[2]; let qd2 = x[3];
    let hh = A[1] * s2;
    let cor1 = -hh * qd2 * (2.0 * qd1 + qd2);
    let cor2 = hh * qd1 * qd1;
    let g1 = A[3] * c1 + A[4] * c12;
    let g2 = A[4] * c12;
    let f1 = A[5] * qd1 + A[7] * tanh(qd1 * A[9]);
    let f2 = A[6] * qd2 + A[8] * tanh(qd2 * A[9]);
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
        let ts1 = spring(x[4] - x[0], x[6] - qd1, A[15]);
        let ts2 = spring(x[5] - x[1], x[7] - qd2, A[16]);
        let r1 = ts1 - bias1; let r2 = ts2 - bias2;
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = x[6]; o[5] = x[7];
        o[6] = (ud.x - ts1 - x[6] * A[12]) * A[11];
        o[7] = (ud.y - ts2 - x[7] * A[12]) * A[11];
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

fn rk4(x: array<f32, 8>, ud: vec2<f32>, h: f32) -> array<f32, 8> {
    let k1 = deriv(x, ud);
    let k2 = deriv(axpy(x, k1, 0.5 * h), ud);
    let k3 = deriv(axpy(x, k2, 0.5 * h), ud);
    let k4 = deriv(axpy(x, k3, h), ud);
    var o: array<f32, 8>;
    let sixth = h / 6.0;
    for (var j = 0u; j < 8u; j++) { o[j] = x[j] + (k1[j] + (k2[j] + k3[j]) * 2.0 + k4[j]) * sixth; }
    return o;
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
    for (var k = P.k0; k < P.k1; k++) {
        // Controller::step at sample k (Instance::sample).
        var y = vec2<f32>(x[0], x[1]);
        if (c.quantum > 0.0) { y = round(y / c.quantum) * c.quantum; }
        if (k == 0u) { y = s.y_prev; }
        // v history: slot of v[m] is m mod L (mirrored twice on the CPU; here modulo).
        if (k > 0u) {
            let va = vbuf[((k - 1u - c.d + 4096u * L) % L) * n + i];
            let yp = s.y_prev;
            var o0: array<f32, 5>;
            var o1: array<f32, 5>;
            for (var a = 0u; a < c.n_obs; a++) {
                var acc0 = c.gv[a] * va.x + c.gy[a] * yp.x;
                var acc1 = c.gv[a] * va.y + c.gy[a] * yp.y;
                for (var b = 0u; b < c.n_obs; b++) {
                    acc0 += c.phi[a * 5u + b] * z0[b];
                    acc1 += c.phi[a * 5u + b] * z1[b];
                }
                o0[a] = acc0; o1[a] = acc1;
            }
            z0 = o0; z1 = o1;
        }
        let y0 = vec2<f32>(z0[0], z1[0]);
        let y1 = vec2<f32>(z0[1], z1[1]);
        var rho = vec2<f32>(z0[2], z1[2]);
        if (c.pid != 0u) { rho = vec2<f32>(0.0); }
        var s1 = vec2<f32>(0.0);
        var sw = vec2<f32>(0.0);
        let df = f32(c.d);
        for (var j = 0u; j < c.d; j++) {
            let vj = vbuf[((k - c.d + j + 4096u * L) % L) * n + i];
            s1 += vj;
            sw += vj * (df - f32(j) - 0.5);
        }
        let y1p = y1 + (s1 + rho * df) * c.ts;
        let y0p = y0 + y1 * c.tau_hat + (sw + rho * (df * df * 0.5)) * (c.ts * c.ts);
        let rb = (k + c.d) * 3u;
        let ep0 = y0p - ref_s[rb];
        let ep1 = y1p - ref_s[rb + 1u];
        var v = ref_s[rb + 2u] - c.kp * ep0 - c.kd * ep1;
        if (c.pid != 0u) {
            if (k > 0u) { s.integ = s.integ + ep0 * c.ts; }
            v = v - c.ki * s.integ;
        } else {
            v = v - rho;
        }
        vbuf[(k % L) * n + i] = v;
        var u: vec2<f32>;
        if (c.const_gain != 0u) {
            u = vec2<f32>(c.nom[4], c.nom[5]) * v;
        } else {
            let cc = cos(y0.y);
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
        for (var st_i = 0u; st_i < P.r; st_i++) {
            var ud = ub;
            if (st_i < c.dr) { ud = ua; }
            x = rk4(x, ud, P.h);
            let np = k * P.r + st_i + 1u;
            let rq = ref_q[np];
            let e = vec2<f32>(x[0], x[1]) - rq.xy;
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
                let q12 = x[0] + x[1];
                let fk = vec2<f32>(A[17] * cos(x[0]) + A[18] * cos(q12), A[17] * sin(x[0]) + A[18] * sin(q12));
                let d = fk - rq.zw;
                s.ub_j = max(s.ub_j, abs(e));
                s.ub2 = max(s.ub2, en2);
                s.ee2 = max(s.ee2, dot(d, d));
            }
        }
    }
    s.x = x; s.z0 = z0; s.z1 = z1;
    st[i] = s;
}
