//! The group's clock: CLOCK_MONOTONIC in nanoseconds. Every `*_stamp_ns` on
//! the wire comes from here, in every process, so stamps compare directly.

/// Now on CLOCK_MONOTONIC, nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time this thread has used, nanoseconds (CLOCK_THREAD_CPUTIME_ID):
/// the work a loop did, without the time it was preempted, stolen by the
/// host or asleep.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; the calling thread's CPU clock always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns`. Absolute
/// sleeps do not drift the way relative ones do (docs/iceoryx2-notes.md §1.8:
/// `node.wait(40ms)` drifts to 40.3–40.7 ms periods).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    // EINTR returns early on purpose: callers check for shutdown between
    // cycles rather than sleeping through a termination request.
    unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let mut last = monotonic_ns();
        for _ in 0..1000 {
            let now = monotonic_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn thread_cpu_time_counts_work_and_not_sleep() {
        let t0 = thread_cpu_ns();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let slept = thread_cpu_ns() - t0;
        let t1 = thread_cpu_ns();
        let mut x = 1u64;
        let start = monotonic_ns();
        while monotonic_ns() - start < 20_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
        }
        let worked = thread_cpu_ns() - t1;
        assert!(slept < 10_000_000, "30 ms asleep used {slept} ns of CPU");
        // 20 ms of wall-clock work; a loaded machine may deschedule part of it.
        assert!(worked > 2_000_000, "20 ms of work used only {worked} ns of CPU");
    }

    #[test]
    fn sleep_until_reaches_the_deadline() {
        let start = monotonic_ns();
        let deadline = start + 5_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
    }
}

/// Maps the group's CLOCK_MONOTONIC stamps to the wall-clock nanoseconds
/// that tools outside the group compare stamps in (MCAP log times, Foxglove
/// and ROS 2 timestamps), by one offset measured once: stamps keep their
/// spacing exactly, and a wall-clock step later moves nothing. Recordings
/// store the offset (tilt3d-viz) so the original stamps can be recovered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StampClock {
    /// unix-epoch ns − CLOCK_MONOTONIC ns.
    pub unix_minus_monotonic_ns: i64,
}

impl StampClock {
    /// The offset between the wall clock and CLOCK_MONOTONIC now.
    pub fn measure() -> Self {
        let mono = monotonic_ns() as i64;
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0);
        Self { unix_minus_monotonic_ns: unix - mono }
    }

    /// Stamps used as they are (log time = monotonic stamp).
    pub const IDENTITY: Self = Self { unix_minus_monotonic_ns: 0 };

    /// Unix-epoch ns of a monotonic stamp; saturates instead of wrapping.
    pub fn unix_ns(&self, stamp_ns: u64) -> u64 {
        let t = i128::from(stamp_ns) + i128::from(self.unix_minus_monotonic_ns);
        t.clamp(0, i128::from(u64::MAX)) as u64
    }
}
