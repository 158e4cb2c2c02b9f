//! External torques: the engine with its order harmonics, the mean-torque
//! profile of a scenario, and the throttle map with its first-order lag.

/// One engine-order harmonic: `a · sin(order · θ_engine)` on the mean torque.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Harmonic {
    /// Engine order.
    pub order: f64,
    /// Amplitude as a fraction of the mean torque.
    pub amplitude: f64,
}

/// Engine torque `T_mean · (1 + Σ a_k sin(k θ_engine))`.
///
/// `theta_engine_rad` is the absolute angle here. The solver's rebased angle
/// differs from it by whole turns, which no integer order sees but a half order
/// (a four-stroke engine's 0.5, 1.5) does: the solver uses [`EngineHarmonics`]
/// with [`EngineHarmonics::set_whole_turns`] for that.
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

    #[test]
    fn chebyshev_recurrence_holds_up_to_the_highest_order() {
        let hs = [Harmonic {
            order: EngineHarmonics::MAX_ORDER as f64,
            amplitude: 0.1,
        }];
        let prepared = EngineHarmonics::new(&hs);
        // Near 0 and π the recurrence's error grows fastest.
        for k in 0..20_000 {
            let th = k as f64 * (std::f64::consts::TAU / 20_000.0) + 1e-9;
            let want = 80.0 * (1.0 + 0.1 * (24.0 * th).sin());
            let got = prepared.torque_nm(80.0, th);
            assert!((got - want).abs() < 1e-12, "{th}: {got} vs {want}");
        }
    }

    /// With whole turns removed from the angle and told to
    /// [`EngineHarmonics::set_whole_turns`], every order (half, odd fractions,
    /// above the recurrence's range, negative) gives the torque of the absolute
    /// angle; a half order's sign after a million turns follows the turn count's parity.
    #[test]
    fn whole_turns_removed_from_the_angle_keep_every_order_in_phase() {
        let hs = [
            Harmonic {
                order: 0.5,
                amplitude: 0.04,
            },
            Harmonic {
                order: 1.5,
                amplitude: 0.03,
            },
            Harmonic {
                order: 0.37,
                amplitude: 0.02,
            },
            Harmonic {
                order: 3.0,
                amplitude: 0.1,
            },
            Harmonic {
                order: 30.0,
                amplitude: 0.01,
            },
            Harmonic {
                order: -2.5,
                amplitude: 0.01,
            },
        ];
        let mut prepared = EngineHarmonics::new(&hs);
        for turns in -7..=7_i64 {
            prepared.set_whole_turns(turns);
            for k in 0..50 {
                let th = k as f64 * 0.1256;
                let abs = th + std::f64::consts::TAU * turns as f64;
                let want = engine_torque_nm(&hs, 80.0, abs);
                let got = prepared.torque_nm(80.0, th);
                assert!((got - want).abs() < 1e-11, "{turns} {th}: {got} vs {want}");
            }
        }
        let half = [Harmonic {
            order: 0.5,
            amplitude: 0.1,
        }];
        let mut p = EngineHarmonics::new(&half);
        let th = 1.0_f64;
        for (turns, sign) in [(1_000_000_i64, 1.0), (1_000_001, -1.0), (-3_600_001, -1.0)] {
            p.set_whole_turns(turns);
            let want = 80.0 * (1.0 + sign * 0.1 * (0.5 * th).sin());
            assert!((p.torque_nm(80.0, th) - want).abs() < 1e-12, "{turns}");
        }
    }

    /// The carried pair stays within 1e-14 of a fresh `sin_cos` over millions of
    /// calls at real-time step sizes, across whole-turn rebases and speed changes,
    /// and the same calls give the same bits.
    #[test]
    fn the_cursor_finds_what_the_bisection_finds() {
        let f = PiecewiseLinear::new(vec![
            (0.1, 30.0),
            (0.165, 140.0),
            (0.665, 140.0),
            (0.73, 30.0),
        ]);
        let mut cursor = 0;
        for k in 0..=100_000 {
            let x = k as f64 * 1e-5;
            assert_eq!(
                f.at_cursor(x, &mut cursor).to_bits(),
                f.at(x).to_bits(),
                "x = {x}"
            );
        }
        // A cursor left ahead of `x` restarts, and still agrees.
        for x in [0.7, 0.2, 0.12, 0.0, 0.9, 0.5] {
            assert_eq!(
                f.at_cursor(x, &mut cursor).to_bits(),
                f.at(x).to_bits(),
                "x = {x}"
            );
        }
    }

    #[test]
    fn the_lanes_find_what_the_bisection_finds() {
        let f = [
            PiecewiseLinear::new(vec![
                (0.1, 30.0),
                (0.165, 140.0),
                (0.665, 140.0),
                (0.73, 30.0),
            ]),
            PiecewiseLinear::new(vec![(0.2, -0.0), (0.3, 5.0), (0.30001, -7.0)]),
            PiecewiseLinear::new(vec![(0.05, 12.0)]),
            PiecewiseLinear::new(Vec::new()),
        ];
        let mut lanes = PiecewiseLinearLanes::<4>::new(std::array::from_fn(|l| &f[l]));
        // Points on the grid (0.1, 0.3, 0.05 are steps) and between.
        for k in 0..=100_000 {
            let x = k as f64 * 1e-5;
            for (l, (got, f)) in lanes.at(x).iter().zip(&f).enumerate() {
                assert_eq!(got.to_bits(), f.at(x).to_bits(), "lane {l}, x = {x}");
            }
        }
    }

    #[test]
    fn sin_cos_tracker_stays_exact_over_long_runs() {
        let run = || {
            let mut tr: SinCosTracker = SinCosTracker::new();
            let (mut th, mut worst, mut sum) = (0.3_f64, 0.0_f64, 0.0_f64);
            for k in 0..3_000_000u64 {
                // Engine speed sweeping 20..620 rad/s at h = 1e-5 s, both directions.
                let w = 320.0 + 300.0 * ((k as f64) * 1e-6).sin();
                th += if k % 1_000_000 < 900_000 { w } else { -w } * 1e-5;
                if th >= std::f64::consts::TAU {
                    th -= std::f64::consts::TAU;
                } else if th < 0.0 {
                    th += std::f64::consts::TAU;
                }
                let (s, c) = tr.sin_cos(th);
                let (s0, c0) = th.sin_cos();
                worst = worst.max((s - s0).abs()).max((c - c0).abs());
                sum += s + c;
            }
            (worst, sum)
        };
        let (worst, sum) = run();
        assert!(worst < 1e-14, "worst error {worst:e}");
        assert_eq!(sum.to_bits(), run().1.to_bits(), "deterministic");
        let mut tr: SinCosTracker = SinCosTracker::new();
        assert!(tr.sin_cos(f64::NAN).0.is_nan());
        assert_eq!(tr.sin_cos(1.0), 1.0_f64.sin_cos(), "NaN forces a resync");
    }

    /// Eight lane trackers, each what its tracker alone returns bit for bit,
    /// while their resyncs fall in different calls (each lane jumps a whole
    /// turn back at its own call, as a rebase does) and one lane sees a NaN.
    #[test]
    fn lane_trackers_are_each_tracker_alone_when_they_resync_apart() {
        const L: usize = 8;
        let mut alone = [SinCosTracker::<false>::new(); L];
        let mut lanes = SinCosLanes::<L>::new(alone);
        let mut theta: [f64; L] = std::array::from_fn(|l| 0.1 + 0.7 * l as f64);
        let mut fresh_calls_apart = false;
        for k in 0..400u32 {
            for (l, t) in theta.iter_mut().enumerate() {
                *t += 1.6e-3 * (1.0 + 0.1 * l as f64);
                if k == 5 + 7 * l as u32 {
                    *t -= std::f64::consts::TAU;
                }
            }
            let mut th = theta;
            if k == 150 {
                th[3] = f64::NAN;
            }
            let ages_before: Vec<u32> = (0..L).map(|l| lanes.lane(l).age).collect();
            let (s, c) = lanes.sin_cos(&th);
            let resynced = (0..L).filter(|&l| lanes.lane(l).age == 0).count();
            fresh_calls_apart |= resynced > 0 && resynced < L;
            for l in 0..L {
                let (s1, c1) = alone[l].sin_cos_with::<true>(th[l]);
                let what = format!("call {k}, lane {l}, age {}", ages_before[l]);
                assert_eq!(s[l].to_bits(), s1.to_bits(), "sin, {what}");
                assert_eq!(c[l].to_bits(), c1.to_bits(), "cos, {what}");
                let bits =
                    |t: SinCosTracker| (t.theta.to_bits(), t.sin.to_bits(), t.cos.to_bits(), t.age);
                assert_eq!(bits(lanes.lane(l)), bits(alone[l]), "tracker, {what}");
            }
        }
        assert!(fresh_calls_apart, "some call resynced some lanes only");
    }

    /// The wide tracker (a mesh angle's) at steps up to its limit, varying, both ways.
    #[test]
    fn the_wide_tracker_follows_sin_cos_at_large_steps() {
        let mut t = WideSinCosTracker::new();
        let mut worst: f64 = 0.0;
        let mut phi = 0.3;
        for k in 0..100_000 {
            phi += 0.25 * (0.37 * k as f64).sin();
            let (s, c) = t.sin_cos(phi);
            let (es, ec) = phi.sin_cos();
            worst = worst.max((s - es).abs()).max((c - ec).abs());
        }
        assert!(worst < 1e-14, "{worst:e}");
    }
}

/// The harmonics prepared for the real-time path: integer orders up to
/// [`EngineHarmonics::MAX_ORDER`] become a table of amplitudes by order, summed
/// with one `sin_cos` and the Chebyshev recurrence; any other order is
/// evaluated with its own `sin`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EngineHarmonics {
    /// Amplitude of each integer order `1..=max_order` (index 0 unused).
    by_order: [f64; Self::MAX_ORDER + 1],
    max_order: usize,
    /// Harmonics of non-integer or higher order.
    other: Vec<Harmonic>,
    /// Phase `2π·frac(order · turns)` of each of `other` for the whole engine
    /// turns the caller removed from the angle it passes (see
    /// [`EngineHarmonics::set_whole_turns`]); zero for an integer order.
    other_phase_rad: Vec<f64>,
}

impl EngineHarmonics {
    /// Highest integer order taken by the recurrence.
    pub const MAX_ORDER: usize = 24;

    /// Prepares a set of harmonics.
    pub fn new(harmonics: &[Harmonic]) -> Self {
        let mut by_order = [0.0; Self::MAX_ORDER + 1];
        let mut other = Vec::new();
        for h in harmonics {
            if h.order.fract() == 0.0 && h.order >= 1.0 && h.order <= Self::MAX_ORDER as f64 {
                by_order[h.order as usize] += h.amplitude;
            } else if h.amplitude != 0.0 {
                other.push(*h);
            }
        }
        // Up to the highest order that acts: a zero amplitude adds an exact
        // zero, so leaving it out changes no torque, and without any the
        // angle's sine and cosine are not needed at all.
        let max_order = (1..=Self::MAX_ORDER)
            .rev()
            .find(|&k| by_order[k] != 0.0)
            .unwrap_or(0);
        Self {
            by_order,
            max_order,
            other_phase_rad: vec![0.0; other.len()],
            other,
        }
    }

    /// The integer orders' amplitudes, indexed by order (`0..=max`, index 0
    /// unused), when every harmonic is one of them: what a batch of lanes
    /// evaluates side by side ([`EngineHarmonics::torque_lanes`]).
    pub fn integer_orders(&self) -> Option<&[f64]> {
        self.other
            .is_empty()
            .then(|| &self.by_order[..=self.max_order])
    }

    /// [`EngineHarmonics::torque_nm_tracked_with`]`::<true>` of `L` lanes
    /// at once, lane `l` with amplitudes `by_order[k][l]` of order `k` (from
    /// [`EngineHarmonics::integer_orders`], the same highest order in every
    /// lane) and its own tracker: the same operations in the same order, so
    /// the same torques bit for bit. For code compiled with FMA only.
    #[inline(always)]
    pub fn torque_lanes<const L: usize>(
        by_order: &[[f64; L]],
        trackers: &mut SinCosLanes<L>,
        mean_torque_nm: &[f64; L],
        theta_engine_rad: &[f64; L],
    ) -> [f64; L] {
        let max_order = by_order.len().saturating_sub(1);
        let mut factor = [1.0; L];
        if max_order > 0 {
            let (s1, c1) = trackers.sin_cos(theta_engine_rad);
            let mut two_c = [0.0; L];
            let mut prev = [0.0; L];
            let mut sk = s1;
            for l in 0..L {
                two_c[l] = 2.0 * c1[l];
                factor[l] = by_order[1][l].mul_add(s1[l], factor[l]);
            }
            for a in &by_order[2..] {
                for l in 0..L {
                    let next = two_c[l].mul_add(sk[l], -prev[l]);
                    prev[l] = sk[l];
                    sk[l] = next;
                    factor[l] = a[l].mul_add(sk[l], factor[l]);
                }
            }
        }
        let mut out = [0.0; L];
        for l in 0..L {
            out[l] = mean_torque_nm[l] * factor[l];
        }
        out
    }

    /// Tells the harmonics that the angles passed from now on lack `turns`
    /// whole engine turns (the solver's rebased angle).
    ///
    /// An integer order cannot see a whole turn, but a non-integer one can: a
    /// 0.5 order changes sign with every turn removed. Each such harmonic gets
    /// the phase `2π·frac(order · turns)` added back, computed from the integer
    /// turn count with the product's rounding error recovered by an FMA, so it
    /// is as exact after ten hours (10⁶ turns) as after ten seconds; adding the
    /// turns to the angle instead would lose ten digits of it.
    pub fn set_whole_turns(&mut self, turns: i64) {
        let t = turns as f64;
        for (phase, h) in self.other_phase_rad.iter_mut().zip(&self.other) {
            let x = h.order * t;
            // order · t = x + e exactly (e is the rounding error of the product).
            let e = h.order.mul_add(t, -x);
            let frac = ((x - x.floor()) + e).rem_euclid(1.0);
            *phase = std::f64::consts::TAU * frac;
        }
    }

    /// Engine torque `T_mean · (1 + Σ a_k sin(k θ))`, N·m; allocation-free.
    #[inline]
    pub fn torque_nm(&self, mean_torque_nm: f64, theta_engine_rad: f64) -> f64 {
        let sc = if self.max_order > 0 {
            theta_engine_rad.sin_cos()
        } else {
            (0.0, 1.0)
        };
        self.torque_from_sin_cos::<false>(mean_torque_nm, theta_engine_rad, sc)
    }

    /// As [`EngineHarmonics::torque_nm`], with `(sin θ, cos θ)` carried from the
    /// last call by `tracker` instead of a fresh `sin_cos` (the real-time path:
    /// the engine angle moves little from step to step).
    #[inline]
    pub fn torque_nm_tracked(
        &self,
        tracker: &mut SinCosTracker,
        mean_torque_nm: f64,
        theta_engine_rad: f64,
    ) -> f64 {
        self.torque_nm_tracked_with::<false>(tracker, mean_torque_nm, theta_engine_rad)
    }

    /// [`EngineHarmonics::torque_nm_tracked`] with every product and sum
    /// fused (`FMA`): for code compiled with the FMA feature only (the fused
    /// solver step), where it halves the chain of dependent operations;
    /// elsewhere `mul_add` would be a library call. Without `FMA`, the same.
    #[inline(always)]
    pub fn torque_nm_tracked_with<const FMA: bool>(
        &self,
        tracker: &mut SinCosTracker,
        mean_torque_nm: f64,
        theta_engine_rad: f64,
    ) -> f64 {
        let sc = if self.max_order > 0 {
            tracker.sin_cos_with::<FMA>(theta_engine_rad)
        } else {
            (0.0, 1.0)
        };
        self.torque_from_sin_cos::<FMA>(mean_torque_nm, theta_engine_rad, sc)
    }

    #[inline(always)]
    fn torque_from_sin_cos<const FMA: bool>(
        &self,
        mean_torque_nm: f64,
        theta_engine_rad: f64,
        sc: (f64, f64),
    ) -> f64 {
        let mut factor = 1.0;
        if self.max_order > 0 {
            let (s1, c1) = sc;
            // Chebyshev recurrence sin((k+1)θ) = 2 cos θ · sin kθ − sin((k−1)θ): two
            // operations per order instead of the four products of angle addition.
            // Its round-off grows like k² ε, about 1e-14 at the highest order taken.
            let two_c = 2.0 * c1;
            let (mut prev, mut sk) = (0.0, s1);
            factor = madd::<FMA>(self.by_order[1], s1, factor);
            for a in &self.by_order[2..=self.max_order] {
                (prev, sk) = (sk, madd::<FMA>(two_c, sk, -prev));
                factor = madd::<FMA>(*a, sk, factor);
            }
        }
        for (h, phase) in self.other.iter().zip(&self.other_phase_rad) {
            factor += h.amplitude * (h.order * theta_engine_rad + phase).sin();
        }
        mean_torque_nm * factor
    }
}

/// `a·b + c`: fused (one rounding) when `FMA`, for code compiled with the FMA
/// feature only (elsewhere `mul_add` is a library call); without, exactly
/// `a * b + c`.
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `k₀ + x (k₁ + x (k₂ + …))`, by Horner, each step a [`madd`]: without
/// `FMA` exactly the nested `k₀ + x * (…)` (addition commutes).
#[inline(always)]
fn horner<const FMA: bool, const N: usize>(x: f64, k: [f64; N]) -> f64 {
    let mut acc = k[N - 1];
    for &ki in k[..N - 1].iter().rev() {
        acc = madd::<FMA>(x, acc, ki);
    }
    acc
}

/// `(sin θ, cos θ)` carried along a slowly moving angle: each call rotates the
/// last pair by the small difference `δ` (its sine and cosine by their Taylor
/// series, exact to round-off for `|δ| ≤` [`SinCosTracker::MAX_DELTA_RAD`]),
/// which costs a fraction of a `sin_cos`. The rotations' round-off random-walks,
/// so a fresh `sin_cos` replaces the pair every [`SinCosTracker::RESYNC_CALLS`]
/// calls, and whenever the angle jumps (a start, a whole-turn rebase, a long
/// step). The result is a pure function of the calls since the last
/// [`SinCosTracker::reset`], so runs replay bit for bit.
///
/// `WIDE` takes larger steps with a longer series: a mesh angle moves ten
/// teeth's worth faster than the engine's (36 teeth at 6 000 rpm move it
/// 0.23 rad per 10 µs step), where the engine's 0.05 rad would evaluate
/// `sin_cos` afresh every step. The engine keeps the short series, so that
/// its runs stay what they were bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SinCosTracker<const WIDE: bool = false> {
    theta: f64,
    sin: f64,
    cos: f64,
    age: u32,
}

/// The tracker of a mesh angle ([`SinCosTracker`] with `WIDE`).
pub type WideSinCosTracker = SinCosTracker<true>;

impl<const WIDE: bool> Default for SinCosTracker<WIDE> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const WIDE: bool> SinCosTracker<WIDE> {
    /// Calls between fresh `sin_cos` evaluations.
    pub const RESYNC_CALLS: u32 = 32;
    /// Largest angle change taken by rotation, rad: 0.05, the first omitted
    /// Taylor term `δ⁹/9!` then below 6e-18; `WIDE`, 0.25 with the series to
    /// `δ¹¹`, the first omitted term below 3e-18.
    pub const MAX_DELTA_RAD: f64 = if WIDE { 0.25 } else { 0.05 };

    /// A tracker whose first call evaluates `sin_cos` afresh.
    pub const fn new() -> Self {
        Self {
            theta: f64::NAN,
            sin: f64::NAN,
            cos: f64::NAN,
            age: Self::RESYNC_CALLS,
        }
    }

    /// Forgets the carried pair: the next call evaluates `sin_cos` afresh.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// `(sin θ, cos θ)`, to within a few 1e-15.
    #[inline]
    pub fn sin_cos(&mut self, theta: f64) -> (f64, f64) {
        self.sin_cos_with::<false>(theta)
    }

    /// [`SinCosTracker::sin_cos`], fused when `FMA` (as
    /// [`EngineHarmonics::torque_nm_tracked_with`]).
    #[inline(always)]
    pub fn sin_cos_with<const FMA: bool>(&mut self, theta: f64) -> (f64, f64) {
        let d = theta - self.theta;
        // A NaN angle (or the fresh state) fails the comparison and resyncs.
        if self.age < Self::RESYNC_CALLS && d.abs() <= Self::MAX_DELTA_RAD {
            let d2 = d * d;
            // sin δ and cos δ − 1, by Horner in δ²; keeping cos δ − 1 small keeps the
            // rotation's update a small correction to the carried pair.
            let (sd, cm) = if WIDE {
                (
                    d * horner::<FMA, 6>(
                        d2,
                        [
                            1.0,
                            -1.0 / 6.0,
                            1.0 / 120.0,
                            -1.0 / 5040.0,
                            1.0 / 362_880.0,
                            -1.0 / 39_916_800.0,
                        ],
                    ),
                    d2 * horner::<FMA, 6>(
                        d2,
                        [
                            -0.5,
                            1.0 / 24.0,
                            -1.0 / 720.0,
                            1.0 / 40320.0,
                            -1.0 / 3_628_800.0,
                            1.0 / 479_001_600.0,
                        ],
                    ),
                )
            } else {
                (
                    d * horner::<FMA, 4>(d2, [1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0]),
                    d2 * horner::<FMA, 4>(d2, [-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0]),
                )
            };
            let (s, c) = (self.sin, self.cos);
            self.sin = s + madd::<FMA>(s, cm, c * sd);
            self.cos = c + madd::<FMA>(c, cm, -(s * sd));
            self.age += 1;
        } else {
            (self.sin, self.cos) = theta.sin_cos();
            self.age = 0;
        }
        self.theta = theta;
        (self.sin, self.cos)
    }
}

/// `L` engine-angle [`SinCosTracker`]s side by side (structure of arrays),
/// for scenarios stepped in SIMD lanes: a step's rotations are then one
/// vector pass when every tracker rotates, and each tracker does what it
/// would alone either way.
#[derive(Debug, Clone, Copy)]
pub struct SinCosLanes<const L: usize> {
    theta: [f64; L],
    sin: [f64; L],
    cos: [f64; L],
    age: [u32; L],
}

impl<const L: usize> SinCosLanes<L> {
    /// The trackers, lane `l` from `t[l]`.
    pub fn new(t: [SinCosTracker; L]) -> Self {
        Self {
            theta: std::array::from_fn(|l| t[l].theta),
            sin: std::array::from_fn(|l| t[l].sin),
            cos: std::array::from_fn(|l| t[l].cos),
            age: std::array::from_fn(|l| t[l].age),
        }
    }

    /// Lane `l`'s tracker.
    #[inline]
    pub fn lane(&self, l: usize) -> SinCosTracker {
        SinCosTracker {
            theta: self.theta[l],
            sin: self.sin[l],
            cos: self.cos[l],
            age: self.age[l],
        }
    }

    /// Sets lane `l`'s tracker.
    #[inline]
    pub fn set_lane(&mut self, l: usize, t: SinCosTracker) {
        self.theta[l] = t.theta;
        self.sin[l] = t.sin;
        self.cos[l] = t.cos;
        self.age[l] = t.age;
    }

    /// [`SinCosTracker::sin_cos_with`]`::<true>` in every lane: one pass of
    /// rotations side by side, then a fresh `sin_cos` in the lanes that
    /// cannot rotate (due a resync, or a jump); the same values as each
    /// tracker alone, as the fresh branch depends on the angle alone. For
    /// code compiled with FMA only.
    // Lane loops over several arrays side by side, which LLVM vectorises.
    // The trackers' resyncs fall in different steps once the lanes' rebases
    // have reset them at different turns: a lane resyncing must not send the
    // other lanes down a scalar path.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub fn sin_cos(&mut self, theta: &[f64; L]) -> ([f64; L], [f64; L]) {
        let mut d = [0.0; L];
        let mut fresh = [false; L];
        for l in 0..L {
            d[l] = theta[l] - self.theta[l];
            // `&`, not `&&`: the same truth, without a branch per lane (a NaN
            // step fails the comparison and resyncs).
            let rotates = (self.age[l] < SinCosTracker::<false>::RESYNC_CALLS)
                & (d[l].abs() <= SinCosTracker::<false>::MAX_DELTA_RAD);
            fresh[l] = !rotates;
        }
        // Every lane rotated (a lane about to be fresh rotates to no use).
        for l in 0..L {
            let d = d[l];
            let d2 = d * d;
            let sd = d * horner::<true, 4>(d2, [1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0]);
            let cm = d2 * horner::<true, 4>(d2, [-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0]);
            let (s, c) = (self.sin[l], self.cos[l]);
            self.sin[l] = s + madd::<true>(s, cm, c * sd);
            self.cos[l] = c + madd::<true>(c, cm, -(s * sd));
            self.age[l] = self.age[l].wrapping_add(1);
            self.theta[l] = theta[l];
        }
        if fresh.contains(&true) {
            for l in 0..L {
                if fresh[l] {
                    (self.sin[l], self.cos[l]) = theta[l].sin_cos();
                    self.age[l] = 0;
                }
            }
        }
        (self.sin, self.cos)
    }
}

/// One piece of a [`PiecewiseLinear`]: a constant `y0`, or the segment
/// from `(x0, y0)` rising `dy` over `dx`, evaluated by `at`'s formula.
#[derive(Debug, Clone, Copy)]
struct Piece {
    lo: f64,
    hi: f64,
    constant: bool,
    x0: f64,
    y0: f64,
    dy: f64,
    dx: f64,
}

/// `L` piecewise-linear functions evaluated at one abscissa that never
/// decreases from call to call, side by side (the mean-torque profiles of a
/// batch of lanes): each keeps the piece its last abscissa fell in, so that
/// a call is one interval test and [`PiecewiseLinear::at`]'s formula for all
/// of them, and only a function whose piece ended looks for the next. The
/// same values as `at`, bit for bit (the same operations on the same points).
#[derive(Debug, Clone)]
pub struct PiecewiseLinearLanes<'a, const L: usize> {
    f: [&'a PiecewiseLinear; L],
    lo: [f64; L],
    hi: [f64; L],
    constant: [bool; L],
    x0: [f64; L],
    y0: [f64; L],
    dy: [f64; L],
    dx: [f64; L],
    /// Every function in a constant piece (most of a tip-in scenario's
    /// steps): then a call is the interval test alone.
    all_constant: bool,
}

impl<'a, const L: usize> PiecewiseLinearLanes<'a, L> {
    /// The functions, their pieces not found yet.
    pub fn new(f: [&'a PiecewiseLinear; L]) -> Self {
        Self {
            f,
            // An empty interval, which no abscissa is in.
            lo: [f64::INFINITY; L],
            hi: [f64::NEG_INFINITY; L],
            constant: [true; L],
            x0: [0.0; L],
            y0: [0.0; L],
            dy: [0.0; L],
            dx: [1.0; L],
            all_constant: false,
        }
    }

    /// Every function's [`PiecewiseLinear::at`]`(x)`.
    // Lane loops over several arrays side by side, which LLVM vectorises.
    #[allow(clippy::needless_range_loop)]
    #[inline]
    pub fn at(&mut self, x: f64) -> [f64; L] {
        let mut inside = true;
        for l in 0..L {
            inside &= x > self.lo[l] && x < self.hi[l];
        }
        if !inside {
            self.find(x);
        }
        if self.all_constant {
            return self.y0;
        }
        let mut out = [0.0; L];
        for l in 0..L {
            let linear = self.y0[l] + self.dy[l] * (x - self.x0[l]) / self.dx[l];
            out[l] = if self.constant[l] { self.y0[l] } else { linear };
        }
        out
    }

    /// The pieces at `x` of the functions whose piece does not hold there.
    #[cold]
    #[inline(never)]
    fn find(&mut self, x: f64) {
        for l in 0..L {
            if x > self.lo[l] && x < self.hi[l] {
                continue;
            }
            let p = self.f[l].piece_at(x);
            self.lo[l] = p.lo;
            self.hi[l] = p.hi;
            self.constant[l] = p.constant;
            self.x0[l] = p.x0;
            self.y0[l] = p.y0;
            self.dy[l] = p.dy;
            self.dx[l] = p.dx;
        }
        self.all_constant = self.constant.iter().all(|&c| c);
    }
}

/// A piecewise-linear function of one variable, constant outside its points.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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

    /// [`PiecewiseLinear::at`] for abscissae that never decrease from call
    /// to call: `cursor` (start it at 0) keeps the segment found last, so
    /// the search is a step forward instead of a bisection. The same value
    /// as `at` for every `x`, whatever the cursor (it only restarts lower).
    #[inline]
    pub fn at_cursor(&self, x: f64, cursor: &mut usize) -> f64 {
        let p = &self.points;
        match p.len() {
            0 => 0.0,
            _ if x <= p[0].0 => p[0].1,
            n if x >= p[n - 1].0 => p[n - 1].1,
            n => {
                // `at`'s index: the first point beyond `x` (here in 1..n).
                let mut i = (*cursor).clamp(1, n - 1);
                if p[i - 1].0 > x {
                    i = p.partition_point(|q| q.0 <= x);
                }
                while p[i].0 <= x {
                    i += 1;
                }
                *cursor = i;
                let (x0, y0) = p[i - 1];
                let (x1, y1) = p[i];
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            }
        }
    }

    /// The piece of the function that holds at `x`: what [`PiecewiseLinear::at`]
    /// evaluates there, and the open interval around `x` where it evaluates
    /// the same piece.
    fn piece_at(&self, x: f64) -> Piece {
        let p = &self.points;
        let constant = |y: f64, lo: f64, hi: f64| Piece {
            lo,
            hi,
            constant: true,
            x0: 0.0,
            y0: y,
            dy: 0.0,
            dx: 1.0,
        };
        match p.len() {
            0 => constant(0.0, f64::NEG_INFINITY, f64::INFINITY),
            _ if x <= p[0].0 => constant(p[0].1, f64::NEG_INFINITY, p[0].0),
            n if x >= p[n - 1].0 => constant(p[n - 1].1, p[n - 1].0, f64::INFINITY),
            _ => {
                let i = p.partition_point(|q| q.0 <= x);
                let (x0, y0) = p[i - 1];
                let (x1, y1) = p[i];
                Piece {
                    lo: x0,
                    hi: x1,
                    constant: false,
                    x0,
                    y0,
                    dy: y1 - y0,
                    dx: x1 - x0,
                }
            }
        }
    }

    /// Slope at `x` (the right-hand one at a point; 0 outside); allocation-free.
    pub fn slope_at(&self, x: f64) -> f64 {
        let p = &self.points;
        match p.len() {
            0 | 1 => 0.0,
            _ if x < p[0].0 => 0.0,
            n if x >= p[n - 1].0 => 0.0,
            _ => {
                let i = p.partition_point(|q| q.0 <= x);
                let (x0, y0) = p[i - 1];
                let (x1, y1) = p[i];
                (y1 - y0) / (x1 - x0)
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
}
