//! Helpers shared by the integration tests: running the binary, temporary study files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mc_study::study::{self, Study};

/// The studies whose results are committed under `reference/`.
pub const REFERENCES: [&str; 4] = [
    "paper_delay_sweep",
    "gain_delay",
    "linear_boundary",
    "sensitivity",
];

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mc-study"))
}

/// Runs the binary with `args`, returning its output.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

/// Writes `text` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write fixture");
    p
}

/// A study from text (panics on a validation error, with the message).
pub fn study(text: &str) -> Study {
    match study::validate::from_str("test.toml", text, &[]) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}
