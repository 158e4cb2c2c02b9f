//! The injected clock: absolute-deadline sleeps on `CLOCK_MONOTONIC`, or a mock
//! that jumps to each deadline (plus scripted lateness) for deterministic tests.

/// A point on the monotonic time line, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, serde::Serialize)]
pub struct Nanos(pub u64);

impl Nanos {
    /// From microseconds.
    pub const fn from_micros(us: u64) -> Self {
        Self(us * 1_000)
    }

    /// From (non-negative, finite) seconds; saturates.
    pub fn from_secs_f64(s: f64) -> Self {
        Self((s * 1e9).round().clamp(0.0, u64::MAX as f64) as u64)
    }

    /// As seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// `self − earlier`, zero if `earlier` is later.
    pub fn saturating_sub(self, earlier: Nanos) -> Nanos {
        Nanos(self.0.saturating_sub(earlier.0))
    }
}

impl std::ops::Add for Nanos {
    type Output = Nanos;
    fn add(self, rhs: Nanos) -> Nanos {
        Nanos(self.0 + rhs.0)
    }
}

/// What the executive needs of time.
pub trait Clock {
    /// Now.
    fn now(&mut self) -> Nanos;
    /// Sleeps until the absolute time `deadline` (returns at once if it has passed).
    fn sleep_until(&mut self, deadline: Nanos);
}

/// `CLOCK_MONOTONIC` with `clock_nanosleep(TIMER_ABSTIME)`: sleeping to an
/// absolute deadline does not drift, however long each frame took.
#[derive(Debug, Default, Clone, Copy)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&mut self) -> Nanos {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        Nanos(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
    }

    fn sleep_until(&mut self, deadline: Nanos) {
        let ts = libc::timespec {
            tv_sec: (deadline.0 / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline.0 % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // A signal (SIGINT/SIGTERM handler) interrupts the sleep: the deadline is absolute, so sleep again.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// A clock for tests and replay: time stands still except when the executive
/// sleeps, when it jumps to the deadline plus the next scripted lateness.
#[derive(Debug, Clone, Default)]
pub struct MockClock {
    now: Nanos,
    /// Lateness added to successive wake-ups (cycled); empty means always on time.
    lateness: Vec<Nanos>,
    next: usize,
    /// Simulated compute time charged at every `now()` after a wake-up.
    compute: Nanos,
    charged: bool,
}

impl MockClock {
    /// Starts at `start`, always on time, with zero compute time.
    pub fn new(start: Nanos) -> Self {
        Self {
            now: start,
            ..Self::default()
        }
    }

    /// Wake-ups come late by these amounts in turn (to exercise the overrun policy).
    pub fn with_lateness(mut self, lateness: Vec<Nanos>) -> Self {
        self.lateness = lateness;
        self
    }

    /// Each frame appears to take this long to compute.
    pub fn with_compute(mut self, compute: Nanos) -> Self {
        self.compute = compute;
        self
    }
}

impl Clock for MockClock {
    fn now(&mut self) -> Nanos {
        // The first reading after a wake-up is the wake time; the next one is after the compute.
        if self.charged {
            self.now = self.now + self.compute;
            self.charged = false;
        }
        self.now
    }

    fn sleep_until(&mut self, deadline: Nanos) {
        let late = if self.lateness.is_empty() {
            Nanos(0)
        } else {
            let l = self.lateness[self.next % self.lateness.len()];
            self.next += 1;
            l
        };
        self.now = self.now.max(deadline) + late;
        self.charged = false;
    }
}
