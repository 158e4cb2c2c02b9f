//! Modal analysis (eq. 3), modal damping (eq. 4), and the damped frequencies
//! and damping ratios read back from the state-space eigenvalues.
//!
//! `A = I⁻¹K` is not symmetric, so the eigenproblem is solved in its symmetric
//! mass-normalised form `Ã = I^{-1/2} K I^{-1/2} = Φ Λ Φᵀ`; then
//! `ψ = I^{-1/2} Φ` are the eigenvectors of `A`, with `ψ⁻¹ = Φᵀ I^{1/2}`.

use nalgebra::{DMatrix, DVector};

use super::ModelError;

/// Eigenvalues of `Ã` below this fraction of the largest are rigid-body modes.
const RIGID_TOLERANCE: f64 = 1e-10;

/// One flexible mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// Undamped natural frequency, Hz.
    pub frequency_hz: f64,
    /// Damped natural frequency from the state-space eigenvalue, Hz.
    pub damped_frequency_hz: f64,
    /// Damping ratio from the state-space eigenvalue.
    pub damping_ratio: f64,
    /// Mode shape ψ, mass-normalised (ψᵀ I ψ = 1), rad.
    pub shape: Vec<f64>,
    /// Share of the mode's kinetic energy in each coordinate (sums to 1).
    pub energy_share: Vec<f64>,
}

impl Mode {
    /// Coordinates ordered by their share of the mode's kinetic energy, largest first.
    pub fn dominant_coordinates(&self) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.energy_share.len()).collect();
        idx.sort_by(|&a, &b| self.energy_share[b].total_cmp(&self.energy_share[a]));
        idx
    }
}

/// The modal analysis of the all-in-contact linear model.
#[derive(Debug, Clone)]
pub struct ModalAnalysis {
    /// Number of rigid-body (zero-frequency) modes.
    pub rigid_body_modes: usize,
    /// Flexible modes, ascending in frequency.
    pub modes: Vec<Mode>,
    /// Φ of `Ã`, columns ascending (rigid-body modes first).
    phi: DMatrix<f64>,
    /// Natural angular frequencies, rad/s, same order as `phi` (rigid ones exactly 0).
    omega: Vec<f64>,
}

impl ModalAnalysis {
    /// Solves eq. (3) for the given inertia diagonal and stiffness.
    pub fn new(inertia: &DVector<f64>, k: &DMatrix<f64>) -> Result<Self, ModelError> {
        let n = inertia.len();
        let inv_sqrt = inertia.map(|i| 1.0 / i.sqrt());
        let a = DMatrix::from_fn(n, n, |r, c| inv_sqrt[r] * k[(r, c)] * inv_sqrt[c]);
        let a = (&a + a.transpose()) * 0.5;
        let eig = a.symmetric_eigen();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
        let lambda_max = eig.eigenvalues.max().max(f64::MIN_POSITIVE);
        let mut phi = DMatrix::zeros(n, n);
        let mut omega = Vec::with_capacity(n);
        let mut rigid = 0;
        for (col, &i) in order.iter().enumerate() {
            phi.set_column(col, &eig.eigenvectors.column(i));
            let l = eig.eigenvalues[i];
            if l < RIGID_TOLERANCE * lambda_max {
                rigid += 1;
                omega.push(0.0);
            } else {
                omega.push(l.sqrt());
            }
        }
        let modes = (rigid..n)
            .map(|col| {
                let shape: Vec<f64> = (0..n).map(|r| inv_sqrt[r] * phi[(r, col)]).collect();
                let energy_share: Vec<f64> = (0..n).map(|r| phi[(r, col)].powi(2)).collect();
                let f = omega[col] / (2.0 * std::f64::consts::PI);
                Mode {
                    frequency_hz: f,
                    damped_frequency_hz: f,
                    damping_ratio: 0.0,
                    shape,
                    energy_share,
                }
            })
            .collect();
        Ok(Self {
            rigid_body_modes: rigid,
            modes,
            phi,
            omega,
        })
    }

    /// Every mode shape ψ (rigid-body modes first), mass-normalised: `ψᵀ I ψ = 1`, `ψᵀ K ψ = diag(ω²)`.
    pub fn shapes(&self, inertia: &DVector<f64>) -> DMatrix<f64> {
        let n = inertia.len();
        DMatrix::from_fn(n, n, |r, c| self.phi[(r, c)] / inertia[r].sqrt())
    }

    /// Natural angular frequency of every mode, rigid-body modes (exactly 0) first, rad/s.
    pub fn omega_rad_s(&self) -> &[f64] {
        &self.omega
    }

    /// Eq. (4): `C = I ψ diag(2ξω) ψ⁻¹ = I^{1/2} Φ diag(2ξω) Φᵀ I^{1/2}`, rigid-body modes undamped.
    ///
    /// `ratios` holds one damping ratio per flexible mode, ascending.
    pub fn damping_matrix(&self, inertia: &DVector<f64>, ratios: &[f64]) -> DMatrix<f64> {
        let n = inertia.len();
        let sqrt_i = inertia.map(f64::sqrt);
        let mut d = DVector::zeros(n);
        for (k, &xi) in ratios.iter().enumerate() {
            let col = self.rigid_body_modes + k;
            d[col] = 2.0 * xi * self.omega[col];
        }
        let phid = DMatrix::from_fn(n, n, |r, c| self.phi[(r, c)] * d[c]);
        let inner = &phid * self.phi.transpose();
        let c = DMatrix::from_fn(n, n, |r, cc| sqrt_i[r] * inner[(r, cc)] * sqrt_i[cc]);
        (&c + c.transpose()) * 0.5
    }

    /// Fills each mode's damped frequency and damping ratio from the eigenvalues
    /// of the state-space matrix `[[0, 1], [−I⁻¹K, −I⁻¹C]]`.
    pub fn with_damping(
        mut self,
        inertia: &DVector<f64>,
        k: &DMatrix<f64>,
        c: &DMatrix<f64>,
    ) -> Self {
        let n = inertia.len();
        // Mass-normalised and scaled by the highest frequency so that every entry is O(1).
        let w_ref = self.omega.iter().cloned().fold(1.0, f64::max);
        let inv_sqrt = inertia.map(|i| 1.0 / i.sqrt());
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for r in 0..n {
            a[(r, n + r)] = 1.0;
            for col in 0..n {
                let s = inv_sqrt[r] * inv_sqrt[col];
                a[(n + r, col)] = -k[(r, col)] * s / (w_ref * w_ref);
                a[(n + r, n + col)] = -c[(r, col)] * s / w_ref;
            }
        }
        let pairs: Vec<(f64, f64)> = a
            .complex_eigenvalues()
            .iter()
            .filter(|z| z.im > 1e-12)
            .map(|z| (z.re * w_ref, z.im * w_ref))
            .collect();
        let two_pi = 2.0 * std::f64::consts::PI;
        // Each mode takes the eigenvalue pair nearest its undamped frequency
        // (the rigid-body mode's double zero can leave a spurious pair of tiny
        // imaginary part, so the counts need not match).
        for m in &mut self.modes {
            let w0 = m.frequency_hz * two_pi;
            let nearest = pairs.iter().min_by(|x, y| {
                let d = |p: &&(f64, f64)| ((p.0 * p.0 + p.1 * p.1).sqrt() - w0).abs();
                d(x).total_cmp(&d(y))
            });
            if let Some(&(re, im)) = nearest {
                let wn = (re * re + im * im).sqrt();
                if (wn - w0).abs() <= 1e-3 * w0 {
                    m.damped_frequency_hz = im / two_pi;
                    m.damping_ratio = -re / wn;
                }
            }
        }
        self
    }
}
