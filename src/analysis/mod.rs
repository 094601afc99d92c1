//! What a study's runs mean, computed and never drawn: the aggregates per sweep cell and
//! controller (`aggregate`), the order statistics and intervals behind them (`stats`), the
//! verdicts on those intervals (`verdict`), and the exact stability of each cell's linear
//! nominal loop (`stability`), and which drawn parameters distinguish the failing runs
//! (`filtering`); `sensitivity` holds the variance-based indices' design and estimators;
//! `search` (CMA-ES) and `subset` (subset simulation) choose the next runs of
//! `mc-study search` and `mc-study rare` from the results of the last; `bracket` the
//! batched scan and bisection of per-instance margins; `race` the successive halving of
//! `tune`'s candidate designs; `compare` two designs' differences with intervals and tests.

pub mod aggregate;
pub mod bracket;
pub mod compare;
pub mod filtering;
pub mod margins;
pub mod race;
pub mod search;
pub mod select;
pub mod sensitivity;
pub mod serde_num;
pub mod stability;
pub mod stats;
pub mod stream;
pub mod subset;
pub mod tolerated;
pub mod verdict;
pub mod verify;
pub mod worst;
