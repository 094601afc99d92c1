//! The metrics of one instance (model.md section 4), accumulated on the plant grid.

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
        let term = (self.e2_prev + e2) * half_h;
        let y = term - self.ise_c;
        let t = self.ise + y;
        self.ise_c = (t - self.ise) - y;
        self.ise = t;
        self.e2_prev = e2;
    }

    /// Window maxima at one grid point: `|e_i|`, `‖e‖²`, end-effector error².
    #[inline(always)]
    pub fn window(&mut self, e: T::V2, e2: T::V2, ee2: T) {
        let ab = T::v2(T::x(e).abs(), T::y(e).abs());
        self.ub_j = T::v2(T::x(self.ub_j).max(T::x(ab)), T::y(self.ub_j).max(T::y(ab)));
        self.ub2 = self.ub2.max(T::x(e2) + T::y(e2));
        self.ee2 = self.ee2.max(ee2);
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
