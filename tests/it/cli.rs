//! The command line as a user meets it: validate, sim (JSON and trace), run (results
//! folder, refusal without --force, manifest), and the resolved study's round trip.

use crate::common::{run, stderr, study, write};

const SMALL: &str = "[study]\nname = \"small\"\nsamples = 3\ncontrollers = [\"adrc_predictor\", \"adrc\"]\n[sim]\nduration = 0.5\n[sweep]\n\"controller.observer.omega_n\" = { from = 20.0, to = 40.0, steps = 3 }\n[random]\n\"plant.ka\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n";

#[test]
fn validate_prints_the_size_of_the_study() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", SMALL);
    let o = run(&["validate", p.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains(
            "3 cells × 3 samples = 9 instances, 2 controllers → 18 runs, 5000 plant steps each"
        ),
        "{out}"
    );
    assert!(!out.contains("note:"), "{out}");
    // How long the run would take, timed on the study's own runs (here all 18 of them).
    assert!(
        out.contains("  time: about ")
            && out.contains("for `mc-study run` on this machine's CPU engine (")
            && out.contains("timed on 18 of its 18 runs"),
        "{out}"
    );
    // A shipped study whose sweep does not act on one of its controllers says so.
    let o = run(&["validate", "studies/gain_delay.toml"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains("  note: controller.observer.omega_n (swept) does not act on pid_predictor: it has no GPI observer"),
        "{out}"
    );
}

#[test]
fn sim_prints_metrics_and_writes_a_trace() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", SMALL);
    let tr = dir.path().join("trace.csv");
    let o = run(&[
        "sim",
        p.to_str().unwrap(),
        "--trace",
        tr.to_str().unwrap(),
        "--controller",
        "adrc_predictor",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "ise_1",
        "ise_2",
        "ub_1",
        "ub_2",
        "ub",
        "ee_ub",
        "u_peak_1",
        "u_peak_2",
        "sat_frac",
        "diverged",
        "diverged_at",
    ] {
        assert!(v.get(k).is_some(), "missing {k} in {v}");
    }
    assert_eq!(v["controller"], "adrc_predictor");
    assert_eq!(v["diverged"], false);
    let t = std::fs::read_to_string(&tr).unwrap();
    assert!(t.starts_with(
        "t,q_1,q_2,q_ref_1,q_ref_2,y_hat0_1,y_hat0_2,rho0_1,rho0_2,v_1,v_2,u_1,u_2,ud_1,ud_2,x,y,x_ref,y_ref\n"
    ));
    assert_eq!(t.lines().count(), 1 + 500);
    assert!(dir.path().join("trace.png").is_file() && dir.path().join("trace.svg").is_file());
    let o = run(&["sim", p.to_str().unwrap(), "--instance", "99"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("out of range"), "{}", stderr(&o));
}

#[test]
fn run_writes_results_and_refuses_to_overwrite_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", SMALL);
    let out = dir.path().join("res");
    let args = ["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            ".mc-study",
            "cells.csv",
            "charts",
            "filtering.csv",
            "instances.csv",
            "linear_stability.json",
            "manifest.json",
            "report.html",
            "report.md",
            "study.toml",
            "summary.json",
            "worst",
            "worst_runs.csv"
        ]
    );
    let inst = std::fs::read_to_string(out.join("instances.csv")).unwrap();
    assert!(inst.starts_with("instance,cell,sample,controller,controller.observer.omega_n,plant.ka,ise_1,ise_2,ub_1,ub_2,ub,ee_ub,u_peak_1,u_peak_2,sat_frac,diverged,diverged_at\n"), "{inst}");
    assert_eq!(inst.lines().count(), 1 + 18);
    let cells = std::fs::read_to_string(out.join("cells.csv")).unwrap();
    assert_eq!(cells.lines().count(), 1 + 6);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["instances"], 9);
    assert_eq!(m["backend"], "cpu");
    assert!(m["instance_steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(m["git_commit"].as_str().unwrap().len() >= 7);
    // Refused without --force, and the old results stay.
    let before = std::fs::read(out.join("instances.csv")).unwrap();
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read(out.join("instances.csv")).unwrap(), before);
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = run(&forced);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(out.join("instances.csv")).unwrap(), before);
}

#[test]
fn resolved_study_parses_back_to_the_same_study() {
    for text in [
        SMALL,
        include_str!("../../studies/gain_delay.toml"),
        include_str!("../../studies/quickstart.toml"),
        include_str!("../../studies/linear_boundary.toml"),
        include_str!("../../studies/sensitivity.toml"),
    ] {
        let s = study(text);
        let again = study(&s.resolved);
        assert_eq!(again.resolved, s.resolved);
        assert_eq!(again.double_integrator, s.double_integrator);
        assert_eq!(again.backlash, s.backlash);
        assert_eq!(again.nominal, s.nominal);
        assert_eq!(again.sweep, s.sweep);
        assert_eq!(again.random, s.random);
        assert_eq!(again.n_jobs(), s.n_jobs());
    }
}

#[test]
fn keys_reference_in_the_docs_is_current() {
    let o = run(&["keys"]);
    let keys = String::from_utf8_lossy(&o.stdout).to_string();
    let doc = include_str!("../../docs/keys.md");
    assert!(
        doc.contains(&keys),
        "docs/keys.md is stale: paste `mc-study keys` into it"
    );
}

#[test]
fn an_unwritable_output_folder_is_a_clear_error_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", SMALL);
    // A results folder inside a regular file cannot be created, even by root.
    let blocker = write(dir.path(), "blocker", "not a folder");
    let out = blocker.join("res");
    let o = run(&["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("cannot") && err.contains("blocker"), "{err}");
    let mut left: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    left.sort();
    assert_eq!(left, ["blocker", "s.toml"]);
}

/// A small tmpfs, unmounted on drop (the tests run as root, as CI does).
struct FullDisk(std::path::PathBuf);
impl Drop for FullDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_is_a_clear_error_and_earlier_results_stay_intact() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", SMALL);
    let mnt = dir.path().join("disk");
    std::fs::create_dir(&mnt).unwrap();
    let ok = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=48k", "tmpfs"])
        .arg(&mnt)
        .status()
        .unwrap();
    assert!(ok.success(), "this test needs root to mount a small tmpfs");
    let _guard = FullDisk(mnt.clone());
    // Earlier results, small enough to fit.
    let out = mnt.join("res");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("instances.csv"), "earlier results\n").unwrap();
    std::fs::write(out.join(".mc-study"), "mc-study results\n").unwrap();
    let o = run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("No space left on device") || err.contains("os error 28"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("instances.csv")).unwrap(),
        "earlier results\n"
    );
    let left: Vec<String> = std::fs::read_dir(&mnt)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| !n.ends_with(".partial"))
        .collect();
    assert_eq!(left, ["res"], "half-written folders left behind");
    // What the checkpoint keeps, the error says how to finish; it holds no stray file.
    let partial = mnt.join("res.partial");
    if partial.exists() {
        assert!(
            err.contains("--resume"),
            "a checkpoint is left, but no resume hint:\n{err}"
        );
        let files: Vec<String> = std::fs::read_dir(&partial)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        assert!(files.iter().all(|f| !f.ends_with(".tmp")), "{files:?}");
    }
}

#[test]
fn stability_writes_its_table_report_and_charts() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(
        dir.path(),
        "st.toml",
        "[study]\nname = \"st\"\ncontrollers = [\"adrc\", \"adrc_predictor\"]\n[controller]\nassumed_delay = 0.02\n[sweep]\n\"plant.delay\" = [0.0, 0.01, 0.02, 0.03]\n\"controller.observer.omega_n\" = [20.0, 35.0]\n",
    );
    let out = dir.path().join("st.stability");
    let o = run(&[
        "stability",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--max-delay",
        "0.06",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("stability.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 8 * 2);
    assert!(
        rows[0].starts_with("cell,plant.delay,controller.observer.omega_n,controller,rho,stable,")
    );
    // Unstable cells have no margin; stable ones have one.
    for r in &rows[1..] {
        let f: Vec<&str> = r.split(',').collect();
        let stable = f[5] == "true";
        assert_eq!(stable, f[4].parse::<f64>().unwrap() < 1.0);
        // delay_margin_s, before the two continuous-root columns.
        assert_eq!(stable, !f[f.len() - 3].is_empty(), "{r}");
        // The continuous loop's rightmost root is found for every cell here.
        assert!(f[f.len() - 2].parse::<f64>().is_ok(), "{r}");
    }
    for c in ["adrc", "adrc_predictor"] {
        let png = out.join(format!("charts/heat_{c}_rho.png"));
        assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    }
    let md = std::fs::read_to_string(out.join("stability.md")).unwrap();
    assert!(md.contains("| adrc |") && md.contains("charts/heat_adrc_rho.png"));
    // An existing folder is refused without --force, and left as it was.
    let o = run(&[
        "stability",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("stability.csv")).unwrap(),
        csv
    );
    let o = run(&["stability", study.to_str().unwrap(), "--max-delay=3"]);
    assert!(stderr(&o).contains("--max-delay"), "{}", stderr(&o));
}

#[test]
fn report_on_a_missing_folder_and_resume_of_a_complete_run_say_what_is_so() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing-here");
    let o = run(&["report", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("does not exist"), "{}", stderr(&o));
    let p = write(dir.path(), "s.toml", SMALL);
    let out = dir.path().join("res");
    let args = ["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()];
    assert!(run(&args).status.success());
    let mut again = args.to_vec();
    again.push("--resume");
    let o = run(&again);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("the run is complete") && stderr(&o).contains("nothing to resume"),
        "{}",
        stderr(&o)
    );
}

/// Every subcommand, argument and flag has a description, in the command tree and in what
/// `mc-study <command> --help` prints (each argument's name followed by its help text).
#[test]
fn every_argument_of_every_command_has_a_description() {
    use clap::CommandFactory;
    let cli = mc_study::run::cli::Cli::command();
    let mut checked = 0;
    for sub in cli.get_subcommands() {
        let name = sub.get_name();
        assert!(sub.get_about().is_some(), "`{name}` has no description");
        let o = run(&[name, "--help"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let help = String::from_utf8_lossy(&o.stdout).to_string();
        for a in sub.get_arguments() {
            let id = a.get_id().as_str();
            if id == "help" {
                continue;
            }
            let text = a
                .get_help()
                .unwrap_or_else(|| panic!("`{name}`: argument `{id}` has no description"))
                .to_string();
            assert!(
                text.len() > 10,
                "`{name} {id}`: description too short: {text}"
            );
            let shown = match a.get_long() {
                Some(l) => format!("--{l}"),
                None => format!("<{}>", id.to_uppercase()),
            };
            let at = help
                .find(&format!("  {shown}"))
                .unwrap_or_else(|| panic!("`{name} --help` does not list {shown}:\n{help}"));
            // The description follows the name, on its line or the next (long help).
            let after: String = help[at..].lines().take(2).collect::<Vec<_>>().join(" ");
            let words: String = text
                .split_whitespace()
                .take(3)
                .collect::<Vec<_>>()
                .join(" ");
            assert!(
                after
                    .split_whitespace()
                    .collect::<Vec<_>>()
                    .join(" ")
                    .contains(&words),
                "`{name} --help`: {shown} is not followed by its description `{words}`:\n{help}"
            );
            checked += 1;
        }
    }
    assert!(checked > 30, "only {checked} arguments checked");
}

/// `mc-study keys` lists every key a study file may set, each with its valid values,
/// default and meaning; every key the shipped studies set is among them.
#[test]
fn keys_lists_every_key_with_a_description() {
    use mc_study::study::params::{DEFS, OTHER_DEFS};
    let o = run(&["keys"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let mut listed = std::collections::BTreeSet::new();
    for line in out.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        let key = cells[0].trim_matches('`').to_string();
        assert!(cells.len() >= 4, "{line}");
        assert!(
            cells.iter().all(|c| !c.is_empty()),
            "`{key}`: an empty column in {line}"
        );
        assert!(
            cells.last().unwrap().len() > 5,
            "`{key}` has no meaning: {line}"
        );
        assert!(listed.insert(key.clone()), "`{key}` listed twice");
    }
    let registry: std::collections::BTreeSet<String> = DEFS
        .iter()
        .map(|d| d.key)
        .chain(OTHER_DEFS.iter().map(|d| d.key))
        .map(str::to_string)
        .collect();
    assert_eq!(listed, registry);
    for k in [
        "study.name",
        "study.seed",
        "reference.radius",
        "plant.transmission",
        "controller.input_gain",
    ] {
        assert!(listed.contains(k), "{k}");
    }
    // Every key of every shipped study (sections' keys; [sweep], [random] and
    // [tune.design] name keys too).
    for e in std::fs::read_dir("studies").unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let doc: toml::Table = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        for (section, t) in &doc {
            let toml::Value::Table(t) = t else { continue };
            for (k, v) in t {
                let key = match section.as_str() {
                    "sweep" | "random" => k.clone(),
                    _ => format!("{section}.{k}"),
                };
                let keys: Vec<String> = match v {
                    // [tune.design] names keys, as [sweep] does.
                    toml::Value::Table(sub) if key == "tune.design" => {
                        std::iter::once(key).chain(sub.keys().cloned()).collect()
                    }
                    toml::Value::Table(sub) if !matches!(section.as_str(), "sweep" | "random") => {
                        sub.keys().map(|s| format!("{key}.{s}")).collect()
                    }
                    _ => vec![key],
                };
                for key in keys {
                    let base = key.trim_end_matches(".1").trim_end_matches(".2");
                    assert!(
                        listed.contains(base),
                        "{}: `{key}` is not in `mc-study keys`",
                        p.display()
                    );
                }
            }
        }
    }
}

/// `bench` prints the fraction of the estimated peak, with how the peak is made up, and
/// `--compare` the ratio to another binary's figure (here this binary itself: about 1).
#[test]
fn bench_prints_its_fraction_of_peak_and_compares_with_another_binary() {
    let me = env!("CARGO_BIN_EXE_mc-study");
    let o = crate::common::run(&[
        "bench",
        "--instances",
        "32",
        "--duration",
        "1.0",
        "--compare",
        me,
    ]);
    assert!(o.status.success(), "{}", crate::common::stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out
        .lines()
        .find(|l| l.contains("% of this machine's estimated float64 peak"))
        .unwrap_or_else(|| panic!("no peak line in:\n{out}"));
    let pct: f64 = line.split_whitespace().next().unwrap().parse().unwrap();
    assert!(pct > 0.0 && pct < 100.0, "{line}");
    assert!(
        line.contains("float64 lanes") && line.contains("flop per step"),
        "{line}"
    );
    let cmp = out
        .lines()
        .find(|l| l.starts_with("against "))
        .unwrap_or_else(|| panic!("no comparison in:\n{out}"));
    let ratio: f64 = cmp
        .rsplit_once(": ")
        .unwrap()
        .1
        .split('×')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // The same binary against itself: only the machine's noise separates them, and the
    // tests run side by side, so the bound is loose; a ratio of the wrong units (per
    // second against per step, or inverted twice) is off by orders of magnitude.
    assert!(ratio > 0.1 && ratio < 10.0, "{cmp}");
    let o = crate::common::run(&[
        "bench",
        "--instances",
        "8",
        "--duration",
        "0.1",
        "--compare",
        "/bin/true",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        crate::common::stderr(&o).contains("no CPU benchmark line"),
        "{}",
        crate::common::stderr(&o)
    );
}
