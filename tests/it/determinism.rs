//! Determinism: the same study gives byte-identical tables for 1, 2 and 4 threads, and an
//! instance's row does not change when other instances or controllers are added.

use std::collections::BTreeMap;
use std::path::Path;

use crate::common::{run, stderr, write};

const STUDY: &str = r#"
[study]
name = "det"
seed = 11
controllers = ["adrc_predictor", "adrc", "pid_predictor"]
samples = 5
[sim]
duration = 0.6
[plant]
delay = 0.05
sigma_meas = 1e-4
[sweep]
"plant.delay" = [0.03, 0.06]
[random]
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.004 }
"plant.m2" = { dist = "normal", mean = 0.6, std = 0.05, min = 0.5, max = 0.7 }
"#;

fn run_study(dir: &Path, name: &str, extra: &[&str]) -> String {
    let path = write(dir, "det.toml", STUDY);
    let out = dir.join(name);
    let mut args = vec![
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read_to_string(out.join("instances.csv")).unwrap()
}

#[test]
fn identical_tables_for_1_2_and_4_threads() {
    let dir = tempfile::tempdir().unwrap();
    let t1 = run_study(dir.path(), "t1", &["--threads", "1"]);
    let t2 = run_study(dir.path(), "t2", &["--threads", "2"]);
    let t4 = run_study(dir.path(), "t4", &["--threads", "4"]);
    assert_eq!(t1, t2);
    assert_eq!(t1, t4);
    let c = |n: &str| std::fs::read_to_string(dir.path().join(n).join("cells.csv")).unwrap();
    assert_eq!(c("t1"), c("t4"));
    assert_eq!(t1.lines().count(), 1 + 2 * 5 * 3);
}

/// Rows keyed by (sample, controller, swept value), without the instance and cell numbers.
fn keyed(csv: &str) -> BTreeMap<(String, String, String), String> {
    csv.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[2].to_string(), f[3].to_string(), f[4].to_string()),
                f[4..].join(","),
            )
        })
        .collect()
}

#[test]
fn rows_do_not_change_when_instances_or_controllers_are_added() {
    let dir = tempfile::tempdir().unwrap();
    let base = keyed(&run_study(dir.path(), "base", &[]));
    let more = keyed(&run_study(
        dir.path(),
        "more",
        &["--set", "study.samples=8"],
    ));
    let one_ctrl = keyed(&run_study(
        dir.path(),
        "one",
        &["--set", "study.controllers=[\"pid_predictor\"]"],
    ));
    let one_cell = keyed(&run_study(
        dir.path(),
        "cell",
        &["--set", "sweep.\"plant.delay\"=[0.06]"],
    ));
    assert_eq!(more.len(), 2 * 8 * 3);
    for (k, v) in &base {
        assert_eq!(
            more.get(k),
            Some(v),
            "row {k:?} changed when samples were added"
        );
    }
    assert_eq!(one_ctrl.len(), 10);
    for (k, v) in &one_ctrl {
        assert_eq!(
            base.get(k),
            Some(v),
            "row {k:?} changed when controllers were removed"
        );
    }
    assert_eq!(one_cell.len(), 15);
    for (k, v) in &one_cell {
        assert_eq!(
            base.get(k),
            Some(v),
            "row {k:?} changed when a cell was removed"
        );
    }
}
