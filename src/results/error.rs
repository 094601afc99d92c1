//! Why a results folder cannot be read back.

use std::path::PathBuf;

use crate::study;

/// A results folder that cannot be read back.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{0} is not an mc-study results folder: {1} is missing")]
    NotResults(PathBuf, &'static str),
    #[error("cannot read {0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("{0}: {1}")]
    Bad(PathBuf, String),
    #[error(transparent)]
    Study(#[from] study::StudyError),
}

/// What is wrong with a JSON file the tool wrote, in words (serde's own text names Rust
/// types): what kind of fault, and where.
pub fn json_error(e: &serde_json::Error) -> String {
    use serde_json::error::Category;
    let what = match e.classify() {
        Category::Io => "it cannot be read",
        Category::Syntax => "it is not valid JSON",
        Category::Data => "a field is missing or of the wrong kind",
        Category::Eof => "it is cut short",
    };
    format!("{what} (line {}, column {})", e.line(), e.column())
}
