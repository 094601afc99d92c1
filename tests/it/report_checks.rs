//! Reports: rebuilt byte-for-byte from the saved tables, every chart a valid image of
//! sensible size, every link pointing at a file that exists, and bad folders refused.

use std::path::Path;

use crate::common::{run, stderr, write};

const STUDY: &str = "[study]\nname = \"rep\"\nsamples = 4\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\nub_threshold = 0.05\n[sim]\nduration = 0.6\nwindow = 0.3\n[sweep]\n\"plant.delay\" = [0.01, 0.05]\n\"controller.observer.omega_n\" = [20.0, 35.0]\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.003 }\n";

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        p.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().to_string(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn report_is_rebuilt_identically_from_the_saved_tables() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "rep.toml", STUDY);
    let out = dir.path().join("res");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let charts = files(&out.join("charts"));
    // The study's 3 controllers × (4 statistics + ρ + the verdict map) heatmaps, ub and ee_ub
    // ECDF and histogram, each controller's worst run; PNG + SVG.
    assert_eq!(
        charts.len(),
        2 * (18 + 4 + 3),
        "{:?}",
        charts.iter().map(|c| &c.0).collect::<Vec<_>>()
    );
    let html = std::fs::read(out.join("report.html")).unwrap();
    std::fs::remove_dir_all(out.join("charts")).unwrap();
    std::fs::remove_file(out.join("report.md")).unwrap();
    std::fs::remove_file(out.join("report.html")).unwrap();
    let o = run(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(out.join("report.md")).unwrap(), md);
    assert_eq!(std::fs::read(out.join("report.html")).unwrap(), html);
    assert_eq!(
        files(&out.join("charts")),
        charts,
        "charts differ when rebuilt"
    );
    // What a reader needs is there.
    for needle in [
        "## What was run",
        "## Summary per controller",
        "## Reading",
        "is at most 0.05 rad",
        "## Per cell",
        "not shown (needs ≥ 72 runs at its failure rate)",
        "adrc_predictor",
        "heat_adrc_predictor_ub_p95.png",
        "- controller.observer.omega_n (swept) does not act on pid_predictor:",
    ] {
        assert!(md.contains(needle), "report lacks `{needle}`:\n{md}");
    }
    // The PID's reading is along the delay alone, naming no observer bandwidth as its best.
    let pid = md
        .lines()
        .find(|l| l.starts_with("- **pid_predictor**"))
        .expect("a reading line for the PID");
    assert!(pid.ends_with("so this reads plant.delay alone."), "{pid}");
    assert!(!pid.contains("omega_n ="), "{pid}");
    // And the note is true of the runs themselves: the PID's rows at the two bandwidths are
    // the same runs, bit for bit, while the ADRC's differ.
    let csv = std::fs::read_to_string(out.join("instances.csv")).unwrap();
    let mut rows = std::collections::BTreeMap::<(String, String, String), Vec<String>>::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        // instance, cell, sample, controller, plant.delay, omega_n, then the draws and
        // the metrics.
        let key = (f[3].to_string(), f[4].to_string(), f[2].to_string());
        rows.entry(key).or_default().push(f[6..].join(","));
    }
    // Those PID runs were integrated once and copied (2 delays × 4 samples), and the
    // manifest and the page say so.
    let man: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(man["copied_runs"], 8, "{man}");
    assert!(md.contains("(8 of them copied from an equal run"), "{md}");
    for ((ctrl, delay, sample), v) in &rows {
        assert_eq!(v.len(), 2, "{ctrl} {delay} {sample}");
        let same = v[0] == v[1];
        assert_eq!(
            same,
            ctrl == "pid_predictor",
            "{ctrl} at {delay}, sample {sample}: {v:?}"
        );
    }
}

#[test]
fn every_chart_is_a_sensible_image_and_every_link_exists() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "rep.toml", STUDY);
    let out = dir.path().join("res");
    assert!(
        run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .status
            .success()
    );
    for (name, bytes) in files(&out.join("charts")) {
        let path = out.join("charts").join(&name);
        if name.ends_with(".png") {
            let (w, h) = png_size(&path);
            assert!(
                (600..=2000).contains(&w) && (400..=1200).contains(&h),
                "{name}: {w}×{h}"
            );
            assert!(
                bytes.len() > 10_000,
                "{name}: {} bytes, too small to hold a chart",
                bytes.len()
            );
        } else {
            let s = String::from_utf8(bytes).unwrap();
            assert!(
                s.starts_with("<svg") && s.contains("</svg>"),
                "{name} is not an SVG"
            );
        }
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let mut links = 0;
    for part in md.split("](").skip(1) {
        let target = &part[..part.find(')').unwrap()];
        assert!(
            out.join(target).is_file(),
            "report links to missing {target}"
        );
        links += 1;
    }
    assert!(links >= 2 * 16 + 5, "only {links} links");
}

#[test]
fn report_refuses_a_folder_that_is_not_results_or_a_truncated_table() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(&["report", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not an mc-study results folder"),
        "{}",
        stderr(&o)
    );
    let p = write(dir.path(), "rep.toml", STUDY);
    let out = dir.path().join("res");
    assert!(
        run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .status
            .success()
    );
    let csv = std::fs::read_to_string(out.join("instances.csv")).unwrap();
    let cut: Vec<&str> = csv.lines().take(10).collect();
    std::fs::write(out.join("instances.csv"), cut.join("\n") + "\n").unwrap();
    crate::common::forge_checksum(&out);
    let o = run(&["report", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("instances.csv") && stderr(&o).contains("truncated"),
        "{}",
        stderr(&o)
    );
    let edited = csv.replacen(",false,", ",maybe,", 1);
    std::fs::write(out.join("instances.csv"), edited).unwrap();
    crate::common::forge_checksum(&out);
    let o = run(&["report", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("line 2") && stderr(&o).contains("diverged"),
        "{}",
        stderr(&o)
    );
}

/// Copies a committed reference folder to a temporary one.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

#[test]
fn committed_reference_reports_are_current_and_complete() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/reference");
    for name in crate::common::REFERENCES {
        let committed = root.join(name);
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join(name);
        copy_dir(&committed, &copy);
        let o = run(&["report", copy.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(
            std::fs::read_to_string(copy.join("report.md")).unwrap(),
            std::fs::read_to_string(committed.join("report.md")).unwrap(),
            "results/reference/{name}/report.md is stale: run `mc-study report results/reference/{name}` and commit"
        );
        assert_eq!(
            files(&copy.join("charts")),
            files(&committed.join("charts")),
            "results/reference/{name}/charts are stale"
        );
        assert!(
            std::fs::read(copy.join("report.html")).unwrap()
                == std::fs::read(committed.join("report.html")).unwrap_or_default(),
            "results/reference/{name}/report.html is stale: run `mc-study report results/reference/{name}` and commit"
        );
        let md = std::fs::read_to_string(committed.join("report.md")).unwrap();
        for part in md.split("](").skip(1) {
            let target = &part[..part.find(')').unwrap()];
            assert!(
                committed.join(target).is_file(),
                "results/reference/{name}/report.md links to missing {target}"
            );
        }
    }
}

/// The committed `results/NAME.stability/` folders are what `mc-study stability` writes now.
#[test]
fn committed_stability_folders_are_current() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for name in [
        "paper_delay_sweep",
        "paper_first_test",
        "gain_delay",
        "linear_boundary",
    ] {
        let committed = root.join(format!("results/reference/{name}.stability"));
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("s");
        let study = root.join(format!("studies/{name}.toml"));
        let o = run(&[
            "stability",
            study.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        for f in ["stability.csv", "stability.md", "study.toml"] {
            assert_eq!(
                std::fs::read_to_string(out.join(f)).unwrap(),
                std::fs::read_to_string(committed.join(f)).unwrap_or_default(),
                "results/reference/{name}.stability/{f} is stale: run `mc-study stability studies/{name}.toml --out results/reference/{name}.stability --force` and commit"
            );
        }
        assert_eq!(files(&out.join("charts")), files(&committed.join("charts")));
    }
}

/// Each worst run's replay command, run in the results folder, reproduces its row of
/// `instances.csv` exactly, and the worst come first: diverged before bounded, earlier
/// before later, then larger ub.
#[test]
fn worst_runs_replay_their_rows_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "w.toml",
        "[study]\nname = \"w\"\nsamples = 4\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 1.0\nwindow = 0.5\n[sweep]\n\"plant.delay\" = [0.0, 0.03]\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.4, max = 0.8 }\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.004 }\n",
    );
    let out = dir.path().join("res");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let inst = std::fs::read_to_string(out.join("instances.csv")).unwrap();
    let head: Vec<&str> = inst.lines().next().unwrap().split(',').collect();
    let worst = std::fs::read_to_string(out.join("worst_runs.csv")).unwrap();
    let wl: Vec<Vec<String>> = worst
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(wl.len(), 3 * 5);
    let mut replayed = 0;
    for (k, w) in wl.iter().enumerate() {
        let (ctrl, instance) = (&w[0], &w[2]);
        // Ordered within each controller.
        if k % 5 > 0 {
            let prev = &wl[k - 1];
            let key = |r: &Vec<String>| {
                let n = r.len();
                (
                    r[n - 3].parse::<f64>().unwrap_or(f64::INFINITY),
                    -r[n - 2].parse::<f64>().unwrap_or(0.0),
                )
            };
            assert!(key(prev) <= key(w), "{prev:?} before {w:?}");
        }
        if k % 5 != 0 {
            continue;
        }
        let cmd = w.last().unwrap().clone();
        let args: Vec<&str> = cmd.split(' ').skip(1).collect();
        let o = crate::common::bin()
            .args(&args)
            .current_dir(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{cmd}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let row: Vec<&str> = inst
            .lines()
            .find(|l| {
                let f: Vec<&str> = l.split(',').collect();
                f[0] == instance && f[3] == ctrl
            })
            .unwrap()
            .split(',')
            .collect();
        for name in [
            "ise_1",
            "ise_2",
            "ub_1",
            "ub_2",
            "ub",
            "ee_ub",
            "u_peak_1",
            "sat_frac",
            "diverged_at",
        ] {
            let col = head.iter().position(|h| *h == name).unwrap();
            let want: Option<f64> = row[col].parse().ok();
            assert_eq!(v[name].as_f64(), want, "{cmd}: {name}");
        }
        assert_eq!(
            v["diverged"].as_bool().unwrap().to_string(),
            row[head.iter().position(|h| *h == "diverged").unwrap()]
        );
        replayed += 1;
    }
    assert_eq!(replayed, 3);
    // The report lists them and draws each controller's worst trace.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Worst runs") && md.contains("charts/worst_adrc.png"),
        "{md}"
    );
}

/// Every shipped study runs on a fresh clone with the README's command: no tracked file
/// lies where a run writes (`results/<name>` and its `.search`, `.rare`, `.stability`,
/// `.partial` and shard siblings), no study is named `reference` (the committed results'
/// folder, `results/reference/`), and each study whose results are committed has them
/// there.
#[test]
fn shipped_studies_write_where_nothing_is_committed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = std::process::Command::new("git")
        .args(["ls-files", "results"])
        .current_dir(root)
        .output()
        .expect("git runs (the tests run in a checkout)");
    assert!(o.status.success());
    let tracked = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        tracked.lines().count() > 20
            && tracked.lines().all(|l| l.starts_with("results/reference/")),
        "tracked files under results/ outside results/reference/:\n{tracked}"
    );
    let mut names = Vec::new();
    for e in std::fs::read_dir(root.join("studies")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = mc_study::study::validate::load(&p, &[]).unwrap();
            names.push(s.name);
        }
    }
    assert!(names.len() >= 5, "{names:?}");
    assert!(!names.iter().any(|n| n == "reference"), "{names:?}");
    for n in crate::common::REFERENCES {
        assert!(names.iter().any(|x| x == n) && root.join("results/reference").join(n).is_dir());
    }
}

/// The written reading covers a sweep without a true-delay axis: per controller, where on
/// the grid no run failed and where it is robust, in the axes' own terms, and its best
/// cell. On observer bandwidth × assumed delay (the true delay fixed at 50 ms) the
/// predictor ADRC fails where the assumed delay is far from the true one; the reading
/// names the grid's values, and what it says of each cell is what cells.csv holds.
#[test]
fn the_reading_covers_any_two_axis_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "g.toml",
        "[study]\nname = \"g\"\nsamples = 8\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 2.0\n[plant]\ndelay = 0.05\n[sweep]\n\"controller.observer.omega_n\" = [10.0, 20.0, 35.0]\n\"controller.assumed_delay\" = [0.03, 0.05]\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n",
    );
    let out = dir.path().join("g");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(!md.contains("The reading covers the first cell"), "{md}");
    assert!(
        md.contains("swept: 2 values, 0.03–0.05 s"),
        "the assumed delay is swept: {md}"
    );
    let line = md
        .lines()
        .find(|l| l.starts_with("- **adrc_predictor**: "))
        .unwrap_or_else(|| panic!("no reading line: {md}"));
    assert!(
        line.contains("Its best cell is controller.observer.omega_n = "),
        "{line}"
    );
    // Which cells had no failure, from cells.csv, and the reading's words for them.
    let cells = std::fs::read_to_string(out.join("cells.csv")).unwrap();
    let head: Vec<&str> = cells.lines().next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let free: Vec<(String, String)> = cells
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[col("diverged")] == "0")
        .map(|f| {
            (
                f[col("controller.observer.omega_n")].to_string(),
                f[col("controller.assumed_delay")].to_string(),
            )
        })
        .collect();
    if free.is_empty() {
        assert!(line.contains("runs failed in every cell"), "{line}");
    } else if free.len() == 6 {
        assert!(line.contains("no run failed in any cell"), "{line}");
    } else {
        assert!(
            line.contains(&format!("no run failed in {} of 6 cells", free.len())),
            "{line}"
        );
        // Each assumed delay's row: the bandwidths without a failure, consecutive ones
        // of the axis [10, 20, 35] joined as a–b.
        let grid = ["10", "20", "35"];
        for ad in ["0.03", "0.05"] {
            let mask: Vec<bool> = grid
                .iter()
                .map(|wn| free.iter().any(|(w, a)| w == wn && a == ad))
                .collect();
            let mut parts = Vec::new();
            let mut i = 0;
            while i < 3 {
                if !mask[i] {
                    i += 1;
                    continue;
                }
                let mut j = i;
                while j + 1 < 3 && mask[j + 1] {
                    j += 1;
                }
                parts.push(if j > i {
                    format!("{}–{}", grid[i], grid[j])
                } else {
                    grid[i].to_string()
                });
                i = j + 1;
            }
            if parts.is_empty() {
                assert!(
                    !line.contains(&format!("controller.assumed_delay = {ad}:")),
                    "{line}"
                );
            } else {
                let want = format!(
                    "controller.assumed_delay = {ad}: controller.observer.omega_n = {}",
                    parts.join(", ")
                );
                assert!(line.contains(&want), "{want:?} not in {line}");
            }
        }
    }
}

/// On a one-axis sweep of a key other than the true delay, the reading names the axis's
/// values where no run failed.
#[test]
fn the_reading_covers_a_one_axis_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "o.toml",
        "[study]\nname = \"o\"\nsamples = 4\ncontrollers = [\"adrc_predictor\", \"pid_predictor\"]\n[sim]\nduration = 2.0\n[sweep]\n\"plant.m2\" = [0.4, 0.6, 0.8]\n[random]\n\"plant.ka\" = { dist = \"uniform\", min = 0.95, max = 1.05 }\n",
    );
    let out = dir.path().join("o");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for c in ["adrc_predictor", "pid_predictor"] {
        let line = md
            .lines()
            .find(|l| l.starts_with(&format!("- **{c}**: ")))
            .unwrap_or_else(|| panic!("no reading of {c}: {md}"));
        assert!(
            line.contains("no run failed in any cell")
                || line.contains("no run failed at plant.m2 = ")
                || line.contains("runs failed in every cell"),
            "{line}"
        );
        assert!(line.contains("Its best cell is plant.m2 = "), "{line}");
    }
}

/// The heatmaps' layout of an uneven axis: each value at its cell's centre, cells reaching
/// halfway to their neighbours (ωn = 10, 15, …, 35, 45: the 45 cell spans 40–50); and a
/// boundary that is straight in the parameters is drawn straight. The level set of the
/// plane `ρ = a·x + b·y` sampled as the ρ plane behind the drawn line is (linear in the
/// values between cell centres), put through marching squares and the layout, lies on the
/// exact line `a·x + b·y = 1` in the values (with equal cells it would bend at the
/// uneven step: checked too, so the check can fail).
#[test]
fn uneven_axes_are_drawn_in_proportion_and_lines_stay_straight() {
    use mc_study::analysis::stability::contour::segments;
    use mc_study::report::layout::{CellAxis, Spacing};
    let xs = [0.03, 0.035, 0.04, 0.045, 0.05, 0.055, 0.06];
    let ys = [10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 45.0];
    let (lx, ly) = (CellAxis::of(&xs), CellAxis::of(&ys));
    assert_eq!(
        (lx.spacing(), ly.spacing()),
        (Spacing::Linear, Spacing::Linear)
    );
    assert_eq!(ly.cell(6), (40.0, 50.0));
    assert_eq!(ly.cell(5), (32.5, 40.0));
    assert_eq!(ly.cell(0), (7.5, 12.5));
    for (i, y) in ys.iter().enumerate() {
        assert_eq!(ly.centre(i), *y);
        assert_eq!(ly.value(ly.at(i as f64 + 0.5)), Some(*y));
    }
    // Geometric values are laid out on their logarithms, unsorted ones as equal cells.
    assert_eq!(
        CellAxis::of(&[1.0, 10.0, 100.0, 1000.0]).spacing(),
        Spacing::Log
    );
    let g = CellAxis::of(&[0.5, 1.0, 2.0, 4.0]);
    assert_eq!(g.spacing(), Spacing::Log);
    assert!((g.value(g.edge(1)).unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
    assert_eq!(CellAxis::of(&[3.0, 1.0, 2.0]).spacing(), Spacing::Equal);
    // Decreasing values: the first value still drawn first (left), in proportion.
    let d = CellAxis::of(&[45.0, 35.0, 30.0]);
    assert_eq!(d.spacing(), Spacing::Linear);
    assert!(d.centre(0) < d.centre(1));
    assert_eq!(d.value(d.centre(1)), Some(35.0));

    let (a, b) = (12.0, 0.01);
    let refine = 4;
    let along = |v: &[f64], t: usize| {
        let (i, f) = (t / refine, t % refine);
        if f == 0 {
            v[i]
        } else {
            let w = f as f64 / refine as f64;
            v[i] * (1.0 - w) + v[i + 1] * w
        }
    };
    let (nx, ny) = ((xs.len() - 1) * refine + 1, (ys.len() - 1) * refine + 1);
    let grid: Vec<Vec<f64>> = (0..ny)
        .map(|j| {
            (0..nx)
                .map(|i| a * along(&xs, i) + b * along(&ys, j))
                .collect()
        })
        .collect();
    let segs: Vec<[(f64, f64); 2]> = segments(&grid, 1.0)
        .into_iter()
        .map(|s| s.map(|(x, y)| (x / refine as f64 + 0.5, y / refine as f64 + 0.5)))
        .collect();
    assert!(segs.len() > 10, "{} segments", segs.len());
    let mut worst_equal = 0.0f64;
    for [p, q] in &segs {
        for (x, y) in [p, q] {
            let (vx, vy) = (lx.value(lx.at(*x)).unwrap(), ly.value(ly.at(*y)).unwrap());
            assert!(
                (a * vx + b * vy - 1.0).abs() < 1e-9,
                "({vx}, {vy}) off the line"
            );
            // The same point read on equal cells (value = linear in the cell index).
            let eq = |v: &[f64], c: f64| {
                let t = (c - 0.5) / (v.len() - 1) as f64;
                v[0] + t * (v[v.len() - 1] - v[0])
            };
            worst_equal = worst_equal.max((a * eq(&xs, *x) + b * eq(&ys, *y) - 1.0).abs());
        }
    }
    assert!(
        worst_equal > 1e-3,
        "equal cells would draw it straight too: {worst_equal}"
    );
}

/// The outline around the cells shown not to fail: one closed polyline around a block
/// inside the grid (its 8 unit edges), a cell in a corner of the grid closed along the
/// grid's border (its 4 edges), the whole grid its frame, and nothing inside no line.
#[test]
fn outline_follows_cell_edges_as_whole_polylines() {
    use mc_study::report::layout::outline;
    let grid = |rows: &[&str]| -> Vec<Vec<bool>> {
        rows.iter()
            .map(|r| r.chars().map(|c| c == '#').collect())
            .collect()
    };
    let closed = |rows: &[&str], n: usize| {
        let lines = outline(&grid(rows));
        assert_eq!(lines.len(), 1, "{lines:?}");
        let l = &lines[0];
        assert_eq!(l.len(), n + 1, "{l:?}");
        assert_eq!(l[0], l[n], "closed: {l:?}");
        l.clone()
    };
    for p in closed(&["....", ".##.", ".##.", "...."], 8) {
        assert!(
            [1, 2, 3].contains(&p.0) && [1, 2, 3].contains(&p.1),
            "{p:?}"
        );
    }
    let mut corner = closed(&["#..", "...", "..."], 4);
    corner.sort();
    corner.dedup();
    assert_eq!(corner, vec![(0, 0), (0, 1), (1, 0), (1, 1)]);
    // A band touching two sides: the frame closes it (a pid_predictor band on gain_delay).
    let band = closed(&[".##.", ".##.", ".##."], 10);
    assert!(band.contains(&(1, 0)) && band.contains(&(3, 3)), "{band:?}");
    closed(&["###", "###"], 10);
    assert!(outline(&grid(&["...", "..."])).is_empty());
}
