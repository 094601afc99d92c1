//! Sharding: shards merged are byte-identical to an unsharded run; a missing, duplicated,
//! foreign or truncated shard is refused by name; the shard index comes from Slurm's or
//! Kubernetes' environment.

use std::path::Path;

use crate::common::{bin, run, stderr, write};

const STUDY: &str = "[study]\nname = \"sh\"\nseed = 3\nsamples = 5\n[sim]\nduration = 0.4\nwindow = 0.2\n[sweep]\n\"plant.delay\" = [0.02, 0.05]\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.003 }\n";

fn ok(args: &[&str]) {
    let o = run(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

fn shards(dir: &Path, study: &Path, n: u64) -> Vec<String> {
    (0..n)
        .map(|k| {
            let out = dir.join(format!("s{k}"));
            ok(&[
                "run",
                study.to_str().unwrap(),
                "--shard",
                &format!("{k}/{n}"),
                "--out",
                out.to_str().unwrap(),
            ]);
            out.to_str().unwrap().to_string()
        })
        .collect()
}

#[test]
fn merged_shards_are_byte_identical_to_an_unsharded_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "sh.toml", STUDY);
    let full = dir.path().join("full");
    ok(&["run", p.to_str().unwrap(), "--out", full.to_str().unwrap()]);
    for n in [2, 3] {
        let d = tempfile::tempdir_in(dir.path()).unwrap();
        let mut parts = shards(d.path(), &p, n);
        parts.reverse(); // any order
        let merged = d.path().join("merged");
        let mut args = vec!["merge"];
        args.extend(parts.iter().map(String::as_str));
        args.extend(["--out", merged.to_str().unwrap()]);
        ok(&args);
        for f in ["instances.csv", "cells.csv", "summary.json", "study.toml"] {
            assert_eq!(
                std::fs::read(full.join(f)).unwrap(),
                std::fs::read(merged.join(f)).unwrap(),
                "{f} differs after merging {n} shards"
            );
        }
        assert!(merged.join("report.md").is_file());
    }
}

#[test]
fn missing_duplicated_foreign_and_truncated_shards_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "sh.toml", STUDY);
    let s = shards(dir.path(), &p, 3);
    let out = dir.path().join("m");
    let merge = |parts: &[&str]| {
        let mut args = vec!["merge"];
        args.extend_from_slice(parts);
        args.extend(["--out", out.to_str().unwrap()]);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{parts:?} should fail");
        assert!(!out.exists(), "nothing may be written");
        stderr(&o)
    };
    assert!(merge(&[&s[0], &s[2]]).contains("shard 1 of 3 is missing"));
    assert!(merge(&[&s[0], &s[1], &s[1], &s[2]]).contains("shard 1 of 3 appears twice"));
    let other = write(
        dir.path(),
        "other.toml",
        &STUDY.replace("seed = 3", "seed = 4"),
    );
    let foreign = dir.path().join("foreign");
    ok(&[
        "run",
        other.to_str().unwrap(),
        "--shard",
        "1/3",
        "--out",
        foreign.to_str().unwrap(),
    ]);
    let e = merge(&[&s[0], foreign.to_str().unwrap(), &s[2]]);
    assert!(e.contains("foreign") && e.contains("another study"), "{e}");
    let csv = Path::new(&s[2]).join("instances.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(
        &csv,
        text.lines().take(4).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    crate::common::forge_checksum(Path::new(&s[2]));
    let e = merge(&[&s[0], &s[1], &s[2]]);
    assert!(e.contains("s2") && e.contains("truncated"), "{e}");
    let e = merge(&[dir.path().to_str().unwrap()]);
    assert!(e.contains("not an mc-study results folder"), "{e}");
}

#[test]
fn shard_index_from_slurm_and_kubernetes_environment() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "sh.toml", STUDY);
    let go = |env: &[(&str, &str)], spec: &str, out: &Path| {
        let mut c = bin();
        c.args([
            "run",
            p.to_str().unwrap(),
            "--shard",
            spec,
            "--out",
            out.to_str().unwrap(),
        ]);
        for k in [
            "SLURM_ARRAY_TASK_ID",
            "SLURM_ARRAY_TASK_MIN",
            "SLURM_ARRAY_TASK_COUNT",
            "JOB_COMPLETION_INDEX",
        ] {
            c.env_remove(k);
        }
        c.envs(env.iter().copied());
        c.output().unwrap()
    };
    let shard_of = |out: &Path| {
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap())
                .unwrap();
        (
            m["shard"]["index"].as_u64().unwrap(),
            m["shard"]["count"].as_u64().unwrap(),
        )
    };
    // Slurm arrays may start at 1: the index is relative to SLURM_ARRAY_TASK_MIN.
    let a = dir.path().join("a");
    let o = go(
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ],
        "slurm",
        &a,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shard_of(&a), (2, 4));
    let b = dir.path().join("b");
    let o = go(&[("JOB_COMPLETION_INDEX", "1")], "k8s/3", &b);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shard_of(&b), (1, 3));
    let c = dir.path().join("c");
    let o = go(&[], "slurm", &c);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("SLURM_ARRAY_TASK_ID is not set"),
        "{}",
        stderr(&o)
    );
    for bad in ["3/3", "x/2", "2"] {
        let o = go(&[], bad, &c);
        assert_eq!(o.status.code(), Some(2), "--shard {bad}");
    }
    assert!(!c.exists());
}

/// AWS Batch array jobs: `--shard aws/N` takes K from `AWS_BATCH_JOB_ARRAY_INDEX`, and says
/// so when it is missing.
#[test]
fn shard_index_from_aws_batch_environment() {
    use mc_study::run::plan::parse_shard;
    let env = |k: &str| (k == "AWS_BATCH_JOB_ARRAY_INDEX").then(|| "3".to_string());
    assert_eq!(parse_shard("aws/8", &env).unwrap(), (3, 8));
    let e = parse_shard("aws/3", &env).unwrap_err().to_string();
    assert!(e.contains("shard 3 of 3 does not exist"), "{e}");
    let e = parse_shard("aws/8", &|_| None).unwrap_err().to_string();
    assert!(e.contains("AWS_BATCH_JOB_ARRAY_INDEX is not set"), "{e}");
    let e = parse_shard("aws", &env).unwrap_err().to_string();
    assert!(e.contains("aws/N"), "{e}");
}

/// The HTCondor submit files' command lines, with their macros filled in as HTCondor
/// would, run shards that merge into the unsharded run's table (HTCondor itself is not
/// installed here; this checks the commands the files give it).
#[test]
fn htcondor_submit_files_run_shards_that_merge() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let args_of = |file: &str| -> String {
        let text = std::fs::read_to_string(root.join("studies/htcondor").join(file)).unwrap();
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with("arguments"))
            .expect("an arguments line");
        let v = line.split_once('=').unwrap().1.trim();
        v.trim_matches('"').to_string()
    };
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "sh.toml", STUDY);
    let n = 3;
    for k in 0..n {
        let a = args_of("array.sub")
            .replace("$(STUDY)", p.to_str().unwrap())
            .replace("$(Process)", &k.to_string())
            .replace("$(N)", &n.to_string())
            .replace("$(request_cpus)", "1");
        let o = bin()
            .args(a.split_whitespace())
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{a}: {}", stderr(&o));
    }
    let name = mc_study::study::validate::load(&p, &[]).unwrap().name;
    let m = args_of("merge.sub")
        .replace("$(MC_STUDY)", env!("CARGO_BIN_EXE_mc-study"))
        .replace("$(NAME)", &name)
        .replace("$(N)", &n.to_string());
    let script = m
        .strip_prefix("-c '")
        .and_then(|s| s.strip_suffix('\''))
        .expect("-c '…'");
    let o = std::process::Command::new("/bin/sh")
        .args(["-c", script])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{script}: {}", stderr(&o));
    let whole = dir.path().join("whole");
    let o = bin()
        .args(["run", p.to_str().unwrap(), "--out", whole.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let merged = dir.path().join("results").join(&name);
    assert_eq!(
        std::fs::read(merged.join("instances.csv")).unwrap(),
        std::fs::read(whole.join("instances.csv")).unwrap()
    );
}
