//! Interruption and resumption: Ctrl-C (SIGINT) stops after the running chunk and says how
//! to resume; SIGKILL at any point leaves only whole chunks; `--resume` ends with exactly
//! the per-run table (`instances.csv`, or `instances.parquet`) of an uninterrupted run, and
//! refuses a changed study.

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{bin, run, stderr, write};

const STUDY: &str = "[study]\nname = \"rs\"\nseed = 5\nsamples = 40\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 3.0\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.003 }\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n";

fn chunks(partial: &Path) -> usize {
    std::fs::read_dir(partial).map_or(0, |d| {
        d.filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".csv")
        })
        .count()
    })
}

/// Starts a run (with `more` arguments) and waits until `k` chunks are saved; returns
/// the child.
fn start_and_wait(study: &Path, out: &Path, k: usize, more: &[&str]) -> std::process::Child {
    let child = bin()
        .args([
            "run",
            study.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--chunk",
            "2",
            "--threads",
            "2",
        ])
        .args(more)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let partial = out.with_file_name(format!(
        "{}.partial",
        out.file_name().unwrap().to_string_lossy()
    ));
    let t0 = Instant::now();
    while chunks(&partial) < k {
        assert!(t0.elapsed() < Duration::from_secs(60), "no progress");
        std::thread::sleep(Duration::from_millis(2));
    }
    child
}

/// The per-run table of an uninterrupted run, written as `table` ("csv", "parquet").
fn reference(dir: &Path, study: &Path, table: &str) -> Vec<u8> {
    let out = dir.join("full");
    let o = run(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--instances",
        table,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read(out.join(format!("instances.{table}"))).unwrap()
}

#[test]
fn ctrl_c_stops_after_the_chunk_and_resume_completes_identically() {
    ctrl_c_and_resume("csv");
}

#[test]
fn ctrl_c_and_resume_complete_identically_with_a_parquet_table() {
    ctrl_c_and_resume("parquet");
}

fn ctrl_c_and_resume(table: &str) {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "rs.toml", STUDY);
    let want = reference(dir.path(), &p, table);
    let out = dir.path().join("int");
    let child = start_and_wait(&p, &out, 2, &["--instances", table]);
    let ok = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains("interrupted") && err.contains("--resume"),
        "{err}"
    );
    assert!(!out.exists(), "no results folder before the run completes");
    // Another chunk size would cut the study differently from the saved chunks: refused.
    let o = run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk",
        "3",
        "--resume",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("checkpointed in chunks of 2 instances, not 3"),
        "{}",
        stderr(&o)
    );
    // The command the interruption printed (no --chunk: the checkpoint records it).
    let again = err
        .lines()
        .skip_while(|l| !l.starts_with("interrupted"))
        .nth(1)
        .expect("the resume command")
        .trim()
        .to_string();
    assert!(!again.contains("--chunk"), "{again}");
    // It names the table's form where it is not the default.
    assert_eq!(
        again.contains(&format!("--instances {table}")),
        table != "csv",
        "{again}"
    );
    let o = run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
        "--instances",
        table,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // It says where it continues: the chunks saved before the interruption.
    let saved = err
        .lines()
        .find_map(|l| l.strip_prefix("interrupted: "))
        .and_then(|l| l.split_whitespace().next())
        .expect("how many chunks the interruption saved")
        .to_string();
    let resumed = stderr(&o);
    assert!(
        resumed.contains(&format!(
            "resuming from {}",
            dir.path().join("int.partial").display()
        )) && resumed.contains(&format!(": {saved} of ")),
        "{resumed}"
    );
    assert_eq!(
        std::fs::read(out.join(format!("instances.{table}"))).unwrap(),
        want
    );
    assert!(
        !dir.path().join("int.partial").exists(),
        "the checkpoint is removed at the end"
    );
}

#[test]
fn sigkill_at_several_points_loses_only_the_running_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "rs.toml", STUDY);
    let want = reference(dir.path(), &p, "csv");
    for (i, k) in [1usize, 4, 9].into_iter().enumerate() {
        let out = dir.path().join(format!("k{i}"));
        let mut child = start_and_wait(&p, &out, k, &[]);
        child.kill().unwrap();
        child.wait().unwrap();
        let partial = dir.path().join(format!("k{i}.partial"));
        // Every saved chunk is whole: it parses with the right number of rows.
        for e in std::fs::read_dir(&partial).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().to_string();
            if name.starts_with("chunk-") && name.ends_with(".csv") {
                let text = std::fs::read_to_string(partial.join(&name)).unwrap();
                assert_eq!(text.lines().count(), 1 + 2 * 3, "{name} is not whole");
            }
        }
        let o = run(&[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--chunk",
            "2",
            "--resume",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(
            std::fs::read(out.join("instances.csv")).unwrap(),
            want,
            "after SIGKILL at chunk {k}"
        );
    }
}

#[test]
fn resume_refuses_a_changed_study_and_a_missing_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "rs.toml", STUDY);
    let out = dir.path().join("int");
    let o = run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nothing to resume"), "{}", stderr(&o));
    let mut child = start_and_wait(&p, &out, 1, &[]);
    child.kill().unwrap();
    child.wait().unwrap();
    let o = run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
        "--set",
        "study.seed=6",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("different study"), "{}", stderr(&o));
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--resume") && stderr(&o).contains("--force"),
        "{}",
        stderr(&o)
    );
}
