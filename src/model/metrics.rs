//! The metrics of one instance (docs/model.md §4), accumulated on the plant grid.

use super::real::Real;

/// What one instance yields. Window metrics and ISE are `None` for a diverged instance
/// (undefined, left empty in tables, never 0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Metrics {
    pub ise: [Option<f64>; 2],
    pub ub_j: [Option<f64>; 2],
    pub ub: Option<f64>,
    pub ee_ub: Option<f64>,
    /// Over the samples that ran (up to divergence).
    pub u_peak: [f64; 2],
    pub sat_frac: f64,
    pub diverged: bool,
    pub diverged_at: Option<f64>,
}

/// A running maximum `max(m, x)` that ignores a NaN `x`, as `f64::max` does, for `m` never
/// NaN: a select, which is one `maxpd` across lanes (`f64::max` adds a NaN test and a
/// blend). The window's maxima are of non-negative values, so signed zeros do not arise.
#[inline(always)]
pub fn running_max<T: Real>(m: T, x: T) -> T {
    if x > m { x } else { m }
}

/// One joint's compensated trapezoid step: the sum `ise` and its Kahan compensation `c`
/// after adding `(e2_prev + e2) · h/2`. On scalars, so the CPU engine's lockstep kernel
/// runs it across lanes.
#[inline(always)]
pub fn ise_term<T: Real>(ise: T, c: T, e2_prev: T, e2: T, half_h: T) -> (T, T) {
    let term = (e2_prev + e2) * half_h;
    let y = term - c;
    let t = ise + y;
    (t, (t - ise) - y)
}

/// Running accumulators.
pub struct Acc<T: Real> {
    pub ise: T::V2,
    /// Kahan compensation of `ise`.
    pub ise_c: T::V2,
    pub e2_prev: T::V2,
    pub ub_j: T::V2,
    pub ub2: T,
    pub ee2: T,
    pub u_peak: T::V2,
    pub sat: usize,
    pub samples: usize,
}

impl<T: Real> Acc<T> {
    pub fn new(e0: T::V2) -> Self {
        let z = T::splat(T::zero());
        Acc {
            ise: z,
            ise_c: z,
            e2_prev: T::cmul(e0, e0),
            ub_j: z,
            ub2: T::zero(),
            ee2: T::zero(),
            u_peak: z,
            sat: 0,
            samples: 0,
        }
    }

    /// Trapezoid of `e²` over one step of `h`, compensated (an 80 000-step sum).
    #[inline(always)]
    pub fn ise_step(&mut self, e2: T::V2, half_h: T) {
        let (s1, c1) = ise_term(
            T::x(self.ise),
            T::x(self.ise_c),
            T::x(self.e2_prev),
            T::x(e2),
            half_h,
        );
        let (s2, c2) = ise_term(
            T::y(self.ise),
            T::y(self.ise_c),
            T::y(self.e2_prev),
            T::y(e2),
            half_h,
        );
        self.ise = T::v2(s1, s2);
        self.ise_c = T::v2(c1, c2);
        self.e2_prev = e2;
    }

    /// Window maxima at one grid point: `|e_i|`, `‖e‖²`, end-effector error².
    #[inline(always)]
    pub fn window(&mut self, e: T::V2, e2: T::V2, ee2: T) {
        let m = running_max::<T>;
        self.ub_j = T::v2(
            m(T::x(self.ub_j), T::x(e).abs()),
            m(T::y(self.ub_j), T::y(e).abs()),
        );
        self.ub2 = m(self.ub2, T::x(e2) + T::y(e2));
        self.ee2 = m(self.ee2, ee2);
    }

    /// Commanded torque of one sample (before saturation).
    #[inline(always)]
    pub fn command(&mut self, u: T::V2, umax: T::V2) {
        let (a1, a2) = (T::x(u).abs(), T::y(u).abs());
        self.u_peak = T::v2(T::x(self.u_peak).max(a1), T::y(self.u_peak).max(a2));
        if a1 >= T::x(umax) || a2 >= T::y(umax) {
            self.sat += 1;
        }
        self.samples += 1;
    }

    pub fn finish(&self, diverged_at: Option<f64>) -> Metrics {
        let up = T::to2(self.u_peak);
        let sat_frac = if self.samples > 0 {
            self.sat as f64 / self.samples as f64
        } else {
            0.0
        };
        if diverged_at.is_some() {
            return Metrics {
                u_peak: up,
                sat_frac,
                diverged: true,
                diverged_at,
                ..Default::default()
            };
        }
        let ise = T::to2(self.ise);
        let ubj = T::to2(self.ub_j);
        Metrics {
            ise: [Some(ise[0]), Some(ise[1])],
            ub_j: [Some(ubj[0]), Some(ubj[1])],
            ub: Some(self.ub2.f64().sqrt()),
            ee_ub: Some(self.ee2.f64().sqrt()),
            u_peak: up,
            sat_frac,
            diverged: false,
            diverged_at: None,
        }
    }
}

/// How a metric's value is written in a row of `instances.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Undefined (an empty cell) for a diverged run: the integral or window never closed.
    Bound,
    /// Defined for every run, over the samples it ran.
    Always,
    /// `true` or `false`.
    Flag,
    /// Defined only for a diverged run.
    WhenDiverged,
}

/// One metric: its column name, unit, meaning and how every writer, reader, aggregate and
/// comparison treats it. [`METRICS`] lists them in the column order of `instances.csv`.
#[derive(Debug)]
pub struct MetricDef {
    pub name: &'static str,
    pub unit: &'static str,
    pub meaning: &'static str,
    pub kind: Kind,
    /// Position among the per-cell aggregates (quantiles with intervals in `cells.csv`
    /// and `summary.json`), if aggregated.
    pub aggregated: Option<u8>,
    /// Position among the metrics `verify` compares run by run, if compared.
    pub compared: Option<u8>,
    get: fn(&Metrics) -> Option<f64>,
    set: fn(&mut Metrics, Option<f64>),
}

impl MetricDef {
    /// The value of this metric in `m` (a flag as 1 or 0).
    pub fn get(&self, m: &Metrics) -> Option<f64> {
        (self.get)(m)
    }
    /// Sets this metric in `m` (a flag from a non-zero value).
    pub fn set(&self, m: &mut Metrics, x: Option<f64>) {
        (self.set)(m, x)
    }
    /// The value as written in `instances.csv`: shortest round-trip float, empty where
    /// undefined, `true`/`false` for a flag.
    pub fn cell(&self, m: &Metrics) -> String {
        match (self.kind, self.get(m)) {
            (Kind::Flag, x) => (x == Some(1.0)).to_string(),
            (_, Some(x)) => x.to_string(),
            (_, None) => String::new(),
        }
    }
}

macro_rules! metric {
    ($name:literal, $unit:literal, $meaning:literal, $kind:ident, $agg:expr, $cmp:expr,
     |$m:ident| $get:expr, |$w:ident, $x:ident| $set:expr) => {
        MetricDef {
            name: $name,
            unit: $unit,
            meaning: $meaning,
            kind: Kind::$kind,
            aggregated: $agg,
            compared: $cmp,
            get: |$m: &Metrics| $get,
            set: |$w: &mut Metrics, $x: Option<f64>| $set,
        }
    };
}

/// Every metric of a run, in the column order of `instances.csv`.
pub const METRICS: [MetricDef; 11] = [
    metric!(
        "ise_1",
        "rad^2 s",
        "integral of e_1^2 over [0, T] (trapezoid)",
        Bound,
        Some(1),
        Some(3),
        |m| m.ise[0],
        |m, x| m.ise[0] = x
    ),
    metric!(
        "ise_2",
        "rad^2 s",
        "integral of e_2^2 over [0, T] (trapezoid)",
        Bound,
        Some(2),
        Some(4),
        |m| m.ise[1],
        |m, x| m.ise[1] = x
    ),
    metric!(
        "ub_1",
        "rad",
        "max |e_1| over the window t >= T - Tw",
        Bound,
        None,
        Some(1),
        |m| m.ub_j[0],
        |m, x| m.ub_j[0] = x
    ),
    metric!(
        "ub_2",
        "rad",
        "max |e_2| over the window",
        Bound,
        None,
        Some(2),
        |m| m.ub_j[1],
        |m, x| m.ub_j[1] = x
    ),
    metric!(
        "ub",
        "rad",
        "max ||e|| over the window: the empirical ultimate bound",
        Bound,
        Some(0),
        Some(0),
        |m| m.ub,
        |m, x| m.ub = x
    ),
    metric!(
        "ee_ub",
        "m",
        "max end-effector position error over the window",
        Bound,
        Some(3),
        Some(5),
        |m| m.ee_ub,
        |m, x| m.ee_ub = x
    ),
    metric!(
        "u_peak_1",
        "N m",
        "max |u_1| commanded, before saturation",
        Always,
        None,
        None,
        |m| Some(m.u_peak[0]),
        |m, x| m.u_peak[0] = x.unwrap_or(f64::NAN)
    ),
    metric!(
        "u_peak_2",
        "N m",
        "max |u_2| commanded, before saturation",
        Always,
        None,
        None,
        |m| Some(m.u_peak[1]),
        |m, x| m.u_peak[1] = x.unwrap_or(f64::NAN)
    ),
    metric!(
        "sat_frac",
        "1",
        "fraction of samples with some |u_i| >= umax_i",
        Always,
        None,
        None,
        |m| Some(m.sat_frac),
        |m, x| m.sat_frac = x.unwrap_or(f64::NAN)
    ),
    metric!(
        "diverged",
        "",
        "the state went non-finite or ||e|| exceeded e_fail",
        Flag,
        None,
        None,
        |m| Some(if m.diverged { 1.0 } else { 0.0 }),
        |m, x| m.diverged = x.is_some_and(|v| v != 0.0)
    ),
    metric!(
        "diverged_at",
        "s",
        "time of divergence",
        WhenDiverged,
        None,
        None,
        |m| m.diverged_at,
        |m, x| m.diverged_at = x
    ),
];

/// The metric named `name`.
pub fn metric(name: &str) -> Option<&'static MetricDef> {
    METRICS.iter().find(|d| d.name == name)
}

fn ranked(rank: fn(&MetricDef) -> Option<u8>) -> Vec<&'static MetricDef> {
    let mut v: Vec<&'static MetricDef> = METRICS.iter().filter(|d| rank(d).is_some()).collect();
    v.sort_by_key(|d| rank(d));
    v
}

/// The metrics aggregated per cell, in the order of their columns in `cells.csv`.
pub fn aggregated() -> Vec<&'static MetricDef> {
    ranked(|d| d.aggregated)
}

/// The metrics `verify` compares run by run, in the order it prints them.
pub fn compared() -> Vec<&'static MetricDef> {
    ranked(|d| d.compared)
}
