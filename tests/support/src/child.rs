//! A spawned binary that a failing test cannot leave behind.

use std::io::Read;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A child process with stderr piped; killed when dropped before it exited.
pub struct Spawned {
    child: Child,
    exited: bool,
}

impl Spawned {
    /// Starts `command` with stdout discarded and stderr kept for [`Spawned::wait`].
    pub fn start(command: &mut Command) -> Self {
        let child = command
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the binary starts");
        Self {
            child,
            exited: false,
        }
    }

    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Waits for the process to exit by itself, at most `timeout` (then kills it and fails the
    /// test); its exit status and its stderr.
    pub async fn wait(mut self, timeout: Duration) -> (ExitStatus, String) {
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("the child can be waited for") {
                break status;
            }
            assert!(
                Instant::now() < deadline,
                "the process did not stop within {timeout:?}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        self.exited = true;
        let mut err = String::new();
        if let Some(stderr) = self.child.stderr.as_mut() {
            let _ = stderr.read_to_string(&mut err);
        }
        (status, err)
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if !self.exited {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
