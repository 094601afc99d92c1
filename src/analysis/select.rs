//! Exact order statistics of more values than are held: the values are offered in passes
//! over data that can be read again (a study's saved runs), and after each pass only the
//! ranges that hold a wanted rank are kept, narrowed by a histogram, until each range is
//! one value or few enough to collect and sort. Memory is bounded by [`COLLECT`] values
//! and a few histograms per wanted rank, whatever the number of values; a group of up to
//! [`COLLECT`] values takes one pass, a million spread values three.
//!
//! Values are ordered as `f64::total_cmp` orders them (the maps to `u64` keys below), so
//! `+∞` (a diverged run) is simply the largest value.

/// Values a group keeps in its first pass; a group with no more is sorted there. Later
/// passes collect a range once it holds at most this many values.
pub const COLLECT: usize = 1 << 14;

/// Bins of the histogram that narrows a range in a later pass.
const BINS: usize = 1024;

/// The first pass's histogram bins on the top 12 bits of the key (sign and exponent: one
/// bin per binary order of magnitude).
const COARSE_SHIFT: u32 = 52;

/// `x` as a key whose unsigned order is `f64::total_cmp`'s.
pub fn key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// The value of a key.
pub fn value(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

#[derive(Clone, Copy)]
struct Bin {
    count: u64,
    min: u64,
    max: u64,
}

const EMPTY: Bin = Bin {
    count: 0,
    min: u64::MAX,
    max: 0,
};

impl Bin {
    fn add(&mut self, k: u64) {
        self.count += 1;
        self.min = self.min.min(k);
        self.max = self.max.max(k);
    }
}

/// A range of keys `lo..=hi` that holds `count` values, `below` of all values lying under
/// it, and what the current pass does with it.
struct Range {
    lo: u64,
    hi: u64,
    below: u64,
    count: u64,
    how: How,
}

enum How {
    Collect(Vec<u64>),
    Histogram { shift: u32, bins: Vec<Bin> },
}

/// A later pass offered other values than the first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Changed;

/// The order statistics of one group of values.
pub struct Select {
    n: u64,
    /// The first pass's values, while there are at most [`COLLECT`].
    held: Option<Vec<u64>>,
    coarse: Vec<Bin>,
    /// The wanted 0-based ranks, once the first pass has ended.
    ranks: Vec<u64>,
    found: std::collections::BTreeMap<u64, f64>,
    /// Disjoint, in key order.
    ranges: Vec<Range>,
}

impl Default for Select {
    fn default() -> Self {
        Self::new()
    }
}

impl Select {
    pub fn new() -> Self {
        Select {
            n: 0,
            held: Some(Vec::new()),
            coarse: Vec::new(),
            ranks: Vec::new(),
            found: Default::default(),
            ranges: Vec::new(),
        }
    }

    /// Values seen in the first pass.
    pub fn n(&self) -> u64 {
        self.n
    }

    /// A value of the first pass.
    pub fn push(&mut self, x: f64) {
        let k = key(x);
        self.n += 1;
        if let Some(h) = &mut self.held {
            h.push(k);
            if h.len() <= COLLECT {
                return;
            }
            // Too many to hold: from here on, only the histogram.
            let h = self.held.take().expect("held");
            self.coarse = vec![EMPTY; 1 << (64 - COARSE_SHIFT)];
            for k in h {
                self.coarse[(k >> COARSE_SHIFT) as usize].add(k);
            }
            return;
        }
        self.coarse[(k >> COARSE_SHIFT) as usize].add(k);
    }

    /// Ends the first pass: `ranks` (0-based, each below `n`) are the order statistics
    /// wanted.
    pub fn want(&mut self, ranks: &[u64]) {
        self.ranks = ranks.to_vec();
        self.ranks.sort_unstable();
        self.ranks.dedup();
        assert!(
            self.ranks.iter().all(|&r| r < self.n),
            "rank beyond the data"
        );
        if let Some(mut h) = self.held.take() {
            h.sort_unstable();
            for &r in &self.ranks {
                self.found.insert(r, value(h[r as usize]));
            }
            return;
        }
        let coarse = std::mem::take(&mut self.coarse);
        self.narrow(0, &coarse);
    }

    /// From the bins of a pass (covering, in order, values from `below` up), the ranges of
    /// the next pass: for each wanted rank not yet found, its bin, tightened to the bin's
    /// smallest and largest value (a rank whose bin holds one value is found).
    fn narrow(&mut self, below: u64, bins: &[Bin]) {
        let mut start = below;
        let mut next: Vec<Range> = Vec::new();
        for b in bins {
            if b.count == 0 {
                continue;
            }
            let end = start + b.count;
            let wanted: Vec<u64> = self
                .ranks
                .iter()
                .copied()
                .filter(|&r| r >= start && r < end && !self.found.contains_key(&r))
                .collect();
            if !wanted.is_empty() {
                if b.min == b.max {
                    for r in wanted {
                        self.found.insert(r, value(b.min));
                    }
                } else {
                    next.push(Range::new(b.min, b.max, start, b.count));
                }
            }
            start = end;
        }
        self.ranges.extend(next);
        self.ranges.sort_by_key(|r| r.lo);
    }

    /// Whether another pass is needed.
    pub fn needs_pass(&self) -> bool {
        !self.ranges.is_empty()
    }

    /// A value of a later pass (every value of the first pass again, in any order).
    pub fn offer(&mut self, x: f64) {
        let k = key(x);
        let at = self.ranges.partition_point(|r| r.hi < k);
        let Some(r) = self.ranges.get_mut(at) else {
            return;
        };
        if k < r.lo {
            return;
        }
        match &mut r.how {
            How::Collect(v) => v.push(k),
            How::Histogram { shift, bins } => bins[((k - r.lo) >> *shift) as usize].add(k),
        }
    }

    /// Ends a later pass; an error (and nothing more to pass) where it offered other
    /// values than the first (the data changed between passes).
    pub fn end_pass(&mut self) -> Result<(), Changed> {
        let ranges = std::mem::take(&mut self.ranges);
        let offered = |r: &Range| match &r.how {
            How::Collect(v) => v.len() as u64,
            How::Histogram { bins, .. } => bins.iter().map(|b| b.count).sum(),
        };
        if ranges.iter().any(|r| offered(r) != r.count) {
            return Err(Changed);
        }
        for r in ranges {
            match r.how {
                How::Collect(mut v) => {
                    v.sort_unstable();
                    for &w in &self.ranks {
                        if w >= r.below && w < r.below + r.count {
                            self.found.insert(w, value(v[(w - r.below) as usize]));
                        }
                    }
                }
                How::Histogram { bins, .. } => self.narrow(r.below, &bins),
            }
        }
        Ok(())
    }

    /// The value of rank `r` (0-based), once no pass is needed.
    pub fn get(&self, r: u64) -> f64 {
        *self
            .found
            .get(&r)
            .unwrap_or_else(|| panic!("rank {r} was not wanted or is not found yet"))
    }
}

impl Range {
    fn new(lo: u64, hi: u64, below: u64, count: u64) -> Range {
        let how = if count as usize <= COLLECT {
            How::Collect(Vec::with_capacity(count as usize))
        } else {
            // The fewest bits `shift` with (hi − lo) >> shift < BINS.
            let width = hi - lo;
            let bits = 64 - width.leading_zeros();
            let shift = bits.saturating_sub(BINS.trailing_zeros());
            How::Histogram {
                shift,
                bins: vec![EMPTY; BINS],
            }
        };
        Range {
            lo,
            hi,
            below,
            count,
            how,
        }
    }
}
