//! A property test of the study-file parser and validator: thousands of mutated study
//! files and `--set` overrides, each must give a study or an error, never a panic.

use mc_study::rng::uniform2;
use mc_study::study::validate::from_str;

const SEEDS: [&str; 3] = [
    include_str!("../../studies/quickstart.toml"),
    include_str!("../../studies/gain_delay.toml"),
    include_str!("../../studies/paper_delay_sweep.toml"),
];

/// Fragments that provoke the validator: odd numbers, wrong types, edge keys.
const PIECES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e-320",
    "nan",
    "inf",
    "\"true\"",
    "[1.0]",
    "[1.0, 2.0, 3.0]",
    "[]",
    "{}",
    "{ from = 0.1, to = 0.0, steps = 1 }",
    "{ dist = \"normal\", mean = 0.0, std = 0.0 }",
    "{ dist = \"lognormal\", median = -1.0, sigma = 1.0 }",
    "\"plant.alpha\" = [0.0]",
    "\"plant.b.3\" = [1.0]",
    "ts = 0.0",
    "h = 1e-9",
    "duration = 1e9",
    "samples = 0",
    "seed = -5",
    "kind = \"joint_sine\"",
    "elbow = \"sideways\"",
    "radius = 1.0",
    "[sweep]",
    "[random]",
    "\"sim.h\" = [1e-4]",
    "assumed_delay = \"false\"",
    "counts = 3.5",
    "=",
    "[[study]]",
    "\u{1F600}",
];

struct Rng(u64, u32);
impl Rng {
    fn next(&mut self) -> f64 {
        self.1 += 1;
        uniform2(7, self.0, 99, self.1)[0]
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

fn mutate(text: &str, r: &mut Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..1 + r.below(4) {
        let n = lines.len().max(1);
        match r.below(6) {
            0 if !lines.is_empty() => {
                lines.remove(r.below(n));
            }
            1 => {
                let i = r.below(n + 1).min(lines.len());
                lines.insert(i, PIECES[r.below(PIECES.len())].to_string());
            }
            2 if !lines.is_empty() => {
                // Replace a value after '='.
                let i = r.below(n);
                if let Some((k, _)) = lines[i].clone().split_once('=') {
                    lines[i] = format!("{k}= {}", PIECES[r.below(PIECES.len())]);
                }
            }
            3 if !lines.is_empty() => {
                // Flip a byte (kept valid UTF-8 by working on chars).
                let i = r.below(n);
                let mut cs: Vec<char> = lines[i].chars().collect();
                if !cs.is_empty() {
                    let j = r.below(cs.len());
                    cs[j] = ['0', '9', '.', '-', 'e', '"', '[', ']', '=', ' ', 'x'][r.below(11)];
                }
                lines[i] = cs.into_iter().collect();
            }
            4 if lines.len() > 1 => {
                let (a, b) = (r.below(n), r.below(n));
                lines.swap(a, b);
            }
            _ => {
                let i = r.below(n);
                if i < lines.len() {
                    let cut = r.below(lines[i].len() + 1);
                    // Truncate at a char boundary.
                    let cut = (0..=cut)
                        .rev()
                        .find(|&c| lines[i].is_char_boundary(c))
                        .unwrap_or(0);
                    lines[i].truncate(cut);
                }
            }
        }
    }
    lines.join("\n")
}

#[test]
fn mutated_study_files_and_overrides_never_panic() {
    let n = 6000;
    let (mut ok, mut err) = (0, 0);
    for case in 0..n {
        let mut r = Rng(case, 0);
        let text = mutate(SEEDS[case as usize % 3], &mut r);
        let sets: Vec<String> = (0..r.below(3))
            .map(|_| {
                let keys = [
                    "study.samples",
                    "plant.m2",
                    "sim.ts",
                    "controller.kp",
                    "sweep.\"plant.delay\"",
                    "reference.kind",
                    "x",
                ];
                format!(
                    "{}={}",
                    keys[r.below(keys.len())],
                    PIECES[r.below(PIECES.len())]
                )
            })
            .collect();
        let res =
            std::panic::catch_unwind(|| from_str("fuzz.toml", &text, &sets).map(|s| s.n_jobs()));
        match res {
            Ok(Ok(_)) => ok += 1,
            Ok(Err(e)) => {
                assert!(
                    e.to_string().starts_with("fuzz.toml"),
                    "error without the file name: {e}"
                );
                err += 1
            }
            Err(_) => panic!("the validator panicked on case {case}:\n{text}\n--set {sets:?}"),
        }
    }
    eprintln!("{n} mutated study files: {ok} valid, {err} errors, no panic");
    assert!(
        ok > 100 && err > 1000,
        "the mutations should exercise both paths: {ok} ok, {err} errors"
    );
}

/// Every numeric key and every distribution field set to the values that break naive code
/// (NaN, ±∞, ±1e308, a subnormal): each study is an error, or one whose instances expand and
/// integrate; never a panic (a NaN mean used to panic when the draws were made).
#[test]
fn extreme_values_in_every_key_and_distribution_field_never_panic() {
    use mc_study::study::params::DEFS;
    const EXTREMES: [&str; 7] = ["nan", "inf", "-inf", "1e308", "-1e308", "5e-324", "0.0"];
    let head = "[study]\nname = \"x\"\nsamples = 2\n[sim]\nduration = 0.02\nwindow = 0.01\n";
    let mut texts = Vec::new();
    for d in DEFS {
        let (section, rest) = d.key.split_once('.').unwrap();
        for v in EXTREMES {
            let (leaf_sec, leaf) = match rest.rsplit_once('.') {
                Some((sub, k)) => (format!("{section}.{sub}"), k.to_string()),
                None => (section.to_string(), rest.to_string()),
            };
            texts.push(format!("{head}[{leaf_sec}]\n{leaf} = {v}\n"));
            if d.sweepable {
                texts.push(format!("{head}[sweep]\n\"{}\" = [{v}]\n", d.key));
                for dist in [
                    format!("{{ dist = \"uniform\", min = {v}, max = 1.0 }}"),
                    format!("{{ dist = \"normal\", mean = {v}, std = 0.1 }}"),
                    format!("{{ dist = \"normal\", mean = {v}, std = 0.1, min = 0.1, max = 0.9 }}"),
                    format!("{{ dist = \"lognormal\", mu = {v}, sigma = 0.1, max = 0.9 }}"),
                    format!("{{ dist = \"normal\", mean = 0.5, std = {v}, min = 0.1, max = 0.9 }}"),
                    format!("{{ dist = \"lognormal\", mu = {v}, sigma = 0.1 }}"),
                    format!("{{ dist = \"lognormal\", median = 1.0, sigma = {v}, max = 2.0 }}"),
                ] {
                    texts.push(format!("{head}[random]\n\"{}\" = {dist}\n", d.key));
                }
            }
        }
    }
    let (mut studies, mut errors) = (0, 0);
    for text in &texts {
        let res = std::panic::catch_unwind(|| {
            let Ok(s) = from_str("x.toml", text, &[]) else {
                return false;
            };
            let jobs: Vec<u64> = (0..s.n_jobs()).collect();
            let batch = mc_study::engine::Batch::of(&s, &jobs);
            if let Ok(b) = batch {
                for spec in &b.specs {
                    let m = mc_study::model::simulate::<f64>(spec, &b.sim, &b.table, None);
                    assert!(m.ub.is_none_or(|x| x.is_finite()), "{text}");
                }
            }
            true
        });
        match res {
            Ok(true) => studies += 1,
            Ok(false) => errors += 1,
            Err(_) => panic!("a panic on:\n{text}"),
        }
    }
    assert!(
        studies > 50 && errors > 500,
        "{studies} studies, {errors} errors"
    );
}
