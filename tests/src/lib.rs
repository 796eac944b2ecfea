//! Helpers for the end-to-end tests: find the real `hatnd` and `hatn`, start hatnd under a
//! unique service prefix, and always stop it again. The perception fixtures (cars, snapshots,
//! frames) are shared with the engine's unit tests and the benches, so every layer is fed
//! alike.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{OnceLock, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant, SystemTime};

use hatn_client::{Client, ClientConfig};
use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame};
use serde_json::Value;

/// 10 Hz perception.
pub const TICK_NS: u64 = 100_000_000;

/// `target/<profile>` of the running test executable (`target/<profile>/deps/<test>`), where
/// the same build put the binaries.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// The binary `name` of the package in `package` (relative to the workspace root), as the
/// build that built this test left it; `env_override` names another.
///
/// Nothing is built here. `cargo test --workspace` builds `hatnd` and `hatn` before it runs
/// any test, because their packages have integration tests (Cargo builds a package's binaries
/// for those), with this test's features, so no dependency is compiled twice. A test run on
/// its own (`cargo test -p hatn-e2e`) finds what the last build left: a missing binary fails
/// with one line naming the command that builds it; one older than its package's own sources
/// gets a warning line and is used (an edit made while the suite runs is no reason to fail).
fn binary(name: &str, package: &str, env_override: &str) -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os(env_override) {
        return Ok(PathBuf::from(p));
    }
    let dir = profile_dir();
    let path = dir.join(name);
    let build = if dir.file_name().is_some_and(|n| n == "release") {
        "cargo build --release -p hatnd -p hatn"
    } else {
        "cargo test --workspace --no-run"
    };
    let built = std::fs::metadata(&path)
        .and_then(|m| m.modified())
        .map_err(|_| {
            format!(
                "{name} is not built ({} missing): `{build}` builds it, or set {env_override}",
                path.display()
            )
        })?;
    if let Some(newer) = newer_source(&repo_root().join(package).join("src"), built) {
        // The real stderr: libtest captures `eprintln!` of passing tests.
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "warning: {} is older than {}: `{build}` rebuilds it",
            path.display(),
            newer.display()
        );
    }
    Ok(path)
}

/// A Rust source under `dir` modified after `than`, if any (editors' hidden files aside).
fn newer_source(dir: &Path, than: SystemTime) -> Option<PathBuf> {
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        let path = entry.path();
        let hidden = entry.file_name().to_string_lossy().starts_with('.');
        let Ok(meta) = entry.metadata() else {
            continue;
        };
        let found = if hidden {
            None
        } else if meta.is_dir() {
            newer_source(&path, than)
        } else if meta.is_file() && path.extension().is_some_and(|e| e == "rs") {
            meta.modified().ok().filter(|m| *m > than).map(|_| path)
        } else {
            None
        };
        if found.is_some() {
            return found;
        }
    }
    None
}

/// The `hatnd` binary (`HATND` overrides it).
pub fn hatnd_path() -> PathBuf {
    static PATH: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    found(PATH.get_or_init(|| binary("hatnd", "daemon/hatnd", "HATND")))
}

/// The `hatn` binary (`HATN` overrides it).
pub fn hatn_path() -> PathBuf {
    static PATH: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    found(PATH.get_or_init(|| binary("hatn", "daemon/tools", "HATN")))
}

fn found(binary: &Result<PathBuf, String>) -> PathBuf {
    match binary {
        Ok(p) => p.clone(),
        Err(line) => panic!("{line}"),
    }
}

/// Who may share the machine with whom: the end-to-end tests share one process, and libtest
/// runs its tests side by side, where each file used to be a process run alone.
static MACHINE: RwLock<()> = RwLock::new(());

/// Held for the whole test by one that keeps the CPUs busy as fast as it can (`hatn bench`,
/// `demo`, `eval --speed`, replays at full rate): any number of them run side by side, but
/// never beside a [`timed`] one.
pub fn heavy() -> RwLockReadGuard<'static, ()> {
    // A test that failed holding it leaves nothing to repair.
    MACHINE.read().unwrap_or_else(PoisonError::into_inner)
}

/// Held for the whole test by one that judges time (heartbeat gaps, pings per second, how
/// soon a frame is met), with or without a load of its own making: it runs beside no
/// [`heavy`] test and no other timed one.
pub fn timed() -> RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(PoisonError::into_inner)
}

/// The name libtest gives test `test` of the module whose `module_path!()` is `module` (the
/// path without the crate's name): what `--exact` takes to run it alone in a child process.
pub fn test_name(module: &str, test: &str) -> String {
    match module.split_once("::") {
        Some((_, inner)) => format!("{inner}::{test}"),
        None => test.to_owned(),
    }
}

/// The workspace root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Runs `cmd` (stdin closed) and asserts it succeeded, showing its output when it did not.
pub fn run(cmd: &mut Command, what: &str) -> Output {
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .expect("starting a command");
    assert_succeeded(&out, what);
    out
}

/// Asserts that a finished command succeeded, showing its output when it did not.
pub fn assert_succeeded(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The JSON a command printed on stdout.
pub fn json(out: &Output, what: &str) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{what}: not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// `hatn ARGS`, which must succeed and print JSON.
pub fn hatn_json(args: &[&str]) -> Value {
    let what = format!("hatn {args:?}");
    json(&run(Command::new(hatn_path()).args(args), &what), &what)
}

/// The number at `path` in `v` (panics, naming it, when it is missing).
pub fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} missing in {v}"))
}

/// A service prefix no other test (or test run) uses.
pub fn unique_prefix(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "hatn-e2e-{test}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A running hatnd, killed (and reaped) on drop.
pub struct Daemon {
    pub child: Child,
    pub prefix: String,
}

impl Daemon {
    pub fn start(prefix: &str) -> Daemon {
        Self::start_with(prefix, &[])
    }

    pub fn start_with(prefix: &str, extra: &[&str]) -> Daemon {
        let child = Command::new(hatnd_path())
            .args(["--prefix", prefix, "--log", "warn"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("starting hatnd");
        Daemon {
            child,
            prefix: prefix.to_owned(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGSTOP: the daemon stalls, as a starved or swapped-out process does.
    pub fn pause(&self) {
        self.signal("-STOP");
    }

    /// SIGCONT after [`Daemon::pause`].
    pub fn resume(&self) {
        self.signal("-CONT");
    }

    fn signal(&self, sig: &str) {
        let pid = self.pid().to_string();
        let status = Command::new("kill").args([sig, &pid]).status();
        assert!(status.is_ok_and(|s| s.success()), "kill {sig} {pid} failed");
    }

    /// kill -9, then reap.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Whether the process is still running.
    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGTERM, then wait up to `timeout` for a clean exit; returns its exit code.
    pub fn terminate(&mut self, timeout: Duration) -> Option<i32> {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(st)) = self.child.try_wait() {
                return st.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.alive() {
            self.kill9();
        }
    }
}

/// Client settings for tests: generous time-outs for a loaded 2-core machine.
pub fn client_config(prefix: &str) -> ClientConfig {
    ClientConfig {
        timeout: Duration::from_secs(20),
        ..ClientConfig::new(prefix)
    }
}

/// A fresh hatnd under a prefix of its own (named after `test`), and a client connected to it.
pub fn serving(test: &str) -> (Daemon, Client) {
    let prefix = unique_prefix(test);
    let daemon = Daemon::start(&prefix);
    let client = connect(&prefix);
    (daemon, client)
}

pub fn connect(prefix: &str) -> Client {
    quiet_iceoryx();
    Client::connect(&client_config(prefix)).expect("connecting to hatnd")
}

/// iceoryx2's console log: problems only.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// A 4.5 m car `id` at `x` on the lane `y = 3 id`, moving along x at `vx`.
pub fn car(id: u32, x: f32, vx: f32) -> AgentState {
    AgentState {
        track_id: id,
        kind: 1,
        x,
        y: 3.0 * id as f32,
        vx,
        vy: 0.0,
        yaw: 0.0,
        length: 4.5,
        width: 1.8,
        ..Default::default()
    }
}

/// A heap snapshot of this layout (never on the stack in bulk), stamped at step `seq`.
pub fn snapshot(seq: u64, agents: &[AgentState]) -> Box<PerceptionSnapshot> {
    snapshot_at(seq, seq * TICK_NS, agents)
}

/// [`snapshot`] with its own stamp; every agent must fit.
pub fn snapshot_at(seq: u64, stamp_ns: u64, agents: &[AgentState]) -> Box<PerceptionSnapshot> {
    let mut s = Box::new(PerceptionSnapshot {
        layout_version: LAYOUT_VERSION,
        len: 0,
        seq,
        stamp_ns,
        agents: [AgentState::default(); MAX_AGENTS],
    });
    for a in agents {
        assert!(s.push(*a), "more than {MAX_AGENTS} agents");
    }
    s
}

/// A zeroed frame on the heap.
pub fn frame() -> Box<PredictionFrame> {
    // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
    unsafe { Box::<PredictionFrame>::new_zeroed().assume_init() }
}

/// `n` cars moving along x at 10 m/s, at perception step `seq`.
pub fn traffic(seq: u64, n: u32) -> Box<PerceptionSnapshot> {
    let t = seq as f32 * 0.1;
    let agents: Vec<AgentState> = (0..n).map(|i| car(i, 10.0 * t, 10.0)).collect();
    snapshot(seq, &agents)
}

/// Publishes `snap` and waits for the frame answering it (generous time-out); returns whether
/// it arrived fresh.
pub fn round_trip(client: &mut Client, snap: &PerceptionSnapshot) -> Option<bool> {
    exchange(client, snap).map(|(_, fresh)| fresh)
}

/// Publishes `snap` and waits (generously) for the frame answering it; a copy of it and
/// whether it was fresh.
pub fn exchange(
    client: &mut Client,
    snap: &PerceptionSnapshot,
) -> Option<(Box<PredictionFrame>, bool)> {
    client.publish(snap).expect("publishing");
    answer_to(client, snap.seq, Duration::from_secs(5))
}

/// Steps `1..=last` of [`traffic`] with `n` cars, each answered fresh: histories to build on.
pub fn warm_up(client: &mut Client, last: u64, n: u32) {
    for seq in 1..=last {
        assert_eq!(
            round_trip(client, &traffic(seq, n)),
            Some(true),
            "snapshot {seq}"
        );
    }
}

/// Every agent of `frame` is predicted on a full history (no `SHORT_HISTORY`).
pub fn assert_full_histories(frame: &PredictionFrame) {
    for a in frame.agents() {
        assert!(a.is_predicted(), "track {}", a.track_id);
        assert_eq!(
            a.status & hatn_types::status::SHORT_HISTORY,
            0,
            "track {}",
            a.track_id
        );
    }
}

/// Two busy processes beside the test, as a loaded vehicle computer has; killed on drop.
/// The hangs these tests guard against show under load.
pub struct Busy {
    children: Vec<Child>,
}

impl Busy {
    pub fn start(n: usize) -> Busy {
        let children = (0..n)
            .map(|_| {
                Command::new("sh")
                    .args(["-c", "while :; do :; done"])
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .spawn()
                    .expect("starting a busy process")
            })
            .collect();
        Busy { children }
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A perception writer on iceoryx2 alone that publishes without notifying the daemon's event
/// service, as writers in other languages (or careless ones) do.
pub struct SilentWriter {
    publisher: iceoryx2::port::publisher::Publisher<
        iceoryx2::prelude::ipc::Service,
        PerceptionSnapshot,
        (),
    >,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl SilentWriter {
    /// Opens `prefix/perception` (the daemon must have created it).
    pub fn open(prefix: &str) -> SilentWriter {
        use iceoryx2::prelude::*;
        quiet_iceoryx();
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("creating a node");
        let name = hatn_types::ServiceNames::new(prefix).full(hatn_types::service::PERCEPTION);
        let service = node
            .service_builder(&ServiceName::new(&name).expect("service name"))
            .publish_subscribe::<PerceptionSnapshot>()
            .open()
            .expect("opening the perception service");
        let publisher = service
            .publisher_builder()
            .create()
            .expect("creating a publisher");
        SilentWriter {
            publisher,
            _node: node,
        }
    }

    pub fn publish(&self, snap: &PerceptionSnapshot) {
        let mut sample = self.publisher.loan_uninit().expect("loaning a snapshot");
        // SAFETY: a PerceptionSnapshot is plain old data, copied whole into the loaned chunk
        // (in place, never through the stack), after which it is initialised.
        let sample = unsafe {
            std::ptr::copy_nonoverlapping(snap, sample.payload_mut().as_mut_ptr(), 1);
            sample.assume_init()
        };
        // No notification: the daemon must find it by polling.
        sample.send().expect("publishing a snapshot");
    }
}

/// A copy of `from` on the heap.
pub fn frame_copy(from: &PredictionFrame) -> Box<PredictionFrame> {
    let mut b = frame();
    // SAFETY: PredictionFrame is plain old data; copied whole into the heap frame.
    unsafe { std::ptr::copy_nonoverlapping(from, &mut *b, 1) };
    b
}

/// Waits for the frame answering snapshot `seq`; a copy of it and whether it was fresh.
pub fn answer_to(
    client: &mut Client,
    seq: u64,
    timeout: Duration,
) -> Option<(Box<PredictionFrame>, bool)> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(f) = client
            .wait_next(Duration::from_millis(100))
            .expect("waiting for a frame")
            && f.source_seq == seq
        {
            return Some((frame_copy(f.frame()), f.is_fresh()));
        }
    }
    None
}

/// `python3` when it imports `modules`, run from the temp directory (a source package beside the
/// tests, e.g. client/python's without its compiled module, cannot shadow the installed one);
/// otherwise one SKIP line for `test` on the real stderr, naming `what` and how to `install` it.
pub fn python3_importing(
    test: &str,
    modules: &str,
    what: &str,
    install: &str,
) -> Option<&'static str> {
    use std::io::Write as _;
    let probe = Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .current_dir(std::env::temp_dir())
        .stdin(Stdio::null())
        .output();
    let why = match probe {
        Ok(o) if o.status.success() => return Some("python3"),
        Ok(o) => {
            let why = String::from_utf8_lossy(&o.stderr);
            let why = why
                .lines()
                .last()
                .map_or(o.status.to_string(), str::to_owned);
            format!("python3 cannot import {what} ({install}): {why}")
        }
        Err(e) => format!("python3 not found ({e})"),
    };
    // libtest captures `eprintln!` of passing tests.
    let _ = writeln!(std::io::stderr(), "SKIP {test}: {why}");
    None
}

#[cfg(test)]
mod tests {
    use super::test_name;

    #[test]
    fn a_child_test_is_named_by_its_path_inside_the_test_binary() {
        assert_eq!(test_name("e2e::soak", "reader"), "soak::reader");
        assert_eq!(test_name("e2e::a::b", "t"), "a::b::t");
        assert_eq!(test_name("soak", "reader"), "reader");
    }
}
