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
#[inline]
pub fn engine_torque_nm(harmonics: &[Harmonic], mean_torque_nm: f64, theta_engine_rad: f64) -> f64 {
    let mut factor = 1.0;
    for h in harmonics {
        factor += h.amplitude * (h.order * theta_engine_rad).sin();
    }
    mean_torque_nm * factor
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
