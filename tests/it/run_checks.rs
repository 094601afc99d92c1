//! The run layer (`src/run`) called directly, without the binary: shard parsing from a
//! given environment, chunk sizing, a stop request between chunks and the resume that
//! completes identically, and the merged manifest's arithmetic.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use mc_study::run::Backend;
use mc_study::run::cli::{Integrate, RunArgs, StudyFile};
use mc_study::run::execute::{Outcome, execute};
use mc_study::run::plan::{default_chunk, parse_shard, resume_command};

use crate::common::write;

fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
    move |k| {
        vars.iter()
            .find(|(n, _)| *n == k)
            .map(|(_, v)| v.to_string())
    }
}

#[test]
fn shards_are_parsed_from_the_given_environment() {
    let none = env(&[]);
    assert_eq!(parse_shard("2/5", &none).unwrap(), (2, 5));
    for bad in ["5/5", "0/0", "x/2", "3", "1/-2"] {
        assert!(parse_shard(bad, &none).is_err(), "{bad}");
    }
    // Slurm arrays may start anywhere: the index is relative to the first task.
    let slurm = env(&[
        ("SLURM_ARRAY_TASK_ID", "7"),
        ("SLURM_ARRAY_TASK_MIN", "5"),
        ("SLURM_ARRAY_TASK_COUNT", "4"),
    ]);
    assert_eq!(parse_shard("slurm", &slurm).unwrap(), (2, 4));
    // `--array=1-15:2`: tasks 1, 3, …, 15 are shards 0 … 7.
    let stepped = env(&[
        ("SLURM_ARRAY_TASK_ID", "5"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_STEP", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "8"),
    ]);
    assert_eq!(parse_shard("slurm", &stepped).unwrap(), (2, 8));
    let off_grid = env(&[
        ("SLURM_ARRAY_TASK_ID", "4"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_STEP", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "8"),
    ]);
    assert!(parse_shard("slurm", &off_grid).is_err());
    let e = parse_shard("slurm", &none).unwrap_err().to_string();
    assert!(e.contains("SLURM_ARRAY_TASK_ID is not set"), "{e}");
    let below = env(&[
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_MIN", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "4"),
    ]);
    assert!(parse_shard("slurm", &below).is_err());
    let k8s = env(&[("JOB_COMPLETION_INDEX", "3")]);
    assert_eq!(parse_shard("k8s/8", &k8s).unwrap(), (3, 8));
    assert!(
        parse_shard("k8s/3", &k8s).is_err(),
        "index 3 of 3 does not exist"
    );
}

#[test]
fn chunks_are_a_hundredth_of_the_run_and_fill_a_hardware_gpu() {
    // 8 s runs (80 000 steps): a chunk is at least 2^27 instance-steps, 560 instances of 3.
    assert_eq!(default_chunk(10, 3, 80_000, false), 560);
    assert_eq!(default_chunk(100_000, 3, 80_000, false), 1000);
    // 0.5 s runs: 26 844 instances, so 4 000 of them are one chunk.
    assert_eq!(default_chunk(4_000, 1, 5_000, false), 26_844);
    // 2^18 = 262 144 runs at least on a hardware GPU: 87 382 instances of 3 controllers
    // (262 146 runs; one fewer would be 262 143).
    assert_eq!(default_chunk(100_000, 3, 80_000, true), 87_382);
    // At most 2^16 runs held by a chunk, unless that would make more than 4096 chunks,
    // however short the runs.
    assert_eq!(default_chunk(100_000_000, 1, 80_000, false), 65_536);
    assert_eq!(default_chunk(10_000_000, 1, 100, false), 65_536);
    assert_eq!(default_chunk(100_000_000, 4, 80_000, false), 24_415);
    assert_eq!(default_chunk(10_000_000_000, 1, 80_000, false), 2_441_407);
}

/// A run's memory does not grow with its runs: the scale study at 20 000 and at 200 000
/// runs peaks within a few MiB (holding the larger one's runs would take 27 MB more, its
/// `instances.csv` 57 MB), and the disk estimate a run checks first is near the table it
/// writes.
#[test]
fn peak_memory_does_not_grow_with_the_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let run = |samples: u64| -> (f64, u64) {
        let out = dir.path().join(format!("s{samples}"));
        let o = crate::common::run(&[
            "run",
            root.join("studies/scale.toml").to_str().unwrap(),
            "--set",
            &format!("study.samples={samples}"),
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
            // What a run holds is bounded by its chunk (and a cell's runs), not its size:
            // the same chunk for both. The default chunk of these 100-step runs (2^27
            // instance-steps) would hold the whole of either run.
            "--chunk",
            "2000",
        ]);
        let err = crate::common::stderr(&o);
        assert!(o.status.success(), "{err}");
        let peak = err
            .split("peak memory ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|t| t.parse::<f64>().ok())
            .unwrap_or_else(|| panic!("no peak memory in: {err}"));
        let bytes = std::fs::metadata(out.join("instances.csv")).unwrap().len();
        (peak, bytes)
    };
    let (small, _) = run(200);
    let (large, bytes) = run(2000);
    assert!(
        large <= small + 12.0,
        "peak memory {small} MiB at 20 000 runs, {large} MiB at 200 000"
    );
    let s = mc_study::study::validate::load(
        &root.join("studies/scale.toml"),
        &["study.samples=2000".to_string()],
    )
    .unwrap();
    let est = (mc_study::run::plan::row_bytes(&s) * s.n_jobs()) as f64;
    let ratio = est / bytes as f64;
    assert!(
        (0.8..1.5).contains(&ratio),
        "estimated {est} bytes for a table of {bytes}"
    );
}

fn args(study: &Path, out: &Path) -> RunArgs {
    RunArgs {
        common: Integrate {
            file: StudyFile {
                study: study.to_path_buf(),
                sets: vec!["study.samples=6".into()],
            },
            out: Some(out.to_path_buf()),
            backend: Backend::Cpu,
            adapter: None,
            threads: 2,
            force: false,
            resume: false,
        },
        shard: None,
        chunk: Some(4),
        instances: mc_study::results::rows::Format::Csv,
    }
}

const STUDY: &str = "[study]\nname = \"direct\"\nsamples = 3\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 0.2\nwindow = 0.1\n[sweep]\n\"plant.delay\" = [0.02, 0.04]\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n";

#[test]
fn a_stop_request_ends_after_a_chunk_and_the_resume_completes_identically() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "s.toml", STUDY);
    // Uninterrupted.
    let whole = dir.path().join("whole");
    let a = args(&study, &whole);
    match execute(&a, &AtomicBool::new(false)).unwrap() {
        Outcome::Done { out } => assert_eq!(out, whole),
        o => panic!("{o:?}"),
    }
    // Stopped: the flag is already set, so the run ends after its first chunk.
    let cut = dir.path().join("cut");
    let b = args(&study, &cut);
    let resume = match execute(&b, &AtomicBool::new(true)).unwrap() {
        Outcome::Interrupted { resume } => resume,
        o => panic!("{o:?}"),
    };
    assert_eq!(resume, resume_command(&b));
    assert!(resume.contains("--resume") && resume.contains("--set study.samples=6"));
    assert!(
        !resume.contains("--backend"),
        "the default engine: {resume}"
    );
    // On another engine and table, the command resumes with them.
    let mut g = args(&study, &cut);
    g.common.backend = Backend::Gpu;
    g.common.adapter = Some("llvmpipe".into());
    g.instances = mc_study::results::rows::Format::Parquet;
    let again = resume_command(&g);
    assert!(
        again.contains(" --backend gpu")
            && again.contains(" --adapter llvmpipe")
            && again.contains(" --instances parquet"),
        "{again}"
    );
    assert!(!cut.exists(), "no results folder before the run completes");
    let partial = dir.path().join("cut.partial");
    assert!(partial.join("chunk-000000.csv").is_file());
    assert!(!partial.join("chunk-000001.csv").exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(partial.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["finished_instances"], 4);
    assert_eq!(summary["of_instances"], 12);
    // Resumed (without --chunk: the checkpoint records it) to the same bytes.
    let mut c = RunArgs { chunk: None, ..b };
    c.common.resume = true;
    match execute(&c, &AtomicBool::new(false)).unwrap() {
        Outcome::Done { out } => assert_eq!(out, cut),
        o => panic!("{o:?}"),
    }
    assert!(
        !partial.exists(),
        "the checkpoint goes when the run completes"
    );
    for f in [
        "instances.csv",
        "cells.csv",
        "summary.json",
        "linear_stability.json",
    ] {
        assert_eq!(
            std::fs::read(cut.join(f)).unwrap(),
            std::fs::read(whole.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn merged_manifests_add_up() {
    let s = crate::common::study(STUDY);
    let m = |wall: f64, copied: u64, backend: &str, started: u64| {
        serde_json::json!({
            "wall_s": wall, "copied_runs": copied, "backend": backend,
            "started_unix_s": started, "git_commit": "abc", "threads": 2, "precision": "f64",
        })
    };
    let info = mc_study::run::merge::merged_info(
        &s,
        &[
            m(1.5, 2, "cpu", 100),
            m(2.5, 1, "gpu: x", 90),
            m(1.0, 0, "cpu", 95),
        ],
        mc_study::results::rows::Format::Csv,
    );
    assert_eq!(info.wall_s, 5.0);
    assert_eq!(info.copied_runs, 3);
    assert_eq!(info.backend, "cpu + gpu: x");
    assert_eq!(info.started_unix_s, 90);
    // The rate counts the integrated runs only: (18 − 3) runs of 2000 steps in 5 s.
    assert_eq!(s.n_jobs(), 18);
    assert_eq!(info.instance_steps_per_s, 15.0 * 2000.0 / 5.0);
}

/// A run's chunks: the instances dealt round-robin, none larger than asked, every instance
/// in exactly one (a shard's instances too, and a shard's chunks).
#[test]
fn chunks_are_dealt_round_robin() {
    use mc_study::run::checkpoint::deal;
    use mc_study::study::jobs::Instances;
    let list =
        |d: Vec<Instances>| -> Vec<Vec<u64>> { d.iter().map(|p| p.iter().collect()).collect() };
    let inst = Instances {
        start: 100,
        step: 1,
        len: 10,
    };
    let all: Vec<u64> = (100..110).collect();
    assert_eq!(
        list(deal(inst, 3)),
        vec![
            vec![100, 104, 108],
            vec![101, 105, 109],
            vec![102, 106],
            vec![103, 107]
        ]
    );
    assert_eq!(list(deal(inst, 10)), vec![all.clone()]);
    assert_eq!(list(deal(inst, 100)), vec![all.clone()]);
    assert_eq!(list(deal(Instances::all(0), 4)), vec![Vec::<u64>::new()]);
    // Shard 1 of 3 of 11 instances, in chunks of 2.
    let shard = Instances::all(11).every(1, 3);
    assert_eq!(shard.iter().collect::<Vec<_>>(), vec![1, 4, 7, 10]);
    assert_eq!(list(deal(shard, 2)), vec![vec![1, 7], vec![4, 10]]);
}
