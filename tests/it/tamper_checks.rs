//! Tampered results: random mutations of a results folder, shard folders and a checkpoint
//! (values, rows, columns, truncation, the manifest, study.toml), fed to `report`, `merge`
//! and `run --resume`. Each must end in a clear error that names the tampered file, or a
//! correct result; never a panic, a hang (60 s) or a changed input file.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

use crate::common::{bin, run, stderr, write};

const STUDY: &str = "[study]\nname = \"tamper\"\nsamples = 2\nseed = 3\ncontrollers = [\"adrc_predictor\", \"adrc\"]\n[sim]\nduration = 0.3\nwindow = 0.15\n[plant]\ndelay = 0.02\n[sweep]\n\"plant.delay\" = [0.01, 0.05]\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n";

/// Runs the tool with a deadline.
fn run_within(args: &[&str], secs: u64) -> Output {
    let mut child = bin()
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            panic!("`mc-study {}` hung (over {secs} s)", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// A deterministic stream of uniforms in [0, 1).
struct Rand(u64);
impl Rand {
    fn next(&mut self) -> f64 {
        self.0 += 1;
        mc_study::rng::uniform2(7, self.0, 1, 0)[0]
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

/// One random mutation of CSV text; its description.
fn mutate_csv(text: &str, r: &mut Rand) -> (String, String) {
    let mut rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let (nr, nc) = (rows.len(), rows[0].len());
    let what = match r.below(7) {
        0 | 1 => {
            let (i, j) = (1 + r.below(nr - 1), r.below(nc));
            let bad = [
                "nan", "inf", "-1", "1e400", "x", "", "-0.5", "1e308", "5e-324", "true",
            ];
            let v = bad[r.below(bad.len())];
            let d = format!("row {i} column {} := `{v}`", rows[0][j]);
            rows[i][j] = v.to_string();
            d
        }
        2 => {
            let i = 1 + r.below(nr - 1);
            rows.remove(i);
            format!("row {i} deleted")
        }
        3 => {
            let i = 1 + r.below(nr - 1);
            let row = rows[i].clone();
            rows.insert(i, row);
            format!("row {i} duplicated")
        }
        4 => {
            let (a, b) = (1 + r.below(nr - 1), 1 + r.below(nr - 1));
            rows.swap(a, b);
            format!("rows {a} and {b} swapped")
        }
        5 => {
            let j = r.below(nc);
            let d = format!("column {} deleted", rows[0][j]);
            for row in &mut rows {
                row.remove(j);
            }
            d
        }
        _ => {
            let joined: String = rows.iter().map(|r| r.join(",") + "\n").collect();
            let at = r.below(joined.len());
            return (joined[..at].to_string(), format!("truncated at byte {at}"));
        }
    };
    (rows.iter().map(|r| r.join(",") + "\n").collect(), what)
}

fn mutate_manifest(text: &str, r: &mut Rand) -> (String, String) {
    let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
    match r.below(4) {
        0 => ("[1, 2]".into(), "an array".into()),
        1 => {
            let keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            let k = keys[r.below(keys.len())].clone();
            v.as_object_mut().unwrap().remove(&k);
            (v.to_string(), format!("`{k}` removed"))
        }
        2 => {
            let keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            let k = keys[r.below(keys.len())].clone();
            v[&k] = serde_json::json!(-1.5);
            (v.to_string(), format!("`{k}` := -1.5"))
        }
        _ => (text[..r.below(text.len())].to_string(), "truncated".into()),
    }
}

fn snapshot(dir: &Path, names: &[&str]) -> Vec<(String, Vec<u8>)> {
    names
        .iter()
        .map(|n| {
            (
                n.to_string(),
                std::fs::read(dir.join(n)).unwrap_or_default(),
            )
        })
        .collect()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// The outcome is a clear error naming `file`, or success; inputs unchanged.
fn judge(o: &Output, file: &str, what: &str, inputs_before: &[(String, Vec<u8>)], dir: &Path) {
    let err = stderr(o);
    assert!(!err.contains("panicked"), "{what}: a panic:\n{err}");
    match o.status.code() {
        Some(0) => {}
        Some(2) => assert!(
            err.contains(file),
            "{what}: the error does not name {file}:\n{err}"
        ),
        c => panic!("{what}: exit {c:?}:\n{err}"),
    }
    assert_eq!(
        snapshot(
            dir,
            &inputs_before
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
        ),
        inputs_before,
        "{what}: an input file changed"
    );
}

#[test]
fn tampered_results_folders_shards_and_checkpoints_never_panic_hang_or_change_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let study = write(tmp.path(), "s.toml", STUDY);
    let sp = study.to_str().unwrap();
    let base = tmp.path().join("base");
    assert!(
        run(&["run", sp, "--out", base.to_str().unwrap()])
            .status
            .success()
    );
    let shards: Vec<PathBuf> = (0..2)
        .map(|k| tmp.path().join(format!("shard{k}")))
        .collect();
    for (k, d) in shards.iter().enumerate() {
        let o = run(&[
            "run",
            sp,
            "--shard",
            &format!("{k}/2"),
            "--out",
            d.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let full = std::fs::read_to_string(base.join("instances.csv")).unwrap();
    let mut r = Rand(0);
    let mut errors = 0;
    let cases = 60;
    for case in 0..cases {
        let work = tmp.path().join(format!("case{case}"));
        match case % 3 {
            // `report` on a tampered results folder.
            0 => {
                let dir = work.join("res");
                copy_dir(&base, &dir);
                let (file, (text, what)) = match r.below(3) {
                    0 | 1 => ("instances.csv", mutate_csv(&full, &mut r)),
                    _ => (
                        "manifest.json",
                        mutate_manifest(
                            &std::fs::read_to_string(dir.join("manifest.json")).unwrap(),
                            &mut r,
                        ),
                    ),
                };
                std::fs::write(dir.join(file), &text).unwrap();
                // The table's checksum made to match: the row checks behind it are tested.
                if file == "instances.csv" {
                    crate::common::forge_checksum(&dir);
                }
                let before = snapshot(&dir, &["instances.csv", "manifest.json", "study.toml"]);
                let o = run_within(&["report", dir.to_str().unwrap()], 60);
                errors += usize::from(o.status.code() == Some(2));
                judge(&o, file, &format!("report, {file} {what}"), &before, &dir);
            }
            // `merge` with one tampered shard.
            1 => {
                let ds: Vec<PathBuf> = shards
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let d = work.join(format!("shard{k}"));
                        copy_dir(s, &d);
                        d
                    })
                    .collect();
                let k = r.below(2);
                let text = std::fs::read_to_string(ds[k].join("instances.csv")).unwrap();
                let (text, what) = mutate_csv(&text, &mut r);
                std::fs::write(ds[k].join("instances.csv"), &text).unwrap();
                crate::common::forge_checksum(&ds[k]);
                let before = snapshot(&ds[k], &["instances.csv", "manifest.json", "study.toml"]);
                let out = work.join("merged");
                let o = run_within(
                    &[
                        "merge",
                        ds[0].to_str().unwrap(),
                        ds[1].to_str().unwrap(),
                        "--out",
                        out.to_str().unwrap(),
                    ],
                    60,
                );
                errors += usize::from(o.status.code() == Some(2));
                judge(
                    &o,
                    "instances.csv",
                    &format!("merge, shard {k} {what}"),
                    &before,
                    &ds[k],
                );
                if o.status.code() == Some(2) {
                    assert!(!out.exists(), "merge failed but wrote {}", out.display());
                }
            }
            // `run --resume` from a checkpoint with a tampered chunk.
            _ => {
                let out = work.join("res");
                let partial = work.join("res.partial");
                std::fs::create_dir_all(&partial).unwrap();
                std::fs::write(partial.join(".mc-study"), "mc-study checkpoint\n").unwrap();
                std::fs::copy(base.join("study.toml"), partial.join("study.toml")).unwrap();
                std::fs::write(partial.join("chunk.txt"), "2\n").unwrap();
                std::fs::write(partial.join("engine.txt"), "cpu float64\n").unwrap();
                // Chunk 0 of 4 instances in chunks of 2 holds instances 0 and 2.
                let lines: Vec<&str> = full.lines().collect();
                let mut chunk = format!("{}\n", lines[0]);
                for l in &lines[1..] {
                    let i: u64 = l.split(',').next().unwrap().parse().unwrap();
                    if i.is_multiple_of(2) {
                        chunk.push_str(l);
                        chunk.push('\n');
                    }
                }
                let (text, what) = mutate_csv(&chunk, &mut r);
                std::fs::write(partial.join("chunk-000000.csv"), &text).unwrap();
                crate::common::forge_chunk_crc(&partial.join("chunk-000000.csv"));
                let before = snapshot(&partial, &["chunk-000000.csv", "study.toml", "chunk.txt"]);
                let o = run_within(&["run", sp, "--out", out.to_str().unwrap(), "--resume"], 60);
                errors += usize::from(o.status.code() == Some(2));
                let err = stderr(&o);
                assert!(!err.contains("panicked"), "resume, {what}: {err}");
                match o.status.code() {
                    Some(0) => assert_eq!(
                        std::fs::read_to_string(out.join("instances.csv")).unwrap(),
                        full,
                        "resume, {what}: accepted, and the result is wrong"
                    ),
                    Some(2) => {
                        assert!(err.contains("chunk-000000.csv"), "resume, {what}: {err}");
                        assert_eq!(
                            snapshot(&partial, &["chunk-000000.csv", "study.toml", "chunk.txt"]),
                            before,
                            "resume, {what}: the checkpoint changed"
                        );
                    }
                    c => panic!("resume, {what}: exit {c:?}: {err}"),
                }
            }
        }
    }
    // Most mutations are errors (a few, like swapping two equal rows, change nothing).
    assert!(
        errors * 3 >= cases * 2,
        "only {errors} of {cases} mutations were refused"
    );
}

/// The named cases: each is refused, and says where.
#[test]
fn tampered_values_are_refused_with_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let study = write(tmp.path(), "s.toml", STUDY);
    let base = tmp.path().join("base");
    assert!(
        run(&[
            "run",
            study.to_str().unwrap(),
            "--out",
            base.to_str().unwrap()
        ])
        .status
        .success()
    );
    let full = std::fs::read_to_string(base.join("instances.csv")).unwrap();
    let head: Vec<&str> = full.lines().next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let edit = |c: usize, v: &str| -> String {
        let mut lines: Vec<String> = full.lines().map(str::to_string).collect();
        let mut cells: Vec<String> = lines[1].split(',').map(str::to_string).collect();
        cells[c] = v.to_string();
        lines[1] = cells.join(",");
        lines.join("\n") + "\n"
    };
    for (c, v, words) in [
        (
            col("ub"),
            "nan",
            "line 2: column ub: `nan` is not a valid value",
        ),
        (
            col("ub"),
            "-1",
            "line 2: column ub: `-1` is not a valid value",
        ),
        (
            col("ub"),
            "inf",
            "line 2: column ub: `inf` is not a valid value",
        ),
        (col("sat_frac"), "2", "line 2: column sat_frac"),
        (col("plant.m2"), "0.6", "line 2: column plant.m2"),
        (
            col("ub"),
            "",
            "line 2: column ub: empty for a run that did not diverge",
        ),
    ] {
        let dir = tmp.path().join(format!("c{c}{v}"));
        copy_dir(&base, &dir);
        std::fs::write(dir.join("instances.csv"), edit(c, v)).unwrap();
        crate::common::forge_checksum(&dir);
        let o = run_within(&["report", dir.to_str().unwrap()], 60);
        assert_eq!(o.status.code(), Some(2), "{v}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("instances.csv") && stderr(&o).contains(words),
            "{}",
            stderr(&o)
        );
    }
    // A study.toml edited after the run would relabel the data.
    let dir = tmp.path().join("edited");
    copy_dir(&base, &dir);
    let t = std::fs::read_to_string(dir.join("study.toml")).unwrap();
    std::fs::write(dir.join("study.toml"), t.replace("seed = 3", "seed = 4")).unwrap();
    let o = run_within(&["report", dir.to_str().unwrap()], 60);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("study.toml: differs from the study"),
        "{}",
        stderr(&o)
    );
    // A bound no bounded run reaches (beyond sim.e_fail) is refused.
    let dir = tmp.path().join("x1e308");
    copy_dir(&base, &dir);
    std::fs::write(dir.join("instances.csv"), edit(col("ub"), "1e308")).unwrap();
    crate::common::forge_checksum(&dir);
    let o = run_within(&["report", dir.to_str().unwrap()], 60);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("did not diverge"), "{}", stderr(&o));
    // Extreme but valid values (ub at the threshold itself, a joint's bound the smallest
    // double) are drawn, in bounded time.
    for (c, v) in [("ub", "1"), ("ub_1", "5e-324")] {
        let dir = tmp.path().join(format!("x{v}"));
        copy_dir(&base, &dir);
        std::fs::write(dir.join("instances.csv"), edit(col(c), v)).unwrap();
        crate::common::forge_checksum(&dir);
        let o = run_within(&["report", dir.to_str().unwrap()], 60);
        assert!(o.status.success(), "{v}: {}", stderr(&o));
    }
}
