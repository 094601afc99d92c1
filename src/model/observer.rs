//! The observers of docs/model.md §3: the GPI extended state observer (the paper's (8),
//! p = 2) and the PID's second-order velocity observer, with their gains and their exact
//! zero-order-hold discretization over one sample (inputs `v_applied` and `y` held).

use nalgebra::DMatrix;

/// GPI observer gains `(ψ4, ψ3, ψ2, ψ1, ψ0)` placing the error polynomial at
/// `(s² + 2ζωn s + ωn²)² (s + P)` (docs/model.md §3.1).
pub fn gpi_gains(p: f64, zeta: f64, wn: f64) -> [f64; 5] {
    let (z, w) = (zeta, wn);
    [
        4.0 * z * w + p,
        4.0 * z * z * w * w + 2.0 * w * w + 4.0 * z * w * p,
        4.0 * z * w * w * w + (4.0 * z * z * w * w + 2.0 * w * w) * p,
        w.powi(4) + 4.0 * z * w.powi(3) * p,
        p * w.powi(4),
    ]
}

/// Continuous observer `z' = F z + Gv v + Gy y` with `F = A − L C` (n = 5 or 2).
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousObserver {
    pub n: usize,
    pub f: DMatrix<f64>,
    pub gv: Vec<f64>,
    pub gy: Vec<f64>,
}

impl ContinuousObserver {
    /// The GPI ESO of the paper, states `(ŷ0, ŷ1, ρ̂0, ρ̂1, ρ̂2)`.
    pub fn gpi(p: f64, zeta: f64, wn: f64) -> Self {
        let l = gpi_gains(p, zeta, wn);
        let n = 5;
        let mut f = DMatrix::zeros(n, n);
        // Chain of integrators ŷ0' = ŷ1, ŷ1' = ρ̂0 + v, ρ̂0' = ρ̂1, ρ̂1' = ρ̂2.
        for i in 0..n - 1 {
            f[(i, i + 1)] = 1.0;
        }
        // Output injection −L ŷ0 (e = y − ŷ0).
        for i in 0..n {
            f[(i, 0)] -= l[i];
        }
        let mut gv = vec![0.0; n];
        gv[1] = 1.0;
        ContinuousObserver {
            n,
            f,
            gv,
            gy: l.to_vec(),
        }
    }

    /// The PID baseline's observer `ŷ0' = ŷ1 + 2ωf e`, `ŷ1' = v + ωf² e`.
    pub fn velocity(wf: f64) -> Self {
        let l = [2.0 * wf, wf * wf];
        let mut f = DMatrix::zeros(2, 2);
        f[(0, 1)] = 1.0;
        f[(0, 0)] = -l[0];
        f[(1, 0)] = -l[1];
        ContinuousObserver {
            n: 2,
            f,
            gv: vec![0.0, 1.0],
            gy: l.to_vec(),
        }
    }

    /// Exact ZOH discretization over `ts`: the exponential of the augmented matrix
    /// `[[F, Gv, Gy], [0, 0, 0]] ts` holds `Φ = e^{F ts}` and `Γ = ∫0^ts e^{F s} ds G`.
    pub fn discretize(&self, ts: f64) -> DiscreteObserver {
        let n = self.n;
        let mut a = DMatrix::zeros(n + 2, n + 2);
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] = self.f[(i, j)] * ts;
            }
            a[(i, n)] = self.gv[i] * ts;
            a[(i, n + 1)] = self.gy[i] * ts;
        }
        let e = a.exp();
        let mut d = DiscreteObserver {
            n,
            ..Default::default()
        };
        for i in 0..n {
            for j in 0..n {
                d.phi[i][j] = e[(i, j)];
            }
            d.gv[i] = e[(i, n)];
            d.gy[i] = e[(i, n + 1)];
        }
        d
    }
}

/// `z[k] = Φ z[k−1] + Γv v_applied + Γy y[k−1]`, padded to 5 states.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiscreteObserver {
    pub n: usize,
    pub phi: [[f64; 5]; 5],
    pub gv: [f64; 5],
    pub gy: [f64; 5],
}
