//! Where a sweep axis's cells lie on a heatmap (the PNG and SVG charts and the HTML page's
//! side-by-side maps alike): in proportion to the swept values, so an uneven axis
//! (ωn = 10, 15, …, 35, 45) is not drawn as equal steps and a boundary that is straight in
//! the parameters is drawn straight.
//!
//! Positions are in *drawing units*: the value itself on a linear axis, its logarithm on a
//! geometric one (1, 10, 100 or 0.5, 1, 2, 4), and the cell index where the values are not
//! monotonic (then the cells are equal and in the order the study lists them). Each value
//! is the centre of its cell; the cell reaches halfway to its neighbours, and as far past
//! the first and last values as their neighbour step.

/// How an axis's cells are spaced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spacing {
    /// Equal cells in the study's order (values not monotonic, or a single value).
    Equal,
    /// In proportion to the values.
    Linear,
    /// In proportion to the values' logarithms (positive values whose ratios are more even
    /// than their differences).
    Log,
}

/// One sweep axis laid out as cells.
#[derive(Clone, Debug)]
pub struct CellAxis {
    values: Vec<f64>,
    spacing: Spacing,
    /// `+1` where the values increase, `−1` where they decrease (the first value is drawn
    /// first either way).
    sign: f64,
    /// The cells' edges in drawing units, `n + 1` of them, increasing.
    edges: Vec<f64>,
}

/// Largest over smallest of the absolute steps.
fn unevenness(t: &[f64]) -> f64 {
    let steps: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    let hi = steps.iter().copied().fold(0.0, f64::max);
    let lo = steps.iter().copied().fold(f64::INFINITY, f64::min);
    hi / lo
}

impl CellAxis {
    pub fn of(values: &[f64]) -> CellAxis {
        let n = values.len();
        let increasing = values.windows(2).all(|w| w[1] > w[0]);
        let decreasing = values.windows(2).all(|w| w[1] < w[0]);
        let finite = values.iter().all(|v| v.is_finite());
        let spacing = if n < 2 || !finite || !(increasing || decreasing) {
            Spacing::Equal
        } else if n >= 3 && values.iter().all(|&v| v > 0.0) && {
            let logs: Vec<f64> = values.iter().map(|v| v.ln()).collect();
            let (lin, log) = (unevenness(values), unevenness(&logs));
            // Log only where the differences are clearly uneven and the ratios are not.
            lin > 3.0 && log < lin / 2.0
        } {
            Spacing::Log
        } else {
            Spacing::Linear
        };
        let sign = if decreasing && spacing != Spacing::Equal {
            -1.0
        } else {
            1.0
        };
        let mut a = CellAxis {
            values: values.to_vec(),
            spacing,
            sign,
            edges: Vec::new(),
        };
        a.edges = match spacing {
            Spacing::Equal => (0..=n).map(|k| k as f64).collect(),
            _ => {
                let t: Vec<f64> = values.iter().map(|&v| a.t(v)).collect();
                let mut e = vec![t[0] - (t[1] - t[0]) / 2.0];
                e.extend(t.windows(2).map(|w| (w[0] + w[1]) / 2.0));
                e.push(t[n - 1] + (t[n - 1] - t[n - 2]) / 2.0);
                e
            }
        };
        a
    }

    pub fn spacing(&self) -> Spacing {
        self.spacing
    }

    /// A value in drawing units (for `Equal`, only the cell index means anything).
    fn t(&self, v: f64) -> f64 {
        match self.spacing {
            Spacing::Log => self.sign * v.ln(),
            _ => self.sign * v,
        }
    }

    /// The drawn span, first edge to last.
    pub fn range(&self) -> (f64, f64) {
        (self.edges[0], self.edges[self.edges.len() - 1])
    }

    /// Cell `i`'s span, low edge to high.
    pub fn cell(&self, i: usize) -> (f64, f64) {
        (self.edges[i], self.edges[i + 1])
    }

    /// Cell `i`'s centre, where its value is.
    pub fn centre(&self, i: usize) -> f64 {
        match self.spacing {
            Spacing::Equal => i as f64 + 0.5,
            _ => self.t(self.values[i]),
        }
    }

    /// The index of the cell whose centre is nearest `t` (drawing units).
    pub fn nearest(&self, t: f64) -> usize {
        (0..self.values.len())
            .min_by(|&a, &b| {
                (self.centre(a) - t)
                    .abs()
                    .total_cmp(&(self.centre(b) - t).abs())
            })
            .unwrap_or(0)
    }

    /// A point in cell units (cell `i`'s value at `i + 0.5`, the values in between
    /// interpolated linearly, as the ρ plane behind the boundary line is sampled) in
    /// drawing units. Beyond the first and last centres, towards the chart's edge, it is
    /// linear in drawing units.
    pub fn at(&self, x: f64) -> f64 {
        let n = self.values.len();
        if self.spacing == Spacing::Equal {
            return x;
        }
        let last = n as f64 - 0.5;
        if x <= 0.5 {
            let (e, c) = (self.edges[0], self.centre(0));
            e + (c - e) * (x / 0.5)
        } else if x >= last {
            let (c, e) = (self.centre(n - 1), self.edges[n]);
            c + (e - c) * ((x - last) / 0.5)
        } else {
            let i = ((x - 0.5).floor() as usize).min(n - 2);
            let w = x - 0.5 - i as f64;
            self.t(self.values[i] * (1.0 - w) + self.values[i + 1] * w)
        }
    }

    /// Edge `k` (`0..=n`) in drawing units: where cells `k − 1` and `k` meet.
    pub fn edge(&self, k: usize) -> f64 {
        self.edges[k]
    }

    /// The value at a point in drawing units (the inverse of the layout; `None` on equal
    /// cells, where a position between cells has no value).
    pub fn value(&self, t: f64) -> Option<f64> {
        match self.spacing {
            Spacing::Equal => None,
            Spacing::Linear => Some(t * self.sign),
            Spacing::Log => Some((t * self.sign).exp()),
        }
    }

    /// What a reader must know about the axis's scale, for its title: ", log scale" or
    /// ", cells in study order" (empty where the cells are in proportion to the values).
    pub fn note(&self) -> &'static str {
        match self.spacing {
            Spacing::Log => ", log scale",
            Spacing::Equal if self.values.len() > 2 => ", cells in the study's order",
            _ => "",
        }
    }
}

/// The outline of the cells where `inside[j][i]` holds: every edge between a cell inside
/// and a neighbour outside or the grid's border (so a region at the border is closed
/// along it), joined into polylines in edge units (edge `k` of an axis at `k`), so a
/// dashed line keeps its pattern around corners.
pub fn outline(inside: &[Vec<bool>]) -> Vec<Vec<(usize, usize)>> {
    let ny = inside.len();
    let nx = inside.first().map_or(0, |r| r.len());
    let at = |i: usize, j: usize| inside[j][i];
    let mut segs: Vec<[(usize, usize); 2]> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            if i + 1 < nx && at(i, j) != at(i + 1, j) {
                segs.push([(i + 1, j), (i + 1, j + 1)]);
            }
            if j + 1 < ny && at(i, j) != at(i, j + 1) {
                segs.push([(i, j + 1), (i + 1, j + 1)]);
            }
            // The grid's border, where a cell inside meets it.
            if at(i, j) {
                if i == 0 {
                    segs.push([(0, j), (0, j + 1)]);
                }
                if i + 1 == nx {
                    segs.push([(nx, j), (nx, j + 1)]);
                }
                if j == 0 {
                    segs.push([(i, 0), (i + 1, 0)]);
                }
                if j + 1 == ny {
                    segs.push([(i, ny), (i + 1, ny)]);
                }
            }
        }
    }
    let mut used = vec![false; segs.len()];
    let mut lines = Vec::new();
    for s0 in 0..segs.len() {
        if used[s0] {
            continue;
        }
        used[s0] = true;
        let mut line = vec![segs[s0][0], segs[s0][1]];
        // Extend at the end, then at the start, while an unused segment continues it.
        for end in [true, false] {
            loop {
                let tip = if end { line[line.len() - 1] } else { line[0] };
                let Some(k) = (0..segs.len()).find(|&k| !used[k] && segs[k].contains(&tip)) else {
                    break;
                };
                used[k] = true;
                let next = if segs[k][0] == tip {
                    segs[k][1]
                } else {
                    segs[k][0]
                };
                if end {
                    line.push(next);
                } else {
                    line.insert(0, next);
                }
            }
        }
        lines.push(line);
    }
    lines
}
