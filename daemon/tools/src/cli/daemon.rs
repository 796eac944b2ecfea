//! hatnd as a child process of a `hatn` command (`hatn demo`, `hatn bench`): the hatnd binary
//! beside `hatn` when it is current, else this executable in daemon mode (the same service
//! code), always stopped again however the command ends.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use hatnd::{self as service, RunOptions, ServiceConfig, Settings};

/// A child process, stopped with SIGTERM (then SIGKILL) and reaped however its owner ends.
pub struct ChildDaemon {
    child: Child,
}

impl ChildDaemon {
    /// Takes ownership of a spawned child, which is stopped on drop from then on.
    pub fn adopt(child: Child) -> Self {
        Self { child }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The exit status when the child has exited by itself (reaping it), `None` while it runs.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Waits up to `timeout` for the child to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            if start.elapsed() >= timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM, up to 5 s for a clean exit, then SIGKILL; the exit status once reaped.
    pub fn stop(&mut self) -> Option<ExitStatus> {
        if let Ok(Some(st)) = self.child.try_wait() {
            return Some(st);
        }
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: plain kill(2) on the pid of our own child, which has not been reaped.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
        if let Some(st) = self.wait_exit(Duration::from_secs(5)) {
            return Some(st);
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

impl Drop for ChildDaemon {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Makes the child started by `cmd` receive SIGTERM when this process dies (Linux), so a
/// `hatn demo` or `hatn bench` killed with SIGKILL, which runs no destructor, leaves no hatnd
/// serving its prefix. The signal follows the thread that spawns the child: spawn from a
/// thread that lives as long as the child should (the main thread here).
pub fn exit_with_parent(cmd: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: `prctl`, `getppid` and `_exit` are async-signal-safe; the closure allocates
        // nothing and touches no lock.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died before the request took hold.
                if libc::getppid() != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cmd;
}

/// Whether `hatnd` was linked from the same service and engine code as this executable:
/// `cargo run -p hatn` rebuilds only hatn (and the hatnd *library* it links), so a hatnd
/// binary beside it may be older than those sources (even of another wire layout). In a cargo
/// target directory that shows as a hatnd older than the newest `libhatnd`/`libhatn_core`
/// rlib; an installed pair (no `deps/` beside it) is taken as built together.
pub fn is_current(hatnd: &Path, exe: &Path) -> bool {
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let Some(built) = mtime(hatnd) else {
        return false;
    };
    let Some(deps) = exe.parent().map(|d| d.join("deps")) else {
        return true;
    };
    let Ok(entries) = std::fs::read_dir(&deps) else {
        return true;
    };
    let newest_lib = entries
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            (name.starts_with("libhatnd-") || name.starts_with("libhatn_core-"))
                && name.ends_with(".rlib")
        })
        .filter_map(|e| mtime(&e.path()))
        .max();
    newest_lib.is_none_or(|lib| built >= lib)
}

/// Starts hatnd beside the current executable when it is as new as this one, else (none
/// there, e.g. after `cargo run --bin hatn`, or an older one) this executable in daemon mode:
/// the same service code. `extra` are further hatnd flags (e.g. `["--adapt"]`); daemon mode
/// gets them through `demo --serve-arg`. Returns the child and how it was started.
pub fn start_daemon(
    prefix: &str,
    map: Option<&Path>,
    model: Option<&Path>,
    extra: &[&str],
) -> anyhow::Result<(ChildDaemon, String)> {
    let exe = std::env::current_exe().context("finding the current executable")?;
    let hatnd = exe.with_file_name(format!("hatnd{}", std::env::consts::EXE_SUFFIX));
    let mut cmd;
    let how;
    if hatnd.is_file() && is_current(&hatnd, &exe) {
        cmd = Command::new(&hatnd);
        cmd.args(["--prefix", prefix, "--log", "warn"]);
        if let Some(m) = map {
            cmd.arg("--map").arg(m);
        }
        if let Some(m) = model {
            cmd.arg("--model").arg(m);
        }
        cmd.args(extra);
        how = hatnd.display().to_string();
    } else {
        cmd = Command::new(&exe);
        cmd.args(["demo", "--serve-prefix", prefix]);
        if let Some(m) = map {
            cmd.arg("--map").arg(m);
        }
        if let Some(m) = model {
            cmd.arg("--serve-model").arg(m);
        }
        // `=` keeps a flag-looking value from being read as a flag of `demo`.
        for a in extra {
            cmd.arg(format!("--serve-arg={a}"));
        }
        how = if hatnd.is_file() {
            format!(
                "{} (daemon mode; the hatnd beside it is older)",
                exe.display()
            )
        } else {
            format!("{} (daemon mode; no hatnd beside it)", exe.display())
        };
    }
    exit_with_parent(&mut cmd);
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting {how}"))?;
    Ok((ChildDaemon::adopt(child), how))
}

/// hatnd's own flags, as daemon mode receives them through `--serve-arg`.
#[derive(Debug, Parser)]
#[command(name = "hatnd")]
struct ExtraSettings {
    #[command(flatten)]
    settings: Settings,
}

/// Daemon mode: what hatnd does, inside this binary. `extra` are hatnd flags
/// ([`start_daemon`]'s `extra`).
pub fn serve_child(
    prefix: &str,
    map: Option<PathBuf>,
    model: Option<PathBuf>,
    extra: &[String],
) -> anyhow::Result<()> {
    // Problems only, as `hatnd --log warn` would print them.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new("warn"))
        .with_writer(std::io::stderr)
        .try_init();
    let extra = ExtraSettings::try_parse_from(
        std::iter::once("hatnd").chain(extra.iter().map(String::as_str)),
    )
    .context("the hatnd flags of daemon mode")?;
    let settings = Settings {
        prefix: Some(prefix.to_owned()),
        map,
        model,
        ..Settings::default()
    }
    .over(extra.settings);
    let loaded = service::load(ServiceConfig::resolve(settings)?)?;
    service::run(
        loaded,
        RunOptions {
            handle_signals: true,
            stop: None,
        },
    )?;
    Ok(())
}
