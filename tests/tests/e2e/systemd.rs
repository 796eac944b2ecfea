//! hatnd as a systemd service: the notification protocol (READY=1, watchdog pings from the
//! loop, STOPPING=1) under a fake `NOTIFY_SOCKET`, exit codes by cause (sysexits: 78 bad
//! configuration, 69 shared memory not to be had, clap's 2 for a bad command line), and
//! `hatnd --check` printing a configuration that hatnd takes back. Each test uses its own
//! prefix and socket, and stops what it started.

#![allow(clippy::unwrap_used)]

use std::io::ErrorKind;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use hatn_e2e::*;

/// A directory of this test's own, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(unique_prefix(test));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The socket systemd would listen on: what hatnd sends, one datagram a message.
struct FakeSystemd {
    socket: UnixDatagram,
    path: PathBuf,
}

impl FakeSystemd {
    fn bind(dir: &Path) -> Self {
        let path = dir.join("notify");
        let socket = UnixDatagram::bind(&path).unwrap();
        FakeSystemd { socket, path }
    }

    /// The next message, waiting at most `timeout`.
    fn next(&self, timeout: Duration) -> Option<String> {
        let end = Instant::now() + timeout;
        let mut buf = [0u8; 4096];
        loop {
            let left = end.saturating_duration_since(Instant::now());
            self.socket
                .set_read_timeout(Some(left.max(Duration::from_millis(1))))
                .unwrap();
            match self.socket.recv(&mut buf) {
                Ok(n) => return Some(String::from_utf8_lossy(&buf[..n]).into_owned()),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return None;
                }
                // A signal for another test of this process: a timed-out recv is never
                // restarted by itself.
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => panic!("receiving a notification: {e}"),
            }
        }
    }

    /// Every message within `window`.
    fn during(&self, window: Duration) -> Vec<String> {
        let end = Instant::now() + window;
        let mut got = Vec::new();
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.next(left) {
                Some(m) => got.push(m),
                None => break,
            }
        }
        got
    }

    /// Messages up to and including the first with line `line`; panics after `timeout`.
    fn until(&self, line: &str, timeout: Duration) -> Vec<String> {
        let end = Instant::now() + timeout;
        let mut got = Vec::new();
        loop {
            let left = end
                .checked_duration_since(Instant::now())
                .unwrap_or_else(|| panic!("no {line} within {timeout:?}; got {got:?}"));
            let Some(m) = self.next(left) else {
                panic!("no {line} within {timeout:?}; got {got:?}");
            };
            let hit = has(&m, line);
            got.push(m);
            if hit {
                return got;
            }
        }
    }
}

fn has(message: &str, line: &str) -> bool {
    message.lines().any(|l| l == line)
}

fn pings(messages: &[String]) -> usize {
    messages.iter().filter(|m| has(m, "WATCHDOG=1")).count()
}

/// hatnd under `prefix`, as systemd with `WatchdogSec=` starts it.
fn notified_daemon(prefix: &str, sd: &FakeSystemd, watchdog: Duration, pid: Option<u32>) -> Daemon {
    let mut cmd = Command::new(hatnd_path());
    cmd.args(["--prefix", prefix, "--log", "warn"])
        .env("NOTIFY_SOCKET", &sd.path)
        .env("WATCHDOG_USEC", watchdog.as_micros().to_string())
        .env_remove("WATCHDOG_PID")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if let Some(pid) = pid {
        cmd.env("WATCHDOG_PID", pid.to_string());
    }
    Daemon {
        child: cmd.spawn().unwrap(),
        prefix: prefix.to_owned(),
    }
}

#[test]
fn reports_ready_pings_the_watchdog_from_its_loop_and_reports_stopping() {
    let _timed = timed();
    let dir = TempDir::new("notify");
    let sd = FakeSystemd::bind(&dir.0);
    let prefix = unique_prefix("notify");
    // systemd's WatchdogSec=1s: a ping every 0.5 s.
    let watchdog = Duration::from_secs(1);
    let mut d = notified_daemon(&prefix, &sd, watchdog, None);

    // READY=1 first (the daemon loads nothing here, so it comes quickly), with a status.
    let first = sd.until("READY=1", Duration::from_secs(30));
    assert_eq!(pings(&first), 0, "pinged before READY: {first:?}");
    let ready = first.last().unwrap();
    assert!(
        ready
            .lines()
            .any(|l| l == format!("STATUS=serving prefix {prefix}")),
        "{ready:?}"
    );
    // The ports are open by then: a client connects and is answered.
    let mut c = connect(&prefix);
    assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));

    // Pings at half the interval: about six in 3 s (at least three on a loaded machine).
    let running = sd.during(Duration::from_secs(3));
    let n = pings(&running);
    eprintln!("{n} watchdog pings in 3 s while serving");
    assert!(n >= 3, "{running:?}");
    assert!(n <= 12, "pinged more often than every 0.25 s: {running:?}");

    // A stopped loop stops pinging: nothing for twice the watchdog's interval.
    d.pause();
    std::thread::sleep(Duration::from_millis(100));
    let _in_flight = sd.during(Duration::from_millis(50));
    let stopped = sd.during(2 * watchdog);
    assert_eq!(pings(&stopped), 0, "pinged while stopped: {stopped:?}");
    d.resume();
    let resumed = sd.until("WATCHDOG=1", Duration::from_secs(5));
    eprintln!("pinging again after SIGCONT: {resumed:?}");

    // SIGTERM: STOPPING=1, then a clean exit.
    let pid = d.pid().to_string();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    sd.until("STOPPING=1", Duration::from_secs(10));
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
}

#[test]
fn a_watchdog_meant_for_another_process_is_not_pinged() {
    let dir = TempDir::new("notify-pid");
    let sd = FakeSystemd::bind(&dir.0);
    let prefix = unique_prefix("notify-pid");
    // WATCHDOG_PID names another process (pid 1): the watchdog is not hatnd's.
    let mut d = notified_daemon(&prefix, &sd, Duration::from_millis(400), Some(1));
    sd.until("READY=1", Duration::from_secs(30));
    let after = sd.during(Duration::from_millis(1500));
    assert_eq!(pings(&after), 0, "{after:?}");
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
}

/// `hatnd ARGS` to its end, without any systemd or RUST_LOG of the test's environment.
fn hatnd(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(hatnd_path());
    cmd.args(args)
        .env_remove("RUST_LOG")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .stdin(Stdio::null());
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

/// The one line hatnd refused with, checked to be one line and to exit `code`.
fn refused_with(out: &Output, code: i32, what: &str) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(out.status.code(), Some(code), "{what}: {err}");
    assert_eq!(lines.len(), 1, "{what}: {err}");
    assert!(lines[0].starts_with("hatnd: error: "), "{what}: {err}");
    // Never Rust Debug output of an error.
    assert!(!lines[0].contains("Error::"), "{what}: {err}");
    assert!(out.stdout.is_empty(), "{what}: {err}");
    lines[0].to_owned()
}

/// Arguments, environment, and a word the refusal must contain.
type Case<'a> = (Vec<String>, Vec<(&'a str, &'a str)>, &'a str);

#[test]
fn a_bad_configuration_exits_78_with_one_line() {
    let dir = TempDir::new("bad-config");
    let prefix = unique_prefix("bad-config");
    let bad_key = dir.file("bad-key.toml", "prefix = \"x\"\nthread = 2\n");
    let bad_value = dir.file("bad-value.toml", "threads = \"two\"\n");
    let bad_range = dir.file("bad-range.toml", "poll_ms = 0\n");
    let bad_toml = dir.file("bad.toml", "threads = \n");
    let bad_log = dir.file("bad-log.toml", "log = \"hatnd=loud\"\n");
    let bad_map = dir.file("map.osm", "<osm><node id=\"1\" lat=\"x\"/></osm>");
    let good = dir.file("good.toml", "threads = 1\n");
    let missing = dir.0.join("missing.toml");
    let p = |f: &Path| f.display().to_string();
    let cases: Vec<Case<'_>> = vec![
        (vec!["--config".into(), p(&bad_key)], vec![], "thread"),
        (vec!["--config".into(), p(&bad_value)], vec![], "threads"),
        (vec!["--config".into(), p(&bad_range)], vec![], "poll_ms"),
        (vec!["--config".into(), p(&bad_toml)], vec![], "bad.toml"),
        (vec!["--config".into(), p(&bad_log)], vec![], "log"),
        (vec!["--config".into(), p(&missing)], vec![], "missing.toml"),
        (
            vec!["--config".into(), p(&dir.0)],
            vec![],
            "cannot read config",
        ),
        (
            vec!["--config".into(), p(&good)],
            vec![("RUST_LOG", "hatnd=loud")],
            "RUST_LOG",
        ),
        (vec!["--threads".into(), "3".into()], vec![], "threads"),
        (
            vec!["--prefix".into(), "bad prefix".into()],
            vec![],
            "prefix",
        ),
        (
            vec!["--map".into(), p(&dir.0.join("no.osm"))],
            vec![],
            "no.osm",
        ),
        (vec!["--map".into(), p(&bad_map)], vec![], "map"),
        (
            vec!["--model".into(), p(&dir.0.join("nope"))],
            vec![],
            "model",
        ),
    ];
    for (mut args, env, needle) in cases {
        if !args.iter().any(|a| a == "--prefix") {
            args.extend(["--prefix".to_owned(), prefix.clone()]);
        }
        // `--check` (ExecStartPre) and the service itself refuse alike.
        for check in [true, false] {
            let mut argv: Vec<&str> = args.iter().map(String::as_str).collect();
            if check {
                argv.insert(0, "--check");
            }
            let line = refused_with(&hatnd(&argv, &env), 78, &format!("{argv:?} {env:?}"));
            assert!(line.contains(needle), "{argv:?}: {line}");
            if check && needle == "thread" {
                eprintln!("hatnd {argv:?} -> 78: {line}");
            }
        }
    }
    // A bad command line is clap's: 2.
    let out = hatnd(&["--no-such-flag"], &[]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_second_hatnd_on_the_same_prefix_exits_69() {
    let prefix = unique_prefix("second");
    let mut first = Daemon::start(&prefix);
    let mut c = connect(&prefix);
    let out = hatnd(&["--prefix", &prefix, "--log", "warn"], &[]);
    let line = refused_with(&out, 69, "a second hatnd");
    eprintln!("second hatnd -> 69: {line}");
    assert!(line.contains("already serving"), "{line}");
    assert!(line.contains(&prefix), "{line}");
    assert!(first.alive());
    assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));
    // Its --check, which opens no shared memory, still passes.
    let out = hatnd(&["--check", "--prefix", &prefix], &[]);
    assert!(out.status.success(), "{out:?}");
    assert_eq!(first.terminate(Duration::from_secs(10)), Some(0));
}

#[test]
fn check_prints_a_configuration_that_hatnd_takes_back() {
    let dir = TempDir::new("check");
    let prefix = unique_prefix("check");
    let shipped = repo_root().join("daemon/hatnd/deploy/hatnd.toml");
    let shipped = shipped.display().to_string();
    let out = hatnd(
        &[
            "--check",
            "--config",
            &shipped,
            "--prefix",
            &prefix,
            "--threads",
            "1",
        ],
        &[],
    );
    assert_succeeded(&out, "hatnd --check");
    let printed = String::from_utf8(out.stdout).unwrap();
    eprintln!("hatnd --check printed:\n{printed}");
    assert!(
        printed.contains(&format!("prefix = \"{prefix}\"")),
        "{printed}"
    );
    assert!(printed.contains("threads = 1"), "{printed}");
    assert!(printed.contains("log = \"info\""), "{printed}");
    let file = dir.file("resolved.toml", &printed);
    let file = file.display().to_string();

    // Read back, it resolves to the same configuration.
    let again = hatnd(&["--check", "--config", &file], &[]);
    assert_succeeded(&again, "hatnd --check of its own output");
    assert_eq!(String::from_utf8(again.stdout).unwrap(), printed);

    // RUST_LOG wins over the file's log, and shows in the resolved configuration.
    let env = hatnd(
        &["--check", "--config", &file],
        &[("RUST_LOG", "hatnd=debug,warn")],
    );
    assert_succeeded(&env, "RUST_LOG=hatnd=debug,warn hatnd --check");
    let env = String::from_utf8(env.stdout).unwrap();
    assert!(env.contains("log = \"hatnd=debug,warn\""), "{env}");
    assert_eq!(
        env.replace("log = \"hatnd=debug,warn\"", "log = \"info\""),
        printed
    );
    // --log wins over RUST_LOG, even one that is no filter.
    let flag = hatnd(
        &["--check", "--config", &file, "--log", "warn"],
        &[("RUST_LOG", "hatnd=loud")],
    );
    assert_succeeded(&flag, "RUST_LOG=hatnd=loud hatnd --check --log warn");
    let flag = String::from_utf8(flag.stdout).unwrap();
    assert!(flag.contains("log = \"warn\""), "{flag}");

    // And hatnd serves with it (the prefix comes from the file).
    let mut d = Daemon {
        child: Command::new(hatnd_path())
            .args(["--config", &file, "--log", "warn"])
            .env_remove("NOTIFY_SOCKET")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
        prefix: prefix.clone(),
    };
    let mut c = connect(&prefix);
    assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
}
