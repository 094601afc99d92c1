//! What a hostile or careless user can do to the newer commands (search, rare, Parquet
//! tables, `--instances none`, report.html) and the folders they share: a study's text and
//! file name are text in the report (checked in a real browser), locks and checkpoints are
//! never another's, and every saved file read back (state.json, aggregates.json,
//! instances.parquet, a checkpoint) is refused with a clear error when it is not what the
//! tool wrote: never a panic, never a hang, never other numbers.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{bin, forge_checksum, forge_chunk_crc, stderr, write};

/// A tiny study with a drawn key (search and rare need one).
const TINY: &str = "[study]\nname = \"tiny\"\nsamples = 3\nseed = 4\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\nwindow = 0.1\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n[search]\npopulation = 6\ngenerations = 3\n[rare]\nruns = 100\nmax_levels = 2\nrepetitions = 3\n";

/// Runs `cmd` for at most `secs` seconds (killed after, and the test fails: a hang).
fn within(mut cmd: Command, secs: u64) -> Output {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if t0.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "{cmd:?} hung (killed after {secs} s): {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn mc(args: &[&str]) -> Command {
    let mut c = bin();
    c.args(args);
    c
}

/// A clear error: exit 2, `error:` first, no panic or backtrace.
fn assert_clear_error(o: &Output, what: &str) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{what}: not a clear error: {e}");
    assert!(
        e.contains("error: ") && !e.contains("panicked") && !e.contains("RUST_BACKTRACE"),
        "{what}: {e}"
    );
    e
}

/// Never a panic (exit 101) or a signal: success or a clear error.
fn assert_no_panic(o: &Output, what: &str) {
    let e = stderr(o);
    assert!(
        o.status.success() || o.status.code() == Some(2),
        "{what}: exit {:?}: {e}",
        o.status.code()
    );
    assert!(!e.contains("panicked"), "{what}: {e}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Copies the files of folder `from` into a new folder `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

/// A new run checkpoint of `out` for study `st`, in chunks of `chunk`, recording `engine`.
fn checkpoint(
    out: &Path,
    st: &mc_study::study::Study,
    chunk: u64,
    engine: &str,
) -> mc_study::run::checkpoint::Partial {
    mc_study::run::checkpoint::Partial::open(
        out,
        st,
        false,
        false,
        Some(chunk),
        chunk,
        engine,
        &|_| String::new(),
    )
    .unwrap()
}

/// A small deterministic generator for the mutations.
struct Rand(u64);
impl Rand {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) as usize) % n.max(1)
    }
}

/// A random mutation of a text file's bytes: a byte changed, a digit changed, a span
/// deleted, the file cut short, or a span repeated.
fn mutate(text: &[u8], r: &mut Rand) -> Vec<u8> {
    let mut t = text.to_vec();
    let at = r.below(t.len());
    match r.below(5) {
        0 => t[at] = t[at].wrapping_add(1 + r.below(200) as u8),
        1 => {
            let digits: Vec<usize> = (0..t.len()).filter(|&i| t[i].is_ascii_digit()).collect();
            if !digits.is_empty() {
                let i = digits[r.below(digits.len())];
                t[i] = b'0' + ((t[i] - b'0' + 1 + r.below(8) as u8) % 10);
            }
        }
        2 => {
            let end = (at + 1 + r.below(40)).min(t.len());
            t.drain(at..end);
        }
        3 => t.truncate(at),
        _ => {
            let end = (at + 1 + r.below(40)).min(t.len());
            let span = t[at..end].to_vec();
            t.splice(at..at, span);
        }
    }
    t
}

/// A study's description and file name that would be markup and script if they were not
/// escaped: the report and its page show them as text, the page runs none of it and
/// requests nothing (checked in Chromium), and inlines no file but the tool's charts.
#[test]
fn hostile_descriptions_and_file_names_are_text_in_the_report_and_the_page() {
    let dir = tempfile::tempdir().unwrap();
    // A readable SVG outside the folder, which the page must not inline.
    std::fs::write(
        dir.path().join("outside.svg"),
        "<svg xmlns=\"http://www.w3.org/2000/svg\"><script>document.title='FROM-OUTSIDE'</script><text>OUTSIDE-SVG</text></svg>",
    )
    .unwrap();
    let outside = dir.path().join("outside.png");
    let description = format!(
        "<script>document.title='INJECTED'</script>\n<img src=x onerror=\"document.title='INJECTED'\">\n<img src=\"http://127.0.0.1:9/leak.png\">\n![only an image]({})\n\n![missing](missing.png)\n\n[click](javascript:alert(1)) <http://127.0.0.1:9/autolink>\n\n# not a heading | not | a table\n    not code\n<iframe src=\"http://127.0.0.1:9/\"></iframe>",
        outside.display()
    );
    let text = TINY.replace(
        "name = \"tiny\"",
        &format!("name = \"tiny\"\ndescription = '''{description}'''"),
    );
    let name = "<img src=x onerror=document.title='INJ2'> $(touch pwned) |x|.toml";
    let study = write(dir.path(), name, &text);
    let out = dir.path().join("r");
    let o = within(mc(&["run", s(&study), "--out", s(&out)]), 120);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for raw in [
        "<script>",
        "<img",
        "<iframe",
        "](javascript:",
        "\n# not a heading",
    ] {
        // Only escaped: its first punctuation character after a backslash.
        let unescaped = md.match_indices(raw).any(|(i, _)| {
            let at = if raw.starts_with('\n') { i + 1 } else { i };
            !md[..at].ends_with('\\')
        });
        assert!(!unescaped, "report.md holds `{raw}` as markup:\n{md}");
    }
    assert!(md.contains("\\<script\\>"), "{md}");
    let work = tempfile::tempdir().unwrap();
    let l = crate::browser_checks::load(&out.join("report.html"), work.path());
    assert!(l.requests.is_empty(), "requests: {:?}", l.requests);
    assert!(l.console.is_empty(), "console: {:?}", l.console);
    let dom = &l.dom;
    assert!(
        dom.contains("<title>mc-study report: tiny</title>"),
        "a script changed the title"
    );
    assert_eq!(
        dom.matches("<script").count(),
        1,
        "only the page's own script"
    );
    for bad in [
        "<img",
        "<iframe",
        "href=\"javascript:",
        "href=\"http",
        "OUTSIDE-SVG",
        "FROM-OUTSIDE",
    ] {
        assert!(!dom.contains(bad), "the page holds `{bad}`");
    }
    // The words are there, as text.
    for shown in [
        "&lt;script&gt;document.title='INJECTED'&lt;/script&gt;",
        "&lt;img src=x onerror=document.title='INJ2'&gt; $(touch pwned) |x|.toml",
        "# not a heading | not | a table",
    ] {
        assert!(
            dom.contains(shown),
            "the page does not show `{shown}` as text"
        );
    }
    // The report can be drawn again, and says so where a chart of its own is missing.
    std::fs::remove_file(out.join("charts/ub_ecdf.svg")).ok();
    let o = within(mc(&["report", s(&out)]), 120);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!dir.path().join("pwned").exists());
}

/// Random strings of markdown's own characters, escaped as the reports escape a user's
/// words, render (pulldown-cmark, with tables, as the page) as paragraphs of exactly those
/// characters: no tag, link, image, list, heading, table, code or entity.
#[test]
fn escaped_text_renders_as_exactly_its_characters() {
    use mc_study::report::text::{md_line, md_text};
    use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};
    let alphabet: Vec<char> = "ab 1.)\\`*_[]()<>&|~!#-+=:/\"'{}$%^;,?@\n\t\r\u{1b}    &amp;x9é€"
        .chars()
        .collect();
    let mut r = Rand(5);
    for case in 0..3000 {
        let len = 1 + r.below(40);
        let s: String = (0..len)
            .map(|_| alphabet[r.below(alphabet.len())])
            .collect();
        // As shown: a bare CR is a line break, other control characters `�`.
        let shown = |t: &str| -> String {
            t.replace("\r\n", "\n")
                .chars()
                .map(|c| match c {
                    '\r' => '\n',
                    '\n' | '\t' => c,
                    c if c.is_control() => '\u{fffd}',
                    c => c,
                })
                .collect()
        };
        let one_line = shown(&s.replace(['\n', '\r'], " "));
        for (esc, text) in [(md_text(&s), shown(&s)), (md_line(&s), one_line)] {
            let mut got = String::new();
            for e in Parser::new_ext(&esc, Options::ENABLE_TABLES) {
                match e {
                    Event::Text(t) => got.push_str(&t),
                    Event::SoftBreak | Event::HardBreak => got.push('\n'),
                    Event::Start(Tag::Paragraph) | Event::End(TagEnd::Paragraph) => {
                        if !got.is_empty() && !got.ends_with('\n') {
                            got.push('\n');
                        }
                    }
                    e => panic!("case {case}: {s:?} escaped as {esc:?} gives {e:?}"),
                }
            }
            // The characters, line by line, leading and trailing blanks aside (markdown
            // drops them), blank lines as paragraph breaks.
            let norm = |t: &str| {
                t.lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert_eq!(
                norm(&got),
                norm(&text),
                "case {case}: {s:?} escaped as {esc:?}"
            );
        }
    }
}

/// A printed command (`mc-study sim …`, a resume) quotes every word a user wrote, so that a
/// shell given it runs that command with those words and nothing else.
#[test]
fn printed_commands_quote_what_a_user_wrote_for_the_shell() {
    use mc_study::report::text::shell_word;
    let dir = tempfile::tempdir().unwrap();
    for word in [
        "plain/path.toml",
        "with space.toml",
        "it's.toml",
        "$(touch pwned)",
        "`touch pwned`",
        "a;touch pwned",
        "x'\"'\"'y",
        "--set=plant.m2=0.6",
        "",
        "*",
        "~",
        "new\nline",
    ] {
        let o = Command::new("sh")
            .current_dir(dir.path())
            .arg("-c")
            .arg(format!("printf '%s' {}", shell_word(word)))
            .output()
            .unwrap();
        assert_eq!(String::from_utf8_lossy(&o.stdout), word, "{word:?}");
    }
    assert!(!dir.path().join("pwned").exists());
}

/// The lock file is never followed or truncated: a link there, a user's file or a FIFO is
/// refused and left as it was; a dead process's lock (a PID) is taken over.
#[test]
fn a_lock_path_that_is_not_a_lock_file_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let out = dir.path().join("r");
    let lock = dir.path().join(".r.lock");
    let victim = write(dir.path(), "victim.txt", "precious\n");
    std::os::unix::fs::symlink(&victim, &lock).unwrap();
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out)]), 60),
        "a lock that is a link",
    );
    assert!(e.contains("not a lock file"), "{e}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    assert!(
        std::fs::symlink_metadata(&lock)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    std::fs::remove_file(&lock).unwrap();
    // A user's own file of that name.
    std::fs::write(&lock, "my notes\n").unwrap();
    for cmd in ["run", "search", "rare"] {
        let e = assert_clear_error(
            &within(mc(&[cmd, s(&study), "--out", s(&out)]), 60),
            "a lock that is a user's file",
        );
        assert!(e.contains("not a lock file"), "{cmd}: {e}");
        assert_eq!(std::fs::read_to_string(&lock).unwrap(), "my notes\n");
    }
    std::fs::remove_file(&lock).unwrap();
    // A FIFO: refused at once, not waited on.
    let c = std::ffi::CString::new(lock.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out)]), 60),
        "a lock that is a FIFO",
    );
    assert!(e.contains("not a lock file"), "{e}");
    std::fs::remove_file(&lock).unwrap();
    // A dead process's lock.
    std::fs::write(&lock, "4194999").unwrap();
    let o = within(mc(&["run", s(&study), "--out", s(&out)]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!lock.exists());
}

/// `<out>.partial` of one command is never used or deleted by another, `--force` or not,
/// and the message names what it is.
#[test]
fn run_search_and_rare_refuse_each_others_saved_state() {
    use mc_study::results::folder::{Kind, mark};
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let out = dir.path().join("x");
    let partial = dir.path().join("x.partial");
    let listing = |p: &Path| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(p)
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
    // A search's saved state (as an interrupted search leaves it).
    std::fs::create_dir(&partial).unwrap();
    mark(&partial, Kind::SearchCheckpoint).unwrap();
    std::fs::write(
        partial.join("state.json"),
        "{\"version\":2,\"command\":\"search\"}",
    )
    .unwrap();
    let before = listing(&partial);
    for args in [
        vec!["run", s(&study), "--out", s(&out), "--force"],
        vec!["run", s(&study), "--out", s(&out), "--resume"],
        vec!["rare", s(&study), "--out", s(&out), "--force"],
        vec!["rare", s(&study), "--out", s(&out), "--resume"],
    ] {
        let e = assert_clear_error(&within(mc(&args), 60), &args.join(" "));
        assert!(
            e.contains("interrupted `mc-study search`") && e.contains("refusing"),
            "{args:?}: {e}"
        );
        assert_eq!(
            listing(&partial),
            before,
            "{args:?} changed the search's state"
        );
    }
    // An older mc-study's search state, marked as a run's checkpoint.
    mark(&partial, Kind::Checkpoint).unwrap();
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out), "--force"]), 60),
        "a legacy search state",
    );
    assert!(e.contains("interrupted `mc-study search`"), "{e}");
    std::fs::remove_dir_all(&partial).unwrap();
    // A run's checkpoint, which search and rare must leave alone.
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    checkpoint(&out, &st, 1, "cpu float64");
    let before = listing(&partial);
    for args in [
        vec!["search", s(&study), "--out", s(&out), "--force"],
        vec!["search", s(&study), "--out", s(&out), "--resume"],
        vec!["rare", s(&study), "--out", s(&out), "--force"],
    ] {
        let e = assert_clear_error(&within(mc(&args), 60), &args.join(" "));
        assert!(
            e.contains("a run's checkpoint") && e.contains("refusing"),
            "{args:?}: {e}"
        );
        assert_eq!(
            listing(&partial),
            before,
            "{args:?} changed the run's checkpoint"
        );
    }
}

/// A run's checkpoint records its engine: resuming it on another is refused with the
/// command that resumes it on its own, and one that records none is refused too.
#[test]
fn a_run_checkpoint_is_resumed_only_on_its_own_engine() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let out = dir.path().join("x");
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    let gpu = "gpu float32 llvmpipe (LLVM 15.0.7, 256 bits)";
    let p = checkpoint(&out, &st, 1, gpu);
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 60),
        "a GPU checkpoint resumed on the CPU",
    );
    assert!(
        e.contains("never mixes engines")
            && e.contains("--backend gpu --adapter 'llvmpipe (LLVM 15.0.7, 256 bits)'"),
        "{e}"
    );
    std::fs::remove_file(p.dir.join("engine.txt")).unwrap();
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 60),
        "a checkpoint without its engine",
    );
    assert!(e.contains("does not record the engine"), "{e}");
    // On its own engine it resumes.
    std::fs::write(p.dir.join("engine.txt"), "cpu float64\n").unwrap();
    let o = within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Interrupts `search` or `rare` (library call) once its first state is saved, leaving
/// `<out>.partial`; and runs it whole to `<whole>`.
fn interrupted(cmd: &str, study: &Path, out: &Path, whole: &Path) {
    use mc_study::run::cli::{Integrate, SearchArgs, StudyFile};
    use mc_study::run::search::{self as c, Finished};
    use std::sync::atomic::{AtomicBool, Ordering};
    let f: fn(&SearchArgs, &AtomicBool) -> anyhow::Result<Finished> =
        if cmd == "search" { c::search } else { c::rare };
    let args = |o: &Path| SearchArgs {
        common: Integrate {
            file: StudyFile {
                study: study.to_path_buf(),
                sets: Vec::new(),
            },
            out: Some(o.to_path_buf()),
            backend: mc_study::run::Backend::Cpu,
            adapter: None,
            threads: 1,
            force: false,
            resume: false,
        },
    };
    f(&args(whole), &AtomicBool::new(false)).unwrap();
    let stop = AtomicBool::new(false);
    let state = mc_study::run::checkpoint::partial_dir(out).join("state.json");
    std::thread::scope(|sc| {
        sc.spawn(|| {
            while !state.exists() {
                std::thread::sleep(Duration::from_millis(1));
            }
            stop.store(true, Ordering::SeqCst);
        });
        assert!(matches!(
            f(&args(out), &stop).unwrap(),
            Finished::Interrupted
        ));
    });
}

fn same_files(a: &Path, b: &Path, files: &[&str]) -> bool {
    files
        .iter()
        .all(|f| std::fs::read(a.join(f)).ok() == std::fs::read(b.join(f)).ok())
}

/// Edits of a saved search or rare state, by hand (each known to have panicked or run
/// without end before) with the checksum made to match, and at random: each resume gives
/// a clear error within a deadline, or (an edit that changes nothing the state means) the
/// results of the uninterrupted command.
#[test]
fn tampered_search_and_rare_state_is_refused_never_panics_or_hangs() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    type Edit = (&'static str, fn(&mut serde_json::Value));
    let search_edits: [Edit; 8] = [
        ("fewer searches", |v| {
            v["body"]["searches"].as_array_mut().unwrap().pop();
        }),
        ("a population of 3", |v| {
            v["body"]["searches"][0]["config"]["population"] = 3.into()
        }),
        ("a short mean", |v| {
            v["body"]["searches"][0]["mean"]
                .as_array_mut()
                .unwrap()
                .pop();
        }),
        ("a long covariance", |v| {
            v["body"]["searches"][0]["cov"]
                .as_array_mut()
                .unwrap()
                .push(0.5.into());
        }),
        ("a negative step", |v| {
            v["body"]["searches"][0]["sigma"] = (-1.0).into()
        }),
        ("a later generation", |v| {
            v["body"]["searches"][0]["generation"] = 99.into()
        }),
        ("fewer problems", |v| {
            v["problems"].as_array_mut().unwrap().pop();
        }),
        ("a later round", |v| {
            v["round"] = (v["round"].as_u64().unwrap() + 1).into()
        }),
    ];
    let rare_edits: [Edit; 9] = [
        ("no levels behind its chains", |v| {
            v["body"]["sims"][0]["levels"]
                .as_array_mut()
                .unwrap()
                .clear();
        }),
        ("a level's probability changed", |v| {
            v["body"]["sims"][0]["levels"][0]["p"] = 0.5.into()
        }),
        ("more runs than its levels hold", |v| {
            v["body"]["sims"][0]["runs"] = 5000.into()
        }),
        ("fewer simulations", |v| {
            v["body"]["sims"].as_array_mut().unwrap().clear();
        }),
        ("p0 = 1", |v| {
            v["body"]["sims"][0]["config"]["p0"] = 1.0.into()
        }),
        ("p0 = 0", |v| {
            v["body"]["sims"][0]["config"]["p0"] = 0.0.into()
        }),
        ("a million levels", |v| {
            v["body"]["sims"][0]["config"]["max_levels"] = 1_000_000.into()
        }),
        ("another dimension", |v| {
            v["body"]["sims"][0]["k"] = 7.into()
        }),
        ("more runs per level", |v| {
            v["body"]["sims"][0]["config"]["n"] = 999_999.into()
        }),
    ];
    let mut r = Rand(31);
    for (cmd, edits, files) in [
        (
            "search",
            &search_edits[..],
            &["worst.csv", "generations.csv"][..],
        ),
        ("rare", &rare_edits[..], &["rare.csv", "levels.csv"][..]),
    ] {
        let out = dir.path().join(format!("{cmd}-cut"));
        let whole = dir.path().join(format!("{cmd}-whole"));
        interrupted(cmd, &study, &out, &whole);
        let partial = mc_study::run::checkpoint::partial_dir(&out);
        let text = std::fs::read(partial.join("state.json")).unwrap();
        let resume = |state: &[u8], k: usize, what: &str| -> Output {
            let o = dir.path().join(format!("{cmd}-m{k}"));
            let p = mc_study::run::checkpoint::partial_dir(&o);
            copy_dir(&partial, &p);
            std::fs::write(p.join("state.json"), state).unwrap();
            let res = within(
                mc(&[cmd, s(&study), "--out", s(&o), "--resume", "--threads", "1"]),
                60,
            );
            if res.status.success() {
                assert!(
                    same_files(&o, &whole, files),
                    "{cmd}, {what}: other results"
                );
            }
            res
        };
        // By hand, sealed with a matching checksum.
        for (k, (what, edit)) in edits.iter().enumerate() {
            let mut v: serde_json::Value = serde_json::from_slice(&text).unwrap();
            edit(&mut v);
            let path = dir.path().join("edited.json");
            std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
            mc_study::run::search::reseal_state(&path).unwrap();
            let o = resume(&std::fs::read(&path).unwrap(), k, what);
            let e = assert_clear_error(&o, &format!("{cmd}, {what}"));
            assert!(e.contains("state.json"), "{cmd}, {what}: {e}");
        }
        // The same edits without the checksum made to match are refused by it.
        let mut v: serde_json::Value = serde_json::from_slice(&text).unwrap();
        (edits[0].1)(&mut v);
        let e = assert_clear_error(
            &resume(&serde_json::to_vec(&v).unwrap(), 100, "unsealed"),
            cmd,
        );
        assert!(e.contains("changed after mc-study saved it"), "{e}");
        // Laid out again (the same state): resumes to the same results.
        let v: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let o = resume(
            &serde_json::to_vec_pretty(&v).unwrap(),
            101,
            "pretty-printed",
        );
        assert!(o.status.success(), "{cmd}: {}", stderr(&o));
        // At random.
        for k in 0..12 {
            let m = mutate(&text, &mut r);
            let o = resume(&m, 200 + k, "a random mutation");
            assert_no_panic(&o, &format!("{cmd}, mutation {k}"));
        }
    }
}

/// `aggregates.json` (a folder written with `--instances none`) edited to what no run
/// gives: each is refused by `report` with the file and what is wrong; random edits never
/// panic or hang.
#[test]
fn tampered_aggregates_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let text = TINY
        .replace(
            "[random]",
            "[sweep]\n\"plant.delay\" = [0.02, 0.04]\n[random]",
        )
        .replace(
            "controllers = [\"adrc_predictor\"]",
            "controllers = [\"adrc_predictor\", \"adrc\"]",
        );
    let study = write(dir.path(), "t.toml", &text);
    let out = dir.path().join("r");
    let o = within(
        mc(&["run", s(&study), "--out", s(&out), "--instances", "none"]),
        120,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let agg = std::fs::read(out.join("aggregates.json")).unwrap();
    type Edit = (&'static str, fn(&mut serde_json::Value));
    let edits: [Edit; 10] = [
        ("a mean above the maximum", |v| {
            let m = &mut v["cells"][0]["metrics"][0][1];
            m["mean"] = (m["max"].as_f64().unwrap() * 2.0 + 1.0).into();
        }),
        ("a cell out of range", |v| v["cells"][1]["cell"] = 99.into()),
        ("an unknown controller", |v| {
            v["cells"][0]["controller"] = "nope".into()
        }),
        ("no metrics", |v| {
            v["cells"][0]["metrics"] = serde_json::json!([])
        }),
        ("more diverged than runs", |v| {
            v["cells"][0]["diverged"] = 15.into()
        }),
        ("a fraction above 1", |v| {
            v["cells"][0]["diverged_frac"] = 5.0.into()
        }),
        ("a negative quantile", |v| {
            v["cells"][0]["metrics"][0][1]["quantiles"][0]["value"] = (-1.0).into()
        }),
        ("a controller summary of other runs", |v| {
            v["controllers"][0]["n"] = 1.into()
        }),
        ("a worst run of another cell", |v| {
            v["worst"][0]["cell"] = 99.into()
        }),
        ("a distribution of an unknown controller", |v| {
            v["dists"][0]["controller"] = "nope".into()
        }),
    ];
    for (k, (what, edit)) in edits.iter().enumerate() {
        let copy = dir.path().join(format!("e{k}"));
        copy_dir(&out, &copy);
        let mut v: serde_json::Value = serde_json::from_slice(&agg).unwrap();
        edit(&mut v);
        std::fs::write(
            copy.join("aggregates.json"),
            serde_json::to_vec(&v).unwrap(),
        )
        .unwrap();
        // Its checksum made to match: the checks behind it are what refuses it.
        forge_checksum(&copy);
        let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 60), what);
        assert!(e.contains("aggregates.json"), "{what}: {e}");
    }
    let mut r = Rand(7);
    for k in 0..15 {
        let copy = dir.path().join(format!("m{k}"));
        copy_dir(&out, &copy);
        std::fs::write(copy.join("aggregates.json"), mutate(&agg, &mut r)).unwrap();
        // Half with the checksum made to match (the parser and checks behind it).
        if k % 2 == 0 {
            forge_checksum(&copy);
        }
        assert_no_panic(&within(mc(&["report", s(&copy)]), 60), "a random edit");
    }
}

/// Bytes of `instances.parquet` changed one at a time: every change is found (its
/// checksum in manifest.json), and with that checksum removed, none panics.
#[test]
fn a_damaged_parquet_table_is_an_error_never_other_numbers_or_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let out = dir.path().join("r");
    let o = within(
        mc(&["run", s(&study), "--out", s(&out), "--instances", "parquet"]),
        120,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read(out.join("instances.parquet")).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert!(manifest["instances_crc32"].is_u64());
    let mut bare = manifest.clone();
    bare.as_object_mut().unwrap().remove("instances_crc32");
    let mut r = Rand(99);
    let mut flagged = 0;
    for k in 0..24 {
        let copy = dir.path().join(format!("p{k}"));
        copy_dir(&out, &copy);
        let mut t = table.clone();
        let at = r.below(t.len());
        t[at] ^= 1 << r.below(8);
        std::fs::write(copy.join("instances.parquet"), &t).unwrap();
        let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 60), "a flipped bit");
        assert!(e.contains("CRC-32"), "{e}");
        // Without the checksum, the reader itself: an error or a report, never a panic.
        std::fs::write(
            copy.join("manifest.json"),
            serde_json::to_vec(&bare).unwrap(),
        )
        .unwrap();
        let o = within(mc(&["report", s(&copy)]), 60);
        assert_no_panic(&o, &format!("flip at byte {at}"));
        flagged += usize::from(!o.status.success());
    }
    eprintln!("without the checksum, {flagged} of 24 flips were found by the reader");
}

/// Rounds too large for memory, thread counts in the thousands, and stale temporary
/// folders: each bounded, with what was done said.
#[test]
fn work_is_bounded_and_stale_temporary_folders_are_removed() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let out = dir.path().join("b");
    for (cmd, set, key) in [
        ("search", "search.population=1048576", "search.population"),
        ("rare", "rare.runs=16000000", "rare.runs"),
    ] {
        let e = assert_clear_error(
            &within(mc(&[cmd, s(&study), "--out", s(&out), "--set", set]), 30),
            set,
        );
        assert!(e.contains(key) && e.contains("at most"), "{e}");
        assert!(!out.exists());
    }
    // Threads: capped, with a note.
    let o = within(
        mc(&["run", s(&study), "--out", s(&out), "--threads", "10000"]),
        60,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("more than 4 per logical CPU"),
        "{}",
        stderr(&o)
    );
    // A dead process's staging folders go; a live one's stay.
    let dead = dir.path().join(".b.tmp-4194999");
    let live = dir.path().join(format!(".b.tmp-{}", std::process::id()));
    let dead_report = out.join(".report.tmp-4194999");
    for d in [&dead, &live, &dead_report] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("x"), "x").unwrap();
        // As the tool marks its staging folders.
        mc_study::results::folder::mark(d, mc_study::results::folder::Kind::Results).unwrap();
    }
    let o = within(mc(&["report", s(&out)]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!dead_report.exists());
    let o = within(mc(&["run", s(&study), "--out", s(&out), "--force"]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!dead.exists() && live.exists());
}

/// Errors that used to name the wrong thing.
#[test]
fn errors_say_what_is_wrong_in_the_users_terms() {
    let dir = tempfile::tempdir().unwrap();
    // The design's size is the key that set it, not study.samples at 1:1.
    let text = TINY.replace("samples = 3\n", "") + "[sensitivity]\nbase = 16777216\n";
    let p = write(dir.path(), "sens.toml", &text);
    let e = assert_clear_error(&within(mc(&["validate", s(&p)]), 30), "a huge design");
    assert!(e.contains("sensitivity.base") && !e.contains("1:1"), "{e}");
    // Sizes in a unit that shows them (the disk check said "0.0 GB" for small runs).
    use mc_study::run::plan::bytes_text;
    assert_eq!(bytes_text(512), "512 bytes");
    assert_eq!(bytes_text(12_345), "12 kB");
    assert_eq!(bytes_text(4_300_000), "4.3 MB");
    assert_eq!(bytes_text(25_000_000_000), "25 GB");
    // bench's flags by their own names.
    for (flag, v) in [("--gpu", "0"), ("--search", "0")] {
        let o = within(mc(&["bench", flag, v]), 30);
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains(flag), "{}", stderr(&o));
    }
    // An edited chunk size is found before the rest is integrated.
    let study = write(
        dir.path(),
        "t.toml",
        &TINY.replace("samples = 3", "samples = 12"),
    );
    let out = dir.path().join("c");
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    let part = checkpoint(&out, &st, 2, "cpu float64");
    let rows: Vec<u64> = vec![0, 6];
    let m = vec![mc_study::model::Metrics::default(); 2];
    part.write(0, &st, &rows, &m).unwrap();
    std::fs::write(part.dir.join("chunk.txt"), "3\n").unwrap();
    let e = assert_clear_error(
        &within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 30),
        "an edited chunk size",
    );
    assert!(e.contains("saved runs are not this run's"), "{e}");
}

/// A run's checkpoint whose `chunk.txt` or `engine.txt` was edited at random: each resume
/// gives a clear error, or the very table of an uninterrupted run; never a panic or hang.
#[test]
fn edited_checkpoint_records_are_refused_or_resume_to_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let full = dir.path().join("full");
    let o = within(mc(&["run", s(&study), "--out", s(&full)]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(full.join("instances.csv")).unwrap();
    // Chunk 0 of 3 instances in chunks of 2 holds instances 0 and 2.
    let lines: Vec<&str> = table.lines().collect();
    let mut chunk = format!("{}\n", lines[0]);
    for l in &lines[1..] {
        let i: u64 = l.split(',').next().unwrap().parse().unwrap();
        if i.is_multiple_of(2) {
            chunk.push_str(l);
            chunk.push('\n');
        }
    }
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    let mut r = Rand(17);
    let mut refused = 0;
    for k in 0..16 {
        let out = dir.path().join(format!("c{k}"));
        let p = checkpoint(&out, &st, 2, "cpu float64");
        std::fs::write(p.dir.join("chunk-000000.csv"), &chunk).unwrap();
        forge_chunk_crc(&p.dir.join("chunk-000000.csv"));
        let file = if k % 2 == 0 {
            "chunk.txt"
        } else {
            "engine.txt"
        };
        let text = std::fs::read(p.dir.join(file)).unwrap();
        std::fs::write(p.dir.join(file), mutate(&text, &mut r)).unwrap();
        let o = within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 60);
        if o.status.success() {
            assert_eq!(
                std::fs::read_to_string(out.join("instances.csv")).unwrap(),
                table,
                "{file} edited, accepted, and the table differs"
            );
        } else {
            let e = assert_clear_error(&o, file);
            assert!(e.contains(".partial"), "{file}: {e}");
            refused += 1;
        }
    }
    assert!(refused > 0, "no edit was refused");
}

/// Makes `path` a FIFO (after removing what is there).
fn fifo(path: &Path) {
    let _ = std::fs::remove_file(path);
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
}

/// Saved files that are FIFOs or devices, a trace holding `inf`, a table whose columns were
/// moved (its checksum forged), values edited in a table or aggregates.json, a checksum
/// removed: each a clear error within a deadline, never a hang or other numbers.
#[test]
fn saved_files_that_are_not_what_the_tool_wrote_are_refused_in_bounded_time() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let cases = |name: &str| dir.path().join(name);
    // search: state.json a FIFO, or a link to /dev/zero.
    let (out, whole) = (cases("sc"), cases("sw"));
    interrupted("search", &study, &out, &whole);
    let partial = mc_study::run::checkpoint::partial_dir(&out);
    let state = partial.join("state.json");
    let saved = std::fs::read(&state).unwrap();
    fifo(&state);
    let e = assert_clear_error(
        &within(mc(&["search", s(&study), "--out", s(&out), "--resume"]), 30),
        "state.json a FIFO",
    );
    assert!(e.contains("not a regular file"), "{e}");
    std::fs::remove_file(&state).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &state).unwrap();
    assert_clear_error(
        &within(mc(&["search", s(&study), "--out", s(&out), "--resume"]), 30),
        "state.json a link to /dev/zero",
    );
    std::fs::remove_file(&state).unwrap();
    std::fs::write(&state, saved).unwrap();
    // A run's checkpoint records, and a results folder's files, as FIFOs.
    let r = cases("r");
    let o = within(mc(&["run", s(&study), "--out", s(&r)]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["manifest.json", "study.toml", "instances.csv", ".mc-study"] {
        let copy = cases(&format!("f-{}", f.trim_start_matches('.')));
        copy_dir(&r, &copy);
        fifo(&copy.join(f));
        assert_clear_error(&within(mc(&["report", s(&copy)]), 30), f);
    }
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    for f in ["chunk.txt", "engine.txt", "study.toml", ".mc-study"] {
        let out = cases(&format!("k-{}", f.trim_start_matches('.')));
        checkpoint(&out, &st, 2, "cpu float64");
        fifo(&mc_study::run::checkpoint::partial_dir(&out).join(f));
        assert_clear_error(
            &within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 30),
            f,
        );
    }
    // A worst run's trace holding inf, or values whose range overflows: drawn, in time.
    for (k, v) in ["inf", "1e308"].iter().enumerate() {
        let copy = cases(&format!("w{k}"));
        copy_dir(&r, &copy);
        let tp = copy.join("worst/adrc_predictor.csv");
        let text = std::fs::read_to_string(&tp).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let mut f: Vec<String> = lines[3].split(',').map(String::from).collect();
        f[3] = v.to_string();
        lines[3] = f.join(",");
        let mut g: Vec<String> = lines[4].split(',').map(String::from).collect();
        g[3] = format!("-{v}");
        lines[4] = g.join(",");
        std::fs::write(&tp, lines.join("\n") + "\n").unwrap();
        assert_no_panic(&within(mc(&["report", s(&copy)]), 60), v);
    }
    // A table with a column moved (header and rows), its checksum forged to match.
    let copy = cases("moved");
    copy_dir(&r, &copy);
    let t = std::fs::read_to_string(copy.join("instances.csv")).unwrap();
    let moved: String = t
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            let x = f.remove(1);
            f.push(x);
            f.join(",") + "\n"
        })
        .collect();
    std::fs::write(copy.join("instances.csv"), moved).unwrap();
    forge_checksum(&copy);
    let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 30), "a moved column");
    assert!(e.contains("its columns"), "{e}");
    // A bound no bounded run can reach (beyond sim.e_fail), its checksum forged.
    let copy = cases("beyond");
    copy_dir(&r, &copy);
    let t = std::fs::read_to_string(copy.join("instances.csv")).unwrap();
    let head: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let ub = head.iter().position(|h| *h == "ub").unwrap();
    let mut lines: Vec<String> = t.lines().map(String::from).collect();
    let mut f: Vec<String> = lines[1].split(',').map(String::from).collect();
    assert!(!f[ub].is_empty(), "the first run is bounded");
    f[ub] = "1e308".into();
    lines[1] = f.join(",");
    std::fs::write(copy.join("instances.csv"), lines.join("\n") + "\n").unwrap();
    forge_checksum(&copy);
    let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 30), "ub beyond e_fail");
    assert!(e.contains("did not diverge") && e.contains("line 2"), "{e}");
    // The bound of ||e|| below a joint's, its checksum forged.
    let ub1 = head.iter().position(|h| *h == "ub_1").unwrap();
    let mut f: Vec<String> = t
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(String::from)
        .collect();
    f[ub] = format!("{:e}", f[ub1].parse::<f64>().unwrap() / 2.0);
    let mut lines: Vec<String> = t.lines().map(String::from).collect();
    lines[1] = f.join(",");
    std::fs::write(copy.join("instances.csv"), lines.join("\n") + "\n").unwrap();
    forge_checksum(&copy);
    let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 30), "ub below ub_1");
    assert!(e.contains("below ub_1"), "{e}");
    // A plausible value edited in the table, or in aggregates.json: the checksum.
    let copy = cases("edited");
    copy_dir(&r, &copy);
    let mut t = std::fs::read(copy.join("instances.csv")).unwrap();
    let i = t.iter().rposition(|c| c.is_ascii_digit()).unwrap();
    t[i] = if t[i] == b'1' { b'2' } else { b'1' };
    std::fs::write(copy.join("instances.csv"), t).unwrap();
    let e = assert_clear_error(&within(mc(&["report", s(&copy)]), 30), "an edited value");
    assert!(e.contains("CRC-32"), "{e}");
    let none = cases("none");
    let o = within(
        mc(&["run", s(&study), "--out", s(&none), "--instances", "none"]),
        60,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(none.join("aggregates.json")).unwrap()).unwrap();
    v["worst"] = serde_json::json!([]);
    std::fs::write(
        none.join("aggregates.json"),
        serde_json::to_vec(&v).unwrap(),
    )
    .unwrap();
    let e = assert_clear_error(&within(mc(&["report", s(&none)]), 30), "aggregates edited");
    assert!(e.contains("CRC-32") && e.contains("aggregates.json"), "{e}");
    // The checksum removed from the manifest.
    let mpath = r.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m.as_object_mut().unwrap().remove("instances_crc32");
    std::fs::write(&mpath, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let e = assert_clear_error(&within(mc(&["report", s(&r)]), 30), "no checksum");
    assert!(e.contains("records no CRC-32"), "{e}");
}

/// Names a printed command or report could not show as they are, names that start with
/// `-`, a folder given as `foo/.`, a closed or full standard output, an engine record that
/// is not one, shards of two precisions, a hard-linked lock, charts of a trace that are
/// not the tool's, and a stale folder without the tool's marker.
#[test]
fn names_outputs_records_and_links_of_every_kind_are_handled() {
    use std::os::unix::ffi::OsStrExt;
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    // A line break, or bytes that are not UTF-8, in a name.
    let nl = write(dir.path(), "x\n<img src=x>\ny.toml", TINY);
    let e = assert_clear_error(
        &within(
            mc(&["search", s(&nl), "--out", s(&dir.path().join("n"))]),
            30,
        ),
        "a line break",
    );
    assert!(e.contains("control character"), "{e}");
    let raw = dir.path().join(std::ffi::OsStr::from_bytes(b"st\xff.toml"));
    std::fs::write(&raw, TINY).unwrap();
    let o = within(
        {
            let mut c = bin();
            c.arg("run").arg(&raw);
            c
        },
        30,
    );
    let e = assert_clear_error(&o, "not UTF-8");
    assert!(e.contains("not valid UTF-8"), "{e}");
    // A relative name that starts with `-` is printed as ./-…
    assert_eq!(
        mc_study::report::text::shell_path(Path::new("-x.toml")),
        "./-x.toml"
    );
    // `--out foo/.` is foo.
    let foo = dir.path().join("foo");
    let o = within(
        mc(&["run", s(&study), "--out", &format!("{}/.", s(&foo))]),
        60,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(foo.join("instances.csv").is_file());
    let o = within(
        mc(&[
            "run",
            s(&study),
            "--out",
            &format!("{}/.", s(&foo)),
            "--force",
        ]),
        60,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // Standard output closed early, or full.
    let mut child = mc(&["keys"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    let full = std::fs::File::create("/dev/full").unwrap();
    let o = mc(&["keys"])
        .stdout(full)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let e = assert_clear_error(&o, "a full standard output");
    assert!(e.contains("cannot write to standard output"), "{e}");
    // An engine record that is not one.
    let st = mc_study::study::validate::load(&study, &[]).unwrap();
    for bad in [
        "cpu float32",
        "cpu",
        "cpu float64 extra",
        "",
        "gpu float32 ",
    ] {
        let out = dir.path().join("eng");
        let _ = std::fs::remove_dir_all(mc_study::run::checkpoint::partial_dir(&out));
        let p = checkpoint(&out, &st, 2, "cpu float64");
        std::fs::write(p.dir.join("engine.txt"), format!("{bad}\n")).unwrap();
        let e = assert_clear_error(
            &within(mc(&["run", s(&study), "--out", s(&out), "--resume"]), 30),
            bad,
        );
        assert!(e.contains("not an engine record"), "{bad:?}: {e}");
    }
    // Shards of two precisions.
    let sh: Vec<std::path::PathBuf> = (0..2).map(|k| dir.path().join(format!("sh{k}"))).collect();
    for (k, d) in sh.iter().enumerate() {
        let o = within(
            mc(&[
                "run",
                s(&study),
                "--out",
                s(d),
                "--shard",
                &format!("{k}/2"),
            ]),
            60,
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let mpath = sh[1].join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m["backend"] = "gpu: llvmpipe".into();
    m["precision"] = "f32".into();
    std::fs::write(&mpath, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let e = assert_clear_error(
        &within(
            mc(&[
                "merge",
                s(&sh[0]),
                s(&sh[1]),
                "--out",
                s(&dir.path().join("mg")),
            ]),
            60,
        ),
        "two precisions",
    );
    assert!(e.contains("never mixes"), "{e}");
    // A lock that is a hard link to a user's file.
    let pid = write(dir.path(), "app.pid", "999999\n");
    std::fs::hard_link(&pid, dir.path().join(".hl.lock")).unwrap();
    let e = assert_clear_error(
        &within(
            mc(&["run", s(&study), "--out", s(&dir.path().join("hl"))]),
            30,
        ),
        "a hard-linked lock",
    );
    assert!(e.contains("not a lock file"), "{e}");
    assert_eq!(std::fs::read_to_string(&pid).unwrap(), "999999\n");
    // A trace's charts that are a user's file or a link.
    let photo = write(dir.path(), "tr.png", "my photo");
    let e = assert_clear_error(
        &within(
            mc(&["sim", s(&study), "--trace", s(&dir.path().join("tr.csv"))]),
            30,
        ),
        "a user's tr.png",
    );
    assert!(e.contains("refusing"), "{e}");
    assert_eq!(std::fs::read_to_string(&photo).unwrap(), "my photo");
    let victim = write(dir.path(), "victim.txt", "keep");
    std::os::unix::fs::symlink(&victim, dir.path().join("tv.svg")).unwrap();
    assert_clear_error(
        &within(
            mc(&["sim", s(&study), "--trace", s(&dir.path().join("tv.csv"))]),
            30,
        ),
        "a linked tv.svg",
    );
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    // A stale-looking folder without the tool's marker is a user's: kept.
    let thesis = dir.path().join(".foo.tmp-4194999");
    std::fs::create_dir(&thesis).unwrap();
    std::fs::write(thesis.join("thesis.tex"), "data").unwrap();
    let o = within(mc(&["run", s(&study), "--out", s(&foo), "--force"]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(thesis.join("thesis.tex").is_file());
}

/// A full standard error, a trace replaced while a hard link to it is kept, and a results
/// folder whose study.toml is a huge file: no panic, the link's content kept, and a short
/// error at once.
#[test]
fn full_stderr_hard_linked_traces_and_huge_saved_files() {
    let dir = tempfile::tempdir().unwrap();
    let study = write(dir.path(), "t.toml", TINY);
    let full = std::fs::File::create("/dev/full").unwrap();
    let r = dir.path().join("r");
    let o = mc(&["run", s(&study), "--out", s(&r)])
        .stderr(full)
        .stdout(Stdio::null())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "a full stderr ended the run: {:?}",
        o.status
    );
    // sim --trace replaces its files: a hard link to the old trace keeps the old content.
    let tr = dir.path().join("tr.csv");
    let o = within(mc(&["sim", s(&study), "--trace", s(&tr)]), 60);
    assert!(o.status.success(), "{}", stderr(&o));
    let mine = dir.path().join("mine.csv");
    std::fs::hard_link(&tr, &mine).unwrap();
    let before = std::fs::read(&mine).unwrap();
    let o = within(
        mc(&["sim", s(&study), "--instance", "2", "--trace", s(&tr)]),
        60,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&mine).unwrap(),
        before,
        "written through a hard link"
    );
    assert_ne!(
        std::fs::read(&tr).unwrap(),
        before,
        "the trace was not replaced"
    );
    // A study.toml of 100 MB of one line: refused at once, in a few lines.
    let f = std::fs::File::create(r.join("study.toml")).unwrap();
    f.set_len(100 << 20).unwrap();
    let t0 = Instant::now();
    let e = assert_clear_error(&within(mc(&["report", s(&r)]), 30), "a huge study.toml");
    assert!(e.len() < 2000, "{} bytes of error", e.len());
    assert!(t0.elapsed() < Duration::from_secs(10));
}
