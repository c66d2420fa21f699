//! Real-time scheduling of the link threads: `SCHED_FIFO` priority
//! ([`set_realtime_priority`]), a CPU of their own ([`pin_to_cpu`]) and locked memory
//! ([`lock_memory`]), as FRI remotes are usually run. Linux only: elsewhere each call is an
//! `Unsupported` error (and [`last_allowed_cpu`] is `None`).
//!
//! Contract: each call affects only the calling thread (the memory lock, the process); a
//! refusal by the system is returned as an error, never a panic.

/// How a link thread is scheduled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Realtime {
    /// `SCHED_FIFO` priority (1–99), see [`set_realtime_priority`].
    pub priority: Option<i32>,
    /// Run only on this CPU, see [`pin_to_cpu`].
    pub cpu: Option<usize>,
}

impl Realtime {
    /// Real-time scheduling at `priority` on any CPU.
    pub fn priority(priority: i32) -> Self {
        Self {
            priority: Some(priority),
            cpu: None,
        }
    }
}

/// Restricts the calling thread to CPU `cpu` (`sched_setaffinity`). The simulated controller
/// and the bridge's FRI thread are put on one CPU when they run together: the bridge then
/// answers as soon as the controller's cycle is done, and the pair depends on one CPU being run
/// on time, not two (on a virtual machine each virtual CPU is descheduled on its own). Linux
/// only.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    rt::pin(cpu)
}

/// The highest-numbered CPU the calling thread may run on (Linux; `None` elsewhere or on error).
pub fn last_allowed_cpu() -> Option<usize> {
    rt::last_allowed_cpu()
}

/// Puts the calling thread under `SCHED_FIFO` with `priority` (1–99), as FRI remotes are usually
/// run: a 2 ms cycle on a loaded machine otherwise loses answers to the scheduler. Needs
/// `CAP_SYS_NICE` (or root); an error otherwise. Linux only (elsewhere `Unsupported`).
pub fn set_realtime_priority(priority: i32) -> std::io::Result<()> {
    if !(1..=99).contains(&priority) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("real-time priority {priority} is outside 1-99"),
        ));
    }
    rt::set_fifo(priority)
}

/// Locks the process's memory, present and future, as it is touched (`mlockall(MCL_CURRENT |
/// MCL_FUTURE | MCL_ONFAULT)`), so that no page is reclaimed under a real-time thread. Without
/// `MCL_ONFAULT` the lock faults in every mapping at once: each thread's whole 2 MB stack and
/// the binary's untouched pages, which took the bridge from 14 to 35 MB of RSS. The real-time
/// threads prefault the stack they use instead ([`prefault_stack`]). A kernel without
/// `MCL_ONFAULT` (before Linux 4.4) gets the plain lock. Needs `CAP_IPC_LOCK` (or root) or a
/// large enough `RLIMIT_MEMLOCK`; an error otherwise. Linux only.
pub fn lock_memory() -> std::io::Result<()> {
    rt::lock_memory()
}

/// Stack a real-time thread touches at its start ([`prefault_stack`]), far more than a cycle of
/// the link uses.
pub const PREFAULT_STACK_BYTES: usize = 128 * 1024;

/// Touches [`PREFAULT_STACK_BYTES`] of the calling thread's stack, so that under
/// [`lock_memory`] its pages are resident and locked before the first cycle, not faulted in
/// during one.
#[inline(never)]
pub fn prefault_stack() {
    let mut pages = [0u8; PREFAULT_STACK_BYTES];
    // Written through black_box, so the compiler cannot leave the pages untouched.
    std::hint::black_box(&mut pages);
}

#[cfg(target_os = "linux")]
mod rt {
    use std::io::{Error, ErrorKind, Result};

    /// `cpu_set_t`'s capacity (`CPU_SETSIZE`).
    const MAX_CPUS: usize = libc::CPU_SETSIZE as usize;

    fn check(rc: libc::c_int) -> Result<()> {
        if rc == 0 {
            Ok(())
        } else {
            Err(Error::last_os_error())
        }
    }

    pub(super) fn pin(cpu: usize) -> Result<()> {
        if cpu >= MAX_CPUS {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CPU {cpu} is beyond the affinity mask"),
            ));
        }
        // SAFETY: cpu_set_t is plain bits, all-zero is the empty set; CPU_SET stays inside it
        // (cpu < CPU_SETSIZE); sched_setaffinity reads the live set of the size passed, pid 0
        // being the calling thread.
        check(unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        })
    }

    pub(super) fn last_allowed_cpu() -> Option<usize> {
        // SAFETY: the kernel writes at most the size passed into the live, zeroed set;
        // CPU_ISSET reads inside it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) < 0 {
                return None;
            }
            (0..MAX_CPUS).rev().find(|&c| libc::CPU_ISSET(c, &set))
        }
    }

    pub(super) fn lock_memory() -> Result<()> {
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        let lock = |flags| check(unsafe { libc::mlockall(flags) });
        match lock(libc::MCL_CURRENT | libc::MCL_FUTURE | libc::MCL_ONFAULT) {
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => {
                lock(libc::MCL_CURRENT | libc::MCL_FUTURE)
            }
            other => other,
        }
    }

    pub(super) fn set_fifo(priority: i32) -> Result<()> {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: pthread_self has no preconditions; pthread_setschedparam reads one live
        // sched_param through the pointer.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            // pthread functions return the error number instead of setting errno.
            Err(Error::from_raw_os_error(rc))
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod rt {
    pub(super) fn set_fifo(_priority: i32) -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "real-time scheduling is only implemented for Linux",
        ))
    }
    pub(super) fn lock_memory() -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "memory locking is only implemented for Linux",
        ))
    }
    pub(super) fn pin(_cpu: usize) -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "CPU affinity is only implemented for Linux",
        ))
    }
    pub(super) fn last_allowed_cpu() -> Option<usize> {
        None
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn a_pinned_thread_is_allowed_its_cpu_only_and_bad_arguments_are_errors() {
        let last = last_allowed_cpu().expect("a Linux thread may run on some CPU");
        // In a thread of its own: the test harness's thread keeps its affinity.
        let pinned = std::thread::spawn(move || pin_to_cpu(last).map(|()| last_allowed_cpu()))
            .join()
            .unwrap();
        assert_eq!(pinned.unwrap(), Some(last));

        let beyond = pin_to_cpu(libc::CPU_SETSIZE as usize).unwrap_err();
        assert_eq!(beyond.kind(), std::io::ErrorKind::InvalidInput);
        for p in [0, 100] {
            let e = set_realtime_priority(p).unwrap_err();
            assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput, "priority {p}");
        }
    }
}
