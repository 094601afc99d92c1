//! The per-run table's forms (`--instances csv | parquet | none`): a Parquet table holds
//! exactly the CSV's values (read back with the parquet crate's own record reader, not the
//! tool's), typed, with nulls where the CSV is empty, in row groups that depend only on the
//! rows; a folder without a table is complete and `mc-study report` rebuilds its report
//! from the saved aggregates; what cannot work is refused by name.

use std::path::{Path, PathBuf};

use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;

use crate::common::{run, stderr, write};

const STUDY: &str = "[study]\nname = \"tb\"\nseed = 9\nsamples = 6\ncontrollers = [\"adrc_predictor\", \"pid_predictor\"]\n[sim]\nduration = 0.4\nwindow = 0.2\n[sweep]\n\"plant.delay\" = [0.02, 0.2]\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.003 }\n\"plant.m2\" = { dist = \"normal\", mean = 0.6, std = 0.05 }\n";

fn ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    stderr(&o)
}

fn fails(args: &[&str]) -> String {
    let o = run(args);
    assert_eq!(o.status.code(), Some(2), "{args:?} should fail");
    stderr(&o)
}

/// Runs `study` (with `more` arguments) into `dir/name` with each table form named.
fn runs(dir: &Path, study: &Path, name: &str, forms: &[&str], more: &[&str]) -> Vec<PathBuf> {
    forms
        .iter()
        .map(|f| {
            let out = dir.join(format!("{name}_{f}"));
            let mut args = vec![
                "run",
                study.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--instances",
                f,
            ];
            args.extend_from_slice(more);
            ok(&args);
            out
        })
        .collect()
}

/// Every row of a Parquet table, each field as the CSV writes it (`""` for null), read
/// with the parquet crate's record API; and the number of row groups.
fn parquet_rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>, usize) {
    let r = SerializedFileReader::new(std::fs::File::open(path).unwrap()).unwrap();
    let groups = r.metadata().num_row_groups();
    let names = r
        .metadata()
        .file_metadata()
        .schema_descr()
        .columns()
        .iter()
        .map(|c| c.name().to_string())
        .collect();
    let rows = r
        .get_row_iter(None)
        .unwrap()
        .map(|row| {
            row.unwrap()
                .get_column_iter()
                .map(|(_, f)| match f {
                    Field::Null => String::new(),
                    Field::Long(x) => x.to_string(),
                    Field::Double(x) => x.to_string(),
                    Field::Bool(x) => x.to_string(),
                    Field::Str(x) => x.clone(),
                    other => panic!("a field of an unexpected type: {other:?}"),
                })
                .collect()
        })
        .collect();
    (names, rows, groups)
}

fn csv_rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let head = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (head, rows)
}

/// The Parquet table against the CSV of the same run, value by value; returns its rows
/// and row groups.
fn same_values(csv: &Path, pq: &Path) -> (usize, usize) {
    let (ch, cr) = csv_rows(csv);
    let (ph, pr, groups) = parquet_rows(pq);
    assert_eq!(ch, ph, "the same columns in the same order");
    assert_eq!(cr.len(), pr.len());
    for (k, (c, p)) in cr.iter().zip(&pr).enumerate() {
        for (j, (a, b)) in c.iter().zip(p).enumerate() {
            if a != b {
                // A double read back must be the very double the CSV holds.
                let (x, y) = (a.parse::<f64>(), b.parse::<f64>());
                assert!(
                    matches!((x, y), (Ok(x), Ok(y)) if x.to_bits() == y.to_bits()),
                    "row {k}, column {}: CSV `{a}`, Parquet `{b}`",
                    ch[j]
                );
            }
        }
    }
    (pr.len(), groups)
}

#[test]
fn a_parquet_table_holds_the_csv_values_typed_with_nulls() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "tb.toml", STUDY);
    let out = runs(dir.path(), &p, "tb", &["csv", "parquet"], &[]);
    let pq = out[1].join("instances.parquet");
    assert!(!out[1].join("instances.csv").exists(), "one table only");
    let (rows, groups) = same_values(&out[0].join("instances.csv"), &pq);
    assert_eq!((rows, groups), (2 * 6 * 2, 1));
    // The types: integers, strings, a boolean, doubles; nullable only where the CSV can be
    // empty, and nulls exactly there (the 200 ms delay diverges: the bounds are null).
    let r = SerializedFileReader::new(std::fs::File::open(&pq).unwrap()).unwrap();
    let schema = r.metadata().file_metadata().schema_descr_ptr();
    let ty = |name: &str| {
        let c = schema
            .columns()
            .iter()
            .find(|c| c.name() == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        (c.physical_type().to_string(), c.max_def_level())
    };
    assert_eq!(ty("instance"), ("INT64".into(), 0));
    assert_eq!(ty("controller"), ("BYTE_ARRAY".into(), 0));
    assert_eq!(ty("plant.m2"), ("DOUBLE".into(), 0));
    assert_eq!(ty("diverged"), ("BOOLEAN".into(), 0));
    assert_eq!(ty("sat_frac"), ("DOUBLE".into(), 0));
    assert_eq!(ty("ub"), ("DOUBLE".into(), 1));
    assert_eq!(ty("diverged_at"), ("DOUBLE".into(), 1));
    let (_, pr, _) = parquet_rows(&pq);
    let (head, _) = csv_rows(&out[0].join("instances.csv"));
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    let diverged = pr.iter().filter(|r| r[col("diverged")] == "true").count();
    assert!(diverged > 0 && diverged < pr.len(), "{diverged} diverged");
    for r in &pr {
        assert_eq!(r[col("ub")].is_empty(), r[col("diverged")] == "true");
    }
    let meta = r.metadata().row_group(0).column(col("ub"));
    assert_eq!(meta.compression().to_string(), "SNAPPY");
    // Every other file is byte-identical between the forms.
    for f in [
        "cells.csv",
        "summary.json",
        "filtering.csv",
        "worst_runs.csv",
    ] {
        assert_eq!(
            std::fs::read(out[0].join(f)).unwrap(),
            std::fs::read(out[1].join(f)).unwrap(),
            "{f}"
        );
    }
    // The report, rebuilt from the Parquet table, is the one the run wrote.
    let md = std::fs::read(out[1].join("report.md")).unwrap();
    ok(&["report", out[1].to_str().unwrap()]);
    assert_eq!(std::fs::read(out[1].join("report.md")).unwrap(), md);
    assert!(
        String::from_utf8(md)
            .unwrap()
            .contains("[instances.parquet](instances.parquet)")
    );
}

#[test]
fn parquet_row_groups_depend_only_on_the_rows_and_hold_the_design_columns() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // 40 000 short runs: two row groups of at most 32 768 rows, whatever the chunks.
    let scale = root.join("studies/scale.toml");
    let a = runs(
        dir.path(),
        &scale,
        "scale",
        &["csv", "parquet"],
        &["--set", "study.samples=400", "--chunk", "3000"],
    );
    let b = runs(
        dir.path(),
        &scale,
        "scale_chunks",
        &["parquet"],
        &["--set", "study.samples=400", "--chunk", "777"],
    );
    let (rows, groups) = same_values(&a[0].join("instances.csv"), &a[1].join("instances.parquet"));
    assert_eq!((rows, groups), (40_000, 2));
    assert_eq!(
        std::fs::read(a[1].join("instances.parquet")).unwrap(),
        std::fs::read(b[0].join("instances.parquet")).unwrap(),
        "other chunks, the same bytes"
    );
    // A [sensitivity] design: its role columns, `design_swapped` null outside AB rows.
    let sens = root.join("studies/sensitivity.toml");
    let s = runs(
        dir.path(),
        &sens,
        "sens",
        &["csv", "parquet"],
        &[
            "--set",
            "sensitivity.base=4",
            "--set",
            "sensitivity.replicates=2",
            "--set",
            "sim.duration=0.2",
            "--set",
            "sim.window=0.1",
        ],
    );
    let (rows, _) = same_values(&s[0].join("instances.csv"), &s[1].join("instances.parquet"));
    assert_eq!(rows, 4 * 8 * 2);
    let (head, pr, _) = parquet_rows(&s[1].join("instances.parquet"));
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    for r in &pr {
        assert_eq!(
            r[col("design_swapped")].is_empty(),
            r[col("design_matrix")] != "AB"
        );
    }
}

#[test]
fn without_a_table_the_folder_is_complete_and_its_report_rebuilds() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "tb.toml", STUDY);
    let out = runs(dir.path(), &p, "tb", &["csv", "none"], &[]);
    let none = &out[1];
    assert!(!none.join("instances.csv").exists() && !none.join("instances.parquet").exists());
    assert!(none.join("aggregates.json").is_file());
    for f in [
        "cells.csv",
        "summary.json",
        "filtering.csv",
        "worst_runs.csv",
    ] {
        assert_eq!(
            std::fs::read(out[0].join(f)).unwrap(),
            std::fs::read(none.join(f)).unwrap(),
            "{f}"
        );
    }
    let charts = |d: &Path| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d.join("charts"))
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().to_string(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(charts(&out[0]), charts(none), "the same charts");
    // Rebuilt from aggregates.json: the same report and charts, byte for byte.
    let md = std::fs::read_to_string(none.join("report.md")).unwrap();
    let before = charts(none);
    std::fs::remove_dir_all(none.join("charts")).unwrap();
    ok(&["report", none.to_str().unwrap()]);
    assert_eq!(std::fs::read_to_string(none.join("report.md")).unwrap(), md);
    assert_eq!(charts(none), before);
    assert!(md.contains("not kept") && md.contains("[aggregates.json](aggregates.json)"));
    // The report says the same as the CSV folder's but for where the runs are.
    let csv_md = std::fs::read_to_string(out[0].join("report.md")).unwrap();
    let differing: Vec<(&str, &str)> = csv_md
        .lines()
        .zip(md.lines())
        .filter(|(a, b)| a != b)
        .filter(|(a, _)| {
            !["| started", "| wall time", "| instance-steps/s"]
                .iter()
                .any(|k| a.starts_with(k))
        })
        .collect();
    assert_eq!(differing.len(), 2, "{differing:#?}");
    // Edited aggregates are refused by file.
    let agg = none.join("aggregates.json");
    let text = std::fs::read_to_string(&agg).unwrap();
    std::fs::write(&agg, text.replacen("\"version\":1", "\"version\":9", 1)).unwrap();
    crate::common::forge_checksum(none);
    let e = fails(&["report", none.to_str().unwrap()]);
    assert!(
        e.contains("aggregates.json") && e.contains("version 9"),
        "{e}"
    );
    std::fs::write(&agg, &text[..text.len() / 2]).unwrap();
    crate::common::forge_checksum(none);
    let e = fails(&["report", none.to_str().unwrap()]);
    assert!(
        e.contains("aggregates.json") && e.contains("not aggregates mc-study wrote"),
        "{e}"
    );
}

#[test]
fn shards_merge_identically_into_any_form_and_bad_tables_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "tb.toml", STUDY);
    let full = runs(dir.path(), &p, "full", &["csv", "parquet"], &[]);
    // Shard 0 as CSV, shards 1 and 2 as Parquet.
    let shards: Vec<PathBuf> = (0..3)
        .map(|k| {
            let f = if k == 0 { "csv" } else { "parquet" };
            runs(
                dir.path(),
                &p,
                &format!("s{k}"),
                &[f],
                &["--shard", &format!("{k}/3")],
            )
            .remove(0)
        })
        .collect();
    let s: Vec<&str> = shards.iter().map(|d| d.to_str().unwrap()).collect();
    let merge = |name: &str, more: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["merge", s[2], s[0], s[1], "--out", out.to_str().unwrap()];
        args.extend_from_slice(more);
        ok(&args);
        out
    };
    // Mixed shards merge to CSV by default, or to the form asked for.
    let m = merge("m_default", &[]);
    assert_eq!(
        std::fs::read(m.join("instances.csv")).unwrap(),
        std::fs::read(full[0].join("instances.csv")).unwrap()
    );
    let m = merge("m_parquet", &["--instances", "parquet"]);
    assert_eq!(
        std::fs::read(m.join("instances.parquet")).unwrap(),
        std::fs::read(full[1].join("instances.parquet")).unwrap()
    );
    let m = merge("m_none", &["--instances", "none"]);
    assert!(m.join("aggregates.json").is_file() && !m.join("instances.csv").exists());
    for f in ["cells.csv", "summary.json", "worst_runs.csv"] {
        assert_eq!(
            std::fs::read(m.join(f)).unwrap(),
            std::fs::read(full[0].join(f)).unwrap(),
            "{f}"
        );
    }
    // Parquet shards merge to Parquet by default.
    let only_pq = dir.path().join("pq");
    let pq_shards: Vec<PathBuf> = (0..2)
        .map(|k| {
            runs(
                &only_pq_dir(&only_pq),
                &p,
                &format!("s{k}"),
                &["parquet"],
                &["--shard", &format!("{k}/2")],
            )
            .remove(0)
        })
        .collect();
    let out = dir.path().join("m_pq2");
    ok(&[
        "merge",
        pq_shards[0].to_str().unwrap(),
        pq_shards[1].to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(out.join("instances.parquet")).unwrap(),
        std::fs::read(full[1].join("instances.parquet")).unwrap()
    );

    // A shard cannot go without its table.
    let e = fails(&[
        "run",
        p.to_str().unwrap(),
        "--shard",
        "0/3",
        "--instances",
        "none",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(e.contains("--instances none with --shard"), "{e}");
    // A truncated Parquet shard is named, at its row.
    let t = dir.path().join("trunc");
    copy_dir(&shards[1], &t);
    let (head, rows) = csv_rows(&shards[0].join("instances.csv"));
    let _ = head;
    let study = mc_study::study::validate::load(&p, &[]).unwrap();
    let f = std::fs::File::create(t.join("instances.parquet")).unwrap();
    let mut w = mc_study::results::columnar::ParquetWriter::new(&study, f).unwrap();
    for r in rows.iter().take(4) {
        w.push(&csv::StringRecord::from(r.clone())).unwrap();
    }
    w.finish().unwrap();
    // Its manifest's checksum is the old table's (that alone refuses it); made to match,
    // the reader's own count of rows refuses it.
    crate::common::forge_checksum(&t);
    let out = dir.path().join("m_bad");
    let e = fails(&[
        "merge",
        s[0],
        t.to_str().unwrap(),
        s[2],
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        e.contains("trunc") && e.contains("instances.parquet") && e.contains("row"),
        "{e}"
    );
    // A Parquet table of another study (other columns) is refused by its columns.
    let other = write(
        dir.path(),
        "other.toml",
        &STUDY.replace("\"plant.m2\"", "\"plant.ka\""),
    );
    let o = runs(dir.path(), &other, "other", &["parquet"], &[]).remove(0);
    let mixed = dir.path().join("mixed");
    copy_dir(&full[1], &mixed);
    std::fs::copy(o.join("instances.parquet"), mixed.join("instances.parquet")).unwrap();
    // Its checksum (the other run's) is not this manifest's: carried over with the table,
    // the columns refuse it all the same.
    let mpath = mixed.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    let om: serde_json::Value =
        serde_json::from_slice(&std::fs::read(o.join("manifest.json")).unwrap()).unwrap();
    m["instances_crc32"] = om["instances_crc32"].clone();
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    let e = fails(&["report", mixed.to_str().unwrap()]);
    assert!(
        e.contains("instances.parquet") && e.contains("does not match study.toml"),
        "{e}"
    );
    // A folder holding two tables, or one its manifest does not name, is refused.
    let two = dir.path().join("two");
    copy_dir(&full[1], &two);
    std::fs::copy(full[0].join("instances.csv"), two.join("instances.csv")).unwrap();
    let e = fails(&["report", two.to_str().unwrap()]);
    assert!(e.contains("instances.csv and instances.parquet"), "{e}");
    std::fs::remove_file(two.join("instances.parquet")).unwrap();
    let e = fails(&["report", two.to_str().unwrap()]);
    assert!(
        e.contains("manifest.json") && e.contains("names the per-run table"),
        "{e}"
    );
}

fn only_pq_dir(p: &Path) -> PathBuf {
    std::fs::create_dir_all(p).unwrap();
    p.to_path_buf()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}
