//! Physics and control checked against independent facts: energy conservation, power
//! balance, kinematics against finite differences, observer polynomial, ZOH against
//! fine integration, and the paper's qualitative claims.

use mc_study::model::observer::{ContinuousObserver, gpi_gains};
use mc_study::model::reference::{RefError, fk};
use mc_study::model::{Arm, ArmParams, ControllerKind, Reference, State, simulate};
use nalgebra::{Complex, DMatrix};

use crate::common::study;

fn frictionless() -> ArmParams {
    ArmParams {
        b: [0.0; 2],
        fc: [0.0; 2],
        bm: 0.0,
        cs: 0.0,
        ..ArmParams::default()
    }
}

fn state(q: [f64; 2], qd: [f64; 2], th: [f64; 2], thd: [f64; 2]) -> State<f64> {
    use glam::DVec2;
    State {
        q: DVec2::from(q),
        qd: DVec2::from(qd),
        th: DVec2::from(th),
        thd: DVec2::from(thd),
    }
}

/// Integrates 2 s unforced with step `h` and returns the largest relative energy change.
fn energy_drift_h<const BL: bool>(p: &ArmParams, x0: State<f64>, h: f64) -> f64 {
    let arm = Arm::<f64>::new(p);
    let e0 = arm.energy::<BL>(&x0);
    let mut x = x0;
    let mut worst: f64 = 0.0;
    for _ in 0..(2.0 / h).round() as usize {
        x = arm.rk4::<BL>(&x, glam::DVec2::ZERO, h);
        worst = worst.max((arm.energy::<BL>(&x) - e0).abs());
    }
    worst / e0.abs()
}

fn energy_drift<const BL: bool>(p: &ArmParams, x0: State<f64>) -> f64 {
    energy_drift_h::<BL>(p, x0, 1e-4)
}

#[test]
fn rigid_arm_conserves_energy_without_gravity_and_with_it() {
    let x0 = state([0.3, 1.0], [1.5, -2.0], [0.3, 1.0], [1.5, -2.0]);
    let mut p = frictionless();
    p.g0 = 0.0;
    let d0 = energy_drift::<false>(&p, x0);
    p.g0 = 9.81;
    let dg = energy_drift::<false>(&p, state([0.3, 1.0], [1.5, -2.0], [0.0; 2], [0.0; 2]));
    // RK4 at h = 1e-4 on motions of ~10 rad/s: local error ~ (ωh)^5, far below 1e-9.
    assert!(d0 < 1e-9, "relative energy drift {d0:e} (g0 = 0)");
    assert!(dg < 1e-9, "relative energy drift {dg:e} (g0 = 9.81)");
}

#[test]
fn backlash_arm_conserves_energy_through_contact() {
    let mut p = frictionless();
    // Without a gap the spring is smooth: RK4's full order.
    let x0 = state([0.3, 1.0], [0.5, -0.5], [0.33, 1.03], [0.0, 0.0]);
    // The stiff spring (sqrt(ks/Jm) ≈ 245 rad/s, ωh ≈ 0.025) dominates the error, which
    // must fall with RK4's fourth order: at least 8× for half the step.
    let smooth = energy_drift::<true>(&p, x0);
    let smooth2 = energy_drift_h::<true>(&p, x0, 5e-5);
    eprintln!("smooth spring energy drift: {smooth:.2e} at h = 1e-4, {smooth2:.2e} at h = 5e-5");
    assert!(
        smooth < 1e-6,
        "relative energy drift {smooth:e} with alpha = 0"
    );
    assert!(
        smooth2 < smooth / 8.0,
        "not fourth order: {smooth:e} -> {smooth2:e}"
    );
    // With a gap the motor sides, wound 0.03 rad ahead, hit and leave the dead zone's
    // kinks many times; each crossing costs RK4 its order, so the drift is larger but
    // must shrink at least linearly with the step (a modelling error would not).
    p.alpha = [0.01, 0.005];
    let d1 = energy_drift_h::<true>(&p, x0, 1e-4);
    let d2 = energy_drift_h::<true>(&p, x0, 5e-5);
    eprintln!("backlash energy drift: {d1:.2e} at h = 1e-4, {d2:.2e} at h = 5e-5");
    assert!(d1 < 1e-4, "relative energy drift {d1:e}");
    assert!(
        d2 < 0.6 * d1,
        "drift {d2:e} at h/2 vs {d1:e} at h: not converging"
    );
}

#[test]
fn power_balance_matches_friction_and_input() {
    // dE/dt along the flow = q̇ᵀ(ud − F(q̇) − bm q̇) for the rigid arm: checks the mass
    // matrix, Coriolis and friction signs against each other by finite differences.
    let p = ArmParams::default();
    let arm = Arm::<f64>::new(&p);
    let x = state([0.4, 0.9], [0.7, -1.1], [0.0; 2], [0.0; 2]);
    let ud = glam::DVec2::new(1.3, -0.4);
    let f = arm.deriv::<false>(&x, ud);
    let eps = 1e-6;
    let de = (arm.energy::<false>(&x.axpy(&f, eps)) - arm.energy::<false>(&x.axpy(&f, -eps)))
        / (2.0 * eps);
    let qd = x.qd;
    let fric = |i: usize| p.b[i] * qd[i] + p.fc[i] * (qd[i] / p.vs).tanh() + p.bm * qd[i];
    let power = qd.x * (ud.x - fric(0)) + qd.y * (ud.y - fric(1));
    assert!(
        (de - power).abs() < 1e-7 * power.abs().max(1.0),
        "dE/dt {de} vs power {power}"
    );
}

fn refs() -> Vec<Reference> {
    vec![
        Reference::Circle {
            center: [0.2, 0.2],
            radius: 0.05,
            omega: std::f64::consts::FRAC_PI_4,
            elbow_up: false,
        },
        Reference::Circle {
            center: [0.15, -0.1],
            radius: 0.08,
            omega: 1.3,
            elbow_up: true,
        },
        Reference::JointSine {
            a: [0.3, 1.2],
            b: [0.2, 0.2],
            omega: [0.785, 1.1],
        },
    ]
}

#[test]
fn inverse_kinematics_round_trip() {
    let l = [0.2, 0.2];
    for r in refs() {
        for i in 0..50 {
            let t = i as f64 * 0.173;
            let pt = r.eval(l, t).unwrap();
            let x = fk(l, pt.q);
            assert!(
                (x[0] - pt.p[0]).abs() < 1e-13 && (x[1] - pt.p[1]).abs() < 1e-13,
                "{r:?} at {t}"
            );
            if let Reference::Circle {
                center,
                radius,
                omega,
                ..
            } = r
            {
                let want = [
                    center[0] + radius * (omega * t).cos(),
                    center[1] + radius * (omega * t).sin(),
                ];
                assert!((x[0] - want[0]).abs() < 1e-13 && (x[1] - want[1]).abs() < 1e-13);
            }
        }
    }
}

#[test]
fn reference_derivatives_match_finite_differences() {
    let l = [0.2, 0.2];
    let e = 1e-5;
    for r in refs() {
        for i in 0..40 {
            let t = 0.05 + i as f64 * 0.2;
            let (a, b, c) = (
                r.eval(l, t - e).unwrap(),
                r.eval(l, t).unwrap(),
                r.eval(l, t + e).unwrap(),
            );
            for j in 0..2 {
                let qd = (c.q[j] - a.q[j]) / (2.0 * e);
                let qdd = (c.qd[j] - a.qd[j]) / (2.0 * e);
                // Central differences: error ~ e² |q'''| ≈ 1e-10, rounding ~ 1e-16/e.
                assert!(
                    (qd - b.qd[j]).abs() < 1e-8,
                    "{r:?} t={t} qd{j}: fd {qd} vs {}",
                    b.qd[j]
                );
                assert!(
                    (qdd - b.qdd[j]).abs() < 1e-8,
                    "{r:?} t={t} qdd{j}: fd {qdd} vs {}",
                    b.qdd[j]
                );
            }
        }
    }
}

#[test]
fn unreachable_and_singular_circles_are_errors_with_time_and_point() {
    let l = [0.2, 0.2];
    let far = Reference::Circle {
        center: [0.35, 0.0],
        radius: 0.1,
        omega: 1.0,
        elbow_up: false,
    };
    match far.eval(l, 0.0) {
        Err(RefError::OutOfReach { t, x, .. }) => assert!(t == 0.0 && (x - 0.45).abs() < 1e-12),
        other => panic!("expected out of reach, got {other:?}"),
    }
    let through_base = Reference::Circle {
        center: [0.05, 0.0],
        radius: 0.05,
        omega: 1.0,
        elbow_up: false,
    };
    let at_base = through_base.eval(l, std::f64::consts::PI);
    assert!(
        matches!(at_base, Err(RefError::Singular { .. })),
        "{at_base:?}"
    );
}

fn poly(s: Complex<f64>, p: f64, z: f64, w: f64) -> Complex<f64> {
    let q = s * s + s * (2.0 * z * w) + w * w;
    q * q * (s + p)
}

#[test]
fn observer_gains_place_the_designed_polynomial() {
    for (p, z, w) in [(5.0, 1.0, 35.0), (5.0, 0.7, 20.0), (12.0, 1.3, 50.0)] {
        let o = ContinuousObserver::gpi(p, z, w);
        let f = o.f.map(|x| Complex::new(x, 0.0));
        for s in [
            Complex::new(0.0, 0.0),
            Complex::new(-3.0, 7.0),
            Complex::new(10.0, -40.0),
            Complex::new(-w, 0.0),
            Complex::new(-p, 1.0),
            Complex::new(0.5, 100.0),
        ] {
            let m = DMatrix::<Complex<f64>>::identity(5, 5) * s - &f;
            let det = m.determinant();
            let want = poly(s, p, z, w);
            // Rounding scales with the terms, not the (possibly zero) sum.
            let a = s.norm();
            let scale = (a * a + 2.0 * z * w * a + w * w).powi(2) * (a + p);
            assert!(
                (det - want).norm() <= 1e-12 * scale,
                "p={p} z={z} w={w} s={s}: det {det} vs {want}"
            );
        }
    }
    // Distinct roots: the eigenvalues themselves.
    let (p, z, w) = (5.0, 0.6, 35.0);
    let o = ContinuousObserver::gpi(p, z, w);
    let ev: Vec<Complex<f64>> = o.f.complex_eigenvalues().iter().copied().collect();
    let wd = w * (1.0 - z * z).sqrt();
    let roots = [
        Complex::new(-p, 0.0),
        Complex::new(-z * w, wd),
        Complex::new(-z * w, -wd),
    ];
    let mut hits = [0; 3];
    for a in &ev {
        let (i, b) = roots
            .iter()
            .enumerate()
            .min_by(|x, y| (a - x.1).norm().total_cmp(&(a - y.1).norm()))
            .unwrap();
        hits[i] += 1;
        // The complex pair is a double root: computed eigenvalues split like the square
        // root of rounding times the (large, ψ0 ≈ 7.5e6) coefficients, seen here ~3e-5.
        assert!(
            (a - b).norm() < 2e-4 * b.norm(),
            "eigenvalue {a} vs root {b}"
        );
    }
    assert_eq!(hits, [1, 2, 2], "multiplicities of -P and the complex pair");
    assert_eq!(gpi_gains(5.0, 1.0, 35.0)[4], 5.0 * 35f64.powi(4));
}

#[test]
#[allow(clippy::needless_range_loop)] // index loops read like the equations
fn zoh_discretization_matches_fine_integration() {
    for o in [
        ContinuousObserver::gpi(5.0, 1.0, 35.0),
        ContinuousObserver::velocity(100.0),
    ] {
        let ts = 1e-3;
        let d = o.discretize(ts);
        let n = o.n;
        let z0: Vec<f64> = (0..n)
            .map(|i| [0.3, -1.2, 40.0, -900.0, 2.0e4][i])
            .collect();
        let (v, y) = (3.0, 0.25);
        let rhs = |z: &[f64]| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    (0..n).map(|j| o.f[(i, j)] * z[j]).sum::<f64>() + o.gv[i] * v + o.gy[i] * y
                })
                .collect()
        };
        let m = 20_000;
        let hh = ts / m as f64;
        let mut z = z0.clone();
        for _ in 0..m {
            let k1 = rhs(&z);
            let k2 = rhs(&z
                .iter()
                .zip(&k1)
                .map(|(a, k)| a + 0.5 * hh * k)
                .collect::<Vec<_>>());
            let k3 = rhs(&z
                .iter()
                .zip(&k2)
                .map(|(a, k)| a + 0.5 * hh * k)
                .collect::<Vec<_>>());
            let k4 = rhs(&z
                .iter()
                .zip(&k3)
                .map(|(a, k)| a + hh * k)
                .collect::<Vec<_>>());
            for i in 0..n {
                z[i] += hh / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        for i in 0..n {
            let zoh = (0..n).map(|j| d.phi[i][j] * z0[j]).sum::<f64>() + d.gv[i] * v + d.gy[i] * y;
            assert!(
                (zoh - z[i]).abs() <= 1e-9 * z[i].abs().max(1.0),
                "state {i}: zoh {zoh} vs rk4 {}",
                z[i]
            );
        }
    }
}

const NOMINAL: &str = "[study]\nname = \"t\"\n";

fn sim_metrics(extra: &str, kind: ControllerKind) -> mc_study::model::Metrics {
    let s = study(&format!("{NOMINAL}{extra}"));
    let t = s.reference_table::<f64>().unwrap();
    simulate::<f64>(&s.spec_from(&s.nominal, 0, kind), &s.sim_config(), &t, None)
}

/// The predictor's window sums, slid by one value per sample with Kahan compensation (and
/// re-formed every `RESUM_SAMPLES`), stay equal to the sums formed directly from the
/// history, sample after sample, for a horizon D = 70 and commands that swing by 100 rad/s².
#[test]
fn predictor_running_sums_equal_the_direct_sums() {
    use mc_study::model::controller::{Controller, RESUM_SAMPLES};
    let s = study(&format!("{NOMINAL}[plant]\ndelay = 0.07\n"));
    let t = s.reference_table::<f64>().unwrap();
    let spec = s.spec_from(&s.nominal, 0, ControllerKind::AdrcPredictor);
    assert_eq!(spec.controller.d, 70);
    let nominal = Arm::<f64>::new(&spec.nominal);
    let q0 = t.q[0];
    let mut c = Controller::<f64>::new(&spec.controller, nominal, q0, glam::DVec2::new(3.0, -2.0));
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for k in 0..3 * RESUM_SAMPLES + 17 {
        // A measurement that wanders 0.05 rad: the law's v swings widely.
        let y = q0 + glam::DVec2::new((k as f64 * 0.37).sin(), (k as f64 * 0.11).cos()) * 0.05;
        c.step(k, y, &t);
        let (run, direct) = c.predictor_sums();
        for (a, b) in run.iter().zip(direct.iter()) {
            worst = worst.max((*a - *b).abs().max_element());
            scale = scale.max(b.abs().max_element());
        }
    }
    assert!(scale > 100.0, "the sums should be large: {scale}");
    assert!(
        worst <= 1e-14 * scale,
        "running sums off by {worst:e} of {scale:e}"
    );
}

#[test]
fn zero_delay_exact_model_tracks_the_circle_tightly() {
    let m = sim_metrics(
        "[plant]\ntransmission = \"rigid\"\ndelay = 0.0\nb = 0.0\nfc = 0.0\nbm = 0.0\n[controller]\nassumed_delay = 0.0\n",
        ControllerKind::AdrcPredictor,
    );
    // The joints sweep ~0.5 rad around the circle; 1e-3 rad is 0.2 % of that, and the
    // end effector stays within 0.2 mm of a 50 mm circle.
    let ub = m.ub.unwrap();
    assert!(!m.diverged && ub < 1e-3, "ub = {ub}");
    assert!(m.ee_ub.unwrap() < 2e-4, "ee_ub = {:?}", m.ee_ub);
}

#[test]
fn predictor_keeps_the_error_bounded_at_70_ms_where_adrc_diverges() {
    let extra = "[plant]\ndelay = 0.07\n[controller]\nassumed_delay = \"true\"\n";
    let p = sim_metrics(extra, ControllerKind::AdrcPredictor);
    let a = sim_metrics(extra, ControllerKind::Adrc);
    assert!(!p.diverged && p.ub.unwrap() < 0.05, "predictor: {p:?}");
    assert!(
        a.diverged && a.diverged_at.unwrap() < 2.0,
        "conventional ADRC: {a:?}"
    );
}

/// An assumed delay under half a sample rounds to the horizon D = 0, where the predictor
/// predicts nothing: the predictor ADRC is then conventional ADRC, run for run. At D = 4
/// the two must differ, so the equality is not one code path compared with itself.
#[test]
fn predictor_with_zero_horizon_is_conventional_adrc() {
    let at =
        |assumed: f64| format!("[plant]\ndelay = 0.004\n[controller]\nassumed_delay = {assumed}\n");
    let horizon = |assumed: f64| {
        let s = study(&format!("{NOMINAL}{}", at(assumed)));
        s.spec_from(&s.nominal, 0, ControllerKind::AdrcPredictor)
            .controller
            .d
    };
    // ts = 1 ms: 0.4 ms rounds to no sample, 4 ms to four.
    assert_eq!((horizon(0.0004), horizon(0.004)), (0, 4));
    assert_eq!(
        sim_metrics(&at(0.0004), ControllerKind::AdrcPredictor),
        sim_metrics(&at(0.0004), ControllerKind::Adrc)
    );
    assert_ne!(
        sim_metrics(&at(0.004), ControllerKind::AdrcPredictor),
        sim_metrics(&at(0.004), ControllerKind::Adrc)
    );
}

#[test]
fn pid_baseline_is_stable_but_biased_under_gravity() {
    let extra = "[plant]\ndelay = 0.05\n";
    let pid = sim_metrics(extra, ControllerKind::PidPredictor);
    let adrc = sim_metrics(extra, ControllerKind::AdrcPredictor);
    assert!(!pid.diverged);
    assert!(
        pid.ub.unwrap() > 3.0 * adrc.ub.unwrap(),
        "pid {:?} vs adrc {:?}",
        pid.ub,
        adrc.ub
    );
}

#[test]
fn f32_build_of_the_model_follows_the_f64_reference() {
    let s = study(&format!("{NOMINAL}[plant]\ndelay = 0.05\n"));
    let sim = s.sim_config();
    let spec = s.spec_from(&s.nominal, 0, ControllerKind::AdrcPredictor);
    let m64 = simulate::<f64>(&spec, &sim, &s.reference_table::<f64>().unwrap(), None);
    let m32 = simulate::<f32>(&spec, &sim, &s.reference_table::<f32>().unwrap(), None);
    let rel = |a: Option<f64>, b: Option<f64>| ((a.unwrap() - b.unwrap()) / b.unwrap()).abs();
    let (r_ub, r_ise) = (rel(m32.ub, m64.ub), rel(m32.ise[0], m64.ise[0]));
    eprintln!("f32 vs f64: ub rel {r_ub:.2e}, ise_1 rel {r_ise:.2e}");
    // A plain f32 build accumulates rounding of ~1e-7 rad per step in q over 80 000 steps
    // (measured 3.0e-3 here, docs/engines.md: GPU engine). This bounds the build as sane (a wrong
    // cast or a lost term is off by far more), not as the GPU's target.
    assert!(r_ub < 5e-2 && r_ise < 5e-2, "ub {r_ub:e}, ise {r_ise:e}");
}

#[test]
fn fast_tanh_and_angle_addition_agree_with_the_library() {
    use mc_study::model::fastmath::{SHIFT_MAX, TANH_ONE, sin_cos_shift, tanh};
    // From TANH_ONE on, tanh is exactly ±1, bit for bit (the engine then skips it), and just
    // below it is not yet (the bound is not loose by orders of magnitude).
    for i in 0..=200_000 {
        let x = TANH_ONE + i as f64 * 1e-4; // [19, 39]
        assert_eq!(tanh(x).to_bits(), 1.0f64.to_bits(), "tanh({x})");
        assert_eq!(tanh(-x).to_bits(), (-1.0f64).to_bits(), "tanh(-{x})");
    }
    assert!(tanh(17.0) < 1.0);
    // Relative error against the library's tanh everywhere, small |x| included (there
    // the numerator is formed exactly): checked with 120-bit arithmetic on 200 000 points,
    // the fast tanh is within 2.35 ulp of the true value and glibc's within 2.07, so a few
    // ulp (2.2e-16 each) apart.
    let mut worst_rel: f64 = 0.0;
    for i in -400_000..=400_000 {
        let x = i as f64 * 1e-4; // [-40, 40]
        let (a, b) = (tanh(x), x.tanh());
        if x != 0.0 {
            worst_rel = worst_rel.max(((a - b) / b).abs());
        }
    }
    for e in -300..0 {
        let x = 10f64.powi(e) * 1.2345;
        worst_rel = worst_rel.max(((tanh(x) - x.tanh()) / x.tanh()).abs());
    }
    assert!(worst_rel < 1e-15, "relative {worst_rel:e}");
    assert_eq!(tanh(0.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(tanh(-0.0).to_bits(), (-0.0f64).to_bits());
    assert_eq!(tanh(25.0), 1.0);
    assert_eq!(tanh(-25.0), -1.0);
    // A NaN propagates (a non-finite state must stay non-finite), and ±∞ saturate.
    assert!(tanh(f64::NAN).is_nan());
    assert!(tanh(-f64::NAN).is_nan());
    assert_eq!(tanh(f64::INFINITY), 1.0);
    assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
    let mut worst: f64 = 0.0;
    for i in 0..2000 {
        let a = -3.0 + i as f64 * 3e-3;
        for d in [SHIFT_MAX, -SHIFT_MAX, 3.7e-4, -1e-5, 1e-9] {
            let (s, c) = sin_cos_shift(a.sin(), a.cos(), d);
            let (s0, c0) = (a + d).sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
    }
    assert!(worst < 4.5e-16, "angle addition off by {worst:e}");
}

#[test]
fn fast_sin_cos_is_within_one_ulp_of_the_library() {
    use mc_study::model::fastmath::{SIN_COS_MAX, sin_cos};
    // Distance in units in the last place of the library's (nearly correctly rounded) value.
    let ulps = |a: f64, b: f64| {
        let ulp = f64::from_bits(b.abs().to_bits() + 1) - b.abs();
        (a - b).abs() / ulp
    };
    let (mut worst, mut differ, mut n) = (0.0f64, 0usize, 0usize);
    let mut check = |x: f64| {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        for (a, b) in [(s, s0), (c, c0)] {
            worst = worst.max(ulps(a, b));
            differ += (a != b) as usize;
            n += 1;
        }
    };
    // Joint angles (dense), a wide range, and the points where a reduction cancels most:
    // the doubles nearest k·π/2, and tiny arguments.
    for i in -400_000..=400_000 {
        check(i as f64 * 5e-5 + 1e-9);
    }
    let mut u = 0x9e37_79b9_7f4a_7c15u64;
    for _ in 0..200_000 {
        u ^= u << 13;
        u ^= u >> 7;
        u ^= u << 17;
        check(((u >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * SIN_COS_MAX);
    }
    for k in -2000i32..=2000 {
        let x = k as f64 * std::f64::consts::FRAC_PI_2;
        for x in [x, x.next_up(), x.next_down()] {
            check(x);
        }
    }
    for e in -60..0 {
        check(2f64.powi(e));
        check(-3.0 * 2f64.powi(e));
    }
    eprintln!("fast sin_cos: worst {worst:.3} ulp, {differ} of {n} values differ from the library");
    assert!(worst <= 1.0, "off by {worst} ulp");
    // It is the library's function to the last bit in nearly every case, not a looser one.
    assert!((differ as f64) < 0.05 * n as f64, "{differ} of {n} differ");
    // Outside its range, for ±∞ and for NaN it is the library's.
    for x in [SIN_COS_MAX * 1.5, -1e300, f64::INFINITY, f64::NAN] {
        let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
        assert!(
            s.to_bits() == s0.to_bits() || (s.is_nan() && s0.is_nan()),
            "sin {x}"
        );
        assert!(
            c.to_bits() == c0.to_bits() || (c.is_nan() && c0.is_nan()),
            "cos {x}"
        );
    }
    assert_eq!(sin_cos(0.0), (0.0, 1.0));
}

#[test]
fn encoder_noise_and_quantization_reach_the_controller() {
    let clean = sim_metrics("[plant]\ndelay = 0.03\n", ControllerKind::AdrcPredictor);
    let noisy = sim_metrics(
        "[plant]\ndelay = 0.03\nsigma_meas = 1e-2\n",
        ControllerKind::AdrcPredictor,
    );
    let again = sim_metrics(
        "[plant]\ndelay = 0.03\nsigma_meas = 1e-2\n",
        ControllerKind::AdrcPredictor,
    );
    assert_eq!(noisy, again, "noise is drawn from the seed, reproducibly");
    // 10 mrad of encoder noise, through a 35 rad/s observer, shakes the arm: larger error
    // and torque peaks. (Around 1-3 mrad it lowers joint 2's error instead: dither
    // against Coulomb friction, a real effect, so no monotonicity is asserted.)
    assert!(
        noisy.ub.unwrap() > clean.ub.unwrap(),
        "{:?} vs {:?}",
        noisy.ub,
        clean.ub
    );
    assert!(noisy.ise[0].unwrap() > 2.0 * clean.ise[0].unwrap());
    assert!(noisy.u_peak[0] > clean.u_peak[0]);
    // 512 counts: a quantum of 0.0123 rad; the loop cannot hold the error far below half
    // of it, and must not diverge.
    let coarse = sim_metrics(
        "[plant]\ndelay = 0.03\ncounts = 512\n",
        ControllerKind::AdrcPredictor,
    );
    let q = std::f64::consts::TAU / 512.0;
    assert!(
        !coarse.diverged && coarse.ub_j[0].unwrap() > 0.25 * q,
        "{coarse:?}"
    );
}

#[test]
fn joint_sine_reference_is_tracked() {
    let m = sim_metrics(
        "[reference]\nkind = \"joint_sine\"\n[plant]\ndelay = 0.05\n",
        ControllerKind::AdrcPredictor,
    );
    assert!(!m.diverged && m.ub.unwrap() < 0.05, "{m:?}");
}

/// The remembered discretization is the discretization, bit for bit, and tells apart
/// observers and sample periods that differ in the last bit.
#[test]
fn cached_observer_discretization_equals_the_direct_one() {
    use mc_study::study::expand::{continuous_observer, discrete_observer};
    let s = study("[study]\nname = \"obs\"\n");
    let next = |x: f64| f64::from_bits(x.to_bits() + 1);
    for kind in [ControllerKind::AdrcPredictor, ControllerKind::PidPredictor] {
        for (wn, ts) in [
            (35.0, 1e-3),
            (next(35.0), 1e-3),
            (35.0, next(1e-3)),
            (20.0, 2e-3),
        ] {
            let mut p = s.nominal.clone();
            p.set(mc_study::study::P::OBS_WN, wn);
            p.set(mc_study::study::P::PID_WF, wn * 3.0);
            for _ in 0..2 {
                assert_eq!(
                    discrete_observer(&p, kind, ts),
                    continuous_observer(&p, kind).discretize(ts),
                    "{kind:?}, ωn {wn}, ts {ts}"
                );
            }
        }
    }
    let mut p = s.nominal.clone();
    let a = discrete_observer(&p, ControllerKind::AdrcPredictor, 1e-3);
    p.set(
        mc_study::study::P::OBS_WN,
        next(p.get(mc_study::study::P::OBS_WN)),
    );
    assert_ne!(
        discrete_observer(&p, ControllerKind::AdrcPredictor, 1e-3),
        a
    );
}
