//! The fused trapezoidal step of `L` scenarios at once, one scenario per
//! SIMD lane (structure of arrays), for batches of offline runs.
//!
//! [`Stepper::step`] with the fused passes vectorises one scenario over its
//! modes; what it cannot vectorise is the glue between them (the forcing's
//! scalars, the meshes' defects, the active-set iteration, the
//! classification), a few hundred dependent scalar operations per step. Here
//! every such scalar is an `[f64; L]`, one value per scenario, so the glue of
//! `L` scenarios costs what one scenario's did, and the passes over the modes
//! keep every vector full whatever the model's mode count.
//!
//! **Each lane is the single step, bit for bit.** Every operation a lane
//! performs is the one [`Stepper::step`] performs for that scenario with
//! the fused passes (`fused.rs`), in the same order and with the same
//! fusing: the mode passes keep the fused step's four partial sums (one per
//! mode index modulo four) and add them as its lane sum does; the glue is the
//! fused step's, lane by lane. A batch's events, re-entries, switches and
//! counts are therefore those of running each scenario alone
//! (`tests/batch_runs.rs`). What differs from lane to lane is data: every
//! coefficient, flank, Woodbury matrix and forcing is per lane, so scenarios
//! of different models (lash, stiffness, damping, rate) share a batch as
//! long as they share a structure ([`LaneStepper::new`]).
//!
//! What stays per lane and scalar: the trackers' fresh `sin_cos` (every
//! [`SinCosTracker::RESYNC_CALLS`](crate::plant::model::forcing::SinCosTracker::RESYNC_CALLS)
//! steps, or when one cannot rotate), the harmonics of a batch with
//! non-integer orders or engine drag, the Woodbury gather of a lane whose
//! contact guess changed, the impact timing of a contact change, the rare
//! rebase, and the exhaustive fallback, each through the lane's own
//! [`Stepper`] or its tables.

#![allow(clippy::needless_range_loop)]

use crate::plant::model::forcing::{EngineHarmonics, SinCosLanes};

use super::contact::{free_flight_crossing, hermite_crossing};
use super::fused::RESYNC_STEPS;
use super::{
    Contact, RawImpact, Scheme, SolverCounts, Stepper, LANES as BLOCK, MAX_MESHES, ROW_ENGINE,
    ROW_ROAD, TWO_PI,
};

type Lv<const L: usize> = [f64; L];

#[inline(always)]
fn splat<const L: usize>(x: f64) -> Lv<L> {
    [x; L]
}

#[inline(always)]
fn fma<const L: usize>(a: &Lv<L>, b: &Lv<L>, c: &Lv<L>) -> Lv<L> {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = a[l].mul_add(b[l], c[l]);
    }
    o
}

#[inline(always)]
fn mul<const L: usize>(a: &Lv<L>, b: &Lv<L>) -> Lv<L> {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = a[l] * b[l];
    }
    o
}

#[inline(always)]
fn add<const L: usize>(a: &Lv<L>, b: &Lv<L>) -> Lv<L> {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = a[l] + b[l];
    }
    o
}

#[inline(always)]
fn sub<const L: usize>(a: &Lv<L>, b: &Lv<L>) -> Lv<L> {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = a[l] - b[l];
    }
    o
}

/// The fused step's lane sum `(a₀ + a₁) + (a₂ + a₃)` of four partial sums.
#[inline(always)]
fn hsum<const L: usize>(a: &[Lv<L>; 4]) -> Lv<L> {
    add(&add(&a[0], &a[1]), &add(&a[2], &a[3]))
}

/// `−a` in every lane (a sign flip, as the scalar `-`).
#[inline(always)]
fn neg<const L: usize>(a: &Lv<L>) -> Lv<L> {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = -a[l];
    }
    o
}

// Three compares lane by lane, which LLVM leaves scalar (a compare, a
// conversion and a branch or two per lane) when written as lane loops; on
// x86-64 as AVX2 compares and masks, the same truth and so the same values.

/// `f64::from(u8::from(a == 0.0))` in every lane: 1 where `a` is ±0, else +0.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn zero_flag<const L: usize>(a: &Lv<L>) -> Lv<L> {
    std::array::from_fn(|l| f64::from(u8::from(a[l] == 0.0)))
}

/// `f` of lanes `c..c + 4` of `a` into lanes `c..c + 4`, for every `c`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn map4<const L: usize>(
    a: &Lv<L>,
    f: impl Fn(std::arch::x86_64::__m256d) -> std::arch::x86_64::__m256d,
) -> Lv<L> {
    let mut o = [0.0; L];
    for c in (0..L).step_by(4) {
        st4(&mut o, c, f(ld4(a, c)));
    }
    o
}

/// `f64::from(u8::from(a == 0.0))` in every lane: 1 where `a` is ±0, else +0.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn zero_flag<const L: usize>(a: &Lv<L>) -> Lv<L> {
    use std::arch::x86_64::*;
    // SAFETY: only reached from `step_avx2` (AVX2 checked in `new`) and
    // from the tests once they found AVX2.
    map4(a, |x| unsafe {
        let z = _mm256_cmp_pd::<_CMP_EQ_OQ>(x, _mm256_setzero_pd());
        _mm256_and_pd(z, _mm256_set1_pd(1.0))
    })
}

/// `(a > 0) − (a < 0)` in every lane as `f64`s: ±1, or +0 for ±0 and NaN
/// (the road load's `signum0`).
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn signum0<const L: usize>(a: &Lv<L>) -> Lv<L> {
    std::array::from_fn(|l| f64::from(u8::from(a[l] > 0.0)) - f64::from(u8::from(a[l] < 0.0)))
}

/// `(a > 0) − (a < 0)` in every lane as `f64`s: ±1, or +0 for ±0 and NaN
/// (the road load's `signum0`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn signum0<const L: usize>(a: &Lv<L>) -> Lv<L> {
    use std::arch::x86_64::*;
    // SAFETY: as in `zero_flag`.
    map4(a, |x| unsafe {
        let (zero, one) = (_mm256_setzero_pd(), _mm256_set1_pd(1.0));
        let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(x, zero), one);
        let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, zero), one);
        _mm256_sub_pd(up, down)
    })
}

/// The lanes (bit `l`) where `lo <= a < hi` fails (as `!(lo..hi).contains`,
/// so a NaN fails).
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn outside<const L: usize>(a: &Lv<L>, lo: f64, hi: f64) -> u32 {
    (0..L)
        .filter(|&l| !(lo..hi).contains(&a[l]))
        .fold(0, |acc, l| acc | (1 << l))
}

/// The lanes (bit `l`) where `lo <= a < hi` fails (as `!(lo..hi).contains`,
/// so a NaN fails).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn outside<const L: usize>(a: &Lv<L>, lo: f64, hi: f64) -> u32 {
    use std::arch::x86_64::*;
    let mut out = 0;
    for c in (0..L).step_by(4) {
        // SAFETY: as in `zero_flag`.
        let inside = unsafe {
            let x = ld4(a, c);
            let ok = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(x, _mm256_set1_pd(lo)),
                _mm256_cmp_pd::<_CMP_LT_OQ>(x, _mm256_set1_pd(hi)),
            );
            _mm256_movemask_pd(ok) as u32
        };
        out |= (!inside & 0xf) << c;
    }
    out
}

/// A contact state as a number: −1 coast, 0 free, 1 drive.
#[inline(always)]
fn code(c: Contact) -> f64 {
    c.sign()
}

#[inline(always)]
fn contact(code: f64) -> Contact {
    if code > 0.0 {
        Contact::Drive
    } else if code < 0.0 {
        Contact::Coast
    } else {
        Contact::Free
    }
}

/// One mode's coefficients, per lane (see `fused.rs` for what each is).
#[derive(Debug, Clone, Copy)]
struct ModeK<const L: usize> {
    cw: Lv<L>,
    cq: Lv<L>,
    pe_d: Lv<L>,
    pr_d: Lv<L>,
    pe: Lv<L>,
    pr: Lv<L>,
    gd: [Lv<L>; MAX_MESHES],
    g: [Lv<L>; MAX_MESHES],
    cwg: [Lv<L>; MAX_MESHES],
    cqg: [Lv<L>; MAX_MESHES],
}

/// One mesh's flank data, per lane.
#[derive(Debug, Clone, Copy)]
struct MeshK<const L: usize> {
    k: Lv<L>,
    lo: Lv<L>,
    hi: Lv<L>,
    r_drive: Lv<L>,
    r_coast: Lv<L>,
    c: Lv<L>,
}

impl<const L: usize> MeshK<L> {
    /// [`super::RowK::classify`] as a code.
    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    fn classify(&self, x: &Lv<L>) -> Lv<L> {
        let mut o = [0.0; L];
        for l in 0..L {
            let up = f64::from(u8::from(x[l] >= self.hi[l]));
            let down = f64::from(u8::from(x[l] <= self.lo[l] && x[l] < self.hi[l]));
            o[l] = up - down;
        }
        o
    }

    /// [`super::RowK::r`] of a mesh.
    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    fn r(&self, s: &Lv<L>, x_hat: &Lv<L>) -> Lv<L> {
        let mut o = [0.0; L];
        for l in 0..L {
            let flank = if s[l] > 0.0 {
                self.r_drive[l]
            } else {
                self.r_coast[l]
            };
            let free = self.k[l] * x_hat[l];
            o[l] = if s[l] == 0.0 { free } else { flank };
        }
        o
    }

    /// The start defect of a mesh in contact state `s0` at `x0`, `v0`:
    /// `−r`, plus `c v₀` where the mesh is damped and in contact.
    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    fn defect(&self, s0: &Lv<L>, x0: &Lv<L>, v0: &Lv<L>) -> Lv<L> {
        let r = self.r(s0, x0);
        std::array::from_fn(|l| {
            let d = -r[l];
            if self.c[l] > 0.0 && s0[l] != 0.0 {
                d + self.c[l] * v0[l]
            } else {
                d
            }
        })
    }

    // The same three on x86-64, four lanes per AVX2 register: LLVM turned
    // the lane loops above into scalar compares and branches. The same
    // operations on the same values, so the same bits (compares select, and
    // `up − down` of 0 and 1 is the loops' ±1 or +0).

    /// [`super::RowK::classify`] as a code.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn classify(&self, x: &Lv<L>) -> Lv<L> {
        use std::arch::x86_64::*;
        let mut o = [0.0; L];
        for c in (0..L).step_by(4) {
            let (xv, hi, lo) = (ld4(x, c), ld4(&self.hi, c), ld4(&self.lo, c));
            // SAFETY: only reached from `step_avx2` (AVX2 checked in `new`).
            let v = unsafe {
                let one = _mm256_set1_pd(1.0);
                let up = _mm256_cmp_pd::<_CMP_GE_OQ>(xv, hi);
                let down = _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_LE_OQ>(xv, lo),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(xv, hi),
                );
                _mm256_sub_pd(_mm256_and_pd(up, one), _mm256_and_pd(down, one))
            };
            st4(&mut o, c, v);
        }
        o
    }

    /// [`super::RowK::r`] of a mesh.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn r(&self, s: &Lv<L>, x_hat: &Lv<L>) -> Lv<L> {
        let mut o = [0.0; L];
        for c in (0..L).step_by(4) {
            st4(&mut o, c, self.r4(c, ld4(s, c), ld4(x_hat, c)));
        }
        o
    }

    /// [`MeshK::r`] of lanes `c..c + 4`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn r4(
        &self,
        c: usize,
        s: std::arch::x86_64::__m256d,
        x_hat: std::arch::x86_64::__m256d,
    ) -> std::arch::x86_64::__m256d {
        use std::arch::x86_64::*;
        let (k, rd, rc) = (
            ld4(&self.k, c),
            ld4(&self.r_drive, c),
            ld4(&self.r_coast, c),
        );
        // SAFETY: as in `classify`.
        unsafe {
            let zero = _mm256_setzero_pd();
            let flank = _mm256_blendv_pd(rc, rd, _mm256_cmp_pd::<_CMP_GT_OQ>(s, zero));
            let free = _mm256_mul_pd(k, x_hat);
            _mm256_blendv_pd(flank, free, _mm256_cmp_pd::<_CMP_EQ_OQ>(s, zero))
        }
    }

    /// The start defect of a mesh in contact state `s0` at `x0`, `v0`:
    /// `−r`, plus `c v₀` where the mesh is damped and in contact.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn defect(&self, s0: &Lv<L>, x0: &Lv<L>, v0: &Lv<L>) -> Lv<L> {
        use std::arch::x86_64::*;
        let mut o = [0.0; L];
        for c in (0..L).step_by(4) {
            let (s, v, damp) = (ld4(s0, c), ld4(v0, c), ld4(&self.c, c));
            let r = self.r4(c, s, ld4(x0, c));
            // SAFETY: as in `classify`.
            let d = unsafe {
                let zero = _mm256_setzero_pd();
                let d = _mm256_xor_pd(r, _mm256_set1_pd(-0.0));
                let damped = _mm256_add_pd(d, _mm256_mul_pd(damp, v));
                let on = _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_GT_OQ>(damp, zero),
                    _mm256_cmp_pd::<_CMP_NEQ_UQ>(s, zero),
                );
                _mm256_blendv_pd(d, damped, on)
            };
            st4(&mut o, c, d);
        }
        o
    }
}

/// The lanes (bit `l`) in which some of `a` and the first `M` of `b` differ
/// (`!=`, so a NaN differs from everything).
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn differing_lanes<const L: usize, const M: usize, const N: usize>(
    a: &[Lv<L>; M],
    b: &[Lv<L>; N],
) -> u32 {
    let mut out = 0;
    for l in 0..L {
        if (0..M).any(|i| a[i][l] != b[i][l]) {
            out |= 1 << l;
        }
    }
    out
}

/// The lanes (bit `l`) in which some of `a` and the first `M` of `b` differ
/// (`!=`, so a NaN differs from everything).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn differing_lanes<const L: usize, const M: usize, const N: usize>(
    a: &[Lv<L>; M],
    b: &[Lv<L>; N],
) -> u32 {
    const { assert!(M <= N) };
    use std::arch::x86_64::*;
    let mut out = 0;
    for c in (0..L).step_by(4) {
        // SAFETY: only reached from `step_avx2` (AVX2 checked in `new`)
        // and from the tests once they found AVX2.
        let bits = unsafe {
            let mut ne = _mm256_setzero_pd();
            for i in 0..M {
                ne = _mm256_or_pd(
                    ne,
                    _mm256_cmp_pd::<_CMP_NEQ_UQ>(ld4(&a[i], c), ld4(&b[i], c)),
                );
            }
            _mm256_movemask_pd(ne) as u32
        };
        out |= bits << c;
    }
    out
}

/// [`super::dot`] in every lane: four partial sums over whole chunks of
/// four, the remainder summed on its own from −0 (as `Iterator::sum`), then
/// `(a₀ + a₁) + (a₂ + a₃) + tail`; products and sums not fused. Whole chunks
/// at a time, so that the four partial sums stay in registers.
#[inline(always)]
fn lane_dot<const L: usize>(row: &[Lv<L>], v: &[Lv<L>]) -> Lv<L> {
    let (rc, vc) = (row.as_chunks::<4>(), v[..row.len()].as_chunks::<4>());
    let mut acc = [[0.0; L]; 4];
    for (r4, v4) in rc.0.iter().zip(vc.0) {
        for p in 0..4 {
            acc[p] = add(&acc[p], &mul(&r4[p], &v4[p]));
        }
    }
    let mut tail = [-0.0; L];
    for (r, v) in rc.1.iter().zip(vc.1) {
        tail = add(&tail, &mul(r, v));
    }
    add(&hsum(&acc), &tail)
}

/// Lanes `c..c + 4` of `a` (`L` is a multiple of four, checked in `new`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn ld4<const L: usize>(a: &Lv<L>, c: usize) -> std::arch::x86_64::__m256d {
    let a = &a[c..c + 4];
    // SAFETY: four readable f64 (unaligned loads are allowed); only reached
    // from `step_avx2` and the tests that found AVX2.
    unsafe { std::arch::x86_64::_mm256_loadu_pd(a.as_ptr()) }
}

/// Writes lanes `c..c + 4` of `a`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn st4<const L: usize>(a: &mut Lv<L>, c: usize, v: std::arch::x86_64::__m256d) {
    let a = &mut a[c..c + 4];
    // SAFETY: as in `ld4`, for four writable f64.
    unsafe { std::arch::x86_64::_mm256_storeu_pd(a.as_mut_ptr(), v) }
}

/// Why a set of steppers cannot step as lanes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LaneError {
    /// A stepper does not run the fused step (another scheme, the scalar
    /// kernel, a CPU without AVX2 and FMA).
    #[error("lane {0} does not run the fused trapezoidal step")]
    NotFused(usize),
    /// A stepper has what the lanes do not model: clutches, a converter,
    /// transmission errors or braking.
    #[error("lane {0} has clutches, a converter, transmission errors or braking")]
    Unsupported(usize),
    /// The steppers differ in structure, step or start.
    #[error("lane {0} differs from lane 0 in its structure, step or start")]
    Mismatch(usize),
    /// Not exactly `L` steppers.
    #[error("{got} steppers for {lanes} lanes")]
    Count {
        /// Steppers given.
        got: usize,
        /// Lanes.
        lanes: usize,
    },
}

/// What one lane did in a step: its impacts, and whether anything switched.
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneStep {
    /// Contact re-entries, at most one per mesh.
    pub impacts: [Option<RawImpact>; MAX_MESHES],
    /// Whether any impact is in `impacts`.
    pub any: bool,
}

/// `L` trapezoidal steppers stepped together (see the module docs).
#[derive(Debug, Clone)]
pub struct LaneStepper<const L: usize> {
    /// Each lane's stepper: its static data (rows, Woodbury tables,
    /// harmonics, loads) and its sine/cosine tracker. Its own state is
    /// stale while the lanes run.
    st: Vec<Stepper>,
    n: usize,
    m: usize,
    h: f64,
    hh: f64,
    beta: f64,
    max_iterations: u32,
    modes: Vec<ModeK<L>>,
    meshes: [MeshK<L>; MAX_MESHES],
    he: [Lv<L>; MAX_MESHES],
    hr: [Lv<L>; MAX_MESHES],
    hh_h: [[Lv<L>; MAX_MESHES]; MAX_MESHES],
    hm: [[Lv<L>; MAX_MESHES]; MAX_MESHES],
    /// Each lane's Woodbury matrix for the contact guess in `wb_guess` (NaN
    /// until the first gather), see [`LaneStepper::end_state`].
    wb: [[Lv<L>; MAX_MESHES]; MAX_MESHES],
    wb_guess: [Lv<L>; MAX_MESHES],
    /// Modal state, per mode.
    q: Vec<Lv<L>>,
    w: Vec<Lv<L>>,
    /// Projections: meshes, engine angle and speed, road speed.
    pq: [Lv<L>; MAX_MESHES],
    pw: [Lv<L>; MAX_MESHES],
    qe: Lv<L>,
    we: Lv<L>,
    wr: Lv<L>,
    zd: [Lv<L>; MAX_MESHES],
    zd_valid: bool,
    since_set: u64,
    /// `0` where the last step left every value finite, per lane (from the
    /// engine's angle and speed, as [`Stepper::is_finite`]).
    finite: Lv<L>,
    contact: [Lv<L>; MAX_MESHES],
    left_flank: [[Contact; MAX_MESHES]; L],
    v_rel_prev: [Lv<L>; MAX_MESHES],
    prev_free: [Lv<L>; MAX_MESHES],
    step_index: u64,
    turns: [i64; L],
    mean_torque_nm: Lv<L>,
    engine_torque_end_nm: Lv<L>,
    counts: [SolverCounts; L],
    /// ψ, row by row (coordinate `i`, mode `j` at `i·n + j`), and the
    /// rigid-body shape, per coordinate ([`LaneStepper::states`]).
    psi: Vec<Lv<L>>,
    rigid: Vec<Lv<L>>,
    /// ψ's rows of the watched coordinates, per mode ([`LaneStepper::watch`]).
    watched: [Vec<Lv<L>>; 2],
    /// Each lane's sine/cosine tracker of the engine angle.
    trackers: SinCosLanes<L>,
    /// The harmonics' amplitudes by order, per lane, when every lane has
    /// integer orders alone, up to the same highest, and no engine drag
    /// (then the lanes evaluate them side by side); else each lane its own.
    by_order: Option<Vec<Lv<L>>>,
    /// The road load's `c₀`, `c_a` and grade torque, per lane.
    road_c0: Lv<L>,
    road_ca: Lv<L>,
    road_grade: Lv<L>,
    /// Active-set iterations every lane took (the first of each step);
    /// `counts` holds each lane's further ones.
    common_iterations: u64,
    /// Steps every lane took since `new` (`counts` holds those before).
    steps_taken: u64,
}

impl<const L: usize> LaneStepper<L> {
    /// Takes `L` steppers just set ([`Stepper::set_state`]) at the same
    /// step, with the same structure (modes, meshes, step, iterations),
    /// each running the fused step of a model without clutches, converter,
    /// transmission errors or braking.
    pub fn new(steppers: Vec<Stepper>) -> Result<Self, LaneError> {
        const {
            assert!(
                L.is_multiple_of(4) && L <= 32,
                "whole AVX2 registers, a u32 of lanes"
            )
        };
        if steppers.len() != L {
            return Err(LaneError::Count {
                got: steppers.len(),
                lanes: L,
            });
        }
        let s0 = &steppers[0];
        for (l, s) in steppers.iter().enumerate() {
            if s.fused.is_none() || s.settings.scheme != Scheme::Trapezoidal {
                return Err(LaneError::NotFused(l));
            }
            if s.rows.len() != s.n_meshes
                || s.converter.is_some()
                || !s.mesh_errors.is_empty()
                || s.braking
            {
                return Err(LaneError::Unsupported(l));
            }
            if s.n != s0.n
                || s.n_meshes != s0.n_meshes
                || s.settings.step_s != s0.settings.step_s
                || s.settings.max_active_set_iterations != s0.settings.max_active_set_iterations
                || s.step_index != s0.step_index
                || s.since_set != 0
            {
                return Err(LaneError::Mismatch(l));
            }
        }
        let (n, m) = (s0.n, s0.n_meshes);
        let lane =
            |f: &dyn Fn(&Stepper) -> f64| -> Lv<L> { std::array::from_fn(|l| f(&steppers[l])) };
        let fk = |s: &Stepper, j: usize| s.fused.as_ref().map(|f| f.k[j / 4]).expect("checked");
        let modes = (0..n)
            .map(|j| {
                let r = j % 4;
                let per =
                    |f: &dyn Fn(&super::fused::Coef) -> f64| -> Lv<L> { lane(&|s| f(&fk(s, j))) };
                ModeK {
                    cw: per(&|k| k.cw[r]),
                    cq: per(&|k| k.cq[r]),
                    pe_d: per(&|k| k.pe_d[r]),
                    pr_d: per(&|k| k.pr_d[r]),
                    pe: per(&|k| k.pe[r]),
                    pr: per(&|k| k.pr[r]),
                    gd: std::array::from_fn(|i| per(&|k| k.gd[i][r])),
                    g: std::array::from_fn(|i| per(&|k| k.g[i][r])),
                    cwg: std::array::from_fn(|i| per(&|k| k.cwg[i][r])),
                    cqg: std::array::from_fn(|i| per(&|k| k.cqg[i][r])),
                }
            })
            .collect();
        let f = |s: &Stepper| s.fused.clone().expect("checked");
        let row = |i: usize, g: &dyn Fn(&super::RowK) -> f64| -> Lv<L> {
            lane(&|s| if i < m { g(&s.rows[i]) } else { 0.0 })
        };
        let meshes = std::array::from_fn(|i| MeshK {
            k: row(i, &|r| r.k),
            lo: row(i, &|r| r.lo),
            hi: row(i, &|r| r.hi),
            r_drive: row(i, &|r| r.r_drive),
            r_coast: row(i, &|r| r.r_coast),
            c: row(i, &|r| r.c),
        });
        let state = |v: &dyn Fn(&Stepper) -> &[super::Block]| -> Vec<Lv<L>> {
            (0..n)
                .map(|j| lane(&|s| v(s)[j / BLOCK][j % BLOCK]))
                .collect()
        };
        let q = state(&|s| &s.q);
        let w = state(&|s| &s.w);
        let pj = |i: usize, p: &dyn Fn(&Stepper) -> &[f64; super::PROJ]| lane(&|s| p(s)[i]);
        let out = Self {
            n,
            m,
            h: s0.settings.step_s,
            hh: 0.5 * s0.settings.step_s,
            beta: s0.variants[0].beta,
            max_iterations: s0.settings.max_active_set_iterations.max(1),
            modes,
            meshes,
            he: std::array::from_fn(|i| lane(&|s| f(s).he[i])),
            hr: std::array::from_fn(|i| lane(&|s| f(s).hr[i])),
            hh_h: std::array::from_fn(|a| std::array::from_fn(|b| lane(&|s| f(s).hh_h[a][b]))),
            hm: std::array::from_fn(|a| std::array::from_fn(|b| lane(&|s| s.variants[0].h[a][b]))),
            q,
            w,
            wb: [[[0.0; L]; MAX_MESHES]; MAX_MESHES],
            wb_guess: [[f64::NAN; L]; MAX_MESHES],
            pq: std::array::from_fn(|i| pj(i, &|s| &s.pq)),
            pw: std::array::from_fn(|i| pj(i, &|s| &s.pw)),
            qe: pj(ROW_ENGINE, &|s| &s.pq),
            we: pj(ROW_ENGINE, &|s| &s.pw),
            wr: pj(ROW_ROAD, &|s| &s.pw),
            zd: [[0.0; L]; MAX_MESHES],
            zd_valid: false,
            since_set: 0,
            finite: [0.0; L],
            contact: std::array::from_fn(|i| lane(&|s| code(s.contact[i]))),
            left_flank: std::array::from_fn(|l| std::array::from_fn(|i| steppers[l].left_flank[i])),
            v_rel_prev: std::array::from_fn(|i| lane(&|s| s.v_rel_prev[i])),
            prev_free: std::array::from_fn(|i| {
                lane(&|s| f64::from(u8::from(s.prev_started_free[i])))
            }),
            step_index: s0.step_index,
            turns: std::array::from_fn(|l| steppers[l].turns),
            mean_torque_nm: lane(&|s| s.mean_torque_nm),
            engine_torque_end_nm: lane(&|s| s.engine_torque_end_nm),
            counts: std::array::from_fn(|l| steppers[l].counts),
            psi: (0..n * n)
                .map(|ij| lane(&|s| s.psi_row(ij / n)[ij % n]))
                .collect(),
            rigid: (0..n).map(|i| lane(&|s| s.rigid_shape[i])).collect(),
            watched: [Vec::new(), Vec::new()],
            trackers: SinCosLanes::new(std::array::from_fn(|l| steppers[l].engine_angle)),
            by_order: {
                let orders: Vec<Option<&[f64]>> = steppers
                    .iter()
                    .map(|s| {
                        s.harmonics
                            .integer_orders()
                            .filter(|_| s.loads.engine_drag.is_none())
                    })
                    .collect();
                match orders[0] {
                    Some(o0)
                        if orders
                            .iter()
                            .all(|o| o.is_some_and(|o| o.len() == o0.len())) =>
                    {
                        Some(
                            (0..o0.len())
                                .map(|k| std::array::from_fn(|l| orders[l].expect("checked")[k]))
                                .collect(),
                        )
                    }
                    _ => None,
                }
            },
            road_c0: lane(&|s| s.road.against_motion_nm),
            road_ca: lane(&|s| s.road.aero_nm_per_rad2_s2),
            road_grade: lane(&|s| s.road.grade_nm),
            common_iterations: 0,
            steps_taken: 0,
            st: steppers,
        };
        Ok(out)
    }

    /// Advances every lane one step, lane `l` with the mean engine torque
    /// `mean[l]` at the end of the step; writes each lane's impacts. Returns
    /// whether some lane has something for its run: an impact, or a value
    /// no longer finite ([`LaneStepper::is_finite`]); most steps, none has.
    pub fn step(&mut self, mean: &Lv<L>, out: &mut [LaneStep; L]) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: every lane's stepper runs the fused step, built only
            // where `fused_step_available` found AVX2 and FMA (checked in `new`).
            unsafe { self.step_avx2(mean, out) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        unreachable!("the fused step runs on x86-64 only ({mean:?}, {out:?})");
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn step_avx2(&mut self, mean: &Lv<L>, out: &mut [LaneStep; L]) -> bool {
        match self.m {
            0 => self.step_m::<0>(mean, out),
            1 => self.step_m::<1>(mean, out),
            2 => self.step_m::<2>(mean, out),
            3 => self.step_m::<3>(mean, out),
            _ => self.step_m::<MAX_MESHES>(mean, out),
        }
    }

    /// `ĝ_rᵀ (c_w ω + c_q q)` per lane, as [`super::fused::Fused::z_dots`].
    #[inline(always)]
    fn z_dots<const M: usize>(&mut self) {
        for r in 0..M {
            let mut acc = [[0.0; L]; 4];
            for (j, k) in self.modes.iter().enumerate() {
                let a = &mut acc[j % 4];
                *a = fma(&k.cqg[r], &self.q[j], a);
                *a = fma(&k.cwg[r], &self.w[j], a);
            }
            self.zd[r] = hsum(&acc);
        }
        self.zd_valid = true;
    }

    #[inline(always)]
    fn step_m<const M: usize>(&mut self, mean: &Lv<L>, out: &mut [LaneStep; L]) -> bool {
        let (h, hh, beta) = (self.h, self.hh, self.beta);
        // The meshes' start projections (only the model's `M`).
        let x0: [Lv<L>; M] = std::array::from_fn(|i| self.pq[i]);
        let v0: [Lv<L>; M] = std::array::from_fn(|i| self.pw[i]);
        // Per lane: the road load, and the engine torque at the end with its
        // harmonics at the predicted angle (the tracker's branches are per lane).
        // `RoadTorque::at`, `−signum0(ω) (c₀ + c_a ω ω) − T_grade`.
        let w = self.wr;
        let road_t = sub(
            &mul(
                &neg(&signum0(&w)),
                &add(&self.road_c0, &mul(&mul(&self.road_ca, &w), &w)),
            ),
            &self.road_grade,
        );
        let mut theta_p = [0.0; L];
        for l in 0..L {
            theta_p[l] = self.qe[l] + h * self.we[l];
        }
        let te_end = match &self.by_order {
            Some(by_order) => {
                let t = EngineHarmonics::torque_lanes(by_order, &mut self.trackers, mean, &theta_p);
                // No drag: the single step adds its `0.0`.
                add(&t, &[0.0; L])
            }
            None => std::array::from_fn(|l| {
                let s = &self.st[l];
                let mut tracker = self.trackers.lane(l);
                let t =
                    s.harmonics
                        .torque_nm_tracked_with::<true>(&mut tracker, mean[l], theta_p[l])
                        + s.loads.engine_drag_nm(self.we[l]);
                self.trackers.set_lane(l, tracker);
                t
            }),
        };
        let mut x_hat = [[0.0; L]; M];
        let mut defect = [[0.0; L]; M];
        for im in 0..M {
            let mk = &self.meshes[im];
            x_hat[im] = add(&x0[im], &mul(&splat(0.5 * h), &v0[im]));
            let s0 = mk.classify(&x0[im]);
            defect[im] = mk.defect(&s0, &x0[im], &v0[im]);
        }
        let te0 = self.engine_torque_end_nm;
        let s_e = add(&mul(&splat(hh), &te0), &mul(&splat(beta), &te_end));
        let s_r = mul(&splat(hh + beta), &road_t);
        if !self.zd_valid {
            self.z_dots::<M>();
        }
        let mut z = [[0.0; L]; M];
        for r in 0..M {
            let mut zr = add(&self.zd[r], &mul(&s_r, &self.hr[r]));
            for k in 0..M {
                zr = sub(&zr, &mul(&self.hh_h[r][k], &defect[k]));
            }
            z[r] = add(&zr, &mul(&s_e, &self.he[r]));
        }

        // Active-set iteration, every lane until its guess reproduces itself.
        let mut guess = [[0.0; L]; M];
        for im in 0..M {
            guess[im] = self.meshes[im].classify(&add(&x0[im], &mul(&splat(h), &v0[im])));
        }
        // The first iteration in every lane; most steps settle there in all.
        let e = self.end_state::<M>(&guess, &x_hat, &z);
        self.common_iterations += 1;
        let same = differing_lanes(&e.next, &guess) == 0;
        let (mut coef, mut xe, mut ve) = (e.coef, e.x, e.v);
        if !same {
            self.iterate::<M>(&e, &mut guess, &x_hat, &z, &mut coef, &mut xe, &mut ve);
        }

        // The end state and its projections, as `Fused::advance`.
        let resync = self.since_set.is_multiple_of(RESYNC_STEPS);
        self.since_set += 1;
        let mut u = [[0.0; L]; M];
        for r in 0..M {
            u[r] = sub(&coef[r], &mul(&splat(hh), &defect[r]));
        }
        let (vhh, vbeta) = (splat::<L>(hh), splat::<L>(beta));
        let zero = [0.0; L];
        let mut apq = [[[0.0; L]; 4]; M];
        let mut apw = [[[0.0; L]; 4]; M];
        let mut azd = [[[0.0; L]; 4]; M];
        let (mut aqe, mut awe, mut awr) = ([[0.0; L]; 4], [[0.0; L]; 4], [[0.0; L]; 4]);
        // Sliced to the modes once, so that the loop checks no bounds.
        let n = self.n;
        let (modes, w, q) = (&self.modes[..n], &mut self.w[..n], &mut self.q[..n]);
        for j in 0..n {
            let k = &modes[j];
            let p = j % 4;
            let (wv, qv) = (w[j], q[j]);
            let mut wn = mul(&k.cq, &qv);
            wn = fma(&k.cw, &wv, &wn);
            wn = fma(&k.pe_d, &s_e, &wn);
            wn = fma(&k.pr_d, &s_r, &wn);
            for r in 0..M {
                wn = fma(&k.gd[r], &u[r], &wn);
            }
            let qn = fma(&vbeta, &wn, &fma(&vhh, &wv, &qv));
            if resync {
                for r in 0..M {
                    apq[r][p] = fma(&k.g[r], &qn, &apq[r][p]);
                    apw[r][p] = fma(&k.g[r], &wn, &apw[r][p]);
                }
            }
            for r in 0..M {
                azd[r][p] = fma(&k.cwg[r], &wn, &fma(&k.cqg[r], &qn, &azd[r][p]));
            }
            aqe[p] = fma(&k.pe, &qn, &aqe[p]);
            awe[p] = fma(&k.pe, &wn, &awe[p]);
            awr[p] = fma(&k.pr, &wn, &awr[p]);
            w[j] = wn;
            q[j] = qn;
        }
        for r in 0..M {
            self.zd[r] = hsum(&azd[r]);
            if resync {
                self.pq[r] = hsum(&apq[r]);
                self.pw[r] = hsum(&apw[r]);
            } else {
                self.pq[r] = xe[r];
                self.pw[r] = ve[r];
            }
        }
        self.zd_valid = true;
        self.qe = hsum(&aqe);
        self.we = hsum(&awe);
        self.wr = hsum(&awr);

        let t0 = (self.step_index as i64) as f64 * h;
        self.step_index += 1;
        self.mean_torque_nm = *mean;
        self.engine_torque_end_nm = te_end;
        self.steps_taken += 1;
        // Contact changes and raw impacts, as the single step finds them.
        let changed = differing_lanes(&guess, &self.contact) != 0;
        for l in 0..L {
            out[l].any = false;
        }
        let mut impacts = false;
        if changed {
            self.contacts::<M>(t0, &guess, &x0, &v0, out);
            impacts = out.iter().any(|o| o.any);
        }
        for im in 0..M {
            self.prev_free[im] = zero_flag(&self.contact[im]);
            self.v_rel_prev[im] = v0[im];
            self.contact[im] = guess[im];
        }
        let mut off = outside(&self.qe, 0.0, 0.99 * TWO_PI);
        while off != 0 {
            let l = off.trailing_zeros() as usize;
            off &= off - 1;
            self.rebase_lane(l);
        }
        // As [`Stepper::is_finite`], from the engine's angle and speed.
        self.finite = add(&mul(&self.qe, &zero), &mul(&self.we, &zero));
        // `!=`: a NaN differs from 0 (a value that is not finite).
        impacts || differing_lanes(&[self.finite], &[zero]) != 0
    }

    /// The lanes' contact changes and raw impacts (some lane changed), with
    /// the contact states, start velocities and free flags still the last
    /// step's.
    #[inline(never)]
    fn contacts<const M: usize>(
        &mut self,
        t0: f64,
        guess: &[Lv<L>; M],
        x0: &[Lv<L>; M],
        v0: &[Lv<L>; M],
        out: &mut [LaneStep; L],
    ) {
        let h = self.h;
        for im in 0..M {
            let (old, new) = (self.contact[im], guess[im]);
            let (prev_free, v_prev) = (self.prev_free[im], self.v_rel_prev[im]);
            for l in 0..L {
                if old[l] == new[l] {
                    continue;
                }
                self.counts[l].contact_switches += 1;
                let (old, new) = (contact(old[l]), contact(new[l]));
                if new == Contact::Free {
                    self.left_flank[l][im] = old;
                    continue;
                }
                let left = if old == Contact::Free {
                    self.left_flank[l][im]
                } else {
                    old
                };
                let edge = new.sign() * self.st[l].rows[im].half_lash;
                let (y0, yv0) = (x0[im][l], v0[im][l]);
                let (y1, yv1) = (self.pq[im][l], self.pw[im][l]);
                let (tau, v) = if old == Contact::Free {
                    let a0 = if prev_free[l] != 0.0 {
                        (yv0 - v_prev[l]) / h
                    } else {
                        0.0
                    };
                    free_flight_crossing(y0, yv0, a0, h, edge)
                } else {
                    None
                }
                .unwrap_or_else(|| hermite_crossing(y0, yv0, y1, yv1, h, edge));
                if !out[l].any {
                    out[l].impacts = [None; MAX_MESHES];
                    out[l].any = true;
                }
                out[l].impacts[im] = Some(RawImpact {
                    mesh: im,
                    t_s: t0 + tau * h,
                    flank: new,
                    left,
                    velocity_m_s: v.abs(),
                });
                self.left_flank[l][im] = new;
            }
        }
    }

    /// [`Stepper::end_state`] in every lane.
    #[inline(always)]
    fn end_state<const M: usize>(
        &mut self,
        guess: &[Lv<L>; M],
        x_hat: &[Lv<L>; M],
        z: &[Lv<L>; M],
    ) -> LaneEnd<L, M> {
        // Each lane's Woodbury matrix for its guess, gathered again only in
        // the lanes whose guess differs from the one last gathered for
        // (contacts change in a few steps of thousands).
        let mut stale = differing_lanes(guess, &self.wb_guess);
        while stale != 0 {
            let l = stale.trailing_zeros() as usize;
            stale &= stale - 1;
            let bits = (0..M)
                .filter(|&i| guess[i][l] != 0.0)
                .fold(0, |acc, i| acc | (1 << i));
            let wl = &self.st[l].variants[0].w[bits];
            for a in 0..M {
                self.wb_guess[a][l] = guess[a][l];
                for b in 0..M {
                    self.wb[a][b][l] = wl[a][b];
                }
            }
        }
        let w = &self.wb;
        let vbeta = splat::<L>(self.beta);
        let mut br = [[0.0; L]; M];
        for im in 0..M {
            br[im] = mul(&vbeta, &self.meshes[im].r(&guess[im], &x_hat[im]));
        }
        let mut v = [[0.0; L]; M];
        for a in 0..M {
            v[a] = z[a];
            for b in 0..M {
                v[a] = add(&v[a], &mul(&self.hm[a][b], &br[b]));
            }
        }
        let mut out = LaneEnd::<L, M>::default();
        for a in 0..M {
            let mut wa = [0.0; L];
            for b in 0..M {
                wa = add(&wa, &mul(&w[a][b], &v[b]));
            }
            out.coef[a] = add(&br[a], &wa);
        }
        for a in 0..M {
            let mut gw = v[a];
            for b in 0..M {
                gw = add(&gw, &mul(&self.hm[a][b], &sub(&out.coef[b], &br[b])));
            }
            out.v[a] = gw;
            out.x[a] = add(&x_hat[a], &mul(&vbeta, &gw));
            out.next[a] = self.meshes[a].classify(&out.x[a]);
        }
        out
    }

    /// The iterations after the first, lane by lane until each lane's guess
    /// reproduces itself, then the fallback for a lane that did not settle.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn iterate<const M: usize>(
        &mut self,
        first: &LaneEnd<L, M>,
        guess: &mut [Lv<L>; M],
        x_hat: &[Lv<L>; M],
        z: &[Lv<L>; M],
        coef: &mut [Lv<L>; M],
        xe: &mut [Lv<L>; M],
        ve: &mut [Lv<L>; M],
    ) {
        let mut settled = [false; L];
        let mut e = *first;
        for it in 0..self.max_iterations {
            if it > 0 {
                for l in 0..L {
                    if !settled[l] {
                        self.counts[l].active_set_iterations += 1;
                    }
                }
                e = self.end_state::<M>(guess, x_hat, z);
            }
            let mut all = true;
            for l in 0..L {
                if settled[l] {
                    continue;
                }
                for im in 0..M {
                    coef[im][l] = e.coef[im][l];
                    xe[im][l] = e.x[im][l];
                    ve[im][l] = e.v[im][l];
                }
                if (0..M).all(|im| e.next[im][l] == guess[im][l]) {
                    settled[l] = true;
                } else {
                    for im in 0..M {
                        guess[im][l] = e.next[im][l];
                    }
                    all = false;
                }
            }
            if all {
                break;
            }
        }
        for l in 0..L {
            if !settled[l] {
                self.fall_back::<M>(l, guess, x_hat, z, coef, xe, ve);
            }
        }
    }

    /// A lane whose iteration did not settle: the single step's exhaustive
    /// pass, through the lane's own stepper.
    #[cold]
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn fall_back<const M: usize>(
        &mut self,
        l: usize,
        guess: &mut [Lv<L>; M],
        x_hat: &[Lv<L>; M],
        z: &[Lv<L>; M],
        coef: &mut [Lv<L>; M],
        xe: &mut [Lv<L>; M],
        ve: &mut [Lv<L>; M],
    ) {
        self.counts[l].active_set_fallbacks += 1;
        let mut xh = [0.0; super::MAX_ROWS];
        let mut zl = [0.0; super::MAX_ROWS];
        let mut g = [Contact::Free; super::MAX_ROWS];
        for im in 0..M {
            xh[im] = x_hat[im][l];
            zl[im] = z[im][l];
            g[im] = contact(guess[im][l]);
        }
        let s = &self.st[l];
        let (g, e) = match s.exhaustive::<M, false>(0, &xh, &zl) {
            Some(found) => found,
            None => (g, s.end_state::<M, false>(0, &g, &xh, &zl)),
        };
        for im in 0..M {
            guess[im][l] = code(g[im]);
            coef[im][l] = e.coef[im];
            xe[im][l] = e.x[im];
            ve[im][l] = e.v[im];
        }
    }

    /// [`Stepper::rebase_turns`] for one lane.
    #[cold]
    #[inline(never)]
    fn rebase_lane(&mut self, l: usize) {
        self.zd_valid = false;
        let turns = (self.qe[l] / TWO_PI).floor();
        if turns != 0.0 {
            let s = &mut self.st[l];
            let r = s.rigid_mode;
            let (rb, rl) = (r / BLOCK, r % BLOCK);
            let dq = turns * s.turn_q;
            self.q[r][l] -= dq;
            self.qe[l] -= s.engine_row[rb][rl] * dq;
            self.turns[l] += turns as i64;
            // What the lane's own harmonics see (the lanes' table holds
            // integer orders alone, which no whole turn changes).
            s.harmonics.set_whole_turns(self.turns[l]);
        }
    }

    /// Simulated time, s (as [`Stepper::time_s`]).
    #[inline]
    pub fn time_s(&self) -> f64 {
        (self.step_index as i64) as f64 * self.h
    }

    /// Whether lane `l`'s state is finite (as [`Stepper::is_finite`]).
    #[inline]
    pub fn is_finite(&self, l: usize) -> bool {
        self.finite[l] == 0.0
    }

    /// Watches two coordinates per lane (lane `l`'s `a[l]` and `b[l]`),
    /// whose speeds [`LaneStepper::watched_omegas`] then gives every step.
    pub fn watch(&mut self, a: &[usize; L], b: &[usize; L]) {
        let rows = |c: &[usize; L]| -> Vec<Lv<L>> {
            (0..self.n)
                .map(|j| std::array::from_fn(|l| self.st[l].psi_row(c[l])[j]))
                .collect()
        };
        self.watched = [rows(a), rows(b)];
    }

    /// The watched coordinates' speeds in every lane, rad/s: each lane's
    /// [`Stepper::omega`] (the same sums in the same order), for all lanes at once.
    pub fn watched_omegas(&self) -> [Lv<L>; 2] {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: as in `step`.
            unsafe { self.watched_avx2() }
        }
        #[cfg(not(target_arch = "x86_64"))]
        unreachable!("the fused step runs on x86-64 only")
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn watched_avx2(&self) -> [Lv<L>; 2] {
        let w = &self.w[..self.n];
        std::array::from_fn(|c| lane_dot(&self.watched[c], w))
    }

    /// Every lane's engine and road-load speeds, rad/s: each lane's
    /// [`Stepper::engine_and_road_speeds`], which the step keeps anyway.
    pub fn engine_and_road_speeds(&self) -> [Lv<L>; 2] {
        [self.we, self.wr]
    }

    /// Every lane's absolute angles and speeds of every coordinate,
    /// `theta[i][l]` and `omega[i][l]` for coordinate `i` of lane `l`: each
    /// lane's [`Stepper::theta_abs`] and [`Stepper::omega`] (the same sums in
    /// the same order), for all lanes at once.
    pub fn states(&self, theta: &mut [Lv<L>], omega: &mut [Lv<L>]) {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: as in `step`.
            unsafe { self.states_avx2(theta, omega) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        unreachable!("the fused step runs on x86-64 only ({theta:?}, {omega:?})")
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn states_avx2(&self, theta: &mut [Lv<L>], omega: &mut [Lv<L>]) {
        let n = self.n;
        let (q, w) = (&self.q[..n], &self.w[..n]);
        let turns: Lv<L> = std::array::from_fn(|l| TWO_PI * self.turns[l] as f64);
        for (i, (th, om)) in theta.iter_mut().zip(omega.iter_mut()).take(n).enumerate() {
            let row = &self.psi[i * n..(i + 1) * n];
            *th = add(&lane_dot(row, q), &mul(&turns, &self.rigid[i]));
            *om = lane_dot(row, w);
        }
    }

    /// Coordinates.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// Meshes.
    pub fn meshes(&self) -> usize {
        self.m
    }

    /// Mesh `mesh`'s relative displacement in lane `l`, m.
    pub fn x_rel_m(&self, l: usize, mesh: usize) -> f64 {
        self.pq[mesh][l]
    }

    /// Mesh `mesh`'s contact state in lane `l`.
    pub fn contact(&self, l: usize, mesh: usize) -> Contact {
        contact(self.contact[mesh][l])
    }

    /// Mean engine torque of lane `l`'s last step, N·m.
    pub fn mean_torque_nm(&self, l: usize) -> f64 {
        self.mean_torque_nm[l]
    }

    /// Engine torque with harmonics and drag in lane `l` (as [`Stepper::engine_torque_nm`]).
    pub fn engine_torque_nm(&self, l: usize) -> f64 {
        let s = &self.st[l];
        s.harmonics.torque_nm(self.mean_torque_nm[l], self.qe[l])
            + s.loads.engine_drag_nm(self.we[l])
    }

    /// Lane `l`'s rigid-body ratio of coordinate `i` (as [`Stepper::rigid_ratio`]).
    pub fn rigid_ratio(&self, l: usize, i: usize) -> f64 {
        self.st[l].rigid_shape[i]
    }

    /// Lane `l`'s work counts.
    pub fn counts(&self, l: usize) -> SolverCounts {
        let mut c = self.counts[l];
        c.steps += self.steps_taken;
        c.active_set_iterations += self.common_iterations;
        c
    }
}

/// [`super::EndState`] per lane.
#[derive(Debug, Clone, Copy)]
struct LaneEnd<const L: usize, const M: usize> {
    coef: [Lv<L>; M],
    x: [Lv<L>; M],
    v: [Lv<L>; M],
    next: [Lv<L>; M],
}

impl<const L: usize, const M: usize> Default for LaneEnd<L, M> {
    fn default() -> Self {
        Self {
            coef: [[0.0; L]; M],
            x: [[0.0; L]; M],
            v: [[0.0; L]; M],
            next: [[0.0; L]; M],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane compares are the scalar expressions they stand for, at the
    /// values where compares differ: ±0, NaN, ±∞ and the ends of a range.
    #[test]
    fn lane_compares_are_the_scalar_expressions() {
        #[cfg(target_arch = "x86_64")]
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("skipped: no AVX2 + FMA (the lane kernel does not run here)");
            return;
        }
        let (lo, hi) = (0.0, 0.99 * TWO_PI);
        let values = [
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e-300,
            -1e-300,
            hi,
            hi - 1e-15,
            3.0,
            -3.0,
            lo,
        ];
        for start in 0..values.len() {
            let a: Lv<8> = std::array::from_fn(|l| values[(start + l) % values.len()]);
            let flags = zero_flag(&a);
            let signs = signum0(&a);
            let off = outside(&a, lo, hi);
            for l in 0..8 {
                let x = a[l];
                let want_sign = f64::from(u8::from(x > 0.0)) - f64::from(u8::from(x < 0.0));
                assert_eq!(
                    flags[l].to_bits(),
                    f64::from(u8::from(x == 0.0)).to_bits(),
                    "{x}"
                );
                assert_eq!(signs[l].to_bits(), want_sign.to_bits(), "{x}");
                assert_eq!(off >> l & 1 == 1, !(lo..hi).contains(&x), "{x}");
            }
            // A NaN differs from itself; lane 5 of the second row changed.
            let b: [Lv<8>; 2] = [a, neg(&a)];
            let mut c = b;
            c[1][5] = 7.0;
            let nan_lanes = (0..8).filter(|&l| a[l].is_nan()).fold(0, |m, l| m | 1 << l);
            assert_eq!(differing_lanes(&b, &c), nan_lanes | 1 << 5, "{a:?}");
        }
    }
}
