//! Static transmission error: the mesh excitation of a gear pair.
//!
//! Real teeth are not perfect involutes rigidly spaced: profile and pitch
//! errors, and the tooth's stiffness changing as the contact moves, make the
//! driven gear lag or lead its ideal position periodically, once per tooth
//! (the tooth-mesh order) and at its harmonics. The error `e(θ)` enters the
//! mesh force as a displacement, `F = k (x_rel − e(θ_driving) ∓ lash/2)` in
//! contact and nothing in the lash: the band of free motion moves with `e`,
//! and the matrices stay those of the dead-zone mesh (`docs/solver.md`,
//! "Static transmission error").

/// The highest harmonic of the tooth-mesh order a transmission error may carry.
pub const MAX_TE_ORDER: u32 = 8;

/// One harmonic of a transmission error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeHarmonic {
    /// Multiple of the tooth-mesh order (1: once per tooth).
    pub order: u32,
    /// Amplitude along the line of action, m.
    pub amplitude_m: f64,
    /// Phase at the driving gear's angle zero, rad.
    pub phase_rad: f64,
}

/// A gear pair's static transmission error as a function of the driving gear's angle.
///
/// `e(θ) = Σ aₙ sin(n z θ + φₙ)`, `z` the driving gear's tooth count.
#[derive(Debug, Clone, PartialEq)]
pub struct TransmissionError {
    /// Teeth on the driving gear: the mesh order per driving-gear turn.
    pub teeth: u32,
    /// Harmonics of the tooth-mesh order, distinct orders in `1..=MAX_TE_ORDER`.
    pub harmonics: Vec<TeHarmonic>,
}

impl TransmissionError {
    /// The error at the driving gear's angle `theta_driving_rad`, m.
    pub fn error_m(&self, theta_driving_rad: f64) -> f64 {
        let phi = f64::from(self.teeth) * theta_driving_rad;
        self.harmonics
            .iter()
            .map(|h| h.amplitude_m * (f64::from(h.order) * phi + h.phase_rad).sin())
            .sum()
    }

    /// `de/dθ_driving` at `theta_driving_rad`, m/rad.
    pub fn slope_m_per_rad(&self, theta_driving_rad: f64) -> f64 {
        let z = f64::from(self.teeth);
        let phi = z * theta_driving_rad;
        self.harmonics
            .iter()
            .map(|h| {
                let n = f64::from(h.order);
                h.amplitude_m * n * z * (n * phi + h.phase_rad).cos()
            })
            .sum()
    }

    /// The coefficients `(Aₙ, Bₙ)` of `e = Σ Aₙ sin nφ + Bₙ cos nφ`, by order
    /// (index 0 unused): the form the stepper evaluates from one sine and
    /// cosine of the mesh angle `φ = z θ`.
    pub fn sin_cos_coefficients(&self) -> [(f64, f64); MAX_TE_ORDER as usize + 1] {
        let mut c = [(0.0, 0.0); MAX_TE_ORDER as usize + 1];
        for h in &self.harmonics {
            let (s, co) = h.phase_rad.sin_cos();
            let e = &mut c[h.order as usize];
            e.0 += h.amplitude_m * co;
            e.1 += h.amplitude_m * s;
        }
        c
    }

    /// The highest order with a non-zero amplitude (0: none).
    pub fn max_order(&self) -> u32 {
        self.harmonics
            .iter()
            .filter(|h| h.amplitude_m != 0.0)
            .map(|h| h.order)
            .max()
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn te() -> TransmissionError {
        TransmissionError {
            teeth: 13,
            harmonics: vec![
                TeHarmonic {
                    order: 1,
                    amplitude_m: 5e-6,
                    phase_rad: 0.3,
                },
                TeHarmonic {
                    order: 3,
                    amplitude_m: 1e-6,
                    phase_rad: -1.1,
                },
            ],
        }
    }

    #[test]
    fn error_repeats_once_per_tooth() {
        let t = te();
        let pitch = std::f64::consts::TAU / 13.0;
        for th in [0.0, 0.1, 1.7, -3.0] {
            assert!((t.error_m(th) - t.error_m(th + pitch)).abs() < 1e-18);
            assert!((t.error_m(th) - t.error_m(th + 0.5 * pitch)).abs() > 1e-8);
        }
    }

    #[test]
    fn slope_is_the_derivative_of_the_error() {
        let t = te();
        let d = 1e-7;
        for th in [0.0, 0.2, 2.9] {
            let fd = (t.error_m(th + d) - t.error_m(th - d)) / (2.0 * d);
            let slope = t.slope_m_per_rad(th);
            // Central differences: round-off ε·e/d ≈ 1e-14, truncation d²e'''/6 ≈ 1e-15.
            assert!((fd - slope).abs() < 1e-6 * 6.5e-5, "{fd} vs {slope}");
        }
    }

    #[test]
    fn sin_cos_coefficients_give_the_same_error() {
        let t = te();
        let c = t.sin_cos_coefficients();
        for th in [0.0, 0.4, 5.5] {
            let phi = 13.0 * th;
            let e: f64 = (1..c.len())
                .map(|n| c[n].0 * (n as f64 * phi).sin() + c[n].1 * (n as f64 * phi).cos())
                .sum();
            assert!(
                (e - t.error_m(th)).abs() < 1e-18,
                "{e} vs {}",
                t.error_m(th)
            );
        }
        assert_eq!(t.max_order(), 3);
    }
}
