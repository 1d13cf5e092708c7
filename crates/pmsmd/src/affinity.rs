//! Keeps the daemon's other threads (tokio, telemetry) off the loop's CPU.

/// Removes `cpu` from the calling thread's affinity mask (left as it is
/// when that would empty it, or when the kernel refuses).
pub fn exclude_cpu(cpu: Option<usize>) {
    let Some(cpu) = cpu else { return };
    if cpu >= libc::CPU_SETSIZE as usize {
        return;
    }
    // SAFETY: cpu_set_t is plain data; pid 0 is the calling thread; the
    // index is below CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(0, size, &mut set) != 0 {
            return;
        }
        libc::CPU_CLR(cpu, &mut set);
        if libc::CPU_COUNT(&set) == 0 {
            return;
        }
        libc::sched_setaffinity(0, size, &set);
    }
}
