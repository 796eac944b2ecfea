//! hatnd and its clients as Unix users. iceoryx2 0.10 makes its files readable and writable by
//! their owner only, so a deployment runs every iceoryx2 process under one account (README,
//! "Deployment"): a client under that account is served, one under another account is refused
//! with one line naming the owner, and a hatnd under another account exits 69 with that line.
//!
//! Needs root (to create the two users and drop to them); otherwise it prints a SKIP line and
//! passes. Each run has an iceoryx2 root of its own, through an `iceoryx2.toml` in the
//! children's working directory, so it neither needs nor touches `/tmp/iceoryx2`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

/// A SKIP line on the real stderr: libtest captures `eprintln!` of passing tests.
macro_rules! skip {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use hatn_client::{Client, ClientConfig, ClientError};
use hatn_e2e::*;

const SERVICE_USER: &str = "hatn-e2e-svc";
const OTHER_USER: &str = "hatn-e2e-other";

/// (uid, gid) of `user`, created (a system user without a home) when missing.
fn user(name: &str) -> Result<(u32, u32), String> {
    let id = |flag: &str| -> Option<u32> {
        let o = Command::new("id").args([flag, name]).output().ok()?;
        o.status
            .success()
            .then(|| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
            .flatten()
    };
    if id("-u").is_none() {
        let o = Command::new("useradd")
            .args([
                "--system",
                "--user-group",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
                name,
            ])
            .output()
            .map_err(|e| format!("useradd: {e}"))?;
        if !o.status.success() {
            return Err(format!(
                "useradd {name}: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
    }
    match (id("-u"), id("-g")) {
        (Some(u), Some(g)) => Ok((u, g)),
        _ => Err(format!("no uid/gid for {name}")),
    }
}

/// A directory every user can reach, with an iceoryx2 config whose root is inside it, and
/// copies of the binaries the users run (the build tree may be under a private home).
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Scratch {
        let dir = std::env::temp_dir().join(format!("hatn-e2e-users-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("config")).unwrap();
        // Sticky and open to all, as /tmp: the first user to start iceoryx2 creates its root.
        for d in [dir.clone(), dir.join("config")] {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o1777)).unwrap();
        }
        std::fs::write(
            dir.join("config/iceoryx2.toml"),
            format!(
                "[global]\nroot-path = \"{}/iox2/\"\nprefix = \"hatne2e{}_\"\n",
                dir.display(),
                std::process::id()
            ),
        )
        .unwrap();
        for (from, to) in [
            (hatnd_path(), "hatnd"),
            (std::env::current_exe().unwrap(), "client"),
        ] {
            std::fs::copy(&from, dir.join(to)).unwrap();
            std::fs::set_permissions(dir.join(to), std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        Scratch(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        // iceoryx2's shared-memory segments of this run (its own prefix).
        let prefix = format!("hatne2e{}_", std::process::id());
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

/// A command run as `(uid, gid)` (supplementary groups dropped) in `dir`.
fn as_user(program: &Path, dir: &Path, (uid, gid): (u32, u32)) -> Command {
    let mut c = Command::new(program);
    // std drops root's supplementary groups when it changes the uid.
    c.current_dir(dir).uid(uid).gid(gid).env_remove("HOME");
    c
}

/// The client child ([`users_child_client`]) as `who`: connects to `prefix`, publishes one
/// snapshot and waits for its frame.
fn client_as(s: &Scratch, who: (u32, u32), prefix: &str) -> Output {
    as_user(&s.path("client"), &s.0, who)
        .args(["--exact", &test_name(module_path!(), "users_child_client")])
        .args(["--nocapture", "--test-threads", "1"])
        .env("HATN_E2E_USERS_CHILD", prefix)
        .env(
            "HATN_E2E_USERS_ICEORYX2_CONFIG",
            s.path("config/iceoryx2.toml"),
        )
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn hatnd_as(s: &Scratch, who: (u32, u32), prefix: &str) -> Command {
    let mut c = as_user(&s.path("hatnd"), &s.0, who);
    c.args(["--prefix", prefix, "--log", "warn"])
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    c
}

#[test]
fn users_child_client() {
    let Ok(prefix) = std::env::var("HATN_E2E_USERS_CHILD") else {
        return;
    };
    quiet_iceoryx();
    // The run's own iceoryx2 root, from its absolute path: in a full suite the lookup of
    // `config/iceoryx2.toml` from the working directory once missed it and the child reported
    // the default root as another user's.
    if let Ok(config) = std::env::var("HATN_E2E_USERS_ICEORYX2_CONFIG") {
        use iceoryx2::prelude::SemanticString as _;
        let loaded = iceoryx2::prelude::FilePath::new(config.as_bytes())
            .map_err(|e| format!("{e:?}"))
            .and_then(|path| {
                iceoryx2::config::Config::setup_global_config_from_file(&path)
                    .map(|_| ())
                    .map_err(|e| format!("{e:?}"))
            });
        if let Err(e) = loaded {
            println!("FAILED loading {config}: {e}");
            std::process::exit(4);
        }
    }
    let mut c = match Client::connect(&ClientConfig {
        timeout: Duration::from_secs(20),
        ..ClientConfig::new(prefix)
    }) {
        Ok(c) => c,
        Err(e @ ClientError::OtherUser(_)) => {
            println!("REFUSED {e}");
            std::process::exit(3);
        }
        Err(e) => {
            println!("FAILED {e}");
            std::process::exit(4);
        }
    };
    for seq in 1..=3 {
        assert!(
            round_trip(&mut c, &traffic(seq, 4)).is_some(),
            "no frame answered snapshot {seq}"
        );
    }
    println!("SERVED");
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn one_account_is_served_and_another_is_refused_with_one_line() {
    let me = std::fs::metadata("/proc/self").map(|m| m.uid());
    if me.as_ref().ok() != Some(&0) {
        skip!("SKIP one_account_is_served_and_another_is_refused_with_one_line: needs root");
        return;
    }
    let (svc, other) = match (user(SERVICE_USER), user(OTHER_USER)) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => {
            skip!("SKIP one_account_is_served_and_another_is_refused_with_one_line: {e}");
            return;
        }
    };
    let s = Scratch::new();
    let prefix = unique_prefix("users");
    let daemon = Killed(hatnd_as(&s, svc, &prefix).spawn().unwrap());

    // The service account's planner is served.
    let served = client_as(&s, svc, &prefix);
    assert!(
        stdout(&served).contains("SERVED"),
        "{}\n{}",
        stdout(&served),
        String::from_utf8_lossy(&served.stderr)
    );

    // Another account's is refused at once, in one line that names the owner.
    let start = Instant::now();
    let refused = client_as(&s, other, &prefix);
    let out = stdout(&refused);
    // After libtest's "test users::users_child_client ... " on the same line.
    let line = out
        .lines()
        .find_map(|l| l.split_once("REFUSED ").map(|(_, line)| line))
        .unwrap_or_else(|| panic!("not refused: {out}"));
    assert_eq!(refused.status.code(), Some(3), "{out}");
    assert!(
        line.contains(&format!("belongs to user '{SERVICE_USER}'"))
            && line.contains(&format!("runs as '{OTHER_USER}'"))
            && line.contains(&format!("as '{SERVICE_USER}'")),
        "{line}"
    );
    assert!(
        start.elapsed() < Duration::from_secs(15),
        "{:?}",
        start.elapsed()
    );

    // A hatnd under another account is refused too: exit 69 (EX_UNAVAILABLE), one line.
    let second = hatnd_as(&s, other, &unique_prefix("users-other"))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(69), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("hatnd: error: ") && lines[0].contains(SERVICE_USER),
        "{err}"
    );
    // `hatnd --check` says the same before systemd starts it (ExecStartPre).
    let check = as_user(&s.path("hatnd"), &s.0, other)
        .arg("--check")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(check.status.code(), Some(69));
    drop(daemon);
}
