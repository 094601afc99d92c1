//! `[sensitivity]` studies: the design's layout and draws, inert keys on the engine, and
//! the indices recomputed from `instances.csv` alone, as an analyst would with SALib.

use std::collections::HashMap;

use mc_study::study::saltelli::{Matrix, Role};

use crate::common::{run, stderr, study, write};

/// Rigid transmission: the backlash gap `plant.alpha` cannot act; the PID gain acts only
/// on the PID. Encoder noise on, so the check also catches noise that differs between a
/// row of `A` and the same row of `A_B^i`.
const INERT: &str = r#"
[study]
name = "inert"
seed = 3
controllers = ["adrc_predictor", "pid_predictor"]

[sensitivity]
base = 16
replicates = 4

[sim]
duration = 1.0
window = 0.5

[plant]
transmission = "rigid"
sigma_meas = 1e-4

[random]
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.005 }
"plant.ka" = { dist = "uniform", min = 0.8, max = 1.2 }
"controller.pid.kp" = { dist = "uniform", min = 600.0, max = 1100.0 }
"#;

#[test]
fn design_layout_and_draws() {
    let s = study(INERT);
    let d = s.sensitivity.expect("a design");
    let k = s.random.len();
    assert_eq!(s.samples, 16 * (3 + 2) * 4);
    assert_eq!(d.samples(k), s.samples);
    for smp in 0..s.samples {
        let role = d.role(smp, k);
        assert_eq!(d.sample(role, k), smp, "role of sample {smp} inverts");
        let Matrix::AB(i) = role.matrix else { continue };
        // A_B^i: A's draws but key i's from B, and A's encoder noise.
        let of = |matrix| d.sample(Role { matrix, ..role }, k);
        let (a, b, ab) = (s.draws(of(Matrix::A)), s.draws(of(Matrix::B)), s.draws(smp));
        for j in 0..k {
            assert_eq!(
                ab[j],
                if j == i { b[j] } else { a[j] },
                "sample {smp}, key {j}"
            );
        }
        assert_eq!(s.noise_sample(smp), of(Matrix::A));
    }
    // A and B are different points; replicates are different scramblings.
    assert_ne!(s.draws(0), s.draws(16));
    assert_ne!(s.draws(0), s.draws(16 * 5));
    // More replicates keep the existing runs.
    let more = study(&INERT.replace("replicates = 4", "replicates = 6"));
    assert_eq!(more.samples, 16 * 5 * 6);
    for smp in 0..s.samples {
        assert_eq!(more.draws(smp), s.draws(smp));
    }
    // The resolved study reads back to the same design.
    let again = study(&s.resolved);
    assert_eq!(again.sensitivity, s.sensitivity);
    assert_eq!(again.samples, s.samples);
}

fn table(path: &std::path::Path) -> Vec<HashMap<String, String>> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let head = rd.headers().unwrap().clone();
    rd.records()
        .map(|r| {
            let r = r.unwrap();
            head.iter()
                .zip(r.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

fn num(r: &HashMap<String, String>, k: &str) -> f64 {
    r[k].parse()
        .unwrap_or_else(|_| panic!("{k} = {:?} is not a number", r[k]))
}

/// Runs `text` (on the GPU engine with `gpu`) and returns its folder.
fn run_inert(dir: &std::path::Path, gpu: bool, text: &str) -> std::path::PathBuf {
    let path = write(dir, "inert.toml", text);
    let out = dir.join(if gpu { "gpu" } else { "cpu" });
    let mut args = vec![
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    if gpu {
        args.extend(["--backend", "gpu"]);
    }
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// The GPU engine runs the same design: the inert key's total index is exactly 0 there
/// too (each A_B^alpha run equals its A run), and the acting key's agrees with the CPU's
/// within its interval. Fails, not skips, without an adapter. (The GPU engine has no
/// encoder noise, so both run without it.)
#[test]
fn the_gpu_engine_runs_the_same_design() {
    let dir = tempfile::tempdir().unwrap();
    let text = INERT.replace("sigma_meas = 1e-4\n", "");
    let (cpu, gpu) = (
        run_inert(dir.path(), false, &text),
        run_inert(dir.path(), true, &text),
    );
    let (c, g) = (
        table(&cpu.join("sensitivity.csv")),
        table(&gpu.join("sensitivity.csv")),
    );
    assert_eq!(c.len(), g.len());
    for (a, b) in c.iter().zip(&g) {
        assert_eq!(
            (&a["controller"], &a["output"], &a["key"]),
            (&b["controller"], &b["output"], &b["key"])
        );
        assert_eq!(a["status"], b["status"]);
        if a["status"] != "ok" {
            continue;
        }
        if a["output"] == "ub_bounded" {
            // First-order only; the GPU's within the CPU's interval.
            let (x, lo, hi) = (num(b, "first"), num(a, "first_lo"), num(a, "first_hi"));
            assert!(
                x >= lo && x <= hi,
                "{} ub_bounded {}: GPU S {x} outside the CPU's [{lo}, {hi}]",
                a["controller"],
                a["key"]
            );
        } else if a["key"] == "plant.alpha" {
            assert_eq!(
                num(b, "total"),
                0.0,
                "GPU {} {}",
                b["controller"],
                b["output"]
            );
        } else {
            let (x, lo, hi) = (num(b, "total"), num(a, "total_lo"), num(a, "total_hi"));
            assert!(
                x >= lo && x <= hi,
                "{} {} {}: GPU S_T {x} outside the CPU's [{lo}, {hi}]",
                a["controller"],
                a["output"],
                a["key"]
            );
        }
    }
}

#[test]
fn inert_keys_get_total_indices_that_contain_zero_and_csv_recomputes_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_inert(dir.path(), false, INERT);
    let rows = table(&out.join("sensitivity.csv"));
    // 2 controllers × 1 cell × (5 outputs and ub among bounded runs) × 3 keys.
    assert_eq!(rows.len(), 36);
    let find = |c: &str, o: &str, k: &str| {
        rows.iter()
            .find(|r| r["controller"] == c && r["output"] == o && r["key"] == k)
            .unwrap_or_else(|| panic!("no row {c} {o} {k}"))
    };
    for c in ["adrc_predictor", "pid_predictor"] {
        // Nothing diverges here: 1{diverged} has no variance to apportion.
        assert_eq!(find(c, "diverged", "plant.ka")["status"], "constant");
        for o in ["ub", "ise_1", "ise_2", "ee_ub"] {
            let r = find(c, o, "plant.alpha");
            assert_eq!(r["status"], "ok", "{c} {o}");
            let (lo, hi) = (num(r, "total_lo"), num(r, "total_hi"));
            assert!(
                lo <= 0.0 && hi >= 0.0,
                "{c} {o}: alpha's S_T in [{lo}, {hi}]"
            );
            // It cannot act at all: every A_B^alpha run equals its A run bit for bit.
            assert_eq!(num(r, "total"), 0.0, "{c} {o}");
            // The actuator gain acts on every controller.
            let ka = find(c, o, "plant.ka");
            assert!(
                num(ka, "total_lo") > 0.0,
                "{c} {o}: ka's S_T lo {}",
                ka["total_lo"]
            );
        }
    }
    // Among bounded runs (all of them here), the gap that cannot act explains no rank of
    // ub, the actuator gain does; the view has no total index.
    for c in ["adrc_predictor", "pid_predictor"] {
        let (alpha, ka) = (
            find(c, "ub_bounded", "plant.alpha"),
            find(c, "ub_bounded", "plant.ka"),
        );
        assert_eq!(alpha["status"], "ok");
        assert!(
            num(alpha, "first").abs() < 0.1,
            "{c}: alpha's S {}",
            alpha["first"]
        );
        assert!(
            num(ka, "first_lo") > 0.1,
            "{c}: ka's S lo {}",
            ka["first_lo"]
        );
        assert_eq!(ka["total"], "", "{c}: no total index among bounded runs");
    }
    let kp = |c: &str| num(find(c, "ub", "controller.pid.kp"), "total_lo");
    assert!(kp("pid_predictor") > 0.0, "the PID gain acts on the PID");
    let r = find("adrc_predictor", "ub", "controller.pid.kp");
    assert_eq!(
        num(r, "total"),
        0.0,
        "the PID gain does not act on the ADRC"
    );

    // Recomputed from instances.csv's design columns alone: per replicate, Jansen's total
    // and Saltelli's first-order estimator with SALib's conventions (outputs centred on the
    // mean of all (k + 2) N, the variance of A ∪ B with ddof = 0), then their mean.
    let inst = table(&out.join("instances.csv"));
    for c in ["adrc_predictor", "pid_predictor"] {
        for key in ["plant.ka", "controller.pid.kp"] {
            let mut f: HashMap<(u32, String, u32), f64> = HashMap::new();
            for r in inst.iter().filter(|r| r["controller"] == c) {
                let m = match r["design_matrix"].as_str() {
                    "AB" => format!("AB:{}", r["design_swapped"]),
                    m => m.to_string(),
                };
                let (rep, row) = (num(r, "design_replicate"), num(r, "design_row"));
                f.insert((rep as u32, m, row as u32), num(r, "ub"));
            }
            let (mut st, mut s1) = (0.0, 0.0);
            for rep in 0..4 {
                let col = |m: &str| -> Vec<f64> {
                    (0..16).map(|j| f[&(rep, m.to_string(), j)]).collect()
                };
                let (a, b, ab) = (col("A"), col("B"), col(&format!("AB:{key}")));
                let every: Vec<f64> = [
                    "A",
                    "B",
                    "AB:plant.alpha",
                    "AB:plant.ka",
                    "AB:controller.pid.kp",
                ]
                .iter()
                .flat_map(|m| col(m))
                .collect();
                let centre = every.iter().sum::<f64>() / every.len() as f64;
                let all: Vec<f64> = a.iter().chain(&b).copied().collect();
                let mean = all.iter().sum::<f64>() / 32.0;
                let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 32.0;
                let t: f64 = (0..16).map(|j| (a[j] - ab[j]).powi(2)).sum::<f64>() / 16.0;
                let first: f64 = (0..16)
                    .map(|j| (b[j] - centre) * (ab[j] - a[j]))
                    .sum::<f64>()
                    / 16.0;
                st += t / (2.0 * var) / 4.0;
                s1 += first / var / 4.0;
            }
            let r = find(c, "ub", key);
            for (name, mine) in [("total", st), ("first", s1)] {
                let theirs = num(r, name);
                assert!(
                    (mine - theirs).abs() <= 1e-12 * mine.abs().max(1e-3),
                    "{c} {key} {name}: {mine} from instances.csv, {theirs} in sensitivity.csv"
                );
            }
        }
    }
}
