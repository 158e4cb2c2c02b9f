//! External torques: the engine with its order harmonics, the mean-torque
//! profile of a scenario, and the throttle map with its first-order lag.

/// One engine-order harmonic: `a · sin(order · θ_engine)` on the mean torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Harmonic {
    /// Engine order.
    pub order: f64,
    /// Amplitude as a fraction of the mean torque.
    pub amplitude: f64,
}

/// Engine torque `T_mean · (1 + Σ a_k sin(k θ_engine))`.
///
/// `theta_engine_rad` may be the solver's rebased angle: it differs from the
/// absolute angle by a whole number of turns, which no integer order can see.
///
/// Integer orders given in ascending order (the usual 1, 3, 6) come from one
/// `sin_cos` and the angle-addition recurrence instead of a `sin` each: the
/// real-time path evaluates this twice per step.
#[inline]
pub fn engine_torque_nm(harmonics: &[Harmonic], mean_torque_nm: f64, theta_engine_rad: f64) -> f64 {
    let (s1, c1) = theta_engine_rad.sin_cos();
    // (sin pθ, cos pθ) for the current order p.
    let (mut p, mut sp, mut cp) = (1.0, s1, c1);
    let mut factor = 1.0;
    for h in harmonics {
        let s = if h.order.fract() == 0.0 && h.order >= p && h.order - p <= 32.0 {
            while p < h.order {
                (sp, cp) = (sp * c1 + cp * s1, cp * c1 - sp * s1);
                p += 1.0;
            }
            sp
        } else {
            (h.order * theta_engine_rad).sin()
        };
        factor += h.amplitude * s;
    }
    mean_torque_nm * factor
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recurrence_matches_sin_for_any_order_sequence() {
        let hs = [
            Harmonic {
                order: 1.0,
                amplitude: 0.02,
            },
            Harmonic {
                order: 3.0,
                amplitude: 0.1,
            },
            Harmonic {
                order: 6.0,
                amplitude: 0.05,
            },
            Harmonic {
                order: 2.0,
                amplitude: 0.07,
            },
            Harmonic {
                order: 0.5,
                amplitude: 0.03,
            },
        ];
        let prepared = EngineHarmonics::new(&hs);
        for k in 0..1000 {
            let th = k as f64 * 0.0071;
            let want = 80.0
                * (1.0
                    + hs.iter()
                        .map(|h| h.amplitude * (h.order * th).sin())
                        .sum::<f64>());
            let got = engine_torque_nm(&hs, 80.0, th);
            assert!((got - want).abs() < 1e-12, "{th}: {got} vs {want}");
            let got = prepared.torque_nm(80.0, th);
            assert!((got - want).abs() < 1e-12, "{th}: {got} vs {want}");
        }
    }
}

/// The harmonics prepared for the real-time path: integer orders up to
/// [`EngineHarmonics::MAX_ORDER`] become a table of amplitudes by order, summed
/// with one `sin_cos` and the angle-addition recurrence; any other order is
/// evaluated with its own `sin`.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineHarmonics {
    /// Amplitude of each integer order `1..=max_order` (index 0 unused).
    by_order: [f64; Self::MAX_ORDER + 1],
    max_order: usize,
    /// Harmonics of non-integer or higher order.
    other: Vec<Harmonic>,
}

impl EngineHarmonics {
    /// Highest integer order taken by the recurrence.
    pub const MAX_ORDER: usize = 24;

    /// Prepares a set of harmonics.
    pub fn new(harmonics: &[Harmonic]) -> Self {
        let mut by_order = [0.0; Self::MAX_ORDER + 1];
        let mut max_order = 0;
        let mut other = Vec::new();
        for h in harmonics {
            if h.order.fract() == 0.0 && h.order >= 1.0 && h.order <= Self::MAX_ORDER as f64 {
                let k = h.order as usize;
                by_order[k] += h.amplitude;
                max_order = max_order.max(k);
            } else {
                other.push(*h);
            }
        }
        Self {
            by_order,
            max_order,
            other,
        }
    }

    /// Engine torque `T_mean · (1 + Σ a_k sin(k θ))`, N·m; allocation-free.
    #[inline]
    pub fn torque_nm(&self, mean_torque_nm: f64, theta_engine_rad: f64) -> f64 {
        let mut factor = 1.0;
        if self.max_order > 0 {
            let (s1, c1) = theta_engine_rad.sin_cos();
            let (mut sk, mut ck) = (s1, c1);
            factor += self.by_order[1] * s1;
            for a in &self.by_order[2..=self.max_order] {
                (sk, ck) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
                factor += a * sk;
            }
        }
        for h in &self.other {
            factor += h.amplitude * (h.order * theta_engine_rad).sin();
        }
        mean_torque_nm * factor
    }
}

/// A piecewise-linear function of one variable, constant outside its points.
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseLinear {
    points: Vec<(f64, f64)>,
}

impl PiecewiseLinear {
    /// From points with strictly ascending abscissae (checked by the config layer).
    pub fn new(points: Vec<(f64, f64)>) -> Self {
        Self { points }
    }

    /// The points.
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    /// Value at `x`; allocation-free.
    pub fn at(&self, x: f64) -> f64 {
        let p = &self.points;
        match p.len() {
            0 => 0.0,
            _ if x <= p[0].0 => p[0].1,
            n if x >= p[n - 1].0 => p[n - 1].1,
            _ => {
                let i = p.partition_point(|q| q.0 <= x);
                let (x0, y0) = p[i - 1];
                let (x1, y1) = p[i];
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            }
        }
    }
}

/// The scenario's mean engine torque over time, N·m.
pub type MeanTorqueProfile = PiecewiseLinear;

/// Throttle (%) → mean engine torque (N·m), followed by a first-order lag.
#[derive(Debug, Clone, PartialEq)]
pub struct ThrottleMap {
    /// The static map.
    pub map: PiecewiseLinear,
    /// Lag time constant, s (0 means no lag).
    pub lag_s: f64,
}

impl ThrottleMap {
    /// The static map's torque for a throttle position, N·m.
    pub fn torque_nm(&self, throttle_pct: f64) -> f64 {
        self.map.at(throttle_pct)
    }

    /// The throttle that gives a torque on the static map (for a cruise
    /// operating point), by walking the map's segments; `None` outside its range.
    pub fn throttle_for_torque(&self, torque_nm: f64) -> Option<f64> {
        self.map.points().windows(2).find_map(|w| {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            let (lo, hi) = if y0 <= y1 { (y0, y1) } else { (y1, y0) };
            (torque_nm >= lo && torque_nm <= hi && y1 != y0)
                .then(|| x0 + (x1 - x0) * (torque_nm - y0) / (y1 - y0))
        })
    }

    /// One exact step of the first-order lag over `dt_s` towards `target_nm`.
    #[inline]
    pub fn lag_step(&self, current_nm: f64, target_nm: f64, dt_s: f64) -> f64 {
        if self.lag_s <= 0.0 {
            return target_nm;
        }
        let alpha = 1.0 - (-dt_s / self.lag_s).exp();
        current_nm + alpha * (target_nm - current_nm)
    }
}
