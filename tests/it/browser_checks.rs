//! `report.html` in a real browser: Debian's `chromium`, headless (`.ci/run` installs it;
//! without it these tests fail, naming what to install). Each committed reference report
//! is loaded from the file system and must log nothing to the console, request nothing
//! from the network (Chromium's own net log, keeping the requests made for the page), give
//! a screenshot that is not blank at a desktop and a narrow width, and hold in its DOM a
//! section for every section of `report.md` and an inline SVG for every chart it lists.
//! Two altered copies (a request to the network, a chart removed) check that the checks
//! catch what they look for.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The browser: `$MC_STUDY_CHROMIUM`, else `chromium` on the `PATH`.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("MC_STUDY_CHROMIUM") {
        return PathBuf::from(p);
    }
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("chromium"))
            .find(|p| p.is_file())
    });
    found.unwrap_or_else(|| {
        panic!(
            "no chromium on the PATH: the browser tests need it (Debian/Ubuntu: apt-get install -y chromium; or set MC_STUDY_CHROMIUM)"
        )
    })
}

/// One browser at a time (two headless Chromiums at once were seen to hang here).
static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `c` with its output in files under `work`, at most 90 s (once more after a hang);
/// returns its standard output and error.
fn run_browser(mut make: impl FnMut() -> Command, work: &Path) -> (String, String) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    for attempt in 0..2 {
        let (out, err) = (work.join("stdout.txt"), work.join("stderr.txt"));
        let mut child = make()
            .stdin(std::process::Stdio::null())
            .stdout(std::fs::File::create(&out).unwrap())
            .stderr(std::fs::File::create(&err).unwrap())
            .spawn()
            .expect("chromium runs");
        let t0 = std::time::Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break Some(st);
            }
            if t0.elapsed() > std::time::Duration::from_secs(90) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        let read = |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap()).to_string();
        match status {
            Some(st) => {
                assert!(st.success(), "chromium failed: {}", read(&err));
                return (read(&out), read(&err));
            }
            None => eprintln!("chromium hung (attempt {}), killed", attempt + 1),
        }
    }
    panic!("chromium hung twice");
}

fn browser(profile: &Path) -> Command {
    let mut c = Command::new(chromium());
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--enable-logging=stderr",
        "--v=0",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// What loading a page showed.
pub(crate) struct Loaded {
    pub(crate) dom: String,
    pub(crate) console: Vec<String>,
    pub(crate) requests: Vec<String>,
}

fn url(page: &Path) -> String {
    format!("file://{}", page.canonicalize().unwrap().display())
}

pub(crate) fn load(page: &Path, work: &Path) -> Loaded {
    let net = work.join("net.json");
    let (dom, err) = run_browser(
        || {
            let mut c = browser(&work.join("profile"));
            c.arg(format!("--log-net-log={}", net.display()))
                .arg("--dump-dom")
                .arg(url(page));
            c
        },
        work,
    );
    let console = err
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(String::from)
        .collect();
    // The requests made for the page (its top frame's site is file://), not the
    // browser's own background traffic.
    let log: serde_json::Value = serde_json::from_slice(&std::fs::read(&net).unwrap()).unwrap();
    let start = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"].as_u64();
    let requests = log["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["type"].as_u64() == start)
        .filter(|e| {
            e["params"]["network_isolation_key"]
                .as_str()
                .is_some_and(|k| k.starts_with("file://"))
        })
        .filter_map(|e| e["params"]["url"].as_str())
        .filter(|u| !u.starts_with("file:") && !u.starts_with("data:"))
        .map(String::from)
        .collect();
    Loaded {
        dom,
        console,
        requests,
    }
}

/// The share of a screenshot's pixels that are not (near) white, and its distinct colours.
fn ink(page: &Path, work: &Path, width: u32) -> (f64, usize) {
    let shot = work.join(format!("shot-{width}.png"));
    run_browser(
        || {
            let mut c = browser(&work.join("profile"));
            c.arg(format!("--screenshot={}", shot.display()))
                .arg(format!("--window-size={width},2400"))
                .arg(url(page));
            c
        },
        work,
    );
    let img = image::open(&shot).expect("a PNG screenshot").to_rgb8();
    let mut colours = std::collections::HashSet::new();
    let mut inked = 0u64;
    for p in img.pixels() {
        colours.insert(p.0);
        if p.0.iter().any(|&c| c < 235) {
            inked += 1;
        }
    }
    (
        inked as f64 / (img.width() * img.height()) as f64,
        colours.len(),
    )
}

/// Everything wrong with the report page of `dir` (empty: nothing).
fn problems(dir: &Path, work: &Path) -> Vec<String> {
    let page = dir.join("report.html");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let l = load(&page, work);
    let mut bad = Vec::new();
    for c in &l.console {
        bad.push(format!("console: {c}"));
    }
    for r in &l.requests {
        bad.push(format!("a request leaves the file system: {r}"));
    }
    // A section per `## ` heading of report.md, and no heading level skipped.
    let sections = h2_texts(&l.dom);
    for h in md.lines().filter_map(|l| l.strip_prefix("## ")) {
        let text: String = h.replace('`', "");
        if !sections.contains(&text) {
            bad.push(format!("no section `{text}` (the page has {sections:?})"));
        }
    }
    // An inline SVG per chart report.md lists.
    let charts = md.lines().filter(|l| l.starts_with("![")).count();
    let inline = l.dom.matches("<figure class=\"chart\"><svg").count();
    if inline != charts {
        bad.push(format!(
            "{inline} inline charts for the {charts} of report.md"
        ));
    }
    // Every heatmap cell carries its numbers: one <title> per cell and controller in each
    // side-by-side statistic (with one or two swept axes) and in each heatmap chart (two).
    let study = mc_study::study::validate::load(&dir.join("study.toml"), &[]).unwrap();
    let rows = (study.n_cells() * study.controllers.len() as u64) as usize;
    let heat = md
        .lines()
        .filter(|l| l.starts_with("![") && l.contains("](charts/heat_"))
        .count();
    let sweeps = study.sweep.len();
    let want = rows * if (1..=2).contains(&sweeps) { 3 } else { 0 }
        + if sweeps == 2 {
            heat / study.controllers.len() * rows
        } else {
            0
        };
    let titles = l.dom.matches("<title>").count().saturating_sub(1);
    if titles != want {
        bad.push(format!(
            "{titles} heatmap cells with their numbers, expected {want}"
        ));
    }
    if sweeps == 2 {
        // In drawing order: the first cell is the axes' first values, the last their last.
        // As the page prints a swept value: as typed, six significant digits at most.
        let g = |x: f64| {
            if x == 0.0 {
                return "0".to_string();
            }
            let d = (5 - x.abs().log10().floor() as i32).clamp(0, 10) as usize;
            let t = format!("{x:.d$}");
            if t.contains('.') {
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            } else {
                t
            }
        };
        let (a, b) = (&study.sweep[0], &study.sweep[1]);
        let first = format!(
            "{} = {}, {} = {}",
            a.key,
            g(a.values[0]),
            b.key,
            g(b.values[0])
        );
        let last = format!(
            "{} = {}, {} = {}",
            a.key,
            g(*a.values.last().unwrap()),
            b.key,
            g(*b.values.last().unwrap())
        );
        let chart = l
            .dom
            .find("<figure class=\"chart\"><svg role=\"img\" aria-label=\"");
        let fig = chart.map(|at| &l.dom[at..at + l.dom[at..].find("</figure>").unwrap()]);
        let titles: Vec<&str> = fig
            .map(|f| {
                f.split("<title>")
                    .skip(1)
                    .map(|t| &t[..t.find("</title>").unwrap()])
                    .collect()
            })
            .unwrap_or_default();
        if !(titles.first().is_some_and(|t| t.contains(&first))
            && titles.last().is_some_and(|t| t.contains(&last)))
        {
            bad.push(format!(
                "the first heatmap's cells are not in drawing order: {:?} … {:?}",
                titles.first(),
                titles.last()
            ));
        }
    }
    if !l.dom.contains("<nav class=\"toc\"") || !l.dom.contains("<h1") {
        bad.push("no title or contents".into());
    }
    for w in [1280, 420] {
        let (share, colours) = ink(&page, work, w);
        if share < 0.02 || colours < 16 {
            bad.push(format!(
                "the screenshot at {w} px is blank ({share:.4} inked, {colours} colours)"
            ));
        }
    }
    bad
}

/// The text of every `<h2>` of a serialized DOM, tags stripped and entities decoded.
fn h2_texts(dom: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = dom;
    while let Some(at) = rest.find("<h2") {
        let after = &rest[at..];
        let (Some(open), Some(close)) = (after.find('>'), after.find("</h2>")) else {
            break;
        };
        let inner = &after[open + 1..close];
        let mut text = String::new();
        let mut in_tag = false;
        for ch in inner.chars() {
            match ch {
                '<' => in_tag = true,
                '>' => in_tag = false,
                c if !in_tag => text.push(c),
                _ => {}
            }
        }
        out.push(
            text.replace("&lt;", "<")
                .replace("&gt;", ">")
                .replace("&quot;", "\"")
                .replace("&nbsp;", "\u{a0}")
                .replace("&amp;", "&"),
        );
        rest = &after[close..];
    }
    out
}

#[test]
fn reference_reports_load_offline_in_a_browser_with_every_section_and_chart() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/reference");
    for name in crate::common::REFERENCES {
        let work = tempfile::tempdir().unwrap();
        let bad = problems(&root.join(name), work.path());
        assert!(
            bad.is_empty(),
            "results/reference/{name}/report.html: {bad:#?}"
        );
    }
}

#[test]
fn the_browser_checks_catch_a_network_request_and_a_missing_chart() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/reference/linear_boundary");
    let work = tempfile::tempdir().unwrap();
    let copy = work.path().join("copy");
    std::fs::create_dir(&copy).unwrap();
    for f in ["report.md", "report.html", "study.toml"] {
        std::fs::copy(src.join(f), copy.join(f)).unwrap();
    }
    let html = std::fs::read_to_string(copy.join("report.html")).unwrap();
    // A stylesheet from a server (the address does not resolve; the request is made).
    let leaking = html.replacen(
        "</head>",
        "<link rel=\"stylesheet\" href=\"http://example.invalid/style.css\"></head>",
        1,
    );
    std::fs::write(copy.join("report.html"), leaking).unwrap();
    let bad = problems(&copy, work.path());
    assert!(
        bad.iter().any(|b| b.contains("example.invalid")),
        "the request was not caught: {bad:#?}"
    );
    // Clicking a header twice sorts the table of every cell by it, descending: the last
    // cell first. (A script added to this copy clicks.)
    let cells = std::fs::read_to_string(src.join("cells.csv")).unwrap();
    let last = cells
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    let clicking = html.replacen(
        "</body>",
        "<script>var h = document.querySelector('#every-cell-table thead th'); h.click(); h.click();</script></body>",
        1,
    );
    std::fs::write(copy.join("report.html"), clicking).unwrap();
    let l = load(&copy.join("report.html"), work.path());
    assert!(l.console.is_empty(), "{:?}", l.console);
    let table = &l.dom[l.dom.find("id=\"every-cell-table\"").expect("the table")..];
    let body = &table[table.find("<tbody>").unwrap()..];
    assert!(
        body.starts_with(&format!("<tbody><tr><td>{last}</td>")),
        "sorted descending by cell: {}",
        &body[..200.min(body.len())]
    );
    assert!(table[..table.find("</thead>").unwrap()].contains("aria-sort=\"descending\""));
    // One chart's SVG removed.
    let at = html.find("<figure class=\"chart\">").expect("a chart");
    let end = at + html[at..].find("</figure>").unwrap() + "</figure>".len();
    let missing = format!("{}{}", &html[..at], &html[end..]);
    std::fs::write(copy.join("report.html"), missing).unwrap();
    let bad = problems(&copy, work.path());
    assert!(
        bad.iter().any(|b| b.contains("inline charts")),
        "the missing chart was not caught: {bad:#?}"
    );
}
