//! `mc-study tune` (first slice) on a one-key design whose best value an independent dense
//! `run` sweep shows.

use crate::common;

const BASE: &str = r#"
[study]
name = "t"
seed = 2
controllers = ["adrc_predictor"]
[sim]
duration = 2.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
observer = { omega_n = 35.0 }
[random]
"plant.delay" = { dist = "uniform", min = 0.04, max = 0.065 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
"#;

/// The predictor ADRC's observer bandwidth, tuned for p95 of ub under a delay mismatch:
/// an independent dense sweep (ωn 10 to 40 in steps of 2, 400 plants per cell on another
/// seed) shows which bandwidths are best; within the sweep's resolution of the tuned ωn (one
/// step either side) a cell is feasible and its p95 within 10 % of the sweep's best. The page makes its claim on fresh plants
/// against the study's own design (ωn = 35, which diverges on part of the plants) and
/// gives the snippet.
#[test]
fn tune_finds_the_best_bandwidth_a_dense_sweep_shows() {
    let dir = tempfile::tempdir().unwrap();
    let tune = format!(
        "{BASE}[tune]\ncandidates = 16\nsamples = 16\nmax_samples = 128\nverify = 200\n[tune.design]\n\"controller.observer.omega_n\" = {{ min = 10.0, max = 40.0 }}\n"
    );
    let p = common::write(dir.path(), "t.toml", &tune);
    let out = dir.path().join("t.tune");
    let o = common::run(&["tune", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let mut r = csv::Reader::from_path(out.join("candidates.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |k: &str| h.iter().position(|x| x == k).unwrap();
    let (wc, kc) = (col("winner"), col("controller.observer.omega_n"));
    let won: f64 = r
        .records()
        .map(|x| x.unwrap())
        .find(|x| &x[wc] == "true")
        .map(|x| x[kc].parse().unwrap())
        .unwrap();
    let grid: Vec<f64> = (0..16).map(|i| 10.0 + 2.0 * i as f64).collect();
    let sweep = format!(
        "{BASE}[sweep]\n\"controller.observer.omega_n\" = [{}]\n",
        grid.iter()
            .map(|x| format!("{x:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let sp = common::write(dir.path(), "s.toml", &sweep);
    let res = dir.path().join("s");
    let o = common::run(&[
        "run",
        sp.to_str().unwrap(),
        "--out",
        res.to_str().unwrap(),
        "--set",
        "study.samples=400",
        "--set",
        "study.seed=77",
        "--instances",
        "none",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let mut r = csv::Reader::from_path(res.join("cells.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |k: &str| h.iter().position(|x| x == k).unwrap();
    let (wn, frac, p95) = (
        col("controller.observer.omega_n"),
        col("diverged_frac"),
        col("ub_p95"),
    );
    let cells: Vec<(f64, f64, f64)> = r
        .records()
        .map(|x| {
            let x = x.unwrap();
            let q = x[p95].parse::<f64>().unwrap_or(f64::INFINITY);
            (x[wn].parse().unwrap(), x[frac].parse().unwrap(), q)
        })
        .collect();
    let best = cells
        .iter()
        .filter(|c| c.1 <= 0.05)
        .map(|c| c.2)
        .fold(f64::INFINITY, f64::min);
    // The sweep cells either side of the tuned value (within the sweep's resolution).
    let near: Vec<&(f64, f64, f64)> = cells.iter().filter(|c| (c.0 - won).abs() <= 2.0).collect();
    println!("tuned ωn = {won}; the sweep: {cells:?}; best feasible p95 {best}");
    assert!(
        near.iter().any(|c| c.1 <= 0.05 && c.2 <= 1.10 * best),
        "tuned ωn = {won}: sweep cells {near:?}, best p95 {best}"
    );
    let md = std::fs::read_to_string(out.join("tune.md")).unwrap();
    assert!(md.contains("on 200 fresh plants per cell"), "{md}");
    assert!(
        md.contains("The study's own design (controller.observer.omega_n = 35.0000)"),
        "{md}"
    );
    assert!(md.contains("[controller]\nobserver.omega_n = "), "{md}");
}

/// What `mc-study tune` cannot do is refused with the file, line and key.
#[test]
fn tune_refuses_what_it_cannot_do() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &[&str]); 5] = [
        ("", "no [tune]", &["[tune.design]", "has none"]),
        (
            "[tune]\nsamples = 8\n",
            "no design",
            &["tune.design", "missing"],
        ),
        (
            "[tune.design]\n\"plant.ka\" = { min = 0.5, max = 1.5 }\n",
            "a plant key",
            &["not a controller key tune can choose"],
        ),
        (
            "[tune.design]\n\"controller.observer.omega_n\" = { min = 40.0, max = 10.0 }\n",
            "bounds the wrong way round",
            &[
                "tune.design.controller.observer.omega_n.max",
                "not above min",
            ],
        ),
        (
            "[tune]\nsamples = 64\nmax_samples = 32\n[tune.design]\n\"controller.observer.omega_n\" = { min = 10.0, max = 40.0 }\n",
            "max_samples below samples",
            &["tune.max_samples", "below tune.samples"],
        ),
    ];
    for (i, (extra, what, want)) in cases.iter().enumerate() {
        let p = common::write(dir.path(), &format!("c{i}.toml"), &format!("{BASE}{extra}"));
        let o = common::run(&[
            "tune",
            p.to_str().unwrap(),
            "--out",
            dir.path().join(format!("o{i}")).to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{what}");
        let e = common::stderr(&o);
        for w in *want {
            assert!(e.contains(w), "{what}: {w:?} not in {e}");
        }
        assert!(
            !dir.path().join(format!("o{i}")).exists(),
            "{what}: left a folder"
        );
    }
}

/// An interrupted tune resumes to the very results of an uninterrupted one; a changed
/// study is refused.
#[test]
fn tune_resumes_to_identical_results() {
    use mc_study::run::cli::{Integrate, SearchArgs, StudyFile};
    use mc_study::run::search::Finished;
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{BASE}[tune]\ncandidates = 8\nsamples = 8\nmax_samples = 32\nverify = 100\n[tune.design]\n\"controller.observer.omega_n\" = {{ min = 10.0, max = 40.0 }}\n"
    );
    let study = common::write(dir.path(), "t.toml", &text);
    let args = |out: &str, resume: bool, sets: Vec<String>| SearchArgs {
        common: Integrate {
            file: StudyFile {
                study: study.clone(),
                sets,
            },
            out: Some(dir.path().join(out)),
            backend: mc_study::run::Backend::Cpu,
            adapter: None,
            threads: 0,
            force: false,
            resume,
        },
    };
    let f = mc_study::run::tune::tune;
    f(&args("whole", false, vec![]), &AtomicBool::new(false)).unwrap();
    let stop = AtomicBool::new(false);
    let state = dir.path().join("cut.partial").join("state.json");
    std::thread::scope(|sc| {
        sc.spawn(|| {
            while !state.exists() {
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
            stop.store(true, Ordering::SeqCst);
        });
        let r = f(&args("cut", false, vec![]), &stop).unwrap();
        assert!(matches!(r, Finished::Interrupted), "not interrupted");
    });
    let e = f(
        &args("cut", true, vec!["tune.verify=200".into()]),
        &AtomicBool::new(false),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("the study differs"), "{e}");
    f(&args("cut", true, vec![]), &AtomicBool::new(false)).unwrap();
    assert!(!dir.path().join("cut.partial").exists());
    let strip = |t: String| -> String {
        t.lines()
            .filter(|l| !l.contains("runs/s"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    for file in ["candidates.csv", "tune.md"] {
        let a = std::fs::read_to_string(dir.path().join("whole").join(file)).unwrap();
        let b = std::fs::read_to_string(dir.path().join("cut").join(file)).unwrap();
        assert_eq!(strip(a), strip(b), "{file} differs after the resume");
    }
}

/// The committed `results/reference/tune_adrc.tune` is what the tool writes now: its
/// candidates' table byte for byte, and its page's claim (the report carries the wall
/// time, so it is compared without its speed line).
#[test]
fn tune_adrc_reference_is_what_the_tool_writes_now() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t");
    let o = common::run(&[
        "tune",
        "studies/tune_adrc.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let refd = std::path::Path::new("results/reference/tune_adrc.tune");
    let want = std::fs::read(refd.join("candidates.csv")).unwrap();
    let got = std::fs::read(out.join("candidates.csv")).unwrap();
    assert!(
        want == got,
        "results/reference/tune_adrc.tune/candidates.csv differs from what `mc-study tune` writes now: refresh it with `mc-study tune studies/tune_adrc.toml --out results/reference/tune_adrc.tune --force`"
    );
    let claims = |p: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(p.join("tune.md"))
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("**With") || l.starts_with("The study's own"))
            .map(String::from)
            .collect()
    };
    assert_eq!(claims(refd), claims(&out));
}

/// The same tune whatever the CPU engine's threads.
#[test]
fn tune_is_identical_across_thread_counts() {
    use mc_study::run::cli::{Integrate, SearchArgs, StudyFile};
    use std::sync::atomic::AtomicBool;
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{BASE}[tune]\ncandidates = 8\nsamples = 8\nmax_samples = 32\nverify = 100\n[tune.design]\n\"controller.observer.omega_n\" = {{ min = 10.0, max = 40.0 }}\n"
    );
    let study = common::write(dir.path(), "t.toml", &text);
    let strip = |t: String| -> String {
        t.lines()
            .filter(|l| !l.contains("runs/s"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let mut got = Vec::new();
    for threads in [1, 2] {
        let out = dir.path().join(format!("t{threads}"));
        let args = SearchArgs {
            common: Integrate {
                file: StudyFile {
                    study: study.clone(),
                    sets: vec![],
                },
                out: Some(out.clone()),
                backend: mc_study::run::Backend::Cpu,
                adapter: None,
                threads,
                force: false,
                resume: false,
            },
        };
        mc_study::run::tune::tune(&args, &AtomicBool::new(false)).unwrap();
        got.push(
            ["candidates.csv", "tune.md"]
                .map(|f| strip(std::fs::read_to_string(out.join(f)).unwrap())),
        );
    }
    assert_eq!(got[0], got[1]);
}
