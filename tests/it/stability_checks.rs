//! The sampled-data stability analysis against independent facts: the designed
//! continuous poles as `ts → 0`, the engine's own fine-step integration of the same linear
//! loop (`plant.kind = "double_integrator"`, RK4 at `h` through the step-resolution delay
//! line), the growth rate of a long simulation, and the Monte Carlo divergence verdicts.

use mc_study::analysis::stability::LoopSpec;
use mc_study::analysis::stability::cells as analysis;
use mc_study::model::observer::ContinuousObserver;
use mc_study::model::{ControllerKind, simulate};

use crate::common::study;

fn adrc_loop(ts: f64, d: usize, delay_steps: usize, r: usize) -> LoopSpec {
    LoopSpec {
        kind: if d == 0 {
            ControllerKind::Adrc
        } else {
            ControllerKind::AdrcPredictor
        },
        kp: 300.0,
        kd: 35.0,
        ki: 1.0,
        observer: ContinuousObserver::gpi(5.0, 1.0, 35.0).discretize(ts),
        d,
        ts,
        r,
        delay_steps,
        ka: 1.0,
    }
}

/// Continuous equivalents `ln(λ)/ts` of the eigenvalues that are not the pure memory at 0.
fn s_plane(l: &LoopSpec) -> Vec<(f64, f64)> {
    l.eigenvalues()
        .unwrap()
        .iter()
        .filter(|z| z.norm() > 1e-6)
        .map(|z| (z.norm().ln() / l.ts, z.im.atan2(z.re) / l.ts))
        .collect()
}

/// With τ = τ̂ = 0 the closed loop's eigenvalues map back to the designed poles:
/// controller s² + 35 s + 300 = (s + 15)(s + 20), observer (s + 35)⁴ (s + 5). The one-sample
/// measurement lag is an O(ts) perturbation of the characteristic polynomial, so the simple
/// roots converge like ts and the fourfold root at −ωn splits like ts^(1/4), while the
/// cluster's centroid (a symmetric function of the four roots) converges like ts.
#[test]
fn eigenvalues_converge_to_the_designed_poles_at_the_rates_multiplicity_implies() {
    // At ts = 1e-3 the cluster is visibly not at −35: that is the lag, and it is correct.
    let coarse = s_plane(&adrc_loop(1e-3, 0, 0, 1));
    let far = coarse
        .iter()
        .map(|z| (z.0 + 35.0).hypot(z.1))
        .fold(0.0, f64::max);
    println!("ts = 1e-3: {coarse:.3?}");
    assert!(far > 20.0, "{coarse:?}");
    let tss = [1e-5, 1e-6, 1e-7];
    let mut simple = Vec::new(); // per ts: error of the roots near −5, −15, −20
    let mut spread = Vec::new();
    let mut centroid = Vec::new();
    for &ts in &tss {
        let l = adrc_loop(ts, 0, 0, 1);
        assert_eq!(l.dim(), 8);
        let mut s = s_plane(&l);
        assert_eq!(
            s.len(),
            7,
            "7 designed poles plus the memory of v at 0: {s:?}"
        );
        let mut errs = Vec::new();
        for p in [-5.0, -15.0, -20.0] {
            let (k, e) = s
                .iter()
                .enumerate()
                .map(|(k, z)| (k, (z.0 - p).hypot(z.1)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            s.remove(k);
            errs.push(e);
        }
        let sp = s
            .iter()
            .map(|z| (z.0 + 35.0).hypot(z.1))
            .fold(0.0, f64::max);
        let (cr, ci) = s
            .iter()
            .fold((0.0, 0.0), |a, z| (a.0 + z.0 / 4.0, a.1 + z.1 / 4.0));
        println!(
            "ts = {ts:e}: simple roots off by {errs:.2?}, cluster radius {sp:.3}, centroid off by {:.2e}: {s:.3?}",
            (cr + 35.0).hypot(ci)
        );
        simple.push(errs);
        spread.push(sp);
        centroid.push((cr + 35.0).hypot(ci));
    }
    for w in 0..tss.len() - 1 {
        let rs: Vec<f64> = (0..3).map(|k| simple[w][k] / simple[w + 1][k]).collect();
        let rc = centroid[w] / centroid[w + 1];
        let rq = spread[w] / spread[w + 1];
        println!(
            "ts ÷ 10: simple errors ÷ {rs:.2?}, centroid ÷ {rc:.2}, cluster radius ÷ {rq:.3} (10^(1/4) = 1.778)"
        );
        // −20 sits 15 rad/s from a cluster of radius 10 at ts = 1e-5, so its error and the
        // cluster's centroid are asymptotic only from 1e-6 on.
        let from = if w == 0 { 2 } else { 3 };
        for r in &rs[..from] {
            assert!(
                (7.0..14.0).contains(r),
                "simple roots converge like ts: {rs:?}"
            );
        }
        if w > 0 {
            assert!(
                (7.0..14.0).contains(&rc),
                "the centroid converges like ts: {rc}"
            );
        }
        assert!(
            (1.65..1.95).contains(&rq),
            "the fourfold root splits like ts^(1/4): {rq}"
        );
    }
}

/// A joint_sine reference with zero amplitude is a constant set point, so the engine's
/// trajectory of the double-integrator plant from an offset is the homogeneous loop: the
/// angle at each sample must be `(Φ^k x0)[0]`. The engine integrates at `h = ts/10` through
/// its step-resolution delay line, so delays with a fractional part (here 23.7 and 4.3
/// samples) check the exact fractional-delay discretization; the observer's ZOH matrices
/// are the engine's own (checked against fine RK4 in model_checks).
#[test]
fn loop_matrix_matches_the_engine_fine_step_simulation_with_fractional_delays() {
    for (ctrl, delay, assumed) in [
        ("adrc_predictor", 0.0237, "0.02"),
        ("adrc_predictor", 0.0043, "0.006"),
        ("adrc", 0.0043, "0.0"),
        ("pid_predictor", 0.0237, "0.024"),
    ] {
        let s = study(&format!(
            r#"
[study]
name = "frac"
controllers = ["{ctrl}"]
[sim]
duration = 1.0
[reference]
kind = "joint_sine"
a = [0.3, 1.2]
b = [0.0, 0.0]
[plant]
kind = "double_integrator"
umax = 1e6
delay = {delay}
q_offset = [0.01, -0.02]
[controller]
assumed_delay = {assumed}
"#
        ));
        let kind = s.controllers[0];
        let spec = s.spec(0, kind);
        let sim = s.sim_config();
        let table = s.reference_table::<f64>().unwrap();
        let mut tr = Vec::new();
        simulate::<f64>(&spec, &sim, &table, Some(&mut tr));
        for j in 0..2 {
            let l = LoopSpec::of(&spec, sim.r, j);
            let phi = l.matrix();
            let n = l.dim();
            // x0 after sample 0: y = ŷ0 = offset, v[0] from the law, older v = v_hold = 0.
            let mut x = vec![0.0; n];
            x[0] = spec.q_offset[j];
            x[2] = spec.q_offset[j];
            x[2 + l.observer.n] = tr[0].v[j];
            let mut worst: f64 = 0.0;
            let scale = spec.q_offset[j].abs();
            for row in tr.iter().skip(1) {
                x = phi
                    .iter()
                    .map(|r| r.iter().zip(&x).map(|(a, b)| a * b).sum())
                    .collect();
                let e = row.q[j] - row.q_ref[j];
                worst = worst.max((e - x[0]).abs());
            }
            println!("{ctrl} τ = {delay} joint {j}: n = {n}, |engine − Φ^k x0| ≤ {worst:.2e} rad");
            assert!(
                worst < 1e-9 * scale.max(1.0),
                "{ctrl} {delay} joint {j}: {worst}"
            );
        }
    }
}

/// Growth rate of a long linear simulation against ln ρ / ts, on both sides of ρ = 1: the
/// engine runs the double-integrator loop with a constant set point, and the slope of the
/// log of the error's windowed maximum (windows longer than the dominant period) is the
/// dominant real part.
#[test]
fn spectral_radius_matches_the_growth_rate_of_a_long_simulation() {
    for (ctrl, delay, assumed, wn, off) in [
        ("adrc", 0.013, 0.0, 35.0, 1e-6),
        ("adrc", 0.009, 0.0, 35.0, 1e-2),
        ("adrc_predictor", 0.050, 0.05, 35.0, 1e-2),
        ("adrc_predictor", 0.056, 0.05, 35.0, 1e-6),
    ] {
        let s = study(&format!(
            r#"
[study]
name = "growth"
controllers = ["{ctrl}"]
[sim]
duration = 6.0
window = 6.0
e_fail = 100.0
[reference]
kind = "joint_sine"
b = [0.0, 0.0]
[plant]
kind = "double_integrator"
umax = 1e6
delay = {delay}
q_offset = [{off}, {off}]
[controller]
assumed_delay = {assumed}
observer = {{ omega_n = {wn} }}
"#
        ));
        let kind = s.controllers[0];
        let cs = analysis::stability(&s, &s.cell_params(0), kind).unwrap();
        let spec = s.spec(0, kind);
        let sim = s.sim_config();
        let table = s.reference_table::<f64>().unwrap();
        let mut tr = Vec::new();
        let m = simulate::<f64>(&spec, &sim, &table, Some(&mut tr));
        assert!(m.diverged_at.is_none(), "{ctrl} {delay}: left e_fail");
        // Windowed maxima of |e1| over 0.5 s, then the slope between 2 s and 5.5 s.
        let win = 500;
        let peak = |k0: usize| -> f64 {
            tr[k0..k0 + win]
                .iter()
                .map(|r| (r.q[0] - r.q_ref[0]).abs())
                .fold(0.0, f64::max)
        };
        let (k1, k2) = (1000, 3000);
        let rate = (peak(k2).ln() - peak(k1).ln()) / ((k2 - k1) as f64 * 1e-3);
        let want = cs.spectrum.s.re;
        println!(
            "{ctrl} τ = {delay}: ρ = {:.6}, ln ρ/ts = {want:.4}/s, simulated growth {rate:.4}/s",
            cs.spectrum.rho
        );
        assert!(
            (rate - want).abs() < 0.03 * want.abs() + 0.05,
            "{ctrl} {delay}: {rate} vs {want}"
        );
    }
}

/// The Monte Carlo of the double-integrator loop on a grid straddling the boundary
/// diverges exactly where ρ > 1, outside a thin band, stated on the continuous rate
/// σ = ln ρ / ts of the dominant mode (ρ itself is within 0.5 % of 1 everywhere here,
/// since the observer's slow pole P = 5 alone gives ρ = e^{−5 ts} = 0.995):
/// - σ < 0: the linear loop is stable and its forced response to the circle stays far
///   below e_fail = 1 rad, so no run may diverge (no band on this side);
/// - σ > ln(e_fail/e0)/T: an unstable mode excited at amplitude e0 reaches e_fail within
///   T. The circle starts moving at t = 0 with the arm at rest, which excites every mode
///   at e0 ≳ 1e-3 rad, so with T = 4 s every cell with σ > 1.73/s must diverge;
/// - 0 < σ ≤ 1.73/s is the band: unstable, but possibly too slow to cross e_fail in T.
#[test]
fn monte_carlo_divergence_matches_rho_away_from_a_thin_band() {
    let s = study(
        r#"
[study]
name = "boundary"
controllers = ["adrc_predictor", "adrc"]
[sim]
duration = 4.0
window = 2.0
[plant]
kind = "double_integrator"
umax = 1e6
[controller]
assumed_delay = 0.02
[sweep]
"plant.delay" = { from = 0.0, to = 0.032, steps = 17 }
"controller.observer.omega_n" = [15.0, 25.0, 35.0, 50.0]
"#,
    );
    let rho = analysis::cells(&s).unwrap();
    let m =
        mc_study::engine::cpu::run(&mc_study::engine::Batch::all(&s).unwrap(), 0, &|_| {}).unwrap();
    let nc = s.controllers.len();
    let sigma_band = (1.0f64 / 1e-3).ln() / 4.0;
    let (mut stable, mut unstable, mut in_band) = (0, 0, 0);
    for (ci, c) in s.controllers.iter().enumerate() {
        for cell in 0..s.n_cells() {
            let sp = rho[ci][cell as usize].spectrum;
            let sigma = sp.s.re;
            let div = m[cell as usize * nc + ci].diverged_at.is_some();
            let at = s.cell_values(cell);
            if sigma < 0.0 {
                stable += 1;
                assert!(
                    !div,
                    "{} at {at:?}: ρ = {} < 1 but diverged",
                    c.name(),
                    sp.rho
                );
            } else if sigma > sigma_band {
                unstable += 1;
                assert!(
                    div,
                    "{} at {at:?}: ρ = {}, σ = {sigma}/s, not diverged",
                    c.name(),
                    sp.rho
                );
            } else {
                in_band += 1;
                println!(
                    "in the band: {} at {at:?}: σ = {sigma:.3}/s, diverged: {div}",
                    c.name()
                );
            }
        }
    }
    println!(
        "{stable} stable and {unstable} unstable cells agree; {in_band} in the band 0 < σ ≤ {sigma_band:.2}/s"
    );
    assert!(
        unstable >= 20 && stable >= 20,
        "the grid straddles the boundary"
    );
    assert!(in_band * 8 < stable + unstable, "the band is thin");
}

/// The delay margin's edges are where the loop changes: stable at `hi`, unstable one plant
/// step further (unless capped), and the same at `lo`; conventional ADRC at the paper's
/// gains loses stability near 11 ms (docs/model.md §4a), the predictor ADRC with τ̂ = τ not
/// within the scan.
#[test]
fn delay_margins_sit_on_the_stability_edge() {
    let s = study(
        r#"
[study]
name = "margins"
controllers = ["adrc", "adrc_predictor", "pid_predictor"]
[controller]
assumed_delay = "true"
[sweep]
"plant.delay" = [0.0, 0.005, 0.02]
"#,
    );
    let h = 1e-4;
    let m = mc_study::analysis::stability::cells::margins(&s, 0.08).unwrap();
    for (ci, c) in s.controllers.iter().enumerate() {
        for cell in 0..s.n_cells() {
            let p = s.cell_params(cell);
            let iv = m[ci][cell as usize];
            let mut scan = analysis::DelayScan::new(&s, &p, *c);
            let n0 = (p.get(mc_study::study::P::DELAY) / h).round() as usize;
            assert_eq!(iv.is_some(), scan.stable_at(n0).unwrap());
            let Some(iv) = iv else { continue };
            assert!(scan.stable_at(iv.hi).unwrap() && scan.stable_at(iv.lo).unwrap());
            if !iv.hi_capped {
                assert!(
                    !scan.stable_at(iv.hi + 1).unwrap(),
                    "{} hi {}",
                    c.name(),
                    iv.hi
                );
            }
            if iv.lo > 0 {
                assert!(!scan.stable_at(iv.lo - 1).unwrap());
            }
            println!(
                "{} at {:?}: stable for τ in [{}, {}] steps{}",
                c.name(),
                s.cell_values(cell),
                iv.lo,
                iv.hi,
                if iv.hi_capped { " (capped)" } else { "" }
            );
            match c {
                ControllerKind::Adrc => {
                    assert!(
                        (100..=120).contains(&iv.hi),
                        "ADRC edge near 11 ms: {}",
                        iv.hi
                    )
                }
                _ => assert!(iv.hi_capped, "{} stable up to the scan limit", c.name()),
            }
        }
    }
}

/// Marching squares on a cone: the level set of `hypot(x − 5, y − 5)` at 2.95 is a circle
/// (a level off the grid values, so no corner sits exactly on it), so every segment end
/// lies within the linear interpolation error of the radius.
#[test]
fn contour_of_a_cone_is_a_circle() {
    let grid: Vec<Vec<f64>> = (0..11)
        .map(|j| {
            (0..11)
                .map(|i| (i as f64 - 5.0).hypot(j as f64 - 5.0))
                .collect()
        })
        .collect();
    let segs = mc_study::analysis::stability::contour::segments(&grid, 2.95);
    assert!(segs.len() >= 16, "{}", segs.len());
    for [a, b] in &segs {
        for p in [a, b] {
            let r = (p.0 - 5.0).hypot(p.1 - 5.0);
            assert!((r - 2.95).abs() < 0.1, "{p:?} at radius {r}");
        }
    }
    // Closed: every end point is shared by exactly two segments.
    let ends: Vec<(f64, f64)> = segs.iter().flat_map(|s| [s[0], s[1]]).collect();
    for p in &ends {
        let n = ends
            .iter()
            .filter(|q| (q.0 - p.0).abs() < 1e-12 && (q.1 - p.1).abs() < 1e-12)
            .count();
        assert_eq!(n, 2, "{p:?}");
    }
}

/// The continuous-time loop behind the sampled one: with τ = τ̂ (and for conventional ADRC
/// with τ = 0) its roots separate into the designed poles, so the rightmost is the
/// observer's P = 5 (the PID's (s + 17)³); conventional ADRC's continuous loop crosses
/// into instability between 11 and 13 ms at the frequency of the sampled loop's dominant
/// pair, and the sampled loop (hold plus one-sample lag) is the less stable of the two.
#[test]
fn continuous_rightmost_roots_match_the_design_and_the_sampled_loop() {
    let s = study(
        "[study]\nname = \"cont\"\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[controller]\nassumed_delay = \"true\"\n[sweep]\n\"plant.delay\" = [0.0, 0.011, 0.013, 0.05]\n",
    );
    let root = |kind, cell: u64| {
        let p = s.cell_params(cell);
        analysis::continuous_rightmost(&s, &p, kind, 0)
            .unwrap()
            .expect("a root")
    };
    let disc = |kind, cell: u64| {
        analysis::stability(&s, &s.cell_params(cell), kind)
            .unwrap()
            .spectrum
    };
    let pred = root(ControllerKind::AdrcPredictor, 3);
    assert!(
        (pred.re + 5.0).abs() < 1e-9 && pred.im.abs() < 1e-9,
        "{pred:?}"
    );
    let conv0 = root(ControllerKind::Adrc, 0);
    assert!((conv0.re + 5.0).abs() < 1e-9, "{conv0:?}");
    let pid = root(ControllerKind::PidPredictor, 3);
    assert!((pid.re + 17.0).abs() < 1e-2, "{pid:?}");
    let (c11, c13) = (root(ControllerKind::Adrc, 1), root(ControllerKind::Adrc, 2));
    let (d11, d13) = (disc(ControllerKind::Adrc, 1), disc(ControllerKind::Adrc, 2));
    println!(
        "adrc 11 ms: continuous {c11:?}, sampled σ {} ω {}; 13 ms: continuous {c13:?}, sampled σ {} ω {}",
        d11.s.re, d11.s.im, d13.s.re, d13.s.im
    );
    assert!(c11.re < 0.0 && c13.re > 0.0);
    assert!(
        d11.s.re > c11.re && d13.s.re > c13.re,
        "the sampled loop is less stable"
    );
    for (c, d) in [(c11, d11), (c13, d13)] {
        assert!(
            (c.im.abs() - d.s.im.abs()).abs() < 0.05 * c.im.abs(),
            "{c:?} vs {}",
            d.s.im
        );
    }
}
