//! The process's CPU time, shared by the benches that report it beside the wall time.

#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

extern "C" {
    fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
}

/// CPU time of the process (all threads), s: less sensitive than wall time to other jobs on a
/// shared machine.
pub fn cpu_seconds() -> f64 {
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: clock_gettime writes one timespec (two C longs on x86_64/aarch64 Linux) into the
    // valid, exclusively borrowed struct; CLOCK_PROCESS_CPUTIME_ID = 2.
    unsafe { clock_gettime(2, &mut ts) };
    ts.sec as f64 + 1e-9 * ts.nsec as f64
}
