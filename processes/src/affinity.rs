//! CPU placement (affinity): the process engine pins its children, the benches their threads.

use std::io;

/// The CPUs the calling thread may run on, ascending.
pub fn allowed_cpus() -> Vec<usize> {
    match get_affinity() {
        Ok(set) => (0..libc::CPU_SETSIZE as usize)
            // SAFETY: cpu < CPU_SETSIZE.
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .collect(),
        Err(_) => Vec::new(),
    }
}

fn get_affinity() -> io::Result<libc::cpu_set_t> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; pid 0 = the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(set)
    }
}

fn set_affinity(set: &libc::cpu_set_t) -> io::Result<()> {
    // SAFETY: pid 0 = the calling thread; the set is a valid cpu_set_t.
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Pin the calling thread (not the whole process) to one CPU.
pub fn pin_current_thread(cpu: usize) -> io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "cpu out of range",
        ));
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; cpu < CPU_SETSIZE.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        set
    };
    set_affinity(&set)
}

/// Restores the calling thread's affinity mask when dropped.
pub struct AffinityGuard {
    saved: Option<libc::cpu_set_t>,
}

impl AffinityGuard {
    /// Remember the current mask (restore is a no-op if it cannot be read).
    pub fn save() -> Self {
        AffinityGuard {
            saved: get_affinity().ok(),
        }
    }
}

impl Drop for AffinityGuard {
    fn drop(&mut self) {
        if let Some(s) = &self.saved {
            let _ = set_affinity(s);
        }
    }
}

/// `struct sched_attr` of sched_setattr(2).
#[repr(C)]
#[derive(Default)]
struct SchedAttr {
    size: u32,
    policy: u32,
    flags: u64,
    nice: i32,
    priority: u32,
    runtime: u64,
    deadline: u64,
    period: u64,
    util_min: u32,
    util_max: u32,
}

/// Ask the scheduler for a time slice of `slice` for the calling thread, keeping its policy
/// and nice value. On EEVDF (Linux ≥ 6.12) a `SCHED_OTHER` task's `sched_runtime` is its
/// requested slice: a short one gives a woken lockstep process an earlier virtual deadline than
/// a CPU hog's, so it runs sooner after its wake-up; it does not get more CPU over time.
/// Unprivileged tasks may set it. Older kernels refuse or ignore the field: best effort.
pub fn request_slice(slice: std::time::Duration) -> io::Result<()> {
    let mut attr = SchedAttr::default();
    let size = std::mem::size_of::<SchedAttr>() as u32;
    // SAFETY: sched_getattr fills at most `size` bytes of the struct we own.
    let got = unsafe {
        libc::syscall(
            libc::SYS_sched_getattr,
            0,
            &mut attr as *mut SchedAttr,
            size,
            0,
        )
    };
    if got != 0 {
        return Err(io::Error::last_os_error());
    }
    if attr.policy != libc::SCHED_OTHER as u32 {
        return Ok(());
    }
    attr.size = size;
    attr.runtime = slice.as_nanos().min(u64::MAX as u128) as u64;
    // SAFETY: sched_setattr reads the struct we own, whose size field is its size.
    let set = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const SchedAttr, 0) };
    if set != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}
