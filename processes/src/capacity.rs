//! Whether this machine can hold a process-engine run of a given size, decided before anything
//! starts: a swarm too large for the machine fails at once with the limit named, not minutes into
//! its start-up with a port that could not be opened.
//!
//! Two resources grow with the swarm. Open files: every iceoryx2 port keeps descriptors of the
//! segments it maps, and the busiest process is the channel, which hears every agent and
//! delivers to every agent. Shared memory: every service's segments live in /dev/shm (a
//! container's default is often 64 MiB). Descriptors were measured on the line-formation swarm
//! of `tests/tests/process_engine.rs` at 11 and 41 agents (/proc/<pid>/fd): the channel holds
//! 50 + 21 per agent (the orchestrator 85 + 16, the plant 69 + 16, an agent 91 + 3). Shared
//! memory, the peak of `df /dev/shm` during a run with the join service and the default 4 taps:
//! 6 748 KiB at 6 agents (the paper run), 6 868 at 11, 9 436 at 41, 16 720 at 71 and 26 364 at
//! 101 (`shoal bench lockstep --sizes N --quick`). It grows with the square of the swarm: about
//! 3·n services (every agent's wake, park and deliveries) each keep a slot for every one of the
//! n + 4 + taps nodes. The needs below round those up: 7 MiB + 2.2 KiB · n² is 7–15 % above
//! every measured point.

/// Descriptors of the busiest process (the channel): this many...
const FILES_BASE: u64 = 80;
/// ...plus this many per agent process.
const FILES_PER_AGENT: u64 = 22;
/// /dev/shm a run allocates: this much...
const SHM_BASE: u64 = 7 << 20;
/// ...plus this much times the square of its agent processes (2.2 KiB).
const SHM_PER_AGENT_SQUARED: u64 = 2253;
/// The soft limit the orchestrator raises itself (and so its children) to, at most.
pub(crate) const FILES_RAISED_TO: u64 = 65_536;

/// What this machine gives a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Open files per process: the hard RLIMIT_NOFILE (the soft one is raised to it), at most
    /// `FILES_RAISED_TO`.
    pub open_files: u64,
    /// Free bytes in /dev/shm.
    pub shm_free: u64,
}

/// A run this machine cannot hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TooLarge {
    /// More open files than a process may have.
    #[error(
        "a process-engine run of {agents} agents needs about {need} open files in its channel \
         process, and this machine allows {limit} per process (`ulimit -Hn`); at most {fits} \
         agents fit: raise the hard limit, or run it with `--engine inline`"
    )]
    OpenFiles {
        /// Agent processes of the run (leader included).
        agents: u64,
        /// Descriptors the channel would hold.
        need: u64,
        /// What a process may hold.
        limit: u64,
        /// The largest run that fits.
        fits: u64,
    },
    /// More shared memory than /dev/shm has free.
    #[error(
        "a process-engine run of {agents} agents needs about {need_mib} MiB of /dev/shm, and \
         {free_mib} MiB are free; at most {fits} agents fit: free or enlarge /dev/shm (a \
         container's `--shm-size`), or run it with `--engine inline`"
    )]
    SharedMemory {
        /// Agent processes of the run (leader included).
        agents: u64,
        /// MiB the run would allocate.
        need_mib: u64,
        /// MiB free.
        free_mib: u64,
        /// The largest run that fits.
        fits: u64,
    },
}

/// Whether a run of `agents` agent processes (the leader included) fits in `limits`.
pub fn check(agents: u64, limits: Limits) -> Result<(), TooLarge> {
    let files = FILES_BASE + FILES_PER_AGENT * agents;
    if files > limits.open_files {
        return Err(TooLarge::OpenFiles {
            agents,
            need: files,
            limit: limits.open_files,
            fits: limits.open_files.saturating_sub(FILES_BASE) / FILES_PER_AGENT,
        });
    }
    let shm = SHM_PER_AGENT_SQUARED
        .saturating_mul(agents.saturating_mul(agents))
        .saturating_add(SHM_BASE);
    if shm > limits.shm_free {
        return Err(TooLarge::SharedMemory {
            agents,
            need_mib: shm.div_ceil(1 << 20),
            free_mib: limits.shm_free >> 20,
            fits: (limits.shm_free.saturating_sub(SHM_BASE) / SHM_PER_AGENT_SQUARED).isqrt(),
        });
    }
    Ok(())
}

/// This machine's limits, as this process sees them. A limit that cannot be read is taken as no
/// limit: the check must never refuse a run that would have worked.
pub fn machine_limits() -> Limits {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit with a valid out-pointer.
    let open_files = if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } == 0 {
        lim.rlim_max.max(lim.rlim_cur).min(FILES_RAISED_TO)
    } else {
        u64::MAX
    };
    Limits {
        open_files,
        shm_free: shm_free().unwrap_or(u64::MAX),
    }
}

fn shm_free() -> Option<u64> {
    let path = c"/dev/shm";
    // SAFETY: statvfs is plain old data; all-zero is a valid value.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a NUL-terminated path and a valid out-pointer.
    if unsafe { libc::statvfs(path.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail.saturating_mul(st.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROOMY: Limits = Limits {
        open_files: 20_000,
        shm_free: 24 << 30,
    };

    #[test]
    fn a_run_within_both_limits_is_let_through() {
        // 250 followers ran here (docs/decisions.md): it must not be refused.
        assert_eq!(check(251, ROOMY), Ok(()));
        // The largest that fits 20 000 descriptors: 80 + 22 · 905 = 19 990.
        assert_eq!(check(905, ROOMY), Ok(()));
    }

    #[test]
    fn too_many_agents_for_the_descriptor_limit_names_it_and_what_fits() {
        let err = check(906, ROOMY).expect_err("20 012 > 20 000");
        assert_eq!(
            err,
            TooLarge::OpenFiles {
                agents: 906,
                need: 20_012,
                limit: 20_000,
                fits: 905
            }
        );
        let text = err.to_string();
        assert!(
            text.contains("ulimit -Hn") && text.contains("at most 905 agents"),
            "{text}"
        );
    }

    #[test]
    fn a_small_dev_shm_names_its_size_and_what_fits() {
        // A container's default 64 MiB: √((64 − 7) MiB / 2 253 B) = √26 528 → 162 agents.
        let small = Limits {
            open_files: 65_536,
            shm_free: 64 << 20,
        };
        assert_eq!(check(162, small), Ok(()));
        let err = check(163, small).expect_err("too large for 64 MiB");
        assert_eq!(
            err,
            TooLarge::SharedMemory {
                agents: 163,
                need_mib: 65,
                free_mib: 64,
                fits: 162
            }
        );
    }

    #[test]
    fn this_machine_reports_some_limit() {
        let l = machine_limits();
        assert!(l.open_files >= 64, "{l:?}");
        assert!(l.shm_free > 0, "{l:?}");
    }
}
