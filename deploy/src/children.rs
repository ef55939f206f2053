//! Child processes of a run: spawned with their logs in the run folder,
//! watched, and never left behind.
//!
//! Every child gets `PR_SET_PDEATHSIG = SIGTERM`, so it is stopped even if
//! the launcher itself is killed with SIGKILL. [`Fleet::shutdown`] sends
//! SIGTERM, waits, then SIGKILLs whatever is left.

use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;
use tokio::process::{Child, Command};

/// One running child.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
    pub status: Option<ExitStatus>,
}

/// Spawn `bin args...` with stderr to `log`; stdout piped if `capture_stdout`.
pub fn spawn(
    name: &str,
    bin: &Path,
    args: &[String],
    log: &Path,
    capture_stdout: bool,
) -> Result<Proc> {
    let log_file = File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .stdin(Stdio::null())
        .stderr(Stdio::from(log_file))
        .stdout(if capture_stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .kill_on_drop(true);
    // SAFETY: prctl is async-signal-safe; it only sets a flag on the child.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("spawning {name} ({})", bin.display()))?;
    Ok(Proc {
        name: name.to_string(),
        child,
        log: log.to_path_buf(),
        status: None,
    })
}

impl Proc {
    pub fn pid(&self) -> Option<i32> {
        self.child.id().map(|p| p as i32)
    }

    pub fn signal(&self, sig: i32) {
        if let (Some(pid), None) = (self.pid(), self.status) {
            // SAFETY: sending a signal to our own child's pid.
            unsafe {
                libc::kill(pid, sig);
            }
        }
    }

    /// The last `n` lines of the child's log.
    pub fn last_log_lines(&self, n: usize) -> Vec<String> {
        tail_lines(&self.log, n)
    }
}

/// Last `n` lines of a text file (reads at most the last 64 KiB).
pub fn tail_lines(path: &Path, n: usize) -> Vec<String> {
    let Ok(mut f) = File::open(path) else {
        return vec![];
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let start = len.saturating_sub(64 * 1024);
    if f.seek(SeekFrom::Start(start)).is_err() {
        return vec![];
    }
    let mut buf = Vec::new();
    let _ = f.read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf);
    let lines: Vec<String> = BufReader::new(text.as_bytes())
        .lines()
        .map_while(|l| l.ok())
        .collect();
    lines[lines.len().saturating_sub(n)..].to_vec()
}

/// Describe an exit status the way a user wants to read it.
pub fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    if let Some(code) = status.code() {
        format!("exit code {code}")
    } else if let Some(sig) = status.signal() {
        format!("killed by signal {sig}")
    } else {
        status.to_string()
    }
}

/// All children of a run.
#[derive(Default)]
pub struct Fleet {
    pub procs: Vec<Proc>,
}

impl Fleet {
    pub fn push(&mut self, p: Proc) {
        self.procs.push(p);
    }

    /// Poll every child once; returns the indices that exited since the last call.
    pub fn reap(&mut self) -> Vec<usize> {
        let mut out = Vec::new();
        for (i, p) in self.procs.iter_mut().enumerate() {
            if p.status.is_none() {
                if let Ok(Some(st)) = p.child.try_wait() {
                    p.status = Some(st);
                    out.push(i);
                }
            }
        }
        out
    }

    pub fn running(&self) -> impl Iterator<Item = &Proc> {
        self.procs.iter().filter(|p| p.status.is_none())
    }

    /// Wait until every child whose name passes `filter` has exited, up to `timeout`.
    pub async fn wait_for(&mut self, filter: impl Fn(&str) -> bool, timeout: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            self.reap();
            if self
                .procs
                .iter()
                .all(|p| p.status.is_some() || !filter(&p.name))
            {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// SIGTERM everyone still running, wait up to `grace`, then SIGKILL.
    pub async fn shutdown(&mut self, grace: Duration) {
        for p in self.running() {
            p.signal(libc::SIGTERM);
        }
        if !self.wait_for(|_| true, grace).await {
            for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
                let _ = p.child.start_kill();
            }
            self.wait_for(|_| true, Duration::from_secs(2)).await;
        }
    }
}
