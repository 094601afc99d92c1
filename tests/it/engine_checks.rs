//! The CPU engine's lockstep lanes against the one-instance reference path: bit-identical
//! metrics for every controller, both transmissions, noise, quantization, divergence,
//! delays off the sample grid and partial groups, on the widest and the baseline paths.

use mc_study::engine::lanes::{self, LANES};
use mc_study::model::{ControllerKind, simulate};

use crate::common::study;

fn check(text: &str) {
    let s = study(text);
    let sim = s.sim_config();
    let table = s.reference_table::<f64>().unwrap();
    let specs: Vec<_> = (0..s.n_instances())
        .flat_map(|i| s.controllers.iter().map(move |&c| (i, c)))
        .map(|(i, c)| s.spec(i, c))
        .collect();
    let want: Vec<_> = specs
        .iter()
        .map(|sp| simulate::<f64>(sp, &sim, &table, None))
        .collect();
    assert!(
        want.iter().any(|m| m.diverged) && want.iter().any(|m| !m.diverged),
        "the case should mix diverged and bounded runs"
    );
    for group in [1, 3, LANES] {
        for (chunk, w) in specs.chunks(group).zip(want.chunks(group)) {
            assert_eq!(
                lanes::run(s.backlash, chunk, &sim, &table),
                w,
                "widest path, groups of {group}"
            );
            assert_eq!(
                lanes::run_baseline(s.backlash, chunk, &sim, &table),
                w,
                "baseline path, groups of {group}"
            );
        }
    }
}

const BASE: &str = r#"
[study]
name = "lanes"
samples = 4
controllers = ["adrc_predictor", "adrc", "pid_predictor"]
[sim]
duration = 1.0
[sweep]
"plant.delay" = [0.0123, 0.05]
"#;

#[test]
fn lanes_match_the_reference_with_backlash_noise_and_quantization() {
    check(&format!(
        "{BASE}[plant]\nsigma_meas = 2e-4\ncounts = 40000\n[random]\n\"plant.alpha\" = {{ dist = \"uniform\", min = 0.0, max = 0.004 }}\n\"plant.ka\" = {{ dist = \"uniform\", min = 0.8, max = 1.2 }}\n"
    ));
}

#[test]
fn lanes_match_the_reference_on_the_rigid_arm_with_constant_input_gain() {
    check(&format!(
        "{BASE}[plant]\ntransmission = \"rigid\"\n[controller]\ninput_gain = \"constant\"\nassumed_delay = 0.04\n[random]\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.4, max = 0.8 }}\n\"plant.q_offset\" = {{ dist = \"uniform\", min = -0.05, max = 0.05 }}\n"
    ));
}

/// Lanes of one controller kind that differ in everything else the controller holds: the
/// horizon D (0 to 4 samples, so a predictor group has lanes without a window), the
/// observer's matrices and the gains, over four re-formings of the window sums.
#[test]
fn lanes_match_the_reference_where_each_lane_has_its_own_horizon_and_observer() {
    let s = format!(
        "{BASE}[random]\n\"controller.assumed_delay\" = {{ dist = \"uniform\", min = 0.0, max = 0.0045 }}\n\"controller.observer.omega_n\" = {{ dist = \"uniform\", min = 25.0, max = 45.0 }}\n\"controller.pid.omega_f\" = {{ dist = \"uniform\", min = 60.0, max = 140.0 }}\n\"controller.kp\" = {{ dist = \"uniform\", min = 200.0, max = 400.0 }}\n"
    )
    .replace("samples = 4", "samples = 12");
    let st = study(&s);
    let ds: std::collections::BTreeSet<usize> = (0..st.n_instances())
        .map(|i| st.spec(i, ControllerKind::AdrcPredictor).controller.d)
        .collect();
    assert!(
        ds.contains(&0) && ds.len() >= 4,
        "the horizons should include 0 and vary: {ds:?}"
    );
    check(&s);
}

/// `verify`'s conditioning probe tells the runs apart: the nominal predictor at 60 ms
/// (where the GPU agrees to 5e-6) is well-conditioned, and the randomized plant of
/// `gain_delay`'s cell at τ = 50 ms, ωn = 35 that ends nearest the edge of stability (the
/// largest bound of a run that did not diverge, over 0.1 rad, with samples saturated,
/// where float32 and float64 part by percent) is not.
#[test]
fn conditioning_probe_flags_the_runs_that_amplify_rounding() {
    use mc_study::analysis::verify::{ill_conditioned, probe_study};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let load = |path: &str, sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        mc_study::study::validate::load(&root.join(path), &sets).unwrap()
    };
    let k = ControllerKind::AdrcPredictor;
    let run = |s: &mc_study::study::Study, i: u64| {
        let table = s.reference_table::<f64>().unwrap();
        simulate::<f64>(&s.spec(i, k), &s.sim_config(), &table, None)
    };
    let flagged =
        |s: &mc_study::study::Study, i: u64| ill_conditioned(&run(s, i), &run(&probe_study(s), i));
    // paper_delay_sweep cell 5 = 60 ms.
    let paper = load("studies/paper_delay_sweep.toml", &[]);
    assert_eq!(paper.cell_values(5), [0.06]);
    assert!(!flagged(&paper, 5));
    // gain_delay with 3 samples, backlash off (α = 0) so that the difference is not the
    // dead zone's.
    let gd = load(
        "studies/gain_delay.toml",
        &[
            "study.samples=3",
            "random.\"plant.alpha\"={dist=\"uniform\",min=0.0,max=0.0}",
        ],
    );
    let cell = (0..gd.n_cells())
        .find(|&c| {
            let v = gd.cell_values(c);
            (v[0] - 0.05).abs() < 1e-12 && v[1] == 35.0
        })
        .expect("the cell at ωn = 35, τ = 50 ms");
    let (i, edge) = (cell * 3..cell * 3 + 3)
        .map(|i| (i, run(&gd, i)))
        .filter(|(_, m)| !m.diverged)
        .max_by(|a, b| a.1.ub.partial_cmp(&b.1.ub).unwrap())
        .expect("a bounded run");
    assert!(
        edge.ub.unwrap() > 0.1 && edge.sat_frac > 0.0,
        "instance {i} is not near the edge: {edge:?}"
    );
    assert!(flagged(&gd, i), "instance {i}");
}

/// Runs copied from an equal run (`engine::repeats`) are the runs: a sweep over ωn, which
/// does not act on the PID, with backlash and encoder noise (so any difference in what is
/// integrated would show), cut into chunks as `run` cuts it, with the table of kept runs
/// carried across chunks and, as after `--resume` or in another shard, started afresh.
#[test]
fn copied_runs_equal_integrating_every_job() {
    use mc_study::engine::repeats::{Repeats, canonical_job};
    let s = study(
        "[study]\nname = \"rep\"\nsamples = 3\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 0.3\nwindow = 0.15\n\
         [plant]\nalpha = 0.002\nsigma_meas = 1e-5\n\
         [sweep]\n\"plant.delay\" = [0.02, 0.04]\n\"controller.observer.omega_n\" = [20.0, 30.0, 40.0]\n\
         [random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n",
    );
    let want =
        mc_study::engine::cpu::run(&mc_study::engine::Batch::all(&s).unwrap(), 2, &|_| {}).unwrap();
    let nc = s.controllers.len() as u64;
    let pid = s
        .controllers
        .iter()
        .position(|c| *c == ControllerKind::PidPredictor)
        .unwrap() as u64;
    // The PID at cell 5 (delay 0.04, ωn 40), sample 1, repeats cell 1 (delay 0.04, ωn 20);
    // the ADRC there repeats nothing.
    assert_eq!(
        canonical_job(&s, (5 * 3 + 1) * nc + pid),
        (3 + 1) * nc + pid
    );
    assert_eq!(canonical_job(&s, (5 * 3 + 1) * nc), (5 * 3 + 1) * nc);
    // Chunks cut in order, or dealt round-robin as a run deals them (where a job can come
    // before the job it repeats).
    let cases = [
        (usize::MAX, 4usize, false),
        (2, 4, false),
        (usize::MAX, 18, false),
        (usize::MAX, 4, true),
        (usize::MAX, 5, true),
    ];
    let all = mc_study::study::jobs::Instances::all(s.n_instances());
    for (fresh_at, chunk, dealt) in cases {
        let mut per_chunk = Vec::new();
        let mut integrated = 0;
        let inst: Vec<u64> = (0..s.n_instances()).collect();
        let parts: Vec<Vec<u64>> = if dealt {
            mc_study::run::checkpoint::deal(all, chunk as u64)
                .iter()
                .map(|p| p.iter().collect())
                .collect()
        } else {
            inst.chunks(chunk).map(<[u64]>::to_vec).collect()
        };
        assert!(parts.iter().all(|p| p.len() <= chunk));
        // Dealt as a run deals them, a kept run is let go after the last chunk that may
        // copy it: by the end, none is kept, and none was let go too early.
        let mut rep = if dealt {
            Repeats::dealt(&s, all, parts.len() as u64)
        } else {
            Repeats::new(&s)
        };
        for (c, part) in parts.iter().enumerate() {
            if c == fresh_at {
                rep = Repeats::new(&s);
            }
            let jobs: Vec<u64> = part
                .iter()
                .flat_map(|&i| (0..nc).map(move |k| i * nc + k))
                .collect();
            per_chunk.push(
                rep.run(&s, &jobs, |todo| {
                    integrated += todo.len();
                    mc_study::engine::cpu::run(
                        &mc_study::engine::Batch::of(&s, todo).unwrap(),
                        2,
                        &|_| {},
                    )
                })
                .unwrap(),
            );
            rep.chunk_done(c);
        }
        if dealt {
            assert_eq!(
                rep.kept(),
                0,
                "chunks of {chunk}: runs kept after the last chunk"
            );
        }
        // Back in job order.
        let mut got = vec![mc_study::model::Metrics::default(); want.len()];
        for (part, runs) in parts.iter().zip(&per_chunk) {
            for (k, &i) in part.iter().enumerate() {
                for c in 0..nc as usize {
                    got[i as usize * nc as usize + c] = runs[k * nc as usize + c].clone();
                }
            }
        }
        assert_eq!(
            got, want,
            "chunks of {chunk}, fresh at {fresh_at}, dealt {dealt}"
        );
        // Of the PID's 18 runs, the 12 at ωn 30 and 40 repeat those at ωn 20 (a fresh
        // table after chunk 2 integrates some of them again).
        if fresh_at == usize::MAX {
            assert_eq!(
                integrated as u64,
                s.n_jobs() - 12,
                "chunks of {chunk}, dealt {dealt}"
            );
        } else {
            assert!(integrated as u64 > s.n_jobs() - 12);
        }
    }
    // The share the progress line's ETA expects to integrate.
    let share = mc_study::engine::repeats::integrated_share(&s);
    assert!((share * s.n_jobs() as f64 - (s.n_jobs() - 12) as f64).abs() < 1e-9);
}

#[test]
fn verify_refuses_result_lists_of_different_lengths() {
    use mc_study::analysis::verify::{compare, compare_distributions};
    let s = study(BASE);
    let want =
        mc_study::engine::cpu::run(&mc_study::engine::Batch::all(&s).unwrap(), 2, &|_| {}).unwrap();
    assert!(want.len() >= 4);
    // The same runs pass; a truncated list (its runs all equal to the reference) does not.
    assert!(compare(&want, &want, Some(&want)).pass);
    let short = &want[..want.len() - 1];
    let r = compare(short, &want, None);
    assert!(!r.pass, "{r}");
    assert_eq!(r.length_mismatch, Some((want.len() - 1, want.len())));
    assert!(r.to_string().contains("different numbers of runs"), "{r}");
    assert!(
        !compare(&want, &want, Some(short)).pass,
        "a truncated probe"
    );
    assert!(!compare_distributions(short, &want).pass);
}

/// The GPU's float32 algorithm, run on the CPU by its twin (`engine::step`, no adapter
/// needed), against the float64 engine on the paper's delay sweep (21 runs of 8 s): run
/// by run within `verify`'s tolerance, which a plain float32 port (2.1e-3) and the float32
/// build of the CPU model (3.0e-3) both exceed (docs/engines.md, GPU engine).
#[test]
fn gpu_algorithm_in_float32_keeps_the_reference_accuracy() {
    use mc_study::analysis::verify::{ATOL, RTOL, compare};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let s =
        mc_study::study::validate::load(&root.join("studies/paper_delay_sweep.toml"), &[]).unwrap();
    let batch = mc_study::engine::Batch::all(&s).unwrap();
    let (_, twin) = mc_study::engine::step::run(&batch);
    let want = mc_study::engine::cpu::run(&batch, 2, &|_| {}).unwrap();
    let r = compare(&twin, &want, None);
    eprintln!("{r}");
    assert!(r.pass, "{r}");
    assert_eq!(r.verdict_differs, 0);
    // And with room to spare: the largest difference is a tenth of the tolerance.
    for d in &r.metrics {
        assert!(d.max_rel < 0.1 * RTOL + ATOL, "{}: {:e}", d.name, d.max_rel);
    }
}
