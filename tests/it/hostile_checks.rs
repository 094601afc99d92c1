//! What a careless or hostile user cannot do: replace or delete anything the tool did not
//! write (`--force` or not), write one output from two processes, overwrite a study file
//! with a trace. Each case failed before the folder marker and the lock.

use std::path::Path;

use crate::common::{bin, run, stderr, write};

const TINY: &str = "[study]\nname = \"tiny\"\nsamples = 2\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\nwindow = 0.1\n";

/// Runs the tool, expects exit 2 with `words` in the error, and returns the error.
fn fails_with(args: &[&str], words: &str) -> String {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(words), "no `{words}` in:\n{err}");
    err
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

#[test]
fn force_never_replaces_a_folder_or_file_the_tool_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", TINY);
    // A user's own folder.
    let mine = dir.path().join("thesis");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("chapter1.tex"), "precious").unwrap();
    fails_with(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            mine.to_str().unwrap(),
            "--force",
        ],
        "is not a folder mc-study wrote",
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("chapter1.tex")).unwrap(),
        "precious"
    );
    // The study file itself.
    fails_with(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            p.to_str().unwrap(),
            "--force",
        ],
        "is a file, not a folder",
    );
    assert_eq!(std::fs::read_to_string(&p).unwrap(), TINY);
    // `.` and `/` name no folder to write.
    for out in [".", "/"] {
        let o = run(&["run", p.to_str().unwrap(), "--out", out, "--force"]);
        assert_eq!(o.status.code(), Some(2), "{out}");
        assert!(
            stderr(&o).contains("does not name a folder"),
            "{}",
            stderr(&o)
        );
    }
    // Nothing was left behind by any of these.
    assert_eq!(listing(dir.path()), ["s.toml", "thesis"]);
    // A stability folder is not a results folder, nor the reverse.
    let st = dir.path().join("st");
    let o = run(&[
        "stability",
        p.to_str().unwrap(),
        "--out",
        st.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    fails_with(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            st.to_str().unwrap(),
            "--force",
        ],
        "is a stability folder, not a results folder",
    );
    // `report` writes only into a results folder.
    let o = run(&["report", mine.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(listing(&mine), ["chapter1.tex"]);
}

#[test]
fn a_run_never_deletes_a_checkpoint_it_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", TINY);
    // results/foo.partial happens to be another study's finished results folder.
    let other = write(dir.path(), "o.toml", &TINY.replace("tiny", "other"));
    let out = dir.path().join("foo");
    let partial = dir.path().join("foo.partial");
    let o = run(&[
        "run",
        other.to_str().unwrap(),
        "--out",
        partial.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(partial.join("instances.csv")).unwrap();
    fails_with(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--force",
        ],
        "not a checkpoint mc-study wrote",
    );
    assert_eq!(
        std::fs::read(partial.join("instances.csv")).unwrap(),
        before
    );
    assert!(!out.exists());
}

#[test]
fn a_second_process_on_the_same_output_is_refused_and_names_the_first() {
    let dir = tempfile::tempdir().unwrap();
    // Long enough to still be running when the second starts.
    let slow = write(
        dir.path(),
        "slow.toml",
        "[study]\nname = \"slow\"\nsamples = 64\n[sim]\nduration = 4.0\n",
    );
    let fast = write(dir.path(), "fast.toml", TINY);
    let out = dir.path().join("res");
    let mut first = bin()
        .args([
            "run",
            slow.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--chunk",
            "8",
        ])
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let lock = dir.path().join(".res.lock");
    let t0 = std::time::Instant::now();
    while !(lock.exists() && std::fs::read_to_string(&lock).is_ok_and(|s| !s.is_empty())) {
        assert!(
            t0.elapsed().as_secs() < 60,
            "the first run never took its lock"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = run(&[
        "run",
        fast.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    let err = stderr(&o);
    let _ = first.kill();
    let _ = first.wait();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("another mc-study process (PID {})", first.id())),
        "{err}"
    );
    // The killed run left its lock file, but no lock: the next run goes ahead.
    assert!(lock.exists(), "a killed process leaves its lock file");
    let o = run(&[
        "run",
        fast.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    assert!(
        o.status.success(),
        "a stale lock file is in the way: {}",
        stderr(&o)
    );
    assert!(!lock.exists(), "a finished run removes its lock file");
    let inst = std::fs::read_to_string(out.join("instances.csv")).unwrap();
    assert_eq!(inst.lines().count(), 1 + 2, "only the second study's rows");
}

#[test]
fn sim_trace_never_overwrites_the_study_or_a_file_of_another_kind() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", TINY);
    fails_with(
        &["sim", p.to_str().unwrap(), "--trace", p.to_str().unwrap()],
        "must end in .csv",
    );
    let png = dir.path().join("out.png");
    let o = run(&["sim", p.to_str().unwrap(), "--trace", png.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let data = write(dir.path(), "data.csv", "a,b\n1,2\n");
    fails_with(
        &[
            "sim",
            p.to_str().unwrap(),
            "--trace",
            data.to_str().unwrap(),
        ],
        "not a trace mc-study wrote",
    );
    assert_eq!(std::fs::read_to_string(&data).unwrap(), "a,b\n1,2\n");
    assert_eq!(std::fs::read_to_string(&p).unwrap(), TINY);
    // A trace may replace an earlier trace, and its charts go beside it.
    let t = dir.path().join("t.csv");
    for _ in 0..2 {
        let o = run(&["sim", p.to_str().unwrap(), "--trace", t.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert!(dir.path().join("t.png").is_file() && dir.path().join("t.svg").is_file());
}

#[test]
fn report_replaces_its_charts_only_once_the_new_ones_are_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", TINY);
    let out = dir.path().join("res");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = listing(&out.join("charts"));
    let report = std::fs::read(out.join("report.md")).unwrap();
    // A report that cannot be drawn (the saved stability no longer fits the study) fails
    // and leaves the old report and charts as they were.
    let ls = out.join("linear_stability.json");
    let saved = std::fs::read(&ls).unwrap();
    std::fs::write(&ls, "{\"controllers\": []}").unwrap();
    let o = run(&["report", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(listing(&out.join("charts")), before);
    assert_eq!(std::fs::read(out.join("report.md")).unwrap(), report);
    std::fs::write(&ls, saved).unwrap();
    let o = run(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(out.join("report.md")).unwrap(), report);
    assert_eq!(listing(&out.join("charts")), before);
    // No temporary folder or lock file is left in the folder or beside it.
    assert!(
        listing(&out)
            .iter()
            .all(|f| !f.contains("tmp") && !f.contains("old")),
        "{:?}",
        listing(&out)
    );
    assert_eq!(listing(dir.path()), ["res", "s.toml"]);
}

/// Runs `validate` on `text` (or `run` with `args`) and expects exit 2 with `words`, fast.
fn refused(text: &str, extra: &[&str], words: &str) {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", text);
    let mut args = vec!["validate", p.to_str().unwrap()];
    args.extend(extra);
    let t0 = std::time::Instant::now();
    let o = run(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(words), "no `{words}` in:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(t0.elapsed().as_secs() < 10, "took {:?}", t0.elapsed());
}

#[test]
fn hostile_study_values_are_errors_not_panics_or_hangs() {
    let head = "[study]\nname = \"h\"\nsamples = 2\n";
    for (dist, field) in [
        (
            "{ dist = \"normal\", mean = nan, std = 0.1, min = 0.4, max = 0.8 }",
            "mean",
        ),
        ("{ dist = \"normal\", mean = 0.6, std = inf }", "std"),
        (
            "{ dist = \"lognormal\", mu = nan, sigma = 0.1, max = 0.8 }",
            "mu",
        ),
        ("{ dist = \"uniform\", min = -inf, max = 0.8 }", "min"),
    ] {
        refused(
            &format!("{head}[random]\n\"plant.m2\" = {dist}\n"),
            &[],
            &format!("field `{field}`: expected a finite number"),
        );
    }
    // A sweep too long to make is refused before it is made (it hung, or allocated 8 GB).
    for steps in ["10000000", "1000000000"] {
        refused(
            &format!(
                "{head}[sweep]\n\"plant.delay\" = {{ from = 0.0, to = 0.1, steps = {steps} }}\n"
            ),
            &[],
            "at most 1000000 values per axis",
        );
    }
    // Numbers in errors are short.
    refused(
        &format!("{head}[plant]\nm2 = 1e308\n"),
        &[],
        "1e308 is out of range",
    );
    // A --set value cannot smuggle in a second key.
    refused(
        head,
        &["--set", "study.samples=3\nstudy.seed=5"],
        "one TOML value on one line",
    );
}

#[test]
fn a_huge_file_a_huge_shard_count_and_bench_flags_are_clear_errors() {
    fails_with(&["validate", "/dev/zero"], "larger than 1024 KiB");
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", TINY);
    let out = dir.path().join("r");
    fails_with(
        &[
            "run",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--shard",
            "0/1000000000000",
        ],
        "use at most 2 shards",
    );
    let o = run(&["bench", "--instances", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).starts_with("error: bench --instances: "),
        "{}",
        stderr(&o)
    );
    assert_eq!(listing(dir.path()), ["s.toml"]);
}

/// Long delays make the linear loop's eigenproblems cubic in the delay line: past the
/// budget the run skips that analysis, says why and at what cost, and still reports.
#[test]
fn a_run_bounds_the_linear_analysis_of_long_delays_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "long.toml",
        "[study]\nname = \"long\"\nsamples = 1\ncontrollers = [\"adrc_predictor\", \"pid_predictor\"]\n[sim]\nduration = 0.2\n[controller]\nassumed_delay = \"true\"\n[sweep]\n\"plant.delay\" = { from = 1.5, to = 2.0, steps = 20 }\n",
    );
    let out = dir.path().join("res");
    let t0 = std::time::Instant::now();
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(t0.elapsed().as_secs() < 30, "took {:?}", t0.elapsed());
    let ls: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("linear_stability.json")).unwrap())
            .unwrap();
    let why = ls["skipped"].as_str().expect("skipped, with the reason");
    assert!(
        why.contains("would take about") && why.contains("2010 states"),
        "{why}"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("stability is not computed"), "{report}");
    // The report is rebuilt from the folder the same way.
    let o = run(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("report.md")).unwrap(),
        report
    );
}

/// A study of 62 500 cells runs and reports in bounded time (the report's cell lookups were
/// quadratic: 2 minutes for 100 000 cells; the linear analysis goes over its budget and is
/// skipped).
#[test]
fn a_study_of_many_cells_reports_in_bounded_time() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "big.toml",
        "[study]\nname = \"big\"\nsamples = 1\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.005\nwindow = 0.002\n[sweep]\n\"plant.delay\" = { from = 0.0, to = 0.05, steps = 250 }\n\"controller.observer.omega_n\" = { from = 10.0, to = 50.0, steps = 250 }\n",
    );
    let out = dir.path().join("res");
    let t0 = std::time::Instant::now();
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t_run = t0.elapsed();
    let t1 = std::time::Instant::now();
    let o = run(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        t_run.as_secs() < 60 && t1.elapsed().as_secs() < 30,
        "run {t_run:?}, report {:?}",
        t1.elapsed()
    );
}
