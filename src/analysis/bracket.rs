//! Per-instance margins by batched bracketing: how far one key can be pushed from an
//! instance's own value before its run fails, for every instance at once (the engine of
//! `mc-study margin`, issue 34; written as ask/tell so that each round of every instance is
//! one batch).
//!
//! Stability need not be monotone in the pushed key (a loop can fail, recover and fail
//! again as the delay grows), so a bisection from the two ends could land in any failing
//! interval. Instead, round 0 scans a coarse grid from the instance's own value `start` to
//! the range's far end `end`, `scan` steps, the start included; the first failing grid
//! point `s_j` brackets the first failure found at the scan's resolution between `s_{j−1}`
//! (passes) and `s_j` (fails), and each later round halves that bracket, one run per
//! instance, until it is at most `tol` wide. So a margin costs `scan + 1` runs and then
//! `⌈log2(step / tol)⌉` more, and what it means is stated with the resolution: the smallest
//! push at which the run fails, among failures wider than the scan's step; a failing window
//! narrower than the step may lie closer.

use serde::{Deserialize, Serialize};

/// The settings of every instance's bracket.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BracketConfig {
    /// Scan steps from the start to the far end (`scan + 1` points).
    pub scan: usize,
    /// The bracket's width at which bisection stops, in the key's unit.
    pub tol: f64,
}

impl BracketConfig {
    /// The settings of a study's `[margin]`.
    pub fn of(m: &crate::study::settings::Margin) -> Self {
        BracketConfig {
            scan: m.scan as usize,
            tol: m.tolerance,
        }
    }
    /// Rounds a bracket of `start..end` takes at most: the scan, then the bisections.
    pub fn rounds(&self, start: f64, end: f64) -> usize {
        let step = (end - start).abs() / self.scan.max(1) as f64;
        1 + if step > self.tol {
            (step / self.tol).log2().ceil() as usize
        } else {
            0
        }
    }
}

/// Where a bracket ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The run fails at the instance's own value: no push is tolerated.
    FailsAtStart,
    /// The first failure found: the run passes at `pass` and fails at `fail`, at most
    /// `tol` apart (`pass` is between `start` and `fail`).
    Margin { pass: f64, fail: f64 },
    /// No scan point up to the far end fails: the margin is beyond the range.
    Beyond,
}

/// One instance's bracket.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bracket {
    pub start: f64,
    pub end: f64,
    /// Passes here (after the scan: the last passing scan point, then bisected).
    pass: f64,
    /// Fails here, once the scan found a failure.
    fail: Option<f64>,
    scanned: bool,
    pub outcome: Option<Outcome>,
    /// Runs asked for so far.
    pub runs: usize,
}

impl Bracket {
    pub fn new(start: f64, end: f64) -> Self {
        Bracket {
            start,
            end,
            pass: start,
            fail: None,
            scanned: false,
            outcome: None,
            runs: 0,
        }
    }
    pub fn done(&self) -> bool {
        self.outcome.is_some()
    }
    /// The values of the key to run next (empty once done).
    pub fn ask(&self, c: BracketConfig) -> Vec<f64> {
        if self.done() {
            return Vec::new();
        }
        if !self.scanned {
            let n = c.scan.max(1);
            return (0..=n)
                .map(|j| {
                    if j == n {
                        self.end
                    } else {
                        self.start + (self.end - self.start) * j as f64 / n as f64
                    }
                })
                .collect();
        }
        let fail = self.fail.expect("bisecting a found failure");
        vec![(self.pass + fail) / 2.0]
    }
    /// Takes whether each run [`Self::ask`] gave failed, in its order.
    pub fn tell(&mut self, c: BracketConfig, asked: &[f64], failed: &[bool]) {
        assert_eq!(asked.len(), failed.len());
        self.runs += asked.len();
        if !self.scanned {
            self.scanned = true;
            match failed.iter().position(|&f| f) {
                Some(0) => self.outcome = Some(Outcome::FailsAtStart),
                None => self.outcome = Some(Outcome::Beyond),
                Some(j) => {
                    self.pass = asked[j - 1];
                    self.fail = Some(asked[j]);
                }
            }
        } else if failed[0] {
            self.fail = Some(asked[0]);
        } else {
            self.pass = asked[0];
        }
        // Narrow enough, or as narrow as floating point allows (the midpoint of two
        // adjacent numbers is one of them: a tolerance finer than their spacing would
        // otherwise bisect for ever).
        if let (None, Some(fail)) = (self.outcome, self.fail)
            && ((fail - self.pass).abs() <= c.tol || {
                let mid = (self.pass + fail) / 2.0;
                mid == self.pass || mid == fail
            })
        {
            self.outcome = Some(Outcome::Margin {
                pass: self.pass,
                fail,
            });
        }
    }
}

impl Bracket {
    /// The scan's points (round 0's asks).
    fn scan_points(&self, c: BracketConfig) -> Vec<f64> {
        Bracket::new(self.start, self.end).ask(c)
    }

    /// Why this bracket is not one that [`Bracket::new`]`(start, end)` with settings `c`
    /// could have reached after `rounds` rounds, if it is not (a saved state's check): its
    /// range, its runs against the rounds, and its ends against the scan's points and the
    /// bisection's lattice (each bisection halves the bracket at its midpoint, so the ends
    /// a bracket can hold after `b` bisections are determined by which halves were kept).
    /// Which half a run chose is the run's result: that only a rerun could check, and
    /// the state's checksum is what refuses an edit of it.
    pub fn check(
        &self,
        c: BracketConfig,
        start: f64,
        end: f64,
        rounds: usize,
    ) -> Result<(), String> {
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        if !same(self.start, start) || !same(self.end, end) {
            return Err(format!(
                "its range {}..{} is not the instance's {start}..{end}",
                self.start, self.end
            ));
        }
        let scan_runs = c.scan.max(1) + 1;
        let bad = |why: &str| Err(format!("{why} ({} runs after {rounds} rounds)", self.runs));
        if !self.scanned {
            return if self.runs == 0 && self.outcome.is_none() && self.fail.is_none() && rounds == 0
            {
                Ok(())
            } else {
                bad("it was not scanned, yet holds runs or a result, or rounds have run")
            };
        }
        if rounds == 0 {
            return bad("it was scanned, but no round has run");
        }
        let most = scan_runs + rounds - 1;
        let runs_ok = match self.outcome {
            None => self.runs == most,
            Some(Outcome::Margin { .. }) => (scan_runs..=most).contains(&self.runs),
            Some(Outcome::FailsAtStart | Outcome::Beyond) => self.runs == scan_runs,
        };
        if !runs_ok {
            return bad("its runs are not what its rounds ran");
        }
        let Some(fail) = self.fail else {
            return match self.outcome {
                Some(Outcome::FailsAtStart | Outcome::Beyond) if same(self.pass, start) => Ok(()),
                _ => bad(
                    "it holds no failure, yet is neither failing at its start nor beyond its range",
                ),
            };
        };
        if let Some(Outcome::Margin { pass, fail: f }) = self.outcome
            && (!same(pass, self.pass) || !same(f, fail))
        {
            return bad("its result is not its bracket");
        }
        if let Some(Outcome::FailsAtStart | Outcome::Beyond) = self.outcome {
            return bad(
                "it holds a failure, yet is marked failing at its start or beyond its range",
            );
        }
        // The scan step the bracket started in, then its bisections, each keeping the half
        // that holds the bracket.
        let pts = self.scan_points(c);
        let d = (end - start).signum();
        let ahead = |x: f64| (x - start) * d;
        let Some(j) = (1..pts.len())
            .find(|&j| ahead(pts[j - 1]) <= ahead(self.pass) && ahead(fail) <= ahead(pts[j]))
        else {
            return bad("its ends are not inside one step of its scan");
        };
        let (mut lo, mut hi) = (pts[j - 1], pts[j]);
        let narrow = |lo: f64, hi: f64| {
            let mid = (lo + hi) / 2.0;
            (hi - lo).abs() <= c.tol || mid == lo || mid == hi
        };
        for _ in 0..self.runs - scan_runs {
            if narrow(lo, hi) {
                return bad("it bisected on past its tolerance");
            }
            let mid = (lo + hi) / 2.0;
            if ahead(fail) <= ahead(mid) {
                hi = mid;
            } else if ahead(self.pass) >= ahead(mid) {
                lo = mid;
            } else {
                return bad("its ends are not what halving its scan step gives");
            }
        }
        if !same(lo, self.pass) || !same(hi, fail) || narrow(lo, hi) != self.outcome.is_some() {
            return bad("its ends are not what halving its scan step gives");
        }
        Ok(())
    }
}

/// Runs every bracket to its end, each round's runs of every instance at once through `f`
/// (values of the key, per instance, to whether each run fails); returns the rounds taken.
pub fn run_all(
    brackets: &mut [Bracket],
    c: BracketConfig,
    mut f: impl FnMut(&[Vec<f64>]) -> Vec<Vec<bool>>,
) -> usize {
    let mut rounds = 0;
    while brackets.iter().any(|b| !b.done()) {
        let asks: Vec<Vec<f64>> = brackets.iter().map(|b| b.ask(c)).collect();
        let failed = f(&asks);
        for ((b, a), fl) in brackets.iter_mut().zip(&asks).zip(&failed) {
            if !a.is_empty() {
                b.tell(c, a, fl);
            }
        }
        rounds += 1;
    }
    rounds
}
