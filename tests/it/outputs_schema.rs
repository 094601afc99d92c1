//! docs/outputs.md against the files: for every file it documents, the fields of a real
//! one (the committed `results/reference/gain_delay` run, its stability folder, `mc-study sim`'s
//! output) are exactly the documented ones, each `<family>` expanded over the study.

use std::collections::BTreeSet;
use std::path::Path;

use mc_study::analysis::stats::QUANTILES;
use mc_study::model::metrics::aggregated;

use crate::common::{run, stderr};

/// The documented fields of the section whose heading contains `heading`.
fn documented(doc: &str, heading: &str) -> Vec<String> {
    let mut lines = doc
        .lines()
        .skip_while(|l| !(l.starts_with("## ") && l.contains(heading)));
    assert!(
        lines.next().is_some(),
        "docs/outputs.md has no section `{heading}`"
    );
    lines
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with("| `"))
        .map(|l| l[3..].split('`').next().unwrap().to_string())
        .collect()
}

/// `pattern` with every `<family>` replaced by each of its members.
fn expand(pattern: &str, families: &[(&str, Vec<String>)]) -> Vec<String> {
    let Some(a) = pattern.find('<') else {
        return vec![pattern.to_string()];
    };
    let b = a + pattern[a..].find('>').expect("closing >");
    let name = &pattern[a + 1..b];
    let (_, members) = families
        .iter()
        .find(|(f, _)| *f == name)
        .unwrap_or_else(|| panic!("unknown family <{name}> in `{pattern}`"));
    members
        .iter()
        .flat_map(|m| {
            expand(
                &format!("{}{m}{}", &pattern[..a], &pattern[b + 1..]),
                families,
            )
        })
        .collect()
}

/// Leaf paths of a JSON value (`a[].b`); empty arrays and objects have none.
fn leaves(v: &serde_json::Value, path: &str, out: &mut BTreeSet<String>) {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match v {
        serde_json::Value::Object(m) => m.iter().for_each(|(k, x)| leaves(x, &join(k), out)),
        serde_json::Value::Array(a) => a.iter().for_each(|x| leaves(x, &format!("{path}[]"), out)),
        _ => {
            out.insert(path.to_string());
        }
    }
}

fn csv_header(p: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    text.lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect()
}

fn json_leaves(text: &str) -> BTreeSet<String> {
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    let mut out = BTreeSet::new();
    leaves(&v, "", &mut out);
    out
}

#[test]
fn every_output_field_is_documented_and_every_documented_field_is_written() {
    let doc = std::fs::read_to_string("docs/outputs.md").unwrap();
    let s = mc_study::study::validate::load(Path::new("studies/gain_delay.toml"), &[]).unwrap();
    assert!(
        s.sweep.len() == 2 && !s.random.is_empty(),
        "the check needs axes and draws"
    );
    let families = vec![
        ("axis", s.sweep.iter().map(|a| a.key.clone()).collect()),
        ("drawn", s.random.iter().map(|r| r.key.clone()).collect()),
        (
            "metric",
            aggregated().iter().map(|d| d.name.to_string()).collect(),
        ),
        ("p", QUANTILES.iter().map(|(_, l)| l.to_string()).collect()),
    ];
    let want = |heading: &str| -> BTreeSet<String> {
        documented(&doc, heading)
            .iter()
            .flat_map(|p| expand(p, &families))
            .collect()
    };
    let r = Path::new("results/reference/gain_delay");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap();
    let o = run(&["sim", "studies/gain_delay.toml", "--instance", "105"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sim = String::from_utf8_lossy(&o.stdout).to_string();
    let mut checked = 0;
    // The manifests of a Parquet folder and of one without a table.
    let pq = tempfile::tempdir().unwrap();
    let pq_study = crate::common::write(
        pq.path(),
        "p.toml",
        "[study]\nname = \"p\"\nsamples = 2\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\nwindow = 0.1\n",
    );
    let pq_out = pq.path().join("r");
    let o = run(&[
        "run",
        pq_study.to_str().unwrap(),
        "--out",
        pq_out.to_str().unwrap(),
        "--instances",
        "parquet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut manifest = json_leaves(&read(&r.join("manifest.json")));
    manifest.extend(json_leaves(&read(&pq_out.join("manifest.json"))));
    // And a folder without a table, the checksum of its aggregates.
    let none_out = pq.path().join("n");
    let o = run(&[
        "run",
        pq_study.to_str().unwrap(),
        "--out",
        none_out.to_str().unwrap(),
        "--instances",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    manifest.extend(json_leaves(&read(&none_out.join("manifest.json"))));
    let cases: Vec<(&str, BTreeSet<String>)> = vec![
        ("instances.csv", csv_header(&r.join("instances.csv"))),
        ("cells.csv", csv_header(&r.join("cells.csv"))),
        ("worst_runs.csv", csv_header(&r.join("worst_runs.csv"))),
        ("filtering.csv", csv_header(&r.join("filtering.csv"))),
        (
            "worst/<controller>.csv",
            csv_header(&r.join("worst/adrc_predictor.csv")),
        ),
        ("summary.json", json_leaves(&read(&r.join("summary.json")))),
        ("manifest.json", manifest),
        (
            "linear_stability.json",
            json_leaves(&read(&r.join("linear_stability.json"))),
        ),
        (
            "stability.csv",
            csv_header(Path::new(
                "results/reference/gain_delay.stability/stability.csv",
            )),
        ),
        ("`mc-study sim` (standard output)", json_leaves(&sim)),
    ];
    for (heading, got) in cases {
        let want = want(heading);
        let undocumented: Vec<_> = got.difference(&want).collect();
        let missing: Vec<_> = want.difference(&got).collect();
        assert!(
            undocumented.is_empty() && missing.is_empty(),
            "{heading}: undocumented fields {undocumented:?}; documented but not written {missing:?}"
        );
        checked += got.len();
    }
    // A [sensitivity] study: its own table, and the design columns after the draws.
    let z = mc_study::study::validate::load(Path::new("studies/sensitivity.toml"), &[]).unwrap();
    let zf = vec![
        ("axis", z.sweep.iter().map(|a| a.key.clone()).collect()),
        ("drawn", z.random.iter().map(|r| r.key.clone()).collect()),
    ];
    let zwant = |heading: &str| -> BTreeSet<String> {
        documented(&doc, heading)
            .iter()
            .flat_map(|p| expand(p, &zf))
            .collect()
    };
    let zr = Path::new("results/reference/sensitivity");
    let design = zwant("Design columns");
    for (file, want) in [
        ("sensitivity.csv", zwant("sensitivity.csv")),
        (
            "instances.csv",
            zwant("instances.csv").union(&design).cloned().collect(),
        ),
        (
            "worst_runs.csv",
            zwant("worst_runs.csv").union(&design).cloned().collect(),
        ),
    ] {
        let got = csv_header(&zr.join(file));
        assert_eq!(
            got, want,
            "results/reference/sensitivity/{file} against docs/outputs.md"
        );
        checked += got.len();
    }
    // Every worst trace has the same columns; the nominal sim run has no cell.
    for c in &s.controllers {
        assert_eq!(
            csv_header(&r.join(format!("worst/{}.csv", c.name()))),
            csv_header(&r.join("worst/adrc_predictor.csv"))
        );
    }
    assert!(checked > 200, "{checked}");
}

/// The folders of `mc-study search`, `rare` and `margin` on a small study with a swept and
/// two drawn keys: every column of their tables is documented, and every documented one
/// written.
#[test]
fn search_and_rare_tables_match_docs_outputs() {
    let doc = std::fs::read_to_string("docs/outputs.md").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let text = "[study]\nname = \"o\"\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\n[sweep]\n\"controller.observer.omega_n\" = [20.0, 35.0]\n[random]\n\"plant.delay\" = { dist = \"uniform\", min = 0.045, max = 0.055 }\n\"plant.ka\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n[search]\npopulation = 4\ngenerations = 2\n[rare]\nruns = 100\nmax_levels = 1\nrepetitions = 3\n[margin]\nkey = \"plant.ka\"\ndirection = \"both\"\nmin = 0.5\nmax = 1.5\nscan = 4\ntolerance = 0.05\n";
    let p = crate::common::write(dir.path(), "o.toml", text);
    let s = mc_study::study::validate::load(&p, &[]).unwrap();
    let families = vec![
        ("axis", s.sweep.iter().map(|a| a.key.clone()).collect()),
        ("drawn", s.random.iter().map(|r| r.key.clone()).collect()),
        (
            "run metric",
            mc_study::model::metrics::METRICS
                .iter()
                .map(|d| d.name.to_string())
                .collect(),
        ),
    ];
    let want = |heading: &str| -> BTreeSet<String> {
        documented(&doc, heading)
            .iter()
            .flat_map(|p| expand(p, &families))
            .collect()
    };
    for (cmd, files) in [
        ("search", vec!["worst.csv", "generations.csv"]),
        ("rare", vec!["rare.csv", "levels.csv"]),
        ("margin", vec!["margins.csv", "quantiles.csv"]),
    ] {
        let out = dir.path().join(cmd);
        let o = run(&[cmd, p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        for f in files {
            let got = csv_header(&out.join(f));
            assert_eq!(
                got,
                want(&format!("{cmd}/{f}")),
                "{cmd}/{f} against docs/outputs.md"
            );
        }
        if cmd == "search" {
            assert_eq!(
                csv_header(&out.join("worst-adrc_predictor.csv")),
                csv_header(Path::new(
                    "results/reference/gain_delay/worst/adrc_predictor.csv"
                ))
            );
        }
    }
}

/// `mc-study compare`'s table: every column documented, every documented one written.
#[test]
fn compare_table_matches_docs_outputs() {
    let doc = std::fs::read_to_string("docs/outputs.md").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let text = "[study]\nname = \"o\"\nsamples = 4\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\n[sweep]\n\"controller.observer.omega_n\" = [20.0, 35.0]\n[random]\n\"plant.ka\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n";
    let p = crate::common::write(dir.path(), "o.toml", text);
    for out in ["a", "b"] {
        let o = run(&[
            "run",
            p.to_str().unwrap(),
            "--out",
            dir.path().join(out).to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let out = dir.path().join("c");
    let o = run(&[
        "compare",
        dir.path().join("a").to_str().unwrap(),
        dir.path().join("b").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = mc_study::study::validate::load(&p, &[]).unwrap();
    let families = vec![("axis", s.sweep.iter().map(|a| a.key.clone()).collect())];
    let want: BTreeSet<String> = documented(&doc, "compare/compare.csv")
        .iter()
        .flat_map(|p| expand(p, &families))
        .collect();
    assert_eq!(csv_header(&out.join("compare.csv")), want);
}
